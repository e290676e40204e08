"""``slod="auto"``: SLOD only where it pays, decided from costs measured as the run goes.

:class:`AutoSLOD` is a step hook that switches a simulation between full
detail and SLOD, and within SLOD declines the regions where clustering does
not pay. It never uses a machine constant: every cost is measured on this
run, on this machine, and re-measured as the run goes.

The cost model (per region ``r`` with ``n_r`` particles and ``c_r`` clusters)
    * full detail: ``f * n_r``, with ``f`` the median seconds per particle of a
      full-detail step (measured over ``probe`` full-detail steps);
    * SLOD: ``a * c_r + b * n_r``, with ``a`` the engine's seconds per body
      (``f``: at full detail the engine steps the particles as bodies) and
      ``b`` SLOD's bookkeeping seconds per particle (CoM reduce, scatter,
      member collisions, maintenance), the rest of a SLOD step:
      ``b = (T - a C) / N`` from the median SLOD step time ``T`` over ``probe``
      steps with ``C`` clusters and ``N`` particles. Only the step's own time
      is read (``stats["wall_time"]``), so the decisions are deterministic
      under :class:`slodpy.simulation.CostModelClock`; the sum over the
      regions is the measured SLOD step.

    A region *pays* when ``a c_r + b n_r <= margin * f n_r``. A region that does
    not pay is run at full detail within SLOD (its ``max_cluster_size`` set to
    1, costing ``(a + b) n_r``); if the predicted SLOD step with those regions
    declined is still above ``margin`` times the full-detail step, the whole
    run goes to full detail (no SLOD bookkeeping at all).

Guarding the promise (never slower than full detail)
    Once SLOD is chosen, the median of the last ``probe`` steps is compared
    with the full-detail cost ``f`` scaled to today's particle count; if it is
    above it by more than ``1 / margin``, the run goes to full detail on the
    spot (reason ``"measured slower"``). Every ``recheck`` steps the decision is
    made afresh from a new probe of the mode not in use (so a scene that grows
    into SLOD's favour gets it); each decision that keeps full detail doubles
    the interval (up to ``max_recheck``), so a scene where SLOD never pays
    spends at most ``probe / recheck`` of its steps probing. A decision that
    switches from full detail to SLOD is confirmed ``confirm`` steps later by
    fresh probes of both modes: the full-detail cost it rests on was measured
    over a few steps, on a machine that may have been busy then, and the
    guard above compares against that same number, so an unlucky probe would
    otherwise stand until the recheck. At full detail
    the cost per particle ``f`` is re-read from the last ``probe`` steps at each
    recheck, so it is always today's. A cost per
    particle measured on a small scene is mostly the step's fixed overhead, so
    while SLOD is on and the particle count has grown or shrunk by more than
    ``regrow`` since the decision, the decision is made afresh at once (both
    probes again): a scene that starts small and grows (the streams) is not
    left under SLOD on the strength of its first few hundred particles.

Log
    :attr:`decisions` holds one entry per decision and region: step, region,
    choice (``"slod"`` or ``"full"``), the reason in words and the measured
    costs. Each step's ``stats`` get ``auto_slod`` (1 under SLOD, 0 at full
    detail) and ``auto_probe`` (1 during a probe).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from slodpy import _validate as V

__all__ = ["AutoSLOD", "default_settings"]


def default_settings(particles):
    """SLOD settings for a simulation that gave none: size 64, breadth 1/20 of its extent.

    Parameters
    ----------
    particles : ParticleSet

    Returns
    -------
    SLODParams
        ``max_cluster_size=64``, ``max_breadth`` 1/20 of the largest extent of the
        particles' 1-99 % box (1 m if there are fewer than two particles).
    """
    from slodpy.slod.params import SLODParams

    if particles.n >= 2:
        lo, hi = np.quantile(particles.pos, [0.01, 0.99], axis=0)
        size = float(np.max(hi - lo))
        breadth = size / 20.0 if size > 0 else 1.0
    else:
        breadth = 1.0
    return SLODParams(64, breadth)


class AutoSLOD:
    """A step hook running SLOD where the measured costs say it pays, full detail elsewhere.

    Parameters
    ----------
    settings : SLODParams or RegionSet, optional
        The SLOD settings to use where SLOD pays (the scene's). None:
        :func:`default_settings` of the particles when SLOD is first tried.
    probe : int, default 8
        Steps of each probe (the first one after a switch is left out of the
        medians, since the clusters settle in it).
    recheck : int, default 200
        Steps between fresh decisions.
    max_recheck : int, default 3200
        Largest interval after repeated full-detail decisions.
    margin : float, default 0.95
        SLOD must be predicted at most this fraction of full detail's cost.
    regrow : float, default 2
        While SLOD is on, a particle count this many times larger (or smaller)
        than at the last decision starts a fresh decision at once, > 1.
    confirm : int, optional
        Steps after a switch from full detail to SLOD before the decision is
        made afresh from new probes of both modes; at least ``probe + 1``, at
        most ``recheck`` (default ``4 * probe``, or ``recheck`` if that is
        less). After a confirmation the interval is ``recheck`` again.
    controller : callable, optional
        A step hook (a :class:`~slodpy.slod.FrameRateController`) called only
        on SLOD steps outside probes, so it never sees full-detail frames.

    Attributes
    ----------
    decisions : list of dict
        ``{"step", "region", "choice", "reason", "full_s_per_particle",
        "engine_s_per_body", "bookkeeping_s_per_particle", "particles",
        "clusters"}`` per decision and region.
    slod_on : bool
        Whether SLOD is in use now.

    Notes
    -----
    Register it first (``Simulation(slod="auto")`` does): it may switch
    ``sim.slod`` and a recorder registered after it logs the switch in that
    step's stats.
    """

    # class defaults: an AutoSLOD restored from a checkpoint of an older slodpy has
    # neither attribute, and re-decides at once (see slodpy.checkpoint)
    regrow = 2.0
    _n_decided = 0
    #: likewise: an AutoSLOD restored from before ``confirm`` rechecks as it did then
    confirm = None
    _slod_streak = 1

    def __init__(self, settings=None, *, probe=8, recheck=200, max_recheck=3200, margin=0.95,
                 regrow=2.0, confirm=None, controller=None):
        if settings is not None:
            from slodpy.slod.layer import _split_settings

            _split_settings(settings)  # type check
        self.settings = settings
        self.probe = V.integer(probe, "probe", minimum=2)
        self.recheck = V.integer(recheck, "recheck", minimum=self.probe + 1)
        self.max_recheck = V.integer(max_recheck, "max_recheck", minimum=self.recheck)
        self.margin = V.in_range(margin, "margin", 0.0, 1.0, lo_open=True)
        self.regrow = V.real(regrow, "regrow")
        if not self.regrow > 1.0:
            raise ValueError(f"regrow must be > 1, got {self.regrow!r}")
        self.confirm = V.integer(min(4 * self.probe, self.recheck) if confirm is None
                                 else confirm, "confirm", minimum=self.probe + 1)
        if self.confirm > self.recheck:
            raise ValueError(f"confirm must be at most recheck ({self.recheck}), "
                             f"got {self.confirm}")
        self._slod_streak = 0  # decisions for SLOD in a row (0: the next one is a switch)
        if controller is not None and not callable(controller):
            raise TypeError("controller must be a step hook, callable as hook(sim, stats)")
        self.controller = controller
        self.decisions: list[dict] = []
        self.slod_on = False
        self._phase = "probe_full"  # probe_full -> probe_slod -> run (-> probe_* on recheck)
        self._frames: list[float] = []
        self._split: list[tuple[float, float]] = []  # (engine s/body, bookkeeping s/particle)
        self._f = math.nan  # full-detail seconds per particle
        self._a = math.nan
        self._b = math.nan
        self._interval = self.recheck
        self._next_check = None
        self._declined: dict[str, int] = {}  # region -> its max_cluster_size before declining
        self._recent: list[float] = []
        self._n_decided = 0  # particles at the last decision

    # -- the hook ---------------------------------------------------------------------
    def __call__(self, sim, stats) -> None:
        """Measure this step, decide when a probe is complete, switch ``sim.slod``."""
        step = int(stats.get("step", sim.step_count))
        n = max(int(stats["n_particles"]), 1)
        wall = float(stats["wall_time"])
        probing = self._phase != "run"
        stats["auto_slod"] = int(self.slod_on)
        stats["auto_probe"] = int(probing)
        if self._next_check is None:
            self._next_check = step + self._interval
        if self._phase == "probe_full":
            self._frames.append(wall / n)
            if len(self._frames) > self.probe:
                self._f = float(np.median(self._frames[1:]))
                self._frames = []
                self._start_slod(sim)
            return
        if self._phase == "probe_slod":
            self._record_split(sim, stats, wall)
            if len(self._split) > self.probe:
                self._decide(sim, step)
            return
        # running
        if self.slod_on:
            if self.controller is not None:
                self.controller(sim, stats)
            self._recent.append(wall / n)
            if len(self._recent) > self.probe:
                self._recent.pop(0)
                measured = float(np.median(self._recent))
                if measured * self.margin > self._f:
                    self._go_full(sim, step, "measured slower",
                                  f"SLOD took {measured / self._f:.2f}x the full-detail cost "
                                  "per particle measured before")
                    return
            if not (self._n_decided / self.regrow <= n <= self._n_decided * self.regrow):
                self._next_check = step  # the costs were measured on another scene size
        else:
            # full detail: its cost per particle at today's size, for the next decision
            self._recent.append(wall / n)
            if len(self._recent) > self.probe:
                self._recent.pop(0)
        if step >= self._next_check:
            self._next_check = None
            if self.slod_on:
                self._phase = "probe_full"
                self._set(sim, None)
            else:
                if len(self._recent) >= self.probe:
                    self._f = float(np.median(self._recent))
                self._start_slod(sim)

    # -- phases -----------------------------------------------------------------------
    def _set(self, sim, settings):
        sim.slod = settings

    def _start_slod(self, sim):
        if self.settings is None:
            self.settings = default_settings(sim.particles)
        self._restore_declined()
        self._split = []
        self._phase = "probe_slod"
        self._set(sim, self.settings)
        self.slod_on = True

    def _record_split(self, sim, stats, wall):
        bodies = max(int(stats.get("n_entities", 1)), 1)
        n = max(int(stats["n_particles"]), 1)
        a = self._f  # the engine's cost per body, measured at full detail
        self._split.append((a, max(wall - a * bodies, 0.0) / n))

    def _counts(self, sim):
        """{region name: (particles, clusters)} under the current SLOD settings."""
        from slodpy.slod.regions import BACKGROUND, RegionSet

        p = sim.particles
        idx = sim.clusters
        if not isinstance(self.settings, RegionSet):
            return {BACKGROUND: (p.n, idx.n_clusters)}
        rs = self.settings
        n_ids = rs.n_ids
        part = np.bincount(rs.assign(p.pos), minlength=n_ids) if p.n else np.zeros(n_ids, int)
        com = idx.com_pos
        clus = np.bincount(rs.assign(com), minlength=n_ids) if len(com) else np.zeros(n_ids, int)
        out = {}
        for name in [BACKGROUND, *rs.names]:
            rid = 0 if name == BACKGROUND else rs.region_id(name)
            out[name] = (int(part[rid]), int(clus[rid]))
        return out

    def _decide(self, sim, step):
        from slodpy.slod.regions import RegionSet

        split = np.array(self._split[1:])
        self._a, self._b = (float(v) for v in np.median(split, axis=0))
        self._split = []
        a, b, f, m = self._a, self._b, self._f, self.margin
        counts = self._counts(sim)
        common = {"step": step, "full_s_per_particle": f, "engine_s_per_body": a,
                  "bookkeeping_s_per_particle": b}
        pays, predicted = {}, 0.0
        n_all = sum(nr for nr, _ in counts.values())
        for name, (nr, cr) in counts.items():
            slod_cost = a * cr + b * nr
            pays[name] = nr > 0 and slod_cost <= m * f * nr
            predicted += slod_cost if pays[name] else (a + b) * nr
        if not any(pays.values()) or predicted > m * f * n_all:
            why = ("no region pays" if not any(pays.values()) else
                   f"SLOD predicted at {predicted / (f * max(n_all, 1)):.2f}x full detail even "
                   "with the regions that do not pay at full detail")
            detail = (f"engine {a * 1e9:.0f} ns/body + bookkeeping {b * 1e9:.0f} ns/particle "
                      f"against full detail {f * 1e9:.0f} ns/particle: {why}")
            for name, (nr, cr) in counts.items():
                self.decisions.append({**common, "region": name, "choice": "full",
                                       "reason": detail, "particles": nr, "clusters": cr})
            self._go_full(sim, step, None, None)
            return
        declined = [name for name, ok in pays.items() if not ok and counts[name][0] > 0]
        costs = (f"(engine {a * 1e9:.0f} ns/body, bookkeeping {b * 1e9:.0f} ns/particle, "
                 f"full detail {f * 1e9:.0f} ns/particle)")
        for name, (nr, cr) in counts.items():
            ratio = (a * cr + b * nr) / (f * nr) if nr else math.nan
            if pays[name]:
                reason = (f"{nr} particles in {cr} clusters: predicted {ratio:.2f}x the "
                          f"full-detail cost {costs}")
            elif nr == 0:
                reason = "empty: nothing to decide"
            else:
                reason = (f"{nr} particles in {cr} clusters: predicted {ratio:.2f}x the "
                          f"full-detail cost {costs}, clustering does not pay here")
            self.decisions.append({**common, "region": name,
                                   "choice": "slod" if pays[name] or nr == 0 else "full",
                                   "reason": reason, "particles": nr, "clusters": cr})
        if declined and isinstance(self.settings, RegionSet):
            rs = self.settings
            for name in declined:
                p = rs.params_of(name)
                if p.max_cluster_size > 1:
                    self._declined[name] = p.max_cluster_size
                    rs.set_params(name, dataclasses.replace(p, max_cluster_size=1))
            self._set(sim, rs)
        self._interval = self.recheck
        # a switch to SLOD is confirmed soon by fresh probes (module docstring)
        early = self.confirm is not None and self._slod_streak == 0
        self._slod_streak += 1
        self._next_check = step + (self.confirm if early else self._interval)
        self._recent = []
        self._n_decided = max(sim.particles.n, 1)
        self._phase = "run"

    def _go_full(self, sim, step, reason, detail):
        if reason is not None:
            self.decisions.append({"step": step, "region": "all", "choice": "full",
                                   "reason": f"{reason}: {detail}",
                                   "full_s_per_particle": self._f,
                                   "engine_s_per_body": self._a,
                                   "bookkeeping_s_per_particle": self._b,
                                   "particles": sim.particles.n, "clusters": math.nan})
        self._restore_declined()
        self._set(sim, None)
        self.slod_on = False
        self._slod_streak = 0
        self._recent = []
        self._phase = "run"
        self._interval = min(2 * self._interval, self.max_recheck)
        self._next_check = step + self._interval

    def _restore_declined(self):
        if not self._declined:
            return
        rs = self.settings
        for name, k in self._declined.items():
            if name in rs:
                rs.set_params(name, dataclasses.replace(rs.params_of(name), max_cluster_size=k))
        self._declined = {}

    # -- reporting --------------------------------------------------------------------
    def summary(self) -> list[str]:
        """The latest decision per region, one line each, in words."""
        last = {}
        for d in self.decisions:
            last[d["region"]] = d
        return [f"{name}: {d['choice']} (step {d['step']}): {d['reason']}"
                for name, d in last.items()]

    def __repr__(self):
        return (f"AutoSLOD(probe={self.probe}, recheck={self.recheck}, margin={self.margin}, "
                f"regrow={self.regrow}, "
                f"slod_on={self.slod_on})")
