"""Full-detail step against the memory floor (np.copyto of pos and vel).

Run::

    pytest benchmarks/bench_engine.py --benchmark-json=benchmarks/results/engine.json

The scene is the foundation issue's: uniform gravity, linear drag and a
ground plane, velocity Verlet, dt = 1/60 s, particles in a box above the
ground with random velocities (some hit the ground each step).
"""

import numpy as np
import pytest

import slodpy

SIZES = [pytest.param(100_000, marks=pytest.mark.quick), 1_000_000]  # 1e5: in the quick set


def _state(n, seed=0):
    rng = np.random.default_rng(seed)
    pos = rng.uniform(-1, 1, size=(n, 3)) + [0, 0, 1.0]
    vel = rng.normal(scale=2.0, size=(n, 3))
    return pos, vel


@pytest.mark.parametrize("n", SIZES, ids=lambda n: f"n={n:.0e}")
def test_memory_floor_copyto(benchmark, n):
    benchmark.group = f"engine step n={n:.0e}"
    pos, vel = _state(n)
    dst_p, dst_v = np.empty_like(pos), np.empty_like(vel)

    def floor():
        np.copyto(dst_p, pos)
        np.copyto(dst_v, vel)

    benchmark(floor)


@pytest.mark.parametrize("integrator", ["verlet", "exact", "euler"])
@pytest.mark.parametrize("n", SIZES, ids=lambda n: f"n={n:.0e}")
def test_full_detail_step(benchmark, n, integrator):
    benchmark.group = f"engine step n={n:.0e}"
    pos, vel = _state(n)
    p = slodpy.ParticleSet(pos, vel)
    sim = slodpy.Simulation(p, [slodpy.Gravity(), slodpy.Drag(0.5)],
                            [slodpy.Plane(restitution=0.5, friction=0.1)],
                            integrator=integrator, dt=1 / 60)
    benchmark(sim.step)
    assert np.all(p.pos[:, 2] >= 0)
