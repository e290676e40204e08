"""Bumper cars: kernel speed, uncertainty growth from a known start, sampled re-entries.

Run::

    python benchmarks/culling_bumper.py --out benchmarks/results/culling_bumper.json

Kernel: 200 arenas x 12 cars, 300 steps of 1/30 s per call, 1 thread, median
of 7 calls. Uncertainty: 64 copies of one arena with different random
pushes, RMS spread of the cars' positions over 120 s; the horizon is when it
reaches a car's radius. Re-entry: 500 arenas sampled from the long-run
distribution (16 arenas x 300 s): the smallest gap between cars, and the
distribution of the cars' offsets from the centre line against a long run.
"""

import argparse
import json
import time

import numpy as np

from slodpy.culling._bench import meta
from slodpy.culling.bumper import BumperArenas, BumperDistribution, uncertainty_growth


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="benchmarks/results/culling_bumper.json")
    args = ap.parse_args(argv)
    a = BumperArenas(200, seed=1)
    a.advance(300, 1 / 30)
    rates = []
    for _ in range(7):
        t0 = time.perf_counter()
        n = a.advance(300, 1 / 30, threads=1)
        rates.append(n / (time.perf_counter() - t0))
    u = uncertainty_growth(duration=120.0)
    dist = BumperDistribution.build(n_arenas=16, duration=300.0)
    rng = np.random.default_rng(0)
    smp = BumperArenas(500, state=dist.sample(500, rng))
    ref = BumperArenas(32, seed=9)
    ref.advance(3000, 1 / 30)
    from scipy import stats

    from slodpy.culling.bumper import _track_frame

    off_s = _track_frame(smp.params, smp.state)[1][..., 0].ravel()
    off_r = _track_frame(ref.params, ref.state)[1][..., 0].ravel()
    res = meta()
    res.update({"benchmark": "bumper cars", "car_steps_per_s_1_thread": float(np.median(rates)),
                "horizon_s": u["horizon"], "t": u["t"], "spread_m": u["spread"],
                "sampled_min_gap_m": float(smp.min_gap().min()),
                "long_run_min_gap_m": float(ref.min_gap().min()),
                "offset_w1_sampled_vs_long_run_m": float(stats.wasserstein_distance(off_s, off_r)),
                "offset_std_long_run_m": float(off_r.std())})
    with open(args.out, "w") as f:
        json.dump(res, f, indent=1)
    print(f"{res['car_steps_per_s_1_thread']:.3g} car-steps/s; uncertainty horizon "
          f"{u['horizon']:.1f} s; sampled min gap {res['sampled_min_gap_m']:.3f} m; offset W1 "
          f"{res['offset_w1_sampled_vs_long_run_m']:.3f} m "
          f"(std {res['offset_std_long_run_m']:.2f})")


if __name__ == "__main__":
    main()
