"""Checkpoints: save, load in a fresh object, continue bit for bit; bad files; the CLI."""

import os

import h5py
import numpy as np
import pytest

import slodpy
from slodpy import scenes
from slodpy.checkpoint import CHECKPOINT_FORMAT
from slodpy.cli import main
from slodpy.simulation import CostModelClock
from slodpy.slod import FrameRateController, SLODParams
from slodpy.slod.error_budget import ErrorBudgetController


def _state(sim):
    """Every array and counter a continuation must reproduce (cluster labels under SLOD)."""
    p = sim.particles
    out = {"pos": p.pos, "vel": p.vel, "mass": p.mass, "ids": p.ids, "age": p.age,
           "lifetime": p.lifetime, "next_id": p.next_id, "t": sim.t, "step": sim.step_count,
           "slod": repr(sim.slod)}
    if sim.clusters is not None:
        out["labels"] = np.asarray(sim.clusters.labels)
        out["n_clusters"] = sim.clusters.n_clusters
    return out


def _same(a, b):
    assert a.keys() == b.keys()
    for k in a:
        if isinstance(a[k], np.ndarray):
            assert a[k].dtype == b[k].dtype, k
            assert np.array_equal(a[k], b[k]), k  # bit for bit (no NaN can appear here)
        else:
            assert a[k] == b[k], k


def _restart_matches(make, n, m, tmp_path, factory=None, check=None):
    """``make()`` run n + m steps straight against n steps, save, load, m steps."""
    straight = make()
    s1 = straight.run(n + m, progress=False)
    first = make()
    first.run(n, progress=False)
    path = tmp_path / "ck.h5"
    first.save(path)
    del first
    again = slodpy.load(path, factory=factory)
    s2 = again.run(m, progress=False)
    _same(_state(straight), _state(again))
    assert s1[n:] == s2  # every statistic of every step after the restart (cost-model clock)
    if check is not None:
        check(straight, again)
    if again.clusters is not None:
        p = again.particles
        again.clusters.check(p.pos, p.vel, p.mass)
    return straight, again


def _scene(name, slod=False, fps=None, **kw):
    def make():
        sim = scenes.build(name, **kw)
        scenes.configure_slod(sim, enabled=slod, target_fps=fps)
        sim.clock = CostModelClock(a=1e-6, b=2e-7, c=1e-4)
        return sim
    return make


SMALL = {"fountain": {"n": 600}, "streams": {"n": 600}, "smoke": {"n": 600},
         "galaxy": {"n": 400, "workers": 1}}


@pytest.mark.parametrize("name", sorted(SMALL))
def test_every_scene_restarts_bit_for_bit_at_full_detail(name, tmp_path):
    straight, _ = _restart_matches(_scene(name, **SMALL[name]), 25, 20, tmp_path)
    assert straight.particles.n > 0


@pytest.mark.parametrize("name", sorted(SMALL))
def test_every_scene_restarts_bit_for_bit_under_slod(name, tmp_path):
    straight, again = _restart_matches(_scene(name, slod=True, **SMALL[name]), 25, 20, tmp_path)
    assert again.clusters.n_clusters < again.particles.n  # clusters really formed


def test_prefilled_fountain_with_emission_and_deaths(tmp_path):
    straight, _ = _restart_matches(_scene("fountain", n=800, prefill=True), 40, 40, tmp_path)
    emitted = straight.emitters[0].emitted
    assert emitted > 0 and straight.particles.next_id > straight.particles.n  # some died


def _jet(slod, motion="rigid", integrator="verlet", d=3, reorder_every=0):
    up = np.eye(d)[-1]

    def make():
        p = slodpy.ParticleSet.empty(d)
        em = slodpy.ConeEmitter(0.1 * up, rate=1500.0, spread=25.0, speed=4.0, mass=1e-3,
                                lifetime=1.2, lifetime_jitter=0.3, seed=3,
                                bursts=[(0.2, 50), (0.5, 80)])
        forces = [slodpy.Gravity(-9.81 * up), slodpy.Drag(0.2, quadratic=True)]
        if d == 3:
            forces.append(slodpy.Turbulence(1.0, 0.5, seed=4))
        settings = None
        if slod:
            params = SLODParams(8, 0.3, velocity_ratio=0.5, relative_angle=40.0, motion=motion,
                                reorder_every=reorder_every)
            settings = slodpy.RegionSet(params)
            settings.add(slodpy.Region(slodpy.slod.Sphere(0.1 * up, 0.3), SLODParams(1, 0.2),
                                       "nozzle"))
        return slodpy.Simulation(p, forces=forces, colliders=[slodpy.Plane(up, 0.0,
                                                                          restitution=0.5)],
                                 emitters=[em], integrator=integrator, dt=1 / 60,
                                 clock=CostModelClock(a=1e-6), slod=settings)
    return make


@pytest.mark.parametrize("motion", ["rigid", "drift", "affine"])
def test_every_motion_mode_with_regions_and_colliders(motion, tmp_path):
    straight, again = _restart_matches(_jet(True, motion), 30, 30, tmp_path)
    assert again.clusters.n_clusters < again.particles.n  # clusters of several members
    assert again.particles.next_id > again.particles.n  # particles died (and were emitted)


def test_periodic_reorder_of_the_rows(tmp_path):
    # every 7 steps the rows are permuted so members lie together: the restart at step 30
    # falls between two reorders, whose count the layer carries
    _restart_matches(_jet(True, reorder_every=7), 30, 30, tmp_path)


@pytest.mark.parametrize("integrator", ["euler", "exact"])
def test_other_integrators(integrator, tmp_path):
    _restart_matches(_jet(False, integrator=integrator), 20, 20, tmp_path)


def test_two_dimensional_full_detail(tmp_path):
    _restart_matches(_jet(False, d=2), 20, 20, tmp_path)


def test_verlet_cache_survives_the_restart(tmp_path):
    # the galaxy's gravity is a velocity-independent general force: velocity Verlet caches
    # its closing acceleration; the restored run must reuse it as the straight one does
    sim = _scene("galaxy", n=300, workers=1)()
    sim.run(5, progress=False)
    assert sim.engine._cached is not None
    sim.save(tmp_path / "g.h5")
    again = slodpy.load(tmp_path / "g.h5")
    assert again.engine._cached is not None
    assert np.array_equal(again.engine._cached[2], sim.engine._cached[2])
    calls = []
    grav = again.forces[0]
    original = grav.accumulate

    def counting(*a, **k):
        calls.append(1)
        return original(*a, **k)

    grav.accumulate = counting
    again.step()
    assert len(calls) == 1  # the opening kick came from the cache, only the closing one ran


def test_carried_cache_survives_the_restart(tmp_path, monkeypatch):
    # drift clusters regroup every step and the engine carries its cache over to the new
    # clusters (lifted floor: these are a few hundred); the restart keeps the carried one
    import slodpy.slod.layer

    monkeypatch.setattr(slodpy.slod.layer, "_CARRY_MIN_BODIES", 0)

    def make():
        sim = scenes.build("galaxy", n=1200, workers=1)
        sim.slod = SLODParams(16, 0.3, velocity_ratio=0.01, relative_angle=180.0,
                              mass_ratio=float("inf"), motion="drift")
        sim.clock = CostModelClock(a=1e-6, b=2e-7, c=1e-4)
        return sim

    straight, again = _restart_matches(make, 8, 8, tmp_path)
    assert straight.engine.carries >= 8 and again.engine.carries >= 4


def test_frame_rate_controller_state(tmp_path):
    def check(a, b):
        ca = [h for h in a._hooks if isinstance(h, FrameRateController)][0]
        cb = [h for h in b._hooks if isinstance(h, FrameRateController)][0]
        assert ca.n_changes == cb.n_changes and ca.n_changes > 0
        assert ca.settings == cb.settings
    _restart_matches(_scene("smoke", slod=True, fps=400.0, n=2000, prefill=True), 30, 30,
                     tmp_path, check=check)


def test_auto_slod_state(tmp_path):
    def check(a, b):
        assert a.auto.decisions == b.auto.decisions and a.auto.decisions
        assert b.auto in b._hooks
    _restart_matches(_scene("fountain", slod="auto", n=1500, prefill=True), 15, 30, tmp_path,
                     check=check)


def test_error_budget_controller_state(tmp_path):
    def make():
        sim = scenes.build("smoke", n=1500, seed=0, prefill=True)
        sim.slod = SLODParams(256, 1.5, velocity_ratio=0.3, relative_angle=60.0,
                              rest_speed=0.1)
        sim.clock = CostModelClock(a=1e-6)
        sim.add_hook(ErrorBudgetController(0.5, window=5, bounds={"max_breadth": (0.1, 2.0)}))
        return sim

    def check(a, b):
        assert a._hooks[0].estimates == b._hooks[0].estimates
        assert a._hooks[0].history == b._hooks[0].history
    _restart_matches(make, 20, 30, tmp_path, check=check)


def test_shared_objects_stay_shared(tmp_path):
    sim = _scene("fountain", slod="auto", fps=100.0, n=300)()
    sim.run(3, progress=False)
    sim.save(tmp_path / "c.h5")
    again = slodpy.load(tmp_path / "c.h5")
    assert again._hooks[0] is again.auto
    assert again.auto.controller is not None
    assert again.particles is not None
    if again._slod is not None:
        assert again._slod.particles is again.particles


def test_checkpoint_is_plain_hdf5_without_pickles(tmp_path):
    sim = _jet(True)()
    sim.run(10, progress=False)
    sim.save(tmp_path / "p.h5")
    with h5py.File(tmp_path / "p.h5", "r") as f:
        assert f.attrs["format"] == "slodpy-checkpoint"
        assert f.attrs["format_version"] == CHECKPOINT_FORMAT
        assert f.attrs["slodpy_version"] == slodpy.__version__
        assert f.attrs["commit"]
        kinds = set()
        f.visititems(lambda k, o: kinds.add(o.dtype.kind) if isinstance(o, h5py.Dataset)
                     else None)
        assert kinds <= set("biuf")  # numbers only: no object or opaque (pickled) data
        text = f["state.json"][()].tobytes().decode()
    assert "\"__generator__\":\"PCG64\"" in text  # generators as their plain state dict
    assert "pickle" not in text


def test_recorder_is_not_state(tmp_path):
    sim = _scene("fountain", n=200)()
    rec = slodpy.Recorder(tmp_path / "log.h5")
    sim.add_hook(rec)
    sim.run(3, progress=False)
    sim.save(tmp_path / "r.h5")
    rec.close()
    again = slodpy.load(tmp_path / "r.h5")
    assert again._hooks == []


# -- user classes ------------------------------------------------------------------------------

class Pulse(slodpy.Force):
    """A user force with mutable state: a kick that grows by a random amount each call."""

    has_general = True

    def __init__(self, seed):
        self.rng = np.random.default_rng(seed)
        self.level = 0.0

    def accumulate(self, pos, vel, mass, t, out):
        self.level += self.rng.uniform(0.0, 0.01)
        out[:, 0] += self.level

    def state_dict(self):
        return {"rng": self.rng.bit_generator.state, "level": self.level}

    def load_state_dict(self, state):
        self.rng.bit_generator.state = state["rng"]
        self.level = state["level"]


def _user_sim():
    p = slodpy.ParticleSet(np.random.default_rng(1).normal(size=(50, 3)))
    return slodpy.Simulation(p, forces=[slodpy.Gravity(), Pulse(5)], integrator="euler",
                             clock=CostModelClock())


def test_user_class_needs_the_factory(tmp_path):
    sim = _user_sim()
    sim.run(5, progress=False)
    sim.save(tmp_path / "u.h5")
    with pytest.raises(ValueError, match=r"Pulse.*factory"):
        slodpy.load(tmp_path / "u.h5")
    _restart_matches(_user_sim, 10, 10, tmp_path, factory=_user_sim)


def test_factory_that_differs_is_refused(tmp_path):
    sim = _user_sim()
    sim.run(2, progress=False)
    sim.save(tmp_path / "u.h5")

    def other():
        s = _user_sim()
        s.engine.forces = [slodpy.Gravity()]
        return s
    with pytest.raises(ValueError, match=r"forces\[1\]"):
        slodpy.load(tmp_path / "u.h5", factory=other)


# -- bad files -----------------------------------------------------------------------------------

@pytest.fixture
def saved(tmp_path):
    sim = _jet(False)()
    sim.run(10, progress=False)
    path = tmp_path / "good.h5"
    sim.save(path)
    return path


def test_other_format_version_is_named(saved):
    with h5py.File(saved, "r+") as f:
        f.attrs["format_version"] = CHECKPOINT_FORMAT + 1
    with pytest.raises(ValueError, match=r"good\.h5.*format 2.*newer"):
        slodpy.load(saved)


def test_not_a_checkpoint(tmp_path, saved):
    log = tmp_path / "log.h5"
    slodpy.Recorder(log).close()
    with pytest.raises(ValueError, match=r"log\.h5.*not a slodpy checkpoint"):
        slodpy.load(log)
    text = tmp_path / "x.h5"
    text.write_text("hello")
    with pytest.raises(ValueError, match=r"x\.h5.*not a readable HDF5"):
        slodpy.load(text)
    with pytest.raises(FileNotFoundError):
        slodpy.load(tmp_path / "missing.h5")


@pytest.mark.parametrize("keep", [0.1, 0.5, 0.9, 0.99])
def test_truncated_file(saved, keep):
    data = saved.read_bytes()
    saved.write_bytes(data[: int(len(data) * keep)])
    with pytest.raises(ValueError, match=r"good\.h5"):
        slodpy.load(saved)


def test_corrupt_array_is_detected(saved):
    with h5py.File(saved, "r") as f:
        ds = f["arrays"]["a0"]
        offset = ds.id.get_offset() if ds.chunks is None else None
        info = ds.id.get_chunk_info(0) if ds.chunks is not None else None
    pos = offset if offset is not None else info.byte_offset
    data = bytearray(saved.read_bytes())
    data[pos + 3] ^= 0xFF
    saved.write_bytes(bytes(data))
    with pytest.raises(ValueError, match=r"good\.h5.*corrupt"):
        slodpy.load(saved)


def test_corrupt_state_is_detected(saved):
    with h5py.File(saved, "r") as f:
        pos = f["state.json"].id.get_chunk_info(0).byte_offset
    data = bytearray(saved.read_bytes())
    data[pos + 10] ^= 0x01
    saved.write_bytes(bytes(data))
    with pytest.raises(ValueError, match=r"good\.h5.*corrupt"):
        slodpy.load(saved)


def test_save_validates_and_does_not_leave_partial_files(tmp_path):
    with pytest.raises(TypeError, match="sim"):
        slodpy.checkpoint.save(object(), tmp_path / "x.h5")
    assert os.listdir(tmp_path) == []
    with pytest.raises(TypeError, match="factory"):
        slodpy.load(tmp_path / "x.h5", factory=3)


# -- the command line ---------------------------------------------------------------------------

def _log_stats(path):
    log = slodpy.read_log(path)
    stats = {k: v for k, v in log.stats.items() if k != "wall_time"}  # the real clock
    snaps = [(s.step, s["pos"], s["ids"]) for s in log.snapshots]
    return stats, snaps


@pytest.mark.parametrize("slod", [[], ["--slod"]])
def test_cli_checkpoints_and_resume_give_the_same_outputs(tmp_path, slod, capsys):
    base = ["run", "fountain", "--n", "400", "--seed", "2", "--no-progress",
            "--snapshot-every", "5", *slod]
    straight, split = tmp_path / "straight", tmp_path / "split"
    straight.mkdir()  # split/ is made by the command (the log's folder)
    assert main([*base, "--steps", "30", "--log", str(straight / "log.h5"),
                 "--checkpoint-every", "10"]) == 0
    assert sorted(os.listdir(straight)) == ["checkpoint-000000010.h5", "checkpoint-000000020.h5",
                                            "checkpoint-000000030.h5", "log.h5"]
    # the interrupted run: it went on to step 27 after its last checkpoint, then died
    assert main([*base, "--steps", "27", "--log", str(split / "log.h5"),
                 "--checkpoint-every", "10"]) == 0
    assert main(["resume", str(split / "checkpoint-000000020.h5"), "--steps", "10",
                 "--no-progress"]) == 0
    assert "resumed" in capsys.readouterr().out
    a_stats, a_snaps = _log_stats(straight / "log.h5")
    b_stats, b_snaps = _log_stats(split / "log.h5")
    assert a_stats.keys() == b_stats.keys()
    for k in a_stats:
        assert np.array_equal(a_stats[k], b_stats[k], equal_nan=True), k
    assert len(a_stats["step"]) == 30 and len(a_snaps) == len(b_snaps) == 6
    for (sa, pa, ia), (sb, pb, ib) in zip(a_snaps, b_snaps, strict=True):
        assert sa == sb and np.array_equal(pa, pb) and np.array_equal(ia, ib)
    end_a = slodpy.load(straight / "checkpoint-000000030.h5")
    end_b = slodpy.load(split / "checkpoint-000000030.h5")
    _same(_state(end_a), _state(end_b))


def test_cli_checkpoints_into_out_folder(tmp_path):
    out = tmp_path / "ck"
    assert main(["run", "smoke", "--n", "200", "--steps", "7", "--checkpoint-every", "3",
                 "--out", str(out), "--no-progress"]) == 0
    assert sorted(os.listdir(out)) == ["checkpoint-000000003.h5", "checkpoint-000000006.h5",
                                       "checkpoint-000000007.h5"]
    assert main(["resume", str(out / "checkpoint-000000007.h5"), "--steps", "2",
                 "--no-progress"]) == 0
    assert slodpy.load(out / "checkpoint-000000009.h5").step_count == 9


@pytest.mark.parametrize("argv, words", [
    (["resume"], "CHECKPOINT"),
    (["resume", "x.h5"], "--steps"),
    (["resume", "missing.h5", "--steps", "3"], "no checkpoint"),
    (["resume", "text.h5", "--steps", "3"], "not a readable HDF5"),
    (["resume", "plain.h5", "--steps", "3"], "not written by 'slodpy run"),
    (["resume", "plain.h5", "--steps", "-1"], "--steps must be >= 0"),
    (["run", "fountain", "--checkpoint-every", "0"], "--checkpoint-every must be >= 1"),
    (["run", "fountain", "--checkpoint-every", "x"], "must be an integer"),
    (["run", "fountain", "--out", "d"], "needs --checkpoint-every"),
])
def test_cli_wrong_arguments_one_line_and_nonzero(tmp_path, monkeypatch, capsys, argv, words):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "text.h5").write_text("not hdf5")
    sim = _jet(False)()
    sim.save(tmp_path / "plain.h5")
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse's own errors
        code = exc.code
    err = capsys.readouterr().err
    assert code != 0
    assert words in err and err.count("\n") == 1, err


# -- logs --------------------------------------------------------------------------------------

def test_log_carries_version_and_commit(tmp_path):
    slodpy.Recorder(tmp_path / "a.h5").close()
    log = slodpy.read_log(tmp_path / "a.h5")
    assert log.attrs["slodpy_version"] == slodpy.__version__
    assert log.attrs["commit"] == slodpy.log.provenance()["commit"]


def test_log_of_a_newer_format_says_so(tmp_path):
    path = tmp_path / "new.h5"
    slodpy.Recorder(path).close()
    with h5py.File(path, "r+") as f:
        f.attrs["format"] = slodpy.log.LOG_FORMAT + 1
    with pytest.raises(ValueError, match=r"new\.h5.*format 2.*newer slodpy.*upgrade"):
        slodpy.read_log(path)
    with pytest.raises(ValueError, match="newer"):
        slodpy.Recorder(path, resume_at=0)


def test_recorder_resume_keeps_the_first_steps_only(tmp_path):
    path = tmp_path / "r.h5"
    sim = _jet(True)()
    with slodpy.Recorder(path, snapshot_every=4) as rec:
        sim.add_hook(rec)
        sim.run(12, progress=False)
    full = slodpy.read_log(path)
    with slodpy.Recorder(path, resume_at=6) as rec:
        pass
    cut = slodpy.read_log(path)
    assert cut.n_steps == 6 and [s.step for s in cut.snapshots] == [4]
    for k in cut.stats:
        assert np.array_equal(cut.stats[k], full.stats[k][:6], equal_nan=True)
    for k in cut.series:
        assert np.array_equal(cut.series[k], full.series[k][:6], equal_nan=True)
    assert cut.attrs["resumed_at"] == "[6]"
    with pytest.raises(ValueError, match="fewer than"):
        slodpy.Recorder(path, resume_at=7)


def test_result_files_carry_commit_and_version(tmp_path):
    import json

    from slodpy.sweep import SweepResult, read_sweep

    table = SweepResult([{"a": 1, "err": 0.5}], ["a"], reference={}, meta={"scene": "x"})
    table.save(tmp_path / "t.h5")
    with h5py.File(tmp_path / "t.h5", "r") as f:
        prov = json.loads(f["sweep"].attrs["provenance"])
    assert prov["slodpy"] == slodpy.__version__ and prov["commit"]
    assert read_sweep(tmp_path / "t.h5").meta == {"scene": "x"}  # the round trip unchanged


def test_unsupported_value_inside_a_slodpy_object_is_named(tmp_path):
    sim = _jet(False)()
    sim.emitters[0].note = open  # a builtin function: nothing a file can hold
    with pytest.raises(TypeError, match=r"emitters\[0\].*builtin"):
        sim.save(tmp_path / "x.h5")
    assert os.listdir(tmp_path) == []


def test_extra_attributes_of_the_simulation_are_kept(tmp_path):
    sim = _jet(False)()
    sim.note = {"run": "a", "values": np.arange(3.0)}
    sim.run(3, progress=False)
    sim.save(tmp_path / "x.h5")
    again = slodpy.load(tmp_path / "x.h5")
    assert again.note["run"] == "a" and np.array_equal(again.note["values"], np.arange(3.0))
    assert slodpy.checkpoint.read_info(tmp_path / "x.h5")["step"] == 3


def test_values_round_trip_exactly(tmp_path):
    from slodpy.particles import Removal

    sim = _jet(False)()
    rm = Removal(np.arange(2), np.arange(1), np.arange(1) + 5, 3, np.zeros((2, 3)),
                 np.ones((2, 3)), np.full(2, 0.5))
    odd = {"nan": float("nan"), "inf": -np.inf, "f32": np.float32(0.1), "i8": np.int8(-3),
           "big": 2 ** 100, "tuple_keys": {(1, "a"): [1, 2]}, "__dunder": 1, "removal": rm,
           "ro": np.arange(4.0), "empty": np.zeros((0, 3)), "gen": np.random.default_rng(9)}
    odd["ro"].setflags(write=False)
    odd["gen"].random(3)
    sim.odd = odd
    sim.save(tmp_path / "v.h5")
    back = slodpy.load(tmp_path / "v.h5").odd
    assert np.isnan(back["nan"]) and back["inf"] == -np.inf
    assert type(back["f32"]) is np.float32 and back["f32"] == np.float32(0.1)
    assert type(back["i8"]) is np.int8 and back["big"] == 2 ** 100
    assert back["tuple_keys"] == {(1, "a"): [1, 2]} and back["__dunder"] == 1
    assert isinstance(back["removal"], Removal) and back["removal"].n == 3
    assert np.array_equal(back["removal"].dead_mass, rm.dead_mass)
    assert not back["ro"].flags.writeable and back["empty"].shape == (0, 3)
    assert np.array_equal(back["gen"].random(5), odd["gen"].random(5))


def test_user_state_dict_with_unstorable_values_is_named(tmp_path):
    class Odd(Pulse):
        def state_dict(self):
            return {"f": print}
    sim = _user_sim()
    sim.engine.forces[1] = Odd(1)
    with pytest.raises(TypeError, match=r"Odd.state_dict\(\).*builtin"):
        sim.save(tmp_path / "x.h5")
