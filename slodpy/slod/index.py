"""ClusterIndex: the Python facade over the compiled hybrid subdivision."""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import numpy as np

from slodpy import _validate as V
from slodpy._core._cluster import HybridIndex
from slodpy.particles import Removal
from slodpy.slod.params import SLODParams

__all__ = ["ClusterIndex", "Cell"]


class Cell(NamedTuple):
    """One kd leaf of the hybrid subdivision, for drawing.

    Attributes
    ----------
    region : int
        Region id (0 = everything).
    mass_bin : int
        Mass bin of the clusters in it (the physical top level).
    lo, hi : ndarray, shape (d,)
        The leaf's box in metres: its grid cell cut by the kd splits above it.
    n_clusters : int
        Clusters held.
    """

    region: int
    mass_bin: int
    lo: np.ndarray
    hi: np.ndarray
    n_clusters: int


# the fields' own docstrings (the API reference lists them; the default is "Alias for field 0")
for _field, _doc in (("region", "Region id (int; 0 = everything)."),
                     ("mass_bin", "Mass bin of the clusters in the leaf (int)."),
                     ("lo", "Low corner of the leaf's box in metres, ndarray (d,)."),
                     ("hi", "High corner of the leaf's box in metres, ndarray (d,)."),
                     ("n_clusters", "Clusters held by the leaf (int).")):
    getattr(Cell, _field).__doc__ = _doc
del _field, _doc


def _state_arrays(pos, vel, mass, n, d):
    """``pos``, ``vel`` (n, d) and ``mass`` (n,) as the compiled core needs them.

    The core runs with bounds checks off and reads rows ``< n``, so a short or
    mistyped array would be read out of bounds: refuse it here with an error that
    names the argument.
    """
    out = []
    rows = np.shape(pos)[0] if np.ndim(pos) == 2 else -1
    for name, arr, shape in (("pos", pos, (rows, d)), ("vel", vel, (rows, d)),
                             ("mass", mass, (rows,))):
        if not isinstance(arr, np.ndarray):
            raise TypeError(f"{name} must be a numpy array, got {type(arr).__name__}")
        if arr.dtype != np.float64:
            raise ValueError(f"{name} must be float64, got dtype {arr.dtype}")
        if arr.shape != shape or rows < n:
            raise ValueError(f"{name} must have shape {(max(rows, n),) + shape[1:]} (at least "
                             f"the {n} particles indexed, as many rows as pos), got "
                             f"{arr.shape}")
        if not arr.flags.c_contiguous:
            raise ValueError(f"{name} must be C-contiguous")
        out.append(arr)
    return out


class ClusterIndex:
    """Clusters of the alive particles in a physically based hybrid subdivision.

    A sparse uniform grid hashed on ``(region, mass bin, cell coordinates)``,
    whose cells are subdivided as kd-trees; clusters live in the leaves.
    Every alive particle belongs to exactly one cluster; a singleton is full
    detail. Build one with :meth:`build`; :class:`SLODLayer` keeps it up to date.

    Parameters
    ----------
    params : SLODParams
        Limits of region 0 (all of space).
    d : int
        Spatial dimension, 2 or 3.

    Notes
    -----
    Clusters are reported in a fixed order (the order the engine steps them
    in); ``labels[i]`` is the position in that order of particle ``i``'s
    cluster. The order changes only when :attr:`version` changes.

    Regions: each cluster carries a region id and its limits are looked up in
    per-region tables (region ``r`` uses ``region_params[r]``); the region is
    part of the cell key, so every region has its own grid and trees. Only
    region 0 exists for now (see :meth:`set_region_params`).
    """

    def __init__(self, params: SLODParams, d: int):
        if not isinstance(params, SLODParams):
            raise TypeError(f"params must be SLODParams, got {type(params).__name__}")
        d = V.integer(d, "d")
        if d not in (2, 3):
            raise ValueError(f"d must be 2 or 3, got {d}")
        self.d = d
        self._core = HybridIndex(d, params.leaf_size)
        self.region_params: list[SLODParams] = []
        self.set_region_params(0, params)
        self._order_cache = (-1, None)

    # -- construction ----------------------------------------------------------
    @classmethod
    def build(cls, params: SLODParams, pos, vel, mass) -> ClusterIndex:
        """Cluster particles from scratch: insert each as a singleton, merging as it goes.

        Parameters
        ----------
        params : SLODParams
            Limits of region 0 (all of space).
        pos, vel : array_like, shape (n, d)
            Positions (m) and velocities (m/s), d = 2 or 3.
        mass : array_like, shape (n,)
            Masses (kg), > 0.

        Returns
        -------
        ClusterIndex
            Every particle in exactly one cluster, the limits held.

        Raises
        ------
        ValueError
            If the arrays' shapes disagree or a value is not finite or a mass
            not positive.
        """
        pos = V.as_points(pos, "pos")
        n, d = pos.shape
        vel = V.as_points(vel, "vel", d=d, n=n)
        mass = V.as_masses(mass, "mass", n)
        idx = cls(params, d)
        idx.add(0, n, pos, vel, mass)
        return idx

    def set_region_params(self, region: int, params: SLODParams) -> None:
        """Install the limits of ``region`` in the compiled tables (no re-clustering).

        Use :meth:`configure` to change the limits of a populated index.

        Parameters
        ----------
        region : int
            Region id, >= 0: an existing one, or the next one
            (``len(region_params)``), which is then added.
        params : SLODParams
            The region's limits.

        Raises
        ------
        ValueError
            If ``region`` skips ids (ids are consecutive).
        """
        region = V.integer(region, "region", minimum=0)
        if region > len(self.region_params):
            raise ValueError(
                f"regions are numbered consecutively; next is {len(self.region_params)}")
        q = params.mass_ratio
        self._core.set_region(region, params.max_cluster_size, params.max_breadth,
                              params.grid_cell, params.rest_speed, params.velocity_ratio,
                              math.cos(math.radians(params.relative_angle)), q,
                              params.merge_breadth)
        if region == len(self.region_params):
            self.region_params.append(params)
        else:
            self.region_params[region] = params
        if region == 0:
            self._core.leaf_size = params.leaf_size

    @property
    def params(self) -> SLODParams:
        """The limits of region 0 (all of space), a :class:`SLODParams`."""
        return self.region_params[0]

    # -- changes (all end with the invariants restored) ------------------------
    def add(self, start, stop, pos, vel, mass, regions=None) -> None:
        """Rows ``start:stop`` of the particle arrays are new: cluster them.

        Each new particle is inserted as a singleton and merges into a
        compatible cluster of its kd leaf if there is one.

        Parameters
        ----------
        start : int
            First new row; must equal the number of particles indexed.
        stop : int
            One past the last new row, >= ``start``.
        pos, vel : ndarray, shape (>= stop, d)
            Particle positions (m) and velocities (m/s), float64, C-contiguous.
        mass : ndarray, shape (>= stop,)
            Particle masses (kg), float64; the new rows' > 0.
        regions : array_like of int, shape (stop - start,), optional
            Each new particle's region id (0, the background, if None).

        Raises
        ------
        ValueError
            If ``start`` is not the particle count, the arrays are too short,
            mistyped or not contiguous, a new row is not finite or its mass
            not positive, or a region id is unknown.
        TypeError
            If an array is not a numpy array.
        """
        if start != self._core.n:
            raise ValueError(f"new rows must start at {self._core.n}, got {start}")
        start = V.integer(start, "start", minimum=0)
        stop = V.integer(stop, "stop", minimum=start)
        pos, vel, mass = _state_arrays(pos, vel, mass, start, self.d)
        if stop > pos.shape[0]:
            raise ValueError(f"stop = {stop} is past the {pos.shape[0]} rows of pos")
        if stop > start and not (np.isfinite(pos[start:stop]).all()
                                 and np.isfinite(vel[start:stop]).all()):
            raise ValueError("the new rows' pos and vel must be finite")
        if stop > start and not ((mass[start:stop] > 0).all()
                                 and np.isfinite(mass[start:stop]).all()):
            raise ValueError("the new rows' mass must be > 0 and finite")
        if regions is not None:
            regions = np.ascontiguousarray(regions, dtype=np.int64)
            if regions.shape != (stop - start,) or (regions.size and (
                    regions.min() < 0 or regions.max() >= len(self.region_params))):
                raise ValueError("regions must hold one known region id per new row")
        self._core.add_and_maintain(start, stop, pos, vel, mass, regions)

    def set_regions(self, regions, pos, vel, mass) -> int:
        """Put cluster k in region ``regions[k]`` (cluster order); regroup those that moved.

        A cluster that changes region is taken out of its cell and reinserted
        under the new region's limits (split if over them).

        Parameters
        ----------
        regions : array_like of int, shape (n_clusters,)
            Region id of each cluster, in cluster order.
        pos, vel : ndarray, shape (n, d)
            Particle positions (m) and velocities (m/s), float64.
        mass : ndarray, shape (n,)
            Particle masses (kg), float64.

        Returns
        -------
        int
            How many clusters changed region.

        Raises
        ------
        ValueError
            If ``regions`` has the wrong shape or holds an unknown id.
        """
        pos, vel, mass = _state_arrays(pos, vel, mass, self._core.n, self.d)
        regions = np.ascontiguousarray(regions, dtype=np.int64)
        if regions.shape != (self.n_clusters,):
            raise ValueError(f"regions must have shape ({self.n_clusters},)")
        if regions.size and (regions.min() < 0 or regions.max() >= len(self.region_params)):
            raise ValueError("regions holds an unknown region id")
        changed = self._core.set_regions(self.order, regions)
        if changed:
            self._core.maintain(pos, vel, mass)
        return int(changed)

    def kill(self, removal, pos, vel, mass) -> None:
        """Follow :meth:`ParticleSet.kill`: forget the dead, relabel the moved rows.

        Parameters
        ----------
        removal : Removal
            What the kill did (dead rows, and the survivors moved from
            ``sources`` to ``holes``).
        pos, vel, mass : ndarray
            The particle arrays after the kill, (n, d), (n, d), (n,).

        Notes
        -----
        Costs O(dead + moved + clusters touched), not O(n): each dead
        particle is unlinked from its cluster's (doubly linked) member list
        and each moved one relinked under its new row in O(1); a cluster
        that lost members has the dead subtracted from its mass and
        mass-weighted sums (recomputed from its members when it lost half
        its mass, or when one member is left). Its bounding box is kept: it
        still holds every survivor, and tightening it would cost a walk
        over all the members (see :meth:`bounds`). It is reinserted
        (merging on insertion) only if its centre of mass left its cell's
        kd box or its mass its mass bin, and freed with its leaf pruned if
        none is left.
        """
        if not isinstance(removal, Removal):
            raise TypeError(f"removal must be a Removal, got {type(removal).__name__}")
        n = self._core.n
        if removal.n + removal.dead.size != n:
            raise ValueError(f"removal of {removal.dead.size} rows leaving {removal.n} does "
                             f"not match the {n} particles indexed")
        pos, vel, mass = _state_arrays(pos, vel, mass, removal.n, self.d)
        r = removal
        self._core.kill_rows(np.ascontiguousarray(r.dead, dtype=np.int64),
                             np.ascontiguousarray(r.holes, dtype=np.int64),
                             np.ascontiguousarray(r.sources, dtype=np.int64), r.n,
                             np.ascontiguousarray(r.dead_pos, dtype=np.float64),
                             np.ascontiguousarray(r.dead_vel, dtype=np.float64),
                             np.ascontiguousarray(r.dead_mass, dtype=np.float64),
                             pos, vel, mass)
        self._core.maintain(pos, vel, mass)

    def configure(self, params: SLODParams, pos, vel, mass) -> None:
        """Change the limits of region 0 while running, through incremental maintenance.

        Tighter limits: the clusters that now break them are split (kd split
        at the median of the longest axis). Looser limits or a new grid: every
        cluster is taken out of its leaf and reinserted, merging on insertion
        (static clusters never leave their cells, so they would never merge
        otherwise). Nothing is rebuilt: clusters, slots and member lists stay.

        Parameters
        ----------
        params : SLODParams
            The new limits of region 0.
        pos, vel : ndarray, shape (n, d)
            Particle positions (m) and velocities (m/s), float64.
        mass : ndarray, shape (n,)
            Particle masses (kg), float64.

        Raises
        ------
        TypeError
            If ``params`` is not a :class:`SLODParams`.
        """
        if not isinstance(params, SLODParams):
            raise TypeError(f"settings must be SLODParams, got {type(params).__name__}")
        self.configure_regions([params] + self.region_params[1:], pos, vel, mass)

    def configure_regions(self, params_by_id, pos, vel, mass) -> None:
        """:meth:`configure` for every region at once.

        Parameters
        ----------
        params_by_id : sequence of SLODParams
            ``params_by_id[r]`` is region r's limits; at least as many as the
            regions installed (new ids are added at the end).
        pos, vel : ndarray, shape (n, d)
            Particle positions (m) and velocities (m/s), float64.
        mass : ndarray, shape (n,)
            Particle masses (kg), float64.

        Raises
        ------
        TypeError
            If an entry is not a :class:`SLODParams`.
        ValueError
            If fewer regions are given than are installed (ids are never
            reused, so none can be dropped).
        """
        pos, vel, mass = _state_arrays(pos, vel, mass, self._core.n, self.d)
        params_by_id = list(params_by_id)
        for r, prm in enumerate(params_by_id):
            if not isinstance(prm, SLODParams):
                raise TypeError(f"params_by_id[{r}] must be SLODParams")
        if len(params_by_id) < len(self.region_params):
            raise ValueError("regions cannot be dropped from the tables (ids are never reused)")
        evict = False
        for r, prm in enumerate(params_by_id):
            if r < len(self.region_params):
                old = self.region_params[r]
                if prm == old:
                    continue
                evict |= (prm.grid_cell != old.grid_cell or prm.mass_ratio != old.mass_ratio
                          or prm.coarser_or_looser(old))
            self.set_region_params(r, prm)
        if evict:
            self._core.evict_all()
        else:
            self._core.queue_violators()
        self._core.maintain(pos, vel, mass)

    def permute(self, order) -> None:
        """Follow :meth:`slodpy.ParticleSet.permute`: row ``r`` now holds old row ``order[r]``.

        Nothing about the clusters changes (members, centres, boxes, trees),
        only which rows they are stored in. O(n).

        Parameters
        ----------
        order : array_like of int, shape (n,)
            A permutation of the rows.

        Raises
        ------
        ValueError
            If ``order`` is not a permutation of the ``n`` rows.
        """
        n = self._core.n
        order = np.ascontiguousarray(order, dtype=np.int64)
        if order.shape != (n,):
            raise ValueError(f"order must have shape ({n},), got {order.shape}")
        if n and (order.min() < 0 or order.max() >= n
                  or not np.array_equal(np.bincount(order, minlength=n), np.ones(n))):
            raise ValueError("order must be a permutation of the rows")
        self._core.permute_rows(order)

    def member_order(self) -> np.ndarray:
        """A row order that stores each cluster's members together; O(n).

        Returns
        -------
        ndarray of int64, shape (n,)
            Rows, clusters in cluster order and each cluster's members in its
            member-list order; pass it to :meth:`slodpy.ParticleSet.permute`.
        """
        return self._core.member_rows()

    def reduce(self, pos, vel, mass) -> None:
        """Recompute every cluster's mass and centre of mass from its members.

        Parameters
        ----------
        pos, vel : ndarray, shape (n, d)
            Particle positions (m) and velocities (m/s), float64.
        mass : ndarray, shape (n,)
            Particle masses (kg), float64.
        """
        pos, vel, mass = _state_arrays(pos, vel, mass, self._core.n, self.d)
        self._core.reduce(pos, vel, mass)

    def maintain(self, pos, vel, mass) -> None:
        """Reinsert clusters that left their leaf, split those over the limits, merge.

        Parameters
        ----------
        pos, vel : ndarray, shape (n, d)
            Particle positions (m) and velocities (m/s), float64.
        mass : ndarray, shape (n,)
            Particle masses (kg), float64.
        """
        pos, vel, mass = _state_arrays(pos, vel, mass, self._core.n, self.d)
        self._core.maintain(pos, vel, mass)

    # -- state (checkpoint / restart) ------------------------------------------
    def get_state(self) -> dict:
        """Everything needed to continue this index bit for bit, as plain data.

        Returns
        -------
        dict
            ``"d"`` (int), ``"region_params"`` (one plain dict of
            :class:`SLODParams` fields per region, region 0 first) and
            ``"core"``: the compiled index's fields
            (:meth:`slodpy._core._cluster.HybridIndex.get_state`: numpy arrays
            and Python scalars only). Restore with :meth:`from_state`; the
            particle arrays are not part of it (they live in the
            :class:`slodpy.ParticleSet`).
        """
        return {"d": self.d,
                "region_params": [dataclasses.asdict(p) for p in self.region_params],
                "core": self._core.get_state()}

    @classmethod
    def from_state(cls, state: dict) -> ClusterIndex:
        """The index :meth:`get_state` described, continuing exactly where it stopped.

        Parameters
        ----------
        state : dict
            As returned by :meth:`get_state`.

        Raises
        ------
        ValueError
            Naming the key, if ``state`` lacks a key, has an unknown one, or a
            value of the wrong type, dtype or shape, or if the stored
            structure is inconsistent.
        """
        if not isinstance(state, dict):
            raise TypeError(f"state must be a dict, got {type(state).__name__}")
        for key in ("d", "region_params", "core"):
            if key not in state:
                raise ValueError(f"state[{key!r}] is missing")
        for key in set(state) - {"d", "region_params", "core"}:
            raise ValueError(f"state[{key!r}] is not a key of a ClusterIndex state")
        rp = state["region_params"]
        if not isinstance(rp, (list, tuple)) or not rp or not all(isinstance(p, dict)
                                                                   for p in rp):
            raise ValueError("state['region_params'] must be a non-empty list of dicts")
        try:
            params = [SLODParams(**p) for p in rp]
        except TypeError as e:
            raise ValueError(f"state['region_params']: {e}") from None
        core = state["core"]
        if not isinstance(core, dict):
            raise ValueError("state['core'] must be a dict")
        if core.get("d") != state["d"] or core.get("n_regions") != len(params):
            raise ValueError("state['core'] does not match state['d'] and "
                             "state['region_params'] (dimension, number of regions)")
        idx = cls(params[0], state["d"])
        idx.region_params = params
        idx._core.set_state(core)
        return idx

    # -- views -------------------------------------------------------------------
    @property
    def version(self) -> int:
        """A counter (int) that changes whenever the set or order of clusters changes."""
        return self._core.version

    @property
    def order(self) -> np.ndarray:
        """Internal slot of each cluster, in cluster order (int64, (n_clusters,))."""
        v = self._core.version
        if self._order_cache[0] != v:
            self._order_cache = (v, self._core.order())
        return self._order_cache[1]

    @property
    def n_clusters(self) -> int:
        """Number of clusters (int): the bodies the engine steps."""
        return self._core.n_clusters

    @property
    def n_particles(self) -> int:
        """Number of particles clustered (int)."""
        return self._core.n

    @property
    def labels(self) -> np.ndarray:
        """Cluster of each particle, int64 (n,), values in ``[0, n_clusters)``."""
        alive = np.zeros(self._core.s_used, dtype=np.int64)
        alive[self.order] = np.arange(self.n_clusters)
        return alive[self._core.slot_labels()]

    def cluster_of(self, i) -> np.ndarray | int:
        """Cluster index of particle(s) ``i``.

        Parameters
        ----------
        i : int or array_like of int
            Particle row(s).

        Returns
        -------
        int or ndarray of int64
            The cluster (in cluster order) of each row, shaped as ``i``.
        """
        return self.labels[i]

    def members(self, k: int) -> np.ndarray:
        """Particle rows of cluster ``k``.

        Parameters
        ----------
        k : int
            Cluster index in cluster order, ``0 <= k < n_clusters``.

        Returns
        -------
        ndarray of int64, shape (sizes[k],)
            The member rows, sorted.

        Raises
        ------
        ValueError
            If ``k`` is out of range.
        """
        k = V.integer(k, "k", minimum=0)
        if k >= self.n_clusters:
            raise ValueError(f"k must be < n_clusters = {self.n_clusters}, got {k}")
        return np.sort(self._core.members(int(self.order[k])))

    def _slot(self, name):
        # one field, gathered in cluster order (a copy): not arrays(), which copies every
        # field and the particles' labels (at 1e6 particles, most of a millisecond)
        return self._core.slot_field(name)[self.order]

    @property
    def sizes(self) -> np.ndarray:
        """Particles per cluster, int64 (n_clusters,)."""
        return self._slot("count")

    @property
    def mass(self) -> np.ndarray:
        """Cluster masses in kg, (n_clusters,)."""
        return self._slot("mass")

    @property
    def com_pos(self) -> np.ndarray:
        """Centres of mass in metres, (n_clusters, d)."""
        return self._slot("pos")

    @property
    def com_vel(self) -> np.ndarray:
        """Centre-of-mass velocities in m/s, (n_clusters, d)."""
        return self._slot("vel")

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Boxes holding each cluster's members ``(lo, hi)``, each (n_clusters, d), metres.

        Exactly the members' bounding box, except after deaths: a cluster
        that lost members keeps its box (which still holds the survivors)
        until something walks its members again (a merge, a split, a
        recompute when it lost half its mass). The limits are checked on
        these boxes, so a cluster is never broader than ``max_breadth``.
        """
        return self._slot("lo"), self._slot("hi")

    @property
    def extent(self) -> np.ndarray:
        """Extent per axis of :attr:`bounds` in metres, (n_clusters, d)."""
        lo, hi = self.bounds
        return hi - lo

    @property
    def breadth(self) -> np.ndarray:
        """Breadth (largest extent of :attr:`bounds`) in metres, (n_clusters,)."""
        e = self.extent
        return e.max(axis=1) if e.size else np.zeros(0)

    @property
    def region(self) -> np.ndarray:
        """Region id of each cluster, int64 (n_clusters,)."""
        return self._slot("region")

    @property
    def n_cells(self) -> int:
        """Grid cells held (int; only non-empty cells are kept)."""
        return self._core.h_used

    @property
    def n_nodes(self) -> int:
        """kd nodes alive (int; cell roots included)."""
        return self._core.n_nodes

    def cells(self) -> list[Cell]:
        """Every kd leaf as a box.

        Returns
        -------
        list of Cell
            One per kd leaf: its region, mass bin, box (its grid cell cut by
            the kd splits above it, metres) and cluster count.
        """
        out = []
        for region, mbin, coords, lo, hi, k in self._core.leaves():
            h = self.region_params[region].grid_cell
            c = coords[: self.d].astype(np.float64)
            out.append(Cell(region, mbin, np.maximum(c * h, lo), np.minimum((c + 1) * h, hi), k))
        return out

    def cell_boxes(self) -> np.ndarray:
        """The kd leaves' boxes as one array.

        Returns
        -------
        ndarray, shape (n_leaves, 2, d)
            ``[:, 0]`` the low corners, ``[:, 1]`` the high corners (metres),
            in the order of :meth:`cells`.
        """
        cells = self.cells()
        if not cells:
            return np.zeros((0, 2, self.d))
        return np.stack([np.stack([c.lo, c.hi]) for c in cells])

    def take_counts(self) -> dict:
        """Counts since the last call (then reset).

        Returns
        -------
        dict
            ``n_moves`` (clusters that left their home box), ``n_merges``,
            ``n_splits`` (new clusters made by splitting), ``n_inserts``,
            ``n_candidates`` (merge candidates the inserts examined: their
            cost; full clusters are never examined) (int each), and
            ``merge_dv_max`` / ``merge_dv_mean`` (float, m/s): the largest
            and mean velocity shift of the lighter part over the merges
            (``m_heavy / (m_a + m_b) |v_a - v_b|``; 0 without merges).
        """
        c = self._core
        nm = int(c.n_merges)
        out = {"n_moves": int(c.n_moves), "n_merges": nm,
               "n_splits": int(c.n_splits), "n_inserts": int(c.n_inserts),
               "n_candidates": int(c.n_candidates),
               "merge_dv_max": float(c.merge_dv_max),
               "merge_dv_mean": float(c.merge_dv_sum / nm) if nm else 0.0}
        c.n_moves = c.n_merges = c.n_splits = c.n_inserts = c.n_candidates = 0
        c.merge_dv_max = c.merge_dv_sum = 0.0
        return out

    @property
    def record_merges(self) -> bool:
        """Whether merges are recorded in :attr:`merge_log` (bool, default False).

        When true, every merge appends ``(m_keep, m_other, v_keep, v_other,
        region)`` to :attr:`merge_log` (for tests of the velocity-shift bound);
        set it to False to stop recording (the log is kept).
        """
        return self._core.record_merges

    @record_merges.setter
    def record_merges(self, on):
        self._core.record_merges = bool(on)

    @property
    def merge_log(self) -> list:
        """The merges recorded while :attr:`record_merges` was true, in order.

        Returns
        -------
        list of tuple
            One ``(m_keep, m_other, v_keep, v_other, region)`` per merge: the
            masses (float, kg) of the cluster kept (the one with more
            members) and of the one merged into it, their centre-of-mass
            velocities before the merge (ndarray (d,), m/s) and the region
            id (int). The list is live: the index appends to it; clear
            it with ``merge_log.clear()``.
        """
        return self._core.merge_log

    # -- verification ------------------------------------------------------------
    def check(self, pos, vel, mass) -> None:
        """Recompute everything from scratch and compare; raise AssertionError if wrong.

        Checks: partition of the alive particles (labels and member lists
        agree, counts), stored masses (1e-12 relative) and centres of mass
        (1e-10 of the coordinate scale; singletons bit for bit), boxes (each
        holds its members' bounding box, and equals it for singletons),
        limits (size and breadth of each cluster's region), and the
        grid/kd-tree structure (every cluster in the leaf of its cell and
        mass bin whose box holds its centre, no empty leaf or cell kept, hash
        consistent).

        Parameters
        ----------
        pos, vel : array_like, shape (n, d)
            Particle positions (m) and velocities (m/s).
        mass : array_like, shape (n,)
            Particle masses (kg).

        Raises
        ------
        AssertionError
            Naming the first invariant found broken.
        """
        pos = np.asarray(pos, dtype=np.float64)
        vel = np.asarray(vel, dtype=np.float64)
        mass = np.asarray(mass, dtype=np.float64)
        core = self._core
        n = pos.shape[0]

        def fail(msg):
            raise AssertionError(f"ClusterIndex.check: {msg}")

        if core.n != n:
            fail(f"index holds {core.n} particles, arrays have {n}")
        if core.pending():
            fail(f"{core.pending()} clusters are in no leaf")
        a = core.arrays()
        alive = a["alive"]
        lab = a["labels"]
        su = alive.size
        if int(alive.sum()) != core.n_clusters:
            fail(f"n_clusters = {core.n_clusters} but {int(alive.sum())} slots alive")
        if n:
            if lab.min() < 0 or lab.max() >= su or not alive[lab].all():
                fail("a particle is labelled with a dead or invalid cluster")
        owner, err = core.list_owner()
        if err:
            fail(err)
        if not np.array_equal(owner, lab):
            i = int(np.flatnonzero(owner != lab)[0])
            fail(f"particle {i} labelled {lab[i]} but listed in {owner[i]}")
        counts = np.bincount(lab, minlength=su)
        if n and not np.array_equal(core.singles(), counts[lab] == 1):
            fail("per-particle singleton flags disagree with the cluster sizes")
        if np.any(counts[alive] == 0):
            fail("an alive cluster has no members")
        if not np.array_equal(counts[alive], a["count"][alive]):
            fail("stored cluster sizes differ from the member counts")
        M = np.bincount(lab, weights=mass, minlength=su)
        if not np.allclose(a["mass"][alive], M[alive], rtol=1e-12, atol=0):
            fail("stored cluster masses differ from the members' sums")
        for name, x in (("position", pos), ("velocity", vel)):
            scale = max(1.0, float(np.abs(x).max())) if n else 1.0
            s = np.stack([np.bincount(lab, weights=mass * x[:, j], minlength=su)
                          for j in range(self.d)], axis=1)[alive] / M[alive][:, None]
            stored = a["pos" if name == "position" else "vel"][alive]
            err = np.abs(stored - s).max() if s.size else 0.0
            if err > 1e-10 * scale:
                fail(f"centre-of-mass {name} off by {err:.3g} (scale {scale:.3g})")
            single = alive & (a["count"] == 1)
            if single.any() and not np.array_equal(a["pos" if name == "position" else "vel"][
                    single], x[a["head"][single]]):
                fail(f"a singleton's centre-of-mass {name} is not its particle's, bit for bit")
        lo = np.full((su, self.d), np.inf)
        hi = np.full((su, self.d), -np.inf)
        np.minimum.at(lo, lab, pos)
        np.maximum.at(hi, lab, pos)
        if not (np.all(a["lo"][alive] <= lo[alive]) and np.all(a["hi"][alive] >= hi[alive])):
            fail("a stored box does not hold all its cluster's members")
        single = alive & (counts == 1)
        if not (np.array_equal(lo[single], a["lo"][single])
                and np.array_equal(hi[single], a["hi"][single])):
            fail("a singleton's box is not its particle's position")
        reg = a["region"][alive]
        K = np.array([p.max_cluster_size for p in self.region_params])[reg]
        B = np.array([p.max_breadth for p in self.region_params])[reg]
        if np.any(counts[alive] > K):
            fail(f"a cluster has {int(counts[alive].max())} members, over max_cluster_size")
        br = (a["hi"][alive] - a["lo"][alive]).max(axis=1) if alive.any() else np.zeros(0)
        if np.any(br > B):
            k = int(np.argmax(br - B))
            fail(f"a cluster is {br[k]!r} across, over max_breadth {B[k]!r}")
        err = core.tree_errors()
        if err:
            fail(err)

    def __repr__(self):
        return (f"ClusterIndex(n_particles={self.n_particles}, n_clusters={self.n_clusters}, "
                f"n_cells={self.n_cells}, params={self.params})")
