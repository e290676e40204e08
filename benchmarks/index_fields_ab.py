"""The per-cluster arrays before and after reading one slot field, interleaved in one process.

Before: ``ClusterIndex.sizes`` (and ``mass``, ``region``, ``bounds``, ...) copied every
slot array and the particles' labels (``HybridIndex.arrays()``) to keep one field.
After: ``HybridIndex.slot_field`` gives a view of the one field. The frame-rate
controller reads ``sizes`` and ``region`` at every decision, which at the smoke's
coarsest stage is every step. Here: the prefilled smoke at 1e6 under SLOD at the
controller's coarsest sizes (rigid, 1024, breadth 16), stepped 20 times, then both
ways of reading ``sizes`` and ``region`` timed in turn (rounds alternating which goes
first). Reported: the median of each, their ratio, and whether they gave the same arrays.

Run::

    python benchmarks/index_fields_ab.py --out benchmarks/results/index_fields_ab.json
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from slodpy import scenes
from slodpy.log import provenance


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=float, default=1e6)
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--rounds", type=int, default=200)
    ap.add_argument("--out")
    args = ap.parse_args(argv)
    meta = provenance()
    meta.update(argv=sys.argv[1:])
    sim = scenes.build("smoke", n=int(args.n), seed=0, prefill=True)
    scenes.configure_slod(sim, enabled=True, max_cluster_size=1024, max_breadth=16.0)
    for _ in range(args.steps):
        sim.step()
    idx = sim.clusters
    core = idx._core

    def old():
        o = idx.order
        return core.arrays()["count"][o], core.arrays()["region"][o]

    def new():
        return idx.sizes, idx.region

    same = all(np.array_equal(a, b) for a, b in zip(old(), new(), strict=True))
    times = {"old": [], "new": []}
    for k in range(args.rounds):
        for arm in ("old", "new") if k % 2 == 0 else ("new", "old"):
            f = old if arm == "old" else new
            t0 = time.perf_counter()
            f()
            times[arm].append(time.perf_counter() - t0)
    o, nw = np.array(times["old"]), np.array(times["new"])
    result = {"meta": meta, "n": int(args.n), "clusters": int(idx.n_clusters),
              "slots": int(core.s_used), "rounds": args.rounds,
              "old_ms": 1e3 * float(np.median(o)), "new_ms": 1e3 * float(np.median(nw)),
              "new_over_old": float(np.median(nw / o)), "same_arrays": bool(same)}
    print(f"sizes + region of {result['clusters']} clusters ({result['slots']} slots) at "
          f"n={result['n']}: old {result['old_ms']:.4f} ms, new {result['new_ms']:.4f} ms, "
          f"new/old {result['new_over_old']:.4f}, same arrays {same}")
    if args.out:
        Path(args.out).write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
