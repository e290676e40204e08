"""Calibrate the error-budget estimate (linearisation residual) against measured error.

Smoke at ``--n``: full detail and fixed SLOD settings from one seed; every SLOD run
samples :func:`slodpy.slod.error_budget.linearisation_residual` every 3 steps, and
is judged against full detail (density L1 mean over snapshots, position RMS) by
:func:`slodpy.baselines.table`, and by its peak density L1 (the largest over the
snapshots, each the mean over scales of :func:`slodpy.metrics.density_l1`: the
quantity a bound "at every snapshot" is stated on, and the one
``error_budget_target.py`` holds). The fit ``metric = gain * residual ** exponent`` is fitted per
metric by :func:`slodpy.slod.error_budget.calibrate`; the JSON holds every pair.
``--figure`` draws the calibration from that JSON (estimate against measured).

Run::

    python benchmarks/error_calibration.py --n 20000 --steps 240 --snapshot-every 20 \\
        --out benchmarks/results/error_calibration.json
    python benchmarks/error_calibration.py --figure benchmarks/results/error_calibration.json \\
        --png docs/figures/error_calibration
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import numpy as np

from slodpy import baselines, metrics, scenes
from slodpy.slod import SLODParams
from slodpy.slod.error_budget import calibrate, linearisation_residual

#: calibrated metrics: time-mean density L1, peak density L1 over the snapshots, position RMS
METRICS = ("density_l1", "density_l1_peak", "pos_rms")
SETTINGS = ((8, 0.2), (16, 0.25), (64, 0.5), (256, 0.75), (512, 1.0), (2048, 2.0))


def _snap(sim):
    p = sim.particles
    return {"pos": p.pos.copy(), "vel": p.vel.copy(), "ids": p.ids.copy(),
            "mass": p.mass.copy(), "step": sim.step_count, "time": sim.t}


def _run(n, steps, every, params, seed=0):
    sim = scenes.build("smoke", n=n, seed=seed, prefill=True)
    if params is not None:
        sim.slod = params
    snaps, res = [], []
    for i in range(steps):
        sim.step()
        if params is not None and (i + 1) % 3 == 0:
            res.append(linearisation_residual(sim, n_sample=512)["residual"])
        if (i + 1) % every == 0:
            snaps.append(_snap(sim))
    return snaps, float(np.mean(res)) if res else 0.0


def measure(n, steps, every):
    full, _ = _run(n, steps, every, None)
    runs, residual = {}, {}
    for k, b in SETTINGS:
        label = f"K={k} B={b}"
        params = SLODParams(k, b, velocity_ratio=0.3, relative_angle=60.0, rest_speed=0.1)
        runs[label], residual[label] = _run(n, steps, every, params)
    rows = baselines.table(full, runs, ("density", "position"), scene="smoke")
    pairs = [{"setting": lab, "residual": residual[lab],
              "density_l1": rows[lab]["density_l1_mean"],
              "density_l1_peak": max(float(metrics.density_l1(a["pos"], b["pos"])["mean"])
                                     for a, b in zip(full, runs[lab], strict=True)),
              "pos_rms": rows[lab]["pos_rms"]}
             for lab in runs]
    fits = {m: calibrate([p["residual"] for p in pairs], [p[m] for p in pairs])
            for m in METRICS}
    return {"pairs": pairs, "fits": fits, "n": n, "steps": steps, "snapshot_every": every}


def draw(path, out):
    """Estimated (gain x residual) against measured error, per metric, from the JSON."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    from slodpy import figures

    with open(path) as fh:
        data = json.load(fh)
    shown = [m for m in METRICS if m in data["fits"]]
    units = {"pos_rms": " (m)"}
    fig, axes = plt.subplots(1, len(shown), figsize=(4.5 * len(shown), 4.0))
    for ax, metric in zip(np.atleast_1d(axes), shown, strict=True):
        unit = units.get(metric, "")
        fit = data["fits"][metric]
        gain, expo = fit["gain"], fit["exponent"]
        est = np.array([gain * p["residual"] ** expo for p in data["pairs"]])
        meas = np.array([p[metric] for p in data["pairs"]])
        ax.loglog(meas, est, "o")
        for p, x, y in zip(data["pairs"], meas, est, strict=True):
            ax.annotate(p["setting"], (x, y), fontsize=7, xytext=(3, 3),
                        textcoords="offset points")
        lo, hi = min(meas.min(), est.min()) / 1.5, max(meas.max(), est.max()) * 1.5
        ax.plot([lo, hi], [lo, hi], "k--", lw=1, label="estimate = measured")
        ax.set_xlabel(f"measured {metric}{unit} against full detail")
        ax.set_ylabel(f"estimate: {gain:.3g} x residual^{expo:.2f}")
        ax.set_title(f"{metric}: spread {data['fits'][metric]['spread']:.2f}x")
        ax.legend(frameon=False, fontsize=8)
        for axis in (ax.xaxis, ax.yaxis):  # log axes over less than a decade: plain labels
            axis.set_minor_formatter(matplotlib.ticker.NullFormatter())
            axis.set_major_formatter(matplotlib.ticker.FormatStrFormatter("%.2g"))
            axis.set_major_locator(matplotlib.ticker.LogLocator(subs=(1.0, 2.0, 5.0)))
    fig.suptitle(f"smoke {data['n']} particles, {data['steps']} steps: error estimate "
                 "calibration", fontsize=10)
    fig.tight_layout()
    return figures.save(fig, out)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=float, default=2e4)
    ap.add_argument("--steps", type=int, default=90)
    ap.add_argument("--snapshot-every", type=int, default=30)
    ap.add_argument("--out", default=None)
    ap.add_argument("--figure", default=None, help="draw from this JSON instead of measuring")
    ap.add_argument("--png", default="error_calibration")
    args = ap.parse_args(argv)
    if args.figure:
        print("\n".join(draw(args.figure, args.png)))
        return
    from slodpy.log import provenance

    prov = provenance()
    meta = {"commit": prov["commit"], "date": prov["date"], "load_before": prov["load"],
            "threads": prov["threads"], "slodpy": prov["slodpy"], "argv": sys.argv[1:]}
    res = measure(int(args.n), args.steps, args.snapshot_every)
    res["meta"] = {**meta, "load_after": list(os.getloadavg())}
    for p in res["pairs"]:
        print(f"{p['setting']:>14}: residual {p['residual']:.3g} m/s^2, density L1 "
              f"{p['density_l1']:.3g} (peak {p['density_l1_peak']:.3g}), "
              f"pos RMS {p['pos_rms']:.3g} m")
    print({m: {k: round(v, 4) for k, v in f.items()} for m, f in res["fits"].items()})
    if args.out:
        with open(args.out, "w") as fh:
            json.dump(res, fh, indent=1)
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
