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


# --------------------------------------------------------------------------
# Direct summation
# --------------------------------------------------------------------------

cdef void _direct_tile(const double *sx, const double *sy, const double *sz,
                       const double *sm, const double *se2, const int64_t *sidx,
                       int64_t n, const double *tx, const double *ty, const double *tz,
                       const double *te2, const int64_t *tself, int64_t t0, int64_t t1,
                       bint want_pot, double G, double *out, double *tid) noexcept nogil:
    """Targets [t0, t1) against all sources, sources swept block by block.

    Each target keeps its lane sums across blocks, so its summation order is
    the same as one unblocked sweep (and the same for any tile or thread).
    ``tid`` (NULL unless asked) receives the six tidal components per target.
    """
    cdef double lanes[TILE * 3 * LANES]
    cdef double tlanes[TILE * 6 * LANES]
    cdef int64_t t, b0, nb, k
    cdef int c
    cdef double *L
    for k in range(TILE * 3 * LANES):
        lanes[k] = 0.0
    if tid != NULL:
        for k in range(TILE * 6 * LANES):
            tlanes[k] = 0.0
    b0 = 0
    while b0 < n:
        nb = min(BLOCK, n - b0)
        for t in range(t0, t1):
            L = &lanes[(t - t0) * 3 * LANES]
            if want_pot:
                slod_pp_pot(sx + b0, sy + b0, sz + b0, sm + b0, se2 + b0, sidx + b0,
                            tself[t], nb, tx[t], ty[t], tz[t], te2[t], L)
            else:
                slod_pp_acc(sx + b0, sy + b0, sz + b0, sm + b0, se2 + b0, nb,
                            tx[t], ty[t], tz[t], te2[t], L)
                if tid != NULL:
                    slod_pp_tid(sx + b0, sy + b0, sz + b0, sm + b0, se2 + b0, sidx + b0,
                                tself[t], nb, tx[t], ty[t], tz[t], te2[t],
                                &tlanes[(t - t0) * 6 * LANES])
        b0 += nb
    for t in range(t0, t1):
        L = &lanes[(t - t0) * 3 * LANES]
        if want_pot:
            out[t] = G * slod_lanesum(L)
        else:
            out[3 * t] = G * slod_lanesum(L)
            out[3 * t + 1] = G * slod_lanesum(L + LANES)
            out[3 * t + 2] = G * slod_lanesum(L + 2 * LANES)
            if tid != NULL:
                L = &tlanes[(t - t0) * 6 * LANES]
                for c in range(6):
                    tid[6 * t + c] = G * slod_lanesum(L + c * LANES)


def direct(const double[::1] sx, const double[::1] sy, const double[::1] sz,
           const double[::1] sm, const double[::1] se2,
           const double[::1] tx, const double[::1] ty, const double[::1] tz,
           const double[::1] te2, const int64_t[::1] tself,
           bint want_pot, double G, int nthreads, bint want_tidal=False):
    """Direct summation of every source on every target.

    ``tself[t]`` is the source index of target ``t`` itself (skipped in the
    potential and the tidal tensor), or -1 for a target that is not a source.
    Returns an array of shape (m, 3) (acceleration) or (m,) (potential),
    already times ``G``; with ``want_tidal`` (accelerations only) a pair
    ``(acc, tidal)``, tidal of shape (m, 6): xx, yy, zz, xy, xz, yz.
    """
    cdef int64_t n = sx.shape[0], m = tx.shape[0], ntiles, it, t0, t1
    want_tidal = want_tidal and not want_pot
    out_arr = _alloc_out(m, want_pot)
    tid_arr = np.zeros((m, 6)) if want_tidal else None
    if m == 0 or n == 0:
        return (out_arr, tid_arr) if want_tidal else out_arr
    cdef double[::1] out = out_arr.reshape(-1)
    cdef double[::1] tidv
    cdef double *tid = NULL
    if want_tidal:
        tidv = tid_arr.reshape(-1)
        tid = &tidv[0]
    sidx_arr = np.arange(n, dtype=np.int64)
    cdef const int64_t[::1] sidx = sidx_arr
    ntiles = (m + TILE - 1) // TILE
    with nogil:
        slod_get_simd()
        for it in prange(ntiles, num_threads=nthreads, schedule='dynamic'):
            t0 = it * TILE
            t1 = min(t0 + TILE, m)
            _direct_tile(&sx[0], &sy[0], &sz[0], &sm[0], &se2[0], &sidx[0], n,
                         &tx[0], &ty[0], &tz[0], &te2[0], &tself[0], t0, t1,
                         want_pot, G, &out[0], tid)
    return (out_arr, tid_arr) if want_tidal else out_arr


# --------------------------------------------------------------------------
# Morton keys and the tree
# --------------------------------------------------------------------------

def morton_keys(const double[::1] x, const double[::1] y, const double[::1] z,
                double lo0, double lo1, double lo2, double scale, int nthreads):
    """63-bit Morton keys: each axis quantized to ``floor((x - lo) * scale)``, 21 bits.

    Out-of-range coordinates are clipped into the box, so any point (also a
    target outside the sources' box) gets a valid key.
    """
    cdef int64_t n = x.shape[0], i
    keys_arr = np.empty(n, dtype=np.uint64)
    cdef uint64_t[::1] keys = keys_arr
    cdef double top = <double>((1 << MAXLEVEL) - 1)
    cdef double qx, qy, qz
    for i in prange(n, nogil=True, num_threads=nthreads, schedule='static'):
        qx = min(max((x[i] - lo0) * scale, 0.0), top)
        qy = min(max((y[i] - lo1) * scale, 0.0), top)
        qz = min(max((z[i] - lo2) * scale, 0.0), top)
        keys[i] = (slod_spread3(<uint64_t>qx) << 2) | (slod_spread3(<uint64_t>qy) << 1) \
            | slod_spread3(<uint64_t>qz)
    return keys_arr


cdef class Tree:
    """A Barnes-Hut octree over bodies already in Morton order (see the module notes).

    Attributes are NumPy arrays, so the tree can be inspected and its
    invariants tested from Python.
    """
    cdef public object x, y, z, m, e2, start, end, next, leaf
    cdef public object mass, com, lo, hi, size, delta, bmax, e2max, quad
    cdef public int64_t n_nodes, leaf_size, depth

    # build state
    cdef const uint64_t[::1] _keys
    cdef int64_t[::1] _start, _end, _next
    cdef unsigned char[::1] _leaf
    cdef int64_t _count

    def __init__(self, x, y, z, m, e2, keys, int64_t leaf_size):
        cdef int64_t n = len(x)
        self.x, self.y, self.z, self.m, self.e2 = x, y, z, m, e2
        self.leaf_size = leaf_size
        cap = max(2 * n, 1)
        self.start = np.zeros(cap, dtype=np.int64)
        self.end = np.zeros(cap, dtype=np.int64)
        self.next = np.zeros(cap, dtype=np.int64)
        self.leaf = np.zeros(cap, dtype=np.uint8)
        self._keys = keys
        self._start = self.start
        self._end = self.end
        self._next = self.next
        self._leaf = self.leaf
        self._count = 0
        self.depth = 0
        if n > 0:
            with nogil:
                self._build(0, n, 0)
        self.n_nodes = self._count
        for name in ("start", "end", "next", "leaf"):
            setattr(self, name, getattr(self, name)[:self.n_nodes].copy())
        self._start = self.start
        self._end = self.end
        self._next = self.next
        self._leaf = self.leaf
        self._moments()

    cdef void _build(self, int64_t lo, int64_t hi, int64_t level) noexcept nogil:
        cdef int64_t node = self._count, a, b, mid, digit, c
        cdef uint64_t diff, d0
        cdef int shift
        self._count += 1
        self._start[node] = lo
        self._end[node] = hi
        if level > self.depth:
            self.depth = level
        diff = self._keys[lo] ^ self._keys[hi - 1]
        if hi - lo <= self.leaf_size or diff == 0:
            self._leaf[node] = 1
            self._next[node] = self._count
            return
        # the highest 3-bit digit where the keys differ; the sorted keys share
        # every digit above it, so children are the runs of equal digit there
        shift = ((63 - slod_clz64(diff)) // 3) * 3
        a = lo
        while a < hi:
            digit = (self._keys[a] >> shift) & 7
            # first index in [a, hi) whose digit exceeds this one (binary search)
            b = a + 1
            c = hi
            while b < c:
                mid = (b + c) // 2
                d0 = (self._keys[mid] >> shift) & 7
                if <int64_t>d0 > digit:
                    c = mid
                else:
                    b = mid + 1
            self._build(a, b, level + 1)
            a = b
        self._next[node] = self._count

    def _moments(self):
        cdef int64_t nn = self.n_nodes, k, i, c
        self.mass = np.zeros(nn)
        self.com = np.zeros((nn, 3))
        self.lo = np.zeros((nn, 3))
        self.hi = np.zeros((nn, 3))
        self.size = np.zeros(nn)
        self.delta = np.zeros(nn)
        self.bmax = np.zeros(nn)
        self.e2max = np.zeros(nn)
        self.quad = np.zeros((6, nn))   # Q_xx, Q_yy, Q_zz, Q_xy, Q_xz, Q_yz
        cdef double[::1] M = self.mass, size = self.size, delta = self.delta
        cdef double[::1] bmax = self.bmax
        cdef double[::1] e2max = self.e2max
        cdef double[:, ::1] com = self.com, lo = self.lo, hi = self.hi, Q = self.quad
        cdef const double[::1] x = self.x, y = self.y, z = self.z, m = self.m, e2 = self.e2
        cdef double S[6]
        cdef double mt, cx, cy, cz, ux, uy, uz, tr, mc, b, corner
        cdef int j
        with nogil:
            # reverse preorder: every child is done before its parent
            for k in range(nn - 1, -1, -1):
                for j in range(6):
                    S[j] = 0.0
                if self._leaf[k]:
                    mt = 0.0
                    cx = 0.0
                    cy = 0.0
                    cz = 0.0
                    i = self._start[k]
                    lo[k, 0] = x[i]
                    lo[k, 1] = y[i]
                    lo[k, 2] = z[i]
                    hi[k, 0] = x[i]
                    hi[k, 1] = y[i]
                    hi[k, 2] = z[i]
                    e2max[k] = 0.0
                    for i in range(self._start[k], self._end[k]):
                        mt = mt + m[i]
                        cx = cx + m[i] * x[i]
                        cy = cy + m[i] * y[i]
                        cz = cz + m[i] * z[i]
                        lo[k, 0] = min(lo[k, 0], x[i])
                        lo[k, 1] = min(lo[k, 1], y[i])
                        lo[k, 2] = min(lo[k, 2], z[i])
                        hi[k, 0] = max(hi[k, 0], x[i])
                        hi[k, 1] = max(hi[k, 1], y[i])
                        hi[k, 2] = max(hi[k, 2], z[i])
                        e2max[k] = max(e2max[k], e2[i])
                    cx = _clamp(cx / mt, lo[k, 0], hi[k, 0])
                    cy = _clamp(cy / mt, lo[k, 1], hi[k, 1])
                    cz = _clamp(cz / mt, lo[k, 2], hi[k, 2])
                    for i in range(self._start[k], self._end[k]):
                        ux = x[i] - cx
                        uy = y[i] - cy
                        uz = z[i] - cz
                        S[0] += m[i] * ux * ux
                        S[1] += m[i] * uy * uy
                        S[2] += m[i] * uz * uz
                        S[3] += m[i] * ux * uy
                        S[4] += m[i] * ux * uz
                        S[5] += m[i] * uy * uz
                else:
                    mt = 0.0
                    cx = 0.0
                    cy = 0.0
                    cz = 0.0
                    c = k + 1
                    lo[k, 0] = lo[c, 0]
                    lo[k, 1] = lo[c, 1]
                    lo[k, 2] = lo[c, 2]
                    hi[k, 0] = hi[c, 0]
                    hi[k, 1] = hi[c, 1]
                    hi[k, 2] = hi[c, 2]
                    e2max[k] = 0.0
                    while c < self._next[k]:
                        mt = mt + M[c]
                        cx = cx + M[c] * com[c, 0]
                        cy = cy + M[c] * com[c, 1]
                        cz = cz + M[c] * com[c, 2]
                        for j in range(3):
                            lo[k, j] = min(lo[k, j], lo[c, j])
                            hi[k, j] = max(hi[k, j], hi[c, j])
                        e2max[k] = max(e2max[k], e2max[c])
                        c = self._next[c]
                    cx = _clamp(cx / mt, lo[k, 0], hi[k, 0])
                    cy = _clamp(cy / mt, lo[k, 1], hi[k, 1])
                    cz = _clamp(cz / mt, lo[k, 2], hi[k, 2])
                    # parallel-axis theorem: second moments of the children about this com
                    c = k + 1
                    while c < self._next[k]:
                        mc = M[c]
                        ux = com[c, 0] - cx
                        uy = com[c, 1] - cy
                        uz = com[c, 2] - cz
                        S[0] += _raw(Q, c, 0) + mc * ux * ux
                        S[1] += _raw(Q, c, 1) + mc * uy * uy
                        S[2] += _raw(Q, c, 2) + mc * uz * uz
                        S[3] += _raw(Q, c, 3) + mc * ux * uy
                        S[4] += _raw(Q, c, 4) + mc * ux * uz
                        S[5] += _raw(Q, c, 5) + mc * uy * uz
                        c = self._next[c]
                M[k] = mt
                com[k, 0] = cx
                com[k, 1] = cy
                com[k, 2] = cz
                size[k] = max(hi[k, 0] - lo[k, 0], max(hi[k, 1] - lo[k, 1], hi[k, 2] - lo[k, 2]))
                ux = cx - 0.5 * (lo[k, 0] + hi[k, 0])
                uy = cy - 0.5 * (lo[k, 1] + hi[k, 1])
                uz = cz - 0.5 * (lo[k, 2] + hi[k, 2])
                delta[k] = sqrt(ux * ux + uy * uy + uz * uz)
                # b_max (Salmon & Warren 1994): the largest distance from the com
                # to a body; exact in a leaf, above that the smaller of the
                # children's bound and the farthest corner of the tight box
                ux = max(cx - lo[k, 0], hi[k, 0] - cx)
                uy = max(cy - lo[k, 1], hi[k, 1] - cy)
                uz = max(cz - lo[k, 2], hi[k, 2] - cz)
                corner = sqrt(ux * ux + uy * uy + uz * uz)
                b = 0.0
                if self._leaf[k]:
                    for i in range(self._start[k], self._end[k]):
                        ux = x[i] - cx
                        uy = y[i] - cy
                        uz = z[i] - cz
                        b = max(b, ux * ux + uy * uy + uz * uz)
                    b = sqrt(b)
                else:
                    c = k + 1
                    while c < self._next[k]:
                        ux = com[c, 0] - cx
                        uy = com[c, 1] - cy
                        uz = com[c, 2] - cz
                        b = max(b, sqrt(ux * ux + uy * uy + uz * uz) + bmax[c])
                        c = self._next[c]
                bmax[k] = min(b, corner)
                # keep the raw second moments for the parent, in the quad slots
                # for now; converted to traceless Q after the whole sweep
                for j in range(6):
                    Q[j, k] = S[j]
            # raw S -> traceless Q = 3 S - tr(S) I
            for k in range(nn):
                tr = Q[0, k] + Q[1, k] + Q[2, k]
                Q[0, k] = 3.0 * Q[0, k] - tr
                Q[1, k] = 3.0 * Q[1, k] - tr
                Q[2, k] = 3.0 * Q[2, k] - tr
                Q[3, k] = 3.0 * Q[3, k]
                Q[4, k] = 3.0 * Q[4, k]
                Q[5, k] = 3.0 * Q[5, k]


cdef inline double _clamp(double v, double lo, double hi) noexcept nogil:
    # the centre of mass of bodies lies in their box; rounding may put it a hair outside
    return min(max(v, lo), hi)


cdef inline double _raw(double[:, ::1] Q, int64_t c, int j) noexcept nogil:
    # during the sweep the quad slots hold raw second moments
    return Q[j, c]


# --------------------------------------------------------------------------
# Tree walk
# --------------------------------------------------------------------------

ctypedef struct Work:
    # particle interaction list (near leaves), structure of arrays
    double *px
    double *py
    double *pz
    double *pm
    double *pe
    int64_t *pidx
    int64_t pn, pcap
    # cell interaction list: centre of mass, mass, softening, quadrupole (6 rows)
    double *cx
    double *cy
    double *cz
    double *cm
    double *ce
    double *cq
    int64_t cn, ccap
    int err


cdef int _grow_p(Work *w, int64_t need) noexcept nogil:
    cdef int64_t cap = w.pcap
    if need <= cap:
        return 0
    while cap < need:
        cap = 2 * cap + 256
    w.px = <double*>realloc(w.px, cap * sizeof(double))
    w.py = <double*>realloc(w.py, cap * sizeof(double))
    w.pz = <double*>realloc(w.pz, cap * sizeof(double))
    w.pm = <double*>realloc(w.pm, cap * sizeof(double))
    w.pe = <double*>realloc(w.pe, cap * sizeof(double))
    w.pidx = <int64_t*>realloc(w.pidx, cap * sizeof(int64_t))
    if not (w.px and w.py and w.pz and w.pm and w.pe and w.pidx):
        w.err = 1
        return -1
    w.pcap = cap
    return 0


cdef int _grow_c(Work *w, int64_t need) noexcept nogil:
    cdef int64_t cap = w.ccap, j, old = w.ccap
    cdef double *nq
    if need <= cap:
        return 0
    while cap < need:
        cap = 2 * cap + 256
    w.cx = <double*>realloc(w.cx, cap * sizeof(double))
    w.cy = <double*>realloc(w.cy, cap * sizeof(double))
    w.cz = <double*>realloc(w.cz, cap * sizeof(double))
    w.cm = <double*>realloc(w.cm, cap * sizeof(double))
    w.ce = <double*>realloc(w.ce, cap * sizeof(double))
    nq = <double*>malloc(6 * cap * sizeof(double))
    if not (w.cx and w.cy and w.cz and w.cm and w.ce and nq):
        w.err = 1
        return -1
    if w.cq != NULL:
        for j in range(6):
            memcpy_d(nq + j * cap, w.cq + j * old, w.cn)
        free(w.cq)
    w.cq = nq
    w.ccap = cap
    return 0


cdef inline void memcpy_d(double *dst, const double *src, int64_t n) noexcept nogil:
    cdef int64_t i
    for i in range(n):
        dst[i] = src[i]


cdef void _free_work(Work *w) noexcept nogil:
    free(w.px)
    free(w.py)
    free(w.pz)
    free(w.pm)
    free(w.pe)
    free(w.pidx)
    free(w.cx)
    free(w.cy)
    free(w.cz)
    free(w.cm)
    free(w.ce)
    free(w.cq)


cdef inline double _gap(double v, double lo, double hi) noexcept nogil:
    # distance from v to the interval [lo, hi] (0 inside)
    if v < lo:
        return lo - v
    if v > hi:
        return v - hi
    return 0.0


cdef void _walk_group(Work *w, int64_t g0, int64_t g1,
                      const double *tx, const double *ty, const double *tz,
                      const double *te2, const int64_t *tself,
                      int64_t nn, const int64_t *nstart, const int64_t *nend,
                      const int64_t *nnext, const unsigned char *nleaf,
                      const double *wn, const double *nquad,
                      const double *sx, const double *sy, const double *sz,
                      const double *sm, const double *se2,
                      bint check_overlap, bint quad, bint want_pot, double G,
                      double *out, double *tid) noexcept nogil:
    """Targets [g0, g1) share one walk: build their interaction lists, then sum.

    ``wn`` holds one record of WN doubles per node: centre of mass (3), the
    squared opening radius (:func:`opening_radius`), box lo (3), box hi
    (3), mass, largest squared softening. ``tid`` (NULL unless asked, and
    only with accelerations) receives six tidal components per target from
    the same interaction lists.
    """
    cdef double glo0, glo1, glo2, ghi0, ghi1, ghi2, gx, gy, gz, r2
    cdef const double *nd
    cdef bint accept
    cdef int64_t t, k, i, a, b, cnt, c
    cdef double lanes[3 * LANES]
    cdef double tlanes[6 * LANES]
    cdef double *cq
    cdef int j
    glo0 = tx[g0]
    ghi0 = tx[g0]
    glo1 = ty[g0]
    ghi1 = ty[g0]
    glo2 = tz[g0]
    ghi2 = tz[g0]
    for t in range(g0 + 1, g1):
        glo0 = min(glo0, tx[t])
        ghi0 = max(ghi0, tx[t])
        glo1 = min(glo1, ty[t])
        ghi1 = max(ghi1, ty[t])
        glo2 = min(glo2, tz[t])
        ghi2 = max(ghi2, tz[t])
    w.pn = 0
    w.cn = 0
    k = 0
    while k < nn:
        # accepted when the distance from the node's centre of mass to the
        # group's box exceeds the node's opening radius (opening_radius);
        # above theta = 1 a node whose box meets the group's box (one that
        # may contain a target) is always opened. For theta <= 1 acceptance
        # already implies r > b_max: no body of the node is in the group's box.
        nd = wn + WN * k
        gx = _gap(nd[0], glo0, ghi0)
        gy = _gap(nd[1], glo1, ghi1)
        gz = _gap(nd[2], glo2, ghi2)
        r2 = gx * gx + gy * gy + gz * gz
        accept = r2 > nd[3]
        if accept and check_overlap:
            accept = not (nd[4] <= ghi0 and nd[7] >= glo0 and nd[5] <= ghi1
                          and nd[8] >= glo1 and nd[6] <= ghi2 and nd[9] >= glo2)
        if accept:
            if _grow_c(w, w.cn + 1):
                return
            c = w.cn
            w.cx[c] = nd[0]
            w.cy[c] = nd[1]
            w.cz[c] = nd[2]
            w.cm[c] = nd[10]
            w.ce[c] = nd[11]
            if quad:
                for j in range(6):
                    w.cq[j * w.ccap + c] = nquad[j * nn + k]
            w.cn = c + 1
            k = nnext[k]
        elif nleaf[k]:
            a = nstart[k]
            b = nend[k]
            cnt = b - a
            if _grow_p(w, w.pn + cnt):
                return
            for i in range(cnt):
                w.px[w.pn + i] = sx[a + i]
                w.py[w.pn + i] = sy[a + i]
                w.pz[w.pn + i] = sz[a + i]
                w.pm[w.pn + i] = sm[a + i]
                w.pe[w.pn + i] = se2[a + i]
                w.pidx[w.pn + i] = a + i
            w.pn += cnt
            k = nnext[k]
        else:
            k = k + 1
    cq = w.cq
    for t in range(g0, g1):
        for j in range(3 * LANES):
            lanes[j] = 0.0
        if want_pot:
            # cells never contain a target, so no self term to skip there
            slod_pp_pot(w.px, w.py, w.pz, w.pm, w.pe, w.pidx, tself[t], w.pn,
                        tx[t], ty[t], tz[t], te2[t], lanes)
            _cell_pot_mono(w, tx[t], ty[t], tz[t], te2[t], lanes)
            if quad:
                slod_cq_pot(w.cx, w.cy, w.cz, w.ce, cq, w.cn, w.ccap,
                            tx[t], ty[t], tz[t], te2[t], lanes)
            out[t] = G * slod_lanesum(lanes)
        else:
            slod_pp_acc(w.px, w.py, w.pz, w.pm, w.pe, w.pn,
                        tx[t], ty[t], tz[t], te2[t], lanes)
            if quad:
                slod_cq_acc(w.cx, w.cy, w.cz, w.cm, w.ce, cq, w.cn, w.ccap,
                            tx[t], ty[t], tz[t], te2[t], lanes)
            else:
                slod_pp_acc(w.cx, w.cy, w.cz, w.cm, w.ce, w.cn,
                            tx[t], ty[t], tz[t], te2[t], lanes)
            out[3 * t] = G * slod_lanesum(lanes)
            out[3 * t + 1] = G * slod_lanesum(lanes + LANES)
            out[3 * t + 2] = G * slod_lanesum(lanes + 2 * LANES)
            if tid != NULL:
                for j in range(6 * LANES):
                    tlanes[j] = 0.0
                slod_pp_tid(w.px, w.py, w.pz, w.pm, w.pe, w.pidx, tself[t], w.pn,
                            tx[t], ty[t], tz[t], te2[t], tlanes)
                if quad:
                    slod_cq_tid(w.cx, w.cy, w.cz, w.cm, w.ce, cq, w.cn, w.ccap,
                                tx[t], ty[t], tz[t], te2[t], tlanes)
                else:
                    slod_pp_tid(w.cx, w.cy, w.cz, w.cm, w.ce, NULL, -1, w.cn,
                                tx[t], ty[t], tz[t], te2[t], tlanes)
                for j in range(6):
                    tid[6 * t + j] = G * slod_lanesum(tlanes + j * LANES)


cdef void _cell_pot_mono(Work *w, double xi, double yi, double zi, double e2i,
                         double *lanes) noexcept nogil:
    """Monopole potential of the cell list (cells never hold the target)."""
    cdef int64_t c, j
    cdef double dx, dy, dz, r2
    for c in range(w.cn):
        j = c & (LANES - 1)
        dx = w.cx[c] - xi
        dy = w.cy[c] - yi
        dz = w.cz[c] - zi
        r2 = dx * dx + dy * dy + dz * dz + max(w.ce[c], e2i)
        if r2 > 0.0:
            lanes[j] -= w.cm[c] / sqrt(r2)


def opening_radius(Tree tree, double theta, bint quad, bint robust=True):
    """Distance from a node's centre of mass beyond which it is used as a multipole.

    Three bounds, the largest wins (all per node, vectorised over the nodes):

    * ``size / theta + delta`` (Barnes 1994): the tight box's size, plus the
      offset of the centre of mass from the box centre;
    * ``b_max / theta`` (Salmon & Warren 1994): ``b_max`` bounds the distance
      from the centre of mass to any of the node's bodies, so a node whose
      mass sits in one corner (a dense clump) is never accepted closer than
      its farthest body allows;
    * monopole only: ``3 sqrt(|Q|_F / M) / theta + delta``. The leading error
      of a monopole is the node's quadrupole field, at most ``3.5 |Q| / r^4``
      against its monopole ``M / r^2``, so this keeps that ratio below
      ``0.39 theta^2`` for every node. A cube of even density has ``Q ~ 0``
      and is unaffected; a flat or elongated node (a thin disk, a filament,
      two clumps) is opened until its quadrupole no longer matters.

    Acceptance at distance ``r`` (from the targets' box) needs ``r > rcrit``;
    for theta <= 1 that implies ``r > b_max``, so an accepted node never
    contains a target. ``robust=False`` gives the first bound alone (the
    criterion before issue 14, kept for benchmarks).
    """
    if not robust:
        return tree.size / theta + tree.delta
    rcrit = np.maximum(tree.size / theta + tree.delta, tree.bmax / theta)
    if not quad:
        Q = tree.quad
        qnorm = np.sqrt(Q[0] ** 2 + Q[1] ** 2 + Q[2] ** 2
                        + 2.0 * (Q[3] ** 2 + Q[4] ** 2 + Q[5] ** 2))
        lq = 3.0 * np.sqrt(qnorm / np.maximum(tree.mass, np.finfo(float).tiny))
        rcrit = np.maximum(rcrit, lq / theta + tree.delta)
    return rcrit


def tree_eval(Tree tree, const double[::1] tx, const double[::1] ty, const double[::1] tz,
              const double[::1] te2, const int64_t[::1] tself, double theta,
              bint quad, bint want_pot, int64_t group_size, double G, int nthreads,
              bint want_tidal=False, bint robust=True):
    """Barnes-Hut field of ``tree`` at the targets, in the targets' order.

    The targets should be in Morton order (consecutive runs of
    ``group_size`` share one walk, so they should be close together).
    ``tself[t]`` is target ``t``'s index in the tree's sorted bodies, or -1.
    Returns (m, 3) accelerations or (m,) potentials, times ``G``; with
    ``want_tidal`` (accelerations only) a pair ``(acc, tidal)``, tidal of
    shape (m, 6): xx, yy, zz, xy, xz, yz, from the same interaction lists.
    """
    cdef int64_t m = tx.shape[0], ngroups, gi, g0, g1
    want_tidal = want_tidal and not want_pot
    out_arr = _alloc_out(m, want_pot)
    tid_arr = np.zeros((m, 6)) if want_tidal else None
    if m == 0 or tree.n_nodes == 0:
        return (out_arr, tid_arr) if want_tidal else out_arr
    cdef double[::1] out = out_arr.reshape(-1)
    cdef double[::1] tidv
    cdef double *tid = NULL
    if want_tidal:
        tidv = tid_arr.reshape(-1)
        tid = &tidv[0]
    cdef const int64_t[::1] nstart = tree.start, nend = tree.end, nnext = tree.next
    cdef const unsigned char[::1] nleaf = tree.leaf
    cdef const double[:, ::1] nquad = tree.quad
    rcrit = opening_radius(tree, theta, quad, robust)
    wn_arr = np.column_stack([tree.com, rcrit * rcrit, tree.lo, tree.hi, tree.mass,
                              tree.e2max])
    cdef const double[:, ::1] wn = wn_arr
    cdef bint check_overlap = theta > 1.0
    cdef const double[::1] sx = tree.x, sy = tree.y, sz = tree.z, sm = tree.m, se2 = tree.e2
    cdef int64_t nn = tree.n_nodes
    cdef Work *w
    cdef int err = 0
    cdef int64_t npp = 0, ncell = 0
    ngroups = (m + group_size - 1) // group_size
    with nogil:
        slod_get_simd()
        with parallel(num_threads=nthreads):
            w = <Work*>malloc(sizeof(Work))
            if w != NULL:
                memset_work(w)
            for gi in prange(ngroups, schedule='dynamic', chunksize=4):
                if w == NULL or w.err:
                    err |= 1
                else:
                    g0 = gi * group_size
                    g1 = min(g0 + group_size, m)
                    _walk_group(w, g0, g1, &tx[0], &ty[0], &tz[0], &te2[0], &tself[0],
                                nn, &nstart[0], &nend[0], &nnext[0], &nleaf[0],
                                &wn[0, 0], &nquad[0, 0],
                                &sx[0], &sy[0], &sz[0], &sm[0], &se2[0],
                                check_overlap, quad, want_pot, G, &out[0], tid)
                    if w.err:
                        err |= 1
                    npp += w.pn * (g1 - g0)
                    ncell += w.cn * (g1 - g0)
            if w != NULL:
                _free_work(w)
                free(w)
    if err:
        raise MemoryError("out of memory building Barnes-Hut interaction lists")
    global last_interactions
    last_interactions = (npp, ncell)
    return (out_arr, tid_arr) if want_tidal else out_arr


#: (body-body, body-cell) interactions of the last :func:`tree_eval` call, summed over targets
last_interactions = (0, 0)


cdef void memset_work(Work *w) noexcept nogil:
    w.px = NULL
    w.py = NULL
    w.pz = NULL
    w.pm = NULL
    w.pe = NULL
    w.pidx = NULL
    w.pn = 0
    w.pcap = 0
    w.cx = NULL
    w.cy = NULL
    w.cz = NULL
    w.cm = NULL
    w.ce = NULL
    w.cq = NULL
    w.cn = 0
    w.ccap = 0
    w.err = 0
