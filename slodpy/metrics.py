"""Error of a run against a full-detail reference, computed from logs only.

Every function takes the *reference* (full detail, same scene, same seed, so
the same particles are emitted with the same ids) and the *run* being judged.
Each may be a :class:`slodpy.log.Log`, a path to a log, a single snapshot given
as a mapping of arrays (``{"pos": (n, d), "ids": (n,), "vel": ..., "mass": ...,
"step": int, "time": float}``), or a list of such mappings. Snapshots are paired
by ``step`` (only steps present in both are compared) and particles by ``ids``
(only ids present in both), so a run can be judged after the fact.

Metrics (all in SI units of the scene: metres, m/s, kg):

==========================  =====================================================
:func:`position_error`      per-particle Euclidean distance, RMS and maximum
:func:`density_distance`    normalised L1 distance of binned densities, in [0, 2]
:func:`landing_distance`    distance between landing (splash) distributions
:func:`com_trajectory_error` distance between the centres of mass over time
:func:`momentum_drift`      relative error of the total momentum
:func:`energy_drift`        relative error of the total (kinetic + potential) energy
:func:`merge_velocity_shifts` velocity jumps caused by cluster merges (from stats)
:func:`speedup`             reference wall time over run wall time
:func:`compare`             all scalar metrics above in one flat dict
==========================  =====================================================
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
    "energy_distance_nd",
    "energy_drift",
    "landing_distance",
    "match_ids",
    "merge_velocity_shifts",
    "momentum_drift",
    "paired_snapshots",
    "position_error",
    "speedup",
    "total_energy",
    "total_momentum",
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
def _density_l1(pa, pb, wa, wb, bins, extent):
    if len(pa) == 0 and len(pb) == 0:
        return 0.0
    if len(pa) == 0 or len(pb) == 0:
        return 2.0
    d = pa.shape[1]
    if extent is None:
        lo = np.minimum(pa.min(axis=0), pb.min(axis=0))
        hi = np.maximum(pa.max(axis=0), pb.max(axis=0))
    else:
        lo, hi = extent
    # a flat axis (all particles at one height) still needs a bin of width > 0
    flat = hi - lo <= 0
    lo = np.where(flat, lo - 0.5, lo)
    hi = np.where(flat, hi + 0.5, hi)
    rng = list(zip(lo.tolist(), hi.tolist(), strict=True))
    ha, _ = np.histogramdd(pa, bins=[bins] * d, range=rng, weights=wa)
    hb, _ = np.histogramdd(pb, bins=[bins] * d, range=rng, weights=wb)
    sa, sb = ha.sum(), hb.sum()
    # particles outside a user extent do not count; an empty grid is all mass lost
    if sa == 0 or sb == 0:
        return 0.0 if sa == sb else 2.0
    return float(np.abs(ha / sa - hb / sb).sum())


def _extent(extent, d):
    if extent is None:
        return None
    ext = np.asarray(extent, dtype=np.float64)
    if ext.shape != (2, d):
        raise ValueError(f"extent must have shape (2, {d}) as (lo, hi), got {ext.shape}")
    V.check_finite(ext, "extent")
    if np.any(ext[1] <= ext[0]):
        raise ValueError(f"extent hi must exceed lo on every axis, got {ext.tolist()}")
    return ext[0], ext[1]


def _auto_bins(n, d):
    """About 10 particles per cell on average, 4 to 64 cells per axis."""
    return int(np.clip(np.floor((max(n, 1) / 10.0) ** (1.0 / d)), 4, 64))


def density_distance(ref, run, *, bins=None, extent=None, weights="count"):
    """Normalised L1 distance between the binned particle densities.

    Both snapshots are histogrammed on the same regular grid of ``bins`` cells
    per axis, each histogram is normalised to sum to 1, and the distance is
    ``sum(|p - q|)``: 0 for identical densities, 2 for densities with no
    occupied cell in common. Particles are not matched: this compares
    distributions, so it also judges runs whose particles differ.

    Parameters
    ----------
    ref, run : Log, path, mapping or list of mappings
        See the module docstring.
    bins : int, optional
        Cells per axis (>= 1). By default chosen per snapshot so that cells
        hold about 10 particles on average (4 to 64 per axis): finer grids
        measure mostly the sampling noise of a finite particle count.
    extent : array_like, shape (2, d), optional
        ``(lo, hi)`` corners of the grid in m; by default, per snapshot, the
        bounding box of both snapshots' particles. Particles outside a given
        extent are ignored.
    weights : {"count", "mass"}
        Number density, or mass density (uses the snapshots' ``mass``).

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
        ext = _extent(extent, d)
        wa = _mass(a, len(pa), "ref") if weights == "mass" else None
        wb = _mass(b, len(pb), "run") if weights == "mass" else None
        nb = _auto_bins(max(len(pa), len(pb)), d) if bins is None else bins
        out[j] = _density_l1(pa, pb, wa, wb, nb, ext)
    return {
        "mean": float(out.mean()),
        "final": float(out[-1]),
        "steps": np.array([a.step for a, _ in pairs], dtype=np.int64),
        "time": np.array([a.time for a, _ in pairs]),
        "per_snapshot": out,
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
            p = p[np.abs(p[:, up] - ground) <= tol]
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
    ground : float
        Ground height in m along ``axis``.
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
        ``matched_fraction``, ``density_l1``, ``density_l1_final``,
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
