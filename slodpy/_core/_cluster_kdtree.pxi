"""Room: the kd node pool and the trees below the cells (included by ``_cluster.pyx``).

Holds: the ``node_*`` fields, ``nd_used``/``n_nodes``, and where each cluster
sits (``cluster_leaf``, the leaf lists ``cluster_leaf_prev/next``, the home
boxes ``cluster_home_lo/hi``).

Each stored cell is the root of a kd-tree whose leaves hold clusters in two
doubly linked lists: the merge candidates (``node_first_cluster``) and the
full clusters (``node_first_full``, flag ``FLAG_FULL``: linked there when they
hold their region's K members, so no insert walks them; a heap of coincident
particles, which no split can separate, would otherwise cost a walk of the
whole leaf per insert). Split rule: a leaf holding more than ``leaf_size``
clusters is split on the axis of largest spread of their centres, at the
median centre (the next larger value if the median equals the smallest, so
both sides get one); left holds ``x[axis] < split``. A leaf whose centres all
coincide is left as it is, and tried again only once it holds twice as many
(a leaf's ``node_split`` holds its count at the failed try, 0 if none). In a
full-detail region (K = 1) leaves are never split: kd splits only serve
merges, and small home boxes would make singletons leave them (and churn)
every step.

Invariants:

- a cluster in a leaf is in exactly one of its lists; one in the full list
  holds at least its region's K members (``leaf_relist`` moves it back when
  deaths or a larger K leave it room); one in the candidate list may be full
  too (it then fails ``may_merge``): the full list only saves walks;
- ``node_lo/hi`` of a node is its parent's box cut by the parent's split
  (roots: infinite; their cell bounds them through the home boxes);
- no leaf is empty: ``leaf_remove`` prunes an emptied leaf, its sibling
  taking the parent's place (its box and every box below re-derived and the
  clusters below re-homed); an emptied root deletes its cell (I5);
- a cluster's home box is ``max(cell lo, leaf lo) .. min(cell hi, leaf hi)``
  of its leaf, refreshed whenever that leaf's box changes, so
  ``left_home`` tests membership of the leaf without walking the tree.
"""


cdef int cmp_double(const void* a, const void* b) noexcept nogil:
    cdef double x = (<const double*>a)[0]
    cdef double y = (<const double*>b)[0]
    return (x > y) - (x < y)


cdef int alloc_nodes(HybridIndex self, Py_ssize_t cap) except -1:
    cdef Py_ssize_t d = self.d
    if self.node_cap == 0:
        self.node_free = np.zeros(cap, dtype=np.int64)
        self.node_parent = np.full(cap, -1, dtype=np.int64)
        self.node_left = np.full(cap, -1, dtype=np.int64)
        self.node_right = np.full(cap, -1, dtype=np.int64)
        self.node_axis = np.zeros(cap, dtype=np.int64)
        self.node_first_cluster = np.full(cap, -1, dtype=np.int64)
        self.node_first_full = np.full(cap, -1, dtype=np.int64)
        self.node_count = np.zeros(cap, dtype=np.int64)
        self.node_split = np.zeros(cap)
        self.node_lo = np.zeros((cap, d))
        self.node_hi = np.zeros((cap, d))
        self.node_key = np.zeros((cap, KW), dtype=np.int64)
        self.node_alive = np.zeros(cap, dtype=np.uint8)
    else:
        self.node_free = _grow(self.node_free, cap, 0)
        self.node_parent = _grow(self.node_parent, cap, -1)
        self.node_left = _grow(self.node_left, cap, -1)
        self.node_right = _grow(self.node_right, cap, -1)
        self.node_axis = _grow(self.node_axis, cap, 0)
        self.node_first_cluster = _grow(self.node_first_cluster, cap, -1)
        self.node_first_full = _grow(self.node_first_full, cap, -1)
        self.node_count = _grow(self.node_count, cap, 0)
        self.node_split = _grow(self.node_split, cap, 0.0)
        self.node_lo = _grow(self.node_lo, cap, 0.0)
        self.node_hi = _grow(self.node_hi, cap, 0.0)
        self.node_key = _grow(self.node_key, cap, 0)
        self.node_alive = _grow(self.node_alive, cap, 0)
    self.node_cap = cap
    return 0


cdef i64 node_new(HybridIndex self) except -1:
    cdef i64 x
    cdef Py_ssize_t j
    if self.node_free_top > 0:
        self.node_free_top -= 1
        x = self.node_free[self.node_free_top]
    else:
        if self.nd_used == self.node_cap:
            alloc_nodes(self, 2 * self.node_cap)
        x = self.nd_used
        self.nd_used += 1
    self.node_alive[x] = 1
    self.node_parent[x] = -1
    self.node_left[x] = -1
    self.node_right[x] = -1
    self.node_first_cluster[x] = -1
    self.node_first_full[x] = -1
    self.node_count[x] = 0
    self.node_split[x] = 0.0  # a leaf's: clusters it held when it last failed to split
    for j in range(self.d):
        self.node_lo[x, j] = -INFINITY
        self.node_hi[x, j] = INFINITY
    self.n_nodes += 1
    return x


cdef void node_release(HybridIndex self, i64 x) noexcept:
    self.node_alive[x] = 0
    self.node_free[self.node_free_top] = x
    self.node_free_top += 1
    self.n_nodes -= 1


cdef void node_copy_box(HybridIndex self, i64 dst, i64 src) noexcept:
    cdef Py_ssize_t j
    for j in range(self.d):
        self.node_lo[dst, j] = self.node_lo[src, j]
        self.node_hi[dst, j] = self.node_hi[src, j]


cdef void node_refresh_children(HybridIndex self, i64 x) noexcept:
    """Re-derive the boxes below ``x`` from its box (after ``x`` grew)."""
    cdef i64 lc = self.node_left[x], rc = self.node_right[x], ax
    if lc == -1:
        return
    ax = self.node_axis[x]
    node_copy_box(self, lc, x)
    self.node_hi[lc, ax] = self.node_split[x]
    node_copy_box(self, rc, x)
    self.node_lo[rc, ax] = self.node_split[x]
    node_refresh_children(self, lc)
    node_refresh_children(self, rc)


cdef i64 tree_descend(HybridIndex self, i64 x, i64 c) noexcept:
    while self.node_left[x] != -1:
        if self.cluster_pos[c, self.node_axis[x]] < self.node_split[x]:
            x = self.node_left[x]
        else:
            x = self.node_right[x]
    return x


cdef inline bint is_full(HybridIndex self, i64 c) noexcept:
    """Does ``c`` hold its region's K members (so no cluster can merge into it)?"""
    return self.cluster_count[c] >= self.region_max_size[self.cluster_region[c]]


cdef inline i64 leaf_head(HybridIndex self, i64 L, bint full) noexcept:
    """First cluster of leaf ``L``'s full list (``full``) or candidate list; -1 if empty."""
    return self.node_first_full[L] if full else self.node_first_cluster[L]


cdef void list_push(HybridIndex self, i64 L, i64 c) noexcept:
    """Put ``c`` at the head of the list of ``L`` its fullness says (no count, no home)."""
    cdef i64 f
    if is_full(self, c):
        self.cluster_flags[c] |= FLAG_FULL
        f = self.node_first_full[L]
        self.node_first_full[L] = c
    else:
        self.cluster_flags[c] &= ~FLAG_FULL
        f = self.node_first_cluster[L]
        self.node_first_cluster[L] = c
    self.cluster_leaf_next[c] = f
    self.cluster_leaf_prev[c] = -1
    if f != -1:
        self.cluster_leaf_prev[f] = c


cdef void list_unlink(HybridIndex self, i64 c) noexcept:
    """Take ``c`` out of its leaf's list (no count, no pruning)."""
    cdef i64 L = self.cluster_leaf[c], p = self.cluster_leaf_prev[c], q = self.cluster_leaf_next[c]
    if p != -1:
        self.cluster_leaf_next[p] = q
    elif self.cluster_flags[c] & FLAG_FULL:
        self.node_first_full[L] = q
    else:
        self.node_first_cluster[L] = q
    if q != -1:
        self.cluster_leaf_prev[q] = p
    self.cluster_leaf_prev[c] = -1
    self.cluster_leaf_next[c] = -1
    self.cluster_flags[c] &= ~FLAG_FULL


cdef void leaf_link(HybridIndex self, i64 L, i64 c) noexcept:
    list_push(self, L, c)
    self.node_count[L] += 1
    self.cluster_leaf[c] = L
    set_home(self, c)


cdef void leaf_relist(HybridIndex self, i64 c) noexcept:
    """A cluster in a leaf's full list that has room again becomes a merge candidate."""
    if (self.cluster_flags[c] & FLAG_FULL) and not is_full(self, c):
        list_unlink(self, c)
        list_push(self, self.cluster_leaf[c], c)


cdef void relist_region(HybridIndex self, i64 r) noexcept:
    """After region ``r``'s K grew: every full-listed cluster of it with room is relisted."""
    cdef Py_ssize_t s
    for s in range(self.s_used):
        if self.cluster_alive[s] and self.cluster_leaf[s] != -1 \
                and self.cluster_region[s] == r:
            leaf_relist(self, s)


cdef void set_home(HybridIndex self, i64 c) noexcept:
    """Home box of ``c``: its kd leaf's box cut by its grid cell's."""
    cdef i64 L = self.cluster_leaf[c]
    cdef double h = self.region_cell_size[self.cluster_region[c]], q
    cdef Py_ssize_t j
    for j in range(self.d):
        q = <double>self.cluster_cell[c, j]
        self.cluster_home_lo[c, j] = max(q * h, self.node_lo[L, j])
        self.cluster_home_hi[c, j] = min((q + 1.0) * h, self.node_hi[L, j])


cdef void rehome_below(HybridIndex self, i64 x) noexcept:
    """Refresh the home boxes of every cluster below node ``x``."""
    cdef i64 c
    cdef int full
    if self.node_left[x] != -1:
        rehome_below(self, self.node_left[x])
        rehome_below(self, self.node_right[x])
        return
    for full in range(2):
        c = leaf_head(self, x, full)
        while c != -1:
            set_home(self, c)
            c = self.cluster_leaf_next[c]


cdef void leaf_remove(HybridIndex self, i64 c) noexcept:
    """Take cluster ``c`` out of its leaf; prune the leaf (and cell) if left empty."""
    cdef i64 L = self.cluster_leaf[c]
    list_unlink(self, c)
    self.cluster_leaf[c] = -1
    self.node_count[L] -= 1
    if self.node_count[L] == 0:
        leaf_prune(self, L)


cdef void leaf_prune(HybridIndex self, i64 L) noexcept:
    """Remove the empty leaf ``L``: its sibling takes the parent's place."""
    cdef i64 P = self.node_parent[L], S, G
    cdef int t
    if P == -1:
        cell_delete(self, &self.node_key[L, 0])
        node_release(self, L)
        return
    S = self.node_left[P] if self.node_right[P] == L else self.node_right[P]
    G = self.node_parent[P]
    self.node_parent[S] = G
    if G == -1:
        for t in range(KW):
            self.node_key[S, t] = self.node_key[P, t]
        self.cell_root[cell_find(self, &self.node_key[S, 0])] = S
    elif self.node_left[G] == P:
        self.node_left[G] = S
    else:
        self.node_right[G] = S
    node_copy_box(self, S, P)
    node_refresh_children(self, S)
    rehome_below(self, S)
    node_release(self, L)
    node_release(self, P)


cdef int leaf_split(HybridIndex self, i64 L) except -1:
    """Split a leaf holding more than ``leaf_size`` clusters at the median CoM."""
    cdef Py_ssize_t m = self.node_count[L], k, j, best_j = -1
    cdef i64 c, left, right
    cdef double lo, hi, spread, best = 0.0, v, v0, x
    cdef int full
    reserve_work(self, m)
    k = 0
    for full in range(2):  # the candidates, then the full ones
        c = leaf_head(self, L, full)
        while c != -1:
            self.work_ids[k] = c
            k += 1
            c = self.cluster_leaf_next[c]
    for j in range(self.d):
        lo = INFINITY
        hi = -INFINITY
        for k in range(m):
            x = self.cluster_pos[self.work_ids[k], j]
            lo = min(lo, x)
            hi = max(hi, x)
        spread = hi - lo
        if spread > best:
            best = spread
            best_j = j
    if best_j < 0:
        # all centres coincide: cannot be separated. Remembered, so the next try
        # waits until the leaf has doubled (a heap of coincident particles would
        # otherwise cost a walk of the whole leaf at every insert: O(n^2))
        self.node_split[L] = m
        return 0
    for k in range(m):
        self.work_values[k] = self.cluster_pos[self.work_ids[k], best_j]
    qsort(&self.work_values[0], m, sizeof(double), cmp_double)
    v0 = self.work_values[0]
    v = self.work_values[m // 2]
    if v == v0:
        for k in range(m):
            if self.work_values[k] > v0:
                v = self.work_values[k]
                break
    left = node_new(self)
    right = node_new(self)
    self.node_parent[left] = L
    self.node_parent[right] = L
    node_copy_box(self, left, L)
    node_copy_box(self, right, L)
    self.node_hi[left, best_j] = v
    self.node_lo[right, best_j] = v
    self.node_left[L] = left
    self.node_right[L] = right
    self.node_axis[L] = best_j
    self.node_split[L] = v
    self.node_first_cluster[L] = -1
    self.node_first_full[L] = -1
    self.node_count[L] = 0
    for k in range(m):
        c = self.work_ids[k]
        if self.cluster_pos[c, best_j] < v:
            leaf_link(self, left, c)
        else:
            leaf_link(self, right, c)
    if self.node_count[left] > self.leaf_size:
        leaf_split(self, left)
    if self.node_count[right] > self.leaf_size:
        leaf_split(self, right)
    return 0
