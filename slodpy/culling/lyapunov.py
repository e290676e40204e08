"""Largest Lyapunov exponent of the tilt-a-whirl's run state and its predictability horizon.

The exponent is measured with Benettin's method: each reference car has a
companion started ``d0`` away in the ``(phi, phi')`` plane (rad, rad/s); after
every renormalisation interval the separation is measured, its logarithmic
growth accumulated, and the companion pulled back to distance ``d0`` along
the separation. ``lambda = sum(log(d/d0)) / T``. All pairs are stepped by the
compiled kernel at once.

The **predictability horizon** is the time a viewer's knowledge of the state
lasts: an observation good to ``delta_obs`` grows as ``delta_obs
exp(lambda t)`` and is useless once it reaches ``delta_max``, so
``T_h = log(delta_max / delta_obs) / lambda``.
"""

from __future__ import annotations

import math

import numpy as np

from slodpy import _validate as V
from slodpy.culling.tiltawhirl import Schedule, TiltAWhirl, TiltParams

__all__ = ["largest_lyapunov", "horizon", "divergence"]


def largest_lyapunov(params: TiltParams | None = None, *, n_pairs: int = 16,
                     duration: float = 1500.0, transient: float = 100.0, d0: float = 1e-8,
                     h: float = 1 / 60, renorm_steps: int = 30, seed: int = 0,
                     threads: int | None = None) -> dict:
    """Largest Lyapunov exponent of the run state (constant platform speed).

    Parameters
    ----------
    params : TiltParams, optional
    n_pairs : int, default 16
        Rides of reference cars (each ride has ``n_cars`` cars); every car is
        one estimate.
    duration : float, default 1500
        Averaging time after the transient, s.
    transient : float, default 100
        Time discarded first, s (to reach the attractor).
    d0 : float, default 1e-8
        Separation of each companion from its reference, in the (rad, rad/s) plane.
    h : float, default 1/60
        Integrator step, s.
    renorm_steps : int, default 30
        Steps between renormalisations.
    seed : int, default 0
        Seed of the random starting states.

    Returns
    -------
    dict
        ``lambda`` (mean over cars, 1/s), ``stderr`` (standard error of the
        mean, 1/s), ``per_car`` (list, 1/s), ``duration``, ``h``, ``d0``.
    """
    params = params if params is not None else TiltParams()
    n_pairs = V.integer(n_pairs, "n_pairs", minimum=1)
    duration = V.positive(duration, "duration")
    transient = V.positive(transient, "transient", allow_zero=True)
    d0 = V.positive(d0, "d0")
    h = V.positive(h, "h")
    renorm_steps = V.integer(renorm_steps, "renorm_steps", minimum=1)
    rng = np.random.default_rng(seed)
    m = params.n_cars
    phi = rng.uniform(-np.pi, np.pi, (n_pairs, m))
    dphi = rng.uniform(-1.0, 1.0, (n_pairs, m))
    t0 = rng.uniform(0.0, 100.0, n_pairs)
    ref = TiltAWhirl(n_pairs, params, Schedule.run_only(), t0=t0, phi=phi, dphi=dphi)
    ref.advance(int(round(transient / h)), h, threads=threads)
    ang = rng.uniform(0, 2 * np.pi, (n_pairs, m))
    both = TiltAWhirl(2 * n_pairs, params, Schedule.run_only(),
                      t0=np.concatenate([ref.t, ref.t]),
                      phi=np.concatenate([ref.phi, ref.phi + d0 * np.cos(ang)]),
                      dphi=np.concatenate([ref.dphi, ref.dphi + d0 * np.sin(ang)]))
    n_renorm = max(1, int(round(duration / (h * renorm_steps))))
    acc = np.zeros((n_pairs, m))
    for _ in range(n_renorm):
        both.advance(renorm_steps, h, threads=threads)
        dx = both.phi[n_pairs:] - both.phi[:n_pairs]
        dv = both.dphi[n_pairs:] - both.dphi[:n_pairs]
        d = np.hypot(dx, dv)
        acc += np.log(d / d0)
        both.phi[n_pairs:] = both.phi[:n_pairs] + dx * (d0 / d)
        both.dphi[n_pairs:] = both.dphi[:n_pairs] + dv * (d0 / d)
    total = n_renorm * renorm_steps * h
    per = (acc / total).ravel()
    return {"lambda": float(per.mean()), "stderr": float(per.std(ddof=1) / math.sqrt(per.size)),
            "per_car": per.tolist(), "duration": total, "h": h, "d0": d0,
            "transient": transient, "rpm": params.rpm}


def horizon(lam: float, delta_obs: float = 0.05, delta_max: float = 1.0) -> float:
    """Predictability horizon ``log(delta_max / delta_obs) / lam``, s.

    Parameters
    ----------
    lam : float
        Largest Lyapunov exponent, 1/s (> 0).
    delta_obs : float, default 0.05
        How well the viewer knows the state at the last observation (rad,
        about 3 degrees).
    delta_max : float, default 1.0
        Error at which the viewer can no longer predict it (rad, about 57
        degrees: the car could be anywhere in a third of its turn).
    """
    lam = V.positive(lam, "lam")
    delta_obs = V.positive(delta_obs, "delta_obs")
    delta_max = V.positive(delta_max, "delta_max")
    if not delta_max > delta_obs:
        raise ValueError(f"delta_max must be > delta_obs, got {delta_max} <= {delta_obs}")
    return math.log(delta_max / delta_obs) / lam


def divergence(params: TiltParams | None = None, *, phi0: float = 0.0, dphi0: float = 0.0,
               dphi_deg: float = 10.0, drate_deg: float = 10.0, duration: float = 60.0,
               h: float = 1 / 60, every: int = 3) -> dict:
    """Two cars started ``dphi_deg`` degrees and ``drate_deg`` deg/s apart, in the run state.

    Returns
    -------
    dict
        ``t`` (s), ``phi_a``, ``phi_b`` (rad), ``separation`` (rad, wrapped
        to [0, pi]), sampled every ``every`` steps of ``h``.
    """
    params = params if params is not None else TiltParams(n_cars=1)
    if params.n_cars != 1:
        params = TiltParams(**{**params.__dict__, "n_cars": 1})
    duration = V.positive(duration, "duration")
    h = V.positive(h, "h")
    every = V.integer(every, "every", minimum=1)
    r = TiltAWhirl(2, params, Schedule.run_only(),
                   phi=[[phi0], [phi0 + math.radians(dphi_deg)]],
                   dphi=[[dphi0], [dphi0 + math.radians(drate_deg)]])
    n = int(round(duration / (h * every)))
    t = np.empty(n + 1)
    pa = np.empty(n + 1)
    pb = np.empty(n + 1)
    t[0], pa[0], pb[0] = r.t[0], r.phi[0, 0], r.phi[1, 0]
    for i in range(1, n + 1):
        r.advance(every, h, threads=1)
        t[i], pa[i], pb[i] = r.t[0], r.phi[0, 0], r.phi[1, 0]
    sep = np.abs(np.angle(np.exp(1j * (pb - pa))))
    return {"t": t.tolist(), "phi_a": pa.tolist(), "phi_b": pb.tolist(),
            "separation": sep.tolist(), "dphi_deg": dphi_deg, "drate_deg": drate_deg}
