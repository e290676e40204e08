"""Figures: each one from a tiny log is a non-empty PNG of the expected size, and a PDF."""

import json
import types

import h5py
import numpy as np
import pytest
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.image import imread
from matplotlib.patches import Circle, Rectangle

import slodpy
from slodpy import figures as F
from slodpy.log import Recorder, read_log
from slodpy.sweep import SweepResult, ballistic_scene

N, STEPS, EVERY = 120, 24, 6
# RegionSet.log_rows layout: step, id, priority, kind (1 box), d, centre, extents, size, breadth
BOX = [np.nan, 1, 0, 1, 3, 0.0, 0.0, 3.0, 1.0, 1.0, 2.0, 4.0, 0.5]  # half-extents (1, 1, 2)
BACKGROUND = [np.nan, 0, 0, 0, 3, 0, 0, 0, 0, 0, 0, 16.0, 2.0]    # no shape: not drawn
# the short layout: kind (1 sphere), centre, radius, size, breadth
BALL = [1.0, 1.0, 0.0, 2.0, 0.75, 2.0, 0.25]


class _FakeSLOD:
    """Stands in for a SLOD simulation: what the Recorder reads, with known values."""

    def __init__(self, rng):
        pos = rng.normal(size=(N, 3)) + [0, 0, 2]
        self.particles = types.SimpleNamespace(pos=pos, vel=np.zeros_like(pos),
                                               ids=np.arange(N), mass=np.ones(N), n=N)
        self.clusters = types.SimpleNamespace(labels=np.arange(N) // 4)
        self.step_count, self.t = 0, 0.0

    def log_series(self):
        return {"region.near": BOX, "region.background": BACKGROUND, "region/ball": BALL}

    def step(self, k):
        self.step_count, self.t = k, k / 60
        size = 4 if k <= STEPS // 2 else 2  # the controller halves the max cluster size
        self.clusters.labels = np.arange(N) // size
        self.particles.pos[:, 0] += 0.01
        return {"step": k, "time": self.t, "wall_time": 1 / 30 + 1e-3 * np.sin(k),
                "n_particles": N, "n_entities": N // size, "n_emitted": 0, "n_killed": 0,
                "n_collisions": 0, "n_clusters": N // size, "n_moves": 1, "n_merges": 2,
                "n_splits": 1, "ctrl_max_cluster_size": float(size), "ctrl_max_breadth": 0.5,
                "ctrl_mean_frame_time": 1 / 30, "target_frame_time": 1 / 30,
                "target_fps": 30.0}


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    d = tmp_path_factory.mktemp("logs")
    sim = ballistic_scene(seed=1, n=N)
    sim.clock = slodpy.CostModelClock(a=1e-5, c=1e-3)
    with Recorder(d / "full.h5", scene="unit", snapshot_every=EVERY) as rec:
        sim.add_hook(rec)
        sim.run(STEPS, progress=False)
    fake = _FakeSLOD(np.random.default_rng(2))
    with Recorder(d / "slod.h5", scene="unit", snapshot_every=EVERY) as rec:
        for k in range(1, STEPS + 1):
            rec.record(fake.step(k), sim=fake)
    with h5py.File(d / "slod.h5", "a") as f:  # grid cells / kd leaves of the last snapshot
        last = sorted(f["snapshots"])[-1]
        f["snapshots"][last].create_dataset(
            "cells", data=np.array([[[-1, -1, 0], [0, 1, 2]], [[0, -1, 0], [1, 1, 2]]], float))
    return {"full": d / "full.h5", "slod": d / "slod.h5", "dir": d}


def _check_image(paths_or_stem, width, height):
    stem = str(paths_or_stem)
    img = imread(stem + ".png")
    assert img.shape[:2] == (height, width)
    rgb = img[..., :3]
    assert rgb.std() > 0.01 and (rgb < 0.5).any()  # something dark was drawn on white
    with open(stem + ".pdf", "rb") as fh:
        head = fh.read(5)
    assert head == b"%PDF-"


def test_log_schema_round_trip_with_region_series(logs):
    lg = read_log(logs["slod"])
    assert lg.n_steps == STEPS and len(lg.snapshots) == STEPS // EVERY
    np.testing.assert_array_equal(lg.series["region.near"], np.tile(BOX, (STEPS, 1)))
    np.testing.assert_array_equal(lg.series["region/ball"], np.tile(BALL, (STEPS, 1)))
    np.testing.assert_array_equal(lg.snapshots[0]["labels"], np.arange(N) // 4)
    assert lg.stats["ctrl_max_cluster_size"][-1] == 2.0
    assert F.run_kind(lg) == "controlled" and F.run_kind(logs["full"]) == "full"


def test_frame_rate_and_frame_time(logs, tmp_path):
    fig = F.frame_rate({"full detail": logs["full"], "SLOD + controller": logs["slod"]},
                       out=tmp_path / "fr")
    assert isinstance(fig, Figure)
    _check_image(tmp_path / "fr", 960, 600)
    ax = fig.axes[0]
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert labels == ["full detail", "SLOD + controller", "target (30 frames/s)"]
    # the controlled line is drawn in the controlled colour, the target from the log's stat
    assert ax.lines[1].get_color() == F.PALETTE["controlled"]
    assert ax.lines[2].get_ydata()[0] == pytest.approx(30.0)
    assert ax.get_xlabel() == "simulated time (s)" and "frames/s" in ax.get_ylabel()
    F.frame_time_vs_particles([logs["full"], logs["slod"]], out=tmp_path / "ft.png")
    _check_image(tmp_path / "ft", 960, 600)


def test_clusters_and_params(logs, tmp_path):
    fig = F.clusters_and_params(logs["slod"], out=tmp_path / "cl")
    _check_image(tmp_path / "cl", 960, 840)
    size_line = [ln for ln in fig.axes[1].lines if ln.get_label() == "max cluster size"][0]
    np.testing.assert_array_equal(size_line.get_ydata(), [4.0] * 12 + [2.0] * 12)
    F.clusters_and_params(logs["full"], out=tmp_path / "cl_full")  # no controller: still draws
    _check_image(tmp_path / "cl_full", 960, 840)


def test_region_snapshot_draws_regions_and_cells(logs, tmp_path):
    fig = F.region_snapshot(logs["slod"], out=tmp_path / "rg")
    _check_image(tmp_path / "rg", 960, 720)
    ax = fig.axes[0]
    rects = [p for p in ax.patches if isinstance(p, Rectangle)]
    circles = [p for p in ax.patches if isinstance(p, Circle)]
    assert len(rects) == 1 and len(circles) == 1
    assert rects[0].get_xy() == (-1.0, 1.0) and rects[0].get_width() == 2.0  # x, z projection
    assert rects[0].get_height() == 4.0
    assert circles[0].center == (1.0, 2.0) and circles[0].radius == 0.75
    cells = [c for c in ax.collections if isinstance(c, LineCollection)]
    assert len(cells) == 1 and len(cells[0].get_segments()) == 2
    assert "60 clusters" in ax.get_title()  # 120 particles, max size 2 at the last step
    with pytest.raises(ValueError, match="out of range"):
        F.region_snapshot(logs["slod"], index=99)


def test_maintenance_sequence(logs, tmp_path):
    fig = F.maintenance_sequence(logs["slod"], out=tmp_path / "mt")
    width, height = fig.get_size_inches() * 150
    assert width == pytest.approx((2.2 * 4 + 0.6) * 150)  # four panels in one row
    _check_image(tmp_path / "mt", round(width), round(height))
    titles = [ax.get_title() for ax in fig.axes if ax.get_visible()]
    assert titles[0].startswith("step 6, max size 4") and "30 clusters" in titles[0]
    assert titles[-1].startswith("step 24, max size 2") and "60 clusters" in titles[-1]
    fig = F.maintenance_sequence(logs["slod"], steps=[12, 18], ncols=2)
    assert sum(ax.get_visible() for ax in fig.axes) == 2
    with pytest.raises(ValueError, match="no snapshot at steps"):
        F.maintenance_sequence(logs["slod"], steps=[5])


def test_pareto(tmp_path):
    rows = [{"max_cluster_size": m, "speedup": s, "pos_rms": e}
            for m, s, e in ((2, 2.0, 0.01), (4, 5.0, 0.05), (8, 4.0, 0.2), (16, 30.0, 0.4))]
    res = SweepResult(rows, ["max_cluster_size"], {}, {"scene": "unit", "n": 1000})
    res.save(tmp_path / "sw.h5")
    fig = F.pareto(tmp_path / "sw.h5", out=tmp_path / "pa")
    _check_image(tmp_path / "pa", 960, 600)
    front = [ln for ln in fig.axes[0].lines if ln.get_label() == "Pareto front"][0]
    np.testing.assert_array_equal(front.get_xdata(), [2.0, 5.0, 30.0])


def test_nbody_accuracy_reads_tolerant_json(tmp_path):
    (tmp_path / "theta.json").write_text(json.dumps(
        {"N": 1000, "results": [{"theta": t, "p99": 1e-3 * t**2, "method": "slodpy"}
                                for t in (0.3, 0.5, 0.7, 1.0)]}))
    (tmp_path / "scaling.json").write_text(json.dumps(
        {"slodpy": {"N": [1e3, 1e4, 1e5], "seconds": [1e-3, 1.2e-2, 0.15]},
         "pytreegrav": {"N": [1e3, 1e4, 1e5], "seconds": [2e-3, 2e-2, 0.3]}}))
    fig = F.nbody_accuracy([tmp_path / "theta.json", tmp_path / "scaling.json"],
                           out=tmp_path / "nb")
    _check_image(tmp_path / "nb", 1080, 510)
    left, right = fig.axes[:2]
    np.testing.assert_allclose(left.lines[0].get_ydata(), [1e-3 * t**2 for t in (0.3, .5, .7, 1)])
    assert sorted(ln.get_label() for ln in right.lines) == ["pytreegrav", "slodpy"]
    # the layout of benchmarks/nbody_scaling.py (nbody branch): flat runs with code and quadrupole
    runs = [{"n": n, "code": c, "theta": th, "quadrupole": q, "time_s": 1e-6 * n * th,
             "median_err": 1e-4 * th, "p99_err": 1e-3 * th * (2 if n == 1000 else 1)}
            for n in (1000, 10000) for c, q in (("slodpy", False), ("slodpy", True),
                                                ("pytreegrav", False)) for th in (0.5, 0.7)]
    fig = F.nbody_accuracy({"runs": runs, "threads": 2})
    left = fig.axes[0]
    assert sorted(ln.get_label() for ln in left.lines) == ["pytreegrav", "slodpy",
                                                          "slodpy quadrupole"]
    assert "p99_err" in left.get_ylabel()
    np.testing.assert_allclose(left.lines[0].get_ydata(), [5e-4, 7e-4])  # at the largest N
    (tmp_path / "empty.json").write_text("{}")
    with pytest.raises(ValueError, match="no n-body records"):
        F.nbody_accuracy(tmp_path / "empty.json")


def test_draw_all(logs, tmp_path):
    rows = [{"s": 1, "speedup": 3.0, "pos_rms": 0.1}]
    SweepResult(rows, ["s"], {}, {"scene": "unit"}).save(tmp_path / "sw.h5")
    (tmp_path / "nb.json").write_text(json.dumps([{"theta": 0.5, "p99": 1e-3}]))
    paths = F.draw_all([logs["full"], logs["slod"], tmp_path / "sw.h5", tmp_path / "nb.json"],
                       tmp_path / "figs")
    names = sorted({p.rsplit("/", 1)[1].rsplit(".", 1)[0] for p in paths})
    assert names == sorted(["frame_rate", "frame_time_vs_particles", "clusters_slod",
                            "region_full", "region_slod", "maintenance_full",
                            "maintenance_slod", "pareto_sw", "nbody_accuracy"])
    assert len(paths) == 2 * len(names)
    for p in paths:
        if p.endswith(".png"):
            assert imread(p).shape[0] > 100
    (tmp_path / "junk.h5").write_bytes(b"junk")
    with pytest.raises(ValueError, match="junk.h5"):
        F.draw_all([tmp_path / "junk.h5"], tmp_path / "figs")


def test_paper_figure_scripts(logs, tmp_path):
    import pathlib
    import runpy

    here = pathlib.Path(__file__).resolve().parent.parent / "paper_figures"
    rows = [{"s": 1, "speedup": 3.0, "pos_rms": 0.1}, {"s": 2, "speedup": 6.0, "pos_rms": 0.3}]
    SweepResult(rows, ["s"], {}, {"scene": "unit"}).save(tmp_path / "sw.h5")
    (tmp_path / "nb.json").write_text(json.dumps([{"theta": 0.5, "p99": 1e-3},
                                                  {"theta": 0.7, "p99": 3e-3}]))
    full, slod = str(logs["full"]), str(logs["slod"])
    calls = {
        "frame_rate": [f"full detail={full}", f"SLOD={slod}"],
        "frame_time_vs_particles": [full, slod],
        "clusters_and_params": [slod],
        "region_snapshot": [slod, "--index", "0"],
        "maintenance_sequence": [slod, "--steps", "6", "12"],
        "pareto": [str(tmp_path / "sw.h5")],
        "nbody_accuracy": [str(tmp_path / "nb.json")],
    }
    for name, argv in calls.items():
        out = tmp_path / name
        runpy.run_path(str(here / f"{name}.py"))["main"]([*argv, "--out", str(out)])
        assert imread(str(out) + ".png").shape[0] > 100, name
        assert (tmp_path / f"{name}.pdf").stat().st_size > 1000, name


def test_draw_all_gives_each_scene_its_own_frame_rate_plot(tmp_path):
    from slodpy.log import Recorder

    paths = []
    for scene in ("alpha", "beta"):
        sim = slodpy.Simulation(slodpy.ParticleSet(np.zeros((5, 2))), dt=0.1)
        path = tmp_path / f"{scene}.h5"
        with Recorder(path, scene=scene) as rec:
            sim.add_hook(rec)
            sim.run(4, progress=False)
        paths.append(path)
    out = F.draw_all(paths, tmp_path / "figs")
    names = {p.rsplit("/", 1)[1].rsplit(".", 1)[0] for p in out}
    assert {"frame_rate_alpha", "frame_rate_beta", "frame_time_vs_particles_alpha",
            "frame_time_vs_particles_beta"} <= names
    assert "frame_rate" not in names


def test_fidelity_front_from_results(tmp_path):
    import json

    def arm(s):
        return {"speedup_step": s, "speedup_e2e": s / 2, "ms_per_step": 1.0, "setup_s": 0.1,
                "n_bodies": 10}
    doc = {"meta": {"scene": "galaxy"}, "error_run": {"n": 1000, "steps": 10, "arms": {}},
           "speed_run": {"n": 10000, "steps": 10, "arms": {
               "full": arm(1.0), "rigid K=8 B=1": arm(10.0), "affine K=8 B=1": arm(6.0)}},
           "errors": {"frozen": {"pos_rms_final": 0.4}, "ballistic": {"pos_rms_final": 0.07},
                      "floor": {"pos_rms_final": 1e-9},
                      "rigid K=8 B=1": {"pos_rms_final": 0.3},
                      "affine K=8 B=1": {"pos_rms_final": 0.01}}}
    path = tmp_path / "fidelity_galaxy.json"
    path.write_text(json.dumps(doc))
    written = slodpy.figures.draw_all([str(path)], tmp_path / "out")
    assert any(p.endswith("fidelity_galaxy.png") for p in written)
    fig = slodpy.figures.fidelity_front(doc)
    labels = [ln.get_label() for ln in fig.axes[0].lines]
    assert "rigid motion" in labels and "affine motion" in labels
    assert "ballistic baseline" in labels
    assert any("floor baseline" in lab and "below the axis" in lab for lab in labels)


def test_breadth_study_from_results(tmp_path):
    import json

    def arm(s, e):
        return {"speedup_step": s, "speedup_e2e": s, "n_bodies": 10,
                "errors": {"density_l1": e}}
    doc = {"kind": "slod_breadth", "meta": {"scene": "smoke"}, "n": 1000, "steps": 10,
           "finest_wavelength": 0.375, "target_speedup": 5.0,
           "settings": {"affine K=64 B=0.35": {"max_cluster_size": 64, "max_breadth": 0.35},
                        "affine K=4096 B=0.35": {"max_cluster_size": 4096, "max_breadth": 0.35},
                        "affine K=4096 B=1.0": {"max_cluster_size": 4096, "max_breadth": 1.0}},
           "arms": {"affine K=64 B=0.35": arm(0.6, 0.09), "affine K=4096 B=0.35": arm(0.7, 0.1),
                    "affine K=4096 B=1.0": arm(2.2, 0.55)},
           "baselines": {"frozen": {"density_l1": 1.47}, "ballistic": {"density_l1": 1.1},
                         "floor": {"density_l1": 0.061}}}
    path = tmp_path / "smoke_breadth.json"
    path.write_text(json.dumps(doc))
    written = slodpy.figures.draw_all([str(path)], tmp_path / "out")
    assert any(p.endswith("smoke_breadth.png") for p in written)
    fig = slodpy.figures.breadth_study(doc)
    left, right = fig.axes[:2]
    labels = [ln.get_label() for ln in left.lines]
    assert "K = 4096" in labels and "K = 64" in labels and "twice the floor" in labels
    twice = next(ln for ln in left.lines if ln.get_label() == "twice the floor")
    assert twice.get_ydata()[0] == 2 * 0.061
    series = next(ln for ln in right.lines if ln.get_label() == "K = 4096")
    assert list(series.get_xdata()) == [0.35, 1.0] and list(series.get_ydata()) == [0.7, 2.2]
    assert any(ln.get_label().startswith("target (5") for ln in right.lines)
    with pytest.raises(ValueError, match="no arms"):
        slodpy.figures.breadth_study(dict(doc, arms={}))
