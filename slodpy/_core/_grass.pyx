# cython: language_level=3
"""Compiled kernels of the prairie's near level: the quadratic Bezier blade.

Each blade (after Jahrmann & Wimmer, *Responsive real-time grass rendering
for general 3D scenes*, I3D 2017) is a quadratic Bezier curve with root
``v0``, guide ``v1`` and tip ``v2``, standing along ``+z``. The tip is
simulated (here with a velocity, so that it overshoots and settles) under
recovery toward rest, gravity and wind; then the guide and tip are
*validated*: the tip is kept above the root's ground plane, the guide is
placed from the tip's horizontal lean, and both are rescaled so that the
curve's length estimate equals the blade height. Accelerations are per unit
blade height, so a blade's motion in units of its height does not depend on
its height.

Invariants: every blade is updated by one thread, independently of the
others, in the same operations whatever the thread count, so results do not
depend on the number of threads; after a step every tip satisfies
``v2.z >= v0.z`` and the Bezier length estimate ``(2 L0 + L1) / 3`` equals
the height (to rounding). The NumPy twin of these kernels is
``slodpy.prairie.blade.step_numpy`` (same operations, same order).
"""
from cython.parallel cimport prange
from libc.math cimport fabs, sqrt


cdef inline void _blade_substep(const double* v0, double h, double s, double* v1, double* v2,
                                double* vel, const double* w, double damping, double gravity,
                                double coupling, double dt) noexcept nogil:
    cdef double dx = v2[0] - v0[0], dy = v2[1] - v0[1], dz = v2[2] - v0[2]
    cdef double ln = sqrt(dx * dx + dy * dy + dz * dz)
    cdef double wn = sqrt(w[0] * w[0] + w[1] * w[1])
    cdef double fd = 1.0, fr, theta, a0, a1, a2, x0, x1, x2, lproj, ratio, lift
    cdef double g0, g1, g2, L0, L1, r
    if ln > 0.0 and wn > 0.0:
        fd = 1.0 - fabs((w[0] * dx + w[1] * dy) / (wn * ln))
    fr = dz / h
    theta = fd * fr
    # recovery toward the upright rest tip, gravity, wind, damping (per unit height)
    a0 = s * (v0[0] - v2[0]) + coupling * h * theta * w[0] - damping * vel[0]
    a1 = s * (v0[1] - v2[1]) + coupling * h * theta * w[1] - damping * vel[1]
    a2 = s * (v0[2] + h - v2[2]) - gravity * h - damping * vel[2]
    vel[0] = vel[0] + dt * a0
    vel[1] = vel[1] + dt * a1
    vel[2] = vel[2] + dt * a2
    x0 = v2[0] + dt * vel[0]
    x1 = v2[1] + dt * vel[1]
    x2 = v2[2] + dt * vel[2]
    # validation: above the ground, guide from the lean, length kept (J&W 2017, sec. 5.2)
    if x2 < v0[2]:
        x2 = v0[2]
    dx = x0 - v0[0]
    dy = x1 - v0[1]
    lproj = sqrt(dx * dx + dy * dy)
    ratio = lproj / h
    lift = 1.0 - ratio
    if ratio > 1.0:
        if lift < 0.05 * ratio:
            lift = 0.05 * ratio
    elif lift < 0.05:
        lift = 0.05
    g0 = v0[0]
    g1 = v0[1]
    g2 = v0[2] + h * lift
    dz = x2 - v0[2]
    L0 = sqrt(dx * dx + dy * dy + dz * dz)
    L1 = (sqrt((x0 - g0) * (x0 - g0) + (x1 - g1) * (x1 - g1) + (x2 - g2) * (x2 - g2))
          + (g2 - v0[2]))
    r = h / ((2.0 * L0 + L1) / 3.0)
    # v1' = v0 + r (v1 - v0), v2' = v1' + r (v2 - v1): every length scales by r
    x0 = g0 + r * (x0 - g0)
    x1 = g1 + r * (x1 - g1)
    x2 = v0[2] + r * (g2 - v0[2]) + r * (x2 - g2)
    g2 = v0[2] + r * (g2 - v0[2])
    vel[0] = (x0 - v2[0]) / dt
    vel[1] = (x1 - v2[1]) / dt
    vel[2] = (x2 - v2[2]) / dt
    v1[0] = g0
    v1[1] = g1
    v1[2] = g2
    v2[0] = x0
    v2[1] = x1
    v2[2] = x2


def step_blades(const double[:, ::1] v0, const double[::1] height, const double[::1] stiffness,
                double[:, ::1] v1, double[:, ::1] v2, double[:, ::1] vel,
                const double[:, ::1] wind, double damping, double gravity, double coupling,
                double dt, int substeps, int nthreads):
    """Advance every blade by ``substeps`` substeps of ``dt`` seconds (wind held constant).

    v0 (n, 3) roots, m; height (n,) m; stiffness (n,) 1/s^2; v1, v2 (n, 3) guide
    and tip, m, and vel (n, 3) tip velocity, m/s, updated in place; wind (n, 3)
    air velocity at the roots, m/s (vertical part ignored); damping 1/s;
    gravity and coupling per unit height (1/s^2 and 1/(m s)).
    """
    cdef Py_ssize_t n = v0.shape[0], i
    cdef int _sub
    if n == 0:
        return
    for i in prange(n, nogil=True, schedule="static", num_threads=nthreads):
        for _sub in range(substeps):
            _blade_substep(&v0[i, 0], height[i], stiffness[i], &v1[i, 0], &v2[i, 0],
                           &vel[i, 0], &wind[i, 0], damping, gravity, coupling, dt)


def bezier_polylines(const double[:, ::1] v0, const double[:, ::1] v1,
                     const double[:, ::1] v2, const double[:, ::1] t1,
                     const double[:, ::1] t2, const double[::1] alpha,
                     float[:, :, ::1] out, int nthreads):
    """Fill ``out`` (n, m + 1, 3) float32 with each blade's curve at ``u = j / m``.

    The control points are blended toward the targets ``t1``, ``t2`` (n, 3) by
    ``alpha`` (n,) in [0, 1]: ``c = (1 - alpha) v + alpha t`` (the near-to-medium
    transition); the curve is ``(1-u)^2 v0 + 2 u (1-u) c1 + u^2 c2``.
    """
    cdef Py_ssize_t n = v0.shape[0], m = out.shape[1] - 1, i, j, a
    cdef double u, b0, b1, b2, al, c1, c2
    if n == 0:
        return
    for i in prange(n, nogil=True, schedule="static", num_threads=nthreads):
        al = alpha[i]
        for j in range(m + 1):
            u = j / <double>m
            b0 = (1.0 - u) * (1.0 - u)
            b1 = 2.0 * u * (1.0 - u)
            b2 = u * u
            for a in range(3):
                c1 = (1.0 - al) * v1[i, a] + al * t1[i, a]
                c2 = (1.0 - al) * v2[i, a] + al * t2[i, a]
                out[i, j, a] = <float>(b0 * v0[i, a] + b1 * c1 + b2 * c2)
