"""The benchmark scripts behind the affine n-body options run end to end at a small size
and write what docs/slod.md reads from their results (the real runs are minutes long)."""

import json

import numpy as np


def test_self_gravity_scale_writes_every_scale_and_setting(tmp_path, bench_script):
    mod = bench_script("self_gravity_scale")
    out = tmp_path / "sg.json"
    assert mod.main(["--n", "1500", "--steps", "3", "--out", str(out)]) == 0
    res = json.loads(out.read_text())
    assert res["meta"]["commit"] and res["meta"]["threads"] >= 1
    assert res["ballistic"]["pos_rms_final"] > 0
    for scale in res["scales"]:
        for k, b in res["settings"]:
            row = res["arms"][f"c={scale} K={k} B={b}"]
            assert np.isfinite(row["pos_rms_final"]) and row["pos_rms_final"] >= 0
            assert np.isfinite(row["lagrangian_rel_all"])


def test_jacobian_theta_writes_errors_and_interleaved_times(tmp_path, bench_script):
    mod = bench_script("jacobian_theta")
    out = tmp_path / "jt.json"
    assert mod.main(["--n", "1500", "--steps", "3", "--speed-n", "3000", "--speed-steps", "4",
                     "--out", str(out)]) == 0
    res = json.loads(out.read_text())
    assert res["meta"]["commit"] and "load_after" in res["meta"]
    for th in res["thetas"]:
        for k, b in res["settings"]:
            row = res["errors"][f"jtheta={th} K={k} B={b}"]
            assert np.isfinite(row["pos_rms_final"]) and row["bodies"] >= 1
        for k, b in res["speed_settings"]:
            t = res["speed"][f"jtheta={th} K={k} B={b}"]
            assert 0 <= t["jacobian_ms"] <= t["step_ms"]
