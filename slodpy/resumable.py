"""Sweeps that survive being killed and workers that die: the engine of ``slodpy sweep``.

:class:`ResumableExecutor` wraps any :class:`concurrent.futures.Executor` (a
process pool, or ``client.get_executor()`` of a ``dask.distributed`` cluster)
and gives :func:`slodpy.sweep.sweep` two properties it does not have alone:

- **results are kept as they arrive**: each finished task's result is written
  (pickled, atomically) to ``cache_dir/<key>.pkl`` the moment it is known, so
  a sweep killed half way keeps what finished, and a rerun with the same cache
  serves those tasks from it instead of running them again (a kept run whose
  log file is gone is run again). The key hashes the task's function and
  arguments; a top-level argument naming an existing file adds that file's
  size and modification time, so a comparison is redone when a log it reads
  was rewritten. The cache holds this program's own pickles: give it only a
  folder you trust.
- **a task whose worker dies is retried once**: a task that fails because its
  worker was lost (a broken process pool, dask's ``KilledWorker``) is submitted
  again, on a fresh pool when the pool broke (``make_inner``); if it fails a
  second time the failure is delivered through its future (and listed in
  :attr:`ResumableExecutor.failures`), so the sweep reports it instead of
  waiting. Exceptions raised by the task itself (a bad setting) are not retried.

:func:`run_sweep` is the command line's sweep: local processes by default, a
dask scheduler when given its address.
"""

from __future__ import annotations

import concurrent.futures as cf
import hashlib
import os
import pickle
import threading

__all__ = ["ResumableExecutor", "run_sweep", "worker_lost"]


def worker_lost(exc: BaseException) -> bool:
    """Whether a task's exception means its worker died (so a retry may succeed).

    Parameters
    ----------
    exc : BaseException
        The exception a task's future raised.

    Returns
    -------
    bool
        True for :class:`concurrent.futures.BrokenExecutor` (a process pool
        whose worker died) and for ``dask.distributed``'s ``KilledWorker``.
    """
    if isinstance(exc, cf.BrokenExecutor):
        return True
    return type(exc).__name__ == "KilledWorker"


def _describe(obj, depth=0, top=False):
    """A stable text of a task argument for the cache key.

    A top-level string argument naming an existing file (an input, such as
    the logs a comparison reads) adds its size and modification time; paths
    inside a task dict are the task's outputs and are keyed by name only.
    """
    if depth > 20:
        raise ValueError("task arguments nest too deeply to key")
    if isinstance(obj, dict):
        items = sorted((str(k), _describe(v, depth + 1)) for k, v in obj.items())
        return "{" + ",".join(f"{k}:{v}" for k, v in items) + "}"
    if isinstance(obj, list | tuple):
        return "[" + ",".join(_describe(v, depth + 1) for v in obj) + "]"
    if isinstance(obj, str):
        if top and os.path.isfile(obj):
            st = os.stat(obj)
            return f"file({obj!r},{st.st_size},{st.st_mtime_ns})"
        return repr(obj)
    if callable(obj):
        name = getattr(obj, "__qualname__", repr(obj))
        return f"callable({getattr(obj, '__module__', '?')}.{name})"
    return repr(obj)


def _task_key(fn, args, kwargs) -> str:
    text = "|".join([_describe(fn), *(_describe(a, top=True) for a in args),
                     _describe(kwargs)])
    return hashlib.sha256(text.encode()).hexdigest()[:32]


class ResumableExecutor(cf.Executor):
    """An Executor that keeps each result as it arrives and retries lost workers once.

    Parameters
    ----------
    inner : concurrent.futures.Executor
        Runs the tasks (a process pool, a dask ``ClientExecutor``, ...).
    cache_dir : str or os.PathLike
        Folder of the kept results (created). Give a rerun the same folder to
        skip what finished.
    retries : int
        Times a task whose worker died is submitted again (1 by default).
    make_inner : callable, optional
        ``make_inner()`` returns a fresh executor to replace ``inner`` when it
        breaks (a process pool is unusable once a worker died). Without it,
        retries go to the same executor (right for dask, whose scheduler
        replaces dead workers).

    Attributes
    ----------
    reused : int
        Tasks served from the cache.
    submitted : int
        Tasks submitted to the inner executor (retries included).
    retried : list of str
        One line per retry: the task and the exception that caused it.
    failures : list of str
        One line per task that failed for good.
    """

    def __init__(self, inner, cache_dir, *, retries=1, make_inner=None):
        if not isinstance(inner, cf.Executor):
            raise TypeError(f"inner must be a concurrent.futures.Executor, "
                            f"got {type(inner).__name__}")
        if isinstance(retries, bool) or not isinstance(retries, int) or retries < 0:
            raise ValueError(f"retries must be an integer >= 0, got {retries!r}")
        if make_inner is not None and not callable(make_inner):
            raise TypeError("make_inner must be callable, returning an Executor")
        self.inner = inner
        self.cache_dir = os.path.abspath(os.fspath(cache_dir))
        os.makedirs(self.cache_dir, exist_ok=True)
        self.retries = retries
        self.make_inner = make_inner
        self.reused = 0
        self.submitted = 0
        self.retried = []
        self.failures = []
        self._lock = threading.Lock()
        self._owned = []  # executors made by make_inner (shut down by shutdown())

    # -- the cache ----------------------------------------------------------------
    def _path(self, key):
        return os.path.join(self.cache_dir, key + ".pkl")

    def _load(self, key):
        try:
            with open(self._path(key), "rb") as f:
                return True, pickle.load(f)
        except FileNotFoundError:
            return False, None
        except (pickle.UnpicklingError, EOFError, OSError):
            return False, None  # a torn write: run the task again

    def _store(self, key, value):
        tmp = self._path(key) + f".tmp{os.getpid()}.{threading.get_ident()}"
        with open(tmp, "wb") as f:
            pickle.dump(value, f, protocol=pickle.HIGHEST_PROTOCOL)
        os.replace(tmp, self._path(key))

    # -- submitting ---------------------------------------------------------------
    def submit(self, fn, /, *args, **kwargs):
        """Serve ``fn(*args, **kwargs)`` from the cache, or run it on the inner executor."""
        key = _task_key(fn, args, kwargs)
        outer = cf.Future()
        hit, value = self._load(key)
        if hit and isinstance(value, dict) and isinstance(value.get("log"), str) \
                and not os.path.isfile(value["log"]):
            hit = False   # the kept result names a log that is gone: run it again
        if hit:
            with self._lock:
                self.reused += 1
            outer.set_result(value)
            return outer
        label = f"{getattr(fn, '__name__', fn)}{_short(args)}"
        self._launch(outer, key, label, fn, args, kwargs, attempt=0)
        return outer

    def _current_inner(self, broken=None):
        with self._lock:
            if broken is not None and broken is self.inner and self.make_inner is not None:
                self.inner = self.make_inner()
                self._owned.append(self.inner)
                try:
                    broken.shutdown(wait=False, cancel_futures=True)
                except Exception:  # noqa: BLE001 - a broken pool may refuse; it is dropped
                    pass
            self.submitted += 1
            return self.inner

    def _launch(self, outer, key, label, fn, args, kwargs, attempt, broken=None):
        inner = self._current_inner(broken)
        try:
            fut = inner.submit(fn, *args, **kwargs)
        except Exception as exc:  # a pool broken before submit: treat as a lost worker
            fut = cf.Future()
            fut.set_exception(exc)

        def done(f):
            exc = f.exception()
            if exc is None:
                value = f.result()
                try:
                    self._store(key, value)
                except OSError as err:
                    outer.set_exception(err)
                    return
                outer.set_result(value)
            elif worker_lost(exc) and attempt < self.retries:
                with self._lock:
                    self.retried.append(f"{label}: {type(exc).__name__}: {exc}")
                self._launch(outer, key, label, fn, args, kwargs, attempt + 1, broken=inner)
            else:
                with self._lock:
                    self.failures.append(f"{label}: {type(exc).__name__}: {exc}")
                outer.set_exception(exc)

        fut.add_done_callback(done)

    def shutdown(self, wait=True, *, cancel_futures=False):
        """Shut down the executors made by ``make_inner`` (the given ``inner`` is the caller's)."""
        for ex in self._owned:
            ex.shutdown(wait=wait, cancel_futures=cancel_futures)


def _short(args):
    text = repr(args)
    return text if len(text) <= 120 else text[:117] + "..."


def _local_pool(workers):
    import multiprocessing

    methods = multiprocessing.get_all_start_methods()
    ctx = multiprocessing.get_context("forkserver" if "forkserver" in methods else "spawn")
    return cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx)


def run_sweep(scene, grid, *, out, steps, n=None, seed=0, scheduler=None, workers=2,
              snapshot_every=None, baselines=None, progress=None):
    """Run a sweep that keeps each result as it arrives and resumes (``slodpy sweep``).

    Parameters
    ----------
    scene : str
        A built-in scene name.
    grid : dict of str to list, or list of dict
        SLOD settings (see :func:`slodpy.sweep.expand_grid`).
    out : str or os.PathLike
        The table (HDF5). The logs go to ``<out without .h5>_logs/`` and the
        kept task results to ``<out without .h5>_logs/done/``; a rerun with
        the same ``out`` skips every task whose result is kept.
    steps : int
        Steps of each run.
    n : int, optional
        Particle count passed to the scene.
    seed : int
        Seed of every run.
    scheduler : str, optional
        Address of a ``dask.distributed`` scheduler (``tcp://host:8786``); the
        logs folder must then be shared by every worker. By default a pool of
        ``workers`` local processes.
    workers : int
        Local processes when no scheduler is given (0 runs the tasks one by
        one in this process).
    snapshot_every, baselines, progress
        As for :func:`slodpy.sweep.sweep`.

    Returns
    -------
    result : SweepResult
    executor : ResumableExecutor
        Its ``reused``, ``submitted``, ``retried`` and ``failures`` report the run.

    Raises
    ------
    RuntimeError
        When a task failed (after its retry, for a lost worker); what finished
        is kept for the rerun.
    """
    from slodpy import _validate as V
    from slodpy.sweep import SerialExecutor, sweep

    if not isinstance(scene, str):
        raise TypeError(f"scene must be a built-in scene name, got {type(scene).__name__}")
    out = os.fspath(out)
    if not out:
        raise ValueError("out must name the table file to write")
    workers = V.integer(workers, "workers", minimum=0)
    logs = os.path.splitext(out)[0] + "_logs"
    client = None
    if scheduler is not None:
        try:
            from dask.distributed import Client
        except ImportError:
            raise ValueError("--scheduler needs dask.distributed: pip install "
                             "'slodpy[distributed]'") from None
        client = Client(scheduler)
        inner, make_inner = client.get_executor(), None
    elif workers == 0:
        inner, make_inner = SerialExecutor(), None
    else:
        inner = _local_pool(workers)

        def make_inner():
            return _local_pool(workers)

    ex = ResumableExecutor(inner, os.path.join(logs, "done"), make_inner=make_inner)
    try:
        result = sweep(scene, grid, steps=steps, n=n, seed=seed, executor=ex, out=out,
                       workdir=logs, snapshot_every=snapshot_every, baselines=baselines,
                       progress=progress)
    finally:
        ex.shutdown(wait=True, cancel_futures=True)
        if client is None:
            inner.shutdown(wait=True, cancel_futures=True)
        else:
            client.close()
    return result, ex
