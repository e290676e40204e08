"""Issue #11's error-budget target: smoke whose turbulence doubles halfway through.

Full detail, every fixed setting of ``error_calibration.SETTINGS`` and the
:class:`~slodpy.slod.error_budget.ErrorBudgetController` (density L1 bound
``--bound``, calibrated by ``benchmarks/results/error_calibration.json``) run from one
seed, **interleaved step by step** in one process. At step ``steps / 2`` each
run's turbulence is replaced by one of twice the amplitude (same seed, same
field). Every ``--every`` steps the density L1 (mean over 8/16/32 bins) of each
run against full detail is logged. The target: the controller's L1 stays under
the bound at every snapshot, at a cost (median step time) at most 1.5x that of
the cheapest fixed setting that also stays under it.

Run::

    python benchmarks/error_budget_target.py --n 20000 --steps 240 --bound 0.4 \\
        --out benchmarks/results/error_budget_target.json
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import numpy as np

from slodpy import metrics, scenes
from slodpy.forces import Turbulence
from slodpy.log import provenance
from slodpy.slod import SLODParams
from slodpy.slod.error_budget import ErrorBudgetController

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from error_calibration import SETTINGS  # noqa: E402


def _params(k, b):
    return SLODParams(k, b, velocity_ratio=0.3, relative_angle=60.0, rest_speed=0.1)


def _double_turbulence(sim):
    forces = sim.engine.forces
    for i, f in enumerate(forces):
        if isinstance(f, Turbulence):
            forces[i] = Turbulence(2.0 * f.amplitude, f.scale, f.octaves, seed=f.seed,
                                   time_scale=f.time_scale, modes=f.modes,
                                   lacunarity=f.lacunarity, gain=f.gain,
                                   extended_bodies=f.extended_bodies)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=float, default=2e4)
    ap.add_argument("--steps", type=int, default=240)
    ap.add_argument("--every", type=int, default=20)
    ap.add_argument("--bound", type=float, default=0.4)
    ap.add_argument("--calibration", default=os.path.join(
        os.path.dirname(os.path.abspath(__file__)), "results", "error_calibration.json"))
    ap.add_argument("--fit", default="density_l1_peak",
                    help="which fit of the calibration file maps the residual to the bounded "
                         "metric (default: the peak density L1 over the snapshots, the quantity "
                         "the bound is stated on)")
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    from tqdm.auto import tqdm


    n = int(args.n)
    with open(args.calibration) as fh:
        fits = json.load(fh)["fits"]
    if args.fit not in fits:
        raise SystemExit(f"--fit {args.fit!r} is not in {args.calibration} (has {sorted(fits)})")
    fit = fits[args.fit]
    arms = {"full": scenes.build("smoke", n=n, seed=0, prefill=True)}
    for k, b in SETTINGS:
        sim = scenes.build("smoke", n=n, seed=0, prefill=True)
        sim.slod = _params(k, b)
        arms[f"fixed K={k} B={b}"] = sim
    sim = scenes.build("smoke", n=n, seed=0, prefill=True)
    k0, b0 = SETTINGS[len(SETTINGS) // 2]
    sim.slod = _params(k0, b0)
    ctrl = ErrorBudgetController(args.bound, metric="density_l1", calibration=fit, window=10,
                                 bounds={"max_breadth": (0.1, 2.0)})
    sim.add_hook(ctrl)
    arms["error budget"] = sim
    times = {a: [] for a in arms}
    l1 = {a: [] for a in arms if a != "full"}
    order = list(arms)
    for i in tqdm(range(args.steps), disable=bool(os.environ.get("SLODPY_NO_PROGRESS"))):
        if i == args.steps // 2:
            for s in arms.values():
                _double_turbulence(s)
        for a in order[i % len(order):] + order[: i % len(order)]:
            times[a].append(arms[a].step()["wall_time"])
        if (i + 1) % args.every == 0:
            ref = arms["full"].particles.pos
            for a in l1:
                l1[a].append(float(metrics.density_l1(ref, arms[a].particles.pos)["mean"]))
    res = {"bound": args.bound, "calibration": fit, "fit": args.fit, "n": n, "steps": args.steps,
           "every": args.every, "arms": {}}
    for a in arms:
        res["arms"][a] = {"ms_per_step": 1e3 * float(np.median(times[a][2:])),
                          "density_l1": l1.get(a), "max_l1": max(l1[a]) if a in l1 else 0.0}
    under = {a: r for a, r in res["arms"].items() if a.startswith("fixed")
             and r["max_l1"] <= args.bound}
    cheapest = min(under, key=lambda a: under[a]["ms_per_step"]) if under else None
    eb = res["arms"]["error budget"]
    res["cheapest_fixed_under_bound"] = cheapest
    res["under_bound_always"] = eb["max_l1"] <= args.bound
    res["cost_ratio"] = (eb["ms_per_step"] / under[cheapest]["ms_per_step"]) if cheapest else None
    res["controller_history"] = ctrl.history
    res["estimates"] = ctrl.estimates
    res["meta"] = {**provenance(), "argv": sys.argv[1:]}
    for a, r in res["arms"].items():
        print(f"{a:>22}: {r['ms_per_step']:.2f} ms/step, max density L1 {r['max_l1']:.3f}")
    print(f"error budget under the bound at every snapshot: {res['under_bound_always']}; "
          f"cheapest fixed under it: {cheapest}; cost ratio {res['cost_ratio']}")
    if args.out:
        with open(args.out, "w") as fh:
            json.dump(res, fh, indent=1)
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
