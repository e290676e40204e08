"""Re-entry plausibility and the Lyapunov exponent, written as results JSON.

Run::

    python benchmarks/culling_plausibility.py --out benchmarks/results/culling_plausibility.json \
        --lyapunov benchmarks/results/culling_lyapunov.json \
        --distribution benchmarks/results/culling_distribution.h5

1. The largest Lyapunov exponent at 6.5 rpm (32 rides of 7 cars, 1500 s
   each, Benettin), at a few other speeds (periodic at low and high speed),
   the horizon, and two cars started 10 degrees and 10 deg/s apart.
2. The run-state distribution (64 rides x 7 cars, 3000 s), stored as HDF5
   with its convergence.
3. Beyond the horizon: for absences of 30 s to 600 s after an observation,
   an ensemble of 1000 full simulations from the observed state with starts
   perturbed by the viewer's observation error (normal, 0.05 rad and
   0.05 rad/s: ``delta_obs`` of the horizon) against 1000 re-entry samples:
   KS two-sample p-value and Wasserstein-1 distance for phi and phi', against
   the Wasserstein distance between two halves of the ensemble (mean and
   standard deviation over 50 random splits), and the mixing time (the
   absence from which samples are plausible from 4 observed starts).
4. Within the horizon: the forward-integrated re-entry state against the
   uninterrupted simulation (largest absolute difference) for absences of
   1 s to 55 s (the model integrates forward up to max(horizon, mixing
   time)), and the RK4 integrator's own error at that step (against
   solve_ivp DOP853 at rtol = atol = 1e-12) over the same times.
"""

import argparse
import json

import numpy as np
from scipy.integrate import solve_ivp

from slodpy.culling import Schedule, TiltAWhirl, TiltParams
from slodpy.culling._bench import meta
from slodpy.culling.distribution import build_distribution
from slodpy.culling.lyapunov import divergence, horizon, largest_lyapunov
from slodpy.culling.plausibility import compare, mixing_time
from slodpy.culling.reentry import ReentryModel
from slodpy.culling.tiltawhirl import car_rhs

H = 1 / 30


def lyapunov_part():
    main = largest_lyapunov(TiltParams(), n_pairs=32, duration=1500.0)
    sweep = []
    for rpm in (1.0, 3.0, 5.0, 6.0, 6.5, 7.0, 8.0, 10.0, 12.0):
        r = largest_lyapunov(TiltParams(rpm=rpm), n_pairs=4, duration=800.0, seed=1)
        sweep.append({"rpm": rpm, "lambda": r["lambda"], "stderr": r["stderr"]})
        print(f"rpm {rpm:5.1f}: lambda = {r['lambda']:+.4f} +- {r['stderr']:.4f} /s", flush=True)
    div = divergence(duration=60.0)
    return {"lambda": main["lambda"], "stderr": main["stderr"], "n_cars": len(main["per_car"]),
            "duration": main["duration"], "h": main["h"], "horizon_s": horizon(main["lambda"]),
            "horizon_params": {"delta_obs": 0.05, "delta_max": 1.0}, "sweep": sweep,
            "divergence": div}


def plausibility_part(dist, lam):
    p1 = TiltParams(n_cars=1)
    n, t0, phi0, dphi0 = 1000, 37.0, 0.5, 0.2
    rng = np.random.default_rng(7)
    model = ReentryModel(dist, 1.0, H)       # always sample: the comparison is the point
    out = []
    for absence in (30.0, 60.0, 120.0, 200.0, 600.0):
        ens = TiltAWhirl(n, p1, Schedule.run_only(), t0=t0,
                         phi=phi0 + 0.05 * rng.standard_normal((n, 1)),
                         dphi=dphi0 + 0.05 * rng.standard_normal((n, 1)))
        ens.advance(int(round(absence / H)), H)
        smp = TiltAWhirl(n, p1, Schedule.run_only(), t0=t0, phi=np.full((n, 1), phi0),
                         dphi=np.full((n, 1), dphi0))
        counts, _ = model.reenter(smp, np.arange(n), ens.t, rng)
        row = {"absence_s": absence, "n": n, "methods": counts}
        for name, a, b in (("phi", np.angle(np.exp(1j * ens.phi[:, 0])), smp.phi[:, 0]),
                           ("dphi", ens.dphi[:, 0], smp.dphi[:, 0])):
            row[name] = compare(a, b, rng, splits=50)
            row[name].update({"ensemble": a.tolist(), "samples": b.tolist()})
            print(f"A = {absence:4.0f} s {name:4s}: KS p = {row[name]['ks_p']:.3f}, "
                  f"W(sample, ens) = {row[name]['w_sample_vs_ensemble']:.4f}, W(halves) = "
                  f"{row[name]['w_halves_mean']:.4f} +- {row[name]['w_halves_std']:.4f}",
                  flush=True)
        out.append(row)
    return out


def within_part(dist, lam):
    params, sched = TiltParams(), Schedule()
    model = ReentryModel(dist, max(horizon(lam), 60.0), H, decay_energies=[0.1])
    rng = np.random.default_rng(3)
    rows = []
    for absence in (1.0, 5.0, 10.0, 16.0, 30.0, 55.0):
        t0 = np.array([12.0, 40.0, 80.0])
        phi = rng.uniform(-3, 3, (3, 7))
        full = TiltAWhirl(3, params, sched, t0=t0, phi=phi)
        culled = TiltAWhirl(3, params, sched, t0=t0, phi=phi)
        for _ in range(int(round(absence / H))):
            full.advance(1, H, threads=1)
        model.reenter(culled, np.arange(3), full.t, rng)
        diff = float(max(np.abs(culled.phi - full.phi).max(),
                         np.abs(culled.dphi - full.dphi).max()))
        # the integrator's own error over the same time, for ride 0 car 0
        ref = solve_ivp(car_rhs, (t0[0], full.t[0]), [phi[0, 0], 0.0], method="DOP853",
                        rtol=1e-12, atol=1e-12, args=(params, sched, 0.0)).y[:, -1]
        rk_err = float(max(abs(full.phi[0, 0] - ref[0]), abs(full.dphi[0, 0] - ref[1])))
        rows.append({"absence_s": absence, "max_abs_diff": diff, "rk4_error": rk_err})
        print(f"within horizon, A = {absence:4.1f} s: |re-entry - uninterrupted| = {diff:.2e} "
              f"(RK4 error at h = 1/30: {rk_err:.2e})", flush=True)
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="benchmarks/results/culling_plausibility.json")
    ap.add_argument("--lyapunov", default="benchmarks/results/culling_lyapunov.json")
    ap.add_argument("--distribution", default="benchmarks/results/culling_distribution.h5")
    args = ap.parse_args(argv)
    ly = meta()
    ly.update(lyapunov_part())
    with open(args.lyapunov, "w") as f:
        json.dump(ly, f, indent=1)
    print(f"lambda = {ly['lambda']:.4f} +- {ly['stderr']:.4f} /s, horizon {ly['horizon_s']:.1f} s")
    dist = build_distribution(n_rides=64, duration=3000.0, v_max=4.5, bins=(24, 36, 36))
    dist.save(args.distribution)
    fr, l1 = dist.convergence()
    print(f"distribution: L1(first half, second half) = {l1[-1]:.4f}")
    mix = mixing_time(dist, n_starts=4)
    print(f"mixing time {mix['mixing_time']:.0f} s (converged: {mix['converged']})")
    res = meta()
    res.update({"benchmark": "re-entry plausibility", "lambda": ly["lambda"],
                "horizon_s": ly["horizon_s"], "l1_halves": float(l1[-1]),
                "mixing_time_s": mix["mixing_time"], "mixing_rows": mix["rows"],
                "beyond_horizon": plausibility_part(dist, ly["lambda"]),
                "within_horizon": within_part(dist, ly["lambda"])})
    with open(args.out, "w") as f:
        json.dump(res, f, indent=1)


if __name__ == "__main__":
    main()
