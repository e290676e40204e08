"""The timing targets of issue #11, on the real clock.

- ``smoke``: smoke at ``--n`` (1e6), ``--slod --target-fps`` at 5x the full-detail frame
  rate; median frame time within +-10 % of the budget and p95 at most 1.25x over the
  second half of a 480-step run.
- ``galaxy``: galaxy at ``--n`` (1e6), a budget of 1/20 of the full-detail step; the same
  bounds.
- ``auto``: the fountain and the smoke under ``slod="auto"`` against full detail,
  interleaved step by step in one process: median frame time at most 1.1x full detail's.

The full-detail frame time is the median of ``--full-steps`` steps (first two left out),
measured just before the controlled run in the same process. Run::

    python benchmarks/controller_targets.py smoke --n 1e6 --out benchmarks/results/ctrl_smoke.json
    python benchmarks/controller_targets.py galaxy --n 1e6 --workers 1 \\
        --out benchmarks/results/ctrl_galaxy.json
    python benchmarks/controller_targets.py auto --n 2e5 --steps 300 \\
        --out benchmarks/results/ctrl_auto.json

Each JSON carries the commit, date, machine load and thread count.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import numpy as np

from slodpy import scenes


def _meta(args):
    from slodpy.log import provenance

    p = provenance()
    return {"commit": p["commit"], "date": p["date"], "load_before": p["load"],
            "threads": p["threads"], "omp_num_threads": p["omp_num_threads"],
            "argv": sys.argv[1:]}


def _kw(scene, workers):
    kw = {"prefill": True} if scene in ("smoke", "fountain") else {}
    if scene == "galaxy" and workers is not None:
        kw["workers"] = workers
    return kw


def _budget_run(scene, n, steps, full_steps, fraction, workers, progress):
    from tqdm.auto import tqdm

    full = scenes.build(scene, n=n, seed=0, **_kw(scene, workers))
    ft = [full.step()["wall_time"] for _ in tqdm(range(full_steps), desc=f"{scene} full",
                                                  disable=not progress)]
    full_s = float(np.median(ft[2:]))
    del full
    target = fraction * full_s
    sim = scenes.build(scene, n=n, seed=0, **_kw(scene, workers))
    scenes.configure_slod(sim, enabled=True, target_fps=1.0 / target)
    ctrl = sim._hooks[0]
    wall, bodies = [], []
    for _ in tqdm(range(steps), desc=f"{scene} SLOD + controller", disable=not progress):
        st = sim.step()
        wall.append(st["wall_time"])
        bodies.append(st["n_entities"])
    late = np.array(wall[steps // 2:]) / target
    median, p95 = float(np.median(late)), float(np.percentile(late, 95))
    return {"scene": scene, "n": n, "steps": steps, "full_ms": 1e3 * full_s,
            "full_step_ms": [1e3 * w for w in ft], "budget_ms": 1e3 * target,
            "budget_fraction": fraction, "median_ratio": median, "p95_ratio": p95,
            "median_met": abs(median - 1.0) <= 0.10, "p95_met": p95 <= 1.25,
            "step_ms": [1e3 * w for w in wall], "bodies": bodies,
            "history": [{k: (v if k != "settings" else {n_: list(s_) for n_, s_ in v.items()})
                         for k, v in h.items()} for h in ctrl.history],
            "final": {"settings": {k: list(v) for k, v in ctrl.settings.items()},
                      "relax_level": ctrl._relax, "detail_level": ctrl._detail}}


def _auto(n, steps, progress):
    from tqdm.auto import tqdm

    out = []
    for scene in ("fountain", "smoke"):
        full = scenes.build(scene, n=n, seed=0, prefill=True)
        auto = scenes.build(scene, n=n, seed=0, prefill=True)
        scenes.configure_slod(auto, enabled="auto")
        wf, wa = [], []
        for i in tqdm(range(steps), desc=f"{scene} auto vs full", disable=not progress):
            pair = ((full, wf), (auto, wa)) if i % 2 else ((auto, wa), (full, wf))
            for sim, w in pair:
                w.append(sim.step()["wall_time"])
        half = steps // 2
        ratio = float(np.median(wa[half:]) / np.median(wf[half:]))
        out.append({"scene": scene, "n": n, "steps": steps,
                    "full_ms": 1e3 * float(np.median(wf[half:])),
                    "auto_ms": 1e3 * float(np.median(wa[half:])), "ratio": ratio,
                    "met": ratio <= 1.1, "slod_on_at_end": bool(auto.auto.slod_on),
                    "decisions": auto.auto.decisions, "summary": auto.auto.summary()})
        del full, auto
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("target", choices=("smoke", "galaxy", "auto"))
    ap.add_argument("--n", type=float, default=1e6)
    ap.add_argument("--steps", type=int, default=480)
    ap.add_argument("--full-steps", type=int, default=10)
    ap.add_argument("--workers", type=int, default=None, help="threads of the galaxy runs")
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    progress = not os.environ.get("SLODPY_NO_PROGRESS")
    meta = _meta(args)
    n = int(args.n)
    if args.target == "auto":
        res = {"auto": _auto(n, args.steps, progress)}
        for r in res["auto"]:
            print(f"{r['scene']} n={n}: auto {r['auto_ms']:.2f} ms vs full {r['full_ms']:.2f} "
                  f"ms = {r['ratio']:.2f}x (target <= 1.1: {'met' if r['met'] else 'missed'})")
            for line in r["summary"]:
                print("   ", line)
    else:
        fraction = 0.2 if args.target == "smoke" else 0.05
        res = _budget_run(args.target, n, args.steps, args.full_steps, fraction, args.workers,
                          progress)
        print(f"{args.target} n={n}: full {res['full_ms']:.1f} ms, budget {res['budget_ms']:.1f} "
              f"ms; second half median {res['median_ratio']:.2f}x, p95 {res['p95_ratio']:.2f}x "
              f"the budget (median within 10 %: {res['median_met']}, p95 <= 1.25: "
              f"{res['p95_met']}); final {res['final']}")
    res["meta"] = {**meta, "load_after": list(os.getloadavg())}
    if args.out:
        os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
        with open(args.out, "w") as fh:
            json.dump(res, fh, indent=1, default=float)
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
