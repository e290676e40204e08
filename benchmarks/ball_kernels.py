"""Cost of turbulence on extended bodies (SLOD clusters), interleaved in one process.

Under SLOD's affine motion each cluster of more than one member needs the
ball-filtered turbulence (its mean over the cluster's ball) and the slope of
its linear fit there, at the same centres and time. Arms, timed in turn
``--rounds`` times on the same bodies, one thread:

- ``point``: the point field (``add_cos_modes``), what a particle costs;
- ``ball field + slope``: the two one-output kernels one after the other;
- ``ball both``: the fused kernel (``add_cos_modes_ball_both``) that
  ``Turbulence.jacobian`` runs, the engine step then reusing the field;
- with ``--old DIR``, ``old field + slope``: the same two kernels of another
  build's ``_fields`` extension in ``DIR`` (a before/after comparison).

Run::

    OMP_NUM_THREADS=1 python benchmarks/ball_kernels.py --out benchmarks/results/ball_kernels.json

Ratios to ``ball field + slope`` are printed and written with the commit, date,
load and threads (``slodpy.log.provenance``).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import sys
import time
from pathlib import Path

import numpy as np

import slodpy
from slodpy._core import _fields
from slodpy.log import provenance


def _load_old(folder):
    so = sorted(Path(folder).glob("_fields*.so"))
    if not so:
        raise SystemExit(f"--old: no _fields*.so in {folder}")
    spec = importlib.util.spec_from_file_location("_fields", so[0])
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=20_000, help="bodies (default 2e4)")
    ap.add_argument("--rounds", type=int, default=15)
    ap.add_argument("--old", help="folder holding another build's _fields extension")
    ap.add_argument("--out", help="results JSON")
    args = ap.parse_args(argv)
    turb = slodpy.Turbulence(2.0, 1.5, 3, seed=2, time_scale=2.0)
    wt, ct, _, _, phase, _ = turb._modes(3)
    km = np.sqrt((wt ** 2).sum(axis=0))
    rng = np.random.default_rng(0)
    n = args.n
    pos = rng.uniform(-3.0, 3.0, (n, 3))
    radius = rng.uniform(0.0, 0.4, n)  # the half breadths of clusters up to B = 0.8 m

    def pair(mod):
        def run(a, j):
            mod.add_cos_modes_ball(pos, radius, km, wt, ct, phase, a, 1)
            mod.add_cos_modes_ball_jacobian(pos, radius, km, wt, ct, phase, j, 1)
        return run

    arms = {
        "point": lambda a, j: _fields.add_cos_modes(pos, wt, ct, phase, a, 1),
        "ball field + slope": pair(_fields),
        "ball both": lambda a, j: _fields.add_cos_modes_ball_both(pos, radius, km, wt, ct,
                                                                 phase, a, j, 1),
    }
    if args.old:
        arms["old field + slope"] = pair(_load_old(args.old))
    times = {k: [] for k in arms}
    for _ in range(args.rounds):
        for name, run in arms.items():
            a, j = np.zeros((n, 3)), np.zeros((n, 3, 3))
            t0 = time.perf_counter()
            run(a, j)
            times[name].append(time.perf_counter() - t0)
    ref = np.median(times["ball field + slope"])
    rows = {k: {"ns_per_body": 1e9 * float(np.median(v)) / n,
                "ratio_to_separate": float(ref / np.median(v))} for k, v in times.items()}
    for k, r in rows.items():
        print(f"{k:20s} {r['ns_per_body']:8.0f} ns/body   "
              f"separate/this {r['ratio_to_separate']:.2f}")
    if args.out:
        meta = provenance()
        meta.update(argv=sys.argv[1:], n=n, rounds=args.rounds)
        Path(args.out).write_text(json.dumps({"meta": meta, "arms": rows}, indent=1))


if __name__ == "__main__":
    main()
