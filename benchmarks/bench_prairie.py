"""Prairie kernels and frames under pytest-benchmark.

Run: ``pytest benchmarks/bench_prairie.py --benchmark-json=out.json``.
Compare the compiled blade against its NumPy twin (same blades, same wind),
and a frame per quality preset on the 60 m field (about 1e6 blades per image
at high quality). The script ``benchmarks/prairie_speed.py`` interleaves the
arms and writes the results the docs quote.
"""

import numpy as np
import pytest

from slodpy.prairie import blade as B
from slodpy.prairie import scene

N = 200_000


@pytest.fixture(scope="module")
def blades():
    rng = np.random.default_rng(0)
    v0 = np.column_stack([rng.uniform(0, 10, (N, 2)), np.zeros(N)])
    h = rng.uniform(0.3, 0.6, N)
    s = rng.uniform(54, 66, N)
    wind = np.zeros((N, 3))
    wind[:, 0] = 4.0
    return v0, h, s, wind


@pytest.mark.parametrize("arm", ["compiled", "numpy"])
def test_near_blade_frame(benchmark, blades, arm):
    benchmark.group = f"near blade, one frame of {N} blades"
    v0, h, s, wind = blades
    v1, v2 = B.rest_pose(v0, h)
    vel = np.zeros((N, 3))
    fn = B.step if arm == "compiled" else B.step_numpy
    benchmark.pedantic(fn, args=(v0, h, s, v1, v2, vel, wind, 1 / 60), rounds=5,
                       warmup_rounds=1)


@pytest.mark.parametrize("quality", ["low", "medium", "high"])
def test_prairie_frame(benchmark, quality):
    benchmark.group = "prairie frame, 60 m field"
    prairie, path = scene.build(quality, "gust", size=60.0)
    clock = {"k": 0}

    def frame():
        f = prairie.step(path.at(clock["k"] / 60), 1 / 60)
        clock["k"] += 1
        return f

    for _ in range(5):
        frame()
    benchmark.pedantic(frame, rounds=30, warmup_rounds=2)
