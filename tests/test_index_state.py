"""ClusterIndex.get_state / from_state: a restored index continues bit for bit."""

import copy
import dataclasses

import numpy as np
import pytest

import slodpy
from slodpy.slod import ClusterIndex, SLODParams

DT = 0.05
OPS = ("emit", "kill", "maintain", "rigid", "drift", "affine", "hits", "regions", "configure")


def _apply(op, seed, idx, p, d):
    """One operation on (index, particles); the same ``seed`` draws the same numbers in
    both copies (they hold the same particles). A scatter starts with the reduce (the
    centres of mass from the members, or, as the layer does between refreshes, the
    stored ones), as in a step; scatters, hits and region changes are left
    unmaintained, so a snapshot may fall while clusters are queued."""
    rng = np.random.default_rng(seed)
    core = idx._core
    if op == "emit":
        m = int(rng.integers(0, 30))
        rows = p.emit(rng.uniform(-0.5, 0.5, (m, d)), rng.normal(0.0, 1.0, (m, d)) * 0.3,
                      rng.uniform(0.5, 1.5, m))
        regions = (rng.uniform(size=m) < 0.3).astype(np.int64)
        idx.add(rows.start, rows.stop, p.pos, p.vel, p.mass, regions)
    elif op == "kill":
        idx.kill(p.kill(rng.uniform(size=p.n) < 0.15), p.pos, p.vel, p.mass)
    elif op == "maintain":
        idx.maintain(p.pos, p.vel, p.mass)
    elif op in ("rigid", "drift", "affine"):
        pos, vel, _ = p._state()  # the scatters write the particles, as the layer's step does
        order = idx.order
        cp, cv, cm = np.empty((order.size, d)), np.empty((order.size, d)), np.empty(order.size)
        core.reduce_into(p.pos, p.vel, p.mass, order, cp, cv, cm, bool(rng.integers(0, 2)))
        g = rng.normal(0.0, 2.0, (order.size, d))
        cp += DT * cv + 0.5 * DT * DT * g
        cv += DT * g
        if op == "rigid":
            core.scatter(order, cp, cv, pos, vel, 1)
        elif op == "drift":
            nj = np.zeros((1, d, d))
            core.scatter_motion(order, cp, cv, pos, vel, 1, DT, 1.0, DT, 0.5 * DT * DT,
                                nj, nj, False)
        else:
            jx = rng.normal(0.0, 1.0, (order.size, d, d))
            jv = rng.normal(0.0, 0.1, (order.size, d, d))
            k = 0.4
            e = np.exp(-k * DT)
            f1 = (1 - e) / k
            core.scatter_motion(order, cp, cv, pos, vel, 2, DT, e, f1, (DT - f1) / k,
                                jx, jv, True)
    elif op == "hits":
        if p.n:
            hit = (rng.uniform(size=p.n) < 0.05).astype(np.uint8)
            rows = np.flatnonzero(hit).astype(np.int64)
            core.split_hits(rows, hit, p.pos, p.vel, p.mass)
    elif op == "regions":
        regions = (idx.com_pos[:, 0] > rng.uniform(-0.3, 0.3)).astype(np.int64)
        core.set_regions(idx.order, regions)
    elif op == "configure":
        k = int(rng.integers(1, 10))
        b = float(rng.choice([0.15, 0.3, 0.6]))
        idx.configure(SLODParams(k, b, relative_angle=float(rng.choice([10.0, 45.0, 180.0])),
                                 mass_ratio=float(rng.choice([2.0, 4.0, np.inf])),
                                 leaf_size=2), p.pos, p.vel, p.mass)


def _assert_same_state(a, b, where):
    assert a.keys() == b.keys()
    for key in a:
        if isinstance(a[key], np.ndarray):
            assert a[key].dtype == b[key].dtype and np.array_equal(a[key], b[key]), \
                f"{where}: {key} differs"
        else:
            assert a[key] == b[key], f"{where}: {key} differs"


def _assert_same(ia, pa, ib, pb, where):
    for name in ("pos", "vel", "mass", "ids"):
        assert np.array_equal(getattr(pa, name), getattr(pb, name)), f"{where}: particle {name}"
    for name in ("labels", "order", "sizes", "mass", "com_pos", "com_vel", "region"):
        assert np.array_equal(getattr(ia, name), getattr(ib, name)), f"{where}: {name}"
    for x, y in zip(ia.bounds, ib.bounds, strict=True):
        assert np.array_equal(x, y), f"{where}: bounds"
    assert ia.version == ib.version and ia.n_cells == ib.n_cells and ia.n_nodes == ib.n_nodes
    assert ia.take_counts() == ib.take_counts(), f"{where}: counters"
    sa, sb = ia.get_state(), ib.get_state()
    _assert_same_state(sa["core"], sb["core"], where)  # every field, merge log included
    assert sa["region_params"] == sb["region_params"]


def _start(rng, seed, d):
    """Up to 80 particles in the unit cube, an index of them with a second region."""
    n0 = int(rng.integers(0, 80))
    p = slodpy.ParticleSet(rng.uniform(-0.5, 0.5, (n0, d)), rng.normal(0.0, 0.3, (n0, d)),
                           rng.uniform(0.5, 1.5, n0))
    idx = ClusterIndex.build(SLODParams(6, 0.3, relative_angle=45.0, leaf_size=2),
                             p.pos, p.vel, p.mass)
    idx.set_region_params(1, SLODParams(2, 0.1, leaf_size=2))
    idx.record_merges = bool(seed % 2)
    return idx, p


@pytest.mark.parametrize("d", [2, 3])
@pytest.mark.parametrize("seed", range(8))
def test_a_restored_index_continues_bit_for_bit(seed, d):
    rng = np.random.default_rng(seed)
    idx, p = _start(rng, seed, d)
    ops = [(OPS[int(k)], int(s)) for k, s in zip(rng.integers(0, len(OPS), 60),
                                                 rng.integers(0, 2**31, 60), strict=True)]
    snap = int(rng.integers(5, 40))
    for op, s in ops[:snap]:
        _apply(op, s, idx, p, d)
    state = idx.get_state()
    # plain data only: arrays and Python scalars (and the params as plain dicts)
    assert all(isinstance(v, (np.ndarray, int, float, bool)) and not isinstance(v, np.generic)
               for v in state["core"].values())
    assert all(type(x) is dict for x in state["region_params"])
    twin = ClusterIndex.from_state(copy.deepcopy(state))
    q = copy.deepcopy(p)
    _assert_same(idx, p, twin, q, "at the snapshot")
    for k, (op, s) in enumerate(ops[snap:]):
        _apply(op, s, idx, p, d)
        _apply(op, s, twin, q, d)
        _assert_same(idx, p, twin, q, f"after {op} (op {snap + k})")
    idx.maintain(p.pos, p.vel, p.mass)
    twin.maintain(q.pos, q.vel, q.mass)
    _assert_same(idx, p, twin, q, "at the end")
    idx.check(p.pos, p.vel, p.mass)
    twin.check(q.pos, q.vel, q.mass)
    if idx.record_merges:  # the merge logs are in the states compared above
        assert len(twin.merge_log) == len(idx.merge_log) > 0


def test_the_state_is_a_copy_and_restores_the_params(rng):
    p = slodpy.ParticleSet(rng.uniform(-1, 1, (300, 3)), rng.normal(0, 0.1, (300, 3)))
    prm = SLODParams(8, 0.4, relative_angle=60.0, cell_size=0.5, motion="drift")
    idx = ClusterIndex.build(prm, p.pos, p.vel, p.mass)
    state = idx.get_state()
    assert state["region_params"] == [dataclasses.asdict(prm)]
    before = idx.com_pos.copy()
    state["core"]["cluster_pos"][:] = 7.0  # the index does not share the arrays
    assert np.array_equal(idx.com_pos, before)
    twin = ClusterIndex.from_state(idx.get_state())
    assert twin.params == prm and twin.d == 3
    twin.check(p.pos, p.vel, p.mass)


def _good_state(rng):
    p = slodpy.ParticleSet(rng.uniform(-1, 1, (200, 2)), rng.normal(0, 0.1, (200, 2)))
    idx = ClusterIndex.build(SLODParams(8, 0.4, leaf_size=2), p.pos, p.vel, p.mass)
    return idx.get_state()


@pytest.mark.parametrize("key, bad, match", [
    ("member_slot", None, "'member_slot'.*missing"),
    ("member_slot", np.zeros(200, dtype=np.int32), "'member_slot'.*int64"),
    ("cluster_pos", np.zeros((3, 2)), "'cluster_pos'.*shape"),
    ("node_left", "huge", "'node_left'.*outside"),
    ("member_next", "cycle", "member lists"),
    ("cell_cap", 3, "'cell_cap'"),
    ("version", -1, "'version'"),
    ("record_merges", 1, "'record_merges'"),
    ("surplus", np.zeros(1), "'surplus'"),
    ("state_format", 99, "'state_format'"),
])
def test_set_state_refuses_a_bad_state_naming_the_key(rng, key, bad, match):
    state = _good_state(rng)
    core = state["core"]
    if bad is None:
        del core[key]
    elif isinstance(bad, str) and bad == "huge":
        core[key] = core[key].copy()
        core[key][0] = core["nodes_used"] + 5
    elif isinstance(bad, str) and bad == "cycle":  # a list that loops back on itself
        s = int(np.flatnonzero(core["cluster_count"] > 2)[0])
        first = core["cluster_first_member"][s]
        second = core["member_next"][first]
        core[key][second] = first
    else:
        core[key] = bad
    with pytest.raises(ValueError, match=match):
        ClusterIndex.from_state(state)


def test_from_state_checks_its_own_keys(rng):
    state = _good_state(rng)
    with pytest.raises(ValueError, match="'core'"):
        ClusterIndex.from_state({k: v for k, v in state.items() if k != "core"})
    with pytest.raises(ValueError, match="max_cluster_size"):
        ClusterIndex.from_state(dict(state, region_params=[dict(state["region_params"][0],
                                                               max_cluster_size=0)]))
    with pytest.raises(ValueError, match="'region_params'"):
        ClusterIndex.from_state(dict(state, region_params=[]))
    with pytest.raises(ValueError, match="state\\['d'\\]"):
        ClusterIndex.from_state(dict(state, d=3))
    with pytest.raises(TypeError, match="state"):
        ClusterIndex.from_state([1, 2])


@pytest.mark.parametrize("d", [2, 3])
@pytest.mark.parametrize("seed", range(6))
def test_batched_insertion_of_new_rows_is_the_two_calls_field_for_field(seed, d):
    # add_and_maintain (rows made and inserted in batches from the last, each row in the
    # slot cluster_new would give it) against add_particles + maintain, through random
    # operations: same particles, clusters, slots, counters and every field of the state,
    # also when something is queued (it then makes the two calls) and when the new rows
    # outrun the free slots (fresh ones, the pool grown)
    rng = np.random.default_rng(100 + seed)
    a, p = _start(rng, seed, d)
    b = ClusterIndex.from_state(copy.deepcopy(a.get_state()))
    q = copy.deepcopy(p)
    batched = 0
    for k in range(50):
        op, s = OPS[int(rng.integers(0, len(OPS)))], int(rng.integers(0, 2**31))
        if op != "emit":
            _apply(op, s, a, p, d)
            _apply(op, s, b, q, d)
        else:
            r = np.random.default_rng(s)
            m = int(r.integers(0, 400 if k % 7 == 3 else 40))
            x, v, w = (r.uniform(-0.5, 0.5, (m, d)), r.normal(0.0, 0.3, (m, d)),
                       r.uniform(0.5, 1.5, m))
            regions = (r.uniform(size=m) < 0.3).astype(np.int64)
            rows = p.emit(x, v, w)
            a._core.add_and_maintain(rows.start, rows.stop, p.pos, p.vel, p.mass, regions,
                                     int(r.integers(1, 9)))
            rows = q.emit(x, v, w)
            b._core.add_particles(rows.start, rows.stop, q.pos, q.vel, q.mass, regions)
            b._core.maintain(q.pos, q.vel, q.mass)
            batched += m > 8
        _assert_same(a, p, b, q, f"after {op} (op {k})")
    assert batched
    a.maintain(p.pos, p.vel, p.mass)
    b.maintain(q.pos, q.vel, q.mass)
    _assert_same(a, p, b, q, "at the end")
    a.check(p.pos, p.vel, p.mass)
