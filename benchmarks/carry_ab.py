"""The galaxy under SLOD with and without the engine's cache carried over regroupings.

Under drift and affine motion, maintenance merges or splits a few clusters
every step; without the carry (:meth:`slodpy.integrate.Engine.carry_cache`)
the next step's opening kick evaluates every cluster's n-body force again,
so a step costs two evaluations instead of one. For each setting and motion
two runs are built from one seed, one with the carry and one with it turned
off (the force's ``carry`` replaced by one that always declines), and every
arm steps **interleaved** in one process (the order rotating each step), so
machine load hits all arms alike. Reported per arm: the median step (the
first ``--warmup`` steps left out) and the layer's median engine and carry
phases; per pair the median of the per-step ratios with / without, the
carries made, and how far the two runs ended apart (RMS of the star
positions matched by id, in N-body lengths; the SLOD error against full
detail, in ``fidelity_galaxy.json``, is 0.005-0.05 at these settings).

Run::

    python benchmarks/carry_ab.py --n 1e6 --steps 24 --out benchmarks/results/carry_ab.json
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

import slodpy
from slodpy.log import provenance
from slodpy.nbody import NBodyGravity

sys.path.insert(0, str(Path(__file__).resolve().parent))
from fidelity import _galaxy  # noqa: E402  (the fidelity tables' settings)

SETTINGS = ((512, 1.0), (2048, 2.0), (8192, 4.0))
MOTIONS = ("drift", "affine")


def _build(n, k, b, motion, carry, seed):
    sim = slodpy.scenes.build("galaxy", n=n, seed=seed)
    if not carry:
        grav = next(f for f in sim.engine.forces if isinstance(f, NBodyGravity))
        grav.carry = lambda *args: None  # declines: every regrouping is evaluated afresh
    sim.slod = _galaxy(k, b, motion)
    return sim


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=float, default=1e6)
    ap.add_argument("--steps", type=int, default=24)
    ap.add_argument("--warmup", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out")
    args = ap.parse_args(argv)
    n = int(args.n)
    meta = provenance()
    meta.update(argv=sys.argv[1:])
    arms = {}
    for k, b in SETTINGS:
        for motion in MOTIONS:
            for carry in (True, False):
                label = f"{motion} K={k} B={b} {'carry' if carry else 'no carry'}"
                arms[label] = _build(n, k, b, motion, carry, args.seed)
                print(f"built {label}", file=sys.stderr, flush=True)
    rows = {label: [] for label in arms}
    labels = list(arms)
    for step in range(args.warmup + args.steps):
        for label in labels[step % len(labels):] + labels[:step % len(labels)]:
            st = arms[label].step()
            tim = arms[label]._slod.timings
            rows[label].append((st["wall_time"], tim["engine"], tim.get("carry", 0.0)))
        print(f"step {step + 1}/{args.warmup + args.steps}", file=sys.stderr, flush=True)
    w = args.warmup
    result = {"meta": meta, "n": n, "steps": args.steps, "warmup": w, "arms": {}, "pairs": {}}
    for label, r in rows.items():
        a = np.asarray(r[w:])
        result["arms"][label] = {"ms_per_step": 1e3 * float(np.median(a[:, 0])),
                                 "engine_ms": 1e3 * float(np.median(a[:, 1])),
                                 "carry_ms": 1e3 * float(np.median(a[:, 2])),
                                 "carries": int(arms[label].engine.carries),
                                 "bodies": int(arms[label].stats["n_entities"])}
    lines = ["| setting | motion | ms/step with | without | with / without (median of "
             "per-step ratios) | engine + carry with | engine without | carries | "
             "runs apart (pos RMS) |", "|---|---|---|---|---|---|---|---|---|"]
    for k, b in SETTINGS:
        for motion in MOTIONS:
            on, off = (f"{motion} K={k} B={b} carry", f"{motion} K={k} B={b} no carry")
            ratio = float(np.median(np.asarray(rows[on][w:])[:, 0]
                                    / np.asarray(rows[off][w:])[:, 0]))
            pa, pb = arms[on].particles, arms[off].particles
            ia, ib = np.argsort(pa.ids), np.argsort(pb.ids)
            apart = float(np.sqrt(np.mean(np.sum((pa.pos[ia] - pb.pos[ib]) ** 2, axis=1))))
            result["pairs"][f"{motion} K={k} B={b}"] = {"ratio_step": ratio, "apart_rms": apart}
            A, B = result["arms"][on], result["arms"][off]
            lines.append(f"| K={k}, B={b} | {motion} | {A['ms_per_step']:.1f} | "
                         f"{B['ms_per_step']:.1f} | {ratio:.3f} | "
                         f"{A['engine_ms'] + A['carry_ms']:.1f} | {B['engine_ms']:.1f} | "
                         f"{A['carries']} | {apart:.2g} |")
    print("\n".join(lines))
    if args.out:
        Path(args.out).write_text(json.dumps(result, indent=1))
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
