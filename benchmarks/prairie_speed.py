"""Prairie speed: the near blade per core (compiled against NumPy) and frame time per quality.

Run::

    python benchmarks/prairie_speed.py [--out benchmarks/results/prairie_speed.json] [--quick]

1. *Near blade*: one frame (dt = 1/60 s, 2 substeps) of ``n`` blades under a
   steady wind, the compiled kernel on 1 and 2 threads and its NumPy twin,
   interleaved in rounds; blades per second per core.
2. *Frame time*: the ready scene (:func:`slodpy.prairie.scene.build`, gust)
   at every quality preset on square fields of several sizes, so the blades
   per image vary; each frame culls, chooses levels, steps postures and near
   blades and fills every geometry array. The presets run interleaved; the
   median wall time of a frame is reported with the mean blades per image.

The JSON carries the commit, date, load averages and thread count. Quote
ratios: the machine is shared.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import subprocess
import time

import numpy as np

from slodpy._core import _info
from slodpy.prairie import blade as B
from slodpy.prairie import scene


def _commit():
    try:
        return subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                              cwd=os.path.dirname(os.path.abspath(__file__)),
                              check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def near_blade(n=200_000, rounds=7):
    rng = np.random.default_rng(0)
    v0 = np.column_stack([rng.uniform(0, 10, (n, 2)), np.zeros(n)])
    h = rng.uniform(0.3, 0.6, n)
    s = rng.uniform(54, 66, n)
    wind = np.zeros((n, 3))
    wind[:, 0] = 4.0
    arms = {"compiled_1thread": lambda st: B.step(*st, wind, 1 / 60, workers=1),
            "compiled_2threads": lambda st: B.step(*st, wind, 1 / 60, workers=2),
            "numpy": lambda st: B.step_numpy(*st, wind, 1 / 60)}
    states = {}
    for name in arms:
        v1, v2 = B.rest_pose(v0, h)
        states[name] = (v0, h, s, v1, v2, np.zeros((n, 3)))
    times = {name: [] for name in arms}
    for _ in range(rounds):                  # interleaved: each round runs every arm once
        for name, fn in arms.items():
            tic = time.perf_counter()
            fn(states[name])
            times[name].append(time.perf_counter() - tic)
    out = {"n_blades": n, "substeps": B.BladeParams().substeps}
    for name, ts in times.items():
        med = float(np.median(ts))
        cores = 2 if name.endswith("2threads") else 1
        out[name] = {"median_s": med, "blades_per_s": n / med,
                     "blades_per_s_per_core": n / med / cores}
    out["speedup_compiled_vs_numpy_1core"] = (out["numpy"]["median_s"]
                                              / out["compiled_1thread"]["median_s"])
    return out


def frame_time(sizes=(20.0, 40.0, 60.0, 80.0), frames=120, warmup=10, workers=None):
    rows = []
    for size in sizes:
        runs = {}
        for q in ("low", "medium", "high"):
            prairie, path = scene.build(q, "gust", size=size, duration=frames / 60,
                                        workers=workers)
            runs[q] = (prairie, path, [], [], [])
        for k in range(frames + warmup):      # interleaved: the presets take turns each frame
            for prairie, path, walls, blades, near in runs.values():
                f = prairie.step(path.at(k / 60), 1 / 60)
                if k >= warmup:
                    walls.append(f.wall_time)
                    blades.append(f.n_blades)
                    near.append(f.n_near)
        for q, (prairie, _, walls, blades, near) in runs.items():
            rows.append({"quality": q, "size_m": size, "frames": frames,
                         "blades_total": prairie.n_blades_total,
                         "blades_per_image": float(np.mean(blades)),
                         "near_blades": float(np.mean(near)),
                         "median_ms": 1e3 * float(np.median(walls)),
                         "p90_ms": 1e3 * float(np.percentile(walls, 90))})
            print(f"{q:>6} {size:5.0f} m: {rows[-1]['blades_per_image']:10.0f} blades/image, "
                  f"{rows[-1]['near_blades']:7.0f} near, median {rows[-1]['median_ms']:.2f} ms, "
                  f"p90 {rows[-1]['p90_ms']:.2f} ms")
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "results",
                                                  "prairie_speed.json"))
    ap.add_argument("--quick", action="store_true", help="small sizes (a smoke run)")
    args = ap.parse_args(argv)
    load_before = os.getloadavg()
    nb = near_blade(20_000 if args.quick else 200_000, 3 if args.quick else 7)
    print(f"near blade: {nb['compiled_1thread']['blades_per_s_per_core']:.3e} blades/s/core "
          f"compiled, {nb['numpy']['blades_per_s_per_core']:.3e} NumPy "
          f"({nb['speedup_compiled_vs_numpy_1core']:.1f}x)")
    ft = frame_time((20.0, 40.0) if args.quick else (20.0, 40.0, 60.0, 80.0),
                    frames=20 if args.quick else 120)
    res = {"commit": _commit(), "date": datetime.datetime.now(datetime.timezone.utc).isoformat(),
           "loadavg_before": load_before, "loadavg_after": os.getloadavg(),
           "threads": _info.max_threads(), "near_blade": nb, "frame_time": ft,
           "command": "python benchmarks/prairie_speed.py" + (" --quick" if args.quick else "")}
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out, "w") as f:
        json.dump(res, f, indent=1)
    print(f"written {args.out}")


if __name__ == "__main__":
    main()
