"""How an affine cluster should feel its own mass: the self-gravity ball's radius.

Under ``motion="affine"`` a cluster's members follow the linear part of the
field about its centre of mass. The other bodies' tidal tensor is trace-free
(they are outside the cluster), so a cluster's members would feel no mass
between them; ``NBodyGravity(cluster_self_gravity=c)`` adds the field inside
a homogeneous ball of the cluster's mass and radius
``sqrt(softening^2 + (c s)^2)``, ``s`` its half breadth. This sweep measures
the galaxy's error against full detail for several ``c`` (and without the
term) at the affine settings of ``benchmarks/fidelity.py``, beside the
ballistic baseline. Errors only: the term costs one multiply-add per cluster
and does not change the step's speed.

Run::

    python benchmarks/self_gravity_scale.py --n 50000 --steps 100 \\
        --out benchmarks/results/self_gravity_scale.json

Writes, per scale and setting, the bodies at the end, the position RMS at the last snapshot
(N-body lengths) and the worst relative error of the 10/50/90 % Lagrangian
radii; the ballistic baseline's; and the provenance (commit, date, load,
threads).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import fidelity  # noqa: E402

from slodpy.log import provenance  # noqa: E402

SETTINGS = [(128, 0.5), (512, 1.0), (2048, 2.0), (8192, 4.0)]
SCALES = [None, 0.5, 0.8, 1.0, 1.25, 1.5]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=float, default=5e4)
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out")
    args = ap.parse_args(argv)
    n = int(args.n)
    meta = provenance()
    meta.update(argv=sys.argv[1:] if argv is None else list(argv))
    arms, ballistic = fidelity.galaxy_option_errors(
        "cluster_self_gravity", SCALES, SETTINGS, n=n, steps=args.steps, seed=args.seed,
        label=lambda c, k, b: f"c={c} K={k} B={b}",
        progress=not os.environ.get("SLODPY_NO_PROGRESS"))
    result = {"meta": meta, "n": n, "steps": args.steps, "settings": SETTINGS,
              "scales": SCALES, "ballistic": ballistic, "arms": arms}
    meta["load_after"] = list(os.getloadavg())
    print(f"ballistic: pos RMS {result['ballistic']['pos_rms_final']:.4g}")
    print("scale   " + "  ".join(f"K={k} B={b}" for k, b in SETTINGS))
    for scale in SCALES:
        cells = [result["arms"][f"c={scale} K={k} B={b}"]["pos_rms_final"] for k, b in SETTINGS]
        print(f"{scale!s:6s}  " + "  ".join(f"{v:.4g}" for v in cells))
    if args.out:
        Path(args.out).write_text(json.dumps(result, indent=1, default=float))
        print(f"written to {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
