r"""The tilt-a-whirl (Kautz & Huggard 1994): equations, phase schedule, integrator.

Geometry
--------
A beam carries ``n_cars`` (7) platforms around a circular track of radius
``r1`` (m). The track has three identical hills, so a platform at track angle
``theta`` is tilted by a small angle whose radial component is
``alpha(theta) = alpha0 - alpha1 cos 3 theta`` and whose tangential component
is ``beta(theta) = alpha'(theta) = 3 alpha1 sin 3 theta`` (rad). Each car
pivots freely on its platform; its centre of mass lies ``r2`` (m, the
equivalent pendulum length ``I / (m r_cm)``) from the pivot, at angle ``phi``
from the outward radial direction, measured in the platform's frame.

Dimensional equation for a varying platform speed
--------------------------------------------------
With the pivot at ``P = r1 (cos theta, sin theta)`` and the car's absolute
heading ``psi = theta + phi``, the tangential component of the pivot's
acceleration along the car, ``r1 (thdd cos phi + thd^2 sin phi)``, the
in-plane gravity ``g (-alpha e_r - beta e_t)`` and a pivot friction
proportional to the relative rate give ``r2 psi'' = -r1 (thdd cos phi +
thd^2 sin phi) + g r2 ... ``, i.e. (``thd = dtheta/dt``, ``thdd =
d^2theta/dt^2``)::

    phi'' = - thdd (1 + (r1/r2) cos phi) - (r1/r2) thd^2 sin phi
            + (g/r2) (alpha(theta) sin phi - beta(theta) cos phi)
            - (sqrt(g/r2) / Q0) phi'

At constant speed ``thd = omega`` and with ``tau = 3 omega t`` this is the
paper's eq. (27), ``phi'' + (gamma/Q0) phi' + (eps - gamma^2 alpha) sin phi
+ gamma^2 beta cos phi = 0`` with ``gamma = sqrt(g/r2)/(3 omega)`` and
``eps = r1/(9 r2)`` (divide by ``(3 omega)^2``). The same equation holds in
every phase: start and stop add the ``thdd`` terms, decay and stationary
have ``thd = thdd = 0`` (a damped pendulum about the downhill direction
``phi_eq = atan2(beta, alpha) + pi`` with stiffness ``(g/r2) sqrt(alpha^2 +
beta^2)``).

Phase schedule
--------------
The default cycle (10 s start, 110 s run, 10 s stop, 60 s decay, 30 s
stationary) turns the beam exactly 13 times, so the ride stops at its
loading position and every cycle starts from the same place on the hills.

``start`` (speed ramps up as ``omega (1 - cos(pi s/T))/2``, so the platform
acceleration is continuous and zero at both ends), ``run`` (constant
``omega``), ``stop`` (the mirror ramp), ``decay`` (platforms still, cars swing
down), ``stationary`` (cars held at rest at ``phi_eq``; loading). The cycle
repeats. The platform angle is known in closed form at every time.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from slodpy import _validate as V
from slodpy._core import _rides

__all__ = ["TiltParams", "Schedule", "TiltAWhirl", "PHASES", "platform_motion", "car_rhs",
           "equilibrium"]

#: Phase codes returned by :meth:`Schedule.phase` and :func:`platform_motion`.
PHASES = ("start", "run", "stop", "decay", "stationary")

_RPM = 2.0 * math.pi / 60.0


@dataclasses.dataclass(frozen=True)
class TiltParams:
    """Physical parameters of a tilt-a-whirl (defaults: Kautz & Huggard 1994).

    Parameters
    ----------
    r1 : float, default 4.3
        Track (beam) radius, m.
    r2 : float, default 0.8
        Equivalent pendulum length of a car about its pivot, m.
    alpha0, alpha1 : float, default 0.036 and 0.058
        Mean platform tilt and the amplitude of its variation over a hill, rad.
    q0 : float, default 20
        Quality factor of the pivot friction (dimensionless).
    rpm : float, default 6.5
        Platform speed in the run state, revolutions per minute (> 0).
    g : float, default 9.802
        Gravity, m/s^2.
    n_cars : int, default 7
        Cars (platforms) per ride, evenly spaced on the track (1..64).
    """

    r1: float = 4.3
    r2: float = 0.8
    alpha0: float = 0.036
    alpha1: float = 0.058
    q0: float = 20.0
    rpm: float = 6.5
    g: float = 9.802
    n_cars: int = 7

    def __post_init__(self):
        for name in ("r1", "r2", "q0", "rpm", "g"):
            V.positive(getattr(self, name), name)
        for name in ("alpha0", "alpha1"):
            V.positive(getattr(self, name), name, allow_zero=True)
        if isinstance(self.n_cars, bool) or not isinstance(self.n_cars, int | np.integer) \
                or not 1 <= self.n_cars <= 64:
            raise ValueError(f"n_cars must be an integer in 1..64, got {self.n_cars!r}")

    @property
    def omega(self) -> float:
        """Run-state platform speed, rad/s."""
        return self.rpm * _RPM

    @property
    def damping(self) -> float:
        """Pivot friction rate ``sqrt(g/r2)/Q0``, 1/s (the energy decay rate)."""
        return math.sqrt(self.g / self.r2) / self.q0

    @property
    def hill_period(self) -> float:
        """Time a platform takes over one hill in the run state, ``2 pi/(3 omega)``, s."""
        return 2.0 * math.pi / (3.0 * self.omega)

    @property
    def car_offsets(self) -> np.ndarray:
        """Track angle of each car's platform relative to the beam, (n_cars,), rad."""
        return 2.0 * math.pi * np.arange(self.n_cars) / self.n_cars


@dataclasses.dataclass(frozen=True)
class Schedule:
    """Durations of the phases of one ride cycle, seconds.

    Parameters
    ----------
    start, run, stop, decay, stationary : float
        Phase durations, s. ``run`` must be > 0; the others >= 0 (a zero-length
        start or stop is an instant speed change). ``run=inf`` with every
        other duration 0 is the endless run state.

    Examples
    --------
    >>> Schedule.from_boundaries([0, 10, 120, 130, 190, 220]).run
    110.0
    """

    start: float = 10.0
    run: float = 110.0
    stop: float = 10.0
    decay: float = 60.0
    stationary: float = 30.0

    def __post_init__(self):
        for name in ("start", "stop", "decay", "stationary"):
            v = V.real(getattr(self, name), name)
            if not (v >= 0.0 and math.isfinite(v)):
                raise ValueError(f"schedule phase {name!r} must last a finite time >= 0 s, "
                                 f"got {v!r}")
        if isinstance(self.run, bool) or not isinstance(self.run, int | float | np.number):
            raise TypeError(f"run must be a real number, got {type(self.run).__name__}")
        r = float(self.run)
        if not r > 0.0:
            raise ValueError(f"schedule phase 'run' must last > 0 s, got {r!r}")
        if math.isinf(r) and (self.start or self.stop or self.decay or self.stationary):
            raise ValueError("an endless run (run=inf) needs every other phase 0")

    @classmethod
    def run_only(cls) -> Schedule:
        """The endless run state (platforms at constant speed from t = 0)."""
        return cls(0.0, math.inf, 0.0, 0.0, 0.0)

    @classmethod
    def from_boundaries(cls, times) -> Schedule:
        """A schedule from its six phase boundaries ``[t0, t1, ..., t5]`` (s).

        Raises ValueError if the boundaries are not non-decreasing (phases that
        overlap) or the run phase is empty.
        """
        b = np.asarray(times, dtype=np.float64)
        if b.shape != (6,):
            raise ValueError(f"times must hold 6 phase boundaries, got shape {b.shape}")
        V.check_finite(b, "times")
        d = np.diff(b)
        if np.any(d < 0):
            i = int(np.flatnonzero(d < 0)[0])
            raise ValueError(f"the phase schedule overlaps itself: phase {PHASES[i]!r} ends at "
                             f"{b[i + 1]} s, before it starts at {b[i]} s")
        return cls(*(float(x) for x in d))

    def returns_to_start(self, params: TiltParams, tol: float = 1e-9) -> bool:
        """Does every cycle end where it began on the hills (``3 dtheta = 0 mod 2 pi``)?

        True for the defaults (13 turns at 6.5 rpm): the ride stops at its
        loading position, so every cycle's start and stop follow the same
        platform motion.
        """
        if math.isinf(self.run):
            return False
        d = 3.0 * params.omega * (0.5 * self.start + self.run + 0.5 * self.stop)
        r = math.fmod(d, 2 * math.pi)
        return min(r, 2 * math.pi - r) < tol * max(1.0, d)

    @property
    def cycle(self) -> float:
        """Length of one cycle, s."""
        return self.start + self.run + self.stop + self.decay + self.stationary

    def as_array(self) -> np.ndarray:
        """Durations in kernel order (start, run, stop, decay, stationary), (5,)."""
        run = 1e300 if math.isinf(self.run) else self.run
        return np.array([self.start, run, self.stop, self.decay, self.stationary])

    def bounds(self) -> np.ndarray:
        """Start time of each phase within a cycle and the cycle's end, (6,), s."""
        return np.concatenate([[0.0], np.cumsum([self.start, self.run, self.stop,
                                                 self.decay, self.stationary])])


def _kernel_params(params: TiltParams, schedule: Schedule) -> np.ndarray:
    return np.concatenate([[params.r1, params.r2, params.g, params.alpha0, params.alpha1,
                            params.q0, params.omega], schedule.as_array()])


def platform_motion(t, params: TiltParams, schedule: Schedule):
    """Platform angle, speed, acceleration and phase at ride times ``t`` (NumPy).

    Parameters
    ----------
    t : array_like, shape (n,)
        Ride times, s, >= 0.
    params, schedule : TiltParams, Schedule

    Returns
    -------
    theta, thd, thdd : ndarray, shape (n,)
        Angle (rad), speed (rad/s) and acceleration (rad/s^2) of the beam.
    phase : ndarray of int, shape (n,)
        Index into :data:`PHASES`.
    """
    t = np.atleast_1d(np.asarray(t, dtype=np.float64))
    V.check_finite(t, "t")
    if np.any(t < 0):
        raise ValueError(f"t must be >= 0 s, got {float(t.min())!r}")
    w = params.omega
    s = schedule
    cyc = s.cycle
    if math.isinf(cyc):
        k = np.zeros_like(t)
        u = t.copy()
    else:
        k = np.floor(t / cyc)
        u = t - k * cyc
    run = 1e300 if math.isinf(s.run) else s.run
    dcyc = w * (0.5 * s.start + run + 0.5 * s.stop) if not math.isinf(cyc) else 0.0
    theta = k * dcyc
    thd = np.zeros_like(t)
    thdd = np.zeros_like(t)
    phase = np.full(t.shape, 4, dtype=np.int64)
    b = np.array([0.0, s.start, s.start + run, s.start + run + s.stop,
                  s.start + run + s.stop + s.decay])
    st = u < b[1]
    if s.start > 0:
        x = np.pi * u[st] / s.start
        theta[st] += 0.5 * w * (u[st] - s.start / np.pi * np.sin(x))
        thd[st] = 0.5 * w * (1 - np.cos(x))
        thdd[st] = 0.5 * w * np.pi / s.start * np.sin(x)
    phase[st] = 0
    rn = (u >= b[1]) & (u < b[2])
    theta[rn] += 0.5 * w * s.start + w * (u[rn] - b[1])
    thd[rn] = w
    phase[rn] = 1
    sp = (u >= b[2]) & (u < b[3])
    if s.stop > 0:
        v = u[sp] - b[2]
        x = np.pi * v / s.stop
        theta[sp] += 0.5 * w * s.start + w * run + 0.5 * w * (v + s.stop / np.pi * np.sin(x))
        thd[sp] = 0.5 * w * (1 + np.cos(x))
        thdd[sp] = -0.5 * w * np.pi / s.stop * np.sin(x)
    phase[sp] = 2
    rest = u >= b[3]
    theta[rest] += w * (0.5 * s.start + run + 0.5 * s.stop)
    phase[(u >= b[3]) & (u < b[4])] = 3
    return theta, thd, thdd, phase


def car_rhs(t, y, params: TiltParams, schedule: Schedule, offset=0.0):
    """Right-hand side of one car's equation, ``d(phi, phi')/dt`` (NumPy, for solve_ivp).

    Parameters
    ----------
    t : float
        Ride time, s.
    y : array_like, shape (2,) or (2, m)
        ``(phi, phi')`` in rad and rad/s.
    params, schedule : TiltParams, Schedule
    offset : float
        The car's platform angle relative to the beam, rad.
    """
    th, thd, thdd, _ = platform_motion([t], params, schedule)
    x = float(th[0]) + offset
    phi, dphi = y[0], y[1]
    ratio = params.r1 / params.r2
    g_r2 = params.g / params.r2
    alpha = params.alpha0 - params.alpha1 * np.cos(3 * x)
    beta = 3 * params.alpha1 * np.sin(3 * x)
    acc = (-thdd[0] * (1 + ratio * np.cos(phi)) - ratio * thd[0] ** 2 * np.sin(phi)
           + g_r2 * (alpha * np.sin(phi) - beta * np.cos(phi)) - params.damping * dphi)
    return np.array([dphi, acc])


def equilibrium(theta, params: TiltParams):
    """Rest angle and small-oscillation stiffness of a car on a still platform.

    Parameters
    ----------
    theta : array_like
        The car's track angle, rad.

    Returns
    -------
    phi_eq : ndarray
        Downhill angle ``atan2(beta, alpha) + pi`` wrapped to [-pi, pi), rad.
    kappa : ndarray
        Stiffness ``(g/r2) sqrt(alpha^2 + beta^2)``, 1/s^2 (angular frequency squared).
    """
    x = np.asarray(theta, dtype=np.float64)
    alpha = params.alpha0 - params.alpha1 * np.cos(3 * x)
    beta = 3 * params.alpha1 * np.sin(3 * x)
    phi = np.arctan2(beta, alpha) + np.pi
    phi = phi - 2 * np.pi * np.floor((phi + np.pi) / (2 * np.pi))
    return phi, params.g / params.r2 * np.hypot(alpha, beta)


class TiltAWhirl:
    """Many tilt-a-whirl rides stepped together by the compiled RK4 kernel.

    Parameters
    ----------
    n_rides : int
        Number of rides (>= 0).
    params : TiltParams, optional
    schedule : Schedule, optional
    t0 : float or array_like, shape (n_rides,), default 0
        Each ride's clock at the start, s (>= 0; offsets desynchronise rides).
    phi, dphi : array_like, shape (n_rides, n_cars), optional
        Initial car angles (rad) and rates (rad/s); default: at rest at the
        equilibrium of each car's starting position.

    Attributes
    ----------
    phi, dphi : ndarray, shape (n_rides, n_cars)
    t : ndarray, shape (n_rides,)
        Ride clocks, s.
    """

    def __init__(self, n_rides, params: TiltParams | None = None,
                 schedule: Schedule | None = None, *, t0=0.0, phi=None, dphi=None):
        if isinstance(n_rides, bool) or not isinstance(n_rides, int | np.integer) or n_rides < 0:
            raise ValueError(f"n_rides must be an integer >= 0, got {n_rides!r}")
        self.params = params if params is not None else TiltParams()
        self.schedule = schedule if schedule is not None else Schedule()
        if not isinstance(self.params, TiltParams):
            raise TypeError(f"params must be a TiltParams, got {type(self.params).__name__}")
        if not isinstance(self.schedule, Schedule):
            raise TypeError(f"schedule must be a Schedule, got {type(self.schedule).__name__}")
        n, m = int(n_rides), self.params.n_cars
        t = np.broadcast_to(np.asarray(t0, dtype=np.float64), (n,)).copy()
        V.check_finite(t, "t0")
        if n and np.any(t < 0):
            raise ValueError(f"t0 must be >= 0 s, got {float(t.min())!r}")
        self.t = t
        self._kparams = _kernel_params(self.params, self.schedule)
        self._offsets = np.ascontiguousarray(self.params.car_offsets)
        if phi is None:
            th = self.theta()[:, None] + self._offsets[None, :]
            phi = equilibrium(th, self.params)[0]
        self.phi = self._state(phi, "phi")
        self.dphi = self._state(np.zeros((n, m)) if dphi is None else dphi, "dphi")

    def _state(self, x, name):
        n, m = self.t.shape[0], self.params.n_cars
        arr = np.array(x, dtype=np.float64, order="C")
        if arr.shape != (n, m):
            raise ValueError(f"{name} must have shape ({n}, {m}), got {arr.shape}")
        V.check_finite(arr, name)
        return arr

    @property
    def n_rides(self) -> int:
        """Number of rides."""
        return self.t.shape[0]

    def theta(self, t=None) -> np.ndarray:
        """Beam angle of each ride at its clock (or at times ``t``), rad."""
        return platform_motion(self.t if t is None else t, self.params, self.schedule)[0]

    def phase(self, t=None) -> np.ndarray:
        """Phase index (into :data:`PHASES`) of each ride at its clock (or at ``t``)."""
        return platform_motion(self.t if t is None else t, self.params, self.schedule)[3]

    def advance(self, nsteps, h: float, *, threads: int | None = None) -> int:
        """Advance ride ``i`` by ``nsteps[i]`` RK4 steps of ``h`` seconds, in place.

        Parameters
        ----------
        nsteps : int or array_like of int, shape (n_rides,)
            Steps per ride (>= 0).
        h : float
            Step, s (> 0).
        threads : int, optional
            OpenMP threads (default: all); results do not depend on it.

        Returns
        -------
        int
            Car-steps taken (steps times cars).
        """
        h = V.positive(h, "h")
        ns = np.broadcast_to(np.asarray(nsteps), (self.n_rides,))
        if not np.issubdtype(ns.dtype, np.integer):
            raise TypeError(f"nsteps must be integers, got dtype {ns.dtype}")
        if ns.size and ns.min() < 0:
            raise ValueError(f"nsteps must be >= 0, got {int(ns.min())}")
        ns = np.ascontiguousarray(ns, dtype=np.int64)
        nt = _threads(threads, int(ns.sum()))
        return int(_rides.advance(self.phi, self.dphi, self.t, ns, self._kparams,
                                  self._offsets, h, nt))

    def advance_rows(self, rows, nsteps, h: float, *, threads: int | None = None) -> int:
        """Advance only the rides ``rows`` (int array) by ``nsteps`` each; see :meth:`advance`."""
        rows = np.asarray(rows, dtype=np.int64)
        ns = np.zeros(self.n_rides, dtype=np.int64)
        ns[rows] = nsteps
        return self.advance(ns, h, threads=threads)


def _threads(threads, work):
    from slodpy._core import _info

    if threads is None:
        threads = _info.max_threads()
    if isinstance(threads, bool) or not isinstance(threads, int | np.integer) or threads < 1:
        raise ValueError(f"threads must be an integer >= 1, got {threads!r}")
    # one ride-step is ~7 car-steps, ~1 us: below ~2000 ride-steps a second thread costs more
    return V.threads_for(work, int(threads), grain=2000)
