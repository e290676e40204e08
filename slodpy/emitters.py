"""Emitters: sources that add particles to a simulation at a rate and in bursts.

Each step :class:`slodpy.Simulation` calls ``emitter.generate(t, dt)``, which
returns the new particles' ``(pos, vel, mass, lifetime)`` arrays (or None).
The emitted count follows the rate with fractional accumulation: an emitter
carries the fraction of a particle it owes from step to step, so over any
run of ``T`` seconds it emits ``floor(rate * T)`` particles (to within one,
from rounding), whatever the step. Every random draw comes from a NumPy
Generator seeded from ``seed``, so the same seed gives the same particles.
Sampling is vectorised; no Python loop runs over particles.
"""

from __future__ import annotations

import math

import numpy as np

from slodpy import _validate as V

__all__ = ["Emitter", "PointEmitter", "BoxEmitter", "DiskEmitter", "ConeEmitter"]


def _up(d: int) -> np.ndarray:
    e = np.zeros(d)
    e[-1] = 1.0
    return e


def _unit(x, name: str, d: int) -> np.ndarray:
    v = V.as_vector(x, name, d)
    norm = float(np.linalg.norm(v))
    if norm == 0.0:
        raise ValueError(f"{name} must be a non-zero vector")
    return v / norm


def _basis(axis: np.ndarray) -> np.ndarray:
    """Unit vectors perpendicular to the unit ``axis`` and to each other, shape (d - 1, d)."""
    if axis.shape[0] == 2:
        return np.array([[-axis[1], axis[0]]])
    trial = np.zeros(3)
    trial[int(np.argmin(np.abs(axis)))] = 1.0
    e1 = trial - (trial @ axis) * axis
    e1 /= np.linalg.norm(e1)
    return np.array([e1, np.cross(axis, e1)])


def _span(coeffs, vectors, offset=None) -> np.ndarray:
    """``offset + coeffs[0][:, None] * vectors[0] + coeffs[1][:, None] * vectors[1] + ...``.

    Shape (n, d) for coefficient arrays of shape (n,) and vectors of shape
    (d,): the same sums in the same order as that broadcast expression, so the
    same bits, but one contiguous column at a time (a broadcast whose inner
    dimension is 2 or 3 runs several times slower than these 1-D passes).
    """
    n, d = coeffs[0].shape[0], vectors[0].shape[0]
    out = np.empty((n, d))
    for j in range(d):  # over the 2 or 3 axes, not the particles
        col = coeffs[0] * vectors[0][j]
        if offset is not None:
            col = offset[j] + col
        for c, v in zip(coeffs[1:], vectors[1:], strict=True):
            col += c * v[j]
        out[:, j] = col
    return out


def _lifetime(x, name: str) -> float:
    if isinstance(x, bool) or not isinstance(x, int | float | np.integer | np.floating):
        raise TypeError(f"{name} must be a real number, got {type(x).__name__}")
    v = float(x)
    if math.isnan(v) or v <= 0:
        raise ValueError(f"{name} must be > 0 (inf for immortal particles), got {v!r}")
    return v


class Emitter:
    """Base class of emitters: timing, speeds, directions, masses and lifetimes.

    Subclasses give the shape: where particles appear (:meth:`_positions`)
    and, if not the default cone around ``direction``, which way they go
    (:meth:`_directions`).

    Parameters
    ----------
    rate : float, default 0.0
        Particles per second (>= 0) while active.
    d : int, default 3
        Spatial dimension (2 or 3); subclasses set it from their geometry.
    speed : float, default 1.0
        Launch speed in m/s (>= 0).
    speed_jitter : float in [0, 1], default 0.0
        Speeds are uniform in ``speed * [1 - jitter, 1 + jitter]``.
    spread : float in [0, 180], default 0.0
        Half-angle in degrees of the cone of launch directions around
        ``direction``; directions are uniform over it (by solid angle in 3-D,
        by angle in 2-D). 180 is isotropic.
    direction : array_like, shape (d,), optional
        Mean launch direction (normalised); up (the last axis) by default.
    mass : float, default 1.0
        Mass of each particle in kg (> 0).
    lifetime : float, default inf
        Seconds each particle lives (> 0; inf for immortal).
    lifetime_jitter : float in [0, 1), default 0.0
        Lifetimes are uniform in ``lifetime * [1 - jitter, 1 + jitter]``.
    bursts : sequence of (time, count), optional
        Extra particles: ``count`` (>= 0) at the first step whose end passes
        ``time`` (s). Each burst fires once.
    start, stop : float, optional
        The rate is active on ``[start, stop)`` seconds (stop None: forever).
    seed : int, default 0
        Seed of the random generator.

    Attributes
    ----------
    emitted : int
        Particles generated so far.
    """

    def __init__(self, rate=0.0, *, d=3, speed=1.0, speed_jitter=0.0, spread=0.0,
                 direction=None, mass=1.0, lifetime=np.inf, lifetime_jitter=0.0, bursts=(),
                 start=0.0, stop=None, seed=0):
        d = V.integer(d, "d")
        if d not in (2, 3):
            raise ValueError(f"d must be 2 or 3, got {d}")
        self.d = d
        self.rate = V.positive(rate, "rate", allow_zero=True)
        self.speed = V.positive(speed, "speed", allow_zero=True)
        self.speed_jitter = V.in_range(speed_jitter, "speed_jitter", 0.0, 1.0)
        self.spread = V.in_range(spread, "spread", 0.0, 180.0)
        self.direction = _up(d) if direction is None else _unit(direction, "direction", d)
        self.mass = V.positive(mass, "mass")
        self.lifetime = _lifetime(lifetime, "lifetime")
        self.lifetime_jitter = V.in_range(lifetime_jitter, "lifetime_jitter", 0.0, 1.0,
                                          hi_open=True)
        self.bursts = self._bursts(bursts)
        self.start = V.real(start, "start")
        self.stop = None if stop is None else V.real(stop, "stop")
        if self.stop is not None and self.stop <= self.start:
            raise ValueError(f"stop must be > start ({self.start}), got {self.stop}")
        self.seed = V.integer(seed, "seed", minimum=0)
        self._frame = np.vstack([self.direction, _basis(self.direction)])
        self.reset()

    @staticmethod
    def _bursts(bursts):
        rows = list(bursts)
        times = np.empty(len(rows))
        counts = np.empty(len(rows), dtype=np.int64)
        for i, row in enumerate(rows):
            try:
                time, count = row
            except (TypeError, ValueError):
                raise ValueError(f"bursts[{i}] must be a (time, count) pair, got {row!r}") from None
            times[i] = V.real(time, f"bursts[{i}] time")
            counts[i] = V.integer(count, f"bursts[{i}] count", minimum=0)
        order = np.argsort(times, kind="stable")
        return times[order], counts[order]

    def reset(self) -> None:
        """Return to the initial state: fresh generator, no carried fraction, bursts unfired."""
        self._rng = np.random.default_rng(self.seed)
        self._carry = 0.0
        self._next_burst = 0
        self.emitted = 0

    # -- timing ----------------------------------------------------------------
    def count(self, t, dt) -> int:
        """Advance the emitter's clock over ``[t, t + dt)`` and return how many to emit.

        Parameters
        ----------
        t : float
            Start of the step in s.
        dt : float
            Step in s (> 0).
        """
        t = V.real(t, "t")
        dt = V.positive(dt, "dt")
        t_end = t + dt
        lo = max(t, self.start)
        hi = t_end if self.stop is None else min(t_end, self.stop)
        if hi > lo:
            self._carry += self.rate * (hi - lo)
        n = int(math.floor(self._carry))
        self._carry -= n
        times, counts = self.bursts
        k = self._next_burst
        fired = int(np.searchsorted(times, t_end, side="left"))
        if fired > k:
            n += int(counts[k:fired].sum())
            self._next_burst = fired
        return n

    def generate(self, t, dt):
        """New particles for the step ``[t, t + dt)``.

        Parameters
        ----------
        t : float
            Start of the step in s.
        dt : float
            Step in s (> 0).

        Returns
        -------
        (pos, vel, mass, lifetime) or None
            Arrays of shape (m, d), (m, d), (m,), (m,) in m, m/s, kg, s; None
            when no particle is due.
        """
        n = self.count(t, dt)
        if n == 0:
            return None
        return self.sample(n)

    # -- sampling ----------------------------------------------------------------
    def sample(self, n):
        """Draw ``n`` particles now (advancing the generator); see :meth:`generate`."""
        n = V.integer(n, "n", minimum=0)
        rng = self._rng
        pos = self._positions(rng, n)
        direction = self._directions(rng, n, pos)
        speed = np.full(n, self.speed)
        if self.speed_jitter > 0:
            speed *= 1.0 + self.speed_jitter * rng.uniform(-1.0, 1.0, n)
        vel = direction * speed[:, None]
        life = np.full(n, self.lifetime)
        if self.lifetime_jitter > 0 and np.isfinite(self.lifetime):
            life *= 1.0 + self.lifetime_jitter * rng.uniform(-1.0, 1.0, n)
        self.emitted += n
        return pos, vel, np.full(n, self.mass), life

    def _cone_directions(self, rng, n, half_angle_deg):
        """Unit vectors (n, d) uniform within ``half_angle_deg`` of ``direction``."""
        alpha = np.radians(half_angle_deg)
        if self.d == 2:
            theta = alpha * rng.uniform(-1.0, 1.0, n)
            return _span((np.cos(theta), np.sin(theta)), self._frame[:2])
        # uniform over the spherical cap: cos(theta) uniform in [cos(alpha), 1]
        cos_t = 1.0 - rng.uniform(0.0, 1.0, n) * (1.0 - np.cos(alpha))
        sin_t = np.sqrt(np.maximum(1.0 - cos_t * cos_t, 0.0))
        phi = rng.uniform(0.0, 2.0 * np.pi, n)
        return _span((cos_t, sin_t * np.cos(phi), sin_t * np.sin(phi)), self._frame)

    def _directions(self, rng, n, pos):
        if self.spread == 0:
            return np.broadcast_to(self.direction, (n, self.d)).copy()
        return self._cone_directions(rng, n, self.spread)

    def _positions(self, rng, n):
        raise NotImplementedError

    def _common_repr(self):
        return f"rate={self.rate}, speed={self.speed}, spread={self.spread}, seed={self.seed}"


class PointEmitter(Emitter):
    """Emit from one point.

    Parameters
    ----------
    position : array_like, shape (d,)
        Where particles appear, in m; its length sets the dimension.
    rate : float, default 0.0
        Particles per second.
    **kwargs
        Speed, spread, direction, mass, lifetime, bursts, start, stop, seed:
        see :class:`Emitter`.
    """

    def __init__(self, position, rate=0.0, **kwargs):
        self.position = V.as_vector(position, "position")
        super().__init__(rate, d=self.position.shape[0], **kwargs)

    def _positions(self, rng, n):
        return np.broadcast_to(self.position, (n, self.d)).copy()

    def __repr__(self):
        return f"PointEmitter(position={self.position.tolist()}, {self._common_repr()})"


class BoxEmitter(Emitter):
    """Emit from points uniform in an axis-aligned box.

    Parameters
    ----------
    low, high : array_like, shape (d,)
        Opposite corners in m, ``low <= high`` (a zero extent gives a flat box).
    rate : float, default 0.0
        Particles per second.
    **kwargs
        See :class:`Emitter`.
    """

    def __init__(self, low, high, rate=0.0, **kwargs):
        self.low = V.as_vector(low, "low")
        self.high = V.as_vector(high, "high", self.low.shape[0])
        if np.any(self.high < self.low):
            raise ValueError(f"high must be >= low componentwise, got low={self.low.tolist()}, "
                             f"high={self.high.tolist()}")
        super().__init__(rate, d=self.low.shape[0], **kwargs)

    def _positions(self, rng, n):
        return self.low + rng.uniform(0.0, 1.0, (n, self.d)) * (self.high - self.low)

    def __repr__(self):
        return (f"BoxEmitter(low={self.low.tolist()}, high={self.high.tolist()}, "
                f"{self._common_repr()})")


class DiskEmitter(Emitter):
    """Emit from points uniform over a disk (a segment in 2-D).

    Parameters
    ----------
    center : array_like, shape (d,)
        Centre in m; its length sets the dimension.
    radius : float
        Radius in m (> 0); in 2-D the half-length of the segment.
    rate : float, default 0.0
        Particles per second.
    normal : array_like, shape (d,), optional
        Normal of the disk (the emitting face); ``direction`` by default.
    **kwargs
        See :class:`Emitter`.
    """

    def __init__(self, center, radius, rate=0.0, normal=None, **kwargs):
        self.center = V.as_vector(center, "center")
        self.radius = V.positive(radius, "radius")
        super().__init__(rate, d=self.center.shape[0], **kwargs)
        self.normal = self.direction if normal is None else _unit(normal, "normal", self.d)
        self._plane = _basis(self.normal)

    def _positions(self, rng, n):
        if self.d == 2:
            return _span((self.radius * rng.uniform(-1.0, 1.0, n),), self._plane, self.center)
        r = self.radius * np.sqrt(rng.uniform(0.0, 1.0, n))  # uniform by area
        phi = rng.uniform(0.0, 2.0 * np.pi, n)
        return _span((r * np.cos(phi), r * np.sin(phi)), self._plane, self.center)

    def __repr__(self):
        return (f"DiskEmitter(center={self.center.tolist()}, radius={self.radius}, "
                f"{self._common_repr()})")


class ConeEmitter(Emitter):
    """Emit into a cone of directions from its apex.

    Each particle gets a direction uniform within ``spread`` degrees of
    ``direction`` and moves along it; with ``length > 0`` it starts at a
    point uniform in the volume of the cone sector (distance ``length *
    u**(1/d)`` from the apex along its own direction), as from a nozzle.

    Parameters
    ----------
    apex : array_like, shape (d,)
        Tip of the cone in m; its length sets the dimension.
    rate : float, default 0.0
        Particles per second.
    spread : float, default 30.0
        Half opening angle of the cone in degrees, in [0, 180].
    length : float, default 0.0
        Reach of the emitting volume from the apex in m (>= 0).
    **kwargs
        See :class:`Emitter`.
    """

    def __init__(self, apex, rate=0.0, spread=30.0, length=0.0, **kwargs):
        self.apex = V.as_vector(apex, "apex")
        self.length = V.positive(length, "length", allow_zero=True)
        super().__init__(rate, d=self.apex.shape[0], spread=spread, **kwargs)

    def _positions(self, rng, n):
        # the directions are drawn first, the positions follow them (see _directions)
        self._pending = self._cone_directions(rng, n, self.spread)
        pos = np.broadcast_to(self.apex, (n, self.d)).copy()
        if self.length > 0:
            reach = self.length * rng.uniform(0.0, 1.0, n) ** (1.0 / self.d)
            pos += reach[:, None] * self._pending
        return pos

    def _directions(self, rng, n, pos):
        out, self._pending = self._pending, None
        return out

    def __repr__(self):
        return (f"ConeEmitter(apex={self.apex.tolist()}, length={self.length}, "
                f"{self._common_repr()})")
