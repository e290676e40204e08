"""
Colliding galaxies: affine SLOD against the ballistic baseline
==============================================================

Two Plummer spheres fall through each other under Barnes-Hut gravity
(``slodpy.scenes.galaxy``). Full detail steps every star; SLOD steps the
clusters' centres of mass and moves the members after them, either rigidly
(the paper's update) or through the cluster's forces linearised about its
centre (``motion="affine"``, the default). The three runs step interleaved
in one process, so the speed-ups below are ratios of median step times
measured side by side.

An error means something only next to what doing nothing clever scores:
the *frozen* baseline (no star moves) and the *ballistic* one (every star
flies straight on, no gravity). At this small size (3 000 stars, so the
gallery builds in seconds) the clusters are small and SLOD saves less than
at a million stars (``docs/benchmarks.md``), but the ordering is the same:
the rigid update is about as wrong as not simulating, the affine one is
well under the ballistic baseline.
"""

import time

import matplotlib.pyplot as plt
import numpy as np

import slodpy
from slodpy import baselines, scenes
from slodpy.slod import SLODParams

N, STEPS, SEED = 3_000, 100, 0          # one N-body time unit (dt = 0.01)


def settings(motion):
    # the galaxy's setting of benchmarks/fidelity.py: the stars' velocities are too
    # dispersed for the velocity tests, so they are off and clusters form by space only
    return SLODParams(128, 1.0, velocity_ratio=0.01, relative_angle=180.0,
                      mass_ratio=float("inf"), motion=motion)


def build(motion=None):
    sim = scenes.galaxy(n=N, seed=SEED, workers=1)
    if motion is not None:
        sim.slod = settings(motion)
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
# The baselines, from the same scene and the same code (``slodpy.baselines``),
# and every run's error against full detail at the end, matched by star id.
runs = {name: snaps[name] for name in ("SLOD rigid", "SLOD affine")}
for kind in ("frozen", "ballistic"):
    runs[kind] = baselines.run("galaxy", kind, STEPS, [0, STEPS], n=N, seed=SEED,
                               progress=False)
errors = {name: slodpy.metrics.position_error(snaps["full detail"], run)["rms_per_snapshot"][-1]
          for name, run in runs.items()}
for name in runs:
    extra = f", {speedup[name]:.1f}x per step" if name in speedup else ""
    print(f"{name:12s} position RMS {errors[name]:.4f}{extra}")

# %%
# Left and middle: the pair at the end, each star coloured by how far it is
# from where full detail put it (the same star, matched by id), under the
# rigid and the affine update. Right: the position error of each run, the
# baselines in grey, with the measured speed-up per step.


def per_star_error(run):
    ref, got = snaps["full detail"][-1], run[-1]
    a, b = np.argsort(ref["ids"]), np.argsort(got["ids"])
    return ref["pos"][a], np.linalg.norm(got["pos"][b] - ref["pos"][a], axis=1)


fig, axes = plt.subplots(1, 3, figsize=(12.0, 4.0), width_ratios=(1, 1, 1.1),
                         layout="constrained")
norm = plt.matplotlib.colors.LogNorm(1e-4, 1.0)
for ax, name in zip(axes[:2], ("SLOD rigid", "SLOD affine"), strict=True):
    pos, err = per_star_error(snaps[name])
    order = np.argsort(err)
    art = ax.scatter(pos[order, 0], pos[order, 1], c=err[order], s=2, norm=norm,
                     cmap="viridis", rasterized=True)
    ax.set(xlim=(-5.5, 5.5), ylim=(-4, 4), aspect="equal", xlabel="x", ylabel="y",
           title=f"{name}: error of each star")
fig.colorbar(art, ax=axes[1], shrink=0.8, label="distance from full detail")

names = ["frozen", "ballistic", "SLOD rigid", "SLOD affine"]
colours = ["0.75", "0.55", "C3", "C0"]
ax1 = axes[2]
bars = ax1.barh(names, [errors[n] for n in names], color=colours)
for bar, n in zip(bars, names, strict=True):
    label = f" {errors[n]:.3g}"
    if n in speedup:
        label += f", {speedup[n]:.1f}x per step"
    ax1.text(bar.get_width(), bar.get_y() + bar.get_height() / 2, label, va="center",
             fontsize=8)
ax1.set_xscale("log")
ax1.set_xlim(min(errors.values()) / 2, max(errors.values()) * 40)
ax1.set(xlabel="position RMS against full detail",
        title=f"{N} stars, {arms['SLOD affine'].clusters.n_clusters} clusters (affine)")
plt.show()
