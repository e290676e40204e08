# cython: language_level=3
"""The physically based hybrid subdivision of SLOD: one index, in rooms.

A sparse uniform grid (a hash of int64 keys ``(region, mass bin, ix, iy,
iz)``) whose cells are subdivided as kd-trees; clusters live in the leaves.
Particles are grouped into clusters held as doubly linked member lists
through the particle rows, so a merge, a split or a death touches only the
members involved. Cluster slots and tree nodes are pools with free lists.

One extension module, one class (``HybridIndex``): its fields are declared,
room by room, in ``_cluster.pxd``; the code lives in the rooms, free
functions on the index included here (direct C calls, no virtual methods):

=========================  ======================================================
``_cluster.pxd``           the fields: what each holds, grouped by room
``_cluster_cells.pxi``     the sparse cell hash: key to root node, tombstones, growth
``_cluster_kdtree.pxi``    the kd node pool: split rule, leaf lists, home boxes, prune
``_cluster_pool.pxi``      the cluster pool and member lists: slots, centres, boxes
``_cluster_merge.pxi``     limits, compatibility, merge, insert, split
``_cluster_step.pxi``      step kernels: reduce, members following their cluster
``_cluster_maintain.pxi``  births, deaths, hits, regions; maintenance from the queues
``_cluster_inspect.pxi``   checks from scratch and views for drawing
``_cluster_state.pxi``     the state as plain data (checkpoint and restart)
``_cluster.pyx``           this file: the Python methods, each a door into a room
=========================  ======================================================

Invariants kept after every public method that changes the structure
(``add_particles``, ``kill_rows``, ``maintain``; checked from scratch by
``slodpy.slod.ClusterIndex.check``):

I1  every alive particle ``i < n`` belongs to exactly one alive cluster slot
    ``member_slot[i]``; the member list of slot ``s`` holds exactly those
    particles.
I2  ``cluster_mass``, ``cluster_pos``, ``cluster_vel`` of a slot are the mass
    and mass-weighted mean position/velocity of its members (a singleton's are
    its particle's, bit for bit); ``cluster_lo``/``cluster_hi`` is a box
    holding every member: exactly their bounding box after any operation that
    walks the members (insert, merge, split, recompute), and the box from
    before after deaths, which only shrink the set (a conservative bound;
    tightening it would cost a walk over all the members of every cluster
    that lost one).
I3  ``cluster_count <= K[region]`` and ``max_j(cluster_hi - cluster_lo) <=
    B[region]``.
I4  each alive cluster is in exactly one leaf: the leaf of the cell keyed
    ``(region, mass_bin(mass), floor(pos / h))`` whose kd box holds its
    centre of mass.
I5  no leaf is empty, and a cell is in the hash table iff its tree holds a
    cluster.

Everything here trusts its inputs (the Python layer validates), except
``set_state``, which checks the dict it is given.
"""
import numpy as np

from cython.parallel cimport prange
from libc.math cimport fabs, floor, log, sqrt, INFINITY
from libc.stdlib cimport qsort

cdef extern from *:
    # a hint to the cache (GCC and Clang); no effect on any result
    void __builtin_prefetch(const void *addr) noexcept nogil
    void prefetch_for_write "__builtin_prefetch"(const void *addr, int rw) noexcept nogil

include "_cluster_cells.pxi"
include "_cluster_kdtree.pxi"
include "_cluster_pool.pxi"
include "_cluster_merge.pxi"
include "_cluster_step.pxi"
include "_cluster_maintain.pxi"
include "_cluster_inspect.pxi"
include "_cluster_state.pxi"


cdef class HybridIndex:
    """Cluster pool, kd-tree node pool and the sparse grid hash of one index.

    Parameters
    ----------
    d : int
        Spatial dimension (2 or 3).
    leaf_size : int
        A kd leaf holding more clusters than this is split at the median.
    """

    def __init__(self, int d, i64 leaf_size=8):
        self.d = d
        self.leaf_size = leaf_size
        self.n = 0
        self.member_slot = np.zeros(16, dtype=np.int64)
        self.member_next = np.full(16, -1, dtype=np.int64)
        self.member_single = np.zeros(16, dtype=np.uint8)
        self.member_prev = np.full(16, -1, dtype=np.int64)
        self.split_rows = np.zeros(16, dtype=np.int64)
        self.cluster_cap = 0
        self.s_used = 0
        self.n_clusters = 0
        self.cluster_free_top = 0
        self.cluster_high = 0
        alloc_clusters(self, 16)
        self.node_cap = 0
        self.nd_used = 0
        self.n_nodes = 0
        self.node_free_top = 0
        alloc_nodes(self, 16)
        self.h_cap = 16
        self.h_used = 0
        self.h_tomb = 0
        self.cell_keys = np.zeros((16, KW), dtype=np.int64)
        self.cell_root = np.full(16, -1, dtype=np.int64)
        self.cell_state = np.zeros(16, dtype=np.int8)
        self.n_regions = 0
        self.region_max_size = np.zeros(0, dtype=np.int64)
        self.region_max_breadth = np.zeros(0)
        self.region_cell_size = np.zeros(0)
        self.region_rest_speed = np.zeros(0)
        self.region_speed_ratio = np.zeros(0)
        self.region_cos_angle = np.zeros(0)
        self.region_log_mass_ratio = np.zeros(0)
        self.region_mass_ratio = np.zeros(0)
        self.region_merge_breadth = np.zeros(0)
        self.insert_stack = np.zeros(16, dtype=np.int64)
        self.pending_queue = np.zeros(16, dtype=np.int64)
        self.contact_queue = np.zeros(16, dtype=np.int64)
        self.n_in_contact = 0
        self.work_ids = np.zeros(16, dtype=np.int64)
        self.work_values = np.zeros(16)
        self.n_insert_stack = 0
        self.n_pending = 0
        self.n_movers = 0
        self.movers_overflowed = False
        self.n_moves = self.n_merges = self.n_splits = self.n_inserts = 0
        self.n_candidates = 0
        self.merge_dv_max = self.merge_dv_sum = 0.0
        self.version = 0
        self.cluster_motion = np.zeros((0, 16))
        self.thread_boxes = np.zeros((0, 0, 6))
        self.record_merges = False
        self.hold_time = 0.0
        self.merge_log = []

    def set_region(self, Py_ssize_t r, i64 K, double B, double h, double rest, double ratio,
                   double cos_angle, double q, double merge_breadth=-1.0):
        """Set the limits of region ``r`` (0 = everything); grow the tables if needed.

        ``q`` is the mass ratio of the mass bins (``inf``: a single bin);
        ``merge_breadth`` (<= B; B if negative) the largest breadth a merge may make.
        """
        if r >= self.n_regions:
            self.region_max_size = _grow(self.region_max_size, r + 1, 0)
            self.region_max_breadth = _grow(self.region_max_breadth, r + 1, 0.0)
            self.region_cell_size = _grow(self.region_cell_size, r + 1, 1.0)
            self.region_rest_speed = _grow(self.region_rest_speed, r + 1, 0.0)
            self.region_speed_ratio = _grow(self.region_speed_ratio, r + 1, 1.0)
            self.region_cos_angle = _grow(self.region_cos_angle, r + 1, 1.0)
            self.region_log_mass_ratio = _grow(self.region_log_mass_ratio, r + 1, 0.0)
            self.region_mass_ratio = _grow(self.region_mass_ratio, r + 1, INFINITY)
            self.region_merge_breadth = _grow(self.region_merge_breadth, r + 1, 0.0)
            self.n_regions = r + 1
        cdef i64 K_before = self.region_max_size[r]
        self.region_max_size[r] = K
        if K > K_before:
            relist_region(self, r)  # full clusters of r have room again: candidates
        self.region_max_breadth[r] = B
        self.region_merge_breadth[r] = B if merge_breadth < 0 or merge_breadth > B \
            else merge_breadth
        self.region_cell_size[r] = h
        self.region_rest_speed[r] = rest
        self.region_speed_ratio[r] = ratio
        self.region_cos_angle[r] = cos_angle
        self.region_mass_ratio[r] = q
        self.region_log_mass_ratio[r] = 0.0 if q == INFINITY else log(q)

    def add_particles(self, Py_ssize_t start, Py_ssize_t stop, const double[:, ::1] pos,
                      const double[:, ::1] vel, const double[::1] mass,
                      const i64[::1] regions=None):
        """Rows ``start:stop`` (== the current n onwards) become singleton clusters.

        See ``add_singletons`` in ``_cluster_maintain.pxi``.
        """
        return add_singletons(self, start, stop, pos, vel, mass, regions)

    def add_and_maintain(self, Py_ssize_t start, Py_ssize_t stop, const double[:, ::1] pos,
                         const double[:, ::1] vel, const double[::1] mass,
                         const i64[::1] regions=None, Py_ssize_t batch=512):
        """:meth:`add_particles` then :meth:`maintain`, in batches of ``batch`` rows whose
        slots stay in cache (the same index, field for field).

        See ``add_and_insert`` in ``_cluster_maintain.pxi``.
        """
        if batch < 1:
            raise ValueError(f"batch must be >= 1, got {batch}")
        return add_and_insert(self, start, stop, pos, vel, mass, regions, batch)

    def reduce(self, const double[:, ::1] pos, const double[:, ::1] vel,
               const double[::1] mass):
        """Centre of mass of every cluster: one pass over the particles, in two fixed halves."""
        with nogil:
            reduce_members(self, pos, vel, mass)

    def reduce_into(self, const double[:, ::1] pos, const double[:, ::1] vel,
                    const double[::1] mass, const i64[::1] order, double[:, ::1] out_pos,
                    double[:, ::1] out_vel, double[::1] out_mass, bint refresh=True,
                    int nthreads=1):
        """:meth:`reduce` (if ``refresh``, on up to two threads: the result does not
        depend on it), then copy slot ``order[k]``'s state to row k.

        Without ``refresh`` the stored centres of mass are used: every
        operation that changes a cluster's members or their state keeps them
        (recomputing from the members or by the merge formula), and the
        scatter moves the members by exactly the CoM's change.
        """
        cdef Py_ssize_t k, j, d = self.d, m = order.shape[0]
        cdef i64 s
        with nogil:
            if refresh:
                reduce_members(self, pos, vel, mass, nthreads)
            for k in range(m):
                s = order[k]
                out_mass[k] = self.cluster_mass[s]
                for j in range(d):
                    out_pos[k, j] = self.cluster_pos[s, j]
                    out_vel[k, j] = self.cluster_vel[s, j]

    def scatter(self, const i64[::1] order, const double[:, ::1] new_pos,
                const double[:, ::1] new_vel, double[:, ::1] pos, double[:, ::1] vel,
                int nthreads):
        """Move members by their cluster's change of CoM position and velocity.

        See ``scatter_rigid`` in ``_cluster_step.pxi``.
        """
        return scatter_rigid(self, order, new_pos, new_vel, pos, vel, nthreads)

    def scatter_motion(self, const i64[::1] order, const double[:, ::1] new_pos,
                       const double[:, ::1] new_vel, double[:, ::1] pos, double[:, ::1] vel,
                       int mode, double dt, double e, double f1, double f2,
                       const double[:, :, ::1] jx, const double[:, :, ::1] jv, bint with_jv,
                       int nthreads=1):
        """Members follow their cluster keeping their internal motion (``mode`` 1: drift,
        2: affine), on ``nthreads`` threads (the result does not depend on it).

        See ``scatter_following`` in ``_cluster_step.pxi``.
        """
        return scatter_following(self, order, new_pos, new_vel, pos, vel, mode, dt, e, f1, f2, jx,
                                 jv, with_jv, nthreads)

    def permute_rows(self, const i64[::1] order):
        """Follow a reordering of the particle rows: row ``r`` now holds old row

        See ``renumber_rows`` in ``_cluster_pool.pxi``.
        """
        return renumber_rows(self, order)

    def member_rows(self):
        """Every alive slot's members in slot order, each list walked in its own order

        See ``rows_by_cluster`` in ``_cluster_pool.pxi``.
        """
        return rows_by_cluster(self)

    def counts_in(self, const i64[::1] order):
        """Members of slot ``order[k]`` for every k, int64 (m,)."""
        out = np.empty(order.shape[0], dtype=np.int64)
        cdef i64[::1] o = out
        cdef Py_ssize_t k
        for k in range(order.shape[0]):
            o[k] = self.cluster_count[order[k]]
        return out

    def split_hits(self, const i64[::1] idx, const unsigned char[::1] hit,
                   const double[:, ::1] pos, const double[:, ::1] vel,
                   const double[::1] mass):
        """Split the particles ``idx`` that a collider corrected off their clusters.

        See ``split_off_hits`` in ``_cluster_maintain.pxi``.
        """
        return split_off_hits(self, idx, hit, pos, vel, mass)

    def kill_rows(self, const i64[::1] dead, const i64[::1] holes, const i64[::1] sources,
                  Py_ssize_t n_new, const double[:, ::1] dead_pos, const double[:, ::1] dead_vel,
                  const double[::1] dead_mass, const double[:, ::1] pos,
                  const double[:, ::1] vel, const double[::1] mass):
        """Follow a swap-remove of the particles in O(dead + moved + touched clusters).

        See ``remove_rows`` in ``_cluster_maintain.pxi``.
        """
        return remove_rows(self, dead, holes, sources, n_new, dead_pos, dead_vel, dead_mass, pos,
                           vel, mass)

    def evict_all(self):
        """Take every cluster out of the tree (all get reinserted by :meth:`maintain`).

        See ``evict_every_cluster`` in ``_cluster_maintain.pxi``.
        """
        return evict_every_cluster(self)

    def set_regions(self, const i64[::1] order, const i64[::1] regions):
        """Move cluster ``order[k]`` to region ``regions[k]``; requeue those that changed.

        See ``move_to_regions`` in ``_cluster_maintain.pxi``.
        """
        return move_to_regions(self, order, regions)

    def queue_violators(self):
        """Queue the clusters over their region's limits (after the limits were tightened).

        See ``queue_over_limits`` in ``_cluster_maintain.pxi``.
        """
        return queue_over_limits(self)

    def maintain(self, const double[:, ::1] pos, const double[:, ::1] vel,
                 const double[::1] mass):
        """Incremental maintenance: reinsert movers, split oversized clusters, merge, prune.

        See ``maintain_queued`` in ``_cluster_maintain.pxi``.
        """
        return maintain_queued(self, pos, vel, mass)

    def get_state(self):
        """Every field needed to continue this index bit for bit, as a dict.

        Returns
        -------
        dict
            Plain numpy arrays (copies) and Python scalars; the keys are listed
            in ``_STATE_ARRAYS`` (arrays, with the scalar giving their length)
            and ``_STATE_INTS``/``_STATE_FLOATS``/``_STATE_BOOLS`` of
            ``_cluster_state.pxi``, whose ``state_of`` builds it. Scratch is left
            out: every call clears what it reads of it.
        """
        return state_of(self)

    def set_state(self, state):
        """Become the index :meth:`get_state` returned (any earlier content is dropped).

        Parameters
        ----------
        state : dict
            As returned by :meth:`get_state` (possibly of another object, or
            read back from a file: numpy scalars are accepted for the scalars).

        Raises
        ------
        ValueError
            Naming the key, if a key is missing or unknown, a scalar or array
            has the wrong type, dtype or shape, an index points out of range,
            or the member lists or the cell/kd structure are inconsistent
            (then this object is left empty).

        Notes
        -----
        ``restore_state`` in ``_cluster_state.pxi``.
        """
        return restore_state(self, state)

    def order(self):
        """Alive slots in increasing order (the order clusters are stepped in)."""
        return np.flatnonzero(np.asarray(self.cluster_alive[: self.s_used]))

    def _slot_views(self):
        """The per-slot arrays by name, as views of their first ``s_used`` slots."""
        su = self.s_used
        return dict(count=self.cluster_count[:su], mass=self.cluster_mass[:su],
                    pos=self.cluster_pos[:su], vel=self.cluster_vel[:su],
                    lo=self.cluster_lo[:su], hi=self.cluster_hi[:su],
                    region=self.cluster_region[:su], leaf=self.cluster_leaf[:su],
                    head=self.cluster_first_member[:su])

    def arrays(self):
        """Copies of the slot arrays (first ``s_used`` slots) and the particle labels."""
        out = dict(alive=np.asarray(self.cluster_alive[: self.s_used]).astype(bool))
        out.update({k: np.asarray(v).copy() for k, v in self._slot_views().items()})
        out["labels"] = np.asarray(self.member_slot[: self.n]).copy()
        return out

    def slot_field(self, name):
        """A view of one slot array of :meth:`arrays` (first ``s_used`` slots; not
        ``alive`` or ``labels``): what :meth:`arrays` copies, one field at a time,
        without copying the others (the particles' labels among them)."""
        views = self._slot_views()
        if name not in views:
            raise ValueError(f"name must be a slot field of arrays() other than 'alive' and "
                             f"'labels', got {name!r}")
        return np.asarray(views[name])

    def slot_mass(self):
        return np.asarray(self.cluster_mass[: self.s_used])

    def slot_pos(self):
        return np.asarray(self.cluster_pos[: self.s_used])

    def slot_vel(self):
        return np.asarray(self.cluster_vel[: self.s_used])

    def slot_labels(self):
        return np.asarray(self.member_slot[: self.n])

    def slot_bounds(self):
        """Views of the members' bounding boxes ``(lo, hi)``, each (s_used, d)."""
        return (np.asarray(self.cluster_lo[: self.s_used]),
                np.asarray(self.cluster_hi[: self.s_used]))

    def half_breadths(self, const i64[::1] order):
        """Half the widest side of each slot's box, ``0.5 * max_j (hi - lo)`` (>= 0),
        for the slots ``order`` (float64, (m,)): SLOD's ``body_size``."""
        cdef Py_ssize_t k, j, d = self.d, m = order.shape[0]
        cdef i64 s
        cdef double w, best
        out = np.empty(m)
        cdef double[::1] o = out
        with nogil:
            for k in range(m):
                s = order[k]
                best = 0.0
                for j in range(d):
                    w = self.cluster_hi[s, j] - self.cluster_lo[s, j]
                    if w > best:
                        best = w
                o[k] = 0.5 * best
        return out

    def alive_mask(self):
        """View of the alive flags of the slots (uint8, s_used)."""
        return np.asarray(self.cluster_alive[: self.s_used])

    def members_of(self, const unsigned char[::1] mask):
        """Rows of the members of every alive slot ``s`` with ``mask[s]``, each once.

        See ``rows_of_slots`` in ``_cluster_inspect.pxi``.
        """
        return rows_of_slots(self, mask)

    def singles(self):
        """The per-particle singleton flags (bool copy)."""
        return np.asarray(self.member_single[: self.n]).astype(bool)

    def members(self, i64 s):
        """Particle rows of slot ``s`` in list order."""
        out = []
        cdef i64 i = self.cluster_first_member[s]
        while i != -1:
            out.append(i)
            i = self.member_next[i]
        return np.array(out, dtype=np.int64)

    def list_owner(self):
        """Owner slot of each particle found by walking every member list (-1: none).

        See ``list_owner_errors`` in ``_cluster_inspect.pxi``.
        """
        return list_owner_errors(self)

    def tree_errors(self, bint geometry=True):
        """Check the grid and kd-trees (I4, I5); return '' or the first violation.

        See ``tree_structure_errors`` in ``_cluster_inspect.pxi``.
        """
        return tree_structure_errors(self, geometry)

    def leaves(self):
        """Every kd leaf as ``(region, mass_bin, cell (3,), lo (d,), hi (d,), n_clusters)``.

        See ``leaf_boxes`` in ``_cluster_inspect.pxi``.
        """
        return leaf_boxes(self)

    def cell_size(self, Py_ssize_t r):
        return self.region_cell_size[r]

    def pending(self):
        """Alive clusters in no leaf (0 after :meth:`maintain`)."""
        cdef Py_ssize_t s, k = 0
        for s in range(self.s_used):
            k += self.cluster_alive[s] and self.cluster_leaf[s] == -1
        return k
