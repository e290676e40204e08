"""Room: inspection and checks from scratch (included by ``_cluster.pyx``).

Nothing here changes the index. ``rows_of_slots`` gathers the rows of
picked clusters (for the member colliders); ``list_owner_errors`` and
``tree_structure_errors`` walk the member lists and the cells and trees to
verify I1, I4 and I5 (``slodpy.slod.ClusterIndex.check`` compares the rest
against NumPy recomputations); ``leaf_boxes`` lists the kd leaves for drawing.
"""


cdef object rows_of_slots(HybridIndex self, const unsigned char[::1] mask):
    """Rows of the members of every alive slot ``s`` with ``mask[s]``, each once.

    Walks the member lists of the slots picked when they hold few of the
    particles; when they hold more than an eighth, one sequential pass
    over the labels is cheaper than chasing the lists through memory
    (then the rows come out increasing, else slot by slot).
    """
    cdef Py_ssize_t s, k = 0, total = 0, su = min(self.s_used, mask.shape[0])
    cdef i64 i, c
    for s in range(su):
        if mask[s] and self.cluster_alive[s]:
            total += self.cluster_count[s]
    out = np.empty(total, dtype=np.int64)
    cdef i64[::1] o = out
    cdef i64[::1] lab = self.member_slot
    if 8 * total > self.n:
        with nogil:
            for i in range(self.n):
                if k == total:
                    break
                c = lab[i]
                o[k] = i  # no branch on the mask: kept only if the slot is picked
                if c < su:
                    k += <Py_ssize_t>(mask[c] != 0)
        return out
    for s in range(su):
        if mask[s] and self.cluster_alive[s]:
            i = self.cluster_first_member[s]
            while i != -1:
                o[k] = i
                k += 1
                i = self.member_next[i]
    return out


cdef object list_owner_errors(HybridIndex self):
    """Owner slot of each particle found by walking every member list (-1: none).

    Returns ``(owner, error)``; error is a message if a list is corrupt (count,
    tail, or a back link ``member_prev`` that is not the previous member).
    """
    owner = np.full(self.n, -1, dtype=np.int64)
    cdef i64[::1] ow = owner
    cdef Py_ssize_t s, steps
    cdef i64 i, last
    for s in range(self.s_used):
        if not self.cluster_alive[s]:
            continue
        i = self.cluster_first_member[s]
        steps = 0
        last = -1
        while i != -1:
            if i < 0 or i >= self.n:
                return owner, f"slot {s}: member index {i} out of range"
            if self.member_prev[i] != last:
                return owner, (f"slot {s}: member {i} links back to {self.member_prev[i]}, "
                               f"not {last}")
            if ow[i] != -1:
                return owner, f"particle {i} is in the lists of slots {ow[i]} and {s}"
            ow[i] = s
            steps += 1
            last = i
            if steps > self.cluster_count[s]:
                return owner, f"slot {s}: list longer than its count {self.cluster_count[s]}"
            i = self.member_next[i]
        if steps != self.cluster_count[s]:
            return owner, f"slot {s}: list has {steps} members, count says {self.cluster_count[s]}"
        if last != self.cluster_last_member[s]:
            return owner, (f"slot {s}: tail {self.cluster_last_member[s]} is not the last "
                           f"member {last}")
    return owner, ""


cdef object _leaf_geometry_error(HybridIndex self, i64 c, i64 x, Py_ssize_t hs, i64 r):
    """Where cluster ``c`` of leaf ``x`` (cell ``hs``, region ``r``) must lie; '' if it does."""
    cdef Py_ssize_t j
    cdef double v, h = self.region_cell_size[r]
    if mass_bin(self.cluster_mass[c], self.region_log_mass_ratio[r]) != self.cell_keys[hs, 1]:
        return f"slot {c}: mass {self.cluster_mass[c]} not in the cell's mass bin"
    for j in range(self.d):
        v = self.cluster_pos[c, j]
        if cell_coord(v, h) != self.cell_keys[hs, 2 + j]:
            return f"slot {c}: centre of mass outside its grid cell"
        if not (self.node_lo[x, j] <= v < self.node_hi[x, j]):
            return f"slot {c}: centre of mass outside its kd leaf {x}"
        if self.cluster_home_lo[c, j] != max(self.cell_keys[hs, 2 + j] * h, self.node_lo[x, j]) \
                or self.cluster_home_hi[c, j] != min((self.cell_keys[hs, 2 + j] + 1.0) * h,
                                                     self.node_hi[x, j]):
            return f"slot {c}: stale home box"
    return ""


cdef object tree_structure_errors(HybridIndex self, bint geometry):
    """Check the grid and kd-trees (I4, I5); return '' or the first violation.

    With ``geometry`` False only the links are checked (cells, nodes, leaf
    lists, counts), not where the centres of mass lie, and clusters out of
    the tree (queued for :meth:`maintain`) are allowed: what holds between
    any two calls, not only after :meth:`maintain`.
    """
    cdef Py_ssize_t hs, t, seen_nodes = 0, seen_clusters = 0
    cdef i64 root, x, c, prev, cnt, r
    cdef int full
    stack = []
    for hs in range(self.h_cap):
        if self.cell_state[hs] != 1:
            continue
        root = self.cell_root[hs]
        if root < 0 or not self.node_alive[root]:
            return f"cell {list(self.cell_keys[hs])} points to a dead node {root}"
        if self.node_parent[root] != -1:
            return f"cell root {root} has a parent"
        for t in range(KW):
            if self.node_key[root, t] != self.cell_keys[hs, t]:
                return f"root {root} key differs from its cell's"
        if cell_find(self, &self.cell_keys[hs, 0]) != hs:
            return f"cell {list(self.cell_keys[hs])} not found by its own key"
        r = self.cell_keys[hs, 0]
        stack = [root]
        while stack:
            x = stack.pop()
            seen_nodes += 1
            if self.node_left[x] != -1:
                for c in (self.node_left[x], self.node_right[x]):
                    if c < 0 or not self.node_alive[c] or self.node_parent[c] != x:
                        return f"node {x}: bad child {c}"
                    stack.append(c)
                if self.node_first_cluster[x] != -1 or self.node_first_full[x] != -1 \
                        or self.node_count[x] != 0:
                    return f"internal node {x} holds clusters"
                continue
            if self.node_count[x] <= 0:
                return f"empty leaf {x} kept"
            cnt = 0
            for full in range(2):
                c = leaf_head(self, x, full)
                prev = -1
                while c != -1:
                    if not self.cluster_alive[c]:
                        return f"leaf {x} lists dead slot {c}"
                    if self.cluster_leaf[c] != x or self.cluster_leaf_prev[c] != prev:
                        return f"slot {c}: leaf/prev links inconsistent"
                    if self.cluster_region[c] != r:
                        return (f"slot {c} of region {self.cluster_region[c]} in a cell of "
                                f"region {r}")
                    if bool(self.cluster_flags[c] & FLAG_FULL) != bool(full):
                        return f"slot {c}: FLAG_FULL does not say which leaf list holds it"
                    if full and self.cluster_count[c] < self.region_max_size[r]:
                        return (f"slot {c}: in the full list with {self.cluster_count[c]} of "
                                f"{self.region_max_size[r]} members")
                    if geometry:
                        err = _leaf_geometry_error(self, c, x, hs, r)
                        if err:
                            return err
                    cnt += 1
                    prev = c
                    c = self.cluster_leaf_next[c]
                    if cnt > self.n_clusters:
                        return f"leaf {x}: cluster list cycles"
            if cnt != self.node_count[x]:
                return f"leaf {x}: count {self.node_count[x]} but lists {cnt}"
            seen_clusters += cnt
    if seen_nodes != self.n_nodes:
        return f"{self.n_nodes} nodes alive but {seen_nodes} reachable from cells"
    cnt = self.n_clusters if geometry else self.n_clusters - self.pending()
    if seen_clusters != cnt:
        return f"{cnt} clusters alive (and in the tree) but {seen_clusters} in leaves"
    cnt = 0
    for hs in range(self.h_cap):
        cnt += self.cell_state[hs] == 1
    if cnt != self.h_used:
        return f"hash says {self.h_used} cells, holds {cnt}"
    return ""


cdef object leaf_boxes(HybridIndex self):
    """Every kd leaf as ``(region, mass_bin, cell (3,), lo (d,), hi (d,), n_clusters)``.

    ``lo``/``hi`` are the leaf's kd bounds (-inf/inf where only the grid
    cell bounds it).
    """
    out = []
    cdef Py_ssize_t x
    cdef i64 y
    for x in range(self.nd_used):
        if not self.node_alive[x] or self.node_left[x] != -1:
            continue
        y = x
        while self.node_parent[y] != -1:
            y = self.node_parent[y]
        out.append((int(self.node_key[y, 0]), int(self.node_key[y, 1]),
                    np.asarray(self.node_key[y, 2:]).copy(),
                    np.asarray(self.node_lo[x]).copy(), np.asarray(self.node_hi[x]).copy(),
                    int(self.node_count[x])))
    return out
