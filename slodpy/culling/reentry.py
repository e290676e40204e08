"""Re-entry of a tilt-a-whirl that was out of view: a state the viewer could expect.

Given a ride's state at its last observation (``rides.t[i]``) and the time it
comes back into view, the phase and the platform angle come from the schedule
(exact, never sampled); the cars' state comes from the cheapest source that
is still consistent with what the viewer saw:

==========================================  ===========================================
when                                         state
==========================================  ===========================================
absence <= horizon                           forward integration from the observation
cycle start (cars at rest) <= horizon ago    forward integration from the rest state
run                                          a sample of the run state's distribution
stop                                         a sample at the stop's start, integrated on
decay                                        energy ``E0 exp(-c (t - t_decay))`` on the
                                             still platform (energy decay model)
stationary                                   rest at the equilibrium angle (one state)
==========================================  ===========================================

Each case costs at most ``max(horizon, start, stop) / h`` steps, however
long the absence: a long absence never means a long catch-up.
"""

from __future__ import annotations

import math

import numpy as np

from slodpy import _validate as V
from slodpy._core import _rides
from slodpy.culling.distribution import StateDistribution
from slodpy.culling.tiltawhirl import Schedule, TiltAWhirl, TiltParams, equilibrium

__all__ = ["ReentryModel", "decay_start_energies", "cycle_tables", "METHODS"]

#: Names of the re-entry methods, in the order of the ``counts`` a re-entry returns.
METHODS = ("forward", "from_rest", "sampled", "sampled_stop", "decay_energy", "stationary")


def decay_start_energies(dist: StateDistribution, params: TiltParams, schedule: Schedule, *,
                         n: int = 2048, h: float = 1 / 30, seed: int = 0,
                         threads: int | None = None) -> np.ndarray:
    """Energies of cars when their platform comes to rest (start of decay), rad^2/s^2.

    Run states are sampled from ``dist`` at the end of the run of random
    cycles, integrated through the stop, and their energy above the rest
    state, ``phi'^2/2 + kappa (1 - cos(phi - phi_eq))``, is returned, (n,).
    """
    n = V.integer(n, "n", minimum=1)
    if math.isinf(schedule.run):
        raise ValueError("an endless run has no decay phase")
    rng = np.random.default_rng(seed)
    b = schedule.bounds()
    n_rides = -(-n // params.n_cars)
    t_run_end = rng.integers(0, 50, n_rides) * schedule.cycle + b[2]
    rides = TiltAWhirl(n_rides, params, schedule, t0=t_run_end)
    x = 3.0 * (rides.theta()[:, None] + params.car_offsets[None, :])
    rides.phi[:], rides.dphi[:] = dist.sample(x, rng)
    rides.advance(int(round(schedule.stop / h)), h, threads=threads)
    th = rides.theta()[:, None] + params.car_offsets[None, :]
    phi_eq, kappa = equilibrium(th, params)
    e = 0.5 * rides.dphi ** 2 + kappa * (1 - np.cos(rides.phi - phi_eq))
    return e.ravel()[:n]


def cycle_tables(dist: StateDistribution, params: TiltParams, schedule: Schedule,
                 horizon: float, *, h: float = 1 / 30, n_members: int = 128, seed: int = 0,
                 threads: int | None = None) -> dict:
    """Precomputed start and stop of a schedule whose cycles all begin at the same place.

    ``rest`` (frames, n_cars, 2): the cars' ``(phi, phi')`` every frame from
    rest at a cycle's start through ``max(start, horizon)`` (one trajectory:
    the start is the same every cycle). ``stop`` (n_members, frames, n_cars,
    2): ``n_members`` stops from run states sampled at the stop's start, every
    frame through the stop. ``decay`` (n_members * n_cars,): their energies
    at the start of decay, rad^2/s^2.
    """
    if not schedule.returns_to_start(params):
        raise ValueError("cycle tables need a schedule that returns to its start on the hills "
                         "(Schedule.returns_to_start)")
    n_members = V.integer(n_members, "n_members", minimum=1)
    rng = np.random.default_rng(seed)
    b = schedule.bounds()
    n_rest = int(math.ceil(max(schedule.start, horizon) / h)) + 2
    one = TiltAWhirl(1, params, schedule, t0=0.0)
    rest = np.empty((n_rest, params.n_cars, 2))
    for k in range(n_rest):
        rest[k, :, 0], rest[k, :, 1] = one.phi[0], one.dphi[0]
        one.advance(1, h, threads=1)
    n_stop = int(math.ceil(schedule.stop / h)) + 2
    mem = TiltAWhirl(n_members, params, schedule, t0=b[2])
    x = 3.0 * (mem.theta()[:, None] + params.car_offsets[None, :])
    mem.phi[:], mem.dphi[:] = dist.sample(x, rng)
    stop = np.empty((n_members, n_stop, params.n_cars, 2))
    for k in range(n_stop):
        stop[:, k, :, 0], stop[:, k, :, 1] = mem.phi, mem.dphi
        mem.advance(1, h, threads=threads)
    mem2 = TiltAWhirl(n_members, params, schedule, t0=b[2], phi=stop[:, 0, :, 0],
                      dphi=stop[:, 0, :, 1])
    mem2.advance(int(round(schedule.stop / h)), h, threads=threads)
    th = mem2.theta()[:, None] + params.car_offsets[None, :]
    phi_eq, kappa = equilibrium(th, params)
    e = 0.5 * mem2.dphi ** 2 + kappa * (1 - np.cos(mem2.phi - phi_eq))
    return {"rest": rest, "stop": stop, "decay": e.ravel()}


class ReentryModel:
    """How a tilt-a-whirl out of view gets its state back.

    Parameters
    ----------
    dist : StateDistribution
        The run state's distribution (same ``TiltParams`` as the rides).
    horizon : float
        Predictability horizon, s (> 0); see :func:`slodpy.culling.lyapunov.horizon`.
    h : float
        Integrator step of the forward integrations, s (the rides' step).
    decay_energies : array_like, optional
        Energies at the start of decay (:func:`decay_start_energies`), rad^2/s^2;
        needed only for schedules with a decay phase.
    tables : dict, optional
        ``rest`` (frames, n_cars, 2) and ``stop`` (members, frames, n_cars, 2)
        from :func:`cycle_tables`, for a schedule that returns to its start
        (:meth:`Schedule.returns_to_start`): re-entries from rest and in the
        stop are then looked up instead of integrated.
    """

    def __init__(self, dist: StateDistribution, horizon: float, h: float,
                 decay_energies=None, tables=None):
        if not isinstance(dist, StateDistribution):
            raise TypeError(f"dist must be a StateDistribution, got {type(dist).__name__}")
        self.dist = dist
        self.horizon = V.positive(horizon, "horizon")
        self.h = V.positive(h, "h")
        self.decay_energies = (None if decay_energies is None
                               else np.asarray(decay_energies, dtype=np.float64))
        if self.decay_energies is not None:
            V.check_finite(self.decay_energies, "decay_energies")
            if self.decay_energies.size == 0 or np.any(self.decay_energies < 0):
                raise ValueError("decay_energies must be a non-empty array of energies >= 0")
        self.tables = None
        if tables is not None:
            rest = np.ascontiguousarray(tables["rest"], dtype=np.float64)
            stop = np.ascontiguousarray(tables["stop"], dtype=np.float64)
            if rest.ndim != 3 or stop.ndim != 4 or rest.shape[2] != 2 or stop.shape[3] != 2:
                raise ValueError("tables must hold 'rest' (frames, n_cars, 2) and 'stop' "
                                 "(members, frames, n_cars, 2)")
            V.check_finite(rest, "tables['rest']")
            V.check_finite(stop, "tables['stop']")
            self.tables = {"rest": rest, "stop": stop}

    def max_steps(self, schedule: Schedule) -> int:
        """Most integrator steps one re-entry can take (whatever the absence)."""
        ramps = 0.0 if math.isinf(schedule.run) else max(schedule.stop, schedule.start)
        return int(math.ceil(max(self.horizon, ramps) / self.h)) + 1

    def reenter(self, rides: TiltAWhirl, rows, t_now, rng, *, threads: int | None = None):
        """Give rides ``rows`` (last observed at ``rides.t[rows]``) their state at ``t_now``.

        Parameters
        ----------
        rides : TiltAWhirl
            Updated in place (``phi``, ``dphi``, ``t`` of ``rows``).
        rows : array_like of int, shape (k,)
        t_now : float or array_like, shape (k,)
            Ride clocks at re-entry, s (>= the last observation).
        rng : numpy.random.Generator

        Returns
        -------
        counts : dict
            Rides per method (:data:`METHODS`).
        car_steps : int
            Integrator car-steps spent (the re-entry's cost).
        """
        rows = np.ascontiguousarray(rows, dtype=np.int64)
        k = rows.size
        counts = dict.fromkeys(METHODS, 0)
        if k == 0:
            return counts, 0
        if rows.min() < 0 or rows.max() >= rides.n_rides:
            raise ValueError(f"rows must be ride indices in [0, {rides.n_rides})")
        t_now = np.ascontiguousarray(np.broadcast_to(np.asarray(t_now, dtype=np.float64), (k,)))
        V.check_finite(t_now, "t_now")
        if np.any(t_now < rides.t[rows] - 1e-9):
            raise ValueError("t_now must not be before the last observation")
        nsteps, method = self.prepare(rides, rows, t_now, rng, t_seen=rides.t[rows])
        ns = np.zeros(rides.n_rides, dtype=np.int64)
        ns[rows] = nsteps
        cost = rides.advance(ns, self.h, threads=threads) if nsteps.any() else 0
        for i, name in enumerate(METHODS):
            counts[name] = int(np.count_nonzero(method == i))
        return counts, int(cost)

    def prepare(self, rides: TiltAWhirl, rows, t_now, rng, t_seen=None):
        """Set the re-entry state of ``rows`` without integrating (trusted, compiled).

        ``rows`` (k,) int64 and ``t_now`` (k,) float64, contiguous and checked
        by the caller; ``t_seen`` (k,), the ride times of the last observations
        (default: the states' times), chooses the method. Returns ``nsteps``
        (k,), the steps each row still has to integrate to reach ``t_now``,
        and ``method`` (k,), codes into :data:`METHODS`.
        """
        k = rows.shape[0]
        s = rides.schedule
        if self.decay_energies is None and not math.isinf(s.run) and s.decay > 0:
            raise ValueError("this schedule has a decay phase: give decay_energies")
        de = self.decay_energies if self.decay_energies is not None else np.zeros(1)
        u = rng.random((k, rides.params.n_cars, 3))
        m = rides.params.n_cars
        use = (self.tables is not None and self.tables["rest"].shape[1] == m
               and s.returns_to_start(rides.params))
        rest = self.tables["rest"] if use else np.zeros((1, m, 2))
        stop = self.tables["stop"] if use else np.zeros((1, 1, m, 2))
        nsteps = np.empty(k, dtype=np.int64)
        method = np.empty(k, dtype=np.int64)
        d = self.dist
        seen = (rides.t[rows] if t_seen is None
                else np.ascontiguousarray(t_seen, dtype=np.float64))
        _rides.reenter(rides.phi, rides.dphi, rides.t, rows, t_now, seen, rides._kparams,
                       rides._offsets, d.cdf_rows, d.shape[1], d.shape[2], d.v_max,
                       self.horizon, self.h, de, u, rest, stop, use, nsteps, method)
        return nsteps, method
