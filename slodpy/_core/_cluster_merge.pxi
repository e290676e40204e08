"""Room: how clusters merge and split (included by ``_cluster.pyx``).

Holds no fields of its own: the decisions on the cluster pool and the tree.

- ``over_limits``: more than K members, or broader than B (I3).
- ``left_home``: the centre of mass left its home box (its leaf's box cut by
  its grid cell, I4).
- ``may_merge``: same region; together at most K members and at most the
  merge breadth across (with ``hold_time``, also after drifting apart at the
  difference of their velocities for that long); masses within the ratio q;
  velocities compatible (within the rest speed, or speeds within the ratio
  and directions within the angle).
- ``insert_cluster``: a cluster out of the tree goes to the leaf of its cell
  and merges with the compatible cluster there of closest velocity (none in
  a full-detail region, nor for clusters in contact); the merged cluster is
  inserted again, so it can merge again.
- ``merge_clusters``: the larger list takes the other's members; the centre
  and velocity are the mass-weighted means, the box the union.
- ``split_cluster``: a cluster over the limits is cut at the median of its
  longest axis until every piece is within K and the merge breadth (not B:
  room to spread again before the next split).
"""


cdef bint over_limits(HybridIndex self, i64 c) noexcept nogil:
    cdef i64 r = self.cluster_region[c]
    cdef Py_ssize_t j
    if self.cluster_count[c] > self.region_max_size[r]:
        return True
    for j in range(self.d):
        if self.cluster_hi[c, j] - self.cluster_lo[c, j] > self.region_max_breadth[r]:
            return True
    return False


cdef bint left_home(HybridIndex self, i64 c) noexcept nogil:
    """Has the CoM of ``c`` left its home box (kd leaf within its grid cell)?"""
    cdef Py_ssize_t j
    cdef double x
    for j in range(self.d):
        x = self.cluster_pos[c, j]
        if not (self.cluster_home_lo[c, j] <= x < self.cluster_home_hi[c, j]):
            return True
    return False


cdef bint may_merge(HybridIndex self, i64 a, i64 b) noexcept:
    """May clusters ``a`` and ``b`` merge (same region, limits, mass and velocity)?"""
    cdef i64 r = self.cluster_region[a]
    cdef Py_ssize_t j
    cdef double lo, hi, ma, mb, dv2 = 0.0, sa2 = 0.0, sb2 = 0.0, dot = 0.0, va, vb
    cdef double sa, sb
    if self.cluster_region[b] != r:
        return False
    if self.cluster_count[a] + self.cluster_count[b] > self.region_max_size[r]:
        return False
    for j in range(self.d):
        lo = min(self.cluster_lo[a, j], self.cluster_lo[b, j])
        hi = max(self.cluster_hi[a, j], self.cluster_hi[b, j])
        # members keep their own velocities (drift, affine): the merged box must
        # stay within the limit for hold_time while the two parts drift apart
        if hi - lo + fabs(self.cluster_vel[a, j] - self.cluster_vel[b, j]) * self.hold_time \
                > self.region_merge_breadth[r]:
            return False
    ma = self.cluster_mass[a]
    mb = self.cluster_mass[b]
    if max(ma, mb) > self.region_mass_ratio[r] * min(ma, mb):
        return False
    for j in range(self.d):
        va = self.cluster_vel[a, j]
        vb = self.cluster_vel[b, j]
        dv2 += (va - vb) * (va - vb)
        sa2 += va * va
        sb2 += vb * vb
        dot += va * vb
    if dv2 <= self.region_rest_speed[r] * self.region_rest_speed[r]:
        return True
    sa = sqrt(sa2)
    sb = sqrt(sb2)
    if min(sa, sb) < self.region_speed_ratio[r] * max(sa, sb):
        return False
    return dot >= self.region_cos_angle[r] * sa * sb


cdef i64 merge_clusters(HybridIndex self, i64 a, i64 b) except -1:
    """Merge two clusters (neither in a leaf); return the surviving slot."""
    cdef i64 keep = a, other = b, i
    cdef Py_ssize_t j
    cdef double mk, mo, M, dv2, t
    if self.cluster_count[b] > self.cluster_count[a]:
        keep = b
        other = a
    mk = self.cluster_mass[keep]
    mo = self.cluster_mass[other]
    if self.record_merges:
        self.merge_log.append((mk, mo, np.asarray(self.cluster_vel[keep]).copy(),
                               np.asarray(self.cluster_vel[other]).copy(),
                               int(self.cluster_region[keep])))
    if self.cluster_count[keep] == 1:
        self.member_single[self.cluster_first_member[keep]] = 0
    dv2 = 0.0
    for j in range(self.d):
        t = self.cluster_vel[keep, j] - self.cluster_vel[other, j]
        dv2 += t * t
    t = max(mk, mo) / (mk + mo) * sqrt(dv2)
    self.merge_dv_sum += t
    if t > self.merge_dv_max:
        self.merge_dv_max = t
    i = self.cluster_first_member[other]
    while i != -1:
        self.member_slot[i] = keep
        self.member_single[i] = 0
        i = self.member_next[i]
    self.member_next[self.cluster_last_member[keep]] = self.cluster_first_member[other]
    self.member_prev[self.cluster_first_member[other]] = self.cluster_last_member[keep]
    self.cluster_last_member[keep] = self.cluster_last_member[other]
    M = mk + mo
    for j in range(self.d):
        self.cluster_pos[keep, j] = ((mk * self.cluster_pos[keep, j]
                                      + mo * self.cluster_pos[other, j]) / M)
        self.cluster_vel[keep, j] = ((mk * self.cluster_vel[keep, j]
                                      + mo * self.cluster_vel[other, j]) / M)
        self.cluster_lo[keep, j] = min(self.cluster_lo[keep, j], self.cluster_lo[other, j])
        self.cluster_hi[keep, j] = max(self.cluster_hi[keep, j], self.cluster_hi[other, j])
    self.cluster_mass[keep] = M
    self.cluster_count[keep] += self.cluster_count[other]
    cluster_release(self, other)
    self.n_merges += 1
    self.version += 1
    return keep


cdef int insert_cluster(HybridIndex self, i64 c) except -1:
    """Insert ``c`` (in no leaf) into its leaf, merging with the closest compatible one."""
    cdef i64 key[KW]
    cdef i64 root, L, q, best = -1
    cdef Py_ssize_t hs, j
    cdef double dv2, bestdv = INFINITY, t
    cell_key_of(self, c, key)
    self.cluster_mass_bin[c] = key[1]
    for j in range(3):
        self.cluster_cell[c, j] = key[2 + j]
    hs = cell_find(self, key)
    if hs >= 0:
        root = self.cell_root[hs]
    else:
        root = node_new(self)
        for j in range(KW):
            self.node_key[root, j] = key[j]
        cell_put(self, key, root)
    L = tree_descend(self, root, c)
    self.n_inserts += 1
    # nothing can merge in a full-detail region (K = 1): skip the candidates
    q = -1 if (self.cluster_flags[c] & FLAG_CONTACT) \
        or self.region_max_size[self.cluster_region[c]] <= 1 else self.node_first_cluster[L]
    while q != -1:
        self.n_candidates += 1
        if not (self.cluster_flags[q] & FLAG_CONTACT) and may_merge(self, c, q):
            dv2 = 0.0
            for j in range(self.d):
                t = self.cluster_vel[c, j] - self.cluster_vel[q, j]
                dv2 += t * t
            if dv2 < bestdv:
                bestdv = dv2
                best = q
                if dv2 == 0.0:
                    break  # none can be closer, and ties keep the first: the same choice
        q = self.cluster_leaf_next[q]
    if best != -1:
        leaf_remove(self, best)
        push_insert(self, merge_clusters(self, c, best))
        return 0
    leaf_link(self, L, c)
    # kd splits only serve merges; in a full-detail region they would only make
    # the home boxes small, so that singletons leave them (and churn) every step
    if self.node_count[L] > self.leaf_size and self.region_max_size[self.cluster_region[c]] > 1 \
            and self.node_count[L] >= 2 * self.node_split[L]:
        leaf_split(self, L)
    return 0


cdef void quickselect_rows(HybridIndex self, Py_ssize_t a, Py_ssize_t b, Py_ssize_t k,
                           Py_ssize_t ax) noexcept:
    """Reorder ``work_ids[a:b]`` (rows) so that ``work_ids[k]`` holds the k-th smallest
    along ``ax`` (the rest: smaller before, larger after)."""
    cdef Py_ssize_t lo = a, hi = b - 1, i, j
    cdef double pivot
    cdef i64 tmp
    while lo < hi:
        pivot = self.bound_pos[self.work_ids[(lo + hi) // 2], ax]
        i = lo
        j = hi
        while i <= j:
            while self.bound_pos[self.work_ids[i], ax] < pivot:
                i += 1
            while self.bound_pos[self.work_ids[j], ax] > pivot:
                j -= 1
            if i <= j:
                tmp = self.work_ids[i]
                self.work_ids[i] = self.work_ids[j]
                self.work_ids[j] = tmp
                i += 1
                j -= 1
        if k <= j:
            hi = j
        elif k >= i:
            lo = i
        else:
            break


cdef int split_cluster(HybridIndex self, i64 c, const i64* rows=NULL) except -1:
    """Split ``c`` (in no leaf) at the median of its longest axis until within limits.

    ``rows``: its members (``cluster_count[c]`` rows, in any order) if the
    caller gathered them, else they are read by walking its member list.
    """
    cdef i64 r = self.cluster_region[c], i, s
    cdef Py_ssize_t cnt = self.cluster_count[c], k, a, b, t, j, ax, top, mid
    cdef Py_ssize_t lo_st[MAXSTACK]
    cdef Py_ssize_t hi_st[MAXSTACK]
    cdef double ext, bext, x
    cdef double lo_ax[3]
    cdef double hi_ax[3]
    cdef bint first = True
    cdef i64 parts = 0
    reserve_work(self, cnt)
    if rows != NULL:
        for k in range(cnt):
            self.work_ids[k] = rows[k]
    else:
        i = self.cluster_first_member[c]
        k = 0
        while i != -1:
            self.work_ids[k] = i
            k += 1
            i = self.member_next[i]
    top = 0
    lo_st[0] = 0
    hi_st[0] = cnt
    top = 1
    while top > 0:
        top -= 1
        a = lo_st[top]
        b = hi_st[top]
        # the extents on every axis in one pass over the rows (a row's d
        # coordinates share a cache line; a pass per axis read each row d times)
        for j in range(self.d):
            lo_ax[j] = INFINITY
            hi_ax[j] = -INFINITY
        for t in range(a, b):
            if first and t + _PREFETCH_AHEAD < b:
                # the first pass meets every row: bring in what the later passes read
                i = self.work_ids[t + _PREFETCH_AHEAD]
                __builtin_prefetch(&self.bound_pos[i, 0])
                __builtin_prefetch(&self.bound_mass[i])
                __builtin_prefetch(&self.bound_vel[i, 0])
                prefetch_for_write(&self.member_slot[i], 1)
                prefetch_for_write(&self.member_next[i], 1)
                prefetch_for_write(&self.member_prev[i], 1)
            i = self.work_ids[t]
            for j in range(self.d):
                x = self.bound_pos[i, j]
                lo_ax[j] = min(lo_ax[j], x)
                hi_ax[j] = max(hi_ax[j], x)
        bext = -1.0
        ax = 0
        for j in range(self.d):
            ext = hi_ax[j] - lo_ax[j]
            if ext > bext:
                bext = ext
                ax = j
        # pieces as narrow as a merge may make (merge breadth <= B): room to spread again
        if (b - a <= self.region_max_size[r] and bext <= self.region_merge_breadth[r]) \
                or b - a == 1 or top + 2 > MAXSTACK:
            s = c if first else cluster_new(self, r)
            first = False
            self.cluster_first_member[s] = self.work_ids[a]
            for t in range(a, b):
                self.member_slot[self.work_ids[t]] = s
                self.member_next[self.work_ids[t]] = self.work_ids[t + 1] if t + 1 < b else -1
                self.member_prev[self.work_ids[t]] = self.work_ids[t - 1] if t > a else -1
            self.cluster_last_member[s] = self.work_ids[b - 1]
            # the list just linked, in the same order, but read from work_ids: the
            # rows' loads do not wait on each other as a walk of member_next does
            cluster_recompute_rows(self, s, &self.work_ids[a], b - a)
            push_insert(self, s)
            parts += 1
            continue
        mid = (a + b) // 2
        quickselect_rows(self, a, b, mid, ax)
        lo_st[top] = mid
        hi_st[top] = b
        lo_st[top + 1] = a
        hi_st[top + 1] = mid
        top += 2
    self.n_splits += parts - 1
    self.version += 1
    return 0
