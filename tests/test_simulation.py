"""Simulation: stats, clock injection, determinism, validation."""

import numpy as np
import pytest

import slodpy
from slodpy import _validate as V
from slodpy.simulation import STAT_NAMES


def test_stats_names_and_counts(rng):
    p = slodpy.ParticleSet(rng.normal(size=(20, 3)), lifetime=np.linspace(0.01, 1.0, 20))
    sim = slodpy.Simulation(p, [slodpy.Gravity()], dt=0.1)
    stats = sim.run(3, progress=False)
    for s in stats:
        assert set(STAT_NAMES) <= set(s)
    assert [s["step"] for s in stats] == [1, 2, 3]
    np.testing.assert_allclose([s["time"] for s in stats], [0.1, 0.2, 0.3])
    # lifetimes 0.01..1.0: after 0.3 s every particle with lifetime <= 0.3 is gone
    assert stats[-1]["n_particles"] == int(np.sum(np.linspace(0.01, 1.0, 20) > 0.3 + 1e-12))
    assert sum(s["n_killed"] for s in stats) == 20 - stats[-1]["n_particles"]
    assert all(s["n_entities"] == s["n_particles"] + s["n_killed"] for s in stats)


def test_injected_clock_gives_wall_time():
    ticks = iter(np.arange(0.0, 100.0, 0.25))
    sim = slodpy.Simulation(slodpy.ParticleSet(np.zeros((1, 2))), clock=lambda: next(ticks))
    s = sim.step()
    assert s["wall_time"] == 0.25


def test_cost_model_clock_is_deterministic():
    clock = slodpy.CostModelClock(a=1e-3, b=1e-4, c=0.5)
    sim = slodpy.Simulation(slodpy.ParticleSet(np.zeros((10, 3))), clock=clock)
    s = sim.step()
    assert s["wall_time"] == pytest.approx(10 * 1e-3 + 10 * 1e-4 + 0.5)


@pytest.mark.parametrize("dt", [0.0, -1.0, np.nan, np.inf])
def test_bad_dt(dt):
    with pytest.raises(ValueError, match="dt"):
        slodpy.Simulation(slodpy.ParticleSet(np.zeros((1, 3))), dt=dt)


def test_bad_components():
    p = slodpy.ParticleSet(np.zeros((1, 3)))
    with pytest.raises(TypeError, match=r"forces\[0\]"):
        slodpy.Simulation(p, forces=[object()])
    with pytest.raises(TypeError, match=r"colliders\[0\]"):
        slodpy.Simulation(p, colliders=["plane"])
    with pytest.raises(ValueError, match="integrator"):
        slodpy.Simulation(p, integrator="rk4")
    with pytest.raises(ValueError, match="n_steps"):
        slodpy.Simulation(p).run(-1)


def test_same_inputs_same_arrays_and_thread_independent(rng):
    n = 70_000
    assert V.threads_for(n, 2) == 2  # above the threading grain: two threads run
    pos = rng.normal(size=(n, 3)) + [0, 0, 3]
    vel = rng.normal(size=(n, 3))
    runs = []
    for workers in (1, 2, 1):
        p = slodpy.ParticleSet(pos, vel)
        sim = slodpy.Simulation(p, [slodpy.Gravity(), slodpy.Drag(0.3)],
                                [slodpy.Plane(restitution=0.4, friction=0.2)], dt=0.02,
                                workers=workers)
        sim.run(40, progress=False)
        runs.append((p.pos.copy(), p.vel.copy()))
    for other in runs[1:]:
        np.testing.assert_array_equal(runs[0][0], other[0])
        np.testing.assert_array_equal(runs[0][1], other[1])


def test_no_particle_below_the_ground_plane(rng):
    p = slodpy.ParticleSet(rng.uniform(-1, 1, size=(2000, 3)) + [0, 0, 0.5],
                           rng.normal(scale=5, size=(2000, 3)))
    sim = slodpy.Simulation(p, [slodpy.Gravity()], [slodpy.Plane(restitution=0.7)], dt=0.05)
    for _ in range(50):
        sim.step()
        assert np.all(p.pos[:, 2] >= 0.0)
