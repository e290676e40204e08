"""
A fountain at full detail and under SLOD
========================================

A jet of drops under gravity and drag lands on uneven ground
(``slodpy.scenes.fountain``, started in its steady state). The same scene
runs at full detail and under SLOD with each member moving rigidly with its
cluster (the paper) or keeping its own velocity under the cluster's
linearised forces (``motion="affine"``), all three interleaved in one
process. Their errors against full detail are set beside the baselines of
the same scene: *frozen* (nothing moves), *ballistic* (straight lines, no
force, no ground) and the resolution *floor* (another emitter seed, which no
viewer could tell from the reference).

This is the scene where SLOD does **not** pay: a drop costs the engine one
fused pass of a few nanoseconds, less than the clusters' bookkeeping, and
the jet's drops spread out of their clusters. The figure says so: the rigid
update is fast-ish and wrong (its clusters fly as blocks), the affine one
is right and slower than full detail.
"""

import time

import matplotlib.pyplot as plt
import numpy as np

from slodpy import baselines, scenes
from slodpy.slod import SLODParams

N, STEPS, SEED = 10_000, 150, 0          # 2.5 s at dt = 1/60


def build(motion=None, seed=SEED):
    sim = scenes.fountain(n=N, seed=seed, prefill=True)
    if motion is not None:
        # benchmarks/fidelity.py's fountain setting K=64, B=0.5
        sim.slod = SLODParams(64, 0.5, velocity_ratio=0.5, relative_angle=30.0,
                              rest_speed=0.05, motion=motion)
    return sim


def snapshot(sim):
    p = sim.particles
    return {"pos": p.pos.copy(), "vel": p.vel.copy(), "ids": p.ids.copy(),
            "mass": p.mass.copy(), "step": sim.step_count, "time": sim.t}


# %%
# Step the three runs interleaved, one step of each in turn.
arms = {"full detail": build(), "SLOD rigid": build("rigid"), "SLOD affine": build("affine")}
times = {name: [] for name in arms}
snaps = {name: [snapshot(sim)] for name, sim in arms.items()}
for _ in range(STEPS):
    for name, sim in arms.items():
        t0 = time.perf_counter()
        sim.step()
        times[name].append(time.perf_counter() - t0)
for name, sim in arms.items():
    snaps[name].append(snapshot(sim))
speedup = {name: np.median(times["full detail"][2:]) / np.median(t[2:])
           for name, t in times.items()}

# %%
# Density L1 of the last snapshot (0: the same density, 2: nothing in
# common; mean of 8, 16 and 32 cells per axis) against full detail, for the
# SLOD runs and the baselines, by ``slodpy.baselines.table``.
runs = {name: snaps[name] for name in ("SLOD rigid", "SLOD affine")}
for kind in ("frozen", "ballistic", "floor"):
    runs[kind] = baselines.run("fountain", kind, STEPS, [0, STEPS], n=N, seed=SEED,
                               prefill=True, progress=False)
rows = baselines.table(snaps["full detail"], runs, ["density"],
                       options=baselines.metric_options("fountain", n=N, seed=SEED))
l1 = {name: rows[name]["density_l1"] for name in runs}
for name in runs:
    extra = f", {speedup[name]:.2f}x full detail's speed" if name in speedup else ""
    print(f"{name:12s} density L1 {l1[name]:.3f}{extra}")

# %%
# Left: the drops at the end, seen from the side. Right: the density error
# of each run beside the baselines, with its speed against full detail
# (above 1: faster).
fig, axes = plt.subplots(1, 4, figsize=(13.0, 3.6), width_ratios=(1, 1, 1, 1.3),
                         layout="constrained")
for ax, name in zip(axes[:3], arms, strict=True):
    pos = snaps[name][-1]["pos"]
    ax.scatter(pos[:, 0], pos[:, 2], s=0.5, c="C0" if name != "SLOD rigid" else "C3",
               alpha=0.5, rasterized=True)
    ax.set(xlim=(-4, 4), ylim=(-0.5, 4), aspect="equal", xlabel="x (m)", title=name)
axes[0].set_ylabel("height (m)")

names = ["frozen", "ballistic", "floor", "SLOD rigid", "SLOD affine"]
colours = ["0.75", "0.55", "0.35", "C3", "C0"]
ax = axes[3]
bars = ax.barh(names, [l1[n] for n in names], color=colours)
for bar, n in zip(bars, names, strict=True):
    label = f" {l1[n]:.3g}"
    if n in speedup:
        label += f", {speedup[n]:.2f}x speed"
    ax.text(bar.get_width(), bar.get_y() + bar.get_height() / 2, label, va="center",
            fontsize=8)
ax.set_xlim(0, 2.9)
ax.set(xlabel="density L1 against full detail", title=f"{N} drops")
plt.show()
