"""The wind's gusts and the buoyancy before and after their in-place forms, interleaved.

``Wind.accumulate`` added its uniform gust as an ``(n, d) += (d,)`` broadcast, about
three times slower than adding it one column at a time; ``Buoyancy.accumulate``
made a fresh ``(n,)`` temporary at each of its five operations. Both now make the
same operations in the same order (columns; one temporary, in place). The former
expressions are kept here, in subclasses, so both run on the same machine in turn:
two prefilled smokes at full detail (the scene with both forces), one with the
former forces, stepped in rounds alternating which goes first. Reported: the median
whole step of each arm and of each force's ``accumulate``, the medians of the
per-round ratios new / old, and whether both smokes ended with the same bits.

Run::

    python benchmarks/field_forces_ab.py --out benchmarks/results/field_forces_ab.json
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
from ab_steps import same_particles, step_rounds, summarize, warm

from slodpy import scenes
from slodpy.forces import Buoyancy, Wind
from slodpy.log import provenance


class FormerWind(Wind):
    def accumulate(self, pos, vel, mass, t, out):
        out += self.k * self.gust(t)


class FormerBuoyancy(Buoyancy):
    def accumulate(self, pos, vel, mass, t, out):
        height = np.maximum(pos[:, -1] - self.base, 0.0)
        out[:, -1] += self.strength * np.exp(-height / self.scale_height)


def _build(n, former):
    sim = scenes.build("smoke", n=n, seed=0, prefill=True)
    spent = {"Wind": [0.0], "Buoyancy": [0.0]}
    for f in sim.forces:
        name = type(f).__name__
        if name not in spent:
            continue
        if former:
            f.__class__ = FormerWind if name == "Wind" else FormerBuoyancy
        acc, box = f.accumulate, spent[name]

        def timed(*a, _acc=acc, _box=box, **k):
            t0 = time.perf_counter()
            try:
                return _acc(*a, **k)
            finally:
                _box[0] += time.perf_counter() - t0

        f.accumulate = timed
    return sim, spent


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=float, default=1e6)
    ap.add_argument("--warm", type=int, default=5)
    ap.add_argument("--rounds", type=int, default=30)
    ap.add_argument("--out")
    args = ap.parse_args(argv)
    meta = provenance()
    meta.update(argv=sys.argv[1:])
    n = int(args.n)
    arms = {"old": _build(n, True), "new": _build(n, False)}
    warm(arms, args.warm)
    times = step_rounds(arms, args.rounds, ("Wind", "Buoyancy"))
    same = same_particles(arms["old"][0].particles, arms["new"][0].particles)
    result = {"meta": meta, "n": n, "warm": args.warm, "rounds": args.rounds, "same_bits": same}
    summarize(times, ("Wind", "Buoyancy"), result)
    print(f"same bits: {same}")
    if args.out:
        Path(args.out).write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
