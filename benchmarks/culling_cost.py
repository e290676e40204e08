"""Per-step cost of the park against the systems in view and out of view; the four modes.

Run::

    python benchmarks/culling_cost.py --out benchmarks/results/culling_cost.json \
        --logs benchmarks/results

Part 1 (the slope, a two-factor design): parks of 250, 1000 and 4000
tilt-a-whirls in ``statistical`` mode seen by a still camera at the park's
corner whose far plane (60, 120, 200 or 300 m) sets how many rides are in
view; the rides near the corner are the same in every park, so the number in
view and the number out of view vary independently. After 30 frames of
warm-up (re-entries done), the 12 arms are stepped in turn frame by frame in
one process. A least-squares fit over every frame, ``wall = a + b n_in_view
+ c n_out_of_view`` (frames above each arm's 98th percentile dropped as
pre-emption spikes), gives the cost of an in-view ride ``b`` and of an
out-of-view one ``c``; the same fit of each arm's median frame, and of
car-steps (the deterministic cost), are reported too.

Part 2 (the modes): the 1000-ride park under ``off``, ``pause``,
``catchup`` and ``statistical`` along the default camera path (a 120 s
orbit), stepped in turn, each writing its per-step stats to
``park_<mode>.h5`` (the figures' input).
"""

import argparse
import json
import os

import numpy as np

from slodpy.camera import Camera
from slodpy.culling._bench import meta
from slodpy.culling.cli import default_model_path
from slodpy.culling.park import MODES, Park, culling_model, default_camera_path
from slodpy.log import Recorder

SIZES = [250, 1000, 4000]
FARS = [60.0, 120.0, 200.0, 300.0]


def _fit(y, n_in, n_out):
    X = np.stack([np.ones_like(n_in), n_in, n_out], axis=1).astype(float)
    coef, res, *_ = np.linalg.lstsq(X, y, rcond=None)
    r = y - X @ coef
    dof = max(1, len(y) - 3)
    cov = np.linalg.inv(X.T @ X) * (r @ r) / dof
    se = np.sqrt(np.diag(cov))
    return coef, se


def _median_fit(per_arm):
    """The same fit on each arm's median frame (robust to the machine's spikes)."""
    X = np.array([[1.0, a["n_in_view"], a["n_rides"] - a["n_in_view"]] for a in per_arm])
    y = np.array([a["median_wall_s"] for a in per_arm])
    (a0, b, c), *_ = np.linalg.lstsq(X, y, rcond=None)
    return {"a_s": float(a0), "b_s_per_in_view": float(b), "c_s_per_out_of_view": float(c),
            "c_over_b": float(c / b)}


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="benchmarks/results/culling_cost.json")
    ap.add_argument("--logs", default="benchmarks/results")
    ap.add_argument("--frames", type=int, default=400)
    ap.add_argument("--mode-frames", type=int, default=1800)
    ap.add_argument("--model", default=default_model_path())
    args = ap.parse_args(argv)
    model = culling_model(args.model)
    arms = {}
    for n in SIZES:
        for far in FARS:
            cam = Camera.look_at((-30.0, -30.0, 25.0), (100.0, 100.0, 0.0), far=far)
            p = Park(n, "statistical", model=model)
            for _ in range(30):
                p.step(cam)
            arms[(n, far)] = (p, cam, [])
    for _ in range(args.frames):
        for p, cam, rows in arms.values():
            rows.append(p.step(cam))
    wall, steps, n_in, n_out = [], [], [], []
    per_arm = []
    for (n, far), (_, _, st) in arms.items():
        w = np.array([s["wall_time"] for s in st])
        keep = w <= np.percentile(w, 98)
        iv = np.array([s["n_in_view"] for s in st])
        cs = np.array([s["car_steps"] for s in st])
        wall.append(w[keep])
        steps.append(cs[keep])
        n_in.append(iv[keep])
        n_out.append(n - iv[keep])
        per_arm.append({"n_rides": n, "far_m": far, "median_wall_s": float(np.median(w)),
                        "n_in_view": int(np.median(iv)),
                        "n_simulated": int(np.median([s["n_simulated"] for s in st])),
                        "median_car_steps": float(np.median(cs))})
    wall, steps = np.concatenate(wall), np.concatenate(steps).astype(float)
    n_in, n_out = np.concatenate(n_in).astype(float), np.concatenate(n_out).astype(float)
    (a, b, c), (sa, sb, sc) = _fit(wall, n_in, n_out)
    (a2, b2, c2), (sa2, sb2, sc2) = _fit(steps, n_in, n_out)
    res = meta()
    res.update({
        "benchmark": "park cost against systems in view", "sizes": SIZES, "fars_m": FARS,
        "frames": args.frames, "arms": per_arm,
        "fit_wall": {"a_s": a, "b_s_per_in_view": b, "c_s_per_out_of_view": c,
                     "se": [sa, sb, sc], "c_over_b": c / b,
                     "c_over_b_se": float(np.hypot(sc / b, c * sb / b ** 2))},
        "fit_car_steps": {"a": a2, "b_per_in_view": b2, "c_per_out_of_view": c2,
                          "se": [sa2, sb2, sc2], "c_over_b": c2 / b2},
        "fit_wall_arm_medians": _median_fit(per_arm),
        "points": {"n_in_view": n_in[::5].tolist(), "n_out": n_out[::5].tolist(),
                   "wall_s": wall[::5].tolist()},
    })
    print(f"wall = {1e6 * a:.1f} us + {1e6 * b:.3f} us/in-view ride + {1e6 * c:.4f} us/out-of-view"
          f" ride  (c/b = {c / b:.4f} +- {res['fit_wall']['c_over_b_se']:.4f})")
    print(f"car-steps = {a2:.1f} + {b2:.2f}/in view + {c2:.4f}/out of view")
    print(f"fit of the arms' medians: c/b = {res['fit_wall_arm_medians']['c_over_b']:.4f}")
    path = default_camera_path(1000)
    # part 2: the four modes along the path, logged
    recs, parks = {}, {}
    for mode in MODES:
        parks[mode] = Park(1000, mode, model=model, camera_path=path)
        recs[mode] = Recorder(os.path.join(args.logs, f"park_{mode}.h5"), scene="park",
                              params=parks[mode].meta(), seed=0)
    modes = {}
    try:
        for _ in range(args.mode_frames):
            for mode, p in parks.items():
                recs[mode].record(p.step())
    finally:
        for r in recs.values():
            r.close()
    import h5py

    for mode in MODES:
        with h5py.File(os.path.join(args.logs, f"park_{mode}.h5")) as f:
            w = f["stats/wall_time"][...]
            cs = f["stats/car_steps"][...]
            modes[mode] = {"median_wall_s": float(np.median(w)), "p99_wall_s":
                           float(np.percentile(w, 99)), "median_car_steps": float(np.median(cs)),
                           "max_car_steps": int(cs.max())}
        print(f"{mode:11s}: median {1e3 * modes[mode]['median_wall_s']:.3f} ms, "
              f"median car-steps {modes[mode]['median_car_steps']:.0f}")
    res["modes_1000"] = modes
    with open(args.out, "w") as f:
        json.dump(res, f, indent=1)


if __name__ == "__main__":
    main()
