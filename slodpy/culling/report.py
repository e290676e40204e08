"""The culling stage of ``slodpy reproduce``: park logs, Lyapunov and distribution files.

Everything here runs simulations and writes files; the figures are drawn
afterwards from those files by :func:`slodpy.figures.draw_all`.
"""

from __future__ import annotations

import json
import os

import numpy as np

__all__ = ["stage"]


def stage(out, quick: bool, notes: dict) -> list[str]:
    """Run the park under the four modes, the Lyapunov measurement and the distribution.

    Returns the files written; puts a markdown section in ``notes["culling_lines"]``.
    """
    from slodpy.culling._bench import meta
    from slodpy.culling.distribution import build_distribution
    from slodpy.culling.lyapunov import divergence, horizon, largest_lyapunov
    from slodpy.culling.park import MODES, Park, culling_model, default_camera_path
    from slodpy.log import Recorder

    n_rides, frames = (200, 150) if quick else (1000, 900)
    model_path = os.path.join(out, "culling_model.h5")
    model = (culling_model(model_path, n_rides=16, duration=400.0, progress=False) if quick
             else culling_model(model_path, progress=False))
    path = default_camera_path(n_rides)
    parks = {m: Park(n_rides, m, model=model, camera_path=path) for m in MODES}
    recs = {m: Recorder(os.path.join(out, f"park_{m}.h5"), scene="park", params=p.meta())
            for m, p in parks.items()}
    stats = {m: [] for m in MODES}
    try:
        for _ in range(frames):
            for m, p in parks.items():       # modes interleaved frame by frame
                s = p.step()
                recs[m].record(s)
                stats[m].append(s)
    finally:
        for r in recs.values():
            r.close()
    files = [os.path.join(out, f"park_{m}.h5") for m in MODES]
    ly = largest_lyapunov(n_pairs=4 if quick else 16, duration=300.0 if quick else 1000.0)
    sweep = [{"rpm": rpm, **{k: v for k, v in largest_lyapunov(
        rpm_params(rpm), n_pairs=2, duration=200.0 if quick else 600.0).items()
        if k in ("lambda", "stderr")}} for rpm in (1.0, 6.5, 12.0)]
    lyap = meta()
    lyap.update({"lambda": ly["lambda"], "stderr": ly["stderr"],
                 "horizon_s": horizon(ly["lambda"]), "sweep": sweep,
                 "divergence": divergence(duration=60.0)})
    lp = os.path.join(out, "culling_lyapunov.json")
    with open(lp, "w") as f:
        json.dump(lyap, f, indent=1)
    dp = os.path.join(out, "culling_distribution.h5")
    build_distribution(n_rides=8 if quick else 64, duration=300.0 if quick else 3000.0,
                       v_max=4.5, bins=(24, 36, 36), progress=False).save(dp)
    files += [lp, dp]
    lines = ["## Culling: a park of tilt-a-whirls", "",
             f"{n_rides} rides, {frames} frames along the camera path; Lyapunov exponent "
             f"{ly['lambda']:.3f} ± {ly['stderr']:.3f} /s (horizon {horizon(ly['lambda']):.1f} s), "
             f"re-entries sample beyond {model.horizon:.0f} s.", "",
             "| mode | median ms/frame | median car-steps/frame | re-entries |",
             "| --- | --- | --- | --- |"]
    for m in MODES:
        w = np.array([s["wall_time"] for s in stats[m]])
        cs = np.array([s["car_steps"] for s in stats[m]])
        lines.append(f"| {m} | {1e3 * np.median(w):.3f} | {np.median(cs):.0f} | "
                     f"{sum(s['n_reentries'] for s in stats[m])} |")
    notes["culling_lines"] = lines + [""]
    return files


def rpm_params(rpm):
    """Default tilt-a-whirl parameters at another platform speed."""
    from slodpy.culling.tiltawhirl import TiltParams

    return TiltParams(rpm=rpm)
