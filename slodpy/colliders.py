"""Colliders: after a step no body is inside one.

A collider pushes every body that ended a step inside it back to its
surface, reflects the inbound normal velocity with ``restitution`` (0 = dead
stop, 1 = elastic) and reduces the tangential velocity by Coulomb friction,
``|dv_t| <= friction * (1 + restitution) * |v_n|`` (never reversing it).
"""

from __future__ import annotations

import numpy as np

from slodpy import _validate as V
from slodpy._core import _kernels

__all__ = ["Collider", "Plane", "Sphere", "Cone", "HeightField"]


class Collider:
    """Base class: :meth:`collide` corrects bodies in place and reports which it moved.

    Parameters
    ----------
    restitution : float in [0, 1]
        Fraction of the inbound normal speed kept, reversed.
    friction : float >= 0
        Coulomb friction coefficient.

    Notes
    -----
    The compiled colliders (plane, height field) use every thread available,
    and inside a step of ``Simulation(workers=k)`` at most ``k``
    (:func:`slodpy._validate.thread_cap`); their results do not depend on it.
    """

    def __init__(self, restitution=0.5, friction=0.0):
        self.restitution = V.in_range(restitution, "restitution", 0.0, 1.0)
        self.friction = V.positive(friction, "friction", allow_zero=True)

    def collide(self, pos, vel) -> np.ndarray:
        """Push bodies out, reflect their velocities; return the bool mask of bodies hit.

        Parameters
        ----------
        pos, vel : ndarray, shape (n, d)
            Positions (m) and velocities (m/s), modified in place.
        """
        raise NotImplementedError

    def collide_rows(self, pos, vel, rows) -> np.ndarray:
        """:meth:`collide` on the bodies ``rows`` only; return the bool mask (m,) of those hit.

        Parameters
        ----------
        pos, vel : ndarray, shape (n, d)
            Positions (m) and velocities (m/s); rows ``rows`` are corrected in place.
        rows : ndarray of int64, shape (m,)
            Distinct row indices.

        Notes
        -----
        This default gathers the rows, calls :meth:`collide` and writes back
        the bodies hit; compiled colliders (:class:`Plane`,
        :class:`HeightField`) work on the rows in place.
        """
        rows = _check_pair(pos, vel, rows)
        sub_p = np.take(pos, rows, axis=0)
        sub_v = np.take(vel, rows, axis=0)
        h = np.asarray(self.collide(sub_p, sub_v), dtype=bool)
        if h.any():
            r = rows[h]
            pos[r] = sub_p[h]
            vel[r] = sub_v[h]
        return h

    def inside(self, pos) -> np.ndarray:
        """Bool mask of bodies strictly inside the collider, shape (n,)."""
        raise NotImplementedError

    def _respond(self, pos, vel, idx, surface, normal):
        """Move rows ``idx`` to ``surface`` points and reflect along unit ``normal`` (m, d)."""
        pos[idx] = surface
        v = vel[idx]
        vn = np.einsum("ij,ij->i", v, normal)
        inbound = vn < 0
        vt = v - vn[:, None] * normal
        vt_norm = np.sqrt(np.einsum("ij,ij->i", vt, vt))
        dv = self.friction * (1.0 + self.restitution) * np.maximum(-vn, 0.0)
        with np.errstate(divide="ignore", invalid="ignore"):
            scale = np.where(vt_norm > dv, 1.0 - dv / vt_norm, 0.0)
        new_v = vt * scale[:, None] - (self.restitution * vn)[:, None] * normal
        vel[idx] = np.where(inbound[:, None], new_v, v)


class Plane(Collider):
    """The half-space ``dot(x, normal) < offset`` is solid.

    Parameters
    ----------
    normal : array_like, shape (d,)
        Outward normal (normalised here); default up along the last axis.
    offset : float
        Signed distance of the plane from the origin along ``normal``, in m.
    restitution, friction : float
        See :class:`Collider`.
    """

    def __init__(self, normal=(0.0, 0.0, 1.0), offset=0.0, restitution=0.5, friction=0.0):
        super().__init__(restitution, friction)
        normal = V.as_vector(normal, "normal")
        norm = float(np.linalg.norm(normal))
        if norm == 0:
            raise ValueError("normal must be non-zero")
        self.normal = normal / norm
        self.offset = V.real(offset, "offset")
        self._nthreads = None  # threads: resolved per call (V.threads), capped by the engine's

    def _check_dim(self, pos):
        if pos.shape[1] != self.normal.shape[0]:
            raise ValueError(f"Plane normal is {self.normal.shape[0]}-D "
                             f"but bodies are {pos.shape[1]}-D")

    def inside(self, pos):
        pos = np.asarray(pos, dtype=np.float64)
        self._check_dim(pos)
        return pos @ self.normal < self.offset

    def collide(self, pos, vel):
        self._check_dim(pos)
        _check_pair(pos, vel)
        hit = np.empty(pos.shape[0], dtype=np.uint8)
        nt = V.threads_for(len(pos), V.threads(self._nthreads))
        _kernels.collide_plane(pos, vel, self.normal, self.offset, self.restitution,
                               self.friction, hit, nt)
        return hit.view(bool)

    def collide_rows(self, pos, vel, rows):
        self._check_dim(pos)
        rows = _check_pair(pos, vel, rows)
        hit = np.empty(rows.shape[0], dtype=np.uint8)
        nt = V.threads_for(len(rows), V.threads(self._nthreads))
        _kernels.collide_plane(pos, vel, self.normal, self.offset, self.restitution,
                               self.friction, hit, nt, rows)
        return hit.view(bool)

    def __repr__(self):
        return f"Plane(normal={self.normal.tolist()}, offset={self.offset})"


def _rows(a):
    return np.einsum("ij,ij->i", a, a)


def _settle(surface, normal, inside, size):
    """Nudge projected points along ``normal`` until ``inside(points)`` is false for all.

    A projection onto a curved surface can round to a hair inside it; the
    nudge starts at ``1e-15 * size`` metres and doubles (at most 60 times).
    """
    bad = np.flatnonzero(inside(surface))
    nudge = 1e-15 * size
    for _ in range(60):
        if bad.size == 0:
            return surface
        surface[bad] += nudge * normal[bad]
        nudge *= 2.0
        bad = bad[inside(surface[bad])]
    raise RuntimeError("collider projection did not settle outside the surface")


def _perpendicular(axis):
    """A fixed unit vector perpendicular to the unit vector ``axis``."""
    trial = np.zeros_like(axis)
    trial[int(np.argmin(np.abs(axis)))] = 1.0
    perp = trial - (trial @ axis) * axis
    return perp / np.linalg.norm(perp)


def _as_bodies(pos, d, who):
    if pos.ndim != 2 or pos.shape[1] != d:
        raise ValueError(f"{who} is {d}-D but pos has shape {pos.shape}")


def _check_pair(pos, vel, rows=None):
    """Shape checks before a compiled kernel writes ``pos``/``vel`` (rows: int64 or None)."""
    if np.shape(vel) != np.shape(pos):
        raise ValueError(f"vel must have the shape of pos {np.shape(pos)}, got {np.shape(vel)}")
    if rows is None:
        return None
    rows = np.ascontiguousarray(rows, dtype=np.int64)
    if rows.ndim != 1:
        raise ValueError(f"rows must be 1-D, got shape {rows.shape}")
    if rows.size and (rows.min() < 0 or rows.max() >= len(pos)):
        raise ValueError(f"rows must lie in [0, {len(pos)})")
    return rows


class Sphere(Collider):
    """A solid ball (or, with ``inside=True``, a spherical container).

    In 2-D it is a disk (circle).

    Parameters
    ----------
    center : array_like, shape (d,)
        Centre in m; its length sets the dimension.
    radius : float
        Radius in m (> 0).
    inside : bool, default False
        False: the ball is solid and bodies stay out of it. True: the bodies
        are kept inside the sphere (everything beyond the radius is solid).
    restitution, friction : float
        See :class:`Collider`.
    """

    def __init__(self, center, radius, inside=False, restitution=0.5, friction=0.0):
        super().__init__(restitution, friction)
        self.center = V.as_vector(center, "center")
        self.radius = V.positive(radius, "radius")
        self.container = bool(inside)

    def _inside(self, pos):
        d2 = _rows(pos - self.center)
        r2 = self.radius * self.radius
        return d2 > r2 if self.container else d2 < r2

    def inside(self, pos):
        pos = V.as_points(pos, "pos", d=self.center.shape[0])
        return self._inside(pos)

    def collide(self, pos, vel):
        _as_bodies(pos, self.center.shape[0], "Sphere")
        hit = self._inside(pos)
        idx = np.flatnonzero(hit)
        if idx.size == 0:
            return hit
        rel = pos[idx] - self.center
        dist = np.sqrt(_rows(rel))
        radial = np.zeros_like(rel)
        radial[:, -1] = 1.0  # a body exactly at the centre leaves upwards
        ok = dist > 0
        radial[ok] = rel[ok] / dist[ok, None]
        normal = -radial if self.container else radial
        surface = self.center + self.radius * radial
        _settle(surface, normal, self._inside, self.radius)
        self._respond(pos, vel, idx, surface, normal)
        return hit

    def __repr__(self):
        return (f"Sphere(center={self.center.tolist()}, radius={self.radius}, "
                f"inside={self.container})")


class Cone(Collider):
    """A solid right circular cone of finite height (a triangle in 2-D).

    Points below the apex by ``s`` in ``(0, height)`` along the axis and
    within ``s tan(half_angle)`` of it are solid. A body inside is moved to
    the nearest of the lateral surface and the base.

    Parameters
    ----------
    apex : array_like, shape (d,)
        Position of the tip in m; its length sets the dimension.
    axis : array_like, shape (d,), optional
        Direction from the base to the apex (normalised); up (the last axis)
        by default, i.e. a cone standing on its base with the tip up.
    half_angle : float, default 30.0
        Half opening angle in degrees, in (0, 90).
    height : float, default 1.0
        Distance from the apex to the base in m (> 0).
    restitution, friction : float
        See :class:`Collider`.
    """

    def __init__(self, apex, axis=None, half_angle=30.0, height=1.0, restitution=0.5,
                 friction=0.0):
        super().__init__(restitution, friction)
        self.apex = V.as_vector(apex, "apex")
        d = self.apex.shape[0]
        if axis is None:
            axis = np.zeros(d)
            axis[-1] = 1.0
        axis = V.as_vector(axis, "axis", d)
        norm = float(np.linalg.norm(axis))
        if norm == 0:
            raise ValueError("axis must be a non-zero vector")
        self.axis = axis / norm
        self.half_angle = V.in_range(half_angle, "half_angle", 0.0, 90.0, lo_open=True,
                                     hi_open=True)
        self.height = V.positive(height, "height")
        alpha = np.radians(self.half_angle)
        self._sin, self._cos, self._tan = np.sin(alpha), np.cos(alpha), np.tan(alpha)
        self._perp = _perpendicular(self.axis)

    def _coords(self, pos):
        """Depth below the apex s (n,), radial vector (n, d) and its length rho (n,)."""
        rel = pos - self.apex
        along = rel @ self.axis
        radial = rel - np.outer(along, self.axis)
        return -along, radial, np.sqrt(_rows(radial))

    def _inside(self, pos):
        s, _, rho = self._coords(pos)
        return (s > 0) & (s < self.height) & (rho < s * self._tan)

    def inside(self, pos):
        pos = V.as_points(pos, "pos", d=self.apex.shape[0])
        return self._inside(pos)

    def collide(self, pos, vel):
        _as_bodies(pos, self.apex.shape[0], "Cone")
        hit = self._inside(pos)
        idx = np.flatnonzero(hit)
        if idx.size == 0:
            return hit
        p = pos[idx]
        s, radial, rho = self._coords(p)
        e_rho = np.broadcast_to(self._perp, radial.shape).copy()
        ok = rho > 0
        e_rho[ok] = radial[ok] / rho[ok, None]
        lateral_gap = s * self._sin - rho * self._cos   # distance to the lateral surface
        base_gap = self.height - s                      # distance to the base
        lateral = lateral_gap <= base_gap
        normal = np.where(lateral[:, None], self._sin * self.axis + self._cos * e_rho,
                          -self.axis)
        surface = p + np.where(lateral, lateral_gap, base_gap)[:, None] * normal
        _settle(surface, normal, self._inside, self.height)
        self._respond(pos, vel, idx, surface, normal)
        return hit

    def __repr__(self):
        return (f"Cone(apex={self.apex.tolist()}, axis={self.axis.tolist()}, "
                f"half_angle={self.half_angle}, height={self.height})")


class HeightField(Collider):
    """Uneven ground: everything below a bilinearly interpolated height map is solid.

    In 3-D the ground is ``z = h(x, y)`` from a grid ``heights[j, i]`` at
    ``x = x0 + i (x1 - x0) / (nx - 1)``, ``y = y0 + j (y1 - y0) / (ny - 1)``;
    in 2-D it is a piecewise-linear profile ``y = h(x)`` from ``heights[i]``.
    Beyond the extent the edge heights continue flat. A body below the ground
    is lifted vertically to ``h`` at its own horizontal position (so after a
    step it is exactly on or above the ground), and its velocity responds
    about the surface normal ``(-grad h, 1) / |(-grad h, 1)|``.

    Parameters
    ----------
    heights : array_like, shape (ny, nx) or (nx,)
        Ground heights in m, finite; at least 2 nodes along each axis.
        2-D input makes a 3-D collider, 1-D input a 2-D one.
    extent : sequence of float
        ``(x0, x1, y0, y1)`` in 3-D or ``(x0, x1)`` in 2-D, in m, with
        ``x0 < x1`` and ``y0 < y1``.
    restitution, friction : float
        See :class:`Collider`.
    """

    def __init__(self, heights, extent, restitution=0.5, friction=0.0):
        super().__init__(restitution, friction)
        h = V._as_float_array(heights, "heights", copy=True)
        if h.ndim not in (1, 2):
            raise ValueError(f"heights must have shape (ny, nx) or (nx,), got {h.shape}")
        if min(h.shape) < 2:
            raise ValueError(f"heights needs at least 2 nodes along each axis, got {h.shape}")
        V.check_finite(h, "heights")
        ext = V._as_float_array(extent, "extent", copy=True)
        if ext.shape != (2 * h.ndim,):
            raise ValueError(f"extent must have {2 * h.ndim} numbers for heights of shape "
                             f"{h.shape}, got shape {ext.shape}")
        V.check_finite(ext, "extent")
        if not np.all(ext[1::2] > ext[0::2]):
            raise ValueError(f"extent must be increasing (x0 < x1, y0 < y1), got {ext.tolist()}")
        self.heights = h
        self.extent = ext
        self.d = h.ndim + 1
        self._flat = h.ravel()
        # per horizontal axis (x, then y): origin, spacing, node count, flat-index stride
        shape = h.shape[::-1]                     # (nx,) or (nx, ny)
        self._lo = ext[0::2]
        self._hi = ext[1::2]
        self._n = np.array(shape)
        self._step = (self._hi - self._lo) / (self._n - 1)
        self._stride = (1,) if h.ndim == 1 else (1, shape[0])
        # the compiled kernel's view of the same grid
        self._k_lo = np.ascontiguousarray(self._lo, dtype=np.float64)
        self._k_step = np.ascontiguousarray(self._step, dtype=np.float64)
        self._k_n = np.ascontiguousarray(self._n, dtype=np.intp)
        self._k_sy = int(self._stride[-1])
        self._nthreads = None  # threads: resolved per call (V.threads), capped by the engine's
        self._hmax = float(h.max())

    def _cells(self, horiz):
        """Per horizontal axis: cell index, fraction in [0, 1], and whether inside the extent."""
        out = []
        for a in range(self.d - 1):
            u = (horiz[:, a] - self._lo[a]) / self._step[a]
            within = (u > 0) & (u < self._n[a] - 1)
            u = np.clip(u, 0.0, self._n[a] - 1)
            i = np.minimum(u.astype(np.intp), self._n[a] - 2)
            out.append((i, u - i, within))
        return out

    def _eval(self, horiz, gradient=False):
        h = self._flat
        cells = self._cells(horiz)
        if self.d == 2:
            (i, fx, within), = cells
            h0, h1 = h[i], h[i + 1]
            z = h0 + fx * (h1 - h0)
            if not gradient:
                return z
            return z, (((h1 - h0) / self._step[0]) * within)[:, None]
        (i, fx, inx), (j, fy, iny) = cells
        k = i + self._stride[1] * j
        h00, h10 = h[k], h[k + 1]
        h01, h11 = h[k + self._stride[1]], h[k + self._stride[1] + 1]
        lower = h00 + fx * (h10 - h00)
        upper = h01 + fx * (h11 - h01)
        z = lower + fy * (upper - lower)
        if not gradient:
            return z
        gx = ((1.0 - fy) * (h10 - h00) + fy * (h11 - h01)) / self._step[0] * inx
        gy = (upper - lower) / self._step[1] * iny
        return z, np.stack([gx, gy], axis=1)

    def height(self, horiz) -> np.ndarray:
        """Ground height in m under horizontal positions ``horiz`` (n, d - 1), shape (n,)."""
        horiz = V.as_points(horiz, "horiz", d=self.d - 1) if self.d == 3 else \
            self._column(horiz)
        return self._eval(horiz)

    def gradient(self, horiz) -> np.ndarray:
        """Slope ``grad h`` (dimensionless) under ``horiz`` (n, d - 1), shape (n, d - 1)."""
        horiz = V.as_points(horiz, "horiz", d=self.d - 1) if self.d == 3 else \
            self._column(horiz)
        return self._eval(horiz, gradient=True)[1]

    @staticmethod
    def _column(x):
        arr = V._as_float_array(x, "horiz", copy=False)
        if arr.ndim == 1:
            arr = arr[:, None]
        if arr.ndim != 2 or arr.shape[1] != 1:
            raise ValueError(f"horiz must have shape (n,) or (n, 1) in 2-D, got {arr.shape}")
        V.check_finite(arr, "horiz")
        return np.ascontiguousarray(arr)

    def _heights_under(self, pos):
        out = np.empty(pos.shape[0])
        _kernels.heightfield_height(pos, self._flat, self._k_lo, self._k_step, self._k_n,
                                    self._k_sy, out,
                                    V.threads_for(len(pos), V.threads(self._nthreads)))
        return out

    def boxes_may_touch(self, lo, hi) -> np.ndarray:
        """Bool (m,): may a point of the box ``[lo, hi]`` (m, d) be below the ground?

        A point is inside only when its height is below ``h(x, y) <= max(heights)``,
        so a box whose bottom is at or above the highest node cannot hold one.
        Lets SLOD test only the members of clusters near the ground.
        """
        lo = np.asarray(lo, dtype=np.float64)
        return lo[:, -1] < self._hmax

    def inside(self, pos):
        pos = V.as_points(pos, "pos", d=self.d)
        # the compiled evaluation is the one collide() uses, so the two agree exactly
        return pos[:, -1] < self._heights_under(pos)

    def collide(self, pos, vel):
        _as_bodies(pos, self.d, "HeightField")
        _check_pair(pos, vel)
        hit = np.empty(pos.shape[0], dtype=np.uint8)
        _kernels.collide_heightfield(pos, vel, self._flat, self._k_lo, self._k_step, self._k_n,
                                     self._k_sy, self.restitution, self.friction, hit,
                                     V.threads_for(len(pos), V.threads(self._nthreads)))
        return hit.view(bool)

    def collide_rows(self, pos, vel, rows):
        _as_bodies(pos, self.d, "HeightField")
        rows = _check_pair(pos, vel, rows)
        hit = np.empty(rows.shape[0], dtype=np.uint8)
        _kernels.collide_heightfield(pos, vel, self._flat, self._k_lo, self._k_step, self._k_n,
                                     self._k_sy, self.restitution, self.friction, hit,
                                     V.threads_for(len(rows), V.threads(self._nthreads)), rows)
        return hit.view(bool)

    def collide_reference(self, pos, vel):
        """The NumPy version of :meth:`collide` (vectorised, slower): a test reference."""
        _as_bodies(pos, self.d, "HeightField")
        hit = pos[:, -1] < self._eval(pos[:, :-1])
        idx = np.flatnonzero(hit)
        if idx.size == 0:
            return hit
        surface = pos[idx]
        z, grad = self._eval(surface[:, :-1], gradient=True)
        surface[:, -1] = z
        normal = np.empty_like(surface)
        normal[:, :-1] = -grad
        normal[:, -1] = 1.0
        normal /= np.sqrt(_rows(normal))[:, None]
        self._respond(pos, vel, idx, surface, normal)
        return hit

    def __repr__(self):
        return f"HeightField(shape={self.heights.shape}, extent={self.extent.tolist()})"
