# cython: language_level=3
"""Fused per-body kernels of the dynamics engine.

All forces that are affine in velocity, ``a = c - k v`` (uniform gravity,
linear drag, steady wind through linear drag), are folded by the Python layer
into one vector ``c`` (d,) and one scalar ``k`` (1/s); any other force
contributes an explicit acceleration array ``extra`` (n, d) that is held
constant over the (sub)step. Each kernel makes a single pass over the bodies,
so a step costs about one read and one write of ``pos`` and ``vel``.

Every body is updated independently of the others, so results do not depend
on the number of threads.
"""
from cython.parallel cimport prange
from libc.math cimport exp, expm1, sqrt, fabs


cdef inline double _phi1(double k, double dt) noexcept nogil:
    """(1 - exp(-k dt)) / k, with its limit dt at k -> 0."""
    if fabs(k * dt) < 1e-8:
        return dt * (1.0 - 0.5 * k * dt)
    return -expm1(-k * dt) / k


def step_euler(double[:, ::1] pos, double[:, ::1] vel, const double[::1] c, double k,
               const double[:, ::1] extra, bint has_extra, double dt, int nthreads):
    """Symplectic (semi-implicit) Euler: v += dt a(x, v); x += dt v."""
    step_euler_like(pos, vel, c, k, extra, has_extra, dt, dt, nthreads)


def kick_drift(double[:, ::1] pos, double[:, ::1] vel, const double[::1] c, double k,
               const double[:, ::1] extra, bint has_extra, double h, double dt,
               int nthreads):
    """First half of velocity Verlet: v += h a(x, v); x += dt v."""
    step_euler_like(pos, vel, c, k, extra, has_extra, h, dt, nthreads)


# The 3-D loops below run through pointers, with the constants in locals: with d read at
# run time and c[j] re-read after every store (a store through a double* may alias it),
# the generic loops ran far above the memory floor. Same operations in the same order,
# so the results are bit-identical to the generic loops'.

cdef inline void _euler3(double* p, double* v, const double* e, double c0, double c1,
                         double c2, double k, double h, double dt) noexcept nogil:
    cdef double a0 = c0 - k * v[0], a1 = c1 - k * v[1], a2 = c2 - k * v[2]
    if e != NULL:
        a0 = a0 + e[0]
        a1 = a1 + e[1]
        a2 = a2 + e[2]
    v[0] = v[0] + h * a0
    v[1] = v[1] + h * a1
    v[2] = v[2] + h * a2
    p[0] = p[0] + dt * v[0]
    p[1] = p[1] + dt * v[1]
    p[2] = p[2] + dt * v[2]


cdef void step_euler_like(double[:, ::1] pos, double[:, ::1] vel, const double[::1] c,
                          double k, const double[:, ::1] extra, bint has_extra,
                          double h, double dt, int nthreads) noexcept:
    cdef Py_ssize_t n = pos.shape[0], d = pos.shape[1], i, j
    cdef double a
    cdef double* P
    cdef double* V
    cdef const double* E = NULL
    cdef double c0, c1, c2
    if d == 3 and n > 0:
        P = &pos[0, 0]
        V = &vel[0, 0]
        c0, c1, c2 = c[0], c[1], c[2]
        if has_extra:
            E = &extra[0, 0]
            for i in prange(n, nogil=True, num_threads=nthreads, schedule='static'):
                _euler3(P + 3 * i, V + 3 * i, E + 3 * i, c0, c1, c2, k, h, dt)
        else:
            for i in prange(n, nogil=True, num_threads=nthreads, schedule='static'):
                _euler3(P + 3 * i, V + 3 * i, NULL, c0, c1, c2, k, h, dt)
        return
    for i in prange(n, nogil=True, num_threads=nthreads, schedule='static'):
        for j in range(d):
            a = c[j] - k * vel[i, j]
            if has_extra:
                a = a + extra[i, j]
            vel[i, j] = vel[i, j] + h * a
            pos[i, j] = pos[i, j] + dt * vel[i, j]


def kick(double[:, ::1] vel, const double[::1] c, double k,
         const double[:, ::1] extra, bint has_extra, double h, int nthreads):
    """Second half of velocity Verlet: v += h a(x_new, v_new), implicit in the drag.

    Solving ``v_new = v + h (c + extra - k v_new)`` for ``v_new`` (the
    trapezoidal rule for the drag over the whole step) keeps the scheme second
    order with linear drag, and stable for any ``k dt``; an explicit closing
    kick ``-k v_half`` would make it first order.
    """
    cdef Py_ssize_t n = vel.shape[0], d = vel.shape[1], i, j
    cdef double a
    cdef double inv = 1.0 / (1.0 + h * k)
    cdef double* V
    cdef double c0, c1, c2
    if d == 3 and n > 0 and not has_extra:
        V = &vel[0, 0]
        c0, c1, c2 = c[0], c[1], c[2]
        for i in prange(n, nogil=True, num_threads=nthreads, schedule='static'):
            V[3 * i] = (V[3 * i] + h * c0) * inv
            V[3 * i + 1] = (V[3 * i + 1] + h * c1) * inv
            V[3 * i + 2] = (V[3 * i + 2] + h * c2) * inv
        return
    for i in prange(n, nogil=True, num_threads=nthreads, schedule='static'):
        for j in range(d):
            a = c[j]
            if has_extra:
                a = a + extra[i, j]
            vel[i, j] = (vel[i, j] + h * a) * inv


def step_verlet_affine(double[:, ::1] pos, double[:, ::1] vel, const double[::1] c,
                       double k, double dt, int nthreads):
    """A whole velocity-Verlet step when every force is affine in velocity.

    No force depends on position, so kick-drift-kick fuses into one pass. The
    closing kick is implicit in the drag (see :func:`kick`).
    """
    cdef Py_ssize_t n = pos.shape[0], d = pos.shape[1], i, j
    cdef double h = 0.5 * dt, v
    cdef double inv = 1.0 / (1.0 + h * k)
    cdef double* P
    cdef double* V
    cdef double c0, c1, c2
    if d == 3 and n > 0:
        P = &pos[0, 0]
        V = &vel[0, 0]
        c0, c1, c2 = c[0], c[1], c[2]
        for i in prange(n, nogil=True, num_threads=nthreads, schedule='static'):
            _verlet3(P + 3 * i, V + 3 * i, c0, c1, c2, k, h, dt, inv)
        return
    for i in prange(n, nogil=True, num_threads=nthreads, schedule='static'):
        for j in range(d):
            v = vel[i, j]
            v = v + h * (c[j] - k * v)
            pos[i, j] = pos[i, j] + dt * v
            vel[i, j] = (v + h * c[j]) * inv


cdef inline void _verlet3(double* p, double* v, double c0, double c1, double c2, double k,
                          double h, double dt, double inv) noexcept nogil:
    cdef double v0 = v[0], v1 = v[1], v2 = v[2]
    v0 = v0 + h * (c0 - k * v0)
    v1 = v1 + h * (c1 - k * v1)
    v2 = v2 + h * (c2 - k * v2)
    p[0] = p[0] + dt * v0
    p[1] = p[1] + dt * v1
    p[2] = p[2] + dt * v2
    v[0] = (v0 + h * c0) * inv
    v[1] = (v1 + h * c1) * inv
    v[2] = (v2 + h * c2) * inv


def step_exact(double[:, ::1] pos, double[:, ::1] vel, const double[::1] c, double k,
               const double[:, ::1] extra, bint has_extra, double dt, int nthreads):
    """Exact integration of dv/dt = b - k v with b = c + extra held constant.

    v(dt) = v_inf + (v - v_inf) e^{-k dt},  x(dt) = x + v_inf dt + (v - v_inf) phi1,
    with v_inf = b / k and phi1 = (1 - e^{-k dt}) / k; written in a form that
    stays finite as k -> 0 (where it becomes the exact constant-acceleration
    update). Unconditionally stable in dt for any k >= 0.
    """
    cdef Py_ssize_t n = pos.shape[0], d = pos.shape[1], i, j
    cdef double ph = _phi1(k, dt)
    cdef double decay = exp(-k * dt)
    # x(dt) - x = v phi1 + b (dt - phi1) / k ; (dt - phi1)/k -> dt^2/2 as k -> 0
    cdef double ps
    if fabs(k * dt) < 1e-4:
        ps = dt * dt * (0.5 - k * dt / 6.0 + (k * dt) * (k * dt) / 24.0)
    else:
        ps = (dt - ph) / k
    cdef double b, v
    cdef double* P
    cdef double* V
    cdef const double* E
    cdef double c0, c1, c2
    if d == 3 and n > 0:
        P = &pos[0, 0]
        V = &vel[0, 0]
        c0, c1, c2 = c[0], c[1], c[2]
        if has_extra:
            E = &extra[0, 0]
            for i in prange(n, nogil=True, num_threads=nthreads, schedule='static'):
                _exact3(P + 3 * i, V + 3 * i, E + 3 * i, c0, c1, c2, ph, ps, decay)
        else:
            for i in prange(n, nogil=True, num_threads=nthreads, schedule='static'):
                _exact3(P + 3 * i, V + 3 * i, NULL, c0, c1, c2, ph, ps, decay)
        return
    for i in prange(n, nogil=True, num_threads=nthreads, schedule='static'):
        for j in range(d):
            b = c[j]
            if has_extra:
                b = b + extra[i, j]
            v = vel[i, j]
            pos[i, j] = pos[i, j] + v * ph + b * ps
            vel[i, j] = v * decay + b * ph


cdef inline void _exact3(double* p, double* v, const double* e, double c0, double c1,
                         double c2, double ph, double ps, double decay) noexcept nogil:
    cdef double b0 = c0, b1 = c1, b2 = c2
    cdef double v0 = v[0], v1 = v[1], v2 = v[2]
    if e != NULL:
        b0 = b0 + e[0]
        b1 = b1 + e[1]
        b2 = b2 + e[2]
    p[0] = p[0] + v0 * ph + b0 * ps
    p[1] = p[1] + v1 * ph + b1 * ps
    p[2] = p[2] + v2 * ph + b2 * ps
    v[0] = v0 * decay + b0 * ph
    v[1] = v1 * decay + b1 * ph
    v[2] = v2 * decay + b2 * ph


cdef inline void _reflect(double* v, double n0, double n1, double n2, Py_ssize_t d,
                          double restitution, double friction) noexcept nogil:
    """Collision response of one body's velocity ``v`` (d,) about the unit normal (n0, n1[, n2]).

    The inbound normal component is reversed and scaled by ``restitution``;
    the tangential one is reduced by Coulomb friction
    ``friction * (1 + restitution) * |v_n|``, never reversed. Outbound
    velocities are left alone. (``Collider._respond`` is the NumPy twin.)
    """
    cdef double n[3]
    cdef double vn = 0.0, vt2 = 0.0, dv, t, scale
    cdef Py_ssize_t j
    n[0] = n0
    n[1] = n1
    n[2] = n2
    for j in range(d):
        vn = vn + v[j] * n[j]
    if vn >= 0.0:
        return
    for j in range(d):
        t = v[j] - vn * n[j]
        vt2 = vt2 + t * t
    dv = friction * (1.0 + restitution) * (-vn)
    if vt2 > 0.0 and dv * dv < vt2:
        scale = 1.0 - dv / sqrt(vt2)
    else:
        scale = 0.0
    for j in range(d):
        v[j] = (v[j] - vn * n[j]) * scale - restitution * vn * n[j]


def collide_plane(double[:, ::1] pos, double[:, ::1] vel, const double[::1] normal,
                  double offset, double restitution, double friction,
                  unsigned char[::1] hit, int nthreads, const long long[::1] rows=None):
    """Push bodies with ``dot(pos, normal) < offset`` back onto the plane.

    The normal is unit length. The normal velocity component, if inbound, is
    reversed and scaled by ``restitution``; the tangential one is reduced by
    Coulomb friction ``friction * (1 + restitution) * |v_n|`` (never reversed).
    Marks ``hit[k] = 1`` for every body ``k`` that was corrected and returns
    the count. With ``rows``, only bodies ``rows[k]`` are tested, in place,
    and ``hit[k]`` is about ``rows[k]``.
    """
    cdef bint sub = rows is not None
    cdef Py_ssize_t n = rows.shape[0] if sub else pos.shape[0], d = pos.shape[1], i, j, it, k
    cdef Py_ssize_t count = 0
    cdef double s
    # the normal in locals: the test below is the whole cost for bodies that miss
    cdef double n0 = normal[0], n1 = normal[1], n2 = normal[d - 1] if d == 3 else 0.0
    for k in prange(n, nogil=True, num_threads=nthreads, schedule='static'):
        i = rows[k] if sub else k
        s = -offset + pos[i, 0] * n0  # the generic loop's order: ((-offset + x n0) + y n1) ...
        s = s + pos[i, 1] * n1
        if d == 3:
            s = s + pos[i, 2] * n2
        if s >= 0.0:
            hit[k] = 0
            continue
        hit[k] = 1
        count += 1
        for it in range(4):
            # projection can round to just below the surface: repeat, then nudge
            for j in range(d):
                pos[i, j] = pos[i, j] - s * normal[j] * (1.0 + 1e-15 * it)
            s = -offset
            for j in range(d):
                s = s + pos[i, j] * normal[j]
            if s >= 0.0:
                break
        _reflect(&vel[i, 0], normal[0], normal[1], normal[d - 1] if d == 3 else 0.0, d,
                 restitution, friction)
    return count


cdef inline double _hf_axis(double x, double lo, double step, Py_ssize_t n, Py_ssize_t* cell,
                            bint* within) noexcept nogil:
    """Cell index (into ``cell``) and fraction along one axis of an ``n``-node grid,
    clamped to the grid; ``within`` says whether ``x`` is strictly inside it."""
    cdef double u = (x - lo) / step
    cdef Py_ssize_t i
    within[0] = (u > 0) and (u < n - 1)
    if u < 0.0:
        u = 0.0
    elif u > n - 1:
        u = <double> (n - 1)
    i = <Py_ssize_t> u
    if i > n - 2:
        i = n - 2
    cell[0] = i
    return u - i


cdef inline double _hf_height(const double* h, const double* horiz, Py_ssize_t na,
                              const double* lo, const double* step,
                              const Py_ssize_t* nn, Py_ssize_t sy,
                              double* gx, double* gy) noexcept nogil:
    """Bilinear height (and gradient, unless ``gx`` is NULL) of a grid; the same
    operations, in the same order, as ``HeightField._eval`` in NumPy, so both give
    identical doubles. The gradient costs two divisions: ask for it only on a hit."""
    cdef double fx, fy, h0, h1, h00, h10, h01, h11, lower, upper
    cdef Py_ssize_t i, j, k
    cdef bint inx, iny
    fx = _hf_axis(horiz[0], lo[0], step[0], nn[0], &i, &inx)
    if na == 1:
        h0 = h[i]
        h1 = h[i + 1]
        if gx != NULL:
            gx[0] = ((h1 - h0) / step[0]) * inx
        return h0 + fx * (h1 - h0)
    fy = _hf_axis(horiz[1], lo[1], step[1], nn[1], &j, &iny)
    k = i + sy * j
    h00 = h[k]
    h10 = h[k + 1]
    h01 = h[k + sy]
    h11 = h[k + sy + 1]
    lower = h00 + fx * (h10 - h00)
    upper = h01 + fx * (h11 - h01)
    if gx != NULL:
        gx[0] = ((1.0 - fy) * (h10 - h00) + fy * (h11 - h01)) / step[0] * inx
        gy[0] = (upper - lower) / step[1] * iny
    return lower + fy * (upper - lower)


def heightfield_height(const double[:, ::1] pos, const double[::1] h, const double[::1] lo,
                       const double[::1] step, const Py_ssize_t[::1] nn, Py_ssize_t sy,
                       double[::1] out, int nthreads):
    """Ground height under each body (its last coordinate is ignored), into ``out`` (n,)."""
    cdef Py_ssize_t n = pos.shape[0], na = pos.shape[1] - 1, i
    cdef const double* hp = &h[0]
    cdef const double* lop = &lo[0]
    cdef const double* stp = &step[0]
    cdef const Py_ssize_t* nnp = &nn[0]
    for i in prange(n, nogil=True, num_threads=nthreads, schedule='static'):
        out[i] = _hf_height(hp, &pos[i, 0], na, lop, stp, nnp, sy, NULL, NULL)


def collide_heightfield(double[:, ::1] pos, double[:, ::1] vel, const double[::1] h,
                        const double[::1] lo, const double[::1] step,
                        const Py_ssize_t[::1] nn, Py_ssize_t sy, double restitution,
                        double friction, unsigned char[::1] hit, int nthreads,
                        const long long[::1] rows=None):
    """Lift bodies below the ground vertically onto it; reflect about the gradient normal.

    The response is the one of ``Collider._respond``: the inbound normal
    velocity is reversed and scaled by ``restitution``, the tangential one
    reduced by Coulomb friction. Returns the number of bodies hit. With
    ``rows``, only bodies ``rows[k]`` are tested, in place (``hit[k]``).
    """
    cdef bint sub = rows is not None
    cdef Py_ssize_t n = rows.shape[0] if sub else pos.shape[0], d = pos.shape[1], na = d - 1
    cdef Py_ssize_t count = 0, i, k
    cdef double z, gx = 0.0, gy = 0.0, inv
    cdef const double* hp = &h[0]
    cdef const double* lop = &lo[0]
    cdef const double* stp = &step[0]
    cdef const Py_ssize_t* nnp = &nn[0]
    for k in prange(n, nogil=True, num_threads=nthreads, schedule='static'):
        i = rows[k] if sub else k
        # assigned in the loop, so private to each thread (they are written through pointers)
        gx = 0.0
        gy = 0.0
        z = _hf_height(hp, &pos[i, 0], na, lop, stp, nnp, sy, NULL, NULL)
        if not (pos[i, d - 1] < z):
            hit[k] = 0
            continue
        hit[k] = 1
        count += 1
        z = _hf_height(hp, &pos[i, 0], na, lop, stp, nnp, sy, &gx, &gy)  # same z, and grad
        pos[i, d - 1] = z
        # unit normal (-grad h, 1) / |(-grad h, 1)|
        if na == 2:
            inv = 1.0 / sqrt(gx * gx + gy * gy + 1.0)
            _reflect(&vel[i, 0], -gx * inv, -gy * inv, inv, d, restitution, friction)
        else:
            inv = 1.0 / sqrt(gx * gx + 1.0)
            _reflect(&vel[i, 0], -gx * inv, inv, 0.0, d, restitution, friction)
    return count


def move_rows(const long long[::1] dst, const long long[::1] src, double[:, ::1] pos,
              double[:, ::1] vel, double[::1] mass, double[::1] birth, double[::1] life,
              long long[::1] ids):
    """Copy row ``src[j]`` to row ``dst[j]`` of every array, in place.

    The caller guarantees that no row is both a source and a destination
    (swap-remove: the destinations are holes below the new count, the
    sources survivors above it), so the order of the copies does not matter.
    One pass over the moved rows only, whatever the arrays' length.
    """
    cdef Py_ssize_t m = dst.shape[0], d = pos.shape[1], j, k, s, t
    with nogil:
        for j in range(m):
            s = src[j]
            t = dst[j]
            for k in range(d):
                pos[t, k] = pos[s, k]
                vel[t, k] = vel[s, k]
            mass[t] = mass[s]
            birth[t] = birth[s]
            life[t] = life[s]
            ids[t] = ids[s]
