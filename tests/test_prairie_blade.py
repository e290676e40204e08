"""The near blade (compiled and NumPy twins) and the posture table of the medium level."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from slodpy.prairie import blade as B
from slodpy.prairie import experiments as E
from slodpy.prairie.posture import PostureTable, step_response_metrics


def _blades(n, rng, wind=4.0):
    v0 = np.column_stack([rng.uniform(-1, 1, (n, 2)), rng.uniform(-0.2, 0.2, n)])
    h = rng.uniform(0.3, 0.6, n)
    s = rng.uniform(50.0, 70.0, n)
    v1, v2 = B.rest_pose(v0, h)
    vel = np.zeros((n, 3))
    ang = rng.uniform(0, 2 * np.pi, n)
    w = np.column_stack([wind * np.cos(ang), wind * np.sin(ang), rng.normal(size=n)])
    return v0, h, s, v1, v2, vel, w


@pytest.mark.parametrize("substeps", [1, 3])
def test_compiled_blade_equals_its_numpy_twin_bit_for_bit(rng, substeps):
    v0, h, s, v1, v2, vel, w = _blades(2000, rng, wind=6.0)
    a1, a2, av = v1.copy(), v2.copy(), vel.copy()
    p = B.BladeParams(damping=2.0, gravity=4.0, coupling=7.0, substeps=substeps)
    for _ in range(40):
        B.step(v0, h, s, v1, v2, vel, w, 1 / 60, p)
        B.step_numpy(v0, h, s, a1, a2, av, w, 1 / 60, p)
    np.testing.assert_array_equal(v1, a1)
    np.testing.assert_array_equal(v2, a2)
    np.testing.assert_array_equal(vel, av)
    assert np.abs(v2[:, :2] - v0[:, :2]).max() > 0.05      # the wind did bend them


def test_blade_results_do_not_depend_on_threads(rng):
    n = 3 * B.BLADE_GRAIN
    state = _blades(n, rng)
    one = [a.copy() for a in state]
    two = [a.copy() for a in state]
    for _ in range(5):
        B.step(*one, 1 / 60, workers=1)
        B.step(*two, 1 / 60, workers=2)
    for a, b in zip(one, two, strict=True):
        np.testing.assert_array_equal(a, b)
    lines1 = B.polylines(one[0], one[3], one[4], 8, workers=1)
    lines2 = B.polylines(one[0], one[3], one[4], 8, workers=2)
    np.testing.assert_array_equal(lines1, lines2)


@settings(max_examples=25, deadline=None)
@given(st.floats(0.0, 40.0), st.floats(0.0, 2 * math.pi), st.floats(5.0, 200.0),
       st.floats(0.05, 2.0))
def test_validation_keeps_length_and_ground(speed, angle, stiffness, height):
    v0 = np.zeros((1, 3))
    h = np.array([height])
    v1, v2 = B.rest_pose(v0, h)
    vel = np.zeros((1, 3))
    w = np.array([[speed * math.cos(angle), speed * math.sin(angle), 0.0]])
    for _ in range(30):
        B.step(v0, h, np.array([stiffness]), v1, v2, vel, w, 1 / 60)
        assert v2[0, 2] >= v0[0, 2]
        L0 = np.linalg.norm(v2 - v0)
        L1 = np.linalg.norm(v2 - v1) + np.linalg.norm(v1 - v0)
        assert (2 * L0 + L1) / 3 == pytest.approx(height, rel=1e-12)
        assert np.all(np.isfinite(v2))


def test_calm_blade_stays_upright_and_motion_scales_with_height(rng):
    v0, h, s, v1, v2, vel, w = _blades(50, rng)
    calm = np.zeros_like(w)
    for _ in range(30):
        B.step(v0, h, s, v1, v2, vel, calm, 1 / 60)
    # no lean at all; gravity sags the tip by less than 0.1 % of the height
    np.testing.assert_allclose(v2[:, :2], v0[:, :2], atol=1e-12)
    np.testing.assert_allclose(v2[:, 2] - v0[:, 2], h, rtol=1e-3)
    # same stiffness and wind, heights 0.2 m and 0.7 m: the same motion in blade heights
    roots = np.zeros((2, 3))
    hh = np.array([0.2, 0.7])
    a1, a2 = B.rest_pose(roots, hh)
    av = np.zeros((2, 3))
    ww = np.array([[5.0, 1.0, 0.0]] * 2)
    for _ in range(60):
        B.step(roots, hh, np.array([60.0, 60.0]), a1, a2, av, ww, 1 / 60)
        np.testing.assert_allclose(a2[0] / 0.2, a2[1] / 0.7, rtol=1e-9, atol=1e-12)


def test_small_deflection_is_a_damped_oscillator():
    """Weak wind, no gravity: x_eq (1 - e^{-zeta w t} (cos wd t + zeta w / wd sin wd t))."""
    s, c, kw, u = 64.0, 2.0, 6.0, 0.05
    p = B.BladeParams(damping=c, gravity=0.0, coupling=kw, substeps=16)
    v0 = np.zeros((1, 3))
    h = np.ones(1)
    v1, v2 = B.rest_pose(v0, h)
    vel = np.zeros((1, 3))
    w = np.array([[u, 0.0, 0.0]])
    dt = 1 / 60
    lean = []
    for _ in range(120):
        B.step(v0, h, np.array([s]), v1, v2, vel, w, dt, p)
        lean.append(v2[0, 0])
    t = dt * np.arange(1, 121)
    om = math.sqrt(s)
    ze = c / (2 * om)
    wd = om * math.sqrt(1 - ze * ze)
    x_eq = kw * u / s
    exact = x_eq * (1 - np.exp(-ze * om * t) * (np.cos(wd * t) + ze * om / wd * np.sin(wd * t)))
    assert np.abs(np.array(lean) - exact).max() < 0.03 * x_eq


def test_polylines_equal_the_numpy_bezier_and_blend(rng):
    v0, h, s, v1, v2, vel, w = _blades(300, rng)
    for _ in range(10):
        B.step(v0, h, s, v1, v2, vel, w, 1 / 60)
    t1 = v1 + 0.01
    t2 = v2 + rng.normal(scale=0.05, size=v2.shape)
    alpha = rng.uniform(0, 1, 300)
    for seg in (3, 4, 8):
        got = B.polylines(v0, v1, v2, seg, t1=t1, t2=t2, alpha=alpha)
        ref = B.polylines_numpy(v0, v1, v2, seg, t1=t1, t2=t2, alpha=alpha)
        assert got.dtype == np.float32 and got.shape == (300, seg + 1, 3)
        np.testing.assert_allclose(got, ref, rtol=0, atol=1e-6)
        np.testing.assert_allclose(got[:, 0], v0, atol=1e-6)
        np.testing.assert_allclose(got[:, -1], (1 - alpha[:, None]) * v2 + alpha[:, None] * t2,
                                   atol=1e-6)
    full = B.polylines(v0, v1, v2, 4, t1=t1, t2=t2, alpha=np.ones(300))
    np.testing.assert_allclose(full[:, -1], t2, atol=1e-6)


def test_blade_bad_input():
    v0 = np.zeros((2, 3))
    h = np.array([0.5, -0.1])
    v1, v2 = B.rest_pose(v0, np.abs(h))
    vel = np.zeros((2, 3))
    with pytest.raises(ValueError, match="height"):
        B.step(v0, h, np.ones(2), v1, v2, vel, np.zeros((2, 3)), 0.01)
    with pytest.raises(ValueError, match="wind"):
        B.step(v0, np.abs(h), np.ones(2), v1, v2, vel, np.full((2, 3), np.nan), 0.01)
    with pytest.raises(ValueError, match="dt"):
        B.step(v0, np.abs(h), np.ones(2), v1, v2, vel, np.zeros((2, 3)), 0.0)
    with pytest.raises(ValueError, match="v1"):
        B.step(v0, np.abs(h), np.ones(2), v1.astype(np.float32), v2, vel, np.zeros((2, 3)), 0.1)
    with pytest.raises(ValueError, match="substeps"):
        B.BladeParams(substeps=0)
    with pytest.raises(ValueError, match="damping"):
        B.BladeParams(damping=-1.0)


# -- the posture table ------------------------------------------------------------------


@pytest.fixture(scope="module")
def table():
    return PostureTable.build(rows=41, duration=8.0)


def test_table_round_trips_through_hdf5(table, tmp_path):
    path = table.save(tmp_path / "postures.h5")
    back = PostureTable.load(path)
    for name in ("wind", "lean", "tip_up", "guide_up", "zeta", "omega"):
        np.testing.assert_array_equal(getattr(back, name), getattr(table, name))
    assert back.meta == table.meta
    with pytest.raises(ValueError, match="posture"):
        import h5py

        with h5py.File(tmp_path / "empty.h5", "w"):
            pass
        PostureTable.load(tmp_path / "empty.h5")


def test_table_poses_are_the_blades_steady_poses(table):
    assert table.lean[0] == 0 and np.all(np.diff(table.lean) > 0)
    # a steady blade's pose keeps the length estimate (2 L0 + L1) / 3 = 1
    q = np.column_stack([table.lean, np.zeros_like(table.lean)])
    guide, tip = table.pose(q)
    L0 = np.linalg.norm(tip, axis=1)
    L1 = np.linalg.norm(tip - guide, axis=1) + guide[:, 2]
    np.testing.assert_allclose((2 * L0 + L1) / 3, 1.0, atol=2e-3)
    # the steady index points downwind, with the table's lean
    w = np.array([[0.0, 3.0], [-4.0, 3.0]])
    qe = table.equilibrium(w)
    np.testing.assert_allclose(qe / np.linalg.norm(qe, axis=1)[:, None], w / [[3.0], [5.0]])
    np.testing.assert_allclose(np.linalg.norm(qe, axis=1), np.interp([3.0, 5.0], table.wind,
                                                                     table.lean))
    # the equilibrium is a fixed point of the damped response
    q0 = qe.copy()
    qd = np.zeros_like(q0)
    table.respond(q0, qd, w, 0.5)
    np.testing.assert_allclose(q0, qe, atol=1e-14)


def test_table_rejects_bad_rows():
    with pytest.raises(ValueError, match="lean"):
        PostureTable([0, 1, 2], [0, 0.2, 0.1], [1, 1, 1], [1, 1, 1], [0.2] * 3, [8.0] * 3)
    with pytest.raises(ValueError, match="wind"):
        PostureTable([1, 2, 3], [0, 0.1, 0.2], [1, 1, 1], [1, 1, 1], [0.2] * 3, [8.0] * 3)


@pytest.mark.parametrize("speed", [1.7, 4.3, 8.9])
def test_posture_index_overshoots_and_settles_as_the_blades_do(table, speed):
    """Target of issue 13: overshoot and settling time within 20 % of the physical blade's."""
    r = E.step_response(speed, table=table, n_blades=128, duration=5.0)
    phys, med = r["physical_metrics"], r["medium_metrics"]
    assert phys["overshoot"] > 0.2                 # the physical blade does overshoot
    assert med["overshoot"] == pytest.approx(phys["overshoot"], rel=0.2)
    assert med["settling_time"] == pytest.approx(phys["settling_time"], rel=0.2)
    assert med["final"] == pytest.approx(phys["final"], rel=0.05)


def test_step_response_metrics_of_a_known_oscillator():
    t = np.linspace(0, 20, 20001)
    ze, om = 0.2, 3.0
    wd = om * math.sqrt(1 - ze * ze)
    x = 1 - np.exp(-ze * om * t) * (np.cos(wd * t) + ze * om / wd * np.sin(wd * t))
    m = step_response_metrics(t, x, band=0.02)
    assert m["overshoot"] == pytest.approx(math.exp(-math.pi * ze / math.sqrt(1 - ze * ze)),
                                           rel=1e-4)
    assert m["peak_time"] == pytest.approx(math.pi / wd, rel=1e-3)
    assert 3.0 / (ze * om) < m["settling_time"] < 4.5 / (ze * om)
