"""Every figure of slodpy, drawn from logs only (never by running a simulation).

Each function takes logs (:class:`slodpy.log.Log` objects or paths), sweep
tables or benchmark JSON, draws one figure, saves it as PNG and PDF when
``out`` is given (``out`` without extension, or with ``.png``/``.pdf``: both
are written), and returns the :class:`matplotlib.figure.Figure`. Figures are
built on :class:`matplotlib.figure.Figure` directly (the Agg canvas), so no
pyplot state is touched and nothing is shown.

Colours are fixed by the kind of run (:data:`PALETTE`): full detail, SLOD with
fixed parameters, SLOD under the frame-rate controller, and the target.
:func:`draw_all` draws everything a set of files allows; ``slodpy figures``
calls it.
"""

from __future__ import annotations

import functools
import json
import os
from collections.abc import Mapping, Sequence

import numpy as np

__all__ = [
    "DPI",
    "PALETTE",
    "breadth_study",
    "clusters_and_params",
    "draw_all",
    "fidelity_front",
    "frame_rate",
    "frame_time_vs_particles",
    "maintenance_sequence",
    "nbody_accuracy",
    "pareto",
    "region_snapshot",
    "run_kind",
    "save",
]

#: One colour per kind of run, used by every figure (Okabe-Ito, colour-blind safe).
PALETTE = {
    "full": "#0072B2",        # full detail
    "fixed": "#E69F00",       # SLOD, fixed parameters
    "controlled": "#009E73",  # SLOD with the frame-rate controller
    "target": "#D55E00",      # the target frame rate / time
}
#: Further colours, for runs beyond one of each kind and for regions.
EXTRA_COLOURS = ("#CC79A7", "#56B4E9", "#7F7F7F", "#F0E442", "#000000")
#: Legend names of the kinds of run.
KIND_LABELS = {"full": "full detail", "fixed": "SLOD, fixed", "controlled": "SLOD + controller"}
#: Resolution of saved PNGs, in dots per inch.
DPI = 150
#: Default figure size in inches (width, height): 960 x 600 px at :data:`DPI`.
SIZE = (6.4, 4.0)

METRIC_LABELS = {
    "pos_rms": "RMS position error (m)",
    "pos_rms_final": "RMS position error at the end (length units)",
    "pos_max": "maximum position error (m)",
    "density_l1": "density L1 distance (0 to 2)",
    "density_l1_final": "final density L1 distance (0 to 2)",
    "landing_energy": "landing energy distance (m$^{1/2}$)",
    "landing_wasserstein": "landing Wasserstein distance (m)",
    "com_max": "centre-of-mass error (m)",
    "com_rms": "RMS centre-of-mass error (m)",
    "momentum_drift": "relative momentum error",
    "energy_drift": "relative energy error",
    "merge_dv_max": "largest merge velocity jump (m/s)",
}

_RC = {
    "font.size": 9,
    "axes.titlesize": 9,
    "axes.labelsize": 9,
    "legend.fontsize": 8,
    "xtick.labelsize": 8,
    "ytick.labelsize": 8,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "pdf.fonttype": 42,  # embed TrueType: text stays editable and searchable
}


# -- plumbing ------------------------------------------------------------------
def _log(x):
    from slodpy.log import Log, read_log

    if isinstance(x, Log):
        return x
    if isinstance(x, str | os.PathLike):
        return read_log(x)
    if hasattr(x, "stats") and hasattr(x, "snapshots"):
        return x
    raise TypeError(f"expected a Log or a path to a log, got {type(x).__name__}")


def _logs(logs):
    """A dict label -> Log from a dict, a list of logs/paths, or a single one."""
    if isinstance(logs, Mapping):
        return {str(k): _log(v) for k, v in logs.items()}
    if isinstance(logs, str | os.PathLike) or hasattr(logs, "stats"):
        logs = [logs]
    logs = [_log(x) for x in logs]
    if not logs:
        raise ValueError("no logs given")
    kinds = [run_kind(lg) for lg in logs]
    out = {}
    for lg, kind in zip(logs, kinds, strict=True):
        label = KIND_LABELS[kind]
        if kinds.count(kind) > 1 or label in out:
            label = f"{label} ({os.path.splitext(os.path.basename(lg.path))[0]})"
        out[label] = lg
    return out


def run_kind(log) -> str:
    """``"controlled"``, ``"fixed"`` or ``"full"``: what kind of run a log holds.

    A log with controller stats (``ctrl_*``) is controlled; one with
    ``n_clusters`` is SLOD with fixed parameters; any other is full detail.
    """
    stats = _log(log).stats
    if any(k.startswith("ctrl_") for k in stats):
        return "controlled"
    if "n_clusters" in stats:
        return "fixed"
    return "full"


def _colours(labelled):
    """A colour per label: the kind's colour for the first of each kind, then extras."""
    used, extra, out = set(), iter(EXTRA_COLOURS * 4), {}
    for label, lg in labelled.items():
        kind = run_kind(lg)
        if kind not in used:
            used.add(kind)
            out[label] = PALETTE[kind]
        else:
            out[label] = next(extra)
    return out


def _styled(fn):
    """Run a drawing function under the house style (fonts, grid, spines)."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        import matplotlib

        with matplotlib.rc_context(_RC):
            return fn(*args, **kwargs)

    return wrapper


def _figure(size=SIZE, nrows=1, ncols=1, **kw):
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, dpi=100, layout="constrained")
    axes = fig.subplots(nrows, ncols, squeeze=False, **kw)
    return fig, axes


def _style_axes(ax):
    ax.grid(True, alpha=0.3)
    ax.spines["top"].set_visible(False)
    ax.spines["right"].set_visible(False)


def save(fig, out, dpi=DPI) -> list[str]:
    """Write ``fig`` as ``<out>.png`` and ``<out>.pdf``; return the two paths.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
    out : str or os.PathLike
        Path with or without a ``.png``/``.pdf`` extension; folders are created.
    dpi : int
        PNG resolution (the PNG is ``figsize * dpi`` pixels exactly).
    """
    import matplotlib

    stem = os.fspath(out)
    root, ext = os.path.splitext(stem)
    if ext.lower() in (".png", ".pdf"):
        stem = root
    folder = os.path.dirname(stem)
    if folder:
        os.makedirs(folder, exist_ok=True)
    paths = [stem + ".png", stem + ".pdf"]
    with matplotlib.rc_context(_RC):
        fig.savefig(paths[0], dpi=dpi, metadata={"Software": None})
        fig.savefig(paths[1], metadata={"CreationDate": None, "Creator": None})
    return paths


def _finish(fig, out):
    if out is not None:
        save(fig, out)
    return fig


def _axes(ax, size=SIZE):
    if ax is None:
        fig, axes = _figure(size)
        return fig, axes[0, 0]
    _style_axes(ax)
    return ax.figure, ax


def _rolling_mean(y, k):
    """Trailing mean over up to ``k`` samples (shorter at the start)."""
    y = np.asarray(y, dtype=np.float64)
    if k <= 1 or len(y) == 0:
        return y
    c = np.concatenate([[0.0], np.cumsum(y)])
    i = np.arange(1, len(y) + 1)
    lo = np.maximum(i - k, 0)
    return (c[i] - c[lo]) / (i - lo)


def _stat(log, name):
    v = log.stats.get(name)
    if v is None:
        return None
    v = np.asarray(v, dtype=np.float64)
    if log.stats[name].dtype.kind == "i":
        v = np.where(log.stats[name] < 0, np.nan, v)  # the recorder's -1 fill
    return v


def _target_fps(logs, target_fps):
    if target_fps is not None:
        return float(target_fps)
    for lg in logs.values():
        for name, inv in (("target_fps", False), ("target_frame_time", True)):
            v = _stat(lg, name)
            if v is not None and np.isfinite(v).any():
                x = float(np.nanmedian(v))
                return 1.0 / x if inv and x > 0 else (x if not inv else None)
    return None


# -- frame rate ----------------------------------------------------------------
@_styled
def frame_rate(logs, target_fps=None, *, smooth=5, ax=None, out=None):
    """Frame rate over simulated time, one line per run, and the target.

    Parameters
    ----------
    logs : dict of str to Log or path, or list of logs/paths
        Labelled runs (labels are made from the kind of run for a list).
    target_fps : float, optional
        Target frame rate in frames/s; by default the logs' ``target_fps`` or
        ``1 / target_frame_time`` stat, if any.
    smooth : int
        Trailing mean of the step wall time over this many steps.
    ax : matplotlib Axes, optional
    out : str or os.PathLike, optional
        Save PNG and PDF here.

    Returns
    -------
    matplotlib.figure.Figure
    """
    labelled = _logs(logs)
    colours = _colours(labelled)
    fig, ax = _axes(ax)
    for label, lg in labelled.items():
        t, w = _stat(lg, "time"), _stat(lg, "wall_time")
        if t is None or w is None:
            continue
        w = _rolling_mean(w, int(smooth))
        fps = np.where(w > 0, 1.0 / np.where(w > 0, w, 1.0), np.nan)
        ax.plot(t, fps, color=colours[label], lw=1.4, label=label)
    target = _target_fps(labelled, target_fps)
    if target is not None:
        ax.axhline(target, color=PALETTE["target"], ls="--", lw=1.2,
                   label=f"target ({target:.3g} frames/s)")
    ax.set_xlabel("simulated time (s)")
    ax.set_ylabel("frame rate (frames/s)")
    ax.set_ylim(bottom=0)
    ax.set_title("Frame rate over time")
    ax.legend(loc="best", frameon=False)
    return _finish(fig, out)


@_styled
def frame_time_vs_particles(logs, *, ax=None, out=None, target_fps=None):
    """Step wall time against the number of alive particles, one series per run.

    Parameters
    ----------
    logs : dict of str to Log or path, or list of logs/paths
    ax : matplotlib Axes, optional
    out : str or os.PathLike, optional
    target_fps : float, optional
        Draws the target frame time ``1 / target_fps``.

    Returns
    -------
    matplotlib.figure.Figure
    """
    labelled = _logs(logs)
    colours = _colours(labelled)
    fig, ax = _axes(ax)
    any_positive = False
    for label, lg in labelled.items():
        n, w = _stat(lg, "n_particles"), _stat(lg, "wall_time")
        if n is None or w is None:
            continue
        ok = (n > 0) & (w > 0)
        any_positive |= bool(ok.any())
        ax.plot(n[ok], 1e3 * w[ok], ".", ms=2.5, color=colours[label], label=label, alpha=0.7)
    target = _target_fps(labelled, target_fps)
    if target is not None and target > 0:
        ax.axhline(1e3 / target, color=PALETTE["target"], ls="--", lw=1.2,
                   label=f"target ({1e3 / target:.3g} ms)")
    if any_positive:
        ax.set_xscale("log")
        ax.set_yscale("log")
    ax.set_xlabel("alive particles")
    ax.set_ylabel("frame time (ms)")
    ax.set_title("Frame time against particle count")
    ax.legend(loc="best", frameon=False, markerscale=3)
    return _finish(fig, out)


# -- clusters and controller ------------------------------------------------------
@_styled
def clusters_and_params(log, *, out=None, size=(6.4, 5.6)):
    """Bodies, clusters and the controller's parameters over simulated time.

    Top: alive particles, bodies stepped and clusters. Middle: the
    controller's maximum cluster size and maximum breadth (m). Bottom: the
    controller's mean frame time against its target (ms). Panels whose stats
    the log lacks say so.

    Parameters
    ----------
    log : Log or path
    out : str or os.PathLike, optional
    size : (float, float)
        Figure size in inches.

    Returns
    -------
    matplotlib.figure.Figure
    """
    lg = _log(log)
    fig, axes = _figure(size, nrows=3, sharex=True)
    a0, a1, a2 = axes[:, 0]
    t = _stat(lg, "time")
    if t is None:
        t = np.arange(lg.n_steps, dtype=np.float64)
    kind = run_kind(lg)
    for name, label, colour, ls in (
            ("n_particles", "alive particles", PALETTE["full"], "-"),
            ("n_entities", "bodies stepped", PALETTE[kind if kind != "full" else "fixed"], "-"),
            ("n_clusters", "clusters", EXTRA_COLOURS[0], "--")):
        v = _stat(lg, name)
        if v is not None:
            a0.plot(t, v, color=colour, ls=ls, lw=1.3, label=label)
    a0.set_ylabel("count")
    if all(np.nanmin(ln.get_ydata()) > 0 for ln in a0.lines if len(ln.get_ydata())):
        a0.set_yscale("log")
    a0.legend(loc="best", frameon=False)
    a0.set_title("Clusters and controller parameters")

    size_v, breadth = _stat(lg, "ctrl_max_cluster_size"), _stat(lg, "ctrl_max_breadth")
    if size_v is None and breadth is None:
        a1.text(0.5, 0.5, "no controller in this log", ha="center", va="center",
                transform=a1.transAxes, color="0.4")
    if size_v is not None:
        a1.plot(t, size_v, color=PALETTE["controlled"], lw=1.3, label="max cluster size")
        a1.set_ylabel("max cluster size\n(particles)")
    if breadth is not None:
        b_ax = a1.twinx() if size_v is not None else a1
        b_ax.plot(t, breadth, color=EXTRA_COLOURS[0], lw=1.3, ls="--", label="max breadth")
        b_ax.set_ylabel("max breadth (m)")
        if b_ax is not a1:
            b_ax.grid(False)
            h1, l1 = a1.get_legend_handles_labels()
            h2, l2 = b_ax.get_legend_handles_labels()
            a1.legend(h1 + h2, l1 + l2, loc="best", frameon=False)
    if size_v is not None and breadth is None:
        a1.legend(loc="best", frameon=False)

    mft, tft = _stat(lg, "ctrl_mean_frame_time"), _stat(lg, "target_frame_time")
    w = _stat(lg, "wall_time")
    if w is not None:
        a2.plot(t, 1e3 * w, color="0.6", lw=0.8, label="step wall time")
    if mft is not None:
        a2.plot(t, 1e3 * mft, color=PALETTE["controlled"], lw=1.3, label="controller mean")
    if tft is not None:
        a2.plot(t, 1e3 * tft, color=PALETTE["target"], ls="--", lw=1.2, label="target")
    a2.set_ylabel("frame time (ms)")
    a2.set_xlabel("simulated time (s)")
    a2.legend(loc="best", frameon=False)
    return _finish(fig, out)


# -- regions and clusters in space ---------------------------------------------
def _first_step_indices(path):
    """``{series name: record index of its first row}`` (series may start late)."""
    import h5py

    out = {}

    def visit(name, obj):
        if isinstance(obj, h5py.Dataset):
            out[name] = int(obj.attrs.get("first_step_index", 0))

    try:
        with h5py.File(path, "r") as f:
            if "series" in f:
                f["series"].visititems(visit)
    except OSError:
        pass
    return out


def _region_rows(lg, step):
    """``{name: row}`` of every region series at the given step (rows tolerate NaN padding)."""
    regions = {}
    names = [k for k in lg.series if k.startswith(("region/", "region."))]
    if not names:
        return regions
    first = _first_step_indices(lg.path) if hasattr(lg, "path") else {}
    steps = _stat(lg, "step")
    k = None
    if steps is not None:
        hit = np.flatnonzero(steps == step)
        k = int(hit[0]) if len(hit) else None
    for name in names:
        arr = np.asarray(lg.series[name], dtype=np.float64)
        if arr.ndim != 2 or not len(arr):
            continue
        row = k - first.get(name, 0) if k is not None else len(arr) - 1
        row = min(max(row, 0), len(arr) - 1)
        regions[name[len("region."):]] = arr[row]
    return regions


#: Columns of a region row as written by ``RegionSet.log_rows`` (slodpy.slod.regions).
REGION_LOG_COLUMNS = ("step", "region_id", "priority", "kind", "d", "c0", "c1", "c2",
                      "e0", "e1", "e2", "max_cluster_size", "max_breadth")


def _parse_region(row, d):
    """(kind, centre, half-extents or radius, max size, max breadth) from a region row.

    Two layouts are read. ``RegionSet.log_rows``: 13 columns as
    :data:`REGION_LOG_COLUMNS`, kind 1 box, 2 sphere, 0 background (no shape:
    None). Otherwise ``[kind (0 box, 1 sphere), centre (d), half-extents (d)
    or radius, max cluster size, max breadth]``. Returns None for rows that
    describe no shape or are too short.
    """
    row = np.asarray(row, dtype=np.float64)
    if len(row) == len(REGION_LOG_COLUMNS):
        c = dict(zip(REGION_LOG_COLUMNS, row, strict=True))
        if not np.isfinite(c["kind"]) or int(c["kind"]) not in (1, 2):
            return None
        dd = int(c["d"]) if np.isfinite(c["d"]) and int(c["d"]) in (2, 3) else d
        centre = row[5:5 + dd]
        shape = row[8:8 + dd] if int(c["kind"]) == 1 else row[8:9]
        return (0 if int(c["kind"]) == 1 else 1, centre, shape, c["max_cluster_size"],
                c["max_breadth"])
    row = row[np.isfinite(row)] if np.isnan(row).any() else row
    if len(row) < 1 + d + 1:
        return None
    kind = int(round(row[0]))
    centre = row[1:1 + d]
    if kind == 0:
        if len(row) < 1 + 2 * d:
            return None
        shape = row[1 + d:1 + 2 * d]
        rest = row[1 + 2 * d:]
    else:
        shape = row[1 + d:2 + d]
        rest = row[2 + d:]
    max_size = rest[0] if len(rest) > 0 else np.nan
    max_breadth = rest[1] if len(rest) > 1 else np.nan
    return kind, centre, shape, max_size, max_breadth


def _snap_at(lg, index):
    snaps = lg.snapshots
    if not snaps:
        raise ValueError(f"log {getattr(lg, 'path', '')!r} has no snapshots to draw")
    try:
        return snaps[index]
    except IndexError:
        raise ValueError(f"snapshot index {index} out of range: the log has "
                         f"{len(snaps)} snapshots") from None


def _label_colours(labels):
    """Neighbouring cluster ids get unrelated colours from a 20-colour cycle."""
    import matplotlib

    cmap = matplotlib.colormaps["tab20"]
    return cmap(((np.asarray(labels, dtype=np.int64) * 7) % 20) / 19.0)


def _draw_snapshot(ax, lg, snap, axes, max_points, legend=True, adjustable="datalim"):
    from matplotlib.collections import LineCollection
    from matplotlib.patches import Circle, Rectangle

    pos = np.asarray(snap["pos"], dtype=np.float64)
    d = pos.shape[1] if pos.ndim == 2 else 3
    ax0, ax1 = (a % d for a in axes)
    keys = snap.keys()
    idx = np.arange(len(pos))
    if len(idx) > max_points:  # a reproducible thinning: every k-th particle
        idx = idx[:: int(np.ceil(len(idx) / max_points))]
    if "labels" in keys and len(pos):
        labels = np.asarray(snap["labels"])[idx]
        colours = _label_colours(labels)
        n_clusters = len(np.unique(np.asarray(snap["labels"])))
    else:
        colours = PALETTE["full"]
        n_clusters = None
    if len(pos):
        ax.scatter(pos[idx, ax0], pos[idx, ax1], s=2.0, c=colours, linewidths=0, rasterized=True)
    if "cells" in keys:
        cells = np.asarray(snap["cells"], dtype=np.float64)
        if cells.ndim == 3 and cells.shape[1] == 2 and len(cells):
            lo, hi = cells[:, 0, [ax0, ax1]], cells[:, 1, [ax0, ax1]]
            corners = np.stack([lo, np.column_stack([hi[:, 0], lo[:, 1]]), hi,
                                np.column_stack([lo[:, 0], hi[:, 1]]), lo], axis=1)
            ax.add_collection(LineCollection(corners, colors="0.55", linewidths=0.4,
                                             label="grid cells / kd leaves"))
    for i, (name, row) in enumerate(_region_rows(lg, snap.step).items()):
        parsed = _parse_region(row, d)
        if parsed is None:
            continue
        kind, centre, shape, max_size, max_breadth = parsed
        colour = EXTRA_COLOURS[i % len(EXTRA_COLOURS)]
        text = f"{name}"
        if np.isfinite(max_size):
            text += f": size \u2264 {max_size:g}"
        if np.isfinite(max_breadth):
            text += f", breadth \u2264 {max_breadth:.3g} m"
        if kind == 0:
            patch = Rectangle((centre[ax0] - shape[ax0], centre[ax1] - shape[ax1]),
                              2 * shape[ax0], 2 * shape[ax1], fill=False, ec=colour, lw=1.4,
                              ls="--", label=text)
        else:
            patch = Circle((centre[ax0], centre[ax1]), shape[0], fill=False, ec=colour, lw=1.4,
                           ls="--", label=text)
        ax.add_patch(patch)
    names = "xyz"
    ax.set_xlabel(f"{names[ax0]} (m)")
    ax.set_ylabel(f"{names[ax1]} (m)")
    ax.set_aspect("equal", adjustable=adjustable)
    ax.autoscale_view()
    if legend and ax.get_legend_handles_labels()[0]:
        ax.legend(loc="upper right", frameon=True, framealpha=0.8)
    return n_clusters


@_styled
def region_snapshot(log, index=-1, axes=(0, 2), *, max_points=200_000, ax=None, out=None):
    """Particles coloured by cluster, region outlines, grid cells and kd splits.

    Parameters
    ----------
    log : Log or path
    index : int
        Which snapshot (-1: the last).
    axes : (int, int)
        Coordinates to project on (0, 2: x across, z up).
    max_points : int
        Draw at most this many particles (every k-th one beyond).
    ax : matplotlib Axes, optional
    out : str or os.PathLike, optional

    Returns
    -------
    matplotlib.figure.Figure

    Notes
    -----
    Region rows are read from the ``region/<name>`` series at the snapshot's
    step as ``[kind (0 box, 1 sphere), centre (d), half-extents (d) or radius,
    max cluster size, max breadth]``; shorter rows are drawn as far as they go.
    """
    lg = _log(log)
    snap = _snap_at(lg, index)
    fig, ax = _axes(ax, size=(6.4, 4.8))
    n_clusters = _draw_snapshot(ax, lg, snap, axes, int(max_points))
    title = f"Step {snap.step}, t = {snap.time:.3g} s"
    if n_clusters is not None:
        title += f", {n_clusters} clusters"
    ax.set_title(title)
    return _finish(fig, out)


def _max_size_at(lg, step):
    steps = _stat(lg, "step")
    for name in ("ctrl_max_cluster_size", "max_cluster_size"):
        v = _stat(lg, name)
        if v is not None and steps is not None:
            hit = np.flatnonzero(steps == step)
            if len(hit) and np.isfinite(v[hit[0]]):
                return v[hit[0]]
    rows = _region_rows(lg, step)
    bg = rows.get("background")
    if bg is not None and len(bg) == len(REGION_LOG_COLUMNS) and np.isfinite(bg[11]):
        return bg[11]  # the background region's limit holds for most of space
    for row in rows.values():
        p = _parse_region(row, 3) or _parse_region(row, 2)
        if p is not None and np.isfinite(p[3]):
            return p[3]
    return None


@_styled
def maintenance_sequence(log, steps=None, axes=(0, 2), *, ncols=4, max_panels=8,
                         max_points=50_000, out=None):
    """Small multiples of the clusters over consecutive snapshots.

    Drawn to show the incremental maintenance at work, e.g. when the maximum
    cluster size switches from 4 to 2: clusters split and regroup from one
    panel to the next. Every panel shares the same limits.

    Parameters
    ----------
    log : Log or path
    steps : sequence of int, optional
        Steps of the snapshots to draw (by default up to ``max_panels``
        snapshots evenly spread over the log).
    axes : (int, int)
        Coordinates to project on.
    ncols : int
        Panels per row.
    max_panels : int
    max_points : int
        Particles per panel at most.
    out : str or os.PathLike, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    lg = _log(log)
    snaps = lg.snapshots
    if not snaps:
        raise ValueError(f"log {lg.path!r} has no snapshots to draw")
    if steps is None:
        pick = np.unique(np.linspace(0, len(snaps) - 1, min(len(snaps), max_panels)).astype(int))
        chosen = [snaps[i] for i in pick]
    else:
        by_step = {s.step: s for s in snaps}
        missing = [s for s in steps if s not in by_step]
        if missing:
            raise ValueError(f"no snapshot at steps {missing}; stored: {sorted(by_step)}")
        chosen = [by_step[s] for s in steps]
    ncols = max(1, min(int(ncols), len(chosen)))
    nrows = int(np.ceil(len(chosen) / ncols))
    # one set of limits for all panels, and panels shaped like the data (equal axes)
    pts = [np.asarray(s["pos"], dtype=np.float64) for s in chosen]
    pts = [p for p in pts if p.ndim == 2 and len(p)]
    d = pts[0].shape[1] if pts else 3
    a0, a1 = (a % d for a in axes)
    if pts:
        allp = np.concatenate([p[:, [a0, a1]] for p in pts])
        lo, hi = allp.min(axis=0), allp.max(axis=0)
    else:
        lo, hi = np.zeros(2), np.ones(2)
    span = np.where(hi - lo > 0, hi - lo, 1.0)
    lo, hi = lo - 0.05 * span, hi + 0.05 * span
    aspect = float(np.clip((hi[1] - lo[1]) / (hi[0] - lo[0]), 0.3, 3.0))
    panel = 2.2
    fig, grid = _figure((panel * ncols + 0.6, (panel * aspect + 0.8) * nrows + 0.4),
                        nrows=nrows, ncols=ncols)
    for k, ax in enumerate(grid.ravel()):
        if k >= len(chosen):
            ax.set_visible(False)
            continue
        s = chosen[k]
        n_clusters = _draw_snapshot(ax, lg, s, axes, int(max_points), legend=False,
                                    adjustable="box")
        title = f"step {s.step}"
        m = _max_size_at(lg, s.step)
        if m is not None:
            title += f", max size {m:g}"
        if n_clusters is not None:
            title += f"\n{n_clusters} clusters"
        ax.set_title(title, fontsize=8)
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        if k % ncols:
            ax.set_ylabel("")
            ax.tick_params(labelleft=False)
        if k < len(chosen) - ncols:
            ax.set_xlabel("")
            ax.tick_params(labelbottom=False)
    fig.suptitle("Cluster maintenance, snapshot by snapshot", fontsize=9)
    return _finish(fig, out)


# -- sweeps ----------------------------------------------------------------------------
def _params_text(row, names):
    parts = []
    for k in names:
        v = row.get(k)
        if isinstance(v, float):
            v = f"{v:.3g}"
        parts.append(f"{k.split('.')[-1]}={v}")
    return ", ".join(parts)


@_styled
def pareto(result, error="pos_rms", *, annotate=True, ax=None, out=None):
    """Speed against error of a sweep, with its Pareto front.

    Parameters
    ----------
    result : SweepResult or path to a saved sweep table
    error : str
        The metric column on the error axis (see
        :func:`slodpy.metrics.compare`).
    annotate : bool
        Label the front's points with their settings.
    ax : matplotlib Axes, optional
    out : str or os.PathLike, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    from slodpy.sweep import SweepResult, read_sweep

    res = result if isinstance(result, SweepResult) else read_sweep(result)
    fig, ax = _axes(ax)
    if not res.rows:
        raise ValueError("the sweep has no rows to draw")
    s, e = res.column("speedup"), res.column(error)
    ok = np.isfinite(s) & np.isfinite(e)
    motion = [r.get("motion") or "rigid" for r in res.rows]
    modes = [m for m in ("rigid", "drift", "affine") if any(
        mm == m and k for mm, k in zip(motion, ok, strict=True))]
    if "motion" in res.param_names and len(modes) > 1:
        for m, marker in zip(modes, "osD", strict=False):
            sel = ok & np.array([mm == m for mm in motion])
            ax.plot(s[sel], e[sel], marker, ms=5, alpha=0.8, label=f"SLOD, {m} motion")
    else:
        ax.plot(s[ok], e[ok], "o", color=PALETTE["fixed"], ms=5, alpha=0.8,
                label="SLOD settings")
    # the baselines say what an error is worth: reference lines, not points
    for (name, val), ls in zip(res.baselines(error).items(), ("--", "-.", ":"), strict=False):
        if np.isfinite(val):
            ax.axhline(val, color="0.45", ls=ls, lw=1.0, label=f"{name} baseline")
    front = res.pareto_front(error=error)
    if front:
        ax.plot(s[front], e[front], "-", color="0.2", lw=1.2, label="Pareto front")
        if annotate:
            for i in front:
                ax.annotate(_params_text(res.rows[i], res.param_names), (s[i], e[i]),
                            textcoords="offset points", xytext=(4, 4), fontsize=6, color="0.25")
    ax.axvline(1.0, color=PALETTE["full"], ls=":", lw=1.2, label="full detail (1\u00d7, exact)")
    if ok.any() and np.all(s[ok] > 0):
        ax.set_xscale("log")
    pos = e[ok][e[ok] > 0]
    if len(pos) > 1 and pos.max() / pos.min() > 100:
        ax.set_yscale("symlog", linthresh=float(pos.min()))
    ax.set_xlabel("speedup over full detail (\u00d7, median step time)")
    ax.set_ylabel(METRIC_LABELS.get(error, error))
    scene = res.meta.get("scene", "")
    n = res.meta.get("n")
    ax.set_title(f"Speed against error: {scene}" + (f", n = {n:g}" if n else ""))
    ax.legend(loc="best", frameon=False)
    return _finish(fig, out)


def _json_dict(path):
    """The JSON object in ``path``, or None if it is unreadable or not an object."""
    try:
        with open(os.fspath(path)) as fh:
            doc = json.load(fh)
    except (OSError, ValueError):
        return None
    return doc if isinstance(doc, dict) else None


def _is_fidelity(doc):
    """Is ``doc`` (a loaded JSON object) a results file of ``benchmarks/fidelity.py``?"""
    return doc is not None and "errors" in doc and "error_run" in doc


_FIDELITY_METRIC = {"galaxy": "pos_rms_final", "smoke": "density_l1", "fountain": "density_l1"}


@_styled
def fidelity_front(results, error=None, *, ax=None, out=None):
    """Speed against error of every SLOD arm of ``benchmarks/fidelity.py``, by motion mode,
    with the frozen, ballistic and floor baselines as reference lines.

    Parameters
    ----------
    results : str, os.PathLike, dict, or a list of them
        Results files (or their loaded dicts) of one scene; several files are
        drawn together (e.g. a grid and its coarser extension).
    error : str, optional
        The error column (the scene's headline metric by default:
        ``pos_rms_final`` for the galaxy, ``density_l1`` otherwise).
    ax : matplotlib Axes, optional
    out : str or os.PathLike, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    docs = results if isinstance(results, list | tuple) else [results]
    loaded = []
    for d in docs:
        if isinstance(d, dict):
            loaded.append(d)
        else:
            with open(os.fspath(d)) as fh:
                loaded.append(json.load(fh))
    if not loaded:
        raise ValueError("no fidelity results to draw")
    scene = loaded[0]["meta"]["scene"]
    error = error or _FIDELITY_METRIC.get(scene, "density_l1")
    fig, ax = _axes(ax)
    points = {}
    base = {}
    for doc in loaded:
        speed = doc.get("speed_run", doc["error_run"])
        for label, row in doc["errors"].items():
            if label in ("frozen", "ballistic", "floor"):
                base.setdefault(label, row.get(error, np.nan))
                continue
            mode = label.split()[0]
            s = speed["arms"][label]["speedup_step"]
            points.setdefault(mode, []).append((s, row.get(error, np.nan), label))
    known = ("rigid", "drift", "affine")
    rank = {m: known.index(m) if m in known else len(known) for m in points}
    for (mode, pts), marker in zip(sorted(points.items(), key=lambda kv: rank[kv[0]]), "osD^",
                                   strict=False):
        pts.sort()
        xs = [p[0] for p in pts]
        ys = [p[1] for p in pts]
        line, = ax.plot(xs, ys, marker + "-", ms=5, lw=1.0, label=f"{mode} motion")
        if mode != "drift":  # drift sits between the two: its settings read off theirs
            below_x = None  # x of the last label put under its point
            for x, y, lab in pts:
                # two short lines under the point: clear of the baselines just above
                # rigid's points and of the next setting's label; a point within a
                # fifth (in speed) of the last one labelled there gets its label
                # further down and right, tied to it by a thin line, or the two
                # labels would run together
                crowded = below_x is not None and x < 1.2 * below_x
                ax.annotate(lab.split(" ", 1)[1].replace(" ", "\n"), (x, y),
                            textcoords="offset points", xytext=(10, -24) if crowded else (4, -4),
                            va="top", fontsize=6, color=line.get_color(),
                            arrowprops=dict(arrowstyle="-", lw=0.5, color=line.get_color(),
                                            shrinkA=0, shrinkB=3) if crowded else None)
                if not crowded:
                    below_x = x
    errs = [p[1] for pts in points.values() for p in pts if np.isfinite(p[1]) and p[1] > 0]
    low = min(errs) / 3 if errs else None
    for (name, val), ls in zip(base.items(), ("--", "-.", ":"), strict=False):
        if not np.isfinite(val):
            continue
        if low is not None and val < low:  # off the scale: say it rather than squash the plot
            ax.plot([], [], color="0.45", ls=ls, lw=1.0,
                    label=f"{name} baseline {val:.2g} (below the axis)")
        else:
            ax.axhline(val, color="0.45", ls=ls, lw=1.0, label=f"{name} baseline")
    ax.axvline(1.0, color=PALETTE["full"], ls=":", lw=1.0, label="full detail (1\u00d7)")
    ax.set_xscale("log")
    ax.set_yscale("log")
    lo, hi = ax.get_ylim()
    ax.set_ylim(lo / 1.5, hi)  # room under the lowest point for its two-line label
    sp = loaded[0].get("speed_run", loaded[0]["error_run"])
    ax.set_xlabel(f"speed-up per step over full detail (\u00d7, n = {sp['n']:.0e}, "
                  f"interleaved)")
    ax.set_ylabel(METRIC_LABELS.get(error, error) + f" (n = {loaded[0]['error_run']['n']:.0e})")
    ax.set_title(f"What a SLOD speed-up is worth: {scene}")
    ax.legend(loc="best", frameon=False, fontsize=7)
    return _finish(fig, out)


def _is_breadth(doc):
    """Is ``doc`` (a loaded JSON object) a results file of ``benchmarks/smoke_breadth.py``?"""
    return doc is not None and doc.get("kind") == "slod_breadth"


@_styled
def breadth_study(result, error="density_l1", *, out=None, size=(9.6, 3.8)):
    """Error and speed-up of SLOD arms against their breadth limit B, one series per K.

    Draws a results file of ``benchmarks/smoke_breadth.py``: left, the error
    against full detail over ``max_breadth`` with the frozen, ballistic and
    floor baselines and twice the floor as reference lines; right, the
    per-step speed-up over ``max_breadth`` with full detail (1x). Both have a
    vertical line at the finest wavelength of the scene's forces when the
    file gives one.

    Parameters
    ----------
    result : str, os.PathLike or dict
        The results file (or its loaded dict): ``settings`` (label ->
        ``max_cluster_size``, ``max_breadth`` in m), ``arms`` (label ->
        ``speedup_step`` and ``errors``), ``baselines`` (``frozen``,
        ``ballistic``, ``floor`` -> errors), ``n``, and optionally
        ``finest_wavelength`` (m) and ``meta.scene``.
    error : str
        The error column, density L1 by default.
    out : str or os.PathLike, optional
    size : tuple of float
        Figure size in inches.

    Returns
    -------
    matplotlib.figure.Figure
    """
    if isinstance(result, Mapping):
        doc = result
    else:
        with open(os.fspath(result)) as fh:
            doc = json.load(fh)
    if not doc.get("arms"):
        raise ValueError("the breadth study has no arms to draw")
    series = {}
    for label, row in doc["arms"].items():
        st = doc["settings"][label]
        series.setdefault(int(st["max_cluster_size"]), []).append(
            (float(st["max_breadth"]), row["errors"].get(error, np.nan), row["speedup_step"]))
    fig, axes = _figure(size, 1, 2)
    ax_e, ax_s = axes[0]
    for (k, pts), marker in zip(sorted(series.items(), key=lambda kv: -len(kv[1])), "osD^v<>",
                                strict=False):
        pts.sort()
        b = [p[0] for p in pts]
        style = "-" if len(pts) > 1 else ""
        ax_e.plot(b, [p[1] for p in pts], marker + style, ms=5, lw=1.0, label=f"K = {k}")
        ax_s.plot(b, [p[2] for p in pts], marker + style, ms=5, lw=1.0, label=f"K = {k}")
    base = doc.get("baselines", {})
    for (name, ls) in (("frozen", "--"), ("ballistic", "-."), ("floor", ":")):
        val = base.get(name, {}).get(error, np.nan)
        if np.isfinite(val):
            ax_e.axhline(val, color="0.45", ls=ls, lw=1.0, label=f"{name} baseline")
    floor = base.get("floor", {}).get(error, np.nan)
    if np.isfinite(floor):
        ax_e.axhline(2 * floor, color=PALETTE["target"], ls=":", lw=1.0, label="twice the floor")
    ax_s.axhline(1.0, color=PALETTE["full"], ls=":", lw=1.0, label="full detail (1\u00d7)")
    target = doc.get("target_speedup")
    if target:
        ax_s.axhline(target, color=PALETTE["target"], ls="--", lw=1.0,
                     label=f"target ({target:g}\u00d7)")
    from matplotlib.ticker import FuncFormatter, NullFormatter

    plain = FuncFormatter(lambda v, _: f"{v:g}")
    lam = doc.get("finest_wavelength")
    breadths = sorted({p[0] for pts in series.values() for p in pts})
    for ax in (ax_e, ax_s):
        if lam:
            ax.axvline(lam, color="0.3", ls="-", lw=0.8, alpha=0.6,
                       label=f"finest eddy wavelength ({lam:.3g} m)")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xticks(breadths)
        for axis in (ax.xaxis, ax.yaxis):
            axis.set_major_formatter(plain)
            axis.set_minor_formatter(NullFormatter())
        ax.set_xlabel("breadth limit B = max_breadth (m)")
        ax.legend(loc="best", frameon=False, fontsize=6)
    ax_s.set_yticks([t for t in (0.25, 0.5, 1, 2, 5, 10, 20) if
                     min(p[2] for pts in series.values() for p in pts) / 1.5 <= t
                     <= max([p[2] for pts in series.values() for p in pts] + [target or 0]) * 1.5])
    scene = doc.get("meta", {}).get("scene", "")
    ax_e.set_ylabel(METRIC_LABELS.get(error, error) + f" (n = {doc['n']:.0e})")
    ax_s.set_ylabel(f"speed-up per step over full detail (\u00d7, n = {doc['n']:.0e})")
    ax_e.set_title(f"{scene}: error against the breadth limit".lstrip(": "))
    ax_s.set_title(f"{scene}: speed-up against the breadth limit".lstrip(": "))
    return _finish(fig, out)


# -- n-body accuracy ----------------------------------------------------------------
_ERR_KEYS = ("p99_err", "p99", "err_p99", "rel_err_p99", "error_p99", "p99_rel_err",
             "rel_error_p99", "error", "rel_error", "median_err", "median", "err_median", "rms")
_TIME_KEYS = ("time", "seconds", "time_s", "wall_time", "t", "median_time", "mean",
              "seconds_per_call")
_N_KEYS = ("N", "n", "n_particles", "n_bodies")
_GROUP_KEYS = ("method", "code", "impl", "implementation", "label", "name", "backend")


def _records(obj):
    """Every list of flat records (dicts) found anywhere in a JSON document."""
    found = []
    if isinstance(obj, list):
        if obj and all(isinstance(r, dict) for r in obj):
            found.append(obj)
        for r in obj:
            if isinstance(r, dict | list):
                found.extend(_records(r))
    elif isinstance(obj, dict):
        lists = {k: v for k, v in obj.items() if isinstance(v, list) and v
                 and all(isinstance(x, int | float) or x is None for x in v)}
        lengths = {len(v) for v in lists.values()}
        if len(lists) >= 2 and len(lengths) == 1:  # columnar: {"theta": [...], "p99": [...]}
            n = lengths.pop()
            found.append([{k: v[i] for k, v in lists.items()} | {
                k: v for k, v in obj.items() if isinstance(v, str)} for i in range(n)])
        for k, v in obj.items():
            if isinstance(v, dict | list):
                sub = _records(v)
                for recs in sub:  # a group name from the enclosing key, if none inside
                    for r in recs:
                        if isinstance(r, dict):
                            r.setdefault("_group", k)
                found.extend(sub)
    return found


def _pick(rec, keys):
    for k in keys:
        if k in rec and isinstance(rec[k], int | float) and not isinstance(rec[k], bool):
            return k, float(rec[k])
    return None, None


def _group(rec):
    name = next((rec[k] for k in _GROUP_KEYS if isinstance(rec.get(k), str)),
                rec.get("_group", "slodpy"))
    return name + " quadrupole" if rec.get("quadrupole") is True else name


@_styled
def nbody_accuracy(sources, *, out=None, size=(7.2, 3.4)):
    """Barnes-Hut force error against the opening angle, and time against N.

    Parameters
    ----------
    sources : path, dict, or list of them
        JSON written by ``benchmarks/nbody_scaling.py`` and
        ``paper_figures/nbody_error_vs_theta.py`` (or their decoded dicts).
        The error panel shows each series at its largest N.
        Records are found anywhere in the document: dicts holding ``theta``
        and an error (``p99``, ``err_p99``, ``rel_err_p99``, ``error``,
        ``median``...) go left; dicts holding ``N`` (or ``n``) and a time
        (``time``, ``seconds``, ``wall_time``...) go right. A ``method`` /
        ``code`` / ``label`` string (or the enclosing key) names the series.
    out : str or os.PathLike, optional
    size : (float, float)

    Returns
    -------
    matplotlib.figure.Figure
    """
    if isinstance(sources, str | os.PathLike | Mapping):
        sources = [sources]
    docs = []
    for src in sources:
        if isinstance(src, Mapping | list):
            docs.append(src)
            continue
        path = os.fspath(src)
        if not os.path.exists(path):
            raise FileNotFoundError(f"no JSON file at {path!r}")
        with open(path) as fh:
            try:
                docs.append(json.load(fh))
            except json.JSONDecodeError as exc:
                raise ValueError(f"{path!r} is not valid JSON: {exc}") from None
    err_series, time_series = {}, {}
    err_key_used, time_key_used = None, None
    for doc in docs:
        for recs in _records(doc):
            for r in recs:
                if not isinstance(r, dict):
                    continue
                if isinstance(r.get("theta"), int | float):
                    k, e = _pick(r, _ERR_KEYS)
                    nk, n = _pick(r, _N_KEYS)
                    if k is not None:
                        err_key_used = err_key_used or k
                        err_series.setdefault(_group(r), []).append(
                            (float(r["theta"]), e, np.nan if n is None else n))
                nk, n = _pick(r, _N_KEYS)
                tk, t = _pick(r, _TIME_KEYS)
                if nk is not None and tk is not None:
                    time_key_used = time_key_used or tk
                    label = _group(r)
                    if isinstance(r.get("theta"), int | float):
                        label = f"{label}, \u03b8 = {r['theta']:g}"
                    time_series.setdefault(label, []).append((n, t))
    if not err_series and not time_series:
        raise ValueError("no n-body records found: expected dicts with 'theta' and an error, "
                         "or 'N' and a time")
    # error against theta at one N per series (the largest), so lines do not zig-zag over N
    for label, pts in err_series.items():
        ns = np.array([p[2] for p in pts])
        if np.isfinite(ns).any():
            top = np.nanmax(ns)
            pts = [p for p in pts if p[2] == top]
            err_series[label] = [(p[0], p[1]) for p in pts]
        else:
            err_series[label] = [(p[0], p[1]) for p in pts]
    fig, axes = _figure(size, ncols=2)
    a0, a1 = axes[0]
    colours = iter((PALETTE["fixed"], PALETTE["full"], PALETTE["controlled"]) + EXTRA_COLOURS * 4)
    cmap = {}
    for series, ax in ((err_series, a0), (time_series, a1)):
        for label, pts in series.items():
            pts = np.array(sorted(set(pts)))
            colour = cmap.setdefault(label.split(",")[0], next(colours))
            ax.plot(pts[:, 0], pts[:, 1], "o-", ms=3.5, lw=1.2, color=colour, label=label)
    a0.set_xlabel("opening angle \u03b8")
    a0.set_ylabel(f"relative force error ({err_key_used or 'error'})")
    a0.set_title("Barnes-Hut error against \u03b8")
    a1.set_xlabel("bodies N")
    a1.set_ylabel("time per force evaluation (s)")
    a1.set_title("Time against N")
    for ax, series in ((a0, err_series), (a1, time_series)):
        vals = [p for pts in series.values() for p in pts]
        if vals and min(v[1] for v in vals) > 0:
            ax.set_yscale("log")
        if ax is a1 and vals and min(v[0] for v in vals) > 0:
            ax.set_xscale("log")
        if series:
            ax.legend(loc="best", frameon=False)
        else:
            ax.text(0.5, 0.5, "no records", ha="center", va="center", transform=ax.transAxes)
    return _finish(fig, out)


# -- everything ------------------------------------------------------------------
def _file_kind(path):
    import h5py

    if os.fspath(path).lower().endswith(".json"):
        return "json"
    try:
        with h5py.File(path, "r") as f:
            if "sweep" in f:
                return "sweep"
            if "stats" in f:
                return "log"
    except OSError as exc:
        raise ValueError(f"{os.fspath(path)!r} is neither a JSON benchmark nor a readable "
                         f"HDF5 log or sweep: {exc}") from None
    raise ValueError(f"{os.fspath(path)!r} is an HDF5 file but neither a log nor a sweep table")


@_styled
def draw_all(paths, out_dir) -> list[str]:
    """Draw every figure the given files allow, into ``out_dir``; return the paths written.

    Parameters
    ----------
    paths : sequence of path, Log or SweepResult
        Run logs, sweep tables (HDF5 with a ``/sweep`` group) and n-body
        benchmark JSON, in any mix.
    out_dir : str or os.PathLike
        Created if needed.

    Returns
    -------
    list of str
        PNG and PDF paths, in drawing order:

        - ``frame_rate``, ``frame_time_vs_particles``: the logs of each scene
          together (``frame_rate_<scene>`` ... when the logs hold several scenes);
        - ``clusters_<log>``: each SLOD log;
        - ``region_<log>`` (last snapshot) and ``maintenance_<log>``: each log
          with snapshots (the sequence needs two or more);
        - ``pareto_<sweep>``: each sweep table;
        - ``fidelity_<scene>``: the ``benchmarks/fidelity.py`` results of each scene
          together; ``<stem>``: each ``benchmarks/smoke_breadth.py`` results file
          (:func:`breadth_study`);
        - ``nbody_accuracy``: all JSON files together;
        - the culling figures (:func:`slodpy.culling.figures.take`): park logs,
          state distributions and ``benchmarks/culling_*`` results.
        - ``prairie_*``: prairie logs, experiments files and ``prairie_speed.json``
          (see :func:`slodpy.prairie.figures.draw_all`).
    """
    from slodpy.sweep import SweepResult, read_sweep

    if isinstance(paths, str | os.PathLike) or not isinstance(paths, Sequence):
        paths = [paths]
    out_dir = os.fspath(out_dir)
    os.makedirs(out_dir, exist_ok=True)
    from slodpy.culling import figures as culling_figures

    # park logs, state distributions and culling results are drawn by slodpy.culling
    paths, culling_written = culling_figures.take(paths, out_dir)
    # prairie logs, experiments and speed files: drawn by slodpy.prairie.figures
    from slodpy.prairie import figures as prairie_figures

    prairie_files = [p for p in paths if isinstance(p, str | os.PathLike)
                     and prairie_figures.is_prairie_file(p)]
    paths = [p for p in paths if not any(p is q for q in prairie_files)]
    logs, sweeps, jsons, fidelity, breadth = [], [], [], [], []
    for p in paths:
        if isinstance(p, SweepResult):
            sweeps.append(("sweep", p))
        elif hasattr(p, "stats"):
            logs.append(p)
        else:
            kind = _file_kind(p)
            name = os.path.splitext(os.path.basename(os.fspath(p)))[0]
            if kind == "log":
                logs.append(_log(p))
            elif kind == "sweep":
                sweeps.append((name, read_sweep(p)))
            else:
                doc = _json_dict(p)  # read once: to tell the kinds apart and to draw
                if _is_fidelity(doc):
                    fidelity.append(doc)
                elif _is_breadth(doc):
                    breadth.append((name, doc))
                else:
                    jsons.append(p)
    written = list(culling_written)

    def emit(fig, name):
        written.extend(save(fig, os.path.join(out_dir, name)))
        fig.clf()

    if logs:
        # runs of one scene share a plot (their frame rates compare); several scenes
        # get one plot each, named after the scene
        by_scene = {}
        for lg in logs:
            by_scene.setdefault(str(lg.attrs.get("scene", "") or "run"), []).append(lg)
        for scene, group in by_scene.items():
            suffix = "" if len(by_scene) == 1 else f"_{scene}"
            labelled = _logs(group)
            emit(frame_rate(labelled), f"frame_rate{suffix}")
            emit(frame_time_vs_particles(labelled), f"frame_time_vs_particles{suffix}")
        for lg in logs:
            stem = os.path.splitext(os.path.basename(lg.path))[0]
            if run_kind(lg) != "full":
                emit(clusters_and_params(lg), f"clusters_{stem}")
            if lg.snapshots:
                emit(region_snapshot(lg), f"region_{stem}")
            if len(lg.snapshots) >= 2:
                emit(maintenance_sequence(lg), f"maintenance_{stem}")
    for name, res in sweeps:
        if res.rows:
            emit(pareto(res), f"pareto_{name}")
    by_scene_f = {}
    for doc in fidelity:
        by_scene_f.setdefault(doc["meta"]["scene"], []).append(doc)
    for scene, group in by_scene_f.items():
        emit(fidelity_front(group), f"fidelity_{scene}")
    for name, doc in breadth:
        emit(breadth_study(doc), name)
    if jsons:
        emit(nbody_accuracy(jsons), "nbody_accuracy")
    if prairie_files:
        written.extend(prairie_figures.draw_all(prairie_files, out_dir))
    return written
