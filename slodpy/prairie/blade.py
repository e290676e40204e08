"""The near level's blade: a quadratic Bezier blade with a simulated tip.

After Jahrmann & Wimmer, *Responsive real-time grass rendering for general
3D scenes* (I3D 2017, sec. 5): a blade is the quadratic Bezier curve of its
root ``v0``, guide ``v1`` and tip ``v2``. The tip moves under

* recovery toward the upright rest tip ``v0 + h z``: ``s (v0 + h z - v2)``
  (``s``, the stiffness, in 1/s^2: an angular frequency ``sqrt(s)``);
* gravity, ``-gravity h z`` (``gravity`` in 1/s^2, per metre of blade);
* wind, ``coupling h theta w(v0, t)`` with J&W's alignment factor
  ``theta = (1 - |w_hat . t_hat|) ((v2 - v0) . z / h)``, where ``t_hat`` is
  the blade's root-to-tip direction (a blade already flat along the wind
  catches little of it);
* damping ``-damping vel`` (1/s).

J&W move the tip by the force times the frame time (first order, so a blade
can never overshoot); here the tip has a velocity (semi-implicit Euler), so
it overshoots and settles as a real blade does when the wind starts, and the
validation of J&W (tip above the ground, guide from the tip's lean, curve
length equal to the height) is applied as a position projection whose
displacement sets the new velocity (position-based dynamics). Every
acceleration is proportional to the height, so a blade's motion in units of
its height is independent of its height: the posture table holds one blade.

:func:`step` runs the compiled kernel (OpenMP over blades);
:func:`step_numpy` is the same arithmetic in NumPy, the reference of tests
and benchmarks.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from slodpy import _validate as V

__all__ = ["BladeParams", "step", "step_numpy", "polylines", "polylines_numpy", "rest_pose"]

#: Blades per thread below which the compiled kernels run on one thread (about 1.5 ms of
#: work: waking a second thread on a shared, busy 2-core machine costs more below it).
BLADE_GRAIN = 16384


@dataclass(frozen=True)
class BladeParams:
    """Constants shared by every blade.

    Parameters
    ----------
    damping : float, default 3.0
        Damping rate of the tip in 1/s (>= 0).
    gravity : float, default 3.0
        Gravity per metre of blade height, 1/s^2 (>= 0).
    coupling : float, default 6.0
        Wind coupling per metre of blade height, 1/(m s) (>= 0): a blade of
        height ``h`` upright in a wind ``w`` feels ``coupling h w``.
    substeps : int, default 2
        Substeps per frame (>= 1); the tip's explicit step needs
        ``sqrt(s) dt / substeps`` well below 2.
    """

    damping: float = 3.0
    gravity: float = 3.0
    coupling: float = 6.0
    substeps: int = 2

    def __post_init__(self):
        for name in ("damping", "gravity", "coupling"):
            object.__setattr__(self, name, V.positive(getattr(self, name), name,
                                                      allow_zero=True))
        object.__setattr__(self, "substeps", V.integer(self.substeps, "substeps", minimum=1))

    def to_dict(self):
        """The parameters as a plain dict."""
        return asdict(self)


def rest_pose(v0, height):
    """Guide and tip of upright blades at rest: ``(v1, v2)``, each (n, 3), m."""
    v0 = np.asarray(v0, dtype=np.float64)
    h = np.asarray(height, dtype=np.float64)
    v1 = v0.copy()
    v2 = v0.copy()
    v1[:, 2] += h
    v2[:, 2] += h
    return v1, v2


def _check_state(v0, height, stiffness, v1, v2, vel, wind):
    v0 = V.as_points(v0, "v0", d=3)
    n = v0.shape[0]
    height = np.ascontiguousarray(height, dtype=np.float64)
    stiffness = np.ascontiguousarray(stiffness, dtype=np.float64)
    for name, arr in (("height", height), ("stiffness", stiffness)):
        if arr.shape != (n,):
            raise ValueError(f"{name} must have shape ({n},), got {arr.shape}")
        V.check_finite(arr, name)
    if n and not np.all(height > 0):
        raise ValueError("height must be > 0 for every blade")
    if n and not np.all(stiffness >= 0):
        raise ValueError("stiffness must be >= 0 for every blade")
    for name, arr in (("v1", v1), ("v2", v2), ("vel", vel)):
        if not (isinstance(arr, np.ndarray) and arr.dtype == np.float64 and arr.shape == (n, 3)
                and arr.flags.c_contiguous and arr.flags.writeable):
            raise ValueError(f"{name} must be a writeable C-contiguous float64 array of shape "
                             f"({n}, 3) (it is updated in place)")
    wind = V.as_points(wind, "wind", d=3, n=n)
    return v0, height, stiffness, wind


def step(v0, height, stiffness, v1, v2, vel, wind, dt, params=BladeParams(), *, workers=None):
    """Advance blades by one frame of ``dt`` seconds in the compiled kernel (in place).

    Parameters
    ----------
    v0 : array_like, shape (n, 3)
        Roots, m.
    height, stiffness : array_like, shape (n,)
        Heights (m, > 0) and stiffnesses (1/s^2, >= 0).
    v1, v2, vel : ndarray, shape (n, 3), float64, C-contiguous
        Guides and tips (m), tip velocities (m/s); updated in place.
    wind : array_like, shape (n, 3)
        Air velocity at each root, m/s, held over the frame.
    dt : float
        Frame time, s (> 0); split into ``params.substeps`` substeps.
    params : BladeParams
    workers : int, optional
        Threads (all by default); the result does not depend on it.
    """
    from slodpy._core import _grass

    v0, height, stiffness, wind = _check_state(v0, height, stiffness, v1, v2, vel, wind)
    dt = V.positive(dt, "dt")
    nthreads = V.threads_for(v0.shape[0], V.threads(workers), BLADE_GRAIN)
    _grass.step_blades(v0, height, stiffness, v1, v2, vel, wind, params.damping, params.gravity,
                       params.coupling, dt / params.substeps, params.substeps, nthreads)


def step_numpy(v0, height, stiffness, v1, v2, vel, wind, dt, params=BladeParams()):
    """The NumPy twin of :func:`step`: the same operations in the same order (in place)."""
    v0, h, s, w = _check_state(v0, height, stiffness, v1, v2, vel, wind)
    dt = V.positive(dt, "dt") / params.substeps
    c, g, kw = params.damping, params.gravity, params.coupling
    wn = np.sqrt(w[:, 0] * w[:, 0] + w[:, 1] * w[:, 1])
    for _ in range(params.substeps):      # a few substeps, each vectorised over blades
        d = v2 - v0
        ln = np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] + d[:, 2] * d[:, 2])
        ok = (ln > 0.0) & (wn > 0.0)
        with np.errstate(divide="ignore", invalid="ignore"):
            fd = np.where(ok, 1.0 - np.abs((w[:, 0] * d[:, 0] + w[:, 1] * d[:, 1]) / (wn * ln)),
                          1.0)
        theta = fd * (d[:, 2] / h)
        a = np.empty_like(v2)
        a[:, 0] = s * (v0[:, 0] - v2[:, 0]) + kw * h * theta * w[:, 0] - c * vel[:, 0]
        a[:, 1] = s * (v0[:, 1] - v2[:, 1]) + kw * h * theta * w[:, 1] - c * vel[:, 1]
        a[:, 2] = s * (v0[:, 2] + h - v2[:, 2]) - g * h - c * vel[:, 2]
        vel += dt * a
        x = v2 + dt * vel
        np.maximum(x[:, 2], v0[:, 2], out=x[:, 2])
        dx = x[:, 0] - v0[:, 0]
        dy = x[:, 1] - v0[:, 1]
        ratio = np.sqrt(dx * dx + dy * dy) / h
        lift = np.where(ratio > 1.0, np.maximum(1.0 - ratio, 0.05 * ratio),
                        np.maximum(1.0 - ratio, 0.05))
        gz = v0[:, 2] + h * lift
        dz = x[:, 2] - v0[:, 2]
        L0 = np.sqrt(dx * dx + dy * dy + dz * dz)
        ex, ey, ez = x[:, 0] - v0[:, 0], x[:, 1] - v0[:, 1], x[:, 2] - gz
        L1 = np.sqrt(ex * ex + ey * ey + ez * ez) + (gz - v0[:, 2])
        r = h / ((2.0 * L0 + L1) / 3.0)
        x[:, 0] = v0[:, 0] + r * (x[:, 0] - v0[:, 0])
        x[:, 1] = v0[:, 1] + r * (x[:, 1] - v0[:, 1])
        x[:, 2] = v0[:, 2] + r * (gz - v0[:, 2]) + r * (x[:, 2] - gz)
        gz = v0[:, 2] + r * (gz - v0[:, 2])
        vel[:] = (x - v2) / dt
        v1[:, :2] = v0[:, :2]
        v1[:, 2] = gz
        v2[:] = x


def _check_curves(v0, v1, v2, t1, t2, alpha, segments):
    v0 = V.as_points(v0, "v0", d=3)
    n = v0.shape[0]
    v1 = V.as_points(v1, "v1", d=3, n=n)
    v2 = V.as_points(v2, "v2", d=3, n=n)
    t1 = v1 if t1 is None else V.as_points(t1, "t1", d=3, n=n)
    t2 = v2 if t2 is None else V.as_points(t2, "t2", d=3, n=n)
    alpha = np.zeros(n) if alpha is None else np.ascontiguousarray(alpha, dtype=np.float64)
    if alpha.shape != (n,):
        raise ValueError(f"alpha must have shape ({n},), got {alpha.shape}")
    V.check_finite(alpha, "alpha")
    segments = V.integer(segments, "segments", minimum=1)
    return v0, v1, v2, t1, t2, alpha, segments


def polylines(v0, v1, v2, segments, *, t1=None, t2=None, alpha=None, out=None, workers=None):
    """Each blade's curve as a polyline, float32 (n, segments + 1, 3), m.

    Parameters
    ----------
    v0, v1, v2 : array_like, shape (n, 3)
        Root, guide and tip of each blade, m.
    segments : int
        Segments per blade (>= 1).
    t1, t2 : array_like, shape (n, 3), optional
        Target guide and tip; the control points are blended toward them by
        ``alpha`` (n,) in [0, 1] (the near-to-medium transition).
    out : ndarray, float32 (n, segments + 1, 3), optional
        Filled in place and returned.
    workers : int, optional
        Threads; the result does not depend on it.
    """
    from slodpy._core import _grass

    v0, v1, v2, t1, t2, alpha, segments = _check_curves(v0, v1, v2, t1, t2, alpha, segments)
    n = v0.shape[0]
    if out is None:
        out = np.empty((n, segments + 1, 3), dtype=np.float32)
    elif not (isinstance(out, np.ndarray) and out.dtype == np.float32
              and out.shape == (n, segments + 1, 3) and out.flags.c_contiguous):
        raise ValueError(f"out must be a C-contiguous float32 array of shape "
                         f"({n}, {segments + 1}, 3)")
    _grass.bezier_polylines(v0, v1, v2, t1, t2, alpha, out,
                            V.threads_for(n, V.threads(workers), BLADE_GRAIN))
    return out


def polylines_numpy(v0, v1, v2, segments, *, t1=None, t2=None, alpha=None):
    """The NumPy twin of :func:`polylines` (float32 (n, segments + 1, 3))."""
    v0, v1, v2, t1, t2, alpha, segments = _check_curves(v0, v1, v2, t1, t2, alpha, segments)
    al = alpha[:, None]
    c1 = (1.0 - al) * v1 + al * t1
    c2 = (1.0 - al) * v2 + al * t2
    u = np.arange(segments + 1) / segments
    b0, b1, b2 = (1.0 - u) * (1.0 - u), 2.0 * u * (1.0 - u), u * u
    pts = (b0[None, :, None] * v0[:, None, :] + b1[None, :, None] * c1[:, None, :]
           + b2[None, :, None] * c2[:, None, :])
    return pts.astype(np.float32)
