"""Bumper cars: twelve cars on an elliptical track, perturbed, colliding; their re-entry.

Each car has a position ``(x, y)`` (m), velocity ``(vx, vy)`` (m/s), heading
``psi`` (rad) and spin ``w`` (rad/s). It is driven toward the track's tangent
at the cruise speed ``v0`` (rate ``kv``) and pulled back to the centre line
(stiffness ``kn``), pushed by a random force (``sigma``; reproducible: a hash
of seed, arena, car and step), and turns its heading toward its velocity
through a damped spin. Overlapping cars are pushed apart symmetrically (their
mutual centre is kept) and their approaching normal velocity is reflected
with restitution. The compiled step is ``slodpy/_core/_bumper.pyx``.

Uncertainty grows from a known start as the unknown pushes and the collisions
they cause spread the cars along the track; :func:`uncertainty_growth`
measures when the spread reaches a car's size (``horizon``). On re-entry
within the horizon an arena is integrated forward (bit-exact: the pushes are
a function of the step); beyond it every car is drawn from the long-run
distribution of track-relative states (a uniform place on the track, offset,
speeds, heading and spin of a recorded car), redrawing the places of cars
that would overlap.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from slodpy import _validate as V
from slodpy._core import _bumper

__all__ = ["BumperParams", "BumperArenas", "uncertainty_growth", "BumperDistribution"]


@dataclasses.dataclass(frozen=True)
class BumperParams:
    """Parameters of a bumper-car arena.

    Parameters
    ----------
    a, b : float, default 12 and 7
        Semi-axes of the elliptical track's centre line, m.
    v0 : float, default 2
        Cruise speed, m/s (>= 0).
    kv : float, default 1.5
        Rate of return to the cruise velocity, 1/s.
    kn : float, default 2
        Stiffness pulling a car back to the centre line, 1/s^2.
    sigma : float, default 0.6
        Random push, m/s per sqrt(s).
    kpsi, kw : float, default 6 and 3
        Heading stiffness (1/s^2) and spin damping (1/s).
    sigw : float, default 1
        Random spin push, rad/s per sqrt(s).
    radius : float, default 1
        Car radius, m.
    restitution : float, default 0.8
        Of the normal relative velocity in a collision, in [0, 1].
    n_cars : int, default 12
    """

    a: float = 12.0
    b: float = 7.0
    v0: float = 2.0
    kv: float = 1.5
    kn: float = 2.0
    sigma: float = 0.6
    kpsi: float = 6.0
    kw: float = 3.0
    sigw: float = 1.0
    radius: float = 1.0
    restitution: float = 0.8
    n_cars: int = 12

    def __post_init__(self):
        for name in ("a", "b", "kv", "kn", "kpsi", "kw", "radius"):
            V.positive(getattr(self, name), name)
        for name in ("v0", "sigma", "sigw"):
            V.positive(getattr(self, name), name, allow_zero=True)
        V.in_range(self.restitution, "restitution", 0.0, 1.0)
        if isinstance(self.n_cars, bool) or not isinstance(self.n_cars, int | np.integer) \
                or self.n_cars < 1:
            raise ValueError(f"n_cars must be an integer >= 1, got {self.n_cars!r}")
        perimeter = math.pi * (3 * (self.a + self.b)
                               - math.sqrt((3 * self.a + self.b) * (self.a + 3 * self.b)))
        if self.n_cars * 2.5 * self.radius > perimeter:
            raise ValueError(f"{self.n_cars} cars of radius {self.radius} m do not fit on a "
                             f"track of {perimeter:.1f} m")

    def as_array(self) -> np.ndarray:
        """Kernel order (12,)."""
        return np.array([self.a, self.b, self.v0, self.kv, self.kn, self.sigma, self.kpsi,
                         self.kw, self.sigw, self.radius, self.restitution, 0.0])

    def track(self, e):
        """Centre-line point, unit tangent and unit outward normal at elliptic angle ``e``."""
        e = np.asarray(e, dtype=np.float64)
        p = np.stack([self.a * np.cos(e), self.b * np.sin(e)], axis=-1)
        t = np.stack([-self.a * np.sin(e), self.b * np.cos(e)], axis=-1)
        t /= np.linalg.norm(t, axis=-1, keepdims=True)
        n = np.stack([t[..., 1], -t[..., 0]], axis=-1)
        return p, t, n


class BumperArenas:
    """Many bumper-car arenas stepped together by the compiled kernel.

    Parameters
    ----------
    n_arenas : int
    params : BumperParams, optional
    seed : int, default 0
        Seeds the random pushes (with the arena index and the step count).
    state : array_like, shape (n_arenas, n_cars, 6), optional
        Default: cars evenly spaced on the centre line at cruise velocity.

    Attributes
    ----------
    state : ndarray, shape (n_arenas, n_cars, 6)
        ``x, y, vx, vy, psi, w`` of every car.
    step : ndarray of int64, shape (n_arenas,)
        Steps each arena has taken (the clock of its random pushes).
    """

    def __init__(self, n_arenas, params: BumperParams | None = None, *, seed=0, state=None):
        n = V.integer(n_arenas, "n_arenas", minimum=0)
        self.params = params if params is not None else BumperParams()
        self.seed = V.integer(seed, "seed", minimum=0)
        m = self.params.n_cars
        if state is None:
            e = 2 * np.pi * np.arange(m) / m
            p, t, _ = self.params.track(e)
            st = np.zeros((n, m, 6))
            st[:, :, 0:2] = p
            st[:, :, 2:4] = self.params.v0 * t
            st[:, :, 4] = np.arctan2(t[:, 1], t[:, 0])
        else:
            st = np.array(state, dtype=np.float64, order="C")
            if st.shape != (n, m, 6):
                raise ValueError(f"state must have shape ({n}, {m}, 6), got {st.shape}")
            V.check_finite(st, "state")
        self.state = st
        self.step = np.zeros(n, dtype=np.int64)
        self._kp = self.params.as_array()

    @property
    def n_arenas(self) -> int:
        """Number of arenas."""
        return self.state.shape[0]

    def advance(self, nsteps, h: float, *, threads: int = 1) -> int:
        """Advance arena ``k`` by ``nsteps[k]`` steps of ``h`` s (scalar or (n_arenas,)).

        Returns the car-steps taken.
        """
        h = V.positive(h, "h")
        ns = np.ascontiguousarray(np.broadcast_to(np.asarray(nsteps), (self.n_arenas,)),
                                  dtype=np.int64)
        if ns.size and ns.min() < 0:
            raise ValueError(f"nsteps must be >= 0, got {int(ns.min())}")
        return int(_bumper.advance(self.state, self.step, ns, self._kp, self.seed, h,
                                   V.integer(threads, "threads", minimum=1)))

    def min_gap(self) -> np.ndarray:
        """Smallest distance between two cars' edges in each arena, (n_arenas,), m."""
        p = self.state[:, :, :2]
        d = np.linalg.norm(p[:, :, None] - p[:, None, :], axis=-1)
        m = self.params.n_cars
        d[:, np.arange(m), np.arange(m)] = np.inf
        return d.min(axis=(1, 2)) - 2 * self.params.radius


def uncertainty_growth(params: BumperParams | None = None, *, n: int = 64,
                       duration: float = 60.0, h: float = 1 / 30, warmup: float = 20.0,
                       seed: int = 0) -> dict:
    """How fast a car's position becomes unknown, from a known start.

    ``n`` copies of one arena state (after ``warmup`` s) are run with
    different random pushes; the RMS distance of each car from its ensemble
    mean, averaged over cars, is recorded. ``horizon`` is the first time it
    reaches the car's radius.

    Returns
    -------
    dict
        ``t`` (s), ``spread`` (m), ``horizon`` (s; ``duration`` if never reached).
    """
    params = params if params is not None else BumperParams()
    base = BumperArenas(1, params, seed=seed)
    base.advance(int(round(warmup / h)), h)
    ens = BumperArenas(n, params, seed=seed + 1, state=np.repeat(base.state, n, axis=0))
    ens.step[:] = np.arange(n) * 10_000_019          # a different push sequence per copy
    steps = int(round(duration / h))
    every = max(1, int(round(0.5 / h)))
    t, spread = [0.0], [0.0]
    for k in range(every, steps + 1, every):
        ens.advance(every, h)
        p = ens.state[:, :, :2]
        spread.append(float(np.sqrt(((p - p.mean(axis=0)) ** 2).sum(axis=2).mean())))
        t.append(k * h)
    sp = np.array(spread)
    hit = np.flatnonzero(sp >= params.radius)
    return {"t": t, "spread": spread,
            "horizon": float(t[hit[0]]) if hit.size else float(duration)}


def _track_frame(params, state):
    x, y = state[..., 0], state[..., 1]
    e = np.arctan2(y / params.b, x / params.a)
    p, t, nrm = params.track(e)
    d = state[..., :2] - p
    off = (d * nrm).sum(-1)
    vt = (state[..., 2:4] * t).sum(-1)
    vn = (state[..., 2:4] * nrm).sum(-1)
    head = np.angle(np.exp(1j * (state[..., 4] - np.arctan2(t[..., 1], t[..., 0]))))
    return e, np.stack([off, vt, vn, head, state[..., 5]], axis=-1)


class BumperDistribution:
    """Long-run track-relative car states, and re-entry by sampling them.

    Parameters
    ----------
    pool : ndarray, shape (m, 5)
        Recorded (offset from the centre line (m), tangential and normal
        speed (m/s), heading relative to the tangent (rad), spin (rad/s)).
    params : BumperParams
    """

    def __init__(self, pool, params: BumperParams):
        pool = np.asarray(pool, dtype=np.float64)
        if pool.ndim != 2 or pool.shape[1] != 5 or pool.shape[0] == 0:
            raise ValueError(f"pool must have shape (m, 5), m >= 1, got {pool.shape}")
        V.check_finite(pool, "pool")
        self.pool, self.params = pool, params

    @classmethod
    def build(cls, params: BumperParams | None = None, *, n_arenas: int = 16,
              duration: float = 300.0, h: float = 1 / 30, seed: int = 0) -> BumperDistribution:
        """Record car states every second of a long run of ``n_arenas`` arenas."""
        params = params if params is not None else BumperParams()
        ar = BumperArenas(n_arenas, params, seed=seed)
        ar.advance(int(round(20.0 / h)), h)
        rows = []
        for _ in range(int(duration)):
            ar.advance(int(round(1.0 / h)), h)
            rows.append(_track_frame(params, ar.state)[1].reshape(-1, 5))
        return cls(np.concatenate(rows), params)

    def sample(self, n_arenas: int, rng, *, tries: int = 50) -> np.ndarray:
        """States (n_arenas, n_cars, 6) of arenas drawn from the distribution, cars apart.

        Each car gets a uniform place on the track (in arc length) and a
        recorded track-relative state; cars that overlap another are given a
        new place, up to ``tries`` rounds.
        """
        p = self.params
        m = p.n_cars
        k = self.pool[rng.integers(0, self.pool.shape[0], (n_arenas, m))]
        # uniform in arc length: rejection on the ellipse's speed |dP/de|
        e = self._uniform_arc(rng, (n_arenas, m))
        for _ in range(tries):
            st = self._compose(e, k)
            q = st[:, :, :2]
            d = np.linalg.norm(q[:, :, None] - q[:, None, :], axis=-1)
            d[:, np.arange(m), np.arange(m)] = np.inf
            bad = (d < 2 * p.radius).any(axis=2)
            bad &= np.arange(m)[None, :] > np.argmax(d < 2 * p.radius, axis=2)  # keep the first
            if not bad.any():
                return st
            e = np.where(bad, self._uniform_arc(rng, e.shape), e)
        return self._compose(e, k)

    def _uniform_arc(self, rng, shape):
        p = self.params
        out = np.empty(int(np.prod(shape)))
        filled = 0
        vmax = max(p.a, p.b)
        while filled < out.size:
            e = rng.uniform(0, 2 * np.pi, 2 * (out.size - filled) + 8)
            sp = np.hypot(p.a * np.sin(e), p.b * np.cos(e))
            ok = e[rng.uniform(0, vmax, e.size) < sp][: out.size - filled]
            out[filled:filled + ok.size] = ok
            filled += ok.size
        return out.reshape(shape)

    def _compose(self, e, k):
        p = self.params
        c, t, nrm = p.track(e)
        st = np.empty(e.shape + (6,))
        st[..., 0:2] = c + k[..., 0:1] * nrm
        st[..., 2:4] = k[..., 1:2] * t + k[..., 2:3] * nrm
        st[..., 4] = np.angle(np.exp(1j * (np.arctan2(t[..., 1], t[..., 0]) + k[..., 3])))
        st[..., 5] = k[..., 4]
        return st

    def reenter(self, arenas: BumperArenas, rows, steps_missed, horizon_steps: int, rng,
                h: float = 1 / 30):
        """Bring arenas ``rows`` up to date after ``steps_missed`` steps out of view.

        Within ``horizon_steps`` they are integrated forward (exact); beyond,
        each car is sampled. Returns ``(n_forward, n_sampled, car_steps)``.
        """
        rows = np.asarray(rows, dtype=np.int64)
        miss = np.broadcast_to(np.asarray(steps_missed, dtype=np.int64), rows.shape)
        fwd = miss <= horizon_steps
        ns = np.zeros(arenas.n_arenas, dtype=np.int64)
        ns[rows[fwd]] = miss[fwd]
        far = rows[~fwd]
        if far.size:
            arenas.state[far] = self.sample(far.size, rng)
            arenas.step[far] += miss[~fwd]
        cost = arenas.advance(ns, h, threads=1) if ns.any() else 0
        return int(fwd.sum()), int(far.size), cost
