"""The baselines' errors at the horizons of issue #10: what an error of SLOD is worth.

For each scene, full detail and the three baselines (:mod:`slodpy.baselines`:
frozen, ballistic, the resolution floor) run from the same seed, snapshots
are taken every ``--every`` steps, and :func:`slodpy.baselines.table`
computes every metric of the scene against full detail (``docs/metrics.md``
defines them). The smoke and the fountain get both floors (another emitter
seed, the default for scenes that emit, and a perturbed start), to show why
the seed route is the right one there; the galaxy gets both too (its default
is the perturbed start; another seed is another sample of the same spheres,
the sampling noise of its distribution metrics).

No timing is measured (errors only), so the arms need not be interleaved.

Run::

    python benchmarks/baselines.py --out benchmarks/results/baselines.json

(about 5 minutes on 2 cores; ``--quick`` for a small smoke test).
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from slodpy import baselines as B
from slodpy.log import provenance

#: Scene settings of issue #10: the galaxy's colliding pair for one time unit,
#: smoke and fountain prefilled for 4 s.
CASES = {
    "galaxy": {"kw": {"n": 50_000}, "steps": 100, "every": 10},
    "smoke": {"kw": {"n": 100_000, "prefill": True}, "steps": 120, "every": 30},
    "fountain": {"kw": {"n": 100_000, "prefill": True}, "steps": 240, "every": 60},
}

QUICK = {
    "galaxy": {"kw": {"n": 2_000}, "steps": 20, "every": 10},
    "smoke": {"kw": {"n": 5_000, "prefill": True}, "steps": 30, "every": 15},
    "fountain": {"kw": {"n": 5_000, "prefill": True}, "steps": 30, "every": 15},
}


def _jsonable(x):
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, float) and not np.isfinite(x):
        return None
    return x


def run_case(scene, case, progress):
    """Rows of the table for one scene, and the seconds each run took."""
    kw, steps, every = case["kw"], case["steps"], case["every"]
    seconds = {}

    def timed(name, kind, **extra):
        t0 = time.perf_counter()
        snaps = B.run(scene, kind, steps, every, progress=progress, **extra, **kw)
        seconds[name] = time.perf_counter() - t0
        return snaps

    ref = timed("full", "full")
    runs = {"frozen": timed("frozen", "frozen"), "ballistic": timed("ballistic", "ballistic")}
    # both floors everywhere: the galaxy's default is the perturbed start, the emitting
    # scenes' another seed (for the galaxy, another sample of the same two spheres)
    runs["floor (perturbed 1e-9)"] = timed("floor perturb", "floor", floor="perturb")
    runs["floor (other seed)"] = timed("floor seed", "floor", floor="seed")
    opts = B.metric_options(scene, **kw)
    t0 = time.perf_counter()
    rows = B.table(ref, runs, scene=scene, options=opts, progress=progress)
    seconds["metrics"] = time.perf_counter() - t0
    return rows, seconds


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", nargs="+", default=list(CASES), choices=list(CASES))
    ap.add_argument("--quick", action="store_true", help="small sizes, for a smoke test")
    ap.add_argument("--out", default=None, help="JSON results file")
    args = ap.parse_args(argv)
    progress = not os.environ.get("SLODPY_NO_PROGRESS")
    cases = QUICK if args.quick else CASES
    prov = provenance()
    result = {
        "benchmark": "baselines",
        "commit": prov["commit"],
        "date": prov["date"],
        "loadavg_start": prov["load"],
        "threads": prov["threads"],
        "slodpy": prov["slodpy"],
        "command": "python benchmarks/baselines.py" + (" --quick" if args.quick else "")
                   + f" --scenes {' '.join(args.scenes)}"
                   + (f" --out {args.out}" if args.out else ""),
        "scenes": {},
    }
    for scene in args.scenes:
        case = cases[scene]
        rows, seconds = run_case(scene, case, progress)
        result["scenes"][scene] = {"params": case["kw"], "steps": case["steps"],
                                   "snapshot_every": case["every"], "rows": rows,
                                   "seconds": seconds}
        print(f"\n## {scene} {case['kw']} {case['steps']} steps\n")
        print(B.format_table(rows))
    result["loadavg_end"] = list(os.getloadavg())
    if args.out:
        with open(args.out, "w") as f:
            json.dump(_jsonable(result), f, indent=1)
        print(f"\nwrote {args.out}")


if __name__ == "__main__":
    main()
