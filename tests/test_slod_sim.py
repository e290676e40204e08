"""SLOD inside Simulation: exactness at size 1, conservation, colliders, live parameter changes."""

import numpy as np
import pytest

import slodpy
from slodpy.slod import SLODParams


class JetEmitter:
    """A seeded nozzle: ``rate`` particles per step, upward jet with spread."""

    def __init__(self, seed, rate=30, d=3, lifetime=0.6):
        self.rng = np.random.default_rng(seed)
        self.rate, self.d, self.lifetime = rate, d, lifetime

    def generate(self, t, dt):
        m = self.rate
        pos = self.rng.normal(0.0, 0.02, (m, self.d))
        vel = self.rng.normal(0.0, 0.3, (m, self.d))
        vel[:, -1] += 5.0
        life = self.lifetime * self.rng.uniform(0.5, 1.0, m)
        return pos, vel, self.rng.uniform(0.8, 1.2, m), life


def _fountain(slod, seed=7, quadratic=False, d=3, rate=30, lifetime=0.6):
    up = np.eye(d)[-1]
    p = slodpy.ParticleSet.empty(d)
    drag = slodpy.Drag(0.4, quadratic=quadratic)
    return slodpy.Simulation(
        p, forces=[slodpy.Gravity(-9.81 * up), drag],
        colliders=[slodpy.Plane(normal=up, offset=-0.3, restitution=0.4, friction=0.2)],
        emitters=[JetEmitter(seed, rate=rate, d=d, lifetime=lifetime)], dt=1 / 60, slod=slod)


@pytest.mark.parametrize("quadratic", [False, True])
def test_size_one_is_full_detail_bit_for_bit(quadratic):
    # lifetimes up to 1.5 s: particles are born, bounce on the plane and die
    full = _fountain(None, quadratic=quadratic, lifetime=1.5)
    slod = _fountain(SLODParams(1, 0.2), quadratic=quadratic, lifetime=1.5)
    hits = kills = 0
    for _ in range(150):
        a = full.step()
        b = slod.step()
        assert a["n_particles"] == b["n_particles"] == b["n_clusters"]
        assert a["n_collisions"] == b["n_collisions"]
        hits += b["n_collisions"]
        kills += b["n_killed"]
    assert hits > 0 and kills > 0
    pf, ps = full.particles, slod.particles
    assert np.array_equal(pf.ids, ps.ids)
    assert np.array_equal(pf.pos, ps.pos)
    assert np.array_equal(pf.vel, ps.vel)
    slod.clusters.check(ps.pos, ps.vel, ps.mass)


def test_fountain_under_slod_keeps_invariants_and_colliders():
    sim = _fountain(SLODParams(6, 0.15, relative_angle=40.0), lifetime=2.5)
    plane = sim.colliders[0]
    merges = splits = 0
    for _ in range(80):
        s = sim.step()
        p = sim.particles
        assert not plane.inside(p.pos).any()
        merges += s["n_merges"]
        splits += s["n_splits"]
        assert {"n_clusters", "n_moves", "n_merges", "n_splits"} <= set(s)
    sim.clusters.check(p.pos, p.vel, p.mass)
    assert s["n_entities"] < s["n_particles"]
    assert merges > 0 and splits > 0


def _static_cloud(rng, n=600, d=3, moving=False):
    pos = rng.uniform(-1, 1, (n, d))
    vel = np.tile(rng.normal(0, 1, d), (n, 1)) if moving else np.zeros((n, d))
    vel += rng.normal(0, 1e-3, (n, d))
    return slodpy.ParticleSet(pos, vel, rng.uniform(0.5, 2.0, n))


@pytest.mark.parametrize("refresh", [1, 16])
def test_no_forces_conserve_mass_momentum_and_uniform_com(rng, refresh):
    p = _static_cloud(rng, moving=True)
    p.set_state(vel=p.vel + rng.normal(0, 0.3, p.vel.shape))
    sim = slodpy.Simulation(p, dt=0.05, slod=SLODParams(4, 0.4, relative_angle=90,
                                                         velocity_ratio=0.2,
                                                         com_refresh=refresh))
    m0, q0, c0 = p.total_mass(), p.momentum(), p.center_of_mass()
    scale_q = float((p.mass * np.linalg.norm(p.vel, axis=1)).sum())
    scale_x = float(np.abs(p.pos).max()) + 1.0
    merges = splits = 0
    schedule = {10: SLODParams(2, 0.4), 20: SLODParams(8, 0.6, relative_angle=180,
                                                        velocity_ratio=0.05),
                30: SLODParams(3, 0.2)}
    for k in range(1, 41):
        if k in schedule:
            sim.slod = schedule[k]
        s = sim.step()
        merges += s["n_merges"]
        splits += s["n_splits"]
        t = sim.t
        assert p.total_mass() == pytest.approx(m0, rel=1e-12)
        assert np.abs(p.momentum() - q0).max() <= 1e-12 * scale_q
        assert np.abs(p.center_of_mass() - (c0 + q0 / m0 * t)).max() <= 1e-12 * scale_x
    sim.clusters.check(p.pos, p.vel, p.mass)
    assert merges > 0 and splits > 0


def test_uniform_gravity_follows_full_detail(rng):
    base = _static_cloud(rng, moving=True)
    base.set_state(vel=base.vel + rng.normal(0, 0.5, base.vel.shape))
    full = slodpy.Simulation(base.copy(), [slodpy.Gravity()], dt=0.02)
    sim = slodpy.Simulation(base.copy(), [slodpy.Gravity()], dt=0.02,
                            slod=SLODParams(8, 0.5, relative_angle=120, velocity_ratio=0.1))
    for _ in range(50):
        full.step()
        sim.step()
    a, b = full.particles, sim.particles
    assert sim.clusters.n_clusters < b.n
    sx = float(np.abs(a.pos).max())
    sq = float((a.mass * np.linalg.norm(a.vel, axis=1)).sum())
    assert np.abs(a.center_of_mass() - b.center_of_mass()).max() <= 1e-12 * sx
    assert np.abs(a.momentum() - b.momentum()).max() <= 1e-12 * sq
    sim.clusters.check(b.pos, b.vel, b.mass)


def test_shared_velocity_cloud_moves_as_full_detail(rng):
    n = 500
    pos = rng.uniform(-1, 1, (n, 3))
    vel = np.tile([1.5, -0.5, 3.0], (n, 1))
    base = slodpy.ParticleSet(pos, vel, rng.uniform(0.5, 2.0, n))
    full = slodpy.Simulation(base.copy(), [slodpy.Gravity(), slodpy.Drag(0.3)], dt=0.02)
    sim = slodpy.Simulation(base.copy(), [slodpy.Gravity(), slodpy.Drag(0.3)], dt=0.02,
                            slod=SLODParams(16, 0.5))
    assert sim.clusters.sizes.max() > 4
    for _ in range(60):
        full.step()
        sim.step()
    a, b = full.particles, sim.particles
    assert np.abs(a.pos - b.pos).max() <= 1e-12 * float(np.abs(a.pos).max())
    assert np.abs(a.vel - b.vel).max() <= 1e-12 * float(np.abs(a.vel).max())


def test_com_refresh_changes_only_rounding(rng):
    # the stored centres are kept exact by construction: refreshing them from the
    # members every step or every 16 steps gives the same run up to rounding
    runs = []
    for refresh in (1, 16):
        sim = _fountain(SLODParams(8, 0.2, relative_angle=40.0, com_refresh=refresh),
                        lifetime=2.0)
        sim.forces.append(slodpy.Drag(0.2, quadratic=True))
        for _ in range(60):
            sim.step()
        runs.append(sim.particles)
    a, b = runs
    assert np.array_equal(a.ids, b.ids)
    assert np.abs(a.pos - b.pos).max() <= 1e-9 * max(1.0, float(np.abs(a.pos).max()))


@pytest.mark.parametrize("motion", ["rigid", "drift", "affine"])
def test_stored_centres_stay_exact_without_any_refresh(motion):
    # why the refresh can be rare: with none at all for 600 steps of births, bounces on
    # the plane, merges, splits and deaths, every stored centre of mass and velocity is
    # the members' own to rounding (recomputed here from scratch by bincount)
    sim = _fountain(SLODParams(8, 0.2, relative_angle=40.0, motion=motion,
                               com_refresh=10 ** 9), lifetime=2.0, rate=60)
    worst = 0.0
    for k in range(600):
        sim.step()
        if k % 50 == 49:
            p, idx = sim.particles, sim.clusters
            core = idx._core
            labels, su = core.slot_labels(), core.s_used
            m = np.bincount(labels, weights=p.mass, minlength=su)[idx.order]
            for arr, stored in ((p.pos, idx.com_pos), (p.vel, idx.com_vel)):
                exact = np.stack([np.bincount(labels, weights=p.mass * arr[:, j],
                                              minlength=su)[idx.order]
                                  for j in range(arr.shape[1])], axis=1) / m[:, None]
                scale = max(1.0, float(np.abs(arr).max()))
                worst = max(worst, float(np.abs(exact - stored).max()) / scale)
    assert sim.clusters.n_clusters < sim.particles.n  # clustered, not all singletons
    assert worst < 1e-12


def test_refine_and_coarsen_go_through_maintenance(rng):
    p = _static_cloud(rng)
    sim = slodpy.Simulation(p, dt=0.05, slod=SLODParams(4, 0.5, rest_speed=0.01))
    idx = sim.clusters
    sim.step()
    assert idx.sizes.max() == 4
    before = {tuple(idx.members(k)) for k in range(idx.n_clusters)}
    slots_before = idx.order.copy()
    sim.slod = SLODParams(2, 0.5, rest_speed=0.01)
    assert sim.clusters is idx  # the same index, not a new one
    idx.check(p.pos, p.vel, p.mass)
    assert idx.sizes.max() <= 2
    after = {tuple(idx.members(k)) for k in range(idx.n_clusters)}
    # clusters already within the new limit are not broken up (a split-off part
    # may join one); the others were split
    small = {m for m in before if len(m) <= 2}
    whole = {a for a in after if any(set(m) <= set(a) for m in small)}
    assert all(any(set(m) <= set(a) for a in whole) for m in small)
    assert sum(1 for m in small if m in after) >= len(small) // 2
    big = [m for m in before if len(m) > 2]
    assert big and all(sum(1 for a in after if set(a) & set(m)) >= 2 for m in big)
    assert np.isin(slots_before, idx.order).sum() >= len(small)
    s = sim.step()
    n2 = idx.n_clusters
    sim.slod = SLODParams(4, 0.5, rest_speed=0.01)  # static clusters merge again
    s = sim.step()
    idx.check(p.pos, p.vel, p.mass)
    assert idx.n_clusters < n2 and idx.sizes.max() <= 4
    assert s["max_cluster_size"] == 4


def test_kills_and_emits_between_steps(rng):
    p = slodpy.ParticleSet(rng.uniform(-1, 1, (300, 2)), rng.normal(0, 0.01, (300, 2)),
                           lifetime=rng.uniform(0.05, 1.0, 300))
    sim = slodpy.Simulation(p, [slodpy.Gravity(np.array([0.0, -1.0]))], dt=0.05,
                            emitters=[JetEmitter(3, rate=10, d=2, lifetime=0.5)],
                            slod=SLODParams(5, 0.3, rest_speed=0.5))
    killed = 0
    for _ in range(30):
        s = sim.step()
        killed += s["n_killed"]
        sim.clusters.check(p.pos, p.vel, p.mass)
        assert s["n_clusters"] == sim.clusters.n_clusters
    assert killed > 100


def test_settings_type_and_switch_off(rng):
    p = _static_cloud(rng, n=50)
    with pytest.raises(TypeError, match="SLODParams"):
        slodpy.Simulation(p, slod={"max_cluster_size": 3})
    sim = slodpy.Simulation(p, slod=SLODParams(3, 0.5))
    assert isinstance(sim.slod, SLODParams)
    sim.slod = None
    assert sim.clusters is None
    assert sim.step()["n_entities"] == 50


def test_regionset_gives_each_region_its_limits(rng):
    from slodpy.slod import Box, Region, RegionSet

    n = 3000
    pos = rng.uniform(-1.5, 1.5, (n, 3))
    vel = np.tile([0.6, 0.0, 0.0], (n, 1)) + rng.normal(0, 0.01, (n, 3))
    p = slodpy.ParticleSet(pos, vel)
    rs = RegionSet(SLODParams(16, 0.5, rest_speed=0.05),
                   [Region(Box([0.0, 0.0, 0.0], [0.5, 0.5, 0.5]), SLODParams(1, 0.5), "fine")])
    sim = slodpy.Simulation(p, dt=0.05, slod=rs)
    assert sim.slod is rs
    idx = sim.clusters
    for k in range(24):
        if k == 12:
            rs.move("fine", [0.8, 0.0, 0.0])
            sim.slod = rs  # same object, new version
        s = sim.step()
        idx.check(p.pos, p.vel, p.mass)
        reg = idx.region
        assert np.all(idx.sizes[reg == 1] == 1)  # full detail inside the region
        assert np.mean(reg == rs.assign(idx.com_pos)) > 0.95
    assert s["n_clusters"] < n and np.any(reg == 1) and np.any(reg == 0)
    assert idx.sizes[reg == 0].max() > 4
    assert sim._slod.log_series(s["step"])  # the regions' rows for the log


def test_merge_shift_stats_and_cell_boxes(rng):
    p = _static_cloud(rng, moving=True)
    p.set_state(vel=p.vel + rng.normal(0, 0.2, p.vel.shape))
    params = SLODParams(8, 0.5, relative_angle=90, velocity_ratio=0.2)
    sim = slodpy.Simulation(p, [slodpy.Gravity()], dt=0.05)
    sim.slod = SLODParams(2, 0.5, relative_angle=90, velocity_ratio=0.2)
    idx = sim.clusters
    idx.record_merges = True
    sim.slod = params  # coarsening: many merges, each logged
    sim.slod = SLODParams(2, 0.5, relative_angle=90, velocity_ratio=0.2)
    idx.merge_log.clear()
    sim.slod = params
    log = list(idx.merge_log)
    s = sim.step()  # the stats cover the merges since the previous step
    assert s["n_merges"] >= len(log) > 0
    shifts = [max(mk, mo) / (mk + mo) * np.linalg.norm(vk - vo) for mk, mo, vk, vo, _ in log]
    assert s["merge_dv_max"] >= max(shifts) * (1 - 1e-12)
    assert 0 <= s["merge_dv_mean"] <= s["merge_dv_max"]
    boxes = idx.cell_boxes()
    assert boxes.shape == (len(idx.cells()), 2, 3)
    com = idx.com_pos
    inside = np.all((com[:, None, :] >= boxes[None, :, 0]) & (com[:, None, :] < boxes[None, :, 1]),
                    axis=2)
    assert np.all(inside.sum(axis=1) >= 1)  # every CoM lies in a leaf box (boxes of one
    # grid cell and different mass bins may overlap)
