"""Are re-entry samples what a viewer could expect? Comparison with an ensemble of full runs.

What a viewer expects ``A`` seconds after seeing a ride is the spread of full
simulations started from the observed state with the observation's error
(an *ensemble*). A re-entry sample is plausible when it cannot be told from
that ensemble: the Wasserstein-1 distance between samples and ensemble is no
larger than the distance between two random halves of the ensemble plus
twice its standard deviation over random splits (its sampling error), for the
angle and the rate alike.

The Lyapunov horizon says when a single state stops being predictable; the
ensemble needs longer to forget the observation altogether (to mix over the
attractor). :func:`mixing_time` measures that time, and the re-entry model
samples only beyond ``max(horizon, mixing time)``.
"""

from __future__ import annotations

import numpy as np
from scipy import stats

from slodpy import _validate as V
from slodpy.culling.distribution import StateDistribution
from slodpy.culling.tiltawhirl import Schedule, TiltAWhirl, TiltParams

__all__ = ["compare", "mixing_time"]


def compare(ensemble, samples, rng, *, splits: int = 50, k_sigma: float = 2.0) -> dict:
    """Wasserstein and KS comparison of ``samples`` with ``ensemble`` (1-D arrays).

    Returns
    -------
    dict
        ``w_sample_vs_ensemble`` (mean over splits of W between half the
        samples and half the ensemble), ``w_halves_mean``, ``w_halves_std``
        (W between the ensemble's two halves), ``ks_p`` (two-sample KS
        p-value) and ``plausible`` (W no larger than halves + ``k_sigma`` std).
    """
    a = np.asarray(ensemble, dtype=np.float64)
    b = np.asarray(samples, dtype=np.float64)
    n, m = a.size, b.size
    halves, cross = [], []
    for _ in range(int(splits)):
        p, q = rng.permutation(n), rng.permutation(m)
        halves.append(stats.wasserstein_distance(a[p[: n // 2]], a[p[n // 2:]]))
        cross.append(stats.wasserstein_distance(b[q[: m // 2]], a[p[n // 2:]]))
    w, hm, hs = float(np.mean(cross)), float(np.mean(halves)), float(np.std(halves))
    return {"w_sample_vs_ensemble": w, "w_halves_mean": hm, "w_halves_std": hs,
            "ks_p": float(stats.ks_2samp(a, b).pvalue),
            "plausible": bool(w <= hm + k_sigma * hs)}


def mixing_time(dist: StateDistribution, params: TiltParams | None = None, *,
                absences=(20.0, 30.0, 45.0, 60.0, 90.0, 120.0), n: int = 400,
                delta_obs: float = 0.05, n_starts: int = 3, h: float = 1 / 30,
                seed: int = 0) -> dict:
    """Shortest absence after which re-entry samples are plausible from every tried start.

    Parameters
    ----------
    dist : StateDistribution
    params : TiltParams, optional
    absences : sequence of float
        Increasing absences tried, s.
    n : int
        Ensemble and sample size.
    delta_obs : float
        Standard deviation of the observation error (rad and rad/s).
    n_starts : int
        Observed states tried (run states drawn from ``dist``).

    Returns
    -------
    dict
        ``mixing_time`` (s; the last absence tried if none passed, with
        ``converged`` False) and per-absence ``rows``.
    """
    params = params if params is not None else TiltParams()
    p1 = TiltParams(**{**params.__dict__, "n_cars": 1})
    n = V.integer(n, "n", minimum=10)
    delta_obs = V.positive(delta_obs, "delta_obs")
    ab = np.asarray(absences, dtype=np.float64)
    if ab.ndim != 1 or ab.size == 0 or np.any(np.diff(ab) <= 0) or ab[0] <= 0:
        raise ValueError("absences must be a non-empty increasing sequence of times > 0")
    rng = np.random.default_rng(seed)
    ok = np.ones(ab.size, dtype=bool)
    rows = []
    for _ in range(int(n_starts)):
        t0 = float(rng.uniform(0, 100))
        x0 = 3.0 * np.array([[p1.omega * t0]])
        phi0, dphi0 = dist.sample(x0, rng)
        ens = TiltAWhirl(n, p1, Schedule.run_only(), t0=t0,
                         phi=phi0 + delta_obs * rng.standard_normal((n, 1)),
                         dphi=dphi0 + delta_obs * rng.standard_normal((n, 1)))
        done = 0.0
        for i, a in enumerate(ab):
            ens.advance(int(round((a - done) / h)), h, threads=1)
            done = a
            x = 3.0 * (ens.theta()[:1, None])
            sp, sv = dist.sample(np.repeat(x, n, axis=0), rng)
            # 3 sigma: 36 tests in all, so 2 sigma would reject a mixed ensemble by chance
            c_phi = compare(np.angle(np.exp(1j * ens.phi[:, 0])), sp[:, 0], rng, splits=20,
                            k_sigma=3.0)
            c_v = compare(ens.dphi[:, 0], sv[:, 0], rng, splits=20, k_sigma=3.0)
            ok[i] &= c_phi["plausible"] and c_v["plausible"]
            rows.append({"absence_s": float(a), "phi": c_phi, "dphi": c_v})
    # the first absence from which every later one passes too
    passed = np.flatnonzero(np.logical_and.accumulate(ok[::-1])[::-1])
    if passed.size:
        return {"mixing_time": float(ab[passed[0]]), "converged": True, "rows": rows}
    return {"mixing_time": float(ab[-1]), "converged": False, "rows": rows}
