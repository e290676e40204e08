"""Figures of the culling system, drawn from logs and results files only.

Inputs: park logs (HDF5 written by ``slodpy run park --log`` or
``benchmarks/culling_cost.py``), the run-state distribution (HDF5 of
:class:`~slodpy.culling.distribution.StateDistribution`), and the results
JSON of ``benchmarks/culling_*.py``. Each function draws one figure, saves
it (PNG and PDF) when ``out`` is given and returns it; :func:`take` is the
hook of :func:`slodpy.figures.draw_all`.
"""

from __future__ import annotations

import json
import os

import numpy as np

from slodpy import figures as F

__all__ = ["park_cost_over_path", "park_cost_vs_in_view", "diverging_cars",
           "lyapunov_vs_speed", "distribution_heatmap", "reentry_vs_ensemble",
           "reentry_cost_vs_absence", "bumper_uncertainty", "take"]

#: One colour per culling mode (Okabe-Ito, as the rest of slodpy).
MODE_COLOURS = {"off": "#0072B2", "pause": "#7F7F7F", "catchup": "#D55E00",
                "statistical": "#009E73", "statistical+bg": "#CC79A7"}

_DIST_KIND = "slodpy.culling.distribution"
_JSON_KINDS = {"re-entry frame against absence": "reentry",
               "re-entry plausibility": "plausibility",
               "park cost against systems in view": "cost",
               "bumper cars": "bumper",
               "tilt-a-whirl RK4 kernel": "integrator"}    # consumed, no figure


def _json(x):
    if isinstance(x, dict):
        return x
    with open(os.fspath(x)) as f:
        return json.load(f)


def _park_logs(logs):
    from slodpy.log import Log, read_log

    if isinstance(logs, str | os.PathLike | Log):
        logs = [logs]
    out = {}
    for lg in logs:
        lg = lg if isinstance(lg, Log) else read_log(lg)
        mode = lg.params.get("mode", os.path.basename(lg.path))
        out[mode] = lg
    if not out:
        raise ValueError("no park logs given")
    return out


@F._styled
def park_cost_over_path(logs, *, smooth=15, out=None):
    """Simulation cost per frame along the camera path, one line per culling mode.

    Parameters
    ----------
    logs : sequence of path or Log
        Park logs (one per mode).
    smooth : int
        Frames in the trailing median of the wall time.
    """
    logs = _park_logs(logs)
    fig, axes = F._figure((6.4, 5.2), nrows=2, sharex=True)
    a0, a1 = axes[0, 0], axes[1, 0]
    for mode, lg in logs.items():
        t = lg.stats["t"]
        c = MODE_COLOURS.get(mode, "#000000")
        w = np.asarray(lg.stats["wall_time"], dtype=float)
        if w.size >= smooth:      # trailing median: robust to the machine's pre-emption spikes
            from numpy.lib.stride_tricks import sliding_window_view

            med = np.median(sliding_window_view(np.concatenate(
                [np.full(smooth - 1, w[0]), w]), smooth), axis=1)
        else:
            med = w
        a0.plot(t, 1e3 * med, color=c, label=mode)
        a1.plot(t, lg.stats["car_steps"], color=c, label=mode, lw=1)
    a0.set_ylabel(f"wall time per frame (ms,\nmedian of {smooth})")
    a1.set_ylabel("car-steps per frame")
    a1.set_xlabel("time along the camera path (s)")
    a1.set_yscale("symlog", linthresh=100)
    n = next(iter(logs.values())).params.get("n_rides", "?")
    a0.set_title(f"park of {n} rides: cost of the four culling modes")
    a0.legend(ncol=4, fontsize=8, loc="upper right")
    for a in (a0, a1):
        F._style_axes(a)
    return F._finish(fig, out)


@F._styled
def park_cost_vs_in_view(logs, cost=None, *, out=None):
    """Cost per frame against the systems in view.

    Left (with ``cost``): each arm's median wall time of
    ``benchmarks/culling_cost.py`` (still camera, park sizes) with the fit
    ``a + b n_in + c n_out`` drawn for each park size. Right: car-steps per
    frame of the park logs (the deterministic cost), one colour per mode.

    Parameters
    ----------
    logs : sequence of path or Log
        Park logs.
    cost : path or dict, optional
        ``culling_cost.json``.
    """
    logs = _park_logs(logs)
    fig, axes = F._figure((9.6, 3.8), ncols=2)
    a0, a1 = axes[0]
    if cost is not None:
        c = _json(cost)
        fit = c.get("fit_wall_arm_medians", c["fit_wall"])
        sizes = sorted({a["n_rides"] for a in c["arms"]})
        for k, n in enumerate(sizes):
            arms = [a for a in c["arms"] if a["n_rides"] == n]
            col = F.EXTRA_COLOURS[k % len(F.EXTRA_COLOURS)]
            x = np.array([a["n_in_view"] for a in arms], dtype=float)
            a0.plot(x, [1e6 * a["median_wall_s"] for a in arms], "o", color=col,
                    label=f"{n} rides")
            xx = np.linspace(0, x.max(), 20)
            a0.plot(xx, 1e6 * (fit["a_s"] + fit["b_s_per_in_view"] * xx
                               + fit["c_s_per_out_of_view"] * (n - xx)), "-", color=col, lw=1)
        a0.set_title(f"still camera: {1e9 * fit['c_s_per_out_of_view']:.1f} ns per ride out of "
                     f"view, {1e6 * fit['b_s_per_in_view']:.2f} us in view", fontsize=9)
        a0.legend(fontsize=8)
    else:
        a0.text(0.5, 0.5, "no culling_cost.json given", ha="center", va="center",
                transform=a0.transAxes)
    a0.set_xlabel("systems in view")
    a0.set_ylabel("median wall time per frame (us)")
    for mode, lg in logs.items():
        a1.scatter(lg.stats["n_in_view"], lg.stats["car_steps"], s=3, alpha=0.3,
                   color=MODE_COLOURS.get(mode, "#000000"), label=mode, rasterized=True)
    a1.set_yscale("log")
    a1.set_xlabel("systems in view")
    a1.set_ylabel("car-steps per frame")
    a1.set_title("along the camera path", fontsize=9)
    a1.legend(fontsize=8, markerscale=3)
    for a in (a0, a1):
        F._style_axes(a)
    return F._finish(fig, out)


@F._styled
def diverging_cars(lyap, *, out=None):
    """Two cars started 10 degrees and 10 deg/s apart, and their separation.

    Parameters
    ----------
    lyap : path or dict
        ``culling_lyapunov.json`` (``benchmarks/culling_plausibility.py``).
    """
    d = _json(lyap)
    dv = d["divergence"]
    t = np.asarray(dv["t"])
    fig, axes = F._figure((6.4, 5.2), nrows=2, sharex=True)
    a0, a1 = axes[0, 0], axes[1, 0]
    a0.plot(t, np.degrees(dv["phi_a"]), color="#0072B2", label="car A")
    a0.plot(t, np.degrees(dv["phi_b"]), color="#D55E00", label=(
        f"car B ({dv['dphi_deg']:g} deg, {dv['drate_deg']:g} deg/s apart)"))
    a0.set_ylabel("car angle (deg, unwrapped)")
    a0.legend(fontsize=8)
    a0.set_title("the run state is chaotic: nearby starts diverge")
    sep = np.maximum(np.asarray(dv["separation"]), 1e-6)
    a1.semilogy(t, sep, color="k", lw=1, label="separation (wrapped)")
    lam = d["lambda"]
    a1.semilogy(t, sep[0] * np.exp(lam * t), "--", color="#009E73",
                label=f"$e^{{\\lambda t}}$, $\\lambda$ = {lam:.3f} /s")
    a1.axvline(d["horizon_s"], color="#CC79A7", lw=1,
               label=f"horizon {d['horizon_s']:.1f} s")
    a1.set_ylim(1e-2, 5)
    a1.set_ylabel("|angle difference| (rad)")
    a1.set_xlabel("time (s)")
    a1.legend(fontsize=8, loc="lower right")
    for a in (a0, a1):
        F._style_axes(a)
    return F._finish(fig, out)


@F._styled
def lyapunov_vs_speed(lyap, *, out=None):
    """Largest Lyapunov exponent against the platform speed (chaos near 6.5 rpm)."""
    d = _json(lyap)
    sw = d["sweep"]
    fig, axes = F._figure()
    ax = axes[0, 0]
    ax.errorbar([r["rpm"] for r in sw], [r["lambda"] for r in sw],
                yerr=[2 * r["stderr"] for r in sw], fmt="o-", color="#0072B2", capsize=3)
    ax.axhline(0, color="k", lw=0.8)
    ax.set_xlabel("platform speed (rpm)")
    ax.set_ylabel("largest Lyapunov exponent (1/s)")
    ax.set_title("chaotic near 6.5 rpm, periodic at low and high speed")
    F._style_axes(ax)
    return F._finish(fig, out)


@F._styled
def distribution_heatmap(dist, *, hill_bin=None, out=None):
    """The run state's distribution P_i: over (hill phase, angle), at one hill phase, convergence.

    Parameters
    ----------
    dist : path or StateDistribution
    hill_bin : int, optional
        Hill-phase bin of the middle panel (default: a quarter of the way).
    """
    from slodpy.culling.distribution import StateDistribution

    d = dist if isinstance(dist, StateDistribution) else StateDistribution.load(dist)
    n_x, n_phi, n_v = d.shape
    k = n_x // 4 if hill_bin is None else int(hill_bin)
    fig, axes = F._figure((9.6, 3.4), ncols=3)
    a0, a1, a2 = axes[0]
    p_xphi = d.P.sum(axis=2)
    im = a0.imshow(p_xphi.T, origin="lower", aspect="auto", cmap="viridis",
                   extent=[0, 360, -180, 180])
    fig.colorbar(im, ax=a0, label="P")
    a0.set_xlabel("hill phase 3θ (deg)")
    a0.set_ylabel("car angle φ (deg)")
    a0.set_title("P over (hill phase, φ)")
    cond = d.P[k] / d.P[k].sum()
    im = a1.imshow(cond.T, origin="lower", aspect="auto", cmap="magma",
                   extent=[-180, 180, -d.v_max, d.v_max])
    fig.colorbar(im, ax=a1, label="P(φ, φ' | phase)")
    lo = np.degrees(d.x_edges[k])
    a1.set_xlabel("car angle φ (deg)")
    a1.set_ylabel("φ' (rad/s)")
    a1.set_title(f"at hill phase {lo:.0f}-{lo + 360 / n_x:.0f} deg")
    fr, l1 = d.convergence()
    dur = d.meta.get("duration", 1.0)
    a2.loglog(fr * dur, l1, "o-", color="#0072B2", label="measured")
    a2.loglog(fr * dur, l1[0] * np.sqrt(fr[0] / fr), "--", color="#7F7F7F",
              label="$\\propto 1/\\sqrt{T}$")
    from matplotlib.ticker import NullFormatter

    a2.xaxis.set_minor_formatter(NullFormatter())
    a2.set_xlabel("simulated time per car (s)")
    a2.set_ylabel("L1(first half, second half)")
    a2.set_title("convergence")
    a2.legend(fontsize=8)
    for a in (a0, a1, a2):
        F._style_axes(a)
        a.grid(False) if a is not a2 else None
    return F._finish(fig, out)


@F._styled
def reentry_vs_ensemble(plaus, *, absence=None, out=None):
    """Re-entry samples against an ensemble of full simulations, beyond the horizon.

    Parameters
    ----------
    plaus : path or dict
        ``culling_plausibility.json``.
    absence : float, optional
        Which absence to draw (default: the middle one).
    """
    d = _json(plaus)
    rows = d["beyond_horizon"]
    row = rows[len(rows) // 2] if absence is None else next(
        r for r in rows if r["absence_s"] == absence)
    fig, axes = F._figure((8.0, 3.4), ncols=2)
    for ax, name, unit in ((axes[0, 0], "phi", "car angle φ (rad)"),
                           (axes[0, 1], "dphi", "rate φ' (rad/s)")):
        r = row[name]
        e, s = np.asarray(r["ensemble"]), np.asarray(r["samples"])
        bins = np.linspace(min(e.min(), s.min()), max(e.max(), s.max()), 40)
        ax.hist(e, bins=bins, density=True, histtype="stepfilled", alpha=0.35,
                color="#0072B2", label="ensemble of full runs")
        ax.hist(s, bins=bins, density=True, histtype="step", lw=1.5, color="#009E73",
                label="re-entry samples")
        ax.set_xlabel(unit)
        ax.set_ylabel("density")
        ax.set_title(f"W = {r['w_sample_vs_ensemble']:.3f} (halves {r['w_halves_mean']:.3f}"
                     f" ± {r['w_halves_std']:.3f}), KS p = {r['ks_p']:.2f}", fontsize=8)
        F._style_axes(ax)
    axes[0, 0].legend(fontsize=8)
    mix = d.get("mixing_time_s")
    fig.suptitle(f"{row['absence_s']:.0f} s after the last observation (Lyapunov horizon "
                 f"{d['horizon_s']:.1f} s" + (f", mixing time {mix:.0f} s" if mix else "")
                 + f"), {row['n']} each", fontsize=10)
    return F._finish(fig, out)


@F._styled
def reentry_cost_vs_absence(reentry, *, out=None):
    """Worst re-entry frame over the median frame against the time out of view."""
    d = _json(reentry)
    fig, axes = F._figure((8.0, 3.4), ncols=2, sharey=False)
    modes = sorted({r["mode"] for r in d["results"]}, key=list(MODE_COLOURS).index)
    for ax, key, lab in ((axes[0, 0], "ratio_wall", "wall time"),
                         (axes[0, 1], "ratio_car_steps", "car-steps")):
        for m in modes:
            rr = sorted((r for r in d["results"] if r["mode"] == m), key=lambda r: r["absence_s"])
            ax.loglog([r["absence_s"] for r in rr], [r[key] for r in rr], "o-",
                      color=MODE_COLOURS.get(m, "#000000"), label=m)
        ax.axhline(1.5, color="k", ls="--", lw=1, label="1.5x target")
        ax.axvline(d["horizon"], color="#7F7F7F", lw=0.8)
        ax.set_xlabel("time out of view (s)")
        ax.set_ylabel(f"worst re-entry frame / median ({lab})")
        F._style_axes(ax)
    axes[0, 0].legend(fontsize=7)
    fig.suptitle(f"re-entry cost, park of {d['n_rides']} rides (grey: horizon "
                 f"{d['horizon']:.1f} s)", fontsize=10)
    return F._finish(fig, out)


@F._styled
def bumper_uncertainty(bumper, *, out=None):
    """How fast a bumper car's position becomes unknown from a known start."""
    d = _json(bumper)
    fig, axes = F._figure()
    ax = axes[0, 0]
    ax.plot(d["t"], d["spread_m"], color="#0072B2", label="RMS spread of the cars (64 runs)")
    ax.axhline(1.0, color="#7F7F7F", lw=0.8, label="car radius")
    ax.axvline(d["horizon_s"], color="#CC79A7", lw=1, label=f"horizon {d['horizon_s']:.1f} s")
    ax.set_xlabel("time since the last observation (s)")
    ax.set_ylabel("position spread (m)")
    ax.set_title("bumper cars: uncertainty from a known start")
    ax.legend(fontsize=8)
    F._style_axes(ax)
    return F._finish(fig, out)


def _kind(path):
    import h5py

    p = os.fspath(path)
    if p.lower().endswith(".json"):
        try:
            d = _json(p)
        except (OSError, ValueError):
            return None
        if isinstance(d, dict) and d.get("benchmark") in _JSON_KINDS:
            return _JSON_KINDS[d["benchmark"]]
        if isinstance(d, dict) and "divergence" in d and "sweep" in d:
            return "lyapunov"
        return None
    try:
        with h5py.File(p, "r") as f:
            if f.attrs.get("kind") == _DIST_KIND:
                return "distribution"
            if "stats" in f and f.attrs.get("scene") == "park":
                return "park"
    except OSError:
        return None
    return None


def take(paths, out_dir):
    """Draw the culling figures of ``paths``; return the other paths and the files written.

    The hook of :func:`slodpy.figures.draw_all`: park logs, distributions and
    culling results JSON are drawn here, everything else is handed back.
    """
    rest, found = [], {}
    for p in paths:
        k = _kind(p) if isinstance(p, str | os.PathLike) else None
        if k is None:
            rest.append(p)
        else:
            found.setdefault(k, []).append(p)
    written = []

    def emit(fig, name):
        written.extend(F.save(fig, os.path.join(os.fspath(out_dir), name)))
        fig.clf()

    if "park" in found:
        cost = found.get("cost", [None])[0]
        emit(park_cost_over_path(found["park"]), "park_cost_over_path")
        emit(park_cost_vs_in_view(found["park"], cost), "park_cost_vs_in_view")
    for p in found.get("lyapunov", []):
        emit(diverging_cars(p), "diverging_cars")
        emit(lyapunov_vs_speed(p), "lyapunov_vs_speed")
    for p in found.get("distribution", []):
        emit(distribution_heatmap(p), "distribution_" + os.path.splitext(os.path.basename(p))[0])
    for p in found.get("plausibility", []):
        emit(reentry_vs_ensemble(p), "reentry_vs_ensemble")
    for p in found.get("reentry", []):
        emit(reentry_cost_vs_absence(p), "reentry_cost_vs_absence")
    for p in found.get("bumper", []):
        emit(bumper_uncertainty(p), "bumper_uncertainty")
    return rest, written
