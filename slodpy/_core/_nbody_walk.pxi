"""Room of ``_nbody.pyx``: the tree walk (included, textually).

Holds the per-thread work buffers (``Work``, grown on demand), the group walk
(``_walk_group``: a group of targets opens or accepts each node by the
opening radius; accepted nodes as monopoles, with the quadrupole and the
tidal tensor when asked; near bodies summed directly), ``opening_radius``
(the robust criterion: the node's ``bmax`` and centre offset, Salmon &
Warren's b_max) and ``tree_eval`` (targets in groups over threads).

Invariants: each target is evaluated by one thread with its sources in a fixed
order (bit for bit on any thread count); a group whose work buffers cannot grow
is reported (MemoryError after the loop), never skipped silently.
"""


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
    # mixed precision: both lists in float (8 rows of fcap: x, y, z hi, x, y, z
    # lo, mass, squared softening; see pf_acc_c)
    float *f
    int64_t fcap
    # per target of the group: 1 if its mixed sum left float's safe range
    unsigned char *fbad
    int64_t fbcap
    # mixed precision: the walk's opened leaves and accepted cells (node ids),
    # from which the float lists are copied and the double ones built if needed
    int64_t *lid
    int64_t ln, lcap
    int64_t *cid
    int64_t cidn, cidcap
    # per accepted cell (mixed, monopole): 1 if it goes to the plain list
    unsigned char *cpl
    int64_t cplcap
    # mixed precision, plain list: far cells as single floats about the
    # group's box centre (5 rows of gcap: x, y, z, mass, squared softening)
    float *g
    int64_t gcap
    # the group's list lengths (bodies, cells), for the interaction counts
    int64_t npair, ncell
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


cdef int _grow_f(Work *w, int64_t need) noexcept nogil:
    # the rows move with the capacity, so nothing is kept across a growth
    cdef int64_t cap = w.fcap
    if need <= cap:
        return 0
    while cap < need:
        cap = 2 * cap + 256
    free(w.f)
    w.f = <float*>malloc(8 * cap * sizeof(float))
    if w.f == NULL:
        w.fcap = 0
        w.err = 1
        return -1
    w.fcap = cap
    return 0


cdef int _grow_g(Work *w, int64_t need) noexcept nogil:
    # the plain list (nothing kept across a growth)
    cdef int64_t cap = w.gcap
    if need <= cap:
        return 0
    while cap < need:
        cap = 2 * cap + 256
    free(w.g)
    w.g = <float*>malloc(5 * cap * sizeof(float))
    if w.g == NULL:
        w.gcap = 0
        w.err = 1
        return -1
    w.gcap = cap
    return 0


cdef int _grow_cpl(Work *w, int64_t need) noexcept nogil:
    # the plain flags (kept across a growth)
    cdef int64_t c = w.cplcap
    cdef unsigned char *nf
    if need <= c:
        return 0
    while c < need:
        c = 2 * c + 256
    nf = <unsigned char*>realloc(w.cpl, c * sizeof(unsigned char))
    if nf == NULL:
        w.err = 1
        return -1
    w.cpl = nf
    w.cplcap = c
    return 0


cdef int _grow_fbad(Work *w, int64_t need) noexcept nogil:
    if need <= w.fbcap:
        return 0
    free(w.fbad)
    w.fbad = <unsigned char*>malloc(need * sizeof(unsigned char))
    if w.fbad == NULL:
        w.fbcap = 0
        w.err = 1
        return -1
    w.fbcap = need
    return 0


cdef inline void _hilo(double s, float *hi, float *lo) noexcept nogil:
    # s as a float and the float nearest its remainder (slod_hilo: safe from
    # the compiler folding the round trip through float)
    slod_hilo(s, hi, lo)


cdef inline void _target_f(float *tf, double x, double y, double z, double e2,
                           const double *c, double invL) noexcept nogil:
    # a target of the float list: (x - c) / L as hi (0-2) + lo (3-5), e2 / L^2 (6)
    _hilo((x - c[0]) * invL, tf, tf + 3)
    _hilo((y - c[1]) * invL, tf + 1, tf + 4)
    _hilo((z - c[2]) * invL, tf + 2, tf + 5)
    tf[6] = <float>(e2 * invL * invL)


cdef void _ftable(float *f, int64_t stride, int64_t n, const double *x, const double *y,
                  const double *z, int64_t step, const double *m, const double *e2,
                  const double *c0, double invL, double invM, int nthreads) noexcept nogil:
    # the float rows of n sources (x[i * step], ...), eight floats at f +
    # stride * i (the walk copies a source's row from one cache line):
    # (x - c0) / L as hi (0-2) + lo (3-5), m / M (6), e2 / L^2 (7); see pf_acc_c
    cdef int64_t i
    cdef float *r
    for i in prange(n, num_threads=nthreads, schedule='static'):
        r = f + stride * i
        _hilo((x[i * step] - c0[0]) * invL, r, r + 3)
        _hilo((y[i * step] - c0[1]) * invL, r + 1, r + 4)
        _hilo((z[i * step] - c0[2]) * invL, r + 2, r + 5)
        r[6] = <float>(m[i] * invM)
        r[7] = <float>(e2[i] * invL * invL)


cdef inline void _put_cell(Work *w, int64_t c, const double *nd, int im,
                           const double *nquad, int64_t nn, int64_t k, bint quad) noexcept nogil:
    # entry c of the double cell list: node k, from its record nd: com at 0-2,
    # mass and largest softening at im, im + 1 (the walk's test record wt:
    # 4; the full record wn: 10)
    cdef int j
    w.cx[c] = nd[0]
    w.cy[c] = nd[1]
    w.cz[c] = nd[2]
    w.cm[c] = nd[im]
    w.ce[c] = nd[im + 1]
    if quad:
        for j in range(6):
            w.cq[j * w.ccap + c] = nquad[j * nn + k]


cdef inline int _put_leaf(Work *w, int64_t a, int64_t b, const double *sx, const double *sy,
                          const double *sz, const double *sm, const double *se2) noexcept nogil:
    # the bodies [a, b) appended to the double body list
    cdef int64_t i, cnt = b - a
    if _grow_p(w, w.pn + cnt):
        return -1
    for i in range(cnt):
        w.px[w.pn + i] = sx[a + i]
        w.py[w.pn + i] = sy[a + i]
        w.pz[w.pn + i] = sz[a + i]
        w.pm[w.pn + i] = sm[a + i]
        w.pe[w.pn + i] = se2[a + i]
        w.pidx[w.pn + i] = a + i
    w.pn += cnt
    return 0


cdef int _fill_cells(Work *w, const double *wn, const double *nquad, int64_t nn,
                     bint quad) noexcept nogil:
    # the double cell list from the walk's accepted ids
    cdef int64_t i
    if _grow_c(w, w.cidn):
        return -1
    for i in range(w.cidn):
        _put_cell(w, i, wn + WN * w.cid[i], 10, nquad, nn, w.cid[i], quad)
    w.cn = w.cidn
    return 0


cdef inline void _pad_f(Work *w, int64_t a, int64_t b) noexcept nogil:
    # entries [a, b) of the float list: no mass, unit softening (r2 >= 1: in range)
    cdef int64_t i
    cdef int j
    for i in range(a, b):
        for j in range(6):
            w.f[j * w.fcap + i] = 0.0
        w.f[6 * w.fcap + i] = 0.0
        w.f[7 * w.fcap + i] = 1.0


cdef int _grow_ids(int64_t **ids, int64_t *cap, int64_t need, Work *w) noexcept nogil:
    # an id list (kept across a growth)
    cdef int64_t c = cap[0]
    cdef int64_t *nid
    if need <= c:
        return 0
    while c < need:
        c = 2 * c + 256
    nid = <int64_t*>realloc(ids[0], c * sizeof(int64_t))
    if nid == NULL:
        w.err = 1
        return -1
    ids[0] = nid
    cap[0] = c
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
    free(w.f)
    free(w.fbad)
    free(w.lid)
    free(w.cid)
    free(w.cpl)
    free(w.g)


cdef inline double _gap(double v, double lo, double hi) noexcept nogil:
    # distance from v to the interval [lo, hi] (0 inside), without branches
    cdef double d = lo - v if lo - v > v - hi else v - hi
    return d if d > 0.0 else 0.0


cdef void _walk_group(Work *w, int64_t g0, int64_t g1,
                      const double *tx, const double *ty, const double *tz,
                      const double *te2, const int64_t *tself,
                      int64_t nn, const int64_t *nstart, const int64_t *nend,
                      const int64_t *nnext, const unsigned char *nleaf,
                      const double *wn, const double *nquad,
                      const double *sx, const double *sy, const double *sz,
                      const double *sm, const double *se2,
                      bint check_overlap, bint quad, bint want_pot, double G,
                      double *out, double *tid, bint mixed, double invL,
                      double invM, bint cells_free, const double *rbox,
                      const int64_t *orow, const double *c0, const float *fb,
                      const double *wt) noexcept nogil:
    """Targets [g0, g1) share one walk: build their interaction lists, then sum.

    ``wn`` holds one record of WN doubles per node: centre of mass (3), the
    squared opening radius (:func:`opening_radius`), box lo (3), box hi
    (3), mass, largest squared softening. ``wt`` (WT doubles a node, one
    cache line) is what the walk reads for every node it visits: centre of
    mass, squared opening radius, then mass and largest softening (double
    calls) or the node's float row (mixed calls: ``_ftable``). ``tid``
    (NULL unless asked, and only with accelerations) receives six tidal
    components per target from the same interaction lists.

    ``mixed`` (accelerations only) sums the monopole pairs in single
    precision (``pf_acc_c``: bodies and near cells, or the bodies alone with
    ``quad``, whose cells stay double), positions as hi + lo floats of
    ``(x - c0) / L`` (``c0`` the centre of the tree's box, ``L = 1 /
    invL`` its size: rows of the tables ``fb`` (bodies, 8 floats each) and
    ``wt``), masses in units of its mass ``1 / invM``. Cells at least the
    group box's diagonal away go to the plain list instead (``pf_plain_c``:
    single floats relative to the group box's centre, 5 rows). A target
    with a pair outside float's safe range is summed again in double, and
    so is a group whose box leaves ``rbox`` (lo 3, hi 3: the tree's box
    grown by half its size on every side, so every ``|x - c0| / L`` of the
    lists stays under 1). ``cells_free``: every target's and node's scaled
    softening and distance are in float's range, so the cells need no range
    check when the group's nearest accepted cell is far enough. ``orow``
    (NULL: the identity) maps a target to its row of ``out`` and ``tid``.
    """
    cdef double glo0, glo1, glo2, ghi0, ghi1, ghi2, gx, gy, gz, r2
    cdef const double *nd
    cdef bint accept
    cdef int64_t t, k, i, a, b, cnt, c, r
    cdef double lanes[3 * LANES]
    cdef double tlanes[6 * LANES]
    cdef double *cq
    cdef int j
    cdef int64_t nf = 0
    cdef float tf[14]
    cdef double flanes[6 * LANES]
    cdef double fscale = 0.0, cmin = INFINITY
    cdef int bad, anybad, gcheck = 0
    cdef int64_t nplain = 0, ng = 0
    cdef double gdiag2, gc0 = 0.0, gc1 = 0.0, gc2 = 0.0
    cdef float tp[8]
    cdef const float *fr
    cdef int64_t nchk = 0, nb = 0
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
    w.ln = 0
    w.cidn = 0
    gdiag2 = (ghi0 - glo0) ** 2 + (ghi1 - glo1) ** 2 + (ghi2 - glo2) ** 2
    # mixed precision: the group must lie inside the tree's box grown by half
    # its size (so that |x - c0| / L < 1 for every entry of its lists)
    if mixed and not (glo0 >= rbox[0] and glo1 >= rbox[1] and glo2 >= rbox[2]
                      and ghi0 <= rbox[3] and ghi1 <= rbox[4] and ghi2 <= rbox[5]):
        mixed = False
    k = 0
    while k < nn:
        # accepted when the distance from the node's centre of mass to the
        # group's box exceeds the node's opening radius (opening_radius);
        # above theta = 1 a node whose box meets the group's box (one that
        # may contain a target) is always opened. For theta <= 1 acceptance
        # already implies r > b_max: no body of the node is in the group's box.
        nd = wt + WT * k
        gx = _gap(nd[0], glo0, ghi0)
        gy = _gap(nd[1], glo1, ghi1)
        gz = _gap(nd[2], glo2, ghi2)
        r2 = gx * gx + gy * gy + gz * gz
        accept = r2 > nd[3]
        if accept and check_overlap:
            nd = wn + WN * k
            accept = not (nd[4] <= ghi0 and nd[7] >= glo0 and nd[5] <= ghi1
                          and nd[8] >= glo1 and nd[6] <= ghi2 and nd[9] >= glo2)
        if accept:
            cmin = min(cmin, r2)
            if mixed:
                # the node's id only: its float row is copied below; a cell
                # at least the group box's diagonal away goes to the plain list
                if _grow_ids(&w.cid, &w.cidcap, w.cidn + 1, w) or _grow_cpl(w, w.cidn + 1):
                    return
                w.cid[w.cidn] = k
                w.cpl[w.cidn] = (not quad) and r2 >= gdiag2
                nplain += w.cpl[w.cidn]
                w.cidn += 1
            else:
                if _grow_c(w, w.cn + 1):
                    return
                if fb == NULL:
                    _put_cell(w, w.cn, wt + WT * k, 4, nquad, nn, k, quad)
                else:
                    # a mixed call's group in double: wt holds floats at 4-7
                    _put_cell(w, w.cn, wn + WN * k, 10, nquad, nn, k, quad)
                w.cn += 1
            k = nnext[k]
        elif nleaf[k]:
            if mixed:
                if _grow_ids(&w.lid, &w.lcap, w.ln + 1, w):
                    return
                w.lid[w.ln] = k
                w.ln += 1
                nb += nend[k] - nstart[k]
            elif _put_leaf(w, nstart[k], nend[k], sx, sy, sz, sm, se2):
                return
            k = nnext[k]
        else:
            k = k + 1
    w.npair = nb if mixed else w.pn
    w.ncell = w.cidn if mixed else w.cn
    if mixed:  # tree_eval clears it for potentials
        # bodies [0, nchk), padded to a multiple of 8, then the near cells
        # (monopole only): rows of the float tables fb (bodies) and wt
        # (nodes), positions (x - c0) / L, c0 the centre of the tree's box
        nchk = ((nb + 7) // 8) * 8
        nf = nchk if quad else nchk + ((w.cidn - nplain + 7) // 8) * 8
        ng = ((nplain + 7) // 8) * 8
        if _grow_f(w, nf) or _grow_g(w, ng):
            return
        i = 0
        for k in range(w.ln):
            for a in range(nstart[w.lid[k]], nend[w.lid[k]]):
                for j in range(8):
                    w.f[j * w.fcap + i] = fb[8 * a + j]
                i += 1
        _pad_f(w, nb, nchk)
        if quad:
            # the cells' quadrupoles stay double: their lists from the ids
            if _fill_cells(w, wn, nquad, nn, quad):
                return
        else:
            # near cells after the bodies (hi + lo), far ones to the plain list
            gc0 = 0.5 * (glo0 + ghi0)
            gc1 = 0.5 * (glo1 + ghi1)
            gc2 = 0.5 * (glo2 + ghi2)
            i = 0
            a = 0
            for k in range(w.cidn):
                nd = wt + WT * w.cid[k]
                fr = <const float*>(nd + 4)
                if w.cpl[k]:
                    w.g[a] = <float>((nd[0] - gc0) * invL)
                    w.g[w.gcap + a] = <float>((nd[1] - gc1) * invL)
                    w.g[2 * w.gcap + a] = <float>((nd[2] - gc2) * invL)
                    w.g[3 * w.gcap + a] = fr[6]
                    w.g[4 * w.gcap + a] = fr[7]
                    a += 1
                else:
                    for j in range(8):
                        w.f[j * w.fcap + nchk + i] = fr[j]
                    i += 1
            _pad_f(w, nchk + i, nf)
            for a in range(nplain, ng):
                for j in range(4):
                    w.g[j * w.gcap + a] = 0.0
                w.g[4 * w.gcap + a] = 1.0
            # no target is nearer an accepted cell's centre than the group's box
            if not (cells_free and cmin * invL * invL >= 100.0 * SLOD_F_LO_D):
                nchk = nf
                gcheck = 1
        fscale = G * invL * invL / invM
        # the monopole sums of two targets per pass over the float list
        if _grow_fbad(w, g1 - g0):
            return
        anybad = 0
        t = g0
        while t < g1:
            cnt = 2 if t + 1 < g1 else 1
            for j in range(6 * LANES):
                flanes[j] = 0.0
            # an odd target out: its own sums twice (they do not depend on the partner)
            b = t + 1 if cnt == 2 else t
            _target_f(tf, tx[t], ty[t], tz[t], te2[t], c0, invL)
            _target_f(tf + 7, tx[b], ty[b], tz[b], te2[b], c0, invL)
            tp[0] = <float>((tx[t] - gc0) * invL)
            tp[1] = <float>((ty[t] - gc1) * invL)
            tp[2] = <float>((tz[t] - gc2) * invL)
            tp[3] = tf[6]
            tp[4] = <float>((tx[b] - gc0) * invL)
            tp[5] = <float>((ty[b] - gc1) * invL)
            tp[6] = <float>((tz[b] - gc2) * invL)
            tp[7] = tf[13]
            bad = slod_pf_acc2(w.f, w.fcap, nchk, nf, w.g, w.gcap, ng, gcheck, tf, tf + 7,
                               tp, tp + 4, flanes, flanes + 3 * LANES)
            anybad |= bad
            for i in range(cnt):
                w.fbad[t + i - g0] = (bad >> i) & 1
                r = t + i if orow == NULL else orow[t + i]
                for j in range(3):
                    out[3 * r + j] = fscale * slod_lanesum(flanes + (3 * i + j) * LANES)
            t += cnt
        if anybad or tid != NULL:
            # some target is summed again in double, or the tidal tensor is
            # asked (double, from the same lists): both double lists
            for k in range(w.ln):
                if _put_leaf(w, nstart[w.lid[k]], nend[w.lid[k]], sx, sy, sz, sm, se2):
                    return
            if not quad and _fill_cells(w, wn, nquad, nn, quad):
                return
    cq = w.cq
    for t in range(g0, g1):
        r = t if orow == NULL else orow[t]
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
            out[r] = G * slod_lanesum(lanes)
        else:
            if mixed and not w.fbad[t - g0]:
                # the monopole sums are in out already; the cells' quadrupoles in double
                if quad:
                    slod_cq_acc(w.cx, w.cy, w.cz, w.cm, w.ce, cq, w.cn, w.ccap,
                                tx[t], ty[t], tz[t], te2[t], lanes)
                    for j in range(3):
                        out[3 * r + j] += G * slod_lanesum(lanes + j * LANES)
            else:
                slod_pp_acc(w.px, w.py, w.pz, w.pm, w.pe, w.pn,
                            tx[t], ty[t], tz[t], te2[t], lanes)
                if quad:
                    slod_cq_acc(w.cx, w.cy, w.cz, w.cm, w.ce, cq, w.cn, w.ccap,
                                tx[t], ty[t], tz[t], te2[t], lanes)
                else:
                    slod_pp_acc(w.cx, w.cy, w.cz, w.cm, w.ce, w.cn,
                                tx[t], ty[t], tz[t], te2[t], lanes)
                out[3 * r] = G * slod_lanesum(lanes)
                out[3 * r + 1] = G * slod_lanesum(lanes + LANES)
                out[3 * r + 2] = G * slod_lanesum(lanes + 2 * LANES)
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
                    tid[6 * r + j] = G * slod_lanesum(tlanes + j * LANES)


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


def _aligned64(shape):
    """Uninitialised float64 array of ``shape`` whose data starts on a 64-byte boundary."""
    n = int(np.prod(shape))
    buf = np.empty(n + 8)
    off = (-buf.ctypes.data % 64) // 8
    return buf[off:off + n].reshape(shape)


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
              bint want_tidal=False, bint robust=True, bint mixed=False, orow=None):
    """Barnes-Hut field of ``tree`` at the targets, in the targets' order.

    The targets should be in Morton order (consecutive runs of
    ``group_size`` share one walk, so they should be close together).
    ``tself[t]`` is target ``t``'s index in the tree's sorted bodies, or -1.
    Returns (m, 3) accelerations or (m,) potentials, times ``G``; with
    ``want_tidal`` (accelerations only) a pair ``(acc, tidal)``, tidal of
    shape (m, 6): xx, yy, zz, xy, xz, yz, from the same interaction lists.
    ``mixed``: accelerations from single-precision pairs (see
    ``_walk_group``); ignored for potentials, and where float's range cannot
    hold the bodies' masses (a lightest body under 1e-30 of the total).
    ``orow`` (int64, shape (m,), a permutation of ``range(m)``; None: the
    identity): target ``t``'s result goes to row ``orow[t]``, so a caller
    that sorted its targets gets them back in its own order.
    """
    cdef int64_t m = tx.shape[0], ngroups, gi, g0, g1
    want_tidal = want_tidal and not want_pot
    out_arr = _alloc_out(m, want_pot)
    tid_arr = np.zeros((m, 6)) if want_tidal else None
    if m == 0 or tree.n_nodes == 0:
        return (out_arr, tid_arr) if want_tidal else out_arr
    cdef double[::1] out = out_arr.reshape(-1)
    cdef const int64_t[::1] orowv
    cdef const int64_t *orp = NULL
    if orow is not None:
        orowv = orow
        if orowv.shape[0] != m:
            raise ValueError(f"orow must have one row per target ({m}), got {orowv.shape[0]}")
        orp = &orowv[0]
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
    # the walk's test in one cache line a node: com (3), rcrit^2, then in
    # double the mass and largest softening (4, 5), in mixed precision the
    # node's float row (eight floats in the last four doubles)
    wt_arr = _aligned64((tree.n_nodes, WT))
    wt_arr[:, :3] = tree.com
    wt_arr[:, 3] = rcrit * rcrit
    wt_arr[:, 4] = tree.mass
    wt_arr[:, 5] = tree.e2max
    cdef double[:, ::1] wt = wt_arr
    cdef bint check_overlap = theta > 1.0
    cdef const double[::1] sx = tree.x, sy = tree.y, sz = tree.z, sm = tree.m, se2 = tree.e2
    cdef int64_t nn = tree.n_nodes
    cdef Work *w
    cdef int err = 0
    cdef int64_t npp = 0, ncell = 0
    # mixed precision: lengths in units of the root's size, masses of the total
    cdef double invL = 0.0, invM = 0.0
    cdef bint cells_free = False
    cdef double rbox[6]
    cdef double c0[3]
    cdef int64_t nbody = sx.shape[0]
    cdef float[:, ::1] fbv
    cdef const float *fbp = NULL
    cdef const double[:, ::1] ncom
    cdef const double[::1] nmass, ne2max
    mixed = mixed and not want_pot
    if mixed:
        size0 = float(tree.size[0])
        mass0 = float(tree.mass[0])
        mixed = (size0 > 0.0 and mass0 > 0.0 and np.isfinite(1.0 / size0)
                 and float(np.min(tree.m)) >= 1e-30 * mass0)
        if mixed:
            invL = 1.0 / size0
            invM = 1.0 / mass0
            # groups inside the tree's box grown by half its size: distances
            # in the lists stay under ~6 L, so with softenings under 1e20 L^2
            # the cells' float sums need no range check
            for k in range(3):
                rbox[k] = float(tree.lo[0, k]) - 0.5 * size0
                rbox[3 + k] = float(tree.hi[0, k]) + 0.5 * size0
            e2top = max(float(np.max(tree.e2)), float(np.max(te2)))
            cells_free = e2top * invL * invL <= 1e20
            # the float tables of the bodies and the nodes, about the tree box's centre
            for k in range(3):
                c0[k] = 0.5 * (float(tree.lo[0, k]) + float(tree.hi[0, k]))
            fbv = np.empty((max(nbody, 1), 8), dtype=np.float32)
            ncom = tree.com
            nmass = tree.mass
            ne2max = tree.e2max
            with nogil:
                _ftable(&fbv[0, 0], 8, nbody, &sx[0], &sy[0], &sz[0], 1, &sm[0],
                        &se2[0], c0, invL, invM, nthreads)
                _ftable(<float*>&wt[0, 4], 2 * WT, nn, &ncom[0, 0], &ncom[0, 1],
                        &ncom[0, 2], 3, &nmass[0], &ne2max[0], c0, invL, invM, nthreads)
            fbp = &fbv[0, 0]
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
                                check_overlap, quad, want_pot, G, &out[0], tid,
                                mixed, invL, invM, cells_free, rbox, orp, c0, fbp,
                                &wt[0, 0])
                    if w.err:
                        err |= 1
                    npp += w.npair * (g1 - g0)
                    ncell += w.ncell * (g1 - g0)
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
    w.f = NULL
    w.fcap = 0
    w.fbad = NULL
    w.fbcap = 0
    w.lid = NULL
    w.ln = 0
    w.lcap = 0
    w.cid = NULL
    w.cidn = 0
    w.cidcap = 0
    w.cpl = NULL
    w.cplcap = 0
    w.g = NULL
    w.gcap = 0
    w.err = 0
