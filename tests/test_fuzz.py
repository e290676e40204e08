"""Fuzzing the public entry points with hostile input (hypothesis, bounded).

Each case either works, with a finite result and a clustering that passes
``ClusterIndex.check`` (a recomputation from scratch), or raises a ValueError
or TypeError that names what was wrong; it never hangs, crashes or returns NaN.
"""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import slodpy
from slodpy.slod import ClusterIndex, SLODParams
from slodpy.slod.regions import Box, Region, RegionSet, Sphere

FUZZ = settings(max_examples=25, deadline=3000, derandomize=True,
                suppress_health_check=[HealthCheck.too_slow])

SCALES = [1e-300, 1e-150, 1e-6, 1.0, 1e6, 1e150, 1e300]
ANY_FLOAT = st.floats(allow_nan=True, allow_infinity=True, width=64)
MOTIONS = ["rigid", "drift", "affine"]


def _finite(*arrays):
    return all(np.isfinite(a).all() for a in arrays)


def _cloud(n, d, layout, scale, seed):
    rng = np.random.default_rng(seed)
    centre = rng.uniform(-1, 1, d) * scale * 10
    if layout == "coincident":
        pos = np.tile(centre, (n, 1))
        vel = np.zeros((n, d))
    else:
        pos = centre + rng.uniform(-1, 1, (n, d)) * scale
        vel = rng.normal(size=(n, d)) * scale
    return pos, vel, rng.uniform(0.5, 2.0, n) if n else np.zeros(0)


def _regions(kind, d, params, scale, centre):
    if kind is None:
        return params
    fine = SLODParams(2, params.max_breadth / 4)
    if kind == "nothing":  # a region far from every particle
        shape = Box(centre + 1e3 * scale + 1.0, np.full(d, 1e-3 * scale))
    else:  # a region holding everything (and more)
        shape = Sphere(centre, 1e3 * scale)
    return RegionSet(params, [Region(shape, fine, kind)])


# -- arrays at the door -------------------------------------------------------------

@FUZZ
@given(pos=hnp.arrays(np.float64, hnp.array_shapes(min_dims=1, max_dims=3, max_side=5),
                      elements=ANY_FLOAT),
       mass=st.one_of(ANY_FLOAT, st.just(None)))
def test_particle_set_takes_finite_state_or_names_what_is_wrong(pos, mass):
    kw = {} if mass is None else {"mass": mass}
    try:
        p = slodpy.ParticleSet(pos, **kw)
    except (ValueError, TypeError) as exc:
        assert any(w in str(exc) for w in ("pos", "mass")), exc
        return
    assert pos.ndim == 2 and pos.shape[1] in (2, 3)
    assert _finite(p.pos, p.vel, p.mass) and np.all(p.mass > 0)
    np.testing.assert_array_equal(p.pos, pos)


@FUZZ
@given(vals=hnp.arrays(np.float64, (3, 3), elements=ANY_FLOAT),
       mass=hnp.arrays(np.float64, (3,), elements=ANY_FLOAT),
       rows=st.one_of(st.none(), st.lists(st.integers(-4, 6), min_size=3, max_size=3)))
def test_set_state_writes_valid_values_or_nothing(vals, mass, rows):
    p = slodpy.ParticleSet(np.zeros((5, 3)), np.zeros((5, 3)), 1.0)
    sim = slodpy.Simulation(p, slod=SLODParams(4, 1.0))
    before = (p.pos.copy(), p.vel.copy(), p.mass.copy())
    sel = None if rows is None else np.array(rows)
    try:
        p.set_state(pos=vals if sel is not None else vals[0], vel=vals[::-1]
                    if sel is not None else vals[1], mass=mass if sel is not None else 2.0,
                    rows=sel)
    except (ValueError, TypeError) as exc:
        assert any(w in str(exc) for w in ("pos", "vel", "mass", "rows")), exc
        for a, b in zip(before, (p.pos, p.vel, p.mass), strict=True):
            np.testing.assert_array_equal(a, b)
        return
    sim.step()
    assert _finite(p.pos, p.vel)
    sim.clusters.check(p.pos, p.vel, p.mass)


# -- whole simulations ---------------------------------------------------------------

@FUZZ
@given(n=st.sampled_from([0, 1, 2, 3, 17, 64]), d=st.sampled_from([2, 3]),
       layout=st.sampled_from(["coincident", "spread"]), scale=st.sampled_from(SCALES),
       motion=st.sampled_from([None] + MOTIONS),
       regions=st.sampled_from([None, "nothing", "everything"]),
       rate=st.sampled_from([0.0, 0.0, 30.0]), lifetime=st.sampled_from([np.inf, 0.05]),
       seed=st.integers(0, 2**16))
def test_simulation_works_on_hostile_scenes(n, d, layout, scale, motion, regions, rate,
                                            lifetime, seed):
    pos, vel, mass = _cloud(n, d, layout, scale, seed)
    centre = pos.mean(axis=0) if n else np.zeros(d)
    p = slodpy.ParticleSet(pos, vel, mass if n else 1.0, lifetime=lifetime)
    up = np.zeros(d)
    up[-1] = 1.0
    emitter = slodpy.PointEmitter(centre, rate=rate, speed=scale, lifetime=lifetime,
                                  seed=seed, direction=up)
    slod = None
    if motion is not None:
        slod = _regions(regions, d, SLODParams(8, 0.5 * scale, motion=motion), scale, centre)
    sim = slodpy.Simulation(p, [slodpy.Gravity(-9.81 * up), slodpy.Drag(0.2)],
                            [slodpy.Plane(normal=up, offset=float(centre[-1]) - scale)],
                            [emitter], dt=1 / 60, slod=slod)
    total = p.n
    for _ in range(6):
        s = sim.step()
        total += s["n_emitted"] - s["n_killed"]
        assert p.n == total == s["n_particles"]
        assert _finite(p.pos, p.vel)
        if slod is not None:
            assert 0 < s["n_entities"] <= p.n + s["n_killed"] or p.n + s["n_killed"] == 0
    if slod is not None:
        sim.clusters.check(p.pos, p.vel, p.mass)
        assert sim.clusters.n_particles == p.n


@FUZZ
@given(n=st.integers(0, 80), d=st.sampled_from([2, 3]),
       layout=st.sampled_from(["coincident", "spread"]), scale=st.sampled_from(SCALES),
       size=st.integers(1, 16), breadth=st.sampled_from([1e-300, 1e-3, 1.0, 1e300]),
       seed=st.integers(0, 2**16))
def test_cluster_index_builds_a_valid_clustering_of_any_cloud(n, d, layout, scale, size,
                                                               breadth, seed):
    pos, vel, mass = _cloud(n, d, layout, scale, seed)
    try:
        params = SLODParams(size, breadth * scale if breadth * scale > 0 else breadth)
    except ValueError:
        return  # an out-of-range product is refused by SLODParams itself
    idx = ClusterIndex.build(params, pos, vel, mass if n else np.zeros(0))
    idx.check(pos, vel, mass if n else np.zeros(0))
    assert idx.n_particles == n and (n == 0 or 1 <= idx.n_clusters <= n)
    assert _finite(idx.com_pos, idx.com_vel)


@FUZZ
@given(n=st.integers(0, 50), d=st.sampled_from([2, 3]), scale=st.sampled_from(SCALES),
       layout=st.sampled_from(["coincident", "spread"]), bits=st.integers(1, 21))
def test_morton_order_is_a_permutation_at_any_scale(n, d, scale, layout, bits):
    pos, _, _ = _cloud(n, d, layout, scale, 0)
    order = slodpy.particles.morton_order(pos, bits)
    np.testing.assert_array_equal(np.sort(order), np.arange(n))


@FUZZ
@given(rate=st.sampled_from([0.0, 1e-9, 1.0]), dt=st.sampled_from([1e-6, 1 / 60, 10.0]),
       bursts=st.sampled_from([(), ((0.0, 0),), ((0.0, 3),)]))
def test_emitters_with_zero_or_tiny_rates(rate, dt, bursts):
    e = slodpy.PointEmitter([0.0, 0.0, 1.0], rate=rate, bursts=bursts, seed=1)
    p = slodpy.ParticleSet.empty(3)
    sim = slodpy.Simulation(p, [slodpy.Gravity()], emitters=[e], dt=dt,
                            slod=SLODParams(4, 1.0))
    emitted = sum(sim.step()["n_emitted"] for _ in range(5))
    assert p.n == emitted <= int(rate * 5 * dt) + 1 + sum(c for _, c in bursts)
    assert _finite(p.pos, p.vel)
    sim.clusters.check(p.pos, p.vel, p.mass)


# -- one deterministic heavy case -------------------------------------------------------

def test_a_million_particles_in_one_grid_cell():
    n = 1_000_000
    rng = np.random.default_rng(0)
    params = SLODParams(8, 0.5)
    h = params.grid_cell
    # all inside one cell of the grid (a cube well within [0, h)^3)
    pos = (0.25 + 0.5 * rng.random((n, 3))) * h
    p = slodpy.ParticleSet(pos, rng.normal(0, 1e-3, (n, 3)))
    sim = slodpy.Simulation(p, [slodpy.Gravity()], [slodpy.Plane()], dt=1 / 60, slod=params)
    boxes = sim.clusters.cell_boxes()  # every kd leaf (any mass bin) in the one grid cell
    assert np.all(boxes[:, 0] >= 0.0) and np.all(boxes[:, 1] <= h)
    s = sim.step()
    assert s["n_particles"] == n and _finite(p.pos, p.vel)
    assert np.all(p.pos[:, 2] >= 0.0)
    sim.clusters.check(p.pos, p.vel, p.mass)
    assert np.all(sim.clusters.sizes <= 8)


@pytest.mark.parametrize("n", [2, 1000])
def test_coincident_particles_cluster_within_the_limits(n):
    p = slodpy.ParticleSet(np.full((n, 3), 0.3))
    sim = slodpy.Simulation(p, [slodpy.Gravity()], [slodpy.Plane()],
                            slod=SLODParams(8, 0.5))
    sim.run(3, progress=False)
    sim.clusters.check(p.pos, p.vel, p.mass)
    assert sim.clusters.n_clusters == -(-n // 8)  # as few clusters as the size limit allows


@FUZZ
@given(n=st.integers(0, 40), d=st.sampled_from([2, 3]), scale=st.sampled_from(SCALES),
       layout=st.sampled_from(["coincident", "spread"]),
       method=st.sampled_from(["direct", "barnes-hut"]),
       softening=st.sampled_from([0.0, 1e-3]))
def test_nbody_fields_stay_finite_on_hostile_clouds(n, d, scale, layout, method, softening):
    from slodpy.nbody import accelerations, potential

    pos, _, mass = _cloud(n, d, layout, scale, 1)
    try:
        acc = accelerations(pos, mass, method=method, softening=softening * scale)
        phi = potential(pos, mass, method=method, softening=softening * scale)
    except ValueError as exc:
        # a field beyond double precision (bodies or softening ~1e-103 of G m) is refused
        assert "overflows double precision" in str(exc)
        assert scale * max(softening, 1.0) < 1e-100
        return
    assert acc.shape == (n, d) and phi.shape == (n,)
    assert _finite(acc, phi)
