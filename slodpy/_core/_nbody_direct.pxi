"""Room of ``_nbody.pyx``: direct summation (included, textually).

Holds ``_direct_tile`` (one tile of targets against one tile of sources, the
pair kernel of the module docstring, 8 lanes added in a fixed order) and
``direct`` (every target against every source, targets over threads).

Invariant: each target's sum is made by one thread in source order, so the
result does not depend on the thread count; a pair at softened distance 0
adds nothing.
"""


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
