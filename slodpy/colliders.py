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

__all__ = ["Collider", "Plane"]


class Collider:
    """Base class: :meth:`collide` corrects bodies in place and reports which it moved.

    Parameters
    ----------
    restitution : float in [0, 1]
        Fraction of the inbound normal speed kept, reversed.
    friction : float >= 0
        Coulomb friction coefficient.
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
        self._nthreads = V.threads(None)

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
        hit = np.empty(pos.shape[0], dtype=np.uint8)
        _kernels.collide_plane(pos, vel, self.normal, self.offset, self.restitution,
                               self.friction, hit, self._nthreads)
        return hit.view(bool)

    def __repr__(self):
        return f"Plane(normal={self.normal.tolist()}, offset={self.offset})"
