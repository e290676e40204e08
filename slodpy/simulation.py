"""The step loop: emit, step the bodies (particles or clusters), age and kill, report."""

from __future__ import annotations

import time

import numpy as np

from slodpy import _validate as V
from slodpy.colliders import Collider
from slodpy.forces import Force
from slodpy.integrate import INTEGRATORS, Engine
from slodpy.particles import ParticleSet

__all__ = ["Simulation", "CostModelClock", "STAT_NAMES"]

#: Per-step statistics every run reports (SLOD runs add their own, see slodpy.slod).
STAT_NAMES = (
    "step",          # index of the step just taken (1-based)
    "time",          # simulated seconds at the end of the step
    "wall_time",     # seconds the step took on the clock
    "n_particles",   # alive particles after the step
    "n_entities",    # bodies the engine stepped (clusters in SLOD, particles at full detail)
    "n_emitted",     # particles emitted this step
    "n_killed",      # particles removed this step (expired)
    "n_collisions",  # bodies a collider corrected this step
)


class CostModelClock:
    """A deterministic clock whose time advances by a cost model of each step.

    ``wall_time = a * n_entities + b * n_particles + c`` seconds per step, so
    frame-rate controllers can be tested without real timing.

    Parameters
    ----------
    a : float
        Seconds per body the engine steps.
    b : float
        Seconds per alive particle (bookkeeping).
    c : float
        Fixed seconds per step.
    """

    def __init__(self, a=1e-6, b=0.0, c=0.0):
        self.a = V.positive(a, "a", allow_zero=True)
        self.b = V.positive(b, "b", allow_zero=True)
        self.c = V.positive(c, "c", allow_zero=True)
        self.now = 0.0

    def __call__(self) -> float:
        return self.now

    def account(self, n_entities: int, n_particles: int) -> None:
        """Charge one step of the given size to the clock."""
        self.now += self.a * n_entities + self.b * n_particles + self.c


class Simulation:
    """A particle system advanced in fixed steps, at full detail or under SLOD.

    Parameters
    ----------
    particles : ParticleSet
        Initial particles; ``sim.particles`` is this live set afterwards.
    forces : sequence of Force
        Forces (per unit mass), see :mod:`slodpy.forces`.
    colliders : sequence of Collider
        See :mod:`slodpy.colliders`.
    emitters : sequence of Emitter
        See :mod:`slodpy.emitters`.
    integrator : {"verlet", "euler", "exact"}
        See :class:`slodpy.integrate.Engine`.
    dt : float
        Step in seconds, > 0.
    clock : callable, optional
        Returns seconds (``time.perf_counter`` by default). If it has an
        ``account(n_entities, n_particles)`` method (:class:`CostModelClock`)
        that is called once per step before the closing reading.
    slod : SLODParams, RegionSet, "auto" or AutoSLOD, optional
        Switch on Simulation Level of Detail (see :mod:`slodpy.slod`).
        ``"auto"``: SLOD only where measured costs say it pays, full detail
        elsewhere (:class:`slodpy.slod.auto.AutoSLOD` with its default
        settings, registered as the first hook and kept as ``sim.auto``); pass
        an ``AutoSLOD(settings)`` to give it the settings to try.
    workers : int, optional
        Threads for every compiled kernel of a step (all available by
        default): the integrator, forces (turbulence, n-body), colliders and
        SLOD's passes. Results do not depend on it.

    Attributes
    ----------
    particles : ParticleSet
    t : float
        Simulated seconds so far.
    step_count : int
    stats : dict
        Statistics of the last step (names in :data:`STAT_NAMES`).
    """

    def __init__(self, particles, forces=(), colliders=(), emitters=(), integrator="verlet",
                 dt=1 / 60, clock=None, slod=None, workers=None):
        if not isinstance(particles, ParticleSet):
            raise TypeError(f"particles must be a ParticleSet, got {type(particles).__name__}")
        forces = list(forces)
        for i, f in enumerate(forces):
            if not isinstance(f, Force):
                raise TypeError(f"forces[{i}] must be a Force, got {type(f).__name__}")
        colliders = list(colliders)
        for i, c in enumerate(colliders):
            if not isinstance(c, Collider):
                raise TypeError(f"colliders[{i}] must be a Collider, got {type(c).__name__}")
        if integrator not in INTEGRATORS:
            raise ValueError(f"integrator must be one of {INTEGRATORS}, got {integrator!r}")
        self.dt = V.positive(dt, "dt")
        if clock is not None and not callable(clock):
            raise TypeError("clock must be callable, returning seconds")
        self.particles = particles
        self.engine = Engine(forces, colliders, integrator, workers=workers)
        self.emitters = list(emitters)
        for i, e in enumerate(self.emitters):
            if not hasattr(e, "generate"):
                raise TypeError(f"emitters[{i}] must be an Emitter, got {type(e).__name__}")
        self.clock = time.perf_counter if clock is None else clock
        self.t = 0.0
        self.step_count = 0
        self.stats: dict = {}
        self._hooks = []
        self._version = 0  # changes whenever the set of bodies changes
        self._writes_seen = particles.write_count
        self._slod = None
        self.auto = None
        if isinstance(slod, str) or hasattr(slod, "decisions"):
            from slodpy.slod.auto import AutoSLOD

            if isinstance(slod, str) and slod != "auto":
                raise ValueError(f"slod must be SLODParams, a RegionSet or 'auto', got {slod!r}")
            self.auto = AutoSLOD() if isinstance(slod, str) else slod
            self.add_hook(self.auto)  # it starts with a full-detail probe
        elif slod is not None:
            self.slod = slod

    # -- configuration -------------------------------------------------------
    @property
    def forces(self):
        return self.engine.forces

    @property
    def colliders(self):
        return self.engine.colliders

    @property
    def slod(self):
        """The SLOD settings in force (SLODParams or RegionSet), or None at full detail.

        Assigning new settings while running takes effect through the
        incremental maintenance of the clusters, not a rebuild.
        """
        return None if self._slod is None else self._slod.settings

    @slod.setter
    def slod(self, settings):
        from slodpy.slod import SLODLayer

        if settings is None:
            self._slod = None
        elif self._slod is None:
            self._slod = SLODLayer(settings, self.particles, dt=self.dt)
        else:
            self._slod.configure(settings)
        self._version += 1

    @property
    def clusters(self):
        """The live ClusterIndex under SLOD (None at full detail)."""
        return None if self._slod is None else self._slod.index

    def log_series(self) -> dict:
        """Per-step arrays for the log besides the scalar stats (region shapes under SLOD)."""
        if self._slod is None:
            return {}
        rows = getattr(self._slod, "log_series", None)
        return {} if rows is None else rows(self.step_count)

    def add_hook(self, hook) -> None:
        """Call ``hook(sim, stats)`` after every step (a Recorder, a controller...)."""
        if not callable(hook):
            raise TypeError("hook must be callable as hook(sim, stats)")
        self._hooks.append(hook)

    # -- stepping -------------------------------------------------------------
    def step(self) -> dict:
        """Advance one step of ``dt`` seconds; return this step's statistics.

        Every compiled kernel the step runs (integrator, forces, colliders,
        SLOD's passes) uses at most ``workers`` threads.
        """
        with V.thread_cap(self.engine.nthreads):
            return self._step()

    def _step(self) -> dict:
        p = self.particles
        t0 = self.clock()
        n_emitted = 0
        for em in self.emitters:
            batch = em.generate(self.t, self.dt)
            if batch is not None and len(batch[0]):
                rows = p.emit(*batch)
                n_emitted += rows.stop - rows.start
                if self._slod is not None:
                    self._slod.on_emit(rows)
        if n_emitted:
            self._version += 1
        extra = {}
        if p.write_count != self._writes_seen:  # set_state between steps: new body state
            self._writes_seen = p.write_count
            self._version += 1
        if self._slod is None:
            pos, vel, mass = p._state()
            hit = self.engine.step(pos, vel, mass, self.t, self.dt, cache_key=self._version)
            n_entities = p.n
            n_coll = int(np.count_nonzero(hit))
        else:
            extra = self._slod.step(self.engine, self.t, self.dt)
            n_entities = extra.pop("n_entities")
            n_coll = extra.pop("n_collisions")
        p.advance(self.dt)
        n_killed = 0
        dead = p.expired_rows()  # O(1) unless someone may be due
        n_killed = int(dead.size)
        if n_killed:
            removal = p.kill(dead)  # swap-remove: O(dead)
            self._version += 1
            if self._slod is not None:
                self._slod.on_kill(removal)
        if self._slod is not None:
            # a carry declined this step: its fresh force now, if nothing will change the
            # bodies before the next step (no emitter; deaths the layer sees by version)
            self._slod.settle(self.engine, static=not self.emitters)
            self._version += 1  # clusters may have regrouped: a new body set
            extra["n_clusters"] = self._slod.index.n_clusters  # after this step's deaths
        self.t += self.dt
        self.step_count += 1
        account = getattr(self.clock, "account", None)
        if account is not None:
            account(n_entities, p.n)
        wall = self.clock() - t0
        stats = {
            "step": self.step_count,
            "time": self.t,
            "wall_time": wall,
            "n_particles": p.n,
            "n_entities": n_entities,
            "n_emitted": n_emitted,
            "n_killed": n_killed,
            "n_collisions": n_coll,
        }
        stats.update(extra)
        self.stats = stats
        for hook in self._hooks:
            hook(self, stats)
        return stats

    def save(self, path) -> None:
        """Write a checkpoint: :func:`slodpy.load` continues it bit for bit.

        One HDF5 file of plain arrays and a JSON document (no pickles): the
        particles, clock, engine, emitters, SLOD clusters and regions and the
        controllers; see :mod:`slodpy.checkpoint` for what is stored and the
        rule for objects of user-defined classes.

        Parameters
        ----------
        path : str or os.PathLike
            File to create (replaced if it exists).
        """
        from slodpy.checkpoint import save

        save(self, path)

    def run(self, n_steps, progress=None) -> list[dict]:
        """Take ``n_steps`` steps; return their statistics.

        Parameters
        ----------
        n_steps : int
            Steps to take, >= 0.
        progress : bool, optional
            Show a progress bar (by default only when stderr is a terminal;
            never when ``SLODPY_NO_PROGRESS`` is set).
        """
        from tqdm.auto import tqdm

        n_steps = V.integer(n_steps, "n_steps", minimum=0)
        progress = V.show_progress(progress)
        out = []
        with tqdm(total=n_steps, disable=not progress, unit="step", desc="simulate") as bar:
            for _ in range(n_steps):
                s = self.step()
                out.append(s)
                bar.update(1)
                bar.set_postfix(n=s["n_particles"], bodies=s["n_entities"], refresh=False)
        return out
