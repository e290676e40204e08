"""The cached closing acceleration carried over a regrouping of the bodies.

References: a fresh evaluation of the new body set (direct summation, exact to
rounding), the force's own ``accumulate`` on the changed rows, and whole SLOD
runs with the carry turned off.
"""

import numpy as np
import pytest

import slodpy
from slodpy.forces import Force, Turbulence
from slodpy.integrate import BodySet, Engine
from slodpy.nbody import NBodyGravity, accelerations
from slodpy.slod import SLODParams


def _regrouped(rng, n=300, d=3):
    """An old body set and a new one: most bodies kept, two merged into one, one
    split in two, one gone. Returns ``old, new, kept_old, kept_new``."""
    pos = rng.normal(size=(n, d))
    vel = rng.normal(size=(n, d))
    mass = rng.uniform(0.5, 2.0, n)
    size = rng.uniform(0.0, 0.2, n)
    old = BodySet(pos, vel, mass, size)
    keep = np.arange(4, n)
    m01 = mass[0] + mass[1]
    merged = (mass[0] * pos[0] + mass[1] * pos[1]) / m01
    split = pos[2] + np.array([[0.05] * d, [-0.05] * d])
    new_pos = np.concatenate([split[:1], pos[keep[:100]], [merged], pos[keep[100:]], split[1:]])
    new_mass = np.concatenate([[0.5 * mass[2]], mass[keep[:100]], [m01], mass[keep[100:]],
                               [0.5 * mass[2]]])
    new_size = np.concatenate([[0.03], size[keep[:100]], [0.25], size[keep[100:]], [0.04]])
    new = BodySet(new_pos, np.zeros_like(new_pos), new_mass, new_size)
    kept_new = np.concatenate([np.arange(1, 101), np.arange(102, 102 + keep.size - 100)])
    return old, new, keep, kept_new


def _changed(n, kept_new):
    keep = np.zeros(n, dtype=bool)
    keep[kept_new] = True
    return np.flatnonzero(~keep)


def _combine(acc_old, part, kept_old, kept_new, changed, n, d):
    correction, at_changed = part
    acc = np.empty((n, d))
    acc[kept_new] = acc_old[kept_old] + (0.0 if correction is None else correction)
    acc[changed] = at_changed
    return acc


def _field(force, bodies):
    out = np.zeros_like(bodies.pos)
    force.accumulate(bodies.pos, bodies.vel, bodies.mass, 0.0, out, body_size=bodies.size)
    return out


@pytest.mark.parametrize("d", [2, 3])
def test_nbody_carry_is_the_fresh_direct_evaluation(rng, d):
    grav = NBodyGravity(G=1.7, softening=0.01, method="direct", cluster_softening=0.8)
    old, new, kept_old, kept_new = _regrouped(rng, d=d)
    changed = _changed(len(new.mass), kept_new)
    part = grav.carry(old, new, kept_old, kept_new, changed, 0.0)
    assert part is not None
    got = _combine(_field(grav, old), part, kept_old, kept_new, changed, len(new.mass), d)
    want = _field(grav, new)
    err = np.linalg.norm(got - want, axis=1) / np.linalg.norm(want, axis=1)
    assert err.max() < 1e-12
    # the correction is what moved the kept bodies' field: without it they would be off
    stale = _field(grav, old)[kept_old]
    assert np.abs(stale - want[kept_new]).max() > 1e3 * np.abs(got - want).max()


@pytest.mark.parametrize("tree_for_the_changed", [False, True])
def test_nbody_carry_under_barnes_hut_is_as_good_as_a_fresh_walk(rng, tree_for_the_changed,
                                                                monkeypatch):
    if tree_for_the_changed:  # the changed bodies walked by the tree, not summed directly
        monkeypatch.setattr(slodpy.nbody, "_CARRY_DIRECT_PAIRS", 0)
    n = 4000
    pos = rng.normal(size=(n, 3))
    mass = rng.uniform(0.5, 2.0, n)
    size = np.zeros(n)
    old = BodySet(pos, np.zeros_like(pos), mass, size)
    # 40 bodies regrouped into 20 pairs merged at their centres of mass
    gone = np.arange(40)
    m = mass[0::2][:20] + mass[1::2][:20]
    merged = (mass[0:40:2, None] * pos[0:40:2] + mass[1:40:2, None] * pos[1:40:2]) / m[:, None]
    new = BodySet(np.concatenate([pos[40:], merged]), np.zeros((n - 20, 3)),
                  np.concatenate([mass[40:], m]), np.zeros(n - 20))
    kept_old = np.arange(40, n)
    kept_new = np.arange(n - 40)
    changed = np.arange(n - 40, n - 20)
    grav = NBodyGravity(theta=0.7, method="barnes-hut", cluster_softening=1.0, softening=0.01)
    part = grav.carry(old, new, kept_old, kept_new, changed, 0.0)
    assert part is not None and gone.size == 40
    got = _combine(_field(grav, old), part, kept_old, kept_new, changed, n - 20, 3)
    exact = accelerations(new.pos, new.mass, method="direct", softening=0.01)
    fresh = _field(grav, new)

    def err(a):
        return np.linalg.norm(a - exact, axis=1) / np.linalg.norm(exact, axis=1)

    assert np.percentile(err(got), 99) <= 1.2 * np.percentile(err(fresh), 99)
    assert err(got).max() < 0.05


def test_nbody_carry_refuses_when_a_fresh_evaluation_is_cheaper(rng):
    grav = NBodyGravity(method="direct")
    old, new, kept_old, kept_new = _regrouped(rng)
    # a third of the bodies kept: the direct pairs cost more than half a fresh sum
    few_old, few_new = kept_old[:100], kept_new[:100]
    assert grav.carry(old, new, few_old, few_new, _changed(len(new.mass), few_new), 0.0) is None
    one = BodySet(new.pos[:1], new.vel[:1], new.mass[:1], new.size[:1])
    assert grav.carry(old, one, kept_old[:0], kept_new[:0], np.arange(1), 0.0) is None


def test_external_field_carries_by_its_own_accumulate_on_the_changed_rows(rng):
    turb = Turbulence(2.0, 1.5, seed=3)
    old, new, kept_old, kept_new = _regrouped(rng)
    changed = _changed(len(new.mass), kept_new)
    correction, at_changed = turb.carry(old, new, kept_old, kept_new, changed, 0.4)
    assert correction is None
    want = np.zeros((changed.size, 3))
    turb.accumulate(new.pos[changed], new.vel[changed], new.mass[changed], 0.4, want,
                    body_size=new.size[changed])
    assert np.array_equal(at_changed, want)
    # a user's force is not assumed to be an external field
    assert Force().carry(old, new, kept_old, kept_new, changed, 0.4) is None


class _Pairwise(Force):
    """A general force of the other bodies (not an external field): never carried."""

    has_general = True
    velocity_dependent = False

    def accumulate(self, pos, vel, mass, t, out):
        out += pos.mean(axis=0) - pos


def test_engine_carries_only_its_own_key_and_forces_that_can(rng):
    old, new, kept_old, kept_new = _regrouped(rng)
    for force, carried in ((NBodyGravity(method="direct"), True), (_Pairwise(), False)):
        eng = Engine([force])
        pos, vel = old.pos.copy(), old.vel.copy()
        eng.step(pos, vel, old.mass, 0.0, 1e-3, cache_key="a")
        before = eng._cached
        moved = BodySet(pos, vel, old.mass, None)
        ahead = BodySet(np.concatenate([pos[kept_old], [pos[0]]]),
                        np.concatenate([vel[kept_old], [vel[0]]]),
                        np.concatenate([old.mass[kept_old], [old.mass[0]]]), None)
        keep = np.arange(kept_old.size)
        assert not eng.carry_cache("b", "c", moved, ahead, kept_old, keep, 1e-3)  # not its key
        assert eng.carry_cache("a", "c", moved, ahead, kept_old, keep, 1e-3) is carried
        if carried:
            assert eng._cached[0] == "c" and eng.carries == 1
            want = np.zeros_like(ahead.pos)
            force.accumulate(ahead.pos, ahead.vel, ahead.mass, 1e-3, want)
            assert np.allclose(eng._cached[2], want, rtol=1e-12, atol=1e-12 * np.abs(want).max())
        else:
            assert eng._cached is before and eng.carries == 0


def _galaxy_run(carry, steps=12, motion="drift", sized=True):
    sim = slodpy.scenes.build("galaxy", n=1500, seed=4, workers=1)
    grav = next(f for f in sim.engine.forces if isinstance(f, NBodyGravity))
    grav.method = "direct"
    if not sized:  # clusters as point masses: the carried field is then exact
        grav.cluster_softening = None
        grav.sized_bodies = False
    if not carry:
        grav.carry = lambda *args: None   # the instance's carry: never
    sim.slod = SLODParams(32, 0.4, velocity_ratio=0.01, relative_angle=180.0,
                          mass_ratio=float("inf"), motion=motion)
    calls = []
    accumulate = grav.accumulate

    def counted(pos, *args, **kw):
        calls.append(pos.shape[0])
        return accumulate(pos, *args, **kw)

    grav.accumulate = counted
    regrouped = 0
    for _ in range(steps):
        st = sim.step()
        regrouped += bool(st["n_merges"] or st["n_splits"])
    return sim, calls, regrouped


@pytest.mark.parametrize("sized", [False, True])
@pytest.mark.parametrize("motion", ["drift", "affine"])
def test_slod_run_with_the_carry_is_the_run_without_it(motion, sized, monkeypatch):
    # these ~900 clusters are under the layer's floor for a carry (a performance
    # choice: its bookkeeping would cost more than it saves): lift it
    monkeypatch.setattr(slodpy.slod.layer, "_CARRY_MIN_BODIES", 0)
    a, calls_a, regrouped = _galaxy_run(True, motion=motion, sized=sized)
    b, calls_b, _ = _galaxy_run(False, motion=motion, sized=sized)
    assert regrouped >= 6 and a.engine.carries >= 6 and b.engine.carries == 0
    # with it, one evaluation a step (and the first step's opening one); without it
    # every regrouping costs a second one (the last step's carry is not used)
    assert len(calls_a) == 12 + 1
    assert len(calls_b) - len(calls_a) >= a.engine.carries - 1
    pa, pb = a.particles, b.particles
    assert np.array_equal(pa.ids, pb.ids)
    # point clusters: the same run to rounding. Extended clusters: a kept cluster keeps
    # the softening (its size) of the evaluation it was carried from, as at any cache
    # hit (one evaluation for both kicks, as in plain velocity Verlet), where a fresh
    # evaluation takes the size its members' pass has grown since: a few parts in 1e5
    # over these 12 steps, against a SLOD error of parts in 1e2
    tol = 1e-10 if not sized else 1e-4
    assert np.abs(pa.pos - pb.pos).max() < tol * np.abs(pb.pos).max()
    assert np.abs(pa.vel - pb.vel).max() < tol * np.abs(pb.vel).max()
    # the momentum stays the engine's: summed over the stars it is that of the start
    start = slodpy.scenes.build("galaxy", n=1500, seed=4, workers=1).particles
    p0 = start.mass @ start.vel
    assert np.abs(p0 - pa.mass @ pa.vel).max() < 1e-12 * (start.mass @ np.abs(start.vel)).max()


def test_few_clusters_are_evaluated_afresh():
    sim, calls, regrouped = _galaxy_run(True, steps=6)
    assert regrouped and sim.stats["n_entities"] < slodpy.slod.layer._CARRY_MIN_BODIES
    assert sim.engine.carries == 0


def test_a_field_is_carried_over_regroupings_and_stays_the_same_run(monkeypatch):
    # an external field under velocity Verlet: the kept clusters' cached field, the new
    # ones evaluated alone; fields of a point (not sized), so the same run to rounding
    monkeypatch.setattr(slodpy.slod.layer, "_CARRY_MIN_BODIES", 0)
    runs = []
    for carry in (True, False):
        rng = np.random.default_rng(8)
        p = slodpy.ParticleSet(rng.normal(size=(3000, 3)), rng.normal(scale=0.5, size=(3000, 3)),
                               rng.uniform(0.5, 1.5, 3000))
        forces = [slodpy.Vortex([0.0, 0.0, 0.0], 1.5, axis=[0.0, 0.0, 1.0]),
                  slodpy.Attractor([0.0, 0.0, 0.0], 2.0, softening=0.3)]
        if not carry:
            for f in forces:
                f.carry = lambda *args: None
        sim = slodpy.Simulation(p, forces=forces, dt=0.01,
                                slod=SLODParams(16, 0.5, velocity_ratio=0.05,
                                                relative_angle=180, motion="drift"))
        for _ in range(10):
            sim.step()
        runs.append(sim)
    a, b = runs
    assert a.engine.carries >= 5 and b.engine.carries == 0
    assert np.array_equal(a.particles.ids, b.particles.ids)
    assert np.abs(a.particles.pos - b.particles.pos).max() < 1e-12
    assert np.abs(a.particles.vel - b.particles.vel).max() < 1e-12


@pytest.mark.parametrize("com_refresh", [256, 3])
def test_a_declined_carry_is_evaluated_ahead_with_the_same_bits(com_refresh, monkeypatch):
    # the carry declined at every regrouping: the next opening force is evaluated at the
    # end of the step that regrouped (Engine.prime_cache) instead of in the next step, and
    # the run is the run that evaluates it there, bit for bit. Before a step that refreshes
    # the centres of mass (every 3rd here) it is left to that step, which evaluates at the
    # refreshed centres
    monkeypatch.setattr(slodpy.slod.layer, "_CARRY_MIN_BODIES", 0)
    runs = []
    for ahead in (True, False):
        if not ahead:
            monkeypatch.setattr(slodpy.integrate.Engine, "prime_cache",
                                lambda self, key, bodies, t: False)
        sim = slodpy.scenes.build("galaxy", n=1500, seed=4, workers=1)
        grav = next(f for f in sim.engine.forces if isinstance(f, NBodyGravity))
        grav.carry = lambda *args: None  # never carried: every regrouping declines
        sim.slod = SLODParams(32, 0.4, velocity_ratio=0.01, relative_angle=180.0,
                              mass_ratio=float("inf"), motion="affine", com_refresh=com_refresh)
        calls = []
        accumulate = grav.accumulate

        def counted(pos, *args, _calls=calls, _acc=accumulate, **kw):
            _calls.append(pos.shape[0])
            return _acc(pos, *args, **kw)

        grav.accumulate = counted
        ready, regrouped = [], 0
        for _ in range(12):
            st = sim.step()
            core = sim._slod.index._core
            # does the cache hold what the next step's opening kick needs?
            ready.append(sim.engine._cached is not None
                         and sim.engine._cached[0] == ("slod", id(core), core.version))
            regrouped += bool(st["n_merges"] or st["n_splits"])
        runs.append((sim, calls, ready, regrouped))
    (a, calls_a, ready_a, regrouped), (b, calls_b, ready_b, _) = runs
    assert regrouped >= 6 and b.engine.primes == 0
    assert sum(ready_b) == 12 - regrouped  # declined: the next step evaluates afresh
    if com_refresh == 256:
        # every step ends ready: the next opening kick evaluates nothing, and each
        # regrouping's evaluation falls in its own step
        assert a.engine.primes == regrouped and all(ready_a)
    else:
        assert 0 < a.engine.primes < regrouped and sum(ready_a) < 12
    # the same work (plus the last step's evaluation ahead, which no step used) ...
    assert len(calls_a) - len(calls_b) in (0, 1)
    # ... and the same run, bit for bit
    pa, pb = a.particles, b.particles
    assert np.array_equal(pa.ids, pb.ids)
    assert np.array_equal(pa.pos, pb.pos) and np.array_equal(pa.vel, pb.vel)


def test_no_evaluation_ahead_when_the_bodies_will_change():
    # an emitter makes the next step's bodies others (and a death changes the version):
    # the layer leaves the evaluation to the next step
    sim = slodpy.scenes.build("galaxy", n=1500, seed=4, workers=1)
    sim.slod = SLODParams(32, 0.4, motion="affine")
    sim.step()
    layer = sim._slod
    core = layer.index._core
    key = ("slod", id(core), core.version)
    bodies = BodySet(np.zeros((4, 3)), np.zeros((4, 3)), np.ones(4), None)
    for static, k, primed in ((False, key, False), (True, ("slod", id(core), -1), False),
                              (True, key, True)):
        layer._declined = (k, bodies, 1.0)
        assert layer.settle(sim.engine, static) is primed
        assert layer._declined is None
    assert sim.engine._cached[0] == key and sim.engine.primes == 1
