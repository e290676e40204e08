"""``slodpy run prairie``: animate the ready-made prairie, log its statistics, export previews.

Example::

    slodpy run prairie --quality high --wind gust --steps 300 --log prairie.h5 --gif prairie.gif
    slodpy figures prairie.h5

The log (a :class:`slodpy.log.Recorder` file) holds per-step ``n_blades``
(in view), ``n_near``, ``n_medium``, ``n_far``, ``n_patches``, ``n_strips``
and ``wall_time``; its ``/prairie`` group holds the patch grid, the last
frame's level of every patch (-1 culled, 0 near, 1 medium, 2 far) and a few
frames' geometry for preview figures (``/prairie/frames/<step>``).
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import numpy as np

from slodpy import _validate as V

__all__ = ["main", "run", "write_prairie_group"]


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line and exit with code 2."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message}\n")


def _number(name, kind, minimum, strict):
    def conv(text):
        try:
            v = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number, got {text!r}") from None
        if not np.isfinite(v) or v < minimum or (strict and v == minimum):
            rel = ">" if strict else ">="
            raise argparse.ArgumentTypeError(f"{name} must be finite and {rel} {minimum}, "
                                             f"got {text}")
        return v
    return conv


def _parser(prog):
    from slodpy.prairie.wind import PRIMITIVES

    p = _Parser(prog=prog, description="Animate a prairie (Perbet & Cani 2001): grass with "
                "three levels of detail under a wind primitive, seen by a walking camera.")
    p.add_argument("--quality", choices=("low", "medium", "high"), default="high",
                   help="preset: blades per patch 160/320/500, medium range 3-8/2-12/3-20 m, "
                        "segments 3/4/8 (default high)")
    p.add_argument("--wind", choices=PRIMITIVES, default="breeze",
                   help="wind primitive (default breeze)")
    p.add_argument("--strength", type=_number("--strength", float, 0.0, True), default=1.0,
                   help="scale of the wind's speeds (default 1)")
    p.add_argument("--steps", type=_number("--steps", int, 0, False), default=300,
                   help="frames to animate (default 300)")
    p.add_argument("--dt", type=_number("--dt", float, 0.0, True), default=1 / 60,
                   help="frame time in s (default 1/60)")
    p.add_argument("--size", type=_number("--size", float, 0.0, True), default=40.0,
                   help="side of the square field in m (default 40)")
    p.add_argument("--seed", type=_number("--seed", int, 0, False), default=0,
                   help="seed of the terrain and of every blade (default 0)")
    p.add_argument("--workers", type=_number("--workers", int, 1, False), default=None,
                   help="threads of the blade kernels (all by default)")
    p.add_argument("--log", metavar="FILE", default=None, help="write an HDF5 log here")
    p.add_argument("--previews", type=_number("--previews", int, 0, False), default=4,
                   metavar="K", help="frames whose geometry the log keeps (default 4)")
    p.add_argument("--gif", metavar="FILE", default=None, help="write an animated GIF here")
    p.add_argument("--gif-every", type=_number("--gif-every", int, 1, False), default=3,
                   metavar="K", help="one GIF frame every K steps (default 3)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def _levels(prairie, frame):
    lv = np.full(prairie.n_patches, -1, dtype=np.int8)
    lv[frame.far_patches] = 2
    lv[frame.strip_patch] = 1
    lv[frame.near_patches] = 0
    return lv


def write_prairie_group(path, prairie, frame, camera, previews, meta) -> None:
    """Add the ``/prairie`` group (patches, last levels, preview frames) to a log file."""
    import h5py

    from slodpy.prairie.preview import camera_dict

    with h5py.File(os.fspath(path), "a") as f:
        g = f.require_group("prairie")
        g.attrs["meta"] = json.dumps(meta, sort_keys=True)
        g.attrs["camera"] = json.dumps(camera_dict(camera))
        g.attrs["extent"] = np.asarray(prairie.terrain.extent)
        g.create_dataset("patch_center", data=prairie.patch_center[:, :2])
        g.attrs["patch_size"] = prairie.patch_size
        g.create_dataset("levels", data=_levels(prairie, frame))
        fr = g.create_group("frames")
        for step, (geom, cam) in previews.items():
            s = fr.create_group(f"{step:06d}")
            s.attrs["camera"] = json.dumps(camera_dict(cam))
            for k, v in geom.items():
                s.create_dataset(k, data=v, compression="gzip")


def run(*, quality="high", wind="breeze", strength=1.0, steps=300, dt=1 / 60, size=40.0,
        seed=0, workers=None, log=None, previews=4, gif=None, gif_every=3, progress=None):
    """Animate the ready-made prairie (:func:`slodpy.prairie.scene.build`); return a summary.

    Parameters are those of the command line (see ``slodpy run prairie --help``);
    ``progress`` None shows a bar only on a terminal and never when the
    ``SLODPY_NO_PROGRESS`` environment variable is set.

    Returns
    -------
    dict
        ``frames``, ``t``, ``median_ms``, mean ``n_blades``, ``n_near``,
        ``n_medium``, ``n_far``, and the files written.
    """
    from tqdm.auto import tqdm

    from slodpy.log import Recorder
    from slodpy.prairie import preview, scene

    progress = V.show_progress(progress)
    prairie, path = scene.build(quality, wind, size=size, duration=max(steps * dt, dt),
                                seed=seed, strength=strength, workers=workers)
    meta = {"quality": prairie.quality.name, "wind": wind, "strength": strength,
            "steps": steps, "dt": dt, "size": size, "seed": seed,
            "blades_total": prairie.n_blades_total, "wind_repr": repr(prairie.wind)}
    keep = set(np.linspace(0, steps - 1, previews).round().astype(int).tolist()) \
        if previews and steps else set()
    rec = Recorder(log, scene="prairie", params=meta, seed=seed) if log else None
    stats, kept, gif_frames = [], {}, []
    frame = cam = None
    try:
        with tqdm(total=steps, disable=not progress, unit="frame", desc="prairie") as bar:
            for k in range(steps):           # frames; each vectorised over patches and blades
                cam = path.at(k * dt)
                frame = prairie.step(cam, dt)
                s = frame.stats()
                stats.append(s)
                if rec is not None:
                    rec.record(s)
                if k in keep:
                    kept[k] = (preview.frame_geometry(frame, prairie), cam)
                if gif and k % gif_every == 0:
                    gif_frames.append(preview.render(preview.frame_geometry(frame, prairie),
                                                     cam, width=4.8,
                                                     title=f"{prairie.quality.name}, {wind}, "
                                                           f"t = {frame.t:.2f} s"))
                bar.update(1)
    finally:
        if rec is not None:
            rec.close()
    if log and frame is not None:
        write_prairie_group(log, prairie, frame, cam, kept, meta)
    if gif:
        if not gif_frames:
            raise ValueError("--gif needs at least one step")
        preview.write_gif(gif_frames, gif, fps=1.0 / (dt * gif_every))
    walls = np.array([s["wall_time"] for s in stats]) if stats else np.zeros(1)
    mean = {k: float(np.mean([s[k] for s in stats])) if stats else 0.0
            for k in ("n_blades", "n_near", "n_medium", "n_far")}
    return {"frames": len(stats), "t": prairie.t, "median_ms": 1e3 * float(np.median(walls)),
            "quality": prairie.quality.name, "wind": wind, "log": log, "gif": gif, **mean}


def main(argv=None, prog="slodpy run prairie") -> int:
    """Entry point of ``slodpy run prairie``; returns the exit code."""
    args = _parser(prog).parse_args(argv)
    try:
        out = run(quality=args.quality, wind=args.wind, strength=args.strength,
                  steps=args.steps, dt=args.dt, size=args.size, seed=args.seed,
                  workers=args.workers, log=args.log, previews=args.previews, gif=args.gif,
                  gif_every=args.gif_every, progress=False if args.no_progress else None)
    except (ValueError, TypeError, OSError) as exc:
        print(f"{prog}: error: {exc}".splitlines()[0], file=sys.stderr)
        return 2
    print(f"prairie ({out['quality']}, {out['wind']}): {out['frames']} frames, "
          f"t = {out['t']:.3f} s, {out['n_blades']:.0f} blades per image "
          f"({out['n_near']:.0f} near, {out['n_medium']:.0f} medium, {out['n_far']:.0f} far), "
          f"median {out['median_ms']:.2f} ms/frame")
    for label in ("log", "gif"):
        if out[label]:
            print(f"{label} written to {out[label]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
