# cython: language_level=3
"""A time-bucketed queue of ``(key, row)`` entries: the particles' death queue.

Entries are kept in buckets of width ``w`` in time, ``b = floor(key / w)``: a ring of
``nb`` buckets from the current one ``cur`` (bucket ``b`` in slot ``b mod nb``) and one
unsorted overflow for the buckets at or past ``cur + nb``. An entry whose bucket is
already behind ``cur`` goes in bucket ``cur``.

- ``push`` costs O(1) an entry (an append to its bucket);
- ``pop(t)`` empties the buckets before ``t``'s, keeps the entries above ``t`` of
  ``t``'s own bucket (``floor`` of a product is monotone in the key, so no entry of
  an earlier bucket can be above ``t``), and moves the overflow into the ring as its
  buckets come within reach: O(entries due + buckets passed);
- ``w`` is chosen from the keys queued (about the median's distance from the
  smallest, times 4 / nb, so the ring spans about twice the spread of the keys) and
  chosen again when a quarter of the entries have gathered in the overflow (the
  keys spread wider since), or when a pop finds its bucket holding far more than
  is due (they spread narrower).

A bucket's storage grows by doubling and is kept when the bucket empties (the
ring comes round to it again), so the memory held follows the most entries each
bucket held at once, about that of the entries themselves.

The particle set it serves keeps stale entries (a row that moved or got a new
lifetime is queued again; the old entry is told by its key when popped), so only
which entries are due matters, never their order within a pop.
"""
from libc.float cimport DBL_EPSILON
from libc.math cimport fabs, floor
from libc.stdlib cimport free, malloc, realloc
from libc.string cimport memcpy

import numpy as np

ctypedef long long i64

# buckets are clamped to [-2**60, 2**60], so that a difference of two (b - cur) and
# cur + nb always fit an int64
cdef i64 _BMAX = (<i64>1) << 60
cdef double _YMAX = 1.0e18  # below 2**60
cdef double _FOUR_EPS = 4.0 * DBL_EPSILON  # 4 * np.finfo(np.float64).eps


cdef inline double death_key(double birth, double life) noexcept nogil:
    """A particle's death key: a lower bound of its death time that the exact test
    ``time - birth >= life`` can never beat (that can hold a few rounding errors before
    ``time >= birth + life`` does), ``birth + life`` lowered by ``4 eps (|birth| +
    |life|)``; infinite when the lifetime is. The same inputs always give the same key,
    which is how a stale entry (of a row that moved or got a new lifetime) is told."""
    cdef double key = birth + life
    cdef double margin = _FOUR_EPS * (fabs(birth) + fabs(life))
    if margin - margin == 0.0:
        key = key - margin
    return key


cdef struct Bucket:
    double* k
    i64* r
    Py_ssize_t n
    Py_ssize_t cap


cdef int _reserve(Bucket* b, Py_ssize_t need) except -1:
    """Room for ``need`` entries in ``b`` (capacity doubled from at least 8)."""
    cdef Py_ssize_t cap
    cdef double* k
    cdef i64* r
    if need <= b.cap:
        return 0
    cap = max(8, 2 * b.cap)
    while cap < need:
        cap *= 2
    k = <double*>realloc(b.k, cap * sizeof(double))
    if k == NULL:
        raise MemoryError("death queue: no memory for a bucket")
    b.k = k
    r = <i64*>realloc(b.r, cap * sizeof(i64))
    if r == NULL:
        raise MemoryError("death queue: no memory for a bucket")
    b.r = r
    b.cap = cap
    return 0


cdef inline int _append(Bucket* b, double key, i64 row) except -1:
    if b.n == b.cap:
        _reserve(b, b.n + 1)
    b.k[b.n] = key
    b.r[b.n] = row
    b.n += 1
    return 0


cdef void _release(Bucket* b) noexcept:
    free(b.k)
    free(b.r)
    b.k = NULL
    b.r = NULL
    b.n = 0
    b.cap = 0


cdef Bucket* _new_ring(Py_ssize_t nb) except NULL:
    """``nb`` empty buckets (none holds storage yet)."""
    cdef Py_ssize_t i
    cdef Bucket* ring = <Bucket*>malloc(nb * sizeof(Bucket))
    if ring == NULL:
        raise MemoryError("death queue: no memory for the ring")
    for i in range(nb):
        ring[i].k = NULL
        ring[i].r = NULL
        ring[i].n = 0
        ring[i].cap = 0
    return ring


cdef void _free_ring(Bucket* ring, Py_ssize_t nb) noexcept:
    cdef Py_ssize_t i
    if ring != NULL:
        for i in range(nb):
            _release(&ring[i])
        free(ring)


cdef int _check_nb(Py_ssize_t nb, str name) except -1:
    if nb < 1 or (nb & (nb - 1)) != 0:
        raise ValueError(f"{name} must be a power of two >= 1, got {nb}")
    return 0


cdef class BucketQueue:
    """Entries ``(key, row)`` by time bucket; pop every entry with ``key <= t``.

    Parameters
    ----------
    nb : int, optional
        Buckets in the ring (a power of two; 4096 by default). Tests use a few to
        drive the overflow and the re-bucketing.

    Notes
    -----
    Infinite and NaN keys are never due and are not kept. ``len`` counts the
    entries held; ``next_key`` is the smallest key held (``inf`` if none).
    """

    cdef Bucket* ring
    cdef Bucket far
    cdef Bucket out
    cdef Py_ssize_t nb
    cdef double w
    cdef double inv_w
    cdef i64 cur
    cdef i64 far_min
    cdef Py_ssize_t count
    cdef Py_ssize_t far_limit
    cdef Py_ssize_t coarse_limit
    cdef double nxt
    cdef bint nxt_known

    def __cinit__(self, Py_ssize_t nb=4096):
        _check_nb(nb, "nb")
        self.ring = _new_ring(nb)
        self.nb = nb
        self.w = 0.0
        self.inv_w = 0.0
        self.cur = 0
        self.far_min = _BMAX
        self.count = 0
        self.far_limit = 1024
        self.coarse_limit = 0
        self.nxt = np.inf
        self.nxt_known = True

    def __dealloc__(self):
        _free_ring(self.ring, self.nb)
        self.ring = NULL
        _release(&self.far)
        _release(&self.out)

    def __len__(self):
        return self.count

    @property
    def width(self):
        """Bucket width (the keys' unit; 0 before the first entry)."""
        return self.w

    cdef inline i64 _bucket(self, double key) noexcept nogil:
        cdef double y = key * self.inv_w
        if y >= _YMAX:
            return _BMAX
        if y <= -_YMAX:
            return -_BMAX
        return <i64>floor(y)

    cdef int _place(self, double key, i64 row) except -1:
        cdef i64 b = self._bucket(key)
        if b < self.cur:
            b = self.cur
        if b - self.cur >= self.nb:
            _append(&self.far, key, row)
            if b < self.far_min:
                self.far_min = b
        else:
            _append(&self.ring[b & (self.nb - 1)], key, row)
        return 0

    cdef int _push_one(self, double key, i64 row) except -1:
        """Queue one entry with a finite key: placed, counted, the smallest key kept."""
        self._place(key, row)
        self.count += 1
        if self.nxt_known and key < self.nxt:
            self.nxt = key
        return 0

    cdef int _place_all(self, const double[::1] kv, const i64[::1] rv) except -1:
        """Place every entry of ``kv``, ``rv`` (finite keys) into an emptied queue."""
        cdef Py_ssize_t i
        for i in range(kv.shape[0]):
            self._place(kv[i], rv[i])
        self.count = kv.shape[0]
        return 0

    def push(self, const double[:] keys, const i64[:] rows):
        """Queue ``rows`` under ``keys`` (infinite and NaN keys are dropped).

        Parameters
        ----------
        keys : ndarray of float64, shape (k,)
        rows : ndarray of int64, shape (k,)
        """
        cdef Py_ssize_t i, m = keys.shape[0]
        cdef double x
        if rows.shape[0] != m:
            raise ValueError(f"keys and rows must have the same length, got {m} and "
                             f"{rows.shape[0]}")
        if self.w == 0.0:
            self._size_from(np.asarray(keys))
            if self.w == 0.0:  # no finite key yet
                return
        for i in range(m):
            x = keys[i]
            if x - x != 0.0:  # inf or nan: never due
                continue
            self._push_one(x, rows[i])
        if self.far.n > self.far_limit and 4 * self.far.n > self.count:
            self._rebucket()  # a quarter of the entries beyond the ring: choose w again

    def queue_rows(self, const i64[:] rows, const double[::1] birth,
                   const double[::1] life):
        """Queue ``rows`` under their death keys ``death_key(birth[row], life[row])``
        (immortal rows are not kept): what the particle set queues at every emission,
        move and new lifetime, with the key computed here, as :meth:`expire` checks it.

        Parameters
        ----------
        rows : ndarray of int64, shape (k,)
            Rows, each below the length of ``birth`` and ``life``.
        birth, life : ndarray of float64, shape (>= rows,)
            Birth times and lifetimes by row, s.
        """
        cdef Py_ssize_t i, m = rows.shape[0], n = min(birth.shape[0], life.shape[0])
        cdef i64 r
        keys = np.empty(m, dtype=np.float64)
        cdef double[::1] kv = keys
        for i in range(m):
            r = rows[i]
            if not 0 <= r < n:
                raise ValueError(f"rows must be within the rows of birth and life "
                                 f"(< {n}), got {r}")
            kv[i] = death_key(birth[r], life[r])
        self.push(keys, rows)

    cdef int _size_from(self, object keys) except -1:
        """Choose ``w`` and ``cur`` from ``keys`` (finite ones; none: leave unsized)."""
        keys = keys[np.isfinite(keys)]
        if not keys.size:
            return 0
        lo = float(keys.min())
        span = float(np.partition(keys, keys.size // 2)[keys.size // 2]) - lo
        if not span > 0.0:
            span = float(keys.max()) - lo
        if not span > 0.0:
            span = max(abs(lo), 1.0) * 1e-9
        w = span * 4.0 / self.nb
        if not (0.0 < w < np.inf and 1.0 / w < np.inf):
            w = max(abs(lo), 1.0) * 1e-9
        self.w = w
        self.inv_w = 1.0 / w
        self.cur = self._bucket(lo)
        return 0

    cdef int _rebucket(self) except -1:
        """Every entry placed again under a width chosen from the keys held."""
        keys, rows = self.entries()
        cdef Py_ssize_t i
        for i in range(self.nb):
            self.ring[i].n = 0
        self.far.n = 0
        self.far_min = _BMAX
        self.count = 0
        self._size_from(keys)
        self._place_all(keys, rows)
        # what stays in the overflow now is not a sign of a bad width: do not redo
        # this until the overflow doubles
        self.far_limit = max(1024, 2 * self.far.n)
        return 0

    def entries(self):
        """All entries held, as ``(keys, rows)`` (in no particular order).

        Returns
        -------
        keys : ndarray of float64, shape (len,)
        rows : ndarray of int64, shape (len,)
        """
        keys = np.empty(self.count, dtype=np.float64)
        rows = np.empty(self.count, dtype=np.int64)
        cdef double[::1] kv = keys
        cdef i64[::1] rv = rows
        cdef Py_ssize_t i, o = 0
        cdef Bucket* b
        for i in range(self.nb + 1):
            b = &self.ring[i] if i < self.nb else &self.far
            if b.n:
                memcpy(&kv[o], b.k, b.n * sizeof(double))
                memcpy(&rv[o], b.r, b.n * sizeof(i64))
                o += b.n
        return keys, rows

    cdef void _take(self, Bucket* b, double t, bint all_due) noexcept:
        """Move ``b``'s entries with key <= t to ``out`` (all if ``all_due``); keep the
        rest in place (``out`` has room: reserved by the caller)."""
        cdef Py_ssize_t i, keep = 0, o = self.out.n
        cdef double x
        if all_due:
            memcpy(self.out.k + o, b.k, b.n * sizeof(double))
            memcpy(self.out.r + o, b.r, b.n * sizeof(i64))
            self.out.n = o + b.n
            b.n = 0
            return
        for i in range(b.n):
            x = b.k[i]
            if x <= t:
                self.out.k[o] = x
                self.out.r[o] = b.r[i]
                o += 1
            else:
                b.k[keep] = x
                b.r[keep] = b.r[i]
                keep += 1
        self.out.n = o
        b.n = keep

    cdef int _refill(self) except -1:
        """Move the overflow's entries now within the ring's reach into the ring."""
        cdef Py_ssize_t i, keep = 0
        cdef i64 b, lo = _BMAX
        cdef double x
        for i in range(self.far.n):
            x = self.far.k[i]
            b = self._bucket(x)
            if b - self.cur < self.nb:
                if b < self.cur:
                    b = self.cur
                _append(&self.ring[b & (self.nb - 1)], x, self.far.r[i])
            else:
                self.far.k[keep] = x
                self.far.r[keep] = self.far.r[i]
                keep += 1
                if b < lo:
                    lo = b
        self.far.n = keep
        self.far_min = lo
        return 0

    cdef int _pop_out(self, double t) except -1:
        """Move every entry with ``key <= t`` to ``out`` (its former content dropped)."""
        cdef i64 bt, b, last
        cdef Bucket* bk
        cdef Py_ssize_t i, need = 0, kept = 0
        cdef double w
        self.out.n = 0
        if self.count and t == t:
            bt = self._bucket(t)
            # bucket cur always: it also holds entries pushed after their bucket had passed
            last = bt if bt > self.cur else self.cur
            if last - self.cur >= self.nb:
                last = self.cur + self.nb - 1
            b = self.cur
            while b <= last:  # room for every entry that may leave
                need += self.ring[b & (self.nb - 1)].n
                b += 1
            if bt > last:  # t beyond the ring: the overflow may be due too
                need += self.far.n
            _reserve(&self.out, need)
            b = self.cur
            while b <= last:
                bk = &self.ring[b & (self.nb - 1)]
                if bk.n:
                    self._take(bk, t, b < bt)
                    if b >= bt:
                        kept = bk.n
                b += 1
            if bt > last:
                self._take(&self.far, t, False)
                self.far_min = _BMAX
                for i in range(self.far.n):
                    b = self._bucket(self.far.k[i])
                    if b < self.far_min:
                        self.far_min = b
            if bt > self.cur:
                # buckets cur..bt-1 are empty now; what t's bucket kept stays in its slot
                self.cur = bt
                if self.far_min - self.cur < self.nb:
                    self._refill()
            self.count -= self.out.n
            if self.out.n:
                self.nxt_known = False
            if kept > 4096 and kept > self.coarse_limit and kept > 8 * self.out.n:
                # t's bucket holds much that is not due: the width is too coarse for the
                # keys now held (they were spread wider when it was chosen); if choosing
                # again does not narrow it, do not try again until that bucket doubles
                w = self.w
                self._rebucket()
                self.coarse_limit = 2 * kept if self.w > 0.5 * w else 0
        return 0

    def pop(self, double t):
        """Remove and return every entry with ``key <= t``.

        Parameters
        ----------
        t : float
            The time now (the keys' unit).

        Returns
        -------
        keys : ndarray of float64, shape (k,)
        rows : ndarray of int64, shape (k,)
            In no particular order.
        """
        self._pop_out(t)
        keys = np.empty(self.out.n, dtype=np.float64)
        rows = np.empty(self.out.n, dtype=np.int64)
        cdef double[::1] kv = keys
        cdef i64[::1] rv = rows
        if self.out.n:
            memcpy(&kv[0], self.out.k, self.out.n * sizeof(double))
            memcpy(&rv[0], self.out.r, self.out.n * sizeof(i64))
        return keys, rows

    def expire(self, double t, Py_ssize_t n, const double[::1] birth,
               const double[::1] life, const double[::1] due_keys,
               const i64[::1] due_rows):
        """Pop what is due at ``t`` and keep the rows whose particle is expired.

        An entry is kept if its row is below ``n`` and still carries the key it
        was queued under (``death_key(birth[row], life[row])``; a stale entry of a
        row that moved or got a new lifetime does not); of those, each row once,
        the ones with ``t - birth >= life`` are returned and the others (a few
        rounding errors early) are queued again.

        Parameters
        ----------
        t : float
            The clock now, s.
        n : int
            Rows alive.
        birth, life : ndarray of float64, shape (>= n,)
            Birth times and lifetimes by row, s.
        due_keys, due_rows : ndarray, shape (k,)
            Entries popped before and found expired, not yet killed (tried again
            with the popped ones).

        Returns
        -------
        keys : ndarray of float64, shape (m,)
            The expired rows' keys.
        rows : ndarray of int64, shape (m,)
            The expired rows, increasing.
        """
        cdef Py_ssize_t i, m = 0, o = 0, k
        cdef i64 r
        cdef double x
        if n < 0 or n > birth.shape[0] or n > life.shape[0]:
            raise ValueError(f"n must be within the rows of birth and life, got {n} for "
                             f"{birth.shape[0]} and {life.shape[0]}")
        if due_keys.shape[0] != due_rows.shape[0]:
            raise ValueError(f"due_keys and due_rows must have the same length, got "
                             f"{due_keys.shape[0]} and {due_rows.shape[0]}")
        self._pop_out(t)
        k = self.out.n + due_rows.shape[0]
        cand = np.empty(k, dtype=np.int64)
        cdef i64[::1] cv = cand
        for i in range(k):
            if i < due_rows.shape[0]:
                x = due_keys[i]
                r = due_rows[i]
            else:
                x = self.out.k[i - due_rows.shape[0]]
                r = self.out.r[i - due_rows.shape[0]]
            if 0 <= r < n and death_key(birth[r], life[r]) == x:
                cv[m] = r
                m += 1
        cand = np.sort(cand[:m])
        cv = cand
        keys = np.empty(m, dtype=np.float64)
        rows = np.empty(m, dtype=np.int64)
        cdef double[::1] kv = keys
        cdef i64[::1] rv = rows
        for i in range(m):
            r = cv[i]
            if i and r == cv[i - 1]:
                continue  # a row's valid entries all carry its current key: once is enough
            x = death_key(birth[r], life[r])
            if t - birth[r] >= life[r]:
                kv[o] = x
                rv[o] = r
                o += 1
            else:
                self._push_one(x, r)
        return keys[:o], rows[:o]

    def next_key(self):
        """The smallest key held (``inf`` if none).

        Returns
        -------
        float
        """
        cdef i64 b
        cdef Py_ssize_t i
        cdef Bucket* bk = NULL
        cdef double m
        if self.nxt_known:
            return self.nxt
        if self.count:
            # buckets are monotone in the key: the smallest is in the first bucket used
            for b in range(self.cur, self.cur + self.nb):
                if self.ring[b & (self.nb - 1)].n:
                    bk = &self.ring[b & (self.nb - 1)]
                    break
            if bk == NULL:
                bk = &self.far
            m = bk.k[0]
            for i in range(1, bk.n):
                if bk.k[i] < m:
                    m = bk.k[i]
            self.nxt = m
        else:
            self.nxt = np.inf
        self.nxt_known = True
        return self.nxt

    def copy(self):
        """An independent copy (the same buckets, width and entries).

        Returns
        -------
        BucketQueue
        """
        cdef BucketQueue q = BucketQueue.__new__(BucketQueue, self.nb)
        cdef Py_ssize_t i
        for i in range(self.nb + 1):
            _copy_into(&q.ring[i] if i < self.nb else &q.far,
                       &self.ring[i] if i < self.nb else &self.far)
        q.w = self.w
        q.inv_w = self.inv_w
        q.cur = self.cur
        q.far_min = self.far_min
        q.count = self.count
        q.far_limit = self.far_limit
        q.coarse_limit = self.coarse_limit
        q.nxt = self.nxt
        q.nxt_known = self.nxt_known
        return q

    def state_dict(self):
        """The queue as plain values (for checkpoints: see :mod:`slodpy.checkpoint`).

        Returns
        -------
        dict
            ``nb``, ``width``, ``cur`` and the re-bucketing limits, with the
            entries as ``keys`` (float64) and ``rows`` (int64).
        """
        keys, rows = self.entries()
        return {"nb": int(self.nb), "width": float(self.w), "cur": int(self.cur),
                "far_limit": int(self.far_limit), "coarse_limit": int(self.coarse_limit),
                "keys": keys, "rows": rows}

    def load_state_dict(self, state):
        """Hold what :meth:`state_dict` gave (the same buckets, width and entries).

        Parameters
        ----------
        state : dict
        """
        cdef Py_ssize_t nb = int(state["nb"])
        _check_nb(nb, "state['nb']")
        cdef const double[::1] kv = np.ascontiguousarray(state["keys"], dtype=np.float64)
        cdef const i64[::1] rv = np.ascontiguousarray(state["rows"], dtype=np.int64)
        if kv.shape[0] != rv.shape[0]:
            raise ValueError("state['keys'] and state['rows'] must have the same length")
        cdef Bucket* ring = _new_ring(nb)
        _free_ring(self.ring, self.nb)
        _release(&self.far)
        self.ring = ring
        self.nb = nb
        self.w = float(state["width"])
        self.inv_w = 1.0 / self.w if self.w > 0.0 else 0.0
        self.cur = int(state["cur"])
        self.far_min = _BMAX
        self._place_all(kv, rv)
        self.far_limit = int(state["far_limit"])
        self.coarse_limit = int(state["coarse_limit"])
        self.nxt_known = False

    def __reduce__(self):
        return (_restore, (self.state_dict(),))


cdef int _copy_into(Bucket* dst, const Bucket* src) except -1:
    _reserve(dst, src.n)
    if src.n:
        memcpy(dst.k, src.k, src.n * sizeof(double))
        memcpy(dst.r, src.r, src.n * sizeof(i64))
    dst.n = src.n
    return 0


def _restore(state):
    """Unpickle: a queue holding ``state`` (see ``BucketQueue.state_dict``)."""
    q = BucketQueue()
    q.load_state_dict(state)
    return q
