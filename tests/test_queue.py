"""The death queue's buckets (``slodpy._core._queue.BucketQueue``) against a plain list.

The reference holds every ``(key, row)`` pushed; a pop must return exactly the
entries with ``key <= t`` (as a multiset, in any order) and leave the others.
"""

import pickle

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from slodpy._core import _queue


def _death_keys(birth, life):
    """The death keys in NumPy (the particle set's former form): ``birth + life`` lowered
    by ``4 eps (|birth| + |life|)``, infinite for the immortal."""
    key = birth + life
    margin = 4.0 * np.finfo(np.float64).eps * (np.abs(birth) + np.abs(life))
    np.subtract(key, margin, out=key, where=np.isfinite(margin))
    return key


class _Reference:
    def __init__(self):
        self.k = np.empty(0)
        self.r = np.empty(0, dtype=np.int64)

    def push(self, k, r):
        keep = np.isfinite(k)
        self.k = np.concatenate((self.k, k[keep]))
        self.r = np.concatenate((self.r, r[keep]))

    def pop(self, t):
        due = self.k <= t
        out = self.k[due], self.r[due]
        self.k, self.r = self.k[~due], self.r[~due]
        return out


def _same_entries(a, b):
    ka, ra = a
    kb, rb = b
    oa, ob = np.lexsort((ra, ka)), np.lexsort((rb, kb))
    np.testing.assert_array_equal(ka[oa], kb[ob])
    np.testing.assert_array_equal(ra[oa], rb[ob])


def _keys(r, kind, t, m):
    if kind == "near":  # deaths over the next few seconds, the usual case
        return t + r.uniform(0.0, 6.0, m)
    if kind == "tight":  # many at one time
        return np.full(m, t + float(r.uniform(0.0, 1.0)))
    if kind == "wide":  # far outliers and some already past
        return t + r.choice([-1.0, 1.0, 1e3, 1e9], m) * r.uniform(0.0, 1.0, m)
    if kind == "odd":  # immortal, NaN and huge keys are never due
        return r.choice([np.inf, np.nan, 1e300, -1e300, t], m)
    return t + r.exponential(50.0, m)


_OPS = st.tuples(st.sampled_from(["near", "tight", "wide", "odd", "long", "pop", "pop",
                                  "jump", "back", "copy", "pickle"]),
                 st.integers(0, 2**31))


@settings(max_examples=120, deadline=None)
@given(st.lists(_OPS, min_size=1, max_size=40), st.sampled_from([1, 2, 8, 4096]))
def test_pops_exactly_what_is_due(ops, nb):
    """Property: after any pushes (near, tight, wide, infinite, NaN, huge keys) and pops
    at any times (forward, far ahead, backwards), with copies and pickles, the queue
    pops exactly the reference's entries at or below the time and holds the rest."""
    q, ref, t = _queue.BucketQueue(nb), _Reference(), 0.0
    for op, seed in ops:
        r = np.random.default_rng(seed)
        if op in ("near", "tight", "wide", "odd", "long"):
            m = int(r.integers(0, 3000 if op == "near" else 60))
            k = _keys(r, op, t, m)
            rows = r.integers(0, 10**6, m)
            q.push(k, rows)
            ref.push(k, rows)
        else:
            if op == "copy":
                q = q.copy()
            elif op == "pickle":
                q = pickle.loads(pickle.dumps(q))
            t = {"pop": t + float(r.uniform(0.0, 0.5)), "jump": t + float(r.uniform(0, 1e4)),
                 "back": t - float(r.uniform(0.0, 2.0))}.get(op, t)
            _same_entries(q.pop(t), ref.pop(t))
        assert len(q) == ref.k.size
        assert q.next_key() == (ref.k.min() if ref.k.size else np.inf)
    _same_entries(q.pop(np.inf), ref.pop(np.inf))
    assert len(q) == 0


def test_extreme_keys_and_times():
    """Keys and times far beyond the bucket range (clamped buckets at both ends): still
    exactly the entries due, whatever the ring size and width."""
    for nb in (1, 2, 4096):
        q, ref = _queue.BucketQueue(nb), _Reference()
        k0 = np.linspace(0.0, 1000.0, 50)
        for k in (k0, np.array([-1e300, 1e300, -1e308, 1e308, 3.0, np.inf])):
            q.push(k, np.arange(k.size))
            ref.push(k, np.arange(k.size))
        for t in (-1e305, -1e300, 0.5, 2.0, 999.0, 1e299, 1e300, 1e308, np.inf):
            _same_entries(q.pop(t), ref.pop(t))
            assert len(q) == ref.k.size
            assert q.next_key() == (ref.k.min() if ref.k.size else np.inf)
            k = np.array([t + 1.0, -t, 5.0]) if np.isfinite(t) else np.array([1.0])
            q.push(k, np.arange(k.size))
            ref.push(k, np.arange(k.size))


def test_a_copy_is_independent():
    r = np.random.default_rng(1)
    q = _queue.BucketQueue()
    k = r.uniform(0, 10, 5000)
    q.push(k, np.arange(5000))
    c = q.copy()
    a = q.pop(5.0)
    assert len(c) == 5000 and len(q) == 5000 - a[0].size
    _same_entries(c.pop(5.0), a)


def test_width_follows_the_keys():
    """Sized from the first keys (about 4 x the median's distance from the smallest /
    nb); chosen again when the keys held later spread much less (a too-coarse bucket)
    or much more (a quarter of the entries beyond the ring)."""
    r = np.random.default_rng(2)
    q, ref = _queue.BucketQueue(64), _Reference()
    k = r.uniform(0.0, 1e4, 10_000)
    q.push(k, np.arange(10_000))
    ref.push(k, np.arange(10_000))
    w0 = q.width
    assert 0.5 * 4 * 5e3 / 64 < w0 < 2 * 4 * 5e3 / 64
    _same_entries(q.pop(1e4), ref.pop(1e4))  # all gone
    k = 1e4 + r.uniform(0.0, 1.0, 50_000)  # now all within one old bucket
    q.push(k, np.arange(50_000))
    ref.push(k, np.arange(50_000))
    for t in 1e4 + np.linspace(0.01, 1.0, 20):
        _same_entries(q.pop(t), ref.pop(t))
        assert len(q) == ref.k.size
    assert q.width < w0 / 100
    w1 = q.width
    k = 1e4 + r.uniform(0.0, 1e6, 40_000)  # far beyond the ring now
    q.push(k, np.arange(40_000))
    ref.push(k, np.arange(40_000))
    assert q.width > 100 * w1
    for t in 1e4 + np.linspace(1.0, 1e6, 30):
        _same_entries(q.pop(t), ref.pop(t))
    assert len(q) == 0


def _expire_reference(t, n, birth, life, due, popped):
    """The particle set's former expiry, in NumPy."""
    keys = np.concatenate((due[0], popped[0]))
    rows = np.concatenate((due[1], popped[1]))
    ok = rows < n
    keys, rows = keys[ok], rows[ok]
    ok = _death_keys(birth[rows], life[rows]) == keys
    rows = np.unique(rows[ok])
    keys = _death_keys(birth[rows], life[rows])
    dead = t - birth[rows] >= life[rows]
    return (keys[dead], rows[dead]), (keys[~dead], rows[~dead])


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**31), st.integers(1, 400))
def test_expire_is_the_former_numpy_expiry(seed, n):
    """``expire``: the valid, expired rows (each once, increasing), the same as the
    former NumPy code, with stale entries (moved rows, new lifetimes, rows past ``n``)
    dropped and the not-yet-expired requeued."""
    r = np.random.default_rng(seed)
    cap = n + 50
    birth = r.uniform(0.0, 5.0, cap)
    life = np.where(r.random(cap) < 0.1, np.inf, r.uniform(0.0, 5.0, cap))
    q = _queue.BucketQueue(int(r.choice([1, 4096])))
    rows = np.arange(cap, dtype=np.int64)
    q.push(_death_keys(birth, life), rows)
    stale = r.integers(0, cap, 30)  # entries of a former occupant: keys that no longer match
    q.push(_death_keys(birth[stale], life[stale]) + r.uniform(-1.0, 1.0, 30), stale)
    again = r.integers(0, cap, 20)  # valid duplicates
    q.push(_death_keys(birth[again], life[again]), again)
    # edge: expired by the exact test only a rounding error after the key
    due = (np.empty(0), np.zeros(0, dtype=np.int64))
    t = float(r.uniform(0.0, 10.0))
    ref_q = q.copy()
    (dk, dr), (lk, lr) = _expire_reference(t, n, birth, life, due, ref_q.pop(t))
    keys, got = q.expire(t, n, birth, life, *due)
    np.testing.assert_array_equal(got, dr)
    np.testing.assert_array_equal(keys, dk)
    assert np.all(np.diff(got) > 0)
    _same_entries(q.pop(t), (lk, lr))  # the early ones went back in


def test_expire_finds_the_rounding_edge():
    """Rows whose key is a rounding error below ``birth + life`` and whose exact test
    holds only later: popped early, requeued, returned once expired."""
    birth = np.array([0.1, 0.2, 0.3])
    life = np.array([0.2, 0.1, 0.3])
    q = _queue.BucketQueue()
    q.push(_death_keys(birth, life), np.arange(3, dtype=np.int64))
    none = (np.empty(0), np.zeros(0, dtype=np.int64))
    t = float(np.nextafter(0.3, 0.0))  # below birth + life of rows 0 and 1 in floats
    keys, rows = q.expire(t, 3, birth, life, *none)
    truth = np.flatnonzero(t - birth >= life)
    np.testing.assert_array_equal(rows, truth)
    assert len(q) == 3 - rows.size
    keys, rows = q.expire(0.3, 3, birth, life, *none)
    np.testing.assert_array_equal(np.sort(np.concatenate((rows, truth))),
                                  np.flatnonzero(0.3 - birth >= life))


def test_bad_arguments_are_refused():
    q = _queue.BucketQueue()
    with pytest.raises(ValueError, match="nb must be a power of two"):
        _queue.BucketQueue(3)
    with pytest.raises(ValueError, match="same length"):
        q.push(np.zeros(3), np.zeros(2, dtype=np.int64))
    none = (np.empty(0), np.zeros(0, dtype=np.int64))
    with pytest.raises(ValueError, match="n must be within the rows"):
        q.expire(1.0, 5, np.zeros(4), np.zeros(5), *none)
    with pytest.raises(ValueError, match="due_keys and due_rows"):
        q.expire(1.0, 4, np.zeros(4), np.zeros(4), np.zeros(1), none[1])
    with pytest.raises(ValueError, match=r"state\['nb'\]"):
        q.load_state_dict({**q.state_dict(), "nb": 6})


def test_queue_rows_keys_each_row_as_the_numpy_form():
    """``queue_rows`` computes each row's key in C: the NumPy form's bits (edge values,
    the immortal dropped), rows in any order and repeated, a strided rows array."""
    r = np.random.default_rng(7)
    n = 5000
    birth = np.concatenate((r.uniform(-10.0, 10.0, n - 4), [0.0, -0.0, 1e300, 5e-324]))
    life = np.where(r.random(n) < 0.1, np.inf, r.uniform(0.0, 100.0, n))
    rows = np.concatenate((r.permutation(n), r.integers(0, n, 300)))[::2]
    q = _queue.BucketQueue(8)
    q.queue_rows(rows, birth, life)
    want = _death_keys(birth[rows], life[rows])
    keep = np.isfinite(want)
    _same_entries(q.entries(), (want[keep], rows[keep]))
    with pytest.raises(ValueError, match="rows must be within the rows of birth and life"):
        q.queue_rows(np.array([n], dtype=np.int64), birth, life)
    with pytest.raises(ValueError, match="rows must be within"):
        q.queue_rows(np.array([-1], dtype=np.int64), birth, life)
