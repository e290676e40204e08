"""A ready-made prairie: rolling terrain, a wind primitive, a walking camera.

Only the public API, so it doubles as an example::

    from slodpy.prairie import scene
    prairie, path = scene.build("high", "gust", size=40.0)
    for k in range(120):
        frame = prairie.step(path.at(k / 60), 1 / 60)
"""

from __future__ import annotations

import numpy as np

from slodpy import _validate as V
from slodpy.camera import CameraPath
from slodpy.colliders import HeightField
from slodpy.prairie.field import Prairie
from slodpy.prairie.wind import make_wind

__all__ = ["terrain", "walk", "build", "EYE_HEIGHT"]

#: Height of the eye above the ground, m.
EYE_HEIGHT = 1.7


def terrain(size=40.0, *, relief=0.6, nodes=65, seed=0) -> HeightField:
    """Rolling ground over ``[-size/2, size/2]^2``: a few long smooth waves.

    Parameters
    ----------
    size : float
        Side of the square field, m (> 0).
    relief : float
        Peak-to-peak scale of the hills, m (>= 0).
    nodes : int
        Grid nodes per side (>= 2).
    seed : int
    """
    size = V.positive(size, "size")
    relief = V.positive(relief, "relief", allow_zero=True)
    nodes = V.integer(nodes, "nodes", minimum=2)
    rng = np.random.default_rng(V.integer(seed, "seed", minimum=0))
    half = 0.5 * size
    x = np.linspace(-half, half, nodes)
    xx, yy = np.meshgrid(x, x)
    h = np.zeros_like(xx)
    for _ in range(5):
        k = rng.normal(size=2) * (2 * np.pi / max(size / 2, 1e-9))
        h += relief / 5 * np.sin(k[0] * xx + k[1] * yy + rng.uniform(0, 2 * np.pi))
    return HeightField(h, (-half, half, -half, half))


def walk(ground: HeightField, duration=10.0, *, speed=1.5, **camera) -> CameraPath:
    """A camera walking across the field along ``x`` at eye height, looking ahead and down.

    Parameters
    ----------
    ground : HeightField
    duration : float
        Seconds of the walk (> 0).
    speed : float
        Walking speed, m/s (>= 0).
    **camera
        Keyword arguments of :class:`slodpy.Camera` (``fov``, ``far``...).
    """
    duration = V.positive(duration, "duration")
    speed = V.positive(speed, "speed", allow_zero=True)
    x0, x1, y0, y1 = ground.extent
    start_x = x0 + 0.15 * (x1 - x0)
    length = min(speed * duration, 0.7 * (x1 - x0))
    ts = np.linspace(0.0, duration, 9)
    xs = start_x + length * ts / duration
    ys = np.full_like(xs, 0.5 * (y0 + y1) - 0.1 * (y1 - y0))
    zs = ground.height(np.column_stack([xs, ys])) + EYE_HEIGHT
    pos = np.column_stack([xs, ys, zs])
    tgt = pos + [6.0, 1.5, -EYE_HEIGHT - 0.5]
    camera.setdefault("far", 500.0)
    return CameraPath(ts, pos, tgt, **camera)


def build(quality="high", wind="breeze", *, size=40.0, duration=10.0, seed=0, strength=1.0,
          **prairie):
    """A prairie on :func:`terrain` under the named wind, and a :func:`walk` over it.

    Parameters
    ----------
    quality : {"low", "medium", "high"} or Quality
    wind : {"breeze", "gust", "whirlwind", "blast"} or WindField
    size : float
        Side of the field, m.
    duration : float
        Length of the camera's walk, s.
    seed : int
    strength : float
        Scale of the wind's speeds.
    **prairie
        Other keyword arguments of :class:`Prairie`.

    Returns
    -------
    (Prairie, CameraPath)
    """
    ground = terrain(size, seed=seed)
    if isinstance(wind, str):
        wind = make_wind(wind, ground.extent, strength=strength, start=0.1 * duration)
    return Prairie(ground, quality=quality, wind=wind, seed=seed, **prairie), walk(ground,
                                                                                 duration)
