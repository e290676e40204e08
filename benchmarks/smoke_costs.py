"""Where a smoke step's time goes, at full detail and under SLOD: what bounds its speed-up.

The smoke's particles do not interact: full detail costs, per particle, the
turbulence (24 curl-noise modes) plus the integrator, the floor collider,
emission and deaths. SLOD replaces the per-particle turbulence by one
evaluation (and, with affine motion, one Jacobian) per cluster, but keeps
per-particle work of its own: the centre-of-mass reduce, the members' pass,
maintenance (splits, merges and movers, which follow how fast the flow
spreads clusters apart), and the same emission and deaths.

Arms, stepped **interleaved** in one process from one seed: full detail, and
each SLOD setting below. Per arm the median over steps (the first two left
out) of each phase in ns per particle: for SLOD the layer's ``timings``
(reduce, jacobian, engine, scatter, colliders, maintain) and the rest of the
step (emission, ageing, deaths); for full detail the whole step and, timed
apart on the same state each step (not part of the step), the turbulence
alone. ``ceiling`` is the speed-up SLOD would have if its clusters cost
nothing (the full-detail step over the arm's per-particle phases: reduce,
scatter, colliders, maintain, rest).

Run::

    python benchmarks/smoke_costs.py --n 1e6 --steps 30 --out benchmarks/results/smoke_costs.json
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from slodpy import scenes
from slodpy.forces import Turbulence
from slodpy.log import provenance
from slodpy.slod import SLODParams

SETTINGS = [("rigid K=512 B=1.0", 512, 1.0, "rigid"),
            ("affine K=64 B=0.5", 64, 0.5, "affine"),
            ("affine K=256 B=0.7", 256, 0.7, "affine"),
            ("affine K=512 B=1.0", 512, 1.0, "affine")]
PER_PARTICLE = ("reduce", "scatter", "colliders", "maintain", "rest")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=float, default=1e6)
    ap.add_argument("--steps", type=int, default=30)
    ap.add_argument("--out")
    args = ap.parse_args(argv)
    n = int(args.n)
    meta = provenance()
    meta.update(argv=sys.argv[1:])
    full = scenes.smoke(n=n, prefill=True)
    turb = next(f for f in full.engine.forces if isinstance(f, Turbulence))
    arms = []
    for label, k, b, motion in SETTINGS:
        sim = scenes.smoke(n=n, prefill=True)
        sim.slod = SLODParams(k, b, velocity_ratio=0.3, relative_angle=60.0, rest_speed=0.1,
                              motion=motion)
        arms.append((label, sim))
    rows = {"full": []}
    rows.update({label: [] for label, _ in arms})
    for step in range(args.steps):
        t0 = time.perf_counter()
        full.step()
        t1 = time.perf_counter()
        p = full.particles
        out = np.zeros_like(p.pos)
        t2 = time.perf_counter()
        turb.accumulate(p.pos, p.vel, p.mass, full.t, out)
        t3 = time.perf_counter()
        rows["full"].append({"step": t1 - t0, "turbulence": t3 - t2, "n": p.n})
        for label, sim in arms:
            a = time.perf_counter()
            st = sim.step()
            wall = time.perf_counter() - a
            tim = dict(sim._slod.timings)
            tim["rest"] = wall - sum(tim.values())
            tim.update(step=wall, n=sim.particles.n, bodies=st["n_entities"],
                       splits=st["n_splits"], merges=st["n_merges"])
            rows[label].append(tim)
        print(f"step {step + 1}/{args.steps}", file=sys.stderr, flush=True)

    def med(label, key, per_particle=True):
        r = rows[label][2:]
        return float(np.median([x[key] / (x["n"] if per_particle else 1) for x in r]))

    full_ns = 1e9 * med("full", "step")
    result = {"meta": meta, "n": n, "steps": args.steps,
              "full": {"step_ns_per_particle": full_ns,
                       "turbulence_ns_per_particle": 1e9 * med("full", "turbulence"),
                       "turbulence_fraction": med("full", "turbulence") / med("full", "step")},
              "arms": {}}
    print(f"full detail: {full_ns:.0f} ns/particle a step, turbulence alone "
          f"{result['full']['turbulence_ns_per_particle']:.0f}")
    for label, _ in arms:
        phases = {k: 1e9 * med(label, k) for k in
                  ("reduce", "jacobian", "engine", "scatter", "colliders", "maintain", "rest",
                   "step")}
        floor = sum(phases[k] for k in PER_PARTICLE)
        row = {"ns_per_particle": phases, "speedup": full_ns / phases["step"],
               "ceiling": full_ns / floor, "bodies": med(label, "bodies", False),
               "splits": med(label, "splits", False), "merges": med(label, "merges", False)}
        result["arms"][label] = row
        print(f"{label:20s} x{row['speedup']:.2f} (ceiling x{row['ceiling']:.2f}) "
              + " ".join(f"{k} {v:.0f}" for k, v in phases.items()))
    if args.out:
        Path(args.out).write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
