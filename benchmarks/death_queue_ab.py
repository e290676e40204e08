"""The particles' death queue before and after the time buckets, interleaved in one process.

Before: sorted chunks, one per push, each popped in a Python loop (the smoke at
1e6 kept about 430 of them, some 140 due at every step) and the popped entries
checked in NumPy. After: ``slodpy._core._queue.BucketQueue``, entries appended
to buckets of time and popped and checked in one compiled pass. The former
queue and expiry are kept here, in a subclass, so both arms run the same scene
on the same machine in turn: the smoke, prefilled, at full detail (``--slod``:
under SLOD at the controller's coarsest sizes, rigid, 1024 and breadth 16),
first warmed past a lifetime's worth of swap-removes, then stepped in rounds
alternating which arm goes first. Reported: the medians of each arm's whole
step and of its expiry (``ParticleSet.expired_rows``), the medians of the
per-round ratios new / old, and whether both arms ended with the same bits.

Run::

    python benchmarks/death_queue_ab.py --out benchmarks/results/death_queue_ab.json
    python benchmarks/death_queue_ab.py --slod --out benchmarks/results/death_queue_ab_slod.json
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
from slodpy.log import provenance
from slodpy.particles import _NO_ROWS, ParticleSet, _sorted_unique


def _death_keys(birth, life):
    """The former death keys, in NumPy (now ``death_key`` in ``slodpy/_core/_queue.pyx``)."""
    key = birth + life
    margin = 4.0 * np.finfo(np.float64).eps * (np.abs(birth) + np.abs(life))
    np.subtract(key, margin, out=key, where=np.isfinite(margin))
    return key


class FormerDeathQueue:
    """The former queue: rows keyed by when they may die, as sorted chunks (one per push)."""

    max_chunks = 2048

    def __init__(self):
        self._keys, self._rows, self._start = [], [], []
        self._heads = np.empty(0)

    def __len__(self):
        return sum(k.size - s for k, s in zip(self._keys, self._start, strict=True))

    def next_key(self):
        return float(self._heads.min()) if self._heads.size else np.inf

    def queue_rows(self, rows, birth, life):
        self.push(_death_keys(birth[rows], life[rows]), rows)

    def push(self, keys, rows):
        fin = np.isfinite(keys)
        if not fin.all():
            keys, rows = keys[fin], rows[fin]
        if not keys.size:
            return
        o = np.argsort(keys)
        keys, rows = keys[o], rows[o]
        self._keys.append(keys)
        self._rows.append(rows)
        self._start.append(0)
        self._heads = np.append(self._heads, keys[0])
        if len(self._keys) > self.max_chunks:
            self._merge_far()

    def pop(self, t):
        due = np.flatnonzero(self._heads <= t)
        if not due.size:
            return np.empty(0), _NO_ROWS
        ks, rs = [], []
        for c in due.tolist():
            keys, a = self._keys[c], self._start[c]
            b = int(np.searchsorted(keys, t, side="right"))
            ks.append(keys[a:b])
            rs.append(self._rows[c][a:b])
            self._start[c] = b
            self._heads[c] = keys[b] if b < keys.size else np.inf
        gone = np.isinf(self._heads)
        if gone.any():
            keep = np.flatnonzero(~gone).tolist()
            self._keys = [self._keys[c] for c in keep]
            self._rows = [self._rows[c] for c in keep]
            self._start = [self._start[c] for c in keep]
            self._heads = self._heads[keep]
        return np.concatenate(ks), np.concatenate(rs)

    def _merge_far(self):
        order = np.argsort(self._heads)
        near, far = order[: order.size // 2].tolist(), order[order.size // 2:].tolist()
        keys = np.concatenate([self._keys[c][self._start[c]:] for c in far])
        rows = np.concatenate([self._rows[c][self._start[c]:] for c in far])
        self._keys = [self._keys[c] for c in near]
        self._rows = [self._rows[c] for c in near]
        self._start = [self._start[c] for c in near]
        self._heads = self._heads[near]
        o = np.argsort(keys)
        self._keys.append(keys[o])
        self._rows.append(rows[o])
        self._start.append(0)
        self._heads = np.append(self._heads, keys[o[0]])


class FormerParticles(ParticleSet):
    """The particle set with the former queue and its NumPy expiry."""

    def _expiry(self):
        scan = self._scan
        if scan is not None and scan[:2] == (self._stamp, self._time):
            return scan[2]
        n, t = self._n, self._time
        keys, rows = self._queue.pop(t)
        if self._due[1].size:
            keys = np.concatenate((self._due[0], keys))
            rows = np.concatenate((self._due[1], rows))
        ok = rows < n
        keys, rows = keys[ok], rows[ok]
        ok = _death_keys(self._birth[rows], self._life[rows]) == keys
        keys, rows = keys[ok], rows[ok]
        rows = _sorted_unique(rows)
        keys = _death_keys(self._birth[rows], self._life[rows])
        dead = t - self._birth[rows] >= self._life[rows]
        if not dead.all():
            self._queue.push(keys[~dead], rows[~dead])
            keys, rows = keys[dead], rows[dead]
        self._due = (keys, rows)
        self._scan = (self._stamp, t, rows)
        return rows


def _build(n, slod, former):
    sim = scenes.build("smoke", n=n, seed=0, prefill=True)
    if slod:
        scenes.configure_slod(sim, enabled=True, max_cluster_size=1024, max_breadth=16.0)
    p = sim.particles
    if former:
        keys, rows = p._queue.entries()
        p.__class__ = FormerParticles
        p._queue = FormerDeathQueue()
        p._queue.push(keys, rows)
    spent = {"expiry": [0.0]}
    f = p.expired_rows

    def timed():
        t0 = time.perf_counter()
        try:
            return f()
        finally:
            spent["expiry"][0] += time.perf_counter() - t0

    p.expired_rows = timed
    return sim, spent


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=float, default=1e6)
    ap.add_argument("--slod", action="store_true", help="both arms under SLOD (rigid, 1024, 16)")
    ap.add_argument("--warm", type=int, default=200,
                    help="steps first (past 4.8 s, the shortest lifetime: the swap-removes' "
                    "entries come due)")
    ap.add_argument("--rounds", type=int, default=40)
    ap.add_argument("--out")
    args = ap.parse_args(argv)
    meta = provenance()
    meta.update(argv=sys.argv[1:])
    n = int(args.n)
    arms = {"old": _build(n, args.slod, True), "new": _build(n, args.slod, False)}
    warm(arms, args.warm)
    times = step_rounds(arms, args.rounds, ("expiry",))
    po, pn = arms["old"][0].particles, arms["new"][0].particles
    same = same_particles(po, pn)
    result = {"meta": meta, "n": n, "slod": args.slod, "warm": args.warm, "rounds": args.rounds,
              "same_bits": same, "queue_entries": {"old": len(po._queue), "new": len(pn._queue)}}
    summarize(times, ("expiry",), result)
    print(f"same bits: {same}")
    if args.out:
        Path(args.out).write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
