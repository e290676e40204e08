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
    for key in ("pos_rms", "pos_max", "density_l1", "density_l1_final", "landing_energy",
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
