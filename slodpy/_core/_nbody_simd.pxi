"""Room of ``_nbody.pyx``: the vector pair kernels in C (included, textually).

Holds the AVX-512 kernels (``*_v``, 8 doubles per register, 1/sqrt by the
14-bit estimate and two Newton steps) and the AVX2 + FMA kernels (``*_a``,
lanes 0-3 and 4-7 in two 256-bit registers, 1/sqrt as sqrt and divide).
``_nbody.pyx`` holds the portable kernels before this room and the run-time
dispatch after it.

Invariants: every kernel stripes source j of its list into lane j % 8, the
same lanes as the portable kernels; a pair at softened distance 0, the target
itself (the skip index of the potential and tidal kernels) and the lanes past
the end of a list add nothing, and 1/sqrt(0) never reaches a product. Both
agree with the portable kernels to about 1e-15 relative (FMA rounds once
where the portable kernels round twice).
"""

cdef extern from *:
    """
    #if SLOD_X86
    /* ---------- AVX-512 kernels ----------
       1/sqrt(r2) from the 14-bit estimate and two Newton steps (relative
       error ~1e-16, at the level of a correctly rounded sqrt and divide);
       r2 = +inf gives 0, as 1 / sqrt(inf) does (the Newton step alone would
       make inf * 0 = NaN there). The products keep the portable kernels'
       order (m / r^3 as ((m inv) inv) inv, and so on), so that a pair whose
       1/r^3 alone is outside the double range (r ~ 1e-150 or 1e150 with
       masses to match) gives what the portable kernels give. */
    __attribute__((target("avx512f")))
    static inline __m512d slod_rsqrt(__m512d r2) {
        const __m512d half = _mm512_set1_pd(0.5), th = _mm512_set1_pd(1.5);
        __m512d y = _mm512_rsqrt14_pd(r2);
        __m512d h = _mm512_mul_pd(half, r2);
        y = _mm512_mul_pd(y, _mm512_fnmadd_pd(_mm512_mul_pd(h, y), y, th));
        y = _mm512_mul_pd(y, _mm512_fnmadd_pd(_mm512_mul_pd(h, y), y, th));
        return _mm512_maskz_mov_pd(
            _mm512_cmp_pd_mask(r2, _mm512_set1_pd(INFINITY), _CMP_NEQ_OQ), y);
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
            /* masked at the root: 1/sqrt(0) = inf must not reach any product */
            __m512d inv = _mm512_maskz_mov_pd(ok, slod_rsqrt(r2));
            __m512d w = _mm512_mul_pd(_mm512_mul_pd(_mm512_mul_pd(
                            _mm512_maskz_loadu_pd(tail, m + j), inv), inv), inv);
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
            __m512d inv = _mm512_maskz_mov_pd(ok, slod_rsqrt(r2));
            __m512d i2 = _mm512_mul_pd(inv, inv);
            __m512d r5 = _mm512_mul_pd(_mm512_mul_pd(i2, i2), inv);
            __m512d f = _mm512_mul_pd(_mm512_mul_pd(_mm512_mul_pd(c25, A), r5), i2);
            /* the monopole m / r^3 joins the radial factor */
            __m512d w = _mm512_mul_pd(_mm512_mul_pd(_mm512_maskz_loadu_pd(tail, m + j), inv), i2);
            f = _mm512_add_pd(w, f);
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
            __m512d i3 = _mm512_mul_pd(_mm512_mul_pd(_mm512_maskz_loadu_pd(tail, m + j), inv), i2);
            __m512d i5 = _mm512_mul_pd(_mm512_mul_pd(three, i3), i2);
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
            __m512d c3 = _mm512_fmadd_pd(_mm512_mul_pd(_mm512_mul_pd(c175, A), i7), i2,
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

    /* ---------- AVX2 + FMA kernels ----------
       The AVX-512 kernels' sums, 8 sources at a time: lanes 0-3 and 4-7 of
       each component in two __m256d accumulators, with 1/sqrt(r2) as sqrt
       and divide (both correctly rounded, over the whole double range).
       Measured on AMD EPYC family 23 (Zen 1), pp_acc per pair: sqrt + divide
       in __m256d (2.6 ns) beat the integer-seed + 4 Newton steps (4.4 ns),
       the float-rsqrt seed + 2 steps (4.0 ns, and wrong outside float
       range) and half of each (3.5 ns); 128-bit registers took 3.3 ns; FMA
       made it 1.25x faster than separate multiplies and adds. A pair is skipped (r2 > 0
       false, the skip index, or a tail lane) by putting 1 in its r2 before
       the root and zeroing the root after: 1/sqrt(0) never reaches a
       product. Tails are read by _mm256_maskload_pd. */
    #define SLOD_A __attribute__((target("avx2,fma")))
    #define SLOD_AI __attribute__((target("avx2,fma"), always_inline)) static inline

    /* accumulators of lanes 0-3 or 4-7: named fields, so they stay in registers
       (an array of them, passed by pointer, was kept on the stack: 1.5x slower) */
    typedef struct { __m256d x, y, z; } slod_acc4;
    typedef struct { __m256d xx, yy, zz, xy, xz, yz; } slod_tid4;

    /* lanes [c * 8 + k]: component c, lanes 0-3 in the first struct, 4-7 in the second */
    SLOD_AI void slod_store_acc(double *lanes, const slod_acc4 *a0, const slod_acc4 *a1) {
        _mm256_storeu_pd(lanes, a0->x);
        _mm256_storeu_pd(lanes + 4, a1->x);
        _mm256_storeu_pd(lanes + 8, a0->y);
        _mm256_storeu_pd(lanes + 12, a1->y);
        _mm256_storeu_pd(lanes + 16, a0->z);
        _mm256_storeu_pd(lanes + 20, a1->z);
    }
    SLOD_AI void slod_load_tid4(const double *l, slod_tid4 *t) {
        t->xx = _mm256_loadu_pd(l);
        t->yy = _mm256_loadu_pd(l + 8);
        t->zz = _mm256_loadu_pd(l + 16);
        t->xy = _mm256_loadu_pd(l + 24);
        t->xz = _mm256_loadu_pd(l + 32);
        t->yz = _mm256_loadu_pd(l + 40);
    }
    SLOD_AI void slod_store_tid4(double *l, const slod_tid4 *t) {
        _mm256_storeu_pd(l, t->xx);
        _mm256_storeu_pd(l + 8, t->yy);
        _mm256_storeu_pd(l + 16, t->zz);
        _mm256_storeu_pd(l + 24, t->xy);
        _mm256_storeu_pd(l + 32, t->xz);
        _mm256_storeu_pd(l + 40, t->yz);
    }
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
        __m256d r2 = _mm256_fmadd_pd(*dx, *dx, _mm256_fmadd_pd(*dy, *dy,
                     _mm256_fmadd_pd(*dz, *dz, s)));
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
    #define FMA _mm256_fmadd_pd
    #define FMS _mm256_fmsub_pd

    SLOD_AI void pp_acc_4(const double *x, const double *y, const double *z,
                          const double *m, const double *e2, int64_t o, __m256i mk,
                          int full, __m256d X, __m256d Y, __m256d Z, __m256d E,
                          slod_acc4 *a) {
        __m256d dx, dy, dz, ok;
        __m256d r2 = slod_r2(x, y, z, e2, o, mk, full, X, Y, Z, E, &dx, &dy, &dz, &ok);
        __m256d inv = slod_divroot(_mm256_set1_pd(1.0), r2, ok);
        __m256d w = MUL(MUL(MUL(slod_ld(m + o, mk, full), inv), inv), inv);
        a->x = FMA(w, dx, a->x);
        a->y = FMA(w, dy, a->y);
        a->z = FMA(w, dz, a->z);
    }
    SLOD_A static void pp_acc_a(const double *x, const double *y, const double *z,
                                const double *m, const double *e2, int64_t n,
                                double xi, double yi, double zi, double e2i, double *lanes) {
        slod_acc4 a0 = {_mm256_loadu_pd(lanes), _mm256_loadu_pd(lanes + 8),
                        _mm256_loadu_pd(lanes + 16)};
        slod_acc4 a1 = {_mm256_loadu_pd(lanes + 4), _mm256_loadu_pd(lanes + 12),
                        _mm256_loadu_pd(lanes + 20)};
        const __m256d X = _mm256_set1_pd(xi), Y = _mm256_set1_pd(yi),
                      Z = _mm256_set1_pd(zi), E = _mm256_set1_pd(e2i);
        const __m256i all = _mm256_set1_epi64x(-1);
        __m256i m0, m1;
        int64_t j = 0;
        for (; j + 8 <= n; j += 8) {
            pp_acc_4(x, y, z, m, e2, j, all, 1, X, Y, Z, E, &a0);
            pp_acc_4(x, y, z, m, e2, j + 4, all, 1, X, Y, Z, E, &a1);
        }
        if (j < n) {
            slod_tail(n - j, &m0, &m1);
            pp_acc_4(x, y, z, m, e2, j, m0, 0, X, Y, Z, E, &a0);
            pp_acc_4(x, y, z, m, e2, j + 4, m1, 0, X, Y, Z, E, &a1);
        }
        slod_store_acc(lanes, &a0, &a1);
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
        Q->qx = FMA(Q->xx, dx, FMA(Q->xy, dy, MUL(Q->xz, dz)));
        Q->qy = FMA(Q->xy, dx, FMA(Q->yy, dy, MUL(Q->yz, dz)));
        Q->qz = FMA(Q->xz, dx, FMA(Q->yz, dy, MUL(Q->zz, dz)));
        Q->A = FMA(dx, Q->qx, FMA(dy, Q->qy, MUL(dz, Q->qz)));
    }
    SLOD_AI void cq_acc_4(const double *x, const double *y, const double *z,
                          const double *m, const double *e2, const double *q, int64_t qs,
                          int64_t o, __m256i mk, int full,
                          __m256d X, __m256d Y, __m256d Z, __m256d E, slod_acc4 *a) {
        __m256d dx, dy, dz, ok;
        slod_quad4 Q;
        __m256d r2 = slod_r2(x, y, z, e2, o, mk, full, X, Y, Z, E, &dx, &dy, &dz, &ok);
        slod_q4(q, qs, o, mk, full, dx, dy, dz, &Q);
        __m256d inv = slod_divroot(_mm256_set1_pd(1.0), r2, ok);
        __m256d i2 = MUL(inv, inv);
        __m256d r5 = MUL(MUL(i2, i2), inv);
        __m256d f = FMA(MUL(slod_ld(m + o, mk, full), inv), i2,
                        MUL(MUL(_mm256_set1_pd(2.5), Q.A), MUL(r5, i2)));
        a->x = ADD(a->x, FMS(f, dx, MUL(Q.qx, r5)));
        a->y = ADD(a->y, FMS(f, dy, MUL(Q.qy, r5)));
        a->z = ADD(a->z, FMS(f, dz, MUL(Q.qz, r5)));
    }
    SLOD_A static void cq_acc_a(const double *x, const double *y, const double *z,
                                const double *m, const double *e2, const double *q,
                                int64_t n, int64_t qs,
                                double xi, double yi, double zi, double e2i, double *lanes) {
        slod_acc4 a0 = {_mm256_loadu_pd(lanes), _mm256_loadu_pd(lanes + 8),
                        _mm256_loadu_pd(lanes + 16)};
        slod_acc4 a1 = {_mm256_loadu_pd(lanes + 4), _mm256_loadu_pd(lanes + 12),
                        _mm256_loadu_pd(lanes + 20)};
        const __m256d X = _mm256_set1_pd(xi), Y = _mm256_set1_pd(yi),
                      Z = _mm256_set1_pd(zi), E = _mm256_set1_pd(e2i);
        const __m256i all = _mm256_set1_epi64x(-1);
        __m256i m0, m1;
        int64_t j = 0;
        for (; j + 8 <= n; j += 8) {
            cq_acc_4(x, y, z, m, e2, q, qs, j, all, 1, X, Y, Z, E, &a0);
            cq_acc_4(x, y, z, m, e2, q, qs, j + 4, all, 1, X, Y, Z, E, &a1);
        }
        if (j < n) {
            slod_tail(n - j, &m0, &m1);
            cq_acc_4(x, y, z, m, e2, q, qs, j, m0, 0, X, Y, Z, E, &a0);
            cq_acc_4(x, y, z, m, e2, q, qs, j + 4, m1, 0, X, Y, Z, E, &a1);
        }
        slod_store_acc(lanes, &a0, &a1);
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

    SLOD_AI void pp_tid_4(const double *x, const double *y, const double *z,
                          const double *m, const double *e2, const int64_t *idx,
                          int64_t o, __m256i mk, int full, __m256i S,
                          __m256d X, __m256d Y, __m256d Z, __m256d E, slod_tid4 *t) {
        __m256d dx, dy, dz, ok;
        __m256d r2 = slod_r2(x, y, z, e2, o, mk, full, X, Y, Z, E, &dx, &dy, &dz, &ok);
        if (idx != NULL) ok = slod_skip(ok, idx, o, mk, full, S);
        __m256d inv = slod_divroot(_mm256_set1_pd(1.0), r2, ok);
        __m256d i2 = MUL(inv, inv);
        __m256d i3 = MUL(MUL(slod_ld(m + o, mk, full), inv), i2);
        __m256d i5 = MUL(MUL(_mm256_set1_pd(3.0), i3), i2);
        __m256d ux = MUL(i5, dx), uy = MUL(i5, dy);
        t->xx = ADD(t->xx, FMS(ux, dx, i3));
        t->yy = ADD(t->yy, FMS(uy, dy, i3));
        t->zz = ADD(t->zz, FMS(MUL(i5, dz), dz, i3));
        t->xy = FMA(ux, dy, t->xy);
        t->xz = FMA(ux, dz, t->xz);
        t->yz = FMA(uy, dz, t->yz);
    }
    SLOD_A static void pp_tid_a(const double *x, const double *y, const double *z,
                                const double *m, const double *e2, const int64_t *idx,
                                int64_t skip, int64_t n,
                                double xi, double yi, double zi, double e2i, double *lanes) {
        slod_tid4 t0, t1;
        slod_load_tid4(lanes, &t0);
        slod_load_tid4(lanes + 4, &t1);
        const __m256d X = _mm256_set1_pd(xi), Y = _mm256_set1_pd(yi),
                      Z = _mm256_set1_pd(zi), E = _mm256_set1_pd(e2i);
        const __m256i all = _mm256_set1_epi64x(-1), S = _mm256_set1_epi64x(skip);
        __m256i m0, m1;
        int64_t j = 0;
        for (; j + 8 <= n; j += 8) {
            pp_tid_4(x, y, z, m, e2, idx, j, all, 1, S, X, Y, Z, E, &t0);
            pp_tid_4(x, y, z, m, e2, idx, j + 4, all, 1, S, X, Y, Z, E, &t1);
        }
        if (j < n) {
            slod_tail(n - j, &m0, &m1);
            pp_tid_4(x, y, z, m, e2, idx, j, m0, 0, S, X, Y, Z, E, &t0);
            pp_tid_4(x, y, z, m, e2, idx, j + 4, m1, 0, S, X, Y, Z, E, &t1);
        }
        slod_store_tid4(lanes, &t0);
        slod_store_tid4(lanes + 4, &t1);
    }

    SLOD_AI void cq_tid_4(const double *x, const double *y, const double *z,
                          const double *m, const double *e2, const double *q, int64_t qs,
                          int64_t o, __m256i mk, int full,
                          __m256d X, __m256d Y, __m256d Z, __m256d E, slod_tid4 *t) {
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
        __m256d c3 = FMA(MUL(_mm256_set1_pd(17.5), Q.A), MUL(i7, i2),
                         MUL(MUL(_mm256_set1_pd(3.0), mj), i5));
        __m256d ci = FMA(MUL(_mm256_set1_pd(2.5), Q.A), i7, MUL(mj, i3));
        __m256d c5 = MUL(_mm256_set1_pd(5.0), i7);
        __m256d c5x = MUL(c5, Q.qx), c5y = MUL(c5, Q.qy), c5z = MUL(c5, Q.qz);
        __m256d cx = MUL(c3, dx), cy = MUL(c3, dy);
        /* diagonal: c3 d_a^2 - ci + Q_aa i5 - 2 c5 q_a d_a */
        t->xx = ADD(t->xx, FMA(Q.xx, i5, FMS(cx, dx, FMA(ADD(c5x, c5x), dx, ci))));
        t->yy = ADD(t->yy, FMA(Q.yy, i5, FMS(cy, dy, FMA(ADD(c5y, c5y), dy, ci))));
        t->zz = ADD(t->zz, FMA(Q.zz, i5, FMS(MUL(c3, dz), dz,
                                             FMA(ADD(c5z, c5z), dz, ci))));
        /* off-diagonal: c3 d_a d_b + Q_ab i5 - c5 (q_a d_b + d_a q_b) */
        t->xy = ADD(t->xy, FMA(Q.xy, i5, FMS(cx, dy, FMA(c5x, dy, MUL(c5y, dx)))));
        t->xz = ADD(t->xz, FMA(Q.xz, i5, FMS(cx, dz, FMA(c5x, dz, MUL(c5z, dx)))));
        t->yz = ADD(t->yz, FMA(Q.yz, i5, FMS(cy, dz, FMA(c5y, dz, MUL(c5z, dy)))));
    }
    SLOD_A static void cq_tid_a(const double *x, const double *y, const double *z,
                                const double *m, const double *e2, const double *q,
                                int64_t n, int64_t qs,
                                double xi, double yi, double zi, double e2i, double *lanes) {
        slod_tid4 t0, t1;
        slod_load_tid4(lanes, &t0);
        slod_load_tid4(lanes + 4, &t1);
        const __m256d X = _mm256_set1_pd(xi), Y = _mm256_set1_pd(yi),
                      Z = _mm256_set1_pd(zi), E = _mm256_set1_pd(e2i);
        const __m256i all = _mm256_set1_epi64x(-1);
        __m256i m0, m1;
        int64_t j = 0;
        for (; j + 8 <= n; j += 8) {
            cq_tid_4(x, y, z, m, e2, q, qs, j, all, 1, X, Y, Z, E, &t0);
            cq_tid_4(x, y, z, m, e2, q, qs, j + 4, all, 1, X, Y, Z, E, &t1);
        }
        if (j < n) {
            slod_tail(n - j, &m0, &m1);
            cq_tid_4(x, y, z, m, e2, q, qs, j, m0, 0, X, Y, Z, E, &t0);
            cq_tid_4(x, y, z, m, e2, q, qs, j + 4, m1, 0, X, Y, Z, E, &t1);
        }
        slod_store_tid4(lanes, &t0);
        slod_store_tid4(lanes + 4, &t1);
    }
    /* pf_acc_c in 256-bit float registers, for two targets in one pass over
       the list (it does not fit in L1: each source's eight floats are loaded
       once for both). 8 sources per step (both ranges of the list are padded
       to multiples of 8), lane k of each float sum is source j % 8 == k,
       flushed into the double lanes every SLOD_FLUSH sources of a range.
       1 / sqrt(r2) is the 12-bit estimate and one Newton step (relative
       error about 1e-7; the estimate's table differs between CPU vendors, so
       results agree across vendors to that, not bit for bit). On Zen 1 in a
       Plummer sphere of 1e5 at theta = 0.8, one thread, one target per pass:
       the pair cost 1.85 ns against 2.87 ns for pp_acc_a (perf); a correctly
       rounded float sqrt and divide made the whole evaluation 9 % slower than
       the estimate, and two targets per pass made it 5 % faster. Each
       target's sums do not depend on its partner. */
    typedef struct { __m256 h[3], l[3], e; } slod_ftgt;
    SLOD_AI void slod_ftgt_set(slod_ftgt *T, const float *t) {
        for (int c = 0; c < 3; c++) {
            T->h[c] = _mm256_set1_ps(t[c]);
            T->l[c] = _mm256_set1_ps(t[3 + c]);
        }
        T->e = _mm256_set1_ps(t[6]);
    }
    SLOD_AI __m256d slod_lo4(__m256 v) { return _mm256_cvtps_pd(_mm256_castps256_ps128(v)); }
    SLOD_AI __m256d slod_hi4(__m256 v) { return _mm256_cvtps_pd(_mm256_extractf128_ps(v, 1)); }
    /* one step of 8 pairs for one target, from their separation d, softening
       s and source mass m; `check` (a constant at each call): the range may
       hold r2 = 0 (the target itself) and pairs out of float's safe range
       (bodies); unchecked ranges (cells) have neither */
    SLOD_AI void slod_fsum(__m256 dx, __m256 dy, __m256 dz, __m256 s, __m256 m, int check,
                           __m256 *fx, __m256 *fy, __m256 *fz, __m256 *bad) {
        const __m256 one = _mm256_set1_ps(1.0f);
        __m256 r2 = _mm256_fmadd_ps(dx, dx, _mm256_fmadd_ps(dy, dy, _mm256_fmadd_ps(dz, dz, s)));
        __m256 ok = one;
        if (check) {
            ok = _mm256_cmp_ps(r2, _mm256_setzero_ps(), _CMP_GT_OQ);
            *bad = _mm256_or_ps(*bad, _mm256_and_ps(ok, _mm256_or_ps(
                       _mm256_cmp_ps(r2, _mm256_set1_ps(SLOD_F_LO), _CMP_LT_OQ),
                       _mm256_cmp_ps(r2, _mm256_set1_ps(SLOD_F_HI), _CMP_GT_OQ))));
            r2 = _mm256_blendv_ps(one, r2, ok);
        }
        __m256 y0 = _mm256_rsqrt_ps(r2);
        __m256 inv = _mm256_mul_ps(y0, _mm256_fnmadd_ps(
                     _mm256_mul_ps(_mm256_set1_ps(0.5f), r2), _mm256_mul_ps(y0, y0),
                     _mm256_set1_ps(1.5f)));
        if (check) inv = _mm256_and_ps(ok, inv);
        __m256 w = _mm256_mul_ps(_mm256_mul_ps(_mm256_mul_ps(m, inv), inv), inv);
        *fx = _mm256_fmadd_ps(w, dx, *fx);
        *fy = _mm256_fmadd_ps(w, dy, *fy);
        *fz = _mm256_fmadd_ps(w, dz, *fz);
    }
    /* the hi + lo range: d = (h_j - H) + (l_j - L_t) */
    SLOD_AI void slod_fpair(const slod_ftgt *T, const __m256 *S, int check,
                            __m256 *fx, __m256 *fy, __m256 *fz, __m256 *bad) {
        __m256 dx = _mm256_add_ps(_mm256_sub_ps(S[0], T->h[0]), _mm256_sub_ps(S[3], T->l[0]));
        __m256 dy = _mm256_add_ps(_mm256_sub_ps(S[1], T->h[1]), _mm256_sub_ps(S[4], T->l[1]));
        __m256 dz = _mm256_add_ps(_mm256_sub_ps(S[2], T->h[2]), _mm256_sub_ps(S[5], T->l[2]));
        slod_fsum(dx, dy, dz, _mm256_max_ps(S[7], T->e), S[6], check, fx, fy, fz, bad);
    }
    SLOD_AI void slod_fflush(double *lanes, __m256 fx, __m256 fy, __m256 fz) {
        _mm256_storeu_pd(lanes, _mm256_add_pd(_mm256_loadu_pd(lanes), slod_lo4(fx)));
        _mm256_storeu_pd(lanes + 4, _mm256_add_pd(_mm256_loadu_pd(lanes + 4), slod_hi4(fx)));
        _mm256_storeu_pd(lanes + 8, _mm256_add_pd(_mm256_loadu_pd(lanes + 8), slod_lo4(fy)));
        _mm256_storeu_pd(lanes + 12, _mm256_add_pd(_mm256_loadu_pd(lanes + 12), slod_hi4(fy)));
        _mm256_storeu_pd(lanes + 16, _mm256_add_pd(_mm256_loadu_pd(lanes + 16), slod_lo4(fz)));
        _mm256_storeu_pd(lanes + 20, _mm256_add_pd(_mm256_loadu_pd(lanes + 20), slod_hi4(fz)));
    }
    SLOD_AI void slod_frange(const float *f, int64_t fs, int64_t a, int64_t b, int check,
                             const slod_ftgt *T0, const slod_ftgt *T1,
                             double *lanes0, double *lanes1, __m256 *bad0, __m256 *bad1) {
        for (int64_t j0 = a; j0 < b; j0 += SLOD_FLUSH) {
            int64_t j1 = j0 + SLOD_FLUSH < b ? j0 + SLOD_FLUSH : b;
            __m256 ax = _mm256_setzero_ps(), ay = ax, az = ax, bx = ax, by = ax, bz = ax;
            for (int64_t j = j0; j < j1; j += 8) {
                __m256 S[8];
                for (int r = 0; r < 8; r++) S[r] = _mm256_loadu_ps(f + r * fs + j);
                slod_fpair(T0, S, check, &ax, &ay, &az, bad0);
                slod_fpair(T1, S, check, &bx, &by, &bz, bad1);
            }
            slod_fflush(lanes0, ax, ay, az);
            slod_fflush(lanes1, bx, by, bz);
        }
    }
    /* the plain range (pf_plain_c): 5 rows, d = x_j - X */
    SLOD_AI void slod_ppair(const __m256 *T, const __m256 *S, int check,
                            __m256 *fx, __m256 *fy, __m256 *fz, __m256 *bad) {
        slod_fsum(_mm256_sub_ps(S[0], T[0]), _mm256_sub_ps(S[1], T[1]), _mm256_sub_ps(S[2], T[2]),
                  _mm256_max_ps(S[4], T[3]), S[3], check, fx, fy, fz, bad);
    }
    SLOD_AI void slod_prange(const float *g, int64_t gs, int64_t n, int check,
                             const __m256 *P0, const __m256 *P1,
                             double *lanes0, double *lanes1, __m256 *bad0, __m256 *bad1) {
        for (int64_t j0 = 0; j0 < n; j0 += SLOD_FLUSH) {
            int64_t j1 = j0 + SLOD_FLUSH < n ? j0 + SLOD_FLUSH : n;
            __m256 ax = _mm256_setzero_ps(), ay = ax, az = ax, bx = ax, by = ax, bz = ax;
            for (int64_t j = j0; j < j1; j += 8) {
                __m256 S[5];
                for (int r = 0; r < 5; r++) S[r] = _mm256_loadu_ps(g + r * gs + j);
                slod_ppair(P0, S, check, &ax, &ay, &az, bad0);
                slod_ppair(P1, S, check, &bx, &by, &bz, bad1);
            }
            slod_fflush(lanes0, ax, ay, az);
            slod_fflush(lanes1, bx, by, bz);
        }
    }
    SLOD_A static int pf_acc2_a(const float *f, int64_t fs, int64_t nchk, int64_t n,
                                const float *g, int64_t gs, int64_t ng, int gcheck,
                                const float *t0, const float *t1,
                                const float *p0, const float *p1,
                                double *lanes0, double *lanes1) {
        slod_ftgt T0, T1;
        slod_ftgt_set(&T0, t0);
        slod_ftgt_set(&T1, t1);
        __m256 bad0 = _mm256_setzero_ps(), bad1 = bad0;
        slod_frange(f, fs, 0, nchk, 1, &T0, &T1, lanes0, lanes1, &bad0, &bad1);
        slod_frange(f, fs, nchk, n, 0, &T0, &T1, lanes0, lanes1, &bad0, &bad1);
        __m256 P0[4], P1[4];
        for (int c = 0; c < 4; c++) {
            P0[c] = _mm256_set1_ps(p0[c]);
            P1[c] = _mm256_set1_ps(p1[c]);
        }
        if (gcheck)
            slod_prange(g, gs, ng, 1, P0, P1, lanes0, lanes1, &bad0, &bad1);
        else
            slod_prange(g, gs, ng, 0, P0, P1, lanes0, lanes1, &bad0, &bad1);
        return (_mm256_movemask_ps(bad0) != 0) | ((_mm256_movemask_ps(bad1) != 0) << 1);
    }

    #undef MUL
    #undef ADD
    #undef SUB
    #undef FMA
    #undef FMS
    #endif
    """
