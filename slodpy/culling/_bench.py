"""Metadata every culling benchmark or results file carries."""

from __future__ import annotations

import datetime
import os
import subprocess


def meta() -> dict:
    """Commit, date, machine load and thread count, for a results JSON."""
    from slodpy._core import _info

    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                                cwd=os.path.dirname(__file__), check=False).stdout.strip()
    except OSError:
        commit = ""
    return {"commit": commit or "unknown",
            "date": datetime.datetime.now(datetime.timezone.utc).isoformat(),
            "loadavg": list(os.getloadavg()), "threads": int(_info.max_threads()),
            "cpu_count": os.cpu_count()}
