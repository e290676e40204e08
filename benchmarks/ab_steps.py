"""Two simulations stepped in turn: the round loop of the A/B scripts that keep a former
implementation in a subclass (``death_queue_ab.py``, ``field_forces_ab.py``).

Each arm is ``(sim, spent)`` with ``spent`` a dict ``part -> [seconds]``: one-element
lists that the arm's timed wrappers add to. Rounds alternate which arm steps first.
"""

from __future__ import annotations

import sys
import time

import numpy as np


def warm(arms, steps, every=50):
    """Step both arms ``steps`` times (old then new), saying so on stderr every ``every``."""
    for k in range(steps):
        for sim, _ in arms.values():
            sim.step()
        if (k + 1) % every == 0:
            print(f"warm: step {k + 1}/{steps}", file=sys.stderr, flush=True)


def step_rounds(arms, rounds, parts):
    """Step ``arms["old"]`` and ``arms["new"]`` ``rounds`` times each, in turn.

    Returns ``{arm: {"step": [s, ...], part: [s, ...]}}``: each step's wall time and
    what its wrappers spent in each of ``parts``.
    """
    times = {a: {p: [] for p in ("step", *parts)} for a in arms}
    for k in range(rounds):
        for a in ("old", "new") if k % 2 == 0 else ("new", "old"):
            sim, spent = arms[a]
            for box in spent.values():
                box[0] = 0.0
            t0 = time.perf_counter()
            sim.step()
            times[a]["step"].append(time.perf_counter() - t0)
            for p in parts:
                times[a][p].append(spent[p][0])
    return times


def same_particles(a, b) -> bool:
    """Whether two particle sets hold the same particles bit for bit (rows, ids)."""
    return bool(a.n == b.n and np.array_equal(a.pos, b.pos) and np.array_equal(a.vel, b.vel)
                and np.array_equal(a.ids, b.ids))


def summarize(times, parts, result):
    """Add to ``result`` and print, per part (and ``step``), the medians of each arm (ms)
    and the median of the per-round ratios new / old."""
    for part in ("step", *parts):
        old, new = np.array(times["old"][part]), np.array(times["new"][part])
        result[part] = {"old_ms": 1e3 * float(np.median(old)),
                        "new_ms": 1e3 * float(np.median(new)),
                        "new_over_old": float(np.median(new / old))}
        print(f"{part}: old {result[part]['old_ms']:.3f} ms, new {result[part]['new_ms']:.3f} ms, "
              f"new/old {result[part]['new_over_old']:.3f}")
    return result
