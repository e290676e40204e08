"""Particle storage: a structure of arrays with amortised growth and stable ids."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from slodpy import _validate as V
from slodpy._core import _kernels
from slodpy._core._queue import BucketQueue as _DeathQueue

__all__ = ["morton_order", "ParticleSet", "Removal"]

_NO_ROWS = np.zeros(0, dtype=np.int64)
_NO_ROWS.setflags(write=False)


class Removal(NamedTuple):
    """What :meth:`ParticleSet.kill` did to the rows.

    Attributes
    ----------
    dead : ndarray of int64, shape (k,)
        Rows (before the kill) of the particles removed, increasing.
    holes : ndarray of int64, shape (m,)
        Rows below ``n`` that were dead and now hold a survivor, increasing.
    sources : ndarray of int64, shape (m,)
        Rows (before the kill, all ``>= n``) of the survivors moved:
        the particle at old row ``sources[j]`` is now at row ``holes[j]``.
        Every other survivor kept its row.
    n : int
        Particles alive after the kill (``n_before - k``).
    dead_pos, dead_vel : ndarray, shape (k, d)
        Positions (m) and velocities (m/s) of the dead, row for row with ``dead``.
    dead_mass : ndarray, shape (k,)
        Their masses in kg.
    """

    dead: np.ndarray
    holes: np.ndarray
    sources: np.ndarray
    n: int
    dead_pos: np.ndarray
    dead_vel: np.ndarray
    dead_mass: np.ndarray


def morton_order(pos, bits: int = 10) -> np.ndarray:
    """Rows of ``pos`` in Morton (Z-curve) order: a permutation that keeps near points near.

    Storing particles in this order before they are clustered makes each
    cluster's members lie close together in memory, so SLOD's member walks
    (merges, splits, members' pass) stream through cache instead of missing on
    every member (measured: the galaxy's maintenance at 1e6, 165 -> 11 ms a
    step). The scenes store their initial particles this way.

    Parameters
    ----------
    pos : array_like, shape (n, d)
        Positions; d is 2 or 3.
    bits : int, default 10
        Bits per axis of the grid the curve runs on (1 to 21).

    Returns
    -------
    ndarray of int64, shape (n,)
        The permutation (stable for points in the same grid cell).
    """
    from slodpy._core._nbody import morton_keys

    pos = V.as_points(pos, "pos")
    bits = V.integer(bits, "bits", minimum=1)
    if bits > 21:
        raise ValueError(f"bits must be <= 21 (3 * bits must fit 64 bits), got {bits}")
    n, d = pos.shape
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    lo = pos.min(axis=0)
    span = pos.max(axis=0) - lo
    span[span == 0] = 1.0
    # each axis on its own 2^bits grid; the tree's key kernel interleaves the bits (its
    # first axis highest, so the axes go in reversed: x takes the lowest bit of each
    # triple; a 2-D set gets a zero third axis, which keeps the 2-D curve's order)
    q = np.minimum((pos - lo) / span * (1 << bits), (1 << bits) - 1)
    axes = [np.ascontiguousarray(q[:, j]) for j in range(d)] + [np.zeros(n)] * (3 - d)
    code = morton_keys(axes[2], axes[1], axes[0], 0.0, 0.0, 0.0, 1.0, 1)
    return np.argsort(code, kind="stable").astype(np.int64)


def _sorted_unique(rows):
    """``np.unique`` of int64 rows, with no sort when they already increase (as expiry gives)."""
    if rows.size > 1 and not np.all(rows[1:] > rows[:-1]):
        rows = np.sort(rows)
        rows = rows[np.concatenate(([True], rows[1:] != rows[:-1]))]
    return rows


class ParticleSet:
    """Alive particles as a structure of arrays.

    Parameters
    ----------
    pos : array_like, shape (n, d)
        Positions in metres, d = 2 or 3. Integer, float32 and read-only input
        is accepted and copied to float64.
    vel : array_like, shape (n, d), optional
        Velocities in m/s (zeros by default).
    mass : float or array_like, shape (n,), optional
        Masses in kg, strictly positive (1 by default).
    lifetime : float or array_like, shape (n,), optional
        Seconds each particle lives; ``inf`` (default) means forever.
    capacity : int, optional
        Rows to reserve up front; storage grows by doubling beyond it.

    Attributes
    ----------
    pos, vel : ndarray, shape (n, d)
        Live, **read-only** views of the first ``n`` rows (C-contiguous
        float64), in m and m/s. Change them with :meth:`set_state`.
    mass : ndarray, shape (n,)
        Mass in kg (a live, read-only view; change it with :meth:`set_state`).
    write_count : int
        How many :meth:`set_state` calls changed the set (a write version).
    lifetime : ndarray, shape (n,)
        Lifetime in seconds (a read-only view: change it with
        :meth:`set_lifetime`, which keeps the death queue right).
    age : ndarray, shape (n,)
        Seconds since each particle was emitted (a computed copy).
    time : float
        The set's clock in seconds (advanced by :meth:`advance`).
    ids : ndarray of int64, shape (n,)
        Stable identifiers: assigned in emission order, never reused. Unique,
        but not sorted once particles were killed (see Notes).

    Notes
    -----
    The state is read-only from outside so that no write goes unnoticed:
    under SLOD the clusters hold sums of their members' masses, positions and
    velocities, and a silent write between steps would leave them stale (a
    particle moved into a collider would stay there, its cluster's box not
    reaching it). :meth:`set_state` validates what it writes (finite, masses
    > 0), bumps :attr:`write_count` and remembers the rows, so the SLOD layer
    re-clusters exactly those (O(rows written + members of their clusters))
    before its next step. A checksum of the arrays would have cost a pass over
    every particle on every step; the counter costs nothing when nobody writes.

    Ages are not stored: each particle keeps its birth time and lifetime,
    and its row is queued by (a lower bound of) its death time, in buckets of
    time (``slodpy._core._queue.BucketQueue``), so finding who died costs
    O(deaths), never a pass over the particles, and a step in which nobody
    dies costs nothing here.

    Killing is a swap-remove: the survivors in the last rows move into the
    holes the dead leave below the new count, so a kill costs O(dead), not
    O(n). Row order is therefore *not* emission order after a kill; ``ids``
    stay unique and stable (a particle keeps its id for life, ids are never
    reused), so match particles by id, not by row. :meth:`kill` returns a
    :class:`Removal` saying which rows moved where, so that indices held
    elsewhere (the cluster index) can follow in O(dead).
    """

    # write tracking (see set_state); class defaults keep a set made without __init__
    # (a copy, a restored checkpoint) safe: None means "every row may have changed"
    _writes = 0
    _written = None
    _mass_written = False

    def __init__(self, pos, vel=None, mass=1.0, *, lifetime=np.inf, capacity=None):
        pos = V.as_points(pos, "pos", copy=True)
        n, d = pos.shape
        vel = np.zeros_like(pos) if vel is None else V.as_points(vel, "vel", d=d, n=n)
        mass = V.as_masses(mass, "mass", n)
        lifetime = self._lifetimes(lifetime, n)
        cap = max(n, 16) if capacity is None else max(V.integer(capacity, "capacity", minimum=0), n)
        self._d = d
        self._alloc(cap)
        self._n = n
        self._pos[:n] = pos
        self._vel[:n] = vel
        self._mass[:n] = mass
        self._time = 0.0
        self._birth[:n] = 0.0
        self._life[:n] = lifetime
        self._ids[:n] = np.arange(n, dtype=np.int64)
        self._next_id = n
        self._queue = _DeathQueue()
        self._queue.queue_rows(np.arange(n, dtype=np.int64), self._birth, self._life)
        self._due = (np.empty(0), _NO_ROWS)  # popped entries found expired, kept until killed
        self._stamp = 0  # bumped by every emit and kill (keys the expiry cache)
        self._scan = None
        self._writes = 0  # set_state calls (the write version)
        self._written = []  # rows written since the last _take_written (None: all of them)
        self._mass_written = False  # a mass among them

    @classmethod
    def empty(cls, d: int = 3, capacity: int = 1024) -> ParticleSet:
        """Return an empty set with room to grow.

        Parameters
        ----------
        d : int, default 3
            Spatial dimension, 2 or 3.
        capacity : int, default 1024
            Rows allocated before the first growth.

        Returns
        -------
        ParticleSet
            No particles, clock at 0.

        Raises
        ------
        ValueError
            If ``d`` is not 2 or 3.
        """
        d = V.integer(d, "d")
        if d not in (2, 3):
            raise ValueError(f"d must be 2 or 3, got {d}")
        return cls(np.zeros((0, d)), capacity=capacity)

    # -- storage -----------------------------------------------------------
    def _alloc(self, cap: int) -> None:
        d = self._d
        self._pos = np.zeros((cap, d))
        self._vel = np.zeros((cap, d))
        self._mass = np.ones(cap)
        self._birth = np.zeros(cap)
        self._life = np.full(cap, np.inf)
        self._ids = np.zeros(cap, dtype=np.int64)

    def _reserve(self, need: int) -> None:
        cap = self._pos.shape[0]
        if need <= cap:
            return
        new_cap = max(need, 2 * cap, 16)
        n = self._n
        old = self._arrays()
        self._alloc(new_cap)
        for dst, src in zip(self._arrays(), old, strict=True):
            dst[:n] = src[:n]

    def _arrays(self):
        return (self._pos, self._vel, self._mass, self._birth, self._life, self._ids)

    @staticmethod
    def _lifetimes(lifetime, n):
        life = np.asarray(lifetime, dtype=np.float64)
        if life.ndim == 0:
            life = np.full(n, float(life))
        if life.shape != (n,):
            raise ValueError(f"lifetime must be a scalar or have shape ({n},), got {life.shape}")
        if np.isnan(life).any() or (life <= 0).any():
            raise ValueError("lifetime must be > 0 (inf for immortal particles)")
        return life

    # -- views -------------------------------------------------------------
    @property
    def n(self) -> int:
        """Number of alive particles."""
        return self._n

    def __len__(self) -> int:
        return self._n

    @property
    def d(self) -> int:
        """Spatial dimension (2 or 3)."""
        return self._d

    @property
    def capacity(self) -> int:
        """Rows currently allocated."""
        return self._pos.shape[0]

    @staticmethod
    def _readonly(view):
        view.flags.writeable = False
        return view

    @property
    def pos(self) -> np.ndarray:
        """Positions in m, ndarray (n, d): a live, read-only view (write with :meth:`set_state`)."""
        return self._readonly(self._pos[: self._n])

    @property
    def vel(self) -> np.ndarray:
        """Velocities in m/s, ndarray (n, d): a live, read-only view (see :meth:`set_state`)."""
        return self._readonly(self._vel[: self._n])

    @property
    def mass(self) -> np.ndarray:
        """Masses in kg, ndarray (n,): a live, read-only view (see :meth:`set_state`)."""
        return self._readonly(self._mass[: self._n])

    def _state(self):
        """Writable ``(pos, vel, mass)`` views of the alive rows, for the engine and SLOD only.

        Whoever writes through these keeps any cluster index right itself
        (the step path does); everyone else uses :meth:`set_state`.
        """
        n = self._n
        return self._pos[:n], self._vel[:n], self._mass[:n]

    @property
    def write_count(self) -> int:
        """How many :meth:`set_state` calls changed particles (0 for a new set)."""
        return self._writes

    @property
    def age(self) -> np.ndarray:
        """Seconds since each particle was emitted, ndarray (n,) (a computed copy)."""
        return self._time - self._birth[: self._n]

    @property
    def time(self) -> float:
        """The set's clock in seconds (advanced by :meth:`advance`)."""
        return self._time

    @property
    def lifetime(self) -> np.ndarray:
        """Lifetimes in s, ndarray (n,): read-only (change them with :meth:`set_lifetime`)."""
        view = self._life[: self._n]
        view.flags.writeable = False
        return view

    @property
    def ids(self) -> np.ndarray:
        """Stable identifiers, ndarray of int64 (n,): emission order, never reused."""
        return self._ids[: self._n]

    @property
    def next_id(self) -> int:
        """The id the next emitted particle will get."""
        return self._next_id

    # -- changes -----------------------------------------------------------
    def set_state(self, pos=None, vel=None, mass=None, rows=None) -> None:
        """Write positions, velocities or masses of some or all particles.

        The only way to change the state from outside (the views are
        read-only): the values are checked first (nothing is written if any
        is bad), then :attr:`write_count` is bumped and the rows are
        remembered, so a SLOD layer over this set re-clusters them before its
        next step (see Notes of :class:`ParticleSet`).

        Parameters
        ----------
        pos : array_like, shape (k, d) or (d,), optional
            New positions in m of the ``k`` rows selected (a single vector is
            given to all of them). Finite.
        vel : array_like, shape (k, d) or (d,), optional
            New velocities in m/s. Finite.
        mass : float or array_like, shape (k,), optional
            New masses in kg, finite and > 0.
        rows : array_like of int, shape (k,), bool mask (n,), or slice, optional
            Rows to write (all ``n`` by default).

        Raises
        ------
        ValueError
            A value is NaN or infinite, a mass is not > 0, a shape does not
            match, or a row is out of range (the argument is named).
        TypeError
            ``rows`` is neither integers, a mask nor a slice.
        """
        n, d = self._n, self._d
        idx = self._rows(rows)
        k = n if idx is None else idx.size
        new = {}
        for name, val in (("pos", pos), ("vel", vel)):
            if val is None:
                continue
            arr = V._as_float_array(val, name, copy=False)
            if arr.shape == (d,):
                arr = np.broadcast_to(arr, (k, d))
            new[name] = V.as_points(arr, name, d=d, n=k)
        if mass is not None:
            new["mass"] = V.as_masses(mass, "mass", k)
        if not new:
            return
        sel = slice(0, n) if idx is None else idx
        if "pos" in new:
            self._pos[sel] = new["pos"]
        if "vel" in new:
            self._vel[sel] = new["vel"]
        if "mass" in new:
            self._mass[sel] = new["mass"]
        self._writes += 1
        self._mass_written |= "mass" in new
        if idx is None or self._written is None:
            self._written = None
        elif idx.size:
            self._written.append(idx)

    def _rows(self, rows):
        """``rows`` (None, int array, bool mask or slice) as int64 rows, or None for all."""
        n = self._n
        if rows is None:
            return None
        if isinstance(rows, slice):
            return np.arange(n, dtype=np.int64)[rows]
        rows = np.asarray(rows)
        if rows.dtype == bool:
            if rows.shape != (n,):
                raise ValueError(f"rows mask must have shape ({n},), got {rows.shape}")
            return np.flatnonzero(rows).astype(np.int64, copy=False)
        if rows.ndim != 1 or (rows.size and rows.dtype.kind not in "iu"):
            raise TypeError("rows must be a boolean mask, a slice or 1-D integer rows")
        idx = rows.astype(np.int64, copy=False)
        if idx.size and (idx.min() < 0 or idx.max() >= n):
            raise ValueError(f"rows out of range [0, {n})")
        return idx

    def _take_written(self):
        """``(rows, mass)``: rows written by :meth:`set_state` since the last call (int64,
        increasing, unique; None when every row may have changed) and whether a mass was
        among the writes; then forget them."""
        w, self._written = self._written, []
        mass, self._mass_written = self._mass_written, False
        if w is None:
            return None, mass
        if not w:
            return _NO_ROWS, mass
        return _sorted_unique(np.concatenate(w)), mass

    def emit(self, pos, vel=None, mass=1.0, lifetime=np.inf) -> slice:
        """Append particles; return the slice of their new rows.

        Parameters
        ----------
        pos : array_like, shape (m, d)
            Positions in metres.
        vel : array_like, shape (m, d), optional
            Velocities in m/s (zeros by default).
        mass : float or array_like, shape (m,)
            Masses in kg, > 0.
        lifetime : float or array_like, shape (m,)
            Lifetimes in seconds, > 0 (inf for immortal).

        Returns
        -------
        slice
            The rows of the new particles, ``n_before:n_before + m``; their
            ids are the next ``m`` ids.
        """
        pos = V.as_points(pos, "pos", d=self._d)
        m = pos.shape[0]
        vel = np.zeros_like(pos) if vel is None else V.as_points(vel, "vel", d=self._d, n=m)
        mass = V.as_masses(mass, "mass", m)
        life = self._lifetimes(lifetime, m)
        n = self._n
        self._reserve(n + m)
        self._pos[n : n + m] = pos
        self._vel[n : n + m] = vel
        self._mass[n : n + m] = mass
        self._birth[n : n + m] = self._time
        self._life[n : n + m] = life
        if m:
            self._queue.queue_rows(np.arange(n, n + m, dtype=np.int64), self._birth,
                                   self._life)
        self._ids[n : n + m] = np.arange(self._next_id, self._next_id + m, dtype=np.int64)
        self._next_id += m
        self._n = n + m
        if m:
            self._stamp += 1
        return slice(n, n + m)

    def kill(self, dead) -> Removal:
        """Remove particles by swap-remove; return which rows moved where.

        The survivors in the last rows fill the holes left by the dead below
        the new count (see :class:`Removal`); nothing else moves, so the cost
        is O(dead) for indices (a boolean mask adds one vectorised pass to
        find its rows). Row order is not preserved; ids are.

        Parameters
        ----------
        dead : array_like of bool, shape (n,), or of int, shape (k,)
            A mask of the rows to remove, or their indices (repeats allowed).

        Returns
        -------
        Removal
        """
        n = self._n
        dead = np.asarray(dead)
        if dead.dtype == bool:
            if dead.shape != (n,):
                raise ValueError(f"dead mask must have shape ({n},), got {dead.shape}")
            rows = np.flatnonzero(dead).astype(np.int64, copy=False)
        else:
            if dead.ndim != 1:
                raise ValueError(f"dead indices must be 1-D, got shape {dead.shape}")
            if dead.size and dead.dtype.kind not in "iu":
                raise TypeError(f"dead must be a boolean mask or integer rows, got {dead.dtype}")
            rows = _sorted_unique(dead.astype(np.int64, copy=False))
            if rows.size and (rows[0] < 0 or rows[-1] >= n):
                raise ValueError(f"dead indices out of range [0, {n})")
        k = rows.size
        if k == 0:
            none = np.zeros((0, self._d))
            return Removal(_NO_ROWS, _NO_ROWS, _NO_ROWS, n, none, none.copy(), np.zeros(0))
        # before holes are filled (take: 2-D fancy indexing is several times slower)
        gone = (np.take(self._pos, rows, axis=0), np.take(self._vel, rows, axis=0),
                self._mass[rows])
        m = n - k
        n_holes = int(np.searchsorted(rows, m))
        holes = rows[:n_holes]
        tail_alive = np.ones(k, dtype=bool)
        tail_alive[rows[n_holes:] - m] = False
        sources = m + np.flatnonzero(tail_alive).astype(np.int64, copy=False)
        _kernels.move_rows(holes, sources, self._pos, self._vel, self._mass, self._birth,
                           self._life, self._ids)
        if holes.size:  # the moved are queued again under their new rows (old entries go stale)
            self._queue.queue_rows(holes, self._birth, self._life)
        self._n = m
        self._stamp += 1
        self._scan = None
        if self._written:  # rows renumbered under pending writes: say all may have changed
            self._written = None
        return Removal(rows, holes, sources, m, *gone)

    def set_lifetime(self, lifetime, rows=None) -> None:
        """Give particles a new lifetime (seconds from their birth, > 0, inf for immortal).

        Parameters
        ----------
        lifetime : float or array_like
            Scalar, or one value per row selected.
        rows : array_like of int or bool mask, optional
            Rows to change (all by default).
        """
        n = self._n
        if rows is None:
            idx = np.arange(n, dtype=np.int64)
        else:
            rows = np.asarray(rows)
            if rows.dtype == bool:
                if rows.shape != (n,):
                    raise ValueError(f"rows mask must have shape ({n},), got {rows.shape}")
                idx = np.flatnonzero(rows).astype(np.int64, copy=False)
            else:
                if rows.ndim != 1 or (rows.size and rows.dtype.kind not in "iu"):
                    raise TypeError("rows must be a boolean mask or 1-D integer rows")
                idx = rows.astype(np.int64, copy=False)
                if idx.size and (idx.min() < 0 or idx.max() >= n):
                    raise ValueError(f"rows out of range [0, {n})")
        self._life[idx] = self._lifetimes(lifetime, idx.size)
        # the old entries no longer match these rows' keys: they go stale
        self._queue.queue_rows(idx, self._birth, self._life)
        self._stamp += 1
        self._scan = None

    def advance(self, dt: float) -> None:
        """Age every particle by advancing the set's clock.

        Parameters
        ----------
        dt : float
            Seconds to add to :attr:`time`.
        """
        self._time += float(dt)

    def _expiry(self):
        """Rows of the expired at this time, increasing (cached until a change).

        Pops the queue's entries that may be due, keeps those whose row still
        holds the particle they were queued for (same key), and applies the
        exact test; the few a rounding error early go back in the queue. The
        expired stay on hand (``_due``) until they are killed, so asking
        again, or later, finds them again.
        """
        scan = self._scan
        if scan is not None and scan[:2] == (self._stamp, self._time):
            return scan[2]
        keys, rows = self._queue.expire(self._time, self._n, self._birth, self._life,
                                        *self._due)
        self._due = (keys, rows)
        self._scan = (self._stamp, self._time, rows)
        return rows

    def any_expired(self) -> bool:
        """Whether some particle's age reached its lifetime.

        Returns
        -------
        bool
            True if at least one particle is expired; O(1) when the death
            queue says none can be.
        """
        if self._n == 0 or (self._time < self._queue.next_key() and not self._due[1].size):
            return False
        return self._expiry().size > 0

    def expired_rows(self) -> np.ndarray:
        """Rows of the particles whose age reached their lifetime.

        O(1) when the queue says nobody is due, else O(entries due): the
        rows are queued by death time (see Notes of :class:`ParticleSet`).
        Cached until the next emit, kill or advance.

        Returns
        -------
        ndarray of int64, shape (k,)
            The expired rows, increasing (pass them to :meth:`kill`).
        """
        if not self.any_expired():
            return _NO_ROWS
        return self._expiry()

    def expired(self) -> np.ndarray:
        """Which particles' age reached their lifetime.

        Returns
        -------
        ndarray of bool, shape (n,)
            True at the rows of :meth:`expired_rows`.
        """
        mask = np.zeros(self._n, dtype=bool)
        mask[self.expired_rows()] = True
        return mask

    def permute(self, order) -> None:
        """Reorder the rows in place: row ``r`` then holds the particle of row ``order[r]``.

        Ids, ages and lifetimes travel with their particles (match particles by
        id, as always). The death queue is rebuilt for the new rows, O(n).
        SLOD uses this to store each cluster's members together in memory
        (``SLODParams.reorder_every``); the index must be told the same
        permutation (:meth:`slodpy.slod.ClusterIndex.permute`).

        Parameters
        ----------
        order : array_like of int, shape (n,)
            A permutation of ``range(n)``.
        """
        n = self._n
        order = np.asarray(order)
        if order.shape != (n,) or not np.issubdtype(order.dtype, np.integer):
            raise ValueError(f"order must be an integer permutation of shape ({n},), "
                             f"got {order.dtype} {order.shape}")
        if n and not np.array_equal(np.bincount(order, minlength=n) if order.min() >= 0
                                    and order.max() < n else np.zeros(1), np.ones(n)):
            raise ValueError("order must hold every row once")
        for arr in self._arrays():
            arr[:n] = arr[:n][order]
        self._queue = _DeathQueue()
        self._queue.queue_rows(np.arange(n, dtype=np.int64), self._birth, self._life)
        self._due = (np.empty(0), _NO_ROWS)
        self._stamp += 1
        self._scan = None
        if self._written:
            self._written = None

    def copy(self) -> ParticleSet:
        """Return an independent copy.

        Returns
        -------
        ParticleSet
            Same particles, ids, ages, lifetimes, clock and capacity; no
            array is shared.
        """
        other = ParticleSet.__new__(ParticleSet)
        other._d = self._d
        other._n = self._n
        other._next_id = self._next_id
        other._pos = self._pos.copy()
        other._vel = self._vel.copy()
        other._mass = self._mass.copy()
        other._time = self._time
        other._queue = self._queue.copy()
        other._due = self._due
        other._birth = self._birth.copy()
        other._life = self._life.copy()
        other._ids = self._ids.copy()
        other._stamp = 0
        other._scan = None
        other._writes = self._writes
        other._mass_written = self._mass_written
        other._written = [] if self._written is None else list(self._written)
        if self._written is None:
            other._written = None
        return other

    def total_mass(self) -> float:
        """Total mass of the alive particles.

        Returns
        -------
        float
            Sum of :attr:`mass`, kg.
        """
        return float(self.mass.sum())

    def momentum(self) -> np.ndarray:
        """Total momentum of the alive particles.

        Returns
        -------
        ndarray, shape (d,)
            ``sum_i m_i v_i`` in kg m/s.
        """
        return self.mass @ self.vel

    def center_of_mass(self) -> np.ndarray:
        """Mass-weighted mean position of the alive particles.

        Returns
        -------
        ndarray, shape (d,)
            ``sum_i m_i x_i / sum_i m_i`` in metres (NaN when the set is
            empty).
        """
        return (self.mass @ self.pos) / self.mass.sum()

    def __repr__(self) -> str:
        return f"ParticleSet(n={self._n}, d={self._d}, capacity={self.capacity})"
