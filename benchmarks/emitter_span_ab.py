"""The emitters' sampling before and after the column-wise sums, timed interleaved.

``slodpy.emitters._span`` builds the positions and directions of the disk and
cone emitters one contiguous column at a time, the same sums in the same order
as the broadcast expressions it replaced (``(n, 1) * (3,)`` products, whose
inner dimension of 3 made each pass several times slower). The former
expressions are kept here, in a subclass, so both run on the same machine in
turn: the smoke's disk emitter drawing a step's worth of particles (as at 1e6:
about 5 500), rounds alternating. Reported: the median time of each arm, the
median of the per-round ratios new / old, and whether both drew the same bits.

Run::

    python benchmarks/emitter_span_ab.py --out benchmarks/results/emitter_span_ab.json
"""

from __future__ import annotations

import argparse
import copy
import json
import sys
import time
from pathlib import Path

import numpy as np

from slodpy import scenes
from slodpy.emitters import DiskEmitter
from slodpy.log import provenance


class BroadcastDisk(DiskEmitter):
    """The disk emitter with the broadcast expressions of before (3-D)."""

    def _positions(self, rng, n):
        r = self.radius * np.sqrt(rng.uniform(0.0, 1.0, n))
        phi = rng.uniform(0.0, 2.0 * np.pi, n)
        return (self.center + (r * np.cos(phi))[:, None] * self._plane[0]
                + (r * np.sin(phi))[:, None] * self._plane[1])

    def _cone_directions(self, rng, n, half_angle_deg):
        alpha = np.radians(half_angle_deg)
        cos_t = 1.0 - rng.uniform(0.0, 1.0, n) * (1.0 - np.cos(alpha))
        sin_t = np.sqrt(np.maximum(1.0 - cos_t * cos_t, 0.0))
        phi = rng.uniform(0.0, 2.0 * np.pi, n)
        return (cos_t[:, None] * self._frame[0]
                + (sin_t * np.cos(phi))[:, None] * self._frame[1]
                + (sin_t * np.sin(phi))[:, None] * self._frame[2])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=5555, help="particles drawn per call")
    ap.add_argument("--rounds", type=int, default=400)
    ap.add_argument("--out")
    args = ap.parse_args(argv)
    meta = provenance()
    meta.update(argv=sys.argv[1:])
    new = scenes.smoke(n=1_000_000).emitters[0]
    old = copy.deepcopy(new)
    old.__class__ = BroadcastDisk
    same = all(np.array_equal(a, b) for a, b in zip(old.sample(args.rows), new.sample(args.rows),
                                                    strict=True))
    t_old, t_new = [], []
    for k in range(args.rounds):
        for arm, times in ((old, t_old), (new, t_new)) if k % 2 == 0 else \
                ((new, t_new), (old, t_old)):
            t0 = time.perf_counter()
            arm.sample(args.rows)
            times.append(time.perf_counter() - t0)
    ratio = float(np.median(np.array(t_new) / np.array(t_old)))
    result = {"meta": meta, "rows": args.rows, "rounds": args.rounds,
              "old_ms": 1e3 * float(np.median(t_old)), "new_ms": 1e3 * float(np.median(t_new)),
              "new_over_old": ratio, "same_bits": bool(same)}
    print(f"disk emitter, {args.rows} rows: old {result['old_ms']:.3f} ms, new "
          f"{result['new_ms']:.3f} ms, new/old {ratio:.3f}, same bits {same}")
    if args.out:
        Path(args.out).write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
