"""Barnes-Hut before and after a change, timed interleaved in one process.

Run (on a quiet machine if there is one)::

    python benchmarks/nbody_ab.py --old ce40459 --out benchmarks/results/nbody_ab.json

``--old`` names a commit whose ``slodpy/_core/_nbody.pyx`` (with the
``_nbody_*.pxi`` it includes) is compiled here as a separately named extension
(``_nbody_old``, the flags of ``meson.build``: ``-O3``, OpenMP, the same Cython
directives), and whose ``slodpy/nbody.py`` is loaded on top of it as
``nbody_old``; the installed ``slodpy.nbody`` is the new one. Both get the same
bodies, and every setting alternates one call of the old code with one of the
new, so both see the same machine load. Reported per setting (case, theta,
precision): the best time of each arm, the median of the per-pair ratios
new / old, and the largest relative difference between the two arms'
accelerations (the change may move the float rounding, not the tree's
approximation).

The cases are ``benchmarks/nbody_scaling.py``'s hard cases (N = 1e5 by
default), at the thetas where issue 14's equal-p99 comparison picks its arms.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
import types
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

import nbody_scaling as ns  # noqa: E402
from old_build import compile_old_extension, git_show  # noqa: E402

import slodpy.nbody as nb_new  # noqa: E402
from slodpy.log import provenance  # noqa: E402


def build_old(commit: str, workdir: Path):
    """Compile ``commit``'s Barnes-Hut core as ``_nbody_old``; return its ``nbody`` module."""
    sys.modules["_nbody_old"] = compile_old_extension(commit, "_nbody", workdir)
    src = git_show(commit, "slodpy/nbody.py")
    line = "from slodpy._core import _nbody"
    if line not in src:
        raise RuntimeError(f"{commit}'s slodpy/nbody.py does not import its core as expected")
    mod = types.ModuleType("nbody_old")
    mod.__file__ = str(workdir / "nbody_old.py")
    exec(compile(src.replace(line, "import _nbody_old as _nbody"), mod.__file__, "exec"),
         mod.__dict__)
    return mod


def compare(old, new, cases, thetas, precisions, n, rounds, workers):
    rows = []
    for case in cases:
        pos, mass = ns.HARD_CASES[case](n, seed=2024)[:2]
        for theta in thetas:
            for prec in precisions:
                kw = dict(method="barnes-hut", theta=theta, precision=prec, workers=workers)
                a_old = old.accelerations(pos, mass, **kw)
                a_new = new.accelerations(pos, mass, **kw)
                times = {"old": [], "new": []}
                for r in range(rounds):
                    arms = (("old", old), ("new", new))
                    if r % 2:
                        arms = arms[::-1]
                    for name, mod in arms:
                        t0 = time.perf_counter()
                        mod.accelerations(pos, mass, **kw)
                        times[name].append(time.perf_counter() - t0)
                ratio = np.array(times["new"]) / np.array(times["old"])
                diff = np.linalg.norm(a_new - a_old, axis=1) / np.linalg.norm(a_old, axis=1)
                row = {"case": case, "n": n, "theta": theta, "precision": prec,
                       "old_best_s": min(times["old"]), "new_best_s": min(times["new"]),
                       "ratio_median": float(np.median(ratio)),
                       "ratio_best": min(times["new"]) / min(times["old"]),
                       "max_rel_diff": float(diff.max()), "times": times}
                rows.append(row)
                print(f"{case:>17s} theta={theta:<5} {prec:>6s}: old {row['old_best_s']:.3f} s "
                      f"new {row['new_best_s']:.3f} s  new/old median {row['ratio_median']:.3f} "
                      f"(best {row['ratio_best']:.3f})  max diff {row['max_rel_diff']:.1e}",
                      flush=True)
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--old", required=True, help="the commit to compare against")
    ap.add_argument("--n", type=float, default=1e5)
    ap.add_argument("--cases", nargs="+", default=list(ns.HARD_CASES))
    ap.add_argument("--thetas", nargs="+", type=float, default=[0.7, 1.0, 1.05])
    ap.add_argument("--precisions", nargs="+", default=["double", "mixed"])
    ap.add_argument("--rounds", type=int, default=10)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", type=Path, help="JSON results file")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        old = build_old(args.old, Path(tmp))
        rows = compare(old, nb_new, args.cases, args.thetas, args.precisions, int(args.n),
                       args.rounds, args.workers)
    out = {"provenance": provenance(), "old_commit": args.old, "workers": args.workers,
           "rounds": args.rounds, "command": " ".join(sys.argv), "rows": rows}
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(out, indent=1) + "\n")
        print(f"wrote {args.out}")
    return out


if __name__ == "__main__":
    main()
