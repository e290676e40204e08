"""Built-in scenes: fountain, streams, smoke and galaxy.

Each scene is built from the public API only, so the code below doubles as
a set of examples. :func:`build` returns a :class:`slodpy.Simulation` whose
``meta`` dict records the scene's name, parameters and default step count.
Up is the last axis; lengths in metres, times in seconds (the galaxy is in
N-body units, G = 1).
"""

from __future__ import annotations

import inspect

import numpy as np

from slodpy import _validate as V
from slodpy.colliders import Cone, HeightField, Plane
from slodpy.emitters import DiskEmitter, PointEmitter
from slodpy.forces import Buoyancy, Drag, Gravity, Turbulence, Wind
from slodpy.particles import ParticleSet, morton_order
from slodpy.simulation import Simulation

__all__ = [
    "build", "configure_slod", "fountain", "galaxy", "names", "scene_regions", "smoke",
    "streams", "terrain_heights",
]

G_EARTH = 9.81


def terrain_heights(nx=65, ny=65, extent=(-8.0, 8.0, -8.0, 8.0), amplitude=0.25, seed=0):
    """An uneven basin: a shallow bowl plus smooth random bumps, heights in m, shape (ny, nx)."""
    rng = np.random.default_rng(seed)
    x = np.linspace(extent[0], extent[1], nx)
    y = np.linspace(extent[2], extent[3], ny)
    xx, yy = np.meshgrid(x, y)
    r2 = xx**2 + yy**2
    h = 0.004 * r2
    for _ in range(6):
        kx, ky = rng.normal(scale=0.8, size=2)
        h += amplitude / 6 * np.sin(kx * xx + ky * yy + rng.uniform(0, 2 * np.pi))
    return h - h.min() - 0.3


def _spatially(pos, *arrays):
    """``pos`` and per-particle ``arrays`` in Morton order (see :func:`morton_order`), so a
    cluster's members lie close together in memory."""
    order = morton_order(pos)
    return (pos[order],) + tuple(a[order] for a in arrays)


def _ballistic_prefill(emitter, n, g, k, lifetime, ground):
    """Place ``n`` particles where a steady fountain would have them.

    Ages are uniform in [0, lifetime); each particle follows the exact
    solution of dv/dt = g - k v from the emitter; those that would be below
    ``ground(x, y)`` are put on it at rest. Their remaining lifetime is
    ``lifetime - age``.
    """
    rng = np.random.default_rng(emitter.seed + 7919)
    pos0, vel0, mass, _ = emitter.sample(n)
    age = rng.uniform(0.0, lifetime, n)
    v_inf = g / k
    decay = -np.expm1(-k * age) / k
    pos = pos0 + v_inf * age[:, None] + (vel0 - v_inf) * decay[:, None]
    vel = v_inf + (vel0 - v_inf) * np.exp(-k * age)[:, None]
    floor = ground(pos)
    landed = pos[:, -1] < floor
    pos[landed, -1] = floor[landed]
    vel[landed] = 0.0
    return pos, vel, mass, lifetime - age


def fountain(*, n=20_000, seed=0, dt=1 / 60, lifetime=2.5, speed=7.5, spread=10.0,
             drag=0.15, restitution=0.3, friction=0.4, prefill=False, terrain=True, d=3):
    """A water fountain: a jet from a nozzle, gravity, drag, falling onto uneven ground.

    Parameters
    ----------
    n : int
        Particles alive in the steady state (the emission rate is
        ``n / lifetime`` per second). With ``lifetime=inf`` the count grows
        without bound, ``n / 4`` per second.
    seed : int
        Seeds the emitter (and the terrain).
    dt : float
        Step in s.
    lifetime : float
        Seconds each drop lives: the jet's flight takes about 1.5 s, the rest
        is spent on the ground (where drops drain away).
    speed, spread : float
        Jet speed (m/s) and half-angle of the jet (degrees).
    drag : float
        Linear drag rate, 1/s.
    restitution, friction : float
        Of the ground.
    prefill : bool
        Start in the steady state (``n`` particles already on their way)
        rather than empty: what benchmarks at a fixed size want.
    terrain : bool
        An uneven height field (True) or a flat plane.
    d : {2, 3}
        Dimension.
    """
    d = V.integer(d, "d")
    if d not in (2, 3):
        raise ValueError(f"d must be 2 or 3, got {d}")
    n = V.integer(n, "n", minimum=0)
    if isinstance(lifetime, bool) or not (float(lifetime) > 0):  # inf is allowed: a growing count
        raise ValueError(f"lifetime must be > 0 (inf for drops that never drain), got {lifetime!r}")
    lifetime = float(lifetime)
    rate = n / lifetime if np.isfinite(lifetime) else n / 4.0
    nozzle = np.zeros(d)
    nozzle[-1] = 0.5
    emitter = PointEmitter(nozzle, rate=rate, speed=speed, speed_jitter=0.05, spread=spread,
                           mass=1e-3, lifetime=lifetime, lifetime_jitter=0.1 if np.isfinite(
                               lifetime) else 0.0, seed=seed)
    g = np.zeros(d)
    g[-1] = -G_EARTH
    extent = (-8.0, 8.0, -8.0, 8.0)[: 2 * (d - 1)]
    if terrain:
        h = terrain_heights(seed=seed + 1)
        ground = HeightField(h if d == 3 else h[h.shape[0] // 2], extent,
                             restitution=restitution, friction=friction)
    else:
        up = np.zeros(d)
        up[-1] = 1.0
        ground = Plane(up, -0.3, restitution=restitution, friction=friction)
    particles = ParticleSet.empty(d=d, capacity=max(16, int(1.2 * n)))
    if prefill and n:
        life = lifetime if np.isfinite(lifetime) else 4.0
        if terrain:
            def floor(pos):
                return ground.height(pos[:, :-1])
        else:
            def floor(pos):
                return np.full(len(pos), -0.3)
        particles.emit(*_spatially(*_ballistic_prefill(emitter, n, g, drag, life, floor)))
        emitter.reset()
    sim = Simulation(particles, forces=[Gravity(g), Drag(drag)], colliders=[ground],
                     emitters=[emitter], integrator="verlet", dt=dt)
    sim.meta = {"scene": "fountain", "steps": 600, "seed": seed, "n": n, "dt": dt,
                "lifetime": lifetime, "speed": speed, "spread": spread, "drag": drag,
                "prefill": bool(prefill), "terrain": bool(terrain), "d": d,
                "nozzle": nozzle.tolist()}
    return sim


def streams(*, n=6_000, seed=0, dt=1 / 120, speed=2.1, lifetime=3.0, restitution=0.6,
            friction=0.1):
    """Two particle streams hitting two cones (the paper's close-up).

    Two jets aim at two cones standing on a plane, one on each side. Under
    SLOD the scene's regions put one cone in a fine region and the other in
    a coarse one, so the coarse cone shows the unnatural bounces of big
    clusters and the fine one does not.

    Parameters
    ----------
    n : int
        Particles alive in the steady state (both streams together).
    seed : int
    dt, speed, lifetime : float
        Step (s), jet speed (m/s), particle lifetime (s).
    restitution, friction : float
        Of the cones and the floor.
    """
    n = V.integer(n, "n", minimum=0)
    rate = n / lifetime / 2
    cones = [
        Cone(apex=(-1.5, 0.0, 1.0), half_angle=35.0, height=1.0, restitution=restitution,
             friction=friction),
        Cone(apex=(1.5, 0.0, 1.0), half_angle=35.0, height=1.0, restitution=restitution,
             friction=friction),
    ]
    emitters = []
    for k, x in enumerate((-1.5, 1.5)):
        # launched from the left, 1.6 m above the tip: at 2.1 m/s along (3, 0, 1)
        # the stream falls ~1.25 m sideways onto the cone's tip
        src = np.array([x - 1.25, 0.0, 2.6])
        direction = np.array([3.0, 0.0, 1.0])
        emitters.append(PointEmitter(src, rate=rate, speed=speed, spread=3.0,
                                     direction=direction, mass=1e-3, lifetime=lifetime,
                                     seed=seed * 2 + k))
    floor = Plane((0, 0, 1), 0.0, restitution=restitution * 0.5, friction=0.5)
    sim = Simulation(ParticleSet.empty(d=3, capacity=max(16, int(1.2 * n))),
                     forces=[Gravity(), Drag(0.05)], colliders=[*cones, floor],
                     emitters=emitters, integrator="verlet", dt=dt)
    sim.meta = {"scene": "streams", "steps": 480, "seed": seed, "n": n, "dt": dt,
                "speed": speed, "lifetime": lifetime,
                "cones": [c.apex.tolist() for c in cones]}
    return sim


def smoke(*, n=20_000, seed=0, dt=1 / 30, lifetime=6.0, turbulence=2.0, wind=(0.8, 0.0, 0.0),
          buoyancy=1.5, prefill=False):
    """Smoke: a plume from a disk on the ground, buoyancy, wind and curl-noise turbulence.

    Parameters
    ----------
    n : int
        Particles alive in the steady state.
    seed : int
        Seeds the emitter, the gusts and the turbulence.
    dt, lifetime : float
        Step and particle lifetime in s.
    turbulence : float
        Amplitude of the turbulent acceleration, m/s^2.
    wind : sequence of 3 float
        Steady wind, m/s.
    buoyancy : float
        Upward acceleration at the ground, m/s^2, decaying with a 4 m scale height.
    prefill : bool
        Start with ``n`` particles spread up the plume (random ages) instead of empty.
    """
    n = V.integer(n, "n", minimum=0)
    lifetime = V.positive(lifetime, "lifetime")
    source = DiskEmitter((0.0, 0.0, 0.1), 0.6, rate=n / lifetime, speed=0.6, spread=20.0,
                         mass=1e-4, lifetime=lifetime, lifetime_jitter=0.2, seed=seed)
    forces = [
        Buoyancy(buoyancy, scale_height=4.0),
        Wind(wind, k=0.4, gust_amplitude=0.5, gust_period=3.0, seed=seed + 1),
        Turbulence(turbulence, scale=1.5, octaves=3, seed=seed + 2, time_scale=2.0),
        Drag(0.3),
    ]
    particles = ParticleSet.empty(d=3, capacity=max(16, int(1.2 * n)))
    if prefill and n:
        rng = np.random.default_rng(seed + 3)
        pos, vel, mass, life = source.sample(n)
        age = rng.uniform(0, lifetime, n)
        rise = 1.2 * age
        pos = pos + np.column_stack([0.8 * age, np.zeros(n), rise])
        pos += rng.normal(scale=0.15, size=pos.shape) * (1 + age)[:, None]
        pos[:, 2] = np.maximum(pos[:, 2], 0.0)
        particles.emit(*_spatially(pos, vel, mass, np.maximum(life - age, 1e-3)))
        source.reset()
    floor = Plane((0, 0, 1), 0.0, restitution=0.0, friction=0.5)
    sim = Simulation(particles, forces=forces, colliders=[floor], emitters=[source],
                     integrator="exact", dt=dt)
    sim.meta = {"scene": "smoke", "steps": 300, "seed": seed, "n": n, "dt": dt,
                "lifetime": lifetime, "turbulence": turbulence, "wind": list(wind),
                "buoyancy": buoyancy, "prefill": bool(prefill)}
    return sim


def galaxy(*, n=20_000, seed=0, dt=0.01, collide=True, theta=0.7, softening=0.05,
           method="auto", cluster_softening=0.5, cluster_self_gravity=1.0, jacobian_theta=1.0,
           workers=None):
    """A galaxy: one Plummer sphere in equilibrium, or two colliding ones (N-body units).

    Parameters
    ----------
    n : int
        Stars in all.
    seed : int
    dt : float
        Step in N-body time units (G = M = a = 1: the crossing time is about 2).
    collide : bool
        Two spheres of ``n / 2`` stars, 6 apart with impact parameter 1,
        approaching at 0.3 (well below the escape speed); else one sphere.
    theta, softening, method :
        Of :class:`slodpy.NBodyGravity` (Barnes-Hut opening angle, Plummer
        softening length, ``"auto"`` / ``"direct"`` / ``"barnes-hut"``).
    cluster_softening : float or None, default 0.5
        Under SLOD a cluster is softened by this fraction of its half breadth
        (:class:`slodpy.NBodyGravity`), so it pulls as an extended mass; no
        effect at full detail. None: clusters are point masses.
    cluster_self_gravity : float or None, default 1.0
        Under affine SLOD each cluster's members feel its own mass, as a
        homogeneous ball of this many half breadths
        (:class:`slodpy.NBodyGravity`); no effect at full detail. None:
        only the other bodies' tidal field.
    jacobian_theta : float or None, default 1.0
        Opening parameter of the tidal tensor's tree walk under affine SLOD
        (:class:`slodpy.NBodyGravity`); None: ``theta``.
    workers : int, optional
        Threads of the gravity kernel and the engine (all by default). The
        gravity kernel has no threading grain: on a shared machine whose other
        core is busy, each parallel region of a step on a few hundred cluster
        bodies waits for it (measured 45 ms instead of 1.2 ms, docs/benchmarks.md),
        so runs that compare SLOD with full detail there use one thread.
    """
    from slodpy.nbody import NBodyGravity, plummer_sphere

    n = V.integer(n, "n", minimum=0)
    if collide:
        p1, v1, m1 = plummer_sphere(n // 2, mass=0.5, a=1.0, seed=seed)
        p2, v2, m2 = plummer_sphere(n - n // 2, mass=0.5, a=1.0, seed=seed + 1)
        off = np.array([3.0, 0.5, 0.0])
        dv = np.array([0.15, 0.0, 0.0])
        pos = np.vstack([p1 - off, p2 + off])
        vel = np.vstack([v1 + dv, v2 - dv])
        mass = np.concatenate([m1, m2])
    else:
        pos, vel, mass = plummer_sphere(n, mass=1.0, a=1.0, seed=seed)
    particles = ParticleSet(*_spatially(pos, vel, mass)) if n else ParticleSet.empty(3)
    sim = Simulation(particles,
                     forces=[NBodyGravity(G=1.0, softening=softening, theta=theta,
                                          method=method, cluster_softening=cluster_softening,
                                          cluster_self_gravity=cluster_self_gravity,
                                          jacobian_theta=jacobian_theta, workers=workers)],
                     integrator="verlet", dt=dt, workers=workers)
    sim.meta = {"scene": "galaxy", "steps": 200, "seed": seed, "n": n, "dt": dt,
                "collide": bool(collide), "theta": theta, "softening": softening,
                "method": method, "cluster_softening": cluster_softening,
                "cluster_self_gravity": cluster_self_gravity, "jacobian_theta": jacobian_theta}
    return sim


_SCENES = {"fountain": fountain, "galaxy": galaxy, "smoke": smoke, "streams": streams}


def names() -> list[str]:
    """Names of the built-in scenes."""
    return sorted(_SCENES)


def build(name: str, **overrides) -> Simulation:
    """Build a scene by name.

    Parameters
    ----------
    name : str
        One of :func:`names`.
    **overrides
        Keyword parameters of the scene function (``n``, ``seed``, ``dt``...).

    Returns
    -------
    Simulation
        With ``sim.meta`` holding the scene name, parameters and default steps.
    """
    if name not in _SCENES:
        raise ValueError(f"unknown scene {name!r}; choose from {', '.join(names())}")
    fn = _SCENES[name]
    allowed = set(inspect.signature(fn).parameters)
    bad = sorted(set(overrides) - allowed)
    if bad:
        raise ValueError(f"scene {name!r} has no parameter {bad[0]!r}; "
                         f"it takes {', '.join(sorted(allowed))}")
    return fn(**overrides)


def configure_slod(sim, *, enabled=False, max_cluster_size=None, max_breadth=None,
                   velocity_ratio=None, relative_angle=None, target_fps=None):
    """Switch SLOD (and the frame-rate controller) on a built scene, as the CLI does.

    Parameters
    ----------
    sim : Simulation
        A scene from :func:`build`.
    enabled : bool or "auto"
        Use SLOD. The other arguments need it. ``"auto"``: an
        :class:`slodpy.slod.auto.AutoSLOD` with the scene's regions runs SLOD
        only where the measured costs say it pays (``sim.auto``; the
        controller, if any, acts only on its SLOD steps).
    max_cluster_size, max_breadth, velocity_ratio, relative_angle : optional
        Override the scene's SLOD parameters.
    target_fps : float, optional
        Hold this frame rate with a :class:`slodpy.slod.FrameRateController`.
    """
    given = {k: v for k, v in {"max_cluster_size": max_cluster_size, "max_breadth": max_breadth,
                               "velocity_ratio": velocity_ratio,
                               "relative_angle": relative_angle,
                               "target_fps": target_fps}.items() if v is not None}
    if not enabled:
        if given:
            flag = "--" + next(iter(given)).replace("_", "-")
            raise ValueError(f"{flag} needs --slod")
        return sim
    import dataclasses

    from slodpy.slod import BACKGROUND, FrameRateController

    meta = sim.meta
    fps = given.pop("target_fps", None)
    settings = _SLOD_DEFAULTS[meta["scene"]](meta, controlled=fps is not None)
    if given:
        settings.set_params(BACKGROUND, dataclasses.replace(settings.background, **given))
    ctrl = None if fps is None else FrameRateController(fps, mode="proportional",
                                                         **_CONTROLLER_DEFAULTS.get(
                                                             meta["scene"], {}))
    if enabled == "auto":
        from slodpy.slod.auto import AutoSLOD

        sim.auto = AutoSLOD(settings, controller=ctrl)
        sim._hooks.insert(0, sim.auto)  # before any recorder: it switches sim.slod
    else:
        sim.slod = settings
        if ctrl is not None:
            sim.add_hook(ctrl)
    meta["slod"] = "auto" if enabled == "auto" else True
    meta["target_fps"] = fps
    return sim


def scene_regions(name: str, meta: dict | None = None, *, controlled: bool = False):
    """The regions of interest a scene uses under SLOD, as a RegionSet.

    Parameters
    ----------
    name : str
        A scene name.
    meta : dict, optional
        ``sim.meta`` of the built scene (its defaults when omitted).
    controlled : bool, default False
        The regions a frame-rate controller starts from (``--target-fps``):
        where a scene's static defaults leave out a region the paper keeps at
        full detail (the smoke's source: without a controller it would cost
        more than SLOD saves), these have it, at full detail, and the
        controller coarsens it only as far as the budget needs.
    """
    if name not in _SLOD_DEFAULTS:
        raise ValueError(f"unknown scene {name!r}; choose from {', '.join(names())}")
    if not isinstance(controlled, bool):
        raise TypeError(f"controlled must be a bool, got {type(controlled).__name__}")
    if meta is None:
        meta = build(name, n=0).meta
    return _SLOD_DEFAULTS[name](meta, controlled=controlled)


def _fountain_regions(meta, controlled=False):
    from slodpy.slod import Box, Region, RegionSet, SLODParams, Sphere

    d = meta["d"]
    nozzle = np.asarray(meta["nozzle"])
    # background: drops in flight and at rest, grouped coarsely
    # (velocity tests tight: the jet's drops differ by up to 20 degrees in direction,
    # and a merge of such drops would bend their paths; see docs/benchmarks.md)
    rs = RegionSet(SLODParams(16, 0.25, velocity_ratio=0.9, relative_angle=5.0,
                              rest_speed=0.05))
    # the emitter problem: new drops must spread before they are clustered
    rs.add(Region(Sphere(nozzle, 0.8), SLODParams(1, 0.5), "nozzle", priority=1))
    # where the jet lands on the uneven ground: fine, so splashes stay natural
    splash_c = np.zeros(d)
    splash_half = np.full(d, 1.6)
    splash_half[-1] = 0.5
    rs.add(Region(Box(splash_c, splash_half), SLODParams(2, 0.15, velocity_ratio=0.8,
                                                         relative_angle=15.0), "splash"))
    return rs


def _streams_regions(meta, controlled=False):
    from slodpy.slod import Region, RegionSet, SLODParams, Sphere

    left, right = (np.asarray(c) for c in meta["cones"])
    rs = RegionSet(SLODParams(6, 0.25, velocity_ratio=0.7, relative_angle=20.0))
    # one cone at full detail: natural bounces
    rs.add(Region(Sphere(left - [0, 0, 0.4], 1.3), SLODParams(1, 0.25), "fine cone"))
    # the other coarse: big clusters bounce as one body, the paper's artefact
    rs.add(Region(Sphere(right - [0, 0, 0.4], 1.3), SLODParams(32, 0.6, velocity_ratio=0.3,
                                                               relative_angle=60.0),
                  "coarse cone"))
    return rs


def _smoke_regions(meta, controlled=False):
    from slodpy.slod import Box, Region, RegionSet, SLODParams

    # puffs of one eddy move together but not in step: tests of 0.3 / 60 degrees let
    # clusters of hundreds form (the tighter 0.8 / 15 kept a cluster per 2-4 particles,
    # slower than full detail); the fidelity tables (docs/benchmarks.md) measured these
    background = SLODParams(512, 1.0, velocity_ratio=0.3, relative_angle=60.0,
                            rest_speed=0.1)
    rs = RegionSet(background)
    # the source. Under a frame-rate controller it is a region that starts at full
    # detail, as the paper has it for emitters, and the controller coarsens it only as
    # far as the budget needs (its detail stage). Without one there is no source region,
    # so that --slod alone pays: at full detail the source kept a seventh of the
    # particles as singletons and --slod took 1.5-1.8x full detail's step, and even a
    # region with the background's limits costs the reinsertion of every cluster that
    # crosses its box (benchmarks/results/smoke_source.json, docs/benchmarks.md)
    if controlled:
        rs.add(Region(Box((0.0, 0.0, 0.4), (1.0, 1.0, 0.5)), SLODParams(1, 0.4), "source"))
    return rs


def _galaxy_regions(meta, controlled=False):
    from slodpy.slod import RegionSet, SLODParams

    # Stars in one cell of a virialised system move every which way, so the
    # velocity tests are off (ratio 0.01, angle 180): clusters are set by size
    # and breadth alone, and their internal motion is frozen while clustered;
    # the speed-against-error tables measure what that costs. No mass bins
    # (every star weighs the same).
    # K = 2048, B = 2 (affine motion): at 3e4 stars a position error of a third of the
    # ballistic baseline's and about 1e3 bodies (docs/benchmarks.md, "Controller"); the
    # frame-rate controller refines it down to a breadth of 0.5 when the budget allows
    return RegionSet(SLODParams(2048, 2.0, velocity_ratio=0.01, relative_angle=180.0,
                                mass_ratio=float("inf")))


#: Frame-rate controller options per scene (bounds of the relaxation, detail floor).
_CONTROLLER_DEFAULTS = {
    # the source starts at full detail under the controller. Under a tight budget the
    # controller may coarsen it as far as the background (1024) and then give up the
    # affine motion for drift and rigid: at 1e6, with the source held at K=4, tens of
    # thousands of clusters of 2-4 churned through maintenance and SLOD stayed slower
    # than full detail (docs/benchmarks.md, "Frame-rate budgets"). The motion goes back
    # first, then the source, when the budget allows
    "smoke": {"detail_floor": 1024, "motion_floor": "rigid"},
    # up to the coarsest setting of the fidelity runs (K=8192, B=4: still well under the
    # ballistic error with the affine motion); at 1e6 stars a budget of 1/20 of full
    # detail saturated K=4096, B=3 late in the collision (ctrl_galaxy.json of fc02da1)
    "galaxy": {"bounds": {"max_breadth": (0.5, 4.0), "max_cluster_size": (1, 8192)}},
}

_SLOD_DEFAULTS = {
    "fountain": _fountain_regions,
    "galaxy": _galaxy_regions,
    "streams": _streams_regions,
    "smoke": _smoke_regions,
}
