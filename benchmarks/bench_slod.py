"""SLOD bookkeeping and incremental maintenance against rebuilds and the memory floor.

Run::

    pytest benchmarks/bench_slod.py --benchmark-json=benchmarks/results/slod_bench.json

The state is a drifting cloud (a smoke-like puff): particles uniform in a
cube, moving with a shared velocity plus a little noise, so clusters form
and a small fraction of them leave their home box each step; ``sparse``
(8 particles per ``max_breadth^3`` cell, K = 16) and ``dense`` (64 per
cell, K = 128). Groups compare, at each size:

* ``bookkeeping``: CoM reduce + scatter + maintenance of one step, against
  ``np.copyto`` of pos and vel (the memory floor);
* ``regroup``: the incremental maintenance of one step, against the same
  subdivision rebuilt from scratch and a ``scipy.spatial.cKDTree``
  friends-of-friends regrouping (``query_pairs`` +
  ``connected_components``) at linking length ``max_breadth``;
* ``movers``: maintenance at 1e6 for steps moving more or fewer clusters out
  of their leaves (the cost follows the movers, not N);
* ``kill``: 0.5% of 1e6 particles die (dense cloud): ``ParticleSet.kill``
  (swap-remove) + ``SLODLayer.on_kill`` (``ClusterIndex.kill``), against two
  O(N) baselines: the former order-preserving compaction of the particle
  rows (:func:`compact_in_order`, kept here as the reference) and one CoM
  reduce pass (the floor of any index update that visits every particle,
  as the former relink of every member list did).
"""

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

import slodpy
from slodpy.slod import ClusterIndex, SLODLayer, SLODParams

SIZES = [pytest.param(100_000, marks=pytest.mark.quick), 1_000_000]  # 1e5: in the quick set
BREADTH = 0.05
#: sparse: ~8 particles per BREADTH^3 cell, small clusters (K = 16), friends-of-friends
#: at linking length BREADTH is affordable; dense: ~64 per cell, K = 128, clusters of ~50.
CLOUDS = {
    "sparse": (8.0, SLODParams(16, BREADTH, velocity_ratio=0.5, relative_angle=30.0)),
    "dense": (64.0, SLODParams(128, BREADTH, velocity_ratio=0.5, relative_angle=30.0)),
}


def _cloud(n, density, seed=0):
    rng = np.random.default_rng(seed)
    side = BREADTH * (n / density) ** (1 / 3)
    pos = rng.uniform(0.0, side, (n, 3))
    vel = np.array([1.0, 0.3, 0.5]) + rng.normal(0.0, 0.05, (n, 3))
    return pos, vel, rng.uniform(0.5, 1.5, n)


_CACHE = {}


def _index(n, cloud="sparse"):
    if (n, cloud) not in _CACHE:
        density, params = CLOUDS[cloud]
        pos, vel, mass = _cloud(n, density)
        _CACHE[n, cloud] = (ClusterIndex.build(params, pos, vel, mass), pos, vel, mass)
    return _CACHE[n, cloud]


def _drift(idx, pos, vel, mass, dt):
    """A stand-in engine step: every cluster drifts with its velocity (no forces).

    The CoM reduce is done every step (``com_refresh = 1``, the costliest setting).
    """
    core = idx._core
    core.reduce(pos, vel, mass)
    order = idx.order
    cp = core.slot_pos()[order]
    cv = core.slot_vel()[order]
    cp += dt * cv
    core.scatter(order, cp, cv, pos, vel, 1)


DT = 0.02 * BREADTH  # CoMs move 2% of a cell per step
CLOUD_IDS = list(CLOUDS)


@pytest.mark.parametrize("n", SIZES, ids=lambda n: f"n={n:.0e}")
def test_floor_copyto(benchmark, n):
    benchmark.group = f"bookkeeping n={n:.0e}"
    _, pos, vel, _ = _index(n)
    a, b = np.empty_like(pos), np.empty_like(vel)
    benchmark(lambda: (np.copyto(a, pos), np.copyto(b, vel)))


@pytest.mark.parametrize("cloud", CLOUD_IDS)
@pytest.mark.parametrize("n", SIZES, ids=lambda n: f"n={n:.0e}")
def test_bookkeeping_step(benchmark, n, cloud):
    benchmark.group = f"bookkeeping n={n:.0e}"
    idx, pos, vel, mass = _index(n, cloud)

    def one_step():
        _drift(idx, pos, vel, mass, DT)
        idx.maintain(pos, vel, mass)

    benchmark.pedantic(one_step, rounds=10, iterations=1, warmup_rounds=1)
    benchmark.extra_info["n_clusters"] = idx.n_clusters
    idx.take_counts()


@pytest.mark.parametrize("cloud", CLOUD_IDS)
@pytest.mark.parametrize("n", SIZES, ids=lambda n: f"n={n:.0e}")
def test_maintenance(benchmark, n, cloud):
    benchmark.group = f"regroup {cloud} n={n:.0e}"
    idx, pos, vel, mass = _index(n, cloud)
    idx.take_counts()
    benchmark.pedantic(lambda: idx.maintain(pos, vel, mass),
                       setup=lambda: _drift(idx, pos, vel, mass, DT), rounds=10, iterations=1)
    c = idx.take_counts()
    benchmark.extra_info.update(n_clusters=idx.n_clusters,
                                moved_fraction=c["n_moves"] / 10 / idx.n_clusters)
    idx.check(pos, vel, mass)


@pytest.mark.parametrize("cloud", CLOUD_IDS)
@pytest.mark.parametrize("n", SIZES, ids=lambda n: f"n={n:.0e}")
def test_rebuild_same_subdivision(benchmark, n, cloud):
    benchmark.group = f"regroup {cloud} n={n:.0e}"
    _, pos, vel, mass = _index(n, cloud)
    params = CLOUDS[cloud][1]
    out = benchmark.pedantic(lambda: ClusterIndex.build(params, pos, vel, mass),
                             rounds=3, iterations=1)
    benchmark.extra_info["n_clusters"] = out.n_clusters


def fof_groups(pos, linking_length):
    """Friends-of-friends groups: cKDTree pairs within ``linking_length``, then components."""
    pairs = cKDTree(pos).query_pairs(linking_length, output_type="ndarray")
    n = pos.shape[0]
    graph = coo_matrix((np.ones(len(pairs), dtype=np.int8), (pairs[:, 0], pairs[:, 1])),
                       shape=(n, n))
    return connected_components(graph, directed=False)


@pytest.mark.parametrize("n", SIZES, ids=lambda n: f"n={n:.0e}")
def test_rebuild_fof_ckdtree(benchmark, n):
    # sparse cloud only: on the dense one the pairs within BREADTH alone would need
    # ~n * 134 * 8 bytes (over 1 GB at 1e6)
    benchmark.group = f"regroup sparse n={n:.0e}"
    _, pos, _, _ = _index(n)
    k, _ = benchmark.pedantic(lambda: fof_groups(pos, BREADTH), rounds=2, iterations=1)
    benchmark.extra_info["n_groups"] = int(k)


@pytest.mark.parametrize("cloud", CLOUD_IDS)
@pytest.mark.parametrize("speed", [0.005, 0.02, 0.08, 0.3], ids=lambda s: f"drift={s}")
def test_maintenance_vs_movers(benchmark, speed, cloud):
    n = SIZES[-1]
    benchmark.group = f"movers {cloud} n={n:.0e}"
    idx, pos, vel, mass = _index(n, cloud)
    idx.take_counts()
    benchmark.pedantic(lambda: idx.maintain(pos, vel, mass),
                       setup=lambda: _drift(idx, pos, vel, mass, speed * BREADTH),
                       rounds=6, iterations=1)
    c = idx.take_counts()
    benchmark.extra_info.update(n_clusters=idx.n_clusters,
                                moved_fraction=c["n_moves"] / 6 / idx.n_clusters)


# -- deaths ---------------------------------------------------------------------------
KILL_N = 1_000_000
KILL_FRACTION = 0.005


def compact_in_order(p, dead):
    """The former ``ParticleSet.kill``: survivors keep their order, O(n) (reference only)."""
    keep = np.flatnonzero(~dead)
    m = keep.size
    for a in (p._pos, p._vel, p._mass, p._birth, p._life, p._ids):
        a[:m] = a[keep]
    p._n = m
    return keep


_KILL = {}


def _kill_state():
    if not _KILL:
        density, params = CLOUDS["dense"]
        pos, vel, mass = _cloud(KILL_N, density, seed=1)
        p = slodpy.ParticleSet(pos, vel, mass, capacity=KILL_N + KILL_N // 10)
        _KILL["p"], _KILL["layer"] = p, SLODLayer(params, p)
        _KILL["rng"] = np.random.default_rng(2)
    return _KILL["p"], _KILL["layer"], _KILL["rng"]


def _deaths_then_refill(p, layer, rng):
    """Top the set up to KILL_N (emission is not timed), then pick the rows to die."""
    if p.n < KILL_N:
        pos, vel, mass = _cloud(KILL_N - p.n, CLOUDS["dense"][0], seed=int(rng.integers(1 << 30)))
        layer.on_emit(p.emit(pos, vel, mass))
    dead = rng.choice(p.n, size=int(KILL_FRACTION * p.n), replace=False)
    return (dead,), {}


def test_kill_swap_remove_with_index(benchmark):
    benchmark.group = f"kill n={KILL_N:.0e} {KILL_FRACTION:.1%}"
    p, layer, rng = _kill_state()
    benchmark.pedantic(lambda dead: layer.on_kill(p.kill(dead)),
                       setup=lambda: _deaths_then_refill(p, layer, rng), rounds=8, iterations=1)
    layer.index.check(p.pos, p.vel, p.mass)
    benchmark.extra_info["n_clusters"] = layer.index.n_clusters


def test_kill_swap_remove_particles_only(benchmark):
    benchmark.group = f"kill n={KILL_N:.0e} {KILL_FRACTION:.1%}"
    rng = np.random.default_rng(3)
    pos, vel, mass = _cloud(KILL_N, 8.0, seed=3)
    state = {}

    def setup():
        state["p"] = slodpy.ParticleSet(pos, vel, mass)
        return (rng.choice(KILL_N, size=int(KILL_FRACTION * KILL_N), replace=False),), {}

    benchmark.pedantic(lambda dead: state["p"].kill(dead), setup=setup, rounds=8, iterations=1)


def test_kill_baseline_compact_in_order(benchmark):
    benchmark.group = f"kill n={KILL_N:.0e} {KILL_FRACTION:.1%}"
    rng = np.random.default_rng(3)
    pos, vel, mass = _cloud(KILL_N, 8.0, seed=3)
    state = {}

    def setup():
        state["p"] = slodpy.ParticleSet(pos, vel, mass)
        return (rng.random(KILL_N) < KILL_FRACTION,), {}

    benchmark.pedantic(lambda dead: compact_in_order(state["p"], dead), setup=setup, rounds=8,
                       iterations=1)


def test_kill_baseline_index_reduce_pass(benchmark):
    benchmark.group = f"kill n={KILL_N:.0e} {KILL_FRACTION:.1%}"
    p, layer, _ = _kill_state()
    benchmark.pedantic(lambda: layer.index.reduce(p.pos, p.vel, p.mass), rounds=8, iterations=1)
