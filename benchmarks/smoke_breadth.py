"""What sets the smoke's SLOD error: the clusters' breadth B, or their size K?

The smoke's turbulence (``scenes.smoke``: curl noise of wavelength 1.5 m in
three octaves, the finest 0.375 m) has structure at every scale down to its
last octave. Affine clusters linearise the flow about their centre of mass, so
their error should follow how far their members reach (the breadth limit B)
against that structure, not how many members they hold (K). This sweep tells
the two apart: affine clusters at one breadth and several K, and at one large
K (so that the breadth binds) over a range of B, each stepped **interleaved**
with full detail in one process (``fidelity.interleaved``), its error against
full detail at the end beside the frozen, ballistic and resolution-floor
baselines (``baselines.table``, the smoke's metrics: density L1 over the
plume's robust extent at several scales, the plume's height and width).

Run (the error and the speed from the same run)::

    python benchmarks/smoke_breadth.py --n 1e6 --steps 120 \\
        --out benchmarks/results/smoke_breadth.json

``slodpy figures benchmarks/results/smoke_breadth.json --out docs/img`` draws
it (:func:`slodpy.figures.breadth_study`). Writes, per arm: the per-step and
end-to-end speed-ups against full detail, the bodies (clusters and singletons)
at the end, the particles per body, and every error metric; per baseline its
errors; the finest wavelength of the scene's turbulence (m); and the
provenance (commit, date, load, threads).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import fidelity  # noqa: E402

from slodpy.forces import Turbulence  # noqa: E402

#: (K, B) of the affine arms: K at one breadth, then B at a K that never binds first.
GRID = [(64, 0.35), (256, 0.35), (1024, 0.35),
        (4096, 0.25), (4096, 0.35), (4096, 0.5), (4096, 0.7), (4096, 1.0), (4096, 1.4),
        (4096, 2.0)]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=float, default=1e6, help="particles")
    ap.add_argument("--steps", type=int, default=120, help="steps of 1/30 s")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, help="results JSON")
    args = ap.parse_args(argv)
    n = int(args.n)
    args.scene = "smoke"
    meta = fidelity._meta(args)
    arms = [(f"affine K={k} B={b}", fidelity._smoke(k, b, "affine")) for k, b in GRID]
    timed = fidelity.interleaved("smoke", n, args.steps, arms, seed=args.seed,
                                 snapshot_every=args.steps)
    speed = fidelity.speedups(timed)
    errors = fidelity._errors(args, timed, arms, n, args.steps)
    turb = next(f for f in fidelity._build("smoke", 0, args.seed).engine.forces
                if isinstance(f, Turbulence))
    res = {"kind": "slod_breadth", "meta": meta, "n": n, "steps": args.steps,
           "finest_wavelength": turb.finest_wavelength,
           "target_speedup": 5.0,  # issue 10's smoke target: 5x at <= 2x the floor
           "settings": {label: {"max_cluster_size": k, "max_breadth": b}
                        for (label, _), (k, b) in zip(arms, GRID, strict=True)},
           "arms": {}, "baselines": {}}
    for kind in ("frozen", "ballistic", "floor"):
        res["baselines"][kind] = errors[kind]
    print(f"{'':24s} {'x/step':>7s} {'x e2e':>6s} {'bodies':>7s} {'n/body':>6s} "
          f"{'L1':>6s} {'L1 b8':>6s} {'L1 b32':>6s}")
    for kind in ("frozen", "ballistic", "floor"):
        e = errors[kind]
        print(f"{kind:24s} {'':7s} {'':6s} {'':7s} {'':6s} {e['density_l1']:6.3f} "
              f"{e['density_l1_b8']:6.3f} {e['density_l1_b32']:6.3f}")
    for label, _ in arms:
        s = speed[label]
        row = dict(s, particles_per_body=timed[label]["n_particles"] / s["n_bodies"],
                   errors=errors[label])
        res["arms"][label] = row
        e = errors[label]
        print(f"{label:24s} {s['speedup_step']:7.2f} {s['speedup_e2e']:6.2f} "
              f"{s['n_bodies']:7d} {row['particles_per_body']:6.1f} {e['density_l1']:6.3f} "
              f"{e['density_l1_b8']:6.3f} {e['density_l1_b32']:6.3f}")
    res["full"] = speed["full"]
    if args.out:
        args.out.write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
