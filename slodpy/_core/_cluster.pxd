# cython: language_level=3
"""The fields of :class:`HybridIndex`, room by room: what each holds, nothing that acts.

Every room of the compiled SLOD core (``_cluster_*.pxi``, included by
``_cluster.pyx`` into one extension module) reads and writes these fields;
declaring them here, grouped by the room that owns them, is the map of the
state. Rows of the particle arrays are *rows*; cluster pool entries are
*slots*; kd pool entries are *nodes*. ``-1`` is "none" in every link.
"""

ctypedef long long i64
ctypedef unsigned long long u64

cdef enum:
    KW = 5          # words of a cell key: region, mass bin, ix, iy, iz (iz = 0 in 2-D)
    MAXSTACK = 256  # depth of the median-split stack of split_cluster (halving: <= 64 used)
    # rows ahead whose cache lines a pass over a cluster's scattered rows asks for early
    _PREFETCH_AHEAD = 16

# bits of HybridIndex.cluster_flags (each marks a slot as queued once, so no queue holds a
# slot twice and no scan over all slots is needed to find them)
cdef enum:
    FLAG_PENDING = 1   # in pending_queue: out of the tree, waiting to be split/inserted
    FLAG_MOVER = 2     # in mover_queue: its centre left its home box or it broke the limits
    FLAG_CONTACT = 4   # in contact_queue: corrected by a collider, takes no merges this step
    FLAG_FULL = 8      # in its leaf's list of full clusters (node_first_full), not merge candidates
    FLAG_SPLIT = 16    # maintain_queued: to be split, its members gathered by a pass over the rows


cdef class HybridIndex:
    # ---- sizes (public: read by slodpy.slod.index and the tests)
    cdef public int d                    # spatial dimension, 2 or 3
    cdef public Py_ssize_t n             # particle rows indexed
    cdef public i64 leaf_size            # a kd leaf holding more clusters is split

    # ---- member lists (_cluster_pool.pxi): a doubly linked list per slot, through the rows
    cdef i64[::1] member_slot            # (rows,) slot of the cluster each row belongs to
    cdef i64[::1] member_next            # (rows,) next row of the same cluster, -1 at the end
    cdef i64[::1] member_prev            # (rows,) previous row, -1 at the head
    # (rows,) 1 if the row is a cluster of its own: the step kernels skip it (it is assigned
    # its cluster's new state, not moved by a difference, so full detail stays bit-exact)
    cdef unsigned char[::1] member_single

    # ---- cluster pool (_cluster_pool.pxi); slots [0, s_used) have been handed out
    cdef public Py_ssize_t s_used, n_clusters   # slots handed out; of those, alive
    cdef Py_ssize_t cluster_cap, cluster_free_top
    # most clusters alive at once lately (raised by cluster_new, decays by 1/32 per
    # maintain): the slots are compacted when their range is far beyond it
    cdef Py_ssize_t cluster_high
    cdef i64[::1] cluster_free           # stack of freed slots, top at cluster_free_top
    cdef unsigned char[::1] cluster_alive
    cdef i64[::1] cluster_first_member, cluster_last_member  # member list ends (rows)
    cdef i64[::1] cluster_count          # members
    cdef i64[::1] cluster_region         # region id: whose limits apply, part of its cell key
    cdef double[::1] cluster_mass        # kg, sum of the members'
    cdef double[:, ::1] cluster_pos      # (slots, d) centre of mass, m
    cdef double[:, ::1] cluster_vel      # (slots, d) centre-of-mass velocity, m/s
    # (slots, d) a box holding every member, m: exact after a walk over the members,
    # conservative after deaths (see I2 in _cluster.pyx)
    cdef double[:, ::1] cluster_lo, cluster_hi
    cdef unsigned char[::1] cluster_flags  # FLAG_* bits
    cdef unsigned char[::1] cluster_seen   # scratch: a slot counted once in a batch (else 0)
    cdef i64[::1] cluster_renumber         # scratch of compact_slots: old slot -> new slot

    # ---- where a slot sits in the tree (_cluster_kdtree.pxi)
    cdef i64[::1] cluster_leaf           # kd leaf (node) holding it, -1 while out of the tree
    cdef i64[::1] cluster_leaf_prev, cluster_leaf_next  # the leaf's list of clusters
    cdef i64[::1] cluster_mass_bin       # mass bin of its cell key when it was inserted
    cdef i64[:, ::1] cluster_cell        # (slots, 3) grid cell of its key when inserted
    # (slots, d) home box: its kd leaf's box cut by its grid cell. A centre inside it is in
    # the right leaf, so the step kernels find movers with 2 d compares and no hash look-up
    cdef double[:, ::1] cluster_home_lo, cluster_home_hi

    # ---- step scratch (_cluster_step.pxi): rows of 8 doubles, one 64-byte line per slot
    cdef double[:, ::1] cluster_sums     # reduce: mass, m x (d), m v (d) of the members
    cdef double[:, ::1] cluster_sums_hi  # the same sums over the second half of the rows
    cdef double[:, ::1] cluster_shift    # rigid scatter: [_, dX (d), dV (d)] of the step
    cdef double[:, ::1] cluster_motion   # drift/affine scatter: per-slot table, 128-byte rows
    cdef double[:, :, ::1] thread_boxes  # threaded members' pass: boxes of threads 1.. (scratch)

    # ---- kd node pool (_cluster_kdtree.pxi); nodes [0, nd_used) have been handed out
    cdef public Py_ssize_t nd_used, n_nodes    # nodes handed out; of those, alive
    cdef Py_ssize_t node_cap, node_free_top
    cdef i64[::1] node_free              # stack of freed nodes
    cdef unsigned char[::1] node_alive
    cdef i64[::1] node_parent, node_left, node_right  # -1: root / leaf
    cdef i64[::1] node_axis              # split axis of an internal node
    cdef double[::1] node_split          # split value: left holds x[axis] < split
    cdef double[:, ::1] node_lo, node_hi  # (nodes, d) kd box, +-inf where only the cell bounds it
    cdef i64[::1] node_first_cluster     # a leaf's first merge candidate (slot), -1 if none
    cdef i64[::1] node_first_full        # a leaf's first full cluster (K members), -1 if none
    cdef i64[::1] node_count             # clusters in a leaf
    cdef i64[:, ::1] node_key            # (nodes, KW) a root's cell key (copied when it changes)

    # ---- sparse cell hash (_cluster_cells.pxi): open addressing, linear probing
    cdef public Py_ssize_t h_cap, h_used, h_tomb  # capacity (power of 2), cells, tombstones
    cdef i64[:, ::1] cell_keys           # (h_cap, KW)
    cdef i64[::1] cell_root              # root node of the cell's kd-tree, -1 if none
    cdef signed char[::1] cell_state     # 0 never used, 1 holds a cell, 2 tombstone

    # ---- per-region limits (set_region); region 0 is all of space
    cdef public Py_ssize_t n_regions
    cdef i64[::1] region_max_size        # K: members per cluster
    cdef double[::1] region_max_breadth  # B, m: a cluster broader is split
    # m, <= B: the breadth a merge may make, and a split's pieces (hysteresis for spreading)
    cdef double[::1] region_merge_breadth
    cdef double[::1] region_cell_size    # h, m: edge of the grid cells
    cdef double[::1] region_rest_speed   # m/s: closer velocities are always compatible
    cdef double[::1] region_speed_ratio  # min/max speed at least this
    cdef double[::1] region_cos_angle    # cosine of the largest angle between velocities
    cdef double[::1] region_mass_ratio   # q: masses within this ratio (inf: one bin)
    cdef double[::1] region_log_mass_ratio  # log(q), 0 for q = inf (one mass bin)

    # ---- queues between calls (_cluster_maintain.pxi) and scratch of one call
    cdef i64[::1] pending_queue          # slots out of the tree, to split or insert
    cdef i64[::1] mover_queue            # slots in the tree that left home (cap: cluster_cap)
    cdef i64[::1] contact_queue          # slots with FLAG_CONTACT, cleared by maintain
    cdef Py_ssize_t n_pending, n_movers, n_in_contact, n_insert_stack
    cdef bint movers_overflowed          # mover_queue was full: maintain scans every slot
    cdef i64[::1] insert_stack           # slots to insert, within one maintain
    cdef i64[::1] work_ids               # scratch: slots or rows of one operation
    cdef i64[::1] split_rows             # scratch of maintain_queued: members of the FLAG_SPLIT
    cdef double[::1] work_values         # scratch: coordinates to sort (leaf_split)

    # ---- the particle arrays of the current call (bind_particles), read by recompute/split
    cdef const double[:, ::1] bound_pos
    cdef const double[:, ::1] bound_vel
    cdef const double[::1] bound_mass

    # ---- counters (public: ClusterIndex.take_counts resets them)
    cdef public i64 n_moves, n_merges, n_splits, n_inserts
    cdef public i64 n_candidates         # merge candidates inserts examined (their cost)
    cdef public i64 version              # changes whenever the set or order of slots changes
    cdef public double merge_dv_max, merge_dv_sum  # lighter part's velocity shift, m/s
    cdef public bint record_merges
    cdef public double hold_time         # s; > 0 when members keep their motion (may_merge)
    cdef public object merge_log
