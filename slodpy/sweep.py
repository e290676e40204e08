"""Sweeps: run a grid of SLOD settings and a full-detail reference, tabulate speed against error.

Each setting is one task: build the scene with the sweep's seed, apply the
setting, run it with a :class:`slodpy.log.Recorder` (stats every step,
snapshots every ``snapshot_every`` steps), and write the log. Once the
full-detail reference has run, every log is compared with it by
:func:`slodpy.metrics.compare`, again as tasks. The tasks are top-level
functions of picklable arguments, so any :class:`concurrent.futures.Executor`
runs them:

- by default a :class:`~concurrent.futures.ProcessPoolExecutor` with two
  workers (started by ``forkserver`` where available, else ``spawn``: forking
  a process whose OpenMP threads are running is unsafe);
- :class:`SerialExecutor` runs them one by one in this process;
- a ``dask.distributed`` cluster runs them unchanged::

      from dask.distributed import Client
      client = Client("tcp://scheduler:8786")
      result = slodpy.sweep("fountain", grid, steps=600, n=10**6,
                            executor=client.get_executor(), workdir="/shared/sweep")

  (``workdir`` must then be a folder every worker can read and write, since
  the logs travel between tasks as paths.)

  :class:`slodpy.resumable.ResumableExecutor` wraps any of these to keep each
  result as it arrives (a killed sweep resumes) and retry a task whose worker
  died once; ``slodpy sweep`` on the command line uses it.

The table does not depend on the executor, except for the timing columns
(:data:`TIMING_COLUMNS`), which measure the machine. With ``clock=`` a
deterministic clock such as :class:`slodpy.CostModelClock`, those are
reproducible too.
"""

from __future__ import annotations

import concurrent.futures as cf
import itertools
import json
import multiprocessing
import os
import tempfile
from collections.abc import Mapping, Sequence

import numpy as np

from slodpy import _validate as V

__all__ = [
    "TIMING_COLUMNS",
    "SerialExecutor",
    "SweepResult",
    "apply_slod",
    "ballistic_scene",
    "compare_case",
    "expand_grid",
    "read_sweep",
    "run_case",
    "set_attributes",
    "sweep",
]

#: Columns that measure the machine (differ between otherwise identical sweeps).
TIMING_COLUMNS = ("speedup", "speedup_total", "wall_time_median", "wall_time_total")

#: Metric columns shown by :meth:`SweepResult.to_markdown` by default.
DEFAULT_MARKDOWN_METRICS = ("speedup", "entity_ratio", "pos_rms", "pos_max", "density_l1",
                            "landing_wasserstein", "com_max", "energy_drift", "merge_dv_max")

SWEEP_FORMAT = 1


class SerialExecutor(cf.Executor):
    """An Executor that runs each task at once, in the calling process.

    For debugging, for tests, and as the reference a parallel sweep is
    checked against.
    """

    def submit(self, fn, /, *args, **kwargs):
        fut = cf.Future()
        try:
            fut.set_result(fn(*args, **kwargs))
        except BaseException as exc:  # delivered through the future, as a pool does
            fut.set_exception(exc)
        return fut


# -- settings -------------------------------------------------------------------
def expand_grid(grid) -> list[dict]:
    """The list of settings a grid stands for.

    Parameters
    ----------
    grid : dict of str to list, or list of dict
        A dict maps each parameter to the values to try (the cartesian
        product is taken, in key order, last key fastest); a list of dicts is
        taken as is.

    Returns
    -------
    list of dict
    """
    if isinstance(grid, Mapping):
        if not grid:
            raise ValueError("grid must name at least one parameter")
        keys = list(grid)
        values = []
        for k in keys:
            if not isinstance(k, str):
                raise TypeError(f"grid keys must be parameter names (str), got {k!r}")
            v = grid[k]
            if isinstance(v, str) or not isinstance(v, Sequence | np.ndarray):
                raise TypeError(f"grid[{k!r}] must be a list of values, got {type(v).__name__}")
            if len(v) == 0:
                raise ValueError(f"grid[{k!r}] is empty")
            values.append([x.item() if isinstance(x, np.generic) else x for x in v])
        return [dict(zip(keys, combo, strict=True)) for combo in itertools.product(*values)]
    if isinstance(grid, Sequence) and not isinstance(grid, str):
        out = []
        for i, g in enumerate(grid):
            if not isinstance(g, Mapping):
                raise TypeError(f"grid[{i}] must be a dict of settings, got {type(g).__name__}")
            out.append(dict(g))
        if not out:
            raise ValueError("grid is an empty list")
        return out
    raise TypeError(f"grid must be a dict of lists or a list of dicts, got {type(grid).__name__}")


def apply_slod(sim, params: dict) -> None:
    """Switch SLOD on: ``sim.slod = slodpy.slod.SLODParams(**params)`` (the default ``apply``)."""
    from slodpy.slod import SLODParams

    sim.slod = SLODParams(**params)


def set_attributes(sim, params: dict) -> None:
    """Set attributes of the simulation by dotted path, e.g. ``{"engine.integrator": "euler"}``.

    An ``apply`` for sweeps over settings other than SLOD's.
    """
    for path, value in params.items():
        *parents, leaf = path.split(".")
        obj = sim
        for name in parents:
            obj = getattr(obj, name)
        if not hasattr(obj, leaf):
            raise ValueError(f"{path!r}: {type(obj).__name__} has no attribute {leaf!r}")
        setattr(obj, leaf, value)


def ballistic_scene(seed: int = 0, n: int | None = None):
    """A tiny scene: ``n`` particles thrown in a 2 m box, falling onto a plane.

    For tests, examples and trying an executor. Particles start at heights
    2 to 4 m with velocities of 0.5 m/s spread; gravity 9.81 m/s^2 along -z;
    the ground plane z = 0 has restitution 0.5; dt = 1/60 s.

    Parameters
    ----------
    seed : int
    n : int, optional
        Particles (256 by default).

    Returns
    -------
    Simulation
        With ``sim.meta = {"g": 9.81, "n": n, "dt": dt}``.
    """
    import slodpy

    n = 256 if n is None else V.integer(n, "n", minimum=1)
    rng = np.random.default_rng(seed)
    pos = rng.uniform([-1, -1, 2], [1, 1, 4], size=(n, 3))
    vel = rng.normal(scale=0.5, size=(n, 3))
    sim = slodpy.Simulation(slodpy.ParticleSet(pos, vel), [slodpy.Gravity()],
                            [slodpy.Plane(restitution=0.5)], dt=1 / 60)
    sim.meta = {"g": 9.81, "n": n, "dt": sim.dt}
    return sim


# -- tasks ----------------------------------------------------------------------------
def _build(scene, seed, n):
    if callable(scene):
        return scene(seed, n)
    from slodpy import scenes

    return scenes.build(scene, seed=seed) if n is None else scenes.build(scene, seed=seed, n=n)


def _scene_name(scene):
    if isinstance(scene, str):
        return scene
    return getattr(scene, "__qualname__", None) or repr(scene)


def run_case(task: dict) -> dict:
    """Run one setting of a sweep and write its log (a task; see :func:`sweep`).

    Parameters
    ----------
    task : dict
        ``scene`` (name or ``make_sim(seed, n)``), ``seed``, ``n``, ``steps``,
        ``params`` (dict, or None for the full-detail reference), ``apply``
        (callable), ``clock`` (factory or None), ``snapshot_every``, ``log``
        (path to write).

    Returns
    -------
    dict
        ``log``, ``wall_time_median``, ``wall_time_total`` (s per step and
        in all), ``mean_entities``, ``n_particles_final``.
    """
    from slodpy.log import Recorder

    sim = _build(task["scene"], task["seed"], task["n"])
    if task["clock"] is not None:
        sim.clock = task["clock"]()
    params = task["params"]
    if params is None:
        if sim.slod is not None:
            sim.slod = None
    else:
        task["apply"](sim, params)
    meta = dict(getattr(sim, "meta", None) or {})
    meta["sweep_params"] = params
    with Recorder(task["log"], scene=_scene_name(task["scene"]), params=meta, seed=task["seed"],
                  snapshot_every=task["snapshot_every"], compression="lzf") as rec:
        sim.add_hook(rec)
        stats = sim.run(task["steps"], progress=False)
    wall = np.array([s["wall_time"] for s in stats], dtype=np.float64)
    ent = np.array([s["n_entities"] for s in stats], dtype=np.float64)
    return {"log": task["log"],
            "wall_time_median": float(np.median(wall)) if len(wall) else np.nan,
            "wall_time_total": float(wall.sum()),
            "mean_entities": float(ent.mean()) if len(ent) else np.nan,
            "n_particles_final": int(sim.particles.n)}


def baseline_case(task: dict) -> dict:
    """Run one baseline (frozen, ballistic or floor) of a sweep and write its log (a task).

    Parameters
    ----------
    task : dict
        ``scene`` (a scene name), ``kind``, ``seed``, ``n``, ``steps``,
        ``snapshot_every``, ``log`` (path to write).

    Returns
    -------
    dict
        ``log``, ``kind``.
    """
    from slodpy import baselines

    kw = {"seed": task["seed"]}
    if task["n"] is not None:
        kw["n"] = task["n"]
    baselines.run(task["scene"], task["kind"], task["steps"], task["snapshot_every"],
                  path=task["log"], progress=False, **kw)
    return {"log": task["log"], "kind": task["kind"]}


def compare_case(ref_log: str, run_log: str, metric_kw: dict) -> dict:
    """Compare one run's log with the reference's (a task; see :func:`sweep`)."""
    from slodpy.metrics import compare

    return compare(ref_log, run_log, **metric_kw)


# -- the result table ------------------------------------------------------------
def _py(v):
    if isinstance(v, np.generic):
        return v.item()
    return v


class SweepResult:
    """The table of a sweep: one row per setting.

    Attributes
    ----------
    rows : list of dict
        Each row holds the setting's parameters, then ``speedup`` (reference
        median step wall time over the run's), ``speedup_total``,
        ``wall_time_median``, ``wall_time_total`` (s), ``mean_entities``,
        ``n_particles_final``, every metric of :func:`slodpy.metrics.compare`,
        and ``log`` (the run's log path, "" if the logs were not kept). With
        baselines, a ``baseline`` column names them ("" for a setting); a
        baseline row has no parameters and NaN timing columns.
    param_names : list of str
        The parameter columns, in order.
    reference : dict
        The full-detail run: ``wall_time_median``, ``wall_time_total``,
        ``mean_entities``, ``n_particles_final``, ``log``.
    meta : dict
        ``scene``, ``seed``, ``n``, ``steps``, ``snapshot_every``.
    """

    def __init__(self, rows, param_names, reference, meta):
        self.rows = [dict(r) for r in rows]
        self.param_names = list(param_names)
        self.reference = dict(reference)
        self.meta = dict(meta)

    @property
    def columns(self) -> list[str]:
        """Every column name: parameters first, then measurements, in row order."""
        cols = list(self.param_names)
        for r in self.rows:
            cols.extend(k for k in r if k not in cols)
        return cols

    def column(self, name) -> np.ndarray:
        """One column as an array (float where every value is a number)."""
        if not self.rows or name not in self.columns:
            raise KeyError(f"no column {name!r}; columns are {self.columns}")
        vals = [r.get(name, np.nan) for r in self.rows]
        try:
            return np.array(vals, dtype=np.float64)
        except (TypeError, ValueError):
            return np.array(vals, dtype=object)

    def baselines(self, error="pos_rms") -> dict:
        """``{baseline name: its value of column error}`` for the baseline rows."""
        return {r["baseline"]: float(r.get(error, np.nan)) for r in self.rows
                if r.get("baseline")}

    def pareto_front(self, error="pos_rms", speed="speedup") -> list[int]:
        """Indices of the rows no other row beats on both speed and error.

        A row is dominated if another is at least as fast and at least as
        accurate, and strictly better in one. Rows with a NaN are left out.
        Returned by increasing speed.
        """
        s, e = self.column(speed), self.column(error)
        ok = np.flatnonzero(np.isfinite(s) & np.isfinite(e))
        front = []
        for i in ok:
            better = (s[ok] >= s[i]) & (e[ok] <= e[i]) & ((s[ok] > s[i]) | (e[ok] < e[i]))
            if not better.any():
                front.append(int(i))
        return sorted(front, key=lambda i: (s[i], -e[i]))

    def to_markdown(self, columns=None, digits=3) -> str:
        """The table as GitHub Markdown.

        Parameters
        ----------
        columns : list of str, optional
            Columns to show (parameters and the main metrics by default).
        digits : int
            Significant digits of floats.
        """
        if columns is None:
            columns = (["baseline"] if "baseline" in self.columns else []) + self.param_names \
                + [c for c in DEFAULT_MARKDOWN_METRICS if c in self.columns]

        def fmt(v):
            v = _py(v)
            if v is None:
                return ""
            if isinstance(v, float):
                return "nan" if np.isnan(v) else f"{v:.{digits}g}"
            return str(v)

        lines = ["| " + " | ".join(columns) + " |",
                 "| " + " | ".join("---" for _ in columns) + " |"]
        for r in self.rows:
            lines.append("| " + " | ".join(fmt(r.get(c, "")) for c in columns) + " |")
        return "\n".join(lines) + "\n"

    def save(self, path) -> None:
        """Write the table to HDF5 (see :func:`read_sweep`).

        Layout: group ``/sweep`` with JSON attributes ``rows``,
        ``param_names``, ``reference``, ``meta`` (exact round trip), and
        ``/sweep/table/<column>``: one dataset per column (float64 for
        numbers, UTF-8 strings otherwise), for readers other than slodpy.
        """
        import h5py

        from slodpy.log import provenance

        with h5py.File(os.fspath(path), "w") as f:
            g = f.create_group("sweep")
            g.attrs["format"] = SWEEP_FORMAT
            g.attrs["rows"] = json.dumps(_jsonable(self.rows))
            g.attrs["param_names"] = json.dumps(self.param_names)
            g.attrs["reference"] = json.dumps(_jsonable(self.reference))
            g.attrs["meta"] = json.dumps(_jsonable(self.meta))
            g.attrs["provenance"] = json.dumps(provenance())  # commit, slodpy version, date
            t = g.create_group("table")
            for c in self.columns:
                col = self.column(c)
                if col.dtype == object:
                    t.create_dataset(c.replace("/", "_"), data=[str(_py(v)) for v in col],
                                     dtype=h5py.string_dtype())
                else:
                    t.create_dataset(c.replace("/", "_"), data=col)

    @classmethod
    def load(cls, path) -> SweepResult:
        """Read a table written by :meth:`save`."""
        import h5py

        path = os.fspath(path)
        if not os.path.exists(path):
            raise FileNotFoundError(f"no sweep file at {path!r}")
        try:
            with h5py.File(path, "r") as f:
                if "sweep" not in f:
                    raise ValueError(f"{path!r} holds no /sweep group: not a sweep table")
                a = f["sweep"].attrs
                return cls(json.loads(a["rows"]), json.loads(a["param_names"]),
                           json.loads(a["reference"]), json.loads(a["meta"]))
        except OSError as exc:
            raise ValueError(f"{path!r} is not a readable HDF5 sweep table: {exc}") from None

    def __len__(self):
        return len(self.rows)

    def __repr__(self):
        return f"SweepResult(scene={self.meta.get('scene')!r}, rows={len(self.rows)})"


def _jsonable(obj):
    from slodpy.log import _jsonable as j

    return j(obj)


def read_sweep(path) -> SweepResult:
    """Read a sweep table saved by :func:`sweep` (``out=``) or :meth:`SweepResult.save`."""
    return SweepResult.load(path)


# -- the sweep ---------------------------------------------------------------------
def _default_executor():
    methods = multiprocessing.get_all_start_methods()
    ctx = multiprocessing.get_context("forkserver" if "forkserver" in methods else "spawn")
    return cf.ProcessPoolExecutor(max_workers=2, mp_context=ctx)


def _result(fut, what):
    try:
        return fut.result()
    except Exception as exc:
        raise RuntimeError(f"sweep task {what} failed: {type(exc).__name__}: {exc}") from exc


def sweep(scene, grid, *, steps, n=None, seed=0, executor=None, out=None, progress=None,
          snapshot_every=None, workdir=None, apply=None, clock=None, metrics=None,
          baselines=None):
    """Run a grid of settings and the full-detail reference; tabulate speedup against error.

    Parameters
    ----------
    scene : str or callable
        A built-in scene name (built by ``slodpy.scenes.build(scene, seed=seed,
        n=n)``), or a picklable top-level function ``make_sim(seed, n)``
        returning a :class:`slodpy.Simulation` at full detail.
    grid : dict of str to list, or list of dict
        Settings to try (see :func:`expand_grid`): by default fields of
        :class:`slodpy.slod.SLODParams`.
    steps : int
        Steps each run takes (>= 1).
    n : int, optional
        Particle count passed to the scene.
    seed : int
        The same seed for every run, so the same particles are emitted.
    executor : concurrent.futures.Executor, optional
        Runs the tasks (see the module docstring); not shut down here. By
        default a two-process pool, shut down at the end.
    out : str or os.PathLike, optional
        Save the table here (HDF5, see :meth:`SweepResult.save`); the logs go
        next to it in ``<out without .h5>_logs/`` unless ``workdir`` is given.
    progress : bool, optional
        A progress bar over the tasks (by default only on a terminal, and
        never when ``SLODPY_NO_PROGRESS`` is set).
    snapshot_every : int, optional
        Snapshot period in steps (by default ``steps // 4``, at least 1).
    workdir : str or os.PathLike, optional
        Folder for the logs (kept). Without ``out`` or ``workdir`` they are
        written to a temporary folder and removed at the end.
    apply : callable, optional
        Top-level ``apply(sim, params)`` that puts a setting in force:
        :func:`apply_slod` by default; :func:`set_attributes` sweeps other
        attributes.
    clock : callable, optional
        Top-level factory of the runs' clock, e.g. :class:`slodpy.CostModelClock`
        for reproducible timing columns.
    metrics : dict, optional
        Keyword arguments of :func:`slodpy.metrics.compare` (``g``, ``bins``,
        ``landing``, ``ground``, ``tol``, ``skip``).
    baselines : sequence of str, optional
        Baselines to run beside the settings and judge by the same metrics
        (:mod:`slodpy.baselines`: ``"frozen"``, ``"ballistic"``, ``"floor"``),
        as rows whose ``baseline`` column names them (empty for a setting).
        By default all three for a built-in scene and none for a callable.

    Returns
    -------
    SweepResult
    """
    if not (isinstance(scene, str) or callable(scene)):
        raise TypeError(f"scene must be a scene name or a callable make_sim(seed, n), "
                        f"got {type(scene).__name__}")
    settings = expand_grid(grid)
    steps = V.integer(steps, "steps", minimum=1)
    seed = V.integer(seed, "seed", minimum=0)
    if n is not None:
        n = V.integer(n, "n", minimum=1)
    snapshot_every = max(1, steps // 4) if snapshot_every is None else \
        V.integer(snapshot_every, "snapshot_every", minimum=1)
    if snapshot_every > steps:
        raise ValueError(f"snapshot_every ({snapshot_every}) must be <= steps ({steps}), or no "
                         f"snapshot is stored to compare")
    apply = apply_slod if apply is None else apply
    if not callable(apply):
        raise TypeError("apply must be callable as apply(sim, params)")
    if clock is not None and not callable(clock):
        raise TypeError("clock must be a callable returning a clock")
    metric_kw = dict(metrics or {})
    from slodpy.baselines import KINDS

    if baselines is None:
        baselines = ("frozen", "ballistic", "floor") if isinstance(scene, str) else ()
    baselines = tuple(baselines)
    for b in baselines:
        if b not in KINDS or b == "full":
            raise ValueError(f"baselines must be among 'frozen', 'ballistic', 'floor', got {b!r}")
    if baselines and not isinstance(scene, str):
        raise ValueError("baselines need a built-in scene name (the baselines rebuild it)")
    if executor is not None and not isinstance(executor, cf.Executor):
        raise TypeError(f"executor must be a concurrent.futures.Executor, "
                        f"got {type(executor).__name__}")
    progress = V.show_progress(progress)

    tmp = None
    if workdir is None and out is not None:
        workdir = os.path.splitext(os.fspath(out))[0] + "_logs"
    if workdir is None:
        tmp = tempfile.TemporaryDirectory(prefix="slodpy-sweep-")
        workdir = tmp.name
    workdir = os.path.abspath(os.fspath(workdir))
    os.makedirs(workdir, exist_ok=True)

    base = {"scene": scene, "seed": seed, "n": n, "steps": steps, "apply": apply,
            "clock": clock, "snapshot_every": snapshot_every}
    ref_task = dict(base, params=None, log=os.path.join(workdir, "reference.h5"))
    tasks = [dict(base, params=p, log=os.path.join(workdir, f"case_{i:03d}.h5"))
             for i, p in enumerate(settings)]
    btasks = [{"scene": scene, "kind": b, "seed": seed, "n": n, "steps": steps,
               "snapshot_every": snapshot_every, "log": os.path.join(workdir, f"{b}.h5")}
              for b in baselines]

    own = executor is None
    ex = _default_executor() if own else executor
    from tqdm.auto import tqdm

    bar = tqdm(total=1 + 2 * (len(tasks) + len(btasks)), disable=not progress, unit="task",
               desc="sweep")
    nset = len(tasks)
    labels = list(settings) + [f"baseline {b}" for b in baselines]
    try:
        runs = {ex.submit(run_case, ref_task): -1}
        runs.update({ex.submit(run_case, t): i for i, t in enumerate(tasks)})
        runs.update({ex.submit(baseline_case, t): nset + j for j, t in enumerate(btasks)})
        ref = None
        done = {}
        compares = {}
        for fut in cf.as_completed(runs):
            i = runs[fut]
            res = _result(fut, "reference run" if i < 0 else f"run {labels[i]}")
            bar.update(1)
            if i < 0:
                ref = res
                for j, r in done.items():
                    compares[ex.submit(compare_case, ref["log"], r["log"], metric_kw)] = j
            else:
                done[i] = res
                if ref is not None:
                    compares[ex.submit(compare_case, ref["log"], res["log"], metric_kw)] = i
        errors = {}
        for fut in cf.as_completed(compares):
            i = compares[fut]
            errors[i] = _result(fut, f"compare {labels[i]}")
            bar.update(1)
    finally:
        bar.close()
        if own:
            ex.shutdown(wait=True, cancel_futures=True)
        if tmp is not None:
            tmp.cleanup()

    param_names = list(dict.fromkeys(k for p in settings for k in p))
    rows = []
    for i, p in enumerate(settings):
        r, m = done[i], errors[i]
        row = {k: _py(p.get(k)) for k in param_names}
        row.update(speedup=m.pop("speedup"), speedup_total=m.pop("speedup_total"),
                   wall_time_median=r["wall_time_median"], wall_time_total=r["wall_time_total"],
                   mean_entities=r["mean_entities"], n_particles_final=r["n_particles_final"])
        row.update({k: _py(v) for k, v in m.items()})
        row["log"] = "" if tmp is not None else r["log"]
        if baselines:
            row["baseline"] = ""
        rows.append(row)
    for j, b in enumerate(baselines):
        m = dict(errors[nset + j])
        row = {k: None for k in param_names}
        # a baseline's speed is not a measurement of SLOD: no timing columns
        m.pop("speedup", None)
        m.pop("speedup_total", None)
        row.update(speedup=np.nan, speedup_total=np.nan, wall_time_median=np.nan,
                   wall_time_total=np.nan, mean_entities=np.nan, n_particles_final=-1)
        row.update({k: _py(v) for k, v in m.items()})
        row["log"] = "" if tmp is not None else done[nset + j]["log"]
        row["baseline"] = b
        rows.append(row)
    reference = dict(ref)
    if tmp is not None:
        reference["log"] = ""
    meta = {"scene": _scene_name(scene), "seed": seed, "n": n, "steps": steps,
            "snapshot_every": snapshot_every}
    result = SweepResult(rows, param_names, reference, meta)
    if out is not None:
        result.save(out)
    return result

