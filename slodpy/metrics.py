"""Error of a run against a full-detail reference, computed from logs only.

Every function takes the *reference* (full detail, same scene, same seed, so
the same particles are emitted with the same ids) and the *run* being judged.
Each may be a :class:`slodpy.log.Log`, a path to a log, a single snapshot given
as a mapping of arrays (``{"pos": (n, d), "ids": (n,), "vel": ..., "mass": ...,
"step": int, "time": float}``), or a list of such mappings. Snapshots are paired
by ``step`` (only steps present in both are compared) and particles by ``ids``
(only ids present in both), so a run can be judged after the fact.

Array-level forms take the arrays themselves (``pos``, ``vel``, ``mass``),
for callers that hold snapshots in memory: :func:`density_l1` and
:func:`robust_extent`, :func:`lagrangian_radii`, :func:`nbody_energies`,
:func:`virial_ratio`, :func:`galaxy_error`, :func:`plume_profile`,
:func:`plume_error`, :func:`landed` and :func:`landing_error`. The
definitions and equations are in ``docs/metrics.md``.

Metrics (all in SI units of the scene: metres, m/s, kg):

================================  =====================================================
:func:`position_error`            per-particle Euclidean distance, RMS and maximum
:func:`density_distance`          normalised L1 distance of binned densities, in [0, 2]
:func:`robust_density_distance`   the same at several scales on a robust box
:func:`galaxy_distance`           Lagrangian radii, virial ratio, energy (relative)
:func:`plume_distance`            a plume's height and width profile (relative)
:func:`landing_distance`          distance between landing (splash) distributions
:func:`com_trajectory_error`      distance between the centres of mass over time
:func:`momentum_drift`            relative error of the total momentum
:func:`energy_drift`              relative error of the total (kinetic + potential) energy
:func:`merge_velocity_shifts`     velocity jumps caused by cluster merges (from stats)
:func:`speedup`                   reference wall time over run wall time
:func:`compare`                   all scalar metrics above in one flat dict
================================  =====================================================
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence

import numpy as np

from slodpy import _validate as V

__all__ = [
    "compare",
    "com_trajectory_error",
    "density_distance",
    "density_l1",
    "energy_distance_nd",
    "energy_drift",
    "galaxy_distance",
    "galaxy_error",
    "galaxy_labels",
    "lagrangian_radii",
    "landed",
    "landing_distance",
    "landing_error",
    "match_ids",
    "merge_velocity_shifts",
    "momentum_drift",
    "nbody_energies",
    "paired_snapshots",
    "plume_distance",
    "plume_error",
    "plume_profile",
    "position_error",
    "robust_density_distance",
    "robust_extent",
    "speedup",
    "total_energy",
    "total_momentum",
    "virial_ratio",
]


# -- inputs -------------------------------------------------------------------
class _Snap:
    """A snapshot held in memory (the in-memory twin of a log snapshot)."""

    def __init__(self, data, index):
        if "pos" not in data:
            raise ValueError(f"snapshot {index} has no 'pos' array")
        self._data = data
        self.step = int(data.get("step", index))
        self.time = float(data.get("time", np.nan))

    def keys(self):
        return list(self._data)

    def __getitem__(self, name):
        if name not in self._data:
            raise KeyError(f"snapshot at step {self.step} has no {name!r}")
        return self._data[name]


def _as_log(x):
    """Return a Log for a path, or ``x`` unchanged."""
    if isinstance(x, str | os.PathLike):
        from slodpy.log import read_log

        return read_log(x)
    return x


def _snapshots(x, name):
    """The snapshots of a Log, path, mapping or list of mappings, sorted by step."""
    x = _as_log(x)
    if hasattr(x, "snapshots"):
        snaps = list(x.snapshots)
    elif isinstance(x, Mapping):
        snaps = [_Snap(x, 0)]
    elif isinstance(x, Sequence) and all(isinstance(s, Mapping) for s in x):
        snaps = [_Snap(s, i) for i, s in enumerate(x)]
    else:
        raise TypeError(f"{name} must be a Log, a path to a log, a snapshot mapping or a list "
                        f"of snapshot mappings, got {type(x).__name__}")
    return sorted(snaps, key=lambda s: s.step)


def paired_snapshots(ref, run):
    """Pair the snapshots of two runs by step.

    Parameters
    ----------
    ref, run : Log, path, mapping or list of mappings
        See the module docstring.

    Returns
    -------
    list of (snapshot, snapshot)
        ``(ref_snapshot, run_snapshot)`` for every step stored in both, by step.

    Raises
    ------
    ValueError
        If the two share no snapshot step (record both with the same
        ``snapshot_every``).
    """
    a = _snapshots(ref, "ref")
    b = _snapshots(run, "run")
    by_step = {s.step: s for s in b}
    pairs = [(s, by_step[s.step]) for s in a if s.step in by_step]
    if not pairs:
        raise ValueError(
            f"ref and run share no snapshot step (ref has {[s.step for s in a][:8]}, run has "
            f"{[s.step for s in b][:8]}); record both with the same snapshot_every")
    return pairs


def _points(snap, key, name):
    arr = np.asarray(snap[key], dtype=np.float64)
    if arr.ndim != 2 or (arr.shape[0] and arr.shape[1] not in (2, 3)):
        raise ValueError(f"{name} {key!r} at step {snap.step} must have shape (n, 2 or 3), "
                         f"got {arr.shape}")
    V.check_finite(arr, f"{name} {key!r} at step {snap.step}")
    return arr


def _ids(snap, n, name):
    try:
        ids = np.asarray(snap["ids"])
    except KeyError:
        ids = np.arange(n)  # no ids: rows are assumed to be the same particles
    if ids.shape != (n,):
        raise ValueError(f"{name} 'ids' at step {snap.step} must have shape ({n},), "
                         f"got {ids.shape}")
    return ids


def _mass(snap, n, name):
    try:
        mass = np.asarray(snap["mass"], dtype=np.float64)
    except KeyError:
        return np.ones(n)
    if mass.shape != (n,):
        raise ValueError(f"{name} 'mass' at step {snap.step} must have shape ({n},), "
                         f"got {mass.shape}")
    V.check_finite(mass, f"{name} 'mass' at step {snap.step}")
    return mass


def match_ids(ids_ref, ids_run):
    """Indices of the particles present in both runs, paired by id.

    Parameters
    ----------
    ids_ref, ids_run : array_like of int, shape (n,), (m,)
        Particle ids (unique within each array).

    Returns
    -------
    i_ref, i_run : ndarray of int, shape (k,)
        ``ids_ref[i_ref] == ids_run[i_run]``, in increasing id order.
    """
    ids_ref = np.asarray(ids_ref)
    ids_run = np.asarray(ids_run)
    _, i_ref, i_run = np.intersect1d(ids_ref, ids_run, assume_unique=False, return_indices=True)
    return i_ref, i_run


def _check_dims(a, b, step):
    if a.shape[0] and b.shape[0] and a.shape[1] != b.shape[1]:
        raise ValueError(f"ref and run have different dimensions at step {step}: "
                         f"{a.shape[1]} and {b.shape[1]}")


# -- per-particle position error ---------------------------------------------
def position_error(ref, run):
    """Per-particle position error of ``run`` against ``ref``, matched by id.

    The error of a particle is the Euclidean distance between its positions
    in the two runs at the same step.

    Parameters
    ----------
    ref, run : Log, path, mapping or list of mappings
        See the module docstring.

    Returns
    -------
    dict
        ``rms`` (m): root mean square over every matched particle of every
        paired snapshot; ``max`` (m): the largest; ``matched_fraction``: matched
        particles over the reference's particles (1 when the same particles
        are alive in both); and per-snapshot arrays ``steps``, ``time`` (s),
        ``rms_per_snapshot``, ``max_per_snapshot`` (m), ``n_matched``.
        Snapshots with no matched particle get NaN errors.
    """
    pairs = paired_snapshots(ref, run)
    k = len(pairs)
    rms = np.full(k, np.nan)
    mx = np.full(k, np.nan)
    n_matched = np.zeros(k, dtype=np.int64)
    n_ref = 0
    sum_sq = 0.0
    for j, (a, b) in enumerate(pairs):
        pa = _points(a, "pos", "ref")
        pb = _points(b, "pos", "run")
        _check_dims(pa, pb, a.step)
        ia, ib = match_ids(_ids(a, len(pa), "ref"), _ids(b, len(pb), "run"))
        n_ref += len(pa)
        n_matched[j] = len(ia)
        if len(ia):
            err = np.linalg.norm(pb[ib] - pa[ia], axis=1)
            sq = float(np.dot(err, err))
            sum_sq += sq
            rms[j] = np.sqrt(sq / len(ia))
            mx[j] = float(err.max())
    total = int(n_matched.sum())
    return {
        "rms": float(np.sqrt(sum_sq / total)) if total else np.nan,
        "max": float(np.nanmax(mx)) if total else np.nan,
        "matched_fraction": total / n_ref if n_ref else np.nan,
        "steps": np.array([a.step for a, _ in pairs], dtype=np.int64),
        "time": np.array([a.time for a, _ in pairs]),
        "rms_per_snapshot": rms,
        "max_per_snapshot": mx,
        "n_matched": n_matched,
    }


# -- density -------------------------------------------------------------------
def _array_points(x, name, d=None):
    """``x`` as a finite float64 array (n, d); a 1-D array is n points on a line."""
    arr = V._as_float_array(x, name, copy=False)
    if arr.ndim == 1:
        arr = arr[:, None]
    if arr.ndim != 2 or arr.shape[1] < 1:
        raise ValueError(f"{name} must have shape (n, d), got {arr.shape}")
    if d is not None and arr.shape[0] and arr.shape[1] != d:
        raise ValueError(f"{name} must have {d} columns to match the reference, got "
                         f"{arr.shape[1]}")
    V.check_finite(arr, name)
    return arr


def _array_weights(w, n, name):
    if w is None:
        return None
    arr = V._as_float_array(w, name, copy=False)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got {arr.shape}")
    V.check_finite(arr, name)
    if n and np.any(arr < 0):
        raise ValueError(f"{name} must be >= 0")
    return arr


def _quantile_pair(quantiles, name="quantiles"):
    try:
        lo_q, hi_q = (V.in_range(q, name, 0.0, 1.0) for q in quantiles)
    except TypeError:
        raise TypeError(f"{name} must be a pair (lo, hi) of numbers in [0, 1]") from None
    except ValueError as exc:
        if "unpack" in str(exc):
            raise ValueError(f"{name} must be a pair (lo, hi) in [0, 1], got {quantiles!r}") \
                from None
        raise
    if not hi_q > lo_q:
        raise ValueError(f"{name} must satisfy lo < hi, got {quantiles!r}")
    return lo_q, hi_q


def robust_extent(pos, *, quantiles=(0.01, 0.99), pad=0.05):
    """A box that holds the bulk of a point set, whatever its few outliers do.

    On every axis the box spans the ``quantiles`` range of the coordinates,
    widened on each side by ``pad`` times that range. A handful of stray
    particles far away moves a quantile by at most their share of the mass,
    whereas they stretch a bounding box arbitrarily.

    Parameters
    ----------
    pos : array_like, shape (n, d)
        Points (m), n >= 1, any d >= 1 (a 1-D array is points on a line).
    quantiles : (float, float), default (0.01, 0.99)
        Lower and upper quantile per axis, 0 <= lo < hi <= 1 ((0, 1) is the
        bounding box).
    pad : float, default 0.05
        Relative padding, >= 0.

    Returns
    -------
    ndarray, shape (2, d)
        ``(lo, hi)`` corners in m. An axis on which the quantile range is
        empty (all points at one coordinate ``x``) gets the range
        ``x -/+ max(0.5 m, 1e-6 |x|)``.
    """
    pos = _array_points(pos, "pos")
    if len(pos) == 0:
        raise ValueError("pos must hold at least one point to define an extent")
    lo_q, hi_q = _quantile_pair(quantiles)
    pad = V.positive(pad, "pad", allow_zero=True)
    lo, hi = np.quantile(pos, [lo_q, hi_q], axis=0)
    width = hi - lo
    lo, hi = lo - pad * width, hi + pad * width
    flat = ~(hi > lo)
    half = np.maximum(0.5, 1e-6 * np.abs(lo))
    lo = np.where(flat, lo - half, lo)
    hi = np.where(flat, hi + half, hi)
    return np.array([lo, hi])


def _check_extent(extent, d):
    ext = V._as_float_array(extent, "extent", copy=True)
    if ext.shape != (2, d):
        raise ValueError(f"extent must have shape (2, {d}) as (lo, hi), got {ext.shape}")
    V.check_finite(ext, "extent")
    if np.any(ext[1] <= ext[0]):
        raise ValueError(f"extent hi must exceed lo on every axis, got {ext.tolist()}")
    return ext


def _scales(bins):
    if np.ndim(bins) == 0:
        bins = [bins]
    out = [V.integer(b, "bins", minimum=1) for b in bins]
    if not out:
        raise ValueError("bins must name at least one scale (cells per axis)")
    return out


def _cell_histogram(pos, w, lo, hi, b):
    """Weights per cell of a (b + 2)^d grid: b cells per axis inside, a border layer outside."""
    d = pos.shape[1]
    flat = np.zeros(len(pos), dtype=np.int64)
    for k in range(d):  # d <= 3 axes, each a vectorised pass over the points
        c = np.floor((pos[:, k] - lo[k]) * (b / (hi[k] - lo[k])))
        c = np.clip(c, -1, b).astype(np.int64) + 1  # 0 and b + 1 are the border
        flat = flat * (b + 2) + c
    return np.bincount(flat, weights=w, minlength=(b + 2) ** d)


def _border_mask(b, d):
    inside = np.zeros((b + 2,) * d, dtype=bool)
    inside[(slice(1, b + 1),) * d] = True
    return ~inside.ravel()


def density_l1(pos_ref, pos_run, *, bins=(8, 16, 32), extent=None, quantiles=(0.01, 0.99),
               pad=0.05, mass_ref=None, mass_run=None):
    """Normalised L1 distance between two point densities, at several scales, on a robust box.

    Each point set is binned on a regular grid of ``b`` cells per axis over
    the box ``extent``, plus one layer of *border* cells around it: a point
    outside the box falls in the border cell it lies beyond (below, inside or
    above the box on each axis), so mass that leaves the box is compared too,
    by the direction it left in. With the weights ``p`` (reference) and
    ``q`` (run) normalised by each set's *total* weight,

    .. math:: L_1(b) = \\sum_{\\text{cells}} |p_c - q_c| \\in [0, 2],

    0 for equal densities at that scale and 2 for densities with no cell in
    common. Points are not matched, so this also judges runs whose particles
    differ (another emitter seed).

    Parameters
    ----------
    pos_ref, pos_run : array_like, shape (n, d), (m, d)
        Positions (m) of the reference (full detail) and of the run, any
        d >= 1 (binning costs (b + 2)^d cells: keep d <= 3).
    bins : int or sequence of int, default (8, 16, 32)
        Cells per axis, one scale per entry (>= 1 each). Coarse scales see
        where the bulk went, fine scales see structure; a scale much finer
        than ``(n / 10) ** (1 / d)`` mostly measures sampling noise.
    extent : array_like, shape (2, d), optional
        ``(lo, hi)`` corners of the box in m: the scene's own domain. By
        default the reference's :func:`robust_extent` (``quantiles``, ``pad``).
    quantiles, pad
        See :func:`robust_extent`.
    mass_ref, mass_run : array_like, shape (n,), (m,), optional
        Weights (kg, >= 0) for a mass density; by default every point counts 1.

    Returns
    -------
    dict
        ``per_scale`` (ndarray, one L1 per entry of ``bins``), ``mean`` (their
        mean), ``border_per_scale`` (the part of each L1 from the border
        cells), ``bins`` (ndarray of int), ``extent`` (shape (2, d), m),
        ``outside_ref`` and ``outside_run`` (fraction of each set's weight
        outside the box).
    """
    pa = _array_points(pos_ref, "pos_ref")
    pb = _array_points(pos_run, "pos_run", d=pa.shape[1] if len(pa) else None)
    scales = _scales(bins)
    wa = _array_weights(mass_ref, len(pa), "mass_ref")
    wb = _array_weights(mass_run, len(pb), "mass_run")
    d = pa.shape[1] if len(pa) else pb.shape[1]
    if extent is not None:
        ext = _check_extent(extent, d)
    elif len(pa):
        ext = robust_extent(pa, quantiles=quantiles, pad=pad)
    elif len(pb):
        ext = robust_extent(pb, quantiles=quantiles, pad=pad)
    else:
        ext = np.array([np.full(d, -0.5), np.full(d, 0.5)])
    lo, hi = ext
    sa = float(wa.sum()) if wa is not None else float(len(pa))
    sb = float(wb.sum()) if wb is not None else float(len(pb))
    out = {"bins": np.array(scales, dtype=np.int64), "extent": ext}
    if sa == 0 or sb == 0:
        # an empty set against a non-empty one: all mass differs
        val = 0.0 if sa == sb else 2.0
        out.update(per_scale=np.full(len(scales), val), border_per_scale=np.zeros(len(scales)),
                   mean=val, outside_ref=np.nan if sa == 0 else 0.0,
                   outside_run=np.nan if sb == 0 else 0.0)
        return out
    per, border = np.empty(len(scales)), np.empty(len(scales))
    for j, b in enumerate(scales):
        diff = np.abs(_cell_histogram(pa, wa, lo, hi, b) / sa
                      - _cell_histogram(pb, wb, lo, hi, b) / sb)
        per[j] = float(diff.sum())
        border[j] = float(diff[_border_mask(b, d)].sum())
    out.update(per_scale=per, border_per_scale=border, mean=float(per.mean()),
               outside_ref=_outside(pa, wa, sa, lo, hi), outside_run=_outside(pb, wb, sb, lo, hi))
    return out


def _outside(p, w, total, lo, hi):
    out = np.any((p < lo) | (p >= hi), axis=1)
    return float((w[out].sum() if w is not None else out.sum()) / total)


def _auto_bins(n, d):
    """About 10 particles per cell on average, 4 to 64 cells per axis."""
    return int(np.clip(np.floor((max(n, 1) / 10.0) ** (1.0 / d)), 4, 64))


def _density_extent(extent, d, pa, pb, quantiles, pad):
    if isinstance(extent, str):
        if extent == "robust":
            return None  # density_l1 takes the reference's robust extent
        if extent == "bbox":
            pts = [p for p in (pa, pb) if len(p)]
            if not pts:
                return None
            lo = np.min([p.min(axis=0) for p in pts], axis=0)
            hi = np.max([p.max(axis=0) for p in pts], axis=0)
            flat = hi - lo <= 0  # a flat axis (all at one height) still needs a width
            # the top edge belongs to the box, as in numpy.histogramdd
            return np.array([np.where(flat, lo - 0.5, lo),
                             np.where(flat, hi + 0.5, np.nextafter(hi, np.inf))])
        raise ValueError(f"extent must be 'robust', 'bbox' or an array (2, d), got {extent!r}")
    return _check_extent(extent, d)


def density_distance(ref, run, *, bins=None, extent=None, weights="count",
                     quantiles=(0.01, 0.99), pad=0.05):
    """Normalised L1 distance between the binned particle densities, at one scale.

    Both snapshots are histogrammed on the same regular grid of ``bins``
    cells per axis plus a border layer for the points outside it (see
    :func:`density_l1`), each histogram is normalised by its total, and the
    distance is ``sum(|p - q|)``: 0 for identical densities, 2 for
    densities with no occupied cell in common. Particles are not matched:
    this compares distributions, so it also judges runs whose particles
    differ. :func:`robust_density_distance` gives several scales at once.

    Parameters
    ----------
    ref, run : Log, path, mapping or list of mappings
        See the module docstring.
    bins : int, optional
        Cells per axis (>= 1). By default chosen per snapshot so that cells
        hold about 10 particles on average (4 to 64 per axis): finer grids
        measure mostly the sampling noise of a finite particle count.
    extent : None, "robust", "bbox" or array_like, shape (2, d)
        The grid's box in m. ``None`` or ``"robust"`` (the default): per
        snapshot, the reference's :func:`robust_extent`. ``"bbox"``: the
        bounding box of both snapshots' particles (what this function did
        before the robust extent; a few outliers make its cells huge). An
        array ``(lo, hi)``: the scene's own domain. Particles outside the
        box count in the border cells.
    weights : {"count", "mass"}
        Number density, or mass density (uses the snapshots' ``mass``).
    quantiles, pad
        Of the robust extent, see :func:`robust_extent`.

    Returns
    -------
    dict
        ``mean`` and ``final`` distance (over the paired snapshots, and at the
        last one), and per-snapshot arrays ``steps``, ``time`` (s),
        ``per_snapshot``.
    """
    if bins is not None:
        bins = V.integer(bins, "bins", minimum=1)
    if weights not in ("count", "mass"):
        raise ValueError(f"weights must be 'count' or 'mass', got {weights!r}")
    pairs = paired_snapshots(ref, run)
    out = np.empty(len(pairs))
    for j, (a, b) in enumerate(pairs):
        pa = _points(a, "pos", "ref")
        pb = _points(b, "pos", "run")
        _check_dims(pa, pb, a.step)
        d = pa.shape[1] if len(pa) else pb.shape[1]
        ext = _density_extent(extent, d, pa, pb, quantiles, pad) if extent is not None else None
        wa = _mass(a, len(pa), "ref") if weights == "mass" else None
        wb = _mass(b, len(pb), "run") if weights == "mass" else None
        nb = _auto_bins(max(len(pa), len(pb)), d) if bins is None else bins
        out[j] = density_l1(pa, pb, bins=nb, extent=ext, quantiles=quantiles, pad=pad,
                            mass_ref=wa, mass_run=wb)["mean"]
    return {
        "mean": float(out.mean()),
        "final": float(out[-1]),
        "steps": np.array([a.step for a, _ in pairs], dtype=np.int64),
        "time": np.array([a.time for a, _ in pairs]),
        "per_snapshot": out,
    }


def robust_density_distance(ref, run, *, bins=(8, 16, 32), extent=None, weights="count",
                            quantiles=(0.01, 0.99), pad=0.05):
    """Multi-scale density L1 (:func:`density_l1`) of every paired snapshot.

    Parameters
    ----------
    ref, run : Log, path, mapping or list of mappings
        See the module docstring.
    bins : int or sequence of int, default (8, 16, 32)
        Cells per axis of each scale.
    extent : None, "robust", "bbox" or array_like, shape (2, d)
        See :func:`density_distance` (default: the reference's robust extent,
        per snapshot).
    weights : {"count", "mass"}
    quantiles, pad
        See :func:`robust_extent`.

    Returns
    -------
    dict
        ``mean`` (mean over snapshots of the mean over scales), ``final``
        (mean over scales at the last snapshot), ``per_scale_mean`` and
        ``per_scale_final`` (one per scale), ``border_final`` (border part
        per scale at the last snapshot), ``bins``, and per-snapshot arrays
        ``steps``, ``time`` (s), ``per_snapshot`` (shape (k, scales)).
    """
    scales = _scales(bins)
    if weights not in ("count", "mass"):
        raise ValueError(f"weights must be 'count' or 'mass', got {weights!r}")
    pairs = paired_snapshots(ref, run)
    per = np.empty((len(pairs), len(scales)))
    border = np.empty_like(per)
    for j, (a, b) in enumerate(pairs):
        pa = _points(a, "pos", "ref")
        pb = _points(b, "pos", "run")
        _check_dims(pa, pb, a.step)
        d = pa.shape[1] if len(pa) else pb.shape[1]
        ext = _density_extent(extent, d, pa, pb, quantiles, pad) if extent is not None else None
        wa = _mass(a, len(pa), "ref") if weights == "mass" else None
        wb = _mass(b, len(pb), "run") if weights == "mass" else None
        r = density_l1(pa, pb, bins=scales, extent=ext, quantiles=quantiles, pad=pad,
                       mass_ref=wa, mass_run=wb)
        per[j], border[j] = r["per_scale"], r["border_per_scale"]
    return {
        "mean": float(per.mean()),
        "final": float(per[-1].mean()),
        "per_scale_mean": per.mean(axis=0),
        "per_scale_final": per[-1].copy(),
        "border_final": border[-1].copy(),
        "bins": np.array(scales, dtype=np.int64),
        "steps": np.array([a.step for a, _ in pairs], dtype=np.int64),
        "time": np.array([a.time for a, _ in pairs]),
        "per_snapshot": per,
    }


# -- landing / splash distributions ----------------------------------------------
def energy_distance_nd(x, y, *, max_samples=2000, seed=0):
    """Energy distance between two samples in any dimension.

    ``D = sqrt(2 E|X - Y| - E|X - X'| - E|Y - Y'|)`` with Euclidean norms, the
    same definition (and value, in 1-D) as :func:`scipy.stats.energy_distance`.
    It is zero exactly when the two distributions are equal, and equals
    ``sqrt(2 |s|)`` for two point masses ``|s|`` apart.

    Parameters
    ----------
    x : array_like, shape (n, k) or (n,)
    y : array_like, shape (m, k) or (m,)
        Samples (units of length, e.g. m).
    max_samples : int, default 2000
        Larger samples are subsampled (without replacement, reproducibly from
        ``seed``) to this size: the pairwise cost is O(n m).
    seed : int
        Seed of the subsampling.

    Returns
    -------
    float
        NaN if either sample is empty.
    """
    from scipy.spatial.distance import cdist

    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    x = x[:, None] if x.ndim == 1 else x
    y = y[:, None] if y.ndim == 1 else y
    if x.ndim != 2 or y.ndim != 2 or x.shape[1] != y.shape[1]:
        raise ValueError(f"x and y must be samples of the same dimension, got shapes "
                         f"{x.shape} and {y.shape}")
    V.check_finite(x, "x")
    V.check_finite(y, "y")
    max_samples = V.integer(max_samples, "max_samples", minimum=2)
    if len(x) == 0 or len(y) == 0:
        return np.nan
    rng = np.random.default_rng(seed)
    if len(x) > max_samples:
        x = x[np.sort(rng.choice(len(x), max_samples, replace=False))]
    if len(y) > max_samples:
        y = y[np.sort(rng.choice(len(y), max_samples, replace=False))]
    xy = cdist(x, y).mean()
    xx = cdist(x, x).mean()
    yy = cdist(y, y).mean()
    return float(np.sqrt(max(2.0 * xy - xx - yy, 0.0)))


def _landing_sample(snaps, name, axis, ground, tol, select):
    pts = []
    for s in snaps:
        p = _points(s, "pos", name)
        if len(p) == 0:
            continue
        up = axis % p.shape[1]
        if select == "ground":
            p = p[landed(p, ground=ground, tol=tol, up=up)]
            p = np.delete(p, up, axis=1)
        pts.append(p)
    if not pts:
        return np.zeros((0, 0))
    return np.concatenate(pts)


def landing_distance(ref, run, *, select="ground", ground=0.0, tol=0.05, axis=-1,
                     last_only=False, max_samples=2000, seed=0):
    """Distance between where particles land (or are) in the two runs.

    With ``select="ground"`` the sample of each run is the horizontal position
    (the coordinates other than ``axis``) of every particle within ``tol`` of
    the ground height ``ground``, pooled over the paired snapshots: the splash
    pattern. With ``select="all"`` it is the full position of every particle
    (for scenes without a ground, e.g. smoke or a galaxy). Particles are not
    matched: this compares distributions.

    Two distances are returned: the multivariate energy distance
    (:func:`energy_distance_nd`, 2-D for a 3-D scene's ground) and the mean
    over axes of the 1-D Wasserstein-1 distances of the marginals
    (:func:`scipy.stats.wasserstein_distance`). A rigid shift ``s`` of the
    sample along one axis gives a Wasserstein mean of ``|s| / k`` over ``k``
    axes, and the per-axis value ``|s|``.

    Parameters
    ----------
    ref, run : Log, path, mapping or list of mappings
        See the module docstring.
    select : {"ground", "all"}
    ground : float or callable
        Ground height in m along ``axis``, or a function of the horizontal
        positions ``(n, d - 1) -> (n,)`` (the fountain's terrain:
        ``sim.colliders[0].height``); see :func:`landed`.
    tol : float
        Half-thickness in m of the layer counted as landed (> 0).
    axis : int
        The up axis (-1: the last, slodpy's convention).
    last_only : bool
        Use only the last paired snapshot instead of pooling all.
    max_samples, seed : int
        Subsampling of the energy distance, see :func:`energy_distance_nd`.

    Returns
    -------
    dict
        ``energy`` (m), ``wasserstein`` (m, mean over axes),
        ``wasserstein_per_axis`` (m), ``n_ref``, ``n_run`` sample sizes.
        The distances are NaN when either sample is empty.
    """
    from scipy.stats import wasserstein_distance

    if select not in ("ground", "all"):
        raise ValueError(f"select must be 'ground' or 'all', got {select!r}")
    if not callable(ground):
        ground = V.real(ground, "ground")
    tol = V.positive(tol, "tol")
    axis = V.integer(axis, "axis")
    pairs = paired_snapshots(ref, run)
    if last_only:
        pairs = pairs[-1:]
    xa = _landing_sample([a for a, _ in pairs], "ref", axis, ground, tol, select)
    xb = _landing_sample([b for _, b in pairs], "run", axis, ground, tol, select)
    out = {"n_ref": len(xa), "n_run": len(xb)}
    if len(xa) == 0 or len(xb) == 0:
        k = max(xa.shape[1], xb.shape[1])
        out.update(energy=np.nan, wasserstein=np.nan, wasserstein_per_axis=np.full(k, np.nan))
        return out
    if xa.shape[1] != xb.shape[1]:
        raise ValueError(f"ref and run have different dimensions: {xa.shape[1]} and "
                         f"{xb.shape[1]}")
    per_axis = np.array([wasserstein_distance(xa[:, i], xb[:, i]) for i in range(xa.shape[1])])
    out.update(energy=energy_distance_nd(xa, xb, max_samples=max_samples, seed=seed),
               wasserstein=float(per_axis.mean()), wasserstein_per_axis=per_axis)
    return out


# -- centre of mass, momentum, energy ------------------------------------------------
def _com(snap, name):
    p = _points(snap, "pos", name)
    if len(p) == 0:
        return None
    m = _mass(snap, len(p), name)
    return m @ p / m.sum()


def com_trajectory_error(ref, run):
    """Distance between the two runs' centres of mass, over time.

    The centre of mass is mass-weighted over all particles alive in each run
    (not only the matched ones, so lost or extra particles count as error).

    Parameters
    ----------
    ref, run : Log, path, mapping or list of mappings
        See the module docstring.

    Returns
    -------
    dict
        ``max`` and ``rms`` (m) over the paired snapshots; ``steps``,
        ``time`` (s), ``per_snapshot`` (m), ``com_ref`` and ``com_run``
        (shape (k, d), m). Snapshots where either run is empty are skipped.
    """
    pairs = paired_snapshots(ref, run)
    steps, times, ca, cb = [], [], [], []
    for a, b in pairs:
        xa, xb = _com(a, "ref"), _com(b, "run")
        if xa is None or xb is None:
            continue
        if xa.shape != xb.shape:
            raise ValueError(f"ref and run have different dimensions at step {a.step}")
        steps.append(a.step)
        times.append(a.time)
        ca.append(xa)
        cb.append(xb)
    if not ca:
        return {"max": np.nan, "rms": np.nan, "steps": np.zeros(0, np.int64),
                "time": np.zeros(0), "per_snapshot": np.zeros(0),
                "com_ref": np.zeros((0, 0)), "com_run": np.zeros((0, 0))}
    ca, cb = np.array(ca), np.array(cb)
    err = np.linalg.norm(cb - ca, axis=1)
    return {"max": float(err.max()), "rms": float(np.sqrt(np.mean(err**2))),
            "steps": np.array(steps, dtype=np.int64), "time": np.array(times),
            "per_snapshot": err, "com_ref": ca, "com_run": cb}


def total_momentum(log):
    """Total momentum ``sum(m v)`` at each snapshot.

    Parameters
    ----------
    log : Log, path, mapping or list of mappings

    Returns
    -------
    steps : ndarray of int, shape (k,)
    momentum : ndarray, shape (k, d)
        In kg m/s.
    scale : ndarray, shape (k,)
        ``sum(m |v|)`` in kg m/s: the natural size to compare momentum with.
    """
    snaps = _snapshots(log, "log")
    steps, mom, scale = [], [], []
    for s in snaps:
        v = _points(s, "vel", "log")
        m = _mass(s, len(v), "log")
        steps.append(s.step)
        mom.append(m @ v if len(v) else None)
        scale.append(float(m @ np.linalg.norm(v, axis=1)) if len(v) else 0.0)
    d = next((x.shape[0] for x in mom if x is not None), 3)
    mom = np.array([np.zeros(d) if x is None else x for x in mom]).reshape(len(snaps), d)
    return np.array(steps, dtype=np.int64), mom, np.array(scale)


def _gravity(g, d):
    if g is None:
        return None
    if np.ndim(g) == 0:
        vec = np.zeros(d)
        vec[-1] = -V.real(g, "g")
        return vec
    return V.as_vector(g, "g", d)


def total_energy(log, g=None):
    """Total kinetic energy, plus uniform-gravity potential energy if ``g`` is given.

    ``E = sum(m |v|^2 / 2) - sum(m g . x)``.

    Parameters
    ----------
    log : Log, path, mapping or list of mappings
    g : float or array_like, shape (d,), optional
        Gravitational acceleration in m/s^2, as in :class:`slodpy.Gravity`
        (a float means ``(0, ..., -g)``).

    Returns
    -------
    steps : ndarray of int, shape (k,)
    energy : ndarray, shape (k,)
        In J.
    scale : ndarray, shape (k,)
        ``kinetic + |potential|`` in J: the natural size to compare energy with.
    """
    snaps = _snapshots(log, "log")
    steps, energy, scale = [], [], []
    for s in snaps:
        v = _points(s, "vel", "log")
        m = _mass(s, len(v), "log")
        kin = 0.5 * float(m @ np.einsum("ij,ij->i", v, v)) if len(v) else 0.0
        pot = 0.0
        if g is not None and len(v):
            x = _points(s, "pos", "log")
            pot = -float(m @ (x @ _gravity(g, x.shape[1])))
        steps.append(s.step)
        energy.append(kin + pot)
        scale.append(kin + abs(pot))
    return np.array(steps, dtype=np.int64), np.array(energy), np.array(scale)


def _drift(steps_a, qa, scale_a, steps_b, qb, self_drift):
    if self_drift:
        ref_q = np.broadcast_to(qa[:1], qa.shape)
        run_q, steps = qa, steps_a
        scale = np.full(len(qa), scale_a[0])
    else:
        common, ia, ib = np.intersect1d(steps_a, steps_b, return_indices=True)
        if not len(common):
            raise ValueError("ref and run share no snapshot step")
        ref_q, run_q, steps, scale = qa[ia], qb[ib], common, scale_a[ia]
    diff = run_q - ref_q
    err = np.linalg.norm(diff.reshape(len(diff), -1), axis=1)
    # relative to the largest size the reference reached, so a quantity passing
    # through zero (vertical momentum of a fountain) does not blow up the ratio
    size = float(scale.max()) if len(scale) else 0.0
    rel = err / size if size > 0 else np.where(err == 0, 0.0, np.inf)
    return {"max": float(rel.max()) if len(rel) else np.nan,
            "final": float(rel[-1]) if len(rel) else np.nan,
            "steps": np.asarray(steps, dtype=np.int64), "per_snapshot": rel}


def momentum_drift(ref, run=None):
    """Relative error of the total momentum.

    ``|P_run(t) - P_ref(t)| / max_t sum(m |v|)_ref`` at each paired snapshot.
    With ``run=None`` it is the drift of ``ref`` itself from its first
    snapshot, ``|P(t) - P(t0)| / sum(m |v|)(t0)``: for a closed system with
    no external force (a galaxy) momentum is conserved and this should be ~0.

    Parameters
    ----------
    ref : Log, path, mapping or list of mappings
    run : same, optional

    Returns
    -------
    dict
        ``max``, ``final`` (dimensionless), ``steps``, ``per_snapshot``.
    """
    sa, pa, ca = total_momentum(ref)
    if run is None:
        return _drift(sa, pa, ca, None, None, True)
    sb, pb, _ = total_momentum(run)
    return _drift(sa, pa, ca, sb, pb, False)


def energy_drift(ref, run=None, g=None):
    """Relative error of the total energy (kinetic, plus gravity if ``g``).

    ``|E_run(t) - E_ref(t)| / max_t (K + |U|)_ref`` at each paired snapshot,
    or, with ``run=None``, the drift of ``ref`` from its first snapshot.
    Inelastic collisions dissipate energy in both runs; the comparison shows
    whether SLOD dissipates a different amount.

    Parameters
    ----------
    ref : Log, path, mapping or list of mappings
    run : same, optional
    g : float or array_like, shape (d,), optional
        See :func:`total_energy`.

    Returns
    -------
    dict
        ``max``, ``final`` (dimensionless), ``steps``, ``per_snapshot``.
    """
    sa, ea, ca = total_energy(ref, g)
    if run is None:
        return _drift(sa, ea, ca, None, None, True)
    sb, eb, _ = total_energy(run, g)
    return _drift(sa, ea, ca, sb, eb, False)


# -- per-step statistics -------------------------------------------------------
def _stats(x, name):
    x = _as_log(x)
    if hasattr(x, "stats"):
        return x.stats
    if isinstance(x, Mapping):
        return {k: np.asarray(v) for k, v in x.items()}
    raise TypeError(f"{name} must be a Log, a path to a log, or a mapping of stat arrays, "
                    f"got {type(x).__name__}")


def merge_velocity_shifts(run):
    """Velocity jumps caused by cluster merges, from the run's per-step stats.

    A merge replaces the members' velocities by their mass-weighted mean; the
    SLOD layer logs the size of those jumps as ``merge_dv_*`` statistics.

    Parameters
    ----------
    run : Log, path, or mapping of stat name to 1-D array

    Returns
    -------
    dict
        ``n_merges`` (total), ``dv_max`` (m/s, largest jump over the run),
        ``dv_mean`` (m/s, mean jump weighted by merges per step, if a
        ``merge_dv_mean`` stat exists), and ``available`` (whether the log
        has merge statistics at all). Missing values are NaN.
    """
    stats = _stats(run, "run")
    out = {"available": False, "n_merges": np.nan, "dv_max": np.nan, "dv_mean": np.nan}
    if "n_merges" in stats:
        nm = np.asarray(stats["n_merges"], dtype=np.float64)
        nm = np.where(nm < 0, 0.0, nm)  # -1 is the recorder's fill for a missing integer
        out["n_merges"] = float(nm.sum())
        out["available"] = True
    else:
        nm = None
    if "merge_dv_max" in stats:
        v = np.asarray(stats["merge_dv_max"], dtype=np.float64)
        v = v[np.isfinite(v) & (v >= 0)]
        out["dv_max"] = float(v.max()) if len(v) else 0.0
        out["available"] = True
    if "merge_dv_mean" in stats:
        v = np.asarray(stats["merge_dv_mean"], dtype=np.float64)
        ok = np.isfinite(v) & (v >= 0)
        w = nm[ok] if nm is not None and len(nm) == len(v) else np.ones(ok.sum())
        if ok.any():
            out["dv_mean"] = float(np.average(v[ok], weights=w)) if w.sum() > 0 else 0.0
        out["available"] = True
    return out


def speedup(ref, run, *, statistic="median", skip=0):
    """How much faster ``run`` steps than ``ref``: ratio of per-step wall times.

    Parameters
    ----------
    ref, run : Log, path, or mapping of stat name to 1-D array
        Must hold a ``wall_time`` stat (s per step).
    statistic : {"median", "total"}
        Ratio of the median step times (robust to a noisy shared machine), or
        of the summed times of the two runs.
    skip : int
        Leave out this many first steps (warm-up).

    Returns
    -------
    float
    """
    if statistic not in ("median", "total"):
        raise ValueError(f"statistic must be 'median' or 'total', got {statistic!r}")
    skip = V.integer(skip, "skip", minimum=0)
    times = []
    for x, name in ((ref, "ref"), (run, "run")):
        s = _stats(x, name)
        if "wall_time" not in s:
            raise ValueError(f"{name} has no 'wall_time' stat")
        w = np.asarray(s["wall_time"], dtype=np.float64)[skip:]
        w = w[np.isfinite(w)]
        if not len(w):
            raise ValueError(f"{name} has no wall_time after skipping {skip} steps")
        times.append(np.median(w) if statistic == "median" else w.sum())
    return float(times[0] / times[1]) if times[1] > 0 else np.inf


# -- everything ----------------------------------------------------------------
def _default_g(log):
    params = getattr(log, "params", None) or {}
    g = params.get("g", params.get("gravity"))
    if g is None or isinstance(g, bool):
        return None
    try:
        arr = np.asarray(g, dtype=np.float64)
    except (TypeError, ValueError):
        return None
    return g if np.all(np.isfinite(arr)) and arr.ndim <= 1 else None


def compare(ref, run, *, g="auto", bins=None, landing="ground", ground=0.0, tol=0.05, skip=0):
    """All scalar error metrics of ``run`` against ``ref``, in one flat dict.

    Parameters
    ----------
    ref, run : Log or path
        Logs with snapshots at common steps (and ``wall_time`` stats for the
        speedup; in-memory snapshots also work, without the speedup and merge
        entries).
    g : "auto", None, float or array_like
        Gravity for the potential energy; ``"auto"`` reads ``g`` (or
        ``gravity``) from the reference's ``params`` attribute, if present.
    bins : int, optional
        See :func:`density_distance` (automatic by default).
    landing, ground, tol
        ``select``, ``ground`` and ``tol`` of :func:`landing_distance`.
    skip : int
        Warm-up steps left out of the speedup.

    Returns
    -------
    dict of str to float
        ``speedup``, ``speedup_total``, ``entity_ratio`` (mean bodies
        stepped, reference over run), ``pos_rms``, ``pos_max`` (m),
        ``matched_fraction``, ``density_l1``, ``density_l1_final`` (one
        automatic scale on the reference's robust extent),
        ``density_l1_ms``, ``density_l1_ms_final`` (bins 8, 16, 32,
        :func:`robust_density_distance`),
        ``landing_energy``, ``landing_wasserstein`` (m), ``com_max``,
        ``com_rms`` (m), ``momentum_drift``, ``energy_drift``
        (dimensionless, maximum over time), ``n_merges``, ``merge_dv_max``,
        ``merge_dv_mean`` (m/s).
    """
    ref, run = _as_log(ref), _as_log(run)
    if isinstance(g, str):
        if g != "auto":
            raise ValueError(f"g must be 'auto', None, a float or a vector, got {g!r}")
        g = _default_g(ref)
    out = {}
    have_stats = hasattr(ref, "stats") and hasattr(run, "stats")
    if have_stats and "wall_time" in ref.stats and "wall_time" in run.stats:
        out["speedup"] = speedup(ref, run, skip=skip)
        out["speedup_total"] = speedup(ref, run, statistic="total", skip=skip)
    else:
        out["speedup"] = out["speedup_total"] = np.nan
    if have_stats and "n_entities" in ref.stats and "n_entities" in run.stats \
            and len(run.stats["n_entities"]):
        mean_run = float(np.mean(run.stats["n_entities"]))
        out["entity_ratio"] = float(np.mean(ref.stats["n_entities"])) / mean_run \
            if mean_run > 0 else np.inf
    else:
        out["entity_ratio"] = np.nan
    pe = position_error(ref, run)
    out.update(pos_rms=pe["rms"], pos_max=pe["max"], matched_fraction=pe["matched_fraction"])
    dd = density_distance(ref, run, bins=bins)
    out.update(density_l1=dd["mean"], density_l1_final=dd["final"])
    ms = robust_density_distance(ref, run)
    out.update(density_l1_ms=ms["mean"], density_l1_ms_final=ms["final"])
    ld = landing_distance(ref, run, select=landing, ground=ground, tol=tol)
    out.update(landing_energy=ld["energy"], landing_wasserstein=ld["wasserstein"])
    ce = com_trajectory_error(ref, run)
    out.update(com_max=ce["max"], com_rms=ce["rms"])
    out["momentum_drift"] = momentum_drift(ref, run)["max"]
    out["energy_drift"] = energy_drift(ref, run, g=g)["max"]
    if have_stats:
        mv = merge_velocity_shifts(run)
        out.update(n_merges=mv["n_merges"], merge_dv_max=mv["dv_max"],
                   merge_dv_mean=mv["dv_mean"])
    else:
        out.update(n_merges=np.nan, merge_dv_max=np.nan, merge_dv_mean=np.nan)
    return out


# -- galaxy: Lagrangian radii, virial ratio, energy ---------------------------------
def _labels_array(labels, n):
    lab = np.asarray(labels)
    if lab.shape != (n,):
        raise ValueError(f"labels must have shape ({n},), one per point, got {lab.shape}")
    if lab.dtype.kind not in "iub":
        raise TypeError(f"labels must be integers, got dtype {lab.dtype}")
    return lab


def _groups(labels, n):
    """(unique labels, list of row index arrays), one group per label (all rows if None)."""
    if labels is None:
        return None, [np.arange(n)]
    lab = _labels_array(labels, n)
    uniq, inv = np.unique(lab, return_inverse=True)
    order = np.argsort(inv, kind="stable")
    cuts = np.searchsorted(inv[order], np.arange(1, len(uniq)))
    return uniq, np.split(order, cuts)


def _fractions(fractions):
    f = V._as_float_array(fractions, "fractions", copy=True).ravel()
    if f.size == 0:
        raise ValueError("fractions must hold at least one mass fraction")
    V.check_finite(f, "fractions")
    if np.any((f <= 0) | (f >= 1)):
        raise ValueError(f"fractions must lie in (0, 1), got {f.tolist()}")
    return f


def _radii_of(p, m, centre, f):
    r = np.linalg.norm(p - centre, axis=1)
    order = np.argsort(r, kind="stable")
    r, m = r[order], m[order]
    cum = np.cumsum(m)
    # mass fraction at each sorted point: the midpoint of its own mass
    frac = (cum - 0.5 * m) / cum[-1]
    return np.interp(f, frac, r)


def lagrangian_radii(pos, mass=None, *, fractions=(0.1, 0.5, 0.9), center=None, labels=None):
    """Radii enclosing given fractions of the mass (Lagrangian radii).

    The particles are sorted by distance ``r`` from the centre; the mass
    fraction at a particle is the mass of those closer plus half its own,
    over the total, and the radius of fraction ``f`` is interpolated
    linearly in that fraction. For a uniform ball of radius ``R`` it is
    ``R f^(1/3)``; for a Plummer sphere of scale ``a``,
    ``a / sqrt(f^(-2/3) - 1)``.

    Parameters
    ----------
    pos : array_like, shape (n, d)
        Positions (length units), n >= 1.
    mass : array_like, shape (n,), optional
        Masses (> 0); equal masses by default.
    fractions : sequence of float, default (0.1, 0.5, 0.9)
        Mass fractions in (0, 1).
    center : array_like, shape (d,) or (g, d), optional
        Centre of the spheres; by default the centre of mass (of each group
        when ``labels`` is given). A (g, d) array gives one centre per group.
    labels : array_like of int, shape (n,), optional
        Group of each particle (e.g. which galaxy it came from): the radii
        are then computed for each group about its own centre.

    Returns
    -------
    ndarray, shape (k,) or (g, k)
        Radii (length units) per fraction; with ``labels``, one row per
        group in the order of ``numpy.unique(labels)``.
    """
    pos = _array_points(pos, "pos")
    n, d = pos.shape
    if n == 0:
        raise ValueError("pos must hold at least one point")
    mass = np.ones(n) if mass is None else V.as_masses(mass, "mass", n)
    f = _fractions(fractions)
    uniq, groups = _groups(labels, n)
    if center is not None:
        c = V._as_float_array(center, "center", copy=True)
        V.check_finite(c, "center")
        if c.shape == (d,):
            c = np.broadcast_to(c, (len(groups), d))
        elif c.shape != (len(groups), d):
            raise ValueError(f"center must have shape ({d},) or ({len(groups)}, {d}), got "
                             f"{c.shape}")
    out = np.empty((len(groups), len(f)))
    for g, rows in enumerate(groups):  # one pass per group (galaxies), not per particle
        p, m = pos[rows], mass[rows]
        centre = (m @ p) / m.sum() if center is None else c[g]
        out[g] = _radii_of(p, m, centre, f)
    return out[0] if uniq is None else out


def nbody_energies(pos, vel, mass, *, G=1.0, softening=0.0, method="auto", theta=0.7,
                   labels=None):
    """Kinetic and potential energy and virial ratio of a self-gravitating set.

    ``K = sum m |v|^2 / 2`` (in the frame given), ``W = sum m phi / 2`` with
    the potential ``phi`` from :func:`slodpy.nbody.potential` (each pair
    once), ``E = K + W``, and the virial ratio ``2 K_com / |W|`` with the
    kinetic energy ``K_com`` in the centre-of-mass frame (1 in equilibrium).

    Parameters
    ----------
    pos, vel : array_like, shape (n, d)
        Positions and velocities (N-body units, or SI with ``G`` in SI).
    mass : array_like, shape (n,), or float
        Masses, > 0.
    G, softening, method, theta :
        Of :func:`slodpy.nbody.potential` (gravitational constant, Plummer
        softening length, ``"auto"``/``"direct"``/``"barnes-hut"``, opening
        angle). Use the softening the simulation used.
    labels : array_like of int, shape (n,), optional
        Also the virial ratio of each group on its own (its own potential,
        its own centre-of-mass frame), in the order of ``numpy.unique``.

    Returns
    -------
    dict
        ``kinetic``, ``potential``, ``energy`` (energy units), ``virial_ratio``
        (dimensionless; NaN when ``W`` is 0), and with ``labels``
        ``virial_ratio_per_label`` (ndarray, shape (g,)).
    """
    from slodpy.nbody import potential

    pos = V.as_points(pos, "pos")
    n, d = pos.shape
    vel = V.as_points(vel, "vel", d=d, n=n)
    mass = V.as_masses(mass, "mass", n)

    def parts(p, v, m):
        kin = 0.5 * float(m @ np.einsum("ij,ij->i", v, v))
        if len(p) < 2:
            return kin, kin, 0.0
        v_com = (m @ v) / m.sum()
        u = v - v_com
        kin_com = 0.5 * float(m @ np.einsum("ij,ij->i", u, u))
        phi = potential(p, m, method=method, theta=theta, softening=softening, G=G)
        return kin, kin_com, 0.5 * float(m @ phi)

    kin, kin_com, pot = parts(pos, vel, mass)
    out = {"kinetic": kin, "potential": pot, "energy": kin + pot,
           "virial_ratio": 2.0 * kin_com / abs(pot) if pot != 0 else np.nan}
    if labels is not None:
        _, groups = _groups(labels, n)
        q = np.empty(len(groups))
        for g, rows in enumerate(groups):
            _, kc, w = parts(pos[rows], vel[rows], mass[rows])
            q[g] = 2.0 * kc / abs(w) if w != 0 else np.nan
        out["virial_ratio_per_label"] = q
    return out


def virial_ratio(pos, vel, mass, *, G=1.0, softening=0.0, method="auto", theta=0.7):
    """Virial ratio ``2 K / |W|`` in the centre-of-mass frame (1 in equilibrium).

    See :func:`nbody_energies` for the definitions and parameters.

    Returns
    -------
    float
    """
    return nbody_energies(pos, vel, mass, G=G, softening=softening, method=method,
                          theta=theta)["virial_ratio"]


def _rel(run, ref):
    run, ref = np.asarray(run, dtype=np.float64), np.asarray(ref, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(ref != 0, np.abs(run - ref) / np.abs(ref),
                        np.where(run == ref, 0.0, np.inf))


def galaxy_error(ref_state, run_state, *, fractions=(0.1, 0.5, 0.9), labels_ref=None,
                 labels_run=None, G=1.0, softening=0.0, method="auto", theta=0.7):
    """Relative differences of a galaxy's global quantities, run against reference.

    The quantities are the Lagrangian radii (:func:`lagrangian_radii`, of all
    stars about their centre of mass, and of each group about its own when
    labels are given), the virial ratio and the total energy
    (:func:`nbody_energies`); each difference is ``|x_run - x_ref| / |x_ref|``.
    Particles need not be matched: these are properties of the whole set.

    Parameters
    ----------
    ref_state, run_state : tuple (pos, vel, mass)
        Arrays of shape (n, d), (n, d), (n,) (and (m, d), (m, d), (m,)).
    fractions : sequence of float
        Mass fractions of the Lagrangian radii.
    labels_ref, labels_run : array_like of int, optional
        Group of each star of each state (both or neither), for example
        ``ids >= n // 2`` for the galaxy scene's two spheres.
    G, softening, method, theta :
        See :func:`nbody_energies`.

    Returns
    -------
    dict
        ``lagrangian_rel`` (ndarray (k,), per fraction, all stars),
        ``lagrangian_rel_per_label`` ((g, k), with labels),
        ``lagrangian_rel_max`` (largest of all of those), ``virial_rel``,
        ``energy_rel`` (dimensionless), and the values themselves:
        ``lagrangian_ref``, ``lagrangian_run``, ``virial_ref``, ``virial_run``,
        ``energy_ref``, ``energy_run``.
    """
    if (labels_ref is None) != (labels_run is None):
        raise ValueError("give labels_ref and labels_run both, or neither")
    f = _fractions(fractions)
    vals = {}
    for key, state, lab in (("ref", ref_state, labels_ref), ("run", run_state, labels_run)):
        vals[key] = _galaxy_values(state, lab, f, G, softening, method, theta, key)
    return _galaxy_compare(vals["ref"], vals["run"])


def _galaxy_values(state, lab, f, G, softening, method, theta, key):
    try:
        pos, vel, mass = state
    except (TypeError, ValueError):
        raise TypeError(f"{key}_state must be a tuple (pos, vel, mass)") from None
    e = nbody_energies(pos, vel, mass, G=G, softening=softening, method=method, theta=theta)
    r = lagrangian_radii(pos, mass, fractions=f)
    rl = None if lab is None else lagrangian_radii(pos, mass, fractions=f, labels=lab)
    return r, rl, e


def _galaxy_compare(ref_vals, run_vals):
    (ra, rla, ea), (rb, rlb, eb) = ref_vals, run_vals
    out = {"lagrangian_rel": _rel(rb, ra)}
    worst = float(out["lagrangian_rel"].max())
    if rla is not None:
        if rla.shape != rlb.shape:
            raise ValueError(f"ref and run have different groups: {rla.shape[0]} and "
                             f"{rlb.shape[0]}")
        out["lagrangian_rel_per_label"] = _rel(rlb, rla)
        worst = max(worst, float(out["lagrangian_rel_per_label"].max()))
    out["lagrangian_rel_max"] = worst
    out["virial_rel"] = float(_rel(eb["virial_ratio"], ea["virial_ratio"]))
    out["energy_rel"] = float(_rel(eb["energy"], ea["energy"]))
    out.update(lagrangian_ref=ra, lagrangian_run=rb, virial_ref=ea["virial_ratio"],
               virial_run=eb["virial_ratio"], energy_ref=ea["energy"], energy_run=eb["energy"])
    return out


def _labels_for(labels, ids, name):
    """Labels of the rows of a snapshot: ``labels(ids)`` or ``labels[ids]``."""
    if labels is None:
        return None
    lab = labels(ids) if callable(labels) else np.asarray(labels)[ids]
    return _labels_array(lab, len(ids))


def galaxy_distance(ref, run, *, fractions=(0.1, 0.5, 0.9), labels=None, G=1.0,
                    softening=0.0, method="auto", theta=0.7, cache=None):
    """:func:`galaxy_error` at every paired snapshot of two runs.

    Parameters
    ----------
    ref, run : Log, path, mapping or list of mappings
        See the module docstring (``pos``, ``vel``, ``mass``; ``ids`` for labels).
    fractions : sequence of float
    labels : callable or array_like of int, optional
        The group of each particle by id: ``labels(ids)`` or ``labels[ids]``.
        :func:`galaxy_labels` gives the galaxy scene's two spheres.
    G, softening, method, theta :
        See :func:`nbody_energies` (the scene's ``softening``).
    cache : dict, optional
        Pass the same (initially empty) dict to every call that judges a
        run against the same reference with the same options: the
        reference's values (a potential per snapshot) are then computed once.

    Returns
    -------
    dict
        ``lagrangian_rel_max`` (largest over snapshots, fractions and groups),
        ``lagrangian_rel_final`` (largest over fractions and groups at the last
        snapshot), ``lagrangian_rel_per_fraction_final`` (all stars about
        their common centre, (k,)), ``lagrangian_rel_per_label_final``
        ((g, k), each group about its own centre; None without labels),
        ``virial_rel_max``, ``virial_rel_final``, ``energy_rel_max``,
        ``energy_rel_final``, and per-snapshot ``steps``, ``time``,
        ``lagrangian_rel`` ((s, k), all stars), ``lagrangian_worst`` (s,),
        ``lagrangian_ref``, ``lagrangian_run`` ((s, k)), ``virial_ref``,
        ``virial_run``, ``energy_ref``, ``energy_run``, ``virial_rel``,
        ``energy_rel`` ((s,)).
    """
    f = _fractions(fractions)
    if cache is not None and not isinstance(cache, dict):
        raise TypeError(f"cache must be a dict, got {type(cache).__name__}")
    pairs = paired_snapshots(ref, run)
    rows = []
    for a, b in pairs:
        state = []
        for s, name in ((a, "ref"), (b, "run")):
            p = _points(s, "pos", name)
            v = _points(s, "vel", name)
            state.append((p, v, _mass(s, len(p), name), _ids(s, len(p), name)))
        (pa, va, ma, ia), (pb, vb, mb, ib) = state
        _check_dims(pa, pb, a.step)
        key = (a.step, len(pa))
        if cache is not None and key in cache:
            ref_vals = cache[key]
        else:
            ref_vals = _galaxy_values((pa, va, ma), _labels_for(labels, ia, "ref"), f, G,
                                      softening, method, theta, "ref")
            if cache is not None:
                cache[key] = ref_vals
        lab_b = _labels_for(labels, ib, "run")
        rows.append(_galaxy_compare(ref_vals, _galaxy_values((pb, vb, mb), lab_b, f, G,
                                                             softening, method, theta, "run")))
    worst = np.array([r["lagrangian_rel_max"] for r in rows])
    virial = np.array([r["virial_rel"] for r in rows])
    energy = np.array([r["energy_rel"] for r in rows])
    return {
        "lagrangian_rel_max": float(worst.max()),
        "lagrangian_rel_final": float(worst[-1]),
        "lagrangian_rel_per_fraction_final": rows[-1]["lagrangian_rel"],
        "lagrangian_rel_per_label_final": rows[-1].get("lagrangian_rel_per_label"),
        "virial_rel_max": float(virial.max()), "virial_rel_final": float(virial[-1]),
        "energy_rel_max": float(energy.max()), "energy_rel_final": float(energy[-1]),
        "steps": np.array([a.step for a, _ in pairs], dtype=np.int64),
        "time": np.array([a.time for a, _ in pairs]),
        "lagrangian_rel": np.array([r["lagrangian_rel"] for r in rows]),
        "lagrangian_worst": worst,
        "lagrangian_ref": np.array([r["lagrangian_ref"] for r in rows]),
        "lagrangian_run": np.array([r["lagrangian_run"] for r in rows]),
        "virial_ref": np.array([r["virial_ref"] for r in rows]),
        "virial_run": np.array([r["virial_run"] for r in rows]),
        "energy_ref": np.array([r["energy_ref"] for r in rows]),
        "energy_run": np.array([r["energy_run"] for r in rows]),
        "virial_rel": virial, "energy_rel": energy,
    }


def galaxy_labels(n):
    """Labels by id of the galaxy scene's colliding pair: 0 for the first ``n // 2`` stars, else 1.

    Parameters
    ----------
    n : int
        Stars in the scene (``scenes.galaxy(n=...)``).

    Returns
    -------
    callable
        ``labels(ids) -> ndarray of int``, for :func:`galaxy_distance`.
    """
    half = V.integer(n, "n", minimum=0) // 2

    def labels(ids):
        return (np.asarray(ids) >= half).astype(np.int64)

    return labels


# -- smoke: height and width profile of a plume ----------------------------------------
def _height_quantiles(q):
    q = V._as_float_array(q, "height_quantiles", copy=True).ravel()
    if q.size == 0 or np.any((q < 0) | (q > 1)) or not np.all(np.isfinite(q)):
        raise ValueError(f"height_quantiles must be numbers in [0, 1], got {q.tolist()}")
    return q


def plume_profile(pos, *, height_quantiles=(0.1, 0.25, 0.5, 0.75, 0.9), height_edges=None,
                  n_bins=10, min_count=10, up=-1):
    """Height and width profile of a plume.

    The *height profile* is the given quantiles of the particles' height
    (coordinate ``up``). The *width profile* is, in each height bin, the
    median horizontal distance of its particles from their horizontal
    median point: the radius holding half the bin's particles, robust to a
    few strays (for particles uniform in a disk of radius ``R`` it is
    ``R / sqrt(2)``).

    Parameters
    ----------
    pos : array_like, shape (n, d)
        Positions (m), d = 2 or 3, n >= 1.
    height_quantiles : sequence of float in [0, 1]
    height_edges : array_like, shape (b + 1,), optional
        Increasing edges (m) of the height bins. By default ``n_bins`` equal
        bins over this sample's 1 % to 99 % height range.
    n_bins : int, default 10
        Height bins when ``height_edges`` is not given.
    min_count : int, default 10
        Bins with fewer particles get a NaN width.
    up : int, default -1
        The vertical axis.

    Returns
    -------
    dict
        ``heights`` (m, per quantile), ``quantiles``, ``edges`` (m),
        ``width`` (m, per bin), ``count`` (particles per bin),
        ``center`` (m, horizontal median per bin, shape (b, d - 1)).
    """
    pos = V.as_points(pos, "pos")
    n, d = pos.shape
    if n == 0:
        raise ValueError("pos must hold at least one particle")
    up = V.integer(up, "up")
    if not -d <= up < d:
        raise ValueError(f"up must be an axis of the {d}-D positions, got {up}")
    up %= d
    q = _height_quantiles(height_quantiles)
    min_count = V.integer(min_count, "min_count", minimum=1)
    z = pos[:, up]
    horiz = np.delete(pos, up, axis=1)
    if height_edges is None:
        n_bins = V.integer(n_bins, "n_bins", minimum=1)
        lo, hi = np.quantile(z, [0.01, 0.99])
        if not hi > lo:
            lo, hi = lo - 0.5, hi + 0.5
        edges = np.linspace(lo, hi, n_bins + 1)
    else:
        edges = V._as_float_array(height_edges, "height_edges", copy=True).ravel()
        V.check_finite(edges, "height_edges")
        if edges.size < 2 or np.any(np.diff(edges) <= 0):
            raise ValueError("height_edges must be at least two increasing heights")
    nb = len(edges) - 1
    b = np.searchsorted(edges, z, side="right") - 1
    inside = (b >= 0) & (b < nb)
    b, hz = b[inside], horiz[inside]
    order = np.argsort(b, kind="stable")
    b, hz = b[order], hz[order]
    cuts = np.searchsorted(b, np.arange(nb + 1))
    width = np.full(nb, np.nan)
    center = np.full((nb, d - 1), np.nan)
    count = np.diff(cuts)
    for k in range(nb):  # one pass per height bin, over that bin's particles
        if count[k] < min_count:
            continue
        h = hz[cuts[k]:cuts[k + 1]]
        c = np.median(h, axis=0)
        center[k] = c
        width[k] = float(np.median(np.linalg.norm(h - c, axis=1)))
    return {"heights": np.quantile(z, q), "quantiles": q, "edges": edges, "width": width,
            "count": count, "center": center}


def plume_error(pos_ref, pos_run, *, height_quantiles=(0.1, 0.25, 0.5, 0.75, 0.9), n_bins=10,
                min_count=10, up=-1):
    """Differences of a run's plume profile from the reference's (:func:`plume_profile`).

    Both profiles use the reference's height bins. The height error of
    quantile ``q`` is ``|h_q(run) - h_q(ref)| / H``, with ``H`` the
    reference's 1 % to 99 % height range; the width error is the relative
    difference ``|w(run) - w(ref)| / w(ref)`` per bin, averaged over the bins
    with a width in both, weighted by the reference's particles per bin.

    Parameters
    ----------
    pos_ref, pos_run : array_like, shape (n, d), (m, d)
        Positions (m).
    height_quantiles, n_bins, min_count, up
        See :func:`plume_profile`.

    Returns
    -------
    dict
        ``height_rel`` (per quantile), ``height_rel_max``, ``width_rel``
        (per bin, NaN where missing), ``width_rel_mean`` (weighted mean),
        ``width_rel_max``, and the two profiles ``profile_ref``,
        ``profile_run``.
    """
    a = plume_profile(pos_ref, height_quantiles=height_quantiles, n_bins=n_bins,
                      min_count=min_count, up=up)
    d = a["center"].shape[1] + 1
    pb = V.as_points(pos_run, "pos_run", d=d)
    if len(pb) == 0:
        nb = len(a["width"])
        return {"height_rel": np.full(len(a["heights"]), np.inf), "height_rel_max": np.inf,
                "width_rel": np.full(nb, np.nan), "width_rel_mean": np.nan,
                "width_rel_max": np.nan, "profile_ref": a, "profile_run": None}
    b = plume_profile(pb, height_quantiles=height_quantiles, height_edges=a["edges"],
                      min_count=min_count, up=up)
    span = float(a["edges"][-1] - a["edges"][0])
    height_rel = np.abs(b["heights"] - a["heights"]) / span
    w_rel = np.abs(b["width"] - a["width"]) / a["width"]
    ok = np.isfinite(w_rel)
    w_mean = float(np.average(w_rel[ok], weights=a["count"][ok])) if ok.any() else np.nan
    return {"height_rel": height_rel, "height_rel_max": float(height_rel.max()),
            "width_rel": w_rel, "width_rel_mean": w_mean,
            "width_rel_max": float(w_rel[ok].max()) if ok.any() else np.nan,
            "profile_ref": a, "profile_run": b}


def plume_distance(ref, run, *, height_quantiles=(0.1, 0.25, 0.5, 0.75, 0.9), n_bins=10,
                   min_count=10, up=-1):
    """:func:`plume_error` at every paired snapshot of two runs.

    Parameters
    ----------
    ref, run : Log, path, mapping or list of mappings
        See the module docstring.
    height_quantiles, n_bins, min_count, up
        See :func:`plume_profile`.

    Returns
    -------
    dict
        ``height_rel_max``, ``height_rel_final`` (largest over quantiles,
        over the snapshots and at the last), ``width_rel_mean`` (mean over
        snapshots), ``width_rel_final``, and per-snapshot ``steps``,
        ``time``, ``height_rel`` ((s, k)), ``width_rel_per_snapshot`` (s,).
    """
    pairs = paired_snapshots(ref, run)
    h, w, steps, times = [], [], [], []
    for a, b in pairs:
        pa = _points(a, "pos", "ref")
        pb = _points(b, "pos", "run")
        if len(pa) == 0:
            continue  # nothing to profile yet (an emitting scene's first steps)
        _check_dims(pa, pb, a.step)
        r = plume_error(pa, pb, height_quantiles=height_quantiles, n_bins=n_bins,
                        min_count=min_count, up=up)
        h.append(r["height_rel"])
        w.append(r["width_rel_mean"])
        steps.append(a.step)
        times.append(a.time)
    if not h:
        raise ValueError("the reference has no particles at any paired snapshot")
    h, w = np.array(h), np.array(w)
    hm = h.max(axis=1)
    return {"height_rel_max": float(hm.max()), "height_rel_final": float(hm[-1]),
            "width_rel_mean": float(np.nanmean(w)) if np.isfinite(w).any() else np.nan,
            "width_rel_final": float(w[-1]),
            "steps": np.array(steps, dtype=np.int64), "time": np.array(times),
            "height_rel": h, "width_rel_per_snapshot": w}


# -- fountain: where the drops land ------------------------------------------------------
def landed(pos, *, ground=0.0, tol=0.05, up=-1):
    """Which particles lie on the ground (within ``tol`` of its height).

    Parameters
    ----------
    pos : array_like, shape (n, d)
        Positions (m).
    ground : float or callable
        Ground height (m), or a function of the horizontal positions
        ``(n, d - 1) -> (n,)`` such as :meth:`slodpy.HeightField.height`.
    tol : float
        Half-thickness (m) of the layer counted as landed, > 0.
    up : int
        The vertical axis.

    Returns
    -------
    ndarray of bool, shape (n,)
    """
    pos = _array_points(pos, "pos")
    tol = V.positive(tol, "tol")
    n, d = pos.shape
    up = V.integer(up, "up") % d
    if n == 0:
        return np.zeros(0, dtype=bool)
    if callable(ground):
        h = np.asarray(ground(np.delete(pos, up, axis=1)), dtype=np.float64)
        if h.shape != (n,):
            raise ValueError(f"ground(horiz) must return shape ({n},), got {h.shape}")
    else:
        h = V.real(ground, "ground")
    return np.abs(pos[:, up] - h) <= tol


def landing_error(pos_ref, pos_run, *, ground=0.0, tol=0.05, up=-1, bins=(8, 16, 32),
                  quantiles=(0.01, 0.99), max_samples=2000, seed=0):
    """Distance between the landing (splash) patterns of two particle sets.

    The landed particles of each set (:func:`landed`) give a sample of
    horizontal positions. Three distances between the samples are returned:
    the multi-scale density L1 on the reference sample's robust extent
    (:func:`density_l1`; bounded, and blind to a few far outliers), the
    energy distance (:func:`energy_distance_nd`) and the mean 1-D
    Wasserstein-1 distance of the marginals; plus the fraction of the
    particles that landed in each set (a run whose drops fall through the
    ground lands fewer).

    Parameters
    ----------
    pos_ref, pos_run : array_like, shape (n, d), (m, d)
        Positions (m), d = 2 or 3.
    ground, tol, up
        See :func:`landed`.
    bins, quantiles
        Of the density L1 (:func:`density_l1`).
    max_samples, seed
        See :func:`energy_distance_nd`.

    Returns
    -------
    dict
        ``density_l1`` (mean over scales, in [0, 2]), ``density_l1_per_scale``,
        ``energy`` (m), ``wasserstein`` (m), ``wasserstein_per_axis`` (m),
        ``n_ref``, ``n_run`` (landed counts), ``landed_fraction_ref``,
        ``landed_fraction_run``. Distances are NaN when either sample is
        empty (the density L1 is then 2 if only one is empty).
    """
    from scipy.stats import wasserstein_distance

    pa = V.as_points(pos_ref, "pos_ref")
    pb = V.as_points(pos_run, "pos_run", d=pa.shape[1])
    d = pa.shape[1]
    up = V.integer(up, "up") % d
    xa = np.delete(pa[landed(pa, ground=ground, tol=tol, up=up)], up, axis=1)
    xb = np.delete(pb[landed(pb, ground=ground, tol=tol, up=up)], up, axis=1)
    out = {"n_ref": len(xa), "n_run": len(xb),
           "landed_fraction_ref": len(xa) / len(pa) if len(pa) else np.nan,
           "landed_fraction_run": len(xb) / len(pb) if len(pb) else np.nan}
    dl = density_l1(xa, xb, bins=bins, quantiles=quantiles)
    out.update(density_l1=dl["mean"], density_l1_per_scale=dl["per_scale"])
    if len(xa) == 0 or len(xb) == 0:
        out.update(energy=np.nan, wasserstein=np.nan, wasserstein_per_axis=np.full(d - 1, np.nan))
        return out
    per_axis = np.array([wasserstein_distance(xa[:, i], xb[:, i]) for i in range(d - 1)])
    out.update(energy=energy_distance_nd(xa, xb, max_samples=max_samples, seed=seed),
               wasserstein=float(per_axis.mean()), wasserstein_per_axis=per_axis)
    return out
