"""Do the scene defaults pay? ``--slod`` alone and ``--slod auto`` against full detail.

For each built-in scene, three arms from one seed are stepped **interleaved** in one
process (the first arm rotates each step): full detail, the scene's own SLOD
regions (``configure_slod(enabled=True)``, what ``--slod`` runs) and ``slod="auto"``.
Reported: median step time over the second half and the ratios to full detail.

Run::

    python benchmarks/scene_defaults.py --steps 60 --out benchmarks/results/scene_defaults.json
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import subprocess
import sys

import numpy as np

from slodpy import scenes

#: (scene, particles, build options)
CASES = (("fountain", 100_000, {"prefill": True}), ("smoke", 100_000, {"prefill": True}),
         ("streams", 20_000, {}), ("galaxy", 30_000, {"workers": 1}))


def measure(steps, progress, only=None):
    from tqdm.auto import tqdm

    out = []
    for scene, n, kw in CASES:
        if only and scene not in only:
            continue
        arms = {}
        for arm in ("full", "slod", "auto"):
            sim = scenes.build(scene, n=n, seed=0, **kw)
            if arm == "slod":
                scenes.configure_slod(sim, enabled=True)
            elif arm == "auto":
                scenes.configure_slod(sim, enabled="auto")
            arms[arm] = sim
        times = {a: [] for a in arms}
        order = list(arms)
        for i in tqdm(range(steps), desc=scene, disable=not progress):
            for a in order[i % 3:] + order[: i % 3]:
                times[a].append(arms[a].step()["wall_time"])
        half = steps // 2
        med = {a: 1e3 * float(np.median(t[half:])) for a, t in times.items()}
        out.append({"scene": scene, "n": n, "steps": steps, "ms": med,
                    "slod_ratio": med["slod"] / med["full"],
                    "auto_ratio": med["auto"] / med["full"],
                    "auto_slod_on": bool(arms["auto"].auto.slod_on),
                    "auto_summary": arms["auto"].auto.summary()})
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=60)
    ap.add_argument("--out", default=None)
    ap.add_argument("--scenes", nargs="+", choices=[c[0] for c in CASES],
                    help="only these scenes (all by default)")
    args = ap.parse_args(argv)
    from slodpy._core import _info

    commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                            cwd=os.path.dirname(os.path.abspath(__file__)),
                            check=False).stdout.strip()
    meta = {"commit": commit, "date": datetime.datetime.now(datetime.timezone.utc).isoformat(),
            "load_before": list(os.getloadavg()), "threads": _info.max_threads(),
            "argv": sys.argv[1:]}
    rows = measure(args.steps, not os.environ.get("SLODPY_NO_PROGRESS"), args.scenes)
    for r in rows:
        print(f"{r['scene']:>9} n={r['n']}: full {r['ms']['full']:.2f} ms, --slod "
              f"{r['ms']['slod']:.2f} ms ({r['slod_ratio']:.2f}x), auto {r['ms']['auto']:.2f} ms "
              f"({r['auto_ratio']:.2f}x, SLOD {'on' if r['auto_slod_on'] else 'off'})")
    if args.out:
        with open(args.out, "w") as fh:
            json.dump({"rows": rows, "meta": {**meta, "load_after": list(os.getloadavg())}}, fh,
                      indent=1)
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
