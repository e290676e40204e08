"""What a SLOD speed-up is worth: speed and error of every motion mode beside the baselines.

For one scene, every arm (full detail and each SLOD setting) is built from the
same seed and stepped **interleaved in one process**: at each step every arm
takes its step in turn, so machine load hits all arms alike. Reported per arm:

- ``speedup_step``: the steady-state per-step speed-up, median full-detail step
  time over the arm's median step time (the first two steps left out);
- ``speedup_e2e``: end to end, the full-detail run's total time over the arm's
  total time *including its initial clustering* (``sim.slod = params``);
- ``n_bodies``: bodies the engine stepped at the last step.

Errors are measured at the error size (``--n``) against the full-detail arm of
the same run, snapshotted every ``--snapshot-every`` steps, by
:func:`slodpy.baselines.table` with the scene's own metrics (robust density
on several scales, position RMS matched by id, the galaxy's Lagrangian radii,
virial ratio and energy, the plume's profile, the fountain's landing), next
to the baselines computed by the same code: ``frozen``, ``ballistic`` and
the resolution ``floor``. With ``--speed-n`` a second interleaved run at that
size (no metrics) gives the speed-ups at scale.

Run (the tables in ``docs/benchmarks.md`` come from these)::

    python benchmarks/fidelity.py galaxy --n 50000 --steps 100 --speed-n 1000000 \\
        --out benchmarks/results/fidelity_galaxy.json
    python benchmarks/fidelity.py smoke --n 100000 --steps 120 --speed-n 1000000 \\
        --errors-at-speed --out benchmarks/results/fidelity_smoke.json

With ``--errors-at-speed`` the speed run is judged too (errors and baselines at
that size). The JSON carries the commit, date, machine load and thread count; the
markdown table is printed. ``python benchmarks/fidelity.py --headline FILE...``
prints the headline table of ``README.md`` and ``docs/benchmarks.md`` from the
results files.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time

import numpy as np

import slodpy
from slodpy import baselines
from slodpy.slod import SLODParams

INF = float("inf")


def _galaxy(k, b, motion, **kw):
    return SLODParams(k, b, velocity_ratio=0.01, relative_angle=180.0, mass_ratio=INF,
                      motion=motion, **kw)


def _smoke(k, b, motion, **kw):
    return SLODParams(k, b, velocity_ratio=0.3, relative_angle=60.0, rest_speed=0.1,
                      motion=motion, **kw)


def _fountain(k, b, motion, **kw):
    return SLODParams(k, b, velocity_ratio=0.5, relative_angle=30.0, rest_speed=0.05,
                      motion=motion, **kw)


MODES = ("rigid", "drift", "affine")

#: (label, SLODParams) per scene: each motion mode at the same limits, so the modes
#: are compared setting by setting and each mode has a speed-vs-error front.
GRIDS = {
    "galaxy": [(f"{m} K={k} B={b}", _galaxy(k, b, m))
               for k, b in ((128, 0.5), (512, 1.0), (2048, 2.0), (8192, 4.0)) for m in MODES],
    "smoke": [(f"{m} K={k} B={b}", _smoke(k, b, m))
              for k, b in ((64, 0.5), (256, 0.7), (512, 1.0), (2048, 2.0)) for m in MODES],
    "fountain": [(f"{m} K={k} B={b}", _fountain(k, b, m))
                 for k, b in ((16, 0.25), (64, 0.5)) for m in MODES],
}

SCENE_KW = {"smoke": {"prefill": True}, "fountain": {"prefill": True}}


def _build(scene, n, seed):
    return slodpy.scenes.build(scene, n=n, seed=seed, **SCENE_KW.get(scene, {}))


def _snap(sim):
    p = sim.particles
    return {"pos": p.pos.copy(), "vel": p.vel.copy(), "ids": p.ids.copy(),
            "mass": p.mass.copy(), "step": sim.step_count, "time": sim.t}


def _meta(args):
    from slodpy.log import provenance

    p = provenance()
    return {"commit": p["commit"], "date": p["date"], "load_before": p["load"],
            "threads": p["threads"], "omp_num_threads": p["omp_num_threads"],
            "machine": platform.platform(), "slodpy": p["slodpy"],
            "argv": sys.argv[1:], "scene": args.scene}


def interleaved(scene, n, steps, arms, *, seed=0, snapshot_every=0, progress=True):
    """Step full detail and every arm in lockstep; return timings (and snapshots).

    Parameters
    ----------
    scene : str
    n : int
        Particles.
    steps : int
    arms : list of (label, SLODParams)
    seed : int
    snapshot_every : int
        Snapshot every arm every this many steps (0: none).

    Returns
    -------
    dict
        ``label -> {"step_times": [...], "setup": s, "n_bodies": int,
        "snapshots": [...]}``, with ``"full"`` for full detail.
    """
    from tqdm.auto import tqdm

    progress = progress and not os.environ.get("SLODPY_NO_PROGRESS")
    sims = {"full": _build(scene, n, seed)}
    out = {"full": {"setup": 0.0}}
    for label, params in arms:
        sim = _build(scene, n, seed)
        t0 = time.perf_counter()
        sim.slod = params           # the initial clustering: part of the end-to-end time
        out[label] = {"setup": time.perf_counter() - t0}
        sims[label] = sim
    for label in sims:
        out[label].update(step_times=[], snapshots=[_snap(sims[label])] if snapshot_every
                          else [])
    order = list(sims)
    with tqdm(total=steps, disable=not progress, desc=f"{scene} n={n}", unit="step") as bar:
        for i in range(steps):
            # rotate who goes first, so no arm always follows the same neighbour
            for label in order[i % len(order):] + order[: i % len(order)]:
                st = sims[label].step()
                out[label]["step_times"].append(st["wall_time"])
            if snapshot_every and (i + 1) % snapshot_every == 0:
                for label in order:
                    out[label]["snapshots"].append(_snap(sims[label]))
            bar.update(1)
    for label in order:
        out[label]["n_bodies"] = int(sims[label].stats["n_entities"])
        out[label]["n_particles"] = int(sims[label].particles.n)
    return out


def speedups(timed):
    """Per-step (median, first two steps left out) and end-to-end speed-ups against full."""
    full = np.asarray(timed["full"]["step_times"])
    res = {}
    for label, r in timed.items():
        st = np.asarray(r["step_times"])
        res[label] = {
            "ms_per_step": 1e3 * float(np.median(st[2:] if st.size > 4 else st)),
            "setup_s": r["setup"],
            "speedup_step": float(np.median(full[2:]) / np.median(st[2:])) if st.size > 4
            else float(np.median(full) / np.median(st)),
            "speedup_e2e": float(full.sum() / (r["setup"] + st.sum())),
            "n_bodies": r["n_bodies"],
        }
    return res


def _errors(args, timed, arms, n, steps):
    """Every arm and the three baselines against the full-detail arm, by the scene's metrics."""
    snap_steps = [s["step"] for s in timed["full"]["snapshots"]]
    runs = {kind: baselines.run(args.scene, kind, steps, snap_steps, progress=False,
                                n=n, seed=args.seed, **SCENE_KW.get(args.scene, {}))
            for kind in ("frozen", "ballistic", "floor")}
    runs.update({label: timed[label]["snapshots"] for label, _ in arms})
    opts = baselines.metric_options(args.scene, n=n, seed=args.seed,
                                    **SCENE_KW.get(args.scene, {}))
    return baselines.table(timed["full"]["snapshots"], runs, scene=args.scene, options=opts,
                           progress=False)


def galaxy_option_errors(option, values, settings, *, n, steps, seed=0, label, progress=True):
    """The galaxy's affine error against full detail for each value of one scene option.

    Each ``(value, K, B)`` arm runs ``scenes.galaxy(option=value)`` under affine SLOD
    for ``steps`` steps; full detail (the option's value does not enter it) and the
    ballistic baseline run once. Errors by :func:`slodpy.baselines.table` on the
    galaxy's metrics at the last snapshot.

    Parameters
    ----------
    option : str
        Keyword of :func:`slodpy.scenes.galaxy` (e.g. ``"cluster_self_gravity"``).
    values : sequence
        Its values.
    settings : sequence of (int, float)
        ``(max_cluster_size, max_breadth)`` of the affine arms.
    n, steps, seed : int
        Stars, steps and seed.
    label : callable
        ``label(value, K, B) -> str``, each arm's key.
    progress : bool

    Returns
    -------
    arms : dict
        ``label -> {"pos_rms_final", "lagrangian_rel_all", "bodies"}``.
    ballistic : dict
        The ballistic baseline's ``pos_rms_final`` and ``lagrangian_rel_all``.
    """
    from tqdm.auto import tqdm

    def run(kw, params):
        sim = slodpy.scenes.galaxy(n=n, seed=seed, **kw)
        snaps = [_snap(sim)]
        if params is not None:
            sim.slod = params
        for _ in range(steps):
            sim.step()
        snaps.append(_snap(sim))
        return snaps, int(sim.stats["n_entities"]) if params is not None else n

    ref, _ = run({}, None)
    runs = {"ballistic": baselines.run("galaxy", "ballistic", steps, [0, steps],
                                       progress=False, n=n, seed=seed)}
    bodies = {}
    arms = [(v, k, b) for v in values for k, b in settings]
    for v, k, b in tqdm(arms, desc=f"{option} n={n}", unit="run", disable=not progress):
        runs[label(v, k, b)], bodies[label(v, k, b)] = run({option: v},
                                                           _galaxy(k, b, "affine"))
    opts = baselines.metric_options("galaxy", n=n, seed=seed)
    rows = baselines.table(ref, runs, scene="galaxy", options=opts, progress=False)
    keep = ("pos_rms_final", "lagrangian_rel_all")
    out = {lab: dict({c: rows[lab][c] for c in keep}, bodies=bodies[lab]) for lab in bodies}
    return out, {c: rows["ballistic"][c] for c in keep}


#: The headline metric of each scene, and the metric columns the headline table shows.
HEADLINE = {"galaxy": ("pos_rms_final", "lagrangian_rel_all"), "smoke": ("density_l1",),
            "fountain": ("density_l1", "landing_l1")}


def headline(paths):
    """The README's table: per results file, each arm's speed-ups and error beside the
    baselines' errors (frozen, ballistic, floor), read from the JSON only."""
    lines = ["| scene | run | speed-up per step | end to end | bodies | error | frozen | "
             "ballistic | floor |", "|---|---|---|---|---|---|---|---|---|"]
    for path in paths:
        with open(path) as fh:
            res = json.load(fh)
        scene = res["meta"]["scene"]
        speed = res.get("speed_run", res["error_run"])
        err = res["errors"]
        for metric in HEADLINE[scene]:
            base = [err[b].get(metric, float("nan")) for b in ("frozen", "ballistic", "floor")]
            for label, s in speed["arms"].items():
                if label == "full":
                    continue
                e = err[label].get(metric, float("nan"))
                lines.append(
                    f"| {scene} (n={speed['n']:.0e}; error at n={res['error_run']['n']:.0e}) "
                    f"| {label} | {s['speedup_step']:.1f}x | {s['speedup_e2e']:.1f}x "
                    f"| {s['n_bodies']} | {metric} {e:.3g} | "
                    + " | ".join(f"{b:.3g}" for b in base) + " |")
    return "\n".join(lines)


def main(argv=None):
    if argv is None:
        argv = sys.argv[1:]
    if argv and argv[0] == "--headline":
        print(headline(argv[1:]))
        return 0
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scene", choices=sorted(GRIDS))
    ap.add_argument("--n", type=float, default=5e4, help="particles of the error run")
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--snapshot-every", type=int, default=None,
                    help="snapshot interval of the error run (steps / 4 by default)")
    ap.add_argument("--speed-n", type=float, default=None,
                    help="also time the arms interleaved at this size")
    ap.add_argument("--speed-steps", type=int, default=None,
                    help="steps of the speed run (--steps by default)")
    ap.add_argument("--errors-at-speed", action="store_true",
                    help="also measure the errors (and baselines) of the speed run")
    ap.add_argument("--only", nargs="*", default=None,
                    help="labels (or label prefixes) of the arms to run")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=None, help="results JSON")
    args = ap.parse_args(argv)
    arms = GRIDS[args.scene]
    if args.only:
        arms = [(lab, p) for lab, p in arms if any(lab.startswith(o) for o in args.only)]
    n = int(args.n)
    every = args.snapshot_every or max(1, args.steps // 4)
    meta = _meta(args)
    timed = interleaved(args.scene, n, args.steps, arms, seed=args.seed, snapshot_every=every)
    speed = {"n": n, "steps": args.steps, "arms": speedups(timed)}
    rows = _errors(args, timed, arms, n, args.steps)
    for r in timed.values():
        r.pop("snapshots", None)
    result = {"meta": meta, "error_run": speed,
              "settings": {label: {k: v for k, v in vars(p).items()} for label, p in arms},
              "errors": rows}
    if args.speed_n:
        ns = int(args.speed_n)
        steps2 = args.speed_steps or args.steps
        every2 = max(1, steps2 // 4) if args.errors_at_speed else 0
        t2 = interleaved(args.scene, ns, steps2, arms, seed=args.seed, snapshot_every=every2)
        result["speed_run"] = {"n": ns, "steps": steps2, "arms": speedups(t2)}
        if args.errors_at_speed:
            result["speed_errors"] = _errors(args, t2, arms, ns, steps2)
        del t2
    meta["load_after"] = list(os.getloadavg())
    print(format_markdown(result))
    if "speed_errors" in result:
        print(format_markdown(dict(result, errors=result["speed_errors"],
                                   error_run=result["speed_run"])))
    if args.out:
        with open(args.out, "w") as fh:
            json.dump(result, fh, indent=1, default=float)
        print(f"written to {args.out}")
    return 0


COLUMNS = {
    "galaxy": ("pos_rms", "lagrangian_rel", "lagrangian_rel_all", "virial_rel", "energy_rel",
               "density_l1"),
    "smoke": ("density_l1", "density_l1_b8", "density_l1_b16", "density_l1_b32",
              "plume_height_rel", "plume_width_rel", "pos_rms"),
    "fountain": ("density_l1", "landing_l1", "landing_wasserstein", "pos_rms"),
}


def format_markdown(result):
    """The result as a markdown table: baselines first, then every arm with its speed-ups."""
    scene = result["meta"]["scene"]
    cols = [c for c in COLUMNS[scene] if c in next(iter(result["errors"].values()))]
    speed = result.get("speed_run", result["error_run"])
    e_arms = result["error_run"]["arms"]
    head = ["run", f"x/step (n={speed['n']:.0e})", "x end-to-end", "bodies",
            f"x/step (n={result['error_run']['n']:.0e})"] + cols
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]

    def fmt(v):
        if v is None or (isinstance(v, float) and np.isnan(v)):
            return "n/a"
        return f"{v:.3g}"

    for label, row in result["errors"].items():
        if label in speed["arms"]:
            s = speed["arms"][label]
            lead = [label, f"{s['speedup_step']:.2f}", f"{s['speedup_e2e']:.2f}",
                    str(s["n_bodies"]), f"{e_arms[label]['speedup_step']:.2f}"]
        else:
            lead = [f"*{label}*", "", "", "", ""]
        lines.append("| " + " | ".join(lead + [fmt(row.get(c)) for c in cols]) + " |")
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
