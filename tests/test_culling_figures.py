"""Culling figures are drawn from logs and results files (never by simulating)."""

import json

import numpy as np

from slodpy import figures
from slodpy.culling.distribution import StateDistribution
from slodpy.log import Recorder


def _park_log(path, mode, rng):
    with Recorder(path, scene="park", params={"mode": mode, "n_rides": 100}) as rec:
        for k in range(50):
            rec.record({"t": k / 30, "n_systems": 100, "n_in_view": int(rng.integers(10, 30)),
                        "n_reentries": 1, "reentry_cost": 0,
                        "car_steps": int(rng.integers(70, 210)),
                        "n_simulated": 20, "n_forced": 0, "n_sampled": 0,
                        "wall_time": float(rng.uniform(1e-4, 3e-4))})


def test_draw_all_routes_culling_files(tmp_path):
    rng = np.random.default_rng(0)
    logs = []
    for mode in ("off", "statistical"):
        p = tmp_path / f"park_{mode}.h5"
        _park_log(p, mode, rng)
        logs.append(str(p))
    d = StateDistribution(rng.integers(0, 5, (4, 6, 8, 8)).astype(float) + 1, 4.5,
                          {"duration": 100.0})
    d.save(tmp_path / "dist.h5")
    t = np.linspace(0, 60, 100)
    lyap = {"lambda": 0.17, "stderr": 0.01, "horizon_s": 17.0,
            "sweep": [{"rpm": r, "lambda": 0.1 - 0.01 * r, "stderr": 0.01} for r in (1, 6, 12)],
            "divergence": {"t": t.tolist(), "phi_a": np.sin(t).tolist(),
                           "phi_b": np.sin(1.1 * t).tolist(),
                           "separation": np.abs(np.sin(0.1 * t)).tolist(),
                           "dphi_deg": 10, "drate_deg": 10}}
    (tmp_path / "culling_lyapunov.json").write_text(json.dumps(lyap))
    smp = rng.normal(size=200).tolist()
    plaus = {"benchmark": "re-entry plausibility", "horizon_s": 17.0, "beyond_horizon": [
        {"absence_s": 200.0, "n": 200,
         **{k: {"ensemble": smp, "samples": smp, "ks_p": 0.5, "w_sample_vs_ensemble": 0.1,
                "w_halves_mean": 0.1, "w_halves_std": 0.02} for k in ("phi", "dphi")}}]}
    (tmp_path / "plaus.json").write_text(json.dumps(plaus))
    re = {"benchmark": "re-entry frame against absence", "n_rides": 1000, "horizon": 17.0,
          "results": [{"mode": m, "absence_s": a, "ratio_wall": 1.2, "ratio_car_steps": 1.1}
                      for m in ("catchup", "statistical") for a in (1.0, 60.0)]}
    (tmp_path / "re.json").write_text(json.dumps(re))
    bump = {"benchmark": "bumper cars", "t": [0, 1, 2], "spread_m": [0, 0.8, 1.2],
            "horizon_s": 2.0}
    (tmp_path / "bump.json").write_text(json.dumps(bump))
    files = logs + [str(tmp_path / n) for n in ("dist.h5", "culling_lyapunov.json",
                                                 "plaus.json", "re.json", "bump.json")]
    out = figures.draw_all(files, tmp_path / "figs")
    names = {p.rsplit("/", 1)[-1] for p in out}
    for stem in ("park_cost_over_path", "park_cost_vs_in_view", "diverging_cars",
                 "lyapunov_vs_speed", "distribution_dist", "reentry_vs_ensemble",
                 "reentry_cost_vs_absence", "bumper_uncertainty"):
        assert f"{stem}.png" in names and f"{stem}.pdf" in names
