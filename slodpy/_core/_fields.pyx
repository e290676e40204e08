# cython: language_level=3
"""Compiled kernels of the field forces (sums of Fourier modes).

Turbulence is the costliest field force per body: it sums ``m`` plane-wave
modes ``coef[q] * cos(wavevec[q] . x + phase[q])`` at every body. Each body
is computed independently of the others, in a fixed order of the modes, so
the result does not depend on the number of threads.

Each thread of a parallel region allocates its own scratch for the modes.
Every thread reaches the work-shared loop whether or not its allocation
succeeded (a worksharing loop skipped by some threads of the team is
undefined behaviour, in practice a deadlock at its barrier); a thread without
scratch flags itself and skips its bodies, and MemoryError is raised after the
region.
"""
import numpy as np

from cython.parallel cimport parallel, prange, threadid
from libc.math cimport cos, fabs, sin
from libc.stdlib cimport free, malloc


def _scratch_flags(int nthreads):
    """One flag per thread of a parallel region: 1 where its scratch allocation failed."""
    return np.zeros(max(nthreads, 1), dtype=np.intc)


def _raise_if_failed(int[::1] bad):
    """Raise MemoryError after a parallel loop in which some thread had no scratch."""
    cdef Py_ssize_t t
    for t in range(bad.shape[0]):
        if bad[t]:
            raise MemoryError("turbulence kernel: no memory for a thread's scratch buffer")


cdef inline double _cos(double x) noexcept nogil:
    """cos(x) to ~1e-11 absolute, branch-free and without libm (about 3x faster).

    x / 2pi is reduced to y in [-1/2, 1/2]; cos(2 pi y) = sin(2 pi (1/4 - |y|)),
    whose argument u lies in [-pi/2, pi/2], where the Taylor series of sin up to
    u^15 is accurate to 6e-12.
    """
    cdef double y = x * 0.15915494309189535
    # round to nearest by the 1.5 * 2^52 trick (exact for |y| < 2^51; vectorises, unlike floor)
    y = y - ((y + 6755399441055744.0) - 6755399441055744.0)
    cdef double u = 6.283185307179586 * (0.25 - fabs(y))
    cdef double u2 = u * u
    cdef double p = -7.647163731819816e-13
    p = p * u2 + 1.6059043836821613e-10
    p = p * u2 - 2.505210838544172e-8
    p = p * u2 + 2.7557319223985893e-6
    p = p * u2 - 1.984126984126984e-4
    p = p * u2 + 8.333333333333333e-3
    p = p * u2 - 1.6666666666666666e-1
    return u * (1.0 + u2 * p)


def add_cos_modes(const double[:, ::1] pos, const double[:, ::1] wavevec_t,
                  const double[:, ::1] coef_t, const double[::1] phase,
                  double[:, ::1] out, int nthreads):
    """out[i, j] += sum_q coef_t[j, q] * cos(sum_j wavevec_t[j, q] pos[i, j] + phase[q]).

    pos, out: (n, d); wavevec_t, coef_t: (d, m) (modes along the rows, so that
    the per-mode loops run over contiguous memory and vectorise); phase: (m,).
    d is 2 or 3.
    """
    cdef Py_ssize_t n = pos.shape[0], d = pos.shape[1], m = phase.shape[0]
    cdef Py_ssize_t i, q
    cdef double x, y, z, ax, ay, az
    cdef double *buf
    cdef int[::1] bad = _scratch_flags(nthreads)
    cdef const double *kx = &wavevec_t[0, 0]
    cdef const double *ky = &wavevec_t[1, 0]
    cdef const double *kz = &wavevec_t[d - 1, 0]
    cdef const double *cx = &coef_t[0, 0]
    cdef const double *cy = &coef_t[1, 0]
    cdef const double *cz = &coef_t[d - 1, 0]
    cdef const double *ph = &phase[0]
    if n == 0 or m == 0:
        return
    with nogil, parallel(num_threads=nthreads):
        buf = <double *> malloc(m * sizeof(double))
        for i in prange(n, schedule='static'):  # reached by every thread
            if buf == NULL:  # no scratch for this thread: flagged, raised below
                bad[threadid()] = 1
            else:
                x = pos[i, 0]
                y = pos[i, 1]
                z = pos[i, d - 1] if d == 3 else 0.0
                if d == 3:
                    for q in range(m):
                        buf[q] = kx[q] * x + ky[q] * y + kz[q] * z + ph[q]
                else:
                    for q in range(m):
                        buf[q] = kx[q] * x + ky[q] * y + ph[q]
                for q in range(m):
                    buf[q] = _cos(buf[q])
                ax = 0.0
                ay = 0.0
                az = 0.0
                for q in range(m):
                    ax = ax + cx[q] * buf[q]
                    ay = ay + cy[q] * buf[q]
                out[i, 0] += ax
                out[i, 1] += ay
                if d == 3:
                    for q in range(m):
                        az = az + cz[q] * buf[q]
                    out[i, 2] += az
        free(buf)
    _raise_if_failed(bad)


def sum_sin_modes(const double[:, ::1] pos, const double[:, ::1] wavevec,
                  const double[:, ::1] amp, const double[::1] phase,
                  double[:, ::1] out, int nthreads):
    """out[i] = sum_q amp[q] * sin(wavevec[q] . pos[i] + phase[q]).

    pos: (n, d); wavevec: (m, d); amp: (m, c); phase: (m,); out: (n, c).
    Used for the vector potential (inspection and tests), not on the step path.
    """
    cdef Py_ssize_t n = pos.shape[0], d = pos.shape[1], m = wavevec.shape[0]
    cdef Py_ssize_t nc = amp.shape[1], i, q, j
    cdef double arg, s
    for i in prange(n, nogil=True, num_threads=nthreads, schedule='static'):
        for j in range(nc):
            out[i, j] = 0.0
        for q in range(m):
            arg = phase[q]
            for j in range(d):
                arg = arg + wavevec[q, j] * pos[i, j]
            s = sin(arg)
            for j in range(nc):
                out[i, j] += amp[q, j] * s


def add_cos_modes_jacobian(const double[:, ::1] pos, const double[:, ::1] wavevec_t,
                           const double[:, ::1] coef_t, const double[::1] phase,
                           double[:, :, ::1] out, int nthreads):
    """The Jacobian of :func:`add_cos_modes`' field, added to ``out`` (n, d, d).

    ``out[i, a, b] += -sum_q coef_t[a, q] * wavevec_t[b, q] * sin(k_q . x_i + phase[q])``,
    the sine taken as ``cos(x - pi/2)`` by the same polynomial as the field. Each
    body is independent and the modes are summed in a fixed order, so the result
    does not depend on the number of threads.
    """
    cdef Py_ssize_t n = pos.shape[0], d = pos.shape[1], m = phase.shape[0]
    cdef Py_ssize_t i, q, a, b
    cdef double arg, acc
    cdef double *buf
    cdef int[::1] bad = _scratch_flags(nthreads)
    if n == 0 or m == 0:
        return
    with nogil, parallel(num_threads=nthreads):
        buf = <double *> malloc(m * sizeof(double))
        for i in prange(n, schedule='static'):  # reached by every thread
            if buf == NULL:  # no scratch for this thread: flagged, raised below
                bad[threadid()] = 1
            else:
                for q in range(m):
                    arg = phase[q]
                    for b in range(d):
                        arg = arg + wavevec_t[b, q] * pos[i, b]
                    buf[q] = _cos(arg - 1.5707963267948966)
                for a in range(d):
                    for b in range(d):
                        acc = 0.0
                        for q in range(m):
                            acc = acc + coef_t[a, q] * wavevec_t[b, q] * buf[q]
                        out[i, a, b] -= acc
        free(buf)
    _raise_if_failed(bad)


cdef inline double _ball_mean(double y) noexcept nogil:
    """Mean of ``cos(k . x + phase)`` over a ball of radius R about its centre, relative
    to its value at the centre: ``F(y) = 3 (sin y - y cos y) / y^3``, ``y = |k| R``
    (``1`` exactly at ``y = 0``; its series below ``y = 1e-2``, where the closed form
    cancels)."""
    cdef double y2
    if y == 0.0:
        return 1.0
    if y < 1e-2:
        y2 = y * y
        return 1.0 - y2 / 10.0 + y2 * y2 / 280.0
    return 3.0 * (sin(y) - y * cos(y)) / (y * y * y)


cdef inline double _ball_slope(double y) noexcept nogil:
    """Gradient of the least-squares linear fit of ``cos(k . x + phase)`` over a ball of
    radius R, relative to its gradient at the centre:
    ``G(y) = (45 (sin y - y cos y) - 15 y^2 sin y) / y^5`` (``1`` at ``y = 0``)."""
    cdef double y2
    if y == 0.0:
        return 1.0
    if y < 2e-2:
        y2 = y * y
        return 1.0 - y2 / 14.0 + y2 * y2 / 504.0
    y2 = y * y
    return (45.0 * (sin(y) - y * cos(y)) - 15.0 * y2 * sin(y)) / (y2 * y2 * y)


def add_cos_modes_ball(const double[:, ::1] pos, const double[::1] radius,
                       const double[::1] kmag, const double[:, ::1] wavevec_t,
                       const double[:, ::1] coef_t, const double[::1] phase,
                       double[:, ::1] out, int nthreads):
    """:func:`add_cos_modes` averaged over a ball of ``radius[i]`` about each body.

    Each mode is weighted by ``F(|k_q| R_i)`` (:func:`_ball_mean`): the mean of the
    field over an extended body (under SLOD a cluster, whose members fill it)
    instead of its value at the centre. A body of radius 0 gets the point value,
    the point value (to rounding: the Python layer sends bodies of radius 0 to
    :func:`add_cos_modes`, so they are bit for bit the point run). ``kmag``: (m,)
    wavenumbers ``|k_q|``.
    """
    cdef Py_ssize_t n = pos.shape[0], d = pos.shape[1], m = phase.shape[0]
    cdef Py_ssize_t i, q, j
    cdef double arg, c, acc
    cdef double *buf
    cdef int[::1] bad = _scratch_flags(nthreads)
    if n == 0 or m == 0:
        return
    with nogil, parallel(num_threads=nthreads):
        buf = <double *> malloc(m * sizeof(double))
        for i in prange(n, schedule='static'):  # reached by every thread
            if buf == NULL:  # no scratch for this thread: flagged, raised below
                bad[threadid()] = 1
            else:
                for q in range(m):
                    arg = phase[q]
                    for j in range(d):
                        arg = arg + wavevec_t[j, q] * pos[i, j]
                    c = _cos(arg)
                    if radius[i] > 0.0:
                        c = c * _ball_mean(kmag[q] * radius[i])
                    buf[q] = c
                for j in range(d):
                    acc = 0.0
                    for q in range(m):
                        acc = acc + coef_t[j, q] * buf[q]
                    out[i, j] += acc
        free(buf)
    _raise_if_failed(bad)


def add_cos_modes_ball_jacobian(const double[:, ::1] pos, const double[::1] radius,
                                const double[::1] kmag, const double[:, ::1] wavevec_t,
                                const double[:, ::1] coef_t, const double[::1] phase,
                                double[:, :, ::1] out, int nthreads):
    """:func:`add_cos_modes_jacobian` of the least-squares linear fit over a ball.

    Each mode's gradient is weighted by ``G(|k_q| R_i)`` (:func:`_ball_slope`): the
    slope of the best linear model of the field over an extended body, so modes
    shorter than the body (which no linear model follows) fade instead of
    swinging its members about.
    """
    cdef Py_ssize_t n = pos.shape[0], d = pos.shape[1], m = phase.shape[0]
    cdef Py_ssize_t i, q, a, b
    cdef double arg, acc, s
    cdef double *buf
    cdef int[::1] bad = _scratch_flags(nthreads)
    if n == 0 or m == 0:
        return
    with nogil, parallel(num_threads=nthreads):
        buf = <double *> malloc(m * sizeof(double))
        for i in prange(n, schedule='static'):  # reached by every thread
            if buf == NULL:  # no scratch for this thread: flagged, raised below
                bad[threadid()] = 1
            else:
                for q in range(m):
                    arg = phase[q]
                    for b in range(d):
                        arg = arg + wavevec_t[b, q] * pos[i, b]
                    s = _cos(arg - 1.5707963267948966)
                    if radius[i] > 0.0:
                        s = s * _ball_slope(kmag[q] * radius[i])
                    buf[q] = s
                for a in range(d):
                    for b in range(d):
                        acc = 0.0
                        for q in range(m):
                            acc = acc + coef_t[a, q] * wavevec_t[b, q] * buf[q]
                        out[i, a, b] -= acc
        free(buf)
    _raise_if_failed(bad)
