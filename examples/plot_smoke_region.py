"""
Smoke with a region of interest
===============================

A plume rises from a disk on the ground under buoyancy, wind and curl-noise
turbulence (``slodpy.scenes.smoke``, started in its steady state). Under
SLOD the whole plume is grouped coarsely (clusters of up to 512 particles,
1 m across; under a frame-rate controller the source is a region of its own
that starts at full detail, as the paper prescribes for emitters): the
scene's own :class:`~slodpy.slod.RegionSet`. A viewer looking closely at one part of
the plume gets a *region of interest* there: a sphere at full detail
(``max_cluster_size=1``), on top of the scene's regions.

Full detail, SLOD with the scene's regions, and SLOD with the close-up as
well step interleaved in one process. Each run's position error against
full detail, particles matched by id, is split into the particles that end
inside the close-up and the others, beside the frozen and ballistic
baselines: the region buys accuracy where it is, and costs bodies.
"""

import os
import tempfile
import time

import matplotlib.pyplot as plt
import numpy as np

import slodpy
from slodpy import baselines, scenes
from slodpy.slod import Region, Sphere, full_detail

N, STEPS, SEED = 20_000, 60, 0           # 2 s at dt = 1/30
CLOSE_UP = Sphere((1.0, 0.0, 2.5), 1.5)  # metres: the lower half of the plume


def build(close_up=False):
    sim = scenes.smoke(n=N, seed=SEED, prefill=True)
    if close_up is not None:
        regions = scenes.scene_regions("smoke", sim.meta)
        if close_up:
            regions.add(Region(CLOSE_UP, full_detail(regions.background), "close-up",
                               priority=2))
        sim.slod = regions
    return sim


def snapshot(sim):
    p = sim.particles
    return {"pos": p.pos.copy(), "vel": p.vel.copy(), "ids": p.ids.copy(),
            "mass": p.mass.copy(), "step": sim.step_count, "time": sim.t}


# %%
# Step the three runs interleaved; the close-up run is also logged, so the
# figure below is drawn from its log (``slodpy.figures.region_snapshot``).
log_path = os.path.join(tempfile.mkdtemp(), "smoke_close_up.h5")
arms = {"full detail": build(None), "SLOD": build(False), "SLOD + close-up": build(True)}
recorder = slodpy.Recorder(log_path, scene="smoke")
arms["SLOD + close-up"].add_hook(recorder)
times = {name: [] for name in arms}
bodies = {name: [] for name in arms}
for _ in range(STEPS):
    for name, sim in arms.items():
        t0 = time.perf_counter()
        stats = sim.step()
        times[name].append(time.perf_counter() - t0)
        bodies[name].append(stats["n_entities"])
recorder.snapshot(arms["SLOD + close-up"])
recorder.close()
snaps = {name: [snapshot(sim)] for name, sim in arms.items()}
speedup = {name: np.median(times["full detail"][2:]) / np.median(t[2:])
           for name, t in times.items()}

# %%
# Position error inside the close-up and elsewhere (particles alive in both
# runs, matched by id), for the SLOD runs and the baselines of the same scene.
runs = {name: snaps[name] for name in ("SLOD", "SLOD + close-up")}
for kind in ("frozen", "ballistic"):
    runs[kind] = baselines.run("smoke", kind, STEPS, [STEPS], n=N, seed=SEED, prefill=True,
                               progress=False)[-1:]
ref = snaps["full detail"][-1]


def split_rms(run):
    a, b = slodpy.metrics.match_ids(ref["ids"], run[-1]["ids"])
    err = np.linalg.norm(run[-1]["pos"][b] - ref["pos"][a], axis=1)
    inside = CLOSE_UP.contains(ref["pos"][a])
    return np.sqrt(np.mean(err[inside] ** 2)), np.sqrt(np.mean(err[~inside] ** 2))


rms = {name: split_rms(run) for name, run in runs.items()}
for name, (inside, outside) in rms.items():
    extra = (f"; {np.median(bodies[name]):.0f} bodies for {N} particles, "
             f"{speedup[name]:.2f}x full detail's speed") if name in speedup else ""
    print(f"{name:16s} position RMS inside {inside:.3f} m, elsewhere {outside:.3f} m{extra}")

# %%
# Left: the close-up run at the end, particles coloured by cluster (full
# detail is grey), the regions outlined, drawn from its log. Right: the
# position error inside the close-up and elsewhere.
fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(11.0, 4.4), width_ratios=(1.2, 1),
                               layout="constrained")
slodpy.figures.region_snapshot(log_path, axes=(0, 2), ax=ax0)
ax0.add_patch(plt.Circle((CLOSE_UP.center[0], CLOSE_UP.center[2]), CLOSE_UP.radius,
                         fill=False, lw=2, color="C1"))     # the close-up, drawn over
names = ["frozen", "ballistic", "SLOD", "SLOD + close-up"]
y = np.arange(len(names))
ax1.barh(y + 0.2, [rms[n][0] for n in names], height=0.4, color="C1", label="inside the close-up")
ax1.barh(y - 0.2, [rms[n][1] for n in names], height=0.4, color="C0", label="elsewhere")
for k, n in enumerate(names):
    if n in speedup:
        ax1.text(max(rms[n]) + 0.05, k, f"{np.median(bodies[n]):.0f} bodies, "
                 f"{speedup[n]:.2f}x speed", va="center", fontsize=8)
ax1.set_yticks(y, names)
ax1.set_xlim(0, max(max(v) for v in rms.values()) * 1.25)
ax1.set(xlabel="position RMS against full detail (m)",
        title=f"{N} particles, {STEPS} steps ({STEPS / 30:.0f} s)")
ax1.legend(loc="upper right", fontsize=8)
plt.show()
