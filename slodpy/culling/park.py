"""The ``park`` scene: many rides on a ground plane, a camera path, four culling modes.

Modes (what happens to a ride out of view):

``off``
    everything is simulated every frame (the reference);
``pause``
    out-of-view rides freeze and resume where they stopped (the common
    game-engine choice: the ride's clock falls behind);
``catchup``
    frozen out of view, and on re-entry the missed time is re-simulated at
    once (Unity's PauseAndCatchup): the re-entry frame grows with the absence;
``statistical``
    Chenney & Forsyth: on re-entry the state comes from the phase schedule,
    forward integration within the predictability horizon, or a sample of
    the long-run state distribution beyond it
    (:class:`slodpy.culling.reentry.ReentryModel`).

In ``statistical`` mode a ride is taken back a little before it becomes
visible: a ride whose bounding sphere grown by ``guard_margin`` metres
meets the frustum is in the *guard* volume; a ride entering it is re-entered
there, and the forward integration a re-entry needs is spread over the
frames it spends in the guard volume (at most ``catchup_budget`` extra steps
per ride per frame), so no single frame pays for a whole catch-up; a ride
that becomes visible before it is caught up finishes at once (counted in
``n_forced``).

Per-step statistics (a dict, logged by :class:`slodpy.log.Recorder`):
``t``, ``n_systems``, ``n_in_view``, ``n_simulated`` (rides stepped this
frame), ``n_reentries``, ``reentry_cost`` (car-steps spent on re-entries),
``car_steps`` (all car-steps), ``n_forced``, ``n_sampled``, ``wall_time``
(seconds spent in the step).
"""

from __future__ import annotations

import math
import os
import time

import numpy as np

from slodpy import _validate as V
from slodpy.camera import Camera, CameraPath
from slodpy.culling.distribution import StateDistribution, build_distribution
from slodpy.culling.lyapunov import horizon as horizon_from
from slodpy.culling.lyapunov import largest_lyapunov
from slodpy.culling.plausibility import mixing_time
from slodpy.culling.reentry import METHODS, ReentryModel, cycle_tables, decay_start_energies
from slodpy.culling.tiltawhirl import Schedule, TiltAWhirl, TiltParams, _threads

__all__ = ["Park", "MODES", "culling_model", "default_camera_path"]

MODES = ("off", "pause", "catchup", "statistical")

#: Bounding-sphere radius of a tilt-a-whirl (track radius + car + margin), m.
RIDE_RADIUS = 6.0
#: Bounding-sphere radius of a bumper-car arena (track semi-axis + car + margin), m.
ARENA_RADIUS = 13.5

_BUMPER_MODELS: dict = {}


def bumper_model(params=None, h: float = 1 / 30, seed: int = 0) -> dict:
    """Uncertainty horizon and long-run distribution of a bumper-car arena (cached).

    Returns ``{"horizon": s, "horizon_steps": int, "dist": BumperDistribution}``.
    """
    from slodpy.culling.bumper import BumperDistribution, BumperParams, uncertainty_growth

    params = params if params is not None else BumperParams()
    key = (params, float(h), int(seed))
    if key not in _BUMPER_MODELS:
        u = uncertainty_growth(params, h=h, seed=seed)
        _BUMPER_MODELS[key] = {"horizon": u["horizon"],
                               "horizon_steps": int(round(u["horizon"] / h)),
                               "dist": BumperDistribution.build(params, h=h, seed=seed)}
    return _BUMPER_MODELS[key]
#: Height of a ride's bounding sphere centre above the ground, m.
RIDE_HEIGHT = 1.5


def culling_model(path=None, params: TiltParams | None = None,
                  schedule: Schedule | None = None, h: float = 1 / 30, *,
                  n_rides: int = 64, duration: float = 3000.0, delta_obs: float = 0.05,
                  delta_max: float = 1.0, seed: int = 0,
                  progress: bool | None = None) -> ReentryModel:
    """The re-entry model of a tilt-a-whirl: distribution, horizon, decay energies.

    Built once (about 20 s) and stored in ``path`` (HDF5); loaded from there
    afterwards. With ``path=None`` it is built and not stored. Re-entries
    sample the distribution only beyond ``max(Lyapunov horizon, mixing
    time)`` (:func:`slodpy.culling.plausibility.mixing_time`): within the
    Lyapunov horizon a viewer predicts the state itself, and until the mixing
    time the states a viewer could expect still remember the observation.
    The model carries ``lyapunov`` (1/s), ``lyapunov_horizon`` and
    ``mixing_time`` (s) as attributes.

    Parameters
    ----------
    path : str or os.PathLike, optional
    params, schedule : TiltParams, Schedule
        The rides' (the distribution depends on ``params``; decay energies on
        ``schedule``).
    h : float
        The rides' integrator step, s.
    n_rides, duration, seed
        Size of the distribution run (see :func:`build_distribution`).
    delta_obs, delta_max : float
        Horizon parameters (rad), see :func:`slodpy.culling.lyapunov.horizon`.
    """
    params = params if params is not None else TiltParams()
    schedule = schedule if schedule is not None else Schedule()
    dist = None
    if path is not None and os.path.exists(os.fspath(path)):
        d = StateDistribution.load(path)
        if (d.meta.get("params") == params.__dict__ and "mixing_time" in d.extras
                and d.meta.get("schedule") == list(schedule.as_array())
                and d.meta.get("h") == h and d.meta.get("delta") == [delta_obs, delta_max]):
            dist = d
    if dist is None:
        dist = build_distribution(params, n_rides=n_rides, duration=duration, v_max=4.5,
                                  bins=(24, 36, 36), seed=seed, progress=progress)
        lyap = largest_lyapunov(params, n_pairs=8, duration=1000.0, seed=seed)
        dist.meta["schedule"] = list(schedule.as_array())
        dist.extras["lambda"] = np.array([lyap["lambda"], lyap["stderr"]])
        mix = mixing_time(dist, params, delta_obs=delta_obs, n_starts=4, h=h, seed=seed)
        dist.extras["mixing_time"] = np.array([mix["mixing_time"]])
        lam = float(dist.extras["lambda"][0])
        switch = max(horizon_from(lam, delta_obs, delta_max), mix["mixing_time"])
        if schedule.returns_to_start(params):
            tab = cycle_tables(dist, params, schedule, switch, h=h, seed=seed)
            dist.extras["rest_table"] = tab["rest"]
            dist.extras["stop_table"] = tab["stop"]
            dist.extras["decay_energies"] = tab["decay"]
        elif not math.isinf(schedule.run):
            dist.extras["decay_energies"] = decay_start_energies(dist, params, schedule,
                                                                 n=4096, h=h, seed=seed)
        dist.meta["h"] = h
        dist.meta["delta"] = [delta_obs, delta_max]
        if path is not None:
            dist.save(path)
    lam = float(dist.extras["lambda"][0])
    tables = ({"rest": dist.extras["rest_table"], "stop": dist.extras["stop_table"]}
              if "rest_table" in dist.extras else None)
    t_lyap = horizon_from(lam, delta_obs, delta_max)
    t_mix = float(dist.extras["mixing_time"][0])
    model = ReentryModel(dist, max(t_lyap, t_mix), h,
                         decay_energies=dist.extras.get("decay_energies"), tables=tables)
    model.lyapunov_horizon, model.mixing_time, model.lyapunov = t_lyap, t_mix, lam
    return model


def _grid_layout(n, spacing):
    side = max(1, math.ceil(math.sqrt(n)))
    i = np.arange(n)
    x = (i % side) * spacing
    y = (i // side) * spacing
    return np.stack([x, y, np.full(n, RIDE_HEIGHT)], axis=1), side


def default_camera_path(n_rides: int, spacing: float = 20.0, period: float = 120.0,
                        **camera) -> CameraPath:
    """A camera circling the park's centre at mid-radius, looking outward-forward.

    The camera walks a circle of half the park's half-width at 8 m height
    and looks along its direction of travel, tilted slightly outward, so rides
    keep leaving view behind it and coming back ``period`` seconds later.
    """
    side = max(1, math.ceil(math.sqrt(n_rides)))
    half = 0.5 * (side - 1) * spacing
    c = np.array([half, half, 0.0])
    rad = max(0.5 * half, spacing)
    k = 48
    ang = np.linspace(0, 2 * np.pi, k + 1)
    pos = c + np.stack([rad * np.cos(ang), rad * np.sin(ang), np.full(k + 1, 8.0)], axis=1)
    ahead = ang + np.pi / 2 - 0.35
    tgt = pos + np.stack([30 * np.cos(ahead), 30 * np.sin(ahead), np.full(k + 1, -6.0)],
                         axis=1)
    kw = {"fov": 60.0, "far": 200.0, "near": 0.5}
    kw.update(camera)
    path = CameraPath(ang / (2 * np.pi) * period, pos, tgt, interpolation="smooth", **kw)
    path._period = period
    return path


class Park:
    """A park of tilt-a-whirls culled by view, stepped frame by frame.

    Parameters
    ----------
    n_rides : int
        Systems in the park (>= 1).
    mode : {"off", "pause", "catchup", "statistical"}
    dt : float, default 1/30
        Frame time and integrator step, s.
    seed : int, default 0
        Seeds the ride clocks (rides are desynchronised) and the sampling.
    spacing : float, default 20
        Distance between neighbouring rides on the grid, m.
    camera_path : CameraPath, optional
        Default :func:`default_camera_path`.
    model : ReentryModel, optional
        Needed by ``statistical`` (see :func:`culling_model`).
    params, schedule : TiltParams, Schedule, optional
    guard_margin : float, default 20
        The guard volume holds rides whose bounding sphere grown by this many
        metres may be in view (statistical mode; 0: re-enter on visibility).
    background_budget : int, default 0
        Statistical mode: ride-steps per frame spent keeping rides that left
        the guard volume less than a horizon ago up to date (so an occlusion
        that ends within the horizon needs no catch-up); 0 is Chenney &
        Forsyth's pure scheme. The cost per frame is at most this, whatever
        the number of rides out of view.
    catchup_budget : int, default 8
        Extra catch-up steps a ride in the guard volume gets per frame.
    block : int, default 5
        Rides per side of a culling block (blocks are tested first).
    bumper_fraction : float, default 0
        Share of the systems that are bumper-car arenas (every ``1/f``-th
        place on the grid), in [0, 1); the rest are tilt-a-whirls.
    bumper_params : BumperParams, optional
    threads : int, optional
    """

    def __init__(self, n_rides, mode="statistical", *, dt=1 / 30, seed=0, spacing=20.0,
                 camera_path=None, model=None, params=None, schedule=None, guard_margin=20.0,
                 catchup_budget=8, background_budget=0, block=5, bumper_fraction=0.0,
                 bumper_params=None, threads=None):
        if isinstance(n_rides, bool) or not isinstance(n_rides, int | np.integer):
            raise TypeError(f"n_rides must be an integer, got {n_rides!r}")
        if n_rides < 1:
            raise ValueError(f"n_rides must be >= 1 (an empty park has nothing to cull), "
                             f"got {n_rides}")
        if mode not in MODES:
            raise ValueError(f"mode must be one of {', '.join(MODES)}, got {mode!r}")
        self.mode = mode
        self.dt = V.positive(dt, "dt")
        self.spacing = V.positive(spacing, "spacing")
        self.guard_margin = V.positive(guard_margin, "guard_margin", allow_zero=True)
        self.catchup_budget = V.integer(catchup_budget, "catchup_budget", minimum=1)
        self.background_budget = V.integer(background_budget, "background_budget", minimum=0)
        block = V.integer(block, "block", minimum=1)
        if mode == "statistical" and not isinstance(model, ReentryModel):
            raise ValueError("mode 'statistical' needs model=ReentryModel (see culling_model)")
        if mode == "statistical" and abs(model.h - self.dt) > 1e-12 * self.dt:
            raise ValueError(f"model.h ({model.h}) must equal dt ({self.dt})")
        self.model = model
        self.rng = np.random.default_rng(seed)
        self.seed = seed
        n = int(n_rides)
        frac = V.in_range(bumper_fraction, "bumper_fraction", 0.0, 1.0, hi_open=True)
        self.kind = np.zeros(n, dtype=np.int8)            # 0 tilt-a-whirl, 1 bumper arena
        if frac > 0:
            k = max(1, int(round(1.0 / frac)))
            self.kind[np.arange(n) % k == k - 1] = 1
        self._ride_sys = np.flatnonzero(self.kind == 0)
        self._arena_sys = np.flatnonzero(self.kind == 1)
        self._loc = np.zeros(n, dtype=np.int64)
        self._loc[self._ride_sys] = np.arange(self._ride_sys.size)
        self._loc[self._arena_sys] = np.arange(self._arena_sys.size)
        self.centers, side = _grid_layout(n, self.spacing)
        self.radius = np.where(self.kind == 1, ARENA_RADIUS, RIDE_RADIUS)
        sched = schedule if schedule is not None else Schedule()
        # ride clocks on the frame grid, so a cycle's start falls on a frame
        span = sched.cycle if math.isfinite(sched.cycle) else 100.0
        self.t0 = self.rng.integers(0, int(span / self.dt), n) * self.dt
        self.t0[self._arena_sys] = 0.0
        self.rides = TiltAWhirl(self._ride_sys.size, params, sched, t0=self.t0[self._ride_sys])
        from slodpy.culling.bumper import BumperArenas

        self.arenas = BumperArenas(self._arena_sys.size, bumper_params, seed=seed)
        self._bumper = (bumper_model(self.arenas.params, self.dt)
                        if self._arena_sys.size and mode == "statistical" else None)
        self._cars = np.where(self.kind == 1, self.arenas.params.n_cars,
                              self.rides.params.n_cars)
        self.camera_path = camera_path if camera_path is not None else default_camera_path(
            n, self.spacing)
        # culling blocks of block x block rides, tested before their rides
        bx = (np.arange(n) % side) // block
        by = (np.arange(n) // side) // block
        bid = by * (side // block + 1) + bx
        order = np.argsort(bid, kind="stable")
        ub, start = np.unique(bid[order], return_index=True)
        self._block_rides = np.split(order, start[1:])
        lo = np.array([(self.centers[r] - self.radius[r, None]).min(axis=0)
                       for r in self._block_rides])
        hi = np.array([(self.centers[r] + self.radius[r, None]).max(axis=0)
                       for r in self._block_rides])
        self._block_lo, self._block_hi = lo, hi
        # blocks are tested by their bounding spheres (cheaper than boxes, as conservative)
        self._block_c = 0.5 * (lo + hi)
        self._block_r = 0.5 * np.linalg.norm(hi - lo, axis=1)
        self.frame = 0
        self.in_view = np.zeros(n, dtype=bool)
        self.active = np.zeros(n, dtype=bool)       # in the guard volume (statistical)
        self.pending = np.zeros(n, dtype=np.int64)  # catch-up steps still owed
        self.t_seen = np.full(n, -np.inf)           # park time of the last observation
        self._nsteps = np.zeros(n, dtype=np.int64)
        self.threads = threads
        self._hp = self.rides._kparams

    @property
    def n_systems(self) -> int:
        """Systems in the park."""
        return self.kind.shape[0]

    def state_time(self, idx) -> np.ndarray:
        """Time of the state of systems ``idx`` (ride clock or arena steps x dt), s."""
        idx = np.asarray(idx, dtype=np.int64)
        out = np.empty(idx.shape)
        k = self.kind[idx] == 0
        out[k] = self.rides.t[self._loc[idx[k]]]
        out[~k] = self.arenas.step[self._loc[idx[~k]]] * self.dt + self.t0[idx[~k]]
        return out

    @property
    def t(self) -> float:
        """Park time, s."""
        return self.frame * self.dt

    def _visible(self, cam: Camera, margin: float = 0.0):
        """In-view mask and guard mask (spheres grown by ``margin`` m), blocks first.

        The sphere test is :meth:`Camera.sphere_in_view`'s (a sphere is out
        only when wholly outside one frustum plane), done once for both radii.
        """
        g = self.guard_margin if margin else 0.0
        pl = cam.planes()
        bmin = (self._block_c @ pl[:, :3].T + pl[:, 3]).min(axis=1)
        bvis = np.flatnonzero(bmin >= -(self._block_r + g))
        vis = np.zeros(self.n_systems, dtype=bool)
        guard = np.zeros(self.n_systems, dtype=bool)
        if bvis.size:
            cand = np.concatenate([self._block_rides[b] for b in bvis])
            smin = (self.centers[cand] @ pl[:, :3].T + pl[:, 3]).min(axis=1)
            vis[cand[smin >= -self.radius[cand]]] = True
            guard[cand[smin >= -(self.radius[cand] + g)]] = True
        return vis, guard

    def step(self, camera: Camera | None = None, *, hidden=None) -> dict:
        """Advance one frame; returns its statistics.

        Parameters
        ----------
        camera : Camera, optional
            The viewer this frame (default: the camera path at the new time).
        hidden : array_like of bool, shape (n_systems,), optional
            Rides occluded this frame (out of view and out of the guard
            volume whatever the frustum says): an occluder, or a scripted
            experiment.
        """
        w0 = time.perf_counter()
        self.frame += 1
        cam = camera if camera is not None else self.camera_path.at(self.t)
        vis, guard = self._visible(cam, self.guard_margin if self.mode == "statistical" else 0.0)
        if hidden is not None:
            hid = np.asarray(hidden, dtype=bool)
            if hid.shape != (self.n_systems,):
                raise ValueError(f"hidden must have shape ({self.n_systems},), got {hid.shape}")
            vis &= ~hid
            guard &= ~hid
        n_re = n_forced = n_sampled = 0
        re_cost = 0
        ns = self._nsteps
        ns[:] = 0
        mode = self.mode
        if mode == "off":
            ns[:] = 1
        elif mode == "pause":
            ns[vis] = 1
            n_re = int(np.count_nonzero(vis & ~self.in_view))
        elif mode == "catchup":
            ns[vis] = 1
            enter = np.flatnonzero(vis & ~self.in_view)
            n_re = enter.size
            if n_re:
                # the state is where it was left: steps missed since then, plus this frame
                behind = np.rint((self.t0[enter] + self.t - self.state_time(enter))
                                 / self.dt).astype(np.int64)
                ns[enter] = behind
                re_cost = int(((behind - 1) * self._cars[enter]).sum())
        else:
            act = guard                          # holds vis (a margin >= 0 only widens)
            idx = np.flatnonzero(act)
            was = self.active[idx]
            enter = idx[~was]
            n_re = enter.size
            self.pending[idx[was]] += 1          # one more frame owed by those staying
            if n_re:
                t_now = self.t0[enter] + self.t
                # time since the last observation picks the method (the state may be
                # later: kept current in the background); never seen: the initial state
                ts = self.t_seen[enter]
                seen = np.where(np.isfinite(ts), self.t0[enter] + ts, self.state_time(enter))
                rk = self.kind[enter] == 0
                er = enter[rk]
                if er.size:
                    nst, meth = self.model.prepare(self.rides, self._loc[er], t_now[rk],
                                                   self.rng, seen[rk])
                    self.pending[er] = nst
                    n_sampled = int(np.count_nonzero((meth >= 2) & (meth <= 4)))
                ea = enter[~rk]
                if ea.size:
                    n_sampled += self._reenter_arenas(ea, t_now[~rk] - seen[~rk])
            owed = self.pending[idx]
            cap = np.where(vis[idx], owed, np.minimum(owed, self.catchup_budget + 1))
            ns[idx] = cap
            self.pending[idx] = owed - cap
            n_forced = int(np.count_nonzero(vis[idx] & (owed > self.catchup_budget + 1)))
            re_cost = int((np.maximum(cap - 1, 0) * self._cars[idx]).sum())
            self.t_seen[idx] = self.t
            work = int(cap.sum())
            n_sim = int(np.count_nonzero(cap))
            if self.background_budget:
                bw, bn = self._background(act, ns)
                work, n_sim = work + bw, n_sim + bn
            self.active = act
        if mode != "statistical":
            work = int(ns.sum())
            n_sim = int(np.count_nonzero(ns))
        total = self._advance(ns, work)
        self.in_view = vis
        wall = time.perf_counter() - w0
        return {"t": self.t, "n_systems": self.n_systems, "n_in_view": int(vis.sum()),
                "n_simulated": n_sim, "n_reentries": int(n_re),
                "reentry_cost": int(re_cost), "car_steps": int(total), "n_forced": n_forced,
                "n_sampled": n_sampled, "wall_time": wall}

    def _background(self, act, ns):
        """Spend up to ``background_budget`` ride-steps on rides seen within the horizon.

        Returns the steps given and the rides given them.
        """
        warm = np.flatnonzero(~act & (self.t - self.t_seen <= self.model.horizon))
        if not warm.size:
            return 0, 0
        owed = np.rint((self.t0[warm] + self.t - self.state_time(warm))
                       / self.dt).astype(np.int64)
        keep = owed > 0
        warm, owed = warm[keep], owed[keep]
        b = self.background_budget
        if not warm.size:
            return 0, 0
        if warm.size > b:                 # rotate through them, one step each
            start = (self.frame * b) % warm.size
            pick = np.arange(start, start + b) % warm.size
            ns[warm[pick]] = 1
            return b, b
        give = np.minimum(owed, b // warm.size)
        ns[warm] = give
        return int(give.sum()), int(np.count_nonzero(give))

    def _reenter_arenas(self, ea, since_seen) -> int:
        """Arenas entering the guard: owe their missed steps, or sample them; returns sampled."""
        loc = self._loc[ea]
        missed = self.frame - self.arenas.step[loc]
        far = since_seen > self._bumper["horizon"]
        self.pending[ea[~far]] = missed[~far]
        if far.any():
            self.arenas.state[loc[far]] = self._bumper["dist"].sample(int(far.sum()), self.rng)
            self.arenas.step[loc[far]] = self.frame
            self.pending[ea[far]] = 0
        return int(far.sum())

    def _advance(self, ns, work) -> int:
        from slodpy._core import _bumper, _rides

        r = self.rides
        nr = ns[self._ride_sys] if self._arena_sys.size else ns
        total = 0
        if r.n_rides:
            nt = _threads(self.threads, work)
            total += int(_rides.advance(r.phi, r.dphi, r.t, np.ascontiguousarray(nr), self._hp,
                                        r._offsets, self.dt, nt))
        if self._arena_sys.size:
            a = self.arenas
            na = np.ascontiguousarray(ns[self._arena_sys])
            nt = _threads(self.threads, work * 2)
            total += int(_bumper.advance(a.state, a.step, na, a._kp, a.seed, self.dt, nt))
        return total

    def run(self, steps: int, *, recorder=None, progress: bool | None = None) -> list[dict]:
        """Take ``steps`` frames; each frame's stats go to ``recorder.record`` if given."""
        from slodpy.culling._progress import bar

        steps = V.integer(steps, "steps", minimum=0)
        out = []
        with bar(steps, f"park ({self.mode})", progress) as pb:
            for _ in range(steps):
                s = self.step()
                out.append(s)
                if recorder is not None:
                    recorder.record(s)
                pb.update(1)
        return out

    def meta(self) -> dict:
        """Parameters of the scene (for a log's attributes)."""
        s = self.rides.schedule
        return {"scene": "park", "mode": self.mode, "n_rides": self.n_systems, "dt": self.dt,
                "seed": self.seed, "spacing": self.spacing, "guard_margin": self.guard_margin,
                "catchup_budget": self.catchup_budget,
                "background_budget": self.background_budget,
                "n_arenas": int(self._arena_sys.size),
                "bumper_horizon": self._bumper["horizon"] if self._bumper else None,
                "schedule": list(s.as_array()),
                "horizon": self.model.horizon if self.model else None,
                "lyapunov_horizon": getattr(self.model, "lyapunov_horizon", None),
                "mixing_time": getattr(self.model, "mixing_time", None),
                "methods": list(METHODS)}
