"""Room: the sparse cell hash (included by ``_cluster.pyx``).

Holds: ``cell_keys``, ``cell_root``, ``cell_state`` and the counts ``h_cap``,
``h_used``, ``h_tomb`` of :class:`HybridIndex`; the key of a cluster's cell.

A cell is keyed by ``KW`` int64 words ``(region, mass bin, ix, iy, iz)``: the
region, the log-spaced mass bin ``floor(log m / log q)`` and the grid cell
``floor(x / h)`` of the cluster's centre of mass (``iz = 0`` in 2-D). Only
cells whose kd-tree holds a cluster are stored (I5), so memory follows the
occupied space, not the bounding box of the run.

Invariants:

- open addressing with linear probing from ``hash_key(key) & (h_cap - 1)``;
  ``h_cap`` is a power of two and at least one slot is never used (state 0),
  so every probe ends;
- a deleted cell leaves a tombstone (state 2) so that later keys on its probe
  path are still found; ``cell_put`` rehashes (dropping the tombstones)
  before live cells plus tombstones pass half the capacity, growing it so
  the live cells fill at most a quarter;
- ``cell_root[s]`` is the root node of the cell in slot ``s``, whose
  ``node_key`` equals ``cell_keys[s]``.
"""


cdef double COORD_CLAMP = 4.0e18


cdef inline i64 cell_coord(double x, double h) noexcept nogil:
    """Grid cell of ``x``: the ``q`` with ``q * h <= x < (q + 1) * h`` as computed in floats.

    The products are what the home boxes store, so the two tests always agree.
    """
    cdef double q = floor(x / h)
    if q > COORD_CLAMP:
        return <i64>COORD_CLAMP
    elif q < -COORD_CLAMP:
        return <i64>(-COORD_CLAMP)
    if x < q * h:
        q -= 1.0
    elif x >= (q + 1.0) * h:
        q += 1.0
    return <i64>q


cdef inline i64 mass_bin(double m, double logq) noexcept nogil:
    """Log-spaced mass bin ``floor(log(m) / log(q))``; one bin when logq == 0 (q = inf)."""
    if logq == 0.0:
        return 0
    return <i64>floor(log(m) / logq)


cdef inline u64 mix64(u64 z) noexcept nogil:
    z = (z ^ (z >> 30)) * <u64>0xbf58476d1ce4e5b9ULL
    z = (z ^ (z >> 27)) * <u64>0x94d049bb133111ebULL
    return z ^ (z >> 31)


cdef inline u64 hash_key(const i64* k) noexcept nogil:
    cdef u64 h = <u64>0x9E3779B97F4A7C15ULL
    cdef int t
    for t in range(KW):
        h = mix64(h ^ (<u64>k[t] + <u64>(t + 1) * <u64>0x9E3779B97F4A7C15ULL))
    return h


cdef void cell_key_of(HybridIndex self, i64 c, i64* key) noexcept:
    cdef i64 r = self.cluster_region[c]
    cdef Py_ssize_t j
    key[0] = r
    key[1] = mass_bin(self.cluster_mass[c], self.region_log_mass_ratio[r])
    key[2] = 0
    key[3] = 0
    key[4] = 0
    for j in range(self.d):
        key[2 + j] = cell_coord(self.cluster_pos[c, j], self.region_cell_size[r])


cdef Py_ssize_t cell_find(HybridIndex self, const i64* key) noexcept:
    cdef Py_ssize_t mask = self.h_cap - 1
    cdef Py_ssize_t s = <Py_ssize_t>(hash_key(key) & <u64>mask)
    cdef int t
    cdef bint same
    while True:
        if self.cell_state[s] == 0:
            return -1
        if self.cell_state[s] == 1:
            same = True
            for t in range(KW):
                if self.cell_keys[s, t] != key[t]:
                    same = False
                    break
            if same:
                return s
        s = (s + 1) & mask


cdef int cell_put(HybridIndex self, const i64* key, i64 val) except -1:
    """Insert a key known to be absent."""
    cdef Py_ssize_t cap = self.h_cap, s, mask
    cdef int t
    if 2 * (self.h_used + self.h_tomb + 1) > cap:
        while 4 * (self.h_used + 1) > cap:
            cap *= 2
        cell_rehash(self, cap)
    mask = self.h_cap - 1
    s = <Py_ssize_t>(hash_key(key) & <u64>mask)
    while self.cell_state[s] == 1:
        s = (s + 1) & mask
    if self.cell_state[s] == 2:
        self.h_tomb -= 1
    for t in range(KW):
        self.cell_keys[s, t] = key[t]
    self.cell_root[s] = val
    self.cell_state[s] = 1
    self.h_used += 1
    return 0


cdef void cell_delete(HybridIndex self, const i64* key) noexcept:
    cdef Py_ssize_t s = cell_find(self, key)
    if s >= 0:
        self.cell_state[s] = 2
        self.cell_root[s] = -1
        self.h_used -= 1
        self.h_tomb += 1


cdef int cell_rehash(HybridIndex self, Py_ssize_t cap) except -1:
    old_key = np.asarray(self.cell_keys)
    old_val = np.asarray(self.cell_root)
    old_state = np.asarray(self.cell_state)
    cdef i64[:, ::1] ok = old_key
    cdef i64[::1] ov = old_val
    cdef signed char[::1] ost = old_state
    cdef Py_ssize_t s, t, mask = cap - 1, oc = ost.shape[0]
    self.cell_keys = np.zeros((cap, KW), dtype=np.int64)
    self.cell_root = np.full(cap, -1, dtype=np.int64)
    self.cell_state = np.zeros(cap, dtype=np.int8)
    self.h_cap = cap
    self.h_tomb = 0
    for s in range(oc):
        if ost[s] != 1:
            continue
        t = <Py_ssize_t>(hash_key(&ok[s, 0]) & <u64>mask)
        while self.cell_state[t] != 0:
            t = (t + 1) & mask
        self.cell_keys[t, :] = ok[s, :]
        self.cell_root[t] = ov[s]
        self.cell_state[t] = 1
    return 0
