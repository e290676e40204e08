"""HDF5 run logs: a recorder that appends per-step statistics, and a reader.

Layout of a log file::

    /                      attrs: format, slodpy/numpy/h5py versions, commit,
                                  scene, seed, params (JSON), created (ISO 8601)
    /stats/<name>          one 1-D extendable, chunked dataset per statistic
    /snapshots/<step>/     every k steps, gzip-compressed: pos (n, d),
                           vel (n, d), ids (n,) and, under SLOD, labels (n,)
    /series/<name>         optional extra per-step arrays (e.g. region shapes),
                           2-D extendable datasets of shape (steps, width)

The file is flushed after every step, so a run killed at any moment (even by
SIGKILL) leaves a file that opens and holds every step up to the last flush.
A log whose ``format`` is newer than :data:`LOG_FORMAT` is refused by
:func:`read_log` with a message saying so. ``Recorder(path, resume_at=k)``
reopens a log to continue it after step ``k`` (``slodpy resume``).
"""

from __future__ import annotations

import datetime
import json
import os

import h5py
import numpy as np

__all__ = ["Recorder", "Log", "read_log", "record_run", "provenance", "LOG_FORMAT"]

#: Version of the on-disk layout, stored in the root attribute ``format``.
LOG_FORMAT = 1

_INT_FILL = -1


def provenance() -> dict:
    """What made a results file: commit, date, machine load and threads.

    Returns
    -------
    dict
        ``commit`` (``git rev-parse HEAD`` of the source tree slodpy runs from,
        ``"unknown"`` for an installed wheel), ``date`` (ISO 8601, UTC),
        ``load`` (the 1, 5 and 15 minute load averages), ``threads`` (OpenMP
        threads available), ``omp_num_threads`` (the variable, or None) and
        ``slodpy`` (the version).
    """
    import subprocess

    from slodpy import __version__
    from slodpy._core import _info

    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                                cwd=os.path.dirname(os.path.abspath(__file__)),
                                check=False).stdout.strip()
    except OSError:
        commit = ""
    return {"commit": commit or "unknown",
            "date": datetime.datetime.now(datetime.timezone.utc).isoformat(),
            "load": list(os.getloadavg()), "threads": int(_info.max_threads()),
            "omp_num_threads": os.environ.get("OMP_NUM_THREADS"), "slodpy": __version__}


def _jsonable(obj):
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if hasattr(obj, "to_dict"):
        return _jsonable(obj.to_dict())
    if isinstance(obj, str | int | float | bool) or obj is None:
        return obj
    return repr(obj)


class Recorder:
    """Write a simulation's per-step statistics (and snapshots) to an HDF5 file.

    Use it as a hook: ``sim.add_hook(Recorder("run.h5", ...))``, or call
    :meth:`record` yourself. Close it (or use it as a context manager) at the
    end; everything up to the last step is already on disk before that.

    Parameters
    ----------
    path : str or os.PathLike
        File to create (overwritten if it exists).
    scene : str, optional
        Scene name, stored as an attribute.
    params : dict, optional
        Parameters of the run (JSON-serialisable; stored as a JSON attribute).
    seed : int, optional
        Random seed of the run.
    snapshot_every : int, default 0
        Store particle snapshots every this many steps (0: never).
    compression : {"gzip", "lzf", None}
        Compression of snapshots.
    resume_at : int, optional
        Continue an existing log instead of creating one: keep its first
        ``resume_at`` recorded steps (and the snapshots and series rows up to
        there), drop anything later, and append from there. The file's
        attributes are kept (``scene``, ``params`` and ``seed`` are ignored);
        ``resumed_at`` lists the steps it was resumed at.
    """

    def __init__(self, path, *, scene=None, params=None, seed=None, snapshot_every=0,
                 compression="gzip", resume_at=None):
        from slodpy import __version__

        if isinstance(snapshot_every, bool) or not isinstance(snapshot_every, int | np.integer) \
                or snapshot_every < 0:
            raise ValueError(f"snapshot_every must be an integer >= 0, got {snapshot_every!r}")
        if compression not in ("gzip", "lzf", None):
            raise ValueError(f"compression must be 'gzip', 'lzf' or None, got {compression!r}")
        self.path = os.fspath(path)
        self.snapshot_every = int(snapshot_every)
        self.compression = compression
        if resume_at is not None:
            self._reopen(resume_at)
            return
        self._f = h5py.File(self.path, "w")
        a = self._f.attrs
        a["format"] = LOG_FORMAT
        a["slodpy_version"] = __version__
        a["commit"] = provenance()["commit"]
        a["numpy_version"] = np.__version__
        a["h5py_version"] = h5py.__version__
        a["hdf5_version"] = h5py.version.hdf5_version
        a["created"] = datetime.datetime.now(datetime.timezone.utc).isoformat()
        a["scene"] = "" if scene is None else str(scene)
        a["seed"] = -1 if seed is None else int(seed)
        a["params"] = json.dumps(_jsonable(params or {}), sort_keys=True)
        self._stats = self._f.create_group("stats")
        self._snaps = self._f.create_group("snapshots")
        self._series = self._f.create_group("series")
        self._n = 0
        self._f.flush()

    def _reopen(self, resume_at):
        if isinstance(resume_at, bool) or not isinstance(resume_at, int | np.integer) \
                or resume_at < 0:
            raise ValueError(f"resume_at must be an integer >= 0, got {resume_at!r}")
        k = int(resume_at)
        _check_format(self.path)
        self._f = f = h5py.File(self.path, "r+")
        have = min((ds.shape[0] for ds in f["stats"].values()), default=0)
        if have < k:
            f.close()
            self._f = None
            raise ValueError(f"log {self.path!r} holds {have} steps, fewer than the "
                             f"{k} to resume after")
        for ds in f["stats"].values():
            ds.resize((k,))
        last = int(f["stats"]["step"][k - 1]) if k and "step" in f["stats"] else k
        for key in list(f["snapshots"]):
            if int(f["snapshots"][key].attrs["step"]) > last:
                del f["snapshots"][key]
        f["series"].visititems(lambda name, ds: ds.resize(
            (max(0, k - int(ds.attrs["first_step_index"])), ds.shape[1]))
            if isinstance(ds, h5py.Dataset) else None)
        f.attrs.pop("n_steps", None)
        f.attrs["resumed_at"] = json.dumps(json.loads(f.attrs.get("resumed_at", "[]")) + [k])
        self._stats, self._snaps, self._series = f["stats"], f["snapshots"], f["series"]
        self._n = k
        f.flush()

    # -- writing --------------------------------------------------------------
    def __call__(self, sim, stats):
        self.record(stats, sim=sim)

    def record(self, stats: dict, sim=None) -> None:
        """Append one step's statistics (and a snapshot if one is due), then flush.

        Parameters
        ----------
        stats : dict
            Name to scalar (int or float). A name that first appears later is
            back-filled (-1 for integers, NaN for floats); a name missing from
            a step gets the same fill.
        sim : Simulation, optional
            Needed for snapshots, and for any ``sim.log_series()`` arrays.
        """
        if self._f is None:
            raise ValueError("this Recorder is closed")
        i = self._n
        for name, value in stats.items():
            ds = self._stats.get(name)
            if ds is None:
                ds = self._new_stat(name, value, i)
            if ds.shape[0] <= i:
                ds.resize((i + 1,))
            ds[i] = value
        for ds in self._stats.values():
            if ds.shape[0] <= i:
                ds.resize((i + 1,))
                ds[i] = _INT_FILL if ds.dtype.kind == "i" else np.nan
        self._n = i + 1
        if sim is not None:
            series = getattr(sim, "log_series", None)
            if series is not None:
                for name, row in series().items():
                    self._append_series(name, row, i)
            if self.snapshot_every and self._n % self.snapshot_every == 0:
                self.snapshot(sim)
        self._f.flush()

    def _new_stat(self, name, value, n_before):
        is_int = isinstance(value, int | np.integer) and not isinstance(value, bool)
        dtype = np.int64 if is_int else np.float64
        fill = _INT_FILL if is_int else np.nan
        ds = self._stats.create_dataset(name, shape=(n_before,), maxshape=(None,),
                                        dtype=dtype, chunks=(1024,), fillvalue=fill)
        return ds

    def _append_series(self, name, row, i):
        row = np.atleast_1d(np.asarray(row, dtype=np.float64)).ravel()
        ds = self._series.get(name)
        if ds is None:
            ds = self._series.create_dataset(name, shape=(0, row.size), maxshape=(None, None),
                                             dtype=np.float64, chunks=(256, max(row.size, 1)),
                                             fillvalue=np.nan)
            ds.attrs["first_step_index"] = i
        if row.size > ds.shape[1]:
            ds.resize((ds.shape[0], row.size))
        ds.resize((ds.shape[0] + 1, ds.shape[1]))
        ds[-1, : row.size] = row

    def snapshot(self, sim) -> None:
        """Store the particles' state now, under ``/snapshots/<step>``."""
        p = sim.particles
        g = self._snaps.create_group(f"{sim.step_count:09d}")
        g.attrs["step"] = sim.step_count
        g.attrs["time"] = sim.t
        kw = {"compression": self.compression} if self.compression else {}
        if p.n:
            kw["chunks"] = True
        g.create_dataset("pos", data=p.pos, **kw)
        g.create_dataset("vel", data=p.vel, **kw)
        g.create_dataset("ids", data=p.ids, **kw)
        g.create_dataset("mass", data=p.mass, **kw)
        clusters = getattr(sim, "clusters", None)
        if clusters is not None and hasattr(clusters, "labels"):
            g.create_dataset("labels", data=np.asarray(clusters.labels), **kw)
            cells = getattr(clusters, "cell_boxes", None)
            if cells is not None:
                boxes = np.asarray(cells(), dtype=np.float64)
                g.create_dataset("cells", data=boxes, **(kw if boxes.size else {}))

    def set_attr(self, name: str, value) -> None:
        """Store an extra root attribute (JSON-encoded if not a plain scalar or string)."""
        if not isinstance(value, str | int | float | np.integer | np.floating):
            value = json.dumps(_jsonable(value))
        self._f.attrs[name] = value
        self._f.flush()

    def close(self) -> None:
        """Flush and close the file (safe to call twice)."""
        if self._f is not None:
            self._f.attrs["n_steps"] = self._n
            self._f.close()
            self._f = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class _Snapshot:
    """One stored snapshot; arrays are read from disk when first asked for."""

    def __init__(self, path, key, step, time):
        self._path, self._key = path, key
        self.step, self.time = step, time
        self._cache = {}

    def keys(self):
        with h5py.File(self._path, "r") as f:
            return list(f["snapshots"][self._key].keys())

    def __getitem__(self, name):
        if name not in self._cache:
            with h5py.File(self._path, "r") as f:
                g = f["snapshots"][self._key]
                if name not in g:
                    raise KeyError(f"snapshot at step {self.step} has no {name!r}; has {list(g)}")
                self._cache[name] = g[name][()]
        return self._cache[name]

    def __getattr__(self, name):
        if name.startswith("_"):
            raise AttributeError(name)
        try:
            return self[name]
        except KeyError as exc:
            raise AttributeError(str(exc)) from None

    def __repr__(self):
        return f"<snapshot step={self.step} time={self.time:.4g}s>"


class Log:
    """A run log read back from HDF5 (see :func:`read_log`).

    Attributes
    ----------
    path : str
    attrs : dict
        Root attributes (``params`` decoded from JSON).
    stats : dict of str to ndarray
        Each per-step statistic as a 1-D array (length :attr:`n_steps`).
    series : dict of str to ndarray
        Extra per-step arrays, shape (steps, width).
    snapshots : list of snapshot
        Lazily loaded: ``log.snapshots[i]["pos"]`` reads from disk on first use;
        each has ``step`` and ``time``.
    """

    def __init__(self, path):
        self.path = os.fspath(path)
        with h5py.File(self.path, "r") as f:
            self.attrs = {k: (v.decode() if isinstance(v, bytes) else v)
                          for k, v in f.attrs.items()}
            for k, v in list(self.attrs.items()):
                if isinstance(v, np.generic):
                    self.attrs[k] = v.item()
            try:
                self.attrs["params"] = json.loads(self.attrs.get("params", "{}"))
            except (TypeError, json.JSONDecodeError):
                pass
            stats = {k: ds[()] for k, ds in f["stats"].items()} if "stats" in f else {}
            n = min((len(v) for v in stats.values()), default=0)
            self.stats = {k: v[:n] for k, v in stats.items()}
            # names with "/" ("region/<name>") are stored in subgroups: walk them all
            self.series = {}
            if "series" in f:
                f["series"].visititems(lambda k, obj: self.series.__setitem__(k, obj[()])
                                       if isinstance(obj, h5py.Dataset) else None)
            snaps = []
            if "snapshots" in f:
                for key in sorted(f["snapshots"]):
                    g = f["snapshots"][key]
                    snaps.append(_Snapshot(self.path, key, int(g.attrs["step"]),
                                           float(g.attrs["time"])))
            self.snapshots = snaps

    @property
    def n_steps(self) -> int:
        """Number of steps recorded."""
        return len(next(iter(self.stats.values()))) if self.stats else 0

    @property
    def scene(self) -> str:
        return self.attrs.get("scene", "")

    @property
    def params(self) -> dict:
        return self.attrs.get("params", {})

    def __repr__(self):
        return (f"Log({self.path!r}, scene={self.scene!r}, steps={self.n_steps}, "
                f"stats={sorted(self.stats)}, snapshots={len(self.snapshots)})")


def record_run(sim, path, steps, *, label=None, snapshot_every=0, progress=None) -> list[dict]:
    """Run ``sim`` for ``steps`` steps with a :class:`Recorder` writing ``path``; return the stats.

    The scene name, parameters and seed are taken from ``sim.meta`` when the
    simulation has one (scenes built by :func:`slodpy.scenes.build` do).

    Parameters
    ----------
    sim : Simulation
    path : str or os.PathLike
        Log file to create.
    steps : int
        Steps to take.
    label : str, optional
        Stored in the ``params`` attribute (the figures use it to name the run).
    snapshot_every : int
        Snapshot period in steps (0: none).
    progress : bool, optional
        See :meth:`slodpy.Simulation.run`.
    """
    meta = dict(getattr(sim, "meta", None) or {})
    if label is not None:
        meta["label"] = label
    with Recorder(path, scene=meta.get("scene"), params=meta, seed=meta.get("seed"),
                  snapshot_every=snapshot_every) as rec:
        sim.add_hook(rec)
        return sim.run(steps, progress=progress)


def _check_format(path):
    """ValueError if the log at ``path`` was written in a newer format than this slodpy reads."""
    try:
        with h5py.File(path, "r") as f:
            fmt = f.attrs.get("format", LOG_FORMAT)
            version = f.attrs.get("slodpy_version", "?")
    except OSError as exc:
        raise ValueError(f"{path!r} is not a readable slodpy HDF5 log: {exc}") from None
    version = version.decode() if isinstance(version, bytes) else version
    try:
        fmt = int(fmt)
    except (TypeError, ValueError):
        raise ValueError(f"{path!r}: log format {fmt!r} is not a number") from None
    if fmt > LOG_FORMAT:
        from slodpy import __version__

        raise ValueError(f"{path!r} is log format {fmt}, written by a newer slodpy "
                         f"({version}); this slodpy ({__version__}) reads log formats up to "
                         f"{LOG_FORMAT}: upgrade slodpy to read it")


def read_log(path) -> Log:
    """Open a log written by :class:`Recorder`.

    Parameters
    ----------
    path : str or os.PathLike

    Returns
    -------
    Log
        ``log.stats[name]`` is each per-step statistic as an array; snapshots
        load lazily.

    Raises
    ------
    ValueError
        If the file is not a readable HDF5 log, or was written in a log
        format newer than this slodpy's :data:`LOG_FORMAT` (the message says so).
    """
    path = os.fspath(path)
    if not os.path.exists(path):
        raise FileNotFoundError(f"no log file at {path!r}")
    _check_format(path)
    try:
        return Log(path)
    except OSError as exc:
        raise ValueError(f"{path!r} is not a readable slodpy HDF5 log: {exc}") from None
