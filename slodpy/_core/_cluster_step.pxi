"""Room: the step kernels (included by ``_cluster.pyx``).

Holds the scratch rows ``cluster_sums`` (and ``cluster_sums_hi``), ``cluster_shift``,
``cluster_motion``.
The kernels of one SLOD step, in the order the layer calls them:

- ``reduce_members``: every cluster's centre of mass from its members, the
  rows summed in two fixed halves (on two threads when given; the same result
  on one);
- the engine steps the clusters (not here);
- ``scatter_rigid``: members move by their cluster's change of position and
  velocity (the paper); threaded over the rows, each row written once;
- ``scatter_following``: members keep their own motion relative to the
  cluster (drift, or affine through the cluster's linearised forces), and
  every box is grown from the moved members (threaded over blocks of rows,
  each thread growing boxes of its own, merged by min/max: exact);
- both queue the clusters that left their home box or broke the limits
  (``queue_if_moved``), so maintenance never scans the clusters that stayed.

Invariants: a singleton's particle is assigned its cluster's new state (not
moved by a difference), so ``max_cluster_size = 1`` is the full-detail run bit
for bit; a cluster's mass, centre of mass and momentum are the engine's.
"""


cdef inline void _shift3(Py_ssize_t i, const i64* lab, const double* sc, double* p,
                         double* v) noexcept nogil:
    """Member ``i`` (3-D) moved by its cluster's shift row: ``sc[8 s + 1:4]`` for the
    position, ``sc[8 s + 4:7]`` for the velocity (loaded before the stores: the rows may
    alias nothing, but the compiler cannot know)."""
    cdef const double* q = sc + 8 * lab[i]
    cdef double a0 = q[1], a1 = q[2], a2 = q[3], b0 = q[4], b1 = q[5], b2 = q[6]
    p += 3 * i
    v += 3 * i
    p[0] += a0
    p[1] += a1
    p[2] += a2
    v[0] += b0
    v[1] += b1
    v[2] += b2


cdef void _shift_members(Py_ssize_t a, Py_ssize_t b, Py_ssize_t d, const i64[::1] lab,
                         const unsigned char[::1] sgl, const double[:, ::1] sc,
                         double[:, ::1] pos, double[:, ::1] vel) noexcept nogil:
    """Serial member shift of rows a:b (singletons were assigned already)."""
    cdef Py_ssize_t i, j
    cdef i64 s
    if d == 3 and b > a:
        for i in range(a, b):
            if not sgl[i]:
                _shift3(i, &lab[0], &sc[0, 0], &pos[0, 0], &vel[0, 0])
        return
    for i in range(a, b):
        if sgl[i]:
            continue
        s = lab[i]
        for j in range(d):
            pos[i, j] += sc[s, 1 + j]
            vel[i, j] += sc[s, 1 + d + j]


cdef inline void _prefetch_row(const double* t, Py_ssize_t w) noexcept nogil:
    """Ask for the cache lines of a slot's motion row (``w`` doubles, 8 a line)."""
    cdef Py_ssize_t k
    for k in range(0, w, 8):
        __builtin_prefetch(t + k)


cdef void _drift_members(Py_ssize_t a, Py_ssize_t b, Py_ssize_t d, double dt,
                         const i64* lab, const unsigned char* sgl, const double* T, Py_ssize_t w,
                         double* box, Py_ssize_t bw, double* pos, double* vel) noexcept nogil:
    """Drift: member ``i`` (rows ``a <= i < b``) of slot ``s`` moves by its cluster's change
    of CoM plus its own velocity relative to the cluster, ``x += (dX - V_old dt) + v dt``,
    and its velocity by the cluster's change, ``v += dV``. Row ``T[w s:]`` (128-byte
    aligned) holds ``dX - V_old dt`` and ``dV`` (d each); the box ``lo, hi`` at
    ``box[bw s:]`` grows to hold the member (in the same row of ``T`` for the first
    thread, so one pair of cache lines per member)."""
    cdef Py_ssize_t i, j
    cdef const double* t
    cdef double* bx
    cdef double* p
    cdef double* v
    cdef double x, x0, x1, x2, v0, v1, v2
    if d == 3:
        for i in range(a, b):
            if i + _PREFETCH_AHEAD < b:
                _prefetch_row(T + w * lab[i + _PREFETCH_AHEAD], w)
            if sgl[i]:
                continue
            t = T + w * lab[i]
            bx = box + bw * lab[i]
            p = pos + 3 * i
            v = vel + 3 * i
            v0 = v[0]
            v1 = v[1]
            v2 = v[2]
            x0 = p[0] + t[0] + v0 * dt
            x1 = p[1] + t[1] + v1 * dt
            x2 = p[2] + t[2] + v2 * dt
            v0 = v0 + t[3]
            v1 = v1 + t[4]
            v2 = v2 + t[5]
            bx[0] = min(bx[0], x0)
            bx[1] = min(bx[1], x1)
            bx[2] = min(bx[2], x2)
            bx[3] = max(bx[3], x0)
            bx[4] = max(bx[4], x1)
            bx[5] = max(bx[5], x2)
            p[0] = x0
            p[1] = x1
            p[2] = x2
            v[0] = v0
            v[1] = v1
            v[2] = v2
        return
    for i in range(a, b):
        if sgl[i]:
            continue
        t = T + w * lab[i]
        bx = box + bw * lab[i]
        p = pos + d * i
        v = vel + d * i
        for j in range(d):
            x = p[j] + t[j] + v[j] * dt
            p[j] = x
            v[j] = v[j] + t[d + j]
            bx[j] = min(bx[j], x)  # branch-free: which member is extreme is random
            bx[d + j] = max(bx[d + j], x)


cdef void _affine_members(Py_ssize_t a, Py_ssize_t b, Py_ssize_t d, double e, double f1,
                          double f2, bint with_jv, const i64* lab, const unsigned char* sgl,
                          const double* T, Py_ssize_t w, double* box, Py_ssize_t bw,
                          double* pos, double* vel) noexcept nogil:
    """Affine: member ``i`` (rows ``a <= i < b``) at offset ``r = x - X_old`` with relative
    velocity ``u = v - V_old`` feels ``g = J_x r + J_v u`` beyond its cluster's
    acceleration, and the isotropic drag ``-k u`` exactly: ``u' = e u + f1 g``,
    ``r' = r + f1 u + f2 g`` with ``e = exp(-k dt)``, ``f1 = (1 - e) / k``,
    ``f2 = (dt - f1) / k`` (``dt`` and ``dt^2 / 2`` at k = 0); then ``x = X_new + r'``,
    ``v = V_new + u'``. Row ``T[w s:]`` (128-byte aligned) holds ``lo, hi`` (the first
    thread's box), ``X_old, V_old, X_new, V_new`` (d each), ``J_x`` and, if
    ``with_jv``, ``J_v`` (d x d, row-major); the box at ``box[bw s:]`` grows to hold
    the member."""
    cdef Py_ssize_t i, j, c
    cdef const double* t
    cdef const double* jx
    cdef const double* jv
    cdef double* bx
    cdef double* p
    cdef double* v
    cdef double r[3]
    cdef double u[3]
    cdef double g, x
    if d == 3:
        _affine_members3(a, b, e, f1, f2, with_jv, lab, sgl, T, w, box, bw, pos, vel)
        return
    for i in range(a, b):
        if sgl[i]:
            continue
        t = T + w * lab[i]
        bx = box + bw * lab[i]
        jx = t + 6 * d
        jv = jx + d * d
        p = pos + d * i
        v = vel + d * i
        for j in range(d):
            r[j] = p[j] - t[2 * d + j]
            u[j] = v[j] - t[3 * d + j]
        for j in range(d):
            g = 0.0
            for c in range(d):
                g = g + jx[d * j + c] * r[c]
            if with_jv:
                for c in range(d):
                    g = g + jv[d * j + c] * u[c]
            x = t[4 * d + j] + (r[j] + f1 * u[j] + f2 * g)
            p[j] = x
            v[j] = t[5 * d + j] + (e * u[j] + f1 * g)
            bx[j] = min(bx[j], x)
            bx[d + j] = max(bx[d + j], x)


cdef inline void _affine_row3(double e, double f1, double f2, bint with_jv, const double* t,
                              double* bx, double* p, double* v) noexcept nogil:
    """One 3-D member of ``_affine_members``, unrolled: the same operations in the same
    order as the general loop (so the same bits), with the row's scalars in registers."""
    cdef double r0 = p[0] - t[6], r1 = p[1] - t[7], r2 = p[2] - t[8]
    cdef double u0 = v[0] - t[9], u1 = v[1] - t[10], u2 = v[2] - t[11]
    cdef const double* jx = t + 18
    cdef const double* jv = t + 27
    cdef double g0 = 0.0 + jx[0] * r0 + jx[1] * r1 + jx[2] * r2
    cdef double g1 = 0.0 + jx[3] * r0 + jx[4] * r1 + jx[5] * r2
    cdef double g2 = 0.0 + jx[6] * r0 + jx[7] * r1 + jx[8] * r2
    cdef double x0, x1, x2
    if with_jv:
        g0 = g0 + jv[0] * u0 + jv[1] * u1 + jv[2] * u2
        g1 = g1 + jv[3] * u0 + jv[4] * u1 + jv[5] * u2
        g2 = g2 + jv[6] * u0 + jv[7] * u1 + jv[8] * u2
    x0 = t[12] + (r0 + f1 * u0 + f2 * g0)
    x1 = t[13] + (r1 + f1 * u1 + f2 * g1)
    x2 = t[14] + (r2 + f1 * u2 + f2 * g2)
    p[0] = x0
    p[1] = x1
    p[2] = x2
    v[0] = t[15] + (e * u0 + f1 * g0)
    v[1] = t[16] + (e * u1 + f1 * g1)
    v[2] = t[17] + (e * u2 + f1 * g2)
    bx[0] = min(bx[0], x0)
    bx[1] = min(bx[1], x1)
    bx[2] = min(bx[2], x2)
    bx[3] = max(bx[3], x0)
    bx[4] = max(bx[4], x1)
    bx[5] = max(bx[5], x2)


cdef void _affine_members3(Py_ssize_t a, Py_ssize_t b, double e, double f1, double f2,
                           bint with_jv, const i64* lab, const unsigned char* sgl,
                           const double* T, Py_ssize_t w, double* box, Py_ssize_t bw,
                           double* pos, double* vel) noexcept nogil:
    """``_affine_members`` for d = 3 (the general loop keeps ``d`` and ``with_jv`` as
    run-time bounds inside every member's work): two specialised loops, with and
    without ``J_v`` (one loop passing ``with_jv`` through was about 4 % slower on the
    smoke's members' pass, interleaved A/B by hand)."""
    cdef Py_ssize_t i
    cdef i64 s
    if with_jv:
        for i in range(a, b):
            if i + _PREFETCH_AHEAD < b:
                _prefetch_row(T + w * lab[i + _PREFETCH_AHEAD], w)
            if not sgl[i]:
                s = lab[i]
                _affine_row3(e, f1, f2, True, T + w * s, box + bw * s, pos + 3 * i,
                             vel + 3 * i)
        return
    for i in range(a, b):
        if i + _PREFETCH_AHEAD < b:
            _prefetch_row(T + w * lab[i + _PREFETCH_AHEAD], w)
        if not sgl[i]:
            s = lab[i]
            _affine_row3(e, f1, f2, False, T + w * s, box + bw * s, pos + 3 * i, vel + 3 * i)


cdef inline void _sum_rows(Py_ssize_t a, Py_ssize_t b, Py_ssize_t d, const i64* lab,
                           const unsigned char* sgl, const double* pos, const double* vel,
                           const double* mass, double* acc) noexcept nogil:
    """Add rows ``a:b`` into their slots' accumulator rows (8 doubles each: mass,
    m x (d), m v (d)), skipping singletons (copied from their particle)."""
    cdef Py_ssize_t i, j
    cdef double m
    cdef double* r
    if d == 3:
        for i in range(a, b):
            if sgl[i]:
                continue
            m = mass[i]
            r = acc + 8 * lab[i]
            r[0] += m
            r[1] += m * pos[3 * i]
            r[2] += m * pos[3 * i + 1]
            r[3] += m * pos[3 * i + 2]
            r[4] += m * vel[3 * i]
            r[5] += m * vel[3 * i + 1]
            r[6] += m * vel[3 * i + 2]
        return
    for i in range(a, b):
        if sgl[i]:
            continue
        m = mass[i]
        r = acc + 8 * lab[i]
        r[0] += m
        for j in range(d):
            r[1 + j] += m * pos[d * i + j]
            r[1 + d + j] += m * vel[d * i + j]


cdef void reduce_members(HybridIndex self, const double[:, ::1] pos, const double[:, ::1] vel,
                         const double[::1] mass, int nthreads=1) noexcept nogil:
    """Every cluster's centre of mass and velocity from its members.

    The rows are summed in two fixed halves, each into accumulators of its
    own, added at the end: on two threads the halves run at once, and the
    result is the same on one (the split does not depend on the count).
    """
    # one interleaved accumulator row per slot: a member touches one cache line
    cdef Py_ssize_t j, s, d = self.d, n = self.n, w = 2 * d + 1, q
    cdef Py_ssize_t half = n // 2
    cdef i64 i
    cdef double m
    cdef double[:, ::1] acc = self.cluster_sums, acc_hi = self.cluster_sums_hi
    cdef const i64* lab = &self.member_slot[0]
    cdef const unsigned char* sgl = &self.member_single[0]
    cdef double[:, ::1] cp = self.cluster_pos, cv = self.cluster_vel
    for s in range(self.s_used):
        for j in range(w):
            acc[s, j] = 0.0
            acc_hi[s, j] = 0.0
    if n == 0:
        return
    if nthreads >= 2:
        for q in prange(2, num_threads=2, schedule='static'):
            if q == 0:
                _sum_rows(0, half, d, lab, sgl, &pos[0, 0], &vel[0, 0], &mass[0], &acc[0, 0])
            else:
                _sum_rows(half, n, d, lab, sgl, &pos[0, 0], &vel[0, 0], &mass[0],
                          &acc_hi[0, 0])
    else:
        _sum_rows(0, half, d, lab, sgl, &pos[0, 0], &vel[0, 0], &mass[0], &acc[0, 0])
        _sum_rows(half, n, d, lab, sgl, &pos[0, 0], &vel[0, 0], &mass[0], &acc_hi[0, 0])
    for s in range(self.s_used):
        if not self.cluster_alive[s]:
            continue
        if self.cluster_count[s] == 1:
            i = self.cluster_first_member[s]
            for j in range(d):
                cp[s, j] = pos[i, j]
                cv[s, j] = vel[i, j]
        else:
            m = acc[s, 0] + acc_hi[s, 0]  # the mass itself changes only with the membership
            for j in range(d):
                cp[s, j] = (acc[s, 1 + j] + acc_hi[s, 1 + j]) / m
                cv[s, j] = (acc[s, 1 + d + j] + acc_hi[s, 1 + d + j]) / m


cdef inline void assign_singleton(HybridIndex self, i64 s, const double* new_pos,
                                  const double* new_vel, double* pos,
                                  double* vel) noexcept nogil:
    """Singleton ``s``: its particle (row ``cluster_first_member[s]`` of ``pos``/``vel``,
    d per row) is assigned the stepped state ``new_pos[:d]``, ``new_vel[:d]`` (not
    moved by a difference, which rounds differently), so max_cluster_size=1 is bit-exact.
    Pointers, not memoryviews: this runs once per cluster in the scatter."""
    cdef Py_ssize_t j, d = self.d
    cdef i64 i = self.cluster_first_member[s]
    cdef double x
    for j in range(d):
        x = new_pos[j]
        pos[d * i + j] = x
        vel[d * i + j] = new_vel[j]
        self.cluster_pos[s, j] = x
        self.cluster_vel[s, j] = new_vel[j]
        self.cluster_lo[s, j] = x
        self.cluster_hi[s, j] = x


cdef inline void queue_if_moved(HybridIndex self, i64 s) noexcept nogil:
    """Queue ``s`` for :meth:`maintain` if its CoM left its home box or its box broke
    the limits (once: flag bit 2), so maintenance never scans clusters that stayed."""
    if self.cluster_leaf[s] != -1 and not (self.cluster_flags[s] & FLAG_MOVER) \
            and (left_home(self, s) or over_limits(self, s)):
        if self.n_movers < self.mover_queue.shape[0]:
            self.cluster_flags[s] |= FLAG_MOVER
            self.mover_queue[self.n_movers] = s
            self.n_movers += 1
        else:
            self.movers_overflowed = True


cdef object scatter_rigid(HybridIndex self, const i64[::1] order, const double[:, ::1] new_pos,
                          const double[:, ::1] new_vel, double[:, ::1] pos, double[:, ::1] vel,
                          int nthreads):
    """Move members by their cluster's change of CoM position and velocity.

    ``new_pos``/``new_vel`` row k is the stepped state of slot ``order[k]``.
    A singleton's particle is assigned the new state (bit-exact full detail).
    Clusters whose CoM left its home box, or whose breadth grew past the
    limit by rounding, are queued for :meth:`maintain`, so that maintenance
    never scans the clusters that stayed.
    """
    cdef Py_ssize_t k, j, d = self.d, n = self.n, i, m = order.shape[0]
    cdef i64 s
    cdef double dp
    cdef i64[::1] lab = self.member_slot
    cdef double[:, ::1] sc = self.cluster_shift
    cdef unsigned char[::1] sgl = self.member_single
    with nogil:
        for k in range(m):
            s = order[k]
            if self.cluster_count[s] == 1:
                assign_singleton(self, s, &new_pos[k, 0], &new_vel[k, 0], &pos[0, 0],
                                 &vel[0, 0])
            else:
                for j in range(d):
                    dp = new_pos[k, j] - self.cluster_pos[s, j]
                    sc[s, 1 + j] = dp
                    sc[s, 1 + d + j] = new_vel[k, j] - self.cluster_vel[s, j]
                    self.cluster_pos[s, j] = new_pos[k, j]
                    self.cluster_vel[s, j] = new_vel[k, j]
                    self.cluster_lo[s, j] = self.cluster_lo[s, j] + dp
                    self.cluster_hi[s, j] = self.cluster_hi[s, j] + dp
            queue_if_moved(self, s)
    if nthreads <= 1 or n == 0:
        with nogil:
            _shift_members(0, n, d, lab, sgl, sc, pos, vel)
        return
    cdef const i64* lab_p = &lab[0]
    cdef const double* sc_p = &sc[0, 0]
    cdef double* pos_p = &pos[0, 0]
    cdef double* vel_p = &vel[0, 0]
    if d == 3:
        for i in prange(n, nogil=True, num_threads=nthreads, schedule='static'):
            if not sgl[i]:
                _shift3(i, lab_p, sc_p, pos_p, vel_p)
        return
    for i in prange(n, nogil=True, num_threads=nthreads, schedule='static'):
        if sgl[i]:
            continue  # assigned its cluster's new state above
        s = lab[i]
        for j in range(d):
            pos[i, j] = pos[i, j] + sc[s, 1 + j]
            vel[i, j] = vel[i, j] + sc[s, 1 + d + j]


cdef inline void _members_pass(int mode, Py_ssize_t a, Py_ssize_t b, Py_ssize_t d, double dt,
                               double e, double f1, double f2, bint with_jv, const i64* lab,
                               const unsigned char* sgl, const double* T, Py_ssize_t w,
                               double* box, Py_ssize_t bw, double* pos,
                               double* vel) noexcept nogil:
    if mode == 1:
        _drift_members(a, b, d, dt, lab, sgl, T, w, box, bw, pos, vel)
    else:
        _affine_members(a, b, d, e, f1, f2, with_jv, lab, sgl, T, w, box, bw, pos, vel)


cdef object _members_threaded(HybridIndex self, const i64[::1] order, int mode, Py_ssize_t d,
                              double dt, double e, double f1, double f2, bint with_jv,
                              double[:, ::1] T, Py_ssize_t w, Py_ssize_t lo_at,
                              double[:, ::1] pos, double[:, ::1] vel, int nthreads):
    """The members' pass on ``nthreads`` threads: block ``q`` of the rows,
    ``[n q / nt, n (q + 1) / nt)``, is moved by one thread; block 0 grows the boxes in
    ``T`` itself, the others boxes of their own (``(nthreads - 1, slots, 2 d)``, set
    empty for the stepped slots), which are folded into ``T`` by min and max once all
    are done. Every member is written by one thread with the same arithmetic as the
    serial pass, and min/max are exact: the result is bit for bit the serial one."""
    cdef Py_ssize_t n = self.n, m = order.shape[0], k, j, q, nt = nthreads
    cdef Py_ssize_t bw = 2 * d
    cdef i64 s
    if self.thread_boxes.shape[0] < nt - 1 or self.thread_boxes.shape[1] < self.s_used \
            or self.thread_boxes.shape[2] != bw:  # kept between steps: no pages to fault in
        self.thread_boxes = np.empty((nt - 1, max(self.cluster_cap, 1), bw))
    cdef double[:, :, ::1] extra = self.thread_boxes
    cdef const i64* lab = &self.member_slot[0]
    cdef const unsigned char* sgl = &self.member_single[0]
    cdef double* tp = &T[0, 0]
    cdef double* pp = &pos[0, 0]
    cdef double* vp = &vel[0, 0]
    cdef double* xp = &extra[0, 0, 0]
    cdef Py_ssize_t slots = extra.shape[1]
    with nogil:
        for k in range(m):
            s = order[k]
            if self.cluster_count[s] > 1:
                for q in range(nt - 1):
                    for j in range(d):
                        extra[q, s, j] = INFINITY
                        extra[q, s, d + j] = -INFINITY
    # one block of rows per iteration: every block runs whatever number of threads
    # OpenMP grants
    for q in prange(nt, nogil=True, num_threads=nt, schedule='static', chunksize=1):
        if q == 0:
            _members_pass(mode, 0, n // nt, d, dt, e, f1, f2, with_jv, lab, sgl, tp, w,
                          tp + lo_at, w, pp, vp)
        else:
            _members_pass(mode, n * q // nt, n * (q + 1) // nt, d, dt, e, f1, f2, with_jv,
                          lab, sgl, tp, w, xp + (q - 1) * slots * bw, bw, pp, vp)
    with nogil:
        for k in range(m):
            s = order[k]
            if self.cluster_count[s] > 1:
                for q in range(nt - 1):
                    for j in range(d):
                        T[s, lo_at + j] = min(T[s, lo_at + j], extra[q, s, j])
                        T[s, lo_at + d + j] = max(T[s, lo_at + d + j], extra[q, s, d + j])


cdef object scatter_following(HybridIndex self, const i64[::1] order, const double[:, ::1] new_pos,
                              const double[:, ::1] new_vel, double[:, ::1] pos, double[:, ::1] vel,
                              int mode, double dt, double e, double f1, double f2,
                              const double[:, :, ::1] jx, const double[:, :, ::1] jv, bint with_jv,
                              int nthreads):
    """Members follow their cluster keeping their internal motion (``mode`` 1: drift,
    2: affine; see ``_drift_members`` and ``_affine_members``).

    ``new_pos``/``new_vel`` row k is the stepped state of slot ``order[k]``; with
    mode 2, ``jx[k]`` (and ``jv[k]`` if ``with_jv``) are the Jacobians of the
    acceleration in position and velocity at its centre of mass (the isotropic
    drag ``k`` excluded: it enters through ``e, f1, f2``). A singleton's particle
    is assigned the new state, as in :meth:`scatter`, so max_cluster_size=1 stays
    bit-exact. Every other cluster's box is recomputed from its moved members
    (they spread), and clusters whose CoM left their home box or whose box
    outgrew the limits are queued for :meth:`maintain`, which splits them.
    With ``nthreads > 1`` the rows are cut into one contiguous block per thread,
    each thread growing boxes of its own, merged after by min and max (exact, so
    the result does not depend on the thread count); see ``_members_threaded``.
    """
    cdef Py_ssize_t k, j, d = self.d, n = self.n, m = order.shape[0], a
    cdef Py_ssize_t w = 16 if mode == 1 else (32 if not with_jv or d == 2 else 48)
    cdef Py_ssize_t lo_at = 2 * d if mode == 1 else 0
    cdef i64 s
    if self.cluster_motion.shape[0] < self.s_used or self.cluster_motion.shape[1] != w:
        self.cluster_motion = _aligned_rows(max(self.cluster_cap, 16), w)
    cdef double[:, ::1] T = self.cluster_motion
    with nogil:
        for k in range(m):
            s = order[k]
            if self.cluster_count[s] == 1:
                assign_singleton(self, s, &new_pos[k, 0], &new_vel[k, 0], &pos[0, 0],
                                 &vel[0, 0])
                continue
            for j in range(d):
                if mode == 1:
                    T[s, j] = (new_pos[k, j] - self.cluster_pos[s, j]) - self.cluster_vel[s, j] * dt
                    T[s, d + j] = new_vel[k, j] - self.cluster_vel[s, j]
                else:
                    T[s, 2 * d + j] = self.cluster_pos[s, j]
                    T[s, 3 * d + j] = self.cluster_vel[s, j]
                    T[s, 4 * d + j] = new_pos[k, j]
                    T[s, 5 * d + j] = new_vel[k, j]
                    for a in range(d):
                        T[s, 6 * d + d * j + a] = jx[k, j, a]
                        if with_jv:
                            T[s, 6 * d + d * d + d * j + a] = jv[k, j, a]
                T[s, lo_at + j] = INFINITY
                T[s, lo_at + d + j] = -INFINITY
                self.cluster_pos[s, j] = new_pos[k, j]
                self.cluster_vel[s, j] = new_vel[k, j]
        if n > 0 and nthreads <= 1:
            _members_pass(mode, 0, n, d, dt, e, f1, f2, with_jv, &self.member_slot[0],
                          &self.member_single[0], &T[0, 0], w, &T[0, lo_at], w, &pos[0, 0],
                          &vel[0, 0])
    if n > 0 and nthreads > 1:
        _members_threaded(self, order, mode, d, dt, e, f1, f2, with_jv, T, w, lo_at, pos, vel,
                          nthreads)
    with nogil:
        for k in range(m):
            s = order[k]
            if self.cluster_count[s] > 1:
                for j in range(d):
                    self.cluster_lo[s, j] = T[s, lo_at + j]
                    self.cluster_hi[s, j] = T[s, lo_at + d + j]
            queue_if_moved(self, s)
