"""The tilt-a-whirl: schedule, compiled RK4 against solve_ivp (DOP853), invariants."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from slodpy._core import _rides
from slodpy.culling.tiltawhirl import (
    Schedule,
    TiltAWhirl,
    TiltParams,
    car_rhs,
    equilibrium,
    platform_motion,
)

P = TiltParams()


def _reference(y0, t0, t1, sched, offset=0.0):
    sol = solve_ivp(car_rhs, (t0, t1), y0, method="DOP853", rtol=1e-12, atol=1e-12,
                    args=(P, sched, offset))
    return sol.y[:, -1]


@pytest.mark.parametrize("t0, sched", [
    (0.0, Schedule.run_only()),            # run state
    (2.0, Schedule(start=8.0, run=1.0, stop=6.0, decay=30.0, stationary=5.0)),  # start->run->stop
    (10.5, Schedule(start=8.0, run=1.0, stop=6.0, decay=30.0, stationary=5.0)),  # stop->decay
])
def test_rk4_matches_dop853_over_one_hill_period(t0, sched):
    T = P.hill_period
    h = T / 4000
    rides = TiltAWhirl(1, P, sched, t0=t0, phi=np.linspace(-2, 2, 7)[None],
                       dphi=np.linspace(0.5, -0.5, 7)[None])
    y0 = np.stack([rides.phi[0].copy(), rides.dphi[0].copy()])
    rides.advance(4000, h, threads=1)
    for j in range(7):
        ref = _reference(y0[:, j], t0, t0 + T, sched, P.car_offsets[j])
        assert abs(rides.phi[0, j] - ref[0]) < 1e-8
        assert abs(rides.dphi[0, j] - ref[1]) < 1e-8


def test_rk4_error_falls_as_fourth_power_of_step():
    T = P.hill_period
    ref = _reference(np.array([1.0, 0.3]), 0.0, T, Schedule.run_only())
    errs = []
    for n in (50, 100, 200):
        r = TiltAWhirl(1, TiltParams(n_cars=1), Schedule.run_only(), phi=[[1.0]], dphi=[[0.3]])
        r.advance(n, T / n, threads=1)
        errs.append(abs(r.phi[0, 0] - ref[0]))
    ratios = np.array(errs[:-1]) / np.array(errs[1:])
    assert np.all((ratios > 12) & (ratios < 20)), ratios


def test_schedule_kernel_matches_numpy_and_derivatives():
    sched = Schedule(start=7.0, run=20.0, stop=5.0, decay=9.0, stationary=4.0)
    t = np.linspace(0.0, 3 * sched.cycle, 5001)
    th, thd, thdd, ph = platform_motion(t, P, sched)
    kp = np.concatenate([[P.r1, P.r2, P.g, P.alpha0, P.alpha1, P.q0, P.omega],
                         sched.as_array()])
    out = [np.empty_like(t) for _ in range(3)]
    kph = np.empty(t.shape, dtype=np.int32)
    _rides.schedule(t, kp, *out, kph)
    np.testing.assert_allclose(out[0], th, rtol=1e-13, atol=1e-12)
    np.testing.assert_allclose(out[1], thd, atol=1e-14)
    np.testing.assert_allclose(out[2], thdd, atol=1e-14)
    np.testing.assert_array_equal(kph, ph)
    # speed and acceleration are the derivatives of the angle (central differences)
    dt = t[1] - t[0]
    np.testing.assert_allclose(np.gradient(th, dt)[1:-1], thd[1:-1], atol=2e-3)
    np.testing.assert_allclose(np.gradient(thd, dt)[1:-1], thdd[1:-1], atol=2e-3)
    assert thd.min() >= 0 and thd.max() == pytest.approx(P.omega)
    assert set(np.unique(ph)) == {0, 1, 2, 3, 4}


def test_stationary_holds_cars_at_rest_at_equilibrium():
    sched = Schedule(start=2.0, run=5.0, stop=2.0, decay=1.0, stationary=5.0)
    r = TiltAWhirl(3, P, sched, t0=[0.0, 1.0, 2.0])
    r.advance(int(11.0 / 0.01), 0.01, threads=1)
    assert np.all(r.phase() == 4)
    th = r.theta()[:, None] + P.car_offsets[None]
    np.testing.assert_allclose(r.phi, equilibrium(th, P)[0], atol=1e-15)
    assert np.all(r.dphi == 0)


def test_equilibrium_is_a_rest_point_of_the_still_platform():
    sched = Schedule(start=0.0, run=1e-9, stop=0.0, decay=100.0, stationary=0.0)
    th = np.linspace(0, 2 * np.pi, 17)
    phi, kappa = equilibrium(th + platform_motion([50.0], P, sched)[0][0], P)
    for x, p in zip(th, phi, strict=True):
        acc = car_rhs(50.0, np.array([p, 0.0]), P, sched, x)[1]
        assert abs(acc) < 1e-12
    assert np.all(kappa > 0)


@settings(max_examples=10, deadline=None)
@given(st.integers(1, 40), st.integers(0, 2**31 - 1))
def test_split_steps_equal_one_call_bitwise(n, seed):
    rng = np.random.default_rng(seed)
    phi = rng.uniform(-3, 3, (5, 7))
    dphi = rng.uniform(-1, 1, (5, 7))
    t0 = rng.uniform(0, 400, 5)
    a = TiltAWhirl(5, P, Schedule(), t0=t0, phi=phi, dphi=dphi)
    b = TiltAWhirl(5, P, Schedule(), t0=t0, phi=phi, dphi=dphi)
    a.advance(n, 0.02, threads=1)
    for _ in range(n):
        b.advance(1, 0.02, threads=1)
    np.testing.assert_array_equal(a.phi, b.phi)
    np.testing.assert_array_equal(a.t, b.t)


def test_threads_do_not_change_results():
    rng = np.random.default_rng(3)
    n = 3000   # above the threading grain (2000 ride-steps)
    phi = rng.uniform(-3, 3, (n, 7))
    t0 = rng.uniform(0, 400, n)
    steps = rng.integers(0, 5, n)   # uneven work per ride (dynamic schedule)
    a = TiltAWhirl(n, P, Schedule(), t0=t0, phi=phi)
    b = TiltAWhirl(n, P, Schedule(), t0=t0, phi=phi)
    a.advance(steps, 1 / 30, threads=1)
    b.advance(steps, 1 / 30, threads=2)
    np.testing.assert_array_equal(a.phi, b.phi)
    np.testing.assert_array_equal(a.dphi, b.dphi)
    assert not np.array_equal(a.phi, phi)


def test_constant_speed_reduces_to_the_dimensionless_equation():
    """Eq. (27) of Kautz & Huggard in tau = 3 omega t, integrated by solve_ivp."""
    w = P.omega
    gamma = math.sqrt(P.g / P.r2) / (3 * w)
    eps = P.r1 / (9 * P.r2)

    def f(tau, y):
        a = P.alpha0 - P.alpha1 * np.cos(tau)
        b = 3 * P.alpha1 * np.sin(tau)
        return [y[1], -(gamma / P.q0) * y[1] - (eps - gamma**2 * a) * np.sin(y[0])
                - gamma**2 * b * np.cos(y[0])]

    sol = solve_ivp(f, (0, 2 * np.pi), [0.7, 0.2 / (3 * w)], method="DOP853", rtol=1e-12,
                    atol=1e-12)
    r = TiltAWhirl(1, TiltParams(n_cars=1), Schedule.run_only(), phi=[[0.7]], dphi=[[0.2]])
    r.advance(4000, P.hill_period / 4000, threads=1)
    assert abs(r.phi[0, 0] - sol.y[0, -1]) < 1e-8
    assert abs(r.dphi[0, 0] - 3 * w * sol.y[1, -1]) < 1e-8


@pytest.mark.parametrize("kw, msg", [
    (dict(rpm=-1.0), "rpm"), (dict(r2=0.0), "r2"), (dict(n_cars=0), "n_cars"),
    (dict(q0=float("nan")), "q0"),
])
def test_bad_params(kw, msg):
    with pytest.raises(ValueError, match=msg):
        TiltParams(**kw)


def test_bad_schedule_and_state():
    with pytest.raises(ValueError, match="overlaps"):
        Schedule.from_boundaries([0, 10, 5, 20, 30, 40])
    with pytest.raises(ValueError, match="run"):
        Schedule(run=0.0)
    with pytest.raises(ValueError, match="stop"):
        Schedule(stop=-1.0)
    with pytest.raises(ValueError, match="phi"):
        TiltAWhirl(2, phi=np.full((2, 7), np.nan))
    with pytest.raises(ValueError, match="shape"):
        TiltAWhirl(2, phi=np.zeros((3, 7)))
    with pytest.raises(ValueError, match="t0"):
        TiltAWhirl(2, t0=-1.0)
    r = TiltAWhirl(2)
    with pytest.raises(ValueError, match="h"):
        r.advance(1, -0.1)
    with pytest.raises(ValueError, match="nsteps"):
        r.advance(-1, 0.1)
