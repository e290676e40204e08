"""The n-body pair kernels level by level: cost per pair, and where Barnes-Hut's time goes.

For every kernel level this CPU has (``slodpy.nbody.simd_levels()``:
portable C, AVX2 + FMA, AVX-512), with the levels interleaved round by round
in one process and the best round kept:

* direct summation on one thread, in CPU seconds per pair (``time.process_time``,
  so a second job on the machine does not inflate it): accelerations,
  potentials, accelerations with the tidal tensor;
* Barnes-Hut at N = 1e5 (Plummer sphere, monopole theta 0.8 and quadrupole
  theta 0.9, 2 threads, wall time) next to pytreegrav at theta 0.7, with the
  tree build's share (``slodpy.nbody._build_tree``) and the interactions per
  target of the walk.

Usage::

    python benchmarks/nbody_kernels.py                    # writes nbody_kernels.json
    python benchmarks/nbody_kernels.py --repeats 5 --n-direct 12000

Writes ``benchmarks/results/nbody_kernels.json`` and prints a markdown table.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
JSON_PATH = ROOT / "benchmarks" / "results" / "nbody_kernels.json"


def measure(n_direct, n_tree, repeats, threads):
    import numpy as np
    import pytreegrav

    import slodpy.nbody as nb
    from slodpy._core import _nbody

    levels = nb.simd_levels()
    pos, _, mass = nb.plummer_sphere(n_direct, seed=1)
    tpos, _, tmass = nb.plummer_sphere(n_tree, seed=2024)
    h = np.zeros(n_tree)
    pytreegrav.Accel(tpos[:5000], tmass[:5000], h[:5000], theta=0.7, parallel=True,
                     method="tree")
    n_tid = n_direct // 3
    direct = {
        "acc": (lambda: nb.accelerations(pos, mass, method="direct", workers=1), n_direct**2),
        "pot": (lambda: nb.potential(pos, mass, method="direct", workers=1), n_direct**2),
        "acc+tidal": (lambda: nb.accelerations(pos[:n_tid], mass[:n_tid], method="direct",
                                               workers=1, tidal=True), n_tid**2),
    }
    tree = {"mono 0.8": dict(theta=0.8, quadrupole=False),
            "quad 0.9": dict(theta=0.9, quadrupole=True)}
    best = {}
    inter = {}

    def keep(key, dt):
        best[key] = min(best.get(key, np.inf), dt)

    p = nb._prepare(tpos, tmass, "barnes-hut", 0.8, 0.0, 1.0, False, None, threads)
    for _ in range(repeats):
        time.sleep(0.2)
        t0 = time.perf_counter()
        pytreegrav.Accel(tpos, tmass, h, theta=0.7, parallel=True, method="tree")
        keep(("pytreegrav", "tree 0.7"), time.perf_counter() - t0)
        t0 = time.perf_counter()
        nb._build_tree(p)
        keep(("any", "tree build"), time.perf_counter() - t0)
        for level in levels:
            nb.use_simd(level)
            for name, (fn, _) in direct.items():
                t0 = time.process_time()
                fn()
                keep((level, name), time.process_time() - t0)
            for name, kw in tree.items():
                time.sleep(0.05)
                t0 = time.perf_counter()
                nb.accelerations(tpos, tmass, method="barnes-hut", workers=threads, **kw)
                keep((level, name), time.perf_counter() - t0)
                inter[name] = _nbody.last_interactions
    nb.use_simd(True)
    rows = []
    for level in levels:
        row = {"level": level}
        for name, (_, pairs) in direct.items():
            row[f"direct {name} ns/pair"] = best[level, name] / pairs * 1e9
        for name in tree:
            row[f"barnes-hut {name} s"] = best[level, name]
            row[f"barnes-hut {name} / pytreegrav"] = (best[level, name]
                                                      / best["pytreegrav", "tree 0.7"])
        rows.append(row)
    base = rows[0]
    for row in rows[1:]:
        for key in list(row):
            if key.startswith(("direct", "barnes-hut")) and not key.endswith("pytreegrav"):
                row[f"speed-up over portable, {key.rsplit(' ', 1)[0]}"] = base[key] / row[key]
    walk = {name: {"pairs_per_target": inter[name][0] / n_tree,
                   "cells_per_target": inter[name][1] / n_tree} for name in tree}
    return {"levels": list(levels), "n_direct": n_direct, "n_tree": n_tree,
            "rows": rows, "pytreegrav_tree_0.7_s": best["pytreegrav", "tree 0.7"],
            "tree_build_s": best["any", "tree build"], "walk": walk}


def markdown(res) -> str:
    out = [f"Direct: N = {res['n_direct']} (tidal: a third), one thread, CPU ns per pair; "
           f"Barnes-Hut: N = {res['n_tree']}, {res['threads']} threads, wall s "
           f"(pytreegrav θ = 0.7: {res['pytreegrav_tree_0.7_s']:.3f} s; tree build "
           f"{res['tree_build_s']:.3f} s).", "",
           "| level | direct acc | direct pot | direct acc+tidal | BH mono 0.8 | "
           "BH quad 0.9 |", "| --- | --- | --- | --- | --- | --- |"]
    for r in res["rows"]:
        out.append(f"| {r['level']} | {r['direct acc ns/pair']:.2f} ns | "
                   f"{r['direct pot ns/pair']:.2f} ns | {r['direct acc+tidal ns/pair']:.2f} ns | "
                   f"{r['barnes-hut mono 0.8 s']:.3f} s "
                   f"({r['barnes-hut mono 0.8 / pytreegrav']:.2f}x) | "
                   f"{r['barnes-hut quad 0.9 s']:.3f} s "
                   f"({r['barnes-hut quad 0.9 / pytreegrav']:.2f}x) |")
    return "\n".join(out)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n-direct", type=int, default=12000)
    ap.add_argument("--n-tree", type=int, default=100_000)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", type=Path, default=JSON_PATH)
    args = ap.parse_args(argv)
    from nbody_scaling import provenance

    cmd = "python benchmarks/nbody_kernels.py " + " ".join(
        argv if argv is not None else sys.argv[1:])
    res = {**provenance(args.threads), "command": cmd.strip(), "repeats": args.repeats,
           **measure(args.n_direct, args.n_tree, args.repeats, args.threads)}
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(res, indent=1))
    print(markdown(res))
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
