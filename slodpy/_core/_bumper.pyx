# cython: language_level=3
"""Bumper cars on an elliptical track: semi-implicit Euler, vectorised over arenas.

Holds one arena's step: each car is driven toward the track's tangent at the
cruise speed and pulled back to the centre line, pushed by a random force
(a counter-based hash of (seed, arena, car, step, component), so the noise
of a step is the same however the steps are grouped), its heading follows
its velocity through a damped spin; overlapping cars are pushed apart
symmetrically along the line of centres (their mutual centre is kept) and
their normal relative velocity is reflected with restitution.

State per car (n_arenas, n_cars, 6): x, y (m), vx, vy (m/s), heading psi
(rad), spin w (rad/s); ``step`` (n_arenas,) counts each arena's steps.

Invariants: every arena is advanced by one thread, its cars and pairs in a
fixed order, so results do not depend on the number of threads; n calls of
one step equal one call of n steps bit for bit. The Python layer checks
inputs.
"""
from cython.parallel cimport prange
from libc.math cimport sin, cos, sqrt, atan2, log, floor, M_PI
from libc.stdint cimport int64_t, uint64_t


cdef inline uint64_t _mix(uint64_t z) noexcept nogil:
    z = (z ^ (z >> 30)) * <uint64_t>0xbf58476d1ce4e5b9
    z = (z ^ (z >> 27)) * <uint64_t>0x94d049bb133111eb
    return z ^ (z >> 31)


cdef inline double _normal(uint64_t key) noexcept nogil:
    """A standard normal number from a 64-bit key (Box-Muller on two hashes)."""
    cdef double u1 = ((_mix(key) >> 11) + 0.5) * (1.0 / 9007199254740992.0)
    cdef double u2 = (_mix(key ^ <uint64_t>0x9e3779b97f4a7c15) >> 11) * (
        1.0 / 9007199254740992.0)
    return sqrt(-2.0 * log(u1)) * cos(2.0 * M_PI * u2)


cdef inline double _wrap(double x) noexcept nogil:
    return x - 2.0 * M_PI * floor((x + M_PI) / (2.0 * M_PI))


cdef void _step_arena(double* s, int nc, uint64_t key, double a, double b, double v0,
                      double kv, double kn, double sigma, double kpsi, double kw,
                      double sigw, double radius, double rest, double h) noexcept nogil:
    cdef int i, j
    cdef double x, y, e, tx, ty, tn, nx, ny, px, py, off, ax, ay, dpsi, dx, dy, d, ov
    cdef double rvn, sq = sqrt(h)
    cdef uint64_t kc
    for i in range(nc):
        x = s[6 * i]
        y = s[6 * i + 1]
        e = atan2(y / b, x / a)
        tx = -a * sin(e)
        ty = b * cos(e)
        tn = sqrt(tx * tx + ty * ty)
        tx = tx / tn
        ty = ty / tn
        nx = ty
        ny = -tx                                     # outward for a counter-clockwise track
        px = a * cos(e)
        py = b * sin(e)
        off = (x - px) * nx + (y - py) * ny
        kc = _mix(key + <uint64_t>(i * 8))
        ax = kv * (v0 * tx - s[6 * i + 2]) - kn * off * nx
        ay = kv * (v0 * ty - s[6 * i + 3]) - kn * off * ny
        s[6 * i + 2] += h * ax + sigma * sq * _normal(kc + 1)
        s[6 * i + 3] += h * ay + sigma * sq * _normal(kc + 2)
        dpsi = _wrap(atan2(s[6 * i + 3], s[6 * i + 2]) - s[6 * i + 4])
        s[6 * i + 5] += h * (kpsi * dpsi - kw * s[6 * i + 5]) + sigw * sq * _normal(kc + 3)
        s[6 * i] += h * s[6 * i + 2]
        s[6 * i + 1] += h * s[6 * i + 3]
        s[6 * i + 4] = _wrap(s[6 * i + 4] + h * s[6 * i + 5])
    for i in range(nc):
        for j in range(i + 1, nc):
            dx = s[6 * j] - s[6 * i]
            dy = s[6 * j + 1] - s[6 * i + 1]
            d = sqrt(dx * dx + dy * dy)
            if d >= 2.0 * radius or d == 0.0:
                continue
            nx = dx / d
            ny = dy / d
            ov = 0.5 * (2.0 * radius - d)
            s[6 * i] -= ov * nx
            s[6 * i + 1] -= ov * ny
            s[6 * j] += ov * nx
            s[6 * j + 1] += ov * ny
            rvn = (s[6 * j + 2] - s[6 * i + 2]) * nx + (s[6 * j + 3] - s[6 * i + 3]) * ny
            if rvn < 0.0:
                rvn = 0.5 * (1.0 + rest) * rvn
                s[6 * i + 2] += rvn * nx
                s[6 * i + 3] += rvn * ny
                s[6 * j + 2] -= rvn * nx
                s[6 * j + 3] -= rvn * ny
                # a glancing hit spins both cars (opposite senses)
                s[6 * i + 5] += rvn / radius
                s[6 * j + 5] -= rvn / radius


def advance(double[:, :, ::1] state, int64_t[::1] step, const int64_t[::1] nsteps,
            const double[::1] params, uint64_t seed, double h, int nthreads):
    """Advance arena ``k`` by ``nsteps[k]`` steps of ``h`` s, in place.

    ``params`` (12,): a, b (track semi-axes, m), v0 (cruise speed, m/s), kv
    (1/s), kn (1/s^2), sigma (m/s^1.5), kpsi (1/s^2), kw (1/s), sigw
    (rad/s^1.5), radius (m), restitution, unused. Returns the car-steps taken.
    """
    cdef Py_ssize_t k, na = state.shape[0]
    cdef int nc = state.shape[1]
    cdef int64_t _n, total = 0
    cdef double a = params[0], b = params[1], v0 = params[2], kv = params[3]
    cdef double kn = params[4], sigma = params[5], kpsi = params[6], kw = params[7]
    cdef double sigw = params[8], radius = params[9], rest = params[10]
    for k in range(na):
        total += nsteps[k]
    if na == 0 or nc == 0:
        return 0
    if nthreads == 1:
        with nogil:
            for k in range(na):
                for _n in range(nsteps[k]):
                    _step_arena(&state[k, 0, 0], nc,
                                _mix(seed ^ _mix(<uint64_t>k * <uint64_t>0x632be59bd9b4e019
                                                 + <uint64_t>step[k])),
                                a, b, v0, kv, kn, sigma, kpsi, kw, sigw, radius, rest, h)
                    step[k] = step[k] + 1
        return total * nc
    for k in prange(na, nogil=True, num_threads=nthreads, schedule='dynamic', chunksize=4):
        for _n in range(nsteps[k]):
            _step_arena(&state[k, 0, 0], nc,
                        _mix(seed ^ _mix(<uint64_t>k * <uint64_t>0x632be59bd9b4e019
                                         + <uint64_t>step[k])),
                        a, b, v0, kv, kn, sigma, kpsi, kw, sigw, radius, rest, h)
            step[k] = step[k] + 1
    return total * nc
