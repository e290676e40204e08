"""Room: changes of the set of particles, and maintenance (included by ``_cluster.pyx``).

Built on the pool, the tree and the merge room: new rows become singletons
(``add_singletons``), dead rows are unlinked in O(1) each
(``remove_rows``), collider-corrected members are split off
(``split_off_hits``), clusters change region (``move_to_regions``) or are
evicted when the limits change, and ``maintain_queued`` restores every
invariant from the queues alone:

1. movers (``mover_queue``, or a scan if it overflowed) leave their leaves;
2. pending clusters (``pending_queue``) are split if over the limits, then
   every piece is inserted, merging as it goes;
3. contact marks are cleared; the slots are compacted if many are free.

Its cost follows the queued clusters, not the number of clusters or rows.
Invariant: after ``maintain_queued`` no cluster is out of the tree and no
queue holds anything (I1-I5 of ``_cluster.pyx`` hold).
"""


cdef object add_singletons(HybridIndex self, Py_ssize_t start, Py_ssize_t stop,
                           const double[:, ::1] pos, const double[:, ::1] vel,
                           const double[::1] mass,
                           const i64[::1] regions):
    """Rows ``start:stop`` (== the current n onwards) become singleton clusters.

    ``regions[k]`` is the region of row ``start + k`` (all 0 if None). They
    sit in no leaf until :meth:`maintain` inserts them.
    """
    cdef Py_ssize_t i
    cdef i64 s
    bind_particles(self, pos, vel, mass)
    reserve_particles(self, stop)
    for i in range(start, stop):
        s = cluster_new(self, 0 if regions is None else regions[i - start])
        make_singleton(self, i, s)
        queue_pending(self, s)
    self.n = stop
    if stop > start:
        self.version += 1


cdef inline void make_singleton(HybridIndex self, Py_ssize_t i, i64 s) noexcept:
    """Row ``i`` becomes the only member of the empty cluster ``s`` (its sums and box)."""
    self.member_slot[i] = s
    self.member_next[i] = -1
    self.member_prev[i] = -1
    self.cluster_first_member[s] = i
    self.cluster_last_member[s] = i
    cluster_recompute(self, s)


cdef object add_and_insert(HybridIndex self, Py_ssize_t start, Py_ssize_t stop,
                           const double[:, ::1] pos, const double[:, ::1] vel,
                           const double[::1] mass, const i64[::1] regions,
                           Py_ssize_t batch=512):
    """``add_singletons`` then ``maintain_queued``: the same clusters, slots and order,
    in batches whose slots stay in cache.

    ``maintain_queued`` inserts the pending singletons last row first (all are pushed
    on the insert stack, then popped), each merge's result straight after. Done that
    way for every new row at once, a row's slot is written when it is made and read
    again when its turn comes, thousands of slots later, out of cache (the smoke's
    emissions at 1e6: about 5 500 rows a step, half a microsecond each). Here the rows
    go in batches from the last to the first, each made and inserted before the next:
    the same insertions in the same order. Each row takes the slot ``cluster_new``
    would have given it (all are reserved first, in its order), and the counts, the
    peak ``cluster_high`` and the tail of maintenance are those of the two calls, so
    the index is the same field for field. Only when nothing else is queued (no
    mover, pending cluster or split): otherwise the two calls.
    """
    cdef Py_ssize_t m = stop - start, i, k, a, b, top, fresh, cap
    cdef i64 s
    if (m <= batch or self.n_pending or self.n_movers or self.movers_overflowed
            or self.n_insert_stack or start != self.n):
        add_singletons(self, start, stop, pos, vel, mass, regions)
        maintain_queued(self, pos, vel, mass)
        return
    bind_particles(self, pos, vel, mass)
    reserve_particles(self, stop)
    # the slots cluster_new would hand out, in its order: the free stack from its top,
    # then fresh ones
    top = self.cluster_free_top
    fresh = max(0, m - top)
    cap = max(self.cluster_cap, 1)  # >= 1 always (init, checked states): no endless loop
    while self.s_used + fresh > cap:
        cap *= 2  # cluster_new doubles the pool each time it is full: the same capacity
    if cap > self.cluster_cap:
        alloc_clusters(self, cap)
    slots = np.empty(m, dtype=np.int64)
    cdef i64[::1] sl = slots
    for k in range(min(m, top)):
        sl[k] = self.cluster_free[top - 1 - k]
    for k in range(fresh):
        sl[top + k] = self.s_used + k
    self.cluster_free_top = top - min(m, top)
    self.s_used += fresh
    self.n_clusters += m
    if self.n_clusters > self.cluster_high:
        self.cluster_high = self.n_clusters
    self.n = stop
    self.version += 1
    self.n_insert_stack = 0
    b = stop
    while b > start:
        a = max(start, b - batch)
        for i in range(a, b):
            s = sl[i - start]
            cluster_init(self, s, 0 if regions is None else regions[i - start])
            make_singleton(self, i, s)
            push_insert(self, s)
        while self.n_insert_stack > 0:
            self.n_insert_stack -= 1
            insert_cluster(self, self.insert_stack[self.n_insert_stack])
        b = a
    maintain_tail(self)


cdef object split_off_hits(HybridIndex self, const i64[::1] idx, const unsigned char[::1] hit,
                           const double[:, ::1] pos, const double[:, ::1] vel,
                           const double[::1] mass):
    """Split the particles ``idx`` that a collider corrected off their clusters.

    Each becomes a singleton; the rest of its cluster stays together. All
    affected clusters leave their leaves (:meth:`maintain` reinserts them).
    """
    cdef Py_ssize_t t, m = 0, nh = idx.shape[0]
    cdef i64 i, c, s, r, nx, kh, kt, hh, ht
    bind_particles(self, pos, vel, mass)
    reserve_work(self, nh)
    for t in range(nh):
        c = self.member_slot[idx[t]]
        if not self.cluster_seen[c]:
            self.cluster_seen[c] = 1
            self.work_ids[m] = c
            m += 1
    for t in range(m):
        c = self.work_ids[t]
        self.cluster_seen[c] = 0
        if self.cluster_count[c] == 1:
            # a singleton resting on a collider usually stays in its home box
            cluster_recompute(self, c)
            mark_contact(self, c)
            if self.cluster_leaf[c] == -1:
                queue_pending(self, c)
            elif left_home(self, c):
                leaf_remove(self, c)
                queue_pending(self, c)
            continue
        if self.cluster_leaf[c] != -1:
            leaf_remove(self, c)
        queue_pending(self, c)
        r = self.cluster_region[c]
        kh = kt = hh = ht = -1
        i = self.cluster_first_member[c]
        while i != -1:
            nx = self.member_next[i]
            self.member_next[i] = -1
            if hit[i]:
                if hh == -1:
                    hh = i
                else:
                    self.member_next[ht] = i
                self.member_prev[i] = ht
                ht = i
            else:
                if kh == -1:
                    kh = i
                else:
                    self.member_next[kt] = i
                self.member_prev[i] = kt
                kt = i
            i = nx
        if kh == -1:  # every member was hit: c keeps the first one
            kh = kt = hh
            hh = self.member_next[hh]
            self.member_next[kh] = -1
            self.member_prev[kh] = -1
            mark_contact(self, c)
        self.cluster_first_member[c] = kh
        self.cluster_last_member[c] = kt
        cluster_recompute(self, c)
        i = hh
        while i != -1:
            nx = self.member_next[i]
            self.member_next[i] = -1
            self.member_prev[i] = -1
            s = cluster_new(self, r)
            self.member_slot[i] = s
            self.cluster_first_member[s] = i
            self.cluster_last_member[s] = i
            cluster_recompute(self, s)
            mark_contact(self, s)
            queue_pending(self, s)
            self.n_splits += 1
            i = nx
    if m:
        self.version += 1


cdef object remove_rows(HybridIndex self, const i64[::1] dead, const i64[::1] holes,
                        const i64[::1] sources, Py_ssize_t n_new, const double[:, ::1] dead_pos,
                        const double[:, ::1] dead_vel,
                        const double[::1] dead_mass, const double[:, ::1] pos,
                        const double[:, ::1] vel, const double[::1] mass):
    """Follow a swap-remove of the particles in O(dead + moved + touched clusters).

    ``dead`` = old rows removed (``dead_pos``/``dead_vel``/``dead_mass``:
    their state, row for row); old row ``sources[j]`` (>= ``n_new``) is
    now row ``holes[j]``; ``pos``/``vel``/``mass`` are the arrays after
    the move. Each dead particle is unlinked from its (doubly linked)
    member list and each moved one relinked under its new row, in O(1).
    A cluster that lost members has the dead subtracted from its sums;
    it is recomputed from its members instead when it lost half its mass
    or more (no cancellation), or when one member is left (a
    singleton's state is its particle's, bit for bit). Its bounding box
    is kept (it still holds the survivors, I2). It stays in its leaf
    unless its centre of mass left the leaf's box or its mass its mass
    bin; then it is requeued (merging on reinsertion). An empty cluster
    is freed with its leaf pruned.
    """
    cdef Py_ssize_t k = dead.shape[0], nm = sources.shape[0], d = self.d
    cdef Py_ssize_t t, j, nt = 0
    cdef i64 i, c, p, q, s, h
    cdef double m, x, Mn
    cdef bint moved
    cdef double[:, ::1] acc = self.cluster_sums
    bind_particles(self, pos, vel, mass)
    reserve_work(self, k)
    # unlink the dead (rows in the old numbering: nothing has been relabelled yet)
    for t in range(k):
        i = dead[t]
        c = self.member_slot[i]
        if not self.cluster_seen[c]:
            self.cluster_seen[c] = 1
            self.work_ids[nt] = c
            nt += 1
            for j in range(2 * d + 1):
                acc[c, j] = 0.0
        p = self.member_prev[i]
        q = self.member_next[i]
        if p != -1:
            self.member_next[p] = q
        else:
            self.cluster_first_member[c] = q
        if q != -1:
            self.member_prev[q] = p
        else:
            self.cluster_last_member[c] = p
        self.cluster_count[c] -= 1
        m = dead_mass[t]
        acc[c, 0] += m
        for j in range(d):
            x = dead_pos[t, j]
            acc[c, 1 + j] += m * x
            acc[c, 1 + d + j] += m * dead_vel[t, j]
    # relink the moved under their new rows (their neighbours may move later: still right)
    for t in range(nm):
        s = sources[t]
        h = holes[t]
        c = self.member_slot[s]
        p = self.member_prev[s]
        q = self.member_next[s]
        self.member_slot[h] = c
        self.member_single[h] = self.member_single[s]
        self.member_prev[h] = p
        self.member_next[h] = q
        if p != -1:
            self.member_next[p] = h
        else:
            self.cluster_first_member[c] = h
        if q != -1:
            self.member_prev[q] = h
        else:
            self.cluster_last_member[c] = h
    self.n = n_new
    for t in range(nt):
        c = self.work_ids[t]
        if self.cluster_count[c] == 0:
            self.cluster_seen[c] = 0
            if self.cluster_leaf[c] != -1:
                leaf_remove(self, c)
            cluster_release(self, c)
            continue
        Mn = self.cluster_mass[c] - acc[c, 0]
        if self.cluster_count[c] == 1 or Mn <= 0.5 * self.cluster_mass[c]:
            cluster_recompute(self, c)  # exact again, box included
        else:
            for j in range(d):
                self.cluster_pos[c, j] = ((self.cluster_mass[c] * self.cluster_pos[c, j]
                                           - acc[c, 1 + j]) / Mn)
                self.cluster_vel[c, j] = ((self.cluster_mass[c] * self.cluster_vel[c, j]
                                           - acc[c, 1 + d + j]) / Mn)
            self.cluster_mass[c] = Mn
            # the box is kept: it still holds every member (I2), and only a
            # recompute (a walk over all the members) could tighten it
        self.cluster_seen[c] = 0
        if self.cluster_leaf[c] == -1:
            queue_pending(self, c)
            continue
        moved = left_home(self, c)
        if moved or mass_bin(self.cluster_mass[c],
                             self.region_log_mass_ratio[self.cluster_region[c]]) \
                != self.cluster_mass_bin[c]:
            # its CoM left its home box, or its mass its bin: move it (I4)
            self.n_moves += moved
            leaf_remove(self, c)
            queue_pending(self, c)
        else:
            leaf_relist(self, c)  # fewer members: a full cluster may take merges again
    if k:
        self.version += 1


cdef object evict_every_cluster(HybridIndex self):
    """Take every cluster out of the tree (all get reinserted by :meth:`maintain`)."""
    cdef Py_ssize_t s
    for s in range(self.s_used):
        if self.cluster_alive[s]:
            if self.cluster_leaf[s] != -1:
                leaf_remove(self, s)
            queue_pending(self, s)


cdef object move_to_regions(HybridIndex self, const i64[::1] order, const i64[::1] regions):
    """Move cluster ``order[k]`` to region ``regions[k]``; requeue those that changed.

    Returns the number of clusters that changed region.
    """
    cdef Py_ssize_t k
    cdef i64 c, changed = 0
    for k in range(order.shape[0]):
        c = order[k]
        if self.cluster_region[c] == regions[k]:
            continue
        if self.cluster_leaf[c] != -1:
            leaf_remove(self, c)
        self.cluster_region[c] = regions[k]
        queue_pending(self, c)
        changed += 1
    return changed


cdef object queue_over_limits(HybridIndex self):
    """Queue the clusters over their region's limits (after the limits were tightened)."""
    cdef Py_ssize_t s
    for s in range(self.s_used):
        if self.cluster_alive[s] and self.cluster_leaf[s] != -1 and over_limits(self, s):
            leaf_remove(self, s)
            queue_pending(self, s)


cdef object maintain_queued(HybridIndex self, const double[:, ::1] pos, const double[:, ::1] vel,
                            const double[::1] mass):
    """Incremental maintenance: reinsert movers, split oversized clusters, merge, prune.

    Works only on the clusters queued since the last call (movers found by
    :meth:`scatter`, new, changed or evicted clusters), so its cost follows
    the movers, not the number of clusters or particles.
    """
    cdef Py_ssize_t s, k
    cdef bint gathered
    cdef i64 c
    bind_particles(self, pos, vel, mass)
    if self.movers_overflowed:  # more queued than slots (scatter without maintain): scan
        self.n_movers = 0
        self.movers_overflowed = False
        for s in range(self.s_used):
            self.cluster_flags[s] &= ~FLAG_MOVER
            if self.cluster_alive[s] and self.cluster_leaf[s] != -1 and (
                    left_home(self, s) or over_limits(self, s)):
                self.n_moves += left_home(self, s)
                leaf_remove(self, s)
                queue_pending(self, s)
    for k in range(self.n_movers):
        c = self.mover_queue[k]
        self.cluster_flags[c] &= ~FLAG_MOVER
        if self.cluster_alive[c] and self.cluster_leaf[c] != -1 and (
                left_home(self, c) or over_limits(self, c)):
            self.n_moves += left_home(self, c)
            leaf_remove(self, c)
            queue_pending(self, c)
    self.n_movers = 0
    self.n_insert_stack = 0
    gathered = gather_split_members(self)
    for k in range(self.n_pending):
        c = self.pending_queue[k]
        if not (self.cluster_flags[c] & FLAG_PENDING):
            # freed since it was queued (a death), and perhaps reused by a split just
            # above or queued again under its new life: it must not be inserted twice
            continue
        self.cluster_flags[c] &= ~FLAG_PENDING
        if not self.cluster_alive[c] or self.cluster_leaf[c] != -1:
            continue
        if over_limits(self, c):
            if gathered:
                self.cluster_flags[c] &= ~FLAG_SPLIT
                split_cluster(self, c, &self.split_rows[self.cluster_renumber[c]])
            else:
                split_cluster(self, c)
        else:
            push_insert(self, c)
    self.n_pending = 0
    while self.n_insert_stack > 0:
        self.n_insert_stack -= 1
        insert_cluster(self, self.insert_stack[self.n_insert_stack])
    maintain_tail(self)


cdef int maintain_tail(HybridIndex self) except -1:
    """The end of maintenance: contact marks cleared, slots compacted if many are free."""
    cdef Py_ssize_t k
    for k in range(self.n_in_contact):
        self.cluster_flags[self.contact_queue[k]] &= ~FLAG_CONTACT
    self.n_in_contact = 0
    # compacting relabels every particle, O(n): only worth it once the unused
    # slots are many, not when a step's emissions briefly took slots that their
    # merges gave back. Many: a quarter of the rows, or four times the most
    # clusters alive at once lately (``cluster_high``, which a step's emissions
    # raise and which decays by 1/32 per call). The second rule is for a scene
    # that coarsened: its few clusters scattered over a range of slots left by
    # the many it had would miss the cache at every slot the emissions take
    if (self.s_used > 2 * self.n_clusters + 64 and self.s_used - self.n_clusters > self.n // 4) \
            or self.s_used > 4 * self.cluster_high + 4096:
        compact_slots(self)
    self.cluster_high = max(self.n_clusters, self.cluster_high - self.cluster_high // 32)
    return 0


cdef inline bint will_split(HybridIndex self, i64 c) noexcept nogil:
    """Will ``maintain_queued`` split pending cluster ``c`` (its test, before the loop)?"""
    return (self.cluster_flags[c] & FLAG_PENDING) and self.cluster_alive[c] \
        and self.cluster_leaf[c] == -1 and over_limits(self, c)


cdef bint gather_split_members(HybridIndex self) except -1:
    """Gather the members of the pending clusters that must be split, if they are many.

    Walking a member list is a chain of dependent loads through rows spread
    over memory; when the clusters to split hold more than a 32nd of the
    rows, one pass over every row's label (sequential) finds them all
    faster. Their rows then sit in ``split_rows``, cluster ``c``'s from
    ``cluster_renumber[c]`` on, in increasing row order, and ``c`` carries
    ``FLAG_SPLIT``. Returns whether it gathered (else nothing is changed).
    """
    cdef Py_ssize_t k, total = 0, nsplit = 0, i
    cdef i64 c, off = 0
    for k in range(self.n_pending):
        c = self.pending_queue[k]
        if will_split(self, c):
            total += self.cluster_count[c]
            nsplit += 1
    if nsplit < 2 or total * 32 < self.n:
        return False
    if total > self.split_rows.shape[0]:
        self.split_rows = _grow(self.split_rows, max(total, 2 * self.split_rows.shape[0]), 0)
    for k in range(self.n_pending):
        c = self.pending_queue[k]
        if will_split(self, c):
            self.cluster_renumber[c] = off  # the write cursor, then the start again
            self.cluster_flags[c] |= FLAG_SPLIT
            off += self.cluster_count[c]
    for i in range(self.n):
        c = self.member_slot[i]
        if self.cluster_flags[c] & FLAG_SPLIT:
            self.split_rows[self.cluster_renumber[c]] = i
            self.cluster_renumber[c] += 1
    for k in range(self.n_pending):
        c = self.pending_queue[k]
        if self.cluster_flags[c] & FLAG_SPLIT:
            self.cluster_renumber[c] -= self.cluster_count[c]
    return True


cdef int compact_slots(HybridIndex self) except -1:
    """Renumber alive slots 0..n_clusters-1 keeping their order."""
    cdef Py_ssize_t s, k = 0, j, i, x
    cdef i64 t
    for s in range(self.s_used):
        if self.cluster_alive[s]:
            self.cluster_renumber[s] = k
            k += 1
        else:
            self.cluster_renumber[s] = -1
    for i in range(self.n):
        self.member_slot[i] = self.cluster_renumber[self.member_slot[i]]
    for s in range(self.s_used):
        if not self.cluster_alive[s]:
            continue
        t = self.cluster_renumber[s]
        self.cluster_first_member[t] = self.cluster_first_member[s]
        self.cluster_last_member[t] = self.cluster_last_member[s]
        self.cluster_count[t] = self.cluster_count[s]
        self.cluster_leaf[t] = self.cluster_leaf[s]
        self.cluster_leaf_prev[t] = -1 if self.cluster_leaf_prev[s] == -1 \
            else self.cluster_renumber[self.cluster_leaf_prev[s]]
        self.cluster_leaf_next[t] = -1 if self.cluster_leaf_next[s] == -1 \
            else self.cluster_renumber[self.cluster_leaf_next[s]]
        self.cluster_region[t] = self.cluster_region[s]
        self.cluster_mass_bin[t] = self.cluster_mass_bin[s]
        self.cluster_mass[t] = self.cluster_mass[s]
        for j in range(3):
            self.cluster_cell[t, j] = self.cluster_cell[s, j]
        for j in range(self.d):
            self.cluster_pos[t, j] = self.cluster_pos[s, j]
            self.cluster_vel[t, j] = self.cluster_vel[s, j]
            self.cluster_lo[t, j] = self.cluster_lo[s, j]
            self.cluster_hi[t, j] = self.cluster_hi[s, j]
            self.cluster_home_lo[t, j] = self.cluster_home_lo[s, j]
            self.cluster_home_hi[t, j] = self.cluster_home_hi[s, j]
        self.cluster_alive[t] = 1
        self.cluster_flags[t] = self.cluster_flags[s] & FLAG_FULL  # which leaf list it is in
        self.cluster_seen[t] = 0
    for s in range(k, self.s_used):
        self.cluster_alive[s] = 0
        self.cluster_count[s] = 0
    for x in range(self.nd_used):
        if self.node_alive[x] and self.node_left[x] == -1:
            if self.node_first_cluster[x] != -1:
                self.node_first_cluster[x] = self.cluster_renumber[self.node_first_cluster[x]]
            if self.node_first_full[x] != -1:
                self.node_first_full[x] = self.cluster_renumber[self.node_first_full[x]]
    self.s_used = k
    self.cluster_free_top = 0
    self.version += 1
    return 0
