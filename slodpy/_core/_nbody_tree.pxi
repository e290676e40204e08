"""Room of ``_nbody.pyx``: Morton keys and the octree (included, textually).

Holds ``morton_keys`` (21 bits per axis over the bodies' box, the order the
tree sorts bodies in) and ``Tree`` (flat arrays in depth-first preorder,
built from the sorted keys, with the moments of every node).

Invariants: those of the module docstring's "Tree invariants" (node ``k``
owns bodies ``[start[k], end[k])``, ``k + 1`` is its first child and
``next[k]`` skips its subtree, leaves hold ``<= leaf_size`` bodies unless
their keys are equal, moments about the centre of mass, ``bmax`` bounds the
distance from ``com`` to any body of the node).
"""


# --------------------------------------------------------------------------
# Morton keys and the tree
# --------------------------------------------------------------------------

def morton_keys(const double[::1] x, const double[::1] y, const double[::1] z,
                double lo0, double lo1, double lo2, double scale, int nthreads):
    """63-bit Morton keys: each axis quantized to ``floor((x - lo) * scale)``, 21 bits.

    Out-of-range coordinates are clipped into the box, so any point (also a
    target outside the sources' box) gets a valid key.
    """
    cdef int64_t n = x.shape[0], i
    keys_arr = np.empty(n, dtype=np.uint64)
    cdef uint64_t[::1] keys = keys_arr
    cdef double top = <double>((1 << MAXLEVEL) - 1)
    cdef double qx, qy, qz
    for i in prange(n, nogil=True, num_threads=nthreads, schedule='static'):
        qx = min(max((x[i] - lo0) * scale, 0.0), top)
        qy = min(max((y[i] - lo1) * scale, 0.0), top)
        qz = min(max((z[i] - lo2) * scale, 0.0), top)
        keys[i] = (slod_spread3(<uint64_t>qx) << 2) | (slod_spread3(<uint64_t>qy) << 1) \
            | slod_spread3(<uint64_t>qz)
    return keys_arr


# digits of sort_keys: 11 bits, six passes cover the 63-bit keys
cdef enum:
    RADIX_BITS = 8
    RADIX = 256
    RADIX_PASSES = 8


def sort_keys(const uint64_t[::1] keys):
    """Stable sort of 64-bit keys (Morton keys use 63): ``(order, keys[order])``.

    The same ``order`` as ``np.argsort(keys, kind="stable")`` (a stable sort
    has one answer), by least-significant-digit radix sort of 8-bit digits
    over (key, index) pairs; a digit every key shares is skipped. Linear in
    ``n``: about half NumPy's time at 1e5-1e6 keys.
    """
    cdef int64_t n = keys.shape[0], i
    order_arr = np.empty(n, dtype=np.int64)
    sorted_arr = np.empty(n, dtype=np.uint64)
    if n == 0:
        return order_arr, sorted_arr
    pairs_arr = np.empty(4 * n, dtype=np.uint64)
    hist_arr = np.zeros(RADIX_PASSES * RADIX, dtype=np.int64)
    cdef int64_t[::1] order = order_arr, hist = hist_arr
    cdef uint64_t[::1] out = sorted_arr, pairs = pairs_arr
    cdef uint64_t *res
    with nogil:
        res = _radix_sort(&keys[0], n, &pairs[0], &hist[0])
        for i in range(n):
            out[i] = res[2 * i]
            order[i] = <int64_t>res[2 * i + 1]
    return order_arr, sorted_arr


cdef uint64_t *_radix_sort(const uint64_t *keys, int64_t n, uint64_t *pairs,
                           int64_t *hist) noexcept nogil:
    # pairs: 4 n (two buffers of n (key, index) pairs); hist: RADIX_PASSES x
    # RADIX zeros. Returns the buffer holding the sorted pairs.
    cdef int64_t i, s, c, dst
    cdef int d, shift
    cdef uint64_t kv
    cdef int64_t *h
    cdef uint64_t *src = pairs
    cdef uint64_t *dstp = pairs + 2 * n
    cdef uint64_t *tmp
    for i in range(n):
        kv = keys[i]
        src[2 * i] = kv
        src[2 * i + 1] = <uint64_t>i
        for d in range(RADIX_PASSES):
            hist[d * RADIX + <int64_t>((kv >> (RADIX_BITS * d)) & (RADIX - 1))] += 1
    for d in range(RADIX_PASSES):
        shift = RADIX_BITS * d
        h = hist + d * RADIX
        if h[(keys[0] >> shift) & (RADIX - 1)] == n:
            continue   # every key has this digit
        s = 0
        for c in range(RADIX):
            i = h[c]
            h[c] = s
            s += i
        for i in range(n):
            kv = src[2 * i]
            c = (kv >> shift) & (RADIX - 1)
            dst = h[c]
            h[c] = dst + 1
            dstp[2 * dst] = kv
            dstp[2 * dst + 1] = src[2 * i + 1]
        tmp = src
        src = dstp
        dstp = tmp
    return src


def take(const double[::1] a, const int64_t[::1] idx, int nthreads):
    """``a[idx]`` (float64; every index must be in range: the caller's sort made them)."""
    cdef int64_t n = idx.shape[0], i
    out_arr = np.empty(n, dtype=np.float64)
    cdef double[::1] out = out_arr
    for i in prange(n, nogil=True, num_threads=nthreads, schedule='static'):
        out[i] = a[idx[i]]
    return out_arr


cdef class Tree:
    """A Barnes-Hut octree over bodies already in Morton order (see the module notes).

    Attributes are NumPy arrays, so the tree can be inspected and its
    invariants tested from Python.
    """
    cdef public object x, y, z, m, e2, start, end, next, leaf
    cdef public object mass, com, lo, hi, size, delta, bmax, e2max, quad
    cdef public int64_t n_nodes, leaf_size, depth

    # build state
    cdef const uint64_t[::1] _keys
    cdef int64_t[::1] _start, _end, _next
    cdef unsigned char[::1] _leaf
    cdef int64_t _count

    def __init__(self, x, y, z, m, e2, keys, int64_t leaf_size):
        cdef int64_t n = len(x)
        self.x, self.y, self.z, self.m, self.e2 = x, y, z, m, e2
        self.leaf_size = leaf_size
        cap = max(2 * n, 1)
        self.start = np.zeros(cap, dtype=np.int64)
        self.end = np.zeros(cap, dtype=np.int64)
        self.next = np.zeros(cap, dtype=np.int64)
        self.leaf = np.zeros(cap, dtype=np.uint8)
        self._keys = keys
        self._start = self.start
        self._end = self.end
        self._next = self.next
        self._leaf = self.leaf
        self._count = 0
        self.depth = 0
        if n > 0:
            with nogil:
                self._build(0, n, 0)
        self.n_nodes = self._count
        for name in ("start", "end", "next", "leaf"):
            setattr(self, name, getattr(self, name)[:self.n_nodes].copy())
        self._start = self.start
        self._end = self.end
        self._next = self.next
        self._leaf = self.leaf
        self._moments()

    cdef void _build(self, int64_t lo, int64_t hi, int64_t level) noexcept nogil:
        cdef int64_t node = self._count, a, b, mid, digit, c
        cdef uint64_t diff, d0
        cdef int shift
        self._count += 1
        self._start[node] = lo
        self._end[node] = hi
        if level > self.depth:
            self.depth = level
        diff = self._keys[lo] ^ self._keys[hi - 1]
        if hi - lo <= self.leaf_size or diff == 0:
            self._leaf[node] = 1
            self._next[node] = self._count
            return
        # the highest 3-bit digit where the keys differ; the sorted keys share
        # every digit above it, so children are the runs of equal digit there
        shift = ((63 - slod_clz64(diff)) // 3) * 3
        a = lo
        while a < hi:
            digit = (self._keys[a] >> shift) & 7
            # first index in [a, hi) whose digit exceeds this one (binary search)
            b = a + 1
            c = hi
            while b < c:
                mid = (b + c) // 2
                d0 = (self._keys[mid] >> shift) & 7
                if <int64_t>d0 > digit:
                    c = mid
                else:
                    b = mid + 1
            self._build(a, b, level + 1)
            a = b
        self._next[node] = self._count

    def _moments(self):
        cdef int64_t nn = self.n_nodes, k, i, c
        self.mass = np.zeros(nn)
        self.com = np.zeros((nn, 3))
        self.lo = np.zeros((nn, 3))
        self.hi = np.zeros((nn, 3))
        self.size = np.zeros(nn)
        self.delta = np.zeros(nn)
        self.bmax = np.zeros(nn)
        self.e2max = np.zeros(nn)
        self.quad = np.zeros((6, nn))   # Q_xx, Q_yy, Q_zz, Q_xy, Q_xz, Q_yz
        cdef double[::1] M = self.mass, size = self.size, delta = self.delta
        cdef double[::1] bmax = self.bmax
        cdef double[::1] e2max = self.e2max
        cdef double[:, ::1] com = self.com, lo = self.lo, hi = self.hi, Q = self.quad
        cdef const double[::1] x = self.x, y = self.y, z = self.z, m = self.m, e2 = self.e2
        cdef double S[6]
        cdef double mt, cx, cy, cz, ux, uy, uz, tr, mc, b, corner
        cdef int j
        with nogil:
            # reverse preorder: every child is done before its parent
            for k in range(nn - 1, -1, -1):
                for j in range(6):
                    S[j] = 0.0
                if self._leaf[k]:
                    mt = 0.0
                    cx = 0.0
                    cy = 0.0
                    cz = 0.0
                    i = self._start[k]
                    lo[k, 0] = x[i]
                    lo[k, 1] = y[i]
                    lo[k, 2] = z[i]
                    hi[k, 0] = x[i]
                    hi[k, 1] = y[i]
                    hi[k, 2] = z[i]
                    e2max[k] = 0.0
                    for i in range(self._start[k], self._end[k]):
                        mt = mt + m[i]
                        cx = cx + m[i] * x[i]
                        cy = cy + m[i] * y[i]
                        cz = cz + m[i] * z[i]
                        lo[k, 0] = min(lo[k, 0], x[i])
                        lo[k, 1] = min(lo[k, 1], y[i])
                        lo[k, 2] = min(lo[k, 2], z[i])
                        hi[k, 0] = max(hi[k, 0], x[i])
                        hi[k, 1] = max(hi[k, 1], y[i])
                        hi[k, 2] = max(hi[k, 2], z[i])
                        e2max[k] = max(e2max[k], e2[i])
                    cx = _clamp(cx / mt, lo[k, 0], hi[k, 0])
                    cy = _clamp(cy / mt, lo[k, 1], hi[k, 1])
                    cz = _clamp(cz / mt, lo[k, 2], hi[k, 2])
                    for i in range(self._start[k], self._end[k]):
                        ux = x[i] - cx
                        uy = y[i] - cy
                        uz = z[i] - cz
                        S[0] += m[i] * ux * ux
                        S[1] += m[i] * uy * uy
                        S[2] += m[i] * uz * uz
                        S[3] += m[i] * ux * uy
                        S[4] += m[i] * ux * uz
                        S[5] += m[i] * uy * uz
                else:
                    mt = 0.0
                    cx = 0.0
                    cy = 0.0
                    cz = 0.0
                    c = k + 1
                    lo[k, 0] = lo[c, 0]
                    lo[k, 1] = lo[c, 1]
                    lo[k, 2] = lo[c, 2]
                    hi[k, 0] = hi[c, 0]
                    hi[k, 1] = hi[c, 1]
                    hi[k, 2] = hi[c, 2]
                    e2max[k] = 0.0
                    while c < self._next[k]:
                        mt = mt + M[c]
                        cx = cx + M[c] * com[c, 0]
                        cy = cy + M[c] * com[c, 1]
                        cz = cz + M[c] * com[c, 2]
                        for j in range(3):
                            lo[k, j] = min(lo[k, j], lo[c, j])
                            hi[k, j] = max(hi[k, j], hi[c, j])
                        e2max[k] = max(e2max[k], e2max[c])
                        c = self._next[c]
                    cx = _clamp(cx / mt, lo[k, 0], hi[k, 0])
                    cy = _clamp(cy / mt, lo[k, 1], hi[k, 1])
                    cz = _clamp(cz / mt, lo[k, 2], hi[k, 2])
                    # parallel-axis theorem: second moments of the children about this com
                    c = k + 1
                    while c < self._next[k]:
                        mc = M[c]
                        ux = com[c, 0] - cx
                        uy = com[c, 1] - cy
                        uz = com[c, 2] - cz
                        S[0] += _raw(Q, c, 0) + mc * ux * ux
                        S[1] += _raw(Q, c, 1) + mc * uy * uy
                        S[2] += _raw(Q, c, 2) + mc * uz * uz
                        S[3] += _raw(Q, c, 3) + mc * ux * uy
                        S[4] += _raw(Q, c, 4) + mc * ux * uz
                        S[5] += _raw(Q, c, 5) + mc * uy * uz
                        c = self._next[c]
                M[k] = mt
                com[k, 0] = cx
                com[k, 1] = cy
                com[k, 2] = cz
                size[k] = max(hi[k, 0] - lo[k, 0], max(hi[k, 1] - lo[k, 1], hi[k, 2] - lo[k, 2]))
                ux = cx - 0.5 * (lo[k, 0] + hi[k, 0])
                uy = cy - 0.5 * (lo[k, 1] + hi[k, 1])
                uz = cz - 0.5 * (lo[k, 2] + hi[k, 2])
                delta[k] = sqrt(ux * ux + uy * uy + uz * uz)
                # b_max (Salmon & Warren 1994): the largest distance from the com
                # to a body; exact in a leaf, above that the smaller of the
                # children's bound and the farthest corner of the tight box
                ux = max(cx - lo[k, 0], hi[k, 0] - cx)
                uy = max(cy - lo[k, 1], hi[k, 1] - cy)
                uz = max(cz - lo[k, 2], hi[k, 2] - cz)
                corner = sqrt(ux * ux + uy * uy + uz * uz)
                b = 0.0
                if self._leaf[k]:
                    for i in range(self._start[k], self._end[k]):
                        ux = x[i] - cx
                        uy = y[i] - cy
                        uz = z[i] - cz
                        b = max(b, ux * ux + uy * uy + uz * uz)
                    b = sqrt(b)
                else:
                    c = k + 1
                    while c < self._next[k]:
                        ux = com[c, 0] - cx
                        uy = com[c, 1] - cy
                        uz = com[c, 2] - cz
                        b = max(b, sqrt(ux * ux + uy * uy + uz * uz) + bmax[c])
                        c = self._next[c]
                bmax[k] = min(b, corner)
                # keep the raw second moments for the parent, in the quad slots
                # for now; converted to traceless Q after the whole sweep
                for j in range(6):
                    Q[j, k] = S[j]
            # raw S -> traceless Q = 3 S - tr(S) I
            for k in range(nn):
                tr = Q[0, k] + Q[1, k] + Q[2, k]
                Q[0, k] = 3.0 * Q[0, k] - tr
                Q[1, k] = 3.0 * Q[1, k] - tr
                Q[2, k] = 3.0 * Q[2, k] - tr
                Q[3, k] = 3.0 * Q[3, k]
                Q[4, k] = 3.0 * Q[4, k]
                Q[5, k] = 3.0 * Q[5, k]


cdef inline double _clamp(double v, double lo, double hi) noexcept nogil:
    # the centre of mass of bodies lies in their box; rounding may put it a hair outside
    return min(max(v, lo), hi)


cdef inline double _raw(double[:, ::1] Q, int64_t c, int j) noexcept nogil:
    # during the sweep the quad slots hold raw second moments
    return Q[j, c]
