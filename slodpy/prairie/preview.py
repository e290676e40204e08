"""Previews of the prairie: a perspective render with matplotlib, and GIF animations.

slodpy computes the animation, not the pixels; these previews draw a frame's
geometry through the camera's projection so a user can see what a renderer
would get: far patches as ground quads faded by ``far_alpha``, medium strips
as a few curves sheared by their posture, near blades as polylines.

:func:`frame_geometry` turns a :class:`~slodpy.prairie.field.Frame` into
plain arrays (stored in logs by the command line); :func:`render` draws
such arrays, so figures can draw frames from a log without simulating.
"""

from __future__ import annotations

import os

import numpy as np

from slodpy.camera import Camera

__all__ = ["frame_geometry", "render", "posture_map", "camera_dict", "camera_from_dict",
           "write_gif"]

#: Curves drawn per medium strip in a preview (spread over the strip's footprint).
STRIP_CURVES = 16


def camera_dict(camera: Camera) -> dict:
    """The camera as plain numbers (to store in a log)."""
    return {"position": camera.position.tolist(), "direction": camera.forward.tolist(),
            "up": camera.up.tolist(), "fov": camera.fov, "aspect": camera.aspect,
            "near": camera.near, "far": camera.far}


def camera_from_dict(d) -> Camera:
    """The camera :func:`camera_dict` described."""
    return Camera(d["position"], d["direction"], d["up"], fov=d["fov"], aspect=d["aspect"],
                  near=d["near"], far=d["far"])


def frame_geometry(frame, prairie, *, max_near=20000, seed=0) -> dict:
    """Plain arrays of what a frame draws, world coordinates in m.

    Parameters
    ----------
    frame : Frame
    prairie : Prairie
        The prairie that made it (for the patches' corners).
    max_near : int
        At most this many near blades are kept (a seeded sample), to bound
        the size of a stored preview.
    seed : int

    Returns
    -------
    dict
        ``near`` float32 (n, m + 1, 3) blade polylines; ``strips`` float32
        (k, 5, 3) strip curves (``STRIP_CURVES`` per strip, sampled at 5
        points); ``ground`` float32 (g, 4, 3) the near and medium patches'
        ground; ``far`` float32 (p, 4, 3) far quads and ``far_alpha`` (p,);
        ``strip_root`` (k, 3) and ``strip_posture`` (k, 2) of the medium strips.
    """
    near = frame.near_polylines
    if near.shape[0] > max_near:
        keep = np.sort(np.random.default_rng(seed).choice(near.shape[0], max_near,
                                                          replace=False))
        near = near[keep]
    c = frame.strip_controls.astype(np.float64)
    u = np.linspace(0.0, 1.0, 5)
    b0, b1, b2 = (1 - u) ** 2, 2 * u * (1 - u), u * u
    curve = (b0[None, :, None] * c[:, None, 0] + b1[None, :, None] * c[:, None, 1]
             + b2[None, :, None] * c[:, None, 2])
    # a fixed scatter of curves over each strip's footprint (its texture's blades)
    rng = np.random.default_rng(12345)
    half_w = 0.5 * prairie.patch_size / prairie.strips_per_patch
    offs = np.column_stack([rng.uniform(-1, 1, STRIP_CURVES) * frame.strip_half_length,
                            rng.uniform(-1, 1, STRIP_CURVES) * half_w])
    strips = np.repeat(curve[:, None], STRIP_CURVES, axis=1)
    strips[..., 0] += offs[None, :, 0, None]
    strips[..., 1] += offs[None, :, 1, None]
    strips = strips.reshape(-1, 5, 3)
    ground_ids = np.union1d(frame.near_patches, frame.strip_patch)
    return {"near": near.astype(np.float32), "strips": strips.astype(np.float32),
            "strip_root": c[:, 0].astype(np.float32),
            "strip_posture": frame.strip_posture.astype(np.float32),
            "ground": prairie.patch_corners(ground_ids).astype(np.float32),
            "far": prairie.patch_corners(frame.far_patches).astype(np.float32),
            "far_alpha": frame.far_alpha.astype(np.float32)}


def _project(camera, pts):
    shape = pts.shape
    ndc, depth = camera.project(pts.reshape(-1, 3).astype(np.float64))
    ndc = ndc.reshape(shape[:-1] + (2,))
    depth = depth.reshape(shape[:-1])
    return ndc, depth


def render(geometry, camera, *, ax=None, title=None, width=6.4):
    """Draw a frame's geometry (:func:`frame_geometry`) as seen by ``camera``.

    Parameters
    ----------
    geometry : dict
        ``near``, ``strips``, ``far``, ``far_alpha`` (and optionally ``ground``) arrays.
    camera : Camera
    ax : matplotlib Axes, optional
        Drawn into (a new figure otherwise).
    title : str, optional
    width : float
        Figure width in inches for a new figure.

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib.collections import LineCollection, PolyCollection
    from matplotlib.figure import Figure

    if ax is None:
        fig = Figure(figsize=(width, width / camera.aspect), dpi=100)
        ax = fig.add_axes((0, 0, 1, 1))
    else:
        fig = ax.figure
    ax.set_facecolor("#cfe3f3")
    ax.set_xlim(-1, 1)
    ax.set_ylim(-1, 1)
    ax.set_xticks([])
    ax.set_yticks([])
    ground = geometry.get("ground", np.zeros((0, 4, 3), np.float32))
    quads = [(ground, np.ones(ground.shape[0]), (0.47, 0.42, 0.30)),
             (geometry["far"], geometry["far_alpha"], (0.55, 0.62, 0.30))]
    for corners, alpha, rgb in quads:
        if not corners.shape[0]:
            continue
        ndc, depth = _project(camera, corners)
        ok = np.all(depth > camera.near, axis=1) & np.all(np.isfinite(ndc), axis=(1, 2))
        order = np.argsort(-depth[ok].mean(axis=1))
        colours = np.zeros((int(ok.sum()), 4))
        colours[:, :3] = rgb
        colours[:, 3] = alpha[ok]
        ax.add_collection(PolyCollection(ndc[ok][order], facecolors=colours[order],
                                         edgecolors=colours[order], linewidths=0.3))
    for key, colour, lw in (("strips", (0.22, 0.46, 0.15), 0.8), ("near", (0.18, 0.42, 0.12),
                                                                  0.8)):
        lines = geometry[key]
        if not lines.shape[0]:
            continue
        ndc, depth = _project(camera, lines)
        ok = np.all(depth > camera.near, axis=1) & np.all(np.isfinite(ndc), axis=(1, 2))
        order = np.argsort(-depth[ok].mean(axis=1))
        ax.add_collection(LineCollection(ndc[ok][order], colors=[colour], linewidths=lw))
    if title:
        ax.text(-0.97, 0.92, title, fontsize=9, color="black")
    return fig


def posture_map(geometry, camera, *, ax, vmax=None):
    """Draw the medium strips' posture seen from above: lean as colour, direction as arrows.

    Parameters
    ----------
    geometry : dict
        With ``strip_root`` (k, 3) and ``strip_posture`` (k, 2) (:func:`frame_geometry`).
    camera : Camera
        Marked on the map.
    ax : matplotlib Axes
    vmax : float, optional
        Top of the colour scale (blade heights); the largest lean by default.

    Returns
    -------
    The scatter's mappable (for a colour bar), or None without strips.
    """
    root, q = geometry.get("strip_root"), geometry.get("strip_posture")
    ax.set_aspect("equal")
    ax.plot(camera.position[0], camera.position[1], "k^", ms=5)
    if root is None or not len(root):
        return None
    lean = np.hypot(q[:, 0], q[:, 1])
    sc = ax.scatter(root[:, 0], root[:, 1], c=lean, s=2.0, cmap="viridis", vmin=0.0,
                    vmax=vmax if vmax is not None else max(float(lean.max()), 1e-6),
                    linewidths=0)
    step = max(1, len(root) // 400)
    ax.quiver(root[::step, 0], root[::step, 1], q[::step, 0], q[::step, 1], color="black",
              angles="xy", scale_units="xy", scale=0.12, width=0.004)
    return sc


def write_gif(frames, path, *, fps=15.0) -> str:
    """Write matplotlib figures as an animated GIF with Pillow; return the path.

    Parameters
    ----------
    frames : iterable of matplotlib.figure.Figure
    path : path
    fps : float
        Frames per second of the animation (> 0).
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from PIL import Image

    images = []
    for fig in frames:
        canvas = FigureCanvasAgg(fig)
        canvas.draw()
        images.append(Image.fromarray(np.asarray(canvas.buffer_rgba())[..., :3].copy()))
    if not images:
        raise ValueError("write_gif needs at least one frame")
    path = os.fspath(path)
    folder = os.path.dirname(path)
    if folder:
        os.makedirs(folder, exist_ok=True)
    images[0].save(path, save_all=True, append_images=images[1:], loop=0,
                   duration=int(round(1000.0 / fps)), optimize=False)
    return path
