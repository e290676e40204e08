"""The slodpy command: exit codes, one-line errors, logs, figures."""

import subprocess
import sys

import numpy as np
import pytest

import slodpy
from slodpy.cli import main


def _run(argv, capsys):
    code = main(argv)
    out = capsys.readouterr()
    return code, out.out, out.err


def test_info_reports_openmp_and_threads(capsys):
    code, out, _ = _run(["info"], capsys)
    assert code == 0
    assert "openmp" in out and "threads" in out and slodpy.__version__ in out


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["run", "nope"], "invalid choice: 'nope' (choose from"),
        (["run", "fountain", "--steps", "-3"], "--steps must be >= 0"),
        (["run", "fountain", "--steps", "many"], "--steps must be an integer"),
        (["run", "fountain", "--dt", "0"], "--dt must be a finite number > 0"),
        (["run", "fountain", "--dt", "nan"], "--dt must be a finite number > 0"),
        (["run", "fountain", "--max-cluster-size", "3"], "--max-cluster-size needs --slod"),
        (["run", "fountain", "--slod", "--max-breadth", "-1"], "--max-breadth must be"),
        (["run", "fountain", "--slod", "--target-fps", "0"], "--target-fps must be"),
        (["frobnicate"], "invalid choice"),
    ],
)
def test_bad_arguments_give_one_line_and_exit_2(argv, needle, capsys):
    try:
        code = main(argv)  # errors found by the library come back as a return code
    except SystemExit as exc:  # errors found by the argument parser exit
        code = exc.code
    assert code == 2
    err = capsys.readouterr().err
    assert needle in err
    assert len(err.strip().splitlines()) == 1


def test_library_errors_become_one_line_exit_2(tmp_path, capsys):
    code, _, err = _run(["figures", str(tmp_path / "missing.h5"), "--out", str(tmp_path)],
                        capsys)
    assert code == 2
    assert "missing.h5" in err and len(err.strip().splitlines()) == 1


def test_run_writes_a_log_and_figures_read_it(tmp_path, capsys):
    log = tmp_path / "smoke.h5"
    code, out, _ = _run(["run", "smoke", "--n", "600", "--steps", "12", "--slod",
                         "--target-fps", "5000", "--log", str(log), "--snapshot-every", "6",
                         "--no-progress"], capsys)
    assert code == 0 and "SLOD" in out
    lg = slodpy.read_log(log)
    assert lg.n_steps == 12 and len(lg.snapshots) == 2
    for name in ("n_clusters", "n_moves", "n_merges", "n_splits", "ctrl_max_cluster_size"):
        assert name in lg.stats
    assert np.all(lg.stats["n_entities"] <= lg.stats["n_particles"] + lg.stats["n_killed"])
    assert any(k.startswith("region") for k in lg.series)
    code, out, _ = _run(["figures", str(log), "--out", str(tmp_path / "figs")], capsys)
    assert code == 0
    assert (tmp_path / "figs" / "frame_rate.png").stat().st_size > 0


def test_run_says_what_became_of_the_frame_rate_target(capsys):
    """A target no setting can reach (a million frames a second) ends with the controller
    out of coarsenings, and the summary says so beside the second half's frames."""
    code, out, _ = _run(["run", "smoke", "--n", "2000", "--steps", "400", "--slod",
                         "--target-fps", "1e6", "--no-progress"], capsys)
    assert code == 0
    line = out.strip().splitlines()[-1]
    assert line.startswith("frame-rate target 1000000 fps (0.00 ms): second half median")
    assert "x the budget" in line and "nothing left to coarsen" in line
    code, out, _ = _run(["run", "smoke", "--n", "2000", "--steps", "12", "--slod",
                         "--target-fps", "1e6", "--no-progress"], capsys)
    assert code == 0 and "coarsenings left when the run ended" in out  # too short to get there
    code, out, _ = _run(["run", "smoke", "--n", "600", "--steps", "12", "--no-progress"],
                        capsys)
    assert code == 0 and "frame-rate target" not in out  # no target, no line


def test_python_dash_m_entry_point_exit_code(tmp_path):
    # from an empty folder: "-m" puts the working directory first on sys.path, and in
    # the repository root that would be the uncompiled source tree
    proc = subprocess.run([sys.executable, "-m", "slodpy", "run", "nope"], capture_output=True,
                          text=True, timeout=120, cwd=tmp_path)
    assert proc.returncode == 2
    assert "choose from" in proc.stderr
