"""
A prairie under a gust
======================

Grass in three levels of detail (Perbet & Cani 2001, ``slodpy.prairie``):
physical blades near the camera, strips of precomputed postures at middle
range, and a static ground texture far away. A gust front sweeps the field
while the camera walks in; every frame chooses each patch's level by its
distance and moves the transitions at the pace the wind sets, so no blade
pops.

The previews are matplotlib projections of what a frame would draw (slodpy
animates and fills the geometry, it does not render). The last panel counts
the blades of each level frame by frame: most of what the camera sees is
not simulated blade by blade, which is where the time is saved.
"""

import matplotlib.pyplot as plt
import numpy as np

from slodpy.prairie import preview, scene

FRAMES, DT = 75, 1 / 30                 # 2.5 s of the walk

prairie, path = scene.build("medium", "gust", size=30.0, duration=FRAMES * DT, seed=0)

# %%
# Step the prairie along the camera path; keep two frames to draw.
keep = {20: None, FRAMES - 1: None}
rows = []
for k in range(FRAMES):
    camera = path.at(k * DT)
    frame = prairie.step(camera, DT)
    rows.append(frame.stats())
    if k in keep:
        keep[k] = (preview.frame_geometry(frame, prairie), camera, frame.t)
print(f"{prairie.n_blades_total:,} blades on the field; last frame: "
      f"{rows[-1]['n_near']:,} near, {rows[-1]['n_medium']:,} medium, "
      f"{rows[-1]['n_far']:,} far")

# %%
# Two frames as the camera sees them, and the blades per level over the walk.
fig, axes = plt.subplots(1, 3, figsize=(13.0, 3.8), width_ratios=(1, 1, 0.9),
                         layout="constrained")
for ax, (geometry, camera, t) in zip(axes[:2], keep.values(), strict=True):
    preview.render(geometry, camera, ax=ax, title=f"t = {t:.2f} s")
t = np.array([r["t"] for r in rows])
levels = [np.array([r[key] for r in rows]) for key in ("n_near", "n_medium", "n_far")]
axes[2].stackplot(t, *levels, labels=("near (physical blades)", "medium (postures)",
                                      "far (static)"), colors=("C2", "C1", "0.7"))
axes[2].set(xlabel="time (s)", ylabel="blades in view", title="blades per level")
axes[2].legend(loc="upper left", fontsize=8)
plt.show()
