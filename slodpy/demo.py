"""``slodpy demo``: the fountain at full detail and under SLOD, its logs, figures and report."""

from __future__ import annotations

import os

import numpy as np

__all__ = ["run_demo"]


def _run(sim, steps, path, label, progress, snapshot_every):
    from slodpy.log import Recorder

    with Recorder(path, scene=sim.meta["scene"], params={**sim.meta, "label": label},
                  seed=sim.meta["seed"], snapshot_every=snapshot_every) as rec:
        sim.add_hook(rec)
        stats = sim.run(steps, progress=progress)
    return stats


def run_demo(out="slodpy-demo", *, steps=None, n=20_000, progress=None) -> int:
    """Run the demonstration and write its logs, figures and ``report.md`` to ``out``.

    The fountain (``n`` drops in the steady state, uneven terrain) runs twice
    from the same seed: at full detail, and under SLOD with the scene's
    regions (fine where the jet leaves the nozzle and where it lands) and the
    frame-rate controller holding a target of half the full-detail frame time.

    Parameters
    ----------
    out : str
        Output folder (created).
    steps : int, optional
        Steps per run (240 by default).
    n : int
        Drops in the steady state.
    progress : bool, optional
        Progress bars (default: when stderr is a terminal).

    Returns
    -------
    int
        0 on success (the CLI's exit code).
    """
    from slodpy import figures, metrics, scenes

    steps = 240 if steps is None else int(steps)
    if steps < 1:
        raise ValueError(f"steps must be >= 1, got {steps}")
    os.makedirs(out, exist_ok=True)
    snap = max(steps // 4, 1)
    full = scenes.build("fountain", n=n, seed=0, prefill=True)
    full_log = os.path.join(out, "fountain_full.h5")
    full_stats = _run(full, steps, full_log, "full detail", progress, snap)
    full_ft = float(np.median([s["wall_time"] for s in full_stats]))

    slod_sim = scenes.build("fountain", n=n, seed=0, prefill=True)
    target_fps = 1.0 / (0.5 * full_ft)
    scenes.configure_slod(slod_sim, enabled=True, target_fps=target_fps)
    slod_log = os.path.join(out, "fountain_slod.h5")
    slod_stats = _run(slod_sim, steps, slod_log, "SLOD + controller", progress, snap)

    fig_dir = os.path.join(out, "figures")
    paths = figures.draw_all([full_log, slod_log], fig_dir)
    cmp = metrics.compare(full_log, slod_log)
    slod_ft = float(np.median([s["wall_time"] for s in slod_stats]))
    lines = [
        "# slodpy demo: the fountain",
        "",
        f"{steps} steps of dt = {full.dt:.4g} s, {n} drops in the steady state, seed 0.",
        "",
        "| run | median frame time (ms) | bodies stepped (last step) |",
        "| --- | --- | --- |",
        f"| full detail | {1e3 * full_ft:.2f} | {full_stats[-1]['n_entities']} |",
        f"| SLOD + controller (target {1e3 / target_fps:.2f} ms) | {1e3 * slod_ft:.2f} | "
        f"{slod_stats[-1]['n_entities']} |",
        "",
        f"Speed-up {full_ft / slod_ft:.2f}x; position error against full detail "
        f"(matched by particle id, last snapshot): RMS {cmp['position_rms']:.3g} m, "
        f"max {cmp['position_max']:.3g} m.",
        "",
    ]
    for p in paths:
        if p.endswith(".png"):
            rel = os.path.relpath(p, out)
            lines += [f"![{os.path.basename(p)}]({rel})", ""]
    report = os.path.join(out, "report.md")
    with open(report, "w") as fh:
        fh.write("\n".join(lines))
    print("\n".join(lines[:9]))
    print(f"report, logs and figures in {out}/")
    return 0
