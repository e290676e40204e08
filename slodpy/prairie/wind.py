"""Procedural wind primitives (Perbet & Cani, I3D 2001): fields ``w(x, t)`` that are forces too.

Each primitive is a horizontal air velocity field ``w(x, t)`` in m/s,
vectorised over points ``x`` (n, 3) with ``z`` up (the vertical component is
always zero: the grass is bent by horizontal wind). Fields compose by sum
(``Breeze(...) + Gust(...)``), and every field is a :class:`slodpy.forces.Force`:
a body is dragged towards the air velocity at the rate ``drag`` (1/s)::

    a = drag * (w(x, t) - v)

whose ``-drag v`` part is affine (so the engine's ``"exact"`` integrator is
stable for any rate) and whose ``drag w(x, t)`` part is added by
:meth:`WindField.accumulate`. The same wind therefore pushes particles
(smoke, leaves) and bends the grass.

Primitives
----------
:class:`Breeze`
    steady direction, speed varying slowly as a long wave travelling downwind.
:class:`Gust`
    a front of given profile travelling across the field at ``front_speed``.
:class:`Whirlwind`
    a Lamb-Oseen vortex of circulation ``circulation`` travelling at ``velocity``.
:class:`Blast`
    a radial front leaving a point at ``front_speed``, decaying as it spreads
    (the wake of a passing object, an explosion).
"""

from __future__ import annotations

import math

import numpy as np

from slodpy import _validate as V
from slodpy.forces import Force

__all__ = ["WindField", "WindSum", "Calm", "Breeze", "Gust", "Whirlwind", "Blast", "PRIMITIVES",
           "make_wind"]


def _horizontal_unit(x, name):
    v = V.as_vector(x, name)
    v = v[:2]
    n = float(np.hypot(v[0], v[1]))
    if n == 0.0:
        raise ValueError(f"{name} must have a non-zero horizontal part")
    return v / n


def _points(pos):
    return V.as_points(pos, "pos", d=3)


class WindField(Force):
    """Base of the wind primitives: a horizontal air velocity field that is also a Force.

    Subclasses implement :meth:`_velocity` on validated points; users call
    :meth:`velocity`.

    Parameters
    ----------
    drag : float, default 1.0
        Rate (1/s, >= 0) at which a body is dragged towards the air velocity
        when the field acts as a force: ``a = drag (w - v)``.
    """

    has_general = True
    velocity_dependent = False

    def __init__(self, drag=1.0):
        self.drag = V.positive(drag, "drag", allow_zero=True)

    # -- the field --------------------------------------------------------------
    def velocity(self, pos, t) -> np.ndarray:
        """Air velocity in m/s at points ``pos`` (n, 3) m and time ``t`` s, shape (n, 3).

        The vertical (last) component is zero.
        """
        pos = _points(pos)
        t = V.real(t, "t")
        out = np.zeros(pos.shape)
        self._add_velocity(pos, t, out)
        return out

    def _add_velocity(self, pos, t, out):
        raise NotImplementedError

    def __add__(self, other):
        if not isinstance(other, WindField):
            return NotImplemented
        return WindSum([self, other])

    # -- the Force interface ----------------------------------------------------
    def affine(self, d):
        if d != 3:
            raise ValueError(f"wind fields act on 3-D bodies, got d = {d}")
        return np.zeros(3), self.drag

    def accumulate(self, pos, vel, mass, t, out):
        if pos.shape[1] != 3:
            raise ValueError(f"wind fields act on 3-D bodies, got d = {pos.shape[1]}")
        if self.drag == 0.0:
            return
        w = np.zeros(pos.shape)
        self._add_velocity(pos, float(t), w)
        w *= self.drag
        out += w


class WindSum(WindField):
    """The sum of wind fields: ``w = sum_i w_i``.

    Parameters
    ----------
    fields : sequence of WindField
        The terms (sums are flattened).
    drag : float, optional
        Drag rate (1/s) of the sum as a force; the first term's by default
        (so ``a = drag (sum_i w_i - v)``, never a drag counted twice).
    """

    def __init__(self, fields, drag=None):
        terms = []
        for f in fields:
            if not isinstance(f, WindField):
                raise TypeError(f"fields must be WindField objects, got {type(f).__name__}")
            terms.extend(f.terms if isinstance(f, WindSum) else [f])
        if not terms:
            raise ValueError("fields must hold at least one wind field")
        self.terms = terms
        super().__init__(terms[0].drag if drag is None else drag)

    def _add_velocity(self, pos, t, out):
        for f in self.terms:          # a handful of terms, each vectorised over points
            f._add_velocity(pos, t, out)

    def __repr__(self):
        return " + ".join(repr(f) for f in self.terms)


class Calm(WindField):
    """No wind at all (``w = 0``): a reference and a neutral element of the sum."""

    def _add_velocity(self, pos, t, out):
        pass

    def __repr__(self):
        return "Calm()"


class Breeze(WindField):
    """A steady breeze whose speed varies slowly as a long wave travelling downwind.

    ::

        w(x, t) = speed * (1 + variation * sin(2 pi (s - speed t) / wavelength + phase)) * d
        s = d . x   (distance along the direction)

    Parameters
    ----------
    direction : array_like, shape (2,) or (3,)
        Horizontal direction the air moves to (normalised; a vertical part is ignored).
    speed : float
        Mean speed in m/s (>= 0).
    variation : float, default 0.3
        Relative amplitude of the slow variation, in [0, 1) (the wind never reverses).
    wavelength : float, default 20.0
        Length in m (> 0) of the slow wave; it travels at ``speed``, so a
        point sees a period of ``wavelength / speed`` s.
    phase : float, default 0.0
        Phase of the wave in radians.
    drag : float, default 1.0
        See :class:`WindField`.
    """

    def __init__(self, direction=(1.0, 0.0), speed=3.0, *, variation=0.3, wavelength=20.0,
                 phase=0.0, drag=1.0):
        super().__init__(drag)
        self.direction = _horizontal_unit(direction, "direction")
        self.speed = V.positive(speed, "speed", allow_zero=True)
        self.variation = V.in_range(variation, "variation", 0.0, 1.0, hi_open=True)
        self.wavelength = V.positive(wavelength, "wavelength")
        self.phase = V.real(phase, "phase")

    def _add_velocity(self, pos, t, out):
        dx, dy = self.direction
        s = pos[:, 0] * dx + pos[:, 1] * dy
        mag = self.speed * (1.0 + self.variation * np.sin(
            2.0 * math.pi * (s - self.speed * t) / self.wavelength + self.phase))
        out[:, 0] += mag * dx
        out[:, 1] += mag * dy

    def __repr__(self):
        return (f"Breeze(direction={self.direction.tolist()}, speed={self.speed}, "
                f"variation={self.variation}, wavelength={self.wavelength})")


class Gust(WindField):
    """A gust front travelling across the field: a bump of wind of given profile.

    ::

        s(x, t) = d . (x - origin) - front_speed (t - start)      (m behind the front's peak)
        w(x, t) = amplitude * profile(s / width) * d

    with ``profile(u) = exp(-u^2)`` (``"gaussian"``) or a raised cosine
    ``(1 + cos(pi u)) / 2`` for ``|u| < 1``, 0 outside (``"cosine"``, compact).
    The peak is at ``origin + front_speed (t - start) d`` at time ``t``.

    Parameters
    ----------
    direction : array_like, shape (2,) or (3,)
        Horizontal direction of travel and of the air (normalised).
    amplitude : float
        Peak wind speed in m/s (>= 0).
    front_speed : float, default 4.0
        Speed of the front in m/s (> 0).
    width : float, default 3.0
        Half-width of the profile in m (> 0).
    origin : array_like, shape (2,) or (3,), default (0, 0)
        Where the peak is at time ``start`` (m; a vertical part is ignored).
    start : float, default 0.0
        Time (s) the peak passes ``origin``.
    profile : {"gaussian", "cosine"}
    drag : float, default 1.0
        See :class:`WindField`.
    """

    PROFILES = ("gaussian", "cosine")

    def __init__(self, direction=(1.0, 0.0), amplitude=5.0, *, front_speed=4.0, width=3.0,
                 origin=(0.0, 0.0), start=0.0, profile="gaussian", drag=1.0):
        super().__init__(drag)
        self.direction = _horizontal_unit(direction, "direction")
        self.amplitude = V.positive(amplitude, "amplitude", allow_zero=True)
        self.front_speed = V.positive(front_speed, "front_speed")
        self.width = V.positive(width, "width")
        self.origin = V.as_vector(origin, "origin")[:2]
        self.start = V.real(start, "start")
        if profile not in self.PROFILES:
            raise ValueError(f"profile must be one of {self.PROFILES}, got {profile!r}")
        self.profile = profile

    def peak(self, t) -> np.ndarray:
        """Horizontal position (2,) in m of the front's peak at time ``t`` (s)."""
        t = V.real(t, "t")
        return self.origin + self.front_speed * (t - self.start) * self.direction

    def _add_velocity(self, pos, t, out):
        dx, dy = self.direction
        s = ((pos[:, 0] - self.origin[0]) * dx + (pos[:, 1] - self.origin[1]) * dy
             - self.front_speed * (t - self.start))
        u = s / self.width
        if self.profile == "gaussian":
            mag = self.amplitude * np.exp(-u * u)
        else:
            mag = np.where(np.abs(u) < 1.0, 0.5 * self.amplitude * (1.0 + np.cos(math.pi * u)),
                           0.0)
        out[:, 0] += mag * dx
        out[:, 1] += mag * dy

    def __repr__(self):
        return (f"Gust(direction={self.direction.tolist()}, amplitude={self.amplitude}, "
                f"front_speed={self.front_speed}, width={self.width}, profile={self.profile!r})")


class Whirlwind(WindField):
    """A travelling vortex with a Lamb-Oseen profile (finite on its axis).

    The swirl is azimuthal about a vertical axis through ``c(t) = center +
    velocity t``, counter-clockwise seen from above for positive circulation::

        w_theta(r) = circulation / (2 pi r) * (1 - exp(-r^2 / core_radius^2))

    so the circulation around a circle of radius ``R`` about the axis is
    ``circulation * (1 - exp(-R^2 / core_radius^2))`` (-> ``circulation``
    outside the core); the fastest wind, ``0.638 circulation / (2 pi
    core_radius)``, blows at ``r = 1.121 core_radius``. Set ``carry=True`` to
    add the travel velocity itself (the vortex embedded in the wind that
    carries it).

    Parameters
    ----------
    center : array_like, shape (2,) or (3,)
        Position of the axis at ``t = 0``, m (a vertical part is ignored).
    circulation : float
        Circulation in m^2/s (any sign).
    core_radius : float, default 2.0
        Core radius in m (> 0).
    velocity : array_like, shape (2,) or (3,), default (0, 0)
        Travel velocity of the axis in m/s.
    carry : bool, default False
        Add the travel velocity to the swirl.
    drag : float, default 1.0
        See :class:`WindField`.
    """

    def __init__(self, center=(0.0, 0.0), circulation=60.0, *, core_radius=2.0,
                 velocity=(0.0, 0.0), carry=False, drag=1.0):
        super().__init__(drag)
        self.center = V.as_vector(center, "center")[:2]
        self.circulation = V.real(circulation, "circulation")
        self.core_radius = V.positive(core_radius, "core_radius")
        self.travel = V.as_vector(velocity, "velocity")[:2]
        self.carry = bool(carry)

    def axis(self, t) -> np.ndarray:
        """Horizontal position (2,) in m of the vortex axis at time ``t`` (s)."""
        t = V.real(t, "t")
        return self.center + self.travel * t

    def _add_velocity(self, pos, t, out):
        cx = self.center[0] + self.travel[0] * t
        cy = self.center[1] + self.travel[1] * t
        rx = pos[:, 0] - cx
        ry = pos[:, 1] - cy
        r2 = rx * rx + ry * ry
        rc2 = self.core_radius * self.core_radius
        # w_theta / r = circulation / (2 pi) * (1 - exp(-r^2/rc^2)) / r^2 -> circulation/(2 pi rc^2)
        safe = np.where(r2 > 1e-12 * rc2, r2, 1.0)
        per_r = np.where(r2 > 1e-12 * rc2, -np.expm1(-r2 / rc2) / safe, 1.0 / rc2)
        per_r *= self.circulation / (2.0 * math.pi)
        out[:, 0] -= per_r * ry
        out[:, 1] += per_r * rx
        if self.carry:
            out[:, 0] += self.travel[0]
            out[:, 1] += self.travel[1]

    def __repr__(self):
        return (f"Whirlwind(center={self.center.tolist()}, circulation={self.circulation}, "
                f"core_radius={self.core_radius}, velocity={self.travel.tolist()})")


class Blast(WindField):
    """A radial blast: a front leaving a point at constant speed and decaying as it goes.

    At ``tau = t - start >= 0`` the front is the circle of radius
    ``R(tau) = front_speed tau`` about ``center``; the air moves outwards::

        w(x, t) = amplitude * exp(-tau / decay_time) * exp(-((r - R) / width)^2) * r_hat

    (zero before ``start``, and zero at the centre itself). The peak speed
    on the front falls by ``e`` every ``decay_time`` seconds, i.e. every
    ``front_speed * decay_time`` metres of travel.

    Parameters
    ----------
    center : array_like, shape (2,) or (3,)
        Origin of the blast, m (a vertical part is ignored).
    amplitude : float
        Peak wind speed at the start, m/s (>= 0).
    front_speed : float, default 8.0
        Speed of the front in m/s (> 0).
    width : float, default 1.5
        Half-width of the front's profile in m (> 0).
    decay_time : float, default 1.5
        e-folding time of the peak, s (> 0).
    start : float, default 0.0
        Time of the blast, s.
    drag : float, default 1.0
        See :class:`WindField`.
    """

    def __init__(self, center=(0.0, 0.0), amplitude=8.0, *, front_speed=8.0, width=1.5,
                 decay_time=1.5, start=0.0, drag=1.0):
        super().__init__(drag)
        self.center = V.as_vector(center, "center")[:2]
        self.amplitude = V.positive(amplitude, "amplitude", allow_zero=True)
        self.front_speed = V.positive(front_speed, "front_speed")
        self.width = V.positive(width, "width")
        self.decay_time = V.positive(decay_time, "decay_time")
        self.start = V.real(start, "start")

    def front_radius(self, t) -> float:
        """Radius (m) of the front at time ``t`` (s); 0 before the blast."""
        return self.front_speed * max(V.real(t, "t") - self.start, 0.0)

    def peak_speed(self, t) -> float:
        """Wind speed (m/s) on the front at time ``t`` (s); 0 before the blast."""
        tau = V.real(t, "t") - self.start
        return 0.0 if tau < 0 else self.amplitude * math.exp(-tau / self.decay_time)

    def _add_velocity(self, pos, t, out):
        tau = t - self.start
        if tau < 0.0 or self.amplitude == 0.0:
            return
        rx = pos[:, 0] - self.center[0]
        ry = pos[:, 1] - self.center[1]
        r = np.hypot(rx, ry)
        u = (r - self.front_speed * tau) / self.width
        mag = self.amplitude * math.exp(-tau / self.decay_time) * np.exp(-u * u)
        # the radial direction is undefined at the centre: within 1e-12 widths of it the
        # blast pushes nowhere (and mag / r cannot overflow for a denormal r)
        near = r > 1e-12 * self.width
        scale = np.where(near, mag / np.where(near, r, 1.0), 0.0)
        out[:, 0] += scale * rx
        out[:, 1] += scale * ry

    def __repr__(self):
        return (f"Blast(center={self.center.tolist()}, amplitude={self.amplitude}, "
                f"front_speed={self.front_speed}, width={self.width}, "
                f"decay_time={self.decay_time})")


#: Names of the primitives the command line and the presets know.
PRIMITIVES = ("breeze", "gust", "whirlwind", "blast")


def make_wind(name, extent=(-20.0, 20.0, -20.0, 20.0), *, strength=1.0, start=0.0) -> WindField:
    """A primitive set up to cross a field of ``extent`` (x0, x1, y0, y1) m, by name.

    Parameters
    ----------
    name : {"breeze", "gust", "whirlwind", "blast"}
    extent : sequence of 4 float
        The field it blows over, m.
    strength : float, default 1.0
        Scale of every speed of the primitive (> 0).
    start : float, default 0.0
        When a gust's peak leaves the field's upwind edge, or a blast goes off (s).
    """
    if name not in PRIMITIVES:
        raise ValueError(f"wind must be one of {PRIMITIVES}, got {name!r}")
    ext = V._as_float_array(extent, "extent", copy=True)
    if ext.shape != (4,):
        raise ValueError(f"extent must be (x0, x1, y0, y1), got shape {ext.shape}")
    V.check_finite(ext, "extent")
    s = V.positive(strength, "strength")
    cx, cy = 0.5 * (ext[0] + ext[1]), 0.5 * (ext[2] + ext[3])
    size = float(max(ext[1] - ext[0], ext[3] - ext[2]))
    if name == "breeze":
        return Breeze((1.0, 0.3), 2.5 * s, variation=0.4, wavelength=max(size / 2, 1.0))
    if name == "gust":
        return Gust((1.0, 0.2), 6.0 * s, front_speed=4.0, width=max(size / 10, 0.5),
                    origin=(ext[0], cy), start=start)
    if name == "whirlwind":
        return Whirlwind((cx - size / 3, cy), 60.0 * s, core_radius=max(size / 12, 0.5),
                         velocity=(size / 20, 0.0))
    return Blast((cx, cy), 9.0 * s, front_speed=6.0, width=max(size / 20, 0.5),
                 decay_time=2.0, start=start)
