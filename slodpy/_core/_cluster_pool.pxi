"""Room: the cluster pool and the member lists (included by ``_cluster.pyx``).

Holds: the ``cluster_*`` slot arrays (allocation, free list, the centre of
mass and box), the member lists ``member_slot/next/prev/single`` through the
particle rows, the queues' push functions, and the array helpers.

Invariants (I1, I2 of ``_cluster.pyx``):

- every alive row ``i < n`` is in the member list of exactly one alive slot,
  ``member_slot[i]``; the list runs ``cluster_first_member`` ..
  ``cluster_last_member`` through ``member_next`` and back through
  ``member_prev``, and holds ``cluster_count`` rows; ``member_single[i]`` is 1
  exactly when its cluster has one member;
- a slot's mass, centre of mass and velocity are those of its members (a
  singleton's are its particle's, bit for bit); its box holds every member;
- a freed slot is on the ``cluster_free`` stack and reused before a new one
  is taken, so the slot range stays small; ``compact_slots`` renumbers the
  slots when the range is far beyond the clusters alive at once lately
  (``cluster_high``);
- a slot is at most once in each of the three queues (pending, movers,
  contact): a flag bit (``FLAG_*``) marks it while it is queued, and is
  cleared when the slot is freed.
"""


def _rows64(Py_ssize_t rows):
    """Zeroed (rows, 8) float64 scratch whose rows are 64-byte cache lines."""
    raw = np.zeros(rows * 8 + 8)
    off = (-raw.ctypes.data % 64) // 8
    return raw[off: off + rows * 8].reshape(rows, 8)


def _grow(arr, Py_ssize_t cap, fill):
    """Return ``arr`` enlarged to ``cap`` rows, new rows set to ``fill``."""
    arr = np.asarray(arr)
    new = np.empty((cap,) + arr.shape[1:], dtype=arr.dtype)
    new[...] = fill
    new[: arr.shape[0]] = arr
    return new


def _aligned_rows(Py_ssize_t rows, Py_ssize_t width):
    """Zeroed (rows, width) float64 table whose rows start on 128-byte boundaries
    (``width`` a multiple of 16): a row is one pair of cache lines, or a few."""
    raw = np.zeros(rows * width + 16)
    off = (-raw.ctypes.data % 128) // 8
    return raw[off: off + rows * width].reshape(rows, width)


cdef int alloc_clusters(HybridIndex self, Py_ssize_t cap) except -1:
    cdef Py_ssize_t d = self.d
    if self.cluster_cap == 0:
        self.cluster_free = np.zeros(cap, dtype=np.int64)
        self.cluster_first_member = np.full(cap, -1, dtype=np.int64)
        self.cluster_last_member = np.full(cap, -1, dtype=np.int64)
        self.cluster_count = np.zeros(cap, dtype=np.int64)
        self.cluster_leaf = np.full(cap, -1, dtype=np.int64)
        self.cluster_leaf_prev = np.full(cap, -1, dtype=np.int64)
        self.cluster_leaf_next = np.full(cap, -1, dtype=np.int64)
        self.cluster_region = np.zeros(cap, dtype=np.int64)
        self.cluster_mass_bin = np.zeros(cap, dtype=np.int64)
        self.cluster_renumber = np.zeros(cap, dtype=np.int64)
        self.cluster_cell = np.zeros((cap, 3), dtype=np.int64)
        self.cluster_alive = np.zeros(cap, dtype=np.uint8)
        self.cluster_seen = np.zeros(cap, dtype=np.uint8)
        self.cluster_mass = np.zeros(cap)
        self.cluster_pos = np.zeros((cap, d))
        self.cluster_vel = np.zeros((cap, d))
        self.cluster_lo = np.zeros((cap, d))
        self.cluster_hi = np.zeros((cap, d))
        self.cluster_flags = np.zeros(cap, dtype=np.uint8)
        self.cluster_sums = _rows64(cap)  # scratch, one cache line per slot
        self.cluster_sums_hi = _rows64(cap)
        self.cluster_shift = _rows64(cap)
        self.cluster_home_lo = np.zeros((cap, d))
        self.cluster_home_hi = np.zeros((cap, d))
        self.mover_queue = np.zeros(cap, dtype=np.int64)
    else:
        self.cluster_free = _grow(self.cluster_free, cap, 0)
        self.cluster_first_member = _grow(self.cluster_first_member, cap, -1)
        self.cluster_last_member = _grow(self.cluster_last_member, cap, -1)
        self.cluster_count = _grow(self.cluster_count, cap, 0)
        self.cluster_leaf = _grow(self.cluster_leaf, cap, -1)
        self.cluster_leaf_prev = _grow(self.cluster_leaf_prev, cap, -1)
        self.cluster_leaf_next = _grow(self.cluster_leaf_next, cap, -1)
        self.cluster_region = _grow(self.cluster_region, cap, 0)
        self.cluster_mass_bin = _grow(self.cluster_mass_bin, cap, 0)
        self.cluster_renumber = _grow(self.cluster_renumber, cap, 0)
        self.cluster_cell = _grow(self.cluster_cell, cap, 0)
        self.cluster_alive = _grow(self.cluster_alive, cap, 0)
        self.cluster_seen = _grow(self.cluster_seen, cap, 0)
        self.cluster_mass = _grow(self.cluster_mass, cap, 0.0)
        self.cluster_pos = _grow(self.cluster_pos, cap, 0.0)
        self.cluster_vel = _grow(self.cluster_vel, cap, 0.0)
        self.cluster_lo = _grow(self.cluster_lo, cap, 0.0)
        self.cluster_hi = _grow(self.cluster_hi, cap, 0.0)
        self.cluster_flags = _grow(self.cluster_flags, cap, 0)
        self.cluster_sums = _rows64(cap)
        self.cluster_sums_hi = _rows64(cap)
        self.cluster_shift = _rows64(cap)
        self.cluster_home_lo = _grow(self.cluster_home_lo, cap, 0.0)
        self.cluster_home_hi = _grow(self.cluster_home_hi, cap, 0.0)
        self.mover_queue = _grow(self.mover_queue, cap, 0)
    self.cluster_cap = cap
    return 0


cdef int reserve_particles(HybridIndex self, Py_ssize_t need) except -1:
    cdef Py_ssize_t cap = self.member_slot.shape[0]
    if need > cap:
        cap = max(need, 2 * cap)
        self.member_slot = _grow(self.member_slot, cap, 0)
        self.member_next = _grow(self.member_next, cap, -1)
        self.member_single = _grow(self.member_single, cap, 0)
        self.member_prev = _grow(self.member_prev, cap, -1)
    return 0


cdef int reserve_work(HybridIndex self, Py_ssize_t need) except -1:
    if need > self.work_ids.shape[0]:
        self.work_ids = _grow(self.work_ids, max(need, 2 * self.work_ids.shape[0]), 0)
    if need > self.work_values.shape[0]:
        self.work_values = _grow(self.work_values, max(need, 2 * self.work_values.shape[0]), 0.0)
    return 0


cdef void bind_particles(HybridIndex self, const double[:, ::1] pos, const double[:, ::1] vel,
                         const double[::1] mass):
    self.bound_pos = pos
    self.bound_vel = vel
    self.bound_mass = mass


cdef inline void cluster_init(HybridIndex self, i64 s, i64 region) noexcept:
    """Slot ``s`` becomes a live cluster of ``region`` with no members, in no leaf."""
    self.cluster_alive[s] = 1
    self.cluster_seen[s] = 0
    self.cluster_flags[s] = 0
    self.cluster_leaf[s] = -1
    self.cluster_leaf_prev[s] = -1
    self.cluster_leaf_next[s] = -1
    self.cluster_first_member[s] = -1
    self.cluster_last_member[s] = -1
    self.cluster_count[s] = 0
    self.cluster_region[s] = region


cdef i64 cluster_new(HybridIndex self, i64 region) except -1:
    cdef i64 s
    if self.cluster_free_top > 0:
        self.cluster_free_top -= 1
        s = self.cluster_free[self.cluster_free_top]
    else:
        if self.s_used == self.cluster_cap:
            alloc_clusters(self, 2 * self.cluster_cap)
        s = self.s_used
        self.s_used += 1
    cluster_init(self, s, region)
    self.n_clusters += 1
    if self.n_clusters > self.cluster_high:
        self.cluster_high = self.n_clusters
    return s


cdef void cluster_release(HybridIndex self, i64 s) noexcept:
    self.cluster_alive[s] = 0
    self.cluster_flags[s] = 0
    self.cluster_count[s] = 0
    self.cluster_first_member[s] = -1
    self.cluster_last_member[s] = -1
    self.cluster_free[self.cluster_free_top] = s
    self.cluster_free_top += 1
    self.n_clusters -= 1


cdef inline void _box_reset(HybridIndex self, i64 c) noexcept:
    cdef Py_ssize_t j
    for j in range(self.d):
        self.cluster_pos[c, j] = 0.0
        self.cluster_vel[c, j] = 0.0
        self.cluster_lo[c, j] = INFINITY
        self.cluster_hi[c, j] = -INFINITY


cdef inline double _box_add(HybridIndex self, i64 c, i64 i) noexcept:
    """Add row ``i`` to the sums and box of ``c``; return its mass."""
    cdef Py_ssize_t j
    cdef double m = self.bound_mass[i], x
    self.member_single[i] = 0
    for j in range(self.d):
        x = self.bound_pos[i, j]
        self.cluster_pos[c, j] += m * x
        self.cluster_vel[c, j] += m * self.bound_vel[i, j]
        if x < self.cluster_lo[c, j]:
            self.cluster_lo[c, j] = x
        if x > self.cluster_hi[c, j]:
            self.cluster_hi[c, j] = x
    return m


cdef inline void _box_end(HybridIndex self, i64 c, double M, i64 cnt, i64 first) noexcept:
    """Mass, count and the means from the sums (a singleton's state copied exactly)."""
    cdef Py_ssize_t j
    self.cluster_mass[c] = M
    self.cluster_count[c] = cnt
    if cnt == 1:
        self.member_single[first] = 1
        for j in range(self.d):
            self.cluster_pos[c, j] = self.bound_pos[first, j]
            self.cluster_vel[c, j] = self.bound_vel[first, j]
    else:
        for j in range(self.d):
            self.cluster_pos[c, j] = self.cluster_pos[c, j] / M
            self.cluster_vel[c, j] = self.cluster_vel[c, j] / M


cdef void cluster_recompute(HybridIndex self, i64 c) noexcept:
    """Mass, centre of mass and bounding box of ``c`` from its members."""
    cdef i64 i = self.cluster_first_member[c], cnt = 0
    cdef double M = 0.0
    _box_reset(self, c)
    while i != -1:
        M += _box_add(self, c, i)
        cnt += 1
        i = self.member_next[i]
    _box_end(self, c, M, cnt, self.cluster_first_member[c])


cdef void cluster_recompute_rows(HybridIndex self, i64 c, const i64* rows,
                                 Py_ssize_t cnt) noexcept:
    """:func:`cluster_recompute` of ``c`` whose member list is ``rows[:cnt]`` in this
    order (the same sums in the same order, so the same bits), without the walk."""
    cdef Py_ssize_t t, q
    cdef double M = 0.0
    _box_reset(self, c)
    for t in range(cnt):
        if t + _PREFETCH_AHEAD < cnt:
            q = rows[t + _PREFETCH_AHEAD]
            __builtin_prefetch(&self.bound_mass[q])
            __builtin_prefetch(&self.bound_vel[q, 0])
            __builtin_prefetch(&self.member_single[q])
        M += _box_add(self, c, rows[t])
    _box_end(self, c, M, cnt, rows[0] if cnt > 0 else -1)


cdef int push_insert(HybridIndex self, i64 c) except -1:
    if self.n_insert_stack == self.insert_stack.shape[0]:
        self.insert_stack = _grow(self.insert_stack, 2 * self.n_insert_stack + 16, 0)
    self.insert_stack[self.n_insert_stack] = c
    self.n_insert_stack += 1
    return 0


cdef int queue_pending(HybridIndex self, i64 c) except -1:
    """Queue ``c`` (in no leaf) for :meth:`maintain`: split if over the limits, insert."""
    if self.cluster_flags[c] & FLAG_PENDING:
        return 0
    self.cluster_flags[c] |= FLAG_PENDING
    if self.n_pending == self.pending_queue.shape[0]:
        self.pending_queue = _grow(self.pending_queue, 2 * self.n_pending + 16, 0)
    self.pending_queue[self.n_pending] = c
    self.n_pending += 1
    return 0


cdef int mark_contact(HybridIndex self, i64 c) except -1:
    """``c`` was corrected by a collider this step: it neither seeks nor accepts merges
    until the end of the next :meth:`maintain` (no split/merge churn for resting particles).
    """
    if self.cluster_flags[c] & FLAG_CONTACT:
        return 0
    self.cluster_flags[c] |= FLAG_CONTACT
    if self.n_in_contact == self.contact_queue.shape[0]:
        self.contact_queue = _grow(self.contact_queue, 2 * self.n_in_contact + 16, 0)
    self.contact_queue[self.n_in_contact] = c
    self.n_in_contact += 1
    return 0


cdef object renumber_rows(HybridIndex self, const i64[::1] order):
    """Follow a reordering of the particle rows: row ``r`` now holds old row
    ``order[r]`` (a permutation of ``range(n)``, checked by the caller). Labels,
    singleton flags and the member lists are renumbered; the clusters, their
    centres, boxes and the trees are untouched. O(n + clusters)."""
    cdef Py_ssize_t n = self.n, r, s
    cdef i64 o
    inv_arr = np.empty(max(n, 1), dtype=np.int64)
    lab_arr = np.empty(self.member_slot.shape[0], dtype=np.int64)
    nxt_arr = np.full(self.member_next.shape[0], -1, dtype=np.int64)
    prv_arr = np.full(self.member_prev.shape[0], -1, dtype=np.int64)
    sgl_arr = np.zeros(self.member_single.shape[0], dtype=np.uint8)
    cdef i64[::1] inv = inv_arr, lab = lab_arr, nx = nxt_arr, pv = prv_arr
    cdef unsigned char[::1] sg = sgl_arr
    with nogil:
        for r in range(n):
            inv[order[r]] = r
        for r in range(n):
            o = order[r]
            lab[r] = self.member_slot[o]
            sg[r] = self.member_single[o]
            nx[r] = -1 if self.member_next[o] == -1 else inv[self.member_next[o]]
            pv[r] = -1 if self.member_prev[o] == -1 else inv[self.member_prev[o]]
        for s in range(self.s_used):
            if self.cluster_alive[s]:
                self.cluster_first_member[s] = inv[self.cluster_first_member[s]]
                self.cluster_last_member[s] = inv[self.cluster_last_member[s]]
    self.member_slot = lab_arr
    self.member_next = nxt_arr
    self.member_prev = prv_arr
    self.member_single = sgl_arr


cdef object rows_by_cluster(HybridIndex self):
    """Every alive slot's members in slot order, each list walked in its own order
    (int64, (n,)): the row order that stores a cluster's members together, in list
    order, so later walks of the lists stream through memory. O(n)."""
    out = np.empty(self.n, dtype=np.int64)
    cdef i64[::1] o = out
    cdef Py_ssize_t s, k = 0
    cdef i64 i
    with nogil:
        for s in range(self.s_used):
            if not self.cluster_alive[s]:
                continue
            i = self.cluster_first_member[s]
            while i != -1:
                o[k] = i
                k += 1
                i = self.member_next[i]
    return out
