"""HDF5 logs: schema round trip, back-filling, lazy snapshots, crash safety."""

import os
import signal
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import slodpy
from slodpy.log import Recorder, read_log


def _sim(rng, n=50):
    p = slodpy.ParticleSet(rng.normal(size=(n, 3)) + [0, 0, 2], rng.normal(size=(n, 3)))
    return slodpy.Simulation(p, [slodpy.Gravity()], [slodpy.Plane()], dt=0.01)


def test_round_trip_stats_attrs_and_snapshots(tmp_path, rng):
    path = tmp_path / "run.h5"
    sim = _sim(rng)
    with Recorder(path, scene="unit", params={"n": 50, "nested": {"a": [1, 2]}}, seed=7,
                  snapshot_every=4) as rec:
        sim.add_hook(rec)
        stats = sim.run(10, progress=False)
    log = read_log(path)
    assert log.n_steps == 10
    assert log.scene == "unit" and log.attrs["seed"] == 7
    assert log.params == {"n": 50, "nested": {"a": [1, 2]}}
    assert log.attrs["slodpy_version"] == slodpy.__version__
    for name in ("step", "time", "wall_time", "n_particles", "n_entities"):
        np.testing.assert_array_equal(log.stats[name], [s[name] for s in stats])
    assert log.stats["step"].dtype == np.int64
    assert [s.step for s in log.snapshots] == [4, 8]
    # the last snapshot is the state after step 8: replay to check its content
    sim2 = _sim(np.random.default_rng(12345))
    sim2.run(8, progress=False)
    snap = log.snapshots[1]
    np.testing.assert_array_equal(snap["pos"], sim2.particles.pos)
    np.testing.assert_array_equal(snap.ids, sim2.particles.ids)


def test_stats_that_appear_late_or_go_missing_are_filled(tmp_path):
    with Recorder(tmp_path / "x.h5") as rec:
        rec.record({"step": 1, "a": 1.5})
        rec.record({"step": 2, "b": 3})
        rec.record({"step": 3, "a": 2.5, "b": 4})
    log = read_log(tmp_path / "x.h5")
    np.testing.assert_array_equal(log.stats["step"], [1, 2, 3])
    np.testing.assert_array_equal(log.stats["a"], [1.5, np.nan, 2.5])
    np.testing.assert_array_equal(log.stats["b"], [-1, 3, 4])


def test_bad_arguments(tmp_path):
    with pytest.raises(ValueError, match="snapshot_every"):
        Recorder(tmp_path / "y.h5", snapshot_every=-1)
    with pytest.raises(FileNotFoundError):
        read_log(tmp_path / "missing.h5")
    (tmp_path / "junk.h5").write_bytes(b"not hdf5")
    with pytest.raises(ValueError, match="not a readable slodpy HDF5 log"):
        read_log(tmp_path / "junk.h5")


@pytest.mark.skipif(sys.platform == "win32", reason="SIGKILL is POSIX")
def test_sigkill_leaves_a_readable_log(tmp_path):
    """A writer killed without warning leaves every flushed step readable."""
    path = tmp_path / "killed.h5"
    script = textwrap.dedent(f"""
        import numpy as np, slodpy, sys
        from slodpy.log import Recorder
        p = slodpy.ParticleSet(np.random.default_rng(0).normal(size=(200, 3)))
        sim = slodpy.Simulation(p, [slodpy.Gravity()], [slodpy.Plane()])
        rec = Recorder({str(path)!r}, scene="kill", snapshot_every=3)
        sim.add_hook(rec)
        while True:
            sim.step()
            if sim.step_count == 30:
                print("ready", flush=True)
    """)
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True,
                            cwd=tmp_path)
    try:
        assert proc.stdout.readline().strip() == "ready"
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(timeout=60)
        proc.stdout.close()
    log = read_log(path)
    assert log.n_steps >= 30
    steps = log.stats["step"]
    np.testing.assert_array_equal(steps, np.arange(1, len(steps) + 1))
    assert len(log.snapshots) >= 10
    assert log.snapshots[-1]["pos"].shape == (200, 3)
