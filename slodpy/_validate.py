"""Input validation shared by the public API.

Every public entry point converts and checks its arrays here, so the compiled
core can trust what it receives: C-contiguous float64, the right shapes,
finite values. Each error names the argument and what was wrong with it.
"""

from __future__ import annotations

import contextlib
import contextvars
import numbers

import numpy as np


def as_points(x, name: str, *, d: int | None = None, n: int | None = None,
              copy: bool = False) -> np.ndarray:
    """Return ``x`` as a C-contiguous float64 array of shape ``(n, d)``, d in {2, 3}.

    Integer and float32 input is converted; read-only input is accepted (and
    copied only if ``copy`` is true or a conversion is needed).
    """
    arr = _as_float_array(x, name, copy=copy)
    if arr.ndim != 2:
        raise ValueError(f"{name} must be a 2-D array of shape (n, d), got shape {arr.shape}")
    if d is None:
        if arr.shape[1] not in (2, 3):
            raise ValueError(f"{name} must have 2 or 3 columns (d = 2 or 3), got {arr.shape[1]}")
    elif arr.shape[1] != d:
        raise ValueError(f"{name} must have shape (n, {d}), got {arr.shape}")
    if n is not None and arr.shape[0] != n:
        raise ValueError(f"{name} must have {n} rows to match the other arrays, got {arr.shape[0]}")
    check_finite(arr, name)
    return arr


def as_vector(x, name: str, d: int | None = None) -> np.ndarray:
    """Return ``x`` as a finite float64 vector of length ``d`` (2 or 3 if d is None)."""
    arr = _as_float_array(x, name, copy=True)
    if arr.ndim != 1:
        raise ValueError(f"{name} must be a vector, got shape {arr.shape}")
    if d is None and arr.shape[0] not in (2, 3):
        raise ValueError(f"{name} must have 2 or 3 components, got {arr.shape[0]}")
    if d is not None and arr.shape[0] != d:
        raise ValueError(f"{name} must have {d} components, got {arr.shape[0]}")
    check_finite(arr, name)
    return arr


def as_masses(x, name: str, n: int) -> np.ndarray:
    """Return ``x`` as a float64 array of ``n`` strictly positive finite masses.

    A scalar is broadcast to all ``n`` bodies.
    """
    arr = _as_float_array(x, name, copy=False)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.ndim != 1 or arr.shape[0] != n:
        raise ValueError(f"{name} must be a scalar or have shape ({n},), got shape {arr.shape}")
    check_finite(arr, name)
    if n and not np.all(arr > 0):
        bad = int(np.flatnonzero(~(arr > 0))[0])
        raise ValueError(f"{name} must be strictly positive, got {arr[bad]!r} at index {bad}")
    return np.ascontiguousarray(arr)


def check_finite(arr: np.ndarray, name: str) -> None:
    """Raise ValueError if ``arr`` holds a NaN or an infinity."""
    if arr.size and not np.isfinite(arr).all():
        bad = np.argwhere(~np.isfinite(arr))[0]
        where = tuple(int(b) for b in bad)
        raise ValueError(f"{name} must be finite, got {arr[where]!r} at index {where}")


def positive(x, name: str, *, allow_zero: bool = False) -> float:
    """Return ``x`` as a finite float > 0 (or >= 0 with ``allow_zero``)."""
    v = real(x, name)
    if v < 0 or (v == 0 and not allow_zero):
        rel = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"{name} must be {rel}, got {v!r}")
    return v


def real(x, name: str) -> float:
    """Return ``x`` as a finite float, rejecting bools, strings and NaN/inf."""
    if isinstance(x, bool) or not isinstance(x, numbers.Real):
        if not (isinstance(x, np.ndarray) and x.ndim == 0 and np.issubdtype(x.dtype, np.number)):
            raise TypeError(f"{name} must be a real number, got {type(x).__name__}")
    v = float(x)
    if not np.isfinite(v):
        raise ValueError(f"{name} must be finite, got {v!r}")
    return v


def in_range(x, name: str, lo: float, hi: float, *, lo_open=False, hi_open=False) -> float:
    """Return ``x`` as a float in the interval [lo, hi] (ends open as asked)."""
    v = real(x, name)
    if v < lo or v > hi or (lo_open and v == lo) or (hi_open and v == hi):
        left = "(" if lo_open else "["
        right = ")" if hi_open else "]"
        raise ValueError(f"{name} must be in {left}{lo}, {hi}{right}, got {v!r}")
    return v


def integer(x, name: str, *, minimum: int | None = None) -> int:
    """Return ``x`` as an int (>= minimum if given); floats with a fraction are refused."""
    if isinstance(x, bool) or not isinstance(x, numbers.Integral | np.integer):
        if isinstance(x, numbers.Real) and float(x).is_integer():
            x = int(x)
        else:
            raise TypeError(f"{name} must be an integer, got {x!r}")
    v = int(x)
    if minimum is not None and v < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {v}")
    return v


#: Thread cap of the engine step running now (``Simulation(workers=...)``), or None.
_THREAD_CAP: contextvars.ContextVar = contextvars.ContextVar("slodpy_thread_cap", default=None)


def threads(workers) -> int:
    """Resolve a ``workers`` argument (None, -1 or a positive int) to a thread count.

    Inside :func:`thread_cap` (an engine step of ``Simulation(workers=k)``)
    the count is at most ``k``, and None or -1 mean ``k``: so the simulation's
    ``workers`` reaches every compiled kernel it runs (forces, colliders,
    n-body), whatever each object was built with. Objects resolve their
    count when they run, not when they are built.
    """
    from slodpy._core import _info

    cap = _THREAD_CAP.get()
    if workers is None or (workers == -1 and not isinstance(workers, bool)):
        return _info.max_threads() if cap is None else cap
    w = integer(workers, "workers", minimum=1)
    return w if cap is None else min(w, cap)


@contextlib.contextmanager
def thread_cap(nthreads: int):
    """Context in which :func:`threads` gives at most ``nthreads`` (>= 1) threads."""
    nthreads = integer(nthreads, "nthreads", minimum=1)
    token = _THREAD_CAP.set(nthreads)
    try:
        yield nthreads
    finally:
        _THREAD_CAP.reset(token)


#: Bodies per thread below which a cheap memory-bound kernel runs on one thread:
#: waking a second OpenMP thread costs more than it saves on small systems, and
#: far more when the other core is busy (the machine is shared).
CHEAP_KERNEL_GRAIN = 32768


def threads_for(n: int, nthreads: int, grain: int = CHEAP_KERNEL_GRAIN) -> int:
    """Threads worth using for ``n`` independent bodies of ``grain`` bodies per thread at least."""
    return max(1, min(nthreads, n // max(grain, 1)))


def show_progress(progress=None) -> bool:
    """Whether to draw a progress bar: ``progress`` (None: stderr is a terminal), and
    never when the environment variable ``SLODPY_NO_PROGRESS`` is set (to anything
    but ``""`` or ``"0"``), whatever ``progress`` says. Every bar slodpy draws asks here.
    """
    import os
    import sys

    if os.environ.get("SLODPY_NO_PROGRESS", "") not in ("", "0"):
        return False
    if progress is None:
        return sys.stderr.isatty()
    return bool(progress)


def _as_float_array(x, name: str, *, copy: bool) -> np.ndarray:
    try:
        arr = np.array(x, dtype=np.float64, copy=True) if copy else np.asarray(x)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name} must be array-like of real numbers: {exc}") from None
    if arr.dtype == object or not (np.issubdtype(arr.dtype, np.number) or arr.dtype == bool):
        raise TypeError(f"{name} must be array-like of real numbers, got dtype {arr.dtype}")
    if np.iscomplexobj(arr):
        raise TypeError(f"{name} must be real, got complex dtype {arr.dtype}")
    return np.asarray(arr, dtype=np.float64, order="C")
