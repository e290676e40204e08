"""SLOD motion modes (rigid, drift, affine): exactness, conservation, analytic solutions,
spreading clusters, and the force Jacobians they use."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import slodpy
from slodpy.slod import SLODParams
from slodpy.slod.layer import _drag_coefficients

MODES = ("rigid", "drift", "affine")


def _cloud(rng, n=3000, spread=1.0, vspread=0.5):
    pos = rng.normal(scale=spread, size=(n, 3))
    vel = rng.normal(scale=vspread, size=(n, 3))
    mass = rng.uniform(0.5, 1.5, n)
    return slodpy.ParticleSet(pos, vel, mass)


def _sorted_state(sim):
    p = sim.particles
    o = np.argsort(p.ids)
    return p.pos[o], p.vel[o]


# -- parameters ------------------------------------------------------------------------
def test_motion_is_validated_and_documented_defaults():
    with pytest.raises(ValueError, match="motion"):
        SLODParams(4, 0.5, motion="wobbly")
    with pytest.raises(ValueError, match="motion"):
        SLODParams(4, 0.5, motion=None)
    with pytest.raises(ValueError, match="merge_fraction"):
        SLODParams(4, 0.5, merge_fraction=0.0)
    with pytest.raises(ValueError, match="merge_fraction"):
        SLODParams(4, 0.5, merge_fraction=1.5)
    with pytest.raises(ValueError, match="hold_steps"):
        SLODParams(4, 0.5, hold_steps=-1)
    assert SLODParams(4, 0.5).motion == "affine"  # the most accurate mode is the default
    rigid = SLODParams(4, 0.5, motion="rigid")
    assert rigid.merge_breadth == 0.5 and rigid.hold == 0
    drift = SLODParams(4, 0.5, motion="drift", merge_fraction=0.7, hold_steps=8)
    assert drift.merge_breadth == pytest.approx(0.35) and drift.hold == 8
    assert SLODParams(4, 0.5, motion="affine").hold == 0


@pytest.mark.parametrize("k, dt", [(0.0, 0.1), (1e-9, 0.1), (0.7, 1 / 30), (50.0, 0.1),
                                   (1e4, 1.0)])
def test_drag_coefficients_match_closed_form(k, dt):
    e, f1, f2 = _drag_coefficients(k, dt)
    if k == 0:
        assert (e, f1, f2) == (1.0, dt, 0.5 * dt * dt)
        return
    # the relative motion u' = -k u + g, r' = u with constant g, integrated exactly
    def rhs(_, y):
        return [y[1], -k * y[1] + 1.0]
    sol = solve_ivp(rhs, (0, dt), [0.0, 1.0], method="DOP853", rtol=1e-12, atol=1e-14)
    r, u = sol.y[:, -1]
    # r = f1 * u0 + f2 * g, u = e * u0 + f1 * g with u0 = 1, g = 1
    assert u == pytest.approx(e + f1, rel=1e-9, abs=1e-12)
    assert r == pytest.approx(f1 + f2, rel=1e-9, abs=1e-12)


# -- exactness and conservation ---------------------------------------------------------
@pytest.mark.parametrize("motion", MODES)
def test_size_one_is_full_detail_bit_for_bit_in_every_mode(motion):
    def build(slod):
        sim = slodpy.scenes.build("smoke", n=3000, seed=3, prefill=True)
        if slod:
            sim.slod = SLODParams(1, 0.5, motion=motion)
        return sim
    full, slod = build(False), build(True)
    for _ in range(40):
        full.step()
        slod.step()
    assert np.array_equal(full.particles.ids, slod.particles.ids)
    assert np.array_equal(full.particles.pos, slod.particles.pos)
    assert np.array_equal(full.particles.vel, slod.particles.vel)


@pytest.mark.parametrize("motion", ("drift", "affine"))
def test_mass_and_momentum_are_the_engines(rng, motion):
    """Members' momentum sums to the clusters' (which the engine stepped), to 1e-12."""
    p = _cloud(rng)
    forces = [slodpy.Turbulence(3.0, 2.0, seed=1), slodpy.Drag(0.5),
              slodpy.Attractor((0, 0, 0), 2.0, falloff="linear")]
    sim = slodpy.Simulation(p, forces=forces, dt=0.02,
                            slod=SLODParams(64, 1.0, velocity_ratio=0.1, relative_angle=90,
                                            motion=motion))
    m0 = p.mass.sum()
    for _ in range(30):
        sim.step()
        idx = sim.clusters
        mom = (p.mass[:, None] * p.vel).sum(axis=0)
        com_mom = (idx.mass[:, None] * idx.com_vel).sum(axis=0)
        scale = (p.mass[:, None] * np.abs(p.vel)).sum()
        assert np.all(np.abs(mom - com_mom) <= 1e-12 * scale)
        assert p.mass.sum() == pytest.approx(m0, rel=1e-15)
    idx.check(p.pos, p.vel, p.mass)
    assert idx.n_clusters < p.n / 2  # clustered, so the test says something


def test_drift_without_forces_is_exactly_ballistic(rng):
    p = _cloud(rng, n=2000)
    x0, v0 = p.pos.copy(), p.vel.copy()
    ids = p.ids.copy()
    sim = slodpy.Simulation(p, dt=0.05, slod=SLODParams(128, 2.0, velocity_ratio=0.01,
                                                        relative_angle=180, motion="drift"))
    for _ in range(40):
        sim.step()
    o = np.argsort(p.ids)
    exact = x0[np.argsort(ids)] + v0[np.argsort(ids)] * 2.0
    np.testing.assert_allclose(p.pos[o], exact, atol=1e-11)
    np.testing.assert_allclose(p.vel[o], v0[np.argsort(ids)], atol=1e-12)
    # the rigid paper update is not: members move as blocks
    q = _cloud(np.random.default_rng(12345), n=2000)
    rigid = slodpy.Simulation(q, dt=0.05, slod=SLODParams(128, 2.0, velocity_ratio=0.01,
                                                          relative_angle=180, motion="rigid"))
    rigid.run(40, progress=False)
    o = np.argsort(q.ids)
    assert np.sqrt(((q.pos[o] - exact) ** 2).sum(1).mean()) > 0.1


@pytest.mark.parametrize("motion", ("drift", "affine"))
def test_uniform_gravity_is_exact_for_members(rng, motion):
    p = _cloud(rng, n=1500)
    x0, v0 = p.pos.copy(), p.vel.copy()
    g = np.array([0.0, 0.0, -9.81])
    sim = slodpy.Simulation(p, forces=[slodpy.Gravity(g)], dt=0.02,
                            slod=SLODParams(64, 3.0, velocity_ratio=0.01, relative_angle=180,
                                            motion=motion))
    sim.run(25, progress=False)
    t = 0.5
    o = np.argsort(p.ids)
    np.testing.assert_allclose(p.pos[o], x0 + v0 * t + 0.5 * g * t * t, atol=1e-10)
    np.testing.assert_allclose(p.vel[o], v0 + g * t, atol=1e-11)


def _harmonic_run(motion, k_drag, dt, steps, rng, n=1200, integrator="exact"):
    omega2 = 4.0
    p = _cloud(rng, n=n, spread=0.3, vspread=0.3)
    x0, v0, ids0 = p.pos.copy(), p.vel.copy(), p.ids.copy()
    forces = [slodpy.Attractor((0, 0, 0), omega2, falloff="linear")]
    if k_drag:
        forces.append(slodpy.Drag(k_drag))
    slod = None if motion is None else SLODParams(256, 5.0, velocity_ratio=0.01,
                                                  relative_angle=180, motion=motion)
    sim = slodpy.Simulation(p, forces=forces, dt=dt, integrator=integrator, slod=slod)
    sim.run(steps, progress=False)
    o = np.argsort(p.ids)
    return p.pos[o], p.vel[o], x0[np.argsort(ids0)], v0[np.argsort(ids0)]


def _harmonic_exact(x0, v0, t, omega2, k):
    def rhs(_, y):
        x, v = y[:3], y[3:]
        return np.concatenate([v, -omega2 * x - k * v])
    out = np.empty((len(x0), 3))
    for i in range(0, len(x0), 97):  # a sample of the bodies is enough for the reference
        sol = solve_ivp(rhs, (0, t), np.concatenate([x0[i], v0[i]]), method="DOP853",
                        rtol=1e-11, atol=1e-13)
        out[i] = sol.y[:3, -1]
    return out


def test_affine_follows_a_linear_field_drift_and_rigid_do_not():
    """In a linear field (a harmonic well with drag) the affine map is the field: every
    member follows the full-detail run of the same integrator (to rounding), which
    converges to solve_ivp at first order; rigid and drift members do not follow."""
    errs = {}
    for dt, steps in ((0.01, 100), (0.005, 200)):
        full, _, x0, v0 = _harmonic_run(None, 0.3, dt, steps, np.random.default_rng(5))
        ref = _harmonic_exact(x0, v0, dt * steps, 4.0, 0.3)
        errs[dt] = float(np.sqrt(((full[::97] - ref[::97]) ** 2).sum(1).mean()))
        for motion in MODES:
            pos, _, _, _ = _harmonic_run(motion, 0.3, dt, steps, np.random.default_rng(5))
            gap = np.abs(pos - full).max()
            if motion == "affine":
                assert gap < 1e-12
            else:
                assert gap > 0.1
    assert errs[0.005] < 5e-3
    assert errs[0.01] / errs[0.005] == pytest.approx(2.0, rel=0.05)  # first order


def test_affine_is_stable_under_stiff_drag(rng):
    """k dt = 100: the drag on the relative motion is integrated exactly, so members
    settle onto their cluster instead of blowing up."""
    pos, vel, _, _ = _harmonic_run("affine", 1000.0, 0.1, 50, rng)
    assert np.all(np.isfinite(pos)) and np.all(np.isfinite(vel))
    assert np.abs(pos).max() < 2.0


def test_spreading_clusters_split_and_keep_their_limits(rng):
    """Drift with fast random velocities: boxes are recomputed from the moved members
    and clusters that outgrow max_breadth are split in maintenance."""
    p = _cloud(rng, n=4000, spread=0.5, vspread=1.0)
    sim = slodpy.Simulation(p, dt=0.05, slod=SLODParams(64, 0.6, velocity_ratio=0.01,
                                                        relative_angle=180, motion="drift",
                                                        hold_steps=0, merge_fraction=1.0))
    n0 = sim.clusters.n_clusters
    splits = 0
    for _ in range(20):
        splits += sim.step()["n_splits"]
        sim.clusters.check(p.pos, p.vel, p.mass)   # boxes hold members, within limits
    assert splits > 0
    assert sim.clusters.n_clusters > n0
    assert sim.clusters.breadth.max() <= 0.6


def test_hold_steps_refuses_merges_that_drift_apart(rng):
    p = _cloud(rng, n=4000, spread=0.5, vspread=1.0)
    counts = {}
    for hold in (0, 20):
        q = slodpy.ParticleSet(p.pos, p.vel, p.mass)
        sim = slodpy.Simulation(q, dt=0.05, slod=SLODParams(
            64, 0.6, velocity_ratio=0.01, relative_angle=180, motion="drift",
            hold_steps=hold, merge_fraction=1.0))
        splits = sum(sim.step()["n_splits"] for _ in range(20))
        counts[hold] = splits
        sim.clusters.check(q.pos, q.vel, q.mass)
    assert counts[20] < counts[0]


def test_motion_can_change_while_running(rng):
    p = _cloud(rng, n=2000)
    sim = slodpy.Simulation(p, forces=[slodpy.Turbulence(2.0, 2.0)], dt=0.02,
                            slod=SLODParams(32, 1.0))
    sim.run(5, progress=False)
    for motion in ("drift", "affine", "rigid"):
        sim.slod = SLODParams(32, 1.0, motion=motion)
        sim.run(5, progress=False)
        assert sim.slod.motion == motion
        sim.clusters.check(p.pos, p.vel, p.mass)


# -- Jacobians ---------------------------------------------------------------------------
def _fd_jacobian(force, pos, vel, t, wrt="x", h=1e-6):
    n, d = pos.shape
    jac = np.empty((n, d, d))
    for b in range(d):
        e = np.zeros(d)
        e[b] = h
        if wrt == "x":
            ap = force.acceleration(pos + e, vel, t=t)
            am = force.acceleration(pos - e, vel, t=t)
        else:
            ap = force.acceleration(pos, vel + e, t=t)
            am = force.acceleration(pos, vel - e, t=t)
        jac[:, :, b] = (ap - am) / (2 * h)
    return jac


FORCES = [
    ("turbulence3", lambda: slodpy.Turbulence(2.0, 1.5, octaves=3, seed=4), 3),
    ("turbulence2", lambda: slodpy.Turbulence(2.0, 1.5, octaves=2, seed=4), 2),
    ("vortex3", lambda: slodpy.Vortex((0.2, -0.1, 0.0), 1.5, core_radius=0.7,
                                      axis=(0.3, 0.2, 1.0)), 3),
    ("vortex2", lambda: slodpy.Vortex((0.2, -0.1), -1.5, core_radius=0.7), 2),
    ("attractor", lambda: slodpy.Attractor((0.1, 0, 0), 2.0, softening=0.3), 3),
    ("spring", lambda: slodpy.Attractor((0.1, 0, 0), 2.0, falloff="linear"), 3),
    ("buoyancy", lambda: slodpy.Buoyancy(1.5, scale_height=2.0, base=0.1), 3),
    ("wind", lambda: slodpy.Wind((1.0, 0.0, 0.0), k=0.4, gust_amplitude=0.5), 3),
]


@pytest.mark.parametrize("name, make, d", FORCES, ids=[f[0] for f in FORCES])
def test_analytic_jacobians_match_finite_differences(name, make, d, rng):
    force = make()
    pos = rng.normal(size=(300, d))
    if name.startswith("vortex"):
        pos[0] = force.center + 1e-5 * rng.normal(size=d)  # near the axis
    vel = rng.normal(size=(300, d))
    jx, jv = force.jacobian(pos, vel, np.ones(300), 0.7)
    assert jx.shape == (300, d, d) and jv is None
    np.testing.assert_allclose(jx, _fd_jacobian(force, pos, vel, 0.7), atol=2e-6, rtol=1e-6)
    if name.startswith("turbulence"):
        np.testing.assert_allclose(np.trace(jx, axis1=1, axis2=2), 0.0, atol=1e-9)


def test_quadratic_drag_velocity_jacobian(rng):
    force = slodpy.Drag(0.3, quadratic=True, air_velocity=(0.5, 0.0, 0.0))
    pos, vel = rng.normal(size=(200, 3)), rng.normal(size=(200, 3))
    jx, jv = force.jacobian(pos, vel, np.ones(200), 0.0)
    assert np.all(jx == 0)
    np.testing.assert_allclose(jv, _fd_jacobian(force, pos, vel, 0.0, wrt="v"), atol=1e-6)


def test_default_jacobian_is_central_differences(rng):
    class Swirl(slodpy.Force):
        has_general = True

        def accumulate(self, pos, vel, mass, t, out):
            out[:, 0] += np.sin(pos[:, 1]) * vel[:, 2]
            out[:, 1] += pos[:, 0] ** 2
            out[:, 2] -= vel[:, 0] * vel[:, 1]

    pos, vel = rng.normal(size=(50, 3)), rng.normal(size=(50, 3))
    jx, jv = Swirl().jacobian(pos, vel, np.ones(50), 0.0)
    ex = np.zeros((50, 3, 3))
    ex[:, 0, 1] = np.cos(pos[:, 1]) * vel[:, 2]
    ex[:, 1, 0] = 2 * pos[:, 0]
    ev = np.zeros((50, 3, 3))
    ev[:, 0, 2] = np.sin(pos[:, 1])
    ev[:, 2, 0] = -vel[:, 1]
    ev[:, 2, 1] = -vel[:, 0]
    np.testing.assert_allclose(jx, ex, atol=1e-7)
    np.testing.assert_allclose(jv, ev, atol=1e-7)


def test_turbulence_jacobian_independent_of_threads(rng):
    pos = rng.normal(size=(40_000, 3))  # above the kernel's threading grain (8192)
    one = slodpy.Turbulence(2.0, 1.5, seed=9, workers=1).jacobian(pos, pos, None, 0.3)[0]
    two = slodpy.Turbulence(2.0, 1.5, seed=9, workers=2).jacobian(pos, pos, None, 0.3)[0]
    assert np.array_equal(one, two)


def test_engine_jacobian_sums_forces_and_reports_drag():
    eng = slodpy.Engine([slodpy.Gravity(), slodpy.Drag(0.3), slodpy.Wind((1, 0, 0), k=0.2),
                         slodpy.Attractor((0, 0, 0), 2.0, falloff="linear")])
    pos = np.zeros((4, 3))
    jx, jv, k = eng.jacobian(pos, pos, np.ones(4), 0.0)
    assert k == pytest.approx(0.5)
    assert jv is None
    np.testing.assert_allclose(jx, np.broadcast_to(-2.0 * np.eye(3), (4, 3, 3)))


# -- clusters as extended bodies ------------------------------------------------------
def test_cluster_softening_softens_by_body_size(rng):
    from slodpy.nbody import NBodyGravity, accelerations

    pos = rng.normal(size=(200, 3))
    mass = rng.uniform(0.5, 1.0, 200)
    size = rng.uniform(0.0, 0.4, 200)
    f = NBodyGravity(softening=0.05, cluster_softening=0.5, method="direct")
    assert f.sized_bodies and not NBodyGravity(cluster_self_gravity=None).sized_bodies
    out = np.zeros((200, 3))
    f.accumulate(pos, pos, mass, 0.0, out, body_size=size)
    ref = accelerations(pos, mass, softening=np.sqrt(0.05 ** 2 + (0.5 * size) ** 2),
                        method="direct")
    np.testing.assert_allclose(out, ref, rtol=1e-13)
    plain = np.zeros((200, 3))
    f.accumulate(pos, pos, mass, 0.0, plain)          # particles: the scalar softening
    np.testing.assert_allclose(plain, accelerations(pos, mass, softening=0.05,
                                                    method="direct"), rtol=1e-13)
    with pytest.raises(ValueError, match="body_size"):
        f.accumulate(pos, pos, mass, 0.0, out, body_size=size[:5])
    with pytest.raises(ValueError, match="cluster_softening"):
        NBodyGravity(cluster_softening=-1.0)


def test_cluster_self_gravity_is_the_pull_inside_a_homogeneous_ball(rng):
    """Newton's theorem: inside a homogeneous ball of mass M and radius R the field is
    -G M r / R^3; the members' own direct sums, fitted by a linear map, say the same."""
    from slodpy.nbody import NBodyGravity, accelerations

    n, R, M, G = 6000, 0.8, 3.0, 1.5
    centre = np.array([0.4, -1.0, 2.0])
    pts = _ball_samples(rng, centre, R, n=n)
    field = accelerations(pts, np.full(n, M / n), G=G, softening=1e-3, method="direct")
    inner = np.linalg.norm(pts - centre, axis=1) < 0.8 * R
    X = np.column_stack([np.ones(inner.sum()), pts[inner] - centre])
    coef, *_ = np.linalg.lstsq(X, field[inner], rcond=None)
    J_fit = coef[1:].T
    # a distant body too: its tidal tensor is the part without the self term
    bodies = np.array([centre, centre + [9.0, 1.0, -2.0]])
    mass = np.array([M, 2.0])
    size = np.array([R, 0.0])
    f = NBodyGravity(G=G, softening=1e-3, method="direct")
    jx, jv = f.jacobian(bodies, bodies, mass, 0.0, body_size=size)
    off, _ = NBodyGravity(G=G, softening=1e-3, method="direct",
                          cluster_self_gravity=None).jacobian(bodies, bodies, mass, 0.0,
                                                               body_size=size)
    k = G * M / (1e-3 ** 2 + R ** 2) ** 1.5
    np.testing.assert_allclose(jx[0] - off[0], -k * np.eye(3), rtol=1e-12)
    np.testing.assert_array_equal(jx[1], off[1])         # a body of size 0 is a point
    assert jv == 0.0
    np.testing.assert_allclose(J_fit, -k * np.eye(3), atol=0.05 * k)
    # one body alone: its self term only
    j1, _ = f.jacobian(bodies[:1], bodies[:1], mass[:1], 0.0, body_size=size[:1])
    np.testing.assert_allclose(j1[0], -k * np.eye(3), rtol=1e-12)


def test_cluster_self_gravity_of_a_close_pair_is_its_softened_pull():
    from slodpy.nbody import NBodyGravity, accelerations

    eps, delta, m = 0.05, 1e-4, 0.7
    pair = np.array([[-delta, 0.0, 0.0], [delta, 0.0, 0.0]])
    a = accelerations(pair, np.full(2, m), softening=eps, method="direct")
    jx, _ = NBodyGravity(softening=eps).jacobian(np.zeros((1, 3)), np.zeros((1, 3)),
                                                 np.array([2 * m]), 0.0,
                                                 body_size=np.array([delta]))
    # exact up to the pair's own (delta / eps)^2: (4 delta^2 + eps^2) against (delta^2 + eps^2)
    np.testing.assert_allclose(jx[0] @ pair[1], a[1], rtol=5 * (delta / eps) ** 2)


def test_cluster_self_gravity_is_validated():
    from slodpy.nbody import NBodyGravity

    with pytest.raises(TypeError, match="cluster_self_gravity"):
        NBodyGravity(cluster_self_gravity=True)
    for bad in (0.0, -1.0, np.inf):
        with pytest.raises(ValueError, match="cluster_self_gravity"):
            NBodyGravity(cluster_self_gravity=bad)
    # the ball's radius scales with the parameter
    two = NBodyGravity(softening=0.1, cluster_self_gravity=2.0)
    j2, _ = two.jacobian(np.zeros((1, 3)), np.zeros((1, 3)), np.ones(1), 0.0,
                         body_size=np.array([0.3]))
    np.testing.assert_allclose(j2[0], -np.eye(3) / (0.1 ** 2 + 0.6 ** 2) ** 1.5, rtol=1e-12)
    f = NBodyGravity(softening=0.1)
    one = np.zeros((1, 3))
    for bad in (np.array([-1.0]), np.array([np.nan]), np.array([1.0, 2.0])):
        with pytest.raises(ValueError, match="body_size"):
            f.jacobian(one, one, np.ones(1), 0.0, body_size=bad)
    # a force restored from a checkpoint written before the term keeps its Jacobian
    old = NBodyGravity.__new__(NBodyGravity)
    old.__dict__.update({k: v for k, v in f.__dict__.items() if k != "cluster_self_gravity"})
    assert old.cluster_self_gravity is None


def test_affine_cluster_collapses_under_its_own_gravity_as_full_detail_does(rng):
    """A cold homogeneous ball held as one affine cluster: without its self term its
    members would not move at all (no other body pulls them); with it the ball
    contracts as the full-detail stars do (direct sums), momentum conserved."""
    n, R = 3000, 1.0
    centre = np.full(3, 2.0)                # inside one cell of the breadth's grid
    pos = _ball_samples(rng, centre, R, n=n)
    mass = np.full(n, 1.0 / n)
    r0 = pos - centre

    def run(slod, **kw):
        sim = slodpy.Simulation(slodpy.ParticleSet(pos.copy(), np.zeros((n, 3)), mass.copy()),
                                forces=[slodpy.NBodyGravity(G=1.0, softening=0.02,
                                                            method="direct", **kw)],
                                dt=0.01, integrator="verlet", slod=slod)
        for _ in range(40):                 # t = 0.4; the free-fall time is 1.11
            sim.step()
        x = sim.particles.pos[np.argsort(sim.particles.ids)] - centre
        lam = np.sum(x * r0) / np.sum(r0 * r0)   # the contraction, fitted
        return sim, lam, np.sqrt(np.mean(np.sum((x - lam * r0) ** 2, axis=1)))

    one = SLODParams(n, 4.0, velocity_ratio=1.0, relative_angle=180.0, mass_ratio=np.inf,
                     motion="affine")
    _, lam_full, _ = run(None)
    sl, lam, resid = run(one)
    assert sl.stats["n_entities"] == 1
    _, lam_cold, _ = run(one, cluster_self_gravity=None)
    assert lam_cold == pytest.approx(1.0, abs=1e-12)
    # homologous collapse, 1 - G M t^2 / (2 R^3) = 0.92 to second order
    assert 0.9 < lam_full < 0.93
    assert abs(lam - lam_full) < 0.1 * (1.0 - lam_full)
    assert resid < 0.01 * R                 # the affine map keeps the ball a ball
    mom = (sl.particles.mass[:, None] * sl.particles.vel).sum(axis=0)
    np.testing.assert_allclose(mom, 0.0, atol=1e-12)


def test_unresolved_self_gravity_stays_finite_and_splits_the_cluster(rng):
    """A hard case: a cold ball whose own frequency the step cannot resolve
    (sqrt(G M / R^3) dt = 10; full detail's stars fly out of it too). The explicit
    affine step overshoots, the members leave the breadth, and maintenance splits
    the cluster: every state stays finite, momentum is kept."""
    n, R = 500, 0.01
    pos = _ball_samples(rng, np.full(3, 2.0), R, n=n)
    mass = np.full(n, 1.0 / n)
    sim = slodpy.Simulation(slodpy.ParticleSet(pos, np.zeros((n, 3)), mass),
                            forces=[slodpy.NBodyGravity(G=1.0, softening=1e-3, method="direct")],
                            dt=0.01, integrator="verlet",
                            slod=SLODParams(n, 4.0, velocity_ratio=1.0, relative_angle=180.0,
                                            mass_ratio=np.inf, motion="affine"))
    for _ in range(5):
        st = sim.step()
        assert np.isfinite(sim.particles.pos).all() and np.isfinite(sim.particles.vel).all()
    assert st["n_entities"] > 1
    mom = (sim.particles.mass[:, None] * sim.particles.vel).sum(axis=0)
    scale = (sim.particles.mass * np.linalg.norm(sim.particles.vel, axis=1)).sum()
    np.testing.assert_allclose(mom, 0.0, atol=1e-12 * scale)


def test_layer_passes_half_breadth_to_sized_forces(rng):
    seen = {}

    class Probe(slodpy.Force):
        has_general = True
        velocity_dependent = False
        sized_bodies = True

        def accumulate(self, pos, vel, mass, t, out, body_size=None):
            seen["size"] = None if body_size is None else body_size.copy()
            seen["n"] = len(pos)

    p = _cloud(rng, n=2000)
    sim = slodpy.Simulation(p, forces=[Probe()], dt=0.01,
                            slod=SLODParams(64, 1.0, velocity_ratio=0.01, relative_angle=180,
                                            motion="drift"))
    lo, hi = sim.clusters.bounds
    sim.step()
    np.testing.assert_allclose(seen["size"], 0.5 * (hi - lo).max(axis=1))
    assert seen["n"] == len(lo)
    full = slodpy.Simulation(_cloud(rng, n=50), forces=[Probe()], dt=0.01)
    full.step()
    assert seen["size"] is None  # particles at full detail are points


def test_half_breadths_are_the_members_own_extent(rng):
    """The half breadth SLOD passes as ``body_size`` (a compiled pass over the boxes),
    recomputed by brute force from each cluster's members after drift steps, merges
    and splits (no deaths, so every box is its members' bounding box)."""
    sim = slodpy.Simulation(_cloud(rng, n=4000), dt=0.02,
                            slod=SLODParams(64, 0.8, velocity_ratio=0.5, relative_angle=180,
                                            motion="drift"))
    for _ in range(6):
        sim.step()
    idx = sim._slod.index
    got = idx._core.half_breadths(idx.order)
    lab = idx.labels
    pos = sim.particles.pos
    want = np.array([0.5 * np.ptp(pos[lab == c], axis=0).max() for c in range(idx.n_clusters)])
    np.testing.assert_array_equal(got, want)
    assert got.max() > 0 and (got >= 0).all()


def _ball_samples(rng, centre, radius, n=200_000):
    d = len(centre)
    x = rng.normal(size=(n, d))
    x /= np.linalg.norm(x, axis=1)[:, None]
    return centre + x * radius * rng.uniform(0, 1, (n, 1)) ** (1 / d)


@pytest.mark.parametrize("radius", [0.05, 0.3, 0.8])
def test_turbulence_on_an_extended_body_is_the_ball_mean_and_linear_fit(rng, radius):
    turb = slodpy.Turbulence(2.0, 1.5, octaves=3, seed=2)
    centre = np.array([0.3, -0.2, 1.1])
    pts = _ball_samples(rng, centre, radius)
    field = turb.acceleration(pts, np.zeros_like(pts), t=0.4)
    out = np.zeros((1, 3))
    turb.accumulate(centre[None], centre[None], np.ones(1), 0.4, out,
                    body_size=np.array([radius]))
    se = field.std(axis=0).max() / np.sqrt(len(pts))
    np.testing.assert_allclose(out[0], field.mean(axis=0), atol=6 * se + 1e-12)
    # least-squares linear fit of the field over the ball: a ~ c + J (x - centre)
    X = np.column_stack([np.ones(len(pts)), pts - centre])
    coef, *_ = np.linalg.lstsq(X, field, rcond=None)
    J_fit = coef[1:].T
    jx, _ = turb.jacobian(centre[None], centre[None], np.ones(1), 0.4,
                          body_size=np.array([radius]))
    scale = np.abs(J_fit).max()
    np.testing.assert_allclose(jx[0], J_fit, atol=0.03 * scale + 40 * se / radius)


def test_turbulence_point_bodies_are_bit_for_bit_the_point_field(rng):
    turb = slodpy.Turbulence(2.0, 1.5, seed=2)
    pos = rng.normal(size=(500, 3))
    size = np.where(rng.uniform(size=500) < 0.5, 0.0, 0.4)
    a = np.zeros((500, 3))
    b = np.zeros((500, 3))
    turb.accumulate(pos, pos, None, 0.1, a)
    turb.accumulate(pos, pos, None, 0.1, b, body_size=size)
    point = size == 0
    assert np.array_equal(a[point], b[point])
    assert not np.allclose(a[~point], b[~point])  # extended bodies are filtered
    off = slodpy.Turbulence(2.0, 1.5, seed=2, extended_bodies=False)
    c = np.zeros((500, 3))
    off.accumulate(pos, pos, None, 0.1, c, body_size=size)
    assert np.array_equal(a, c) and not off.sized_bodies


@pytest.mark.parametrize("motion", ("drift", "affine"))
def test_two_dimensional_bodies(rng, motion):
    """The generic (2-D) member loops: K=1 bit-exact, momentum, limits."""
    def build(slod):
        p = slodpy.ParticleSet(rng.normal(size=(1500, 2)), rng.normal(size=(1500, 2)))
        forces = [slodpy.Vortex((0.0, 0.0), 2.0), slodpy.Drag(0.4),
                  slodpy.Turbulence(1.0, 2.0, octaves=2)]
        return slodpy.Simulation(p, forces=forces, dt=0.02, slod=slod)
    state = rng.bit_generator.state
    full = build(None)
    rng.bit_generator.state = state
    one = build(SLODParams(1, 0.5, motion=motion))
    rng.bit_generator.state = state
    many = build(SLODParams(32, 0.8, velocity_ratio=0.1, relative_angle=90, motion=motion))
    for _ in range(20):
        full.step()
        one.step()
        many.step()
    assert np.array_equal(full.particles.pos, one.particles.pos)
    assert np.array_equal(full.particles.vel, one.particles.vel)
    p, idx = many.particles, many.clusters
    mom = (p.mass[:, None] * p.vel).sum(axis=0)
    np.testing.assert_allclose(mom, (idx.mass[:, None] * idx.com_vel).sum(axis=0),
                               atol=1e-12 * (p.mass[:, None] * np.abs(p.vel)).sum())
    idx.check(p.pos, p.vel, p.mass)
    assert idx.n_clusters < p.n


# -- members stored together ---------------------------------------------------------
def test_reorder_keeps_the_run_and_the_index(rng):
    """Reordering rows every few steps moves rows, not particles: the same particles
    (by id) live and die as without it, the index stays consistent, and emissions and
    deaths keep working on the new rows. (The CoM sums then run in another order, whose
    rounding can tip a merge, so the two runs are two equally good SLOD runs, not bit
    for bit one.)"""
    def build(every):
        sim = slodpy.scenes.build("smoke", n=4000, seed=5, prefill=True)
        sim.slod = SLODParams(32, 0.6, velocity_ratio=0.3, relative_angle=60.0,
                              rest_speed=0.1, reorder_every=every)
        return sim
    plain, moved = build(0), build(3)
    kills = 0
    for _ in range(30):
        a = plain.step()
        b = moved.step()
        kills += b["n_killed"]
        assert a["n_particles"] == b["n_particles"] and a["n_killed"] == b["n_killed"]
    assert kills > 0
    pa, pb = plain.particles, moved.particles
    oa, ob = np.argsort(pa.ids), np.argsort(pb.ids)
    assert np.array_equal(pa.ids[oa], pb.ids[ob])
    assert slodpy.metrics.density_l1(pa.pos, pb.pos)["mean"] < 0.1
    assert not np.array_equal(pa.ids, pb.ids)       # the rows did move
    # a permutation alone moves no particle and keeps every cluster
    before = {i: (x, v) for i, x, v in zip(pb.ids, pb.pos.copy(), pb.vel.copy(),
                                          strict=True)}
    com = moved.clusters.com_pos.copy()
    order = moved.clusters.member_order()
    pb.permute(order)
    moved.clusters.permute(order)
    assert all(np.array_equal(before[i][0], x) for i, x in zip(pb.ids, pb.pos, strict=True))
    assert np.array_equal(moved.clusters.com_pos, com)
    moved.clusters.check(pb.pos, pb.vel, pb.mass)
    moved.clusters.check(pb.pos, pb.vel, pb.mass)
    labels = moved.clusters.labels
    with pytest.raises(ValueError, match="permutation"):
        moved.clusters.permute(np.zeros(pb.n, dtype=np.int64))
    with pytest.raises(ValueError, match="order"):
        pb.permute(np.zeros(pb.n + 1, dtype=np.int64))
    assert labels.size == pb.n


def test_member_order_makes_members_contiguous(rng):
    p = _cloud(rng, n=3000)
    idx = slodpy.slod.ClusterIndex.build(SLODParams(64, 1.0), p.pos, p.vel, p.mass)
    order = idx.member_order()
    p.permute(order)
    idx.permute(order)
    idx.check(p.pos, p.vel, p.mass)
    lab = idx.labels
    assert np.all(np.diff(lab) >= 0)                 # members of a cluster are adjacent


def test_reorder_steps_report_their_bodies():
    sim = slodpy.scenes.build("smoke", n=3000, seed=0, prefill=True)
    sim.slod = SLODParams(128, 1.0, velocity_ratio=0.3, relative_angle=60.0, rest_speed=0.1,
                          reorder_every=2)
    for _ in range(6):
        st = sim.step()
        assert st["n_entities"] < sim.particles.n / 2   # clusters, also on reorder steps


def _series_reference(y, kind):
    """F(y) or G(y) by their Taylor series in exact rational arithmetic (60 terms)."""
    from fractions import Fraction
    from math import factorial

    y = Fraction(y)
    total = Fraction(0)
    for n in range(1 if kind == "F" else 2, 62):
        if kind == "F":
            c = Fraction((-1) ** (n + 1) * 6 * n, factorial(2 * n + 1))
            total += c * y ** (2 * n - 2)
        else:
            c = Fraction((-1) ** n * 60 * n * (n - 1), factorial(2 * n + 1))
            total += c * y ** (2 * n - 4)
    return float(total)


@pytest.mark.parametrize("y", [0.0, 1e-9, 1e-3, 0.02, 0.3, 1.0, 1.99, 2.0, 2.01, 3.5, 7.0, 15.0])
def test_ball_filters_match_their_series_to_1e11(y):
    # one mode along x, unit coefficient: the field at the origin is F(y) cos(phase),
    # the Jacobian's xx entry -G(y) sin(phase); the trigonometric polynomials are good
    # to ~6e-12 absolute, so the filters must be too (the closed form cancels at small y)
    from slodpy._core import _fields

    k = np.array([[1.0], [0.0], [0.0]])
    pos = np.zeros((1, 3))
    r = np.array([float(y)])
    acc = np.zeros((1, 3))
    jac = np.zeros((1, 3, 3))
    _fields.add_cos_modes_ball_both(pos, r, np.ones(1), k, k, np.zeros(1), acc, None, 1)
    _fields.add_cos_modes_ball_both(pos, r, np.ones(1), k, k, np.full(1, np.pi / 2), None,
                                    jac, 1)
    assert abs(acc[0, 0] - _series_reference(y, "F")) < 1e-11
    assert abs(-jac[0, 0, 0] - _series_reference(y, "G")) < 1e-11


@pytest.mark.parametrize("d", [2, 3])
def test_fused_ball_kernel_is_bit_for_bit_the_separate_kernels(rng, d):
    from slodpy._core import _fields

    turb = slodpy.Turbulence(2.0, 1.5, octaves=3, seed=4)
    wt, ct, _, _, phase, _ = turb._modes(d)
    km = np.sqrt((wt ** 2).sum(axis=0))
    pos = rng.normal(size=(3000, d))
    r = np.where(rng.uniform(size=3000) < 0.2, 0.0, rng.uniform(0, 0.6, 3000))
    a1, a2 = np.zeros((3000, d)), np.zeros((3000, d))
    j1, j2 = np.zeros((3000, d, d)), np.zeros((3000, d, d))
    _fields.add_cos_modes_ball(pos, r, km, wt, ct, phase, a1, 1)
    _fields.add_cos_modes_ball_jacobian(pos, r, km, wt, ct, phase, j1, 1)
    _fields.add_cos_modes_ball_both(pos, r, km, wt, ct, phase, a2, j2, 2)
    assert np.array_equal(a1, a2) and np.array_equal(j1, j2)
    assert np.isfinite(a1).all() and np.isfinite(j1).all()


@pytest.mark.parametrize("d", [2, 3])
@pytest.mark.parametrize("n", [1, 7, 9, 65, 1003])
def test_ball_kernel_lanes_levels_and_threads_give_the_same_bits(rng, d, n):
    # eight bodies a vector (lanes past the end repeat a row, not stored), portable and
    # AVX2, one and two threads, against each body alone: the same bits, with radii on
    # both sides of the series/closed-form switch at y = |k| R = 2 and exactly on it
    from slodpy._core import _fields

    turb = slodpy.Turbulence(2.0, 1.5, octaves=3, seed=4)
    wt, ct, _, _, phase, _ = turb._modes(d)
    km = np.sqrt((wt ** 2).sum(axis=0))
    pos = rng.normal(size=(n, d))
    r = rng.uniform(0.0, 1.5, n)
    r[::3] = 2.0 / km[rng.integers(0, km.size, r[::3].size)]  # y = 2 for one mode
    r[::5] = 0.0
    alone_a, alone_j = np.zeros((n, d)), np.zeros((n, d, d))
    for i in range(n):
        _fields.add_cos_modes_ball_both(pos[i:i + 1], r[i:i + 1], km, wt, ct, phase,
                                        alone_a[i:i + 1], alone_j[i:i + 1], 1)
    before = _fields.simd_level()
    try:
        for level in range(_fields.simd_best() + 1):
            _fields.set_simd_level(level)
            for threads in (1, 2):
                a, j = np.zeros((n, d)), np.zeros((n, d, d))
                _fields.add_cos_modes_ball_both(pos, r, km, wt, ct, phase, a, j, threads)
                assert np.array_equal(a, alone_a) and np.array_equal(j, alone_j)
    finally:
        _fields.set_simd_level(before)
    assert np.isfinite(alone_a).all() and np.isfinite(alone_j).all()


def test_turbulence_reuses_the_field_of_its_jacobian_only_at_the_same_centres(rng):
    turb = slodpy.Turbulence(2.0, 1.5, seed=2)
    pos = rng.normal(size=(400, 3))
    size = rng.uniform(0.05, 0.5, 400)
    fresh = np.zeros((400, 3))
    turb.accumulate(pos, pos, None, 0.3, fresh, body_size=size)
    turb.jacobian(pos, pos, None, 0.3, body_size=size)
    assert turb._cached_ball(pos, size, 0.3) is not None
    cached = np.zeros((400, 3))
    turb.accumulate(pos, pos, None, 0.3, cached, body_size=size)
    assert np.array_equal(fresh, cached)
    # another time, other centres or other radii: computed afresh, and right
    for p, s, t in ((pos, size, 0.31), (pos + 1e-12, size, 0.3), (pos, size * 1.01, 0.3)):
        assert turb._cached_ball(np.ascontiguousarray(p), s, t) is None
        got, want = np.zeros((400, 3)), np.zeros((400, 3))
        turb.accumulate(p, p, None, t, got, body_size=s)
        slodpy.Turbulence(2.0, 1.5, seed=2).accumulate(p, p, None, t, want, body_size=s)
        assert np.array_equal(got, want)


def _clustered_cloud(rng, n, d):
    """A cloud of ``n`` bodies in ``d`` dimensions with compatible velocities (so clusters
    form), clustered at K = 64, B = 1: ``(pos, vel, ClusterIndex)``."""
    from slodpy.slod import ClusterIndex

    pos = rng.normal(size=(n, d)) * 3.0
    vel = 1.0 + 0.05 * rng.normal(size=(n, d))
    mass = rng.uniform(0.5, 2.0, n)
    idx = ClusterIndex.build(SLODParams(64, 1.0, velocity_ratio=0.01, relative_angle=180.0),
                             pos, vel, mass)
    return pos, vel, idx


@pytest.mark.parametrize("mode", [1, 2])
@pytest.mark.parametrize("d", [2, 3])
def test_members_pass_on_threads_is_bit_for_bit_the_serial_pass(rng, mode, d):
    # the kernel itself, on 1, 2 and 3 blocks of rows: members moved by different
    # threads, boxes grown per thread and merged by min/max
    from slodpy.slod import ClusterIndex

    pos, vel, base = _clustered_cloud(rng, 20_000, d)
    order = base.order
    m = order.size
    com_pos = base.com_pos + 0.01
    com_vel = base.com_vel - 0.02
    jx = rng.normal(size=(m, d, d)) * 0.1
    jv = rng.normal(size=(m, d, d)) * 0.05
    out = []
    for nt in (1, 2, 3):
        idx = ClusterIndex.from_state(base.get_state())
        p, v = pos.copy(), vel.copy()
        idx._core.scatter_motion(order, com_pos.copy(), com_vel.copy(), p, v, mode, 0.01,
                                 0.99, 0.0099, 4.9e-5, jx, jv, mode == 2, nt)
        lo, hi = idx.bounds
        out.append((p, v, lo, hi))
    assert (base.sizes > 1).sum() > 100
    for p, v, lo, hi in out[1:]:
        assert np.array_equal(p, out[0][0]) and np.array_equal(v, out[0][1])
        assert np.array_equal(lo, out[0][2]) and np.array_equal(hi, out[0][3])
    assert not np.array_equal(out[0][0], pos)  # the members did move


@pytest.mark.parametrize("with_jv", [False, True])
@pytest.mark.parametrize("d", [2, 3])
def test_affine_members_pass_is_the_documented_map(rng, d, with_jv):
    # brute force in numpy, member by member: r = x - X_old, u = v - V_old,
    # g = J_x r (+ J_v u), x' = X_new + r + f1 u + f2 g, v' = V_new + e u + f1 g;
    # singletons take their cluster's new state; every box holds its moved members
    # (the 3-D pass is an unrolled loop of its own, the 2-D one the general loop)
    pos, vel, idx = _clustered_cloud(rng, 5000, d)
    order, labels, sizes = idx.order, idx.labels, idx.sizes
    m = order.size
    old_pos, old_vel = idx.com_pos.copy(), idx.com_vel.copy()
    new_pos, new_vel = old_pos + 0.01 * rng.normal(size=(m, d)), old_vel - 0.02
    jx = rng.normal(size=(m, d, d)) * 0.1
    jv = rng.normal(size=(m, d, d)) * 0.05
    e, f1, f2 = 0.99, 0.0099, 4.9e-5
    p, v = pos.copy(), vel.copy()
    idx._core.scatter_motion(order, new_pos.copy(), new_vel.copy(), p, v, 2, 0.01, e, f1, f2,
                             jx, jv if with_jv else np.zeros((1, d, d)), with_jv, 1)
    r, u = pos - old_pos[labels], vel - old_vel[labels]
    g = np.einsum("nij,nj->ni", jx[labels], r)
    if with_jv:
        g += np.einsum("nij,nj->ni", jv[labels], u)
    want_p = new_pos[labels] + (r + f1 * u + f2 * g)
    want_v = new_vel[labels] + (e * u + f1 * g)
    single = sizes[labels] == 1
    want_p[single], want_v[single] = new_pos[labels[single]], new_vel[labels[single]]
    assert (sizes > 1).sum() > 20 and single.any()
    assert np.allclose(p, want_p, rtol=0, atol=1e-13)
    assert np.allclose(v, want_v, rtol=0, atol=1e-13)
    lo, hi = idx.bounds
    for c in np.flatnonzero(sizes > 1)[:50]:
        rows = labels == c
        assert np.array_equal(lo[c], p[rows].min(0)) and np.array_equal(hi[c], p[rows].max(0))


@pytest.mark.parametrize("motion", ["drift", "affine"])
def test_smoke_members_follow_on_two_threads_as_on_one(motion):
    # above the layer's grain for the following passes (200 000 rows): two threads
    # really run, and the steps are bit for bit the one-thread steps
    from slodpy.slod.layer import _PARALLEL_MIN_FOLLOW

    n = _PARALLEL_MIN_FOLLOW + 20_000
    runs = []
    for workers in (1, 2):
        sim = slodpy.scenes.smoke(n=n, prefill=True, seed=3)
        sim.engine.nthreads = workers
        sim.slod = SLODParams(512, 1.0, velocity_ratio=0.3, relative_angle=60.0,
                              rest_speed=0.1, motion=motion)
        for _ in range(3):
            sim.step()
        runs.append(_sorted_state(sim))
    for a, b in zip(runs[0], runs[1], strict=True):
        assert np.array_equal(a, b)
