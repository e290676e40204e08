"""The point turbulence kernel before and after a change, interleaved in one process.

``--old`` names a commit whose ``slodpy/_core/_fields.pyx`` is compiled here as
a second extension (``_fields_old``, by ``old_build.compile_old_extension``,
the same flags as ``meson.build``); the installed ``slodpy._core._fields`` is
the new one. Arms, alternated round by round on the same bodies (the
prefilled smoke's particles and its turbulence):

- ``kernel``: ``add_cos_modes`` alone at each size and thread count, old then
  new, and whether both gave the same bits;
- ``ball``: ``add_cos_modes_ball_both`` (the field and slope on SLOD's
  clusters) alone, on the same bodies with radii of the smoke's clusters
  (uniform in 0.05-0.6 m), old then new;
- ``step``: a whole ``Simulation.step`` of the smoke at full detail and under
  affine SLOD (K=512, B=1, ``benchmarks/fidelity.py``'s smoke setting): two
  simulations from one seed, one stepping with the old kernels, one with the
  new, the old ones swapped in for their arm's step only; the two runs must
  stay the same bit for bit.

Per arm the median over rounds (ms and ns per body) and the median of the
per-round ratios new / old.

Run::

    python benchmarks/turbulence_kernel.py --old a16e3d2 \
        --out benchmarks/results/turbulence_kernel.json
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from slodpy import scenes
from slodpy._core import _fields
from slodpy.forces import Turbulence
from slodpy.log import provenance

sys.path.insert(0, str(Path(__file__).resolve().parent))
from old_build import compile_old_extension  # noqa: E402


def _turbulence(sim):
    return next(f for f in sim.engine.forces if isinstance(f, Turbulence))


def _smoke_modes(n):
    """The prefilled smoke of ``n`` particles and its turbulence's tables at t = 0."""
    sim = scenes.smoke(n=n, prefill=True)
    turb = _turbulence(sim)
    wt, ct, *_ = table = turb._modes(3)
    return sim, wt, ct, turb._phase(table, 0.0)


def _ab_row(kind, n, nt, rounds, old, alloc, run):
    """Time ``run(module, *alloc())`` on the old build and the new, in turn, ``rounds``
    times (the output arrays ``alloc`` makes are not timed). One row: medians per body,
    the median of the per-round ratios new / old, and whether both gave the same bits."""
    times = {"old": [], "new": []}
    outs = {}
    for _ in range(rounds):
        for name, mod in (("old", old), ("new", _fields)):
            outs[name] = alloc()
            t0 = time.perf_counter()
            run(mod, *outs[name])
            times[name].append(time.perf_counter() - t0)
    ratio = np.asarray(times["new"]) / np.asarray(times["old"])
    row = {"n": n, "threads": nt,
           "old_ns_per_body": 1e9 * float(np.median(times["old"])) / n,
           "new_ns_per_body": 1e9 * float(np.median(times["new"])) / n,
           "new_over_old": float(np.median(ratio)),
           "same_bits": bool(all(np.array_equal(a, b) for a, b in
                                 zip(outs["old"], outs["new"], strict=True)))}
    print(f"{kind} n={n:.0e} threads={nt}: old {row['old_ns_per_body']:.1f} ns/body, "
          f"new {row['new_ns_per_body']:.1f}, new/old {row['new_over_old']:.3f}, "
          f"same bits {row['same_bits']}", flush=True)
    return row


def kernel_rows(old, sizes, threads, rounds):
    """``add_cos_modes`` old against new on the smoke's particles at each size and count."""
    sim, wt, ct, theta = _smoke_modes(max(sizes))
    rows = []
    for n in sizes:
        pos = np.ascontiguousarray(sim.particles.pos[:n])
        for nt in threads:
            def run(mod, out, pos=pos, nt=nt):
                mod.add_cos_modes(pos, wt, ct, theta, out, nt)

            rows.append(_ab_row("kernel", n, nt, rounds, old,
                                lambda pos=pos: (np.zeros_like(pos),), run))
    return rows


def ball_rows(old, sizes, threads, rounds):
    """``add_cos_modes_ball_both`` old against new on bodies with the clusters' radii."""
    sim, wt, ct, theta = _smoke_modes(max(sizes))
    km = np.ascontiguousarray(np.sqrt((wt ** 2).sum(axis=0)))
    rng = np.random.default_rng(0)
    rows = []
    for n in sizes:
        pos = np.ascontiguousarray(sim.particles.pos[:n])
        radius = rng.uniform(0.05, 0.6, n)
        for nt in threads:
            def run(mod, acc, jac, pos=pos, radius=radius, nt=nt):
                mod.add_cos_modes_ball_both(pos, radius, km, wt, ct, theta, acc, jac, nt)

            rows.append(_ab_row("ball", n, nt, rounds, old,
                                lambda n=n: (np.zeros((n, 3)), np.zeros((n, 3, 3))), run))
    return rows


#: the kernels a smoke step calls, swapped together for the old arm
KERNELS = ("add_cos_modes", "add_cos_modes_ball", "add_cos_modes_ball_both")


def step_row(old, n, steps, slod=False):
    """Whole smoke steps (full detail, or affine SLOD at K=512, B=1), one simulation on
    each build's kernels, alternated."""
    from slodpy.slod import SLODParams

    sims = {"old": scenes.smoke(n=n, prefill=True), "new": scenes.smoke(n=n, prefill=True)}
    if slod:
        for sim in sims.values():
            sim.slod = SLODParams(512, 1.0, velocity_ratio=0.3, relative_angle=60.0,
                                  rest_speed=0.1, motion="affine")
    new_fns = {k: getattr(_fields, k) for k in KERNELS}
    times = {"old": [], "new": []}
    try:
        for _ in range(steps):
            for name in ("old", "new"):
                for k in KERNELS:
                    setattr(_fields, k, getattr(old, k) if name == "old" else new_fns[k])
                t0 = time.perf_counter()
                sims[name].step()
                times[name].append(time.perf_counter() - t0)
    finally:
        for k in KERNELS:
            setattr(_fields, k, new_fns[k])
    keep = slice(2, None)  # the first steps fault pages in
    ratio = np.asarray(times["new"][keep]) / np.asarray(times["old"][keep])
    a, b = sims["old"].particles, sims["new"].particles
    row = {"n": n, "steps": steps, "arm": "affine K=512 B=1" if slod else "full detail",
           "old_ms_per_step": 1e3 * float(np.median(times["old"][keep])),
           "new_ms_per_step": 1e3 * float(np.median(times["new"][keep])),
           "new_over_old": float(np.median(ratio)),
           "same_bits": bool(np.array_equal(a.pos, b.pos) and np.array_equal(a.vel, b.vel)
                             and np.array_equal(a.ids, b.ids))}
    print(f"{row['arm']} smoke step n={n:.0e}: old {row['old_ms_per_step']:.2f} ms, new "
          f"{row['new_ms_per_step']:.2f}, new/old {row['new_over_old']:.3f}, same bits "
          f"{row['same_bits']}", flush=True)
    return row


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--old", required=True, help="commit of the kernel to compare against")
    ap.add_argument("--sizes", type=float, nargs="+", default=[1e5, 1e6])
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--rounds", type=int, default=9)
    ap.add_argument("--steps", type=int, default=24, help="whole smoke steps per arm")
    ap.add_argument("--out", type=Path)
    args = ap.parse_args(argv)
    meta = provenance()
    meta.update(argv=sys.argv[1:], old_commit=args.old, simd_level=_fields.simd_level(),
                simd_levels=list(_fields.SIMD_LEVELS))
    with tempfile.TemporaryDirectory() as tmp:
        old = compile_old_extension(args.old, "_fields", Path(tmp))
        sizes = [int(s) for s in args.sizes]
        res = {"provenance": meta,
               "kernel": kernel_rows(old, sizes, args.threads, args.rounds),
               # clusters: a few thousand to 1e5 bodies (a tenth of the particles or fewer)
               "ball": ball_rows(old, sorted({max(s // 10, 1) for s in sizes}), args.threads,
                                 args.rounds),
               "step": [step_row(old, n, args.steps) for n in sizes],
               "slod_step": [step_row(old, n, args.steps, slod=True) for n in sizes]}
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(res, indent=1) + "\n")
    return res


if __name__ == "__main__":
    main()
