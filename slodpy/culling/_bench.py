"""Metadata every culling benchmark or results file carries."""

from __future__ import annotations

import os


def meta() -> dict:
    """Commit, date, machine load and thread count, for a results JSON."""
    from slodpy.log import provenance

    p = provenance()
    return {"commit": p["commit"], "date": p["date"], "loadavg": p["load"],
            "threads": p["threads"], "cpu_count": os.cpu_count()}
