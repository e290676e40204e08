"""ParticleSet: construction, validation, growth, emit/kill, stable ids."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from slodpy import ParticleSet


def test_from_arrays_converts_and_copies(rng):
    pos = rng.integers(0, 10, size=(5, 3))  # integer input is converted
    vel = rng.normal(size=(5, 3)).astype(np.float32)
    ro = pos.copy()
    ro.setflags(write=False)  # read-only input is accepted
    p = ParticleSet(ro, vel, mass=2.0)
    assert p.pos.dtype == np.float64 and p.vel.dtype == np.float64
    assert p.pos.flags.writeable and p.pos.flags.c_contiguous
    np.testing.assert_array_equal(p.pos, pos)
    np.testing.assert_array_equal(p.mass, 2.0)
    np.testing.assert_array_equal(p.ids, np.arange(5))
    p.pos[0, 0] = -1  # writing the set does not write the caller's array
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


def test_kill_compacts_in_order_and_never_reuses_ids(rng):
    p = ParticleSet(rng.normal(size=(100, 3)), rng.normal(size=(100, 3)),
                    mass=rng.uniform(1, 2, 100))
    before = {int(i): (p.pos[k].copy(), p.vel[k].copy(), p.mass[k]) for k, i in enumerate(p.ids)}
    dead = rng.random(100) < 0.3
    keep = p.kill(dead)
    np.testing.assert_array_equal(keep, np.flatnonzero(~dead))
    assert p.n == (~dead).sum()
    assert np.all(np.diff(p.ids) > 0)
    for k, i in enumerate(p.ids):
        pos, vel, m = before[int(i)]
        np.testing.assert_array_equal(p.pos[k], pos)
        np.testing.assert_array_equal(p.vel[k], vel)
        assert p.mass[k] == m
    p.emit(np.zeros((3, 3)))
    assert p.ids[-3:].tolist() == [100, 101, 102]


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
    np.testing.assert_array_equal(p.expired(), [True, False])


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
        assert sorted(truth) == p.ids.tolist()
        for k, i in enumerate(p.ids):
            np.testing.assert_array_equal(p.pos[k], truth[int(i)])
