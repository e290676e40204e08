"""``slodpy demo``: where SLOD wins, what it costs, and where it declines.

The report leads with the colliding galaxies under SLOD and the frame-rate
controller against full detail from the same stars, with the errors beside
the baselines (frozen, ballistic) that say what an error is worth. Then the
frame rate of full detail against SLOD + controller as the galaxy grows, and
the scenes where ``slod="auto"`` measured that clustering does not pay and ran
them at full detail, with its measured reason.

Every run writes a log (or a results JSON); the figures are drawn from those
files, not from the runs.
"""

from __future__ import annotations

import json
import math
import os

import numpy as np

from slodpy import _validate as V
from slodpy.log import provenance

__all__ = ["run_demo", "draw_growth"]

#: The lead scene: stars, steps (one N-body time unit), budget as a fraction of full detail.
GALAXY_N = 30_000
GALAXY_STEPS = 100
GALAXY_BUDGET = 1.0 / 6.0
#: Sizes of the growing galaxy (the frame-rate plot), steps timed at each.
GROWTH_N = (5_000, 10_000, 20_000, 40_000)
GROWTH_STEPS = 30
#: Scenes run under ``slod="auto"`` against full detail, interleaved.
AUTO_SCENES = (("fountain", 50_000), ("smoke", 50_000))
AUTO_STEPS = 60
#: Threads of the galaxy runs (both arms alike): the gravity kernel has no threading grain,
#: and on a shared machine a parallel region over a few hundred bodies waits for a busy core.
GALAXY_WORKERS = 1


def _median_ms(stats, skip=0):
    return 1e3 * float(np.median([s["wall_time"] for s in stats[skip:]]))


def _fmt(x, spec=".3g", why="not measured"):
    """A number, or the reason it has none (no bare nan/None in a report)."""
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return why
    return format(x, spec)


def _galaxy(out, progress, steps):
    """Full detail, SLOD + controller and the baselines of the colliding galaxies."""
    from slodpy import baselines, scenes
    from slodpy.log import record_run

    n = GALAXY_N
    snap = steps // 4
    full = scenes.build("galaxy", n=n, seed=0, workers=GALAXY_WORKERS)
    full_log = os.path.join(out, "galaxy_full.h5")
    full_stats = record_run(full, full_log, steps, label="full detail", snapshot_every=snap,
                            progress=progress)
    full_ms = _median_ms(full_stats, 2)
    target_ms = GALAXY_BUDGET * full_ms
    sim = scenes.build("galaxy", n=n, seed=0, workers=GALAXY_WORKERS)
    scenes.configure_slod(sim, enabled=True, target_fps=1e3 / target_ms)
    slod_log = os.path.join(out, "galaxy_controller.h5")
    slod_stats = record_run(sim, slod_log, steps, label="SLOD + controller",
                            snapshot_every=snap, progress=progress)
    late = slod_stats[steps // 2:]
    slod_ms = _median_ms(late)
    at = list(range(snap, steps + 1, snap))
    runs = {"SLOD + controller": slod_log}
    for kind in ("ballistic", "frozen"):
        runs[kind] = baselines.run("galaxy", kind, steps, at, n=n, seed=0,
                                   workers=GALAXY_WORKERS)
    rows = baselines.table(full_log, runs, ("position", "density"), scene="galaxy")
    ctrl = sim._hooks[0]
    return {
        "n": n, "steps": steps, "full_ms": full_ms, "target_ms": target_ms,
        "full_ms_late": _median_ms(full_stats[steps // 2:]),
        "slod_ms": slod_ms,
        "speedup": _median_ms(full_stats[steps // 2:]) / slod_ms,
        "p95_ratio": float(np.percentile([s["wall_time"] for s in late], 95)) * 1e3 / target_ms,
        "bodies_slod": int(slod_stats[-1]["n_entities"]),
        "final_setting": {"max_cluster_size": int(sim.slod.background.max_cluster_size),
                          "max_breadth": float(sim.slod.background.max_breadth),
                          "motion": sim.slod.background.motion},
        "changes": len(getattr(ctrl, "history", [])),
        "errors": {name: {k: float(v) for k, v in r.items()} for name, r in rows.items()},
        "logs": [full_log, slod_log],
    }


def _growth(out, progress):
    """Full detail and SLOD + controller on galaxies of growing size; write a JSON."""
    from tqdm.auto import tqdm

    from slodpy import scenes

    target_s = None
    rows = []
    for n in tqdm(GROWTH_N, desc="growing galaxy", disable=not progress):
        row = {"n": n}
        for arm in ("full", "slod"):
            if arm == "slod" and target_s is None:
                # one budget for every size: full detail's frame time at the smallest
                target_s = 1e-3 * row["full_ms"]
            sim = scenes.build("galaxy", n=n, seed=0, workers=GALAXY_WORKERS)
            if arm == "slod":
                scenes.configure_slod(sim, enabled=True, target_fps=1.0 / target_s)
            stats = sim.run(GROWTH_STEPS, progress=False)
            row[f"{arm}_ms"] = _median_ms(stats, GROWTH_STEPS // 2)
        rows.append(row)
    path = os.path.join(out, "galaxy_growth.json")
    with open(path, "w") as fh:
        json.dump({"meta": provenance(), "target_ms": 1e3 * target_s, "steps": GROWTH_STEPS,
                   "rows": rows}, fh, indent=1)
    return path


def draw_growth(path, out):
    """Frame rate against stars, full detail and SLOD + controller, from ``galaxy_growth.json``.

    Parameters
    ----------
    path : str
        The JSON :func:`run_demo` writes (``target_ms``, ``rows`` of ``n``,
        ``full_ms``, ``slod_ms``).
    out : str
        Output path without extension (PNG and PDF are written).

    Returns
    -------
    list of str
        The files written.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from slodpy import figures

    with open(path) as fh:
        data = json.load(fh)
    n = np.array([r["n"] for r in data["rows"]], dtype=float)
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    ax.plot(n, [1e3 / r["full_ms"] for r in data["rows"]], "o-", label="full detail")
    ax.plot(n, [1e3 / r["slod_ms"] for r in data["rows"]], "s-", label="SLOD + controller")
    ax.axhline(1e3 / data["target_ms"], color="0.4", ls="--", lw=1, label="target")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("stars")
    ax.set_ylabel("frames per second (median, 2nd half)")
    ax.set_title("colliding galaxies: frame rate as the scene grows")
    ax.legend(frameon=False)
    return figures.save(fig, out)


def _state(sim):
    p = sim.particles
    return {"pos": p.pos.copy(), "vel": p.vel.copy(), "ids": p.ids.copy(),
            "mass": p.mass.copy(), "step": sim.step_count, "time": sim.t}


def _auto(out, progress):
    """Scenes under ``slod="auto"`` and at full detail, interleaved; what auto decided,
    and the auto run's error against full detail beside the frozen, ballistic and
    floor baselines (density L1 at the end, the scenes' own metric)."""
    from tqdm.auto import tqdm

    from slodpy import baselines, scenes

    rows = []
    for scene, n in tqdm(AUTO_SCENES, desc="auto", disable=not progress):
        full = scenes.build(scene, n=n, seed=0, prefill=True)
        auto = scenes.build(scene, n=n, seed=0, prefill=True)
        scenes.configure_slod(auto, enabled="auto")
        wf, wa = [], []
        for i in range(AUTO_STEPS):
            pair = ((full, wf), (auto, wa)) if i % 2 else ((auto, wa), (full, wf))
            for sim, w in pair:
                w.append(sim.step()["wall_time"])
        half = AUTO_STEPS // 2
        runs = {"auto": [_state(auto)]}
        for kind in ("frozen", "ballistic", "floor"):
            runs[kind] = baselines.run(scene, kind, AUTO_STEPS, [AUTO_STEPS], progress=False,
                                       n=n, seed=0, prefill=True)
        err = baselines.table([_state(full)], runs, ("density",), scene=scene,
                              options=baselines.metric_options(scene, n=n, seed=0,
                                                               prefill=True),
                              progress=False)
        rows.append({"scene": scene, "n": n, "full_ms": 1e3 * float(np.median(wf[half:])),
                     "auto_ms": 1e3 * float(np.median(wa[half:])),
                     "slod_on": bool(auto.auto.slod_on), "decisions": auto.auto.summary(),
                     "density_l1": {k: float(v["density_l1"]) for k, v in err.items()}})
    return rows


def run_demo(out="slodpy-demo", *, steps=None, progress=None) -> int:
    """Run the demonstration; write its logs, figures and ``report.md`` to ``out``.

    1. The **colliding galaxies** (3e4 stars, one time unit): full detail,
       then SLOD (affine motion, the scene's defaults) under the frame-rate
       controller with a budget of 1/6 of full detail's frame time; speed-up
       and errors (position RMS matched by star, density L1) beside the
       frozen and ballistic baselines.
    2. The frame rate of full detail and of SLOD + controller on galaxies of
       5e3 to 4e4 stars, one budget for all (the paper's plot).
    3. The fountain and the smoke under ``slod="auto"`` against full detail:
       where SLOD's bookkeeping costs more than the engine it saves, auto runs
       full detail and says why; and what the auto run's speed costs in
       density error, beside the frozen, ballistic and floor baselines.

    Parameters
    ----------
    out : str
        Output folder (created).
    steps : int, optional
        Steps of the galaxy runs (100, one N-body time unit, by default; >= 20).
    progress : bool, optional
        Progress bars (default: when stderr is a terminal and
        ``SLODPY_NO_PROGRESS`` is not set).

    Returns
    -------
    int
        0 on success (the CLI's exit code).
    """

    from slodpy import figures

    steps = GALAXY_STEPS if steps is None else int(steps)
    if steps < 20:
        raise ValueError(f"steps must be >= 20 for the controller to act, got {steps}")
    progress = V.show_progress(progress)
    os.makedirs(out, exist_ok=True)
    g = _galaxy(out, progress, steps)
    growth = _growth(out, progress)
    autos = _auto(out, progress)
    fig_dir = os.path.join(out, "figures")
    fig_paths = figures.draw_all(g["logs"], fig_dir)
    fig_paths += draw_growth(growth, os.path.join(fig_dir, "galaxy_growth"))
    with open(os.path.join(out, "demo.json"), "w") as fh:
        json.dump({"meta": provenance(), "galaxy": {k: v for k, v in g.items() if k != "logs"},
                   "auto": autos}, fh, indent=1)
    lines = _report(g, autos)
    print("\n".join(lines))
    for p in fig_paths:
        if p.endswith(".png"):
            lines += [f"![{os.path.basename(p)}]({os.path.relpath(p, out)})", ""]
    with open(os.path.join(out, "report.md"), "w") as fh:
        fh.write("\n".join(lines))
    print(f"report, logs and figures in {out}/")
    return 0


def _report(g, autos):
    e = g["errors"]
    s = e["SLOD + controller"]
    verdict_speed = "met" if g["speedup"] >= 5.0 else "missed"
    verdict_err = "below" if s["pos_rms"] < e["ballistic"]["pos_rms"] else "above"
    fs = g["final_setting"]
    lines = [
        "# slodpy demo", "",
        f"## Colliding galaxies, {g['n']} stars, {g['steps']} steps "
        f"({g['steps'] / 100:g} time unit)", "",
        f"SLOD ({fs['motion']} motion) under the frame-rate controller, budget "
        f"{g['target_ms']:.1f} ms (1/{1 / GALAXY_BUDGET:.0f} of full detail's "
        f"{g['full_ms']:.1f} ms): **{g['speedup']:.1f}x faster** than full detail over the "
        f"second half (target >= 5x: {verdict_speed}), with a position error "
        f"{verdict_err} the ballistic baseline's. Same stars, same seed; times are medians "
        f"on this machine (second half of each run), {GALAXY_WORKERS} thread per run for "
        "both arms alike.", "",
        "| run | ms/step | speed-up | bodies | position RMS | density L1 (0-2) |",
        "| --- | --- | --- | --- | --- | --- |",
        f"| full detail | {g['full_ms_late']:.1f} | 1 | {g['n']} | 0 (the reference) | "
        "0 (the reference) |",
        f"| SLOD + controller | {g['slod_ms']:.1f} | {g['speedup']:.1f}x | {g['bodies_slod']} | "
        f"{_fmt(s['pos_rms'])} | {_fmt(s['density_l1'])} |",
    ]
    for kind, what in (("ballistic", "straight lines, no gravity"),
                       ("frozen", "nothing moves")):
        r = e[kind]
        lines.append(f"| {kind} baseline ({what}) | not timed (a baseline, not a method) | - | "
                     f"- | {_fmt(r['pos_rms'])} | {_fmt(r['density_l1'])} |")
    lines += [
        "",
        f"The controller made {g['changes']} changes and ended at max cluster size "
        f"{fs['max_cluster_size']}, max breadth {fs['max_breadth']:.2f}; p95 frame time "
        f"{g['p95_ratio']:.2f}x the budget over the second half. Position RMS is over the "
        "snapshots, stars matched by id; density L1 at the last snapshot, mean over 8/16/32 "
        "bins.", "",
        "## Frame rate as the galaxy grows", "",
        "One budget for every size (full detail's frame time at the smallest); full detail "
        "slows as stars are added, SLOD + controller holds the budget while it can "
        "(figure `galaxy_growth`).", "",
        "## What `slod=\"auto\"` decided, and why", "",
        "| scene | particles | full detail (ms/step) | auto (ms/step) | auto / full | "
        "SLOD in use at the end | density L1: auto | frozen | ballistic | floor |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in autos:
        e = r["density_l1"]
        lines.append(f"| {r['scene']} | {r['n']} | {r['full_ms']:.2f} | {r['auto_ms']:.2f} | "
                     f"{r['auto_ms'] / r['full_ms']:.2f} | {'yes' if r['slod_on'] else 'no'} | "
                     + " | ".join(_fmt(e[k]) for k in ("auto", "frozen", "ballistic", "floor"))
                     + " |")
    lines += ["", f"Density L1 (0 to 2) against full detail after {AUTO_STEPS} steps, mean "
              "over 8/16/32 bins on the scene's robust extent: what auto's speed costs, "
              "beside nothing moving (frozen), straight lines (ballistic) and full detail "
              "from another emitter seed (floor: the error no viewer could call wrong). "
              "Where auto ran full detail its error is that of its probe steps under SLOD.",
              ""]
    for r in autos:
        lines.append(f"- **{r['scene']}** (measured reasons, per region):")
        lines += [f"  - {d}" for d in r["decisions"]]
    lines += ["", "Interleaved runs, medians of the second half. Where a region is at "
              "full detail, auto measured that the engine costs less per particle there "
              "than SLOD's bookkeeping (centres of mass, scatter, member collisions, "
              "maintenance) plus the engine on the clusters it would make, so clustering "
              "cannot make it cheaper.", ""]
    return lines
