"""``slodpy demo``: the fountain and the smoke, at full detail and under SLOD with the
frame-rate controller; their logs, figures and a report."""

from __future__ import annotations

import os

import numpy as np

__all__ = ["run_demo"]


def _median_ms(stats, skip):
    return 1e3 * float(np.median([s["wall_time"] for s in stats[skip:]]))


def _pair(scene, n, steps, out, budget, progress, **kw):
    """Full detail, then SLOD (scene regions) + controller at ``budget`` x full detail's time."""
    from slodpy import metrics, scenes
    from slodpy.log import record_run

    snap = max(steps // 4, 1)
    full = scenes.build(scene, n=n, seed=0, prefill=True, **kw)
    full_log = os.path.join(out, f"{scene}_full.h5")
    full_stats = record_run(full, full_log, steps, label="full detail", snapshot_every=snap,
                            progress=progress)
    full_ms = _median_ms(full_stats, 5)
    target_ms = budget * full_ms
    sim = scenes.build(scene, n=n, seed=0, prefill=True, **kw)
    scenes.configure_slod(sim, enabled=True, target_fps=1e3 / target_ms)
    slod_log = os.path.join(out, f"{scene}_controller.h5")
    slod_stats = record_run(sim, slod_log, steps, label="SLOD + controller",
                            snapshot_every=snap, progress=progress)
    late = slod_stats[steps // 2:]
    cmp = metrics.compare(full_log, slod_log)
    row = {
        "scene": scene, "n": n, "steps": steps, "dt": full.dt,
        "full_ms": full_ms, "target_ms": target_ms,
        "slod_ms": _median_ms(late, 0),
        "p95_ratio": float(np.percentile([s["wall_time"] for s in late], 95)) * 1e3 / target_ms,
        "bodies_full": full_stats[-1]["n_entities"], "bodies_slod": slod_stats[-1]["n_entities"],
        "pos_rms": cmp["pos_rms"], "pos_max": cmp["pos_max"], "density_l1": cmp["density_l1"],
    }
    return [full_log, slod_log], row


def run_demo(out="slodpy-demo", *, steps=None, progress=None) -> int:
    """Run the demonstration; write its logs, figures and ``report.md`` to ``out``.

    Two scenes, each run twice from the same seed: at full detail, and under
    SLOD with the scene's own regions of interest and the frame-rate
    controller.

    - the **fountain** (uneven terrain; a full-detail region at the nozzle and
      a fine one where the jet lands), with a budget of 1/2 of full detail's
      frame time;
    - the **smoke** (buoyancy, gusty wind, curl-noise turbulence; a
      full-detail region at the source), with a budget of 1/5.

    Parameters
    ----------
    out : str
        Output folder (created).
    steps : int, optional
        Steps per run (200 by default).
    progress : bool, optional
        Progress bars (default: when stderr is a terminal).

    Returns
    -------
    int
        0 on success (the CLI's exit code).
    """
    from slodpy import figures

    steps = 200 if steps is None else int(steps)
    if steps < 10:
        raise ValueError(f"steps must be >= 10 for the controller to act, got {steps}")
    os.makedirs(out, exist_ok=True)
    logs, rows = [], []
    for scene, n, budget in (("fountain", 50_000, 0.5), ("smoke", 50_000, 0.2)):
        paths, row = _pair(scene, n, steps, out, budget, progress)
        logs += paths
        rows.append(row)
    fig_paths = figures.draw_all(logs, os.path.join(out, "figures"))
    lines = [
        "# slodpy demo", "",
        "Each scene ran twice from seed 0 with the same particles: at full detail, and "
        "under SLOD with the scene's regions of interest and the frame-rate controller "
        "holding a budget. Times are medians measured on this machine (second half of the "
        "run for the controller).", "",
        "| scene | particles | full detail (ms/step) | budget (ms) | SLOD + controller "
        "(ms/step) | p95 / budget | bodies: full -> SLOD | position error RMS / max (m) "
        "| density L1 (0-2) |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in rows:
        lines.append(
            f"| {r['scene']} | {r['n']} | {r['full_ms']:.2f} | {r['target_ms']:.2f} | "
            f"{r['slod_ms']:.2f} | {r['p95_ratio']:.2f} | {r['bodies_full']} -> "
            f"{r['bodies_slod']} | {r['pos_rms']:.3g} / {r['pos_max']:.3g} | "
            f"{r['density_l1']:.3f} |")
    lines += ["", "Where SLOD + controller stays above its budget, the scene's engine costs "
              "less per particle than SLOD's bookkeeping (centres of mass, scatter, "
              "colliders on the members): clustering cannot make it cheaper. "
              "See docs/benchmarks.md.", ""]
    for p in fig_paths:
        if p.endswith(".png"):
            lines += [f"![{os.path.basename(p)}]({os.path.relpath(p, out)})", ""]
    with open(os.path.join(out, "report.md"), "w") as fh:
        fh.write("\n".join(lines))
    print("\n".join(lines[:7 + len(rows)]))
    print(f"\nreport, logs and figures in {out}/")
    return 0
