"""Figures of the prairie, drawn from logs and results files only (never by simulating).

* :func:`posture_step`: the posture index against time when a constant wind
  starts, the medium level against the physical blades (experiments file);
* :func:`tip_rms`: the medium level's tip error against the near level per
  primitive (experiments file);
* :func:`level_map`: the level of every patch over the terrain in a run's
  last frame, with the camera (a ``slodpy run prairie`` log);
* :func:`counts`: blades per level and frame time over a run (a log);
* :func:`frame_time_vs_blades`: frame time against blades per image, per
  quality, with the source's speed table beside it (``prairie_speed.json``);
* :func:`preview_frames`: a stored frame of each log, one panel per wind.

:func:`draw_all` draws whatever a set of such files allows; ``slodpy figures``
calls it for prairie files.
"""

from __future__ import annotations

import json
import os

import numpy as np

from slodpy.figures import _figure, _style_axes, _styled, save

__all__ = ["posture_step", "tip_rms", "level_map", "counts", "frame_time_vs_blades",
           "preview_frames", "draw_all", "is_prairie_file", "is_prairie_log", "is_experiments",
           "is_speed_json", "SOURCE_SPEED"]

#: Perbet & Cani 2001 (SGI Onyx 2, rendering included): blades per image and frame rate.
SOURCE_SPEED = ((100_000, 25.0), (500_000, 12.5), (1_000_000, 8.0))

_LEVEL_COLOURS = {-1: (0.85, 0.85, 0.85), 0: (0.80, 0.25, 0.15), 1: (0.95, 0.70, 0.20),
                  2: (0.35, 0.55, 0.25)}
_LEVEL_NAMES = {-1: "culled", 0: "near", 1: "medium", 2: "far"}


def is_prairie_file(path) -> bool:
    """Is ``path`` a prairie log, experiments file or speed JSON (drawn by :func:`draw_all`)?"""
    if os.fspath(path).lower().endswith(".json"):
        return is_speed_json(path)
    return is_prairie_log(path) or is_experiments(path)


def is_prairie_log(path) -> bool:
    """Is ``path`` an HDF5 log written by ``slodpy run prairie``?"""
    import h5py

    try:
        with h5py.File(os.fspath(path), "r") as f:
            return "stats" in f and "prairie" in f
    except OSError:
        return False


def is_experiments(path) -> bool:
    """Is ``path`` a results file of :mod:`slodpy.prairie.experiments`?"""
    import h5py

    try:
        with h5py.File(os.fspath(path), "r") as f:
            return "prairie_experiments" in f
    except OSError:
        return False


def is_speed_json(path) -> bool:
    """Is ``path`` the JSON of ``benchmarks/prairie_speed.py``?"""
    try:
        with open(os.fspath(path)) as f:
            d = json.load(f)
    except (OSError, ValueError):
        return False
    return isinstance(d, dict) and "frame_time" in d and "near_blade" in d


def _experiments(x):
    from slodpy.prairie.experiments import read_results

    return read_results(x) if isinstance(x, str | os.PathLike) else x


@_styled
def posture_step(results, out=None):
    """The posture index against the physical blades' lean when a constant wind starts.

    Parameters
    ----------
    results : path or dict
        An experiments file (or :func:`~slodpy.prairie.experiments.read_results`'s dict).
    out : path, optional
        Saved as PNG and PDF when given.
    """
    r = _experiments(results)["step_response"]
    if r is None:
        raise ValueError("the results hold no step response")
    fig, axes = _figure()
    ax = axes[0, 0]
    ax.plot(r["t"], r["physical"], color="#2b6a2b", lw=1.6,
            label="near level: mean lean of physical blades")
    ax.plot(r["t"], r["medium"], color="#d98c1f", lw=1.2, ls="--",
            label="medium level: posture index")
    pm, mm = r["physical_metrics"], r["medium_metrics"]
    ax.axhline(pm["final"], color="grey", lw=0.6)
    ax.set_xlabel("time since the wind started (s)")
    ax.set_ylabel("tip lean (blade heights)")
    ax.set_title(f"a {r['wind_speed']:g} m/s wind starts: overshoot {pm['overshoot']:.0%} "
                 f"vs {mm['overshoot']:.0%}, settling {pm['settling_time']:.2f} s vs "
                 f"{mm['settling_time']:.2f} s (5 % band)")
    ax.legend(loc="lower right")
    _style_axes(ax)
    if out is not None:
        save(fig, out)
    return fig


@_styled
def tip_rms(results, out=None):
    """Blade-tip RMS distance of the medium level from the near level, per primitive."""
    runs = _experiments(results)["tip_rms"]
    if not runs:
        raise ValueError("the results hold no tip RMS runs")
    fig, axes = _figure()
    ax = axes[0, 0]
    for name, r in runs.items():
        ax.plot(r["t"], 100 * r["rms"], lw=1.2,
                label=f"{name} (run RMS {100 * r['rms_total']:.1f} %)")
    ax.axhline(10.0, color="black", lw=0.8, ls=":", label="target: 10 % of blade height")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("tip RMS, medium against near (% of blade height)")
    ax.set_ylim(bottom=0)
    ax.legend(loc="upper right")
    _style_axes(ax)
    if out is not None:
        save(fig, out)
    return fig


def _prairie_group(path):
    import h5py

    with h5py.File(os.fspath(path), "r") as f:
        if "prairie" not in f:
            raise ValueError(f"{os.fspath(path)!r} is not a prairie log (no /prairie group)")
        g = f["prairie"]
        out = {"meta": json.loads(g.attrs["meta"]), "camera": json.loads(g.attrs["camera"]),
               "extent": g.attrs["extent"][()], "patch_size": float(g.attrs["patch_size"]),
               "patch_center": g["patch_center"][()], "levels": g["levels"][()],
               "frames": {}}
        for name, s in g["frames"].items():
            out["frames"][int(name)] = ({k: s[k][()] for k in s},
                                        json.loads(s.attrs["camera"]))
        stats = {k: ds[()] for k, ds in f["stats"].items()} if "stats" in f else {}
    out["stats"] = stats
    return out


@_styled
def level_map(log, out=None):
    """The level of every patch in the last frame of a run, over the terrain, with the camera."""
    from matplotlib.collections import PolyCollection

    g = _prairie_group(log)
    c, a, lv = g["patch_center"], g["patch_size"], g["levels"]
    fig, axes = _figure((5.2, 5.0))
    ax = axes[0, 0]
    sq = np.array([[-0.5, -0.5], [0.5, -0.5], [0.5, 0.5], [-0.5, 0.5]]) * a
    polys = c[:, None, :] + sq[None]
    colours = [_LEVEL_COLOURS[int(v)] for v in lv]
    ax.add_collection(PolyCollection(polys, facecolors=colours, edgecolors="none"))
    cam = g["camera"]
    p, d = np.array(cam["position"]), np.array(cam["direction"])
    ax.plot(p[0], p[1], "k^", ms=6)
    ax.annotate("", xy=(p[0] + 4 * d[0], p[1] + 4 * d[1]), xytext=(p[0], p[1]),
                arrowprops={"arrowstyle": "->", "color": "black"})
    ext = g["extent"]
    ax.set_xlim(ext[0], ext[1])
    ax.set_ylim(ext[2], ext[3])
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    m = g["meta"]
    ax.set_title(f"levels of detail, {m['quality']} quality, {m['wind']} (last frame)")
    from matplotlib.patches import Patch

    ax.legend(handles=[Patch(color=_LEVEL_COLOURS[k], label=f"{_LEVEL_NAMES[k]} "
                             f"({int(np.count_nonzero(lv == k))} patches)")
                       for k in (0, 1, 2, -1)], loc="upper right", framealpha=0.9)
    ax.grid(False)
    if out is not None:
        save(fig, out)
    return fig


@_styled
def counts(log, out=None):
    """Blades in view per level and the frame time, over a run."""
    g = _prairie_group(log)
    st = g["stats"]
    fig, axes = _figure(nrows=2, sharex=True)
    step = np.arange(len(st["n_blades"]))
    ax = axes[0, 0]
    for k, colour in (("n_near", _LEVEL_COLOURS[0]), ("n_medium", _LEVEL_COLOURS[1]),
                      ("n_far", _LEVEL_COLOURS[2]), ("n_blades", (0.2, 0.2, 0.2))):
        ax.plot(step, st[k], color=colour, lw=1.2, label=k)
    ax.set_yscale("log")
    ax.set_ylim(bottom=max(1.0, 0.05 * max(float(np.min(st["n_near"])), 1.0)))
    ax.set_ylabel("blades in view")
    ax.legend(loc="lower right", ncols=4)
    _style_axes(ax)
    ax = axes[1, 0]
    ax.plot(step, 1e3 * st["wall_time"], color="#3b5ba5", lw=0.8)
    ax.axhline(16.0, color="black", ls=":", lw=0.8, label="16 ms")
    ax.set_ylabel("frame time (ms)")
    ax.set_xlabel("frame")
    ax.set_ylim(bottom=0)
    ax.legend(loc="upper right")
    _style_axes(ax)
    m = g["meta"]
    axes[0, 0].set_title(f"{m['quality']} quality, {m['wind']}, {m['size']:g} m field")
    if out is not None:
        save(fig, out)
    return fig


@_styled
def frame_time_vs_blades(speed_json, out=None):
    """Frame time against blades per image per quality, beside the source's speed table."""
    with open(os.fspath(speed_json)) as f:
        d = json.load(f)
    fig, axes = _figure()
    ax = axes[0, 0]
    marks = {"low": "o", "medium": "s", "high": "D"}
    for q in ("low", "medium", "high"):
        rows = sorted((r for r in d["frame_time"] if r["quality"] == q),
                      key=lambda r: r["blades_per_image"])
        if rows:
            ax.plot([r["blades_per_image"] for r in rows], [r["median_ms"] for r in rows],
                    marker=marks[q], lw=1.2, label=f"slodpy, {q} quality (median frame)")
    src = np.array(SOURCE_SPEED, dtype=float)
    ax.plot(src[:, 0], 1e3 / src[:, 1], "k*", ms=9, ls=":",
            label="Perbet & Cani 2001, SGI Onyx 2, rendering included")
    ax.axhline(16.0, color="grey", ls="--", lw=0.8, label="target: 16 ms at 1e6, high")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("blades per image")
    ax.set_ylabel("frame time (ms)")
    ax.set_title(f"animation of a frame (all levels, geometry filled); {d['threads']} cores, "
                 f"load {d['loadavg_before'][0]:.1f}, commit {d['commit'][:8]}")
    ax.legend(loc="upper left")
    _style_axes(ax)
    if out is not None:
        save(fig, out)
    return fig


@_styled
def preview_frames(logs, out=None):
    """A stored frame of each prairie log: the view, and the strips' posture map.

    The stored frame where the strips lean most (90th percentile) is shown.

    One column per log (run one log per wind primitive to compare them): on
    top the perspective preview, below the medium strips seen from above,
    coloured by their lean with arrows along it.
    """
    from slodpy.prairie.preview import camera_from_dict, posture_map, render

    if isinstance(logs, str | os.PathLike):
        logs = [logs]
    groups = [_prairie_group(p) for p in logs]
    groups = [g for g in groups if g["frames"]]
    if not groups:
        raise ValueError("no stored frames in these logs (run with --previews K > 0)")
    n = len(groups)
    def telling(g):
        def lean90(k):
            q = g["frames"][k][0].get("strip_posture")
            return float(np.percentile(np.hypot(q[:, 0], q[:, 1]), 90)) if q is not None \
                and len(q) else 0.0
        return max(g["frames"], key=lean90)

    shown = [telling(g) for g in groups]
    last = [g["frames"][k] for g, k in zip(groups, shown, strict=True)]
    vmax = max([float(np.hypot(*geom["strip_posture"].T).max()) for geom, _ in last
                if "strip_posture" in geom and len(geom["strip_posture"])] or [1e-6])
    aspect = last[0][1]["aspect"]
    w = 3.6
    fig, axes = _figure((w * n, w / aspect + w * 0.9 + 0.3), 2, n,
                        height_ratios=[1.0 / aspect, 0.9])
    sc = None
    for i, (g, k, (geom, cam)) in enumerate(zip(groups, shown, last, strict=True)):
        m = g["meta"]
        camera = camera_from_dict(cam)
        render(geom, camera, ax=axes[0, i], title=f"{m['wind']}, {m['quality']}, "
                                                  f"t = {(k + 1) * m['dt']:.2f} s")
        ax = axes[1, i]
        sc = posture_map(geom, camera, ax=ax, vmax=vmax) or sc
        ax.set_xlabel("x (m)")
        if i == 0:
            ax.set_ylabel("y (m)")
        ax.grid(False)
    if sc is not None:
        fig.colorbar(sc, ax=list(axes[1]), label="strip lean (blade heights)", shrink=0.8)
    if out is not None:
        save(fig, out)
    return fig


def draw_all(paths, out_dir) -> list[str]:
    """Draw every prairie figure the given files allow, into ``out_dir``; return the paths.

    Parameters
    ----------
    paths : sequence of path
        Prairie logs, experiments files and ``prairie_speed.json`` files, in any mix
        (other files are ignored).
    out_dir : path

    Returns
    -------
    list of str
        PNG and PDF paths: ``prairie_levels_<log>``, ``prairie_counts_<log>`` per log,
        ``prairie_previews`` for all logs, ``prairie_posture_step`` and
        ``prairie_tip_rms`` per experiments file, ``prairie_frame_time`` per speed file.
    """
    out_dir = os.fspath(out_dir)
    os.makedirs(out_dir, exist_ok=True)
    written = []

    def emit(fig, name):
        written.extend(save(fig, os.path.join(out_dir, name)))
        fig.clf()

    logs = [p for p in paths if is_prairie_log(p)]
    for p in logs:
        stem = os.path.splitext(os.path.basename(os.fspath(p)))[0]
        emit(level_map(p), f"prairie_levels_{stem}")
        emit(counts(p), f"prairie_counts_{stem}")
    if logs and any(_prairie_group(p)["frames"] for p in logs):
        emit(preview_frames(logs), "prairie_previews")
    for p in paths:
        if is_experiments(p):
            r = _experiments(p)
            suffix = "" if sum(map(is_experiments, paths)) == 1 else \
                "_" + os.path.splitext(os.path.basename(os.fspath(p)))[0]
            if r["step_response"] is not None:
                emit(posture_step(r), f"prairie_posture_step{suffix}")
            if r["tip_rms"]:
                emit(tip_rms(r), f"prairie_tip_rms{suffix}")
        elif str(p).lower().endswith(".json") and is_speed_json(p):
            emit(frame_time_vs_blades(p), "prairie_frame_time")
    return written
