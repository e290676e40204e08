"""Sweeps on dask.distributed, kept results and resuming, lost workers, ``slodpy sweep``."""

import concurrent.futures as cf
import json
import multiprocessing
import os
from concurrent.futures.process import BrokenProcessPool

import numpy as np
import pytest

from slodpy.cli import main
from slodpy.resumable import ResumableExecutor, run_sweep, worker_lost
from slodpy.sweep import (
    TIMING_COLUMNS,
    SerialExecutor,
    ballistic_scene,
    read_sweep,
    run_case,
    set_attributes,
    sweep,
)

INTEGRATORS = {"engine.integrator": ["verlet", "euler"]}
KW = {"steps": 16, "n": 40, "seed": 3, "apply": set_attributes, "snapshot_every": 4,
      "progress": False}


def _same_rows(a, b, skip=()):
    assert len(a.rows) == len(b.rows)
    for ra, rb in zip(a.rows, b.rows, strict=True):
        assert ra.keys() == rb.keys()
        for k in ra:
            if k in skip:
                continue
            va, vb = ra[k], rb[k]
            if isinstance(va, float) and np.isnan(va):
                assert np.isnan(vb), k
            else:
                assert va == vb, k


@pytest.fixture(scope="module")
def dask_client():
    distributed = pytest.importorskip(
        "distributed", reason="dask.distributed is absent: pip install 'slodpy[distributed]'")
    cluster = distributed.LocalCluster(n_workers=2, processes=True, threads_per_worker=1,
                                       dashboard_address=None, worker_dashboard_address=None)
    client = distributed.Client(cluster)
    try:
        yield client
    finally:
        client.close()
        cluster.close()


def test_dask_cluster_sweep_equals_serial(tmp_path, dask_client):
    serial = sweep(ballistic_scene, INTEGRATORS, executor=SerialExecutor(),
                   out=tmp_path / "serial.h5", **KW)
    assert len(dask_client.scheduler_info()["workers"]) == 2
    dasked = sweep(ballistic_scene, INTEGRATORS, executor=dask_client.get_executor(),
                   out=tmp_path / "dask.h5", **KW)
    assert serial.columns == dasked.columns
    _same_rows(serial, dasked, skip=set(TIMING_COLUMNS) | {"log"})
    # the tasks ran in the workers' processes, not here: the logs they wrote exist
    assert all(os.path.isfile(r["log"]) for r in dasked.rows)
    # the resumable wrapper over the cluster: a rerun is served wholly from the kept results
    cache = tmp_path / "done"
    first = ResumableExecutor(dask_client.get_executor(), cache)
    a = sweep(ballistic_scene, INTEGRATORS, executor=first, workdir=tmp_path / "w", **KW)
    again = ResumableExecutor(dask_client.get_executor(), cache)
    b = sweep(ballistic_scene, INTEGRATORS, executor=again, workdir=tmp_path / "w", **KW)
    assert first.reused == 0 and first.submitted == 1 + 2 * len(a.rows)
    assert again.submitted == 0 and again.reused == first.submitted
    _same_rows(a, b)  # kept results are exact, timing columns included


def test_rerun_skips_what_finished_and_redoes_what_did_not(tmp_path):
    cache = tmp_path / "done"
    # a sweep that dies on its second setting (a setting the simulation does not have)
    bad = [{"engine.integrator": "verlet"}, {"engine.no_such_thing": 1}]
    ex = ResumableExecutor(SerialExecutor(), cache)
    with pytest.raises(RuntimeError, match="no_such_thing"):
        sweep(ballistic_scene, bad, executor=ex, workdir=tmp_path / "w", **KW)
    assert len(ex.failures) == 1 and not ex.retried   # the task's own error: no retry
    kept = len(os.listdir(cache))
    # the reference and the first setting finished and were kept (and the first
    # setting's comparison too, if its result came in before the failure)
    assert kept in (2, 3)
    good = [{"engine.integrator": "verlet"}, {"engine.integrator": "euler"}]
    ex2 = ResumableExecutor(SerialExecutor(), cache)
    res = sweep(ballistic_scene, good, executor=ex2, workdir=tmp_path / "w", **KW)
    # what was kept is reused; setting 1 and the comparisons not kept are run
    assert ex2.reused == kept and ex2.submitted == 5 - kept
    fresh = sweep(ballistic_scene, good, executor=SerialExecutor(), workdir=tmp_path / "f", **KW)
    _same_rows(res, fresh, skip=set(TIMING_COLUMNS) | {"log"})
    assert res.rows[1]["pos_rms"] > 0 == res.rows[0]["pos_rms"]   # euler against verlet


def test_comparison_is_redone_when_its_log_was_rewritten(tmp_path):
    cache = tmp_path / "done"
    ex = ResumableExecutor(SerialExecutor(), cache)
    sweep(ballistic_scene, INTEGRATORS, executor=ex, workdir=tmp_path / "w", **KW)
    # forget setting 1's run (as if killed while it ran): it reruns, rewriting its log,
    # and so its comparison (keyed on the log's size and time) is redone too
    for name in os.listdir(cache):
        with open(cache / name, "rb") as f:
            import pickle

            value = pickle.load(f)
        if isinstance(value, dict) and str(value.get("log", "")).endswith("case_001.h5"):
            os.remove(cache / name)
    ex2 = ResumableExecutor(SerialExecutor(), cache)
    sweep(ballistic_scene, INTEGRATORS, executor=ex2, workdir=tmp_path / "w", **KW)
    assert ex2.submitted == 2 and ex2.reused == ex.submitted - 2


class _Flaky(cf.Executor):
    """Runs tasks in this process, but its first ``lose`` futures report a dead worker."""

    def __init__(self, lose):
        self.lose = lose

    def submit(self, fn, /, *args, **kwargs):
        fut = cf.Future()
        if self.lose > 0:
            self.lose -= 1
            fut.set_exception(BrokenProcessPool("a worker died"))
        else:
            fut.set_result(fn(*args, **kwargs))
        return fut


def test_lost_worker_is_retried_once_then_reported(tmp_path):
    assert worker_lost(BrokenProcessPool("x")) and not worker_lost(ValueError("x"))
    ex = ResumableExecutor(_Flaky(lose=1), tmp_path / "a")
    res = sweep(ballistic_scene, INTEGRATORS, executor=ex, **KW)
    assert len(ex.retried) == 1 and not ex.failures and len(res.rows) == 2
    # a worker that dies on the retry too: the failure is reported, not waited on
    ex = ResumableExecutor(_Flaky(lose=2), tmp_path / "b")
    with pytest.raises(RuntimeError, match="reference run failed: BrokenProcessPool"):
        sweep(ballistic_scene, INTEGRATORS, executor=ex, **KW)
    assert len(ex.retried) == 1 and len(ex.failures) == 1


def test_real_worker_death_on_a_process_pool(tmp_path):
    ctx = multiprocessing.get_context("spawn")

    def pool():
        return cf.ProcessPoolExecutor(max_workers=1, mp_context=ctx)

    first = pool()
    ex = ResumableExecutor(first, tmp_path / "c", make_inner=pool)
    try:
        fut = ex.submit(os._exit, 3)   # kills its worker, and the retry's worker
        with pytest.raises(BrokenProcessPool):
            fut.result(timeout=60)
        assert len(ex.retried) == 1 and len(ex.failures) == 1
        assert ex.inner is not first   # the broken pool was replaced
        # the replacement pools are healthy: a real task runs on them
        task = {"scene": ballistic_scene, "seed": 0, "n": 8, "steps": 2, "params": None,
                "apply": set_attributes, "clock": None, "snapshot_every": 1,
                "log": str(tmp_path / "r.h5")}
        assert ex.submit(run_case, task).result(timeout=60)["n_particles_final"] == 8
    finally:
        ex.shutdown()
        first.shutdown()


def test_validation(tmp_path):
    with pytest.raises(TypeError, match="inner"):
        ResumableExecutor("pool", tmp_path)
    with pytest.raises(ValueError, match="retries"):
        ResumableExecutor(SerialExecutor(), tmp_path, retries=-1)
    with pytest.raises(ValueError, match="workers"):
        run_sweep("galaxy", {"max_cluster_size": [8]}, out=tmp_path / "t.h5", steps=2,
                  workers=-1)
    with pytest.raises(TypeError, match="scene"):
        run_sweep(ballistic_scene, {"max_cluster_size": [8]}, out=tmp_path / "t.h5", steps=2)


def test_cli_sweep_writes_the_table_and_resumes(tmp_path, capsys):
    grid = tmp_path / "grid.json"
    grid.write_text(json.dumps({"max_cluster_size": [8], "max_breadth": [0.5],
                                "motion": ["rigid", "drift"]}))
    out = tmp_path / "table.h5"
    argv = ["sweep", "galaxy", "--grid", str(grid), "--out", str(out), "--steps", "4",
            "--n", "200", "--seed", "1", "--no-progress"]
    assert main(argv) == 0   # two local worker processes
    text = capsys.readouterr().out
    res = read_sweep(out)
    assert [r["baseline"] for r in res.rows] == ["", "", "frozen", "ballistic", "floor"]
    assert [r["motion"] for r in res.rows[:2]] == ["rigid", "drift"]
    assert "0 tasks reused" in text and "| frozen |" in text
    # the same against a fresh serial sweep: the pool changed nothing but the timings
    ref = sweep("galaxy", json.loads(grid.read_text()), steps=4, n=200, seed=1,
                executor=SerialExecutor(), workdir=tmp_path / "ref", progress=False)
    _same_rows(res, ref, skip=set(TIMING_COLUMNS) | {"log"})
    os.remove(out)   # the table is lost, the kept results are not: nothing runs again
    assert main(argv + ["--workers", "0"]) == 0
    assert "11 tasks reused from an earlier run, 0 submitted" in capsys.readouterr().out
    _same_rows(read_sweep(out), res)
    # errors: one line, exit code 2
    grid.write_text("{not json")
    assert main(argv) == 2
    assert "not valid JSON" in capsys.readouterr().err
    grid.write_text(json.dumps({"max_cluster_size": 8}))
    assert main(argv) == 2
    assert "must be a list" in capsys.readouterr().err


def test_cli_sweep_on_a_scheduler(tmp_path, dask_client, capsys):
    grid = tmp_path / "grid.json"
    grid.write_text(json.dumps([{"max_cluster_size": 8, "max_breadth": 0.5}]))
    out = tmp_path / "t.h5"
    argv = ["sweep", "galaxy", "--grid", str(grid), "--out", str(out), "--steps", "3",
            "--n", "150", "--no-progress", "--scheduler", dask_client.scheduler.address]
    assert main(argv) == 0
    assert "0 tasks reused from an earlier run, 9 submitted" in capsys.readouterr().out
    ref = sweep("galaxy", json.loads(grid.read_text()), steps=3, n=150,
                executor=SerialExecutor(), workdir=tmp_path / "ref", progress=False)
    _same_rows(read_sweep(out), ref, skip=set(TIMING_COLUMNS) | {"log"})


def test_a_killed_sweep_keeps_what_finished(tmp_path, capsys):
    import signal
    import subprocess
    import sys
    import time

    grid = tmp_path / "grid.json"
    grid.write_text(json.dumps({"max_cluster_size": [8, 16, 32], "max_breadth": [0.5]}))
    out = tmp_path / "t.h5"
    argv = ["sweep", "galaxy", "--grid", str(grid), "--out", str(out), "--steps", "8",
            "--n", "1000", "--workers", "0", "--no-progress"]
    done = tmp_path / "t_logs" / "done"
    proc = subprocess.Popen([sys.executable, "-m", "slodpy", *argv], cwd=tmp_path,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while not (done.is_dir() and any(p.suffix == ".pkl" for p in done.iterdir())):
            assert proc.poll() is None, "the sweep ended before it could be killed"
            assert time.monotonic() < deadline, "no task finished within 120 s"
            time.sleep(0.01)
        proc.send_signal(signal.SIGKILL)   # killed after its first task, mid-sweep
    finally:
        proc.wait(timeout=60)
    assert not out.exists()
    kept = sum(p.suffix == ".pkl" for p in done.iterdir())
    total = 1 + 2 * (3 + 3)   # reference, 3 settings and 3 baselines, each run and compared
    assert 1 <= kept < total
    assert main(argv) == 0
    assert f"{kept} tasks reused from an earlier run, {total - kept} submitted" in \
        capsys.readouterr().out
    ref = sweep("galaxy", json.loads(grid.read_text()), steps=8, n=1000,
                executor=SerialExecutor(), workdir=tmp_path / "ref", progress=False)
    _same_rows(read_sweep(out), ref, skip=set(TIMING_COLUMNS) | {"log"})


def test_a_kept_run_whose_log_is_gone_runs_again(tmp_path):
    cache = tmp_path / "done"
    ex = ResumableExecutor(SerialExecutor(), cache)
    sweep(ballistic_scene, INTEGRATORS, executor=ex, workdir=tmp_path / "w", **KW)
    os.remove(tmp_path / "w" / "case_000.h5")
    ex2 = ResumableExecutor(SerialExecutor(), cache)
    res = sweep(ballistic_scene, INTEGRATORS, executor=ex2, workdir=tmp_path / "w", **KW)
    assert ex2.submitted == 2 and os.path.isfile(res.rows[0]["log"])   # its run and compare
