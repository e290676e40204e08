"""slod="auto": SLOD where the measured costs say it pays, full detail elsewhere."""

import numpy as np
import pytest

from slodpy.particles import ParticleSet
from slodpy.simulation import Simulation
from slodpy.slod import Box, Region, RegionSet, SLODParams
from slodpy.slod.auto import AutoSLOD, default_settings


class SLODCostClock:
    """A deterministic clock: the engine costs ``a`` per body; SLOD adds ``b`` per particle.

    At full detail the bodies are the particles (``n_entities == n_particles``) and there is
    no bookkeeping; under SLOD every step pays ``b`` per particle on top of ``a`` per body.
    """

    def __init__(self, a, b):
        self.a, self.b = a, b
        self.now = 0.0

    def __call__(self):
        return self.now

    def account(self, n_entities, n_particles):
        slod = n_entities < n_particles
        self.now += self.a * n_entities + (self.b * n_particles if slod else 0.0)


def _blob(n=2000, seed=0):
    rng = np.random.default_rng(seed)
    pos = rng.uniform(0.0, 1.0, (n, 3))
    vel = np.tile([0.5, 0.0, 0.0], (n, 1)) + 1e-3 * rng.standard_normal((n, 3))
    return ParticleSet(pos, vel)


def _run(clock, settings, steps=120, **kw):
    auto = AutoSLOD(settings, probe=4, recheck=40, **kw)
    sim = Simulation(_blob(), dt=0.01, clock=clock, slod=auto)
    stats = sim.run(steps, progress=False)
    return sim, auto, stats


def test_declines_slod_where_bookkeeping_costs_more_than_the_engine_saves():
    # engine 1 us per body, SLOD bookkeeping 2 us per particle: SLOD can never pay
    clock = SLODCostClock(1e-6, 2e-6)
    sim, auto, stats = _run(clock, SLODParams(64, 0.5))
    assert sim.slod is None and not auto.slod_on
    full = [d for d in auto.decisions if d["choice"] == "full"]
    assert full and "pays" in full[0]["reason"]
    assert full[0]["full_s_per_particle"] == pytest.approx(1e-6)
    wall = np.array([s["wall_time"] for s in stats])
    n = sim.particles.n
    # never slower than full detail outside the probes, and the probes are rare
    on = np.array([s["auto_slod"] for s in stats])
    assert np.all(wall[on == 0] == pytest.approx(1e-6 * n))
    assert on.mean() <= 0.25
    assert np.median(wall[len(wall) // 2:]) <= 1.1 * 1e-6 * n
    # a declined decision doubles the time to the next probe
    probes = np.flatnonzero(np.diff(np.concatenate(([0], on))) == 1)
    assert len(probes) >= 2 and np.all(np.diff(probes) >= 40)


def test_takes_slod_where_it_pays_and_logs_why():
    clock = SLODCostClock(1e-6, 1e-8)
    sim, auto, stats = _run(clock, SLODParams(64, 0.5))
    assert auto.slod_on and sim.slod is not None
    last = auto.decisions[-1]
    assert last["choice"] == "slod" and "clusters" in last["reason"]
    late = np.array([s["wall_time"] for s in stats[-20:] if s["auto_probe"] == 0])
    assert np.median(late) < 0.5 * 1e-6 * sim.particles.n


def test_a_region_where_clusters_cannot_form_runs_at_full_detail():
    # the region "sparse" holds particles farther apart than its breadth: its clusters are
    # singletons, so SLOD's bookkeeping there is pure loss; the background pays
    rng = np.random.default_rng(2)
    dense = rng.uniform(0.0, 1.0, (2000, 3))
    sparse = rng.uniform(0.0, 1.0, (400, 3)) * 20.0 + [30.0, 0.0, 0.0]
    pos = np.vstack([dense, sparse])
    vel = np.tile([0.5, 0.0, 0.0], (len(pos), 1))
    rs = RegionSet(SLODParams(64, 0.5), [
        Region(Box([40.0, 10.0, 10.0], [15.0, 15.0, 15.0]), SLODParams(64, 0.01), "sparse")])
    auto = AutoSLOD(rs, probe=4, recheck=40)
    sim = Simulation(ParticleSet(pos, vel), dt=0.01, clock=SLODCostClock(1e-6, 1e-7),
                     slod=auto)
    sim.run(30, progress=False)
    by_region = {d["region"]: d for d in auto.decisions}
    assert by_region["background"]["choice"] == "slod"
    assert by_region["sparse"]["choice"] == "full"
    assert "does not pay" in by_region["sparse"]["reason"]
    assert rs.params_of("sparse").max_cluster_size == 1
    assert any("sparse: full" in line for line in auto.summary())


def test_slod_auto_string_and_default_settings():
    sim = Simulation(_blob(), dt=0.01, clock=SLODCostClock(1e-6, 1e-8), slod="auto")
    assert sim.auto is not None and sim.slod is None  # it starts with a full-detail probe
    sim.run(12, progress=False)
    assert sim.slod is not None
    p = default_settings(_blob())
    assert p.max_cluster_size == 64 and 0.0 < p.max_breadth < 0.1
    with pytest.raises(ValueError, match="auto"):
        Simulation(_blob(), slod="fast")
    with pytest.raises(ValueError):
        AutoSLOD(probe=1)
    with pytest.raises(ValueError):
        AutoSLOD(margin=1.5)
    with pytest.raises(TypeError):
        AutoSLOD(controller=3)


def test_cli_slod_auto_reports_its_decisions(capsys):
    from slodpy.cli import main

    code = main(["run", "fountain", "--n", "2000", "--steps", "30", "--slod", "auto",
                 "--no-progress"])
    out = capsys.readouterr().out
    assert code == 0
    assert "auto: background:" in out and "ns/" in out


def test_cli_slod_rejects_other_values(capsys):
    from slodpy.cli import main

    with pytest.raises(SystemExit):
        main(["run", "fountain", "--n", "100", "--slod", "fast"])
    assert "auto" in capsys.readouterr().err


class OverheadClock(SLODCostClock):
    """:class:`SLODCostClock` plus a fixed cost per step (the step's Python overhead)."""

    def __init__(self, a, b, c0):
        super().__init__(a, b)
        self.c0 = c0

    def account(self, n_entities, n_particles):
        super().account(n_entities, n_particles)
        self.now += self.c0


def _growing(clock, regrow, steps=160):
    """A dense blob (clusters pay) joined by far-apart singletons (they do not)."""
    from slodpy.emitters import BoxEmitter

    emit = BoxEmitter([-500.0, -500.0, -500.0], [500.0, 500.0, 500.0], rate=2000.0,
                      spread=180.0, seed=3)
    # confirm=recheck: no early confirmation of the first decision, so the rule under test
    # (a fresh decision at a doubling) is the only one that can undo it
    auto = AutoSLOD(SLODParams(64, 0.5), probe=4, recheck=1000, max_recheck=1000,
                    regrow=regrow, confirm=1000)
    sim = Simulation(_blob(400), dt=0.01, clock=clock, slod=auto, emitters=[emit])
    return sim, auto, sim.run(steps, progress=False)


def test_a_growing_scene_is_decided_afresh_when_its_size_has_doubled():
    # at 400 particles the fixed cost per step (2 ms) dwarfs the per-particle costs, so the
    # full-detail cost per particle measured there (6 us) is no guide to 3 000 particles
    # (1.7 us); SLOD pays on the blob, and stops paying as singletons join it
    a, b, c0 = 1e-6, 2e-7, 2e-3
    sim, auto, stats = _growing(OverheadClock(a, b, c0), regrow=2.0)
    first = auto.decisions[0]
    assert first["choice"] == "slod" and first["particles"] < 800
    later = [d for d in auto.decisions if d["step"] > first["step"]]
    assert later and later[-1]["choice"] == "full"
    assert later[0]["particles"] >= 2 * first["particles"]  # re-decided at the doubling
    assert not auto.slod_on
    tail = stats[-20:]
    full_cost = np.array([c0 + a * s["n_particles"] for s in tail])
    assert np.all(np.array([s["wall_time"] for s in tail]) == pytest.approx(full_cost))
    # without the rule (regrow huge) the stale cost keeps it under SLOD, slower
    sim2, auto2, stats2 = _growing(OverheadClock(a, b, c0), regrow=1e9)
    assert auto2.slod_on
    wall2 = np.array([s["wall_time"] for s in stats2[-20:]])
    assert np.median(wall2 / full_cost) > 1.05


class BusyStartClock(SLODCostClock):
    """:class:`SLODCostClock` whose first ``busy`` steps take ``slow`` times as long (a
    machine busy with something else while the run starts)."""

    def __init__(self, a, b, busy, slow):
        super().__init__(a, b)
        self.busy, self.slow, self.steps = busy, slow, 0

    def account(self, n_entities, n_particles):
        before = self.now
        super().account(n_entities, n_particles)
        self.steps += 1
        if self.steps <= self.busy:
            self.now = before + self.slow * (self.now - before)


def _busy_start(confirm, steps=160):
    # full detail 1 us a particle, SLOD a little over 1.25x that (bookkeeping 1.25 us a
    # particle plus the engine on the clusters); the full-detail probe (the first 5 steps)
    # ran at 2x, so SLOD looks about 0.63x as dear when it is decided, and the guard
    # (which compares against that probe) never fires
    clock = BusyStartClock(1e-6, 1.25e-6, busy=5, slow=2.0)
    auto = AutoSLOD(SLODParams(64, 0.5), probe=4, recheck=200, confirm=confirm)
    sim = Simulation(_blob(), dt=0.01, clock=clock, slod=auto)
    return sim, auto, sim.run(steps, progress=False)


def test_a_switch_to_slod_is_confirmed_by_fresh_probes():
    sim, auto, stats = _busy_start(confirm=None)
    assert auto.confirm == 16  # 4 probes
    first, later = auto.decisions[0], auto.decisions[1:]
    assert first["choice"] == "slod"
    assert first["full_s_per_particle"] == pytest.approx(2e-6)  # the busy probe
    # confirmed from new probes one confirm interval later: full detail, at its true cost
    assert later and later[0]["choice"] == "full" and later[0]["step"] <= first["step"] + 30
    assert later[0]["full_s_per_particle"] == pytest.approx(1e-6)
    assert not auto.slod_on
    n = sim.particles.n
    tail = np.array([s["wall_time"] for s in stats[-60:]])
    assert np.all(tail == pytest.approx(1e-6 * n))
    # without the confirmation the unlucky probe stands until the recheck, over 1.25x slower
    sim2, auto2, stats2 = _busy_start(confirm=200)
    assert auto2.slod_on and len(auto2.decisions) == 1
    tail2 = np.array([s["wall_time"] for s in stats2[-60:]])
    assert np.median(tail2) > 1.2 * 1e-6 * n


def test_confirm_is_validated():
    with pytest.raises(ValueError, match="confirm"):
        AutoSLOD(probe=8, confirm=8)
    with pytest.raises(ValueError, match="confirm"):
        AutoSLOD(recheck=100, confirm=101)
    with pytest.raises(TypeError, match="confirm"):
        AutoSLOD(confirm=2.5)
    assert AutoSLOD(probe=8, recheck=20).confirm == 20


def test_regrow_must_exceed_one():
    with pytest.raises(ValueError, match="regrow"):
        AutoSLOD(regrow=1.0)
    with pytest.raises(TypeError, match="regrow"):
        AutoSLOD(regrow="2")
