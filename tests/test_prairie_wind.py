"""Wind primitives: known answers (circulation, front speed and decay, travel) and as forces."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from slodpy.integrate import Engine
from slodpy.prairie.wind import (
    Blast,
    Breeze,
    Calm,
    Gust,
    Whirlwind,
    WindField,
    WindSum,
    make_wind,
)


def _circle(center, radius, m=4000):
    a = np.linspace(0.0, 2 * np.pi, m, endpoint=False)
    pts = np.zeros((m, 3))
    pts[:, 0] = center[0] + radius * np.cos(a)
    pts[:, 1] = center[1] + radius * np.sin(a)
    tangent = np.stack([-np.sin(a), np.cos(a), np.zeros(m)], axis=1)
    return pts, tangent, 2 * np.pi * radius / m


@pytest.mark.parametrize("ratio", [0.3, 1.0, 2.5, 8.0])
def test_whirlwind_circulation_is_lamb_oseen(ratio):
    ww = Whirlwind((1.0, -2.0), 37.0, core_radius=1.5, velocity=(2.0, 1.0))
    t = 1.7
    pts, tangent, dl = _circle(ww.axis(t), ratio * 1.5)
    w = ww.velocity(pts, t)
    circ = float(np.sum(np.einsum("ij,ij->i", w, tangent)) * dl)
    assert circ == pytest.approx(37.0 * (1 - math.exp(-ratio**2)), rel=1e-9)
    # purely azimuthal: no radial part, no vertical part
    radial = np.einsum("ij,ij->i", w, pts - [*ww.axis(t), 0.0])
    assert np.abs(radial).max() < 1e-9 * np.abs(w).max()
    assert np.all(w[:, 2] == 0)


def test_whirlwind_carry_adds_the_travel_and_is_finite_on_axis():
    ww = Whirlwind((0.0, 0.0), 10.0, core_radius=1.0, velocity=(3.0, 0.0), carry=True)
    w = ww.velocity([[3.0, 0.0, 0.0]], 1.0)          # on the axis at t = 1
    np.testing.assert_allclose(w, [[3.0, 0.0, 0.0]], atol=1e-12)
    # peak swirl at r = 1.121 rc is 0.638 * circulation / (2 pi rc)
    still = Whirlwind((0.0, 0.0), 10.0, core_radius=1.0)
    r = np.linspace(0.01, 5, 20001)
    speed = np.linalg.norm(still.velocity(np.column_stack([r, 0 * r, 0 * r]), 0.0), axis=1)
    assert r[np.argmax(speed)] == pytest.approx(1.1209, abs=1e-3)
    assert speed.max() == pytest.approx(0.6382 * 10.0 / (2 * np.pi), rel=1e-3)


def _ray(r, angle=0.7):
    return np.column_stack([2.0 + r * np.cos(angle), -1.0 + r * np.sin(angle), np.zeros_like(r)])


def test_blast_front_speed_and_decay():
    b = Blast((2.0, -1.0), 9.0, front_speed=6.0, width=0.8, decay_time=1.3, start=0.5)
    r = np.linspace(0.0, 40.0, 400001)
    peaks = []
    for t in (1.0, 2.0, 3.5):
        w = b.velocity(_ray(r), t)
        speed = np.linalg.norm(w, axis=1)
        k = int(np.argmax(speed))
        peaks.append((r[k], speed[k]))
        # the air moves outwards along the ray
        assert np.all(w[1:, :2] @ [math.cos(0.7), math.sin(0.7)] >= 0)
    (r1, s1), (r2, s2), (r3, s3) = peaks
    assert (r2 - r1) / 1.0 == pytest.approx(6.0, abs=1e-3)
    assert (r3 - r2) / 1.5 == pytest.approx(6.0, abs=1e-3)
    assert r1 == pytest.approx(b.front_radius(1.0), abs=1e-3)
    assert s2 / s1 == pytest.approx(math.exp(-1.0 / 1.3), rel=1e-6)
    assert s3 == pytest.approx(b.peak_speed(3.5), rel=1e-6)
    # nothing before the blast, nothing at its centre
    assert not np.any(b.velocity(_ray(r[::1000]), 0.49))
    assert not np.any(b.velocity([[2.0, -1.0, 0.0]], 2.0))


@pytest.mark.parametrize("profile", ["gaussian", "cosine"])
def test_gust_travels_at_its_front_speed(profile):
    g = Gust((3.0, 4.0), 5.0, front_speed=4.0, width=2.0, origin=(-10.0, 0.0), start=1.0,
             profile=profile)
    s = np.linspace(-30.0, 60.0, 90001)
    d = np.array([0.6, 0.8])
    pts = np.column_stack([-10.0 + s * d[0], s * d[1], np.zeros_like(s)])
    for t in (1.0, 3.0, 6.5):
        w = g.velocity(pts, t)
        k = int(np.argmax(np.linalg.norm(w, axis=1)))
        np.testing.assert_allclose(pts[k, :2], g.peak(t), atol=2e-3)
        assert np.linalg.norm(w[k]) == pytest.approx(5.0, rel=1e-6)
        np.testing.assert_allclose(w[k, :2] / np.linalg.norm(w[k]), d, atol=1e-12)
    if profile == "cosine":
        w = g.velocity(pts, 3.0)
        far = np.abs(s - 4.0 * 2.0) >= 2.0
        assert not np.any(w[far])


def test_breeze_mean_and_range():
    b = Breeze((0.0, 2.0), 3.0, variation=0.4, wavelength=10.0)
    y = np.linspace(0.0, 10.0, 10000, endpoint=False)
    pts = np.column_stack([np.zeros_like(y), y, np.zeros_like(y)])
    w = b.velocity(pts, 0.8)
    assert np.all(w[:, 0] == 0)
    assert w[:, 1].mean() == pytest.approx(3.0, rel=1e-9)
    assert w[:, 1].max() == pytest.approx(3.0 * 1.4, rel=1e-6)
    assert w[:, 1].min() == pytest.approx(3.0 * 0.6, rel=1e-6)
    # the slow wave travels downwind at the mean speed
    np.testing.assert_allclose(b.velocity(pts + [0.0, 3.0 * 0.5, 0.0], 1.3), w, atol=1e-12)


@settings(max_examples=30, deadline=None)
@given(st.lists(st.floats(-20, 20), min_size=6, max_size=6), st.floats(0, 5))
def test_sum_is_the_sum_of_the_fields(xy, t):
    pts = np.array(xy).reshape(3, 2)
    pts = np.column_stack([pts, np.zeros(3)])
    a = Breeze((1.0, 0.5), 2.0)
    b = Whirlwind((1.0, 1.0), 20.0, velocity=(1.0, 0.0))
    c = Blast((0.0, 0.0), 5.0)
    total = a + b + c
    assert isinstance(total, WindSum) and len(total.terms) == 3
    np.testing.assert_allclose(total.velocity(pts, t),
                               a.velocity(pts, t) + b.velocity(pts, t) + c.velocity(pts, t),
                               rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal((Calm() + a).velocity(pts, t), a.velocity(pts, t))


def test_a_breeze_drags_particles_to_its_speed():
    k = 2.0
    wind = Breeze((1.0, 0.0), 3.0, variation=0.0, drag=k)
    eng = Engine([wind], integrator="exact")
    pos = np.zeros((5, 3))
    pos[:, 1] = np.arange(5.0)
    vel = np.zeros((5, 3))
    mass = np.ones(5)
    t, dt = 0.0, 0.01
    for _ in range(100):
        eng.step(pos, vel, mass, t, dt)
        t += dt
    # dv/dt = k (w - v): v(t) = w (1 - exp(-k t)), x(t) = w (t - (1 - exp(-k t)) / k)
    np.testing.assert_allclose(vel[:, 0], 3.0 * (1 - math.exp(-k * t)), rtol=1e-9)
    np.testing.assert_allclose(pos[:, 0], 3.0 * (t - (1 - math.exp(-k * t)) / k), rtol=1e-9)
    assert np.all(vel[:, 1:] == 0)


def test_a_whirlwind_spins_particles_up_and_forces_add():
    ww = Whirlwind((0.0, 0.0), 30.0, core_radius=1.0, drag=5.0)
    rng = np.random.default_rng(1)
    pos = np.column_stack([rng.uniform(-3, 3, (200, 2)), np.zeros(200)])
    vel = np.zeros_like(pos)
    acc = ww.acceleration(pos, vel)
    np.testing.assert_allclose(acc, 5.0 * ww.velocity(pos, 0.0), rtol=1e-12)
    eng = Engine([ww], integrator="verlet")
    for i in range(50):
        eng.step(pos, vel, np.ones(200), i * 0.01, 0.01)
    lz = pos[:, 0] * vel[:, 1] - pos[:, 1] * vel[:, 0]
    assert np.all(lz > 0)                      # counter-clockwise, as the circulation
    # the drag of a sum is counted once
    two = ww + Calm()
    assert two.affine(3)[1] == 5.0


def test_bad_input_is_refused():
    with pytest.raises(ValueError, match="speed"):
        Breeze((1, 0), float("nan"))
    with pytest.raises(ValueError, match="direction"):
        Gust((0.0, 0.0, 1.0), 3.0)
    with pytest.raises(ValueError, match="core_radius"):
        Whirlwind((0, 0), 1.0, core_radius=0.0)
    with pytest.raises(ValueError, match="front_speed"):
        Blast((0, 0), 1.0, front_speed=-1.0)
    with pytest.raises(ValueError, match="pos"):
        Breeze().velocity([[0.0, float("nan"), 0.0]], 0.0)
    with pytest.raises(ValueError, match="3-D"):
        Breeze().acceleration(np.zeros((2, 2)), np.zeros((2, 2)))
    with pytest.raises(ValueError, match="wind must be one of"):
        make_wind("tornado")
    with pytest.raises(TypeError):
        WindSum([Breeze(), 3.0])
    for name in ("breeze", "gust", "whirlwind", "blast"):
        assert isinstance(make_wind(name), WindField)
