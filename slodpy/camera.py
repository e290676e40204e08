"""The viewer: a perspective camera, its view tests, and camera paths over time.

One camera serves every system of slodpy: the culling of whole dynamic
systems (is a ride in view?), the prairie's levels of detail (how far is a
patch, is it in view?) and SLOD regions that follow the viewer.

Conventions: right-handed world coordinates in metres, ``z`` up by default.
Camera coordinates are ``(x right, y up, z forward)``: ``z`` is the depth
along the viewing direction (the image frame with depth, so this frame is
left-handed: ``right x up = -forward``). The view volume is the frustum between the
``near`` and ``far`` planes whose vertical opening angle is ``fov`` degrees
and whose width is ``aspect`` times its height.

Every test is vectorised over its inputs (no Python loop over objects) and
conservative where it says so: an object reported out of view is truly out
of view, so culling never hides something visible.
"""

from __future__ import annotations

import math

import numpy as np

from slodpy import _validate as V

__all__ = ["Camera", "CameraPath"]


def _vec3(x, name: str) -> np.ndarray:
    v = V.as_vector(x, name, 3)
    return v


def _unit3(x, name: str) -> np.ndarray:
    v = _vec3(x, name)
    n = float(np.linalg.norm(v))
    if not n > 0.0:
        raise ValueError(f"{name} must be a non-zero vector, got {v.tolist()}")
    return v / n


def _points3(x, name: str) -> np.ndarray:
    return V.as_points(x, name, d=3)


class Camera:
    """A perspective camera with vectorised view and distance tests.

    Parameters
    ----------
    position : array_like, shape (3,)
        Eye position in metres.
    direction : array_like, shape (3,)
        Viewing direction (any non-zero length; normalised).
    up : array_like, shape (3,), default (0, 0, 1)
        World up; must not be parallel to ``direction``. The camera's own up
        axis is ``up`` made orthogonal to ``direction``.
    fov : float, default 60
        Vertical field of view in degrees, in (0, 180).
    aspect : float, default 16/9
        Width over height of the image, > 0.
    near, far : float, default 0.1 and 1000
        Distances of the near and far clipping planes along ``direction``
        in metres, ``0 < near < far``.

    Attributes
    ----------
    position, forward, right, up : ndarray, shape (3,)
        Eye position (m) and the orthonormal camera frame (``right = forward x up``).

    Examples
    --------
    >>> cam = Camera.look_at((0, -10, 2), (0, 0, 0), fov=50)
    >>> cam.sphere_in_view([[0, 0, 0], [0, -20, 0]], [1.0, 1.0]).tolist()
    [True, False]
    """

    def __init__(self, position, direction, up=(0.0, 0.0, 1.0), *, fov=60.0, aspect=16 / 9,
                 near=0.1, far=1000.0):
        self.position = _vec3(position, "position")
        f = _unit3(direction, "direction")
        u = _unit3(up, "up")
        r = np.cross(f, u)
        rn = float(np.linalg.norm(r))
        if rn < 1e-9:
            raise ValueError("up must not be parallel to direction")
        r /= rn
        self.forward = f
        self.right = r
        self.up = np.cross(r, f)
        self.fov = V.in_range(fov, "fov", 0.0, 180.0, lo_open=True, hi_open=True)
        self.aspect = V.positive(aspect, "aspect")
        self.near = V.positive(near, "near")
        self.far = V.positive(far, "far")
        if not self.far > self.near:
            raise ValueError(f"far must be > near, got near={self.near}, far={self.far}")
        self._ty = math.tan(math.radians(self.fov) / 2.0)  # half-height / depth
        self._tx = self._ty * self.aspect                  # half-width / depth

    @classmethod
    def look_at(cls, position, target, up=(0.0, 0.0, 1.0), **kwargs) -> Camera:
        """A camera at ``position`` looking at ``target`` (both (3,), metres).

        Other keyword arguments are those of :class:`Camera`.
        """
        p = _vec3(position, "position")
        t = _vec3(target, "target")
        if np.array_equal(p, t):
            raise ValueError("target must differ from position")
        return cls(p, t - p, up, **kwargs)

    # -- frames ------------------------------------------------------------------
    @property
    def rotation(self) -> np.ndarray:
        """World-to-camera rotation, (3, 3): rows are ``right, up, forward``."""
        return np.stack([self.right, self.up, self.forward])

    def to_camera(self, points) -> np.ndarray:
        """Camera coordinates ``(x right, y up, z depth)`` of world points, (n, 3), metres."""
        p = _points3(points, "points")
        return (p - self.position) @ self.rotation.T

    def distance(self, points) -> np.ndarray:
        """Euclidean distance of each point from the eye, (n,), metres."""
        p = _points3(points, "points")
        return np.sqrt(((p - self.position) ** 2).sum(axis=1))

    def depth(self, points) -> np.ndarray:
        """Depth of each point along the viewing direction, (n,), metres."""
        p = _points3(points, "points")
        return (p - self.position) @ self.forward

    def project(self, points) -> tuple[np.ndarray, np.ndarray]:
        """Perspective projection of world points.

        Returns
        -------
        ndc : ndarray, shape (n, 2)
            Normalised image coordinates: ``[-1, 1]`` spans the image
            horizontally and vertically; NaN for points at or behind the eye.
        depth : ndarray, shape (n,)
            Depth along the viewing direction in metres.
        """
        c = self.to_camera(points)
        z = c[:, 2]
        ndc = np.full((c.shape[0], 2), np.nan)
        ok = z > 0
        ndc[ok, 0] = c[ok, 0] / (z[ok] * self._tx)
        ndc[ok, 1] = c[ok, 1] / (z[ok] * self._ty)
        return ndc, z

    def planes(self) -> np.ndarray:
        """The six frustum planes as rows ``(n_x, n_y, n_z, w)``, (6, 3+1).

        A point ``x`` is inside plane ``i`` when ``n_i . x + w_i >= 0``; normals
        are unit length and point into the view volume. Order: near, far,
        left, right, bottom, top.
        """
        f, r, u, p = self.forward, self.right, self.up, self.position
        ax = math.atan(self._tx)
        ay = math.atan(self._ty)
        normals = np.stack([
            f, -f,
            math.cos(ax) * r + math.sin(ax) * f,     # left: points right-and-forward
            -math.cos(ax) * r + math.sin(ax) * f,    # right
            math.cos(ay) * u + math.sin(ay) * f,     # bottom
            -math.cos(ay) * u + math.sin(ay) * f,    # top
        ])
        w = -normals @ p
        w[0] -= self.near
        w[1] += self.far
        return np.concatenate([normals, w[:, None]], axis=1)

    # -- view tests --------------------------------------------------------------
    def points_in_view(self, points) -> np.ndarray:
        """Bool (n,): is each point inside the view volume (boundary included)?"""
        c = self.to_camera(points)
        z = c[:, 2]
        return ((z >= self.near) & (z <= self.far)
                & (np.abs(c[:, 0]) <= z * self._tx) & (np.abs(c[:, 1]) <= z * self._ty))

    def sphere_in_view(self, centers, radii) -> np.ndarray:
        """Bool (n,): may each sphere be visible? Conservative.

        A sphere is reported out of view only when it lies wholly outside one
        of the six frustum planes, so no visible sphere is ever culled (a few
        spheres near the frustum's edges are reported in view although they
        are not, the usual price of the plane test).

        Parameters
        ----------
        centers : array_like, shape (n, 3)
            Sphere centres in metres.
        radii : array_like, shape (n,) or scalar
            Radii in metres, >= 0.
        """
        c = _points3(centers, "centers")
        r = np.broadcast_to(np.asarray(radii, dtype=np.float64), (c.shape[0],))
        V.check_finite(r, "radii")
        if np.any(r < 0):
            raise ValueError("radii must be >= 0")
        pl = self.planes()
        s = c @ pl[:, :3].T + pl[:, 3]            # signed distances, (n, 6)
        return np.all(s >= -r[:, None], axis=1)

    def box_in_view(self, lo, hi) -> np.ndarray:
        """Bool (n,): may each axis-aligned box ``[lo, hi]`` be visible? Conservative.

        The positive-vertex test: a box is out of view only when its corner
        farthest along some plane's normal is outside that plane.

        Parameters
        ----------
        lo, hi : array_like, shape (n, 3)
            Box corners in metres, ``lo <= hi``.
        """
        lo = _points3(lo, "lo")
        hi = _points3(hi, "hi")
        if lo.shape != hi.shape:
            raise ValueError(f"lo and hi must have the same shape, got {lo.shape} and {hi.shape}")
        if np.any(lo > hi):
            raise ValueError("lo must be <= hi on every axis")
        pl = self.planes()
        nrm = pl[:, :3]
        # for each plane the corner farthest along its normal
        s = (np.where(nrm[None, :, :] >= 0, hi[:, None, :], lo[:, None, :]) * nrm).sum(axis=2)
        return np.all(s + pl[:, 3] >= 0, axis=1)

    def __repr__(self):
        return (f"Camera(position={self.position.tolist()}, direction={self.forward.tolist()}, "
                f"fov={self.fov}, aspect={self.aspect}, near={self.near}, far={self.far})")


class CameraPath:
    """A camera moving through keyframes: positions and look-at targets over time.

    Between keyframes the position and target are interpolated piecewise
    linearly (``"linear"``) or by a centripetal-free uniform Catmull-Rom
    spline (``"smooth"``, C1 through every keyframe); before the first and
    after the last keyframe the camera holds still.

    Parameters
    ----------
    times : array_like, shape (k,)
        Keyframe times in seconds, strictly increasing, k >= 1.
    positions, targets : array_like, shape (k, 3)
        Eye positions and the points looked at, metres; a target must differ
        from its position.
    interpolation : {"linear", "smooth"}, default "linear"
    **camera : dict
        Keyword arguments of :class:`Camera` (``fov``, ``aspect``, ``near``,
        ``far``, ``up``) shared by every frame.
    """

    def __init__(self, times, positions, targets, *, interpolation="linear", **camera):
        t = np.atleast_1d(np.asarray(times, dtype=np.float64))
        if t.ndim != 1 or t.size == 0:
            raise ValueError("times must be a non-empty 1-d array")
        V.check_finite(t, "times")
        if np.any(np.diff(t) <= 0):
            raise ValueError("times must be strictly increasing")
        p = V.as_points(positions, "positions", d=3, n=t.size)
        g = V.as_points(targets, "targets", d=3, n=t.size)
        if np.any(np.all(p == g, axis=1)):
            raise ValueError("every target must differ from its position")
        if interpolation not in ("linear", "smooth"):
            raise ValueError(f"interpolation must be 'linear' or 'smooth', got {interpolation!r}")
        self.times, self.positions, self.targets = t, p, g
        self.interpolation = interpolation
        self.camera_kwargs = dict(camera)
        Camera.look_at(p[0], g[0], **self.camera_kwargs)  # validate the shared settings now

    @classmethod
    def orbit(cls, center, radius, height, period, *, n_keys=64, target_height=0.0,
              **camera) -> CameraPath:
        """A camera circling ``center`` (3,) at ``radius`` m and ``height`` m above it.

        One revolution takes ``period`` seconds (counter-clockwise seen from
        above) and the path repeats; it looks at ``center`` raised by
        ``target_height``.
        """
        c = _vec3(center, "center")
        radius = V.positive(radius, "radius")
        height = V.real(height, "height")
        period = V.positive(period, "period")
        n_keys = V.integer(n_keys, "n_keys", minimum=4)
        ang = np.linspace(0.0, 2 * np.pi, n_keys + 1)
        pos = c + np.stack([radius * np.cos(ang), radius * np.sin(ang),
                            np.full_like(ang, height)], axis=1)
        tgt = np.tile(c + [0.0, 0.0, V.real(target_height, "target_height")], (ang.size, 1))
        path = cls(ang / (2 * np.pi) * period, pos, tgt, interpolation="smooth", **camera)
        path._period = period
        return path

    @classmethod
    def line(cls, start, end, duration, *, look_ahead=10.0, height_drop=0.0,
             **camera) -> CameraPath:
        """A camera moving from ``start`` to ``end`` (3,) in ``duration`` s, looking ahead.

        The target stays ``look_ahead`` m ahead along the path, lowered by
        ``height_drop`` m (to look down on the ground).
        """
        a = _vec3(start, "start")
        b = _vec3(end, "end")
        duration = V.positive(duration, "duration")
        d = b - a
        L = float(np.linalg.norm(d))
        if not L > 0:
            raise ValueError("end must differ from start")
        ahead = d / L * V.positive(look_ahead, "look_ahead") - [0.0, 0.0,
                                                                 V.real(height_drop,
                                                                        "height_drop")]
        return cls([0.0, duration], [a, b], [a + ahead, b + ahead], **camera)

    def _interp(self, keys, t):
        ts = self.times
        if ts.size == 1:
            return keys[0].copy()
        t = float(np.clip(t, ts[0], ts[-1]))
        i = int(np.clip(np.searchsorted(ts, t, side="right") - 1, 0, ts.size - 2))
        s = (t - ts[i]) / (ts[i + 1] - ts[i])
        if self.interpolation == "linear":
            return (1 - s) * keys[i] + s * keys[i + 1]
        # uniform Catmull-Rom in the keyframe parameter, end tangents by reflection
        p0 = keys[i - 1] if i > 0 else 2 * keys[i] - keys[i + 1]
        p1, p2 = keys[i], keys[i + 1]
        p3 = keys[i + 2] if i + 2 < ts.size else 2 * keys[i + 1] - keys[i]
        s2, s3 = s * s, s * s * s
        return 0.5 * ((2 * p1) + (-p0 + p2) * s + (2 * p0 - 5 * p1 + 4 * p2 - p3) * s2
                      + (-p0 + 3 * p1 - 3 * p2 + p3) * s3)

    def at(self, t) -> Camera:
        """The camera at time ``t`` (seconds)."""
        t = V.real(t, "t")
        period = getattr(self, "_period", None)
        if period is not None:
            t = math.fmod(t, period) + (period if t < 0 else 0.0)
        p = self._interp(self.positions, t)
        g = self._interp(self.targets, t)
        if np.array_equal(p, g):
            g = p + (self.targets[-1] - self.positions[-1])
        return Camera.look_at(p, g, **self.camera_kwargs)

    def __repr__(self):
        return (f"CameraPath({self.times.size} keyframes over [{self.times[0]}, "
                f"{self.times[-1]}] s, {self.interpolation})")
