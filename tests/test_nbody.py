"""N-body gravity: direct summation and Barnes-Hut against independent references.

References: pair sums built on ``scipy.spatial.distance`` (exact to rounding),
the analytic Plummer potential, conservation of momentum and energy.
"""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.distance import cdist

from slodpy import ParticleSet, Simulation
from slodpy._core import _nbody
from slodpy.nbody import (
    AUTO_DIRECT_MAX,
    SIMD_LEVELS,
    NBodyGravity,
    accelerations,
    plummer_potential,
    plummer_sphere,
    potential,
    simd_level,
    simd_levels,
    total_energy,
    use_simd,
)

THETAS = (0.3, 0.5, 0.7, 1.0)


# ---------------------------------------------------------------------------
# independent references
# ---------------------------------------------------------------------------

def ref_fields(pos, mass, eps=0.0, G=1.0, targets=None):
    """Accelerations and potentials by explicit pair sums over a scipy distance matrix.

    Pair softening max(eps_i, eps_j); the self pair is removed by index.
    """
    pos = np.asarray(pos, float)
    n = len(pos)
    eps = np.broadcast_to(np.asarray(eps, float), (n,))
    tgt = np.arange(n) if targets is None else np.asarray(targets)
    tp = pos[tgt]
    r2 = cdist(tp, pos, "sqeuclidean") + np.maximum.outer(eps[tgt], eps) ** 2
    self_pair = tgt[:, None] == np.arange(n)[None, :]
    with np.errstate(divide="ignore"):
        inv = np.where(self_pair | (r2 == 0), 0.0, 1.0 / np.sqrt(r2))
    w = mass[None, :] * inv ** 3
    acc = np.stack([(w * (pos[None, :, k] - tp[:, None, k])).sum(1)
                    for k in range(pos.shape[1])], axis=1)
    phi = -(mass[None, :] * inv).sum(1)
    return G * acc, G * phi


def rel_err(a, ref):
    return np.linalg.norm(a - ref, axis=1) / np.linalg.norm(ref, axis=1)


def uniform_cube(n, seed, d=3):
    rng = np.random.default_rng(seed)
    return rng.uniform(-1.0, 1.0, (n, d)), np.full(n, 1.0 / n)


def _level(level):
    """A kernel level as a test parameter, skipped (with the reason) where the CPU lacks it."""
    return pytest.param(level, marks=pytest.mark.skipif(
        level not in simd_levels(),
        reason=f"no {level} on this CPU: its kernels cannot run, so the portable ones "
               "would only be compared with themselves"))


#: every kernel level; the vector ones, each compared with the portable kernels
ALL_LEVELS = [_level(level) for level in SIMD_LEVELS]
VECTOR_LEVELS = [_level(level) for level in SIMD_LEVELS[1:]]


@pytest.fixture
def kernel_level():
    """Leave the kernel level as it was after a test that changes it."""
    before = simd_level()
    yield
    use_simd(before)


def same_or_close(a, b, level, tol=1e-12):
    """The vector kernels agree with the portable ones to ~1e-15 (to ``tol`` of each row)."""
    assert a.shape == b.shape
    scale = np.abs(b).max(axis=tuple(range(1, b.ndim)), keepdims=True) if b.ndim > 1 \
        else np.abs(b)
    assert np.all(np.abs(a - b) <= tol * scale)


def by_level(level, fn, *args, **kwargs):
    """``fn(*args, **kwargs)`` with the kernels of ``level`` and with the portable ones."""
    use_simd(level)
    assert simd_level() == level
    got = fn(*args, **kwargs)
    use_simd("portable")
    return got, fn(*args, **kwargs)


def test_simd_level_selection(kernel_level):
    assert simd_levels()[0] == "portable" and set(simd_levels()) <= set(SIMD_LEVELS)
    assert use_simd(True) == simd_levels()[-1] == simd_level()   # the best by default
    assert use_simd(False) == "portable" and not _nbody.simd_kernels()
    for level in simd_levels():
        assert use_simd(level) == level == simd_level()
        assert _nbody.simd_kernels() == (level != "portable")
    for bad in ("sse", "AVX2", 1, None, 2.0):
        with pytest.raises(ValueError, match="level"):
            use_simd(bad)
    missing = [lv for lv in SIMD_LEVELS if lv not in simd_levels()]
    for level in missing:
        before = simd_level()
        with pytest.raises(ValueError, match=f"level='{level}'"):
            use_simd(level)
        assert simd_level() == before   # a refused level changes nothing


# ---------------------------------------------------------------------------
# direct summation
# ---------------------------------------------------------------------------

@pytest.mark.parametrize("level", ALL_LEVELS)
@pytest.mark.parametrize("d", [2, 3])
@pytest.mark.parametrize("soft", ["none", "scalar", "per-body"])
def test_direct_matches_scipy_reference(level, d, soft, kernel_level):
    use_simd(level)
    rng = np.random.default_rng(7 + d)
    n = 600
    pos = rng.normal(size=(n, d))
    mass = rng.uniform(0.5, 2.0, n)
    eps = {"none": 0.0, "scalar": 0.05, "per-body": rng.uniform(0.0, 0.1, n)}[soft]
    acc_ref, phi_ref = ref_fields(pos, mass, eps, G=2.5)
    acc = accelerations(pos, mass, method="direct", softening=eps, G=2.5)
    phi = potential(pos, mass, method="direct", softening=eps, G=2.5)
    assert acc.shape == (n, d) and phi.shape == (n,)
    assert rel_err(acc, acc_ref).max() < 1e-12
    assert np.max(np.abs(phi - phi_ref) / np.abs(phi_ref)) < 1e-12


@pytest.mark.parametrize("level", VECTOR_LEVELS)
@pytest.mark.parametrize("quad", [False, True])
def test_simd_and_portable_kernels_agree(level, quad, kernel_level):
    # n = 3001: lists and blocks whose length is not a multiple of 8 (tails)
    pos, _, mass = plummer_sphere(3001, seed=1)
    mass = mass * np.random.default_rng(2).uniform(0.5, 1.5, len(mass))
    eps = np.random.default_rng(3).uniform(0.0, 0.02, len(mass))
    for method in ("direct", "barnes-hut"):
        kw = dict(method=method, quadrupole=quad, softening=eps)
        acc, acc0 = by_level(level, accelerations, pos, mass, **kw)
        phi, phi0 = by_level(level, potential, pos, mass, **kw)
        same_or_close(acc, acc0, level)
        same_or_close(phi, phi0, level)
        assert np.abs(acc0).min() > 0 and np.all(phi0 < 0)
        # two kernels were compared (FMA rounds differently from the portable code)
        assert not np.array_equal(acc, acc0)


@pytest.mark.parametrize("level", VECTOR_LEVELS)
@pytest.mark.parametrize("method", ["direct", "barnes-hut"])
def test_simd_kernels_on_tails_coincident_bodies_and_the_skip_index(level, method,
                                                                     kernel_level):
    rng = np.random.default_rng(11)
    for n in (1, 2, 3, 5, 7, 8, 9, 15, 17, 31, 33, 100):
        pos = rng.normal(size=(n, 3))
        mass = rng.uniform(0.5, 2.0, n)
        for eps in (0.0, 0.1):
            kw = dict(method=method, softening=eps, theta=0.5, quadrupole=True)
            a, a0 = by_level(level, accelerations, pos, mass, **kw)
            f, f0 = by_level(level, potential, pos, mass, **kw)
            same_or_close(a, a0, level)
            same_or_close(f, f0, level)
            assert np.all(np.isfinite(a)) and np.all(np.isfinite(f))
    # coincident bodies without softening add nothing to each other; with it the
    # target's own term (the skip index) is left out of the potential and tidal sums
    pos = np.repeat(rng.normal(size=(300, 3)), 3, axis=0)
    mass = rng.uniform(0.5, 2.0, len(pos))
    idx = np.array([0, 1, 2, 450, 899, 17])
    free = pos[[5, 6, 7]] + np.array([0.0, 0.0, 1e-3])
    for eps in (0.0, 0.05):
        for targets in (None, idx, free):
            kw = dict(method=method, softening=eps, targets=targets, theta=0.5)
            (a, t), (a0, t0) = by_level(level, accelerations, pos, mass, tidal=True, **kw)
            f, f0 = by_level(level, potential, pos, mass, **kw)
            for got, ref in ((a, a0), (t, t0), (f, f0)):
                assert np.all(np.isfinite(got))
                same_or_close(got, ref, level)
    # the skip index really skips: body 0's potential with its twins 1 and 2
    # (theta tiny: the walk opens every node, so it sums the same pairs)
    f, _ = by_level(level, potential, pos, mass, method=method, softening=0.05,
                    targets=np.array([0]), theta=1e-6)
    ref = potential(np.delete(pos, 0, axis=0), np.delete(mass, 0), method="direct",
                    softening=0.05, targets=pos[:1])
    assert abs(f[0] / ref[0] - 1) < 1e-12


@pytest.mark.parametrize("level", VECTOR_LEVELS)
@pytest.mark.parametrize("scale", [1e-300, 1e-150, 1e150, 1e300])
def test_simd_kernels_on_huge_and_tiny_spans(level, scale, kernel_level):
    # squared distances underflow to 0 (1e-300), overflow to inf (1e300) or sit
    # near the ends of the double range (1e-150, 1e150: r^2 ~ 1e-300, 1e300, with
    # masses times scale^2, so accelerations are those of the unit system and
    # potentials those times scale): every level must do what the portable one does
    pos0, _, mass0 = plummer_sphere(500, seed=12)
    pos = pos0 * scale
    exact_range = scale in (1e-150, 1e150)
    mass = mass0 * scale**2 if exact_range else mass0
    for method in ("direct", "barnes-hut"):
        # theta tiny: the walk sums every pair too (so the unit system is a reference)
        kw = dict(method=method, softening=1e-3 * scale, theta=1e-6)
        a, a0 = by_level(level, accelerations, pos, mass, **kw)
        f, f0 = by_level(level, potential, pos, mass, **kw)
        same_or_close(a, a0, level)
        same_or_close(f, f0, level)
        if exact_range:
            # 1/sqrt over the whole double range: no over- or underflow on the way
            ref_a = accelerations(pos0, mass0, method="direct", softening=1e-3)
            ref_f = potential(pos0, mass0, method="direct", softening=1e-3) * scale
            assert rel_err(a, ref_a).max() < 1e-12 and rel_err(a0, ref_a).max() < 1e-12
            assert np.all(np.abs(f / ref_f - 1) < 1e-12)
            assert np.all(np.abs(f0 / ref_f - 1) < 1e-12)
        else:
            assert np.all(np.isfinite(a)) and np.all(np.isfinite(f))


@pytest.mark.parametrize("level", ALL_LEVELS)
@pytest.mark.parametrize("method", ["direct", "barnes-hut"])
def test_simd_results_do_not_depend_on_thread_count(level, method, kernel_level):
    # 5000 targets: 157 walk groups, 157 direct tiles, so both threads work
    use_simd(level)
    pos, _, mass = plummer_sphere(5000, seed=13)
    kw = dict(method=method, quadrupole=True, softening=0.01)
    a1 = accelerations(pos, mass, workers=1, **kw)
    a2 = accelerations(pos, mass, workers=2, **kw)
    f1 = potential(pos, mass, workers=1, **kw)
    f2 = potential(pos, mass, workers=2, **kw)
    assert np.array_equal(a1, a2) and np.array_equal(f1, f2)


def test_direct_conserves_momentum():
    pos, _, mass = plummer_sphere(2000, seed=3)
    mass = mass * np.random.default_rng(0).uniform(0.5, 1.5, len(mass))
    acc = accelerations(pos, mass, method="direct", softening=0.01)
    total = (mass[:, None] * acc).sum(0)
    scale = (mass[:, None] * np.abs(acc)).sum(0)
    assert np.all(np.abs(total) < 1e-13 * scale)


def test_auto_is_direct_for_small_systems():
    pos, _, mass = plummer_sphere(AUTO_DIRECT_MAX // 2, seed=4)
    assert np.array_equal(accelerations(pos, mass), accelerations(pos, mass, method="direct"))


# ---------------------------------------------------------------------------
# Barnes-Hut against direct
# ---------------------------------------------------------------------------

def _error_table(pos, mass):
    exact = accelerations(pos, mass, method="direct")
    table = {}
    for quad in (False, True):
        for theta in THETAS:
            a = accelerations(pos, mass, method="barnes-hut", theta=theta, quadrupole=quad)
            e = rel_err(a, exact)
            table[quad, theta] = (np.median(e), np.percentile(e, 99))
    return table


@pytest.mark.parametrize("system", ["plummer", "cube"])
def test_barnes_hut_error_shrinks_with_theta_and_quadrupole_helps(system):
    if system == "plummer":
        pos, _, mass = plummer_sphere(8000, seed=11)
    else:
        pos, mass = uniform_cube(8000, seed=12)
    table = _error_table(pos, mass)
    for quad in (False, True):
        med = [table[quad, t][0] for t in THETAS]
        p99 = [table[quad, t][1] for t in THETAS]
        assert all(np.diff(med) > 0), (quad, med)
        assert all(np.diff(p99) > 0), (quad, p99)
    for theta in THETAS:
        assert table[True, theta][0] < table[False, theta][0]
        assert table[True, theta][1] < table[False, theta][1]
    # loose absolute bounds (N = 8000; the docstring table is for N = 1e5)
    assert table[False, 0.7][1] < 2e-2
    assert table[False, 0.3][1] < 4e-3


def test_barnes_hut_potential_close_to_direct():
    pos, _, mass = plummer_sphere(6000, seed=5)
    exact = potential(pos, mass, method="direct", softening=0.01)
    for quad in (False, True):
        phi = potential(pos, mass, method="barnes-hut", theta=0.5, quadrupole=quad,
                        softening=0.01)
        assert np.max(np.abs(phi / exact - 1)) < 1e-3


def test_barnes_hut_tiny_theta_converges_to_direct():
    pos, mass = uniform_cube(3000, seed=6)
    exact = accelerations(pos, mass, method="direct")
    a = accelerations(pos, mass, method="barnes-hut", theta=0.05, quadrupole=True)
    assert rel_err(a, exact).max() < 1e-6


def test_barnes_hut_softening_per_body():
    rng = np.random.default_rng(8)
    pos, _, mass = plummer_sphere(4000, seed=8)
    eps = rng.uniform(0.0, 0.05, len(mass))
    exact, phi_ref = ref_fields(pos, mass, eps)
    a = accelerations(pos, mass, method="barnes-hut", theta=0.4, quadrupole=True, softening=eps)
    phi = potential(pos, mass, method="barnes-hut", theta=0.4, quadrupole=True, softening=eps)
    assert np.percentile(rel_err(a, exact), 99) < 2e-3
    assert np.max(np.abs(phi / phi_ref - 1)) < 1e-3


# ---------------------------------------------------------------------------
# the Plummer model
# ---------------------------------------------------------------------------

def test_potential_matches_analytic_plummer():
    pos, _, mass = plummer_sphere(20000, mass=2.0, a=0.5, G=1.0, seed=21)
    rng = np.random.default_rng(2)
    r = np.linspace(0.05, 3.0, 40)
    u = rng.normal(size=(40, 3))
    pts = r[:, None] * u / np.linalg.norm(u, axis=1)[:, None]
    exact = plummer_potential(r, M=2.0, a=0.5, G=3.0)
    for method in ("direct", "barnes-hut"):
        phi = potential(pos, mass, method=method, targets=pts, G=3.0, theta=0.5)
        # sampling noise of 2e4 bodies: ~0.5 %
        assert np.max(np.abs(phi / exact - 1)) < 0.02, method


def test_plummer_sphere_is_in_virial_equilibrium():
    pos, vel, mass = plummer_sphere(20000, mass=3.0, a=2.0, G=0.5, seed=22)
    assert pos.shape == (20000, 3) and vel.shape == (20000, 3)
    assert np.isclose(mass.sum(), 3.0)
    kin = 0.5 * np.sum(mass * (vel ** 2).sum(1))
    pot = 0.5 * np.dot(mass, potential(pos, mass, G=0.5, theta=0.5, quadrupole=True))
    # analytic Plummer potential energy: -3 pi G M^2 / (32 a)
    assert abs(pot / (-3 * np.pi * 0.5 * 9.0 / 64.0) - 1) < 0.03
    assert abs(2 * kin / -pot - 1) < 0.03
    # centred and at rest
    assert np.allclose(mass @ pos, 0, atol=1e-12) and np.allclose(mass @ vel, 0, atol=1e-12)


def test_plummer_sphere_is_reproducible_and_2d():
    a = plummer_sphere(100, seed=5)
    b = plummer_sphere(100, seed=5)
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    p2, v2, m2 = plummer_sphere(100, seed=5, d=2)
    assert p2.shape == (100, 2) and v2.shape == (100, 2)


def test_leapfrog_conserves_energy_over_1000_steps():
    """Velocity Verlet on a 256-body Plummer sphere, eps = 0.05, dt = 0.005 (t = 5,
    about 2 crossing times): the stated bound is |dE / E| < 3e-5, checked every 10 steps
    (measured: 6e-6)."""
    pos, vel, mass = plummer_sphere(256, seed=31)
    eps = 0.05
    grav = NBodyGravity(G=1.0, softening=eps, method="direct")
    sim = Simulation(ParticleSet(pos, vel, mass), forces=[grav], integrator="verlet", dt=0.005)
    e0 = total_energy(pos, vel, mass, softening=eps)
    p0 = mass @ vel
    worst = 0.0
    for k in range(1000):
        sim.step()
        if k % 10 == 9:
            p = sim.particles
            worst = max(worst, abs(total_energy(p.pos, p.vel, p.mass, softening=eps) / e0 - 1))
    assert worst < 3e-5
    p = sim.particles
    # momentum: direct summation is antisymmetric pair by pair
    assert np.allclose(p.mass @ p.vel, p0, atol=1e-13)


def test_nbody_gravity_force_matches_function():
    pos, vel, mass = plummer_sphere(500, seed=9)
    f = NBodyGravity(G=2.0, softening=0.02, theta=0.5, method="barnes-hut")
    a = f.acceleration(pos, vel, mass)
    assert np.array_equal(a, accelerations(pos, mass, G=2.0, softening=0.02, theta=0.5,
                                           method="barnes-hut"))
    # a cluster's centre of mass with the cluster's mass pulls a far body as the cluster does
    rng = np.random.default_rng(0)
    cluster = rng.normal(scale=0.01, size=(50, 3))
    cm = np.full(50, 0.02)
    far = np.array([[10.0, 0.0, 0.0]])
    full = accelerations(np.vstack([cluster, far]), np.r_[cm, 1.0], method="direct")[-1]
    com = (cm @ cluster) / cm.sum()
    one = accelerations(np.vstack([com, far]), np.r_[cm.sum(), 1.0], method="direct")[-1]
    assert np.allclose(full, one, rtol=1e-5)
    assert "NBodyGravity" in repr(f)


# ---------------------------------------------------------------------------
# determinism and guard rails
# ---------------------------------------------------------------------------

@pytest.mark.parametrize("method", ["direct", "barnes-hut"])
@pytest.mark.parametrize("quad", [False, True])
def test_results_do_not_depend_on_thread_count(method, quad):
    pos, _, mass = plummer_sphere(5000, seed=13)
    kw = dict(method=method, quadrupole=quad, softening=0.01)
    assert np.array_equal(accelerations(pos, mass, workers=1, **kw),
                          accelerations(pos, mass, workers=2, **kw))
    assert np.array_equal(potential(pos, mass, workers=1, **kw),
                          potential(pos, mass, workers=2, **kw))


@pytest.mark.parametrize("method", ["auto", "direct", "barnes-hut"])
@pytest.mark.parametrize("d", [2, 3])
def test_zero_and_one_body(method, d):
    assert accelerations(np.zeros((0, d)), np.zeros(0), method=method).shape == (0, d)
    assert potential(np.zeros((0, d)), np.zeros(0), method=method).shape == (0,)
    a = accelerations(np.ones((1, d)), [2.0], method=method, softening=0.1)
    assert np.array_equal(a, np.zeros((1, d)))
    assert np.array_equal(potential(np.ones((1, d)), [2.0], method=method), np.zeros(1))


@pytest.mark.parametrize("eps", [0.0, 0.1])
def test_coincident_bodies_give_a_finite_tree_and_forces(eps):
    rng = np.random.default_rng(14)
    pos = np.vstack([np.zeros((3000, 3)) + 0.25, rng.normal(size=(500, 3))])
    mass = np.ones(len(pos))
    exact_a, exact_phi = ref_fields(pos, mass, eps)
    a = accelerations(pos, mass, method="barnes-hut", softening=eps, theta=0.5)
    phi = potential(pos, mass, method="barnes-hut", softening=eps, theta=0.5)
    assert np.isfinite(a).all() and np.isfinite(phi).all()
    assert rel_err(a, exact_a).max() < 0.05
    assert np.max(np.abs(phi / exact_phi - 1)) < 0.01
    assert np.allclose(accelerations(pos, mass, method="direct", softening=eps), exact_a,
                       rtol=1e-10, atol=1e-10 * np.abs(exact_a).max())
    # the tree stays bounded: the 3000 coincident bodies share one leaf bucket
    from slodpy.nbody import _build_tree, _prepare
    tree = _build_tree(_prepare(pos, mass, "barnes-hut", 0.7, eps, 1.0, False, None, 1))[0]
    assert tree.depth <= 21
    assert (tree.end - tree.start)[tree.leaf.astype(bool)].max() >= 3000


def test_tree_invariants():
    from slodpy.nbody import _LEAF_SIZE, _build_tree, _prepare
    pos, _, mass = plummer_sphere(5000, seed=15)
    tree = _build_tree(_prepare(pos, mass, "barnes-hut", 0.7, 0.0, 1.0, False, None, 1))[0]
    start, end, nxt, leaf = tree.start, tree.end, tree.next, tree.leaf.astype(bool)
    assert start[0] == 0 and end[0] == 5000 and nxt[0] == tree.n_nodes
    assert np.all(end[leaf] - start[leaf] <= _LEAF_SIZE)
    # leaves tile the bodies in order
    assert np.array_equal(np.sort(start[leaf]), start[leaf])
    assert np.array_equal(start[leaf][1:], end[leaf][:-1])
    assert np.isclose(tree.mass[0], mass.sum())
    xyz = np.column_stack([tree.x, tree.y, tree.z])
    for k in np.random.default_rng(0).choice(tree.n_nodes, 50, replace=False):
        sub = slice(start[k], end[k])
        w = tree.m[sub]
        assert np.allclose(tree.com[k], w @ xyz[sub] / w.sum())
        assert np.allclose(tree.lo[k], xyz[sub].min(0)) and np.allclose(tree.hi[k], xyz[sub].max(0))
        u = xyz[sub] - tree.com[k]
        q = 3 * np.einsum("i,ij,ik->jk", w, u, u) - np.eye(3) * np.einsum("i,ij,ij", w, u, u)
        assert np.allclose(tree.quad[:, k], q[[0, 1, 2, 0, 0, 1], [0, 1, 2, 1, 2, 2]],
                           atol=1e-12 * w.sum())
        if not leaf[k]:  # children tile the parent
            kids = [k + 1]
            while nxt[kids[-1]] < nxt[k]:
                kids.append(nxt[kids[-1]])
            assert len(kids) >= 2
            assert start[kids[0]] == start[k] and end[kids[-1]] == end[k]


def test_huge_coordinate_range():
    rng = np.random.default_rng(16)
    near = rng.normal(scale=1e-6, size=(300, 3))
    far = 1e9 + rng.normal(scale=1e3, size=(300, 3))
    pos = np.vstack([near, far])
    mass = rng.uniform(1.0, 2.0, 600)
    exact, _ = ref_fields(pos, mass)
    a = accelerations(pos, mass, method="barnes-hut", theta=0.5)
    assert np.isfinite(a).all()
    assert np.percentile(rel_err(a, exact), 99) < 1e-2
    assert rel_err(accelerations(pos, mass, method="direct"), exact).max() < 1e-12


@pytest.mark.parametrize("method", ["direct", "barnes-hut"])
def test_read_only_inputs(method):
    pos, _, mass = plummer_sphere(3000, seed=17)
    eps = np.full(3000, 0.01)
    expected = accelerations(pos, mass, method=method, softening=eps)
    for arr in (pos, mass, eps):
        arr.setflags(write=False)
    assert np.array_equal(accelerations(pos, mass, method=method, softening=eps), expected)
    potential(pos, mass, method=method, softening=eps)


@pytest.mark.parametrize("method", ["direct", "barnes-hut"])
def test_two_dimensional_is_the_planar_three_dimensional_law(method):
    pos2, _, mass = plummer_sphere(3000, seed=18, d=2)
    pos3 = np.column_stack([pos2, np.zeros(3000)])
    a2 = accelerations(pos2, mass, method=method, quadrupole=True, theta=0.5)
    a3 = accelerations(pos3, mass, method=method, quadrupole=True, theta=0.5)
    assert a2.shape == (3000, 2)
    assert np.array_equal(a3[:, 2], np.zeros(3000))
    assert np.allclose(a2, a3[:, :2], rtol=1e-12, atol=0)
    exact, _ = ref_fields(pos2, mass)
    assert np.percentile(rel_err(a2, exact), 99) < 1e-2


@pytest.mark.parametrize("method", ["direct", "barnes-hut"])
def test_targets_indices_and_points(method):
    pos, _, mass = plummer_sphere(4000, seed=19)
    idx = np.array([5, 17, 3999, 0, 17])
    exact_a, exact_phi = ref_fields(pos, mass, 0.02, targets=idx)
    kw = dict(method=method, softening=0.02, theta=0.3, quadrupole=True)
    a = accelerations(pos, mass, targets=idx, **kw)
    phi = potential(pos, mass, targets=idx, **kw)
    assert a.shape == (5, 3) and phi.shape == (5,)
    assert rel_err(a, exact_a).max() < 1e-3
    assert np.max(np.abs(phi / exact_phi - 1)) < 1e-4
    if method == "direct":
        full = accelerations(pos, mass, method="direct", softening=0.02)
        assert np.array_equal(a, full[idx])
    # free points: nothing is excluded, and a point has no softening of its own
    pts = np.array([[0.1, 0.2, 0.3], [5.0, 0.0, 0.0]])
    pa = accelerations(pos, mass, targets=pts, **kw)
    aug = np.vstack([pos, pts])
    ref, _ = ref_fields(aug, np.r_[mass, 1e-300, 1e-300], np.r_[np.full(4000, 0.02), 0, 0],
                        targets=[4000, 4001])
    assert rel_err(pa, ref).max() < 1e-3


# ---------------------------------------------------------------------------
# bad input
# ---------------------------------------------------------------------------

@pytest.mark.parametrize("fn", [accelerations, potential])
def test_bad_input_names_the_argument(fn):
    pos = np.random.default_rng(0).normal(size=(10, 3))
    m = np.ones(10)
    bad_pos = pos.copy()
    bad_pos[3, 1] = np.nan
    cases = [
        (dict(pos=bad_pos, mass=m), "pos"),
        (dict(pos=np.where(pos > 1, np.inf, pos), mass=m), "pos"),
        (dict(pos=pos, mass=np.r_[m[:9], 0.0]), "mass"),
        (dict(pos=pos, mass=-m), "mass"),
        (dict(pos=pos, mass=np.r_[m[:9], np.nan]), "mass"),
        (dict(pos=pos, mass=m[:9]), "mass"),
        (dict(pos=pos[:, :1], mass=m), "pos"),
        (dict(pos=pos, mass=m, theta=0.0), "theta"),
        (dict(pos=pos, mass=m, theta=-1.0), "theta"),
        (dict(pos=pos, mass=m, theta=np.inf), "theta"),
        (dict(pos=pos, mass=m, softening=-0.1), "softening"),
        (dict(pos=pos, mass=m, softening=np.ones(9)), "softening"),
        (dict(pos=pos, mass=m, softening=np.r_[np.ones(9), np.nan]), "softening"),
        (dict(pos=pos, mass=m, G=np.nan), "G"),
        (dict(pos=pos, mass=m, method="fmm"), "method"),
        (dict(pos=pos, mass=m, targets=np.ones((3, 2))), "targets"),
        (dict(pos=pos, mass=m, targets=np.array([0, 10])), "targets"),
        (dict(pos=pos, mass=m, targets=np.array([[0.0, np.nan, 0.0]])), "targets"),
        (dict(pos=pos, mass=m, workers=0), "workers"),
    ]
    for kwargs, name in cases:
        p, mm = kwargs.pop("pos"), kwargs.pop("mass")
        with pytest.raises(ValueError, match=name):
            fn(p, mm, **kwargs)
    with pytest.raises(TypeError, match="quadrupole"):
        fn(pos, m, quadrupole="yes")


@pytest.mark.parametrize("method", ["direct", "barnes-hut"])
def test_overflowing_field_is_an_error_not_a_nan(method):
    pos = np.array([[0.0, 0.0, 0.0], [1e-160, 0.0, 0.0], [1.0, 1.0, 1.0]])
    with pytest.raises(ValueError, match="softening"):
        accelerations(pos, np.ones(3), method=method)
    a = accelerations(pos, np.ones(3), method=method, softening=1e-3)
    assert np.isfinite(a).all()


def test_bad_force_parameters():
    with pytest.raises(ValueError, match="theta"):
        NBodyGravity(theta=0)
    with pytest.raises(ValueError, match="softening"):
        NBodyGravity(softening=-1)
    with pytest.raises(ValueError, match="method"):
        NBodyGravity(method="tree")
    with pytest.raises(ValueError, match="n"):
        plummer_sphere(-1)
    with pytest.raises(ValueError, match="d"):
        plummer_sphere(10, d=4)


# ---------------------------------------------------------------------------
# properties
# ---------------------------------------------------------------------------

@settings(max_examples=30, deadline=None)
@given(n=st.integers(2, 40), seed=st.integers(0, 2 ** 31), d=st.sampled_from([2, 3]),
       scale=st.floats(1e-3, 1e3), shift=st.floats(-1e3, 1e3))
def test_direct_symmetries(n, seed, d, scale, shift):
    """Newton's third law, translation invariance and a(s x) = a(x) / s^2."""
    rng = np.random.default_rng(seed)
    pos = rng.normal(size=(n, d))
    mass = rng.uniform(0.1, 1.0, n)
    a = accelerations(pos, mass, method="direct")
    tot = mass @ a
    assert np.all(np.abs(tot) <= 1e-12 * (mass @ np.abs(a)) + 1e-300)
    moved = accelerations(pos + shift, mass, method="direct")
    assert np.allclose(moved, a, rtol=1e-6, atol=1e-6 * np.abs(a).max())
    scaled = accelerations(scale * pos, mass, method="direct")
    assert np.allclose(scaled * scale ** 2, a, rtol=1e-10, atol=1e-12 * np.abs(a).max())


@settings(max_examples=20, deadline=None)
@given(n=st.integers(1, 300), seed=st.integers(0, 2 ** 31), d=st.sampled_from([2, 3]),
       theta=st.floats(0.1, 1.5), quad=st.booleans(), dup=st.integers(0, 50))
def test_barnes_hut_is_finite_and_bounded(n, seed, d, theta, quad, dup):
    """Any system (also with repeated points) gives finite fields, near direct for small theta."""
    rng = np.random.default_rng(seed)
    pos = rng.standard_cauchy(size=(n, d))
    if dup:
        pos = np.vstack([pos, np.repeat(pos[:1], dup, axis=0)])
    mass = rng.uniform(0.1, 1.0, len(pos))
    a = accelerations(pos, mass, method="barnes-hut", theta=theta, quadrupole=quad)
    phi = potential(pos, mass, method="barnes-hut", theta=theta, quadrupole=quad)
    assert np.isfinite(a).all() and np.isfinite(phi).all()
    exact_phi = potential(pos, mass, method="direct")
    assert np.all(np.abs(phi - exact_phi) <= 0.5 * theta * np.abs(exact_phi))


def test_verlet_evaluates_gravity_once_per_step():
    """Gravity is position-only: the engine's Verlet cache must serve it."""
    import slodpy

    calls = []

    class Counting(slodpy.NBodyGravity):
        def accumulate(self, pos, vel, mass, t, out):
            calls.append(len(pos))
            super().accumulate(pos, vel, mass, t, out)

    pos, vel, mass = slodpy.nbody.plummer_sphere(300, seed=3)
    sim = slodpy.Simulation(slodpy.ParticleSet(pos, vel, mass), [Counting(softening=0.05)],
                            integrator="verlet", dt=0.01)
    sim.run(10, progress=False)
    assert len(calls) == 11  # one to start, then one closing evaluation per step


# ---------------------------------------------------------------------------
# tidal tensor (the Jacobian of the acceleration at each body)
# ---------------------------------------------------------------------------

def fd_tidal(pos, mass, i, h, **kw):
    """d a_i / d x_i by central differences of direct accelerations, body i moved alone."""
    d = pos.shape[1]
    jac = np.empty((d, d))
    for k in range(d):
        col = []
        for s in (1.0, -1.0):
            moved = pos.copy()
            moved[i, k] += s * h
            col.append(accelerations(moved, mass, method="direct", targets=[i], **kw)[0])
        jac[:, k] = (col[0] - col[1]) / (2 * h)
    return jac


@pytest.mark.parametrize("d", [2, 3])
@pytest.mark.parametrize("soft", ["none", "scalar", "per-body"])
def test_direct_tidal_is_the_finite_difference_jacobian(d, soft):
    rng = np.random.default_rng(40 + d)
    n = 300
    pos = rng.normal(size=(n, d))
    mass = rng.uniform(0.5, 2.0, n)
    eps = {"none": 0.0, "scalar": 0.05, "per-body": rng.uniform(0.02, 0.1, n)}[soft]
    acc, tid = accelerations(pos, mass, method="direct", softening=eps, G=1.7, tidal=True)
    assert tid.shape == (n, d, d)
    assert np.array_equal(acc, accelerations(pos, mass, method="direct", softening=eps, G=1.7))
    assert np.array_equal(tid, np.swapaxes(tid, 1, 2))
    for i in rng.choice(n, 6, replace=False):
        ref = fd_tidal(pos, mass, i, 1e-5, softening=eps, G=1.7)
        assert np.abs(tid[i] - ref).max() < 1e-6 * np.abs(ref).max(), (i, tid[i], ref)


def test_tidal_is_traceless_without_softening_and_matches_pair_formula():
    """Laplace: the trace vanishes in empty space; and one pair is G m [3 r r^T / r^5 - I / r^3]."""
    pos, _, mass = plummer_sphere(2000, seed=41)
    _, tid = accelerations(pos, mass, method="direct", tidal=True)
    scale = np.abs(tid).max(axis=(1, 2))
    assert np.all(np.abs(np.trace(tid, axis1=1, axis2=2)) < 1e-10 * scale)
    two = np.array([[0.0, 0.0, 0.0], [1.0, 2.0, -0.5]])
    _, t2 = accelerations(two, [3.0, 0.5], method="direct", softening=0.3, G=2.0, tidal=True)
    r = two[1] - two[0]
    s2 = r @ r + 0.09
    ref = 2.0 * 0.5 * (3 * np.outer(r, r) / s2 ** 2.5 - np.eye(3) / s2 ** 1.5)
    assert np.allclose(t2[0], ref, rtol=1e-13, atol=0)
    assert np.allclose(t2[1], 3.0 / 0.5 * ref, rtol=1e-13, atol=0)


@pytest.mark.parametrize("quad", [False, True])
def test_barnes_hut_tidal_converges_to_direct_with_theta(quad):
    pos, _, mass = plummer_sphere(6000, seed=42)
    _, exact = accelerations(pos, mass, method="direct", softening=0.01, tidal=True)
    norm = np.linalg.norm(exact, axis=(1, 2))
    p99 = []
    for theta in (1.0, 0.7, 0.4, 0.2):
        acc, tid = accelerations(pos, mass, method="barnes-hut", theta=theta, softening=0.01,
                                 quadrupole=quad, tidal=True)
        assert np.array_equal(acc, accelerations(pos, mass, method="barnes-hut", theta=theta,
                                                 softening=0.01, quadrupole=quad))
        p99.append(np.percentile(np.linalg.norm(tid - exact, axis=(1, 2)) / norm, 99))
    assert all(np.diff(p99) < 0), p99
    assert p99[-1] < (2e-4 if quad else 2e-3), p99


def test_quadrupole_tidal_is_the_jacobian_of_the_quadrupole_field():
    """A far point sees the whole system as one cell: the tidal tensor of the
    quadrupole expansion is the finite-difference Jacobian of its acceleration."""
    rng = np.random.default_rng(43)
    pos = rng.normal(size=(500, 3)) * [1.0, 0.5, 0.2]
    mass = rng.uniform(0.5, 1.5, 500)
    pt = np.array([[30.0, -20.0, 10.0]])
    kw = dict(method="barnes-hut", theta=0.7, quadrupole=True)
    _, tid = accelerations(pos, mass, targets=pt, tidal=True, **kw)
    h = 1e-3
    ref = np.empty((3, 3))
    for k in range(3):
        e = np.zeros((1, 3))
        e[0, k] = h
        ref[:, k] = (accelerations(pos, mass, targets=pt + e, **kw)[0]
                     - accelerations(pos, mass, targets=pt - e, **kw)[0]) / (2 * h)
    assert np.abs(tid[0] - ref).max() < 1e-7 * np.abs(ref).max()
    # and the quadrupole brings it closer to the exact tensor than the monopole
    _, exact = accelerations(pos, mass, targets=pt, method="direct", tidal=True)
    _, mono = accelerations(pos, mass, targets=pt, method="barnes-hut", theta=0.7, tidal=True)
    assert np.abs(tid - exact).max() < 0.1 * np.abs(mono - exact).max()


@pytest.mark.parametrize("method", ["direct", "barnes-hut"])
def test_tidal_two_dimensional_is_the_planar_block(method):
    pos2, _, mass = plummer_sphere(3000, seed=44, d=2)
    pos3 = np.column_stack([pos2, np.zeros(3000)])
    kw = dict(method=method, quadrupole=True, theta=0.5, softening=0.01, tidal=True)
    _, t2 = accelerations(pos2, mass, **kw)
    _, t3 = accelerations(pos3, mass, **kw)
    assert t2.shape == (3000, 2, 2)
    assert np.array_equal(t2, t3[:, :2, :2])
    if method == "direct":
        for i in (0, 1234):
            ref = fd_tidal(pos2, mass, i, 1e-5, softening=0.01)
            assert np.abs(t2[i] - ref).max() < 1e-6 * np.abs(ref).max()


@pytest.mark.parametrize("level", VECTOR_LEVELS)
@pytest.mark.parametrize("method", ["direct", "barnes-hut"])
@pytest.mark.parametrize("quad", [False, True])
def test_tidal_simd_and_portable_kernels_agree(level, method, quad, kernel_level):
    pos, _, mass = plummer_sphere(3001, seed=48)
    kw = dict(method=method, quadrupole=quad, softening=0.01, tidal=True)
    (a, t), (a0, t0) = by_level(level, accelerations, pos, mass, **kw)
    assert np.abs(t0).min() > 0
    same_or_close(a, a0, level)
    same_or_close(t, t0, level)


@pytest.mark.parametrize("method", ["direct", "barnes-hut"])
@pytest.mark.parametrize("quad", [False, True])
def test_tidal_does_not_depend_on_thread_count(method, quad):
    # 5000 targets: 157 walk groups (160 direct tiles), so both threads work
    pos, _, mass = plummer_sphere(5000, seed=45)
    kw = dict(method=method, quadrupole=quad, softening=0.01, tidal=True)
    a1, t1 = accelerations(pos, mass, workers=1, **kw)
    a2, t2 = accelerations(pos, mass, workers=2, **kw)
    assert np.array_equal(a1, a2) and np.array_equal(t1, t2)


@pytest.mark.parametrize("method", ["direct", "barnes-hut"])
def test_tidal_at_targets_and_edge_cases(method):
    pos, _, mass = plummer_sphere(3000, seed=46)
    kw = dict(method=method, softening=0.02, theta=0.3, quadrupole=True, tidal=True)
    _, full = accelerations(pos, mass, **kw)
    idx = np.array([7, 2999, 7])
    a, t = accelerations(pos, mass, targets=idx, **kw)
    assert t.shape == (3, 3, 3)
    if method == "direct":
        assert np.array_equal(t, full[idx])
    else:
        assert np.allclose(t, full[idx], rtol=1e-2, atol=1e-2 * np.abs(full[idx]).max())
    for n in (0, 1):
        a, t = accelerations(np.ones((n, 3)), np.ones(n), method=method, tidal=True,
                             softening=0.1)
        assert a.shape == (n, 3) and np.array_equal(t, np.zeros((n, 3, 3)))
    with pytest.raises(TypeError, match="tidal"):
        accelerations(pos, mass, tidal="yes")


def test_jacobian_theta_is_validated_and_bounds_the_tidal_error():
    pos, vel, mass = plummer_sphere(20000, seed=3)
    _, exact = accelerations(pos, mass, method="direct", softening=0.05, tidal=True)
    norm = np.linalg.norm(exact, axis=(1, 2))
    err = {}
    for th in (0.7, 1.0):
        j, _ = NBodyGravity(softening=0.05, method="barnes-hut",
                            jacobian_theta=th).jacobian(pos, vel, mass, 0.0)
        err[th] = np.linalg.norm(j - exact, axis=(1, 2)) / norm
    # the default 1.0: under a percent at the median, a few percent at the 99th
    assert np.median(err[1.0]) < 0.01 and np.percentile(err[1.0], 99) < 0.05
    assert np.median(err[0.7]) < np.median(err[1.0])
    assert NBodyGravity().jacobian_theta == 1.0 and NBodyGravity().theta == 0.7
    for bad, exc in ((0.0, ValueError), (-1.0, ValueError), (np.nan, ValueError),
                     (True, TypeError), ("1", TypeError)):
        with pytest.raises(exc, match="jacobian_theta"):
            NBodyGravity(jacobian_theta=bad)
    old = NBodyGravity.__new__(NBodyGravity)     # restored from before the parameter
    old.__dict__.update({k: v for k, v in NBodyGravity(theta=0.5).__dict__.items()
                         if k != "jacobian_theta"})
    _, at05 = accelerations(pos[:3000], mass[:3000], method="auto", theta=0.5, tidal=True)
    assert np.array_equal(old.jacobian(pos[:3000], vel[:3000], mass[:3000], 0.0)[0], at05)


def test_nbody_gravity_jacobian_and_body_softening():
    pos, vel, mass = plummer_sphere(4000, seed=47)
    eps = np.random.default_rng(47).uniform(0.0, 0.05, 4000)
    f = NBodyGravity(G=2.0, softening=0.02, theta=0.5, method="barnes-hut", quadrupole=True,
                     jacobian_theta=None)           # the tidal walk at the forces' theta
    jx, jv = f.jacobian(pos, vel, mass, 0.0)
    assert jv == 0.0 and jx.shape == (4000, 3, 3)
    _, ref = accelerations(pos, mass, G=2.0, softening=0.02, theta=0.5, method="barnes-hut",
                           quadrupole=True, tidal=True)
    assert np.array_equal(jx, ref)
    jx2, _ = f.jacobian(pos, vel, mass, 0.0, body_softening=eps)
    acc2, ref2 = accelerations(pos, mass, G=2.0, softening=eps, theta=0.5,
                               method="barnes-hut", quadrupole=True, tidal=True)
    assert np.array_equal(jx2, ref2)
    # its own opening parameter: the same walk at jacobian_theta, the forces untouched
    fj = NBodyGravity(G=2.0, softening=0.02, theta=0.5, method="barnes-hut", quadrupole=True,
                      jacobian_theta=0.9)
    _, ref09 = accelerations(pos, mass, G=2.0, softening=0.02, theta=0.9,
                             method="barnes-hut", quadrupole=True, tidal=True)
    assert np.array_equal(fj.jacobian(pos, vel, mass, 0.0)[0], ref09)
    outj = np.zeros_like(pos)
    fj.accumulate(pos, vel, mass, 0.0, outj, body_softening=eps)
    assert np.array_equal(outj, acc2)
    out = np.zeros_like(pos)
    f.accumulate(pos, vel, mass, 0.0, out, body_softening=eps)
    assert np.array_equal(out, acc2)
    out0 = np.zeros_like(pos)
    f.accumulate(pos, vel, mass, 0.0, out0)
    assert np.array_equal(out0, accelerations(pos, mass, G=2.0, softening=0.02, theta=0.5,
                                              method="barnes-hut", quadrupole=True))
    # direct jacobian matches finite differences of the force itself
    fd = NBodyGravity(softening=0.05, method="direct")
    small = pos[:200]
    jd, _ = fd.jacobian(small, vel[:200], mass[:200], 0.0)
    ref = fd_tidal(small, mass[:200], 3, 1e-5, softening=0.05)
    assert np.abs(jd[3] - ref).max() < 1e-6 * np.abs(ref).max()
    j1, _ = f.jacobian(pos[:1], vel[:1], mass[:1], 0.0)
    assert np.array_equal(j1, np.zeros((1, 3, 3)))
    for bad, exc in ((eps[:10], ValueError), (-eps - 1, ValueError),
                     (np.r_[eps[:-1], np.nan], ValueError), (eps > 0, TypeError)):
        with pytest.raises(exc, match="body_softening"):
            f.jacobian(pos, vel, mass, 0.0, body_softening=bad)
        with pytest.raises(exc, match="body_softening"):
            f.accumulate(pos, vel, mass, 0.0, np.zeros_like(pos), body_softening=bad)


@settings(max_examples=25, deadline=None)
@given(n=st.integers(2, 60), seed=st.integers(0, 2 ** 31), d=st.sampled_from([2, 3]),
       eps=st.one_of(st.just(0.0), st.floats(1e-3, 0.5)))
def test_tidal_properties(n, seed, d, eps):
    """Symmetric; a(x) is homogeneous of degree -2, so T scales as s^-3 (softening
    scaled with it); traceless (Laplace) without softening."""
    rng = np.random.default_rng(seed)
    pos = rng.normal(size=(n, d))
    mass = rng.uniform(0.1, 1.0, n)
    _, t = accelerations(pos, mass, method="direct", softening=eps, tidal=True)
    assert np.isfinite(t).all() and np.array_equal(t, np.swapaxes(t, 1, 2))
    _, ts = accelerations(3.0 * pos, mass, method="direct", softening=3.0 * eps, tidal=True)
    assert np.allclose(ts * 27.0, t, rtol=1e-10, atol=1e-12 * np.abs(t).max())
    if eps == 0.0 and d == 3:
        tr = np.trace(t, axis1=1, axis2=2)
        assert np.all(np.abs(tr) <= 1e-9 * np.abs(t).max(axis=(1, 2)))


# ---------------------------------------------------------------------------
# hard cases for the opening criterion (issue 14)
# ---------------------------------------------------------------------------

def off_centre_clump(n, seed=0):
    """Plummer sphere (90 % of the bodies) and a clump of half its mass, a = 0.01, 3 off."""
    nc = n // 10
    pos, _, m = plummer_sphere(n - nc, seed=seed)
    pc, _, mc = plummer_sphere(nc, seed=seed + 1, a=0.01, mass=0.5)
    return np.vstack([pos, pc + [3.0, 0.4, -0.2]]), np.r_[m, mc]


def two_spheres(n, seed=0):
    """Equal masses, a = 1 and a = 0.02: densities 1.25e5 apart."""
    p1, _, m1 = plummer_sphere(n - n // 2, seed=seed)
    p2, _, m2 = plummer_sphere(n // 2, seed=seed + 1, a=0.02)
    return np.vstack([p1, p2 + [5.0, 1.0, 0.5]]), np.r_[m1, m2]


def thin_disk(n, seed=0):
    """Exponential disk, scale length 1, sech^2 scale height 0.01."""
    rng = np.random.default_rng(seed)
    R = rng.gamma(2.0, 1.0, n)
    phi = rng.uniform(0.0, 2.0 * np.pi, n)
    z = 0.01 * np.arctanh(rng.uniform(-1.0, 1.0, n))
    return np.column_stack([R * np.cos(phi), R * np.sin(phi), z]), np.full(n, 1.0 / n)


HARD = {"clump": off_centre_clump, "two-spheres": two_spheres, "disk": thin_disk}


@pytest.mark.parametrize("case", sorted(HARD))
def test_tree_bmax_bounds_the_farthest_body(case):
    from slodpy.nbody import _build_tree, _prepare
    pos, mass = HARD[case](4000, seed=50)
    tree = _build_tree(_prepare(pos, mass, "barnes-hut", 0.7, 0.0, 1.0, False, None, 1))[0]
    xyz = np.column_stack([tree.x, tree.y, tree.z])
    far = np.array([np.linalg.norm(xyz[a:b] - c, axis=1).max()
                    for a, b, c in zip(tree.start, tree.end, tree.com, strict=True)])
    leaf = tree.leaf.astype(bool)
    assert np.all(far <= tree.bmax * (1 + 1e-12))
    assert np.allclose(far[leaf], tree.bmax[leaf], rtol=1e-12, atol=0)
    # never looser than the farthest corner of the tight box
    corner = np.linalg.norm(np.maximum(tree.com - tree.lo, tree.hi - tree.com), axis=1)
    assert np.all(tree.bmax <= corner * (1 + 1e-12))


def _p99_err(pos, mass, exact, **kw):
    return np.percentile(rel_err(accelerations(pos, mass, method="barnes-hut", **kw), exact), 99)


@pytest.mark.parametrize("case", sorted(HARD))
def test_hard_cases_accuracy_and_robust_criterion_helps(case):
    """p99 shrinks with theta; at theta = 0.5 the quadrupole meets the issue's 5e-3
    (and the monopole does too, except on the thin disk); the robust opening test is
    at least as accurate as the plain size/distance test at every theta."""
    import slodpy.nbody as nbmod
    pos, mass = HARD[case](12000, seed=51)
    exact = accelerations(pos, mass, method="direct")
    for quad in (False, True):
        p99 = [_p99_err(pos, mass, exact, theta=t, quadrupole=quad) for t in (0.9, 0.7, 0.5, 0.3)]
        assert all(np.diff(p99) < 0), (quad, p99)
        bound = 5e-3 if (quad or case != "disk") else 3e-2
        assert p99[2] < bound, (quad, p99)
        nbmod._ROBUST_OPENING = False
        try:
            old = [_p99_err(pos, mass, exact, theta=t, quadrupole=quad) for t in (0.9, 0.7, 0.5)]
        finally:
            nbmod._ROBUST_OPENING = True
        assert all(new <= o * 1.0001 for new, o in zip(p99, old, strict=False)), (p99, old)


def test_lopsided_node_is_opened():
    """A heavy clump in one corner of a box of light bodies: the plain test accepts the
    root for a target at 2.4 box sizes from the clump, although the light bodies reach
    to 1.7; the b_max test opens it, and the error drops."""
    rng = np.random.default_rng(52)
    clump = rng.normal(scale=1e-3, size=(40, 3))
    light = rng.uniform(0.0, 1.0, (60, 3))
    pos = np.vstack([clump, light])
    mass = np.r_[np.full(40, 0.5 / 40), np.full(60, 0.5 / 60)]
    pt = np.array([[-1.0, -1.0, -1.0]]) * 2.4 / np.sqrt(3.0)
    exact = accelerations(pos, mass, method="direct", targets=pt)
    import slodpy.nbody as nbmod
    nbmod._ROBUST_OPENING = False
    try:
        plain = accelerations(pos, mass, method="barnes-hut", theta=0.7, targets=pt)
    finally:
        nbmod._ROBUST_OPENING = True
    robust = accelerations(pos, mass, method="barnes-hut", theta=0.7, targets=pt)
    e_plain, e_robust = rel_err(plain, exact)[0], rel_err(robust, exact)[0]
    assert e_plain > 1e-2          # the whole box was one monopole
    assert e_robust < 0.2 * e_plain


@pytest.mark.parametrize("quad", [False, True])
def test_hard_case_does_not_depend_on_thread_count(quad):
    pos, mass = off_centre_clump(6000, seed=53)
    kw = dict(method="barnes-hut", quadrupole=quad, theta=0.6, tidal=True)
    a1, t1 = accelerations(pos, mass, workers=1, **kw)
    a2, t2 = accelerations(pos, mass, workers=2, **kw)
    assert np.array_equal(a1, a2) and np.array_equal(t1, t2)


# ---------------------------------------------------------------------------
# precision="mixed": single-precision pairs, double sums. References: the exact
# pair sums, the double-precision tree over the same interaction lists (the
# mixed sum differs from it by float rounding only), and the double path itself
# where float's range cannot hold a pair (bit for bit there)
# ---------------------------------------------------------------------------

BH = dict(method="barnes-hut")


def float_close(a32, a64):
    """Float rounding of each pair (~1e-7), summed in double: per body ~1e-7 of the
    summed pulls, so bounded by the field's rms scale where a body's pulls cancel."""
    err = rel_err(a32, a64)
    assert np.median(err) < 1e-6 and np.percentile(err, 99) < 1e-5, err
    scale = np.sqrt(np.mean(np.sum(a64 ** 2, axis=1)))
    assert np.max(np.linalg.norm(a32 - a64, axis=1)) < 1e-5 * scale


def _plummer(n, seed=3, d=3):
    pos, _, mass = plummer_sphere(n, seed=seed, d=d)
    return pos, mass


@pytest.mark.parametrize("d", [2, 3])
@pytest.mark.parametrize("quad", [False, True])
@pytest.mark.parametrize("theta", [0.3, 0.7, 1.0])
def test_mixed_is_the_double_tree_to_float_rounding(d, quad, theta):
    pos, mass = _plummer(6000, d=d)
    a64 = accelerations(pos, mass, theta=theta, quadrupole=quad, **BH)
    a32 = accelerations(pos, mass, theta=theta, quadrupole=quad, precision="mixed", **BH)
    float_close(a32, a64)
    assert not np.array_equal(a32, a64)   # the float path ran


def test_mixed_error_against_exact_sums_is_the_trees():
    pos, mass = _plummer(4000, seed=7)
    idx = np.arange(0, 4000, 7)
    ref, _ = ref_fields(pos, mass, targets=idx)
    for theta in (0.2, 0.5, 0.9):
        a64 = accelerations(pos, mass, theta=theta, targets=idx, **BH)
        a32 = accelerations(pos, mass, theta=theta, targets=idx, precision="mixed", **BH)
        e64, e32 = rel_err(a64, ref), rel_err(a32, ref)
        # float rounding adds ~1e-6 at most: under the tree's own error from
        # theta ~ 0.3 (at 0.2 many of these 4000 bodies are summed pair by pair)
        assert np.percentile(e32, 99) <= np.percentile(e64, 99) + 2e-6
        assert np.median(e32) <= np.median(e64) + 1e-6
        float_close(a32, a64)


@pytest.mark.parametrize("scale", [1e-150, 1e-20, 1.0, 1e20, 1e150])
def test_mixed_at_extreme_scales(scale):
    """Lengths in units of the tree's size and masses of its total: any scale works."""
    pos, mass = _plummer(3000, seed=5)
    a64 = accelerations(pos * scale, mass * scale, theta=0.6, **BH)
    a32 = accelerations(pos * scale, mass * scale, theta=0.6, precision="mixed", **BH)
    assert np.isfinite(a32).all()
    float_close(a32, a64)


def test_mixed_close_pair_is_summed_in_double():
    """A pair far under float's safe range (r ~ 1e-14 of the system) falls back to double."""
    pos, mass = _plummer(3000, seed=11)
    pos[1] = pos[0] + np.array([3e-14, 0.0, 0.0])
    a64 = accelerations(pos, mass, theta=0.6, **BH)
    a32 = accelerations(pos, mass, theta=0.6, precision="mixed", **BH)
    # the two close bodies: the double path bit for bit (their pull is 1e27 x the rest)
    np.testing.assert_array_equal(a32[:2], a64[:2])
    assert np.isfinite(a32).all()
    float_close(a32[2:], a64[2:])


def test_mixed_far_targets_and_huge_softening():
    """Free points 1e12 system sizes away, and softenings 1e11 and 1e13 times the
    system: the cells are range-checked too, and pairs past float's range (scaled
    r^2 > 1e24) are summed in double, bit for bit."""
    pos, mass = _plummer(3000, seed=41)
    size = np.ptp(pos, axis=0).max()
    far = np.array([[2e12 * size, 0.0, 0.0], [0.0, -3e13 * size, 1.0], [1e11 * size, 0, 0]])
    pts = np.vstack([far, pos[:50] * 1.01])
    a64 = accelerations(pos, mass, theta=0.6, targets=pts, **BH)
    a32 = accelerations(pos, mass, theta=0.6, targets=pts, precision="mixed", **BH)
    np.testing.assert_array_equal(a32[:2], a64[:2])   # r^2 beyond 1e24: double
    assert rel_err(a32[2:3], a64[2:3]).max() < 1e-6   # 1e11 away: float, in range
    float_close(a32[3:], a64[3:])
    a64 = accelerations(pos, mass, theta=0.6, softening=1e11 * size, **BH)
    a32 = accelerations(pos, mass, theta=0.6, softening=1e11 * size, precision="mixed", **BH)
    float_close(a32, a64)
    a64 = accelerations(pos, mass, theta=0.6, softening=1e13 * size, **BH)
    a32 = accelerations(pos, mass, theta=0.6, softening=1e13 * size, precision="mixed", **BH)
    np.testing.assert_array_equal(a32, a64)


def test_mixed_close_pair_in_float_keeps_its_precision():
    """A pair 3e-7 of the system apart, in the outskirts (far from any group's
    centre in float's terms): summed in float, its separation still to ~1e-7."""
    pos, mass = _plummer(3000, seed=43)
    far = np.argmax(np.linalg.norm(pos, axis=1))
    size = np.ptp(pos, axis=0).max()
    pos[far - 1 if far else 1] = pos[far] + np.array([0.0, 3e-7 * size, 0.0])
    mass = mass * 1e3 ** (np.arange(3000) == far)   # the pair dominates its own pull
    a64 = accelerations(pos, mass, theta=0.6, **BH)
    a32 = accelerations(pos, mass, theta=0.6, precision="mixed", **BH)
    assert rel_err(a32, a64).max() < 1e-5


def test_mixed_masses_beyond_float_range_use_double():
    pos, mass = _plummer(3000, seed=13)
    mass = mass.copy()
    mass[:10] *= 1e-35   # under 1e-30 of the total: m / M would not fit a float
    a64 = accelerations(pos, mass, theta=0.6, **BH)
    a32 = accelerations(pos, mass, theta=0.6, precision="mixed", **BH)
    np.testing.assert_array_equal(a32, a64)


def test_mixed_coincident_and_softened_bodies():
    rng = np.random.default_rng(2)
    pos = np.repeat(rng.normal(size=(600, 3)), 5, axis=0)   # five bodies on each point
    mass = np.full(len(pos), 1.0 / len(pos))
    for eps in (0.0, 0.05):
        a64 = accelerations(pos, mass, theta=0.7, softening=eps, **BH)
        a32 = accelerations(pos, mass, theta=0.7, softening=eps, precision="mixed", **BH)
        assert np.isfinite(a32).all()
        float_close(a32, a64)


def test_mixed_free_points_and_subsets():
    pos, mass = _plummer(5000, seed=17)
    pts = np.random.default_rng(4).normal(size=(300, 3))
    for targets in (pts, np.arange(0, 5000, 3)):
        a64 = accelerations(pos, mass, theta=0.6, targets=targets, **BH)
        a32 = accelerations(pos, mass, theta=0.6, targets=targets, precision="mixed", **BH)
        float_close(a32, a64)


def test_mixed_does_not_depend_on_thread_count():
    # 2e4 targets: ten walk groups per thread above the 2048-target grain
    pos, mass = _plummer(20000, seed=19)
    one = accelerations(pos, mass, theta=0.7, precision="mixed", workers=1, **BH)
    two = accelerations(pos, mass, theta=0.7, precision="mixed", workers=2, **BH)
    np.testing.assert_array_equal(one, two)


@pytest.mark.parametrize("level", VECTOR_LEVELS)
def test_mixed_kernels_agree_across_levels(level, kernel_level):
    """Portable (float sqrt and divide) against vector (estimate + Newton step) kernels."""
    pos, mass = _plummer(5000, seed=23)
    got, ref = by_level(level, accelerations, pos, mass, theta=0.6, precision="mixed", **BH)
    float_close(got, ref)


def test_mixed_with_tidal():
    pos, mass = _plummer(4000, seed=29)
    acc = accelerations(pos, mass, theta=0.6, precision="mixed", **BH)
    acc_t, tid = accelerations(pos, mass, theta=0.6, precision="mixed", tidal=True, **BH)
    np.testing.assert_array_equal(acc, acc_t)   # acc is the same with the tensor
    _, tid64 = accelerations(pos, mass, theta=0.6, tidal=True, **BH)
    np.testing.assert_array_equal(tid, tid64)   # the tensor is always double


def test_mixed_is_ignored_by_direct():
    pos, mass = _plummer(500, seed=31)
    np.testing.assert_array_equal(
        accelerations(pos, mass, method="direct", precision="mixed"),
        accelerations(pos, mass, method="direct"))


def test_nbody_gravity_precision():
    pos, mass = _plummer(4000, seed=37)
    f = NBodyGravity(theta=0.6, method="barnes-hut", precision="mixed")
    out = np.zeros_like(pos)
    f.accumulate(pos, None, mass, 0.0, out)
    np.testing.assert_array_equal(
        out, accelerations(pos, mass, theta=0.6, precision="mixed", **BH))
    assert "precision='mixed'" in repr(f)
    assert NBodyGravity().precision == "double"


@pytest.mark.parametrize("bad, exc", [("single", ValueError), ("float32", ValueError),
                                      (32, TypeError), (None, TypeError)])
def test_bad_precision(bad, exc):
    pos, mass = _plummer(50)
    with pytest.raises(exc, match="precision"):
        accelerations(pos, mass, precision=bad)
    with pytest.raises(exc, match="precision"):
        NBodyGravity(precision=bad)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.integers(0, 2**63 - 1), min_size=0, max_size=300),
       st.integers(0, 62), st.integers(1, 8))
def test_sort_keys_is_numpys_stable_argsort(raw, shift, spread):
    """The radix sort against NumPy's stable argsort, on keys with many ties
    (a few distinct values) and digits every key shares (a common shift)."""
    keys = (np.array(raw, dtype=np.uint64) % np.uint64(spread)) << np.uint64(shift)
    keys = keys | np.uint64(1) if shift else keys
    order, skeys = _nbody.sort_keys(keys)
    ref = np.argsort(keys, kind="stable")
    np.testing.assert_array_equal(order, ref)
    np.testing.assert_array_equal(skeys, keys[ref])
    full = np.array(raw, dtype=np.uint64)
    order, skeys = _nbody.sort_keys(full)
    np.testing.assert_array_equal(order, np.argsort(full, kind="stable"))


def test_take_is_fancy_indexing_on_any_thread_count():
    rng = np.random.default_rng(5)
    a = rng.normal(size=50_000)
    idx = rng.permutation(50_000).astype(np.int64)
    for nt in (1, 2, 4):
        np.testing.assert_array_equal(_nbody.take(a, idx, nt), a[idx])


@pytest.mark.parametrize("d", [2, 3])
def test_mixed_three_softened_bodies_every_axis(d):
    """Three softened bodies, separated along every axis: each component to
    float rounding. (A compiler folding the float round trip of the hi + lo
    split had zeroed the y and z remainders: 0.6 % errors in y and z.)"""
    pos = np.random.default_rng(1).normal(size=(3, d))
    m = np.full(3, 1 / 3)
    a64 = accelerations(pos, m, theta=0.01, softening=0.01, **BH)
    a32 = accelerations(pos, m, theta=0.01, softening=0.01, precision="mixed", **BH)
    assert np.all(np.abs(a32 - a64) <= 2e-6 * np.abs(a64).max())


def test_mixed_plain_cells_at_the_diagonal_boundary():
    """Far cells go to the plain list (single floats about the group's centre)
    only beyond the group box's diagonal: a grid of groups against a distant
    clump at every distance from 0.5 to 40 group sizes keeps float rounding."""
    rng = np.random.default_rng(9)
    pos, mass = _plummer(4000, seed=47)
    clump = rng.normal(scale=0.002, size=(400, 3)) + np.array([0.05, 0.0, 0.0])
    pos = np.vstack([pos * 0.02, clump])
    mass = np.r_[mass, np.full(400, 1.0 / 400)]
    for theta in (0.4, 0.7, 1.0):
        a64 = accelerations(pos, mass, theta=theta, **BH)
        a32 = accelerations(pos, mass, theta=theta, precision="mixed", **BH)
        err = rel_err(a32, a64)
        assert np.median(err) < 1e-6 and err.max() < 2e-5, (theta, err.max())
