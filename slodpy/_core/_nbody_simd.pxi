"""Room of ``_nbody.pyx``: the vector pair kernels in C (included, textually).

Holds the AVX-512 kernels (``*_v``, 8 doubles per register, 1/sqrt by the
14-bit estimate and two Newton steps) and the AVX2 kernels (``*_a``, lanes
0-3 and 4-7 in two 256-bit registers, the portable kernels' arithmetic
operation for operation). ``_nbody.pyx`` holds the portable kernels before this
room and the run-time dispatch after it.

Invariants: every kernel stripes source j of its list into lane j % 8, the
same lanes as the portable kernels; a pair at softened distance 0, the target
itself (the skip index of the potential and tidal kernels) and the lanes past
the end of a list add nothing, and 1/sqrt(0) never reaches a product. The
AVX2 kernels give the portable kernels' results bit for bit; the AVX-512 ones
agree with them to about 1e-15 relative.
"""

cdef extern from *:
    """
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

    /* ---------- AVX2 kernels ----------
       The portable kernels' arithmetic, 8 sources at a time: lanes 0-3 and
       4-7 of each component in two __m256d accumulators, every operation in
       the portable kernel's order, with 1/sqrt(r2) as sqrt and divide (both
       correctly rounded), and no FMA: so the results are bit for bit the
       portable kernels' (a skipped pair adds +0 instead of nothing). Measured
       on AMD EPYC family 23 (Zen 1): sqrt + divide in __m256d beat the
       integer-seed and the float-rsqrt-seed Newton iterations (the divider
       runs beside the multipliers, which the iterations load), 256-bit beat
       128-bit, and FMA gained nothing (the divider bounds the loop). A pair
       is skipped (r2 > 0 false, the skip index, or a tail lane) by putting
       1 in its r2 before the root and zeroing the root after: 1/sqrt(0)
       never reaches a product. Tails are read by _mm256_maskload_pd. */
    #define SLOD_A __attribute__((target("avx2")))
    #define SLOD_AI __attribute__((target("avx2"), always_inline)) static inline

    typedef struct { __m256d x, y, z, e2; } slod_src4;

    /* The `full` flag is a constant at every call: full blocks use plain loads. */
    SLOD_AI __m256d slod_ld(const double *p, __m256i mk, int full) {
        return full ? _mm256_loadu_pd(p) : _mm256_maskload_pd(p, mk);
    }
    SLOD_AI __m256i slod_ldi(const int64_t *p, __m256i mk, int full) {
        return full ? _mm256_loadu_si256((const __m256i *)p)
                    : _mm256_maskload_epi64((const long long *)p, mk);
    }
    /* tail masks of lanes 0-3 and 4-7 for the last rem (< 8) sources */
    SLOD_AI void slod_tail(int64_t rem, __m256i *m0, __m256i *m1) {
        const __m256i r = _mm256_set1_epi64x(rem);
        *m0 = _mm256_cmpgt_epi64(r, _mm256_setr_epi64x(0, 1, 2, 3));
        *m1 = _mm256_cmpgt_epi64(r, _mm256_setr_epi64x(4, 5, 6, 7));
    }
    /* dx, dy, dz and r2 = dx^2 + dy^2 + dz^2 + max(e2_j, e2_i), in that order;
       ok: the pair counts (r2 > 0 and a real source) */
    SLOD_AI __m256d slod_r2(const double *x, const double *y, const double *z,
                            const double *e2, int64_t o, __m256i mk, int full,
                            __m256d X, __m256d Y, __m256d Z, __m256d E,
                            __m256d *dx, __m256d *dy, __m256d *dz, __m256d *ok) {
        *dx = _mm256_sub_pd(slod_ld(x + o, mk, full), X);
        *dy = _mm256_sub_pd(slod_ld(y + o, mk, full), Y);
        *dz = _mm256_sub_pd(slod_ld(z + o, mk, full), Z);
        __m256d s = _mm256_max_pd(slod_ld(e2 + o, mk, full), E);
        __m256d r2 = _mm256_add_pd(_mm256_add_pd(_mm256_add_pd(
            _mm256_mul_pd(*dx, *dx), _mm256_mul_pd(*dy, *dy)), _mm256_mul_pd(*dz, *dz)), s);
        *ok = _mm256_cmp_pd(r2, _mm256_setzero_pd(), _CMP_GT_OQ);
        if (!full) *ok = _mm256_and_pd(*ok, _mm256_castsi256_pd(mk));
        return r2;
    }
    /* num / sqrt(r2) where ok, 0 elsewhere (the root never sees r2 = 0) */
    SLOD_AI __m256d slod_divroot(__m256d num, __m256d r2, __m256d ok) {
        __m256d safe = _mm256_blendv_pd(_mm256_set1_pd(1.0), r2, ok);
        return _mm256_and_pd(ok, _mm256_div_pd(num, _mm256_sqrt_pd(safe)));
    }
    SLOD_AI __m256d slod_skip(__m256d ok, const int64_t *idx, int64_t o, __m256i mk,
                              int full, __m256i S) {
        __m256i eq = _mm256_cmpeq_epi64(slod_ldi(idx + o, mk, full), S);
        return _mm256_andnot_pd(_mm256_castsi256_pd(eq), ok);
    }
    #define MUL _mm256_mul_pd
    #define ADD _mm256_add_pd
    #define SUB _mm256_sub_pd

    SLOD_AI void pp_acc_4(const double *x, const double *y, const double *z,
                          const double *m, const double *e2, int64_t o, __m256i mk,
                          int full, __m256d X, __m256d Y, __m256d Z, __m256d E,
                          __m256d *ax, __m256d *ay, __m256d *az) {
        __m256d dx, dy, dz, ok;
        __m256d r2 = slod_r2(x, y, z, e2, o, mk, full, X, Y, Z, E, &dx, &dy, &dz, &ok);
        __m256d inv = slod_divroot(_mm256_set1_pd(1.0), r2, ok);
        __m256d w = MUL(MUL(MUL(slod_ld(m + o, mk, full), inv), inv), inv);
        *ax = ADD(*ax, MUL(w, dx));
        *ay = ADD(*ay, MUL(w, dy));
        *az = ADD(*az, MUL(w, dz));
    }
    SLOD_A static void pp_acc_a(const double *x, const double *y, const double *z,
                                const double *m, const double *e2, int64_t n,
                                double xi, double yi, double zi, double e2i, double *lanes) {
        __m256d a[6];
        for (int c = 0; c < 6; c++) a[c] = _mm256_loadu_pd(lanes + 4 * c);
        const __m256d X = _mm256_set1_pd(xi), Y = _mm256_set1_pd(yi),
                      Z = _mm256_set1_pd(zi), E = _mm256_set1_pd(e2i);
        const __m256i all = _mm256_set1_epi64x(-1);
        __m256i m0, m1;
        int64_t j = 0;
        for (; j + 8 <= n; j += 8) {
            pp_acc_4(x, y, z, m, e2, j, all, 1, X, Y, Z, E, &a[0], &a[2], &a[4]);
            pp_acc_4(x, y, z, m, e2, j + 4, all, 1, X, Y, Z, E, &a[1], &a[3], &a[5]);
        }
        if (j < n) {
            slod_tail(n - j, &m0, &m1);
            pp_acc_4(x, y, z, m, e2, j, m0, 0, X, Y, Z, E, &a[0], &a[2], &a[4]);
            pp_acc_4(x, y, z, m, e2, j + 4, m1, 0, X, Y, Z, E, &a[1], &a[3], &a[5]);
        }
        for (int c = 0; c < 6; c++) _mm256_storeu_pd(lanes + 4 * c, a[c]);
    }

    SLOD_AI void pp_pot_4(const double *x, const double *y, const double *z,
                          const double *m, const double *e2, const int64_t *idx,
                          int64_t o, __m256i mk, int full, __m256i S,
                          __m256d X, __m256d Y, __m256d Z, __m256d E, __m256d *p) {
        __m256d dx, dy, dz, ok;
        __m256d r2 = slod_r2(x, y, z, e2, o, mk, full, X, Y, Z, E, &dx, &dy, &dz, &ok);
        ok = slod_skip(ok, idx, o, mk, full, S);
        *p = SUB(*p, slod_divroot(slod_ld(m + o, mk, full), r2, ok));
    }
    SLOD_A static void pp_pot_a(const double *x, const double *y, const double *z,
                                const double *m, const double *e2, const int64_t *idx,
                                int64_t skip, int64_t n,
                                double xi, double yi, double zi, double e2i, double *lanes) {
        __m256d p0 = _mm256_loadu_pd(lanes), p1 = _mm256_loadu_pd(lanes + 4);
        const __m256d X = _mm256_set1_pd(xi), Y = _mm256_set1_pd(yi),
                      Z = _mm256_set1_pd(zi), E = _mm256_set1_pd(e2i);
        const __m256i all = _mm256_set1_epi64x(-1), S = _mm256_set1_epi64x(skip);
        __m256i m0, m1;
        int64_t j = 0;
        for (; j + 8 <= n; j += 8) {
            pp_pot_4(x, y, z, m, e2, idx, j, all, 1, S, X, Y, Z, E, &p0);
            pp_pot_4(x, y, z, m, e2, idx, j + 4, all, 1, S, X, Y, Z, E, &p1);
        }
        if (j < n) {
            slod_tail(n - j, &m0, &m1);
            pp_pot_4(x, y, z, m, e2, idx, j, m0, 0, S, X, Y, Z, E, &p0);
            pp_pot_4(x, y, z, m, e2, idx, j + 4, m1, 0, S, X, Y, Z, E, &p1);
        }
        _mm256_storeu_pd(lanes, p0);
        _mm256_storeu_pd(lanes + 4, p1);
    }

    /* q = Q d and A = d.q of a cell's quadrupole (rows xx yy zz xy xz yz, stride qs) */
    typedef struct { __m256d xx, yy, zz, xy, xz, yz, qx, qy, qz, A; } slod_quad4;
    SLOD_AI void slod_q4(const double *q, int64_t qs, int64_t o, __m256i mk, int full,
                         __m256d dx, __m256d dy, __m256d dz, slod_quad4 *Q) {
        Q->xx = slod_ld(q + o, mk, full);
        Q->yy = slod_ld(q + qs + o, mk, full);
        Q->zz = slod_ld(q + 2 * qs + o, mk, full);
        Q->xy = slod_ld(q + 3 * qs + o, mk, full);
        Q->xz = slod_ld(q + 4 * qs + o, mk, full);
        Q->yz = slod_ld(q + 5 * qs + o, mk, full);
        Q->qx = ADD(ADD(MUL(Q->xx, dx), MUL(Q->xy, dy)), MUL(Q->xz, dz));
        Q->qy = ADD(ADD(MUL(Q->xy, dx), MUL(Q->yy, dy)), MUL(Q->yz, dz));
        Q->qz = ADD(ADD(MUL(Q->xz, dx), MUL(Q->yz, dy)), MUL(Q->zz, dz));
        Q->A = ADD(ADD(MUL(dx, Q->qx), MUL(dy, Q->qy)), MUL(dz, Q->qz));
    }
    SLOD_AI void cq_acc_4(const double *x, const double *y, const double *z,
                          const double *m, const double *e2, const double *q, int64_t qs,
                          int64_t o, __m256i mk, int full,
                          __m256d X, __m256d Y, __m256d Z, __m256d E,
                          __m256d *ax, __m256d *ay, __m256d *az) {
        __m256d dx, dy, dz, ok;
        slod_quad4 Q;
        __m256d r2 = slod_r2(x, y, z, e2, o, mk, full, X, Y, Z, E, &dx, &dy, &dz, &ok);
        slod_q4(q, qs, o, mk, full, dx, dy, dz, &Q);
        __m256d inv = slod_divroot(_mm256_set1_pd(1.0), r2, ok);
        __m256d i2 = MUL(inv, inv);
        __m256d r5 = MUL(MUL(i2, i2), inv);
        __m256d f = ADD(MUL(MUL(slod_ld(m + o, mk, full), inv), i2),
                        MUL(MUL(MUL(_mm256_set1_pd(2.5), Q.A), r5), i2));
        *ax = ADD(*ax, SUB(MUL(f, dx), MUL(Q.qx, r5)));
        *ay = ADD(*ay, SUB(MUL(f, dy), MUL(Q.qy, r5)));
        *az = ADD(*az, SUB(MUL(f, dz), MUL(Q.qz, r5)));
    }
    SLOD_A static void cq_acc_a(const double *x, const double *y, const double *z,
                                const double *m, const double *e2, const double *q,
                                int64_t n, int64_t qs,
                                double xi, double yi, double zi, double e2i, double *lanes) {
        __m256d a[6];
        for (int c = 0; c < 6; c++) a[c] = _mm256_loadu_pd(lanes + 4 * c);
        const __m256d X = _mm256_set1_pd(xi), Y = _mm256_set1_pd(yi),
                      Z = _mm256_set1_pd(zi), E = _mm256_set1_pd(e2i);
        const __m256i all = _mm256_set1_epi64x(-1);
        __m256i m0, m1;
        int64_t j = 0;
        for (; j + 8 <= n; j += 8) {
            cq_acc_4(x, y, z, m, e2, q, qs, j, all, 1, X, Y, Z, E, &a[0], &a[2], &a[4]);
            cq_acc_4(x, y, z, m, e2, q, qs, j + 4, all, 1, X, Y, Z, E, &a[1], &a[3], &a[5]);
        }
        if (j < n) {
            slod_tail(n - j, &m0, &m1);
            cq_acc_4(x, y, z, m, e2, q, qs, j, m0, 0, X, Y, Z, E, &a[0], &a[2], &a[4]);
            cq_acc_4(x, y, z, m, e2, q, qs, j + 4, m1, 0, X, Y, Z, E, &a[1], &a[3], &a[5]);
        }
        for (int c = 0; c < 6; c++) _mm256_storeu_pd(lanes + 4 * c, a[c]);
    }

    SLOD_AI void cq_pot_4(const double *x, const double *y, const double *z,
                          const double *e2, const double *q, int64_t qs,
                          int64_t o, __m256i mk, int full,
                          __m256d X, __m256d Y, __m256d Z, __m256d E, __m256d *p) {
        __m256d dx, dy, dz, ok;
        slod_quad4 Q;
        __m256d r2 = slod_r2(x, y, z, e2, o, mk, full, X, Y, Z, E, &dx, &dy, &dz, &ok);
        slod_q4(q, qs, o, mk, full, dx, dy, dz, &Q);
        __m256d inv = slod_divroot(_mm256_set1_pd(1.0), r2, ok);
        __m256d i2 = MUL(inv, inv);
        *p = SUB(*p, MUL(MUL(MUL(MUL(_mm256_set1_pd(0.5), Q.A), i2), i2), inv));
    }
    SLOD_A static void cq_pot_a(const double *x, const double *y, const double *z,
                                const double *e2, const double *q, int64_t n, int64_t qs,
                                double xi, double yi, double zi, double e2i, double *lanes) {
        __m256d p0 = _mm256_loadu_pd(lanes), p1 = _mm256_loadu_pd(lanes + 4);
        const __m256d X = _mm256_set1_pd(xi), Y = _mm256_set1_pd(yi),
                      Z = _mm256_set1_pd(zi), E = _mm256_set1_pd(e2i);
        const __m256i all = _mm256_set1_epi64x(-1);
        __m256i m0, m1;
        int64_t j = 0;
        for (; j + 8 <= n; j += 8) {
            cq_pot_4(x, y, z, e2, q, qs, j, all, 1, X, Y, Z, E, &p0);
            cq_pot_4(x, y, z, e2, q, qs, j + 4, all, 1, X, Y, Z, E, &p1);
        }
        if (j < n) {
            slod_tail(n - j, &m0, &m1);
            cq_pot_4(x, y, z, e2, q, qs, j, m0, 0, X, Y, Z, E, &p0);
            cq_pot_4(x, y, z, e2, q, qs, j + 4, m1, 0, X, Y, Z, E, &p1);
        }
        _mm256_storeu_pd(lanes, p0);
        _mm256_storeu_pd(lanes + 4, p1);
    }

    /* tidal: t[0..5] are xx yy zz xy xz yz of lanes 0-3 (h = 0) or 4-7 (h = 1) */
    SLOD_AI void pp_tid_4(const double *x, const double *y, const double *z,
                          const double *m, const double *e2, const int64_t *idx,
                          int64_t o, __m256i mk, int full, __m256i S,
                          __m256d X, __m256d Y, __m256d Z, __m256d E, __m256d *t) {
        __m256d dx, dy, dz, ok;
        __m256d r2 = slod_r2(x, y, z, e2, o, mk, full, X, Y, Z, E, &dx, &dy, &dz, &ok);
        if (idx != NULL) ok = slod_skip(ok, idx, o, mk, full, S);
        __m256d inv = slod_divroot(_mm256_set1_pd(1.0), r2, ok);
        __m256d i2 = MUL(inv, inv);
        __m256d i3 = MUL(MUL(slod_ld(m + o, mk, full), inv), i2);
        __m256d i5 = MUL(MUL(_mm256_set1_pd(3.0), i3), i2);
        __m256d ux = MUL(i5, dx), uy = MUL(i5, dy);
        t[0] = ADD(t[0], SUB(MUL(ux, dx), i3));
        t[2] = ADD(t[2], SUB(MUL(uy, dy), i3));
        t[4] = ADD(t[4], SUB(MUL(MUL(i5, dz), dz), i3));
        t[6] = ADD(t[6], MUL(ux, dy));
        t[8] = ADD(t[8], MUL(ux, dz));
        t[10] = ADD(t[10], MUL(uy, dz));
    }
    SLOD_A static void pp_tid_a(const double *x, const double *y, const double *z,
                                const double *m, const double *e2, const int64_t *idx,
                                int64_t skip, int64_t n,
                                double xi, double yi, double zi, double e2i, double *lanes) {
        __m256d t[12];   /* component c, half h at t[2 c + h] */
        for (int c = 0; c < 12; c++) t[c] = _mm256_loadu_pd(lanes + 4 * c);
        const __m256d X = _mm256_set1_pd(xi), Y = _mm256_set1_pd(yi),
                      Z = _mm256_set1_pd(zi), E = _mm256_set1_pd(e2i);
        const __m256i all = _mm256_set1_epi64x(-1), S = _mm256_set1_epi64x(skip);
        __m256i m0, m1;
        int64_t j = 0;
        for (; j + 8 <= n; j += 8) {
            pp_tid_4(x, y, z, m, e2, idx, j, all, 1, S, X, Y, Z, E, t);
            pp_tid_4(x, y, z, m, e2, idx, j + 4, all, 1, S, X, Y, Z, E, t + 1);
        }
        if (j < n) {
            slod_tail(n - j, &m0, &m1);
            pp_tid_4(x, y, z, m, e2, idx, j, m0, 0, S, X, Y, Z, E, t);
            pp_tid_4(x, y, z, m, e2, idx, j + 4, m1, 0, S, X, Y, Z, E, t + 1);
        }
        for (int c = 0; c < 12; c++) _mm256_storeu_pd(lanes + 4 * c, t[c]);
    }

    SLOD_AI void cq_tid_4(const double *x, const double *y, const double *z,
                          const double *m, const double *e2, const double *q, int64_t qs,
                          int64_t o, __m256i mk, int full,
                          __m256d X, __m256d Y, __m256d Z, __m256d E, __m256d *t) {
        __m256d dx, dy, dz, ok;
        slod_quad4 Q;
        __m256d r2 = slod_r2(x, y, z, e2, o, mk, full, X, Y, Z, E, &dx, &dy, &dz, &ok);
        slod_q4(q, qs, o, mk, full, dx, dy, dz, &Q);
        __m256d inv = slod_divroot(_mm256_set1_pd(1.0), r2, ok);
        __m256d mj = slod_ld(m + o, mk, full);
        __m256d i2 = MUL(inv, inv);
        __m256d i3 = MUL(inv, i2);
        __m256d i5 = MUL(i3, i2);
        __m256d i7 = MUL(i5, i2);
        __m256d c3 = ADD(MUL(MUL(_mm256_set1_pd(3.0), mj), i5),
                         MUL(MUL(MUL(_mm256_set1_pd(17.5), Q.A), i7), i2));
        __m256d ci = ADD(MUL(mj, i3), MUL(MUL(_mm256_set1_pd(2.5), Q.A), i7));
        __m256d c5 = MUL(_mm256_set1_pd(5.0), i7);
        __m256d c52 = MUL(_mm256_set1_pd(2.0), c5);
        __m256d cx = MUL(c3, dx), cy = MUL(c3, dy);
        /* diagonal: c3 d_a^2 - ci + Q_aa i5 - 2 c5 q_a d_a */
        t[0] = ADD(t[0], SUB(ADD(SUB(MUL(cx, dx), ci), MUL(Q.xx, i5)),
                             MUL(MUL(c52, Q.qx), dx)));
        t[2] = ADD(t[2], SUB(ADD(SUB(MUL(cy, dy), ci), MUL(Q.yy, i5)),
                             MUL(MUL(c52, Q.qy), dy)));
        t[4] = ADD(t[4], SUB(ADD(SUB(MUL(MUL(c3, dz), dz), ci), MUL(Q.zz, i5)),
                             MUL(MUL(c52, Q.qz), dz)));
        /* off-diagonal: c3 d_a d_b + Q_ab i5 - c5 (q_a d_b + d_a q_b) */
        t[6] = ADD(t[6], SUB(ADD(MUL(cx, dy), MUL(Q.xy, i5)),
                             MUL(c5, ADD(MUL(Q.qx, dy), MUL(dx, Q.qy)))));
        t[8] = ADD(t[8], SUB(ADD(MUL(cx, dz), MUL(Q.xz, i5)),
                             MUL(c5, ADD(MUL(Q.qx, dz), MUL(dx, Q.qz)))));
        t[10] = ADD(t[10], SUB(ADD(MUL(cy, dz), MUL(Q.yz, i5)),
                               MUL(c5, ADD(MUL(Q.qy, dz), MUL(dy, Q.qz)))));
    }
    SLOD_A static void cq_tid_a(const double *x, const double *y, const double *z,
                                const double *m, const double *e2, const double *q,
                                int64_t n, int64_t qs,
                                double xi, double yi, double zi, double e2i, double *lanes) {
        __m256d t[12];   /* component c, half h at t[2 c + h] */
        for (int c = 0; c < 12; c++) t[c] = _mm256_loadu_pd(lanes + 4 * c);
        const __m256d X = _mm256_set1_pd(xi), Y = _mm256_set1_pd(yi),
                      Z = _mm256_set1_pd(zi), E = _mm256_set1_pd(e2i);
        const __m256i all = _mm256_set1_epi64x(-1);
        __m256i m0, m1;
        int64_t j = 0;
        for (; j + 8 <= n; j += 8) {
            cq_tid_4(x, y, z, m, e2, q, qs, j, all, 1, X, Y, Z, E, t);
            cq_tid_4(x, y, z, m, e2, q, qs, j + 4, all, 1, X, Y, Z, E, t + 1);
        }
        if (j < n) {
            slod_tail(n - j, &m0, &m1);
            cq_tid_4(x, y, z, m, e2, q, qs, j, m0, 0, X, Y, Z, E, t);
            cq_tid_4(x, y, z, m, e2, q, qs, j + 4, m1, 0, X, Y, Z, E, t + 1);
        }
        for (int c = 0; c < 12; c++) _mm256_storeu_pd(lanes + 4 * c, t[c]);
    }
    #undef MUL
    #undef ADD
    #undef SUB
    #endif
    """
