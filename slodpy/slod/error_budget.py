"""Hold an online error estimate under a bound at the lowest cost (beyond the paper).

The estimate comes from what the step already knows. Under SLOD a member
does not feel the force at its own position: it feels its cluster's, the
force at the centre of mass ``a(X)``, with affine motion corrected to first
order, ``a(X) + J_x r + J_v u``. :func:`linearisation_residual` samples
members of clusters with more than one member and measures, for each, the
acceleration it should have felt and the one it was given:

    ``residual = mean_i |a(x_i, v_i) - a_applied(i)|``  (m/s^2)

(rigid and drift motion: ``a_applied = a(X, V)``). It needs forces that can be
evaluated at a point (fields: gravity, wind, buoyancy, turbulence); an
N-body force cannot (a point's pull depends on every body), and is refused.
The folded linear drag is integrated exactly for every member and leaves no
residual. Forces that model extended bodies are evaluated as points here, so
the residual of a cluster in a turbulent field is an upper estimate.

:class:`ErrorBudgetController` turns the residual into an estimate of a metric
with a calibration (``gain * residual ** exponent``, fitted by :func:`calibrate` on
runs beside full detail: ``benchmarks/error_calibration.py``) and steers the
background's size and breadth: above the bound it refines one level (the
breadth by ``factor``, the size by ``factor ** d``), below ``(1 - margin)`` of the
bound it coarsens one level, unless that level was measured over the bound
within the last ``memory`` steps. With a :class:`FrameRateController` given
as ``frame_rate``, the frame-rate budget is in charge while the estimate is
under the bound, and the error bound takes over (the frame-rate controller is
not called) while it is over; ``stats["err_in_charge"]`` says which (1: the
error bound, 0: the frame rate).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from slodpy import _validate as V

__all__ = ["ErrorBudgetController", "linearisation_residual", "calibrate"]


def _pointwise(engine):
    from slodpy.nbody import NBodyGravity

    for f in engine.forces:
        if isinstance(f, NBodyGravity):
            raise ValueError("the linearisation residual needs forces that can be evaluated at "
                             "a point; NBodyGravity depends on every body")


def linearisation_residual(sim, *, n_sample=512, seed=0):
    """Mean force residual of SLOD members against the force at their own position.

    Parameters
    ----------
    sim : Simulation
        Under SLOD, with point-evaluable forces.
    n_sample : int, default 512
        Members sampled (of clusters with more than one member), >= 1.
    seed : int
        Seeds the sample (with the step count, so each step draws afresh and
        a run repeats exactly).

    Returns
    -------
    dict
        ``residual`` (m/s^2, mean over the sample; 0 when every cluster is a
        singleton), ``clustered_fraction`` (of particles in clusters with more
        than one member), ``n_sampled``.
    """
    if sim.slod is None:
        raise ValueError("linearisation_residual needs a simulation under SLOD")
    n_sample = V.integer(n_sample, "n_sample", minimum=1)
    _pointwise(sim.engine)
    idx = sim.clusters
    p = sim.particles
    if p.n == 0 or idx.n_clusters == 0:
        return {"residual": 0.0, "clustered_fraction": 0.0, "n_sampled": 0}
    labels = idx.labels
    sizes = idx.sizes
    rows = np.flatnonzero(sizes[labels] > 1)
    frac = rows.size / p.n
    if rows.size == 0:
        return {"residual": 0.0, "clustered_fraction": 0.0, "n_sampled": 0}
    rng = np.random.default_rng([int(seed), int(sim.step_count)])
    pick = np.sort(rng.choice(rows, size=min(n_sample, rows.size), replace=False))
    k = labels[pick]
    com_x, com_v = idx.com_pos[k], idx.com_vel[k]
    x, v, m = p.pos[pick], p.vel[pick], p.mass[pick]
    eng = sim.engine
    a_true = eng.general_acceleration(x, v, m, sim.t)
    if a_true is None:  # no general force: only the exact drag, no residual
        return {"residual": 0.0, "clustered_fraction": frac, "n_sampled": int(pick.size)}
    a_given = eng.general_acceleration(com_x, com_v, m, sim.t)
    motion = getattr(sim.slod, "background", sim.slod).motion
    if motion == "affine":
        jx, jv, _ = eng.jacobian(com_x, com_v, m, sim.t)
        a_given = a_given + np.einsum("nij,nj->ni", jx, x - com_x)
        if jv is not None:
            a_given = a_given + np.einsum("nij,nj->ni", jv, v - com_v)
    res = np.linalg.norm(a_true - a_given, axis=1)
    return {"residual": float(res.mean()), "clustered_fraction": frac,
            "n_sampled": int(pick.size)}


def calibrate(residuals, errors):
    """Fit ``error = gain * residual ** exponent`` in log space (least squares).

    Parameters
    ----------
    residuals : array_like, shape (m,)
        Time-mean residuals (m/s^2) of calibration runs, > 0.
    errors : array_like, shape (m,)
        The measured metric of the same runs against full detail, > 0.

    Returns
    -------
    dict
        ``gain`` (metric units at a residual of 1 m/s^2), ``exponent`` (1 with
        a single run) and ``spread`` (the largest factor by which a run's
        measured error departs from the fit, either way).
    """
    r = np.asarray(residuals, dtype=np.float64)
    e = np.asarray(errors, dtype=np.float64)
    if r.ndim != 1 or r.shape != e.shape or r.size == 0:
        raise ValueError(f"residuals and errors must be 1-D of the same non-zero length, got "
                         f"{r.shape} and {e.shape}")
    V.check_finite(r, "residuals")
    V.check_finite(e, "errors")
    if r.min() <= 0 or e.min() <= 0:
        raise ValueError("residuals and errors must be > 0 to calibrate in log space")
    lr, le = np.log(r), np.log(e)
    if r.size > 1 and np.ptp(lr) > 0:
        exponent, log_gain = np.polyfit(lr, le, 1)
    else:
        exponent, log_gain = 1.0, float(np.mean(le - lr))
    fit = log_gain + exponent * lr
    return {"gain": float(np.exp(log_gain)), "exponent": float(exponent),
            "spread": float(np.exp(np.abs(le - fit).max()))}


class ErrorBudgetController:
    """A step hook holding an error estimate under ``max_error`` at the lowest cost.

    Parameters
    ----------
    max_error : float
        Bound on the estimate, in the units of ``metric``, > 0.
    metric : str, default "residual"
        Name of what is bounded: ``"residual"`` (m/s^2, the raw estimate,
        ``calibration`` must be None or 1) or the name of a calibrated metric
        (``"density_l1"``, ``"pos_rms"``...), which needs ``calibration``.
    calibration : float or dict, optional
        The map from residual (m/s^2) to the metric: a gain (``gain *
        residual``) or the dict :func:`calibrate` returns (``gain * residual **
        exponent``).
    safety : float, optional
        The estimate is held under ``max_error / safety``, >= 1: the
        calibration's ``spread`` when ``calibration`` is the dict of
        :func:`calibrate` (its runs' measured errors were within that factor
        of the fit), else 1.
    window : int, default 10
        Steps between decisions; the estimate is the mean over them.
    sample_every : int, default 2
        Steps between residual samples, >= 1.
    n_sample : int, default 256
        Members per sample.
    factor : float, default 2 ** (1 / 3)
        Breadth factor of one level; the size moves by ``factor ** d``.
    margin : float, default 0.3
        Coarsen only while the estimate is below ``(1 - margin) * max_error``.
    bounds : dict, optional
        ``{"max_cluster_size": (lo, hi), "max_breadth": (lo, hi)}`` of the
        background; defaults ``(1, 4096)`` and ``(B0 / 8, 8 B0)``.
    memory : int, default 200
        Steps a level measured over the bound is not coarsened into again.
    frame_rate : FrameRateController, optional
        Run together: it steers while the estimate is under the bound.
    seed : int
        Seeds the samples.

    Attributes
    ----------
    history : list of dict
        One entry per change: step, direction, estimate, who was in charge,
        the new (size, breadth).
    estimates : list of (step, estimate)
        Every decision's estimate.
    """

    def __init__(self, max_error, metric="residual", calibration=None, *, window=10,
                 sample_every=2, n_sample=256, factor=2.0 ** (1.0 / 3.0), margin=0.3,
                 bounds=None, memory=200, frame_rate=None, seed=0, safety=None):
        self.max_error = V.positive(max_error, "max_error")
        if not isinstance(metric, str):
            raise TypeError(f"metric must be a string, got {type(metric).__name__}")
        if metric != "residual" and calibration is None:
            raise ValueError(f"metric {metric!r} needs a calibration (metric units per m/s^2 of "
                             "residual, from slodpy.slod.error_budget.calibrate)")
        self.metric = metric
        if isinstance(calibration, dict):
            if "gain" not in calibration:
                raise ValueError("calibration dict needs a 'gain' (see calibrate)")
            self.calibration = V.positive(calibration["gain"], "calibration['gain']")
            self.exponent = V.positive(calibration.get("exponent", 1.0),
                                       "calibration['exponent']")
        else:
            self.calibration = 1.0 if calibration is None else V.positive(calibration,
                                                                          "calibration")
            self.exponent = 1.0
        if safety is None:
            safety = calibration.get("spread", 1.0) if isinstance(calibration, dict) else 1.0
        self.safety = V.real(safety, "safety")
        if not self.safety >= 1.0:
            raise ValueError(f"safety must be >= 1, got {self.safety!r}")
        self._bound = self.max_error / self.safety
        self.window = V.integer(window, "window", minimum=1)
        self.sample_every = V.integer(sample_every, "sample_every", minimum=1)
        self.n_sample = V.integer(n_sample, "n_sample", minimum=1)
        self.factor = V.real(factor, "factor")
        if not self.factor > 1.0:
            raise ValueError(f"factor must be > 1, got {self.factor!r}")
        self.margin = V.in_range(margin, "margin", 0.0, 1.0, hi_open=True)
        self.memory = V.integer(memory, "memory", minimum=0)
        if frame_rate is not None and not callable(frame_rate):
            raise TypeError("frame_rate must be a FrameRateController (a step hook)")
        self.frame_rate = frame_rate
        self.seed = int(seed)
        from slodpy.slod.controller import _check_bounds

        self._bounds = _check_bounds(bounds, "bounds")
        self._samples: list[float] = []
        self._since = 0
        self._over: dict[tuple[int, float], int] = {}  # setting -> step it was over the bound
        self.in_charge = "frame rate" if frame_rate is not None else "error"
        self.history: list[dict] = []
        self.estimates: list[tuple[int, float]] = []
        self._limits = None

    def _params(self, sim):
        s = sim.slod
        return s.background if hasattr(s, "params_table") else s

    def _set(self, sim, p):
        s = sim.slod
        if hasattr(s, "params_table"):
            from slodpy.slod.regions import BACKGROUND

            s.set_params(BACKGROUND, p)
            sim.slod = s
        else:
            sim.slod = p

    def __call__(self, sim, stats) -> None:
        """Sample the residual, decide every ``window`` steps, add ``err_*`` to ``stats``."""
        if sim.slod is None:
            raise ValueError("ErrorBudgetController needs a simulation under SLOD")
        step = int(stats.get("step", sim.step_count))
        p = self._params(sim)
        if self._limits is None:
            k_lo, k_hi = self._bounds.get("max_cluster_size", (1, 4096))
            b0 = p.max_breadth
            b_lo, b_hi = self._bounds.get("max_breadth", (b0 / 8.0, 8.0 * b0))
            self._limits = (k_lo, k_hi, b_lo, b_hi)
        self._since += 1
        if self._since % self.sample_every == 0:
            r = linearisation_residual(sim, n_sample=self.n_sample, seed=self.seed)
            self._samples.append(self.calibration * r["residual"] ** self.exponent)
        estimate = float(np.mean(self._samples)) if self._samples else math.nan
        over = bool(self._samples) and estimate > self._bound
        if self.frame_rate is not None:
            self.in_charge = "error" if over else "frame rate"
            if not over:
                self.frame_rate(sim, stats)
        if self._since >= self.window and self._samples:
            self.estimates.append((step, estimate))
            self._decide(sim, step, estimate, p)
            self._samples = []
            self._since = 0
        stats["err_estimate"] = estimate
        stats["err_max"] = self.max_error
        stats["err_in_charge"] = int(self.in_charge == "error")

    def _level(self, p, direction, d):
        k_lo, k_hi, b_lo, b_hi = self._limits
        f = self.factor ** direction
        b = min(max(p.max_breadth * f, b_lo), b_hi)
        k = int(min(max(round(p.max_cluster_size * f ** d), k_lo), k_hi))
        if direction > 0:
            k = max(k, min(p.max_cluster_size + 1, k_hi))
        return k, b

    def _decide(self, sim, step, estimate, p):
        d = sim.particles.d
        key = (p.max_cluster_size, p.max_breadth)
        if estimate > self._bound:
            self._over[key] = step
            k, b = self._level(p, -1, d)
            direction = -1
        elif self.frame_rate is None and estimate < (1.0 - self.margin) * self._bound:
            k, b = self._level(p, +1, d)
            seen = self._over.get((k, b))
            if seen is not None and step - seen <= self.memory:
                return
            direction = +1
        else:
            return
        if (k, b) == key:
            return
        self._set(sim, dataclasses.replace(p, max_cluster_size=k, max_breadth=b))
        self.history.append({"step": step, "direction": direction, "estimate": estimate,
                             "in_charge": self.in_charge, "settings": (k, b)})

    def __repr__(self):
        return (f"ErrorBudgetController(max_error={self.max_error!r}, metric={self.metric!r}, "
                f"calibration={self.calibration!r})")
