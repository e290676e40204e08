"""What a checkpoint costs: save and load time and file size, against one step.

For each scene and size: the prefilled scene (full detail, or under the scene's SLOD
regions with ``--slod``) is run ``--warm`` steps, then ``--repeats`` rounds of (one step,
save, load) are interleaved in one process and the medians reported, with the file size
and the bytes per particle. The loaded simulation is checked to continue bit for bit
(one more step of both, ``np.array_equal`` on positions and velocities). Run::

    OMP_NUM_THREADS=1 python benchmarks/checkpoint_cost.py --n 1e4 1e5 --scenes fountain smoke \\
        --out benchmarks/results/checkpoint_cost.json

The JSON carries ``slodpy.log.provenance()`` (commit, date, load, threads).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time

import numpy as np

import slodpy
from slodpy import scenes
from slodpy.log import provenance


def measure(name, n, slod, warm, repeats, folder):
    kw = {"prefill": True} if name in ("fountain", "smoke") else {}
    if name == "galaxy":
        kw["workers"] = 1
    sim = scenes.build(name, n=n, seed=0, **kw)
    scenes.configure_slod(sim, enabled=slod)
    sim.run(warm, progress=False)
    path = os.path.join(folder, f"{name}-{n}.h5")
    step_s, save_s, load_s = [], [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        sim.step()
        t1 = time.perf_counter()
        sim.save(path)
        t2 = time.perf_counter()
        again = slodpy.load(path)
        t3 = time.perf_counter()
        step_s.append(t1 - t0)
        save_s.append(t2 - t1)
        load_s.append(t3 - t2)
    sim.step()
    again.step()
    exact = bool(np.array_equal(sim.particles.pos, again.particles.pos)
                 and np.array_equal(sim.particles.vel, again.particles.vel))
    size = os.path.getsize(path)
    med = {k: float(np.median(v)) for k, v in
           {"step_s": step_s, "save_s": save_s, "load_s": load_s}.items()}
    return {"scene": name, "n_requested": n, "n_particles": sim.particles.n,
            "slod": bool(slod), "bodies": int(sim.stats["n_entities"]), **med,
            "save_over_step": med["save_s"] / med["step_s"],
            "load_over_step": med["load_s"] / med["step_s"],
            "file_bytes": size, "bytes_per_particle": size / max(sim.particles.n, 1),
            "continues_bit_for_bit": exact}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", nargs="+", type=float, default=[1e4, 1e5])
    ap.add_argument("--scenes", nargs="+", default=["fountain", "smoke", "galaxy"])
    ap.add_argument("--warm", type=int, default=10)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory() as folder:
        for n in args.n:
            for name in args.scenes:
                for slod in (False, True):
                    row = measure(name, int(n), slod, args.warm, args.repeats, folder)
                    rows.append(row)
                    print(f"{name:9s} n={row['n_particles']:>8d} slod={slod!s:5s} "
                          f"step {1e3 * row['step_s']:8.2f} ms  save {1e3 * row['save_s']:8.2f}"
                          f" ms  load {1e3 * row['load_s']:8.2f} ms  "
                          f"{row['bytes_per_particle']:6.1f} B/particle  "
                          f"exact={row['continues_bit_for_bit']}", flush=True)
    given = sys.argv[1:] if argv is None else list(argv)
    out = {"meta": provenance(),
           "command": " ".join(["python benchmarks/checkpoint_cost.py", *given]),
           "repeats": args.repeats, "warm": args.warm, "rows": rows}
    if args.out:
        with open(args.out, "w") as f:
            json.dump(out, f, indent=1)
        print(f"written to {args.out}")


if __name__ == "__main__":
    main()
