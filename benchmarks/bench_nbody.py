"""slodpy n-body gravity against pytreegrav, side by side (pytest-benchmark).

Run::

    pytest benchmarks/bench_nbody.py --benchmark-json=out.json
    SLODPY_BENCH_LARGE=1 pytest benchmarks/bench_nbody.py   # adds N = 1e6 and brute force at 1e5

Both codes use 2 threads on a Plummer sphere. slodpy's Barnes-Hut runs at
the theta that gives a p99 force error no worse than pytreegrav's at its
default theta = 0.7 (measured by ``benchmarks/nbody_scaling.py``, the source
of the numbers in ``docs/nbody.md``; the test asserts the match, so a change
in accuracy shows up here). pytreegrav compiles for ~30-60 s on its first
call; a session-scoped fixture pays that once, before any timing. The
fresh-process benchmark measures that first call for both codes.
"""

import os
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
import nbody_scaling  # noqa: E402

import slodpy.nbody as nb  # noqa: E402

pytreegrav = pytest.importorskip("pytreegrav")

THREADS = 2
LARGE = os.environ.get("SLODPY_BENCH_LARGE", "") not in ("", "0")
SIZES = [pytest.param(10_000, marks=pytest.mark.quick), 100_000] + ([1_000_000] if LARGE else [])
#: slodpy theta (monopole) matching pytreegrav's p99 error at theta = 0.7, per N
SLOD_THETA = {10_000: 0.7, 100_000: 0.6, 1_000_000: 0.7}
N_CHECK = 1000


@pytest.fixture(scope="session", autouse=True)
def _threads_and_jit():
    os.environ["NUMBA_NUM_THREADS"] = str(THREADS)
    x = np.random.default_rng(0).normal(size=(2000, 3))
    pytreegrav.Accel(x, np.ones(2000), np.zeros(2000), theta=0.7, parallel=True, method="tree")
    pytreegrav.Accel(x, np.ones(2000), np.zeros(2000), parallel=True, method="bruteforce")


@pytest.fixture(scope="module", params=SIZES, ids=lambda n: f"N={n:.0e}")
def plummer(request):
    n = request.param
    pos, _, mass = nb.plummer_sphere(n, seed=2024)
    idx = np.sort(np.random.default_rng(1).choice(n, N_CHECK, replace=False))
    exact = nb.accelerations(pos, mass, method="direct", targets=idx, workers=THREADS)
    return n, pos, mass, idx, exact


def _p99(a, idx, exact):
    e = np.linalg.norm(a[idx] - exact, axis=1) / np.linalg.norm(exact, axis=1)
    return float(np.percentile(e, 99))


def _rounds(n):
    return 5 if n <= 10_000 else (3 if n <= 100_000 else 1)


def test_tree_pytreegrav(benchmark, plummer):
    n, pos, mass, idx, exact = plummer
    h = np.zeros(n)
    benchmark.group = f"tree N={n:.0e}"
    a = benchmark.pedantic(pytreegrav.Accel, args=(pos, mass, h),
                           kwargs=dict(theta=0.7, parallel=True, method="tree"),
                           rounds=_rounds(n), iterations=1)
    benchmark.extra_info["p99_err"] = _p99(a, idx, exact)


def _tree_slodpy(benchmark, plummer, **extra):
    """slodpy's tree at the theta matching pytreegrav's p99 (``extra``: more arguments,
    recorded in the benchmark's extra info)."""
    n, pos, mass, idx, exact = plummer
    theta = SLOD_THETA[n]
    benchmark.group = f"tree N={n:.0e}"
    a = benchmark.pedantic(nb.accelerations, args=(pos, mass),
                           kwargs=dict(method="barnes-hut", theta=theta, workers=THREADS,
                                       **extra),
                           rounds=_rounds(n), iterations=1)
    p99 = _p99(a, idx, exact)
    benchmark.extra_info.update(p99_err=p99, theta=theta, **extra)
    # the comparison is only fair at equal accuracy: no worse than pytreegrav at 0.7
    h = np.zeros(n)
    ref = pytreegrav.Accel(pos, mass, h, theta=0.7, parallel=True, method="tree")
    assert p99 <= _p99(ref, idx, exact)


def test_tree_slodpy(benchmark, plummer):
    _tree_slodpy(benchmark, plummer)


def test_tree_slodpy_mixed(benchmark, plummer):
    """The same theta with ``precision="mixed"`` (single-precision monopole pairs)."""
    _tree_slodpy(benchmark, plummer, precision="mixed")


@pytest.mark.parametrize("tidal", [False, True], ids=["acc", "acc+tidal"])
def test_tree_slodpy_tidal_cost(benchmark, plummer, tidal):
    """What ``tidal=True`` adds to a Barnes-Hut evaluation (quadrupole, theta = 0.7)."""
    n, pos, mass, *_ = plummer
    benchmark.group = f"tidal N={n:.0e}"
    res = benchmark.pedantic(nb.accelerations, args=(pos, mass),
                             kwargs=dict(method="barnes-hut", theta=0.7, quadrupole=True,
                                         tidal=tidal, workers=THREADS),
                             rounds=_rounds(n), iterations=1)
    if tidal:
        assert res[1].shape == (n, 3, 3)


def _direct_sizes(n):
    if n > 100_000 or (n == 100_000 and not LARGE):
        pytest.skip("brute force at this N only with SLODPY_BENCH_LARGE=1")


def test_direct_pytreegrav(benchmark, plummer):
    n, pos, mass, *_ = plummer
    _direct_sizes(n)
    benchmark.group = f"direct N={n:.0e}"
    benchmark.pedantic(pytreegrav.Accel, args=(pos, mass, np.zeros(n)),
                       kwargs=dict(parallel=True, method="bruteforce"),
                       rounds=3 if n <= 10_000 else 1, iterations=1)


def test_direct_slodpy(benchmark, plummer):
    n, pos, mass, idx, exact = plummer
    _direct_sizes(n)
    benchmark.group = f"direct N={n:.0e}"
    a = benchmark.pedantic(nb.accelerations, args=(pos, mass),
                           kwargs=dict(method="direct", workers=THREADS),
                           rounds=3 if n <= 10_000 else 1, iterations=1)
    assert np.array_equal(a[idx], exact)


@pytest.mark.parametrize("code", ["slodpy", "pytreegrav"])
def test_first_call_fresh_process(benchmark, code):
    """Import + first call - steady call, in a fresh interpreter (N = 1e4)."""
    benchmark.group = "first call in a fresh process"
    res = benchmark.pedantic(nbody_scaling.first_call, args=(code, THREADS), rounds=1,
                             iterations=1)
    benchmark.extra_info.update(res)
