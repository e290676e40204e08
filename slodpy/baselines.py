"""Baselines: what a run scores by doing nothing clever, computed by the same simulation code.

An error of SLOD against full detail means little on its own. Three
baselines say what it is worth, and each is a :class:`slodpy.Simulation`
built from the same scene (same seed, same emitters, same particle ids, the
same step loop with its emission, ageing and deaths):

``frozen``
    Nothing moves: no force, no collider, and every particle keeps the
    position it started at or was emitted at (its velocity in the engine is
    zero). Snapshots report the velocity it started or was emitted with, the
    state a viewer would see if the simulation were not stepped at all.
``ballistic``
    Every particle moves in a straight line with its own velocity: no force,
    no collider, the scene's integrator (with no force every integrator moves
    ``x += v dt`` exactly).
``floor`` (the resolution floor)
    Full detail against full detail from a start no viewer could tell
    apart: positions moved by ``perturbation`` (1e-9) of the scene size in
    random directions (``floor="perturb"``, for chaotic scenes: the galaxy),
    or particles and emitters of another seed with the reference's forces
    and colliders (``floor="seed"``, for scenes that emit: a passive flow
    such as smoke is not chaotic, so a perturbed start stays identical to
    the reference at any metric's resolution, and its floor is the sampling
    noise of another draw of the same emitters). A seed floor's particles
    are other particles under the same ids, so metrics that match particles
    by id (position RMS) are NaN for it in :func:`table`.

``full`` runs the scene as its builder made it: the reference for a plain
scene, or a SLOD run when the builder switched SLOD on. :func:`run` returns snapshots as
mappings of arrays (the in-memory form every :mod:`slodpy.metrics`
function accepts) and can write an HDF5 log too; :func:`table` computes the
metrics of many runs (baselines and SLOD settings alike) against one
reference. Only the public API is used.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from slodpy import _validate as V
from slodpy import metrics as M

__all__ = ["KINDS", "METRICS", "default_metrics", "format_table", "metric_options", "run",
           "table"]

#: Kinds of run :func:`run` makes.
KINDS = ("full", "frozen", "ballistic", "floor")

#: Emitter seed offset of the seed floor (any other seed would do; fixed so runs repeat).
FLOOR_SEED_OFFSET = 1_000_003


# -- building the runs ----------------------------------------------------------------
def _build(scene, seed, overrides):
    if callable(scene):
        kw = dict(overrides)
        if seed is not None:
            kw["seed"] = seed
        sim = scene(**kw)
    elif isinstance(scene, str):
        from slodpy import scenes

        kw = dict(overrides)
        if seed is not None:
            kw["seed"] = seed
        sim = scenes.build(scene, **kw)
    else:
        raise TypeError(f"scene must be a scene name or a builder returning a Simulation, got "
                        f"{type(scene).__name__}")
    from slodpy.simulation import Simulation

    if not isinstance(sim, Simulation):
        raise TypeError(f"the scene builder must return a Simulation, got {type(sim).__name__}")
    return sim


def _scene_seed(sim, overrides):
    if "seed" in overrides:
        return V.integer(overrides["seed"], "seed", minimum=0)
    meta = getattr(sim, "meta", None) or {}
    return int(meta.get("seed", 0))


class _StillEmitter:
    """Wraps an emitter: same particles, launched at rest; remembers their velocities by id.

    ``generate`` returns the wrapped emitter's batch with zero velocities, so
    a frozen run's engine never moves them; ``launch_vel`` keeps what they were
    given, in emission order, for the snapshots.
    """

    def __init__(self, emitter, store):
        self._emitter = emitter
        self._store = store

    def generate(self, t, dt):
        batch = self._emitter.generate(t, dt)
        if batch is None or not len(batch[0]):
            return batch
        pos, vel, mass, life = batch
        self._store.append(np.array(vel, dtype=np.float64))
        return pos, np.zeros_like(vel, dtype=np.float64), mass, life


class _VelocityTable:
    """Launch velocities by id; ids are handed out in emission order (ParticleSet)."""

    def __init__(self, ids, vel):
        ids = np.asarray(ids)
        self._first_id = int(ids.min()) if len(ids) else 0
        if len(ids) and int(ids.max()) - self._first_id != len(ids) - 1:
            raise ValueError("a frozen run needs a fresh scene whose particle ids are "
                             "contiguous (no particle killed before the run)")
        order = np.argsort(ids)
        self._blocks = [np.array(vel, dtype=np.float64)[order]]
        self._table = None
        self.pending = []

    def append(self, vel):
        self.pending.append(vel)

    def lookup(self, ids):
        if self.pending:
            self._blocks.extend(self.pending)
            self.pending = []
            self._table = None
        if self._table is None:
            self._table = np.concatenate(self._blocks) if self._blocks else np.zeros((0, 3))
        return self._table[np.asarray(ids) - self._first_id]


def _perturb(sim, perturbation, seed):
    """Move every particle by ``perturbation`` times the scene size, in a random direction."""
    p = sim.particles
    if p.n == 0:
        return 0.0
    ext = M.robust_extent(p.pos)
    size = float(np.max(ext[1] - ext[0]))
    rng = np.random.default_rng(seed)
    u = rng.normal(size=p.pos.shape)
    u /= np.linalg.norm(u, axis=1)[:, None]
    p.set_state(pos=p.pos + perturbation * size * u)
    return perturbation * size


def _make(scene, kind, floor, perturbation, floor_seed, workers, overrides):
    """The simulation of a run kind, and the label its snapshots carry."""
    from slodpy.simulation import Simulation

    sim = _build(scene, None, overrides)
    meta = dict(getattr(sim, "meta", None) or {})
    if kind == "full":
        return sim, "full", None, meta
    integrator = sim.engine.integrator
    if kind == "ballistic":
        out = Simulation(sim.particles, forces=(), colliders=(), emitters=sim.emitters,
                         integrator=integrator, dt=sim.dt, workers=workers)
        return out, "ballistic", None, meta
    if kind == "frozen":
        p = sim.particles
        table = _VelocityTable(p.ids, p.vel)
        p.set_state(vel=np.zeros_like(p.vel))
        emitters = [_StillEmitter(e, table) for e in sim.emitters]
        out = Simulation(p, forces=(), colliders=(), emitters=emitters, integrator=integrator,
                         dt=sim.dt, workers=workers)
        return out, "frozen", table, meta
    # the resolution floor
    if floor == "auto":
        floor = "seed" if sim.emitters else "perturb"
    seed = _scene_seed(sim, overrides)
    other = seed + FLOOR_SEED_OFFSET if floor_seed is None else \
        V.integer(floor_seed, "floor_seed", minimum=0)
    if floor == "perturb":
        meta["floor_displacement"] = _perturb(sim, perturbation, other)
        return sim, "floor-perturb", None, meta
    twin = _build(scene, other, overrides)
    out = Simulation(twin.particles, forces=sim.forces, colliders=sim.colliders,
                     emitters=twin.emitters, integrator=integrator, dt=sim.dt, workers=workers)
    meta["floor_seed"] = other
    return out, "floor-seed", None, meta


def _snapshot_steps(snapshot_steps, steps):
    if snapshot_steps is None:
        k = max(1, steps // 10)
        chosen = list(range(k, steps + 1, k))
        if not chosen or chosen[-1] != steps:
            chosen.append(steps)
        return sorted(set(chosen))
    if np.ndim(snapshot_steps) == 0:
        every = V.integer(snapshot_steps, "snapshot_steps", minimum=1)
        chosen = list(range(every, steps + 1, every))
        if not chosen:
            raise ValueError(f"snapshot_steps={every} takes no snapshot in {steps} steps")
        return chosen
    chosen = sorted({V.integer(s, "snapshot_steps", minimum=0) for s in snapshot_steps})
    if not chosen:
        raise ValueError("snapshot_steps is empty")
    if chosen[-1] > steps:
        raise ValueError(f"snapshot_steps must be <= steps ({steps}), got {chosen[-1]}")
    return chosen


def run(scene, kind, steps, snapshot_steps=None, *, floor="auto", perturbation=1e-9,
        floor_seed=None, path=None, progress=None, workers=None, **scene_overrides):
    """Run a scene at full detail or as one of the baselines; return its snapshots.

    Parameters
    ----------
    scene : str or callable
        A scene name (:func:`slodpy.scenes.build`) or a builder
        ``builder(**scene_overrides) -> Simulation`` (it must accept ``seed``
        for the seed floor).
    kind : {"full", "frozen", "ballistic", "floor"}
        See the module docstring (``"full"``: the simulation as built).
    steps : int
        Steps to take, >= 0.
    snapshot_steps : int or sequence of int, optional
        Steps after which to take a snapshot (0 is the start): a sequence of
        steps, or an int ``k`` for every ``k`` steps. By default ten evenly
        spaced steps ending at ``steps``.
    floor : {"auto", "perturb", "seed"}
        Route of the resolution floor: ``"auto"`` takes ``"seed"`` when the
        scene has emitters, else ``"perturb"``.
    perturbation : float, default 1e-9
        Displacement of the perturbed start, relative to the scene size (the
        largest side of the particles' :func:`slodpy.metrics.robust_extent`).
    floor_seed : int, optional
        Seed of the particles and emitters of the seed floor (the scene's
        seed + 1000003 by default), and of the perturbation's directions.
    path : str or os.PathLike, optional
        Also write an HDF5 log there (:class:`slodpy.Recorder`: stats every
        step, the same snapshots).
    progress : bool, optional
        A progress bar (by default on a terminal, never when
        ``SLODPY_NO_PROGRESS`` is set).
    workers : int, optional
        Threads for the compiled kernels of the baselines' own engines.
    **scene_overrides
        Scene parameters (``n``, ``seed``, ``prefill``...).

    Returns
    -------
    list of dict
        One snapshot per chosen step: ``pos`` (n, d) m, ``vel`` (n, d) m/s,
        ``ids`` (n,), ``mass`` (n,) kg, ``step``, ``time`` (s), ``kind``
        (``"full"``, ``"frozen"``, ``"ballistic"``, ``"floor-perturb"`` or
        ``"floor-seed"``) and ``meta`` (the scene's ``sim.meta``, with the
        floor's ``floor_seed`` or ``floor_displacement``). Arrays are copies.
    """
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
    if floor not in ("auto", "perturb", "seed"):
        raise ValueError(f"floor must be 'auto', 'perturb' or 'seed', got {floor!r}")
    perturbation = V.positive(perturbation, "perturbation")
    steps = V.integer(steps, "steps", minimum=0)
    chosen = _snapshot_steps(snapshot_steps, steps)
    sim, label, table, meta = _make(scene, kind, floor, perturbation, floor_seed, workers,
                                    scene_overrides)
    progress = V.show_progress(progress)
    rec = None
    if path is not None:
        from slodpy.log import Recorder

        params = {k: v for k, v in meta.items() if k != "slod"}
        params["baseline"] = label
        rec = Recorder(path, scene=meta.get("scene"), params=params, seed=meta.get("seed"))
        sim.add_hook(rec)
    snaps = []

    def take():
        p = sim.particles
        vel = p.vel.copy() if table is None else table.lookup(p.ids)
        snaps.append({"pos": p.pos.copy(), "vel": vel, "ids": p.ids.copy(),
                      "mass": p.mass.copy(), "step": sim.step_count, "time": sim.t,
                      "kind": label, "meta": meta})
        if rec is not None:
            if table is not None:  # the log holds the launch velocities too
                live = p.vel.copy()
                p.set_state(vel=vel)
                rec.snapshot(sim)
                p.set_state(vel=live)
            else:
                rec.snapshot(sim)

    from tqdm.auto import tqdm

    try:
        want = set(chosen)
        if 0 in want:
            take()
        with tqdm(total=steps, disable=not progress, unit="step", desc=f"{label} run") as bar:
            for _ in range(steps):
                sim.step()
                bar.update(1)
                if sim.step_count in want:
                    take()
    finally:
        if rec is not None:
            rec.close()
    return snaps


# -- judging the runs ---------------------------------------------------------------------
def _kind(snaps):
    first = snaps[0] if isinstance(snaps, Sequence) and len(snaps) else snaps
    return first.get("kind") if isinstance(first, Mapping) else None


def _m_position(ref, run, opts):
    if _kind(run) == "floor-seed":  # other particles under the same ids: nothing to match
        return {"pos_rms": math.nan, "pos_max": math.nan, "pos_rms_final": math.nan}
    pe = M.position_error(ref, run)
    return {"pos_rms": pe["rms"], "pos_max": pe["max"],
            "pos_rms_final": float(pe["rms_per_snapshot"][-1])}


def _m_density(ref, run, opts):
    bins = opts.get("bins", (8, 16, 32))
    r = M.robust_density_distance(ref, run, bins=bins, extent=opts.get("extent"))
    out = {"density_l1": r["final"], "density_l1_mean": r["mean"]}
    for b, v in zip(r["bins"], r["per_scale_final"], strict=True):
        out[f"density_l1_b{b}"] = float(v)
    return out


def _m_galaxy(ref, run, opts):
    r = M.galaxy_distance(ref, run, fractions=opts.get("fractions", (0.1, 0.5, 0.9)),
                          labels=opts.get("labels"), G=opts.get("G", 1.0),
                          softening=opts.get("softening", 0.0),
                          method=opts.get("method", "auto"), theta=opts.get("theta", 0.7),
                          cache=opts.get("_galaxy_cache"))
    per_label = r["lagrangian_rel_per_label_final"]
    return {"lagrangian_rel": r["lagrangian_rel_final"],
            "lagrangian_rel_max": r["lagrangian_rel_max"],
            "lagrangian_rel_all": float(np.max(r["lagrangian_rel_per_fraction_final"])),
            "lagrangian_rel_galaxies": math.nan if per_label is None
            else float(np.max(per_label)),
            "virial_rel": r["virial_rel_final"], "energy_rel": r["energy_rel_final"]}


def _m_plume(ref, run, opts):
    r = M.plume_distance(ref, run, n_bins=opts.get("plume_bins", 10))
    return {"plume_height_rel": r["height_rel_final"], "plume_width_rel": r["width_rel_final"]}


def _m_landing(ref, run, opts):
    pairs = M.paired_snapshots(ref, run)
    rows = [M.landing_error(np.asarray(a["pos"]), np.asarray(b["pos"]),
                            ground=opts.get("ground", 0.0), tol=opts.get("tol", 0.05))
            for a, b in pairs if len(a["pos"]) and len(b["pos"])]
    if not rows:
        return {"landing_l1": math.nan, "landing_wasserstein": math.nan,
                "landed_fraction_diff": math.nan}
    last = rows[-1]
    return {"landing_l1": float(last["density_l1"]),
            "landing_wasserstein": float(last["wasserstein"]),
            "landed_fraction_diff": float(abs(last["landed_fraction_run"]
                                              - last["landed_fraction_ref"]))}


#: Metric groups :func:`table` knows: name -> function(ref, run, options) -> dict of columns.
METRICS = {
    "position": _m_position,
    "density": _m_density,
    "galaxy": _m_galaxy,
    "plume": _m_plume,
    "landing": _m_landing,
}

_DEFAULT_METRICS = {
    "galaxy": ("position", "density", "galaxy"),
    "smoke": ("density", "plume", "position"),
    "fountain": ("density", "landing", "position"),
    "streams": ("density", "landing", "position"),
}


def default_metrics(scene=None):
    """The metric groups that judge a scene (``("position", "density")`` for an unknown one).

    Parameters
    ----------
    scene : str, optional
        A scene name.

    Returns
    -------
    tuple of str
    """
    return _DEFAULT_METRICS.get(scene, ("position", "density"))


def metric_options(scene, **scene_overrides):
    """The options :func:`table` needs for a built-in scene, read from the scene itself.

    The galaxy's softening and ``G`` (from its :class:`slodpy.NBodyGravity`)
    and, for the colliding pair, the labels of its two spheres by id
    (:func:`slodpy.metrics.galaxy_labels`); the fountain's and the streams'
    ground (a height function of the terrain, or the floor's height).

    Parameters
    ----------
    scene : str
        A scene name.
    **scene_overrides
        The parameters the runs were built with (``n``, ``seed``, ...).

    Returns
    -------
    dict
    """
    from slodpy import colliders, scenes
    from slodpy.nbody import NBodyGravity

    kw = dict(scene_overrides)
    n = kw.get("n")
    kw["n"] = 0  # the forces and colliders do not depend on the particle count
    sim = scenes.build(scene, **kw)
    opts = {}
    for f in sim.forces:
        if isinstance(f, NBodyGravity):
            opts.update(softening=f.softening, G=f.G)
    if scene == "galaxy" and sim.meta.get("collide", True):
        opts["labels"] = M.galaxy_labels(20_000 if n is None else n)
    grounds = [c for c in sim.colliders
               if isinstance(c, colliders.HeightField | colliders.Plane)]
    if grounds:
        g = grounds[-1]
        if isinstance(g, colliders.HeightField):
            opts["ground"] = g.height
        else:
            normal = np.asarray(g.normal)
            if np.allclose(normal[:-1], 0):  # a horizontal floor: its height
                opts["ground"] = float(g.offset) / float(normal[-1])
    return opts


def table(reference, runs, metrics=None, *, scene=None, options=None, progress=None):
    """Every metric of every run against one reference.

    Parameters
    ----------
    reference : snapshots, Log or path
        The full-detail run (:func:`run` with ``kind="full"``, or a log).
    runs : dict of str to snapshots, Log or path
        The runs to judge, by name: baselines from :func:`run` and SLOD
        settings alike (any form :mod:`slodpy.metrics` reads), snapshotted
        at the reference's steps.
    metrics : sequence of str, optional
        Metric groups from :data:`METRICS`; by default
        :func:`default_metrics` of ``scene``.
    scene : str, optional
        The scene, for the default metrics.
    options : dict, optional
        Options of the metric groups: ``bins`` and ``extent`` (density),
        ``softening``, ``G``, ``labels``, ``method``, ``theta``,
        ``fractions`` (galaxy), ``plume_bins`` (plume), ``ground``, ``tol``
        (landing). :func:`metric_options` reads them from a built-in scene.
    progress : bool, optional
        A progress bar over the runs.

    Returns
    -------
    dict of str to dict
        ``rows[name][column]``: floats, with the columns of each group:
        ``pos_rms``, ``pos_max``, ``pos_rms_final`` (m; NaN for a seed
        floor); ``density_l1`` (at the last snapshot, mean over scales),
        ``density_l1_mean`` (over snapshots), ``density_l1_b<bins>``;
        ``lagrangian_rel`` (worst over fractions and galaxies, last
        snapshot), ``lagrangian_rel_max`` (the same, worst over time),
        ``lagrangian_rel_all`` (all stars about their common centre, last
        snapshot), ``lagrangian_rel_galaxies`` (each galaxy about its own
        centre, last snapshot; NaN without labels), ``virial_rel``,
        ``energy_rel``; ``plume_height_rel``, ``plume_width_rel``;
        ``landing_l1``, ``landing_wasserstein`` (m), ``landed_fraction_diff``.
    """
    if not isinstance(runs, Mapping) or not runs:
        raise TypeError("runs must be a non-empty dict of name -> snapshots")
    groups = default_metrics(scene) if metrics is None else tuple(metrics)
    bad = [g for g in groups if g not in METRICS]
    if bad:
        raise ValueError(f"unknown metric {bad[0]!r}; choose from {', '.join(METRICS)}")
    opts = dict(options or {})
    opts["_galaxy_cache"] = {}  # the reference's potentials, once for every run
    progress = V.show_progress(progress)
    from tqdm.auto import tqdm

    rows = {}
    for name, snaps in tqdm(runs.items(), disable=not progress, desc="metrics", unit="run"):
        row = {}
        for g in groups:
            row.update(METRICS[g](reference, snaps, opts))
        rows[str(name)] = row
    return rows


def format_table(rows, columns=None, *, digits=3):
    """A markdown table of :func:`table`'s rows.

    Parameters
    ----------
    rows : dict of str to dict
    columns : sequence of str, optional
        Columns to show (all by default, in first-seen order).
    digits : int
        Significant digits.

    Returns
    -------
    str
    """
    digits = V.integer(digits, "digits", minimum=1)
    if columns is None:
        columns = []
        for r in rows.values():
            columns += [c for c in r if c not in columns]
    lines = ["| run | " + " | ".join(columns) + " |",
             "|---|" + "---|" * len(columns)]
    for name, r in rows.items():
        cells = []
        for c in columns:
            v = r.get(c, math.nan)
            cells.append("-" if v is None or (isinstance(v, float) and math.isnan(v))
                         else f"{v:.{digits}g}")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)
