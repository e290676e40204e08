"""Newtonian self-gravity of bodies: direct summation and Barnes-Hut.

The force law is Newton's, softened after Plummer,

.. math::

    \\mathbf a_i = G \\sum_{j \\ne i} m_j \\frac{\\mathbf x_j - \\mathbf x_i}
                 {(|\\mathbf x_j - \\mathbf x_i|^2 + \\epsilon_{ij}^2)^{3/2}},
    \\qquad
    \\phi_i = -G \\sum_{j \\ne i} \\frac{m_j}
                 {(|\\mathbf x_j - \\mathbf x_i|^2 + \\epsilon_{ij}^2)^{1/2}},

with the pair softening :math:`\\epsilon_{ij} = \\max(\\epsilon_i, \\epsilon_j)`
(symmetric, so direct summation conserves momentum). In 2-D the same
inverse-square law acts in the plane (the bodies are points of a plane in
3-D space, not a 2-D logarithmic potential).

Units are whatever ``G`` says: with SI masses (kg) and positions (m) and
``G = 6.674e-11`` the accelerations are in m/s^2 and potentials in J/kg; the
default ``G = 1`` gives N-body units.

Two methods:

* ``"direct"``: every pair, O(N^2), exact to rounding; compiled, threaded,
  cache-blocked.
* ``"barnes-hut"``: an octree (a quadtree in 2-D) in Morton order, built in
  O(N log N), walked once per group of nearby targets, O(N log N).

``accelerations(..., tidal=True)`` also returns the tidal tensor
``d a_i / d x_i`` of each target, from the same sums (see
:func:`accelerations`); :meth:`NBodyGravity.jacobian` gives it to the SLOD layer.

Opening criterion (Barnes-Hut)
------------------------------
Targets are taken in Morton order, in groups of up to 32. A tree node with
centre of mass ``c``, mass ``M``, tight bounding box of side ``l`` (largest
extent), offset ``delta`` between ``c`` and the box centre, ``b_max`` (a bound
on the distance from ``c`` to its farthest body) and traceless quadrupole
``Q`` is used as a multipole (monopole, plus quadrupole with
``quadrupole=True``) for the whole group when

    ``r_min > max(l / theta + delta, b_max / theta)``, and, for monopoles,
    ``r_min > 3 sqrt(|Q|_F / M) / theta + delta``,

``r_min`` being the distance from ``c`` to the group's bounding box. The
``b_max`` term (Salmon & Warren 1994) keeps a node whose mass sits in one
corner (a dense clump) from being accepted closer than its farthest body
allows; the ``Q`` term bounds a monopole's leading error, its quadrupole
field, to ``0.39 theta^2`` of its own pull, so flat, elongated or lopsided
nodes (a thin disk, two clumps) open where an even cube of the same size
would not. An opened leaf contributes its bodies exactly.

Accuracy
--------
Relative acceleration error ``|a_BH - a_direct| / |a_direct|`` on a Plummer
sphere of N = 10^5 equal masses, over 5000 random bodies (made by
``python paper_figures/nbody_error_vs_theta.py``, which also draws the
figure; on a uniform cube p99 is about 1.6x larger):

=====  ================  =============  ==================  ===============
theta  median, monopole  p99, monopole  median, quadrupole  p99, quadrupole
=====  ================  =============  ==================  ===============
0.2    2.1e-5            6.9e-5         4.5e-6              2.6e-5
0.3    6.3e-5            3.0e-4         2.0e-5              1.0e-4
0.5    2.3e-4            1.3e-3         9.4e-5              5.2e-4
0.7    6.6e-4            3.4e-3         3.6e-4              1.8e-3
1.0    1.8e-3            9.3e-3         1.1e-3              6.6e-3
=====  ================  =============  ==================  ===============

Errors shrink as theta shrinks, and the quadrupole beats the monopole at
every theta. The monopole's quadrupole-error term opens more nodes than the
quadrupole walk does, so per unit of time the quadrupole is now usually the
faster way to a given accuracy (``docs/nbody.md``, also for the hard cases:
an off-centre clump, two spheres of very different density, a thin disk).
For reference, pytreegrav at its default theta = 0.7 has p99 = 6.0e-3 at
this N. The kernels evaluate ``1/sqrt`` to ~1e-16 relative, so theta -> 0
converges to direct summation.

``accelerations(..., precision="mixed")`` computes Barnes-Hut's monopole
pairs in single precision and sums them in double: about 1e-7 relative error
a pair (1e-6 a body at most), below the table's errors from theta ~ 0.3 up,
for about 1.5x the speed with the AVX2 kernels (``docs/nbody.md``, *Mixed
precision*). The default is double.
"""

from __future__ import annotations

import numbers

import numpy as np

from slodpy import _validate as V
from slodpy._core import _nbody
from slodpy.forces import Force

__all__ = [
    "accelerations",
    "potential",
    "NBodyGravity",
    "plummer_sphere",
    "plummer_potential",
    "total_energy",
    "METHODS",
    "PRECISIONS",
    "AUTO_DIRECT_MAX",
    "SIMD_LEVELS",
    "simd_level",
    "simd_levels",
    "use_simd",
]

#: Names accepted by the ``method`` argument.
METHODS = ("auto", "direct", "barnes-hut")

#: Names accepted by the ``precision`` argument of :func:`accelerations`.
PRECISIONS = ("double", "mixed")

#: ``method="auto"`` sums directly up to this many bodies (times targets over
#: bodies, for a subset of targets), and uses Barnes-Hut above. Measured on
#: 2 threads: at theta = 0.7 the two cost the same near N = 2500.
AUTO_DIRECT_MAX = 2500

_LEAF_SIZE = 8      # bodies per tree leaf (unless they share one Morton key)
_GROUP_SIZE = 32    # targets sharing one tree walk
#: direct pairs that cost about one tree walk of a body (NBodyGravity.carry's choice):
#: by hand on the galaxy's clusters at 1e6 stars (AVX-512, 2 threads), a fresh
#: evaluation of 18 800 extended clusters took about 2.4-3 us a body and a direct pair
#: about 0.8 ns
_CARRY_WALK_PAIRS = 3000
#: up to this many pairs NBodyGravity.carry sums the changed bodies' field directly: by
#: hand at 18 800 bodies (AVX-512, 2 threads), 600 scattered targets took 8.7 ms
#: directly and 20.2 ms by a tree (11 ms of it the build over every body, at 100 targets)
_CARRY_DIRECT_PAIRS = 25_000_000
#: the opening criterion of :func:`slodpy._core._nbody.opening_radius`; False
#: restores the plain ``size / theta + delta`` test (for benchmarks only)
_ROBUST_OPENING = True


#: Kernel levels, lowest first: portable C, AVX2, AVX-512 (x86-64 only).
SIMD_LEVELS = _nbody.SIMD_LEVELS


# ---------------------------------------------------------------------------
# pair kernels: the level in use
# ---------------------------------------------------------------------------

def simd_level() -> str:
    """Name of the pair kernels in use: ``"avx512"``, ``"avx2"`` or ``"portable"``.

    By default the best level the CPU has (checked at run time; AVX2 means
    AVX2 and FMA). The vector kernels agree with the portable ones to about
    1e-15 relative; all are float64, accurate to rounding in ``1/sqrt`` over
    the whole double range, and give results that do not depend on the
    thread count.
    """
    return SIMD_LEVELS[_nbody.simd_level()]


def simd_levels() -> tuple:
    """The kernel levels this CPU can run, lowest first (``"portable"`` always)."""
    return SIMD_LEVELS[:_nbody.simd_best() + 1]


def use_simd(level=True) -> str:
    """Select the pair kernels of every n-body call in this process.

    Parameters
    ----------
    level : bool or {"portable", "avx2", "avx512"}, default True
        ``True`` picks the best level the CPU has (the default at import),
        ``False`` the portable C kernels, a name that level; a level the
        CPU cannot run is refused (see :func:`simd_levels`).

    Returns
    -------
    str
        The level now in use (:func:`simd_level`).
    """
    if isinstance(level, (bool, np.bool_)):
        code = _nbody.simd_best() if level else 0
    elif isinstance(level, str) and level in SIMD_LEVELS:
        code = SIMD_LEVELS.index(level)
        if code > _nbody.simd_best():
            raise ValueError(f"level={level!r}: this CPU runs only {', '.join(simd_levels())}")
    else:
        raise ValueError(f"level must be True, False or one of {', '.join(SIMD_LEVELS)}, "
                         f"got {level!r}")
    _nbody.set_simd_level(code)
    return simd_level()


# ---------------------------------------------------------------------------
# argument handling
# ---------------------------------------------------------------------------

def _prepare(pos, mass, method, theta, softening, G, quadrupole, targets, workers):
    pos = V.as_points(pos, "pos")
    n, d = pos.shape
    mass = V.as_masses(mass, "mass", n)
    if not isinstance(method, str) or method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    theta = V.positive(theta, "theta")
    G = V.positive(G, "G", allow_zero=True)
    if not isinstance(quadrupole, bool | np.bool_):
        raise TypeError(f"quadrupole must be a bool, got {type(quadrupole).__name__}")
    eps2, eps_scalar = _softening2(softening, n)
    nthreads = V.threads(workers)

    # the bodies, as structure of arrays in 3-D (z = 0 for a 2-D system)
    src = (*_columns(pos), mass, eps2)

    # the targets: bodies (by index) or free points (zero softening of their own)
    if targets is None:
        tidx = None
        tpos = None
    else:
        tarr = np.asarray(targets)
        if tarr.dtype == bool or not np.issubdtype(tarr.dtype, np.number):
            raise TypeError("targets must be an integer index array or an (m, d) array "
                            f"of positions, got dtype {tarr.dtype}")
        if np.issubdtype(tarr.dtype, np.integer):
            if tarr.ndim != 1:
                raise ValueError(f"targets as indices must be 1-D, got shape {tarr.shape}")
            tidx = tarr.astype(np.int64)
            if tidx.size and (tidx.min() < -n or tidx.max() >= n):
                raise ValueError(f"targets indices must be in [0, {n}), got {tidx.min()}"
                                 f"..{tidx.max()}")
            tidx = np.where(tidx < 0, tidx + n, tidx)
            tpos = None
        else:
            tpos = V.as_points(targets, "targets", d=d)
            tidx = None
    # a second thread pays only above a grain of work: ~2 000 tree walks, or ~2e6
    # direct pairs, per thread (under SLOD the bodies may be a few hundred clusters,
    # where waking a busy core costs more than the whole sum); the result does not
    # depend on the count
    m = n if tidx is None and tpos is None else (len(tidx) if tidx is not None else len(tpos))
    is_direct = method == "direct" or (method == "auto" and n <= AUTO_DIRECT_MAX)
    grain = max(1, 2_000_000 // max(n, 1)) if is_direct else 2048
    nthreads = V.threads_for(m, nthreads, grain)
    return dict(n=n, d=d, src=src, theta=theta, G=G, quad=bool(quadrupole),
                method=method, nthreads=nthreads, tidx=tidx, tpos=tpos,
                eps_scalar=eps_scalar)


def _columns(pts):
    """``x, y, z`` of points (m, d) as contiguous columns, z = 0 in 2-D (the kernels' layout)."""
    cols = [np.ascontiguousarray(pts[:, k]) for k in range(pts.shape[1])]
    if pts.shape[1] == 2:
        cols.append(np.zeros(pts.shape[0]))
    return cols


def _softening2(softening, n):
    """Squared softening per body, and whether it was given as one scalar."""
    if np.ndim(softening) == 0:
        eps = V.positive(softening, "softening", allow_zero=True)
        return np.full(n, eps * eps), True
    eps = V._as_float_array(softening, "softening", copy=False)
    if eps.ndim != 1 or eps.shape[0] != n:
        raise ValueError(f"softening must be a scalar or have shape ({n},), got shape {eps.shape}")
    V.check_finite(eps, "softening")
    if n and eps.min() < 0:
        raise ValueError(f"softening must be >= 0, got {eps.min()!r}")
    return np.ascontiguousarray(eps * eps), False


def _targets_soa(p):
    """Target coordinates, squared softenings and own body index (-1 for a free point)."""
    x, y, z, _, e2 = p["src"]
    if p["tidx"] is not None:
        i = p["tidx"]
        return x[i], y[i], z[i], e2[i], i.copy()
    if p["tpos"] is not None:
        m = p["tpos"].shape[0]
        return (*_columns(p["tpos"]), np.zeros(m), np.full(m, -1, dtype=np.int64))
    return x, y, z, e2, np.arange(p["n"], dtype=np.int64)


def _choose(p, m):
    if p["method"] != "auto":
        return p["method"]
    n = p["n"]
    # direct costs n*m pairs; the tree about (n + m) * log-ish: compare on the body count
    return "direct" if n <= AUTO_DIRECT_MAX or m * n <= AUTO_DIRECT_MAX ** 2 else "barnes-hut"


def _evaluate(p, want_pot, want_tidal=False):
    tx, ty, tz, te2, tself = _targets_soa(p)
    m = tx.shape[0]
    method = _choose(p, m)
    G = p["G"]
    tid = None
    if m == 0:
        out = np.zeros((0,) if want_pot else (0, 3))
        tid = np.zeros((0, 6))
    elif method == "direct":
        x, y, z, mass, e2 = p["src"]
        out = _nbody.direct(x, y, z, mass, e2, np.ascontiguousarray(tx),
                            np.ascontiguousarray(ty), np.ascontiguousarray(tz),
                            np.ascontiguousarray(te2), np.ascontiguousarray(tself),
                            want_pot, G, p["nthreads"], want_tidal)
    else:
        out = _barnes_hut(p, tx, ty, tz, te2, tself, want_pot, want_tidal)
    if want_tidal and m:
        out, tid = out
    if not np.isfinite(out).all() or (want_tidal and not np.isfinite(tid).all()):
        # only reachable by bodies ~1e-100 apart (relative to G m) without softening
        raise ValueError("pos has bodies so close that the unsoftened field overflows "
                         "double precision; pass softening > 0")
    if want_pot:
        return out
    acc = np.ascontiguousarray(out[:, :p["d"]])
    if not want_tidal:
        return acc
    return acc, _tidal_matrix(tid, p["d"])


# (row, column) -> column of the packed (m, 6) tidal array: xx, yy, zz, xy, xz, yz
_TIDAL_SLOTS = np.array([[0, 3, 4], [3, 1, 5], [4, 5, 2]])


def _tidal_matrix(tid, d):
    """Packed six components per target -> symmetric (m, d, d) matrices."""
    return np.ascontiguousarray(tid[:, _TIDAL_SLOTS[:d, :d]])


def _box(x, y, z):
    """Origin and scale of the Morton grid over the bodies (a cube, 2^21 cells a side)."""
    lo = np.array([x.min(), y.min(), z.min()])
    hi = np.array([x.max(), y.max(), z.max()])
    size = float(np.max(hi - lo))
    if not size > 0:
        size = 1.0  # all bodies at one point: any box will do
    # scale so that the top coordinate maps inside the grid
    scale = (2.0 ** 21) / (size * (1.0 + 1e-12))
    if not np.isfinite(scale) or scale == 0:
        scale = np.finfo(float).tiny
    return lo, scale


def _build_tree(p):
    x, y, z, mass, e2 = p["src"]
    lo, scale = _box(x, y, z)
    nt = p["nthreads"]
    keys = _nbody.morton_keys(x, y, z, lo[0], lo[1], lo[2], scale, nt)
    # order: np.argsort(keys, kind="stable"), by radix sort
    order, skeys = _nbody.sort_keys(keys)
    tree = _nbody.Tree(*(_nbody.take(a, order, nt) for a in (x, y, z, mass, e2)),
                       skeys, _LEAF_SIZE)
    return tree, order, lo, scale


def _barnes_hut(p, tx, ty, tz, te2, tself, want_pot, want_tidal=False):
    tree, order, lo, scale = _build_tree(p)
    n = p["n"]
    if p["tidx"] is None and p["tpos"] is None:
        # every body is a target: the tree's own Morton order groups them
        tsorted = np.arange(n, dtype=np.int64)
        # results straight into the input's rows (order[t]: the body of sorted index t)
        return _nbody.tree_eval(tree, tree.x, tree.y, tree.z, tree.e2, tsorted, p["theta"],
                                p["quad"], want_pot, _GROUP_SIZE, p["G"], p["nthreads"],
                                want_tidal, _ROBUST_OPENING, p.get("mixed", False), order)
    # a subset, or free points: sort them into Morton order of the same grid
    tkeys = _nbody.morton_keys(np.ascontiguousarray(tx), np.ascontiguousarray(ty),
                               np.ascontiguousarray(tz), lo[0], lo[1], lo[2], scale,
                               p["nthreads"])
    torder = _nbody.sort_keys(tkeys)[0]
    rank = np.empty(n, dtype=np.int64)
    rank[order] = np.arange(n, dtype=np.int64)
    own = tself[torder]
    own = np.where(own >= 0, rank[np.maximum(own, 0)], -1)
    return _nbody.tree_eval(tree, np.ascontiguousarray(tx[torder]),
                            np.ascontiguousarray(ty[torder]), np.ascontiguousarray(tz[torder]),
                            np.ascontiguousarray(te2[torder]), np.ascontiguousarray(own),
                            p["theta"], p["quad"], want_pot, _GROUP_SIZE, p["G"],
                            p["nthreads"], want_tidal, _ROBUST_OPENING, p.get("mixed", False),
                            torder)


# ---------------------------------------------------------------------------
# public functions
# ---------------------------------------------------------------------------

_COMMON_DOC = """
    Parameters
    ----------
    pos : array_like, shape (n, d)
        Body positions, d = 2 or 3 (length unit of ``G``). Read-only arrays
        are accepted; nothing is modified.
    mass : array_like, shape (n,), or float
        Body masses, strictly positive (a scalar is given to every body).
    method : {"auto", "direct", "barnes-hut"}, default "auto"
        ``"auto"`` sums directly for small systems (see
        :data:`AUTO_DIRECT_MAX`) and uses Barnes-Hut above.
    theta : float, default 0.7
        Barnes-Hut opening parameter, > 0; smaller is more accurate and
        slower (see the accuracy table of :mod:`slodpy.nbody`). Ignored by
        ``"direct"``.
    softening : float or array_like of shape (n,), default 0.0
        Plummer softening length(s), >= 0, in length units. A pair uses
        ``max(eps_i, eps_j)``. Targets given as free positions have no
        softening of their own (they feel ``eps_j``).
    G : float, default 1.0
        Gravitational constant, >= 0.
    quadrupole : bool, default False
        Barnes-Hut cells add their quadrupole moments (more accurate at the
        same theta, about twice the cost per accepted cell).
    targets : None, int array of shape (m,), or float array of shape (m, d)
        Where to evaluate: all bodies (default), the bodies with these
        indices (their own term is excluded), or free points in space
        (every body counts; a body exactly at the point without softening
        contributes nothing).
    workers : int, optional
        Threads (all available by default). Results do not depend on it.
"""


def _precision(precision):
    """Validated ``precision`` argument: True for ``"mixed"``."""
    if not isinstance(precision, str):
        raise TypeError(f"precision must be a str, got {type(precision).__name__}")
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {PRECISIONS}, got {precision!r}")
    return precision == "mixed"


def accelerations(pos, mass, *, method="auto", theta=0.7, softening=0.0, G=1.0,
                  quadrupole=False, targets=None, workers=None, tidal=False,
                  precision="double"):
    p = _prepare(pos, mass, method, theta, softening, G, quadrupole, targets, workers)
    if not isinstance(tidal, bool | np.bool_):
        raise TypeError(f"tidal must be a bool, got {type(tidal).__name__}")
    p["mixed"] = _precision(precision)
    return _evaluate(p, want_pot=False, want_tidal=bool(tidal))


def potential(pos, mass, *, method="auto", theta=0.7, softening=0.0, G=1.0,
              quadrupole=False, targets=None, workers=None) -> np.ndarray:
    p = _prepare(pos, mass, method, theta, softening, G, quadrupole, targets, workers)
    return _evaluate(p, want_pot=True)


accelerations.__doc__ = """Gravitational acceleration of each target, from all bodies.

    Self-interaction is excluded; a pair at zero softened distance
    (coincident bodies without softening) contributes nothing, so the
    result is always finite.
    """ + _COMMON_DOC + """    tidal : bool, default False
        Also return the tidal tensor ``T = d a / d x`` at each target, the
        Jacobian of its acceleration with respect to its own position, from
        the same sums (the same Barnes-Hut interaction lists) as ``acc``. For
        a softened pair ``T = G m [3 r r^T / (r^2 + eps^2)^{5/2} - I / (r^2 +
        eps^2)^{3/2}]``, ``r = x_j - x_i``; the target's own term is excluded,
        as in ``acc``. Barnes-Hut cells add their monopole and, with
        ``quadrupole=True``, the exact derivative of their quadrupole term,
        so ``T`` is the Jacobian of the approximated field itself. Costs
        about one more pass over the interaction lists (portable kernels),
        and nothing when False; ``acc`` is bit-identical either way.
    precision : {"double", "mixed"}, default "double"
        ``"mixed"`` (Barnes-Hut only; ignored by ``"direct"``): each
        monopole pair (bodies and accepted cells; with ``quadrupole=True``
        the bodies, the cells staying double) is computed in single
        precision and summed in double. Positions enter as a pair of floats
        (hi + lo) relative to the tree's centre, or, for cells far from a
        walk group, as one float relative to the group's centre, so each
        pair's separation keeps single precision relative to itself
        wherever the bodies are: about 1e-7 relative error per pair (1e-6 per body at
        most), under Barnes-Hut's own error from ``theta`` ~ 0.3 up (see
        ``docs/nbody.md``, *Mixed precision*), for about 1.5x the speed
        of the monopole evaluation with the AVX2 kernels. A target with a
        pair closer than 1e-8 of the system's size, or out of float's
        range, is summed in double, as are targets far outside the bodies'
        box; the tidal tensor is always double. Deterministic and
        independent of the thread count, like ``"double"``.

    Returns
    -------
    acc : ndarray, shape (m, d)
        Accelerations (length / time^2 in the units of ``G``); m = number of
        targets (n by default).
    tidal : ndarray, shape (m, d, d)
        Only with ``tidal=True``: symmetric tidal tensors (1 / time^2). In
        2-D the in-plane block (the Jacobian of the in-plane acceleration).

    Examples
    --------
    >>> import numpy as np
    >>> from slodpy.nbody import accelerations
    >>> accelerations([[0.0, 0.0], [1.0, 0.0]], [1.0, 2.0])
    array([[ 2.,  0.],
           [-1.,  0.]])
    """

potential.__doc__ = """Gravitational potential at each target, from all bodies.

    Self-interaction is excluded (also its softened self-term).
    """ + _COMMON_DOC + """
    Returns
    -------
    phi : ndarray, shape (m,)
        Potentials (energy per unit mass in the units of ``G``).
    """


def total_energy(pos, vel, mass, G=1.0, softening=0.0) -> float:
    """Total (kinetic + potential) energy of a self-gravitating system, by direct summation.

    Parameters
    ----------
    pos, vel : array_like, shape (n, d)
        Positions and velocities.
    mass : array_like, shape (n,), or float
        Masses, > 0.
    G : float, default 1.0
        Gravitational constant.
    softening : float or array_like of shape (n,), default 0.0
        Plummer softening, as in :func:`accelerations`.

    Returns
    -------
    energy : float
        ``sum m v^2 / 2 + sum m phi / 2`` (each pair counted once).
    """
    pos = V.as_points(pos, "pos")
    n, d = pos.shape
    vel = V.as_points(vel, "vel", d=d, n=n)
    mass = V.as_masses(mass, "mass", n)
    kin = 0.5 * float(np.sum(mass * np.einsum("ij,ij->i", vel, vel)))
    if n < 2:
        return kin
    phi = potential(pos, mass, method="direct", softening=softening, G=G)
    return kin + 0.5 * float(np.dot(mass, phi))


def plummer_potential(r, M=1.0, a=1.0, G=1.0):
    """Analytic potential of a Plummer sphere, ``-G M / sqrt(r^2 + a^2)``.

    Parameters
    ----------
    r : array_like
        Distance(s) from the centre, >= 0.
    M : float, default 1.0
        Total mass, > 0.
    a : float, default 1.0
        Plummer scale radius, > 0.
    G : float, default 1.0
        Gravitational constant.

    Returns
    -------
    phi : ndarray or float
        Potential(s), same shape as ``r``.
    """
    M = V.positive(M, "M")
    a = V.positive(a, "a")
    G = V.positive(G, "G", allow_zero=True)
    r = np.asarray(r, dtype=np.float64)
    V.check_finite(r, "r")
    return -G * M / np.sqrt(r * r + a * a)


def plummer_sphere(n, *, mass=1.0, a=1.0, G=1.0, seed=None, d=3):
    """Sample a Plummer sphere in virial equilibrium (Aarseth, Henon & Wielen 1974).

    Radii come from the inverse of the cumulative mass ``M(r)/M = r^3 /
    (r^2 + a^2)^{3/2}`` (the outer 0.1 % of the mass is cut, as AHW do, to
    avoid stray bodies at huge radii), directions are isotropic, and speeds
    are drawn from the isotropic distribution function ``f(E) ~ (-E)^{7/2}``
    by von Neumann rejection, so the system is in equilibrium.

    Parameters
    ----------
    n : int
        Number of bodies, >= 0.
    mass : float, default 1.0
        Total mass, > 0; each body has ``mass / n``.
    a : float, default 1.0
        Plummer scale radius, > 0 (half-mass radius ~ 1.305 a).
    G : float, default 1.0
        Gravitational constant, > 0 (sets the velocity scale).
    seed : int or numpy.random.Generator, optional
        Random seed, for reproducible samples.
    d : {3, 2}, default 3
        ``d = 2`` returns the projection of the 3-D sphere onto the x-y plane
        (positions and velocities); it is *not* in equilibrium under the
        in-plane force.

    Returns
    -------
    pos : ndarray, shape (n, d)
        Positions, centred on the centre of mass.
    vel : ndarray, shape (n, d)
        Velocities, with zero total momentum.
    mass : ndarray, shape (n,)
        Masses ``mass / n``.
    """
    n = V.integer(n, "n", minimum=0)
    M = V.positive(mass, "mass")
    a = V.positive(a, "a")
    G = V.positive(G, "G")
    d = V.integer(d, "d")
    if d not in (2, 3):
        raise ValueError(f"d must be 2 or 3, got {d}")
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    # radii: invert M(<r) = M x with x uniform in (0, 0.999]
    x = rng.uniform(0.0, 0.999, n)
    x = np.maximum(x, 1e-12)
    r = a / np.sqrt(x ** (-2.0 / 3.0) - 1.0)
    pos = r[:, None] * _isotropic(rng, n)
    # speeds: q = v / v_esc with density q^2 (1 - q^2)^{7/2} on [0, 1], by rejection
    q = np.empty(n)
    todo = np.arange(n)
    while todo.size:
        q1 = rng.uniform(0.0, 1.0, todo.size)
        q2 = rng.uniform(0.0, 0.1, todo.size)
        ok = q2 < q1 * q1 * (1.0 - q1 * q1) ** 3.5
        q[todo[ok]] = q1[ok]
        todo = todo[~ok]
    v_esc = np.sqrt(2.0 * G * M) * (r * r + a * a) ** -0.25
    vel = (q * v_esc)[:, None] * _isotropic(rng, n)
    m = np.full(n, M / n) if n else np.zeros(0)
    if n:
        pos -= pos.mean(axis=0)
        vel -= vel.mean(axis=0)
    return np.ascontiguousarray(pos[:, :d]), np.ascontiguousarray(vel[:, :d]), m


def _isotropic(rng, n):
    """n unit vectors uniform on the sphere."""
    cos_t = rng.uniform(-1.0, 1.0, n)
    phi = rng.uniform(0.0, 2.0 * np.pi, n)
    sin_t = np.sqrt(1.0 - cos_t * cos_t)
    return np.column_stack([sin_t * np.cos(phi), sin_t * np.sin(phi), cos_t])


# ---------------------------------------------------------------------------
# the force
# ---------------------------------------------------------------------------

class NBodyGravity(Force):
    """Mutual Newtonian gravity of the bodies, as a force of :class:`slodpy.Simulation`.

    Adds ``accelerations(pos, mass, ...)`` to the engine's acceleration: the
    acceleration per unit mass of each body, from all the others. Under SLOD
    the bodies are cluster centres of mass carrying the cluster masses, which
    is exactly the monopole of each cluster, so the same force works unchanged.

    Parameters
    ----------
    G : float, default 1.0
        Gravitational constant (6.674e-11 m^3 kg^-1 s^-2 in SI), >= 0.
    softening : float, default 0.0
        Plummer softening length in length units, >= 0 (a scalar, since the
        body set changes as particles are emitted or clustered).
    theta : float, default 0.7
        Barnes-Hut opening parameter, > 0.
    jacobian_theta : float or None, default 1.0
        Opening parameter of the tree walk of :meth:`jacobian` (SLOD's
        affine motion), > 0; None: ``theta``. The tidal tensor moves a
        cluster's members relative to its centre, a correction to the
        cluster's own motion, so it is summed more coarsely than the
        forces: on the galaxy (2e5 stars, one time unit, affine) 1.0 and
        1.3 gave the position error of 0.7 to two digits, and at 1e6 stars
        1.0 took about a quarter off the walk (``docs/slod.md``;
        ``benchmarks/jacobian_theta.py``).
    method : {"auto", "direct", "barnes-hut"}, default "auto"
        See :func:`accelerations`.
    quadrupole : bool, default False
        Quadrupole moments in the Barnes-Hut cells.
    workers : int, optional
        Threads (all by default).
    precision : {"double", "mixed"}, default "double"
        Of the accelerations (see :func:`accelerations`): ``"mixed"`` sums
        Barnes-Hut's monopole pairs in single precision, about 1.3x faster
        on AVX2 at about 1e-6 relative error. The tidal tensor
        (:meth:`jacobian`) is always double.
    cluster_softening : float, optional
        Treat bodies as extended (under SLOD a body is a cluster of stars, not a
        point): a body of size ``s`` (the ``body_size`` SLOD passes, a cluster's
        half breadth; 0 for a single star) is softened by
        ``sqrt(softening^2 + (cluster_softening * s)^2)``. A cluster's field is
        then that of a mass spread over its extent, and two heavy clusters
        passing close do not scatter each other as point masses would. None
        (default): every body is softened by ``softening``.
    cluster_self_gravity : float or None, default 1.0
        Under SLOD, add to each cluster's Jacobian (:meth:`jacobian`, used by
        ``motion="affine"``) the pull of its own mass on its members: the
        field inside a homogeneous ball of mass ``m`` and radius
        ``a = sqrt(softening^2 + (cluster_self_gravity * s)^2)``,
        ``-G m / a^3 I`` (1 / time^2), with ``s`` the cluster's half breadth
        (``body_size``; a body of size 0 is a point and gets none); > 0.
        The tidal tensor of the other bodies is trace-free where they are
        not, so without this term a cluster's members feel no mass between
        them (Poisson's equation asks for a trace of ``-4 pi G rho``). For
        two stars closer than the softening it is their exact softened
        pull; in 2-D it is the slope of a uniform disk's own pull at its
        centre. None: the tidal tensor of the other bodies alone, as before
        this term.

    Notes
    -----
    The self-gravity ball's radius is the cluster's half breadth (1.0),
    not its pair softening: on the galaxy (5e4 stars, one time unit,
    affine, the four settings of ``benchmarks/fidelity.py``) radii from 1
    to 1.5 half breadths lowered the position error at every setting, and
    0.5 (the scene's ``cluster_softening``, a mass twice as concentrated)
    raised it up to 4x: ``benchmarks/self_gravity_scale.py`` measures it
    (``docs/slod.md`` has the numbers).
    """

    has_general = True
    # gravity depends on positions only: velocity Verlet reuses the closing
    # acceleration of the previous step, one tree walk per step instead of two
    velocity_dependent = False
    #: class default, so a force restored from a checkpoint written before it sums in double
    precision = "double"
    #: class default, so a force restored from a checkpoint written before the self-gravity
    #: term keeps the Jacobian it was run with
    cluster_self_gravity = None
    #: class default: a force restored from a checkpoint written before ``jacobian_theta``
    #: walks its tidal tensor at ``theta``
    jacobian_theta = None

    def __init__(self, G=1.0, softening=0.0, theta=0.7, method="auto", quadrupole=False,
                 workers=None, cluster_softening=None, precision="double",
                 cluster_self_gravity=1.0, jacobian_theta=1.0):
        self.G = V.positive(G, "G", allow_zero=True)
        self.cluster_softening = (None if cluster_softening is None else
                                  V.positive(cluster_softening, "cluster_softening",
                                             allow_zero=True))
        self.cluster_self_gravity = (None if cluster_self_gravity is None else
                                     V.positive(cluster_self_gravity, "cluster_self_gravity"))
        #: bodies are extended when either cluster term is on (see Force.sized_bodies)
        self.sized_bodies = (self.cluster_softening is not None
                             or self.cluster_self_gravity is not None)

        if not isinstance(softening, numbers.Real) or isinstance(softening, bool):
            raise TypeError("softening must be a real number (one length for every body)")
        self.softening = V.positive(softening, "softening", allow_zero=True)
        self.theta = V.positive(theta, "theta")
        self.jacobian_theta = (None if jacobian_theta is None else
                               V.positive(jacobian_theta, "jacobian_theta"))
        if not isinstance(method, str) or method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {method!r}")
        self.method = method
        if not isinstance(quadrupole, bool | np.bool_):
            raise TypeError(f"quadrupole must be a bool, got {type(quadrupole).__name__}")
        self.quadrupole = bool(quadrupole)
        _precision(precision)
        self.precision = precision
        self.workers = None if workers is None else V.threads(workers)

    def _softening_for(self, n, body_softening, body_size=None):
        """The scalar softening, or a validated per-body (n,) array in its place."""
        if body_size is not None and self.cluster_softening is not None:
            size = np.asarray(body_size, dtype=np.float64)
            if size.shape != (n,):
                raise ValueError(f"body_size must have shape ({n},), got shape {size.shape}")
            body_softening = np.sqrt(self.softening ** 2 + (self.cluster_softening * size) ** 2)
        if body_softening is None:
            return self.softening
        eps = np.asarray(body_softening)
        if eps.dtype == bool or not np.issubdtype(eps.dtype, np.number):
            raise TypeError(f"body_softening must be a float array, got dtype {eps.dtype}")
        eps = eps.astype(np.float64, copy=False)
        if eps.shape != (n,):
            raise ValueError(f"body_softening must have shape ({n},), got shape {eps.shape}")
        if not np.isfinite(eps).all():
            raise ValueError("body_softening must be finite")
        if n and eps.min() < 0:
            raise ValueError(f"body_softening must be >= 0, got {eps.min()!r}")
        return eps

    def accumulate(self, pos, vel, mass, t, out, *, body_softening=None, body_size=None):
        """Add the gravitational acceleration of every body to ``out``, in place.

        Parameters
        ----------
        pos, vel : ndarray, shape (n, d)
            Body positions and velocities (``vel`` is not read).
        mass : ndarray, shape (n,)
            Body masses.
        t : float
            Time (not read: gravity is static).
        out : ndarray, shape (n, d)
            Accumulator (length / time^2), modified in place.
        body_softening : array_like of shape (n,), optional
            Per-body Plummer softening lengths (>= 0, length units) used
            instead of the scalar ``softening`` (a pair uses the larger of
            its two); under SLOD, each cluster's own softening.
        body_size : array_like of shape (n,), optional
            Size of each body (length units), with ``cluster_softening`` set:
            see the class. SLOD passes each cluster's half breadth.
        """
        if pos.shape[0] < 2:
            return
        eps = self._softening_for(pos.shape[0], body_softening, body_size)
        out += accelerations(pos, mass, method=self.method, theta=self.theta,
                             softening=eps, G=self.G, quadrupole=self.quadrupole,
                             workers=self.workers, precision=self.precision)

    def jacobian(self, pos, vel, mass, t, *, body_softening=None, body_size=None):
        """Jacobians of each body's gravitational acceleration: the tidal tensor.

        ``J_x[i] = d a_i / d x_i``, the tidal tensor of the field of all the
        other bodies at body ``i``, from a tree walk as :meth:`accumulate`'s
        at the opening parameter ``jacobian_theta`` (see ``tidal`` in
        :func:`accelerations`: monopole, plus the quadrupole's derivative
        when ``quadrupole=True``).
        Under SLOD the bodies are cluster centres, and ``J_x`` linearises the
        field across a cluster; with ``body_size`` given and
        ``cluster_self_gravity = c`` set, each extended body's own pull on
        its members, ``-G m_i / (softening^2 + (c s_i)^2)^(3/2) I``, is added
        (see the class).

        Parameters
        ----------
        pos, vel : ndarray, shape (n, d)
            Body positions and velocities (``vel`` is not read).
        mass : ndarray, shape (n,)
            Body masses.
        t : float
            Time (not read).
        body_softening : array_like of shape (n,), optional
            Per-body softening lengths used instead of the scalar
            ``softening``, as in :meth:`accumulate`.
        body_size : array_like of shape (n,), optional
            Size of each body (length units, >= 0): softens it with
            ``cluster_softening``, as in :meth:`accumulate`, and gives its
            self-gravity term with ``cluster_self_gravity``.

        Returns
        -------
        J_x : ndarray, shape (n, d, d)
            Symmetric tidal tensors (1 / time^2); for fewer than two bodies
            the self-gravity terms alone (zeros without them).
        J_v : float
            ``0.0``: gravity does not depend on velocity.
        """
        pos = V.as_points(pos, "pos")
        n, d = pos.shape
        eps = self._softening_for(n, body_softening, body_size)
        if n < 2:
            tid = np.zeros((n, d, d))
        else:
            theta = self.theta if self.jacobian_theta is None else self.jacobian_theta
            _, tid = accelerations(pos, mass, method=self.method, theta=theta,
                                   softening=eps, G=self.G, quadrupole=self.quadrupole,
                                   workers=self.workers, tidal=True)
        if body_size is not None and self.cluster_self_gravity is not None and n:
            tid -= self._self_tide(n, mass, body_size)[:, None, None] * np.eye(d)
        return tid, 0.0

    def _self_tide(self, n, mass, body_size):
        """``G m / a^3`` (1 / time^2, shape (n,)) of each body's own homogeneous ball of
        radius ``a = sqrt(softening^2 + (cluster_self_gravity * s)^2)``; 0 where the size
        ``s`` is 0 (a point)."""
        size = np.asarray(body_size, dtype=np.float64)
        if size.shape != (n,):
            raise ValueError(f"body_size must have shape ({n},), got shape {size.shape}")
        if not np.isfinite(size).all() or (n and size.min() < 0):
            raise ValueError("body_size must be finite and >= 0")
        m = V.as_masses(mass, "mass", n)
        k = np.zeros(n)
        ext = size > 0
        a2 = self.softening ** 2 + (self.cluster_self_gravity * size[ext]) ** 2
        k[ext] = self.G * m[ext] / (a2 * np.sqrt(a2))
        return k

    def carry(self, old, new, kept_old, kept_new, changed, t):
        """The field's change over a regrouping of the bodies (see :meth:`Force.carry`).

        A kept body's cached acceleration is the field of the old bodies;
        the regrouping replaced the old bodies not kept (``gone``) by the new
        ones (``changed``), so the correction there is the field of the new
        bodies less that of the gone ones, summed directly. The changed bodies
        get the field of every new body, summed directly while that is at
        most ``_CARRY_DIRECT_PAIRS`` pairs (they are few and scattered, and a
        tree would first be built over every body), else by this force's
        method. A kept body keeps the softening (``body_size``) of the
        cached evaluation in both, so each pair is softened alike from both
        ends and the pair forces stay equal and opposite, as within one
        evaluation (one force evaluation serves both kicks, as in plain
        velocity Verlet; a fresh one would take the size the members' pass
        has grown since). With ``method="direct"`` and sizes unchanged the
        result is the fresh evaluation's to rounding; with Barnes-Hut the
        kept bodies' field of the gone and new bodies is summed exactly where
        the tree may have grouped them.

        Returns None (evaluate afresh) for fewer than two bodies, or when the
        direct pairs and the changed bodies' walks would cost more than three
        quarters of a fresh evaluation (a walk counted as ``_CARRY_WALK_PAIRS`` pairs;
        ``docs/slod.md``, *One SLOD step*, has what the carry costs and saves).
        """
        n_old, n = old.pos.shape[0], new.pos.shape[0]
        if n < 2 or n_old < 2:
            return None
        d = new.pos.shape[1]
        gone = np.ones(n_old, dtype=bool)
        gone[kept_old] = False
        gone = np.flatnonzero(gone)
        walk = min(n, _CARRY_WALK_PAIRS)
        # the changed bodies are few and scattered: summed directly up to a bound (a
        # tree for them would cost its build over every body first)
        direct = self.method == "direct" or changed.size * n <= _CARRY_DIRECT_PAIRS
        cost = kept_new.size * (gone.size + changed.size) + changed.size * (n if direct
                                                                            else walk)
        if 4 * cost > 3 * n * walk:
            return None  # it would save less than a quarter of a fresh evaluation
        eps_old = np.broadcast_to(self._softening_for(n_old, None, old.size), (n_old,))
        eps_new = self._softening_for(n, None, new.size)
        if np.ndim(eps_new):
            # a kept body keeps the softening it had in the cached evaluation, for the
            # new bodies too: every pair is softened alike from both ends (momentum)
            eps_new = eps_new.copy()
            eps_new[kept_new] = eps_old[kept_old]
        e2_old = eps_old ** 2
        e2_new = np.broadcast_to(eps_new, (n,)) ** 2
        correction = None
        if kept_new.size and (gone.size or changed.size):
            src = np.concatenate([new.pos[changed], old.pos[gone]])
            cols = _columns(src)
            tcols = _columns(new.pos[kept_new])
            m_src = np.concatenate([new.mass[changed], -old.mass[gone]])  # gone: subtracted
            e2_src = np.ascontiguousarray(np.concatenate([e2_new[changed], e2_old[gone]]))
            nthreads = V.threads_for(kept_new.size, V.threads(self.workers),
                                     max(1, 2_000_000 // max(src.shape[0], 1)))
            out = _nbody.direct(cols[0], cols[1], cols[2], np.ascontiguousarray(m_src), e2_src,
                                tcols[0], tcols[1], tcols[2],
                                np.ascontiguousarray(e2_old[kept_old]),
                                np.full(kept_new.size, -1, dtype=np.int64), False, self.G,
                                nthreads, False)
            correction = np.ascontiguousarray(out[:, :d])
            if not np.isfinite(correction).all():
                return None  # a fresh evaluation says what is wrong
        at_changed = np.zeros((changed.size, d))
        if changed.size:
            at_changed = accelerations(new.pos, new.mass,
                                       method="direct" if direct else self.method,
                                       theta=self.theta,
                                       softening=eps_new, G=self.G, quadrupole=self.quadrupole,
                                       targets=changed, workers=self.workers,
                                       precision=self.precision)
        return correction, at_changed

    def energy(self, pos, vel, mass) -> float:
        """Total kinetic + potential energy of the bodies (direct summation)."""
        return total_energy(pos, vel, mass, G=self.G, softening=self.softening)

    def __repr__(self):
        return (f"NBodyGravity(G={self.G}, softening={self.softening}, theta={self.theta}, "
                f"jacobian_theta={self.jacobian_theta}, "
                f"method={self.method!r}, quadrupole={self.quadrupole}, "
                f"cluster_softening={self.cluster_softening}, precision={self.precision!r}, "
                f"cluster_self_gravity={self.cluster_self_gravity})")
