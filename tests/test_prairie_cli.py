"""slodpy run prairie, its log, the previews and the prairie figures (drawn from files)."""

import h5py
import numpy as np
import pytest

from slodpy import cli
from slodpy.figures import draw_all
from slodpy.log import read_log
from slodpy.prairie import experiments as E
from slodpy.prairie import figures as F
from slodpy.prairie import preview, scene
from slodpy.prairie.cli import main


@pytest.fixture(scope="module")
def run_log(tmp_path_factory):
    d = tmp_path_factory.mktemp("prairie")
    log = d / "prairie.h5"
    gif = d / "prairie.gif"
    rc = main(["--quality", "low", "--wind", "gust", "--steps", "12", "--size", "16",
               "--log", str(log), "--gif", str(gif), "--gif-every", "6", "--previews", "2",
               "--no-progress"])
    assert rc == 0
    return log, gif


def test_run_writes_a_log_through_the_recorder(run_log, capsys):
    log, gif = run_log
    lg = read_log(log)
    assert lg.attrs["scene"] == "prairie"
    for k in ("n_blades", "n_near", "n_medium", "n_far", "wall_time"):
        assert lg.stats[k].shape == (12,)
    st = lg.stats
    np.testing.assert_array_equal(st["n_near"] + st["n_medium"] + st["n_far"], st["n_blades"])
    assert st["n_near"].min() > 0 and st["n_far"].min() > 0
    with h5py.File(log, "r") as f:
        g = f["prairie"]
        assert set(g["levels"][()].tolist()) <= {-1, 0, 1, 2}
        assert len(g["frames"]) == 2
    from PIL import Image

    with Image.open(gif) as im:
        assert im.n_frames == 2


def test_the_command_line_hook_and_bad_arguments(tmp_path, capsys):
    rc = cli.main(["run", "prairie", "--quality", "low", "--steps", "2", "--size", "8",
                   "--no-progress", "--previews", "0"])
    assert rc == 0
    out = capsys.readouterr().out
    assert out.startswith("prairie (low, breeze): 2 frames") and "blades per image" in out
    for bad in (["--steps", "-1"], ["--wind", "tornado"], ["--quality", "ultra"],
                ["--size", "0"], ["--dt", "nan"]):
        with pytest.raises(SystemExit) as e:
            main(bad)
        assert e.value.code == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "error" in err
    assert main(["--steps", "0", "--gif", str(tmp_path / "x.gif"), "--size", "8"]) == 2
    assert "at least one step" in capsys.readouterr().err


def test_figures_from_the_log(run_log, tmp_path):
    log, _ = run_log
    paths = draw_all([str(log)], tmp_path)
    names = {p.rsplit("/", 1)[-1] for p in paths}
    assert {"prairie_levels_prairie.png", "prairie_counts_prairie.png",
            "prairie_previews.png"} <= names
    from PIL import Image

    with Image.open(tmp_path / "prairie_levels_prairie.png") as im:
        assert im.size[0] > 300 and np.asarray(im).std() > 10       # not a blank picture


def test_figures_from_results_files(tmp_path):
    step = E.step_response(4.0, n_blades=16, duration=2.0)
    rms = [E.tip_rms("breeze", size=4.0, blades_per_patch=8, duration=0.5)]
    path = E.write_results(tmp_path / "exp.h5", step=step, rms=rms,
                           jumps=[{"wind_name": "breeze", "own": 1.0, "whole": 1.0,
                                   "wind": 1.0, "kinds": []}])
    back = E.read_results(path)
    np.testing.assert_array_equal(back["step_response"]["medium"], step["medium"])
    assert back["tip_rms"]["breeze"]["rms_total"] == rms[0]["rms_total"]
    assert back["transition_jumps"][0]["wind_name"] == "breeze"
    import json

    speed = tmp_path / "prairie_speed.json"
    speed.write_text(json.dumps({
        "commit": "abc", "threads": 2, "loadavg_before": [1.0, 1.0, 1.0],
        "near_blade": {}, "frame_time": [
            {"quality": q, "blades_per_image": b, "median_ms": m}
            for q, b, m in (("low", 1e5, 2.0), ("low", 2e5, 3.0), ("high", 1e6, 12.0))]}))
    paths = draw_all([str(path), str(speed)], tmp_path / "figs")
    names = {p.rsplit("/", 1)[-1] for p in paths}
    assert {"prairie_posture_step.png", "prairie_tip_rms.png",
            "prairie_frame_time.png"} <= names
    assert F.is_prairie_file(path) and F.is_prairie_file(speed)


def test_preview_geometry_and_render():
    p, path = scene.build("low", "breeze", size=12.0, duration=1.0)
    cam = path.at(0.0)
    f = p.step(cam, 1 / 60)
    g = preview.frame_geometry(f, p, max_near=100)
    assert g["near"].shape == (100, 4, 3)
    assert g["strips"].shape == (f.strip_controls.shape[0] * preview.STRIP_CURVES, 5, 3)
    assert g["far"].shape == (f.far_patches.size, 4, 3)
    np.testing.assert_allclose(g["far"][:, :, 2],
                               p.terrain.height(g["far"][:, :, :2].reshape(-1, 2)).reshape(-1, 4),
                               atol=1e-5)
    fig = preview.render(g, cam, title="t")
    assert len(fig.axes[0].collections) >= 3
    back = preview.camera_from_dict(preview.camera_dict(cam))
    np.testing.assert_allclose(back.planes(), cam.planes(), atol=1e-12)
    with pytest.raises(ValueError):
        preview.write_gif([], "x.gif")
