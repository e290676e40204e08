"""The medium level's posture table and the damped posture index.

Perbet & Cani (I3D 2001) animate the medium level with *postures*: poses of
the blade precomputed from a physical model, indexed by a posture index that
follows the wind. Here the table is built once from the near level's own
blade (:mod:`slodpy.prairie.blade`), for a blade of unit height:

* the **range of motion**: the blade's steady pose under a steady wind of
  speed ``u``, for ``u`` from 0 to ``max_wind``: tip lean ``lean(u)`` (the
  horizontal distance of the tip from the root, in blade heights), tip
  height ``tip_up(u)`` and guide height ``guide_up(u)``. A pose is a function
  of the lean alone (the length constraint fixes the rest), so the
  **posture index** of a strip is its lean vector ``q`` (2,): direction and
  amount of bending;
* the **step response** at every ``u``: the physical blade starting from rest
  under a wind that starts at once overshoots and settles; its overshoot and
  peak time give the damping ratio ``zeta(u)`` and natural angular frequency
  ``omega(u)`` of a second-order response.

The index then follows the local wind ``w`` through that damped response::

    q'' = omega^2 (q_eq(w) - q) - 2 zeta omega q',   q_eq(w) = lean(|w|) w / |w|

with ``omega`` and ``zeta`` at the local wind speed, so when a constant wind
starts the index overshoots and settles as the physical blade does.
"""

from __future__ import annotations

import math
import os

import numpy as np

from slodpy import _validate as V
from slodpy.prairie.blade import BladeParams, rest_pose
from slodpy.prairie.blade import step as blade_step

__all__ = ["PostureTable", "step_response_metrics"]

TABLE_FORMAT = 1


def step_response_metrics(t, x, band=0.05):
    """Overshoot and settling time of a step response ``x(t)`` from 0.

    Parameters
    ----------
    t, x : array_like, shape (m,)
        Times (s) and the response; the final value is the mean of the last
        tenth of the record.
    band : float, default 0.05
        Settling band, relative to the final value.

    Returns
    -------
    dict
        ``final``, ``overshoot`` (peak over final minus 1, >= 0), ``peak_time`` (s),
        ``settling_time`` (s: the last time ``|x - final| > band |final|``).
    """
    t = np.asarray(t, dtype=np.float64)
    x = np.asarray(x, dtype=np.float64)
    if t.shape != x.shape or t.ndim != 1 or t.size < 10:
        raise ValueError("t and x must be 1-D of the same length >= 10")
    final = float(np.mean(x[-max(t.size // 10, 1):]))
    if final == 0.0:
        raise ValueError("the response has no final value (x ends at 0)")
    sign = math.copysign(1.0, final)
    k = int(np.argmax(sign * x))
    outside = np.flatnonzero(np.abs(x - final) > band * abs(final))
    settle = float(t[outside[-1] + 1]) if outside.size and outside[-1] + 1 < t.size else \
        (float(t[0]) if not outside.size else float(t[-1]))
    return {"final": final, "overshoot": max(float(sign * x[k] / abs(final)) - 1.0, 0.0),
            "peak_time": float(t[k]), "settling_time": settle}


class PostureTable:
    """The blade's range of motion and step response, precomputed; a damped posture index.

    Build with :meth:`build` (from the physical blade), save with
    :meth:`save`, load with :meth:`load` (HDF5).

    Parameters
    ----------
    wind : ndarray, shape (k,)
        Steady wind speeds (m/s), increasing from 0.
    lean, tip_up, guide_up : ndarray, shape (k,)
        Steady pose at each speed, in blade heights: the tip's horizontal
        lean (increasing), the tip's and the guide's heights above the root.
    zeta, omega : ndarray, shape (k,)
        Damping ratio and natural angular frequency (rad/s) of the step
        response at each speed.
    meta : dict, optional
        How the table was built (blade parameters, stiffness).
    """

    def __init__(self, wind, lean, tip_up, guide_up, zeta, omega, meta=None):
        arrs = [np.array(a, dtype=np.float64) for a in (wind, lean, tip_up, guide_up, zeta,
                                                        omega)]
        k = arrs[0].shape[0]
        for name, a in zip(("wind", "lean", "tip_up", "guide_up", "zeta", "omega"), arrs,
                           strict=True):
            if a.shape != (k,):
                raise ValueError(f"{name} must have shape ({k},), got {a.shape}")
            V.check_finite(a, name)
        if k < 2 or np.any(np.diff(arrs[0]) <= 0) or arrs[0][0] != 0.0:
            raise ValueError("wind must start at 0 and increase strictly, with >= 2 rows")
        if np.any(np.diff(arrs[1]) <= 0):
            raise ValueError("lean must increase strictly with the wind")
        if np.any(arrs[5] <= 0) or np.any(arrs[4] < 0) or np.any(arrs[4] >= 1):
            raise ValueError("omega must be > 0 and zeta in [0, 1)")
        self.wind, self.lean, self.tip_up, self.guide_up, self.zeta, self.omega = arrs
        self.meta = dict(meta or {})

    # -- building ---------------------------------------------------------------
    @classmethod
    def build(cls, params=None, stiffness=60.0, *, max_wind=30.0, rows=61,
              duration=12.0, dt=1 / 240) -> PostureTable:
        """Build the table from the physical blade (unit height, given stiffness).

        Every row simulates one blade from rest under a wind of speed ``u``
        that starts at ``t = 0``, for ``duration`` s: the mean of the last
        tenth is the steady pose, the overshoot and peak time give ``zeta``
        and ``omega`` (``zeta = -ln(OS) / sqrt(pi^2 + ln(OS)^2)``,
        ``omega = pi / (t_peak sqrt(1 - zeta^2))``).

        Parameters
        ----------
        params : BladeParams, optional
            The blade's constants (the defaults when omitted).
        stiffness : float
            Stiffness of the reference blade, 1/s^2 (> 0).
        max_wind : float, default 30
            Largest wind speed of the table, m/s (> 0).
        rows : int, default 61
            Wind speeds, uniformly spaced from 0 (>= 3).
        duration, dt : float
            Length of each step response and the step (s).
        """
        params = BladeParams() if params is None else params
        stiffness = V.positive(stiffness, "stiffness")
        max_wind = V.positive(max_wind, "max_wind")
        rows = V.integer(rows, "rows", minimum=3)
        duration = V.positive(duration, "duration")
        dt = V.positive(dt, "dt")
        n_steps = max(int(round(duration / dt)), 20)
        wind = np.linspace(0.0, max_wind, rows)
        v0 = np.zeros((rows, 3))
        h = np.ones(rows)
        s = np.full(rows, stiffness)
        v1, v2 = rest_pose(v0, h)
        vel = np.zeros((rows, 3))
        w = np.zeros((rows, 3))
        w[:, 0] = wind
        sub = BladeParams(params.damping, params.gravity, params.coupling, 1)
        lean_t = np.empty((n_steps, rows))
        tip_t = np.empty((n_steps, rows))
        guide_t = np.empty((n_steps, rows))
        for i in range(n_steps):          # time steps; each one vectorised over the rows
            blade_step(v0, h, s, v1, v2, vel, w, dt, sub, workers=1)
            lean_t[i] = v2[:, 0]
            tip_t[i] = v2[:, 2]
            guide_t[i] = v1[:, 2]
        tail = slice(n_steps - max(n_steps // 10, 1), n_steps)
        lean = lean_t[tail].mean(axis=0)
        tip_up = tip_t[tail].mean(axis=0)
        guide_up = guide_t[tail].mean(axis=0)
        times = dt * np.arange(1, n_steps + 1)
        zeta = np.empty(rows)
        omega = np.empty(rows)
        for k in range(1, rows):          # one identification per table row
            m = step_response_metrics(times, lean_t[:, k])
            os_ = max(m["overshoot"], 1e-6)
            lo = math.log(os_)
            zeta[k] = min(-lo / math.sqrt(math.pi ** 2 + lo * lo), 0.99)
            omega[k] = math.pi / (m["peak_time"] * math.sqrt(1.0 - zeta[k] ** 2))
        zeta[0], omega[0] = zeta[1], omega[1]
        lean[0] = 0.0
        meta = {"params": params.to_dict(), "stiffness": stiffness, "duration": duration,
                "dt": dt}
        return cls(wind, lean, tip_up, guide_up, zeta, omega, meta)

    # -- storage ----------------------------------------------------------------
    def save(self, path) -> str:
        """Write the table to an HDF5 file (group ``/posture``); return the path."""
        import json

        import h5py

        path = os.fspath(path)
        with h5py.File(path, "w") as f:
            g = f.create_group("posture")
            g.attrs["format"] = TABLE_FORMAT
            g.attrs["meta"] = json.dumps(self.meta, sort_keys=True)
            for name in ("wind", "lean", "tip_up", "guide_up", "zeta", "omega"):
                g.create_dataset(name, data=getattr(self, name))
        return path

    @classmethod
    def load(cls, path) -> PostureTable:
        """Read a table written by :meth:`save`."""
        import json

        import h5py

        path = os.fspath(path)
        with h5py.File(path, "r") as f:
            if "posture" not in f:
                raise ValueError(f"{path!r} holds no posture table (no /posture group)")
            g = f["posture"]
            data = {k: g[k][()] for k in ("wind", "lean", "tip_up", "guide_up", "zeta", "omega")}
            meta = json.loads(g.attrs.get("meta", "{}"))
        return cls(meta=meta, **data)

    # -- lookups ----------------------------------------------------------------
    def equilibrium(self, wind_xy) -> np.ndarray:
        """The steady posture index ``q_eq`` (n, 2) under horizontal winds (n, 2), m/s."""
        w = np.asarray(wind_xy, dtype=np.float64)
        speed = np.hypot(w[:, 0], w[:, 1])
        lean = np.interp(speed, self.wind, self.lean)
        with np.errstate(divide="ignore", invalid="ignore"):
            scale = np.where(speed > 0, lean / np.where(speed > 0, speed, 1.0), 0.0)
        return w[:, :2] * scale[:, None]

    def respond(self, q, qdot, wind_xy, dt, substeps=2) -> None:
        """Advance posture indices ``q`` (n, 2) and rates ``qdot`` (n, 2, 1/s) by ``dt`` s.

        In place: semi-implicit Euler of the damped response toward
        :meth:`equilibrium` under ``wind_xy`` (n, 2) m/s held over the step.
        """
        w = np.asarray(wind_xy, dtype=np.float64)
        target = self.equilibrium(w)
        speed = np.hypot(w[:, 0], w[:, 1])
        om = np.interp(speed, self.wind, self.omega)[:, None]
        ze = np.interp(speed, self.wind, self.zeta)[:, None]
        h = dt / substeps
        k = om * om
        c = 2.0 * ze * om
        for _ in range(substeps):         # a few substeps, each vectorised over strips
            qdot += h * (k * (target - q) - c * qdot)
            q += h * qdot

    def pose(self, q) -> tuple[np.ndarray, np.ndarray]:
        """Guide and tip offsets (n, 3), in blade heights, of the posture indices ``q`` (n, 2).

        The lean beyond the table's range is clamped to its last row.
        """
        q = np.asarray(q, dtype=np.float64)
        lean = np.hypot(q[:, 0], q[:, 1])
        top = self.lean[-1]
        with np.errstate(divide="ignore", invalid="ignore"):
            scale = np.where(lean > top, top / np.where(lean > 0, lean, 1.0), 1.0)
        lean_c = np.minimum(lean, top)
        guide = np.zeros((q.shape[0], 3))
        tip = np.empty((q.shape[0], 3))
        guide[:, 2] = np.interp(lean_c, self.lean, self.guide_up)
        tip[:, 0] = q[:, 0] * scale
        tip[:, 1] = q[:, 1] * scale
        tip[:, 2] = np.interp(lean_c, self.lean, self.tip_up)
        return guide, tip

    def __repr__(self):
        return (f"PostureTable({self.wind.size} rows, wind 0..{self.wind[-1]:g} m/s, "
                f"lean 0..{self.lean[-1]:.3f})")
