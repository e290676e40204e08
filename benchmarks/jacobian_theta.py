"""How coarsely the affine tidal tensor may be summed: ``NBodyGravity(jacobian_theta=...)``.

Under ``motion="affine"`` the n-body tidal tensor at each cluster's centre
moves the cluster's members relative to it: a correction to the cluster's
own motion, which the forces' walk (``theta``) already sets. This measures,
for several opening parameters of the tidal tensor's Barnes-Hut walk,

* the galaxy's error against full detail (``--n`` stars, ``--steps`` steps;
  the affine settings of ``benchmarks/fidelity.py``), beside the ballistic
  baseline: where a setting's clusters are few enough for direct sums
  (``slodpy.nbody.AUTO_DIRECT_MAX``) the opening parameter does not enter;
* the time of the Jacobian phase and of the whole SLOD step
  (``SLODLayer.timings``) at ``--speed-n`` stars, every opening parameter's
  arm stepped **interleaved** in one process, medians over the steps after
  the first two.

Run::

    python benchmarks/jacobian_theta.py --n 2e5 --steps 100 --speed-n 1e6 \\
        --out benchmarks/results/jacobian_theta.json

Writes per opening parameter and setting the position RMS at the last
snapshot (N-body lengths), the worst relative error of the 10/50/90 %
Lagrangian radii, the bodies; the medians in ms; the ballistic baseline;
and the provenance (commit, date, load, threads).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import fidelity  # noqa: E402

from slodpy import scenes  # noqa: E402
from slodpy.log import provenance  # noqa: E402

SETTINGS = [(128, 0.5), (512, 1.0), (2048, 2.0), (8192, 4.0)]
SPEED_SETTINGS = [(512, 1.0), (2048, 2.0)]
THETAS = [0.7, 1.0, 1.3]


def _label(th, k, b):
    return f"jtheta={th} K={k} B={b}"


def _speed(n, steps, seed, progress):
    from tqdm.auto import tqdm

    arms = []
    for k, b in SPEED_SETTINGS:
        for th in THETAS:
            sim = scenes.galaxy(n=n, seed=seed, jacobian_theta=th)
            sim.slod = fidelity._galaxy(k, b, "affine")
            arms.append((_label(th, k, b), sim))
    rows = {label: [] for label, _ in arms}
    for i in tqdm(range(steps), desc=f"speed n={n}", unit="step", disable=not progress):
        # rotate who goes first, so no arm always follows the same neighbour
        for label, sim in arms[i % len(arms):] + arms[: i % len(arms)]:
            t0 = time.perf_counter()
            sim.step()
            wall = time.perf_counter() - t0
            rows[label].append((sim._slod.timings["jacobian"], wall))
    out = {}
    for label, r in rows.items():
        r = np.asarray(r[2:])
        out[label] = {"jacobian_ms": 1e3 * float(np.median(r[:, 0])),
                      "step_ms": 1e3 * float(np.median(r[:, 1]))}
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=float, default=2e5)
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--speed-n", type=float, default=1e6)
    ap.add_argument("--speed-steps", type=int, default=12)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out")
    args = ap.parse_args(argv)
    progress = not os.environ.get("SLODPY_NO_PROGRESS")
    meta = provenance()
    meta.update(argv=sys.argv[1:] if argv is None else list(argv))
    errors, ballistic = fidelity.galaxy_option_errors(
        "jacobian_theta", THETAS, SETTINGS, n=int(args.n), steps=args.steps, seed=args.seed,
        label=_label, progress=progress)
    speed = _speed(int(args.speed_n), args.speed_steps, args.seed, progress)
    meta["load_after"] = list(os.getloadavg())
    result = {"meta": meta, "n": int(args.n), "steps": args.steps,
              "speed_n": int(args.speed_n), "speed_steps": args.speed_steps,
              "thetas": THETAS, "settings": SETTINGS, "speed_settings": SPEED_SETTINGS,
              "ballistic": ballistic, "errors": errors, "speed": speed}
    print(f"ballistic pos RMS {ballistic['pos_rms_final']:.4g}")
    for th in THETAS:
        cells = [errors[_label(th, k, b)]["pos_rms_final"] for k, b in SETTINGS]
        times = [speed[_label(th, k, b)] for k, b in SPEED_SETTINGS]
        print(f"jacobian_theta {th}: pos RMS " + " ".join(f"{v:.5g}" for v in cells)
              + " | jacobian/step ms " + " ".join(f"{t['jacobian_ms']:.1f}/{t['step_ms']:.1f}"
                                                  for t in times))
    if args.out:
        Path(args.out).write_text(json.dumps(result, indent=1, default=float))
        print(f"written to {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
