"""Baselines (frozen, ballistic, resolution floor) against what they must be, and the table."""

import numpy as np
import pytest

import slodpy
from slodpy import baselines as B
from slodpy import metrics as M


def _no_emission_scene(integrator="verlet", seed=0, n=400):
    """Particles in a force field with a floor, no emitter (so ballistic is x0 + v0 t)."""
    rng = np.random.default_rng(seed)
    p = slodpy.ParticleSet(rng.normal(size=(n, 3)) + [0, 0, 3], rng.normal(size=(n, 3)))
    sim = slodpy.Simulation(p, [slodpy.Gravity(), slodpy.Drag(0.3)], [slodpy.Plane()],
                            integrator=integrator, dt=0.02)
    sim.meta = {"scene": "drop", "seed": seed}
    return sim


@pytest.mark.parametrize("integrator", ["verlet", "exact", "euler"])
def test_ballistic_is_a_straight_line(integrator):
    start = _no_emission_scene(integrator).particles
    snaps = B.run(lambda **kw: _no_emission_scene(integrator, **kw), "ballistic", 50, [0, 20, 50])
    for s in snaps:
        assert s["kind"] == "ballistic"
        np.testing.assert_array_equal(s["ids"], start.ids)
        np.testing.assert_allclose(s["pos"], start.pos + start.vel * s["time"], rtol=1e-12,
                                   atol=1e-12)
        np.testing.assert_array_equal(s["vel"], start.vel)
    assert snaps[-1]["time"] == pytest.approx(1.0)
    # the full run, from the same builder, is not a straight line (gravity, drag, floor)
    full = B.run(lambda **kw: _no_emission_scene(integrator, **kw), "full", 50, [50])
    assert M.position_error(full, snaps[-1:])["rms"] > 0.5


def test_ballistic_with_emission_keeps_every_velocity():
    snaps = B.run("fountain", "ballistic", 40, [20, 40], n=600, prefill=True)
    a, b = snaps
    ia, ib = M.match_ids(a["ids"], b["ids"])
    assert len(ia) > 100
    np.testing.assert_array_equal(a["vel"][ia], b["vel"][ib])
    np.testing.assert_allclose(b["pos"][ib], a["pos"][ia] + a["vel"][ia] * (b["time"] - a["time"]),
                               rtol=1e-12, atol=1e-12)


def test_frozen_stays_at_the_start():
    sim = slodpy.scenes.build("galaxy", n=300, method="direct")
    snaps = B.run("galaxy", "frozen", 10, [0, 5, 10], n=300, method="direct")
    for s in snaps:
        assert s["kind"] == "frozen"
        np.testing.assert_array_equal(s["pos"], sim.particles.pos)
        np.testing.assert_array_equal(s["vel"], sim.particles.vel)  # the start's velocities


def test_frozen_particles_stay_where_they_were_emitted():
    # the emitter itself, stepped by hand, says where and how each particle was launched
    steps, dt = 30, 1 / 30
    em = slodpy.scenes.build("smoke", n=900).emitters[0]
    batches, t = [], 0.0
    for _ in range(steps):  # the clock summed as Simulation sums it
        batches.append(em.generate(t, dt))
        t += dt
    pos = np.concatenate([b[0] for b in batches if b is not None])
    vel = np.concatenate([b[1] for b in batches if b is not None])
    snaps = B.run("smoke", "frozen", steps, [10, 30], n=900)
    for s in snaps:
        assert len(s["ids"]) > 0
        np.testing.assert_array_equal(s["pos"], pos[s["ids"]])
        np.testing.assert_array_equal(s["vel"], vel[s["ids"]])
    assert len(snaps[-1]["ids"]) > len(snaps[0]["ids"])  # still emitting


def test_resolution_floor_of_the_galaxy_is_small_but_not_zero():
    kw = {"n": 800, "method": "direct"}
    ref = B.run("galaxy", "full", 40, [20, 40], **kw)
    floor = B.run("galaxy", "floor", 40, [20, 40], **kw)
    assert floor[0]["kind"] == "floor-perturb"
    moved = floor[0]["meta"]["floor_displacement"]
    assert 1e-9 < moved < 1e-7  # 1e-9 of a scene about 15 across
    ballistic = B.run("galaxy", "ballistic", 40, [20, 40], **kw)
    pe = M.position_error(ref, floor)
    assert 0 < pe["rms"] < 1e3 * moved
    assert pe["rms"] < 1e-4 * M.position_error(ref, ballistic)["rms"]
    # the same run twice is the same run: the floor is not noise of the code
    again = B.run("galaxy", "full", 40, [20, 40], **kw)
    assert M.position_error(ref, again)["rms"] == 0.0


def test_resolution_floor_of_smoke_comes_from_another_seed():
    kw = {"n": 3000, "prefill": True}
    ref = B.run("smoke", "full", 30, [30], **kw)
    perturbed = B.run("smoke", "floor", 30, [30], floor="perturb", **kw)
    seeded = B.run("smoke", "floor", 30, [30], **kw)  # auto: the scene emits
    frozen = B.run("smoke", "frozen", 30, [30], **kw)
    assert seeded[0]["kind"] == "floor-seed"
    assert seeded[0]["meta"]["floor_seed"] == 1_000_003
    bins = (4, 8)
    # a passive flow: a perturbed start is the reference at the metric's resolution
    assert M.robust_density_distance(ref, perturbed, bins=bins)["final"] == 0.0
    l1_seed = M.robust_density_distance(ref, seeded, bins=bins)["final"]
    l1_frozen = M.robust_density_distance(ref, frozen, bins=bins)["final"]
    assert 0 < l1_seed < 0.5 * l1_frozen
    rows = B.table(ref, {"floor": seeded}, metrics=["position", "density"])
    assert np.isnan(rows["floor"]["pos_rms"])  # other particles under the same ids
    assert rows["floor"]["density_l1_b8"] > 0
    # the seed floor keeps the reference's forces: with the same seed it is the reference
    same = B.run("smoke", "floor", 30, [30], floor_seed=0, **kw)
    assert M.robust_density_distance(ref, same, bins=bins)["final"] == 0.0


def test_table_of_the_reference_against_itself_is_zero_and_ranks_baselines():
    kw = {"n": 600, "method": "direct"}
    ref = B.run("galaxy", "full", 30, 15, **kw)
    runs = {"self": ref, "frozen": B.run("galaxy", "frozen", 30, 15, **kw),
            "ballistic": B.run("galaxy", "ballistic", 30, 15, **kw)}
    rows = B.table(ref, runs, scene="galaxy", options=B.metric_options("galaxy", **kw))
    for col in ("pos_rms", "density_l1", "lagrangian_rel", "lagrangian_rel_all",
                "lagrangian_rel_galaxies", "virial_rel", "energy_rel"):
        assert rows["self"][col] == 0.0, col
    assert rows["frozen"]["pos_rms"] > rows["ballistic"]["pos_rms"] > 0
    # without gravity each galaxy spreads: its own radii see it more than the pair's
    ball = rows["ballistic"]
    assert ball["lagrangian_rel"] == ball["lagrangian_rel_galaxies"] > ball["lagrangian_rel_all"]
    text = B.format_table(rows, ["pos_rms", "lagrangian_rel"])
    assert text.splitlines()[0] == "| run | pos_rms | lagrangian_rel |"
    assert "| self | 0 | 0 |" in text


def test_metric_options_read_the_scene():
    opts = B.metric_options("galaxy", n=100, softening=0.1)
    assert opts["softening"] == 0.1 and opts["G"] == 1.0
    np.testing.assert_array_equal(opts["labels"](np.array([0, 49, 50, 99])), [0, 0, 1, 1])
    terrain = B.metric_options("fountain")["ground"]
    sim = slodpy.scenes.build("fountain", n=0)
    xy = np.array([[0.5, -1.0], [2.0, 3.0]])
    np.testing.assert_array_equal(terrain(xy), sim.colliders[0].height(xy))
    assert B.metric_options("fountain", terrain=False)["ground"] == pytest.approx(-0.3)


def test_a_log_is_written_too(tmp_path):
    snaps = B.run("galaxy", "frozen", 6, [3, 6], n=200, method="direct",
                  path=tmp_path / "frozen.h5")
    log = slodpy.read_log(tmp_path / "frozen.h5")
    assert log.params["baseline"] == "frozen" and len(log.stats["step"]) == 6
    assert M.position_error(log, snaps)["rms"] == 0.0
    np.testing.assert_array_equal(log.snapshots[-1]["vel"], snaps[-1]["vel"])


def test_bad_input_is_named():
    with pytest.raises(ValueError, match="kind"):
        B.run("galaxy", "lazy", 5, n=10)
    with pytest.raises(ValueError, match="floor"):
        B.run("galaxy", "floor", 5, floor="maybe", n=10)
    with pytest.raises(ValueError, match="snapshot_steps"):
        B.run("galaxy", "full", 5, [9], n=10)
    with pytest.raises(ValueError, match="perturbation"):
        B.run("galaxy", "floor", 5, perturbation=-1.0, n=10)
    with pytest.raises(TypeError, match="scene"):
        B.run(42, "full", 5)
    with pytest.raises(ValueError, match="unknown scene"):
        B.run("volcano", "full", 5)
    ref = B.run("galaxy", "full", 2, n=10, method="direct")
    with pytest.raises(ValueError, match="unknown metric"):
        B.table(ref, {"a": ref}, metrics=["beauty"])
    with pytest.raises(TypeError, match="runs"):
        B.table(ref, [])


def test_baselines_do_not_depend_on_the_thread_count():
    # above the threading grain (2 x 32768 bodies), so a second thread really runs
    kw = {"n": 70_000, "prefill": True}
    for kind in ("ballistic", "frozen"):
        one = B.run("fountain", kind, 3, [3], workers=1, **kw)[0]
        two = B.run("fountain", kind, 3, [3], workers=2, **kw)[0]
        assert len(one["ids"]) > 65_536
        np.testing.assert_array_equal(one["ids"], two["ids"])
        np.testing.assert_array_equal(one["pos"], two["pos"])
        np.testing.assert_array_equal(one["vel"], two["vel"])


def test_a_slod_run_goes_through_the_same_door():
    # kind="full" runs the scene as its builder made it: here with SLOD switched on
    def slod_galaxy(**kw):
        sim = slodpy.scenes.build("galaxy", **kw)
        sim.slod = slodpy.SLODParams(1, 1.0)  # singletons: the full-detail run, bit for bit
        return sim

    kw = {"n": 300, "method": "direct"}
    ref = B.run("galaxy", "full", 10, [5, 10], **kw)
    slod = B.run(slod_galaxy, "full", 10, [5, 10], **kw)
    rows = B.table(ref, {"slod K=1": slod}, scene="galaxy",
                   options=B.metric_options("galaxy", **kw))
    assert rows["slod K=1"]["pos_rms"] == 0.0 and rows["slod K=1"]["lagrangian_rel"] == 0.0
