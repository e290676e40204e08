"""ClusterIndex: parameters, invariants under random operation sequences, brute-force check."""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import slodpy
from slodpy.slod import ClusterIndex, SLODLayer, SLODParams


# -- parameters -------------------------------------------------------------------
@pytest.mark.parametrize("kw, match", [
    (dict(max_cluster_size=0, max_breadth=1.0), "max_cluster_size"),
    (dict(max_cluster_size=-3, max_breadth=1.0), "max_cluster_size"),
    (dict(max_cluster_size=4, max_breadth=0.0), "max_breadth"),
    (dict(max_cluster_size=4, max_breadth=-1.0), "max_breadth"),
    (dict(max_cluster_size=4, max_breadth=np.nan), "max_breadth"),
    (dict(max_cluster_size=4, max_breadth=1.0, velocity_ratio=0.0), "velocity_ratio"),
    (dict(max_cluster_size=4, max_breadth=1.0, velocity_ratio=1.5), "velocity_ratio"),
    (dict(max_cluster_size=4, max_breadth=1.0, relative_angle=-1.0), "relative_angle"),
    (dict(max_cluster_size=4, max_breadth=1.0, relative_angle=181.0), "relative_angle"),
    (dict(max_cluster_size=4, max_breadth=1.0, mass_ratio=1.0), "mass_ratio"),
    (dict(max_cluster_size=4, max_breadth=1.0, rest_speed=-1.0), "rest_speed"),
    (dict(max_cluster_size=4, max_breadth=1.0, cell_size=0.0), "cell_size"),
    (dict(max_cluster_size=4, max_breadth=1.0, leaf_size=0), "leaf_size"),
    (dict(max_cluster_size=4, max_breadth=1.0, com_refresh=0), "com_refresh"),
])
def test_bad_params_raise_value_error(kw, match):
    with pytest.raises(ValueError, match=match):
        SLODParams(**kw)


def test_param_types_and_edges():
    with pytest.raises(TypeError, match="max_cluster_size"):
        SLODParams(2.5, 1.0)
    with pytest.raises(TypeError, match="mass_ratio"):
        SLODParams(2, 1.0, mass_ratio="4")
    p = SLODParams(3, 0.5, velocity_ratio=1.0, relative_angle=180.0, mass_ratio=np.inf)
    assert p.grid_cell == 0.5 and p.max_cluster_size == 3
    assert SLODParams(3, 0.5, cell_size=2.0).grid_cell == 2.0
    # angle 180, ratio r: |va - vb| <= (1 + r) s_max
    assert p.speed_factor == pytest.approx(2.0)
    q = SLODParams(3, 0.5, velocity_ratio=0.5, relative_angle=0.0)
    assert q.speed_factor == pytest.approx(0.5)
    assert q.shift_bound(2.0) == pytest.approx(4 / 5 * 1.0)
    with pytest.raises(AttributeError):
        p.max_breadth = 2.0  # frozen


def test_speed_factor_is_the_true_maximum(rng):
    # sample velocity pairs passing the ratio and angle tests; |va-vb|/smax never exceeds g
    for r, ang in [(0.3, 20.0), (0.8, 60.0), (0.5, 120.0), (1.0, 5.0)]:
        p = SLODParams(2, 1.0, velocity_ratio=r, relative_angle=ang)
        phi = np.radians(rng.uniform(0, ang, 20000))
        rho = rng.uniform(r, 1.0, 20000)
        dv = np.sqrt(1 + rho**2 - 2 * rho * np.cos(phi))
        assert dv.max() <= p.speed_factor * (1 + 1e-12)
        assert dv.max() >= 0.97 * p.speed_factor  # and it is nearly reached


# -- building and the brute-force check --------------------------------------------
def _cloud(rng, n, d, groups=3):
    pos = rng.uniform(-1.0, 1.0, (n, d))
    g = rng.integers(0, groups, n)
    base = rng.normal(0.0, 2.0, (groups, d))
    vel = base[g] + rng.normal(0.0, 0.05, (n, d))
    mass = rng.uniform(0.5, 2.0, n)
    return pos, vel, mass


@pytest.mark.parametrize("d", [2, 3])
@pytest.mark.parametrize("size, breadth", [(1, 0.2), (4, 0.3), (32, 0.8)])
def test_build_respects_limits_and_check_passes(rng, d, size, breadth):
    pos, vel, mass = _cloud(rng, 1500, d)
    params = SLODParams(size, breadth, relative_angle=45.0, mass_ratio=3.0)
    idx = ClusterIndex.build(params, pos, vel, mass)
    idx.check(pos, vel, mass)
    assert idx.sizes.sum() == 1500
    assert idx.sizes.max() <= size and idx.breadth.max() <= breadth
    lab = idx.labels
    np.testing.assert_allclose(idx.mass, np.bincount(lab, weights=mass), rtol=1e-12)
    if size == 1:
        assert idx.n_clusters == 1500
    else:
        assert idx.n_clusters < 1500  # compatible neighbours did merge
    # every cluster's CoM lies in its leaf's box
    boxes = idx.cells()
    assert sum(c.n_clusters for c in boxes) == idx.n_clusters
    for c in boxes:
        assert np.all(c.hi - c.lo <= params.grid_cell * (1 + 1e-12))


def test_merges_respect_every_secondary_limit(rng):
    pos, vel, mass = _cloud(rng, 3000, 3, groups=6)
    params = SLODParams(16, 0.5, velocity_ratio=0.6, relative_angle=25.0, mass_ratio=2.5,
                        rest_speed=0.0)
    idx = ClusterIndex(params, 3)
    idx.record_merges = True
    idx.add(0, 3000, pos, vel, mass)
    idx.check(pos, vel, mass)
    assert len(idx.merge_log) > 100
    for mk, mo, vk, vo, region in idx.merge_log:
        assert region == 0
        assert max(mk, mo) <= 2.5 * min(mk, mo)
        sa, sb = np.linalg.norm(vk), np.linalg.norm(vo)
        assert min(sa, sb) >= 0.6 * max(sa, sb)
        cos = vk @ vo / (sa * sb)
        assert cos >= math.cos(math.radians(25.0)) - 1e-12
        shift = max(mk, mo) / (mk + mo) * np.linalg.norm(vk - vo)
        assert shift <= params.shift_bound(max(sa, sb)) * (1 + 1e-12)


def test_check_catches_corruption(rng):
    pos, vel, mass = _cloud(rng, 400, 3)
    idx = ClusterIndex.build(SLODParams(8, 0.5, relative_angle=60), pos, vel, mass)
    idx.check(pos, vel, mass)
    big = int(np.argmax(idx.sizes))
    i = int(idx.members(big)[0])
    moved = pos.copy()
    moved[i] += 1e-3
    with pytest.raises(AssertionError, match="centre-of-mass position|bounding"):
        idx.check(moved, vel, mass)
    heavier = mass.copy()
    heavier[i] *= 2
    with pytest.raises(AssertionError, match="mass"):
        idx.check(pos, vel, heavier)
    with pytest.raises(AssertionError, match="particles"):
        idx.check(pos[:-1], vel[:-1], mass[:-1])
    single = int(np.flatnonzero(idx.sizes == 1)[0])
    j = int(idx.members(single)[0])
    nudged = vel.copy()
    nudged[j] = np.nextafter(nudged[j], np.inf)
    with pytest.raises(AssertionError, match="singleton"):
        idx.check(pos, nudged, mass)


def test_static_clusters_never_move_and_coincident_points(rng):
    # all particles at one point, at rest: separable by nothing, must still cluster fine
    pos = np.zeros((200, 3))
    vel = np.zeros((200, 3))
    idx = ClusterIndex.build(SLODParams(7, 1.0, leaf_size=2), pos, vel, 1.0)
    idx.check(pos, vel, np.ones(200))
    assert idx.sizes.max() <= 7


def test_per_cluster_arrays_are_the_slot_arrays_in_cluster_order(rng):
    """``sizes``, ``mass``, ``com_pos``, ``com_vel``, ``region`` and ``bounds`` (one slot
    field each) against the full copy of the slot arrays gathered by ``order``, and
    against the members themselves (brute force)."""
    n = 3000
    pos = rng.uniform(-1.0, 1.0, (n, 3))
    vel = rng.normal(0.0, 0.02, (n, 3))
    mass = rng.uniform(0.5, 1.5, n)
    idx = ClusterIndex.build(SLODParams(16, 0.3, rest_speed=0.05), pos, vel, mass)
    a, o = idx._core.arrays(), idx.order
    pairs = {"count": idx.sizes, "mass": idx.mass, "pos": idx.com_pos, "vel": idx.com_vel,
             "region": idx.region, "lo": idx.bounds[0], "hi": idx.bounds[1]}
    for name, got in pairs.items():
        np.testing.assert_array_equal(got, a[name][o], err_msg=name)
    lab = idx.labels
    np.testing.assert_array_equal(idx.sizes, np.bincount(lab, minlength=idx.n_clusters))
    np.testing.assert_allclose(idx.mass, np.bincount(lab, mass, minlength=idx.n_clusters),
                               rtol=1e-12)
    with pytest.raises(ValueError, match="name must be a slot field"):
        idx._core.slot_field("labels")


# -- deaths ------------------------------------------------------------------------
def _clusters_by_id(idx, ids):
    """Each cluster as (frozenset of particle ids, its stored state)."""
    lab = idx.labels
    order = np.argsort(lab, kind="stable")
    cuts = np.flatnonzero(np.diff(lab[order])) + 1
    out = {}
    com = idx.com_pos
    for rows in np.split(order, cuts):
        if rows.size:
            out[frozenset(ids[rows].tolist())] = com[lab[rows[0]]].copy()
    return out


@pytest.mark.parametrize("d, size", [(2, 1), (3, 6), (3, 40)])
def test_kill_follows_the_swap_remove(rng, d, size):
    """Brute force by id: survivors keep their clusters; untouched clusters keep their state."""
    n = 1500
    pos = rng.uniform(-1.0, 1.0, (n, d))
    vel = np.tile(np.eye(d)[0], (n, 1)) + rng.normal(0, 0.01, (n, d))
    p = slodpy.ParticleSet(pos, vel, rng.uniform(0.5, 1.5, n))
    layer = SLODLayer(SLODParams(size, 0.4, rest_speed=0.05, leaf_size=3), p)
    idx = layer.index
    for cycle in range(6):
        before = _clusters_by_id(idx, p.ids)
        m0 = idx.mass.sum()
        if cycle % 2:  # whole clusters die, from the tail rows too
            k = rng.integers(0, idx.n_clusters, 8)
            dead = np.flatnonzero(np.isin(idx.labels, k) | (np.arange(p.n) >= p.n - 20))
        else:
            dead = rng.choice(p.n, size=p.n // 20, replace=False)
        dead_ids = set(p.ids[dead].tolist())
        m_dead = p.mass[dead].sum()
        r = p.kill(dead)
        layer.on_kill(r)
        idx.check(p.pos, p.vel, p.mass)
        assert idx.mass.sum() == pytest.approx(m0 - m_dead, rel=1e-12)
        after = _clusters_by_id(idx, p.ids)
        assert sum(len(a) for a in after) == p.n
        home = {i: a for a in after for i in a}
        for members, com in before.items():
            alive = members - dead_ids
            if not alive:
                continue
            # the survivors of a cluster stay together (a merge may add others)
            cluster = home[next(iter(alive))]
            assert alive <= cluster
            if alive == members and cluster == members:
                np.testing.assert_array_equal(after[cluster], com)  # state kept bit for bit
        if size == 1:
            assert idx.n_clusters == p.n


def test_a_death_inside_a_cluster_leaves_it_in_place_with_a_box_that_still_holds(rng):
    """One member dies: the cluster is not reinserted (its CoM stays in its home box),
    its box is kept (it still holds the survivors), its CoM is updated exactly."""
    n = 400
    pos = rng.uniform(0.0, 0.1, (n, 3)) + 0.45  # one cell, one cluster
    vel = np.tile([1.0, 0.0, 0.0], (n, 1))
    p = slodpy.ParticleSet(pos, vel)
    layer = SLODLayer(SLODParams(1000, 1.0, mass_ratio=math.inf), p)
    idx = layer.index
    assert idx.n_clusters == 1
    lo0, hi0 = (b.copy() for b in idx.bounds)
    corner = int(np.argmin(p.pos[:, 0]))  # the member on the box's low x face
    layer.on_kill(p.kill([corner]))
    counts = idx.take_counts()
    assert counts["n_inserts"] == 0 and counts["n_moves"] == 0
    idx.check(p.pos, p.vel, p.mass)  # partition, CoM and containment, from scratch
    np.testing.assert_array_equal(idx.bounds[0], lo0)  # kept, not tightened
    np.testing.assert_array_equal(idx.bounds[1], hi0)
    assert idx.bounds[0][0, 0] < p.pos[:, 0].min()  # now loose on that face
    np.testing.assert_allclose(idx.com_pos[0], p.pos.mean(axis=0), rtol=0, atol=1e-14)
    # half the mass gone: recomputed from the members, the box is exact again
    layer.on_kill(p.kill(np.arange(p.n // 2 + 1)))
    np.testing.assert_array_equal(idx.bounds[0][0], p.pos.min(axis=0))
    np.testing.assert_array_equal(idx.bounds[1][0], p.pos.max(axis=0))
    idx.check(p.pos, p.vel, p.mass)


def test_kill_rejects_a_foreign_removal(rng):
    p = slodpy.ParticleSet(rng.uniform(-1, 1, (50, 3)))
    layer = SLODLayer(SLODParams(4, 0.5), p)
    with pytest.raises(TypeError, match="Removal"):
        layer.index.kill(np.arange(40), p.pos, p.vel, p.mass)
    other = slodpy.ParticleSet(rng.uniform(-1, 1, (10, 3)))
    with pytest.raises(ValueError, match="does not match"):
        layer.index.kill(other.kill([0, 1]), p.pos, p.vel, p.mass)


# -- random operation sequences -------------------------------------------------------
_op = st.one_of(
    st.tuples(st.just("emit"), st.integers(0, 40)),
    st.tuples(st.just("kill"), st.floats(0.0, 0.6)),
    st.tuples(st.just("step"), st.sampled_from(["none", "gravity", "drag", "plane"])),
    st.tuples(st.just("params"), st.integers(1, 12), st.sampled_from([0.15, 0.3, 0.6]),
              st.sampled_from([10.0, 45.0, 180.0]), st.sampled_from([2.0, 4.0, np.inf])),
    st.tuples(st.just("region"), st.integers(1, 6), st.floats(-0.4, 0.4)),
)


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(ops=st.lists(_op, min_size=1, max_size=14), seed=st.integers(0, 2**16),
       d=st.sampled_from([2, 3]))
def test_random_sequences_keep_every_invariant(ops, seed, d):
    rng = np.random.default_rng(seed)
    groups = rng.normal(0.0, 1.0, (3, d))

    def batch(m):
        pos = rng.uniform(-0.5, 0.5, (m, d))
        vel = groups[rng.integers(0, 3, m)] + rng.normal(0, 0.02, (m, d))
        return pos, vel, rng.uniform(0.5, 1.5, m)

    p = slodpy.ParticleSet(*batch(int(rng.integers(0, 60))))
    # leaf_size 2: kd leaves split and get pruned often even with few particles
    params = SLODParams(4, 0.3, relative_angle=30.0, leaf_size=2)
    layer = SLODLayer(params, p)
    layer.index.record_merges = True
    layer.index.check(p.pos, p.vel, p.mass)
    up = np.zeros(d)
    up[-1] = 1.0
    engines = {
        "none": slodpy.Engine(),
        "gravity": slodpy.Engine([slodpy.Gravity(-9.81 * up)]),
        "drag": slodpy.Engine([slodpy.Drag(0.7, quadratic=True)], integrator="verlet"),
        "plane": slodpy.Engine([slodpy.Gravity(-9.81 * up)],
                               [slodpy.Plane(normal=up, offset=-0.2, restitution=0.3)]),
    }
    t = 0.0
    for op in ops:
        if op[0] == "emit":
            rows = p.emit(*batch(op[1]))
            layer.on_emit(rows)
        elif op[0] == "kill":
            if p.n:
                keep = p.kill(rng.uniform(size=p.n) < op[1])
                layer.on_kill(keep)
        elif op[0] == "step":
            m0, q0 = p.total_mass(), p.momentum()
            s = layer.step(engines[op[1]], t, 0.05)
            t += 0.05
            assert s["n_clusters"] == layer.index.n_clusters
            if op[1] == "none" and p.n:
                assert p.total_mass() == pytest.approx(m0, rel=1e-12)
                scale = max(1.0, float(np.abs(p.mass[:, None] * p.vel).sum()))
                assert np.abs(p.momentum() - q0).max() <= 1e-12 * scale
            if op[1] == "plane" and p.n:
                assert not engines["plane"].colliders[0].inside(p.pos).any()
        elif op[0] == "region":
            # a box region with its own size limit, created or moved (RegionSet machinery)
            from slodpy.slod import Box, Region, RegionSet

            _, k, x = op
            center = np.zeros(d)
            center[0] = x
            fine = SLODParams(k, 0.2, relative_angle=20.0, leaf_size=2)
            rs = layer.settings
            if not isinstance(rs, RegionSet):
                rs = RegionSet(layer.params, [Region(Box(center, 0.25), fine, "box")])
            else:
                rs.move("box", center)
                rs.set_params("box", fine)
            layer.configure(rs)
            assert layer.settings is rs
        else:
            _, k, b, ang, q = op
            new = SLODParams(k, b, relative_angle=ang, mass_ratio=q, leaf_size=2)
            layer.configure(new)
            assert layer.settings is new
        idx = layer.index
        idx.check(p.pos, p.vel, p.mass)
        for mk, mo, vk, vo, rid in idx.merge_log:
            prm = idx.region_params[rid]  # the parameters in force during this operation
            smax = max(np.linalg.norm(vk), np.linalg.norm(vo))
            assert max(mk, mo) <= prm.mass_ratio * min(mk, mo)
            shift = max(mk, mo) / (mk + mo) * np.linalg.norm(vk - vo)
            assert shift <= prm.shift_bound(smax) * (1 + 1e-12) + 1e-15
        idx.merge_log.clear()


def test_scatter_does_not_depend_on_the_thread_count(rng):
    pos, vel, mass = _cloud(rng, 5000, 3)
    out = []
    for threads in (1, 2):
        p, v = pos.copy(), vel.copy()
        idx = ClusterIndex.build(SLODParams(8, 0.3, relative_angle=60), p, v, mass)
        core = idx._core
        order = idx.order
        cp, cv = idx.com_pos, idx.com_vel
        cp += 0.01 * cv
        cv *= 0.99
        core.scatter(order, cp, cv, p, v, threads)
        idx.maintain(p, v, mass)
        idx.check(p, v, mass)
        out.append((p, v, idx.labels))
    assert all(np.array_equal(a, b) for a, b in zip(out[0], out[1], strict=True))


@pytest.mark.parametrize("d", [2, 3])
def test_refresh_on_two_threads_equals_one_and_the_members_means(rng, d):
    # the core's refresh has no grain of its own (the layer's is 5e5 rows): two
    # threads really run here, each on a fixed half of the rows
    pos, vel, mass = _cloud(rng, 20_000, d)
    idx = ClusterIndex.build(SLODParams(16, 0.4, relative_angle=60), pos, vel, mass)
    core, order, lab = idx._core, idx.order, idx.labels
    out = []
    for threads in (1, 2):
        cp, cv, cm = np.empty((order.size, d)), np.empty((order.size, d)), np.empty(order.size)
        core.reduce_into(pos, vel, mass, order, cp, cv, cm, True, threads)
        out.append((cp, cv, cm))
    for a, b in zip(out[0], out[1], strict=True):
        np.testing.assert_array_equal(a, b)
    cp, cv, cm = out[0]
    m = np.bincount(lab, weights=mass, minlength=order.size)
    np.testing.assert_allclose(cm, m, rtol=1e-12)
    for j in range(d):  # brute force: each cluster's mass-weighted mean of its members
        np.testing.assert_allclose(cp[:, j], np.bincount(lab, mass * pos[:, j]) / m,
                                   rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(cv[:, j], np.bincount(lab, mass * vel[:, j]) / m,
                                   rtol=1e-12, atol=1e-12)
    assert (np.bincount(lab) > 1).sum() > 100  # many clusters with members to sum


@pytest.mark.parametrize("d", [2, 3])
def test_clusters_that_all_spread_at_once_are_split_within_the_limits(rng, d):
    # every cluster outgrows its breadth in one drift step, so the maintenance
    # gathers their members by one pass over the rows (more than a 32nd of them)
    # instead of walking each member list; check() recomputes what it stores
    n = 6000
    pos = rng.uniform(-1.0, 1.0, (n, d))
    vel = np.tile(rng.normal(0.0, 1.0, d), (n, 1))
    mass = rng.uniform(0.5, 2.0, n)
    prm = SLODParams(64, 0.5, velocity_ratio=0.5, relative_angle=60.0)
    idx = ClusterIndex.build(prm, pos, vel, mass)
    core = idx._core
    before = idx.n_clusters
    assert (idx.sizes > 1).sum() > 20
    vel = vel + rng.normal(0.0, 0.5, (n, d))  # members drift apart, no merge keeps up
    core.reduce(pos, vel, mass)
    order = idx.order
    cp, cv = idx.com_pos, idx.com_vel
    nj = np.zeros((1, d, d))
    core.scatter_motion(order, cp + 2.0 * cv, cv, pos, vel, 1, 2.0, 1.0, 2.0, 2.0, nj, nj,
                        False)
    lo, hi = core.slot_bounds()
    alive = core.alive_mask().view(bool)
    assert ((hi - lo)[alive].max(axis=1) > prm.max_breadth).sum() > 20
    idx.maintain(pos, vel, mass)
    idx.check(pos, vel, mass)
    assert idx.take_counts()["n_splits"] > 20 and idx.n_clusters > before
    sizes = np.bincount(idx.labels)
    assert sizes.sum() == n and sizes.max() <= prm.max_cluster_size


@pytest.mark.parametrize("fraction", [0.02, 0.5, 1.0])  # the list walk, then the label pass
def test_members_of_picks_exactly_the_members_of_the_picked_clusters(rng, fraction):
    pos, vel, mass = _cloud(rng, 3000, 3)
    idx = ClusterIndex.build(SLODParams(16, 0.3, relative_angle=60), pos, vel, mass)
    core = idx._core
    alive = core.alive_mask().view(bool)
    pick = alive & (rng.random(alive.size) < fraction)
    rows = core.members_of(pick.view(np.uint8))
    truth = np.flatnonzero(pick[core.slot_labels()])  # brute force over the particles
    assert rows.size == np.unique(rows).size  # each once
    np.testing.assert_array_equal(np.sort(rows), truth)


def test_kd_leaves_split_and_prune(rng):
    # incompatible velocities in one cell: many clusters per cell, so leaves split
    n = 400
    pos = rng.uniform(0.0, 0.99, (n, 2))
    vel = rng.normal(0.0, 1.0, (n, 2))
    p = slodpy.ParticleSet(pos, vel)
    layer = SLODLayer(SLODParams(4, 1.0, relative_angle=5.0, velocity_ratio=0.9, leaf_size=2,
                                 rest_speed=0.0), p)
    idx = layer.index
    idx.check(p.pos, p.vel, p.mass)
    assert idx.n_nodes > 3 * idx.n_cells  # kd-trees below the cells
    boxes = idx.cell_boxes()
    assert np.all(boxes[:, 1] - boxes[:, 0] <= 1.0)
    assert idx.n_cells == 1
    before = idx.n_nodes - 1  # kd nodes below the one cell's root
    engine = slodpy.Engine()
    for k in range(30):  # the clusters fly apart: leaves empty, get pruned, cells go
        layer.step(engine, 0.05 * k, 0.05)
        idx.check(p.pos, p.vel, p.mass)
    assert idx.n_cells > 10  # the clusters spread over new cells...
    assert idx.n_nodes - idx.n_cells < 0.8 * before  # ...and the old tree was pruned


def test_public_methods_refuse_arrays_the_core_would_misread(rng):
    """The compiled core runs without bounds checks: short, mistyped or non-finite
    arrays are refused at the public boundary, naming the argument."""
    pos = rng.normal(size=(300, 3))
    vel = rng.normal(size=(300, 3))
    mass = np.ones(300)
    idx = ClusterIndex.build(SLODParams(8, 0.5), pos, vel, mass)
    with pytest.raises(ValueError, match="pos must have shape"):
        idx.reduce(pos[:100], vel[:100], mass[:100])
    with pytest.raises(ValueError, match="mass must have shape"):
        idx.maintain(pos, vel, mass[:10])
    with pytest.raises(ValueError, match="vel must be float64"):
        idx.reduce(pos, vel.astype(np.float32), mass)
    with pytest.raises(TypeError, match="pos must be a numpy array"):
        idx.maintain(pos.tolist(), vel, mass)
    with pytest.raises(ValueError, match="C-contiguous"):
        idx.reduce(np.asfortranarray(pos), vel, mass)
    big_pos = np.vstack([pos, rng.normal(size=(10, 3))])
    big_vel = np.vstack([vel, rng.normal(size=(10, 3))])
    with pytest.raises(ValueError, match="past the"):
        idx.add(300, 320, big_pos, big_vel, np.ones(310))
    bad = big_pos.copy()
    bad[305, 1] = np.nan
    with pytest.raises(ValueError, match="finite"):
        idx.add(300, 310, bad, big_vel, np.ones(310))
    zero = np.ones(310)
    zero[302] = 0.0
    with pytest.raises(ValueError, match="mass"):
        idx.add(300, 310, big_pos, big_vel, zero)
    idx.check(pos, vel, mass)          # a refused call changed nothing
    idx.add(300, 310, big_pos, big_vel, np.ones(310))
    idx.check(big_pos, big_vel, np.ones(310))


# -- full clusters are kept out of the merge candidates ---------------------------------
def _heap(n, k, **kw):
    """``n`` coincident particles at rest (no split can separate them) at size limit ``k``."""
    p = slodpy.ParticleSet(np.full((n, 3), 0.3))
    idx = ClusterIndex.build(SLODParams(k, 0.5, **kw), p.pos, p.vel, p.mass)
    return p, idx


@pytest.mark.parametrize("n,k", [(20_000, 8), (6_400, 64)])
def test_a_coincident_heap_costs_inserts_linear_in_n(n, k):
    # every cluster sits in one kd leaf; were the full ones walked, the inserts would
    # examine ~n^2 / (2 k) candidates (2.5e7 for 2e4 at K=8)
    p, idx = _heap(n, k)
    counts = idx.take_counts()
    idx.check(p.pos, p.vel, p.mass)
    assert idx.n_clusters == -(-n // k) and np.all(idx.sizes <= k)
    assert counts["n_candidates"] <= 2 * counts["n_inserts"]


def test_a_full_cluster_that_loses_members_takes_merges_again():
    # 100 full clusters in one leaf; one mass bin, so a singleton may join any of them
    p, idx = _heap(800, 8, mass_ratio=np.inf)
    victim = idx.labels[0]
    dead = np.flatnonzero(idx.labels == victim)[:3]
    idx.kill(p.kill(dead), p.pos, p.vel, p.mass)
    idx.check(p.pos, p.vel, p.mass)
    assert idx.n_clusters == 100 and np.sort(idx.sizes)[0] == 5
    p.emit(np.full((3, 3), 0.3), np.zeros((3, 3)))
    idx.add(797, 800, p.pos, p.vel, p.mass)
    idx.check(p.pos, p.vel, p.mass)
    assert idx.n_clusters == 100 and np.all(idx.sizes == 8)  # the three refilled it


def test_a_larger_size_limit_makes_full_clusters_candidates_again():
    p, idx = _heap(800, 8)
    # the tables alone, with no reinsertion (configure would reinsert every cluster)
    idx.set_region_params(0, SLODParams(16, 0.5))
    idx.check(p.pos, p.vel, p.mass)
    p.emit(np.full((8, 3), 0.3), np.zeros((8, 3)))
    idx.add(800, 808, p.pos, p.vel, p.mass)
    idx.check(p.pos, p.vel, p.mass)
    assert idx.n_clusters == 100  # the eight joined clusters of 8, none made a new one


def test_a_state_of_format_1_reads_as_one_without_full_lists():
    # format 1 had no full lists: a state of it is one whose every cluster is a
    # candidate. Particles 1 m apart at breadth 0.5 are singletons, none full, so
    # dropping the new keys makes a genuine format-1 state
    pos = np.stack(np.meshgrid(*[np.arange(6.0)] * 3), -1).reshape(-1, 3)
    p = slodpy.ParticleSet(pos)
    idx = ClusterIndex.build(SLODParams(8, 0.5), p.pos, p.vel, p.mass)
    state = idx.get_state()
    assert np.all(state["core"]["node_first_full"] == -1)
    old = {k: v for k, v in state["core"].items() if k not in ("node_first_full",
                                                                "n_candidates",
                                                                "cluster_high")}
    other = ClusterIndex.from_state({**state, "core": {**old, "state_format": 1}})
    other.check(p.pos, p.vel, p.mass)
    p.emit(pos[:20] + 0.1, np.zeros((20, 3)))
    for x in (idx, other):
        x.add(216, 236, p.pos, p.vel, p.mass)
        x.check(p.pos, p.vel, p.mass)
    np.testing.assert_array_equal(idx.labels, other.labels)
    np.testing.assert_array_equal(idx.com_pos, other.com_pos)


def test_a_state_of_format_2_reads_with_the_recent_high_at_the_clusters_alive():
    # format 2 had no cluster_high (when to compact the slots): it is read as the
    # clusters alive, and the index goes on as one that never compacted early
    rng = np.random.default_rng(5)
    p = slodpy.ParticleSet(rng.uniform(0.0, 4.0, (300, 3)))
    idx = ClusterIndex.build(SLODParams(8, 0.5), p.pos, p.vel, p.mass)
    state = idx.get_state()
    old = {k: v for k, v in state["core"].items() if k != "cluster_high"}
    other = ClusterIndex.from_state({**state, "core": {**old, "state_format": 2}})
    assert other.get_state()["core"]["cluster_high"] == state["core"]["n_clusters"]
    other.check(p.pos, p.vel, p.mass)
    with pytest.raises(ValueError, match="cluster_high"):
        ClusterIndex.from_state({**state, "core": {**old, "state_format": 3}})
