"""The members' update of each SLOD motion mode, side by side on the same clusters.

Run::

    pytest benchmarks/bench_motion.py --benchmark-json=benchmarks/results/motion_bench.json

The state is the prefilled smoke scene, clustered once (K = 64, B = 0.5); each
benchmark times one members' pass on it: ``rigid`` (``HybridIndex.scatter``, the
paper's update), ``drift`` and ``affine`` (``HybridIndex.scatter_motion``, which
also recomputes every cluster's box from its moved members; on one thread and on
two, the rows cut in blocks with boxes merged by min/max), with the
``np.copyto`` of pos and vel as the memory floor. The pass moves the particles
by the same centres of mass each round, so rounds repeat the same work. Rounds
of the four arms are interleaved by pytest-benchmark's group order; compare the
ratios within a group.
"""

import numpy as np
import pytest

import slodpy
from slodpy.slod import SLODParams

SIZES = [pytest.param(100_000, marks=pytest.mark.quick), 1_000_000]  # 1e5: in the quick set


@pytest.fixture(scope="module", params=SIZES, ids=lambda n: f"n={n:.0e}")
def clustered(request):
    n = request.param
    sim = slodpy.scenes.build("smoke", n=n, seed=0, prefill=True)
    sim.slod = SLODParams(64, 0.5, velocity_ratio=0.3, relative_angle=60.0, rest_speed=0.1)
    layer = sim._slod
    core = layer.index._core
    order = layer.index.order
    m = order.size
    jx = np.random.default_rng(0).normal(scale=0.1, size=(m, 3, 3))
    pos, vel, _ = sim.particles._state()  # writable: the pass moves the particles in place
    return {"n": n, "core": core, "order": order, "p": sim.particles, "pos": pos, "vel": vel,
            "com_pos": layer.index.com_pos, "com_vel": layer.index.com_vel, "jx": jx,
            "none": np.zeros((1, 3, 3))}


def _rigid(c):
    c["core"].scatter(c["order"], c["com_pos"], c["com_vel"], c["pos"], c["vel"], 1)


def _drift(c, nthreads=1):
    c["core"].scatter_motion(c["order"], c["com_pos"], c["com_vel"], c["pos"], c["vel"],
                             1, 1 / 30, 1.0, 1 / 30, 0.5 / 900, c["none"], c["none"], False,
                             nthreads)


def _affine(c, nthreads=1):
    c["core"].scatter_motion(c["order"], c["com_pos"], c["com_vel"], c["pos"], c["vel"],
                             2, 1 / 30, 0.977, 0.0329, 5.5e-4, c["jx"], c["none"], False,
                             nthreads)


def _floor(c):
    p = c["p"]
    np.copyto(c.setdefault("buf_pos", np.empty_like(p.pos)), p.pos)
    np.copyto(c.setdefault("buf_vel", np.empty_like(p.vel)), p.vel)


@pytest.mark.parametrize("arm", ["floor", "rigid", "drift", "affine", "drift 2 threads",
                                 "affine 2 threads"])
def test_members_pass(benchmark, clustered, arm):
    benchmark.group = f"members pass, smoke n={clustered['n']:.0e}"
    fn = {"floor": _floor, "rigid": _rigid, "drift": _drift, "affine": _affine,
          "drift 2 threads": lambda c: _drift(c, 2),
          "affine 2 threads": lambda c: _affine(c, 2)}[arm]
    benchmark.extra_info.update(n=clustered["n"], clusters=int(clustered["order"].size))
    benchmark.pedantic(fn, args=(clustered,), rounds=20, iterations=1, warmup_rounds=2)
