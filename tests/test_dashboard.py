"""The benchmark dashboard generator (benchmarks/dashboard.py) on small fixture JSON."""

import importlib.util
import json
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

PATH = Path(__file__).resolve().parents[1] / "benchmarks" / "dashboard.py"


@pytest.fixture(scope="module")
def dash():
    if not PATH.exists():
        pytest.skip("benchmarks/dashboard.py is not in this tree (an installed-only test run)")
    spec = importlib.util.spec_from_file_location("slodpy_dashboard", PATH)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _bench(path, commit, date, floor, step, other=None):
    benches = [{"group": "engine step n=1e+05", "name": "test_memory_floor_copyto[n=1e+05]",
                "stats": {"median": floor}},
               {"group": "engine step n=1e+05", "name": "test_full_detail_step[n=1e+05-verlet]",
                "stats": {"median": step}}]
    if other is not None:
        benches.append({"group": "lonely", "name": "test_alone", "stats": {"median": other}})
    path.write_text(json.dumps({"commit_info": {"id": commit}, "datetime": date,
                                "machine_info": {}, "benchmarks": benches,
                                "slodpy": {"load": [1.0, 2.0, 3.0], "threads": 2}}))
    return str(path)


def _fidelity(path, commit, date, with_speed=True):
    arms = {"full": {"speedup_step": 1.0}, "drift K=8": {"speedup_step": 2.0},
            "affine K=8": {"speedup_step": 1.5}}
    d = {"meta": {"commit": commit, "date": date, "scene": "galaxy", "threads": 2,
                  "load_before": [0.5, 0.5, 0.5]},
         "error_run": {"n": 1000, "steps": 10, "arms": arms},
         "errors": {"frozen": {"pos_rms": 0.4, "density_l1": 0.3},
                    "ballistic": {"pos_rms": 0.1, "density_l1": 0.2},
                    "floor": {"pos_rms": 1e-8, "density_l1": 0.0},
                    "drift K=8": {"pos_rms": 0.02, "density_l1": 0.05},
                    "affine K=8": {"pos_rms": 0.01, "density_l1": 0.04}}}
    if with_speed:
        d["speed_run"] = {"n": 100000, "steps": 10,
                          "arms": {"full": {"speedup_step": 1.0},
                                   "drift K=8": {"speedup_step": 8.0},
                                   "affine K=8": {"speedup_step": 5.0}}}
    path.write_text(json.dumps(d))
    return str(path)


def test_ratios_against_the_reference_and_the_baselines(dash, tmp_path):
    r = dash.load(_bench(tmp_path / "b.json", "c" * 40, "2026-01-02", 2e-3, 5e-3, other=1.0))
    assert r["ratios"]["engine step n=1e+05"] == {
        "test_full_detail_step[n=1e+05-verlet]": pytest.approx(2.5)}
    assert r["ratios"]["lonely"] == {} and r["references"]["lonely"] is None
    f = dash.load(_fidelity(tmp_path / "f.json", "d" * 40, "2026-01-03"))
    sp, er = f["ratios"].values()
    assert sp == {"drift K=8": 8.0, "affine K=8": 5.0}          # at the speed size
    assert er == {"drift K=8": pytest.approx(0.2), "affine K=8": pytest.approx(0.1)}
    assert [t["arm"] for t in f["table"]][-3:] == ["baseline: frozen", "baseline: ballistic",
                                                    "baseline: floor"]
    g = dash.load(_fidelity(tmp_path / "g.json", "e" * 40, "2026-01-03", with_speed=False))
    assert list(g["ratios"].values())[0] == {"drift K=8": 2.0, "affine K=8": 1.5}


def test_page_is_static_and_highlights_the_latest_run(dash, tmp_path):
    hist = tmp_path / "history"
    hist.mkdir()
    # two earlier runs, written out of date order: the page orders them by date
    _bench(hist / "z.json", "2" * 40, "2026-01-02T00:00:00", 1e-3, 3e-3)
    _bench(hist / "a.json", "1" * 40, "2026-01-01T00:00:00", 1e-3, 4e-3)
    latest = _bench(tmp_path / "latest.json", "3" * 40, "2026-01-03T00:00:00", 1e-3, 2e-3,
                    other=0.5)
    fid = _fidelity(tmp_path / "fid.json", "4" * 40, "2026-01-03T00:00:00")
    (hist / "copy.json").write_text(Path(fid).read_text())   # the latest's own copy: left out
    out = tmp_path / "site"
    assert dash.main([latest, fid, "--out", str(out), "--history", str(hist)]) == 0
    page = (out / "index.html").read_text()
    # static: no scripts, no external stylesheets or images, no URLs but the SVG namespace
    assert "<script" not in page and "<link" not in page and "<img" not in page
    assert re.findall(r"https?://[^\"' ]+", page) == ["http://www.w3.org/2000/svg"] * 3
    svgs = re.findall(r"<svg.*?</svg>", page, flags=re.S)
    assert len(svgs) == 3        # engine group, galaxy speed-ups, galaxy errors (lonely: none)
    for s in svgs:
        ET.fromstring(s)         # each chart is well-formed SVG
    engine = svgs[0]
    labels = re.findall(r'text-anchor="middle"( font-weight="bold")?>(\w{7})</text>', engine)
    assert [lab for _, lab in labels] == ["1111111", "2222222", "3333333"]
    assert [bold for bold, _ in labels] == ["", "", ' font-weight="bold"']
    assert engine.count('stroke="black"') == 1        # one series, its latest point ringed
    assert ": 2 (latest)</title>" in engine       # latest ratio 2e-3 / 1e-3
    # the table: latest 2, the previous run's 3, the change -33%
    assert "<td>2</td><td>3</td><td>-33%</td>" in page
    # the group without a reference is listed with its medians, not plotted
    assert "No reference benchmark" in page and "500" in page   # 0.5 s = 500 ms
    # fidelity: the copy of the latest was not counted as history (a single point)
    fid_svg = svgs[1]
    assert fid_svg.count("<circle") == 2 and fid_svg.count('stroke="black"') == 2
    assert "baseline: ballistic" in page


def test_bad_input_is_named(dash, tmp_path, capsys):
    bad = tmp_path / "bad.json"
    bad.write_text("{nope")
    assert dash.main([str(bad), "--out", str(tmp_path / "o"), "--history", str(tmp_path)]) == 2
    assert "bad.json: not valid JSON" in capsys.readouterr().err
    other = tmp_path / "other.json"
    other.write_text(json.dumps({"hello": 1}))
    with pytest.raises(ValueError, match="neither a pytest-benchmark JSON"):
        dash.load(str(other))
    assert dash.svg_chart(["a"], {"x": [None]}) == "<p>(no values to plot)</p>"
