"""
Culling a park of rides
=======================

A park of tilt-a-whirls seen by a camera orbiting above it
(``slodpy.culling``, after Chenney & Forsyth 1997). A ride nobody sees need
not be simulated; the question is what to show when it comes back into
view. Four modes:

* ``off``: every ride is stepped every frame (the reference cost);
* ``pause``: rides out of view stop, and come back as they were left;
* ``catchup``: rides out of view stop, and re-simulate their whole absence
  in the frame they re-enter (right, but the cost arrives in spikes);
* ``statistical``: a ride entering the guard volume around the view is
  integrated forward over its absence while it is still out of sight,
  spread over frames; after an absence longer than the model's switch time
  (the Lyapunov horizon or the mixing time, whichever is longer) its state
  is sampled from the ride's long-run distribution instead.

The park runs once per mode; the figure shows each frame's car-steps (the
integrator's work: integrator steps times cars, deterministic) along the
camera path. ``slodpy run park --log park.h5`` logs the same statistics and
``slodpy figures`` draws them from the log.
The re-entry model here is built small, so the gallery builds in seconds;
``docs/culling.md`` has the full one and the measurements.
"""

import matplotlib.pyplot as plt
import numpy as np

from slodpy.culling.park import Park, culling_model

N_RIDES, FRAMES = 400, 900               # 30 s of the 120 s orbit at 30 frames/s

model = culling_model(n_rides=16, duration=300.0, progress=False)
print(f"switch to sampling after {model.horizon:.0f} s of absence "
      f"(Lyapunov horizon {model.lyapunov_horizon:.1f} s, mixing time {model.mixing_time:.0f} s)")

# %%
# One run per mode, the same park and camera path.
runs, parks = {}, {}
for mode in ("off", "pause", "catchup", "statistical"):
    park = Park(N_RIDES, mode, model=model if mode == "statistical" else None, seed=0)
    runs[mode] = park.run(FRAMES, progress=False)
    parks[mode] = park
    steps = np.array([s["car_steps"] for s in runs[mode]])
    wall = np.array([s["wall_time"] for s in runs[mode]])
    print(f"{mode:12s} car-steps per frame: median {np.median(steps):.0f}, largest "
          f"{steps.max()}; wall time per frame: median {1e3 * np.median(wall):.2f} ms")

# %%
# Cost along the camera path.
fig, ax = plt.subplots(figsize=(8.0, 3.6), layout="constrained")
styles = {"off": ("0.4", "-"), "catchup": ("C3", "-"), "statistical": ("C0", "-"),
          "pause": ("C2", "--")}
for mode, (colour, line) in styles.items():
    stats = runs[mode]
    ax.plot([s["t"] for s in stats], [s["car_steps"] for s in stats], lw=1, ls=line,
            color=colour, label=mode)
ax.set_yscale("log")
ax.set_ylim(300, 3e4)
ax.set(xlabel="time along the camera path (s)", ylabel="car-steps per frame",
       title=f"{N_RIDES} rides of 7 cars: the cost of each culling mode")
ax.legend(ncol=4, fontsize=8, loc="upper left")
plt.show()

# %%
# The park from above at the last frame: the rides in view, those the
# statistical mode keeps simulated (in view or in the guard volume), and the
# culled rest.
park = parks["statistical"]
camera = park.camera_path.at(park.t - park.dt)     # the camera of the last frame
in_view, guard = park.in_view, park.active | park.in_view
fig, ax = plt.subplots(figsize=(5.6, 5.0), layout="constrained")
c = park.centers
ax.scatter(*c[~guard, :2].T, s=8, c="0.8", label="culled")
ax.scatter(*c[guard & ~in_view, :2].T, s=12, c="C1", label="guard volume")
ax.scatter(*c[in_view, :2].T, s=14, c="C0", label="in view")
ax.plot(*camera.position[:2], "k^", ms=9, label="camera")
ax.set(aspect="equal", xlabel="x (m)", ylabel="y (m)",
       title=f"{int(in_view.sum())} of {N_RIDES} rides in view at t = {park.t:.0f} s")
ax.legend(loc="upper right", fontsize=8)
plt.show()
