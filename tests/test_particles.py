"""ParticleSet: construction, validation, growth, emit/kill, stable ids."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from slodpy import ParticleSet
from slodpy._core import _queue


def test_from_arrays_converts_and_copies(rng):
    pos = rng.integers(0, 10, size=(5, 3))  # integer input is converted
    vel = rng.normal(size=(5, 3)).astype(np.float32)
    ro = pos.copy()
    ro.setflags(write=False)  # read-only input is accepted
    p = ParticleSet(ro, vel, mass=2.0)
    assert p.pos.dtype == np.float64 and p.vel.dtype == np.float64
    assert not p.pos.flags.writeable and p.pos.flags.c_contiguous  # written by set_state
    np.testing.assert_array_equal(p.pos, pos)
    np.testing.assert_array_equal(p.mass, 2.0)
    np.testing.assert_array_equal(p.ids, np.arange(5))
    p.set_state(pos=[-1.0, 0.0, 0.0], rows=[0])  # does not write the caller's array
    assert ro[0, 0] == pos[0, 0] != -1


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"pos": [[np.nan, 0, 0]]}, "pos must be finite"),
        ({"pos": [[np.inf, 0, 0]]}, "pos must be finite"),
        ({"pos": [[0, 0, 0]], "vel": [[0, np.nan, 0]]}, "vel must be finite"),
        ({"pos": [[0, 0, 0]], "mass": 0.0}, "mass must be strictly positive"),
        ({"pos": [[0, 0, 0]], "mass": [-1.0]}, "mass must be strictly positive"),
        ({"pos": [[0, 0, 0], [1, 1, 1]], "mass": [1.0]},
         r"mass must be a scalar or have shape \(2,\)"),
        ({"pos": [[0, 0, 0]], "vel": [[0, 0]]}, r"vel must have shape \(n, 3\)"),
        ({"pos": [0, 0, 0]}, "pos must be a 2-D array"),
        ({"pos": [[0, 0, 0, 0]]}, "pos must have 2 or 3 columns"),
        ({"pos": [[0, 0, 0]], "lifetime": -1.0}, "lifetime must be > 0"),
    ],
)
def test_bad_input_names_the_argument(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ParticleSet(**kwargs)


def test_non_numeric_input_is_type_error():
    with pytest.raises(TypeError, match="pos"):
        ParticleSet([["a", "b", "c"]])


def test_emit_grows_and_keeps_ids_increasing():
    p = ParticleSet.empty(d=2, capacity=4)
    for k in range(10):
        rows = p.emit(np.full((k + 1, 2), float(k)), mass=1.0 + k)
        assert rows.stop - rows.start == k + 1
    assert p.n == sum(range(1, 11))
    assert p.capacity >= p.n
    assert np.all(np.diff(p.ids) == 1)
    # the data survived every reallocation
    expected = np.repeat(np.arange(10.0), np.arange(1, 11))
    np.testing.assert_array_equal(p.pos[:, 0], expected)
    np.testing.assert_array_equal(p.mass, expected + 1)


def _snapshot(p):
    return {int(i): (p.pos[k].copy(), p.vel[k].copy(), p.mass[k], p.age[k], p.lifetime[k])
            for k, i in enumerate(p.ids)}


@pytest.mark.parametrize("as_mask", [True, False])
def test_kill_swap_removes_and_never_reuses_ids(rng, as_mask):
    n = 100
    p = ParticleSet(rng.normal(size=(n, 3)), rng.normal(size=(n, 3)),
                    mass=rng.uniform(1, 2, n), lifetime=rng.uniform(1, 2, n))
    p.advance(0.25)
    before = _snapshot(p)
    ids_before = p.ids.copy()
    dead = rng.random(n) < 0.3
    dead[-1] = True  # a dead row among the tail too
    dead_rows = np.flatnonzero(dead)
    arg = dead if as_mask else rng.permutation(np.concatenate([dead_rows, dead_rows[:5]]))
    r = p.kill(arg)
    m = n - dead_rows.size
    assert p.n == r.n == m
    np.testing.assert_array_equal(r.dead, dead_rows)
    # the holes are the dead rows below m; the sources the survivors at m or above
    np.testing.assert_array_equal(r.holes, dead_rows[dead_rows < m])
    np.testing.assert_array_equal(r.sources, np.flatnonzero(~dead[m:]) + m)
    assert r.holes.size == r.sources.size
    # only the holes changed: every other row kept its particle
    expect_ids = ids_before[:m].copy()
    expect_ids[r.holes] = ids_before[r.sources]
    np.testing.assert_array_equal(p.ids, expect_ids)
    # the set of ids is the brute-force survivors', and each row's data follows its id
    assert set(p.ids.tolist()) == set(ids_before[~dead].tolist())
    assert np.unique(p.ids).size == m
    for k, i in enumerate(p.ids):
        pos, vel, mass, age, life = before[int(i)]
        np.testing.assert_array_equal(p.pos[k], pos)
        np.testing.assert_array_equal(p.vel[k], vel)
        assert (p.mass[k], p.age[k], p.lifetime[k]) == (mass, age, life)
    p.emit(np.zeros((3, 3)))
    assert p.ids[-3:].tolist() == [100, 101, 102]  # never reused


def test_kill_nothing_and_everything(rng):
    p = ParticleSet(rng.normal(size=(5, 2)))
    r = p.kill(np.zeros(5, dtype=bool))
    assert r.n == 5 and r.dead.size == r.holes.size == r.sources.size == 0
    r = p.kill([])
    assert r.n == 5
    r = p.kill(np.arange(5))
    assert p.n == r.n == 0 and r.holes.size == 0
    np.testing.assert_array_equal(r.dead, np.arange(5))


@pytest.mark.parametrize("dead, err, match", [
    (np.zeros(4, dtype=bool), ValueError, r"dead mask must have shape \(5,\)"),
    ([5], ValueError, "dead indices out of range"),
    ([-1], ValueError, "dead indices out of range"),
    ([[0, 1]], ValueError, "dead indices must be 1-D"),
    ([0.5], TypeError, "boolean mask or integer rows"),
])
def test_kill_bad_input(rng, dead, err, match):
    p = ParticleSet(rng.normal(size=(5, 2)))
    with pytest.raises(err, match=match):
        p.kill(dead)
    assert p.n == 5


def test_expiry_by_lifetime():
    p = ParticleSet(np.zeros((3, 3)), lifetime=[1.0, 2.0, np.inf])
    p.advance(0.5)
    assert not p.any_expired()
    p.emit(np.zeros((1, 3)), lifetime=0.75)  # born at 0.5, dies at 1.25
    p.advance(1.0)
    np.testing.assert_array_equal(p.age, [1.5, 1.5, 1.5, 1.0])
    assert p.any_expired()
    np.testing.assert_array_equal(p.expired(), [True, False, False, True])
    p.kill(p.expired())
    assert not p.any_expired()
    p.advance(0.5)  # now t = 2.0: the lifetime-2 particle is due
    # swap-remove moved the immortal (id 2) into row 0; the lifetime-2 one (id 1) is due
    np.testing.assert_array_equal(p.ids, [2, 1])
    np.testing.assert_array_equal(p.expired(), [False, True])
    np.testing.assert_array_equal(p.expired_rows(), [1])


def test_expiry_stays_exact_after_any_kill(rng):
    # brute force: age >= lifetime over the rows, after kills of non-expired rows too
    p = ParticleSet(rng.normal(size=(200, 3)), lifetime=rng.uniform(0.1, 3.0, 200))
    for step in range(40):
        p.advance(0.1)
        if step % 3 == 0 and p.n:
            p.kill(rng.random(p.n) < 0.2)  # not the expired: the cached bound goes stale
        if step % 5 == 0:
            p.emit(rng.normal(size=(10, 3)), lifetime=rng.uniform(0.1, 3.0, 10))
        truth = np.flatnonzero(p.age >= p.lifetime)
        assert p.any_expired() == (truth.size > 0)
        np.testing.assert_array_equal(p.expired_rows(), truth)
        np.testing.assert_array_equal(p.expired(), p.age >= p.lifetime)
        if step % 2:
            p.kill(p.expired_rows())
            assert not p.any_expired()


_OPS = st.sampled_from(["emit", "advance", "kill_some", "kill_expired", "relife", "copy",
                         "ask"])


@settings(max_examples=80, deadline=None)
@given(st.lists(st.tuples(_OPS, st.integers(0, 2**31)), min_size=1, max_size=40),
       st.sampled_from([4096, 2, 1]))
def test_death_queue_finds_exactly_the_expired(ops, nb):
    """Property: after any sequence of emits (finite and immortal lifetimes), advances, kills
    of any rows, lifetime changes and copies, the expired rows are exactly
    ``age >= lifetime`` by brute force. A ring of one or two buckets drives the queue's
    overflow and its choosing the width again."""
    r0 = np.random.default_rng(0)
    p = ParticleSet(r0.normal(size=(20, 3)), lifetime=r0.uniform(0.05, 1.0, 20))
    p._queue = _queue.BucketQueue(nb)
    p._queue.queue_rows(np.arange(20, dtype=np.int64), p._birth, p._life)
    for op, seed in ops:
        r = np.random.default_rng(seed)
        if op == "emit":
            m = int(r.integers(0, 15))
            life = np.where(r.random(m) < 0.2, np.inf, r.uniform(0.01, 1.0, m))
            p.emit(r.normal(size=(m, 3)), lifetime=life)
        elif op == "advance":
            p.advance(float(r.choice([0.01, 0.1, 1 / 60, 1 / 3])))
        elif op == "kill_some" and p.n:
            p.kill(r.random(p.n) < 0.3)
        elif op == "kill_expired":
            p.kill(p.expired_rows())
            assert not p.any_expired()
        elif op == "relife" and p.n:
            rows = r.random(p.n) < 0.5
            p.set_lifetime(np.where(r.random(int(rows.sum())) < 0.2, np.inf,
                                    r.uniform(0.01, 2.0, int(rows.sum()))), rows)
        elif op == "copy":
            q = p.copy()
            q.kill(q.expired_rows())  # the copy's queue is its own
        truth = np.flatnonzero(p.age >= p.lifetime)
        assert p.any_expired() == (truth.size > 0)
        np.testing.assert_array_equal(p.expired_rows(), truth)
        np.testing.assert_array_equal(p.expired_rows(), truth)  # asking twice changes nothing
    # stale entries are dropped when due: the queue holds O(alive + moved), not all history
    assert len(p._queue) <= 4 * (p.n + 20 + 15 * len(ops))


def _edge_cases(k):
    """(birth, lifetime, dt1, dt2): at ``t = (birth + dt1) + dt2`` the age ``t - birth``
    reached the lifetime (expired), yet ``t < birth + lifetime`` in floats."""
    rng = np.random.default_rng(5)
    b, life = rng.uniform(0.0, 10.0, 200_000), rng.uniform(0.0, 100.0, 200_000)
    t = np.nextafter(b + life, -np.inf)
    dt1 = 0.75 * t - b
    dt2 = t - (b + dt1)  # exact (Sterbenz), so that the second advance lands on t
    edge = (t - b >= life) & (t < b + life) & ((b + dt1) + dt2 == t) & (dt1 > 0)
    assert edge.sum() >= k
    return list(zip(*(a[edge][:k] for a in (b, life, dt1, dt2)), strict=True))


@pytest.mark.parametrize("birth, life, dt1, dt2", _edge_cases(12))
def test_death_queue_at_the_rounding_edge(birth, life, dt1, dt2):
    """The queue's keys are lowered below ``birth + lifetime``, so that a particle expired
    by ``age >= lifetime`` is never found late."""
    p = ParticleSet.empty(d=3)
    p.advance(birth)
    p.emit(np.zeros((1, 3)), lifetime=life)
    p.advance(dt1)
    p.advance(dt2)
    assert p.age[0] >= p.lifetime[0] and p.time < birth + life  # expired before the sum
    np.testing.assert_array_equal(p.expired_rows(), [0])


def test_lifetime_is_read_only_and_set_lifetime_validates():
    p = ParticleSet(np.zeros((4, 3)), lifetime=1.0)
    with pytest.raises(ValueError, match="read-only"):
        p.lifetime[0] = 5.0
    p.set_lifetime([0.5, 3.0], rows=[1, 2])
    np.testing.assert_array_equal(p.lifetime, [1.0, 0.5, 3.0, 1.0])
    p.advance(0.6)
    np.testing.assert_array_equal(p.expired_rows(), [1])
    p.set_lifetime(np.inf)
    assert not p.any_expired()
    with pytest.raises(ValueError, match="lifetime must be > 0"):
        p.set_lifetime(0.0)
    with pytest.raises(ValueError, match="lifetime must be a scalar or have shape"):
        p.set_lifetime([1.0, 2.0])
    with pytest.raises(ValueError, match="rows out of range"):
        p.set_lifetime(1.0, rows=[4])
    with pytest.raises(ValueError, match="rows mask must have shape"):
        p.set_lifetime(1.0, rows=np.ones(3, dtype=bool))
    with pytest.raises(TypeError, match="boolean mask or 1-D integer rows"):
        p.set_lifetime(1.0, rows=[0.5])


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.booleans(), st.integers(0, 20), st.integers(0, 2**31)),
                min_size=1, max_size=25))
def test_random_emit_kill_sequences_keep_a_consistent_store(ops):
    """Brute force: a dict id -> position tracks what the set must hold."""
    p = ParticleSet.empty(d=3, capacity=2)
    truth = {}
    for is_emit, count, seed in ops:
        r = np.random.default_rng(seed)
        if is_emit:
            pos = r.normal(size=(count, 3))
            first = p.next_id
            p.emit(pos)
            for j in range(count):
                truth[first + j] = pos[j]
        elif p.n:
            dead = r.random(p.n) < 0.5
            for i in p.ids[dead]:
                del truth[int(i)]
            p.kill(dead)
        assert p.n == len(truth)
        assert sorted(truth) == sorted(p.ids.tolist())  # unique ids, rows in any order
        for k, i in enumerate(p.ids):
            np.testing.assert_array_equal(p.pos[k], truth[int(i)])
