"""Field forces against analytic fields, conservation laws and finite differences."""

import numpy as np
import pytest

from slodpy import _validate as V
from slodpy.forces import Attractor, Buoyancy, Drag, Force, Gravity, Turbulence, Vortex, Wind
from slodpy.integrate import Engine


def points(n, d=3, seed=0, spread=2.0):
    rng = np.random.default_rng(seed)
    return rng.uniform(-spread, spread, (n, d)), rng.normal(size=(n, d))


def field(force, pos, t=0.0):
    return force.acceleration(pos, np.zeros_like(pos), t=t)


def jacobian_fd(force, pos, h, t=0.0):
    """Central finite differences: J[i, a, b] = d a_a / d x_b, shape (n, d, d)."""
    n, d = pos.shape
    jac = np.empty((n, d, d))
    for b in range(d):
        step = np.zeros(d)
        step[b] = h
        jac[:, :, b] = (field(force, pos + step, t) - field(force, pos - step, t)) / (2 * h)
    return jac


# -- gravity and drag -----------------------------------------------------------

def test_gravity_scalar_and_vector():
    pos, vel = points(5)
    np.testing.assert_array_equal(Gravity(9.81).acceleration(pos, vel),
                                  np.tile([0.0, 0.0, -9.81], (5, 1)))
    np.testing.assert_array_equal(Gravity(3.0).acceleration(pos[:, :2], vel[:, :2]),
                                  np.tile([0.0, -3.0], (5, 1)))
    with pytest.raises(ValueError, match="Gravity"):
        Gravity((0.0, -1.0)).acceleration(pos, vel)


def test_drag_linear_and_quadratic():
    pos, vel = points(7)
    u = np.array([1.0, -2.0, 0.5])
    np.testing.assert_allclose(Drag(0.7, air_velocity=u).acceleration(pos, vel), -0.7 * (vel - u))
    rel = vel - u
    speed = np.linalg.norm(rel, axis=1)[:, None]
    np.testing.assert_allclose(Drag(0.7, quadratic=True, air_velocity=u).acceleration(pos, vel),
                               -0.7 * speed * rel)


# -- wind -------------------------------------------------------------------------

def test_wind_steady_is_drag_towards_the_wind():
    w = np.array([3.0, 0.0, -1.0])
    pos, vel = points(6)
    wind = Wind(w, k=2.0)
    assert not wind.has_general
    np.testing.assert_allclose(wind.acceleration(pos, vel), 2.0 * (w - vel))


def test_wind_gusts_statistics_and_smoothness():
    wind = Wind([1.0, 0.0, 0.0], k=1.0, gust_amplitude=1.5, gust_period=0.8, seed=5)
    t = np.linspace(0.0, 800.0, 200_001)         # ~1000 gust periods
    g = np.array([wind.gust(s) for s in t[::20]])
    rms = np.sqrt(np.mean(np.sum(g * g, axis=1)))
    assert rms == pytest.approx(1.5, rel=0.05)
    assert np.abs(g.mean(axis=0)).max() < 0.05
    # smooth in time: the increment over 1 ms is tiny compared to the amplitude
    assert np.abs(wind.gust(10.001) - wind.gust(10.0)).max() < 0.05
    # the gust acts as drag towards w + g(t): a = k (w + g - v)
    pos, vel = points(4)
    np.testing.assert_allclose(wind.acceleration(pos, vel, t=3.3),
                               [1.0, 0.0, 0.0] + wind.gust(3.3) - vel, atol=1e-12)


def test_wind_gusts_deterministic_from_seed():
    a = Wind([0.0, 0.0], gust_amplitude=1.0, seed=11)
    b = Wind([0.0, 0.0], gust_amplitude=1.0, seed=11)
    c = Wind([0.0, 0.0], gust_amplitude=1.0, seed=12)
    assert np.array_equal(a.gust(1.7), b.gust(1.7))
    assert not np.allclose(a.gust(1.7), c.gust(1.7))


# -- turbulence ------------------------------------------------------------------

@pytest.mark.parametrize("d", [2, 3])
def test_curl_noise_is_divergence_free(d):
    turb = Turbulence(2.0, scale=1.5, octaves=3, seed=7)
    pos, _ = points(300, d, seed=1)
    h = 1e-5
    jac = jacobian_fd(turb, pos, h, t=0.4)
    div = np.trace(jac, axis1=1, axis2=2)
    gradient_scale = np.sqrt(np.mean(jac ** 2))   # typical |d a_i / d x_j|
    assert gradient_scale > 1.0                   # the field does vary at this scale
    # FD truncation ~ h^2 k^3 a and rounding ~ eps a / h: |div| / |grad a| ~ 4e-9 measured,
    # where a field with a divergence would give a ratio of order 1
    assert np.abs(div).max() < 1e-7 * gradient_scale


@pytest.mark.parametrize("d", [2, 3])
def test_curl_noise_is_the_curl_of_its_potential(d):
    turb = Turbulence(1.0, scale=2.0, octaves=2, seed=3, time_scale=0.5)
    pos, _ = points(200, d, seed=2)
    t, h = 0.7, 1e-5

    def dpsi(b):
        step = np.zeros(d)
        step[b] = h
        return (turb.potential(pos + step, t) - turb.potential(pos - step, t)) / (2 * h)

    if d == 2:
        curl = np.stack([dpsi(1), -dpsi(0)], axis=1)
    else:
        dx, dy, dz = dpsi(0), dpsi(1), dpsi(2)
        curl = np.stack([dy[:, 2] - dz[:, 1], dz[:, 0] - dx[:, 2], dx[:, 1] - dy[:, 0]], axis=1)
    np.testing.assert_allclose(field(turb, pos, t), curl, atol=1e-6)


@pytest.mark.parametrize("d", [2, 3])
def test_curl_noise_rms_amplitude(d):
    turb = Turbulence(3.0, scale=1.0, octaves=3, seed=9, time_scale=None)
    pos, _ = points(40_000, d, seed=4, spread=40.0)
    acc = field(turb, pos)
    rms = np.sqrt(np.mean(np.sum(acc * acc, axis=1)))
    assert rms == pytest.approx(3.0, rel=0.1)


def test_curl_noise_kernel_matches_direct_sum():
    turb = Turbulence(1.3, scale=0.7, octaves=4, modes=5, seed=2)
    pos, _ = points(500, 3, seed=6, spread=10.0)
    wavevec, pot = turb._modes(3)[2], turb._modes(3)[3]
    theta = turb._modes(3)[4] + turb._modes(3)[5] * 2.5
    # direct sum of the curl of psi = sum A sin(k.x + theta): (k x A) cos(k.x + theta)
    ref = np.cos(pos @ wavevec.T + theta) @ np.cross(wavevec, pot)
    np.testing.assert_allclose(field(turb, pos, 2.5), ref, atol=1e-9)


@pytest.mark.parametrize("d", [2, 3])
@pytest.mark.parametrize("n", [1, 7, 8, 9, 64, 65, 1003])
def test_curl_noise_kernel_levels_agree_bit_for_bit_with_a_body_at_a_time(d, n):
    # the point kernel takes eight bodies a vector (lanes past the end repeat a row and
    # are not stored); portable and AVX2 builds, one and two threads: the same bits,
    # which are those of the scalar sum of one body in mode order (written out here)
    from slodpy._core import _fields

    turb = Turbulence(1.3, scale=0.7, octaves=3, modes=6, seed=2)
    wt, ct, *_ = table = turb._modes(d)
    theta = turb._phase(table, 0.8)
    pos, _ = points(n, d, seed=11, spread=6.0)
    base = np.arange(n * d, dtype=float).reshape(n, d) * 0.01  # out is added to
    ref = base.copy()
    for i in range(n):
        acc = [0.0] * d
        for q in range(theta.size):
            arg = 0.0
            for j in range(d):
                arg = (wt[j, q] * pos[i, j]) if j == 0 else arg + wt[j, q] * pos[i, j]
            c = float(_fields.cos_poly(np.array([arg + theta[q]]))[0])
            for j in range(d):
                acc[j] = acc[j] + ct[j, q] * c
        ref[i] += acc
    np.testing.assert_allclose(ref - base, np.cos(pos @ wt + theta) @ ct.T, atol=1e-10)
    before = _fields.simd_level()
    try:
        for level in range(_fields.simd_best() + 1):
            assert _fields.set_simd_level(level) == level
            for threads in (1, 2):
                out = base.copy()
                _fields.add_cos_modes(pos, wt, ct, theta, out, threads)
                np.testing.assert_array_equal(out, ref)
    finally:
        _fields.set_simd_level(before)
    assert _fields.set_simd_level(-3) == 0 and _fields.set_simd_level(99) == _fields.simd_best()
    _fields.set_simd_level(before)


@pytest.mark.parametrize("d", [2, 3])
def test_turbulence_finest_wavelength_is_the_last_octaves(d):
    turb = Turbulence(1.0, scale=1.5, octaves=3, modes=40, seed=5, lacunarity=2.5)
    assert turb.finest_wavelength == pytest.approx(1.5 / 2.5 ** 2, rel=1e-15)
    wavelength = 2 * np.pi / np.linalg.norm(turb._modes(d)[2], axis=1)
    last = wavelength[-40:]  # the modes of the last octave
    # every mode within the documented factor 1.25 of its octave's wavelength
    assert last.min() >= turb.finest_wavelength / 1.25 * (1 - 1e-12)
    assert last.max() <= turb.finest_wavelength * 1.25 * (1 + 1e-12)
    assert wavelength.min() == last.min()  # no eddy is smaller
    assert Turbulence(1.0, scale=2.0, octaves=1).finest_wavelength == 2.0


def test_curl_noise_deterministic_threads_and_time():
    pos, _ = points(20_000, 3, seed=8)
    assert V.threads_for(len(pos), 2, 8192) == 2  # above the kernel's grain: two threads run
    a = field(Turbulence(1.0, 1.0, seed=4, workers=1), pos, 1.0)
    b = field(Turbulence(1.0, 1.0, seed=4, workers=2), pos, 1.0)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, field(Turbulence(1.0, 1.0, seed=5), pos, 1.0))
    assert not np.allclose(a, field(Turbulence(1.0, 1.0, seed=4), pos, 1.2))
    frozen = Turbulence(1.0, 1.0, seed=4, time_scale=None)
    np.testing.assert_array_equal(field(frozen, pos, 0.0), field(frozen, pos, 9.0))


# -- vortex ----------------------------------------------------------------------

def test_vortex_profile_and_direction():
    rc, strength = 0.5, 2.0
    vortex = Vortex([0.0, 0.0, 1.0], strength, core_radius=rc)
    r = np.array([1e-9, 0.1, 0.5, 0.56, 2.0, 50.0])
    pos = np.stack([r, np.zeros_like(r), np.full_like(r, 7.0)], axis=1)   # height is irrelevant
    acc = field(vortex, pos)
    # counter-clockwise about +z: at +x the swirl points to +y, no radial or axial part
    assert np.all(acc[:, 0] == 0) and np.all(acc[:, 2] == 0)
    expected = strength * rc / r * -np.expm1(-r * r / rc / rc)
    np.testing.assert_allclose(acc[:, 1], expected, rtol=1e-9)
    assert acc[0, 1] == pytest.approx(strength * 1e-9 / rc)        # finite, linear near axis
    assert acc[-1, 1] == pytest.approx(strength * rc / 50.0)       # irrotational far field
    on_axis = field(vortex, np.array([[0.0, 0.0, 3.0]]))
    np.testing.assert_array_equal(on_axis, 0.0)


def test_vortex_tilted_axis_is_a_rotated_vortex():
    # rotate a z-axis vortex by R: a_tilted(R x) = R a_z(x)
    rng = np.random.default_rng(3)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    rot = q * np.sign(np.linalg.det(q))
    c = np.array([0.2, -0.1, 0.3])
    pos, _ = points(50)
    base = Vortex([0.0, 0.0, 0.0], 1.5, core_radius=0.8)
    tilted = Vortex(rot @ c, 1.5, core_radius=0.8, axis=rot[:, 2])
    np.testing.assert_allclose(field(tilted, (pos @ rot.T) + rot @ c),
                               field(base, pos) @ rot.T, atol=1e-12)


@pytest.mark.parametrize("d", [2, 3])
def test_vortex_divergence_free(d):
    vortex = Vortex(np.zeros(d), 3.0, core_radius=0.7)
    pos, _ = points(200, d)
    div = np.trace(jacobian_fd(vortex, pos, 1e-5), axis1=1, axis2=2)
    assert np.abs(div).max() < 1e-6


def test_vortex_2d_sense():
    acc = field(Vortex([0.0, 0.0], 1.0), np.array([[1.0, 0.0], [0.0, 2.0]]))
    assert acc[0, 1] > 0 and acc[0, 0] == 0
    assert acc[1, 0] < 0 and acc[1, 1] == 0


# -- attractor -------------------------------------------------------------------

def test_attractor_circular_orbit():
    gm, r = 2.0, 1.5
    v = np.sqrt(gm / r)
    period = 2 * np.pi * r / v
    engine = Engine([Attractor([0.0, 0.0, 0.0], gm)], integrator="verlet")
    pos, vel = np.array([[r, 0.0, 0.0]]), np.array([[0.0, v, 0.0]])
    steps = 4000
    dt = period / steps
    radii = []
    for s in range(steps):
        engine.step(pos, vel, np.ones(1), s * dt, dt, cache_key=0)
        radii.append(np.linalg.norm(pos[0]))
    assert np.ptp(radii) < 1e-5 * r
    np.testing.assert_allclose(pos[0], [r, 0.0, 0.0], atol=1e-3 * r)


def test_attractor_is_minus_gradient_of_its_potential():
    for falloff in ("inverse-square", "linear"):
        att = Attractor([0.3, -0.2, 0.1], 1.7, softening=0.4, falloff=falloff)
        pos, _ = points(100)
        h = 1e-6
        grad = np.stack([(att.potential(pos + h * e) - att.potential(pos - h * e)) / (2 * h)
                         for e in np.eye(3)], axis=1)
        np.testing.assert_allclose(field(att, pos), -grad, atol=1e-7)


def test_attractor_far_field_repeller_and_center():
    att = Attractor([0.0, 0.0], 4.0, softening=0.01)
    acc = field(att, np.array([[100.0, 0.0]]))
    assert acc[0, 0] == pytest.approx(-4.0 / 100.0 ** 2, rel=1e-6)
    rep = Attractor([0.0, 0.0], -4.0, softening=0.01)
    assert field(rep, np.array([[100.0, 0.0]]))[0, 0] == pytest.approx(4.0 / 100.0 ** 2, rel=1e-6)
    at_center = field(Attractor([1.0, 1.0], 4.0), np.array([[1.0, 1.0]]))
    np.testing.assert_array_equal(at_center, 0.0)                 # no NaN at r = 0
    spring = Attractor([1.0, 0.0], 9.0, falloff="linear")
    np.testing.assert_allclose(field(spring, np.array([[3.0, 1.0]])), [[-18.0, -9.0]])


# -- buoyancy --------------------------------------------------------------------

def test_buoyancy_profile():
    b = Buoyancy(2.0, scale_height=3.0, base=1.0)
    z = np.array([-5.0, 1.0, 4.0, 10.0])
    pos = np.stack([np.zeros(4), np.ones(4), z], axis=1)
    acc = field(b, pos)
    np.testing.assert_allclose(acc[:, 2], 2.0 * np.exp(-np.maximum(z - 1.0, 0.0) / 3.0))
    np.testing.assert_array_equal(acc[:, :2], 0.0)
    uniform = Buoyancy(2.0)
    assert not uniform.has_general
    np.testing.assert_array_equal(field(uniform, pos[:, 1:]), np.tile([0.0, 2.0], (4, 1)))


@pytest.mark.parametrize("d", [2, 3])
def test_gusts_and_buoyancy_add_the_same_bits_as_the_broadcast_expressions(d, rng):
    """The in-place forms (columns for the gusts, one temporary for the buoyancy) against
    the plain NumPy expressions they replaced, bit for bit, onto a nonzero ``out``."""
    n = 1001
    pos = rng.normal(0.0, 3.0, (n, d))
    w = Wind(np.arange(1.0, d + 1.0), k=0.4, gust_amplitude=0.5, gust_period=3.0, seed=4)
    b = Buoyancy(1.7, scale_height=4.0, base=0.3)
    for t in (0.0, 1.234, 77.0):
        base = rng.normal(size=(n, d))
        got, want = base.copy(), base.copy()
        w.accumulate(pos, None, None, t, got)
        want += w.k * w.gust(t)
        np.testing.assert_array_equal(got, want)
        b.accumulate(pos, None, None, t, got)
        want[:, -1] += b.strength * np.exp(-np.maximum(pos[:, -1] - b.base, 0.0)
                                           / b.scale_height)
        np.testing.assert_array_equal(got, want)


# -- cluster centres of mass -----------------------------------------------------

FORCES = [
    Gravity(9.81), Drag(0.4), Wind([1.0, 0.0, 0.5], 0.8, gust_amplitude=1.0, seed=1),
    Turbulence(1.0, 2.0, seed=1), Vortex([0.0, 0.0, 0.0], 1.0), Buoyancy(1.0, 2.0),
    Attractor([0.0, 0.0, 0.0], 1.0, softening=0.5),
    Attractor([0.0, 0.0, 0.0], 2.0, falloff="linear"),
]


@pytest.mark.parametrize("force", FORCES, ids=lambda f: type(f).__name__)
def test_field_forces_are_mass_independent(force):
    pos, vel = points(20)
    a1 = force.acceleration(pos, vel, mass=np.ones(20), t=0.3)
    a2 = force.acceleration(pos, vel, mass=np.linspace(0.1, 50.0, 20), t=0.3)
    np.testing.assert_array_equal(a1, a2)


@pytest.mark.parametrize("force", FORCES, ids=lambda f: type(f).__name__)
def test_force_on_cluster_com_matches_members(force):
    """A small cluster's CoM body feels the mass-weighted mean of its members' forces.

    Exact for forces affine in (x, v); to second order in the cluster size otherwise.
    """
    rng = np.random.default_rng(0)
    centre, size = np.array([0.7, -0.4, 1.1]), 1e-3
    pos = centre + size * rng.normal(size=(30, 3))
    vel = rng.normal(size=(30, 3))
    mass = rng.uniform(0.5, 2.0, 30)
    members = force.acceleration(pos, vel, mass, t=0.2)
    com = force.acceleration((mass @ pos / mass.sum())[None], (mass @ vel / mass.sum())[None],
                             [mass.sum()], t=0.2)[0]
    affine_in_x_and_v = isinstance(force, Gravity | Drag | Wind) or (
        isinstance(force, Attractor) and force.falloff == "linear")
    # curvature of the field over the cluster: |a''| size^2 (|a''| < 1e3 for these fields)
    atol = 1e-12 if affine_in_x_and_v else 1e3 * size * size
    np.testing.assert_allclose(com, mass @ members / mass.sum(), rtol=0, atol=atol)


# -- bad input -------------------------------------------------------------------

@pytest.mark.parametrize("make,name", [
    (lambda: Gravity(np.nan), "g"),
    (lambda: Drag(-1.0), "k"),
    (lambda: Wind([np.inf, 0.0]), "velocity"),
    (lambda: Wind([1.0, 0.0], k=-1.0), "k"),
    (lambda: Wind([1.0, 0.0], gust_amplitude=-1.0), "gust_amplitude"),
    (lambda: Wind([1.0, 0.0], gust_period=0.0), "gust_period"),
    (lambda: Turbulence(-1.0, 1.0), "amplitude"),
    (lambda: Turbulence(1.0, 0.0), "scale"),
    (lambda: Turbulence(1.0, np.nan), "scale"),
    (lambda: Turbulence(1.0, 1.0, octaves=0), "octaves"),
    (lambda: Turbulence(1.0, 1.0, lacunarity=1.0), "lacunarity"),
    (lambda: Turbulence(1.0, 1.0, time_scale=-2.0), "time_scale"),
    (lambda: Vortex([0.0, 0.0, 0.0], 1.0, core_radius=0.0), "core_radius"),
    (lambda: Vortex([0.0, 0.0, 0.0], 1.0, axis=[0.0, 0.0, 0.0]), "axis"),
    (lambda: Vortex([0.0, 0.0], 1.0, axis=[0.0, 0.0, 1.0]), "axis"),
    (lambda: Vortex([0.0, np.nan, 0.0], 1.0), "center"),
    (lambda: Attractor([0.0, 0.0], np.inf), "strength"),
    (lambda: Attractor([0.0, 0.0], 1.0, softening=-1.0), "softening"),
    (lambda: Attractor([0.0, 0.0], 1.0, falloff="cubic"), "falloff"),
    (lambda: Buoyancy(1.0, scale_height=0.0), "scale_height"),
])
def test_invalid_parameters(make, name):
    with pytest.raises((ValueError, TypeError), match=name):
        make()


def test_acceleration_rejects_bad_arrays():
    force = Attractor([0.0, 0.0, 0.0], 1.0)
    pos, vel = points(4)
    bad = pos.copy()
    bad[1, 2] = np.nan
    with pytest.raises(ValueError, match="pos"):
        force.acceleration(bad, vel)
    with pytest.raises(ValueError, match="vel"):
        force.acceleration(pos, vel[:3])
    with pytest.raises(ValueError, match="mass"):
        force.acceleration(pos, vel, mass=[1.0, 0.0, 1.0, 1.0])
    with pytest.raises(ValueError, match="t"):
        force.acceleration(pos, vel, t=np.nan)
    with pytest.raises(ValueError, match="Attractor"):
        force.acceleration(pos[:, :2], vel[:, :2])


def test_base_force_contributes_nothing():
    pos, vel = points(3)
    np.testing.assert_array_equal(Force().acceleration(pos, vel), 0.0)
