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
from libc.math cimport sqrt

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
       the AVX-512 and the portable kernels. */
    #define SLOD_L 8

    static int slod_simd = -1;   /* -1 unknown, 0 portable, 1 AVX-512 */

    static int slod_simd_available(void) {
    #if SLOD_X86
        __builtin_cpu_init();
        return __builtin_cpu_supports("avx512f") ? 1 : 0;
    #else
        return 0;
    #endif
    }
    static int slod_get_simd(void) {
        if (slod_simd < 0) slod_simd = slod_simd_available();
        return slod_simd;
    }
    static int slod_set_simd(int on) {
        slod_simd = (on && slod_simd_available()) ? 1 : 0;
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

    #if SLOD_X86
    /* ---------- AVX-512 kernels ----------
       1/sqrt(r2) from the 14-bit estimate and two Newton steps (relative
       error ~1e-16, at the level of a correctly rounded sqrt and divide). */
    __attribute__((target("avx512f")))
    static inline __m512d slod_rsqrt(__m512d r2) {
        const __m512d half = _mm512_set1_pd(0.5), th = _mm512_set1_pd(1.5);
        __m512d y = _mm512_rsqrt14_pd(r2);
        __m512d h = _mm512_mul_pd(half, r2);
        y = _mm512_mul_pd(y, _mm512_fnmadd_pd(_mm512_mul_pd(h, y), y, th));
        y = _mm512_mul_pd(y, _mm512_fnmadd_pd(_mm512_mul_pd(h, y), y, th));
        return y;
    }
    __attribute__((target("avx512f")))
    static void pp_acc_v(const double *x, const double *y, const double *z,
                         const double *m, const double *e2, int64_t n,
                         double xi, double yi, double zi, double e2i, double *lanes) {
        __m512d ax = _mm512_loadu_pd(lanes), ay = _mm512_loadu_pd(lanes + 8),
                az = _mm512_loadu_pd(lanes + 16);
        const __m512d X = _mm512_set1_pd(xi), Y = _mm512_set1_pd(yi),
                      Z = _mm512_set1_pd(zi), E = _mm512_set1_pd(e2i),
                      zero = _mm512_setzero_pd();
        for (int64_t j = 0; j < n; j += 8) {
            __mmask8 tail = (n - j >= 8) ? (__mmask8)0xFF : (__mmask8)((1u << (n - j)) - 1u);
            __m512d dx = _mm512_sub_pd(_mm512_maskz_loadu_pd(tail, x + j), X);
            __m512d dy = _mm512_sub_pd(_mm512_maskz_loadu_pd(tail, y + j), Y);
            __m512d dz = _mm512_sub_pd(_mm512_maskz_loadu_pd(tail, z + j), Z);
            __m512d s = _mm512_max_pd(_mm512_maskz_loadu_pd(tail, e2 + j), E);
            __m512d r2 = _mm512_fmadd_pd(dx, dx, _mm512_fmadd_pd(dy, dy,
                         _mm512_fmadd_pd(dz, dz, s)));
            __mmask8 ok = _mm512_mask_cmp_pd_mask(tail, r2, zero, _CMP_GT_OQ);
            __m512d inv = slod_rsqrt(r2);
            __m512d w = _mm512_mul_pd(_mm512_maskz_loadu_pd(tail, m + j),
                                      _mm512_mul_pd(inv, _mm512_mul_pd(inv, inv)));
            w = _mm512_maskz_mov_pd(ok, w);
            ax = _mm512_fmadd_pd(w, dx, ax);
            ay = _mm512_fmadd_pd(w, dy, ay);
            az = _mm512_fmadd_pd(w, dz, az);
        }
        _mm512_storeu_pd(lanes, ax);
        _mm512_storeu_pd(lanes + 8, ay);
        _mm512_storeu_pd(lanes + 16, az);
    }
    __attribute__((target("avx512f")))
    static void pp_pot_v(const double *x, const double *y, const double *z,
                         const double *m, const double *e2, const int64_t *idx,
                         int64_t skip, int64_t n,
                         double xi, double yi, double zi, double e2i, double *lanes) {
        __m512d p = _mm512_loadu_pd(lanes);
        const __m512d X = _mm512_set1_pd(xi), Y = _mm512_set1_pd(yi),
                      Z = _mm512_set1_pd(zi), E = _mm512_set1_pd(e2i),
                      zero = _mm512_setzero_pd();
        const __m512i S = _mm512_set1_epi64(skip);
        for (int64_t j = 0; j < n; j += 8) {
            __mmask8 tail = (n - j >= 8) ? (__mmask8)0xFF : (__mmask8)((1u << (n - j)) - 1u);
            __m512d dx = _mm512_sub_pd(_mm512_maskz_loadu_pd(tail, x + j), X);
            __m512d dy = _mm512_sub_pd(_mm512_maskz_loadu_pd(tail, y + j), Y);
            __m512d dz = _mm512_sub_pd(_mm512_maskz_loadu_pd(tail, z + j), Z);
            __m512d s = _mm512_max_pd(_mm512_maskz_loadu_pd(tail, e2 + j), E);
            __m512d r2 = _mm512_fmadd_pd(dx, dx, _mm512_fmadd_pd(dy, dy,
                         _mm512_fmadd_pd(dz, dz, s)));
            __mmask8 ok = _mm512_mask_cmp_pd_mask(tail, r2, zero, _CMP_GT_OQ);
            ok &= _mm512_mask_cmpneq_epi64_mask(tail, _mm512_maskz_loadu_epi64(tail, idx + j), S);
            __m512d w = _mm512_mul_pd(_mm512_maskz_loadu_pd(tail, m + j), slod_rsqrt(r2));
            p = _mm512_mask_sub_pd(p, ok, p, w);
        }
        _mm512_storeu_pd(lanes, p);
    }
    __attribute__((target("avx512f")))
    static void cq_acc_v(const double *x, const double *y, const double *z,
                         const double *m, const double *e2, const double *q,
                         int64_t n, int64_t qs,
                         double xi, double yi, double zi, double e2i, double *lanes) {
        __m512d ax = _mm512_loadu_pd(lanes), ay = _mm512_loadu_pd(lanes + 8),
                az = _mm512_loadu_pd(lanes + 16);
        const __m512d X = _mm512_set1_pd(xi), Y = _mm512_set1_pd(yi),
                      Z = _mm512_set1_pd(zi), E = _mm512_set1_pd(e2i),
                      zero = _mm512_setzero_pd(), c25 = _mm512_set1_pd(2.5);
        for (int64_t j = 0; j < n; j += 8) {
            __mmask8 tail = (n - j >= 8) ? (__mmask8)0xFF : (__mmask8)((1u << (n - j)) - 1u);
            __m512d dx = _mm512_sub_pd(_mm512_maskz_loadu_pd(tail, x + j), X);
            __m512d dy = _mm512_sub_pd(_mm512_maskz_loadu_pd(tail, y + j), Y);
            __m512d dz = _mm512_sub_pd(_mm512_maskz_loadu_pd(tail, z + j), Z);
            __m512d s = _mm512_max_pd(_mm512_maskz_loadu_pd(tail, e2 + j), E);
            __m512d r2 = _mm512_fmadd_pd(dx, dx, _mm512_fmadd_pd(dy, dy,
                         _mm512_fmadd_pd(dz, dz, s)));
            __mmask8 ok = _mm512_mask_cmp_pd_mask(tail, r2, zero, _CMP_GT_OQ);
            __m512d qxx = _mm512_maskz_loadu_pd(tail, q + j);
            __m512d qyy = _mm512_maskz_loadu_pd(tail, q + qs + j);
            __m512d qzz = _mm512_maskz_loadu_pd(tail, q + 2 * qs + j);
            __m512d qxy = _mm512_maskz_loadu_pd(tail, q + 3 * qs + j);
            __m512d qxz = _mm512_maskz_loadu_pd(tail, q + 4 * qs + j);
            __m512d qyz = _mm512_maskz_loadu_pd(tail, q + 5 * qs + j);
            __m512d qx = _mm512_fmadd_pd(qxx, dx, _mm512_fmadd_pd(qxy, dy, _mm512_mul_pd(qxz, dz)));
            __m512d qy = _mm512_fmadd_pd(qxy, dx, _mm512_fmadd_pd(qyy, dy, _mm512_mul_pd(qyz, dz)));
            __m512d qz = _mm512_fmadd_pd(qxz, dx, _mm512_fmadd_pd(qyz, dy, _mm512_mul_pd(qzz, dz)));
            __m512d A = _mm512_fmadd_pd(dx, qx, _mm512_fmadd_pd(dy, qy, _mm512_mul_pd(dz, qz)));
            __m512d inv = slod_rsqrt(r2);
            __m512d i2 = _mm512_mul_pd(inv, inv);
            __m512d r5 = _mm512_mul_pd(_mm512_mul_pd(i2, i2), inv);
            r5 = _mm512_maskz_mov_pd(ok, r5);
            __m512d f = _mm512_mul_pd(_mm512_mul_pd(c25, A), _mm512_mul_pd(r5, i2));
            /* the monopole m / r^3 joins the radial factor */
            __m512d w = _mm512_mul_pd(_mm512_maskz_loadu_pd(tail, m + j), _mm512_mul_pd(i2, inv));
            f = _mm512_add_pd(_mm512_maskz_mov_pd(ok, w), f);
            ax = _mm512_add_pd(ax, _mm512_fmsub_pd(f, dx, _mm512_mul_pd(qx, r5)));
            ay = _mm512_add_pd(ay, _mm512_fmsub_pd(f, dy, _mm512_mul_pd(qy, r5)));
            az = _mm512_add_pd(az, _mm512_fmsub_pd(f, dz, _mm512_mul_pd(qz, r5)));
        }
        _mm512_storeu_pd(lanes, ax);
        _mm512_storeu_pd(lanes + 8, ay);
        _mm512_storeu_pd(lanes + 16, az);
    }
    /* tidal kernels: the same sums as pp_tid_c / cq_tid_c, 8 sources at a time */
    __attribute__((target("avx512f")))
    static void pp_tid_v(const double *x, const double *y, const double *z,
                         const double *m, const double *e2, const int64_t *idx,
                         int64_t skip, int64_t n,
                         double xi, double yi, double zi, double e2i, double *lanes) {
        __m512d txx = _mm512_loadu_pd(lanes), tyy = _mm512_loadu_pd(lanes + 8),
                tzz = _mm512_loadu_pd(lanes + 16), txy = _mm512_loadu_pd(lanes + 24),
                txz = _mm512_loadu_pd(lanes + 32), tyz = _mm512_loadu_pd(lanes + 40);
        const __m512d X = _mm512_set1_pd(xi), Y = _mm512_set1_pd(yi),
                      Z = _mm512_set1_pd(zi), E = _mm512_set1_pd(e2i),
                      zero = _mm512_setzero_pd(), three = _mm512_set1_pd(3.0);
        const __m512i S = _mm512_set1_epi64(skip);
        for (int64_t j = 0; j < n; j += 8) {
            __mmask8 tail = (n - j >= 8) ? (__mmask8)0xFF : (__mmask8)((1u << (n - j)) - 1u);
            __m512d dx = _mm512_sub_pd(_mm512_maskz_loadu_pd(tail, x + j), X);
            __m512d dy = _mm512_sub_pd(_mm512_maskz_loadu_pd(tail, y + j), Y);
            __m512d dz = _mm512_sub_pd(_mm512_maskz_loadu_pd(tail, z + j), Z);
            __m512d s = _mm512_max_pd(_mm512_maskz_loadu_pd(tail, e2 + j), E);
            __m512d r2 = _mm512_fmadd_pd(dx, dx, _mm512_fmadd_pd(dy, dy,
                         _mm512_fmadd_pd(dz, dz, s)));
            __mmask8 ok = _mm512_mask_cmp_pd_mask(tail, r2, zero, _CMP_GT_OQ);
            if (idx != NULL)
                ok &= _mm512_mask_cmpneq_epi64_mask(tail,
                      _mm512_maskz_loadu_epi64(tail, idx + j), S);
            /* masked at the root: 1/sqrt(0) = inf must not reach any product */
            __m512d inv = _mm512_maskz_mov_pd(ok, slod_rsqrt(r2));
            __m512d i2 = _mm512_mul_pd(inv, inv);
            __m512d i3 = _mm512_mul_pd(_mm512_maskz_loadu_pd(tail, m + j), _mm512_mul_pd(inv, i2));
            __m512d i5 = _mm512_mul_pd(three, _mm512_mul_pd(i3, i2));
            __m512d ux = _mm512_mul_pd(i5, dx), uy = _mm512_mul_pd(i5, dy);
            txx = _mm512_add_pd(txx, _mm512_fmsub_pd(ux, dx, i3));
            tyy = _mm512_add_pd(tyy, _mm512_fmsub_pd(uy, dy, i3));
            tzz = _mm512_add_pd(tzz, _mm512_fmsub_pd(_mm512_mul_pd(i5, dz), dz, i3));
            txy = _mm512_fmadd_pd(ux, dy, txy);
            txz = _mm512_fmadd_pd(ux, dz, txz);
            tyz = _mm512_fmadd_pd(uy, dz, tyz);
        }
        _mm512_storeu_pd(lanes, txx);
        _mm512_storeu_pd(lanes + 8, tyy);
        _mm512_storeu_pd(lanes + 16, tzz);
        _mm512_storeu_pd(lanes + 24, txy);
        _mm512_storeu_pd(lanes + 32, txz);
        _mm512_storeu_pd(lanes + 40, tyz);
    }
    __attribute__((target("avx512f")))
    static void cq_tid_v(const double *x, const double *y, const double *z,
                         const double *m, const double *e2, const double *q,
                         int64_t n, int64_t qs,
                         double xi, double yi, double zi, double e2i, double *lanes) {
        __m512d txx = _mm512_loadu_pd(lanes), tyy = _mm512_loadu_pd(lanes + 8),
                tzz = _mm512_loadu_pd(lanes + 16), txy = _mm512_loadu_pd(lanes + 24),
                txz = _mm512_loadu_pd(lanes + 32), tyz = _mm512_loadu_pd(lanes + 40);
        const __m512d X = _mm512_set1_pd(xi), Y = _mm512_set1_pd(yi),
                      Z = _mm512_set1_pd(zi), E = _mm512_set1_pd(e2i),
                      zero = _mm512_setzero_pd(), three = _mm512_set1_pd(3.0),
                      c175 = _mm512_set1_pd(17.5), c25 = _mm512_set1_pd(2.5),
                      five = _mm512_set1_pd(5.0);
        for (int64_t j = 0; j < n; j += 8) {
            __mmask8 tail = (n - j >= 8) ? (__mmask8)0xFF : (__mmask8)((1u << (n - j)) - 1u);
            __m512d dx = _mm512_sub_pd(_mm512_maskz_loadu_pd(tail, x + j), X);
            __m512d dy = _mm512_sub_pd(_mm512_maskz_loadu_pd(tail, y + j), Y);
            __m512d dz = _mm512_sub_pd(_mm512_maskz_loadu_pd(tail, z + j), Z);
            __m512d s = _mm512_max_pd(_mm512_maskz_loadu_pd(tail, e2 + j), E);
            __m512d r2 = _mm512_fmadd_pd(dx, dx, _mm512_fmadd_pd(dy, dy,
                         _mm512_fmadd_pd(dz, dz, s)));
            __mmask8 ok = _mm512_mask_cmp_pd_mask(tail, r2, zero, _CMP_GT_OQ);
            __m512d qxx = _mm512_maskz_loadu_pd(tail, q + j);
            __m512d qyy = _mm512_maskz_loadu_pd(tail, q + qs + j);
            __m512d qzz = _mm512_maskz_loadu_pd(tail, q + 2 * qs + j);
            __m512d qxy = _mm512_maskz_loadu_pd(tail, q + 3 * qs + j);
            __m512d qxz = _mm512_maskz_loadu_pd(tail, q + 4 * qs + j);
            __m512d qyz = _mm512_maskz_loadu_pd(tail, q + 5 * qs + j);
            __m512d qx = _mm512_fmadd_pd(qxx, dx, _mm512_fmadd_pd(qxy, dy, _mm512_mul_pd(qxz, dz)));
            __m512d qy = _mm512_fmadd_pd(qxy, dx, _mm512_fmadd_pd(qyy, dy, _mm512_mul_pd(qyz, dz)));
            __m512d qz = _mm512_fmadd_pd(qxz, dx, _mm512_fmadd_pd(qyz, dy, _mm512_mul_pd(qzz, dz)));
            __m512d A = _mm512_fmadd_pd(dx, qx, _mm512_fmadd_pd(dy, qy, _mm512_mul_pd(dz, qz)));
            __m512d inv = _mm512_maskz_mov_pd(ok, slod_rsqrt(r2));
            __m512d i2 = _mm512_mul_pd(inv, inv);
            __m512d i3 = _mm512_mul_pd(inv, i2);
            __m512d i5 = _mm512_mul_pd(i3, i2);
            __m512d i7 = _mm512_mul_pd(i5, i2);
            __m512d mj = _mm512_maskz_loadu_pd(tail, m + j);
            __m512d c3 = _mm512_fmadd_pd(_mm512_mul_pd(c175, A), _mm512_mul_pd(i7, i2),
                                         _mm512_mul_pd(_mm512_mul_pd(three, mj), i5));
            __m512d ci = _mm512_fmadd_pd(_mm512_mul_pd(c25, A), i7, _mm512_mul_pd(mj, i3));
            __m512d c5 = _mm512_mul_pd(five, i7);
            __m512d c5x = _mm512_mul_pd(c5, qx), c5y = _mm512_mul_pd(c5, qy),
                    c5z = _mm512_mul_pd(c5, qz);
            __m512d cx = _mm512_mul_pd(c3, dx), cy = _mm512_mul_pd(c3, dy);
            /* diagonal: c3 d_a^2 - ci + Q_aa i5 - 2 c5 q_a d_a */
            txx = _mm512_add_pd(txx, _mm512_fmadd_pd(qxx, i5, _mm512_fmsub_pd(cx, dx,
                  _mm512_fmadd_pd(_mm512_add_pd(c5x, c5x), dx, ci))));
            tyy = _mm512_add_pd(tyy, _mm512_fmadd_pd(qyy, i5, _mm512_fmsub_pd(cy, dy,
                  _mm512_fmadd_pd(_mm512_add_pd(c5y, c5y), dy, ci))));
            tzz = _mm512_add_pd(tzz, _mm512_fmadd_pd(qzz, i5, _mm512_fmsub_pd(
                  _mm512_mul_pd(c3, dz), dz,
                  _mm512_fmadd_pd(_mm512_add_pd(c5z, c5z), dz, ci))));
            /* off-diagonal: c3 d_a d_b + Q_ab i5 - c5 (q_a d_b + d_a q_b) */
            txy = _mm512_add_pd(txy, _mm512_fmadd_pd(qxy, i5, _mm512_fmsub_pd(cx, dy,
                  _mm512_fmadd_pd(c5x, dy, _mm512_mul_pd(c5y, dx)))));
            txz = _mm512_add_pd(txz, _mm512_fmadd_pd(qxz, i5, _mm512_fmsub_pd(cx, dz,
                  _mm512_fmadd_pd(c5x, dz, _mm512_mul_pd(c5z, dx)))));
            tyz = _mm512_add_pd(tyz, _mm512_fmadd_pd(qyz, i5, _mm512_fmsub_pd(cy, dz,
                  _mm512_fmadd_pd(c5y, dz, _mm512_mul_pd(c5z, dy)))));
        }
        _mm512_storeu_pd(lanes, txx);
        _mm512_storeu_pd(lanes + 8, tyy);
        _mm512_storeu_pd(lanes + 16, tzz);
        _mm512_storeu_pd(lanes + 24, txy);
        _mm512_storeu_pd(lanes + 32, txz);
        _mm512_storeu_pd(lanes + 40, tyz);
    }
    #endif

    static void slod_pp_acc(const double *x, const double *y, const double *z,
                            const double *m, const double *e2, int64_t n,
                            double xi, double yi, double zi, double e2i, double *lanes) {
    #if SLOD_X86
        if (slod_simd == 1) { pp_acc_v(x, y, z, m, e2, n, xi, yi, zi, e2i, lanes); return; }
    #endif
        pp_acc_c(x, y, z, m, e2, n, xi, yi, zi, e2i, lanes);
    }
    static void slod_pp_pot(const double *x, const double *y, const double *z,
                            const double *m, const double *e2, const int64_t *idx,
                            int64_t skip, int64_t n,
                            double xi, double yi, double zi, double e2i, double *lanes) {
    #if SLOD_X86
        if (slod_simd == 1) {
            pp_pot_v(x, y, z, m, e2, idx, skip, n, xi, yi, zi, e2i, lanes); return;
        }
    #endif
        pp_pot_c(x, y, z, m, e2, idx, skip, n, xi, yi, zi, e2i, lanes);
    }
    static void slod_cq_acc(const double *x, const double *y, const double *z,
                            const double *m, const double *e2, const double *q,
                            int64_t n, int64_t qs,
                            double xi, double yi, double zi, double e2i, double *lanes) {
    #if SLOD_X86
        if (slod_simd == 1) {
            cq_acc_v(x, y, z, m, e2, q, n, qs, xi, yi, zi, e2i, lanes); return;
        }
    #endif
        cq_acc_c(x, y, z, m, e2, q, n, qs, xi, yi, zi, e2i, lanes);
    }
    static void slod_cq_pot(const double *x, const double *y, const double *z,
                            const double *e2, const double *q, int64_t n, int64_t qs,
                            double xi, double yi, double zi, double e2i, double *lanes) {
        cq_pot_c(x, y, z, e2, q, n, qs, xi, yi, zi, e2i, lanes);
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

    static void slod_pp_tid(const double *x, const double *y, const double *z,
                            const double *m, const double *e2, const int64_t *idx,
                            int64_t skip, int64_t n,
                            double xi, double yi, double zi, double e2i, double *lanes) {
    #if SLOD_X86
        if (slod_simd == 1) {
            pp_tid_v(x, y, z, m, e2, idx, skip, n, xi, yi, zi, e2i, lanes); return;
        }
    #endif
        pp_tid_c(x, y, z, m, e2, idx, skip, n, xi, yi, zi, e2i, lanes);
    }
    static void slod_cq_tid(const double *x, const double *y, const double *z,
                            const double *m, const double *e2, const double *q,
                            int64_t n, int64_t qs,
                            double xi, double yi, double zi, double e2i, double *lanes) {
    #if SLOD_X86
        if (slod_simd == 1) {
            cq_tid_v(x, y, z, m, e2, q, n, qs, xi, yi, zi, e2i, lanes); return;
        }
    #endif
        cq_tid_c(x, y, z, m, e2, q, n, qs, xi, yi, zi, e2i, lanes);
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
    """
    int slod_get_simd() noexcept nogil
    int slod_set_simd(int on) noexcept nogil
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
    double slod_lanesum(const double *l) noexcept nogil
    void slod_pp_tid(const double *x, const double *y, const double *z, const double *m,
                     const double *e2, const int64_t *idx, int64_t skip, int64_t n,
                     double xi, double yi, double zi, double e2i, double *lanes) noexcept nogil
    void slod_cq_tid(const double *x, const double *y, const double *z, const double *m,
                     const double *e2, const double *q, int64_t n, int64_t qs,
                     double xi, double yi, double zi, double e2i, double *lanes) noexcept nogil
    uint64_t slod_spread3(uint64_t v) noexcept nogil
    int slod_clz64(uint64_t v) noexcept nogil


# LANES: partial sums per component (must match SLOD_L). TILE: targets per
# tile of the blocked direct sum; BLOCK: sources per block (5 arrays x 2048
# doubles = 80 kB stays in L2 while a tile sweeps it). MAXLEVEL: key bits per axis.
cdef enum:
    LANES = 8
    TILE = 32
    BLOCK = 2048
    MAXLEVEL = 21
    WN = 12


def simd_kernels():
    """Return True if the AVX-512 kernels are in use (else the portable C ones)."""
    return bool(slod_get_simd())


def use_simd(bint on):
    """Select the AVX-512 kernels (if the CPU has them) or the portable ones.

    Returns whether the AVX-512 kernels are now in use. For tests and
    benchmarks: both give the same results to about 1e-15 relative.
    """
    return bool(slod_set_simd(on))


def _alloc_out(int64_t m, bint want_pot):
    if want_pot:
        return np.zeros(m)
    return np.zeros((m, 3))


include "_nbody_direct.pxi"
include "_nbody_tree.pxi"
include "_nbody_walk.pxi"
