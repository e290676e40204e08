"""Experiments that judge the medium level against the near one (they write results files).

* :func:`step_response`: a constant wind starts at ``t = 0``; the posture
  index of the medium level against the mean lean of physical blades (the
  near level's kernel, stiffnesses spread as in a prairie), with the
  overshoot and settling time of each.
* :func:`tip_rms`: two prairies under the same wind, one drawn all near and
  one all medium; the RMS distance between the same blades' tips over a run,
  in blade heights.
* :func:`transition_jumps`: a camera walks into the grass; the largest jump
  of a blade vertex between two frames at a transition (the transition's own
  part, and the whole) against the largest jump the wind causes away from
  transitions.

Figures read what :func:`write_results` stores; they never run these.
"""

from __future__ import annotations

import json
import os

import numpy as np

from slodpy import _validate as V
from slodpy.camera import Camera
from slodpy.prairie.blade import BladeParams, rest_pose
from slodpy.prairie.blade import step as blade_step
from slodpy.prairie.field import Prairie, Quality
from slodpy.prairie.posture import PostureTable, step_response_metrics
from slodpy.prairie.scene import terrain, walk
from slodpy.prairie.wind import make_wind

__all__ = ["step_response", "tip_rms", "transition_jumps", "write_results", "read_results"]


def step_response(wind_speed=5.0, *, table=None, params=None, stiffness=60.0,
                  stiffness_spread=0.1, n_blades=256, duration=6.0, dt=1 / 60, seed=0,
                  band=0.05) -> dict:
    """The posture index against the physical blades when a constant wind starts.

    Parameters
    ----------
    wind_speed : float
        The wind that starts at ``t = 0``, m/s (> 0).
    table : PostureTable, optional
        Built from ``params`` and ``stiffness`` when omitted.
    params : BladeParams, optional
        The blade's constants (the defaults when omitted).
    stiffness, stiffness_spread : float
        Mean stiffness (1/s^2) and relative half-range of the blades.
    n_blades : int
        Physical blades (>= 1), heights 0.3-0.6 m.
    duration, dt : float
        Length of the run and the frame time, s.
    seed : int
    band : float
        Settling band, relative.

    Returns
    -------
    dict
        ``t`` (m,), ``physical`` (m,) mean tip lean of the blades in blade
        heights, ``medium`` (m,) the posture index, and ``physical_metrics``,
        ``medium_metrics`` (see :func:`~slodpy.prairie.posture.step_response_metrics`).
    """
    u = V.positive(wind_speed, "wind_speed")
    n = V.integer(n_blades, "n_blades", minimum=1)
    duration = V.positive(duration, "duration")
    dt = V.positive(dt, "dt")
    params = BladeParams() if params is None else params
    table = PostureTable.build(params, stiffness) if table is None else table
    rng = np.random.default_rng(V.integer(seed, "seed", minimum=0))
    v0 = np.zeros((n, 3))
    v0[:, :2] = rng.uniform(-1.0, 1.0, (n, 2))
    h = rng.uniform(0.3, 0.6, n)
    s = stiffness * (1.0 + stiffness_spread * rng.uniform(-1.0, 1.0, n))
    v1, v2 = rest_pose(v0, h)
    vel = np.zeros((n, 3))
    w = np.zeros((n, 3))
    w[:, 0] = u
    q = np.zeros((1, 2))
    qdot = np.zeros((1, 2))
    steps = int(round(duration / dt))
    t = dt * np.arange(1, steps + 1)
    phys = np.empty(steps)
    med = np.empty(steps)
    for i in range(steps):            # frames; each vectorised over blades
        blade_step(v0, h, s, v1, v2, vel, w, dt, params)
        table.respond(q, qdot, w[:1, :2], dt)
        phys[i] = np.mean((v2[:, 0] - v0[:, 0]) / h)
        med[i] = q[0, 0]
    return {"t": t, "physical": phys, "medium": med, "wind_speed": u,
            "physical_metrics": step_response_metrics(t, phys, band),
            "medium_metrics": step_response_metrics(t, med, band)}


def _overhead_camera(ground):
    x0, x1, y0, y1 = ground.extent
    c = np.array([0.5 * (x0 + x1), 0.5 * (y0 + y1), 0.0])
    size = max(x1 - x0, y1 - y0)
    return Camera.look_at(c + [0.0, -0.01, 2.0 * size], c, fov=60.0, aspect=1.0,
                          far=10.0 * size)


def tip_rms(wind="gust", *, size=8.0, blades_per_patch=40, duration=6.0, dt=1 / 60,
            seed=0, strength=1.0) -> dict:
    """Blade-tip RMS distance between the near and the medium level under the same wind.

    Two prairies on the same ground with the same seed: one draws every
    blade near (physical), the other every blade through its strip's
    posture. The tips of the same blades are compared every frame.

    Parameters
    ----------
    wind : {"breeze", "gust", "whirlwind", "blast"} or WindField
    size : float
        Side of the field, m.
    blades_per_patch : int
    duration, dt : float
        s.
    seed : int
    strength : float
        Scale of the wind's speeds.

    Returns
    -------
    dict
        ``t`` (m,), ``rms`` (m,) per frame, ``rms_total`` over the run, ``max``
        over blades and frames (all in blade heights), ``wind``.
    """
    ground = terrain(size, relief=0.2, seed=seed)
    name = wind if isinstance(wind, str) else repr(wind)
    if isinstance(wind, str):
        wind = make_wind(wind, ground.extent, strength=strength, start=0.5)
    big = 100.0 * size
    near_q = Quality("all-near", blades_per_patch, big, 2 * big, 4)
    med_q = Quality("all-medium", blades_per_patch, 0.0, big, 4)
    common = {"wind": wind, "seed": seed}
    near = Prairie(ground, quality=near_q, **common)
    medium = Prairie(ground, quality=med_q, near_band=0.0, far_band=0.0, table=near.table,
                     **common)
    cam = _overhead_camera(ground)
    ids = np.arange(near.n_patches)
    steps = int(round(V.positive(duration, "duration") / V.positive(dt, "dt")))
    rms = np.empty(steps)
    worst = 0.0
    for i in range(steps):            # frames; each vectorised over blades
        near.step(cam, dt)
        medium.step(cam, dt)
        a = near.blade_curves(ids)
        b = medium.blade_curves(ids)
        err = np.linalg.norm(a["lines"][:, -1] - b["lines"][:, -1], axis=1) / a["height"]
        rms[i] = np.sqrt(np.mean(err * err))
        worst = max(worst, float(err.max()))
    return {"t": dt * np.arange(1, steps + 1), "rms": rms,
            "rms_total": float(np.sqrt(np.mean(rms * rms))), "max": worst, "wind": name}


def transition_jumps(wind="gust", *, quality=None, size=30.0, duration=4.0, fps=30,
                     speed=1.5, seed=1, **prairie) -> dict:
    """Vertex jumps between frames at transitions and away from them, for a walking camera.

    Every blade of the field is drawn each frame (:meth:`Prairie.blade_curves`);
    only blades in view in both frames count. A blade is *in transition*
    when its level changes, its blend or growth moves, or it is drawn blended
    (near, ``alpha > 0``) or part-grown (strip, ``grow < 1``). The
    transition's own part of a jump is the distance to the same frame drawn
    with the previous blends and growths (a change of level counts whole).

    Parameters
    ----------
    wind : str or WindField
    quality : Quality, optional
        A sparse low preset (24 blades per patch, levels at 3 and 8 m, 3
        segments) by default, so every blade can be drawn each frame.
    size, duration, fps, speed, seed
        Field side (m), run length (s), frames per second, walking speed (m/s), seed.
    **prairie
        Other keyword arguments of :class:`Prairie`.

    Returns
    -------
    dict
        ``own``, ``whole`` (m): the largest transition jump, its own part and
        whole; ``wind`` (m): the largest jump away from transitions;
        ``kinds``: the level changes seen, as ``"from->to"`` (0 near, 1 strip, 2 flat).
    """
    ground = terrain(size, seed=seed)
    name = wind if isinstance(wind, str) else repr(wind)
    if isinstance(wind, str):
        wind = make_wind(wind, ground.extent, start=0.0)
    quality = Quality("sparse-low", 24, 3.0, 8.0, 3) if quality is None else quality
    p = Prairie(ground, quality=quality, wind=wind, seed=seed, **prairie)
    path = walk(ground, duration, speed=speed)
    ids = np.arange(p.n_patches)
    B = quality.blades_per_patch
    prev = vprev = None
    own = whole = away = 0.0
    kinds = set()
    for k in range(int(round(duration * fps))):     # frames; each vectorised over blades
        cam = path.at(k / fps)
        p.step(cam, 1 / fps)
        vis = np.repeat(cam.sphere_in_view(p.patch_center, p.patch_radius), B)
        cur = p.blade_curves(ids)
        if prev is not None:
            both = vis & vprev
            jump = np.linalg.norm(cur["lines"] - prev["lines"], axis=2).max(axis=1)
            same = cur["level"] == prev["level"]
            moving = (((cur["level"] == 0) & (cur["alpha"] != prev["alpha"]))
                      | ((cur["level"] == 1) & (cur["grow"] != prev["grow"])))
            drawn = (((cur["level"] == 0) & (cur["alpha"] > 0))
                     | ((cur["level"] == 1) & (cur["grow"] < 1)))
            trans = both & (~same | moving | drawn)
            steady = both & ~trans & (cur["level"] < 2)
            frozen = p.blade_curves(ids, alpha=prev["alpha"], grow=prev["grow"])
            part = np.linalg.norm(cur["lines"] - frozen["lines"], axis=2).max(axis=1)
            part = np.where(same, part, jump)
            if trans.any():
                own = max(own, float(part[trans].max()))
                whole = max(whole, float(jump[trans].max()))
            if steady.any():
                away = max(away, float(jump[steady].max()))
            kinds.update(f"{a}->{b}" for a, b in zip(prev["level"][trans & ~same].tolist(),
                                                      cur["level"][trans & ~same].tolist(),
                                                      strict=True))
        prev, vprev = cur, vis
    return {"wind_name": name, "own": own, "whole": whole, "wind": away,
            "kinds": sorted(kinds)}


def write_results(path, step=None, rms=None, jumps=None, extra_steps=None) -> str:
    """Store :func:`step_response` and :func:`tip_rms` results in an HDF5 file.

    Parameters
    ----------
    path : path
    step : dict or None
        A :func:`step_response` result.
    rms : list of dict or None
        :func:`tip_rms` results, one per wind.
    jumps : list of dict or None
        :func:`transition_jumps` results, one per wind (stored as JSON).
    extra_steps : list of dict or None
        More :func:`step_response` results: only their metrics are kept.
    """
    import h5py

    path = os.fspath(path)
    with h5py.File(path, "w") as f:
        g = f.create_group("prairie_experiments")
        if step is not None:
            s = g.create_group("step_response")
            for k in ("t", "physical", "medium"):
                s.create_dataset(k, data=step[k])
            s.attrs["wind_speed"] = step["wind_speed"]
            s.attrs["physical_metrics"] = json.dumps(step["physical_metrics"])
            s.attrs["medium_metrics"] = json.dumps(step["medium_metrics"])
        for r in rms or []:
            s = g.create_group(f"tip_rms/{r['wind']}")
            s.create_dataset("t", data=r["t"])
            s.create_dataset("rms", data=r["rms"])
            s.attrs["rms_total"] = r["rms_total"]
            s.attrs["max"] = r["max"]
        if jumps is not None:
            g.attrs["transition_jumps"] = json.dumps(jumps)
        if extra_steps is not None:
            g.attrs["step_metrics"] = json.dumps([
                {"wind_speed": e["wind_speed"], "physical": e["physical_metrics"],
                 "medium": e["medium_metrics"]} for e in extra_steps])
    return path


def read_results(path) -> dict:
    """Read what :func:`write_results` wrote.

    Returns ``{"step_response": dict or None, "tip_rms": {wind: dict},
    "transition_jumps": list, "step_metrics": list}``.
    """
    import h5py

    out = {"step_response": None, "tip_rms": {}, "transition_jumps": [], "step_metrics": []}
    with h5py.File(os.fspath(path), "r") as f:
        if "prairie_experiments" not in f:
            raise ValueError(f"{os.fspath(path)!r} holds no prairie experiments")
        g = f["prairie_experiments"]
        out["transition_jumps"] = json.loads(g.attrs.get("transition_jumps", "[]"))
        out["step_metrics"] = json.loads(g.attrs.get("step_metrics", "[]"))
        if "step_response" in g:
            s = g["step_response"]
            out["step_response"] = {k: s[k][()] for k in ("t", "physical", "medium")}
            out["step_response"]["wind_speed"] = float(s.attrs["wind_speed"])
            out["step_response"]["physical_metrics"] = json.loads(s.attrs["physical_metrics"])
            out["step_response"]["medium_metrics"] = json.loads(s.attrs["medium_metrics"])
        if "tip_rms" in g:
            for name, s in g["tip_rms"].items():
                out["tip_rms"][name] = {"t": s["t"][()], "rms": s["rms"][()],
                                        "rms_total": float(s.attrs["rms_total"]),
                                        "max": float(s.attrs["max"])}
    return out
