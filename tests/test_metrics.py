"""Error metrics on synthetic cases with known answers, and on logs written by a Recorder."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.stats import energy_distance, wasserstein_distance

import slodpy
from slodpy import metrics as M
from slodpy.log import Recorder, read_log


def _snap(pos, vel=None, ids=None, mass=None, step=0, time=0.0):
    pos = np.asarray(pos, dtype=float)
    return {"pos": pos, "vel": np.zeros_like(pos) if vel is None else np.asarray(vel, float),
            "ids": np.arange(len(pos)) if ids is None else np.asarray(ids),
            "mass": np.ones(len(pos)) if mass is None else np.asarray(mass, float),
            "step": step, "time": time}


def _cloud(rng, n=300, d=3, steps=(5, 10, 15)):
    return [_snap(rng.normal(size=(n, d)), rng.normal(size=(n, d)), step=s, time=s * 0.01)
            for s in steps]


def _shifted(snaps, shift, dv=None):
    out = []
    for s in snaps:
        t = dict(s)
        t["pos"] = s["pos"] + shift
        if dv is not None:
            t["vel"] = s["vel"] + dv
        out.append(t)
    return out


# -- identical runs give zero -----------------------------------------------------
def test_identical_runs_give_zero_everywhere(rng):
    a = _cloud(rng)
    c = M.compare(a, [dict(s) for s in a], g=9.81)
    for key in ("pos_rms", "pos_max", "density_l1", "density_l1_final", "density_l1_ms",
                "density_l1_ms_final", "landing_energy",
                "landing_wasserstein", "com_max", "com_rms", "momentum_drift", "energy_drift"):
        assert c[key] == 0.0, key
    assert c["matched_fraction"] == 1.0


def test_identical_logs_give_zero(tmp_path, rng):
    def run(path):
        r = np.random.default_rng(3)
        p = slodpy.ParticleSet(r.normal(size=(80, 3)) + [0, 0, 1], r.normal(size=(80, 3)))
        sim = slodpy.Simulation(p, [slodpy.Gravity()], [slodpy.Plane()], dt=0.01)
        with Recorder(path, snapshot_every=5, params={"g": 9.81}) as rec:
            sim.add_hook(rec)
            sim.run(20, progress=False)
        return read_log(path)

    a, b = run(tmp_path / "a.h5"), run(tmp_path / "b.h5")
    c = M.compare(a, tmp_path / "b.h5")
    assert c["pos_rms"] == 0 and c["pos_max"] == 0 and c["density_l1"] == 0
    assert c["energy_drift"] == 0 and c["momentum_drift"] == 0
    assert np.isfinite(c["speedup"]) and c["speedup"] > 0
    assert c["entity_ratio"] == 1.0
    assert M.merge_velocity_shifts(b)["available"] is False


# -- a known shift gives its known error ------------------------------------------
@settings(max_examples=25, deadline=None)
@given(st.lists(st.floats(-5, 5), min_size=3, max_size=3))
def test_uniform_shift_gives_its_norm(shift):
    rng = np.random.default_rng(0)
    a = _cloud(rng, n=50)
    s = np.array(shift)
    pe = M.position_error(a, _shifted(a, s))
    assert pe["rms"] == pytest.approx(np.linalg.norm(s), abs=1e-12)
    assert pe["max"] == pytest.approx(np.linalg.norm(s), abs=1e-12)
    ce = M.com_trajectory_error(a, _shifted(a, s))
    assert ce["max"] == pytest.approx(np.linalg.norm(s), abs=1e-12)
    np.testing.assert_allclose(ce["per_snapshot"], np.linalg.norm(s), atol=1e-12)


def test_particles_are_matched_by_id_not_by_row(rng):
    a = _snap(rng.normal(size=(100, 2)), ids=np.arange(100) * 3)
    perm = rng.permutation(100)[:70]  # the run lost 30 particles and shuffled the rest
    b = _snap(a["pos"][perm] + [0.0, 2.0], ids=a["ids"][perm])
    pe = M.position_error(a, b)
    assert pe["rms"] == pytest.approx(2.0) and pe["max"] == pytest.approx(2.0)
    assert pe["matched_fraction"] == pytest.approx(0.7)
    np.testing.assert_array_equal(pe["n_matched"], [70])


def test_mixed_errors_match_brute_force(rng):
    a = _snap(rng.normal(size=(40, 3)))
    b = _snap(a["pos"] + rng.normal(scale=0.1, size=(40, 3)))
    e = np.array([np.sqrt(sum((b["pos"][i, k] - a["pos"][i, k]) ** 2 for k in range(3)))
                  for i in range(40)])
    pe = M.position_error(a, b)
    assert pe["rms"] == pytest.approx(np.sqrt(np.mean(e**2)), rel=1e-12)
    assert pe["max"] == pytest.approx(e.max(), rel=1e-12)


def test_snapshots_are_paired_by_step(rng):
    a = _cloud(rng, steps=(5, 10, 15))
    b = [s for s in _shifted(a, [1.0, 0, 0]) if s["step"] != 10]
    b.append(_snap(np.zeros((3, 3)), step=99))
    pe = M.position_error(a, b)
    np.testing.assert_array_equal(pe["steps"], [5, 15])
    with pytest.raises(ValueError, match="share no snapshot step"):
        M.position_error(a, [_snap(np.zeros((2, 3)), step=7)])


# -- density -----------------------------------------------------------------------
def test_density_of_disjoint_clouds_is_two(rng):
    a = _snap(rng.uniform(0, 1, size=(200, 3)))
    b = _snap(rng.uniform(5, 6, size=(200, 3)))
    assert M.density_distance(a, b, bins=8)["mean"] == pytest.approx(2.0)


def test_density_half_overlap_is_one():
    # four particles in distinct cells; the run moves two of them to empty cells
    a = _snap([[0.5, 0.5], [1.5, 0.5], [2.5, 0.5], [3.5, 0.5]])
    b = _snap([[0.5, 0.5], [1.5, 0.5], [2.5, 1.5], [3.5, 1.5]])
    ext = [[0, 0], [4, 2]]
    d = M.density_distance(a, b, bins=4, extent=ext)  # cells 1 m x 0.5 m
    # p = 1/4 in four cells, q = 1/4 in two of them and two others: L1 = 4 * 1/4
    assert d["mean"] == pytest.approx(1.0)


def test_density_ignores_order_and_ids(rng):
    a = _snap(rng.normal(size=(100, 3)))
    perm = rng.permutation(100)
    b = _snap(a["pos"][perm], ids=np.arange(100) + 1000)
    assert M.density_distance(a, b)["mean"] == 0.0


def test_density_mass_weighting():
    a = _snap([[0.0, 0.0], [1.0, 1.0]], mass=[1.0, 3.0])
    b = _snap([[0.0, 0.0], [1.0, 1.0]], mass=[3.0, 1.0])
    assert M.density_distance(a, b, bins=2)["mean"] == 0.0
    assert M.density_distance(a, b, bins=2, weights="mass")["mean"] == pytest.approx(1.0)


# -- landing -----------------------------------------------------------------------
def test_landing_wasserstein_of_a_shifted_splash(rng):
    xy = rng.normal(size=(400, 2))
    ground = np.column_stack([xy, np.zeros(400)])
    air = rng.normal(size=(100, 3)) + [0, 0, 5]  # airborne particles are not landed
    a = _snap(np.vstack([ground, air]))
    b = _snap(np.vstack([ground + [0.3, 0, 0], air - [0, 0, 1]]))
    ld = M.landing_distance(a, b, tol=0.01)
    assert ld["n_ref"] == 400 and ld["n_run"] == 400
    np.testing.assert_allclose(ld["wasserstein_per_axis"], [0.3, 0.0], atol=1e-12)
    assert ld["wasserstein"] == pytest.approx(0.15)
    assert ld["energy"] > 0
    same = M.landing_distance(a, _snap(a["pos"][::-1]), tol=0.01)
    assert same["energy"] == 0.0 and same["wasserstein"] == 0.0


def test_energy_distance_matches_scipy_in_1d(rng):
    x, y = rng.normal(size=300), rng.normal(0.5, 2.0, size=200)
    assert M.energy_distance_nd(x, y) == pytest.approx(energy_distance(x, y), rel=1e-10)


def test_energy_distance_of_point_masses():
    x = np.zeros((5, 2))
    y = np.full((7, 2), [3.0, 4.0])
    assert M.energy_distance_nd(x, y) == pytest.approx(np.sqrt(2 * 5.0))


def test_landing_all_mode_and_empty(rng):
    a = _snap(rng.normal(size=(50, 3)) + [0, 0, 10])
    ld = M.landing_distance(a, a)
    assert ld["n_ref"] == 0 and np.isnan(ld["energy"])
    full = M.landing_distance(a, _snap(a["pos"] + [1.0, 0, 0]), select="all")
    wd = wasserstein_distance(a["pos"][:, 0], a["pos"][:, 0] + 1.0)
    assert full["wasserstein_per_axis"][0] == pytest.approx(wd)


# -- momentum and energy -------------------------------------------------------------
def test_momentum_and_energy_of_a_known_velocity_change(rng):
    n = 60
    vel = rng.normal(size=(n, 3))
    a = [_snap(rng.normal(size=(n, 3)), vel, step=1)]
    dv = np.array([0.0, 0.5, 0.0])
    b = _shifted(a, 0.0, dv)
    m = a[0]["mass"]
    expected_p = np.linalg.norm(m.sum() * dv) / float(m @ np.linalg.norm(vel, axis=1))
    assert M.momentum_drift(a, b)["max"] == pytest.approx(expected_p, rel=1e-12)
    e_a = 0.5 * np.sum(vel**2)
    e_b = 0.5 * np.sum((vel + dv) ** 2)
    assert M.energy_drift(a, b)["max"] == pytest.approx(abs(e_b - e_a) / e_a, rel=1e-12)


def test_energy_with_gravity_is_conserved_on_a_ballistic_arc():
    # exact free fall: K + U is constant, so the self drift is zero
    g = 9.81
    x0, v0 = np.array([[0.0, 0.0, 10.0]]), np.array([[1.0, 0.0, 3.0]])
    snaps = []
    for k, t in enumerate([0.0, 0.3, 0.7]):
        x = x0 + v0 * t + 0.5 * np.array([0, 0, -g]) * t**2
        v = v0 + np.array([0, 0, -g]) * t
        snaps.append(_snap(x, v, step=k, time=t))
    assert M.energy_drift(snaps, g=g)["max"] == pytest.approx(0.0, abs=1e-12)
    assert M.energy_drift(snaps)["max"] > 0.1  # kinetic alone is not conserved
    assert M.momentum_drift(snaps)["max"] > 0.1  # gravity changes momentum


# -- stats-based ------------------------------------------------------------------
def test_merge_velocity_shifts_from_stats():
    stats = {"n_merges": np.array([0, 2, -1, 3]), "merge_dv_max": np.array([0, 0.4, np.nan, 0.1]),
             "merge_dv_mean": np.array([0, 0.2, np.nan, 0.05])}
    mv = M.merge_velocity_shifts(stats)
    assert mv["available"] and mv["n_merges"] == 5 and mv["dv_max"] == pytest.approx(0.4)
    assert mv["dv_mean"] == pytest.approx((2 * 0.2 + 3 * 0.05) / 5)


def test_speedup_from_wall_times():
    ref = {"wall_time": np.array([1.0, 2.0, 2.0, 9.0])}
    run = {"wall_time": np.array([0.5, 0.5, 0.25, 0.5])}
    assert M.speedup(ref, run) == pytest.approx(2.0 / 0.5)
    assert M.speedup(ref, run, statistic="total") == pytest.approx(14.0 / 1.75)
    assert M.speedup(ref, run, skip=3) == pytest.approx(9.0 / 0.5)


# -- bad input -------------------------------------------------------------------------
def test_bad_input_is_named(rng):
    a = _snap(rng.normal(size=(5, 3)))
    with pytest.raises(TypeError, match="ref must be"):
        M.position_error(42, a)
    bad = dict(a)
    bad["pos"] = a["pos"].copy()
    bad["pos"][2, 1] = np.nan
    with pytest.raises(ValueError, match="must be finite"):
        M.position_error(a, bad)
    with pytest.raises(ValueError, match="different dimensions"):
        M.position_error(a, _snap(rng.normal(size=(5, 2))))
    with pytest.raises(ValueError, match="bins"):
        M.density_distance(a, a, bins=0)
    with pytest.raises(ValueError, match="extent"):
        M.density_distance(a, a, extent=[[0, 0, 0], [1, -1, 1]])
    with pytest.raises(ValueError, match="select"):
        M.landing_distance(a, a, select="sky")
    with pytest.raises(ValueError, match="tol"):
        M.landing_distance(a, a, tol=-1)
    with pytest.raises(ValueError, match="wall_time"):
        M.speedup({"x": np.ones(2)}, {"wall_time": np.ones(2)})
    with pytest.raises(FileNotFoundError):
        M.compare("/nonexistent/ref.h5", a)


def test_default_density_grid_does_not_measure_sampling_noise(rng):
    # two independent samples of the same distribution: close in density, not 2 apart
    a = _snap(rng.normal(size=(2000, 3)))
    b = _snap(rng.normal(size=(2000, 3)), ids=np.arange(2000) + 5000)
    assert M.density_distance(a, b)["mean"] < 0.5
    assert M.density_distance(a, b, bins=64)["mean"] > 1.5  # a grid too fine for n


# == robust, multi-scale density ==================================================
def _quantile_points(n):
    """n deterministic points whose empirical CDF follows the standard normal to 1/n."""
    from scipy.stats import norm

    return norm.ppf((np.arange(n) + 0.5) / n)


def _binned_gaussian_l1(edges, shift):
    """Exact L1 of N(0, 1) against N(shift, 1) binned on ``edges``, border cells included."""
    from scipy.stats import norm

    cdf_a = np.concatenate([[0.0], norm.cdf(edges), [1.0]])
    cdf_b = np.concatenate([[0.0], norm.cdf(edges - shift), [1.0]])
    return float(np.abs(np.diff(cdf_a) - np.diff(cdf_b)).sum())


def test_density_l1_of_identical_and_disjoint_sets(rng):
    a = rng.normal(size=(3000, 3))
    r = M.density_l1(a, a[rng.permutation(3000)])
    np.testing.assert_array_equal(r["per_scale"], 0.0)
    assert r["mean"] == 0.0 and len(r["per_scale"]) == 3
    # disjoint inside the box, and a run that left the box entirely (border cells)
    b = rng.uniform(0, 1, size=(2000, 3))
    ext = [[0, 0, 0], [2, 1, 1]]
    r = M.density_l1(b, b + [1.0, 0, 0], bins=(2, 4, 8), extent=ext)
    np.testing.assert_allclose(r["per_scale"], 2.0)
    r = M.density_l1(a, a + 100.0)
    np.testing.assert_allclose(r["per_scale"], 2.0)
    np.testing.assert_allclose(r["border_per_scale"], 1.0 + r["outside_ref"])
    assert r["outside_run"] == 1.0


def test_density_l1_of_a_shifted_gaussian_matches_the_analytic_value():
    x = _quantile_points(100_000)
    for shift in (0.25, 0.5, 1.5):
        r = M.density_l1(x, x + shift, bins=(8, 32, 256))
        lo, hi = r["extent"][:, 0]
        for b, val in zip(r["bins"], r["per_scale"], strict=True):
            # the quasi-sample's counts are within one of n times the exact bin mass
            want = _binned_gaussian_l1(np.linspace(lo, hi, b + 1), shift)
            assert val == pytest.approx(want, abs=2 * (b + 2) / len(x))
        # fine bins converge to the continuous L1 of two unit Gaussians, 2 erf(s / 2 sqrt 2)
        from scipy.special import erf

        assert r["per_scale"][-1] == pytest.approx(2 * erf(shift / (2 * np.sqrt(2))), rel=0.01)


def test_density_l1_in_3d_factorises_over_a_shift_along_one_axis():
    # a product grid of quantile points: histograms are products, so the 3-D L1 of a
    # shift along x is the 1-D L1 of the x marginal
    x = _quantile_points(4000)
    yz = _quantile_points(6)
    grid = np.stack(np.meshgrid(x, yz, yz, indexing="ij"), axis=-1).reshape(-1, 3)
    r = M.density_l1(grid, grid + [0.5, 0, 0], bins=(8, 16))
    lo, hi = r["extent"][:, 0]
    for b, val in zip(r["bins"], r["per_scale"], strict=True):
        want = _binned_gaussian_l1(np.linspace(lo, hi, b + 1), 0.5)
        assert val == pytest.approx(want, abs=2 * (b + 2) / len(x))


def test_robust_extent_ignores_a_few_outliers(rng):
    a = rng.normal(size=(20_000, 3))
    strays = np.vstack([a, np.full((20, 3), 1e6), np.full((20, 3), -3e5)])
    # 0.2 % strays move each quantile by 0.2 % of the mass: a few hundredths of a sigma
    # at the 1 % tail, where the bounding box moves by 1e6
    np.testing.assert_allclose(M.robust_extent(strays), M.robust_extent(a), atol=0.1)
    # the bounding box grows to the strays and the old density distance goes blind to a
    # real shift; the robust extent still sees it
    run = strays + [0.5, 0, 0]
    blind = M.density_distance(_snap(strays), _snap(run), bins=8, extent="bbox")["mean"]
    seen = M.density_distance(_snap(strays), _snap(run), bins=8)["mean"]
    assert blind < 0.02 < 0.25 < seen
    assert M.density_l1(strays, run, bins=8)["mean"] == pytest.approx(seen)


def test_mass_leaving_the_box_is_counted_in_the_border(rng):
    a = rng.uniform(-1, 1, size=(10_000, 3))
    b = a.copy()
    b[:1000] = 50.0  # a tenth of the mass flies far away, in one direction
    r = M.density_l1(a, b)
    np.testing.assert_allclose(r["per_scale"], 0.2, atol=1e-12)
    np.testing.assert_allclose(r["border_per_scale"], 0.1, atol=1e-12)
    assert r["outside_ref"] == 0.0 and r["outside_run"] == pytest.approx(0.1)
    # the scene's own domain given by the caller
    r = M.density_l1(a, b, bins=4, extent=[[-2, -2, -2], [2, 2, 2]])
    assert r["per_scale"][0] == pytest.approx(0.2)


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 2**31), st.integers(-4, 4), st.floats(0.0, 2.0))
def test_density_l1_is_bounded_and_scale_free(seed, k, shift):
    r = np.random.default_rng(seed)
    a = r.normal(size=(500, 3))
    b = r.normal(size=(400, 3)) + [shift, 0, 0]
    base = M.density_l1(a, b, bins=(4, 8))
    assert np.all((base["per_scale"] >= 0) & (base["per_scale"] <= 2 + 1e-12))
    # scaling both sets by a power of two is exact, and the robust box scales with them
    scaled = M.density_l1(a * 2.0**k, b * 2.0**k, bins=(4, 8))
    np.testing.assert_array_equal(scaled["per_scale"], base["per_scale"])


def test_robust_density_distance_of_logs(rng):
    a = _cloud(rng, n=2000)
    r = M.robust_density_distance(a, _shifted(a, 0.0))
    assert r["mean"] == 0.0 and r["final"] == 0.0
    r = M.robust_density_distance(a, _shifted(a, [0.5, 0, 0]), bins=(4, 8))
    assert r["per_snapshot"].shape == (3, 2)
    want = [M.density_l1(s["pos"], s["pos"] + [0.5, 0, 0], bins=(4, 8))["per_scale"] for s in a]
    np.testing.assert_allclose(r["per_snapshot"], want)
    assert r["final"] == pytest.approx(np.mean(want[-1]))


# == galaxy ============================================================================
def _uniform_ball(n, radius, rng):
    """n points whose radii are exactly R ((i + 1/2) / n)^(1/3), mirrored so the CoM is 0."""
    half = n // 2
    r = radius * ((np.arange(n) + 0.5) / n) ** (1 / 3)
    u = rng.normal(size=(half, 3))
    u /= np.linalg.norm(u, axis=1)[:, None]
    u = np.vstack([u, -u])
    order = np.concatenate([np.arange(0, n, 2), np.arange(1, n, 2)])
    pos = np.empty((n, 3))
    pos[order] = u * r[order][:, None]
    return pos


def test_lagrangian_radii_of_a_uniform_ball(rng):
    pos = _uniform_ball(4000, 2.0, rng)
    f = np.array([0.1, 0.5, 0.9])
    np.testing.assert_allclose(M.lagrangian_radii(pos, fractions=f), 2.0 * f ** (1 / 3),
                               rtol=1e-3)
    # two balls far apart, labelled: each about its own centre
    other = _uniform_ball(2000, 0.5, rng) + [100.0, 0, 0]
    both = np.vstack([pos, other])
    lab = np.r_[np.zeros(4000, int), np.ones(2000, int)]
    radii = M.lagrangian_radii(both, fractions=f, labels=lab)
    np.testing.assert_allclose(radii, [2.0 * f ** (1 / 3), 0.5 * f ** (1 / 3)], rtol=2e-3)
    # a particle of mass 2 counts as two coincident particles of mass 1
    m = np.ones(4000)
    m[::2] = 2.0
    doubled = np.vstack([pos, pos[::2]])
    np.testing.assert_allclose(M.lagrangian_radii(pos, m, fractions=f),
                               M.lagrangian_radii(doubled, fractions=f), rtol=1e-3)


def test_lagrangian_radii_of_a_plummer_sphere():
    # analytic: r = a / sqrt(x^(-2/3) - 1), x = 0.999 f (the sampler cuts the outer 0.1 %)
    pos, _, mass = slodpy.nbody.plummer_sphere(20_000, a=1.0, seed=3)
    f = np.array([0.1, 0.5, 0.9])
    x = 0.999 * f
    want = 1.0 / np.sqrt(x ** (-2 / 3) - 1)
    np.testing.assert_allclose(M.lagrangian_radii(pos, mass, fractions=f), want, rtol=0.03)


def test_virial_ratio_of_a_plummer_sample_is_near_one():
    pos, vel, mass = slodpy.nbody.plummer_sphere(3000, seed=5)
    e = M.nbody_energies(pos, vel, mass, method="direct")
    assert e["virial_ratio"] == pytest.approx(1.0, abs=0.06)
    assert e["energy"] == pytest.approx(slodpy.nbody.total_energy(pos, vel, mass), rel=1e-12)
    # a bulk velocity adds kinetic energy but not to the virial ratio (CoM frame)
    moving = M.nbody_energies(pos, vel + [3.0, 0, 0], mass, method="direct")
    assert moving["virial_ratio"] == pytest.approx(e["virial_ratio"], rel=1e-10)
    assert moving["kinetic"] == pytest.approx(e["kinetic"] + 0.5 * 9.0, rel=1e-10)


def test_virial_ratio_of_two_bodies():
    pos = [[-1.0, 0, 0], [1.0, 0, 0]]
    vel = [[0, 0.3, 0], [0, -0.3, 0]]
    # K = 2 * 0.3^2 / 2 = 0.09, W = -G m m / r = -0.5 (G = 1, r = 2)
    e = M.nbody_energies(pos, vel, [1.0, 1.0], G=1.0, method="direct", labels=[0, 1])
    assert e["virial_ratio"] == pytest.approx(2 * 0.09 / 0.5)
    assert e["energy"] == pytest.approx(0.09 - 0.5)
    assert np.all(np.isnan(e["virial_ratio_per_label"]))  # a lone body has no potential
    soft = M.virial_ratio(pos, vel, [1.0, 1.0], softening=1.0, method="direct")
    assert soft == pytest.approx(2 * 0.09 / (1 / np.sqrt(5.0)))


def test_galaxy_error_of_a_known_expansion():
    pos, vel, mass = slodpy.nbody.plummer_sphere(2000, seed=2)
    same = M.galaxy_error((pos, vel, mass), (pos, vel, mass), method="direct")
    assert same["lagrangian_rel_max"] == 0 and same["virial_rel"] == 0
    assert same["energy_rel"] == 0
    # every star 1 % further out: radii +1 %, |W| / 1.01 (no softening), K unchanged
    r = M.galaxy_error((pos, vel, mass), (pos * 1.01, vel, mass), method="direct")
    np.testing.assert_allclose(r["lagrangian_rel"], 0.01, rtol=1e-9)
    assert r["virial_rel"] == pytest.approx(0.01, rel=1e-9)
    e = M.nbody_energies(pos, vel, mass, method="direct")
    want = abs(e["potential"] / 1.01 - e["potential"]) / abs(e["energy"])
    assert r["energy_rel"] == pytest.approx(want, rel=1e-9)
    with pytest.raises(ValueError, match="both, or neither"):
        M.galaxy_error((pos, vel, mass), (pos, vel, mass), labels_ref=np.zeros(2000, int))


def test_galaxy_distance_by_label_from_snapshots():
    sim = slodpy.scenes.build("galaxy", n=600, method="direct")
    p = sim.particles
    ref = [_snap(p.pos.copy(), p.vel.copy(), p.ids.copy(), p.mass.copy(), step=0)]
    run = [_snap(p.pos[::-1] * 1.0, p.vel[::-1], p.ids[::-1], p.mass[::-1], step=0)]
    lab = M.galaxy_labels(600)
    r = M.galaxy_distance(ref, run, labels=lab, softening=0.05, method="direct")
    assert r["lagrangian_rel_max"] == pytest.approx(0, abs=1e-12)
    assert r["energy_rel_max"] == pytest.approx(0, abs=1e-12)
    # the second galaxy puffed up by 2 % about its centre: its radii move by 2 %, the first's not
    run2 = dict(ref[0])
    pos = run2["pos"].copy()
    second = lab(run2["ids"]) == 1
    c = pos[second].mean(axis=0)
    pos[second] = c + 1.02 * (pos[second] - c)
    run2["pos"] = pos
    r = M.galaxy_distance(ref, [run2], labels=lab, softening=0.05, method="direct")
    per = M.galaxy_error((ref[0]["pos"], ref[0]["vel"], ref[0]["mass"]),
                         (pos, run2["vel"], run2["mass"]), labels_ref=lab(ref[0]["ids"]),
                         labels_run=lab(run2["ids"]), softening=0.05, method="direct")
    np.testing.assert_allclose(per["lagrangian_rel_per_label"][1], 0.02, rtol=1e-9)
    np.testing.assert_allclose(per["lagrangian_rel_per_label"][0], 0.0, atol=1e-12)
    assert r["lagrangian_rel_max"] == pytest.approx(0.02, rel=1e-9)
    # a cache of the reference's values changes nothing, and is filled once per snapshot
    cache = {}
    for _ in range(2):
        c = M.galaxy_distance(ref, [run2], labels=lab, softening=0.05, method="direct",
                              cache=cache)
        assert c["lagrangian_rel_max"] == r["lagrangian_rel_max"]
        assert c["energy_rel_max"] == r["energy_rel_max"] and len(cache) == 1


# == smoke plume =======================================================================
def _cylinder(n, radius, height, rng):
    r = radius * np.sqrt(rng.uniform(size=n))
    phi = rng.uniform(0, 2 * np.pi, n)
    return np.column_stack([r * np.cos(phi), r * np.sin(phi), rng.uniform(0, height, n)])


def test_plume_profile_of_a_uniform_cylinder(rng):
    pos = _cylinder(40_000, 0.8, 5.0, rng)
    prof = M.plume_profile(pos, n_bins=5)
    np.testing.assert_allclose(prof["heights"], 5.0 * prof["quantiles"], atol=0.05)
    np.testing.assert_allclose(prof["width"], 0.8 / np.sqrt(2), rtol=0.03)
    assert prof["count"].sum() == pytest.approx(0.98 * 40_000, rel=0.01)


def test_plume_error_of_known_changes(rng):
    pos = _cylinder(20_000, 0.8, 5.0, rng)
    same = M.plume_error(pos, pos[::-1])
    assert same["height_rel_max"] == 0.0 and same["width_rel_mean"] == 0.0
    wide = pos * [2.0, 2.0, 1.0]  # twice as wide, same heights
    r = M.plume_error(pos, wide)
    np.testing.assert_allclose(r["width_rel"], 1.0, rtol=1e-12)
    assert r["height_rel_max"] == 0.0
    up = pos + [0, 0, 0.3]
    r = M.plume_error(pos, up)
    span = r["profile_ref"]["edges"][-1] - r["profile_ref"]["edges"][0]
    np.testing.assert_allclose(r["height_rel"], 0.3 / span, rtol=1e-9)
    d = M.plume_distance([_snap(pos, step=3)], [_snap(wide, step=3)])
    assert d["width_rel_final"] == pytest.approx(1.0) and d["height_rel_final"] == 0.0


# == fountain landing ==================================================================
def test_landing_error_on_uneven_ground(rng):
    def ground(xy):
        return 0.1 * np.sin(xy[:, 0])

    xy = rng.normal(size=(3000, 2))
    on = np.column_stack([xy, ground(xy)])
    air = rng.normal(size=(1000, 3)) + [0, 0, 3]
    a = np.vstack([on, air])
    b = np.vstack([np.column_stack([xy + [0.4, 0], ground(xy + [0.4, 0])]), air])
    r = M.landing_error(a, b, ground=ground, tol=1e-6)
    assert r["n_ref"] == r["n_run"] == 3000 and r["landed_fraction_ref"] == 0.75
    np.testing.assert_allclose(r["wasserstein_per_axis"], [0.4, 0.0], atol=1e-12)
    assert r["density_l1"] > 0.1
    # the log-level form accepts the same callable ground
    ld = M.landing_distance(_snap(a), _snap(b), ground=ground, tol=1e-6)
    np.testing.assert_allclose(ld["wasserstein_per_axis"], [0.4, 0.0], atol=1e-12)
    # a few far strays on the ground barely move the robust density distance
    strays = np.vstack([on, [[500.0, 0, ground(np.array([[500.0, 0]]))[0]]] * 10])
    r = M.landing_error(on, strays, ground=ground, tol=1e-6)
    assert r["density_l1"] < 0.01
    # drops that fell through the ground (no collider) are not landed
    r = M.landing_error(a, a - [0, 0, 1.0], ground=ground, tol=1e-6)
    assert r["n_run"] == 0 and np.isnan(r["energy"]) and r["density_l1"] == 2.0


def test_new_metrics_name_bad_input(rng):
    a = rng.normal(size=(50, 3))
    with pytest.raises(ValueError, match="quantiles"):
        M.robust_extent(a, quantiles=(0.9, 0.1))
    with pytest.raises(ValueError, match="pad"):
        M.robust_extent(a, pad=-1)
    with pytest.raises(ValueError, match="at least one point"):
        M.robust_extent(np.zeros((0, 3)))
    with pytest.raises(ValueError, match="bins"):
        M.density_l1(a, a, bins=(8, 0))
    with pytest.raises(ValueError, match="pos_run"):
        M.density_l1(a, a[:, :2])
    with pytest.raises(ValueError, match="must be finite"):
        M.density_l1(a, np.full((3, 3), np.nan))
    with pytest.raises(ValueError, match="extent"):
        M.density_distance(_snap(a), _snap(a), extent="sky")
    with pytest.raises(ValueError, match="fractions"):
        M.lagrangian_radii(a, fractions=(0.5, 1.0))
    with pytest.raises(ValueError, match="labels"):
        M.lagrangian_radii(a, labels=np.zeros(3, int))
    with pytest.raises(ValueError, match="center"):
        M.lagrangian_radii(a, center=[0, 0])
    with pytest.raises(ValueError, match="mass"):
        M.nbody_energies(a, a, -1.0)
    with pytest.raises(TypeError, match="ref_state"):
        M.galaxy_error(a, (a, a, 1.0))
    with pytest.raises(ValueError, match="height_quantiles"):
        M.plume_profile(a, height_quantiles=(0.5, 2.0))
    with pytest.raises(ValueError, match="height_edges"):
        M.plume_profile(a, height_edges=[1.0, 0.0])
    with pytest.raises(ValueError, match="up"):
        M.plume_profile(a, up=3)
    with pytest.raises(ValueError, match="ground"):
        M.landed(a, ground=lambda xy: np.zeros(2))
    with pytest.raises(ValueError, match="tol"):
        M.landing_error(a, a, tol=0)


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 2**31), st.floats(-10, 10), st.floats(0, 2 * np.pi))
def test_lagrangian_radii_are_invariant_and_ordered(seed, shift, angle):
    r = np.random.default_rng(seed)
    pos = r.normal(size=(300, 3))
    mass = r.uniform(0.5, 2.0, 300)
    f = (0.1, 0.25, 0.5, 0.75, 0.9)
    base = M.lagrangian_radii(pos, mass, fractions=f)
    assert np.all(np.diff(base) >= 0)
    c, s = np.cos(angle), np.sin(angle)
    rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    moved = pos @ rot.T + shift
    np.testing.assert_allclose(M.lagrangian_radii(moved, mass, fractions=f), base, rtol=1e-9)
