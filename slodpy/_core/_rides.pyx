# cython: language_level=3
"""Fixed-step RK4 integrator of the tilt-a-whirl, vectorised over rides and cars.

Holds the ride's phase schedule in closed form (start, run, stop, decay,
stationary; cosine speed ramps so the platform acceleration is continuous)
and the car equation in its dimensional form for a varying platform speed
(see ``slodpy.culling.tiltawhirl`` for the derivation):

    phi'' = -thdd (1 + (r1/r2) cos phi) - (r1/r2) thd^2 sin phi
            + (g/r2) (alpha(th) sin phi - beta(th) cos phi) - c phi',
    alpha = alpha0 - alpha1 cos 3 th,  beta = 3 alpha1 sin 3 th,  c = sqrt(g/r2)/Q0,

where ``th`` is the platform's angle on the track (car ``j`` sits at
``th + 2 pi j / n_cars``).

Invariants: every ride is advanced by one thread, its cars in order, and its
clock by repeated addition ``t += h``, so ``n`` calls of one step equal one
call of ``n`` steps bit for bit, whatever the number of threads. In the
stationary phase the cars are held at rest at the equilibrium angle
(wrapped to [-pi, pi)), so the state at a cycle's start is known exactly.
The Python layer checks shapes, dtypes and ranges; this file trusts them.
"""
from cython.parallel cimport prange
from libc.math cimport sin, cos, floor, sqrt, atan2, exp, acos, M_PI
from libc.stdint cimport int64_t

cdef struct Params:
    double r1
    double r2
    double g
    double alpha0
    double alpha1
    double q0
    double omega
    double t_start
    double t_run
    double t_stop
    double t_decay
    double t_stat


cdef inline int _sched(const Params* p, double t, double* th, double* thd,
                       double* thdd) noexcept nogil:
    """Platform angle, speed, acceleration at ride time ``t`` >= 0; returns the phase."""
    cdef double cycle = p.t_start + p.t_run + p.t_stop + p.t_decay + p.t_stat
    cdef double w = p.omega
    cdef double dth_cycle = w * (0.5 * p.t_start + p.t_run + 0.5 * p.t_stop)
    cdef double k = floor(t / cycle)
    cdef double s = t - k * cycle
    cdef double base = k * dth_cycle
    cdef double u
    if s < 0.0:
        s = 0.0
    if s < p.t_start:
        u = M_PI * s / p.t_start
        th[0] = base + 0.5 * w * (s - p.t_start / M_PI * sin(u))
        thd[0] = 0.5 * w * (1.0 - cos(u))
        thdd[0] = 0.5 * w * M_PI / p.t_start * sin(u)
        return 0
    s = s - p.t_start
    base = base + 0.5 * w * p.t_start
    if s < p.t_run:
        th[0] = base + w * s
        thd[0] = w
        thdd[0] = 0.0
        return 1
    s = s - p.t_run
    base = base + w * p.t_run
    if s < p.t_stop:
        u = M_PI * s / p.t_stop
        th[0] = base + 0.5 * w * (s + p.t_stop / M_PI * sin(u))
        thd[0] = 0.5 * w * (1.0 + cos(u))
        thdd[0] = -0.5 * w * M_PI / p.t_stop * sin(u)
        return 2
    s = s - p.t_stop
    th[0] = base + 0.5 * w * p.t_stop
    thd[0] = 0.0
    thdd[0] = 0.0
    if s < p.t_decay:
        return 3
    return 4


cdef inline double _acc(double phi, double dphi, double thd, double thdd, double c3,
                        double s3, double ratio, double g_r2, double a0, double a1,
                        double damp) noexcept nogil:
    """phi'' for one car; c3, s3 = cos, sin of 3 x (the car's track angle)."""
    cdef double sp = sin(phi), cp = cos(phi)
    cdef double alpha = a0 - a1 * c3
    cdef double beta = 3.0 * a1 * s3
    return (-thdd * (1.0 + ratio * cp) - ratio * thd * thd * sp
            + g_r2 * (alpha * sp - beta * cp) - damp * dphi)


cdef inline double _wrap(double x) noexcept nogil:
    return x - 2.0 * M_PI * floor((x + M_PI) / (2.0 * M_PI))


cdef void _advance_ride(const Params* p, double* phi, double* dphi, double* t, int64_t nsteps,
                        int ncars, const double* coff, const double* soff,
                        double h) noexcept nogil:
    """Advance one ride (``ncars`` cars) by ``nsteps`` RK4 steps of ``h`` seconds."""
    cdef double ratio = p.r1 / p.r2, g_r2 = p.g / p.r2
    cdef double damp = sqrt(g_r2) / p.q0
    cdef double a0 = p.alpha0, a1 = p.alpha1
    cdef double th0, thd0, thdd0, th1, thd1, thdd1, th2, thd2, thdd2
    cdef double c30, s30, c31, s31, c32, s32, cj0, sj0, cj1, sj1, cj2, sj2
    cdef double x, v, k1x, k1v, k2x, k2v, k3x, k3v, k4x, k4v, hh = 0.5 * h
    cdef double alpha, beta
    cdef int64_t _n
    cdef int j, ph
    for _n in range(nsteps):
        _sched(p, t[0], &th0, &thd0, &thdd0)
        _sched(p, t[0] + hh, &th1, &thd1, &thdd1)
        ph = _sched(p, t[0] + h, &th2, &thd2, &thdd2)
        c30 = cos(3.0 * th0)
        s30 = sin(3.0 * th0)
        c31 = cos(3.0 * th1)
        s31 = sin(3.0 * th1)
        c32 = cos(3.0 * th2)
        s32 = sin(3.0 * th2)
        for j in range(ncars):
            # cos, sin of 3 (th + offset_j) by the angle-addition rule
            cj0 = c30 * coff[j] - s30 * soff[j]
            sj0 = s30 * coff[j] + c30 * soff[j]
            cj1 = c31 * coff[j] - s31 * soff[j]
            sj1 = s31 * coff[j] + c31 * soff[j]
            cj2 = c32 * coff[j] - s32 * soff[j]
            sj2 = s32 * coff[j] + c32 * soff[j]
            if ph == 4:
                alpha = a0 - a1 * cj2
                beta = 3.0 * a1 * sj2
                phi[j] = _wrap(atan2(beta, alpha) + M_PI)
                dphi[j] = 0.0
                continue
            x = phi[j]
            v = dphi[j]
            k1x = v
            k1v = _acc(x, v, thd0, thdd0, cj0, sj0, ratio, g_r2, a0, a1, damp)
            k2x = v + hh * k1v
            k2v = _acc(x + hh * k1x, k2x, thd1, thdd1, cj1, sj1, ratio, g_r2, a0, a1, damp)
            k3x = v + hh * k2v
            k3v = _acc(x + hh * k2x, k3x, thd1, thdd1, cj1, sj1, ratio, g_r2, a0, a1, damp)
            k4x = v + h * k3v
            k4v = _acc(x + h * k3x, k4x, thd2, thdd2, cj2, sj2, ratio, g_r2, a0, a1, damp)
            phi[j] = x + h / 6.0 * (k1x + 2.0 * k2x + 2.0 * k3x + k4x)
            dphi[j] = v + h / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v)
        t[0] = t[0] + h


def advance(double[:, ::1] phi, double[:, ::1] dphi, double[::1] t,
            const int64_t[::1] nsteps, const double[::1] params, const double[::1] car_offset,
            double h, int nthreads):
    """Advance ride ``i`` by ``nsteps[i]`` RK4 steps of ``h`` s, in place.

    ``phi``, ``dphi`` (n_rides, n_cars): car angles (rad) and rates (rad/s);
    ``t`` (n_rides,): each ride's clock (s), advanced by repeated ``t += h``;
    ``params`` (12,): r1, r2, g, alpha0, alpha1, Q0, omega, t_start, t_run,
    t_stop, t_decay, t_stat; ``car_offset`` (n_cars,): platform angle of
    each car relative to the ride's (rad). Returns the car-steps taken.
    """
    cdef Params p
    cdef Py_ssize_t i, nr = phi.shape[0]
    cdef int j, nc = phi.shape[1]
    cdef double coff[64]
    cdef double soff[64]
    cdef int64_t total = 0
    p.r1 = params[0]
    p.r2 = params[1]
    p.g = params[2]
    p.alpha0 = params[3]
    p.alpha1 = params[4]
    p.q0 = params[5]
    p.omega = params[6]
    p.t_start = params[7]
    p.t_run = params[8]
    p.t_stop = params[9]
    p.t_decay = params[10]
    p.t_stat = params[11]
    for j in range(nc):
        coff[j] = cos(3.0 * car_offset[j])
        soff[j] = sin(3.0 * car_offset[j])
    for i in range(nr):
        total += nsteps[i]
    if nr == 0 or nc == 0:
        return 0
    if nthreads == 1:
        # no OpenMP scheduling on one thread: a park steps few of many rides per call
        with nogil:
            for i in range(nr):
                if nsteps[i] > 0:
                    _advance_ride(&p, &phi[i, 0], &dphi[i, 0], &t[i], nsteps[i], nc, coff,
                                  soff, h)
        return total * nc
    for i in prange(nr, nogil=True, num_threads=nthreads, schedule='dynamic', chunksize=4):
        if nsteps[i] > 0:
            _advance_ride(&p, &phi[i, 0], &dphi[i, 0], &t[i], nsteps[i], nc, coff, soff, h)
    return total * nc


def schedule(const double[::1] t, const double[::1] params, double[::1] th, double[::1] thd,
             double[::1] thdd, int[::1] phase):
    """Platform angle (rad), speed (rad/s), acceleration (rad/s^2) and phase at times ``t``."""
    cdef Params p
    cdef Py_ssize_t i
    p.r1 = params[0]
    p.r2 = params[1]
    p.g = params[2]
    p.alpha0 = params[3]
    p.alpha1 = params[4]
    p.q0 = params[5]
    p.omega = params[6]
    p.t_start = params[7]
    p.t_run = params[8]
    p.t_stop = params[9]
    p.t_decay = params[10]
    p.t_stat = params[11]
    with nogil:
        for i in range(t.shape[0]):
            phase[i] = _sched(&p, t[i], &th[i], &thd[i], &thdd[i])


cdef inline void _rest_angle(const Params* p, double x3, double* phi_eq,
                             double* kappa) noexcept nogil:
    """Rest angle and stiffness of a car whose track angle times 3 is ``x3``."""
    cdef double alpha = p.alpha0 - p.alpha1 * cos(x3)
    cdef double beta = 3.0 * p.alpha1 * sin(x3)
    phi_eq[0] = _wrap(atan2(beta, alpha) + M_PI)
    kappa[0] = p.g / p.r2 * sqrt(alpha * alpha + beta * beta)


cdef inline void _sample_cell(const double* cdf, int nc, int n_x, int n_v, double dphi_cell,
                              double dv_cell, double v_max, double x3, double u0, double u1,
                              double u2, double* phi, double* dphi) noexcept nogil:
    """A state from the conditional distribution of hill-phase bin of ``x3``."""
    cdef double xw = x3 - 2.0 * M_PI * floor(x3 / (2.0 * M_PI))
    cdef int ix = <int>(xw / (2.0 * M_PI) * n_x)
    cdef int lo = 0, hi = nc - 1, mid
    if ix >= n_x:
        ix = n_x - 1
    if ix < 0:
        ix = 0
    cdf = cdf + ix * nc
    while lo < hi:                      # first k with cdf[k] > u0
        mid = (lo + hi) // 2
        if cdf[mid] > u0:
            hi = mid
        else:
            lo = mid + 1
    phi[0] = -M_PI + ((lo // n_v) + u1) * dphi_cell
    dphi[0] = -v_max + ((lo % n_v) + u2) * dv_cell


def reenter(double[:, ::1] phi, double[:, ::1] dphi, double[::1] t, const int64_t[::1] rows,
            const double[::1] t_now, const double[::1] t_seen, const double[::1] params,
            const double[::1] car_offset,
            const double[:, ::1] cdf, int n_phi, int n_v, double v_max, double horizon,
            double h, const double[::1] decay_e, const double[:, :, ::1] u,
            const double[:, :, ::1] rest_tab, const double[:, :, :, ::1] stop_tab,
            bint use_tabs, int64_t[::1] nsteps, int64_t[::1] method):
    """Set the state of re-entering rides ``rows`` and the steps still to integrate.

    ``t_seen`` (k,): ride time of each row's last observation (the state may
    be later, kept up to date out of view): the choice of method goes by
    ``t_now - t_seen``, a forward integration starts from the state at ``t``.
    Methods (codes into ``method``): 0 forward from the state, 1 from
    rest at the cycle start, 2 sampled run state, 3 sampled at the stop's
    start, 4 decay energy model, 5 stationary rest. ``cdf`` (n_x, n_phi*n_v):
    each hill-phase bin's cumulative cell probabilities; ``u`` (k, n_cars, 3):
    uniform random numbers in [0, 1). With ``use_tabs`` (a schedule whose
    cycles all start at the same place), from-rest states are read from
    ``rest_tab`` (frames since the cycle start, n_cars, 2) and stop states
    from ``stop_tab`` (members, frames since the stop's start, n_cars, 2)
    instead of integrated. Writes ``nsteps[j]``, ``method[j]`` for row ``j``;
    the caller integrates ``nsteps`` afterwards.
    """
    cdef Params p
    cdef Py_ssize_t j, r, k = rows.shape[0]
    cdef int c, nc = phi.shape[1], ph, n_x = cdf.shape[0], ncell = cdf.shape[1]
    cdef int ne = decay_e.shape[0], ie
    cdef double cycle, cs, tn, absence, th, thd, thdd, ts, x3, peq, kap, e, amp, pot, uu
    cdef double damp, b2, b3
    cdef double dphi_cell = 2.0 * M_PI / n_phi, dv_cell = 2.0 * v_max / n_v
    cdef int64_t n
    cdef Py_ssize_t n_rest = rest_tab.shape[0], n_mem = stop_tab.shape[0]
    cdef Py_ssize_t n_stop = stop_tab.shape[1], im
    p.r1 = params[0]
    p.r2 = params[1]
    p.g = params[2]
    p.alpha0 = params[3]
    p.alpha1 = params[4]
    p.q0 = params[5]
    p.omega = params[6]
    p.t_start = params[7]
    p.t_run = params[8]
    p.t_stop = params[9]
    p.t_decay = params[10]
    p.t_stat = params[11]
    cycle = p.t_start + p.t_run + p.t_stop + p.t_decay + p.t_stat
    b2 = p.t_start + p.t_run
    b3 = b2 + p.t_stop
    damp = sqrt(p.g / p.r2) / p.q0
    with nogil:
        for j in range(k):
            r = rows[j]
            tn = t_now[j]
            absence = tn - t_seen[j]
            nsteps[j] = 0
            if absence <= horizon:
                n = <int64_t>((tn - t[r]) / h + 0.5)
                nsteps[j] = n
                method[j] = 0
                continue
            cs = floor(tn / cycle) * cycle
            ph = _sched(&p, tn, &th, &thd, &thdd)
            if p.t_run < 1e299 and ph != 4 and (tn - cs <= horizon or ph == 0):
                n = <int64_t>((tn - cs) / h + 0.5)
                if use_tabs and n < n_rest:
                    for c in range(nc):
                        phi[r, c] = rest_tab[n, c, 0]
                        dphi[r, c] = rest_tab[n, c, 1]
                    t[r] = tn
                    method[j] = 1
                    continue
                n = <int64_t>floor((tn - cs) / h)
                ts = tn - n * h
                _sched(&p, ts, &th, &thd, &thdd)
                for c in range(nc):
                    _rest_angle(&p, 3.0 * (th + car_offset[c]), &peq, &kap)
                    phi[r, c] = peq
                    dphi[r, c] = 0.0
                t[r] = ts
                nsteps[j] = n
                method[j] = 1
            elif ph == 2 and use_tabs:
                n = <int64_t>((tn - (cs + b2)) / h + 0.5)
                if n >= n_stop:
                    n = n_stop - 1
                im = <Py_ssize_t>(u[j, 0, 0] * n_mem)
                if im >= n_mem:
                    im = n_mem - 1
                for c in range(nc):
                    phi[r, c] = stop_tab[im, n, c, 0]
                    dphi[r, c] = stop_tab[im, n, c, 1]
                t[r] = tn
                method[j] = 3
            elif ph == 1 or ph == 2:
                ts = tn
                n = 0
                if ph == 2:
                    n = <int64_t>floor((tn - (cs + b2)) / h)
                    ts = tn - n * h
                    _sched(&p, ts, &th, &thd, &thdd)
                for c in range(nc):
                    _sample_cell(&cdf[0, 0], ncell, n_x, n_v, dphi_cell, dv_cell, v_max,
                                 3.0 * (th + car_offset[c]), u[j, c, 0], u[j, c, 1],
                                 u[j, c, 2], &phi[r, c], &dphi[r, c])
                t[r] = ts
                nsteps[j] = n
                method[j] = 2 if ph == 1 else 3
            elif ph == 3:
                for c in range(nc):
                    _rest_angle(&p, 3.0 * (th + car_offset[c]), &peq, &kap)
                    ie = <int>(u[j, c, 0] * ne)
                    if ie >= ne:
                        ie = ne - 1
                    e = decay_e[ie] * exp(-damp * (tn - (cs + b3)))
                    uu = 2.0 * M_PI * u[j, c, 1]
                    if e < 2.0 * kap:
                        # harmonic ellipse of the amplitude that energy gives
                        x3 = 1.0 - e / kap
                        amp = acos(x3 if x3 > -1.0 else -1.0)
                        phi[r, c] = _wrap(peq + amp * cos(uu))
                        dphi[r, c] = -amp * sqrt(kap) * sin(uu)
                    else:
                        pot = kap * (1.0 - cos(uu - peq))
                        phi[r, c] = _wrap(uu)
                        e = 2.0 * (e - pot)
                        dphi[r, c] = sqrt(e if e > 0.0 else 0.0)
                        if u[j, c, 2] < 0.5:
                            dphi[r, c] = -dphi[r, c]
                t[r] = tn
                method[j] = 4
            else:
                for c in range(nc):
                    _rest_angle(&p, 3.0 * (th + car_offset[c]), &peq, &kap)
                    phi[r, c] = peq
                    dphi[r, c] = 0.0
                t[r] = tn
                method[j] = 5
