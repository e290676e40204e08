"""Re-entry frame cost against the absence: statistical against catchup, side by side.

Run::

    python benchmarks/culling_reentry.py --out benchmarks/results/culling_reentry.json

A park of 1000 tilt-a-whirls and a still camera that sees about 150 of them
(the stage, simulated every frame). Eight of the rides in view are probes:
seen for 10 frames, then occluded (``Park.step(hidden=...)``) for the absence
``A`` of simulated time, then revealed one every 10 frames, so each probe's
re-entry has a frame of its own. For each absence (1 s .. 1 h) the arms
(``catchup``, ``statistical`` and ``statistical+bg``: statistical with a
background budget of 16 ride-steps per frame) are run alternately in one process,
``--repeats`` times each; the runs are deterministic, so each frame's wall
time is its minimum over the repeats (removing pre-emption spikes of the
shared machine). Reported per mode and absence: the median frame, the worst
re-entry frame, their ratio, and the same in car-steps (the deterministic
cost). Occlusion gives no warning, so the guard volume cannot spread a
catch-up here: this is the worst case for forward integration.
"""

import argparse
import json

import numpy as np

from slodpy.camera import Camera
from slodpy.culling._bench import meta
from slodpy.culling.cli import default_model_path
from slodpy.culling.park import Park, culling_model

N_PROBES = 8
GAP = 10


def run_once(mode, model, absence, seed=0):
    background = 0
    if mode == "statistical+bg":
        mode, background = "statistical", 16
    park = Park(1000, mode, model=model, seed=seed, background_budget=background)
    cam = Camera.look_at((-40.0, 310.0, 25.0), (120.0, 310.0, 0.0), fov=60.0, far=260.0)
    vis, _ = park._visible(cam)
    rng = np.random.default_rng(seed)
    probes = rng.choice(np.flatnonzero(vis), N_PROBES, replace=False)
    hide_frames = int(round(absence / park.dt))
    reveal = GAP + hide_frames + GAP * np.arange(N_PROBES)
    n = int(reveal[-1] + 3 * GAP)
    wall = np.empty(n)
    steps = np.empty(n, dtype=np.int64)
    nre = np.zeros(n, dtype=np.int64)
    hidden = np.zeros(1000, dtype=bool)
    for k in range(n):
        hidden[probes] = (k >= GAP) & (k < reveal)
        s = park.step(cam, hidden=hidden)
        wall[k], steps[k], nre[k] = s["wall_time"], s["car_steps"], s["n_reentries"]
    return wall, steps, nre, reveal, int(vis.sum())


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="benchmarks/results/culling_reentry.json")
    ap.add_argument("--absences", default="1,10,60,600,3600")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--model", default=default_model_path())
    args = ap.parse_args(argv)
    model = culling_model(args.model)
    res = meta()
    res.update({"benchmark": "re-entry frame against absence", "n_rides": 1000,
                "horizon": model.horizon, "repeats": args.repeats, "results": []})
    for a in (float(x) for x in args.absences.split(",")):
        runs = {"catchup": [], "statistical": [], "statistical+bg": []}
        for _ in range(args.repeats):
            for mode in runs:                     # arms interleaved
                runs[mode].append(run_once(mode, model, a))
        for mode, rr in runs.items():
            wall = np.min([r[0] for r in rr], axis=0)
            steps, reveal, n_view = rr[0][1], rr[0][3], rr[0][4]
            med = float(np.median(wall))
            med_steps = float(np.median(steps))
            worst = float(wall[reveal].max())
            worst_steps = float(steps[reveal].max())
            row = {"mode": mode, "absence_s": a, "frames": int(wall.size), "n_in_view": n_view,
                   "median_frame_s": med, "worst_reentry_frame_s": worst,
                   "reentry_frames_s": wall[reveal].tolist(),
                   "ratio_wall": worst / med, "median_car_steps": med_steps,
                   "worst_reentry_car_steps": worst_steps,
                   "ratio_car_steps": worst_steps / med_steps}
            res["results"].append(row)
            print(f"A = {a:6.0f} s {mode:11s}: median {1e3 * med:.3f} ms, worst re-entry "
                  f"{1e3 * worst:.3f} ms (x{worst / med:.2f}); car-steps x"
                  f"{worst_steps / med_steps:.2f}", flush=True)
        with open(args.out, "w") as f:
            json.dump(res, f, indent=1)


if __name__ == "__main__":
    main()
