"""Integrators of the Engine against analytic solutions and conservation laws."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from slodpy import _validate as V
from slodpy.forces import Attractor, Drag, Force, Gravity, Turbulence, Wind
from slodpy.integrate import Engine

G = np.array([0.3, -0.2, -9.81])


class ConstantGeneral(Force):
    """A constant acceleration through the general (non-affine) path."""

    has_general = True

    def __init__(self, a, velocity_dependent=True):
        self.a = np.asarray(a, dtype=float)
        self.velocity_dependent = velocity_dependent

    def accumulate(self, pos, vel, mass, t, out):
        out += self.a


def run(engine, pos, vel, dt, steps, cache=True):
    pos = np.array(pos, dtype=float)
    vel = np.array(vel, dtype=float)
    mass = np.ones(len(pos))
    t = 0.0
    for _ in range(steps):
        engine.step(pos, vel, mass, t, dt, cache_key=1 if cache else None)
        t += dt
    return pos, vel


def start(n=4, d=3, seed=0):
    rng = np.random.default_rng(seed)
    return rng.normal(size=(n, d)), rng.normal(size=(n, d))


@pytest.mark.parametrize("force", [Gravity(G), ConstantGeneral(G), ConstantGeneral(G, False)],
                         ids=["affine", "general", "general-position-only"])
def test_projectile_exact_under_verlet(force):
    x0, v0 = start()
    dt, steps = 0.01, 250
    pos, vel = run(Engine([force], integrator="verlet", workers=1), x0, v0, dt, steps)
    t = dt * steps
    np.testing.assert_allclose(vel, v0 + G * t, rtol=0, atol=1e-12)
    np.testing.assert_allclose(pos, x0 + v0 * t + 0.5 * G * t * t, rtol=0, atol=1e-11)


def test_projectile_euler_is_only_first_order():
    x0, v0 = start()
    t = 2.5
    errs = []
    for dt in (0.01, 0.005):
        pos, _ = run(Engine([Gravity(G)], integrator="euler"), x0, v0, dt, round(t / dt))
        errs.append(np.abs(pos - (x0 + v0 * t + 0.5 * G * t * t)).max())
    # symplectic Euler: x error = |g| t dt / 2 exactly, halving with dt
    np.testing.assert_allclose(errs, [0.5 * 9.81 * t * 0.01, 0.5 * 9.81 * t * 0.005], rtol=1e-6)


def drag_reference(x0, v0, g, k, t):
    """x(t), v(t) for dv/dt = g - k v, with a series where k t is small (no cancellation)."""
    if k == 0:
        return x0 + v0 * t + 0.5 * g * t * t, v0 + g * t
    kt = k * t
    decay = np.exp(-kt)
    phi = -np.expm1(-kt) / k                      # (1 - e^{-kt}) / k
    if kt < 1e-2:
        psi = t * t * sum((-kt) ** j / np.prod(np.arange(1, j + 3)) for j in range(12))
    else:
        psi = (t - phi) / k
    return x0 + v0 * phi + g * psi, v0 * decay + g * phi


@pytest.mark.parametrize("k", [50.0, 3.0, 1e-5, 1e-10, 0.0])
def test_exact_integrator_linear_drag(k):
    x0, v0 = start()
    dt, steps = 1.0, 20           # k dt = 50 for the stiff case: explicit limit is dt < 2/k
    pos, vel = run(Engine([Gravity(G), Drag(k)], integrator="exact"), x0, v0, dt, steps)
    x_ref, v_ref = drag_reference(x0, v0, G, k, dt * steps)
    np.testing.assert_allclose(vel, v_ref, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(pos, x_ref, rtol=1e-12, atol=1e-10)


def test_stiff_drag_breaks_explicit_euler_but_not_exact():
    x0, v0 = start()
    dt, steps, k = 1.0, 20, 50.0
    _, vel = run(Engine([Gravity(G), Drag(k)], integrator="euler"), x0, v0, dt, steps)
    assert np.abs(vel).max() > 1e10   # the check below is meaningful: explicit Euler blows up
    _, vel = run(Engine([Gravity(G), Drag(k)], integrator="exact"), x0, v0, dt, steps)
    np.testing.assert_allclose(vel, np.broadcast_to(G / k, vel.shape), rtol=1e-12)


def test_wind_terminal_velocity_exact():
    w = np.array([4.0, -1.0, 0.5])
    x0, v0 = start()
    _, vel = run(Engine([Gravity(G), Wind(w, k=20.0)], integrator="exact"), x0, v0, 0.5, 40)
    np.testing.assert_allclose(vel, np.broadcast_to(w + G / 20.0, vel.shape), rtol=1e-12)


def harmonic_energy(pos, vel, omega2):
    return 0.5 * np.einsum("ij,ij->i", vel, vel) + 0.5 * omega2 * np.einsum("ij,ij->i", pos, pos)


def test_harmonic_energy_bounded_verlet_1e4_steps():
    omega2, dt, steps = 4.0, 0.05, 10_000  # omega dt = 0.1, ~160 periods
    engine = Engine([Attractor([0.0, 0.0, 0.0], omega2, falloff="linear")], integrator="verlet")
    pos, vel = start(n=6)
    mass = np.ones(6)
    e0 = harmonic_energy(pos, vel, omega2)
    rel = np.empty((steps, 6))
    t = 0.0
    for s in range(steps):
        engine.step(pos, vel, mass, t, dt, cache_key=7)
        t += dt
        rel[s] = harmonic_energy(pos, vel, omega2) / e0 - 1.0
    # Verlet conserves a shadow Hamiltonian: error O((omega dt)^2), no secular drift
    assert np.abs(rel).max() < 0.01
    drift = np.abs(rel[-1000:].mean(axis=0) - rel[:1000].mean(axis=0))
    assert drift.max() < 1e-4


@pytest.mark.parametrize("integrator,order", [("verlet", 2), ("euler", 1)])
def test_convergence_order_harmonic(integrator, order):
    omega = 2.0
    attractor = Attractor([0.0, 0.0], omega ** 2, falloff="linear")
    x0, v0 = start(n=3, d=2)
    t_end = 1.0
    x_ref = x0 * np.cos(omega * t_end) + v0 / omega * np.sin(omega * t_end)
    errs = []
    for dt in (0.01, 0.005):
        pos, _ = run(Engine([attractor], integrator=integrator), x0, v0, dt, round(t_end / dt))
        errs.append(np.abs(pos - x_ref).max())
    assert errs[0] / errs[1] == pytest.approx(2.0 ** order, rel=0.1)


def test_quadratic_drag_analytic_second_order():
    k, v0 = 0.8, 5.0
    t_end = 2.0
    v_ref = v0 / (1.0 + k * v0 * t_end)
    x_ref = np.log1p(k * v0 * t_end) / k
    errs = []
    for dt in (0.01, 0.005):
        pos, vel = run(Engine([Drag(k, quadratic=True)], integrator="verlet"),
                       [[0.0, 0.0, 0.0]], [[v0, 0.0, 0.0]], dt, round(t_end / dt))
        assert vel[0, 1:].tolist() == [0.0, 0.0]
        errs.append(max(abs(vel[0, 0] - v_ref), abs(pos[0, 0] - x_ref)))
    assert errs[1] < 1e-4
    assert errs[0] / errs[1] == pytest.approx(4.0, rel=0.15)


def test_time_dependent_gusts_against_ode_solver():
    wind = Wind([1.0, 0.0], k=1.5, gust_amplitude=2.0, gust_period=0.7, seed=3)
    t_end = 3.0

    def rhs(t, y):
        return np.concatenate([y[2:], 1.5 * (np.array([1.0, 0.0]) + wind.gust(t) - y[2:])])

    sol = solve_ivp(rhs, (0.0, t_end), [0.0, 0.0, 0.0, 0.0], rtol=1e-12, atol=1e-12,
                    method="DOP853")
    errs = []
    for dt in (0.01, 0.005):
        pos, vel = run(Engine([wind], integrator="verlet"), [[0.0, 0.0]], [[0.0, 0.0]], dt,
                       round(t_end / dt))
        errs.append(np.abs(np.concatenate([pos[0], vel[0]]) - sol.y[:, -1]).max())
    assert errs[1] < 1e-4
    assert errs[0] / errs[1] == pytest.approx(4.0, rel=0.2)


def test_cached_closing_acceleration_is_bit_identical():
    forces = [Attractor([0.1, 0.0, 0.2], 3.0, softening=0.5), Gravity(G)]
    x0, v0 = start(n=50)
    a = run(Engine(forces, integrator="verlet"), x0, v0, 0.01, 100, cache=True)
    b = run(Engine(forces, integrator="verlet"), x0, v0, 0.01, 100, cache=False)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])


@pytest.mark.parametrize("integrator", ["verlet", "euler", "exact"])
def test_thread_count_does_not_change_results(integrator):
    forces = [Gravity(G), Drag(0.3), Turbulence(2.0, 1.5, seed=4)]
    x0, v0 = start(n=70_000)
    assert V.threads_for(len(x0), 2) == 2  # above the threading grain: two threads run
    a = run(Engine(forces, integrator=integrator, workers=1), x0, v0, 0.01, 10)
    b = run(Engine(forces, integrator=integrator, workers=2), x0, v0, 0.01, 10)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])


@pytest.mark.parametrize("dt", [0.0, -0.1, np.nan, np.inf])
def test_step_rejects_bad_dt(dt):
    pos, vel = start()
    with pytest.raises(ValueError, match="dt"):
        Engine([Gravity(G)]).step(pos, vel, np.ones(4), 0.0, dt)


def test_unknown_integrator():
    with pytest.raises(ValueError, match="integrator"):
        Engine([], integrator="rk4")


@pytest.mark.parametrize("k", [0.5, 4.0])
def test_verlet_second_order_with_linear_drag(k):
    x0, v0 = start()
    t_end = 1.0
    x_ref, v_ref = drag_reference(x0, v0, G, k, t_end)
    errs = []
    for dt in (0.02, 0.01):
        pos, vel = run(Engine([Gravity(G), Drag(k)], integrator="verlet"), x0, v0, dt,
                       round(t_end / dt))
        errs.append(max(np.abs(pos - x_ref).max(), np.abs(vel - v_ref).max()))
    assert errs[0] / errs[1] == pytest.approx(4.0, rel=0.1)


def test_verlet_stiff_drag_stays_bounded():
    # the closing kick is implicit in the drag: no blow-up even at k dt = 50
    x0, v0 = start()
    _, vel = run(Engine([Gravity(G), Drag(50.0)], integrator="verlet"), x0, v0, 1.0, 200)
    assert np.abs(vel).max() < np.abs(v0).max() + 1.0


def _kernel_cases(d):
    """Each compiled integrator kernel beside the same arithmetic in NumPy (same order)."""
    from slodpy._core import _kernels as K

    c, k, dt = np.array([0.3, -0.2, -9.81])[-d:], 0.7, 1 / 60
    h = 0.5 * dt

    def verlet(p, v, e):
        w = v + h * (c - k * v)
        return p + dt * w, (w + h * c) * (1.0 / (1.0 + h * k))

    def euler(p, v, e, hh=dt):
        a = c - k * v
        if e is not None:
            a = a + e
        w = v + hh * a
        return p + dt * w, w

    def kick(p, v, e):
        a = c if e is None else c + e
        return p, (v + h * a) * (1.0 / (1.0 + h * k))

    ph = -np.expm1(-k * dt) / k
    ps = (dt - ph) / k
    decay = np.exp(-k * dt)

    def exact(p, v, e):
        b = c if e is None else c + e
        return p + v * ph + b * ps, v * decay + b * ph

    none = np.zeros((1, d))
    return {
        "verlet_affine": (lambda p, v, e, t: K.step_verlet_affine(p, v, c, k, dt, t), verlet),
        "euler": (lambda p, v, e, t: K.step_euler(p, v, c, k, none if e is None else e,
                                                  e is not None, dt, t), euler),
        "kick_drift": (lambda p, v, e, t: K.kick_drift(p, v, c, k, none if e is None else e,
                                                       e is not None, h, dt, t),
                       lambda p, v, e: euler(p, v, e, hh=h)),
        "kick": (lambda p, v, e, t: K.kick(v, c, k, none, False, h, t), kick),
        "exact": (lambda p, v, e, t: K.step_exact(p, v, c, k, none if e is None else e,
                                                  e is not None, dt, t), exact),
    }


@pytest.mark.parametrize("name, with_extra", [
    ("verlet_affine", False), ("euler", False), ("euler", True), ("kick_drift", False),
    ("kick_drift", True), ("kick", False), ("exact", False), ("exact", True)])
@pytest.mark.parametrize("d", [3, 2])  # the 3-D pointer loops, and the generic ones
def test_compiled_kernels_equal_numpy_and_each_other_on_one_or_two_threads(name, with_extra, d):
    """The compiled kernels do the NumPy arithmetic, bit for bit, on any thread count."""
    kernel, reference = _kernel_cases(d)[name]
    rng = np.random.default_rng(11)
    n = 70_000  # enough rows for two threads
    p0, v0 = rng.normal(size=(n, d)), rng.normal(size=(n, d))
    extra = rng.normal(size=(n, d)) if with_extra else None
    want_p, want_v = reference(p0, v0, extra)
    for threads in (1, 2):
        p, v = p0.copy(), v0.copy()
        kernel(p, v, extra, threads)
        np.testing.assert_array_equal(p, want_p)
        np.testing.assert_array_equal(v, want_v)
