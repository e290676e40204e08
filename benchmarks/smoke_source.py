"""The smoke's source region: full detail (the paper) against small clusters, under ``--slod``.

Four arms from one seed, stepped **interleaved** in one process (the first arm
rotates each step): full detail, the scene's regions with the source at full
detail (``scene_regions("smoke", controlled=True)``, what a frame-rate
controller starts from), the source at K=64, B=0.4, and the scene's static
regions, with no source region (the background's K=512, B=1 everywhere:
what ``--slod`` runs).
Reported per size: the median step over the second half, its ratio to full
detail, the bodies stepped, and the density L1 against full detail at the
last step (robust extent, 8/16/32 bins) beside the
baselines of :mod:`slodpy.baselines` (frozen, ballistic, the floor of another
emitter seed).

Run::

    python benchmarks/smoke_source.py --n 1e5 1e6 --steps 120 \\
        --out benchmarks/results/smoke_source.json
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys

import numpy as np

from slodpy import baselines, metrics, scenes
from slodpy.log import provenance


def measure(n, steps, progress):
    from tqdm.auto import tqdm

    arms = {}
    for arm in ("full", "source full detail", "source K=64", "no source region"):
        sim = scenes.build("smoke", n=n, seed=0, prefill=True)
        if arm != "full":
            rs = scenes.scene_regions("smoke", sim.meta, controlled=arm != "no source region")
            if arm == "source K=64":
                rs.set_params("source", dataclasses.replace(rs.background,
                                                            max_cluster_size=64,
                                                            max_breadth=0.4))
            sim.slod = rs
        arms[arm] = sim
    times = {a: [] for a in arms}
    order = list(arms)
    for i in tqdm(range(steps), desc=f"smoke n={n:.0e}", disable=not progress):
        for a in order[i % len(order):] + order[: i % len(order)]:
            times[a].append(arms[a].step()["wall_time"])
    half = steps // 2
    full_ms = 1e3 * float(np.median(times["full"][half:]))
    ref = arms["full"].particles
    rows = {}
    for a, sim in arms.items():
        ms = 1e3 * float(np.median(times[a][half:]))
        l1 = metrics.density_l1(ref.pos, sim.particles.pos)
        rows[a] = {"ms": ms, "ratio": ms / full_ms, "bodies": int(sim.stats["n_entities"]),
                   "density_l1": float(l1["mean"]),
                   "density_l1_per_scale": [float(x) for x in l1["per_scale"]]}
    # the baselines of slodpy.baselines, same scene and seed: frozen, ballistic, and
    # the resolution floor (another emitter seed)
    for kind in ("frozen", "ballistic", "floor"):
        snap = baselines.run("smoke", kind, steps, [steps], progress=False, n=n, seed=0,
                             prefill=True)[-1]
        l1 = metrics.density_l1(ref.pos, snap["pos"])
        rows[kind] = {"density_l1": float(l1["mean"]),
                      "density_l1_per_scale": [float(x) for x in l1["per_scale"]]}
    return {"n": n, "steps": steps, "arms": rows}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=float, nargs="+", default=[1e5])
    ap.add_argument("--steps", type=int, default=120)
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    progress = not os.environ.get("SLODPY_NO_PROGRESS")
    out = {"provenance": provenance(),
           "command": "python benchmarks/smoke_source.py " + " ".join(
               argv if argv is not None else sys.argv[1:]), "sizes": []}
    for n in args.n:
        res = measure(int(n), args.steps, progress)
        out["sizes"].append(res)
        for a, r in res["arms"].items():
            speed = f"{r['ms']:8.2f} ms {r['ratio']:5.2f}x {r['bodies']:8d} bodies  " \
                if "ms" in r else " " * 38
            print(f"n={int(n):>8} {a:20s} {speed}density L1 {r['density_l1']:.3f}")
        if args.out:  # after every size: a run cut short keeps the sizes before
            with open(args.out, "w") as fh:
                json.dump(out, fh, indent=1)
                fh.write("\n")
    return out


if __name__ == "__main__":
    main()
