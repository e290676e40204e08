"""Emitters: counts over long runs, bursts, determinism, geometry of the samples."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from slodpy.emitters import BoxEmitter, ConeEmitter, DiskEmitter, Emitter, PointEmitter
from slodpy.particles import ParticleSet
from slodpy.simulation import Simulation


def total(emitter, dt, steps, t0=0.0):
    t, n = t0, 0
    for _ in range(steps):
        batch = emitter.generate(t, dt)
        if batch is not None:
            n += len(batch[0])
        t += dt
    return n


def angles_deg(vel, direction):
    unit = vel / np.linalg.norm(vel, axis=1)[:, None]
    return np.degrees(np.arccos(np.clip(unit @ direction, -1.0, 1.0)))


@settings(max_examples=60, deadline=None)
@given(rate=st.floats(0.0, 2000.0), dt=st.floats(1e-3, 0.2), steps=st.integers(1, 400))
def test_rate_over_a_long_run(rate, dt, steps):
    n = total(PointEmitter([0.0, 0.0, 0.0], rate), dt, steps)
    assert abs(n - math.floor(rate * dt * steps)) <= 1


def test_fractional_rate_emits_every_few_steps():
    em = PointEmitter([0.0, 0.0], rate=2.5)
    counts = [0 if (b := em.generate(i * 0.1, 0.1)) is None else len(b[0]) for i in range(40)]
    assert sum(counts) == 10                        # 2.5 per s over 4 s
    assert max(counts) == 1 and counts.count(1) == 10


def test_start_stop_window():
    em = BoxEmitter([0.0, 0.0, 0.0], [1.0, 1.0, 1.0], rate=100.0, start=1.0, stop=2.5)
    assert total(em, 0.01, 100) == 0                 # before start
    assert abs(total(em, 0.01, 300, t0=1.0) - 150) <= 1
    assert total(em, 0.01, 100, t0=4.0) == 0         # after stop


def test_bursts_fire_once_at_their_step():
    em = PointEmitter([0.0, 0.0, 0.0], bursts=[(0.5, 100), (0.05, 7), (0.5, 3)])
    counts = [0 if (b := em.generate(i * 0.1, 0.1)) is None else len(b[0]) for i in range(10)]
    assert counts == [7, 0, 0, 0, 0, 103, 0, 0, 0, 0]
    late = PointEmitter([0.0, 0.0, 0.0], bursts=[(0.2, 4)])
    b = late.generate(3.0, 0.1)                      # a burst already due fires at once
    assert len(b[0]) == 4 and late.generate(3.1, 0.1) is None


SHAPES = [
    lambda seed: PointEmitter([1.0, 2.0, 3.0], 300.0, spread=25.0, seed=seed, speed_jitter=0.3),
    lambda seed: BoxEmitter([0.0, 0.0], [2.0, 1.0], 300.0, spread=40.0, seed=seed),
    lambda seed: DiskEmitter([0.0, 0.0, 0.0], 2.0, 300.0, seed=seed, lifetime=3.0,
                             lifetime_jitter=0.5),
    lambda seed: ConeEmitter([0.0, 0.0, 1.0], 300.0, spread=20.0, length=0.5, seed=seed),
]


@pytest.mark.parametrize("make", SHAPES, ids=["point", "box", "disk", "cone"])
def test_same_seed_same_arrays(make):
    a, b, c = make(42), make(42), make(43)
    for i in range(5):
        xa, xb, xc = a.generate(i * 0.02, 0.02), b.generate(i * 0.02, 0.02), c.generate(i * 0.02,
                                                                                        0.02)
        for u, v in zip(xa, xb, strict=True):
            np.testing.assert_array_equal(u, v)
        assert not all(np.array_equal(u, v) for u, v in zip(xa, xc, strict=True))
    first = [x.copy() for x in make(42).generate(0.0, 0.02)]
    a.reset()
    for u, v in zip(first, a.generate(0.0, 0.02), strict=True):
        np.testing.assert_array_equal(u, v)


def test_point_emitter_jet_and_cone_of_directions():
    jet = PointEmitter([1.0, 2.0, 3.0], direction=[0.0, 3.0, 4.0], speed=2.0)
    pos, vel, mass, life = jet.sample(50)
    np.testing.assert_array_equal(pos, np.tile([1.0, 2.0, 3.0], (50, 1)))
    np.testing.assert_allclose(vel, np.tile([0.0, 1.2, 1.6], (50, 1)))
    np.testing.assert_array_equal(mass, 1.0)
    assert np.all(np.isinf(life))
    direction = np.array([1.0, -1.0, 2.0]) / np.sqrt(6.0)
    spray = PointEmitter([0.0, 0.0, 0.0], direction=direction, spread=30.0, speed=5.0,
                         speed_jitter=0.2, seed=1)
    _, vel, _, _ = spray.sample(40_000)
    ang = angles_deg(vel, direction)
    assert ang.max() <= 30.0 + 1e-9
    speed = np.linalg.norm(vel, axis=1)
    assert speed.min() >= 4.0 - 1e-12 and speed.max() <= 6.0 + 1e-12
    # uniform by solid angle: cos(theta) uniform on [cos 30deg, 1]
    cos_t = np.cos(np.radians(ang))
    assert cos_t.mean() == pytest.approx((1 + np.cos(np.radians(30.0))) / 2, abs=1e-3)
    # azimuthally symmetric: the mean direction is the axis
    mean_dir = (vel / speed[:, None]).mean(axis=0)
    np.testing.assert_allclose(mean_dir / np.linalg.norm(mean_dir), direction, atol=5e-3)


def test_isotropic_spread():
    _, vel, _, _ = PointEmitter([0.0, 0.0, 0.0], spread=180.0, seed=3).sample(40_000)
    np.testing.assert_allclose(vel.mean(axis=0), 0.0, atol=0.02)
    np.testing.assert_allclose((vel * vel).mean(axis=0), 1 / 3, atol=0.01)


def test_2d_spread_uniform_in_angle():
    em = PointEmitter([0.0, 0.0], spread=60.0, direction=[1.0, 0.0], seed=2)
    _, vel, _, _ = em.sample(20_000)
    theta = np.degrees(np.arctan2(vel[:, 1], vel[:, 0]))
    assert np.abs(theta).max() <= 60.0 + 1e-9
    hist, _ = np.histogram(theta, bins=6, range=(-60, 60))
    np.testing.assert_allclose(hist / len(theta), 1 / 6, atol=0.015)


def test_box_positions_uniform_in_box():
    low, high = np.array([-1.0, 0.0, 2.0]), np.array([1.0, 0.5, 2.0])   # flat in z
    pos, _, _, _ = BoxEmitter(low, high, seed=4).sample(20_000)
    assert np.all(pos >= low) and np.all(pos <= high)
    np.testing.assert_allclose(pos.mean(axis=0), (low + high) / 2, atol=0.02)
    np.testing.assert_allclose(pos.var(axis=0), (high - low) ** 2 / 12, atol=0.01)


def test_disk_positions_uniform_over_the_disk():
    normal = np.array([0.0, 1.0, 1.0]) / np.sqrt(2.0)
    center = np.array([1.0, 2.0, 3.0])
    pos, vel, _, _ = DiskEmitter(center, 2.0, direction=normal, seed=5).sample(40_000)
    rel = pos - center
    np.testing.assert_allclose(rel @ normal, 0.0, atol=1e-12)         # in the disk's plane
    r = np.linalg.norm(rel, axis=1)
    assert r.max() <= 2.0 + 1e-12
    assert np.mean(r < 2.0 / np.sqrt(2.0)) == pytest.approx(0.5, abs=0.01)   # by area
    np.testing.assert_allclose(vel, np.tile(normal, (40_000, 1)), atol=1e-12)
    pos2, _, _, _ = DiskEmitter([0.0, 1.0], 0.5, seed=5).sample(10_000)     # 2-D: a segment
    np.testing.assert_array_equal(pos2[:, 1], 1.0)
    assert np.abs(pos2[:, 0]).max() <= 0.5 and np.abs(pos2[:, 0]).mean() == pytest.approx(
        0.25, abs=0.01)


@pytest.mark.parametrize("d", [2, 3])
def test_cone_emitter_volume_and_directions(d):
    apex = np.arange(d, dtype=float)
    axis = np.zeros(d)
    axis[0] = 1.0
    em = ConeEmitter(apex, spread=35.0, length=2.0, direction=axis, speed=3.0, seed=6)
    pos, vel, _, _ = em.sample(40_000)
    rel = pos - apex
    dist = np.linalg.norm(rel, axis=1)
    assert dist.max() <= 2.0 + 1e-12
    # each particle starts on its own ray from the apex and moves along it
    np.testing.assert_allclose(rel, dist[:, None] * vel / 3.0, atol=1e-12)
    assert angles_deg(vel, axis).max() <= 35.0 + 1e-9
    # uniform in the volume of the sector: P(dist < L/2) = (1/2)^d
    assert np.mean(dist < 1.0) == pytest.approx(0.5 ** d, abs=0.01)


def test_lifetimes_and_masses():
    em = PointEmitter([0.0, 0.0], lifetime=2.0, lifetime_jitter=0.25, mass=0.3, seed=1)
    _, _, mass, life = em.sample(10_000)
    np.testing.assert_array_equal(mass, 0.3)
    assert life.min() >= 1.5 and life.max() <= 2.5
    assert life.mean() == pytest.approx(2.0, abs=0.02)


def test_simulation_emits_ages_and_kills():
    em = PointEmitter([0.0, 0.0, 1.0], rate=200.0, lifetime=0.25, speed=1.0, seed=0)
    sim = Simulation(ParticleSet.empty(3), emitters=[em], dt=0.01)
    stats = sim.run(100)
    emitted = sum(s["n_emitted"] for s in stats)
    assert abs(emitted - 200) <= 1
    assert emitted - sum(s["n_killed"] for s in stats) == sim.particles.n
    # steady state: a particle survives lifetime / dt - 1 = 24 steps after its own, 2 per step
    assert 46 <= sim.particles.n <= 50
    assert np.all(sim.particles.age < 0.25 + 1e-9)


@pytest.mark.parametrize("make,name", [
    (lambda: PointEmitter([0.0, 0.0], rate=-1.0), "rate"),
    (lambda: PointEmitter([0.0, 0.0], rate=np.nan), "rate"),
    (lambda: PointEmitter([0.0, np.inf]), "position"),
    (lambda: PointEmitter([0.0, 0.0], speed=-1.0), "speed"),
    (lambda: PointEmitter([0.0, 0.0], speed_jitter=2.0), "speed_jitter"),
    (lambda: PointEmitter([0.0, 0.0], spread=181.0), "spread"),
    (lambda: PointEmitter([0.0, 0.0], direction=[0.0, 0.0]), "direction"),
    (lambda: PointEmitter([0.0, 0.0], direction=[0.0, 0.0, 1.0]), "direction"),
    (lambda: PointEmitter([0.0, 0.0], direction=[np.nan, 1.0]), "direction"),
    (lambda: PointEmitter([0.0, 0.0], mass=0.0), "mass"),
    (lambda: PointEmitter([0.0, 0.0], lifetime=-1.0), "lifetime"),
    (lambda: PointEmitter([0.0, 0.0], lifetime=np.nan), "lifetime"),
    (lambda: PointEmitter([0.0, 0.0], lifetime_jitter=1.0), "lifetime_jitter"),
    (lambda: PointEmitter([0.0, 0.0], bursts=[(1.0, -3)]), "bursts"),
    (lambda: PointEmitter([0.0, 0.0], bursts=[1.0]), "bursts"),
    (lambda: PointEmitter([0.0, 0.0], bursts=[(np.nan, 3)]), "bursts"),
    (lambda: PointEmitter([0.0, 0.0], start=2.0, stop=1.0), "stop"),
    (lambda: PointEmitter([0.0, 0.0], seed=-1), "seed"),
    (lambda: BoxEmitter([0.0, 1.0], [1.0, 0.0]), "high"),
    (lambda: BoxEmitter([0.0, 1.0], [1.0, 0.0, 2.0]), "high"),
    (lambda: DiskEmitter([0.0, 0.0, 0.0], 0.0), "radius"),
    (lambda: DiskEmitter([0.0, 0.0, 0.0], 1.0, normal=[0.0, 0.0, 0.0]), "normal"),
    (lambda: ConeEmitter([0.0, 0.0, 0.0], length=-1.0), "length"),
    (lambda: Emitter(d=4), "d"),
])
def test_invalid_parameters(make, name):
    with pytest.raises((ValueError, TypeError), match=name):
        make()


@pytest.mark.parametrize("dt", [0.0, -0.01, np.nan])
def test_generate_rejects_bad_dt(dt):
    with pytest.raises(ValueError, match="dt"):
        PointEmitter([0.0, 0.0], rate=10.0).generate(0.0, dt)


def test_base_emitter_has_no_shape():
    with pytest.raises(NotImplementedError):
        Emitter(rate=100.0).generate(0.0, 0.1)


@pytest.mark.parametrize("d", [2, 3])
@pytest.mark.parametrize("with_offset", [False, True])
def test_span_gives_the_broadcast_expressions_bits(d, with_offset):
    # the emitters' positions and directions, column by column: the same sums in the same
    # order as the broadcast expression they replace, so the same bits
    from slodpy.emitters import _span

    rng = np.random.default_rng(d + 2 * with_offset)
    n = 1001
    k = d if not with_offset else d - 1
    coeffs = tuple(rng.normal(size=n) * 10.0 ** rng.integers(-3, 4) for _ in range(k))
    vectors = rng.normal(size=(k, d))
    offset = rng.normal(size=d) * 100.0 if with_offset else None
    want = coeffs[0][:, None] * vectors[0]
    if with_offset:
        want = offset + want
    for c, v in zip(coeffs[1:], vectors[1:], strict=True):
        want = want + c[:, None] * v
    got = _span(coeffs, vectors, offset)
    assert got.shape == (n, d) and got.flags.c_contiguous
    assert np.array_equal(got, want)


def test_disk_and_cone_samples_are_the_broadcast_formulas():
    from slodpy.emitters import ConeEmitter, DiskEmitter

    disk = DiskEmitter((0.0, 0.0, 0.1), 0.6, rate=10.0, speed=0.6, spread=20.0, seed=3)
    rng = np.random.default_rng(3)  # the emitter's own generator, seeded alike
    pos, vel, _, _ = disk.sample(500)
    r = disk.radius * np.sqrt(rng.uniform(0.0, 1.0, 500))
    phi = rng.uniform(0.0, 2.0 * np.pi, 500)
    want = (disk.center + (r * np.cos(phi))[:, None] * disk._plane[0]
            + (r * np.sin(phi))[:, None] * disk._plane[1])
    assert np.array_equal(pos, want)
    alpha = np.radians(20.0)
    cos_t = 1.0 - rng.uniform(0.0, 1.0, 500) * (1.0 - np.cos(alpha))
    sin_t = np.sqrt(np.maximum(1.0 - cos_t * cos_t, 0.0))
    phi = rng.uniform(0.0, 2.0 * np.pi, 500)
    f = disk._frame
    direction = (cos_t[:, None] * f[0] + (sin_t * np.cos(phi))[:, None] * f[1]
                 + (sin_t * np.sin(phi))[:, None] * f[2])
    assert np.array_equal(vel, direction * 0.6)
    cone = ConeEmitter((0.0, 0.0), rate=10.0, spread=40.0, speed=2.0, seed=5)
    rng = np.random.default_rng(5)
    _, vel, _, _ = cone.sample(300)
    theta = np.radians(40.0) * rng.uniform(-1.0, 1.0, 300)
    f = cone._frame
    assert np.array_equal(vel, (np.cos(theta)[:, None] * f[0] + np.sin(theta)[:, None] * f[1])
                          * 2.0)
