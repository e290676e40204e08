"""SLODLayer: the SLOD step around the dynamics engine."""

from __future__ import annotations

import math
import time

import numpy as np

from slodpy.colliders import Plane
from slodpy.integrate import BodySet, fold_affine
from slodpy.particles import ParticleSet
from slodpy.slod.index import ClusterIndex
from slodpy.slod.params import SLODParams

__all__ = ["SLODLayer"]

_PARALLEL_MIN = 500_000
# the drift and affine members' passes do 2-4x the work per row of the rigid one
_PARALLEL_MIN_FOLLOW = 200_000
_NO_JAC = {2: np.zeros((1, 2, 2)), 3: np.zeros((1, 3, 3))}
# the engine's cache is carried over a regrouping only from this many clusters up: the
# carry's own bookkeeping (matching the slots, the new sizes: ~0.5 ms at a few thousand
# clusters, by hand on the galaxy) costs more than a fresh evaluation of fewer bodies
_CARRY_MIN_BODIES = 1024


def _drag_coefficients(k, dt):
    """``(exp(-k dt), (1 - exp(-k dt)) / k, (dt - f1) / k)``, accurate for any k dt >= 0.

    The limits at k = 0 are ``(1, dt, dt^2 / 2)``; for small ``k dt`` the last term
    is taken from its series, since ``dt - f1`` cancels.
    """
    x = k * dt
    if x < 1e-4:
        f1 = dt * (1.0 - x / 2.0 + x * x / 6.0)
        f2 = dt * dt * (0.5 - x / 6.0 + x * x / 24.0)
        return 1.0 - x + x * x / 2.0 - x ** 3 / 6.0, f1, f2
    e = math.exp(-x)
    f1 = -math.expm1(-x) / k
    return e, f1, (dt - f1) / k


def _split_settings(settings):
    """``(region-0 params, RegionSet or None)`` of SLODParams or a RegionSet."""
    from slodpy.slod.regions import RegionSet

    if isinstance(settings, SLODParams):
        return settings, None
    if isinstance(settings, RegionSet):
        return settings.background, settings
    raise TypeError(f"slod settings must be SLODParams or RegionSet, got {type(settings).__name__}")


def _boxes_may_touch(col, lo, hi):
    """Bool (m,): may a point of box ``[lo, hi]`` be inside ``col``? None if unknown."""
    test = getattr(col, "boxes_may_touch", None)
    if test is not None:
        return np.asarray(test(lo, hi), dtype=bool)
    if isinstance(col, Plane):
        n = col.normal
        low = np.where(n >= 0, lo * n, hi * n).sum(axis=1)  # min of n.x over the box
        scale = np.abs(lo).max(initial=0.0) + np.abs(hi).max(initial=0.0) + abs(col.offset)
        return low < col.offset + 1e-9 * (1.0 + scale)
    return None


class SLODLayer:
    """Steps the clusters of a ParticleSet as bodies and moves their members along.

    Parameters
    ----------
    settings : SLODParams or RegionSet
        The limits in force: one set for all of space, or a RegionSet whose
        regions (ids 1, 2, ...) carry their own limits and, being part of the
        cell key, their own grid and trees; region 0 is the background.
    particles : ParticleSet
        The live particle set (the layer follows its emissions and deaths
        through :meth:`on_emit` and :meth:`on_kill`).
    dt : float, optional
        The step in seconds, for the merge hold of drift and affine motion
        (``SLODParams.hold_steps``) during the initial clustering; each
        :meth:`step` sets it from its own ``dt``.

    Attributes
    ----------
    index : ClusterIndex
        The live clusters.
    timings : dict
        Seconds the last :meth:`step` spent in each phase: ``reduce`` (the
        CoM reduce when due, see ``SLODParams.com_refresh``, and the gather),
        ``jacobian`` (the cluster sizes of sized forces and, with affine
        motion, the Jacobians at the centres of mass), ``engine``,
        ``scatter``, ``colliders``, ``maintain`` (with the periodic reorder of
        ``SLODParams.reorder_every``; for benchmarks; ``reduce + scatter +
        maintain`` is the SLOD bookkeeping), ``carry`` (the engine's cached
        acceleration carried over the regrouping, when it was: see
        :meth:`slodpy.integrate.Engine.carry_cache`).
    """

    # a declined carry of the last step, for :meth:`settle` (class default: a layer
    # restored from a checkpoint, which does not store it)
    _declined = None

    def __init__(self, settings, particles, dt=None):
        if not isinstance(particles, ParticleSet):
            raise TypeError("particles must be a ParticleSet")
        params, regions = _split_settings(settings)
        self.particles = particles
        p = particles
        self._settings = settings
        self._regions = regions
        self.index = ClusterIndex(params, p.d)
        self._dt = None if dt is None else float(dt)
        self._set_hold()
        if regions is not None:
            self.index.configure_regions(regions.params_by_id(), p.pos, p.vel, p.mass)
        p._take_written()  # clustered from the state as it is now: nothing to catch up
        self.index.add(0, p.n, p.pos, p.vel, p.mass, self._assign(p.pos))
        self.index.take_counts()  # the initial clustering is not a step's work
        self.timings: dict = {}
        self._since_refresh = 0
        self._steps = 0

    def _set_hold(self):
        dt = self._dt or 0.0
        self.index._core.hold_time = self.params.hold * dt

    @property
    def settings(self):
        """The settings in force (SLODParams, or the RegionSet given)."""
        return self._settings

    @property
    def params(self) -> SLODParams:
        """The SLODParams of region 0 (the background of a RegionSet)."""
        return self.index.params

    def _assign(self, points):
        if self._regions is None or len(points) == 0:
            return None
        return self._regions.assign(points)

    def configure(self, settings) -> None:
        """Change the parameters while running (incremental, not a rebuild).

        A RegionSet (the same object changed in place, or a new one, with
        more or fewer regions than before) installs every region's limits
        and moves the clusters to the regions their centres of mass are in
        now.

        Transactional: everything that can fail (the type of ``settings``,
        every region's parameters, the region of every cluster) is worked out
        before anything is changed, so a ValueError or TypeError leaves the
        settings, the limits and every cluster's region as they were. (Rows
        written by ``ParticleSet.set_state`` are re-clustered first, as the
        next step would have done: :meth:`sync_writes`.)

        Notes
        -----
        The compiled tables keep one row per region id ever seen (ids are
        never reused). A RegionSet with fewer ids than the tables leaves the
        surplus rows as they were; no cluster can be in them afterwards,
        since every cluster is placed by the new set's ``assign``.
        """
        params, regions = _split_settings(settings)
        self.sync_writes()
        p = self.particles
        idx = self.index
        old = idx.region_params
        table = [params] if regions is None else list(regions.params_by_id())
        for r, prm in enumerate(table):
            if not isinstance(prm, SLODParams):
                raise TypeError(f"settings: region {r}'s parameters must be SLODParams, "
                                f"got {type(prm).__name__}")
        if regions is not None and regions.d is not None and regions.d != p.d:
            raise ValueError(f"settings: the RegionSet is {regions.d}-D, the particles "
                             f"{p.d}-D")
        if len(table) < len(old):  # surplus ids keep their rows (no cluster will use them)
            table += old[len(table):] if regions is not None else [params] * (len(old) - 1)
        if regions is not None and idx.n_clusters:  # the set must be able to place them
            self._region_ids(regions)
        # nothing changed so far; from here on nothing raises on valid input
        self._settings = settings
        self._regions = regions
        idx.configure_regions(table, p.pos, p.vel, p.mass)
        self._set_hold()
        if idx.n_clusters:  # (the new limits may have split or merged some)
            rid = (np.zeros(idx.n_clusters, dtype=np.int64) if regions is None
                   else self._region_ids(regions))
            idx.set_regions(rid, p.pos, p.vel, p.mass)

    def _region_ids(self, regions):
        """Region id of every cluster's centre of mass under ``regions``, checked."""
        idx = self.index
        rid = np.asarray(regions.assign(idx.com_pos))
        if rid.shape != (idx.n_clusters,) or rid.dtype.kind not in "iu" or (
                rid.size and (rid.min() < 0 or rid.max() >= regions.n_ids)):
            raise ValueError("settings: the RegionSet assigned an unknown region id")
        return rid.astype(np.int64, copy=False)

    def sync_writes(self) -> int:
        """Re-cluster the particles written by ``ParticleSet.set_state`` since the last call.

        Each written particle leaves its cluster as a singleton (the rest of
        the cluster is recomputed from its members as they are now) and is
        reinserted; it may merge again from the next maintenance on. Costs
        O(rows written + members of their clusters), nothing when nobody
        wrote. :meth:`step` and :meth:`configure` call it first.

        Returns
        -------
        int
            Particles re-clustered.
        """
        p = self.particles
        rows, mass_written = p._take_written()
        if rows is not None and rows.size == 0:
            return 0
        pos, vel, mass = p.pos, p.vel, p.mass
        if rows is None:
            rows = np.arange(p.n, dtype=np.int64)
        if rows.size == 0:
            return 0
        hit = np.zeros(p.n, dtype=np.uint8)
        hit[rows] = 1
        core = self.index._core
        core.split_hits(rows, hit, pos, vel, mass)
        if mass_written:
            # a singleton's new mass may belong in another mass bin, which the split does
            # not look at: reinsert every cluster (O(clusters), only after mass writes)
            core.evict_all()
        if self._regions is not None:
            # the written may have crossed into another region: place every cluster again
            order = self.index.order
            core.set_regions(order, self._regions.assign(self.index.com_pos))
        core.maintain(pos, vel, mass)
        return int(rows.size)

    def on_emit(self, rows: slice) -> None:
        """Cluster the particles just emitted at ``rows`` of the ParticleSet."""
        p = self.particles
        self.index.add(rows.start, rows.stop, p.pos, p.vel, p.mass, self._assign(p.pos[rows]))

    def on_kill(self, removal) -> None:
        """Follow ``ParticleSet.kill``: ``removal`` is the :class:`Removal` it returned."""
        p = self.particles
        self.index.kill(removal, p.pos, p.vel, p.mass)

    def log_series(self, step) -> dict:
        """Per-step rows for the log: the regions' shapes and limits (empty without regions)."""
        return {} if self._regions is None else self._regions.log_rows(step)

    @staticmethod
    def _collide_members(core, col, pos, vel, order) -> np.ndarray:
        """Apply ``col`` to the particles; return the rows it corrected (int64, any order).

        Only the members of clusters whose bounding box may reach the collider
        are tested when the collider can tell (``Plane``, or any collider with
        a ``boxes_may_touch(lo, hi)`` method); otherwise every particle is.
        ``order`` holds the alive slots: the boxes are tested for those only
        (the slot range may be many times larger after churn).
        """
        lo, hi = core.slot_bounds()
        touch = _boxes_may_touch(col, lo[order], hi[order])
        if touch is None:
            return np.flatnonzero(col.collide(pos, vel)).astype(np.int64, copy=False)
        if not touch.any():
            return np.zeros(0, dtype=np.int64)
        may = np.zeros(lo.shape[0], dtype=np.uint8)
        may[order[touch]] = 1
        rows = core.members_of(may)
        return rows[col.collide_rows(pos, vel, rows)]

    @staticmethod
    def _body_size(engine, core, order):
        """Half breadth of every cluster (m, cluster order) if a force models extended
        bodies, else None (singletons: 0)."""
        if not any(getattr(f, "sized_bodies", False) for f in engine.forces):
            return None
        return core.half_breadths(np.ascontiguousarray(order, dtype=np.int64))

    def _carry(self, engine, core, key, new_key, order, com_pos, com_vel, com_mass, size, t):
        """Carry the engine's cached closing acceleration over this step's regrouping.

        The clusters of slot ``order`` were evaluated at ``com_pos`` (after the
        engine step) with sizes ``size``; the next step's bodies are the slots
        of the index's order now, at their stored centres of mass. A slot in
        both with the same mass and centre of mass (bit for bit) is kept; the
        rest are new (see :meth:`slodpy.integrate.Engine.carry_cache`).
        """
        p = self.particles
        new_order = self.index.order
        m = new_order.size
        pos, vel, mass = p._state()
        npos = np.empty((m, p.d))
        nvel = np.empty((m, p.d))
        nmass = np.empty(m)
        core.reduce_into(pos, vel, mass, new_order, npos, nvel, nmass, False, 1)
        new = BodySet(npos, nvel, nmass, self._body_size(engine, core, new_order))
        # each new cluster's row in the old order, by its slot (-1: a slot not stepped)
        where = np.full(max(int(order.max(initial=-1)), int(new_order.max(initial=-1))) + 1, -1,
                        dtype=np.int64)
        where[order] = np.arange(order.size)
        io = where[new_order]
        inew = np.flatnonzero(io >= 0)
        io = io[inew]
        same = (com_mass[io] == nmass[inew]) & (com_pos[io] == npos[inew]).all(axis=1)
        if engine.carry_cache(key, new_key, BodySet(com_pos, com_vel, com_mass, size), new,
                              io[same], inew[same], t):
            return True
        # declined: the next step evaluates afresh at these bodies, unless :meth:`settle`
        # finds nothing changed them and evaluates ahead
        self._declined = (new_key, new, t)
        return False

    def settle(self, engine, static) -> bool:
        """End of a step: evaluate a declined carry's force now rather than in the next step.

        When this step's regrouping was too large to carry the engine's cache
        over (:meth:`slodpy.integrate.Engine.carry_cache` declined), the next
        step's opening kick would evaluate every cluster's force, and that
        step would do two evaluations. If nothing will change the bodies
        before it (``static``: no emitter; and no death since the regrouping,
        the index's version says), the same evaluation is made now, of the
        same bodies at the same time (:meth:`slodpy.integrate.Engine.prime_cache`,
        the same bits), so the cost falls in the step that regrouped. Not
        before a step that refreshes the centres of mass
        (:attr:`SLODParams.com_refresh`): those move by rounding, and that
        step evaluates at the refreshed ones.

        Parameters
        ----------
        engine : Engine
            The engine the next step will use.
        static : bool
            Whether the caller expects no emission before the next step (a
            write or a change of the settings in between makes the evaluation
            ahead go unused: the next step evaluates afresh, as it would have).

        Returns
        -------
        bool
            Whether the force was evaluated ahead.
        """
        declined, self._declined = self._declined, None
        if declined is None or not static:
            return False
        key, bodies, t = declined
        core = self.index._core
        if key != ("slod", id(core), core.version) or \
                self._since_refresh + 1 >= self.params.com_refresh:
            return False
        return engine.prime_cache(key, bodies, t)

    @staticmethod
    def _linearise(engine, core, order, com_pos, com_vel, com_mass, size, t, dt):
        """Jacobians at the centres of mass of the clusters with more than one member.

        Returns ``jx`` (m, d, d) and ``jv`` (m, d, d, or None when no force
        depends on velocity) in cluster order (zero for singletons, which are
        assigned their engine state) and the exact-drag coefficients
        ``(e, f1, f2)`` of the folded rate k.
        """
        m, d = com_pos.shape
        jx = np.zeros((m, d, d))
        jv = None
        multi = core.counts_in(order) > 1
        sel = np.flatnonzero(multi)
        k = 0.0
        if sel.size:
            jxs, jvs, k = engine.jacobian(com_pos[sel], com_vel[sel], com_mass[sel], t,
                                          None if size is None else size[sel])
            jx[sel] = jxs
            if jvs is not None:
                jv = np.zeros((m, d, d))
                jv[sel] = jvs
        else:
            k = fold_affine(engine.forces, d)[1]
        return jx, jv, _drag_coefficients(k, dt)

    def step(self, engine, t, dt) -> dict:
        """One SLOD step: CoM reduce, engine step of the clusters, scatter, colliders, maintenance.

        The members follow their cluster as ``SLODParams.motion`` says (rigid,
        drift, affine; with affine the Jacobians at the centres of mass of the
        clusters with more than one member are taken before the engine
        step). Forces that model extended bodies (``Force.sized_bodies``) get
        each cluster's half breadth as its ``body_size``.

        Colliders act twice. The engine applies them to the clusters as
        bodies (a cluster's CoM bounces, resting clusters stay at rest on a
        surface), and after the scatter every collider corrects the
        particles that still ended inside it; each such particle is split
        off its cluster as a singleton, which neither seeks nor accepts
        merges during this step's maintenance. So no particle ends a step
        inside a collider, at any detail.

        Returns
        -------
        dict
            ``n_entities`` (clusters stepped), ``n_collisions`` (clusters the
            engine's colliders corrected plus particles corrected after the
            scatter), ``n_clusters`` (after maintenance),
            ``n_moves``, ``n_merges``, ``n_splits``, ``n_inserts``, ``n_candidates`` (since the
            previous step returned, so emissions and deaths between steps are
            counted in the next step), ``max_cluster_size``, ``max_breadth``.
        """
        p = self.particles
        idx = self.index
        core = idx._core
        self._declined = None
        if self._dt != dt:
            self._dt = float(dt)
            self._set_hold()
        self.sync_writes()
        pos, vel, mass = p._state()
        clock = time.perf_counter
        t0 = clock()
        order = idx.order
        key = ("slod", id(core), core.version)
        com_pos = np.empty((order.size, p.d))
        com_vel = np.empty((order.size, p.d))
        com_mass = np.empty(order.size)
        self._since_refresh += 1
        refresh = self._since_refresh >= self.params.com_refresh
        if refresh:
            self._since_refresh = 0
        # the refresh reads every row, as the scatter does: threads on the same grain
        core.reduce_into(pos, vel, mass, order, com_pos, com_vel, com_mass, refresh,
                         engine.nthreads if p.n >= _PARALLEL_MIN else 1)
        t_reduce = clock()
        motion = self.params.motion
        size = self._body_size(engine, core, order)
        if motion == "affine":
            jx, jv, coef = self._linearise(engine, core, order, com_pos, com_vel, com_mass,
                                           size, t, dt)
        t1 = clock()
        hit_clusters = engine.step(com_pos, com_vel, com_mass, t, dt, cache_key=key,
                                   body_size=size)
        if not (np.isfinite(com_pos).all() and np.isfinite(com_vel).all()):
            # refused before any particle moves: the index's grid never sees NaN or inf
            raise ValueError("the engine step made a non-finite cluster position or velocity "
                             "(a force, dt or speed too large for the scale of the system); "
                             "the particles are left as they were before the step")
        t2 = clock()
        # threads only pay off on big sets (the result does not depend on the count);
        # the members' passes of drift and affine touch more per member: a higher grain
        grain = _PARALLEL_MIN if motion == "rigid" else _PARALLEL_MIN_FOLLOW
        nthreads = engine.nthreads if p.n >= grain else 1
        if motion == "rigid":
            core.scatter(order, com_pos, com_vel, pos, vel, nthreads)
        elif motion == "drift":
            core.scatter_motion(order, com_pos, com_vel, pos, vel, 1, dt, 1.0, dt,
                                0.5 * dt * dt, _NO_JAC[p.d], _NO_JAC[p.d], False, nthreads)
        else:
            core.scatter_motion(order, com_pos, com_vel, pos, vel, 2, dt, *coef, jx,
                                _NO_JAC[p.d] if jv is None else jv, jv is not None, nthreads)
        t3 = clock()
        n_coll = int(np.count_nonzero(hit_clusters))
        if engine.colliders:
            # members a cluster-level bounce did not keep out: correct and split them off
            hits = np.concatenate([self._collide_members(core, col, pos, vel, order)
                                   for col in engine.colliders])
            if hits.size:
                hit = np.zeros(p.n, dtype=np.uint8)  # only when some particle was corrected
                hit[hits] = 1
                hits = np.flatnonzero(hit).astype(np.int64, copy=False)
                n_coll += int(hits.size)
                core.split_hits(hits, hit, pos, vel, mass)
        if self._regions is not None and order.size:
            core.set_regions(order, self._regions.assign(com_pos))
        t4 = clock()
        core.maintain(pos, vel, mass)
        every = self.params.reorder_every
        self._steps += 1
        if every and self._steps % every == 0 and p.n:
            # members together in memory again (deaths and emissions scatter them)
            rows = idx.member_order()
            p.permute(rows)
            idx.permute(rows)
        t5 = clock()
        new_key = ("slod", id(core), core.version)
        if new_key != key and order.size >= _CARRY_MIN_BODIES and engine.carries_cache(key):
            # regrouped: the next step's opening kick would evaluate every cluster again
            self._carry(engine, core, key, new_key, order, com_pos, com_vel, com_mass, size,
                        t + dt)
        t6 = clock()
        self.timings = {"reduce": t_reduce - t0, "jacobian": t1 - t_reduce, "engine": t2 - t1,
                        "scatter": t3 - t2, "colliders": t4 - t3, "maintain": t5 - t4,
                        "carry": t6 - t5}
        stats = {"n_entities": int(order.size), "n_collisions": n_coll,
                 "n_clusters": idx.n_clusters}
        stats.update(idx.take_counts())
        stats["max_cluster_size"] = self.params.max_cluster_size
        stats["max_breadth"] = self.params.max_breadth
        return stats
