"""Per-step cost of field forces, colliders and emitters.

Run: ``pytest benchmarks/bench_fields.py --benchmark-json=out.json``.
Set ``SLODPY_BENCH_N`` to change the body count (default 1e6). Compare
ratios (e.g. turbulence against gravity + drag through the fused kernel, or
against the same sum in plain NumPy), not absolute times: the machine is shared.
"""

import os

import numpy as np
import pytest

from slodpy.colliders import Cone, HeightField, Plane, Sphere
from slodpy.emitters import ConeEmitter
from slodpy.forces import Attractor, Drag, Gravity, Turbulence, Vortex
from slodpy.integrate import Engine

N = int(float(os.environ.get("SLODPY_BENCH_N", "1e6")))


@pytest.fixture(scope="module")
def state():
    rng = np.random.default_rng(0)
    pos = rng.uniform(-5.0, 5.0, (N, 3))
    vel = rng.normal(size=(N, 3))
    return pos, vel


def _accumulate(force, pos, vel):
    out = np.zeros_like(pos)
    force.accumulate(pos, vel, None, 0.5, out)
    return out


@pytest.mark.parametrize("octaves", [1, 3])
def test_turbulence(benchmark, state, octaves):
    turb = Turbulence(1.0, 2.0, octaves=octaves)
    benchmark.pedantic(_accumulate, args=(turb, *state), rounds=5, warmup_rounds=1)


def test_turbulence_numpy_reference(benchmark, state):
    """The same 24-mode sum in plain NumPy (the speed-up of the compiled kernel)."""
    turb = Turbulence(1.0, 2.0, octaves=3)
    _, _, wavevec, pot, phase, omega = turb._modes(3)
    coef = np.cross(wavevec, pot)
    pos = state[0][: N // 10]

    def run():
        return np.cos(pos @ wavevec.T + (phase + 0.5 * omega)) @ coef

    benchmark.pedantic(run, rounds=3, warmup_rounds=0)


@pytest.mark.parametrize("force", [Vortex([0.0, 0.0, 0.0], 1.0), Attractor([0.0, 0.0, 0.0], 1.0,
                                                                             softening=0.1)],
                         ids=["vortex", "attractor"])
def test_numpy_fields(benchmark, state, force):
    benchmark.pedantic(_accumulate, args=(force, *state), rounds=5, warmup_rounds=1)


def test_engine_step_gravity_drag(benchmark, state):
    engine = Engine([Gravity(9.81), Drag(0.1)])
    pos, vel = state[0].copy(), state[1].copy()
    mass = np.ones(N)
    benchmark.pedantic(engine.step, args=(pos, vel, mass, 0.0, 1e-3), rounds=5, warmup_rounds=1)


def _collide(col, pos, vel):
    p, v = pos.copy(), vel.copy()
    col.collide(p, v)


@pytest.mark.parametrize("col", [
    Plane((0.0, 0.0, 1.0), 0.0),
    Sphere([0.0, 0.0, 0.0], 2.0),
    Cone([0.0, 0.0, 2.0], half_angle=30.0, height=3.0),
    HeightField(np.random.default_rng(1).uniform(-1, 1, (64, 64)), (-5.0, 5.0, -5.0, 5.0)),
], ids=["plane", "sphere", "cone", "heightfield"])
def test_colliders(benchmark, state, col):
    benchmark.pedantic(_collide, args=(col, *state), rounds=5, warmup_rounds=1)


def test_emitter_generate(benchmark):
    em = ConeEmitter([0.0, 0.0, 0.0], rate=N * 60.0, spread=20.0, length=0.1, speed_jitter=0.1,
                     lifetime=2.0, lifetime_jitter=0.2)
    benchmark.pedantic(em.generate, args=(0.0, 1 / 60), rounds=5, warmup_rounds=1)
