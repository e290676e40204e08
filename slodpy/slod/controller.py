"""Hold a target frame rate by coarsening or refining the SLOD parameters.

After each step the controller averages the frame time (``stats["wall_time"]``)
over the last ``window`` frames. Too slow: coarser settings (a larger maximum
cluster size, so larger clusters form and fewer bodies are stepped). Too fast:
finer settings. This is the scheme of O'Brien, Fisher & Lin (2001): the maximum
cluster size moves first, by 1 (``mode="step"``) or by a step proportional to
the distance from the goal (``mode="proportional"``); the maximum breadth moves
only when the size alone cannot reach the goal. ``mode="pi"`` is a step beyond
the paper: a proportional-integral law on ``log(max_cluster_size)``.

Beyond size and breadth (issue #11): once both are at their bounds (or the
size stopped helping) and the frame is still too slow, the secondary tests
(velocity ratio, relative angle) are relaxed level by level within bounds the
user sets (``relax``), then full-detail regions are coarsened down to a floor
the user sets (``detail_floor``; never by default), and last the members'
motion is made cheaper, affine to drift to rigid, down to a floor the user
sets (``motion_floor``; never by default). Refinement goes in the reverse
order. See :class:`FrameRateController` (Notes) and :data:`STAGES`.

Keeping it from oscillating
    * a dead band: nothing changes while the mean frame time is within
      ``hysteresis`` (relative) of the target;
    * a hold-off: after a change the window is emptied, and the next decision
      waits for ``holdoff`` transient frames plus a full window measured under
      the new settings;
    * no refinement that is predicted to overshoot: before refining, the frame
      time under the finer setting is predicted as ``mean * K_old / K_new``
      (``* (B_old / B_new)**d`` for the breadth), which over-estimates it since
      part of a step's cost does not scale with the body count; if the
      prediction is above the dead band, a smaller step is tried (outside the
      step law, a half and a quarter of the law's step, geometric, then one
      size), then none;
    * a memory: a refinement to a setting already measured too slow (scaled
      by the particle count) is not tried, and the next smaller step is; the
      memory follows the scene's own cost: when a setting is measured twice in
      a row (nothing changed between), every other setting's memory is scaled
      by how much that one's time per particle moved, so a setting too slow
      under a dearer scene is tried again once the scene is cheaper;
    * a back-off: a change that reverses the previous one doubles the number
      of windows the next decision waits for (up to ``max_backoff``), unless
      a window's mean is more than four dead bands over the target: a scene
      that grew dearer is answered at once (frames far over budget are what a
      viewer sees), while a limit cycle between two settings near the band
      is still damped.

Order of hooks
    The controller is a step hook (``sim.add_hook(controller)``). It writes its
    state into the step's ``stats`` dict (``ctrl_*`` and ``target_frame_time``);
    register it *before* a :class:`~slodpy.log.Recorder` so that the recorder
    logs the values in force for that step.

Determinism
    The controller never reads a clock: it sees only ``stats["wall_time"]``,
    so under :class:`slodpy.simulation.CostModelClock` it is deterministic.
"""

from __future__ import annotations

import collections
import dataclasses
import math
import numbers

import numpy as np

from slodpy import _validate as V

__all__ = ["FrameRateController", "response_metrics", "CONTROLLER_MODES", "STAGES",
           "MOTIONS", "DEFAULT_RELAX"]

CONTROLLER_MODES = ("step", "proportional", "pi")

#: The controller's stages in the order it coarsens (it refines in the reverse order);
#: ``stats["ctrl_stage"]`` is the index of the stage of the last change.
STAGES = ("size", "breadth", "tests", "detail", "motion")

#: Members' motion modes from the most accurate and costly to the cheapest (stage 5).
MOTIONS = ("affine", "drift", "rigid")

#: Loosest secondary tests the controller relaxes to by default (``relax=None``).
DEFAULT_RELAX = {"velocity_ratio": 0.1, "relative_angle": 90.0}

_BACKGROUND = "background"
#: Dead bands over the target beyond which a window is decided on whatever the back-off.
_FAR_OVER = 4.0


@dataclasses.dataclass
class _Knob:
    """Controller state of one region: current values and bounds."""

    k: int
    b: float
    k_lo: int
    k_hi: int
    b_lo: float
    b_hi: float
    u: float  # PI integrator state, log(max_cluster_size), continuous
    vr0: float = 1.0  # secondary tests when first seen (the finest the controller goes back to)
    ang0: float = 0.0
    detail: bool = False  # a full-detail region (size 1 when first seen), coarsened last
    m0: int = 0  # index in MOTIONS of its motion when first seen (the finest it goes back to)
    idle: bool = False  # its size does not bind: no cluster of the region holds more than k / 4
    k_new: int | None = None  # proposal of the current decision
    b_new: float | None = None
    u_new: float | None = None

    def clear(self):
        self.k_new = self.b_new = self.u_new = None


class FrameRateController:
    """A step hook that steers the SLOD parameters toward a target frame rate.

    Parameters
    ----------
    target_fps : float
        Frames (steps) per second of wall time to hold, > 0.
    window : int, default 10
        Frames averaged before each decision, >= 1.
    mode : {"step", "proportional", "pi"}
        ``"step"``: max cluster size +-1 per decision (the paper's first law).
        ``"proportional"``: multiply it by ``(mean / target) ** gain`` (at
        least +-1; the paper's second law). ``"pi"``: PI law on
        ``log(max_cluster_size)`` with gains ``kp``, ``ki``.
    bounds : dict, optional
        Bounds for every controlled region: ``{"max_cluster_size": (lo, hi),
        "max_breadth": (lo, hi)}`` (metres), either key optional. Defaults:
        size in ``[1, 1024]``, breadth in ``[B0, 16 B0]`` with ``B0`` the
        region's breadth when first seen. A region of a RegionSet (not the
        background) whose size is 1 when first seen is a full-detail region
        and is held at size 1 unless ``region_bounds`` names it.
    region_bounds : dict of str to dict, optional
        Per-region bounds (same form), by region name (``"background"`` for
        region 0 of a RegionSet).
    hysteresis : float, default 0.05
        Half-width of the dead band, relative to the target frame time, in [0, 1).
    region : None, "all", str or sequence of str
        Which regions of a RegionSet to steer: ``"all"`` (or None) every
        region and the background; a name or names otherwise. Ignored for a
        plain SLODParams.
    holdoff : int, default 0
        Frames skipped after a change before measuring (clusters regroup
        incrementally, so a change takes some frames to show).
    gain : float, default 1.0
        Exponent of the proportional law, in (0, 2].
    kp, ki : float, default 0.1, 0.7
        Proportional and integral gains of the PI law (per decision).
    breadth_factor : float, default 1.25
        Factor applied to the breadth per step-mode decision, > 1.
    patience : int, default 3
        Coarsening size changes in a row that gained less than
        ``hysteresis / 2`` before the breadth is raised as well.
    max_backoff : int, default 8
        Largest multiple of ``window`` a decision may wait after reversals.
    relax : dict, False or None
        The loosest secondary tests the controller may relax to once size and
        breadth are saturated (stage 3): ``{"velocity_ratio": lo,
        "relative_angle": hi}`` (degrees), either key optional. None:
        :data:`DEFAULT_RELAX` (0.1 and 90 degrees); False: never relax. A
        region whose tests are already looser keeps them.
    relax_levels : int, default 8
        Steps from the region's own tests to the loosest: at level ``j`` of
        ``L`` the speed ratio is ``r0 * (lo / r0) ** (j / L)`` and the angle
        ``a0 + (hi - a0) * j / L``.
    detail_floor : int, optional
        Stage 4: once the tests are at their loosest, full-detail regions
        (size 1 when first seen) may be coarsened to sizes 2, 4, 8, ... up to
        this size. None (default): full-detail regions are never coarsened.
    motion_floor : {"drift", "rigid"}, optional
        Stage 5: once the full-detail regions are at their floor, the
        members' motion of every controlled region may be made cheaper one
        mode at a time along :data:`MOTIONS` (affine, drift, rigid) down to
        this mode (a region already at a cheaper mode keeps it). The error
        grows with each (see ``docs/slod.md``): it is the last resort. None
        (default): the motion is never changed.

    Notes
    -----
    Order of relaxation. Too slow: (1) the size grows; (2) the breadth grows
    once the size is at its bound, stopped helping (``patience``) or does not
    bind (no cluster of the region holds more than a quarter of it, so no
    merge was refused for the size: read from the live cluster index at each
    decision, and named in ``history`` as ``idle_sizes``); (3) once
    every breadth is at its bound and the size is at its bound, stale or idle, the
    secondary tests are relaxed one level at a time (``relax``); (4) then the
    full-detail regions are coarsened one doubling at a time down to
    ``detail_floor``; (5) then the motion is made cheaper one mode at a time
    down to ``motion_floor``. Too fast: the reverse, (5) first, then (4),
    (3), (2), (1); a breadth narrowed that did not raise the frame time by
    half the dead band (the sizes bind, not the breadth) sends the refinements
    to the sizes until the next coarsening; the full-detail regions' sizes move only
    by stage 4's doublings, never by a size refinement (stage 1 steers the other
    regions' sizes). A refinement of stage 3, 4 or 5 is tried only if the
    finer setting was not
    already measured too slow (the memory above). A level of the tests given
    back that did not raise the frame time by half the dead band is taken as
    a sign that the tests do not bind: the next refinement gives back all the
    remaining levels at once; likewise a level relaxed that did not lower it
    by half the dead band relaxes them all. Outside the step law, a breadth
    widened that did not lower the frame time by half the dead band while the
    frame is still more than five dead bands over the target (the tests or the
    sizes bind, not the breadth) is followed by a wider one: each such widening
    is the square of the one before (the law's factor ``f``, then ``f**2``,
    ``f**4``, ...) up to the bound, so a breadth that does not bind reaches its
    bound in a few decisions, and one that does but whose effect a growing plant
    hides (affine clusters that split as they spread add bodies at a fixed
    setting) is not thrown to the bound on one noisy window; and stage 4
    coarsens by as many doublings as the frame time is halvings away from the
    target (``floor(log2(mean / target))``, at least one). The stage of each change
    is in ``history`` and in ``stats["ctrl_stage"]`` (an index of
    :data:`STAGES`).

    Attributes
    ----------
    target_frame_time : float
        ``1 / target_fps`` seconds.
    n_changes : int
        Parameter changes applied so far.
    history : list of dict
        One entry per change: step, direction (+1 coarser, -1 finer), the
        mean frame time that caused it and the new (size, breadth) per region.
    at_floor : bool
        The last decision found the frames over the band with nothing left to
        coarsen (every stage at its bound): the target is below what SLOD can
        reach on this scene and machine. Cleared by any other decision. Also
        ``stats["ctrl_at_floor"]`` (0 or 1) on every step.
    """

    # class defaults: a controller restored from a checkpoint of an older slodpy has no
    # motion stage (see slodpy.checkpoint)
    motion_floor = None
    _motion = 0
    _motion_new = None
    _tests_stale = False
    _breadth_stale = False
    _breadth_boost = 0  # stale widenings in a row: the next one is factor ** (2 ** boost)
    _breadth_idle = False
    _at_floor = False
    _last_stage = 0
    _ratio_now = 1.0
    _last_key = None
    _n_frames = None  # particles of each frame in the window (a deque, made on first use)
    _n_window = None  # their mean at the last decision

    def __init__(self, target_fps, window=10, mode="step", bounds=None, region_bounds=None,
                 hysteresis=0.05, region="all", holdoff=0, gain=1.0, kp=0.1, ki=0.7,
                 breadth_factor=1.25, patience=3, max_backoff=8, relax=None, relax_levels=8,
                 detail_floor=None, motion_floor=None):
        self.target_fps = V.positive(target_fps, "target_fps")
        self.target_frame_time = 1.0 / self.target_fps
        self.window = V.integer(window, "window", minimum=1)
        if mode not in CONTROLLER_MODES:
            raise ValueError(f"mode must be one of {CONTROLLER_MODES}, got {mode!r}")
        self.mode = mode
        self.hysteresis = V.in_range(hysteresis, "hysteresis", 0.0, 1.0, hi_open=True)
        self.holdoff = V.integer(holdoff, "holdoff", minimum=0)
        self.gain = V.in_range(gain, "gain", 0.0, 2.0, lo_open=True)
        self.kp = V.positive(kp, "kp", allow_zero=True)
        self.ki = V.positive(ki, "ki")
        self.breadth_factor = V.real(breadth_factor, "breadth_factor")
        if not self.breadth_factor > 1.0:
            raise ValueError(f"breadth_factor must be > 1, got {self.breadth_factor!r}")
        self.patience = V.integer(patience, "patience", minimum=1)
        self.max_backoff = V.integer(max_backoff, "max_backoff", minimum=1)
        self._bounds = _check_bounds(bounds, "bounds")
        self._relax_to = _check_relax(relax)
        self.relax_levels = V.integer(relax_levels, "relax_levels", minimum=1)
        if detail_floor is None:
            self.detail_floor = None
            self._detail_levels = 0
        else:
            self.detail_floor = V.integer(detail_floor, "detail_floor", minimum=1)
            self._detail_levels = int(math.ceil(math.log2(self.detail_floor)))
        if motion_floor is None:
            self.motion_floor = None
        elif motion_floor in MOTIONS[1:]:
            self.motion_floor = motion_floor
        else:
            raise ValueError(f"motion_floor must be None, 'drift' or 'rigid', got "
                             f"{motion_floor!r}")
        self._relax = 0   # current level of the secondary tests (0: the regions' own)
        self._detail = 0  # current level of the full-detail regions (size 2**level, capped)
        self._motion = 0  # current level of the motion (modes cheaper than each region's own)
        self._relax_new = None
        self._detail_new = None
        self._motion_new = None
        self._stage = 0
        if region_bounds is None:
            region_bounds = {}
        if not isinstance(region_bounds, dict):
            raise TypeError("region_bounds must be a dict of region name to bounds")
        self._region_bounds = {}
        for name, bd in region_bounds.items():
            if not isinstance(name, str):
                raise TypeError(f"region_bounds keys must be region names, got {name!r}")
            self._region_bounds[name] = _check_bounds(bd, f"region_bounds[{name!r}]")
        if region is None or region == "all":
            self._which = None
        elif isinstance(region, str):
            self._which = (region,)
        else:
            names = tuple(region)
            if not names or not all(isinstance(n, str) for n in names):
                raise TypeError("region must be None, 'all', a region name or names")
            self._which = names
        self._frames = collections.deque(maxlen=self.window)
        self._knobs: dict[str, _Knob] = {}
        self._since_change = 0
        self._backoff = 1
        self._last_dir = 0
        self._stale = 0
        self._mean_before = math.nan
        self._last_change_was_size = False
        self._err_prev = 0.0
        self._seen: dict = {}  # settings -> (mean frame time, particles) last measured there
        self._n_now = None
        self._params_now = {}
        self.n_changes = 0
        self.history: list[dict] = []

    # -- the hook ---------------------------------------------------------------------
    def __call__(self, sim, stats) -> None:
        """Record this step's frame time, decide, apply; add ``ctrl_*`` entries to ``stats``."""
        ft = V.positive(stats["wall_time"], "stats['wall_time']", allow_zero=True)
        settings = sim.slod
        if settings is None:
            raise ValueError("FrameRateController needs a simulation under SLOD (sim.slod is None)")
        d = _dimension(sim)
        n = self._n_now = stats.get("n_particles")
        if self._n_frames is None or self._n_frames.maxlen != self.window:
            self._n_frames = collections.deque(maxlen=self.window)
        self._sync(settings)
        self._since_change += 1
        if self._since_change > self.holdoff:
            self._frames.append(ft)
            self._n_frames.append(n)
        changed, saturated = 0, 0
        needed = self.holdoff + self.window * self._backoff
        mean = float(np.mean(self._frames)) if len(self._frames) == self.window else None
        # a window far over the target is acted on at once, whatever the back-off: the
        # back-off damps a limit cycle near the band, not a scene that grew dearer
        if mean is not None and (self._since_change >= needed or mean > self.target_frame_time
                                 * (1.0 + _FAR_OVER * self.hysteresis)):
            # the particles the window's frames stepped, to compare the window's mean
            # with other settings' per particle (the count now, self._n_now, is what the
            # next setting will step)
            ns = list(self._n_frames)
            self._n_window = (float(np.mean(ns)) if len(ns) == len(self._frames)
                              and all(isinstance(x, numbers.Real) for x in ns) else None)
            self._mark_idle_sizes(sim, settings)
            wanted, saturated = self._decide(mean, d)
            self._at_floor = bool(saturated)
            if wanted and self._apply(sim, settings):
                self._note_change(stats.get("step", None), wanted, mean)
                changed = 1
            elif wanted and self.mode == "pi":
                # the integrator moved but the rounded size did not: measure afresh
                self._frames.clear()
                self._n_frames.clear()
                self._since_change = 0
            for kn in self._knobs.values():
                kn.clear()
            self._relax_new = self._detail_new = self._motion_new = None
        self._report(stats, changed, saturated)

    # -- state ------------------------------------------------------------------------
    def _controlled(self, settings):
        if not hasattr(settings, "params_table"):  # plain SLODParams
            return {_BACKGROUND: settings}
        names = [_BACKGROUND, *settings.names] if self._which is None else list(self._which)
        out = {}
        for name in names:
            if name != _BACKGROUND and name not in settings:
                if self._which is not None:
                    raise ValueError(f"region {name!r} asked for in region= is not in the "
                                     f"RegionSet (have {settings.names})")
                continue
            out[name] = settings.params_of(name)
        return out

    def _sync(self, settings):
        params = self._controlled(settings)
        self._params_now = params
        for name in list(self._knobs):
            if name not in params:
                del self._knobs[name]
        for name, p in params.items():
            k, b = int(p.max_cluster_size), float(p.max_breadth)
            knob = self._knobs.get(name)
            if knob is None:
                self._knobs[name] = self._new_knob(name, k, b)
            elif knob.k != k or knob.b != b:  # changed by someone else: follow it
                knob.k, knob.b = k, b
                knob.u = math.log(k)

    def _new_knob(self, name, k, b):
        bd = dict(self._bounds)
        if name in self._region_bounds:
            bd.update(self._region_bounds[name])
        elif k == 1 and name != _BACKGROUND:
            bd["max_cluster_size"] = (1, 1)  # a full-detail region is left alone
        detail = name not in self._region_bounds and k == 1 and name != _BACKGROUND
        k_lo, k_hi = bd.get("max_cluster_size", (1, 1024))
        b_lo, b_hi = bd.get("max_breadth", (b, 16.0 * b))
        p = self._params_now.get(name)
        return _Knob(k=k, b=b, k_lo=int(k_lo), k_hi=int(k_hi), b_lo=float(b_lo),
                     b_hi=float(b_hi), u=math.log(k),
                     vr0=1.0 if p is None else float(p.velocity_ratio),
                     ang0=0.0 if p is None else float(p.relative_angle), detail=detail,
                     m0=0 if p is None else MOTIONS.index(p.motion))

    def _mark_idle_sizes(self, sim, settings):
        """Flag each knob whose size does not bind now: no cluster of its region holds more
        than a quarter of it. A merge is refused for its size only when the two clusters
        together hold more than ``max_cluster_size``, so with every cluster at most half
        of it none was, and a larger size would change nothing: the breadth (or the
        tests) bind. A quarter leaves room for clusters still regrouping after the last
        change (they merge as they are reinserted). Without a cluster index (a plant,
        a simulation at full detail) nothing is flagged."""
        for kn in self._knobs.values():
            kn.idle = False
        index = getattr(sim, "clusters", None)
        if index is None or index.n_clusters == 0:
            return
        sizes = np.asarray(index.sizes)
        region = np.asarray(index.region)
        for name, kn in self._knobs.items():
            if kn.detail:
                continue
            rid = 0 if name == _BACKGROUND else settings.region_id(name)
            mine = sizes[region == rid]
            kn.idle = 4 * (int(mine.max()) if mine.size else 0) <= kn.k

    # -- decisions --------------------------------------------------------------------
    def _decide(self, mean, d):
        """Set each knob's proposals; return (wanted direction, saturated)."""
        ratio = mean / self.target_frame_time
        h = self.hysteresis
        self._remember(mean)
        if ratio > 1.0 + h:
            # did the last change, a level of the tests relaxed, buy anything?
            self._tests_stale = (self._last_dir > 0 and self._last_stage == 2
                                 and mean > self._mean_before * (1.0 - 0.5 * h))
            # and a breadth widened? If not, and the frame is still far over (a quarter
            # above the target with the default dead band), the breadth does not bind
            # (the tests or the sizes do): outside the step law the next widening is the
            # square of the last one, up to the bound (escalating, not a jump to the
            # bound: a plant that grows at a fixed setting, as affine clusters that
            # split do, hides a widening that helped). Near the target a small widening
            # may show its effect only after the window (clusters regroup as they are
            # reinserted): no escalation there
            self._breadth_stale = (self.mode != "step" and self._last_dir > 0
                                   and self._last_stage == 1 and ratio > 1.0 + 5.0 * h
                                   and mean > self._mean_before * (1.0 - 0.5 * h))
            self._breadth_boost = self._breadth_boost + 1 if self._breadth_stale else 0
            self._ratio_now = ratio
            if self._sizes_exhausted() and self._coarsen_further():
                return +1, 0
            if not self._coarsen(ratio, d):
                return (+1, 0) if self._coarsen_further() else (0, 1)
            return +1, 0
        if ratio < 1.0 - h:
            self._breadth_boost = 0
            # did the last change, a level of the tests given back, cost anything?
            self._tests_stale = (self._last_dir < 0 and self._last_stage == 2
                                 and mean < self._mean_before * (1.0 + 0.5 * h))
            # and a breadth narrowed? If it did not raise the frame time by half the dead
            # band, the breadth does not bind (the sizes do): until the next coarsening
            # the refinements go to the sizes
            if self._last_dir > 0:
                self._breadth_idle = False
            elif (self._last_dir < 0 and self._last_stage == 1
                  and mean < self._mean_before * (1.0 + 0.5 * h)):
                self._breadth_idle = True
            # the latest stage first; one whose finer setting was measured too slow is
            # passed over for the stage before it
            if self._refine_further():
                return -1, 0
            return (-1, 0) if self._refine(ratio, mean, d) else (0, 0)
        return 0, 0

    # -- stages 3 and 4: the secondary tests, then the full-detail regions ---------------
    def _sizes_exhausted(self) -> bool:
        """Breadths at their bounds and sizes at their bounds or no longer helping."""
        knobs = [kn for kn in self._knobs.values() if not kn.detail]
        if not knobs or any(kn.b < kn.b_hi for kn in knobs):
            return False
        return self._stale >= self.patience or all(kn.k >= kn.k_hi or kn.idle for kn in knobs)

    def _can_relax(self) -> bool:
        if self._relax_to is None or self._relax >= self.relax_levels:
            return False
        return any(self._tests_at(kn, self.relax_levels) != (kn.vr0, kn.ang0)
                   for kn in self._knobs.values())

    def _can_detail(self) -> bool:
        return (self._detail < self._detail_levels
                and any(kn.detail for kn in self._knobs.values()))

    def _motion_at(self, kn, level):
        """The motion mode (index in MOTIONS) of a knob at a motion level."""
        if self.motion_floor is None or level == 0:
            return kn.m0
        return max(kn.m0, min(level, MOTIONS.index(self.motion_floor)))

    def _next_motion_level(self, direction) -> int:
        """The nearest motion level in ``direction`` (+1 cheaper, -1 finer) at which some
        region's mode changes (levels below a region's own mode change nothing); 0 at
        the finest. Coarser: only called when :meth:`_can_motion` says one exists."""
        level = self._motion + direction
        while level > 0 and all(self._motion_at(kn, level) == self._motion_at(kn, self._motion)
                                for kn in self._knobs.values()):
            level += direction
        return level

    def _can_motion(self) -> bool:
        if self.motion_floor is None:
            return False
        floor = MOTIONS.index(self.motion_floor)
        return self._motion < floor and any(
            self._motion_at(kn, floor) != self._motion_at(kn, self._motion)
            for kn in self._knobs.values())

    def _coarsen_further(self) -> bool:
        if self._can_relax():
            # a level relaxed that bought nothing: the tests do not bind, relax them all
            self._relax_new = self.relax_levels if self._tests_stale else self._relax + 1
            self._stage = 2
            return True
        if self._can_detail():
            # each level doubles the full-detail regions' size, about halving their
            # bodies: far from the budget, as many levels as halvings it is away
            # (one at a time under the paper's step law)
            jump = 1 if self.mode == "step" else max(1, int(math.log2(self._ratio_now)))
            self._detail_new = min(self._detail + jump, self._detail_levels)
            self._stage = 3
            return True
        if self._can_motion():
            self._motion_new = self._next_motion_level(+1)
            self._stage = 4
            return True
        return False

    def _refine_further(self) -> bool:
        """Undo a level of stage 5, else 4, else 3, unless measured too slow there."""
        upper = self.target_frame_time * (1.0 + self.hysteresis)
        if self._motion > 0:
            self._motion_new = self._next_motion_level(-1)
            if not self._known_too_slow(upper):
                self._stage = 4
                return True
            self._motion_new = None
        if self._detail > 0:
            self._detail_new = self._detail - 1
            if not self._known_too_slow(upper):
                self._stage = 3
                return True
            self._detail_new = None
        if self._relax > 0:
            # a tests level given back that changed nothing: give back the rest at once
            self._relax_new = 0 if self._tests_stale else self._relax - 1
            if not self._known_too_slow(upper):
                self._stage = 2
                return True
            self._relax_new = None
        return False

    def _tests_at(self, kn, level):
        """(velocity_ratio, relative_angle) of a knob at a relaxation level."""
        if self._relax_to is None or level == 0:
            return kn.vr0, kn.ang0
        f = level / self.relax_levels
        vr_lo = self._relax_to.get("velocity_ratio", kn.vr0)
        ang_hi = self._relax_to.get("relative_angle", kn.ang0)
        vr = kn.vr0 * (vr_lo / kn.vr0) ** f if vr_lo < kn.vr0 else kn.vr0
        ang = kn.ang0 + (ang_hi - kn.ang0) * f if ang_hi > kn.ang0 else kn.ang0
        return vr, min(ang, 180.0)

    def _detail_size(self, level):
        return 1 if level == 0 else min(2 ** level, self.detail_floor)

    def _size_steps(self, knob, ratio):
        """Candidate new sizes in the direction of ``ratio``, preferred first."""
        up = ratio > 1.0
        if self.mode == "step":
            target = knob.k + (1 if up else -1)
        elif self.mode == "proportional":
            target = int(round(knob.k * ratio ** self.gain))
            target = max(target, knob.k + 1) if up else min(target, knob.k - 1)
        else:
            err = math.log(ratio)
            u = knob.u + self.ki * err + self.kp * (err - self._err_prev)
            u = min(max(u, math.log(knob.k_lo)), math.log(knob.k_hi))  # no wind-up
            knob.u_new = u
            target = int(round(math.exp(u)))
        return min(max(target, knob.k_lo), knob.k_hi)

    def _coarsen(self, ratio, d):
        knobs = list(self._knobs.values())
        size_ok = [kn for kn in knobs if kn.k < kn.k_hi and not kn.idle]
        use_breadth = not size_ok or self._stale >= self.patience
        moved = False
        for kn in size_ok:
            kn.k_new = self._size_steps(kn, ratio)
            moved |= kn.k_new != kn.k or self.mode == "pi"
        if use_breadth:
            for kn in knobs:
                if kn.b < kn.b_hi:
                    f = self._breadth_factor(ratio, d) ** (2 ** min(self._breadth_boost, 8))
                    kn.b_new = min(kn.b * f, kn.b_hi)
                    moved = True
            self._stale = 0
        self._last_change_was_size = bool(size_ok) and not use_breadth
        self._stage = 0 if self._last_change_was_size else 1
        if self.mode == "pi":
            self._err_prev = math.log(ratio)
        return moved

    def _breadth_factor(self, ratio, d):
        if self.mode == "step":
            return self.breadth_factor
        # bodies ~ volume / breadth**d: a breadth factor of ratio**(1/d) matches the error
        return max(ratio ** (self.gain / d), 1.0 + 0.25 * (self.breadth_factor - 1.0))

    def _refine(self, ratio, mean, d):
        """Refine the breadth first (it was the last resort), then the size; the size at
        once while the breadth is known not to bind in this run of refinements (a breadth
        narrowed that did not raise the frame time), unless every size is at its bound."""
        upper = self.target_frame_time * (1.0 + self.hysteresis)
        knobs = list(self._knobs.values())
        wide = [kn for kn in knobs if kn.b > kn.b_lo]
        # the full-detail regions' sizes are stage 4's (their own size bound is 1): a size
        # refinement leaves them alone, or its prediction would take them to size 1
        sized = [kn for kn in knobs if kn.k > kn.k_lo and not kn.detail]
        if self._breadth_idle and sized:
            wide = []
        if wide:
            factor = self._breadth_factor(1.0 / ratio, d)
            for f in (factor, math.sqrt(factor)):
                if mean * f ** d <= upper:
                    for kn in wide:
                        kn.b_new = max(kn.b / f, kn.b_lo)
                    if self._known_too_slow(upper):
                        for kn in wide:
                            kn.b_new = None
                        continue
                    self._last_change_was_size = False
                    self._stage = 1
                    return True
            return False
        fine = sized
        if not fine:
            return False
        proposals = {id(kn): self._size_steps(kn, ratio) for kn in fine}
        u_law = {id(kn): kn.u_new for kn in fine}
        # the law's step; outside the paper's step law, when that is predicted to overshoot
        # or was measured too slow, a half and a quarter of it (geometric), then one
        tried = set()
        for f in (1.0,) if self.mode == "step" else (1.0, 0.5, 0.25, 0.0):
            steps = {}
            for kn in fine:
                k_new = proposals[id(kn)]
                if f < 1.0:
                    k_new = int(round(kn.k * (k_new / kn.k) ** f))
                    k_new = min(max(k_new, kn.k_lo), kn.k - 1)
                steps[id(kn)] = k_new
            if tuple(steps.values()) in tried:
                continue
            tried.add(tuple(steps.values()))
            if mean * max(kn.k / steps[id(kn)] for kn in fine) > upper:
                continue
            for kn in fine:
                kn.k_new = steps[id(kn)]
                if self.mode == "pi":
                    kn.u_new = u_law[id(kn)] if f == 1.0 else math.log(kn.k_new)
            if self._known_too_slow(upper):
                for kn in fine:
                    kn.clear()
                continue
            self._last_change_was_size = True
            self._stage = 0
            if self.mode == "pi":
                self._err_prev = math.log(ratio)
            return True
        return False

    def _key(self, proposed=False):
        relax, detail, motion = self._relax, self._detail, self._motion
        if proposed:
            relax = relax if self._relax_new is None else self._relax_new
            detail = detail if self._detail_new is None else self._detail_new
            motion = motion if self._motion_new is None else self._motion_new

        def pick(kn):
            if not proposed:
                return (kn.k, kn.b)
            k = kn.k if kn.k_new is None else int(kn.k_new)
            if kn.detail and detail != self._detail:
                k = self._detail_size(detail)
            return (k, kn.b if kn.b_new is None else float(kn.b_new))
        return (relax, detail, motion, *((n, *pick(kn)) for n, kn in self._knobs.items()))

    def _remember(self, mean):
        """Store this window's mean under the current setting. When the previous decision
        measured the same setting (nothing changed since), the ratio of the two, per
        particle, is how far the scene's own cost drifted; every other setting's memory is
        scaled by it, so that a setting measured too slow under a dearer scene (a smoke
        whose clusters regroup, a collision in progress) is tried again once the scene
        is cheaper, and the reverse."""
        key = self._key()
        prev = self._seen.get(key)
        if prev is not None and key == self._last_key and prev[0] > 0.0:
            drift = mean / prev[0]
            if prev[1] and self._n_window:
                drift *= prev[1] / self._n_window
            for k, (m, n_then) in self._seen.items():
                if k != key:
                    self._seen[k] = (m * drift, n_then)
        self._seen[key] = (mean, self._n_window)
        self._last_key = key

    def _known_too_slow(self, upper) -> bool:
        """Was the proposed setting measured too slow (for about as many particles)?

        Clustering is granular (e.g. pairs of 4-particle clusters merge only
        once the size limit reaches 8), so the 1/K prediction can be far off;
        a measurement beats it.
        """
        proposed = self._key(proposed=True)
        for key, (mean, n_then) in self._seen.items():
            # a setting at least as coarse everywhere is at least as fast (cost is monotone)
            if not _at_least_as_coarse(key, proposed):
                continue
            scale = 1.0
            if n_then and self._n_now:
                scale = self._n_now / n_then
            if mean * scale > upper:
                return True
        return False

    def _apply(self, sim, settings) -> bool:
        """Apply the knobs' proposals to ``sim.slod``; return whether anything changed."""
        relax = self._relax if self._relax_new is None else self._relax_new
        detail = self._detail if self._detail_new is None else self._detail_new
        motion = self._motion if self._motion_new is None else self._motion_new
        changes = {}
        for name, kn in self._knobs.items():
            if kn.u_new is not None:
                kn.u = kn.u_new
            k_new = kn.k if kn.k_new is None else int(kn.k_new)
            if kn.detail and detail != self._detail:
                k_new = self._detail_size(detail)
            b_new = kn.b if kn.b_new is None else float(kn.b_new)
            vr, ang = self._tests_at(kn, relax)
            mo = MOTIONS[self._motion_at(kn, motion)]
            p = self._params_now[name]
            if (k_new != kn.k or b_new != kn.b or vr != p.velocity_ratio
                    or ang != p.relative_angle or mo != p.motion):
                kn.k, kn.b = k_new, b_new
                changes[name] = dataclasses.replace(p, max_cluster_size=k_new, max_breadth=b_new,
                                                    velocity_ratio=vr, relative_angle=ang,
                                                    motion=mo)
        self._relax, self._detail, self._motion = relax, detail, motion
        if not changes:
            return False
        if not hasattr(settings, "params_table"):
            sim.slod = changes[_BACKGROUND]
            return True
        for name, p in changes.items():
            settings.set_params(name, p)
        sim.slod = settings  # same object, new version: the layer re-checks its limits
        return True

    def _note_change(self, step, direction, mean):
        if self._last_dir and direction != self._last_dir:
            self._backoff = min(2 * self._backoff, self.max_backoff)
        elif direction == self._last_dir:
            self._backoff = 1
        # did the previous coarsening size change help?
        if direction > 0 and self._last_dir > 0 and self._last_change_was_size:
            gained = (self._mean_before - mean) / self._mean_before
            self._stale = self._stale + 1 if gained < 0.5 * self.hysteresis else 0
        elif direction < 0:
            self._stale = 0
        self._last_stage = self._stage
        self._mean_before = mean
        self._last_dir = direction
        self._frames.clear()
        self._n_frames.clear()
        self._since_change = 0
        self.n_changes += 1
        self.history.append({
            "step": step, "direction": direction, "mean_frame_time": mean,
            "stage": STAGES[self._stage], "relax_level": self._relax,
            "detail_level": self._detail, "motion_level": self._motion,
            "settings": {n: (kn.k, kn.b) for n, kn in self._knobs.items()},
            "idle_sizes": sorted(n for n, kn in self._knobs.items() if kn.idle),
        })

    # -- reporting --------------------------------------------------------------------
    def _report(self, stats, changed, saturated):
        first = next(iter(self._knobs.values()))
        stats["target_frame_time"] = self.target_frame_time
        stats["ctrl_mean_frame_time"] = float(np.mean(self._frames)) if self._frames else math.nan
        stats["ctrl_max_cluster_size"] = first.k
        stats["ctrl_max_breadth"] = first.b
        stats["ctrl_changed"] = changed
        stats["ctrl_saturated"] = saturated
        stats["ctrl_at_floor"] = int(self._at_floor)
        stats["ctrl_stage"] = self._stage
        stats["ctrl_relax_level"] = self._relax
        stats["ctrl_detail_level"] = self._detail
        stats["ctrl_motion_level"] = self._motion
        vr, ang = self._tests_at(first, self._relax)
        stats["ctrl_velocity_ratio"] = vr
        stats["ctrl_relative_angle"] = ang
        if len(self._knobs) > 1 or next(iter(self._knobs)) != _BACKGROUND:
            for name, kn in self._knobs.items():
                stats[f"ctrl_max_cluster_size.{name}"] = kn.k
                stats[f"ctrl_max_breadth.{name}"] = kn.b

    @property
    def at_floor(self) -> bool:
        """Whether the last decision was over the band with nothing left to coarsen."""
        return self._at_floor

    @property
    def settings(self) -> dict[str, tuple[int, float]]:
        """Current (max_cluster_size, max_breadth) per controlled region name."""
        return {n: (kn.k, kn.b) for n, kn in self._knobs.items()}

    def __repr__(self):
        return (f"FrameRateController(target_fps={self.target_fps!r}, window={self.window}, "
                f"mode={self.mode!r}, hysteresis={self.hysteresis!r})")


def _check_bounds(bounds, name):
    if bounds is None:
        return {}
    if not isinstance(bounds, dict):
        raise TypeError(f"{name} must be a dict with keys 'max_cluster_size', 'max_breadth'")
    unknown = set(bounds) - {"max_cluster_size", "max_breadth"}
    if unknown:
        raise ValueError(f"{name} has unknown keys {sorted(unknown)}; "
                         "use 'max_cluster_size' and 'max_breadth'")
    out = {}
    if "max_cluster_size" in bounds:
        lo, hi = _pair(bounds["max_cluster_size"], f"{name}['max_cluster_size']")
        lo = V.integer(lo, f"{name}['max_cluster_size'][0]", minimum=1)
        hi = V.integer(hi, f"{name}['max_cluster_size'][1]", minimum=1)
        if lo > hi:
            raise ValueError(f"{name}['max_cluster_size'] must have lo <= hi, got ({lo}, {hi})")
        out["max_cluster_size"] = (lo, hi)
    if "max_breadth" in bounds:
        lo, hi = _pair(bounds["max_breadth"], f"{name}['max_breadth']")
        lo = V.positive(lo, f"{name}['max_breadth'][0]")
        hi = V.positive(hi, f"{name}['max_breadth'][1]")
        if lo > hi:
            raise ValueError(f"{name}['max_breadth'] must have lo <= hi, got ({lo}, {hi})")
        out["max_breadth"] = (lo, hi)
    return out


def _at_least_as_coarse(a, b) -> bool:
    """Is setting key ``a`` at least as coarse as ``b`` in every level, size and breadth?"""
    if len(a) != len(b) or a[0] < b[0] or a[1] < b[1] or a[2] < b[2]:
        return False
    for (na, ka, ba), (nb, kb, bb) in zip(a[3:], b[3:], strict=True):
        if na != nb or ka < kb or ba < bb:
            return False
    return True


def _check_relax(relax):
    if relax is False:
        return None
    if relax is None:
        return dict(DEFAULT_RELAX)
    if not isinstance(relax, dict):
        raise TypeError("relax must be None, False or a dict with keys 'velocity_ratio', "
                        "'relative_angle'")
    unknown = set(relax) - {"velocity_ratio", "relative_angle"}
    if unknown:
        raise ValueError(f"relax has unknown keys {sorted(unknown)}; "
                         "use 'velocity_ratio' and 'relative_angle'")
    out = {}
    if "velocity_ratio" in relax:
        out["velocity_ratio"] = V.in_range(relax["velocity_ratio"], "relax['velocity_ratio']",
                                           0.0, 1.0, lo_open=True)
    if "relative_angle" in relax:
        out["relative_angle"] = V.in_range(relax["relative_angle"], "relax['relative_angle']",
                                           0.0, 180.0)
    return out


def _pair(x, name):
    try:
        lo, hi = x
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be a pair (lo, hi), got {x!r}") from None
    return lo, hi


def _dimension(sim) -> int:
    particles = getattr(sim, "particles", None)
    d = getattr(particles, "d", 3)
    return d if isinstance(d, numbers.Integral) and d in (2, 3) else 3


def response_metrics(frame_times, target_frame_time, tol=0.10, window=1):
    """Settling time, overshoot and spread of a frame-time series against its target.

    Parameters
    ----------
    frame_times : array_like, shape (n,)
        Seconds per frame, in step order.
    target_frame_time : float
        Seconds, > 0.
    tol : float, default 0.10
        Relative band around the target that counts as settled.
    window : int, default 1
        Trailing mean over this many frames applied first (1: raw frames).

    Returns
    -------
    dict
        ``settling_step``: first index from which the (smoothed) frame time
        stays within ``tol`` of the target to the end (None if it never does);
        ``overshoot``: after the series first crosses the target, the largest
        relative excursion past it on the far side from the start (0 if it
        never crosses); ``median_ratio``, ``p95_ratio``: of frame time over
        target after settling (whole series if it never settles);
        ``variance``: of that ratio after settling.
    """
    ft = np.asarray(frame_times, dtype=np.float64)
    if ft.ndim != 1 or ft.size == 0:
        raise ValueError(f"frame_times must be a non-empty 1-D array, got shape {ft.shape}")
    V.check_finite(ft, "frame_times")
    target = V.positive(target_frame_time, "target_frame_time")
    tol = V.positive(tol, "tol")
    window = V.integer(window, "window", minimum=1)
    if window > 1:
        c = np.cumsum(np.concatenate(([0.0], ft)))
        lo = np.maximum(np.arange(ft.size) + 1 - window, 0)
        ft = (c[1:] - c[lo]) / (np.arange(ft.size) + 1 - lo)
    r = ft / target
    outside = np.flatnonzero(np.abs(r - 1.0) > tol)
    if outside.size == 0:
        settle = 0
    elif outside[-1] == r.size - 1:
        settle = None
    else:
        settle = int(outside[-1] + 1)
    start_above = r[0] > 1.0
    crossed = np.flatnonzero(r <= 1.0) if start_above else np.flatnonzero(r >= 1.0)
    if crossed.size == 0:
        overshoot = 0.0
    else:
        after = r[crossed[0]:]
        overshoot = float(1.0 - after.min()) if start_above else float(after.max() - 1.0)
    tail = r if settle is None else r[settle:]
    return {
        "settling_step": settle,
        "overshoot": max(overshoot, 0.0),
        "median_ratio": float(np.median(tail)),
        "p95_ratio": float(np.percentile(tail, 95)),
        "variance": float(np.var(tail)),
    }
