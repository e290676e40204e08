"""Speed against error: the settings that make each scene 5x, 10x and 30x faster, and their cost.

For each scene and size, the scene is built from one seed (steady-state
``prefill`` where the scene has it) and run at full detail, then once per
setting of a grid under SLOD (plain :class:`slodpy.SLODParams`, the same
particles, the same emissions). Each run takes ``--steps`` steps; the speed-up
is the ratio of median step times (first two steps left out: the SLOD run
builds its clusters there). Errors are measured on the final state against
the full-detail run, particles matched by id (:mod:`slodpy.metrics`):

- ``pos_rms`` / ``pos_max``: per-particle position error (m, or N-body length);
- ``density_l1``: normalised L1 distance of the density histograms (0..2);
- ``com_err``: error of the system's centre of mass.

Run::

    python benchmarks/speed_error.py --scenes smoke galaxy --sizes 1e5 1e6 \
        --out benchmarks/results/speed_error_smoke_galaxy.json

and the markdown tables are printed (``docs/benchmarks.md`` holds them).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

import slodpy
from slodpy import metrics
from slodpy.slod import SLODParams

INF = float("inf")

#: The grid of settings per scene (background limits; no regions, to measure clustering alone).
GRIDS = {
    "fountain": [SLODParams(k, b, velocity_ratio=r, relative_angle=a, rest_speed=0.05)
                 for k, b, r, a in ((8, 0.1, 0.95, 3.0), (16, 0.25, 0.9, 5.0),
                                    (16, 0.25, 0.5, 30.0), (64, 0.25, 0.5, 30.0),
                                    (256, 0.5, 0.5, 30.0))],
    "smoke": [SLODParams(k, b, velocity_ratio=r, relative_angle=a, rest_speed=0.1)
              for k, b, r, a in ((8, 0.2, 0.8, 15.0), (32, 0.4, 0.8, 15.0),
                                 (32, 0.4, 0.3, 60.0), (128, 0.6, 0.3, 60.0),
                                 (512, 1.0, 0.3, 60.0))],
    "galaxy": [SLODParams(k, b, velocity_ratio=0.01, relative_angle=180.0, mass_ratio=INF)
               for k, b in ((16, 0.1), (64, 0.25), (128, 0.5), (512, 1.0), (1024, 1.5))],
}

STEPS = {"fountain": 60, "smoke": 60, "galaxy": 12}


def _build(scene, n, seed):
    kw = {"n": n, "seed": seed}
    if scene in ("fountain", "smoke"):
        kw["prefill"] = True
    return slodpy.scenes.build(scene, **kw)


def _run(sim, steps):
    times = []
    for _ in range(steps):
        t0 = time.perf_counter()
        sim.step()
        times.append(time.perf_counter() - t0)
    p = sim.particles
    snap = {"pos": p.pos.copy(), "ids": p.ids.copy(), "mass": p.mass.copy(), "step": steps}
    return np.array(times), snap, sim.stats


def run_scene(scene, n, steps, seed=0):
    """Full detail and every grid setting; return a list of row dicts."""
    full = _build(scene, n, seed)
    t_full, ref, _ = _run(full, steps)
    ft = float(np.median(t_full[2:]))
    rows = [{"scene": scene, "n": n, "steps": steps, "setting": "full detail",
             "ms_per_step": 1e3 * ft, "speedup": 1.0, "bodies": n, "pos_rms": 0.0,
             "pos_max": 0.0, "density_l1": 0.0, "com_err": 0.0}]
    for params in GRIDS[scene]:
        sim = _build(scene, n, seed)
        sim.slod = params
        t, snap, stats = _run(sim, steps)
        pe = metrics.position_error(ref, snap)
        com = metrics.com_trajectory_error(ref, snap)
        rows.append({
            "scene": scene, "n": n, "steps": steps,
            "setting": (f"K={params.max_cluster_size}, B={params.max_breadth:g}, "
                        f"r={params.velocity_ratio:g}, a={params.relative_angle:g}"),
            "ms_per_step": 1e3 * float(np.median(t[2:])),
            "speedup": ft / float(np.median(t[2:])), "bodies": int(stats["n_entities"]),
            "pos_rms": float(pe["rms"]), "pos_max": float(pe["max"]),
            "density_l1": float(metrics.density_distance(ref, snap)["final"]),
            "com_err": float(com["max"]),
        })
        print(_row_md(rows[-1]), flush=True)
    return rows


def _row_md(r):
    return (f"| {r['scene']} | {r['n']:.0e} | {r['setting']} | {r['bodies']} | "
            f"{r['ms_per_step']:.1f} | {r['speedup']:.1f}x | {r['pos_rms']:.3g} | "
            f"{r['pos_max']:.3g} | {r['density_l1']:.3f} | {r['com_err']:.2g} |")


HEADER = ("| scene | N | setting | bodies | ms/step | speed-up | pos RMS | pos max | "
          "density L1 | CoM error |\n|---|---|---|---|---|---|---|---|---|---|")


def headline(rows, targets=(5, 10, 30)):
    """For each scene and N: the most accurate setting reaching each speed-up target."""
    out = ["| scene | N | target | setting | speed-up | pos RMS | density L1 |",
           "|---|---|---|---|---|---|---|"]
    keys = sorted({(r["scene"], r["n"]) for r in rows})
    for scene, n in keys:
        cands = [r for r in rows if r["scene"] == scene and r["n"] == n
                 and r["setting"] != "full detail"]
        for target in targets:
            ok = [r for r in cands if r["speedup"] >= target]
            if ok:
                best = min(ok, key=lambda r: r["pos_rms"])
                out.append(f"| {scene} | {n:.0e} | {target}x | {best['setting']} | "
                           f"{best['speedup']:.1f}x | {best['pos_rms']:.3g} | "
                           f"{best['density_l1']:.3f} |")
            else:
                top = max(cands, key=lambda r: r["speedup"])
                out.append(f"| {scene} | {n:.0e} | {target}x | not reached (best "
                           f"{top['setting']}: {top['speedup']:.1f}x) | - | - | - |")
    return "\n".join(out)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", nargs="+", default=["fountain", "smoke", "galaxy"])
    ap.add_argument("--sizes", nargs="+", type=float, default=[1e5, 1e6])
    ap.add_argument("--steps", type=int, default=None, help="steps per run (scene default)")
    ap.add_argument("--out", default=None, help="write the rows as JSON here")
    args = ap.parse_args(argv)
    rows = []
    print(HEADER)
    for scene in args.scenes:
        for n in args.sizes:
            rows += run_scene(scene, int(n), args.steps or STEPS[scene])
    print()
    print(HEADER)
    print("\n".join(_row_md(r) for r in rows))
    print()
    print(headline(rows))
    if args.out:
        with open(args.out, "w") as fh:
            json.dump({"rows": rows}, fh, indent=1)


if __name__ == "__main__":
    main()
