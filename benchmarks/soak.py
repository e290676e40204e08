"""Soak: long runs of the smoke and the fountain under SLOD and the frame-rate controller.

Each scene is built in its steady state (``prefill``: emission and deaths balance
from the first step), switched to SLOD with its own regions and a
:class:`slodpy.slod.FrameRateController` whose budget is ``--budget`` times the
full-detail step (measured just before, in the same process), then stepped
``--steps`` times on the real clock. Reported per scene:

- resident memory (``/proc/self/statm``) at the start (after the build), after
  the first thousand steps, and at the end; and its largest value sampled every
  thousand steps;
- ``ClusterIndex.check()`` (everything recomputed from scratch) at the end;
- drift of the per-step time: the median of the last thousand steps over the
  median of the first thousand (1 is no drift; the first thousand include the
  controller's settling), and the same for steps 1000-2000 against the last
  thousand (settled against settled);
- particles emitted and killed over the run, the particle count at the end, the
  steps in which the controller changed the settings, the median body count.

Run (one thread, a few minutes a scene here)::

    OMP_NUM_THREADS=1 python benchmarks/soak.py --out benchmarks/results/soak.json

The JSON carries :func:`slodpy.log.provenance` (commit, date, load, threads).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

from slodpy import _validate as V
from slodpy import scenes

#: (scene, steady-state particles)
CASES = (("smoke", 10_000), ("fountain", 10_000))


def resident_mb() -> float:
    """Resident memory of this process in MB (``/proc/self/statm``)."""
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def soak(scene, n, steps, budget, full_steps, seed, progress):
    """One scene: ``steps`` steps under SLOD and the controller; returns the row."""
    from tqdm.auto import tqdm

    full = scenes.build(scene, n=n, seed=seed, prefill=True)
    full_ms = [1e3 * full.step()["wall_time"] for _ in range(full_steps)]
    full_s = float(np.median(full_ms[2:])) / 1e3
    del full
    sim = scenes.build(scene, n=n, seed=seed, prefill=True)
    target = budget * full_s
    scenes.configure_slod(sim, enabled=True, target_fps=1.0 / target)
    rss = {"start": resident_mb()}
    samples = []
    wall = np.empty(steps)
    emitted = killed = changes = 0
    bodies = np.empty(steps)
    every = 1000
    t0 = time.perf_counter()
    with tqdm(total=steps, desc=f"soak {scene}", unit="step",
              disable=not V.show_progress(progress)) as bar:
        for i in range(steps):
            st = sim.step()
            wall[i] = st["wall_time"]
            emitted += st["n_emitted"]
            killed += st["n_killed"]
            changes += bool(st.get("ctrl_changed", 0))
            bodies[i] = st["n_entities"]
            if (i + 1) % every == 0:
                samples.append(resident_mb())
                if i + 1 == every:
                    rss["after_1000"] = samples[-1]
                bar.update(every)
                bar.set_postfix(n=st["n_particles"], bodies=st["n_entities"],
                                rss=f"{samples[-1]:.0f}MB", refresh=False)
    elapsed = time.perf_counter() - t0
    rss["end"] = resident_mb()
    rss["max_sampled"] = max(samples) if samples else rss["end"]
    p = sim.particles
    try:
        sim.clusters.check(p.pos, p.vel, p.mass)
        check = "clean"
    except AssertionError as exc:
        check = str(exc)
    k = min(every, steps // 3)
    first = float(np.median(wall[:k]))
    settled = float(np.median(wall[k:2 * k]))
    last = float(np.median(wall[-k:]))
    return {"scene": scene, "n": n, "steps": steps, "full_ms": 1e3 * full_s,
            "budget_ms": 1e3 * target, "rss_mb": rss, "rss_samples_mb": samples,
            "check": check, "first_ms": 1e3 * first, "settled_ms": 1e3 * settled,
            "last_ms": 1e3 * last, "drift_last_over_first": last / first,
            "drift_last_over_settled": last / settled, "emitted": emitted,
            "killed": killed, "controller_changes": changes,
            "bodies_median": float(np.median(bodies)), "n_end": p.n,
            "clusters_end": sim.clusters.n_clusters,
            "elapsed_s": elapsed,
            "step_ms_per_1000": [1e3 * float(np.median(wall[j:j + every]))
                                 for j in range(0, steps, every)]}


def table(rows) -> str:
    """The Markdown table of docs/benchmarks.md."""
    out = ["| scene | n | steps | full ms | budget ms | RSS start / 1k / end / max MB "
           "| check | step ms first 1k / 1k-2k / last 1k | drift last/first | "
           "last/settled | emitted | killed | controller changes | bodies (median) |",
           "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- "
           "| --- |"]
    for r in rows:
        m = r["rss_mb"]
        out.append(f"| {r['scene']} | {r['n']} | {r['steps']} | {r['full_ms']:.2f} | "
                   f"{r['budget_ms']:.2f} | {m['start']:.0f} / {m.get('after_1000', m['end']):.0f}"
                   f" / {m['end']:.0f} / {m['max_sampled']:.0f} | {r['check']} | "
                   f"{r['first_ms']:.2f} / {r['settled_ms']:.2f} / {r['last_ms']:.2f} | "
                   f"{r['drift_last_over_first']:.2f} | {r['drift_last_over_settled']:.2f} | "
                   f"{r['emitted']} | {r['killed']} | {r['controller_changes']} | "
                   f"{r['bodies_median']:.0f} |")
    return "\n".join(out)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20_000)
    ap.add_argument("--n", type=float, default=None, help="particles (default: per scene)")
    ap.add_argument("--scenes", nargs="+", default=[s for s, _ in CASES],
                    choices=[s for s, _ in CASES])
    ap.add_argument("--budget", type=float, default=1.0,
                    help="controller budget as a fraction of the full-detail step")
    ap.add_argument("--full-steps", type=int, default=30)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    if args.steps < 3:
        raise SystemExit("--steps must be >= 3")
    from slodpy.log import provenance

    meta = provenance()  # at the start: the commit and the load the runs began with
    rows = []
    for scene, n in CASES:
        if scene in args.scenes:
            rows.append(soak(scene, int(args.n or n), args.steps, args.budget,
                             args.full_steps, args.seed, None))
            print(table(rows[-1:]).splitlines()[-1], flush=True)
    res = {"meta": {**meta, "load_end": provenance()["load"], "argv": sys.argv[1:],
                    "command": "OMP_NUM_THREADS=1 python benchmarks/soak.py "
                               + " ".join(sys.argv[1:])},
           "rows": rows, "table": table(rows)}
    print(res["table"])
    if args.out:
        os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
        with open(args.out, "w") as f:
            json.dump(res, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
