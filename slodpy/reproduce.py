"""``slodpy reproduce``: run every scene the paper's figures need, then draw and report.

Everything is measured on the machine it runs on: logs first, then figures
drawn from those logs only, then a ``report.md`` that embeds the figures with
the numbers read back from the logs.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import time

import numpy as np

from slodpy import _validate as V
from slodpy.log import provenance, record_run

__all__ = ["reproduce", "SIZES"]

#: Problem sizes of the default and of the ``--quick`` (CI) runs.
SIZES = {
    "default": {"fountain_rate": 6_000, "fountain_steps": 420, "streams_n": 6_000,
                "streams_steps": 360, "smoke_n": 200_000, "smoke_steps": 300,
                "galaxy_n": 200_000, "galaxy_steps": 12, "galaxy_ctrl_steps": 400, "maint_n": 3_000,
                "sweep_n": 100_000, "sweep_steps": 90, "nbody_n": 20_000,
                "nbody_scaling": (1_000, 10_000, 100_000)},
    "quick": {"fountain_rate": 600, "fountain_steps": 90, "streams_n": 1_500,
              "streams_steps": 90, "smoke_n": 3_000, "smoke_steps": 40,
              "galaxy_n": 4_000, "galaxy_steps": 4, "galaxy_ctrl_steps": 30, "maint_n": 600,
              "sweep_n": 2_000, "sweep_steps": 40, "nbody_n": 2_000,
              "nbody_scaling": (500, 2_000, 8_000)},
}


def _record(sim, path, label, steps, snapshot_every, progress):
    return record_run(sim, path, steps, label=label, snapshot_every=snapshot_every,
                      progress=progress)


def _ft(stats, skip=0):
    w = np.array([s["wall_time"] for s in stats[skip:]])
    return float(np.median(w)), float(np.percentile(w, 95))


def _fountain(out, sz, progress, notes):
    """Growing fountain: full detail, fixed SLOD, SLOD + controller."""
    from slodpy import scenes
    from slodpy.slod import response_metrics

    steps = sz["fountain_steps"]
    kw = {"n": 4 * sz["fountain_rate"], "lifetime": np.inf, "seed": 0}
    paths = {}
    full = scenes.build("fountain", **kw)
    paths["full"] = os.path.join(out, "fountain_full.h5")
    st_full = _record(full, paths["full"], "full detail", steps, max(steps // 6, 1), progress)
    fixed = scenes.configure_slod(scenes.build("fountain", **kw), enabled=True)
    paths["fixed"] = os.path.join(out, "fountain_slod.h5")
    st_fixed = _record(fixed, paths["fixed"], "SLOD fixed", steps, max(steps // 6, 1), progress)
    # the budget: what full detail cost a third of the way through (it keeps slowing down)
    w_full = np.array([s["wall_time"] for s in st_full])
    third = max(len(w_full) // 3, 1)
    target_ft = float(np.median(w_full[max(third - 10, 0): third + 10]))
    ctrl = scenes.configure_slod(scenes.build("fountain", **kw), enabled=True,
                                 target_fps=1.0 / target_ft)
    paths["ctrl"] = os.path.join(out, "fountain_controller.h5")
    st_ctrl = _record(ctrl, paths["ctrl"], "SLOD + controller", steps, max(steps // 6, 1),
                      progress)
    w_ctrl = np.array([s["wall_time"] for s in st_ctrl])
    late = w_ctrl[third:]
    resp = response_metrics(w_ctrl, target_ft, tol=0.1, window=10)
    notes["fountain"] = {
        "ctrl_settling_step": resp["settling_step"], "ctrl_overshoot": resp["overshoot"],
        "steps": steps, "final_particles": st_full[-1]["n_particles"],
        "full_last_ms": 1e3 * float(np.median(w_full[-20:])),
        "fixed_last_ms": 1e3 * float(np.median([s["wall_time"] for s in st_fixed[-20:]])),
        "ctrl_target_ms": 1e3 * target_ft,
        "ctrl_median_ratio": float(np.median(late) / target_ft),
        "ctrl_p95_ratio": float(np.percentile(late, 95) / target_ft),
        "ctrl_last_entities": st_ctrl[-1]["n_entities"],
    }
    return list(paths.values())


def _cone_errors(full_pos, full_ids, run_pos, run_ids):
    """Per cone side (x < 0: the fine cone, x > 0: the coarse one): landing W1 and RMS error."""
    from scipy.stats import wasserstein_distance

    _, ia, ib = np.intersect1d(full_ids, run_ids, return_indices=True)
    a_all, b_all = full_pos[ia], run_pos[ib]
    out = {}
    for side, sel in (("fine", a_all[:, 0] < 0), ("coarse", a_all[:, 0] > 0)):
        a, b = a_all[sel], b_all[sel]
        landed_a = full_pos[(full_pos[:, 0] < 0) == (side == "fine")]
        landed_b = run_pos[(run_pos[:, 0] < 0) == (side == "fine")]
        landed_a = landed_a[landed_a[:, 2] < 0.05]
        landed_b = landed_b[landed_b[:, 2] < 0.05]
        out[side] = {
            "pos_rms": float(np.sqrt(np.mean(np.sum((a - b) ** 2, axis=1)))) if len(a) else np.nan,
            "landing_w1_x": float(wasserstein_distance(landed_a[:, 0], landed_b[:, 0]))
            if len(landed_a) and len(landed_b) else np.nan,
            "landing_w1_y": float(wasserstein_distance(landed_a[:, 1], landed_b[:, 1]))
            if len(landed_a) and len(landed_b) else np.nan,
        }
    return out


def _streams(out, sz, progress, notes):
    """Two streams on two cones, at full detail and with a fine and a coarse cone region."""
    from slodpy import scenes

    steps = sz["streams_steps"]
    full = scenes.build("streams", n=sz["streams_n"], seed=0)
    path_full = os.path.join(out, "streams_full.h5")
    _record(full, path_full, "full detail", steps, max(steps // 3, 1), progress)
    sim = scenes.configure_slod(scenes.build("streams", n=sz["streams_n"], seed=0),
                                enabled=True)
    path = os.path.join(out, "streams_slod.h5")
    st = _record(sim, path, "SLOD fixed", steps, max(steps // 3, 1), progress)
    notes["streams"] = {"steps": steps, "particles": st[-1]["n_particles"],
                        "entities": st[-1]["n_entities"],
                        **_cone_errors(full.particles.pos, full.particles.ids,
                                       sim.particles.pos, sim.particles.ids)}
    return [path_full, path]


def _smoke(out, sz, progress, notes):
    """Smoke at full detail, and with the controller at 1/5 of full detail's frame time."""
    from slodpy import scenes
    from slodpy.slod import response_metrics

    steps = sz["smoke_steps"]
    kw = {"n": sz["smoke_n"], "seed": 0, "prefill": True}
    full = scenes.build("smoke", **kw)
    p_full = os.path.join(out, "smoke_full.h5")
    st_full = _record(full, p_full, "full detail", steps, max(steps // 3, 1), progress)
    ft_full, _ = _ft(st_full, skip=3)
    target = ft_full / 5.0
    ctrl = scenes.configure_slod(scenes.build("smoke", **kw), enabled=True,
                                 target_fps=1.0 / target)
    p_ctrl = os.path.join(out, "smoke_controller.h5")
    st_ctrl = _record(ctrl, p_ctrl, "SLOD + controller", steps, max(steps // 3, 1), progress)
    w_all = np.array([s["wall_time"] for s in st_ctrl])
    w = w_all[steps // 3:]
    resp = response_metrics(w_all, target, tol=0.1, window=10)
    notes["smoke"] = {
        "ctrl_settling_step": resp["settling_step"], "ctrl_overshoot": resp["overshoot"],
        "steps": steps, "full_ms": 1e3 * ft_full, "target_ms": 1e3 * target,
        "ctrl_median_ratio": float(np.median(w) / target),
        "ctrl_p95_ratio": float(np.percentile(w, 95) / target),
        "ctrl_entities": st_ctrl[-1]["n_entities"],
        "particles": st_ctrl[-1]["n_particles"]}
    return [p_full, p_ctrl]


def _galaxy(out, sz, progress, notes):
    """Galaxy at full detail, with fixed SLOD, and with the controller at 1/10 of full detail."""
    from slodpy import scenes
    from slodpy.slod import response_metrics

    steps = sz["galaxy_steps"]
    kw = {"n": sz["galaxy_n"], "seed": 0}
    p_full = os.path.join(out, "galaxy_full.h5")
    st_full = _record(scenes.build("galaxy", **kw), p_full, "full detail", steps, steps,
                      progress)
    p_slod = os.path.join(out, "galaxy_slod.h5")
    sim = scenes.configure_slod(scenes.build("galaxy", **kw), enabled=True)
    st_slod = _record(sim, p_slod, "SLOD fixed", steps, steps, progress)
    full_ft = _ft(st_full, 1)[0]
    target = full_ft / 10.0
    ctrl_steps = sz["galaxy_ctrl_steps"]
    p_ctrl = os.path.join(out, "galaxy_controller.h5")
    sim = scenes.configure_slod(scenes.build("galaxy", **kw), enabled=True,
                                target_fps=1.0 / target)
    st_ctrl = _record(sim, p_ctrl, "SLOD + controller", ctrl_steps, ctrl_steps, progress)
    w_all = np.array([s["wall_time"] for s in st_ctrl])
    resp = response_metrics(w_all, target, tol=0.1, window=10)
    settled = resp["settling_step"]
    w = w_all[ctrl_steps // 2:]  # the second half: the controller has had time to act
    notes["galaxy"] = {"steps": steps, "n": kw["n"], "full_ms": 1e3 * full_ft,
                       "slod_ms": 1e3 * _ft(st_slod, 1)[0],
                       "clusters": st_slod[-1]["n_entities"], "ctrl_target_ms": 1e3 * target,
                       "ctrl_steps": ctrl_steps, "ctrl_settling_step": settled,
                       "ctrl_overshoot": resp["overshoot"],
                       "ctrl_median_ratio": float(np.median(w) / target),
                       "ctrl_p95_ratio": float(np.percentile(w, 95) / target),
                       "ctrl_clusters": st_ctrl[-1]["n_entities"]}
    return [p_full, p_slod, p_ctrl]


def _maintenance(out, sz, progress, notes):
    """Max cluster size 4, switched to 2 mid-run: snapshots every step around the switch."""
    import slodpy
    from slodpy.log import Recorder

    rng = np.random.default_rng(5)
    n = sz["maint_n"]
    pos = rng.uniform(0, 2, size=(n, 2))
    vel = np.tile([0.6, 0.1], (n, 1)) + rng.normal(scale=0.02, size=(n, 2))
    params = slodpy.SLODParams(4, 0.25, velocity_ratio=0.5, relative_angle=30.0)
    sim = slodpy.Simulation(slodpy.ParticleSet(pos, vel), dt=0.02, slod=params)
    sim.meta = {"scene": "maintenance", "seed": 5, "n": n}
    path = os.path.join(out, "maintenance.h5")
    with Recorder(path, scene="maintenance", params={"label": "SLOD 4 -> 2"}, seed=5,
                  snapshot_every=1) as rec:
        sim.add_hook(rec)
        sim.run(4, progress=False)
        sim.slod = dataclasses.replace(params, max_cluster_size=2)
        stats = sim.run(4, progress=False)
    notes["maintenance"] = {"splits": int(sum(s.get("n_splits", 0) for s in stats)),
                            "clusters_after": stats[-1]["n_entities"]}
    return [path]


def _sweep(out, sz, progress, notes):
    from slodpy.sweep import SerialExecutor, sweep

    # every motion mode at the same limits, beside the frozen, ballistic and floor baselines
    grid = {"max_cluster_size": [4, 16, 64], "max_breadth": [0.5],
            "motion": ["rigid", "drift", "affine"]}
    res = sweep("smoke", grid, steps=sz["sweep_steps"], n=sz["sweep_n"], seed=0,
                executor=SerialExecutor(), out=os.path.join(out, "sweep_smoke.h5"),
                progress=progress)
    notes["sweep"] = res.to_markdown()
    return [os.path.join(out, "sweep_smoke.h5")]


def _nbody(out, sz, progress, notes):
    from slodpy import nbody

    n = sz["nbody_n"]
    pos, _, mass = nbody.plummer_sphere(n, seed=1)
    exact = nbody.accelerations(pos, mass, method="direct")
    norm = np.linalg.norm(exact, axis=1)
    err = []
    for quad in (False, True):
        for theta in (0.3, 0.5, 0.7, 1.0):
            acc = nbody.accelerations(pos, mass, method="barnes-hut", theta=theta,
                                      quadrupole=quad)
            rel = np.linalg.norm(acc - exact, axis=1) / norm
            err.append({"code": "slodpy", "N": n, "theta": theta, "quadrupole": quad,
                        "median": float(np.median(rel)), "p99": float(np.percentile(rel, 99))})
    scaling = []
    for m in sz["nbody_scaling"]:
        p, _, w = nbody.plummer_sphere(m, seed=2)
        for method in ("barnes-hut", "direct"):
            if method == "direct" and m > 20_000:
                continue
            t0 = time.perf_counter()
            nbody.accelerations(p, w, method=method, theta=0.7)
            scaling.append({"code": f"slodpy {method}", "N": m,
                            "time_s": time.perf_counter() - t0})
    path = os.path.join(out, "nbody_accuracy.json")
    with open(path, "w") as fh:
        json.dump({"meta": provenance(), "error_vs_theta": err, "scaling": scaling}, fh,
                  indent=1)
    notes["nbody"] = {"err": err, "scaling": scaling}
    return [path]


def _culling(out, sz, progress, notes):
    from slodpy.culling.report import stage

    return stage(out, sz is SIZES["quick"], notes)


def reproduce(out="slodpy-reproduce", *, quick=False, progress=None) -> dict:
    """Run every scene, write the logs, draw all figures and write ``report.md``.

    Parameters
    ----------
    out : str
        Output folder (created): logs, ``figures/``, ``report.md``.
    quick : bool
        Small sizes (about a minute on 2 cores) for CI.
    progress : bool, optional
        A progress bar over the stages (and each run's own).

    Returns
    -------
    dict
        The numbers the report quotes, by stage.
    """
    from tqdm.auto import tqdm

    from slodpy import figures

    if not V.show_progress(True):  # SLODPY_NO_PROGRESS
        progress = False
    sz = SIZES["quick" if quick else "default"]
    os.makedirs(out, exist_ok=True)
    notes: dict = {}
    stages = [("fountain", _fountain), ("streams", _streams), ("smoke", _smoke),
              ("galaxy", _galaxy), ("maintenance", _maintenance), ("sweep", _sweep),
              ("n-body", _nbody), ("culling", _culling)]
    files = []
    t0 = time.perf_counter()
    inner = False  # one bar over the stages; the runs inside stay quiet
    with tqdm(stages, desc="reproduce", unit="stage", disable=progress is False) as bar:
        for name, fn in bar:
            bar.set_postfix_str(name)
            files += fn(out, sz, inner, notes)
    paths = figures.draw_all(files, os.path.join(out, "figures"))
    notes["elapsed_s"] = time.perf_counter() - t0
    _write_report(out, notes, paths, quick)
    return notes


_NEVER_SETTLED = ("never (its frame time did not stay within 10 % of the target to the end "
                  "of the run)")


def _settled(step):
    """A settling step in words: None means the run ended before it settled."""
    return _NEVER_SETTLED if step is None else str(step)


def _num(x, spec, why):
    """``x`` formatted, or ``why`` in words when it is missing or not finite."""
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return why
    return format(x, spec)


_NO_LANDING = "none: no drop landed on this side in one of the runs"
_NO_MATCH = "none: no particle on this side in both runs"


def _write_report(out, notes, paths, quick):
    f = notes.get("fountain", {})
    s = notes.get("smoke", {})
    g = notes.get("galaxy", {})
    lines = [
        "# slodpy reproduce", "",
        f"{'Quick' if quick else 'Default'} sizes; everything below was measured by this run "
        f"({notes['elapsed_s']:.0f} s in all), on this machine.", "",
        "## Frame rate of the growing fountain", "",
        f"{f.get('steps')} steps; the fountain grows to {f.get('final_particles')} drops.", "",
        "| run | frame time at the end (ms) |", "| --- | --- |",
        f"| full detail | {f.get('full_last_ms', float('nan')):.2f} |",
        f"| SLOD, fixed regions | {f.get('fixed_last_ms', float('nan')):.2f} |",
        f"| SLOD + controller, target {f.get('ctrl_target_ms', float('nan')):.2f} ms | "
        f"median {f.get('ctrl_median_ratio', float('nan')):.2f}x target, p95 "
        f"{f.get('ctrl_p95_ratio', float('nan')):.2f}x; settled at step "
        f"{_settled(f.get('ctrl_settling_step'))}, overshoot "
        f"{f.get('ctrl_overshoot', float('nan')):.2f} |",
        "",
        "## Two streams on two cones: a fine and a coarse region", "",
        "Error against full detail at the end, particles matched by id, on each cone's "
        "side: a coarse region makes whole clusters bounce as one body.", "",
        "| cone | position RMS (m) | landing W1 along x (m) | landing W1 along y (m) |",
        "| --- | --- | --- | --- |",
        *[f"| {side} | "
          f"{_num(notes.get('streams', {}).get(side, {}).get('pos_rms'), '.3f', _NO_MATCH)} | "
          f"{_num(notes.get('streams', {}).get(side, {}).get('landing_w1_x'), '.3f', _NO_LANDING)}"
          f" | "
          f"{_num(notes.get('streams', {}).get(side, {}).get('landing_w1_y'), '.3f', _NO_LANDING)}"
          f" |"
          for side in ("fine", "coarse")], "",
        "## Smoke at a budget of 1/5 of full detail", "",
        f"Full detail {s.get('full_ms', float('nan')):.2f} ms per step; target "
        f"{s.get('target_ms', float('nan')):.2f} ms; the controller's median frame time is "
        f"{s.get('ctrl_median_ratio', float('nan')):.2f}x the target, p95 "
        f"{s.get('ctrl_p95_ratio', float('nan')):.2f}x (settled at step "
        f"{_settled(s.get('ctrl_settling_step'))}, overshoot "
        f"{s.get('ctrl_overshoot', float('nan')):.2f}), "
        f"with {s.get('ctrl_entities')} bodies for {s.get('particles')} particles.", "",
        "## Galaxy", "",
        f"{g.get('n')} stars: full detail {g.get('full_ms', float('nan')):.1f} ms per step, "
        f"SLOD {g.get('slod_ms', float('nan')):.1f} ms with {g.get('clusters')} clusters.", "",
        f"With the controller holding 1/10 of full detail's frame time "
        f"({g.get('ctrl_target_ms', float('nan')):.1f} ms) for {g.get('ctrl_steps')} steps: "
        f"settled at step {_settled(g.get('ctrl_settling_step'))}, overshoot "
        f"{g.get('ctrl_overshoot', float('nan')):.2f}; over the second half the median frame "
        f"time is "
        f"{g.get('ctrl_median_ratio', float('nan')):.2f}x the target and p95 "
        f"{g.get('ctrl_p95_ratio', float('nan')):.2f}x, with {g.get('ctrl_clusters')} clusters.",
        "",
        "## Speed against error (smoke, sweep of max cluster size and motion)", "",
        "Each setting beside the baselines that say what its error is worth: *frozen* "
        "(nothing moves), *ballistic* (straight lines, no force) and the resolution *floor* "
        "(full detail from another emitter seed: the error no viewer could call wrong; its "
        "pos_rms is nan because other particles carry the same ids).", "",
        notes.get("sweep", ""), "",
        *notes.get("culling_lines", []),
        "## Figures", "",
    ]
    for p in paths:
        if p.endswith(".png"):
            lines += [f"![{os.path.basename(p)}]({os.path.relpath(p, out)})", ""]
    with open(os.path.join(out, "report.md"), "w") as fh:
        fh.write("\n".join(lines))
