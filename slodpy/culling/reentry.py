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
from slodpy.culling.distribution import StateDistribution
from slodpy.culling.tiltawhirl import Schedule, TiltAWhirl, TiltParams, equilibrium

__all__ = ["ReentryModel", "decay_start_energies", "METHODS"]

#: Names of the re-entry methods, in the order of the ``counts`` a re-entry returns.
METHODS = ("forward", "from_rest", "sampled", "sampled_stop", "decay_energy", "stationary")


def _wrap(x):
    return x - 2 * np.pi * np.floor((x + np.pi) / (2 * np.pi))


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
    """

    def __init__(self, dist: StateDistribution, horizon: float, h: float,
                 decay_energies=None):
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
        rows = np.asarray(rows, dtype=np.int64)
        k = rows.size
        counts = dict.fromkeys(METHODS, 0)
        if k == 0:
            return counts, 0
        t_now = np.broadcast_to(np.asarray(t_now, dtype=np.float64), (k,)).copy()
        V.check_finite(t_now, "t_now")
        t_obs = rides.t[rows]
        absence = t_now - t_obs
        if np.any(absence < -1e-9):
            raise ValueError("t_now must not be before the last observation")
        p, s, h = rides.params, rides.schedule, self.h
        offs = p.car_offsets[None, :]
        nsteps = np.zeros(rides.n_rides, dtype=np.int64)
        method = np.full(k, -1)
        fwd = absence <= self.horizon
        method[fwd] = 0
        nsteps[rows[fwd]] = np.rint(absence[fwd] / h).astype(np.int64)
        if math.isinf(s.cycle):
            cs = np.zeros(k)
            ph = np.ones(k, dtype=np.int64)
        else:
            cs = np.floor(t_now / s.cycle) * s.cycle
            ph = rides.phase(t_now)
        b = s.bounds()
        rest = ~fwd & (t_now - cs <= self.horizon) & (ph != 4) & np.isfinite(s.cycle)
        stat = ~fwd & (ph == 4)
        run = ~fwd & ~rest & (ph == 1)
        stop = ~fwd & ~rest & (ph == 2)
        dec = ~fwd & ~rest & (ph == 3)
        start = ~fwd & ~rest & (ph == 0)   # only if start > horizon: integrate from rest
        rest |= start
        # from rest at the cycle start (cars at rest at equilibrium, known exactly)
        if rest.any():
            r = rows[rest]
            # start on the step grid that ends at t_now, within one step after the cycle start
            n_r = np.floor((t_now[rest] - cs[rest]) / h).astype(np.int64)
            t_r = t_now[rest] - n_r * h
            rides.t[r] = t_r
            th = rides.theta(t_r)[:, None] + offs
            rides.phi[r] = equilibrium(th, p)[0]
            rides.dphi[r] = 0.0
            nsteps[r] = n_r
            method[rest] = 1
        if run.any():
            r = rows[run]
            x = 3.0 * (rides.theta(t_now[run])[:, None] + offs)
            rides.phi[r], rides.dphi[r] = self.dist.sample(x, rng)
            rides.t[r] = t_now[run]
            method[run] = 2
        if stop.any():
            r = rows[stop]
            n_s = np.floor((t_now[stop] - (cs[stop] + b[2])) / h).astype(np.int64)
            ts = t_now[stop] - n_s * h
            x = 3.0 * (rides.theta(ts)[:, None] + offs)
            rides.phi[r], rides.dphi[r] = self.dist.sample(x, rng)
            rides.t[r] = ts
            nsteps[r] = n_s
            method[stop] = 3
        if dec.any():
            if self.decay_energies is None:
                raise ValueError("this schedule has a decay phase: give decay_energies")
            r = rows[dec]
            td = cs[dec] + b[3]
            th = rides.theta(t_now[dec])[:, None] + offs
            phi_eq, kappa = equilibrium(th, p)
            e0 = rng.choice(self.decay_energies, size=phi_eq.shape)
            e = e0 * np.exp(-p.damping * (t_now[dec] - td))[:, None]
            rides.phi[r], rides.dphi[r] = _on_energy_contour(e, phi_eq, kappa, rng)
            rides.t[r] = t_now[dec]
            method[dec] = 4
        if stat.any():
            r = rows[stat]
            th = rides.theta(t_now[stat])[:, None] + offs
            rides.phi[r] = equilibrium(th, p)[0]
            rides.dphi[r] = 0.0
            rides.t[r] = t_now[stat]
            method[stat] = 5
        cost = rides.advance(nsteps, h, threads=threads) if nsteps.any() else 0
        for i, name in enumerate(METHODS):
            counts[name] = int(np.count_nonzero(method == i))
        return counts, int(cost)


def _on_energy_contour(e, phi_eq, kappa, rng):
    """A state of energy ``e`` of the pendulum ``phi'' = -kappa sin(phi - phi_eq)``.

    Oscillating cars (``e < 2 kappa``) get a uniform oscillation phase on the
    harmonic ellipse of that energy's amplitude; rotating cars a uniform angle
    and the rate their energy leaves there.
    """
    u = rng.uniform(0, 2 * np.pi, e.shape)
    osc = e < 2 * kappa
    amp = np.arccos(np.clip(1 - e / kappa, -1.0, 1.0))
    phi = np.where(osc, phi_eq + amp * np.cos(u), u)
    v_osc = -amp * np.sqrt(kappa) * np.sin(u)
    pot = kappa * (1 - np.cos(u - phi_eq))
    sign = np.where(rng.random(e.shape) < 0.5, -1.0, 1.0)
    v_rot = sign * np.sqrt(np.maximum(2 * (e - pot), 0.0))
    return _wrap(phi), np.where(osc, v_osc, v_rot)
