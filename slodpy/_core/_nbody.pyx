# cython: language_level=3
"""Newtonian gravity of point masses: direct summation and a Barnes-Hut octree.

Conventions (the Python layer :mod:`slodpy.nbody` validates and converts):

* bodies are given as structure-of-arrays ``x, y, z, m, e2`` (float64,
  C-contiguous); 2-D systems come in with ``z = 0``, so the octree built over
  them only ever splits in x and y (a quadtree);
* ``e2`` is each body's squared Plummer softening length; the pair rule is
  ``eps_ij = max(eps_i, eps_j)``, i.e. ``r^2 -> r^2 + max(e2_i, e2_j)``;
* the pair kernel is ``a_i += m_j (x_j - x_i) / (r^2 + eps_ij^2)^{3/2}`` and
  ``phi_i -= m_j / (r^2 + eps_ij^2)^{1/2}``; a pair whose softened squared
  distance is exactly zero (a body with itself, or coincident bodies without
  softening) contributes nothing. For the potential, the target's own index is
  also skipped explicitly (its softened self-term would not vanish);
* results are multiplied by ``G`` at the end.

Determinism: each target's sum is accumulated by one thread, in a fixed order
(sources in list order, striped over 8 lanes and the lanes added in a fixed
tree), so results are bit-identical for any thread count.

Tree invariants (flat arrays in depth-first preorder, as scikit-learn's trees):

* node ``k`` owns the sorted bodies ``[start[k], end[k])``; the root is node 0;
* an internal node's first child is ``k + 1``; ``next[k]`` is the node that
  follows ``k``'s subtree (``n_nodes`` at the end), so a walk is stackless:
  ``k = k + 1`` opens a node, ``k = next[k]`` skips it;
* bodies are in Morton (Z-order) order of 21-bit-per-axis keys; a node splits
  at the highest key digit (3 bits) where its bodies differ, so every internal
  node has >= 2 children and the depth is at most 21 levels;
* a leaf holds ``<= leaf_size`` bodies, unless all its keys are equal (bodies
  closer than 2^-21 of the box, e.g. coincident ones): such a bucket is kept
  whole at bounded depth rather than split forever;
* moments are about the centre of mass: ``mass``, ``com``, the tight bounding
  box ``lo, hi`` of its bodies, ``size = max(hi - lo)``, ``delta = |com -
  centre of box|``, ``bmax`` (>= the largest distance from ``com`` to a body
  of the node: exact in leaves), ``e2max`` (largest softening), and the
  traceless quadrupole ``Q = sum m (3 u u^T - |u|^2 I)``, ``u = x - com``.
"""
from cython.parallel cimport prange, parallel
from libc.stdint cimport int64_t, uint64_t
from libc.stdlib cimport malloc, realloc, free
from libc.math cimport sqrt, INFINITY

import numpy as np

cdef extern from *:
    """
    #include <math.h>
    #include <stdint.h>
    #include <string.h>
    #if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
    #define SLOD_X86 1
    #include <immintrin.h>
    #else
    #define SLOD_X86 0
    #endif

    /* Lanes: every kernel accumulates into 8 partial sums per component,
       source j going to lane j % 8 of its list; the same striping is used by
       the portable, the AVX2 and the AVX-512 kernels. */
    #define SLOD_L 8

    /* Kernel levels, picked at run time: the best the CPU has unless set
       (AVX2 means AVX2 and FMA). */
    #define SLOD_PORTABLE 0
    #define SLOD_AVX2 1
    #define SLOD_AVX512 2
    static int slod_simd = -1;   /* -1 unknown, else a level */

    static int slod_simd_available(void) {
    #if SLOD_X86
        __builtin_cpu_init();
        if (__builtin_cpu_supports("avx512f")) return SLOD_AVX512;
        if (__builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma")) return SLOD_AVX2;
    #endif
        return SLOD_PORTABLE;
    }
    static int slod_get_simd(void) {
        if (slod_simd < 0) slod_simd = slod_simd_available();
        return slod_simd;
    }
    /* Use `level` if the CPU has it, else the best level it has. */
    static int slod_set_simd(int level) {
        int best = slod_simd_available();
        slod_simd = level < 0 ? 0 : (level > best ? best : level);
        return slod_simd;
    }

    /* ---------- portable kernels (exact 1/sqrt) ---------- */
    static void pp_acc_c(const double *x, const double *y, const double *z,
                         const double *m, const double *e2, int64_t n,
                         double xi, double yi, double zi, double e2i, double *lanes) {
        for (int64_t j = 0; j < n; j++) {
            int k = (int)(j & (SLOD_L - 1));
            double dx = x[j] - xi, dy = y[j] - yi, dz = z[j] - zi;
            double s = e2[j] > e2i ? e2[j] : e2i;
            double r2 = dx * dx + dy * dy + dz * dz + s;
            if (r2 > 0.0) {
                double inv = 1.0 / sqrt(r2);
                double w = m[j] * inv * inv * inv;
                lanes[k] += w * dx;
                lanes[SLOD_L + k] += w * dy;
                lanes[2 * SLOD_L + k] += w * dz;
            }
        }
    }
    static void pp_pot_c(const double *x, const double *y, const double *z,
                         const double *m, const double *e2, const int64_t *idx,
                         int64_t skip, int64_t n,
                         double xi, double yi, double zi, double e2i, double *lanes) {
        for (int64_t j = 0; j < n; j++) {
            int k = (int)(j & (SLOD_L - 1));
            double dx = x[j] - xi, dy = y[j] - yi, dz = z[j] - zi;
            double s = e2[j] > e2i ? e2[j] : e2i;
            double r2 = dx * dx + dy * dy + dz * dz + s;
            if (r2 > 0.0 && idx[j] != skip) lanes[k] -= m[j] / sqrt(r2);
        }
    }
    /* cells: monopole + quadrupole in one pass */
    static void cq_acc_c(const double *x, const double *y, const double *z,
                         const double *m, const double *e2, const double *q,
                         int64_t n, int64_t qs,
                         double xi, double yi, double zi, double e2i, double *lanes) {
        for (int64_t j = 0; j < n; j++) {
            int k = (int)(j & (SLOD_L - 1));
            double dx = x[j] - xi, dy = y[j] - yi, dz = z[j] - zi;
            double s = e2[j] > e2i ? e2[j] : e2i;
            double r2 = dx * dx + dy * dy + dz * dz + s;
            if (r2 > 0.0) {
                const double *Q = q + j;
                double qx = Q[0] * dx + Q[3 * qs] * dy + Q[4 * qs] * dz;
                double qy = Q[3 * qs] * dx + Q[qs] * dy + Q[5 * qs] * dz;
                double qz = Q[4 * qs] * dx + Q[5 * qs] * dy + Q[2 * qs] * dz;
                double A = dx * qx + dy * qy + dz * qz;
                double inv = 1.0 / sqrt(r2);
                double i2 = inv * inv;
                double r5 = i2 * i2 * inv;
                double f = m[j] * inv * i2 + 2.5 * A * r5 * i2;
                lanes[k] += f * dx - qx * r5;
                lanes[SLOD_L + k] += f * dy - qy * r5;
                lanes[2 * SLOD_L + k] += f * dz - qz * r5;
            }
        }
    }
    static void cq_pot_c(const double *x, const double *y, const double *z,
                         const double *e2, const double *q, int64_t n, int64_t qs,
                         double xi, double yi, double zi, double e2i, double *lanes) {
        for (int64_t j = 0; j < n; j++) {
            int k = (int)(j & (SLOD_L - 1));
            double dx = x[j] - xi, dy = y[j] - yi, dz = z[j] - zi;
            double s = e2[j] > e2i ? e2[j] : e2i;
            double r2 = dx * dx + dy * dy + dz * dz + s;
            if (r2 > 0.0) {
                const double *Q = q + j;
                double qx = Q[0] * dx + Q[3 * qs] * dy + Q[4 * qs] * dz;
                double qy = Q[3 * qs] * dx + Q[qs] * dy + Q[5 * qs] * dz;
                double qz = Q[4 * qs] * dx + Q[5 * qs] * dy + Q[2 * qs] * dz;
                double A = dx * qx + dy * qy + dz * qz;
                double inv = 1.0 / sqrt(r2);
                double i2 = inv * inv;
                lanes[k] -= 0.5 * A * i2 * i2 * inv;
            }
        }
    }

    /* ---------- mixed precision: single-precision pairs, double sums ----------
       Monopole accelerations of a list of sources held in float: coordinates
       as hi + lo pairs of (x - c) / L (c the centre of the tree's box, L the
       tree's size), masses m / M, squared softenings e2 / L^2; the list is
       padded to a multiple of 8 with m = 0, e2 = 1. Per pair d = (h_j - H)
       + (l_j - L_t) in float (the hi parts cancel to the pair's own scale,
       so d keeps single precision relative to |d| wherever the bodies are),
       r2 = |d|^2 + max(e2_j, E), 1 / sqrt(r2) (here a float sqrt and
       divide; the AVX2 kernels use the hardware estimate and a Newton step),
       w = m / r^3; 8 float
       partial sums per component, added to the double lanes every 64
       sources of a range. t: target H (3), L_t (3), E. Sources [0, nchk)
       are checked (bodies: r2 = 0 for the target itself, close pairs);
       [nchk, n) are cells the walk has found inside float's safe range for
       every target of the group (the vector kernels skip the check there).
       Returns nonzero when a pair that counts (r2 > 0) has r2 outside
       [1e-16, 1e24]: below, the lo parts' rounding (~3e-15 of |x - c| / L,
       which the walk keeps under 1) would reach 1e-6 of the separation;
       above, m / r^3 could leave float's range. The caller then sums that
       target in double. Scaled result: multiply by M / L^2. */
    #define SLOD_FLUSH 64
    #define SLOD_F_LO 1e-16f
    #define SLOD_F_LO_D 1e-16
    #define SLOD_F_HI 1e24f
    /* One pair of the portable mixed kernels: separation d, softening s,
       source mass mj into lane k of acc; *bad = 1 if check and r2 is out of
       float's safe range. */
    static inline void pf_pair(float dx, float dy, float dz, float s, float mj, int k,
                               int check, float *acc, int *bad) {
        float r2 = dx * dx + dy * dy + dz * dz + s;
        if (r2 > 0.0f) {
            if (check && !(r2 >= SLOD_F_LO && r2 <= SLOD_F_HI)) *bad = 1;
            float inv = 1.0f / sqrtf(r2);
            float w = mj * inv * inv * inv;
            acc[k] += w * dx;
            acc[SLOD_L + k] += w * dy;
            acc[2 * SLOD_L + k] += w * dz;
        }
    }
    static int pf_acc_c(const float *f, int64_t fs, int64_t nchk, int64_t n, const float *t,
                        double *lanes) {
        const float *xh = f, *yh = f + fs, *zh = f + 2 * fs, *xl = f + 3 * fs,
                    *yl = f + 4 * fs, *zl = f + 5 * fs, *m = f + 6 * fs, *e2 = f + 7 * fs;
        float acc[3 * SLOD_L];
        int bad = 0;
        for (int range = 0; range < 2; range++) {
            int64_t a = range ? nchk : 0, b = range ? n : nchk;
            for (int64_t j0 = a; j0 < b; j0 += SLOD_FLUSH) {
                int64_t j1 = j0 + SLOD_FLUSH < b ? j0 + SLOD_FLUSH : b;
                for (int k = 0; k < 3 * SLOD_L; k++) acc[k] = 0.0f;
                for (int64_t j = j0; j < j1; j++)
                    pf_pair((xh[j] - t[0]) + (xl[j] - t[3]), (yh[j] - t[1]) + (yl[j] - t[4]),
                            (zh[j] - t[2]) + (zl[j] - t[5]), e2[j] > t[6] ? e2[j] : t[6],
                            m[j], (int)(j & (SLOD_L - 1)), 1, acc, &bad);
                for (int k = 0; k < 3 * SLOD_L; k++) lanes[k] += (double)acc[k];
            }
        }
        return bad;
    }

    /* The plain range of a group's float list: far cells as single floats
       relative to the group's box centre gc, d = x_j - X in float (5 rows
       of fs: x, y, z, m, e2, positions (x - gc) / L); t: the target's X (3)
       and E. A cell goes here only when its distance to the group's box is
       at least the box's diagonal, so every |x - gc| is within 1.5 times
       the pair's distance and a float's rounding of both ends stays ~1e-7
       of it. check: as for [0, nchk) of pf_acc_c. */
    static int pf_plain_c(const float *f, int64_t fs, int64_t n, int check, const float *t,
                          double *lanes) {
        const float *x = f, *y = f + fs, *z = f + 2 * fs, *m = f + 3 * fs, *e2 = f + 4 * fs;
        float acc[3 * SLOD_L];
        int bad = 0;
        for (int64_t j0 = 0; j0 < n; j0 += SLOD_FLUSH) {
            int64_t j1 = j0 + SLOD_FLUSH < n ? j0 + SLOD_FLUSH : n;
            for (int k = 0; k < 3 * SLOD_L; k++) acc[k] = 0.0f;
            for (int64_t j = j0; j < j1; j++)
                pf_pair(x[j] - t[0], y[j] - t[1], z[j] - t[2], e2[j] > t[3] ? e2[j] : t[3],
                        m[j], (int)(j & (SLOD_L - 1)), check, acc, &bad);
            for (int k = 0; k < 3 * SLOD_L; k++) lanes[k] += (double)acc[k];
        }
        return bad;
    }

    /* ---------- tidal tensor kernels (portable; only run when asked) ----------
       T += m [3 d d^T / r^5 - I / r^3], r^2 = |d|^2 + eps^2, six components
       (xx, yy, zz, xy, xz, yz) striped over the lanes like the others: lanes
       [c * SLOD_L + k]. A source whose index equals ``skip`` (the target
       itself) is left out: with softening its own term would not vanish.
       ``idx`` may be NULL (cells: never the target). */
    static void pp_tid_c(const double *x, const double *y, const double *z,
                         const double *m, const double *e2, const int64_t *idx,
                         int64_t skip, int64_t n,
                         double xi, double yi, double zi, double e2i, double *lanes) {
        for (int64_t j = 0; j < n; j++) {
            int k = (int)(j & (SLOD_L - 1));
            double dx = x[j] - xi, dy = y[j] - yi, dz = z[j] - zi;
            double s = e2[j] > e2i ? e2[j] : e2i;
            double r2 = dx * dx + dy * dy + dz * dz + s;
            if (r2 > 0.0 && (idx == NULL || idx[j] != skip)) {
                double inv = 1.0 / sqrt(r2);
                double i2 = inv * inv;
                double i3 = m[j] * inv * i2;
                double i5 = 3.0 * i3 * i2;
                lanes[k] += i5 * dx * dx - i3;
                lanes[SLOD_L + k] += i5 * dy * dy - i3;
                lanes[2 * SLOD_L + k] += i5 * dz * dz - i3;
                lanes[3 * SLOD_L + k] += i5 * dx * dy;
                lanes[4 * SLOD_L + k] += i5 * dx * dz;
                lanes[5 * SLOD_L + k] += i5 * dy * dz;
            }
        }
    }
    /* cells: monopole + quadrupole. With q = Q d, A = d.q (d = com - x):
       T = m [3 d d^T / r^5 - I / r^3] + Q / r^5 - 5 (q d^T + d q^T) / r^7
           - 2.5 A I / r^7 + 17.5 A d d^T / r^9,
       the exact Jacobian of cq_acc_c's acceleration (traceless when eps = 0). */
    static void cq_tid_c(const double *x, const double *y, const double *z,
                         const double *m, const double *e2, const double *q,
                         int64_t n, int64_t qs,
                         double xi, double yi, double zi, double e2i, double *lanes) {
        for (int64_t j = 0; j < n; j++) {
            int k = (int)(j & (SLOD_L - 1));
            double dx = x[j] - xi, dy = y[j] - yi, dz = z[j] - zi;
            double s = e2[j] > e2i ? e2[j] : e2i;
            double r2 = dx * dx + dy * dy + dz * dz + s;
            if (r2 > 0.0) {
                const double *Q = q + j;
                double Qxx = Q[0], Qyy = Q[qs], Qzz = Q[2 * qs];
                double Qxy = Q[3 * qs], Qxz = Q[4 * qs], Qyz = Q[5 * qs];
                double qx = Qxx * dx + Qxy * dy + Qxz * dz;
                double qy = Qxy * dx + Qyy * dy + Qyz * dz;
                double qz = Qxz * dx + Qyz * dy + Qzz * dz;
                double A = dx * qx + dy * qy + dz * qz;
                double inv = 1.0 / sqrt(r2);
                double i2 = inv * inv;
                double i3 = inv * i2;
                double i5 = i3 * i2;
                double i7 = i5 * i2;
                double c3 = 3.0 * m[j] * i5 + 17.5 * A * i7 * i2;  /* d d^T */
                double ci = m[j] * i3 + 2.5 * A * i7;               /* I */
                double c5 = 5.0 * i7;                               /* q d^T + d q^T */
                lanes[k] += c3 * dx * dx - ci + Qxx * i5 - 2.0 * c5 * qx * dx;
                lanes[SLOD_L + k] += c3 * dy * dy - ci + Qyy * i5 - 2.0 * c5 * qy * dy;
                lanes[2 * SLOD_L + k] += c3 * dz * dz - ci + Qzz * i5 - 2.0 * c5 * qz * dz;
                lanes[3 * SLOD_L + k] += c3 * dx * dy + Qxy * i5 - c5 * (qx * dy + dx * qy);
                lanes[4 * SLOD_L + k] += c3 * dx * dz + Qxz * i5 - c5 * (qx * dz + dx * qz);
                lanes[5 * SLOD_L + k] += c3 * dy * dz + Qyz * i5 - c5 * (qy * dz + dy * qz);
            }
        }
    }

    """


include "_nbody_simd.pxi"


cdef extern from *:
    """
    /* ---------- dispatch: the level in slod_simd (slod_get_simd() first) ---------- */
    static void slod_pp_acc(const double *x, const double *y, const double *z,
                            const double *m, const double *e2, int64_t n,
                            double xi, double yi, double zi, double e2i, double *lanes) {
    #if SLOD_X86
        if (slod_simd == SLOD_AVX512) {
            pp_acc_v(x, y, z, m, e2, n, xi, yi, zi, e2i, lanes); return;
        }
        if (slod_simd == SLOD_AVX2) {
            pp_acc_a(x, y, z, m, e2, n, xi, yi, zi, e2i, lanes); return;
        }
    #endif
        pp_acc_c(x, y, z, m, e2, n, xi, yi, zi, e2i, lanes);
    }
    static void slod_pp_pot(const double *x, const double *y, const double *z,
                            const double *m, const double *e2, const int64_t *idx,
                            int64_t skip, int64_t n,
                            double xi, double yi, double zi, double e2i, double *lanes) {
    #if SLOD_X86
        if (slod_simd == SLOD_AVX512) {
            pp_pot_v(x, y, z, m, e2, idx, skip, n, xi, yi, zi, e2i, lanes); return;
        }
        if (slod_simd == SLOD_AVX2) {
            pp_pot_a(x, y, z, m, e2, idx, skip, n, xi, yi, zi, e2i, lanes); return;
        }
    #endif
        pp_pot_c(x, y, z, m, e2, idx, skip, n, xi, yi, zi, e2i, lanes);
    }
    static void slod_cq_acc(const double *x, const double *y, const double *z,
                            const double *m, const double *e2, const double *q,
                            int64_t n, int64_t qs,
                            double xi, double yi, double zi, double e2i, double *lanes) {
    #if SLOD_X86
        if (slod_simd == SLOD_AVX512) {
            cq_acc_v(x, y, z, m, e2, q, n, qs, xi, yi, zi, e2i, lanes); return;
        }
        if (slod_simd == SLOD_AVX2) {
            cq_acc_a(x, y, z, m, e2, q, n, qs, xi, yi, zi, e2i, lanes); return;
        }
    #endif
        cq_acc_c(x, y, z, m, e2, q, n, qs, xi, yi, zi, e2i, lanes);
    }
    static void slod_cq_pot(const double *x, const double *y, const double *z,
                            const double *e2, const double *q, int64_t n, int64_t qs,
                            double xi, double yi, double zi, double e2i, double *lanes) {
    #if SLOD_X86
        /* AVX2 on AVX-512 CPUs too (there is no AVX-512 version of this one) */
        if (slod_simd >= SLOD_AVX2) {
            cq_pot_a(x, y, z, e2, q, n, qs, xi, yi, zi, e2i, lanes); return;
        }
    #endif
        cq_pot_c(x, y, z, e2, q, n, qs, xi, yi, zi, e2i, lanes);
    }

    static void slod_pp_tid(const double *x, const double *y, const double *z,
                            const double *m, const double *e2, const int64_t *idx,
                            int64_t skip, int64_t n,
                            double xi, double yi, double zi, double e2i, double *lanes) {
    #if SLOD_X86
        if (slod_simd == SLOD_AVX512) {
            pp_tid_v(x, y, z, m, e2, idx, skip, n, xi, yi, zi, e2i, lanes); return;
        }
        if (slod_simd == SLOD_AVX2) {
            pp_tid_a(x, y, z, m, e2, idx, skip, n, xi, yi, zi, e2i, lanes); return;
        }
    #endif
        pp_tid_c(x, y, z, m, e2, idx, skip, n, xi, yi, zi, e2i, lanes);
    }
    static void slod_cq_tid(const double *x, const double *y, const double *z,
                            const double *m, const double *e2, const double *q,
                            int64_t n, int64_t qs,
                            double xi, double yi, double zi, double e2i, double *lanes) {
    #if SLOD_X86
        if (slod_simd == SLOD_AVX512) {
            cq_tid_v(x, y, z, m, e2, q, n, qs, xi, yi, zi, e2i, lanes); return;
        }
        if (slod_simd == SLOD_AVX2) {
            cq_tid_a(x, y, z, m, e2, q, n, qs, xi, yi, zi, e2i, lanes); return;
        }
    #endif
        cq_tid_c(x, y, z, m, e2, q, n, qs, xi, yi, zi, e2i, lanes);
    }

    /* Two targets' monopole sums over a group's float lists: f (hi + lo,
       [0, nchk) checked, [nchk, n) not) and the plain list g ([0, ng),
       checked if gcheck); t0, t1: hi + lo targets, p0, p1: plain ones.
       Bit i of the result: target i had a pair out of float's range. */
    static int slod_pf_acc2(const float *f, int64_t fs, int64_t nchk, int64_t n,
                            const float *g, int64_t gs, int64_t ng, int gcheck,
                            const float *t0, const float *t1, const float *p0,
                            const float *p1, double *lanes0, double *lanes1) {
    #if SLOD_X86
        /* AVX2 on AVX-512 CPUs too (there is no AVX-512 version of this one) */
        if (slod_simd >= SLOD_AVX2)
            return pf_acc2_a(f, fs, nchk, n, g, gs, ng, gcheck, t0, t1, p0, p1,
                             lanes0, lanes1);
    #endif
        int b0 = pf_acc_c(f, fs, nchk, n, t0, lanes0) | pf_plain_c(g, gs, ng, gcheck, p0, lanes0);
        int b1 = pf_acc_c(f, fs, nchk, n, t1, lanes1) | pf_plain_c(g, gs, ng, gcheck, p1, lanes1);
        return b0 | (b1 << 1);
    }

    /* Add the 8 lanes in a fixed tree. */
    static inline double slod_lanesum(const double *l) {
        return ((l[0] + l[1]) + (l[2] + l[3])) + ((l[4] + l[5]) + (l[6] + l[7]));
    }

    /* Spread the low 21 bits of v to every third bit. */
    static inline uint64_t slod_spread3(uint64_t v) {
        v &= 0x1fffffULL;
        v = (v | (v << 32)) & 0x1f00000000ffffULL;
        v = (v | (v << 16)) & 0x1f0000ff0000ffULL;
        v = (v | (v << 8)) & 0x100f00f00f00f00fULL;
        v = (v | (v << 4)) & 0x10c30c30c30c30c3ULL;
        v = (v | (v << 2)) & 0x1249249249249249ULL;
        return v;
    }
    static inline int slod_clz64(uint64_t v) { return __builtin_clzll(v); }

    /* s as a float (hi) and the float nearest the remainder s - hi (lo).
       hi goes through a volatile so that the compiler cannot fold the round
       trip (double)(float)s into s: GCC 12's SLP vectorizer does, at -O2
       and -O3, when three such splits sit side by side (lo came out 0). */
    static inline void slod_hilo(double s, float *hi, float *lo) {
        volatile float h = (float)s;
        float hv = h;
        *hi = hv;
        *lo = (float)(s - (double)hv);
    }
    """
    int slod_get_simd() noexcept nogil
    int slod_set_simd(int level) noexcept nogil
    int slod_simd_available() noexcept nogil
    void slod_pp_acc(const double *x, const double *y, const double *z, const double *m,
                     const double *e2, int64_t n, double xi, double yi, double zi,
                     double e2i, double *lanes) noexcept nogil
    void slod_pp_pot(const double *x, const double *y, const double *z, const double *m,
                     const double *e2, const int64_t *idx, int64_t skip, int64_t n,
                     double xi, double yi, double zi, double e2i, double *lanes) noexcept nogil
    void slod_cq_acc(const double *x, const double *y, const double *z, const double *m,
                     const double *e2, const double *q, int64_t n, int64_t qs,
                     double xi, double yi, double zi, double e2i, double *lanes) noexcept nogil
    void slod_cq_pot(const double *x, const double *y, const double *z, const double *e2,
                     const double *q, int64_t n, int64_t qs, double xi, double yi, double zi,
                     double e2i, double *lanes) noexcept nogil
    double SLOD_F_LO_D
    int slod_pf_acc2(const float *f, int64_t fs, int64_t nchk, int64_t n, const float *g,
                     int64_t gs, int64_t ng, int gcheck, const float *t0, const float *t1,
                     const float *p0, const float *p1, double *lanes0,
                     double *lanes1) noexcept nogil
    double slod_lanesum(const double *l) noexcept nogil
    void slod_pp_tid(const double *x, const double *y, const double *z, const double *m,
                     const double *e2, const int64_t *idx, int64_t skip, int64_t n,
                     double xi, double yi, double zi, double e2i, double *lanes) noexcept nogil
    void slod_cq_tid(const double *x, const double *y, const double *z, const double *m,
                     const double *e2, const double *q, int64_t n, int64_t qs,
                     double xi, double yi, double zi, double e2i, double *lanes) noexcept nogil
    uint64_t slod_spread3(uint64_t v) noexcept nogil
    int slod_clz64(uint64_t v) noexcept nogil
    void slod_hilo(double s, float *hi, float *lo) noexcept nogil


# LANES: partial sums per component (must match SLOD_L). TILE: targets per
# tile of the blocked direct sum; BLOCK: sources per block (5 arrays x 2048
# doubles = 80 kB stays in L2 while a tile sweeps it). MAXLEVEL: key bits per axis.
# WN, WT: doubles of a node's record for the walk (all of it; its test, one cache line).
cdef enum:
    LANES = 8
    TILE = 32
    BLOCK = 2048
    MAXLEVEL = 21
    WN = 12
    WT = 8


#: kernel level names, indexed by level (0 portable, 1 AVX2, 2 AVX-512)
SIMD_LEVELS = ("portable", "avx2", "avx512")


def simd_kernels():
    """Return True if vector kernels (AVX2 or AVX-512) are in use, False for the portable C."""
    return slod_get_simd() > 0


def simd_level():
    """Return the level of the kernels in use: 0 portable, 1 AVX2, 2 AVX-512."""
    return slod_get_simd()


def simd_best():
    """Return the best kernel level this CPU can run (the default)."""
    return slod_simd_available()


def set_simd_level(int level):
    """Select kernel ``level`` (0, 1, 2), or the best the CPU has below it; returns the level."""
    return slod_set_simd(level)


def _alloc_out(int64_t m, bint want_pot):
    if want_pot:
        return np.zeros(m)
    return np.zeros((m, 3))


include "_nbody_direct.pxi"
include "_nbody_tree.pxi"
include "_nbody_walk.pxi"
