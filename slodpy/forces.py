"""Field forces acting on bodies (particles, or cluster centres of mass).

Every force is written per unit mass: it returns an *acceleration*, so a
cluster of identical particles feels exactly what each of its members would.
Forces split into two parts, which the integrators treat differently:

* an **affine** part ``a = c - k v`` (uniform gravity, linear drag, the
  steady part of wind), folded over all forces into one vector ``c`` (m/s^2)
  and one rate ``k`` (1/s) and handled inside fused compiled kernels; the
  ``"exact"`` integrator solves this part in closed form, so stiff linear
  drag is stable at any dt;
* a **general** part added into an acceleration array by :meth:`Force.accumulate`
  (turbulence, vortices, attractors, n-body gravity, quadratic drag...).
"""

from __future__ import annotations

import numpy as np

from slodpy import _validate as V

__all__ = ["Force", "Gravity", "Drag"]


class Force:
    """Base class of all forces.

    Subclasses override :meth:`affine` and/or :meth:`accumulate`, and set
    ``has_general = True`` when :meth:`accumulate` adds anything.
    """

    #: True when :meth:`accumulate` contributes (the engine skips it otherwise).
    has_general = False

    def affine(self, d: int) -> tuple[np.ndarray, float]:
        """Return ``(c, k)``: this force's acceleration ``c - k v`` part.

        Parameters
        ----------
        d : int
            Spatial dimension of the bodies.

        Returns
        -------
        c : ndarray, shape (d,)
            Constant acceleration in m/s^2.
        k : float
            Linear drag rate in 1/s (>= 0).
        """
        return np.zeros(d), 0.0

    def accumulate(self, pos, vel, mass, t, out) -> None:
        """Add this force's general acceleration (m/s^2) to ``out``.

        Parameters
        ----------
        pos, vel : ndarray, shape (n, d)
            Body positions (m) and velocities (m/s).
        mass : ndarray, shape (n,)
            Body masses (kg).
        t : float
            Simulated time in seconds.
        out : ndarray, shape (n, d)
            Accumulator, modified in place.
        """

    def acceleration(self, pos, vel, mass=None, t=0.0) -> np.ndarray:
        """Return the total acceleration (m/s^2) this force gives each body, shape (n, d).

        A convenience for inspection and tests; the engine uses the fused path.
        """
        pos = V.as_points(pos, "pos")
        n, d = pos.shape
        vel = V.as_points(vel, "vel", d=d, n=n)
        mass = np.ones(n) if mass is None else V.as_masses(mass, "mass", n)
        c, k = self.affine(d)
        out = np.empty((n, d))
        out[:] = c
        out -= k * vel
        if self.has_general:
            self.accumulate(pos, vel, mass, float(t), out)
        return out


class Gravity(Force):
    """Uniform gravitational acceleration.

    Parameters
    ----------
    g : array_like, shape (d,), or float, default (0, 0, -9.81)
        The acceleration in m/s^2. A float means ``(0, ..., -g)`` along the
        last axis (up is the last axis everywhere in slodpy).
    """

    def __init__(self, g=(0.0, 0.0, -9.81)):
        if np.ndim(g) == 0:
            self._scalar = V.real(g, "g")
            self.g = None
        else:
            self._scalar = None
            self.g = V.as_vector(g, "g")

    def affine(self, d):
        if self.g is None:
            c = np.zeros(d)
            c[-1] = -self._scalar
            return c, 0.0
        if self.g.shape[0] != d:
            raise ValueError(f"Gravity g has {self.g.shape[0]} components but the bodies are {d}-D")
        return self.g.copy(), 0.0

    def __repr__(self):
        return f"Gravity(g={self.g.tolist() if self.g is not None else self._scalar})"


class Drag(Force):
    """Drag towards the velocity of still (or moving) air.

    Parameters
    ----------
    k : float
        Linear: rate in 1/s, ``a = -k (v - u)``. Quadratic: coefficient in
        1/m, ``a = -k |v - u| (v - u)``. Per unit mass, so a cluster of
        identical particles is slowed exactly as each of them would be.
    quadratic : bool, default False
        Quadratic (high Reynolds number) drag instead of linear.
    air_velocity : array_like, shape (d,), optional
        Velocity ``u`` of the medium in m/s (zero by default).
    """

    def __init__(self, k, *, quadratic: bool = False, air_velocity=None):
        self.k = V.positive(k, "k", allow_zero=True)
        self.quadratic = bool(quadratic)
        self.air_velocity = None if air_velocity is None else V.as_vector(air_velocity, "air_velocity")
        self.has_general = self.quadratic

    def _u(self, d):
        if self.air_velocity is None:
            return np.zeros(d)
        if self.air_velocity.shape[0] != d:
            raise ValueError("Drag air_velocity dimension does not match the bodies")
        return self.air_velocity

    def affine(self, d):
        if self.quadratic:
            return np.zeros(d), 0.0
        return self.k * self._u(d), self.k

    def accumulate(self, pos, vel, mass, t, out):
        rel = vel - self._u(vel.shape[1])
        speed = np.sqrt(np.einsum("ij,ij->i", rel, rel))
        rel *= (-self.k * speed)[:, None]
        out += rel

    def __repr__(self):
        return f"Drag(k={self.k}, quadratic={self.quadratic})"
