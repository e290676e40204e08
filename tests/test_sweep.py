"""Sweeps: grid expansion, known-answer errors, executor independence, HDF5 round trip."""

import concurrent.futures as cf
import multiprocessing

import h5py
import numpy as np
import pytest

import slodpy
from slodpy import metrics as M
from slodpy.sweep import (
    TIMING_COLUMNS,
    SerialExecutor,
    SweepResult,
    ballistic_scene,
    expand_grid,
    read_sweep,
    set_attributes,
    sweep,
)

G, DT, STEPS, EVERY = 9.81, 1 / 60, 20, 5
INTEGRATORS = {"engine.integrator": ["verlet", "euler"]}


def _same(a, b, skip=()):
    assert a.keys() == b.keys()
    for k in a:
        if k in skip:
            continue
        va, vb = a[k], b[k]
        if isinstance(va, float) and np.isnan(va):
            assert isinstance(vb, float) and np.isnan(vb), k
        else:
            assert va == vb, k


def _integrator_sweep(tmp_path, executor, name, **kw):
    return sweep(ballistic_scene, INTEGRATORS, steps=STEPS, n=48, seed=3, executor=executor,
                 apply=set_attributes, snapshot_every=EVERY, out=tmp_path / f"{name}.h5",
                 progress=False, **kw)


def test_expand_grid():
    assert expand_grid({"a": [1, 2], "b": ["x", "y", "z"]}) == [
        {"a": 1, "b": "x"}, {"a": 1, "b": "y"}, {"a": 1, "b": "z"},
        {"a": 2, "b": "x"}, {"a": 2, "b": "y"}, {"a": 2, "b": "z"}]
    assert expand_grid([{"a": 1}, {"b": 2}]) == [{"a": 1}, {"b": 2}]
    assert expand_grid({"a": np.array([1, 2])}) == [{"a": 1}, {"a": 2}]
    with pytest.raises(ValueError, match="empty"):
        expand_grid({"a": []})
    with pytest.raises(TypeError, match="list of values"):
        expand_grid({"a": 3})
    with pytest.raises(TypeError, match="grid must be"):
        expand_grid(5)


def test_known_error_of_symplectic_euler_against_verlet(tmp_path):
    """Under uniform gravity verlet is exact; symplectic Euler lags by g dt t / 2."""
    res = _integrator_sweep(tmp_path, SerialExecutor(), "serial")
    verlet, euler = res.rows
    assert verlet["engine.integrator"] == "verlet" and euler["engine.integrator"] == "euler"
    for key in ("pos_rms", "pos_max", "density_l1", "com_max", "momentum_drift", "energy_drift"):
        assert verlet[key] == 0.0, key
    t = np.arange(EVERY, STEPS + 1, EVERY) * DT
    shift = G * DT * t / 2  # every particle, all in the -z direction (none reaches the ground)
    assert euler["pos_max"] == pytest.approx(shift[-1], rel=1e-9)
    assert euler["pos_rms"] == pytest.approx(np.sqrt(np.mean(shift**2)), rel=1e-9)
    assert euler["com_max"] == pytest.approx(shift[-1], rel=1e-9)
    assert euler["matched_fraction"] == 1.0
    # the table is what metrics.compare says about the kept logs
    direct = M.compare(res.reference["log"], euler["log"])
    for k, v in direct.items():
        if k not in TIMING_COLUMNS:
            assert euler[k] == pytest.approx(v, nan_ok=True), k


def test_process_pool_equals_serial(tmp_path):
    serial = _integrator_sweep(tmp_path, SerialExecutor(), "serial")
    ctx = multiprocessing.get_context("spawn")
    with cf.ProcessPoolExecutor(max_workers=2, mp_context=ctx) as pool:
        pooled = _integrator_sweep(tmp_path, pool, "pool")
    assert serial.columns == pooled.columns
    for a, b in zip(serial.rows, pooled.rows, strict=True):
        _same(a, b, skip=set(TIMING_COLUMNS) | {"log"})
    # with a deterministic clock even the timing columns agree, whoever runs the tasks
    c1 = _integrator_sweep(tmp_path, SerialExecutor(), "c1", clock=slodpy.CostModelClock)
    c2 = _integrator_sweep(tmp_path, None, "c2", clock=slodpy.CostModelClock)  # default pool
    for a, b in zip(c1.rows, c2.rows, strict=True):
        _same(a, b, skip={"log"})
        assert a["speedup"] == pytest.approx(1.0)  # same bodies stepped: same cost


def test_hdf5_round_trip_and_markdown(tmp_path):
    res = _integrator_sweep(tmp_path, SerialExecutor(), "rt")
    back = read_sweep(tmp_path / "rt.h5")
    assert back.param_names == ["engine.integrator"]
    assert back.meta == res.meta and back.reference == res.reference
    for a, b in zip(res.rows, back.rows, strict=True):
        _same(a, b)
    with h5py.File(tmp_path / "rt.h5") as f:
        np.testing.assert_array_equal(f["sweep/table/pos_max"][()], res.column("pos_max"))
    md = res.to_markdown()
    assert md.splitlines()[0].startswith("| engine.integrator | speedup")
    assert len(md.splitlines()) == 2 + len(res.rows)
    with pytest.raises(ValueError, match="not a readable"):
        (tmp_path / "junk.h5").write_bytes(b"junk")
        read_sweep(tmp_path / "junk.h5")


def test_pareto_front():
    rows = [{"speedup": 1.0, "pos_rms": 0.0}, {"speedup": 5.0, "pos_rms": 0.1},
            {"speedup": 4.0, "pos_rms": 0.2},  # dominated by the row above
            {"speedup": 10.0, "pos_rms": 0.5}, {"speedup": np.nan, "pos_rms": 0.0}]
    res = SweepResult(rows, [], {}, {})
    assert res.pareto_front() == [0, 1, 3]


def test_temporary_logs_are_removed_and_failures_named(tmp_path):
    res = sweep(ballistic_scene, [{"engine.integrator": "euler"}], steps=4, n=8,
                executor=SerialExecutor(), apply=set_attributes, progress=False)
    assert res.rows[0]["log"] == "" and res.reference["log"] == ""
    with pytest.raises(RuntimeError, match="no_such_thing"):
        sweep(ballistic_scene, [{"engine.no_such_thing": 1}], steps=4, n=8,
              executor=SerialExecutor(), apply=set_attributes, progress=False)
    with pytest.raises(ValueError, match="snapshot_every"):
        sweep(ballistic_scene, INTEGRATORS, steps=4, snapshot_every=5, executor=SerialExecutor())
    with pytest.raises(TypeError, match="executor"):
        sweep(ballistic_scene, INTEGRATORS, steps=4, executor="pool")


def test_slod_settings_sweep(tmp_path):
    slod = pytest.importorskip("slodpy.slod")
    if not hasattr(slod, "SLODParams"):
        pytest.skip("slodpy.slod.SLODParams is not merged yet (slod branch)")
    grid = {"max_cluster_size": [1, 8], "max_breadth": [0.5]}
    res = sweep(ballistic_scene, grid, steps=12, n=200, executor=SerialExecutor(),
                snapshot_every=4, progress=False, workdir=tmp_path, clock=slodpy.CostModelClock)
    one, eight = res.rows
    # max_cluster_size 1 is full detail bit for bit (the SLOD core's promise)
    for key in ("pos_rms", "pos_max", "density_l1", "com_max", "energy_drift"):
        assert one[key] == 0.0, key
    assert one["entity_ratio"] == pytest.approx(1.0)
    assert eight["entity_ratio"] > 1.0 and eight["speedup"] > 1.0  # fewer bodies stepped
    assert eight["matched_fraction"] == 1.0 and eight["pos_rms"] > 0
    assert eight["n_merges"] > 0


def test_sweep_reports_baselines_beside_the_settings(tmp_path):
    grid = [{"max_cluster_size": 8, "max_breadth": 0.5, "motion": m} for m in ("rigid", "drift")]
    res = sweep("galaxy", grid, steps=6, n=400, seed=1, executor=SerialExecutor(),
                out=tmp_path / "g.h5", snapshot_every=3)
    assert [r["baseline"] for r in res.rows] == ["", "", "frozen", "ballistic", "floor"]
    base = res.baselines("pos_rms")
    assert set(base) == {"frozen", "ballistic", "floor"}
    # what the baselines mean: the floor is ~0, a galaxy moves, and frozen is worst
    assert base["floor"] < 1e-6 < base["ballistic"] < base["frozen"]
    assert all(i < 2 for i in res.pareto_front())       # baselines have no speed
    md = res.to_markdown()
    assert "| frozen |" in md and "| ballistic |" in md
    back = read_sweep(tmp_path / "g.h5")
    assert back.baselines("pos_rms") == pytest.approx(base)
    fig = slodpy.figures.pareto(res)
    labels = [ln.get_label() for ln in fig.axes[0].lines]
    assert "frozen baseline" in labels and "SLOD, drift motion" in labels
    with pytest.raises(ValueError, match="baselines"):
        sweep("galaxy", grid, steps=2, n=50, baselines=("wobbly",), executor=SerialExecutor())
