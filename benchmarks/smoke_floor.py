"""Where the smoke's step goes at the frame-rate controller's coarsest stage, at 1e6.

The controller of ``benchmarks/controller_targets.py smoke`` is run until it
reaches its last stage under a budget below what SLOD can reach (rigid
motion, size 1024, breadth 16, the loosest tests, the source at 1024), then
taken off, and the steps that follow are timed, each call of
``Simulation._step`` by a timer around it: the emitter's sampling, the new
rows' clustering (``SLODLayer.on_emit``), the layer's step (with its own
``timings``), the death queue's expiry, the swap-remove and the index
following it. Medians over the steps, in ms. This is SLOD's per-particle
floor on the smoke: what a budget below it cannot get.

Run::

    python benchmarks/smoke_floor.py --n 1e6 --out benchmarks/results/smoke_floor.json
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

from slodpy import scenes
from slodpy.log import provenance

CALLS = (("emitter", "generate", "emitter sampling"), ("particles", "emit", "particles.emit"),
         ("layer", "on_emit", "clustering the new rows"), ("layer", "step", "layer step"),
         ("particles", "expired_rows", "death queue expiry"),
         ("particles", "kill", "swap-remove"), ("layer", "on_kill", "index following deaths"))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=float, default=1e6)
    ap.add_argument("--budget-ms", type=float, default=8.0,
                    help="the controller's budget (ms): below SLOD's reach, so it ends at "
                    "its last stage")
    ap.add_argument("--warm", type=int, default=260)
    ap.add_argument("--steps", type=int, default=40)
    ap.add_argument("--out")
    args = ap.parse_args(argv)
    meta = provenance()
    meta.update(argv=sys.argv[1:])
    sim = scenes.build("smoke", n=int(args.n), seed=0, prefill=True)
    scenes.configure_slod(sim, enabled=True, target_fps=1e3 / args.budget_ms)
    for k in range(args.warm):
        sim.step()
        if (k + 1) % 50 == 0:
            print(f"controller: step {k + 1}/{args.warm}", file=sys.stderr, flush=True)
    ctrl = sim._hooks[0]
    final = ctrl.history[-1] if ctrl.history else {"stage": None, "relax_level": 0,
                                                   "detail_level": 0, "settings": None}
    sim._hooks.clear()
    owners = {"emitter": sim.emitters[0], "particles": sim.particles, "layer": sim._slod}
    spent = defaultdict(float)
    for owner, name, label in CALLS:
        obj = owners[owner]
        f = getattr(obj, name)

        def timed(*a, _f=f, _label=label, **k):
            t0 = time.perf_counter()
            try:
                return _f(*a, **k)
            finally:
                spent[_label] += time.perf_counter() - t0

        setattr(obj, name, timed)
    rows = []
    for _ in range(args.steps):
        spent.clear()
        t0 = time.perf_counter()
        st = sim.step()
        row = {"step": time.perf_counter() - t0, **spent}
        row.update({f"layer: {k}": v for k, v in sim._slod.timings.items()})
        row["bodies"] = st["n_entities"]
        rows.append(row)
    keys = [k for k in rows[0] if k != "bodies"]
    med = {k: 1e3 * float(np.median([r[k] for r in rows])) for k in keys}
    result = {"meta": meta, "n": int(args.n), "steps": args.steps,
              "final_stage": {"stage": final["stage"], "settings": final["settings"],
                              "relax_level": final["relax_level"],
                              "detail_level": final["detail_level"],
                              "motion": sim.slod.background.motion},
              "bodies": float(np.median([r["bodies"] for r in rows])), "median_ms": med}
    for k, v in med.items():
        print(f"{k:32s} {v:7.2f} ms")
    if args.out:
        Path(args.out).write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
