# cython: language_level=3
"""Compiled kernels of the field forces (sums of Fourier modes).

Turbulence is the costliest field force per body: it sums ``m`` plane-wave
modes ``coef[q] * cos(wavevec[q] . x + phase[q])`` at every body. Each body
is computed independently of the others, in a fixed order of the modes, so
the result does not depend on the number of threads.

The point field (:func:`add_cos_modes`, the full-detail step's) and the
ball-filtered field and slope (:func:`add_cos_modes_ball_both`, SLOD's
clusters) take eight bodies at a time, one per vector lane, in C compiled
three times (portable, AVX2 and AVX-512, picked at run time; all give the same
bits: the module is compiled with ``-ffp-contract=off``, nothing is fused) and
need no scratch. The point Jacobian takes one body at a time: each thread of
its parallel region allocates its own scratch for the modes. Every thread reaches the
work-shared loop whether or not its allocation succeeded (a worksharing loop
skipped by some threads of the team is undefined behaviour, in practice a
deadlock at its barrier); a thread without scratch skips its bodies and
counts them (a reduction), and MemoryError is raised after the region.
"""
from cython.parallel cimport parallel, prange
from libc.math cimport sin
from libc.stdint cimport int64_t
from libc.stdlib cimport free, malloc

import numpy as np


cdef extern from *:
    """
    #include <math.h>
    #include <stdint.h>
    #include <string.h>
    #if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
    #define SLODF_X86 1
    #else
    #define SLODF_X86 0
    #endif

    /* cos(x) to ~1e-11 absolute, branch-free and without libm. x / 2pi is
       reduced to y in [-1/2, 1/2] (round to nearest by the 1.5 * 2^52 trick,
       exact for |y| < 2^51, and it vectorises, unlike floor); cos(2 pi y) =
       sin(2 pi (1/4 - |y|)), whose argument u lies in [-pi/2, pi/2], where the
       Taylor series of sin up to u^15 is accurate to 6e-12. */
    static inline double slodf_cos(double x) {
        double y = x * 0.15915494309189535;
        y = y - ((y + 6755399441055744.0) - 6755399441055744.0);
        double u = 6.283185307179586 * (0.25 - fabs(y));
        double u2 = u * u;
        double p = -7.647163731819816e-13;
        p = p * u2 + 1.6059043836821613e-10;
        p = p * u2 - 2.505210838544172e-8;
        p = p * u2 + 2.7557319223985893e-6;
        p = p * u2 - 1.984126984126984e-4;
        p = p * u2 + 8.333333333333333e-3;
        p = p * u2 - 1.6666666666666666e-1;
        return u * (1.0 + u2 * p);
    }

    /* Rows a..b-1 of add_cos_modes, eight bodies at a time: the loops over
       the eight lanes vectorise, and every lane does one body's arithmetic in
       the order of a body alone (its phases, then its sums over the modes in
       mode order), so the result is the same bit for bit at any vector width
       and on any number of threads. Lanes past b repeat row a0 and are not
       stored. */
    #define SLODF_LANES 8
    #define SLODF_COS_MODES_BODY \
        for (int64_t a0 = a; a0 < b; a0 += SLODF_LANES) { \
            const int64_t nb = b - a0 < SLODF_LANES ? b - a0 : SLODF_LANES; \
            double X[SLODF_LANES], Y[SLODF_LANES], Z[SLODF_LANES]; \
            double AX[SLODF_LANES], AY[SLODF_LANES], AZ[SLODF_LANES]; \
            for (int l = 0; l < SLODF_LANES; l++) { \
                const int64_t i = a0 + (l < nb ? l : 0); \
                X[l] = pos[d * i]; \
                Y[l] = pos[d * i + 1]; \
                Z[l] = d == 3 ? pos[d * i + 2] : 0.0; \
                AX[l] = 0.0; \
                AY[l] = 0.0; \
                AZ[l] = 0.0; \
            } \
            if (d == 3) { \
                for (int64_t q = 0; q < m; q++) { \
                    const double k0 = kx[q], k1 = ky[q], k2 = kz[q], f = ph[q]; \
                    const double c0 = cx[q], c1 = cy[q], c2 = cz[q]; \
                    for (int l = 0; l < SLODF_LANES; l++) { \
                        const double t = slodf_cos(k0 * X[l] + k1 * Y[l] + k2 * Z[l] + f); \
                        AX[l] = AX[l] + c0 * t; \
                        AY[l] = AY[l] + c1 * t; \
                        AZ[l] = AZ[l] + c2 * t; \
                    } \
                } \
            } else { \
                for (int64_t q = 0; q < m; q++) { \
                    const double k0 = kx[q], k1 = ky[q], f = ph[q]; \
                    const double c0 = cx[q], c1 = cy[q]; \
                    for (int l = 0; l < SLODF_LANES; l++) { \
                        const double t = slodf_cos(k0 * X[l] + k1 * Y[l] + f); \
                        AX[l] = AX[l] + c0 * t; \
                        AY[l] = AY[l] + c1 * t; \
                    } \
                } \
            } \
            for (int64_t l = 0; l < nb; l++) { \
                out[d * (a0 + l)] += AX[l]; \
                out[d * (a0 + l) + 1] += AY[l]; \
                if (d == 3) out[d * (a0 + l) + 2] += AZ[l]; \
            } \
        }
    #define SLODF_COS_MODES_ARGS \
        const double *restrict pos, int64_t a, int64_t b, int64_t d, int64_t m, \
        const double *restrict kx, const double *restrict ky, const double *restrict kz, \
        const double *restrict cx, const double *restrict cy, const double *restrict cz, \
        const double *restrict ph, double *restrict out

    static void slodf_cos_modes_c(SLODF_COS_MODES_ARGS) { SLODF_COS_MODES_BODY }
    #if SLODF_X86
    /* the same code for AVX2: four lanes a register instead of two. AVX2
       alone, not FMA: a * b + c is never fused into one rounding, so both
       kernels give the same bits */
    __attribute__((target("avx2")))
    static void slodf_cos_modes_a(SLODF_COS_MODES_ARGS) { SLODF_COS_MODES_BODY }
    /* and for AVX-512: the eight lanes in one register. AVX-512F has fused
       multiply-adds of its own, so this module is compiled with
       -ffp-contract=off (meson.build): nothing is fused, the same bits again */
    __attribute__((target("avx512f")))
    static void slodf_cos_modes_x(SLODF_COS_MODES_ARGS) { SLODF_COS_MODES_BODY }
    #endif

    /* The ball-filtered modes of add_cos_modes_ball_both, eight bodies at a
       time as in the point kernel. Per body and mode, y = |k| R: below 2 the
       Taylor series of the mean F and of the fit's slope G, above their closed
       forms (taken at max(y, 2), so the unused one stays finite); both are
       computed for every lane and one selected, which is the scalar code's
       choice and arithmetic, lane by lane: the same bits. The choice is made
       on the bits (slodf_pick): a select the compiler could turn back into a
       branch, with the divisions sunk into it, would not vectorise (trapping
       math forbids computing both sides of a branch). For y >= 0 (a size and
       a wavenumber) y < 2 is the integer test on its bits; negative y and NaN
       take the branch the scalar comparison takes, or give NaN as it does. */
    static inline double slodf_pick(uint64_t mask, double a, double b) {
        uint64_t ua, ub, r;
        double out;
        memcpy(&ua, &a, sizeof ua);
        memcpy(&ub, &b, sizeof ub);
        r = (ua & mask) | (ub & ~mask);
        memcpy(&out, &r, sizeof out);
        return out;
    }
    static inline double slodf_mean_series(double y) {
        double y2 = y * y;
        double s = -60.0 / 51090942171709440000.0;
        s = s * y2 + 54.0 / 121645100408832000.0;
        s = s * y2 - 48.0 / 355687428096000.0;
        s = s * y2 + 42.0 / 1307674368000.0;
        s = s * y2 - 36.0 / 6227020800.0;
        s = s * y2 + 30.0 / 39916800.0;
        s = s * y2 - 24.0 / 362880.0;
        s = s * y2 + 18.0 / 5040.0;
        s = s * y2 - 12.0 / 120.0;
        return s * y2 + 1.0;
    }
    static inline double slodf_slope_series(double y) {
        double y2 = y * y;
        double s = -6600.0 / 25852016738884976640000.0;
        s = s * y2 + 5400.0 / 51090942171709440000.0;
        s = s * y2 - 4320.0 / 121645100408832000.0;
        s = s * y2 + 3360.0 / 355687428096000.0;
        s = s * y2 - 2520.0 / 1307674368000.0;
        s = s * y2 + 1800.0 / 6227020800.0;
        s = s * y2 - 1200.0 / 39916800.0;
        s = s * y2 + 720.0 / 362880.0;
        s = s * y2 - 360.0 / 5040.0;
        return s * y2 + 1.0;
    }
    #define SLODF_BALL_BODY \
        const int64_t dd = d * d; \
        for (int64_t a0 = a; a0 < b; a0 += SLODF_LANES) { \
            const int64_t nb = b - a0 < SLODF_LANES ? b - a0 : SLODF_LANES; \
            double X[SLODF_LANES], Y[SLODF_LANES], Z[SLODF_LANES], R[SLODF_LANES]; \
            double F[3][SLODF_LANES], J[9][SLODF_LANES]; \
            for (int l = 0; l < SLODF_LANES; l++) { \
                const int64_t i = a0 + (l < nb ? l : 0); \
                X[l] = pos[d * i]; \
                Y[l] = pos[d * i + 1]; \
                Z[l] = d == 3 ? pos[d * i + 2] : 0.0; \
                R[l] = radius[i]; \
                for (int j = 0; j < 3; j++) F[j][l] = 0.0; \
                for (int j = 0; j < 9; j++) J[j][l] = 0.0; \
            } \
            for (int64_t q = 0; q < m; q++) { \
                const double k0 = kx[q], k1 = ky[q], k2 = kz[q], f0 = ph[q], kq = km[q]; \
                double CV[SLODF_LANES], SV[SLODF_LANES]; \
                if (d == 3) { \
                    for (int l = 0; l < SLODF_LANES; l++) \
                        CV[l] = k0 * X[l] + k1 * Y[l] + k2 * Z[l] + f0; \
                } else { \
                    for (int l = 0; l < SLODF_LANES; l++) CV[l] = k0 * X[l] + k1 * Y[l] + f0; \
                } \
                for (int l = 0; l < SLODF_LANES; l++) { \
                    const double arg = CV[l]; \
                    const double y = kq * R[l]; \
                    int64_t yb; \
                    memcpy(&yb, &y, sizeof yb); \
                    const uint64_t small = (uint64_t)0 - (uint64_t)(yb < 0x4000000000000000LL); \
                    const double yc = slodf_pick(small, 2.0, y); \
                    const double yc2 = yc * yc; \
                    const double sy = slodf_cos(yc - 1.5707963267948966); \
                    const double cy = slodf_cos(yc); \
                    const double fs = slodf_mean_series(y), gt = slodf_slope_series(y); \
                    const double fc = 3.0 * (sy - yc * cy) / (yc * yc * yc); \
                    const double gc = (45.0 * (sy - yc * cy) - 15.0 * yc2 * sy) \
                                      / (yc2 * yc2 * yc); \
                    SV[l] = slodf_cos(arg - 1.5707963267948966) * slodf_pick(small, gt, gc); \
                    CV[l] = slodf_cos(arg) * slodf_pick(small, fs, fc); \
                } \
                if (want_acc) { \
                    for (int64_t j = 0; j < d; j++) { \
                        const double c = ct[j * m + q]; \
                        for (int l = 0; l < SLODF_LANES; l++) F[j][l] = F[j][l] + c * CV[l]; \
                    } \
                } \
                if (want_jac) { \
                    for (int64_t ab = 0; ab < dd; ab++) { \
                        const double c = ck[ab * m + q]; \
                        for (int l = 0; l < SLODF_LANES; l++) J[ab][l] = J[ab][l] + c * SV[l]; \
                    } \
                } \
            } \
            for (int64_t l = 0; l < nb; l++) { \
                if (want_acc) \
                    for (int64_t j = 0; j < d; j++) acc_out[d * (a0 + l) + j] += F[j][l]; \
                if (want_jac) \
                    for (int64_t ab = 0; ab < dd; ab++) jac_out[dd * (a0 + l) + ab] -= J[ab][l]; \
            } \
        }
    #define SLODF_BALL_ARGS \
        const double *restrict pos, const double *restrict radius, int64_t a, int64_t b, \
        int64_t d, int64_t m, const double *restrict km, const double *restrict kx, \
        const double *restrict ky, const double *restrict kz, const double *restrict ph, \
        const double *restrict ct, const double *restrict ck, int want_acc, int want_jac, \
        double *restrict acc_out, double *restrict jac_out

    static void slodf_ball_c(SLODF_BALL_ARGS) { SLODF_BALL_BODY }
    #if SLODF_X86
    __attribute__((target("avx2")))
    static void slodf_ball_a(SLODF_BALL_ARGS) { SLODF_BALL_BODY }
    __attribute__((target("avx512f")))
    static void slodf_ball_x(SLODF_BALL_ARGS) { SLODF_BALL_BODY }
    #endif

    /* kernel level: 0 portable, 1 AVX2, 2 AVX-512; -1 until first asked */
    static int slodf_level = -1;
    static int slodf_best(void) {
    #if SLODF_X86
        __builtin_cpu_init();
        if (__builtin_cpu_supports("avx512f")) return 2;
        if (__builtin_cpu_supports("avx2")) return 1;
    #endif
        return 0;
    }
    static int slodf_get_level(void) {
        if (slodf_level < 0) slodf_level = slodf_best();
        return slodf_level;
    }
    static int slodf_set_level(int level) {
        int best = slodf_best();
        slodf_level = level < 0 ? 0 : (level > best ? best : level);
        return slodf_level;
    }
    static void slodf_cos_modes(int level, SLODF_COS_MODES_ARGS) {
    #if SLODF_X86
        if (level == 2) {
            slodf_cos_modes_x(pos, a, b, d, m, kx, ky, kz, cx, cy, cz, ph, out);
            return;
        }
        if (level == 1) {
            slodf_cos_modes_a(pos, a, b, d, m, kx, ky, kz, cx, cy, cz, ph, out);
            return;
        }
    #endif
        slodf_cos_modes_c(pos, a, b, d, m, kx, ky, kz, cx, cy, cz, ph, out);
    }
    static void slodf_ball(int level, SLODF_BALL_ARGS) {
    #if SLODF_X86
        if (level == 2) {
            slodf_ball_x(pos, radius, a, b, d, m, km, kx, ky, kz, ph, ct, ck, want_acc,
                         want_jac, acc_out, jac_out);
            return;
        }
        if (level == 1) {
            slodf_ball_a(pos, radius, a, b, d, m, km, kx, ky, kz, ph, ct, ck, want_acc,
                         want_jac, acc_out, jac_out);
            return;
        }
    #endif
        slodf_ball_c(pos, radius, a, b, d, m, km, kx, ky, kz, ph, ct, ck, want_acc, want_jac,
                     acc_out, jac_out);
    }
    """
    double slodf_cos(double x) noexcept nogil
    int slodf_get_level() noexcept nogil
    int slodf_set_level(int level) noexcept nogil
    int slodf_best() noexcept nogil
    void slodf_cos_modes(int level, const double* pos, int64_t a, int64_t b, int64_t d,
                         int64_t m, const double* kx, const double* ky, const double* kz,
                         const double* cx, const double* cy, const double* cz,
                         const double* ph, double* out) noexcept nogil
    void slodf_ball(int level, const double* pos, const double* radius, int64_t a, int64_t b,
                    int64_t d, int64_t m, const double* km, const double* kx, const double* ky,
                    const double* kz, const double* ph, const double* ct, const double* ck,
                    int want_acc, int want_jac, double* acc_out, double* jac_out) noexcept nogil


cdef inline double _cos(double x) noexcept nogil:
    """cos(x) to ~1e-11 absolute, branch-free and without libm (about 3x faster):
    ``slodf_cos`` above, the one definition of the polynomial."""
    return slodf_cos(x)


#: kernel level names, indexed by level
SIMD_LEVELS = ("portable", "avx2", "avx512")

# rows a thread takes at a time in add_cos_modes (the rows are independent)
cdef enum:
    ROWS_PER_BLOCK = 64


def simd_level():
    """Return the level of :func:`add_cos_modes`' kernel in use: 0 portable C, 1 AVX2,
    2 AVX-512."""
    return slodf_get_level()


def simd_best():
    """Return the best kernel level this CPU runs (the default)."""
    return slodf_best()


def set_simd_level(int level):
    """Select kernel ``level`` (0, 1 or 2), or the best this CPU has below it; return it."""
    return slodf_set_level(level)


def cos_poly(const double[::1] x):
    """The kernels' polynomial cosine of each element of ``x`` (float64, (n,)): within
    about 1e-11 of ``cos``; for tests and inspection."""
    cdef Py_ssize_t i, n = x.shape[0]
    out = np.empty(n)
    cdef double[::1] o = out
    for i in range(n):
        o[i] = slodf_cos(x[i])
    return out


def add_cos_modes(const double[:, ::1] pos, const double[:, ::1] wavevec_t,
                  const double[:, ::1] coef_t, const double[::1] phase,
                  double[:, ::1] out, int nthreads):
    """out[i, j] += sum_q coef_t[j, q] * cos(sum_j wavevec_t[j, q] pos[i, j] + phase[q]).

    pos, out: (n, d); wavevec_t, coef_t: (d, m) (modes along the rows, so that
    the per-mode loops read contiguous memory); phase: (m,). d is 2 or 3.
    Eight bodies at a time, one per vector lane (``slodf_cos_modes``; AVX2 or
    AVX-512 where the CPU has it, see :func:`simd_level`): every body's arithmetic
    is that of a body alone, in mode order, so the result is the same bit for bit
    at every level and on any number of threads.
    """
    cdef Py_ssize_t n = pos.shape[0], d = pos.shape[1], m = phase.shape[0]
    cdef Py_ssize_t blk, nblk = (n + ROWS_PER_BLOCK - 1) // ROWS_PER_BLOCK
    cdef int level = slodf_get_level()
    cdef const double *kx = &wavevec_t[0, 0]
    cdef const double *ky = &wavevec_t[1, 0]
    cdef const double *kz = &wavevec_t[d - 1, 0]
    cdef const double *cx = &coef_t[0, 0]
    cdef const double *cy = &coef_t[1, 0]
    cdef const double *cz = &coef_t[d - 1, 0]
    cdef const double *ph = &phase[0]
    if n == 0 or m == 0:
        return
    for blk in prange(nblk, nogil=True, num_threads=nthreads, schedule='static'):
        slodf_cos_modes(level, &pos[0, 0], blk * ROWS_PER_BLOCK,
                        min(n, (blk + 1) * ROWS_PER_BLOCK), d, m, kx, ky, kz, cx, cy, cz,
                        ph, &out[0, 0])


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
    cdef Py_ssize_t n_failed = 0
    if n == 0 or m == 0:
        return
    with nogil, parallel(num_threads=nthreads):
        buf = <double *> malloc(m * sizeof(double))
        for i in prange(n, schedule='static'):  # reached by every thread
            if buf == NULL:  # no scratch for this thread: flagged, raised below
                n_failed += 1  # a reduction: summed over the threads after the loop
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
    if n_failed:
        raise MemoryError("turbulence kernel: no memory for a thread's mode buffer")


def _products(const double[:, ::1] wavevec_t, const double[:, ::1] coef_t):
    """``coef_t[a, q] * wavevec_t[b, q]`` as rows ``a d + b``: (d * d, m)."""
    cdef Py_ssize_t d = wavevec_t.shape[0], m = wavevec_t.shape[1], a, b, q
    out = np.empty((d * d, max(m, 1)))
    cdef double[:, ::1] o = out
    for a in range(d):
        for b in range(d):
            for q in range(m):
                o[a * d + b, q] = coef_t[a, q] * wavevec_t[b, q]
    return out


def add_cos_modes_ball(const double[:, ::1] pos, const double[::1] radius,
                       const double[::1] kmag, const double[:, ::1] wavevec_t,
                       const double[:, ::1] coef_t, const double[::1] phase,
                       double[:, ::1] out, int nthreads):
    """:func:`add_cos_modes` averaged over a ball of ``radius[i]`` about each body.

    Each mode is weighted by ``F(|k_q| R_i)``, ``F(y) = 3 (sin y - y cos y) / y^3``
    (below ``y = 2`` its Taylor series, to 4e-13, where the closed form cancels):
    the mean of the field over an extended body (under SLOD a cluster, whose
    members fill it) instead of its value at the centre. A body of radius 0 gets the point value
    (to rounding: the Python layer sends bodies of radius 0 to
    :func:`add_cos_modes`, so they are bit for bit the point run). ``kmag``: (m,)
    wavenumbers ``|k_q|``. Bit for bit the field of :func:`add_cos_modes_ball_both`.
    """
    add_cos_modes_ball_both(pos, radius, kmag, wavevec_t, coef_t, phase, out, None, nthreads)


def add_cos_modes_ball_jacobian(const double[:, ::1] pos, const double[::1] radius,
                                const double[::1] kmag, const double[:, ::1] wavevec_t,
                                const double[:, ::1] coef_t, const double[::1] phase,
                                double[:, :, ::1] out, int nthreads):
    """:func:`add_cos_modes_jacobian` of the least-squares linear fit over a ball.

    Each mode's gradient is weighted by ``G(|k_q| R_i)``,
    ``G(y) = (45 (sin y - y cos y) - 15 y^2 sin y) / y^5`` (1 at 0; below ``y = 2``
    its Taylor series, to 1e-13): the slope of the best linear model of the field
    over an extended body, so modes shorter than the body (which no linear model
    follows) fade instead of swinging its members about. Bit for bit the Jacobian of
    :func:`add_cos_modes_ball_both`.
    """
    add_cos_modes_ball_both(pos, radius, kmag, wavevec_t, coef_t, phase, None, out, nthreads)


def add_cos_modes_ball_both(const double[:, ::1] pos, const double[::1] radius,
                            const double[::1] kmag, const double[:, ::1] wavevec_t,
                            const double[:, ::1] coef_t, const double[::1] phase,
                            double[:, ::1] acc, double[:, :, ::1] jac, int nthreads):
    """The ball-filtered field (added to ``acc`` (n, d)) and the slope of its linear fit
    (added to ``jac`` (n, d, d)) in one pass over the modes; either may be None.

    Sharing each mode's argument halves the cost of asking for both (SLOD's affine
    step asks for both at the same centres and time). Eight bodies at a time, one
    per vector lane (``slodf_ball``; AVX2 or AVX-512 where the CPU has it), each lane doing
    one body's arithmetic with its modes summed in a fixed order: results do not
    depend on ``nthreads`` or the level, and each output is bit for bit what the
    one-output kernels give.
    """
    cdef Py_ssize_t n = pos.shape[0], d = pos.shape[1], m = phase.shape[0]
    cdef Py_ssize_t blk, nblk = (n + ROWS_PER_BLOCK - 1) // ROWS_PER_BLOCK
    cdef bint want_acc = acc is not None, want_jac = jac is not None
    cdef int level = slodf_get_level()
    if n == 0 or m == 0 or not (want_acc or want_jac):
        return
    if radius.shape[0] != n:
        raise ValueError(f"radius must have {n} entries, got {radius.shape[0]}")
    ck_arr = _products(wavevec_t, coef_t)
    cdef const double[:, ::1] ck = ck_arr
    cdef const double *kx = &wavevec_t[0, 0]
    cdef const double *ky = &wavevec_t[1, 0]
    cdef const double *kz = &wavevec_t[d - 1, 0]
    cdef const double *ct = &coef_t[0, 0]
    cdef const double *km = &kmag[0]
    cdef const double *ph = &phase[0]
    cdef double *a_out = &acc[0, 0] if want_acc else NULL
    cdef double *j_out = &jac[0, 0, 0] if want_jac else NULL
    for blk in prange(nblk, nogil=True, num_threads=nthreads, schedule='static'):
        slodf_ball(level, &pos[0, 0], &radius[0], blk * ROWS_PER_BLOCK,
                   min(n, (blk + 1) * ROWS_PER_BLOCK), d, m, km, kx, ky, kz, ph, ct, &ck[0, 0],
                   want_acc, want_jac, a_out, j_out)
