"""SLOD against full detail on the built-in scenes: speed, the error it costs, bookkeeping.

Run (single-threaded, so that both runs see the same machine on shared cores)::

    OMP_NUM_THREADS=1 python benchmarks/slod_speed_error.py \
        --out benchmarks/results/slod_speed_error.json

For each scene and size the same scene is built twice (same seed); one runs
at full detail, the other under SLOD; both take the same steps. Reported:

* ms per step (median over the steps) and the speed-up;
* the error: RMS over the particles alive in both runs of the distance
  between their positions, in metres and relative to the RMS spread of the
  full-detail cloud about its centre of mass;
* the SLOD bookkeeping (CoM reduce + scatter + maintenance) against the
  memory floor (``np.copyto`` of pos and vel);
* the incremental maintenance against the same subdivision rebuilt from
  scratch and a ``scipy.spatial.cKDTree`` friends-of-friends regrouping at
  linking length ``max_breadth`` (skipped when it would hold more than
  ``--fof-max-pairs`` pairs), with the fraction of clusters that left their
  cell each step.

``variant = steady`` removes the emitter and makes every particle immortal
(only the dynamics are compared); ``scene`` runs the scene as built, with
emission and deaths. The galaxy is ``slodpy.scenes.galaxy`` (a Plummer
sphere under slodpy's Barnes-Hut gravity).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

import slodpy
from slodpy.slod import ClusterIndex, SLODParams

#: SLOD parameters per scene (chosen for ~1e2 particles per cluster where the flow allows).
#: The paper's rigid update: this measures the bookkeeping floor of the index; the motion
#: modes are timed against full detail, with their error, by fidelity.py.
PARAMS = {
    "fountain": SLODParams(64, 0.25, velocity_ratio=0.5, relative_angle=30.0, rest_speed=0.05,
                           motion="rigid"),
    "smoke": SLODParams(128, 0.6, velocity_ratio=0.3, relative_angle=60.0, rest_speed=0.1,
                        motion="rigid"),
    # the stars' velocities are too dispersed for the velocity tests (clusters are then
    # held together by gravity, not by shared motion)
    "galaxy": SLODParams(512, 1.0, velocity_ratio=0.01, relative_angle=180.0,
                         mass_ratio=float("inf"), motion="rigid"),
}


def _build(name, n, seed, variant):
    if name == "galaxy":
        return slodpy.scenes.build(name, n=n, seed=seed)
    kw = {"n": n, "seed": seed}
    if name in ("fountain", "smoke"):
        kw["prefill"] = True
    sim = slodpy.scenes.build(name, **kw)
    if variant == "steady":
        sim.emitters.clear()
        sim.particles.set_lifetime(np.inf)
    return sim


def _timed(f, reps=1):
    best = np.inf
    out = None
    for _ in range(reps):
        t = time.perf_counter()
        out = f()
        best = min(best, time.perf_counter() - t)
    return best, out


def fof_groups(pos, linking_length):
    """Friends-of-friends groups via cKDTree pairs and connected components."""
    pairs = cKDTree(pos).query_pairs(linking_length, output_type="ndarray")
    n = pos.shape[0]
    g = coo_matrix((np.ones(len(pairs), dtype=np.int8), (pairs[:, 0], pairs[:, 1])),
                   shape=(n, n))
    return connected_components(g, directed=False)[0]


def _fof_pairs_estimate(pos, r, rng):
    tree = cKDTree(pos)
    sample = pos[rng.choice(len(pos), size=min(2000, len(pos)), replace=False)]
    k = tree.query_ball_point(sample, r, return_length=True)
    return 0.5 * len(pos) * float(np.mean(k - 1))


def run_case(name, n, steps, variant, seed=0, fof_max_pairs=3e7):
    params = PARAMS[name]
    full = _build(name, n, seed, variant)
    slod = _build(name, n, seed, variant)
    t_init, _ = _timed(lambda: setattr(slod, "slod", params))
    full.step()
    slod.step()
    wf, ws, timings, moved, clusters = [], [], [], [], []
    for _ in range(steps):
        wf.append(full.step()["wall_time"])
        s = slod.step()
        ws.append(s["wall_time"])
        timings.append(dict(slod._slod.timings))
        moved.append(s["n_moves"] / max(1, s["n_entities"]))
        clusters.append(s["n_entities"])
    pf, ps = full.particles, slod.particles
    _, ia, ib = np.intersect1d(pf.ids, ps.ids, return_indices=True)
    err = float(np.sqrt(np.mean(np.sum((pf.pos[ia] - ps.pos[ib]) ** 2, axis=1))))
    spread = float(np.sqrt(np.mean(np.sum((pf.pos - pf.pos.mean(0)) ** 2, axis=1))))
    med = {k: float(np.median([t[k] for t in timings])) for k in timings[0]}
    a, b = np.empty_like(ps.pos), np.empty_like(ps.vel)
    t_floor, _ = _timed(lambda: (np.copyto(a, ps.pos), np.copyto(b, ps.vel)), reps=5)
    t_rebuild, rebuilt = _timed(lambda: ClusterIndex.build(params, ps.pos, ps.vel, ps.mass))
    est = _fof_pairs_estimate(ps.pos, params.max_breadth, np.random.default_rng(seed))
    t_fof = None
    if est <= fof_max_pairs:
        t_fof, _ = _timed(lambda: fof_groups(ps.pos, params.max_breadth))
    book = med["reduce"] + med["scatter"] + med["maintain"]
    return {
        "scene": name, "n": int(n), "variant": variant, "steps": steps,
        "params": {k: getattr(params, k) for k in params.__dataclass_fields__},
        "n_particles": int(ps.n), "n_clusters": int(np.median(clusters)),
        "full_ms": 1e3 * float(np.median(wf)), "slod_ms": 1e3 * float(np.median(ws)),
        "speedup": float(np.median(wf) / np.median(ws)),
        "pos_rms_error_m": err, "pos_rms_error_rel": err / spread if spread else 0.0,
        "phases_ms": {k: 1e3 * v for k, v in med.items()},
        "bookkeeping_ms": 1e3 * book, "floor_ms": 1e3 * t_floor,
        "bookkeeping_over_floor": book / t_floor,
        "moved_fraction": float(np.median(moved)),
        "maintain_ms": 1e3 * med["maintain"], "rebuild_ms": 1e3 * t_rebuild,
        "rebuild_clusters": int(rebuilt.n_clusters),
        "fof_ms": None if t_fof is None else 1e3 * t_fof, "fof_pairs_estimate": est,
        "maintain_over_rebuild": med["maintain"] / t_rebuild,
        "initial_clustering_ms": 1e3 * t_init,
    }


def markdown(rows):
    out = ["| scene | n | variant | clusters | full ms/step | SLOD ms/step | speed-up "
           "| pos RMS error (m) | relative |",
           "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        out.append(f"| {r['scene']} | {r['n']:.0e} | {r['variant']} | {r['n_clusters']} "
                   f"| {r['full_ms']:.1f} | {r['slod_ms']:.1f} | {r['speedup']:.1f}x "
                   f"| {r['pos_rms_error_m']:.3g} | {r['pos_rms_error_rel']:.2%} |")
    out += ["", "| scene | n | variant | reduce | scatter | maintain | bookkeeping ms "
            "| floor ms | ratio |", "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        ph = r["phases_ms"]
        out.append(f"| {r['scene']} | {r['n']:.0e} | {r['variant']} | {ph['reduce']:.2f} "
                   f"| {ph['scatter']:.2f} | {ph['maintain']:.2f} | {r['bookkeeping_ms']:.2f} "
                   f"| {r['floor_ms']:.2f} | {r['bookkeeping_over_floor']:.1f}x |")
    out += ["", "| scene | n | variant | clusters | moved/step | maintain ms | rebuild ms "
            "| FoF ms | maintain / rebuild |", "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        fof = "n/a" if r["fof_ms"] is None else f"{r['fof_ms']:.0f}"
        if r["fof_ms"] is None:
            fof += f" ({r['fof_pairs_estimate']:.1e} pairs)"
        out.append(f"| {r['scene']} | {r['n']:.0e} | {r['variant']} | {r['n_clusters']} "
                   f"| {r['moved_fraction']:.2%} | {r['maintain_ms']:.2f} "
                   f"| {r['rebuild_ms']:.0f} | {fof} | {r['maintain_over_rebuild']:.4f} |")
    return "\n".join(out)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", nargs="+", default=["fountain", "smoke", "galaxy"])
    ap.add_argument("--sizes", nargs="+", type=float, default=[1e5, 1e6])
    ap.add_argument("--variants", nargs="+", default=["steady", "scene"])
    ap.add_argument("--steps", type=int, default=8)
    ap.add_argument("--fof-max-pairs", type=float, default=3e7)
    ap.add_argument("--out", default=None, help="write the records as JSON here")
    args = ap.parse_args(argv)
    rows, skipped = [], []
    for name in args.scenes:
        for n in args.sizes:
            for variant in args.variants:
                if name == "galaxy" and variant == "scene":
                    continue  # no emitter: the two variants are the same
                try:
                    rows.append(run_case(name, int(n), args.steps, variant,
                                         fof_max_pairs=args.fof_max_pairs))
                except ValueError as exc:
                    skipped.append(f"{name} n={n:.0e}: {exc}")
                    break
                print(markdown(rows[-1:]).splitlines()[2], flush=True)
    print()
    print(markdown(rows))
    for s in skipped:
        print("skipped:", s)
    if args.out:
        with open(args.out, "w") as fh:
            json.dump({"rows": rows, "skipped": skipped}, fh, indent=1)


if __name__ == "__main__":
    main()
