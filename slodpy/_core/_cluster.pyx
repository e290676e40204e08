# cython: language_level=3
"""The physically based hybrid subdivision of SLOD, and cluster merge/split.

A sparse uniform grid (an open-addressing hash table of int64 keys
``(region, mass bin, ix, iy, iz)``) whose cells are subdivided as kd-trees;
clusters live in the leaves. Particles are grouped into clusters held as
doubly linked lists (``head``/``nxt``/``prv``/``tail``), so a merge, a split
or a death touches only the members involved. Cluster slots and tree nodes
are pools with free lists.

Invariants kept after every public method that changes the structure
(``add_particles``, ``kill_rows``, ``maintain``; checked from scratch by
``slodpy.slod.ClusterIndex.check``):

I1  every alive particle ``i < n`` belongs to exactly one alive cluster slot
    ``labels[i]``; the member list of slot ``s`` holds exactly those particles.
I2  ``c_mass``, ``c_pos``, ``c_vel`` of a slot are the mass and mass-weighted
    mean position/velocity of its members (a singleton's are its particle's,
    bit for bit); ``c_lo``/``c_hi`` is a box holding every member: exactly
    their bounding box after any operation that walks the members (insert,
    merge, split, recompute), and the box from before after deaths, which
    only shrink the set (a conservative bound; tightening it would cost a
    walk over all the members of every cluster that lost one).
I3  ``c_count <= K[region]`` and ``max_j(c_hi - c_lo) <= B[region]``.
I4  each alive cluster is in exactly one leaf: the leaf of the cell keyed
    ``(region, mass_bin(c_mass), floor(c_pos / h))`` whose kd box holds ``c_pos``.
I5  no leaf is empty, and a cell is in the hash table iff its tree holds a cluster.

Everything here trusts its inputs (the Python layer validates).
"""
import numpy as np

from cython.parallel cimport prange
from libc.math cimport fabs, floor, log, sqrt, INFINITY
from libc.stdlib cimport qsort

ctypedef long long i64
ctypedef unsigned long long u64

cdef enum:
    KW = 5          # key words: region, mass bin, ix, iy, iz
    MAXSTACK = 256  # depth of the median-split stack (halving: depth <= 64)

cdef double COORD_CLAMP = 4.0e18


cdef inline i64 cell_coord(double x, double h) noexcept nogil:
    """Grid cell of ``x``: the ``q`` with ``q * h <= x < (q + 1) * h`` as computed in floats.

    The products are what the home boxes store, so the two tests always agree.
    """
    cdef double q = floor(x / h)
    if q > COORD_CLAMP:
        return <i64>COORD_CLAMP
    elif q < -COORD_CLAMP:
        return <i64>(-COORD_CLAMP)
    if x < q * h:
        q -= 1.0
    elif x >= (q + 1.0) * h:
        q += 1.0
    return <i64>q


cdef inline i64 mass_bin(double m, double logq) noexcept nogil:
    """Log-spaced mass bin ``floor(log(m) / log(q))``; one bin when logq == 0 (q = inf)."""
    if logq == 0.0:
        return 0
    return <i64>floor(log(m) / logq)


cdef inline u64 mix64(u64 z) noexcept nogil:
    z = (z ^ (z >> 30)) * <u64>0xbf58476d1ce4e5b9ULL
    z = (z ^ (z >> 27)) * <u64>0x94d049bb133111ebULL
    return z ^ (z >> 31)


cdef inline u64 hash_key(const i64* k) noexcept nogil:
    cdef u64 h = <u64>0x9E3779B97F4A7C15ULL
    cdef int t
    for t in range(KW):
        h = mix64(h ^ (<u64>k[t] + <u64>(t + 1) * <u64>0x9E3779B97F4A7C15ULL))
    return h


cdef int cmp_double(const void* a, const void* b) noexcept nogil:
    cdef double x = (<const double*>a)[0]
    cdef double y = (<const double*>b)[0]
    return (x > y) - (x < y)


def _rows64(Py_ssize_t rows):
    """Zeroed (rows, 8) float64 scratch whose rows are 64-byte cache lines."""
    raw = np.zeros(rows * 8 + 8)
    off = (-raw.ctypes.data % 64) // 8
    return raw[off: off + rows * 8].reshape(rows, 8)


def _grow(arr, Py_ssize_t cap, fill):
    """Return ``arr`` enlarged to ``cap`` rows, new rows set to ``fill``."""
    arr = np.asarray(arr)
    new = np.empty((cap,) + arr.shape[1:], dtype=arr.dtype)
    new[...] = fill
    new[: arr.shape[0]] = arr
    return new


cdef inline void _shift3(Py_ssize_t i, const i64* lab, const double* sc, double* p,
                         double* v) noexcept nogil:
    """Member ``i`` (3-D) moved by its cluster's shift row: ``sc[8 s + 1:4]`` for the
    position, ``sc[8 s + 4:7]`` for the velocity (loaded before the stores: the rows may
    alias nothing, but the compiler cannot know)."""
    cdef const double* q = sc + 8 * lab[i]
    cdef double a0 = q[1], a1 = q[2], a2 = q[3], b0 = q[4], b1 = q[5], b2 = q[6]
    p += 3 * i
    v += 3 * i
    p[0] += a0
    p[1] += a1
    p[2] += a2
    v[0] += b0
    v[1] += b1
    v[2] += b2


cdef void _shift_members(Py_ssize_t a, Py_ssize_t b, Py_ssize_t d, const i64[::1] lab,
                         const unsigned char[::1] sgl, const double[:, ::1] sc,
                         double[:, ::1] pos, double[:, ::1] vel) noexcept nogil:
    """Serial member shift of rows a:b (singletons were assigned already)."""
    cdef Py_ssize_t i, j
    cdef i64 s
    if d == 3 and b > a:
        for i in range(a, b):
            if not sgl[i]:
                _shift3(i, &lab[0], &sc[0, 0], &pos[0, 0], &vel[0, 0])
        return
    for i in range(a, b):
        if sgl[i]:
            continue
        s = lab[i]
        for j in range(d):
            pos[i, j] += sc[s, 1 + j]
            vel[i, j] += sc[s, 1 + d + j]


cdef void _drift_members(Py_ssize_t n, Py_ssize_t d, double dt, const i64* lab,
                         const unsigned char* sgl, double* T, Py_ssize_t w,
                         double* pos, double* vel) noexcept nogil:
    """Drift: member ``i`` of slot ``s`` moves by its cluster's change of CoM plus its own
    velocity relative to the cluster, ``x += (dX - V_old dt) + v dt``, and its velocity
    by the cluster's change, ``v += dV``. Row ``T[w s:]`` (128-byte aligned) holds
    ``dX - V_old dt``, ``dV`` and the box ``lo, hi`` that grows to hold the member
    (d each): one pair of cache lines per member."""
    cdef Py_ssize_t i, j
    cdef double* t
    cdef double* p
    cdef double* v
    cdef double x, x0, x1, x2, v0, v1, v2
    if d == 3:
        for i in range(n):
            if sgl[i]:
                continue
            t = T + w * lab[i]
            p = pos + 3 * i
            v = vel + 3 * i
            v0 = v[0]
            v1 = v[1]
            v2 = v[2]
            x0 = p[0] + t[0] + v0 * dt
            x1 = p[1] + t[1] + v1 * dt
            x2 = p[2] + t[2] + v2 * dt
            v0 = v0 + t[3]
            v1 = v1 + t[4]
            v2 = v2 + t[5]
            t[6] = min(t[6], x0)
            t[7] = min(t[7], x1)
            t[8] = min(t[8], x2)
            t[9] = max(t[9], x0)
            t[10] = max(t[10], x1)
            t[11] = max(t[11], x2)
            p[0] = x0
            p[1] = x1
            p[2] = x2
            v[0] = v0
            v[1] = v1
            v[2] = v2
        return
    for i in range(n):
        if sgl[i]:
            continue
        t = T + w * lab[i]
        p = pos + d * i
        v = vel + d * i
        for j in range(d):
            x = p[j] + t[j] + v[j] * dt
            p[j] = x
            v[j] = v[j] + t[d + j]
            t[2 * d + j] = min(t[2 * d + j], x)  # branch-free: which member is extreme is random
            t[3 * d + j] = max(t[3 * d + j], x)


cdef void _affine_members(Py_ssize_t n, Py_ssize_t d, double e, double f1, double f2,
                          bint with_jv, const i64* lab, const unsigned char* sgl, double* T,
                          Py_ssize_t w, double* pos, double* vel) noexcept nogil:
    """Affine: member ``i`` at offset ``r = x - X_old`` with relative velocity
    ``u = v - V_old`` feels ``g = J_x r + J_v u`` beyond its cluster's acceleration, and
    the isotropic drag ``-k u`` exactly: ``u' = e u + f1 g``, ``r' = r + f1 u + f2 g``
    with ``e = exp(-k dt)``, ``f1 = (1 - e) / k``, ``f2 = (dt - f1) / k`` (``dt`` and
    ``dt^2 / 2`` at k = 0); then ``x = X_new + r'``, ``v = V_new + u'``. Row ``T[w s:]``
    (128-byte aligned) holds ``lo, hi`` (the box, grown to hold the member),
    ``X_old, V_old, X_new, V_new`` (d each), ``J_x`` and, if ``with_jv``, ``J_v``
    (d x d, row-major)."""
    cdef Py_ssize_t i, j, b
    cdef double* t
    cdef const double* jx
    cdef const double* jv
    cdef double* p
    cdef double* v
    cdef double r[3]
    cdef double u[3]
    cdef double g, x
    for i in range(n):
        if sgl[i]:
            continue
        t = T + w * lab[i]
        jx = t + 6 * d
        jv = jx + d * d
        p = pos + d * i
        v = vel + d * i
        for j in range(d):
            r[j] = p[j] - t[2 * d + j]
            u[j] = v[j] - t[3 * d + j]
        for j in range(d):
            g = 0.0
            for b in range(d):
                g = g + jx[d * j + b] * r[b]
            if with_jv:
                for b in range(d):
                    g = g + jv[d * j + b] * u[b]
            x = t[4 * d + j] + (r[j] + f1 * u[j] + f2 * g)
            p[j] = x
            v[j] = t[5 * d + j] + (e * u[j] + f1 * g)
            t[j] = min(t[j], x)
            t[d + j] = max(t[d + j], x)


def _aligned_rows(Py_ssize_t rows, Py_ssize_t width):
    """Zeroed (rows, width) float64 table whose rows start on 128-byte boundaries
    (``width`` a multiple of 16): a row is one pair of cache lines, or a few."""
    raw = np.zeros(rows * width + 16)
    off = (-raw.ctypes.data % 128) // 8
    return raw[off: off + rows * width].reshape(rows, width)


# ---------------------------------------------------------------------------- state
#: Version of the dict of :meth:`HybridIndex.get_state` (bumped if its keys change).
STATE_FORMAT = 1

# (key, dtype, rows: the scalar key giving the row count, columns: None, "d" or a number)
_STATE_ARRAYS = (
    ("member_slot", np.int64, "n", None),
    ("member_next", np.int64, "n", None),
    ("member_prev", np.int64, "n", None),
    ("member_single", np.uint8, "n", None),
    ("cluster_free", np.int64, "cluster_free_top", None),
    ("cluster_first_member", np.int64, "slots_used", None),
    ("cluster_last_member", np.int64, "slots_used", None),
    ("cluster_count", np.int64, "slots_used", None),
    ("cluster_leaf", np.int64, "slots_used", None),
    ("cluster_leaf_prev", np.int64, "slots_used", None),
    ("cluster_leaf_next", np.int64, "slots_used", None),
    ("cluster_region", np.int64, "slots_used", None),
    ("cluster_mass_bin", np.int64, "slots_used", None),
    ("cluster_cell", np.int64, "slots_used", 3),
    ("cluster_alive", np.uint8, "slots_used", None),
    ("cluster_flags", np.uint8, "slots_used", None),
    ("cluster_mass", np.float64, "slots_used", None),
    ("cluster_pos", np.float64, "slots_used", "d"),
    ("cluster_vel", np.float64, "slots_used", "d"),
    ("cluster_lo", np.float64, "slots_used", "d"),
    ("cluster_hi", np.float64, "slots_used", "d"),
    ("cluster_home_lo", np.float64, "slots_used", "d"),
    ("cluster_home_hi", np.float64, "slots_used", "d"),
    ("node_free", np.int64, "node_free_top", None),
    ("node_parent", np.int64, "nodes_used", None),
    ("node_left", np.int64, "nodes_used", None),
    ("node_right", np.int64, "nodes_used", None),
    ("node_axis", np.int64, "nodes_used", None),
    ("node_first_cluster", np.int64, "nodes_used", None),
    ("node_count", np.int64, "nodes_used", None),
    ("node_split", np.float64, "nodes_used", None),
    ("node_lo", np.float64, "nodes_used", "d"),
    ("node_hi", np.float64, "nodes_used", "d"),
    ("node_key", np.int64, "nodes_used", KW),
    ("node_alive", np.uint8, "nodes_used", None),
    ("cell_keys", np.int64, "cell_cap", KW),
    ("cell_root", np.int64, "cell_cap", None),
    ("cell_state", np.int8, "cell_cap", None),
    ("region_max_size", np.int64, "n_regions", None),
    ("region_max_breadth", np.float64, "n_regions", None),
    ("region_merge_breadth", np.float64, "n_regions", None),
    ("region_cell_size", np.float64, "n_regions", None),
    ("region_rest_speed", np.float64, "n_regions", None),
    ("region_speed_ratio", np.float64, "n_regions", None),
    ("region_cos_angle", np.float64, "n_regions", None),
    ("region_mass_ratio", np.float64, "n_regions", None),
    ("region_log_mass_ratio", np.float64, "n_regions", None),
    ("pending", np.int64, "n_pending", None),
    ("movers", np.int64, "n_movers", None),
    ("in_contact", np.int64, "n_in_contact", None),
    ("merge_log_mass_keep", np.float64, "n_merge_log", None),
    ("merge_log_mass_other", np.float64, "n_merge_log", None),
    ("merge_log_vel_keep", np.float64, "n_merge_log", "d"),
    ("merge_log_vel_other", np.float64, "n_merge_log", "d"),
    ("merge_log_region", np.int64, "n_merge_log", None),
)
_STATE_INTS = ("state_format", "d", "leaf_size", "n", "cluster_cap", "slots_used",
               "n_clusters", "cluster_free_top", "node_cap", "nodes_used", "n_nodes",
               "node_free_top", "cell_cap", "cells_used", "cell_tombstones", "n_regions",
               "n_pending", "n_movers", "n_in_contact", "n_merge_log", "n_moves", "n_merges",
               "n_splits", "n_inserts", "version")
_STATE_FLOATS = ("merge_dv_max", "merge_dv_sum", "hold_time")
_STATE_BOOLS = ("movers_overflowed", "record_merges")


def _check_state(state):
    """Raise ValueError (naming the key) unless ``state`` has every key of
    :meth:`HybridIndex.get_state` with the right type, dtype, shape and index ranges."""
    if not isinstance(state, dict):
        raise TypeError(f"state must be a dict, got {type(state).__name__}")
    names = set(_STATE_INTS + _STATE_FLOATS + _STATE_BOOLS) | {a[0] for a in _STATE_ARRAYS}
    for key in sorted(names - set(state)):
        raise ValueError(f"state[{key!r}] is missing")
    for key in sorted(set(state) - names):
        raise ValueError(f"state[{key!r}] is not a key of a HybridIndex state")
    for key in _STATE_INTS:
        v = state[key]
        if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer)) or v < 0:
            raise ValueError(f"state[{key!r}] must be an integer >= 0, got {v!r}")
    for key in _STATE_FLOATS:
        v = state[key]
        if isinstance(v, (bool, np.bool_)) or not isinstance(
                v, (float, int, np.floating, np.integer)):
            raise ValueError(f"state[{key!r}] must be a float, got {v!r}")
    for key in _STATE_BOOLS:
        if not isinstance(state[key], (bool, np.bool_)):
            raise ValueError(f"state[{key!r}] must be a bool, got {state[key]!r}")
    if state["state_format"] != STATE_FORMAT:
        raise ValueError(f"state['state_format'] is {state['state_format']}, this core reads "
                         f"{STATE_FORMAT}")
    d = int(state["d"])
    if d not in (2, 3):
        raise ValueError(f"state['d'] must be 2 or 3, got {d}")
    hc = int(state["cell_cap"])
    if hc & (hc - 1) or hc == 0:
        raise ValueError(f"state['cell_cap'] must be a power of two, got {hc}")
    for key, dtype, rows, cols in _STATE_ARRAYS:
        a = state[key]
        if not isinstance(a, np.ndarray) or a.dtype != dtype:
            raise ValueError(f"state[{key!r}] must be a numpy array of dtype "
                             f"{np.dtype(dtype)}, got {getattr(a, 'dtype', type(a).__name__)}")
        shape = (int(state[rows]),) + (() if cols is None else (d if cols == "d" else cols,))
        if a.shape != shape:
            raise ValueError(f"state[{key!r}] must have shape {shape}, got {a.shape}")
    n, su, nu = (int(state[k]) for k in ("n", "slots_used", "nodes_used"))
    if state["leaf_size"] < 1:
        raise ValueError("state['leaf_size'] must be >= 1")
    if state["cluster_cap"] < max(su, 1) or state["node_cap"] < max(nu, 1):
        raise ValueError("state['cluster_cap'] and state['node_cap'] must be >= the slots used "
                         "and >= 1")
    if state["n_movers"] > state["cluster_cap"]:
        raise ValueError("state['n_movers'] must be <= state['cluster_cap']")
    # index arrays stay in range: the core follows them with bounds checks off
    ranges = (("member_slot", 0, su), ("member_next", -1, n), ("member_prev", -1, n),
              ("cluster_free", 0, su), ("cluster_first_member", -1, n),
              ("cluster_last_member", -1, n), ("cluster_leaf", -1, nu),
              ("cluster_leaf_prev", -1, su), ("cluster_leaf_next", -1, su),
              ("cluster_region", 0, int(state["n_regions"])), ("cluster_count", 0, n + 1),
              ("node_free", 0, nu), ("node_parent", -1, nu), ("node_left", -1, nu),
              ("node_right", -1, nu), ("node_axis", 0, d), ("node_first_cluster", -1, su),
              ("node_count", 0, su + 1), ("cell_root", -1, nu), ("cell_state", 0, 3),
              ("member_single", 0, 2), ("cluster_alive", 0, 2), ("node_alive", 0, 2),
              ("cluster_flags", 0, 8), ("pending", 0, su), ("movers", 0, su),
              ("in_contact", 0, su), ("region_max_size", 1, 2 ** 62))
    for key, lo, hi in ranges:
        a = state[key]
        if a.size and (a.min() < lo or a.max() >= hi):
            raise ValueError(f"state[{key!r}] holds values outside [{lo}, {hi})")
    alive = state["cluster_alive"].astype(bool)
    if int(alive.sum()) != state["n_clusters"]:
        raise ValueError("state['n_clusters'] differs from the alive slots")
    if n and not alive[state["member_slot"]].all():
        raise ValueError("state['member_slot'] names a dead slot")
    if int(state["node_alive"].sum()) != state["n_nodes"]:
        raise ValueError("state['n_nodes'] differs from the alive nodes")
    cs = state["cell_state"]
    if int((cs == 1).sum()) != state["cells_used"] or int((cs == 2).sum()) != \
            state["cell_tombstones"] or not (cs == 0).any():
        raise ValueError("state['cells_used'] or state['cell_tombstones'] differ from "
                         "state['cell_state'] (which needs one empty slot)")
    for key, pool in (("cluster_free", alive), ("node_free", state["node_alive"])):
        f = state[key]
        if f.size and (pool[f].any() or np.unique(f).size != f.size):
            raise ValueError(f"state[{key!r}] lists an alive or a repeated entry")
    m = state["cluster_mass"][alive]
    if m.size and not (np.isfinite(m).all() and m.min() > 0):
        raise ValueError("state['cluster_mass'] must be > 0 and finite for alive slots")


cdef class HybridIndex:
    """Cluster pool, kd-tree node pool and the sparse grid hash of one index.

    Parameters
    ----------
    d : int
        Spatial dimension (2 or 3).
    leaf_size : int
        A kd leaf holding more clusters than this is split at the median.
    """

    cdef public int d
    cdef public Py_ssize_t n
    cdef i64[::1] labels, nxt, prv  # member lists: doubly linked through the rows
    cdef unsigned char[::1] single  # 1 if the particle is a singleton cluster
    # clusters (slots)
    cdef public Py_ssize_t s_used, n_clusters
    cdef Py_ssize_t s_cap, free_top
    cdef i64[::1] c_free, c_head, c_tail, c_count, c_leaf, c_prev, c_next, c_region, c_bin
    cdef i64[::1] c_work
    cdef i64[:, ::1] c_cell
    cdef unsigned char[::1] c_alive, c_mark, c_flag
    cdef double[::1] c_mass
    cdef double[:, ::1] c_pos, c_vel, c_lo, c_hi, c_acc, c_sc, c_blo, c_bhi
    cdef double[:, ::1] c_motion  # per-slot table of scatter_motion (old/new CoM, Jacobians)
    # kd nodes
    cdef public Py_ssize_t nd_used, n_nodes
    cdef Py_ssize_t nd_cap, nd_free_top
    cdef i64[::1] nd_free, nd_parent, nd_left, nd_right, nd_axis, nd_first, nd_count
    cdef double[::1] nd_split
    cdef double[:, ::1] nd_lo, nd_hi
    cdef i64[:, ::1] nd_key
    cdef unsigned char[::1] nd_alive
    # hash table of cells: key -> root node
    cdef public Py_ssize_t h_cap, h_used, h_tomb
    cdef i64[:, ::1] h_key
    cdef i64[::1] h_val
    cdef signed char[::1] h_state
    # per-region parameter tables (region 0 = everything)
    cdef public Py_ssize_t n_regions
    cdef i64[::1] r_K
    cdef double[::1] r_B, r_h, r_rest, r_ratio, r_cos, r_logq, r_q
    cdef double[::1] r_Bm  # breadth a merge may make (<= r_B: hysteresis for spreading)
    cdef public i64 leaf_size
    # work
    cdef i64[::1] st_ins, st_pend, st_mov, st_contact, wbuf
    cdef double[::1] wval
    cdef Py_ssize_t n_ins, n_pend, n_mov, n_contact
    cdef bint mov_overflow
    # particle arrays of the current call
    cdef const double[:, ::1] P
    cdef const double[:, ::1] Vv
    cdef const double[::1] Mm
    # counters
    cdef public i64 n_moves, n_merges, n_splits, n_inserts, version
    cdef public double merge_dv_max, merge_dv_sum  # lighter part's velocity shift
    cdef public bint record_merges
    cdef public double hold_time  # s; > 0 when members keep their motion (see compatible)
    cdef public object merge_log

    def __init__(self, int d, i64 leaf_size=8):
        self.d = d
        self.leaf_size = leaf_size
        self.n = 0
        self.labels = np.zeros(16, dtype=np.int64)
        self.nxt = np.full(16, -1, dtype=np.int64)
        self.single = np.zeros(16, dtype=np.uint8)
        self.prv = np.full(16, -1, dtype=np.int64)
        self.s_cap = 0
        self.s_used = 0
        self.n_clusters = 0
        self.free_top = 0
        self._alloc_clusters(16)
        self.nd_cap = 0
        self.nd_used = 0
        self.n_nodes = 0
        self.nd_free_top = 0
        self._alloc_nodes(16)
        self.h_cap = 16
        self.h_used = 0
        self.h_tomb = 0
        self.h_key = np.zeros((16, KW), dtype=np.int64)
        self.h_val = np.full(16, -1, dtype=np.int64)
        self.h_state = np.zeros(16, dtype=np.int8)
        self.n_regions = 0
        self.r_K = np.zeros(0, dtype=np.int64)
        self.r_B = np.zeros(0)
        self.r_h = np.zeros(0)
        self.r_rest = np.zeros(0)
        self.r_ratio = np.zeros(0)
        self.r_cos = np.zeros(0)
        self.r_logq = np.zeros(0)
        self.r_q = np.zeros(0)
        self.r_Bm = np.zeros(0)
        self.st_ins = np.zeros(16, dtype=np.int64)
        self.st_pend = np.zeros(16, dtype=np.int64)
        self.st_contact = np.zeros(16, dtype=np.int64)
        self.n_contact = 0
        self.wbuf = np.zeros(16, dtype=np.int64)
        self.wval = np.zeros(16)
        self.n_ins = 0
        self.n_pend = 0
        self.n_mov = 0
        self.mov_overflow = False
        self.n_moves = self.n_merges = self.n_splits = self.n_inserts = 0
        self.merge_dv_max = self.merge_dv_sum = 0.0
        self.version = 0
        self.c_motion = np.zeros((0, 16))
        self.record_merges = False
        self.hold_time = 0.0
        self.merge_log = []

    # ------------------------------------------------------------------ pools
    cdef int _alloc_clusters(self, Py_ssize_t cap) except -1:
        cdef Py_ssize_t d = self.d
        if self.s_cap == 0:
            self.c_free = np.zeros(cap, dtype=np.int64)
            self.c_head = np.full(cap, -1, dtype=np.int64)
            self.c_tail = np.full(cap, -1, dtype=np.int64)
            self.c_count = np.zeros(cap, dtype=np.int64)
            self.c_leaf = np.full(cap, -1, dtype=np.int64)
            self.c_prev = np.full(cap, -1, dtype=np.int64)
            self.c_next = np.full(cap, -1, dtype=np.int64)
            self.c_region = np.zeros(cap, dtype=np.int64)
            self.c_bin = np.zeros(cap, dtype=np.int64)
            self.c_work = np.zeros(cap, dtype=np.int64)
            self.c_cell = np.zeros((cap, 3), dtype=np.int64)
            self.c_alive = np.zeros(cap, dtype=np.uint8)
            self.c_mark = np.zeros(cap, dtype=np.uint8)
            self.c_mass = np.zeros(cap)
            self.c_pos = np.zeros((cap, d))
            self.c_vel = np.zeros((cap, d))
            self.c_lo = np.zeros((cap, d))
            self.c_hi = np.zeros((cap, d))
            self.c_flag = np.zeros(cap, dtype=np.uint8)
            self.c_acc = _rows64(cap)  # scratch, one cache line per slot
            self.c_sc = _rows64(cap)
            self.c_blo = np.zeros((cap, d))
            self.c_bhi = np.zeros((cap, d))
            self.st_mov = np.zeros(cap, dtype=np.int64)
        else:
            self.c_free = _grow(self.c_free, cap, 0)
            self.c_head = _grow(self.c_head, cap, -1)
            self.c_tail = _grow(self.c_tail, cap, -1)
            self.c_count = _grow(self.c_count, cap, 0)
            self.c_leaf = _grow(self.c_leaf, cap, -1)
            self.c_prev = _grow(self.c_prev, cap, -1)
            self.c_next = _grow(self.c_next, cap, -1)
            self.c_region = _grow(self.c_region, cap, 0)
            self.c_bin = _grow(self.c_bin, cap, 0)
            self.c_work = _grow(self.c_work, cap, 0)
            self.c_cell = _grow(self.c_cell, cap, 0)
            self.c_alive = _grow(self.c_alive, cap, 0)
            self.c_mark = _grow(self.c_mark, cap, 0)
            self.c_mass = _grow(self.c_mass, cap, 0.0)
            self.c_pos = _grow(self.c_pos, cap, 0.0)
            self.c_vel = _grow(self.c_vel, cap, 0.0)
            self.c_lo = _grow(self.c_lo, cap, 0.0)
            self.c_hi = _grow(self.c_hi, cap, 0.0)
            self.c_flag = _grow(self.c_flag, cap, 0)
            self.c_acc = _rows64(cap)
            self.c_sc = _rows64(cap)
            self.c_blo = _grow(self.c_blo, cap, 0.0)
            self.c_bhi = _grow(self.c_bhi, cap, 0.0)
            self.st_mov = _grow(self.st_mov, cap, 0)
        self.s_cap = cap
        return 0

    cdef int _alloc_nodes(self, Py_ssize_t cap) except -1:
        cdef Py_ssize_t d = self.d
        if self.nd_cap == 0:
            self.nd_free = np.zeros(cap, dtype=np.int64)
            self.nd_parent = np.full(cap, -1, dtype=np.int64)
            self.nd_left = np.full(cap, -1, dtype=np.int64)
            self.nd_right = np.full(cap, -1, dtype=np.int64)
            self.nd_axis = np.zeros(cap, dtype=np.int64)
            self.nd_first = np.full(cap, -1, dtype=np.int64)
            self.nd_count = np.zeros(cap, dtype=np.int64)
            self.nd_split = np.zeros(cap)
            self.nd_lo = np.zeros((cap, d))
            self.nd_hi = np.zeros((cap, d))
            self.nd_key = np.zeros((cap, KW), dtype=np.int64)
            self.nd_alive = np.zeros(cap, dtype=np.uint8)
        else:
            self.nd_free = _grow(self.nd_free, cap, 0)
            self.nd_parent = _grow(self.nd_parent, cap, -1)
            self.nd_left = _grow(self.nd_left, cap, -1)
            self.nd_right = _grow(self.nd_right, cap, -1)
            self.nd_axis = _grow(self.nd_axis, cap, 0)
            self.nd_first = _grow(self.nd_first, cap, -1)
            self.nd_count = _grow(self.nd_count, cap, 0)
            self.nd_split = _grow(self.nd_split, cap, 0.0)
            self.nd_lo = _grow(self.nd_lo, cap, 0.0)
            self.nd_hi = _grow(self.nd_hi, cap, 0.0)
            self.nd_key = _grow(self.nd_key, cap, 0)
            self.nd_alive = _grow(self.nd_alive, cap, 0)
        self.nd_cap = cap
        return 0

    cdef int _reserve_particles(self, Py_ssize_t need) except -1:
        cdef Py_ssize_t cap = self.labels.shape[0]
        if need > cap:
            cap = max(need, 2 * cap)
            self.labels = _grow(self.labels, cap, 0)
            self.nxt = _grow(self.nxt, cap, -1)
            self.single = _grow(self.single, cap, 0)
            self.prv = _grow(self.prv, cap, -1)
        return 0

    cdef int _reserve_work(self, Py_ssize_t need) except -1:
        if need > self.wbuf.shape[0]:
            self.wbuf = _grow(self.wbuf, max(need, 2 * self.wbuf.shape[0]), 0)
        if need > self.wval.shape[0]:
            self.wval = _grow(self.wval, max(need, 2 * self.wval.shape[0]), 0.0)
        return 0

    cdef i64 new_cluster(self, i64 region) except -1:
        cdef i64 s
        if self.free_top > 0:
            self.free_top -= 1
            s = self.c_free[self.free_top]
        else:
            if self.s_used == self.s_cap:
                self._alloc_clusters(2 * self.s_cap)
            s = self.s_used
            self.s_used += 1
        self.c_alive[s] = 1
        self.c_mark[s] = 0
        self.c_flag[s] = 0
        self.c_leaf[s] = -1
        self.c_prev[s] = -1
        self.c_next[s] = -1
        self.c_head[s] = -1
        self.c_tail[s] = -1
        self.c_count[s] = 0
        self.c_region[s] = region
        self.n_clusters += 1
        return s

    cdef void free_cluster(self, i64 s) noexcept:
        self.c_alive[s] = 0
        self.c_flag[s] = 0
        self.c_count[s] = 0
        self.c_head[s] = -1
        self.c_tail[s] = -1
        self.c_free[self.free_top] = s
        self.free_top += 1
        self.n_clusters -= 1

    cdef i64 new_node(self) except -1:
        cdef i64 x
        cdef Py_ssize_t j
        if self.nd_free_top > 0:
            self.nd_free_top -= 1
            x = self.nd_free[self.nd_free_top]
        else:
            if self.nd_used == self.nd_cap:
                self._alloc_nodes(2 * self.nd_cap)
            x = self.nd_used
            self.nd_used += 1
        self.nd_alive[x] = 1
        self.nd_parent[x] = -1
        self.nd_left[x] = -1
        self.nd_right[x] = -1
        self.nd_first[x] = -1
        self.nd_count[x] = 0
        for j in range(self.d):
            self.nd_lo[x, j] = -INFINITY
            self.nd_hi[x, j] = INFINITY
        self.n_nodes += 1
        return x

    cdef void free_node(self, i64 x) noexcept:
        self.nd_alive[x] = 0
        self.nd_free[self.nd_free_top] = x
        self.nd_free_top += 1
        self.n_nodes -= 1

    cdef int push_ins(self, i64 c) except -1:
        if self.n_ins == self.st_ins.shape[0]:
            self.st_ins = _grow(self.st_ins, 2 * self.n_ins + 16, 0)
        self.st_ins[self.n_ins] = c
        self.n_ins += 1
        return 0

    cdef int push_pend(self, i64 c) except -1:
        """Queue ``c`` (in no leaf) for :meth:`maintain`: split if over the limits, insert."""
        if self.c_flag[c] & 1:
            return 0
        self.c_flag[c] |= 1
        if self.n_pend == self.st_pend.shape[0]:
            self.st_pend = _grow(self.st_pend, 2 * self.n_pend + 16, 0)
        self.st_pend[self.n_pend] = c
        self.n_pend += 1
        return 0

    cdef int mark_contact(self, i64 c) except -1:
        """``c`` was corrected by a collider this step: it neither seeks nor accepts merges
        until the end of the next :meth:`maintain` (no split/merge churn for resting particles).
        """
        if self.c_flag[c] & 4:
            return 0
        self.c_flag[c] |= 4
        if self.n_contact == self.st_contact.shape[0]:
            self.st_contact = _grow(self.st_contact, 2 * self.n_contact + 16, 0)
        self.st_contact[self.n_contact] = c
        self.n_contact += 1
        return 0

    # ------------------------------------------------------------------ hash
    cdef Py_ssize_t h_find(self, const i64* key) noexcept:
        cdef Py_ssize_t mask = self.h_cap - 1
        cdef Py_ssize_t s = <Py_ssize_t>(hash_key(key) & <u64>mask)
        cdef int t
        cdef bint same
        while True:
            if self.h_state[s] == 0:
                return -1
            if self.h_state[s] == 1:
                same = True
                for t in range(KW):
                    if self.h_key[s, t] != key[t]:
                        same = False
                        break
                if same:
                    return s
            s = (s + 1) & mask

    cdef int h_rehash(self, Py_ssize_t cap) except -1:
        old_key = np.asarray(self.h_key)
        old_val = np.asarray(self.h_val)
        old_state = np.asarray(self.h_state)
        cdef i64[:, ::1] ok = old_key
        cdef i64[::1] ov = old_val
        cdef signed char[::1] ost = old_state
        cdef Py_ssize_t s, t, mask = cap - 1, oc = ost.shape[0]
        self.h_key = np.zeros((cap, KW), dtype=np.int64)
        self.h_val = np.full(cap, -1, dtype=np.int64)
        self.h_state = np.zeros(cap, dtype=np.int8)
        self.h_cap = cap
        self.h_tomb = 0
        for s in range(oc):
            if ost[s] != 1:
                continue
            t = <Py_ssize_t>(hash_key(&ok[s, 0]) & <u64>mask)
            while self.h_state[t] != 0:
                t = (t + 1) & mask
            self.h_key[t, :] = ok[s, :]
            self.h_val[t] = ov[s]
            self.h_state[t] = 1
        return 0

    cdef int h_put(self, const i64* key, i64 val) except -1:
        """Insert a key known to be absent."""
        cdef Py_ssize_t cap = self.h_cap, s, mask
        cdef int t
        if 2 * (self.h_used + self.h_tomb + 1) > cap:
            while 4 * (self.h_used + 1) > cap:
                cap *= 2
            self.h_rehash(cap)
        mask = self.h_cap - 1
        s = <Py_ssize_t>(hash_key(key) & <u64>mask)
        while self.h_state[s] == 1:
            s = (s + 1) & mask
        if self.h_state[s] == 2:
            self.h_tomb -= 1
        for t in range(KW):
            self.h_key[s, t] = key[t]
        self.h_val[s] = val
        self.h_state[s] = 1
        self.h_used += 1
        return 0

    cdef void h_del(self, const i64* key) noexcept:
        cdef Py_ssize_t s = self.h_find(key)
        if s >= 0:
            self.h_state[s] = 2
            self.h_val[s] = -1
            self.h_used -= 1
            self.h_tomb += 1

    # ------------------------------------------------------------------ tree
    cdef void copy_box(self, i64 dst, i64 src) noexcept:
        cdef Py_ssize_t j
        for j in range(self.d):
            self.nd_lo[dst, j] = self.nd_lo[src, j]
            self.nd_hi[dst, j] = self.nd_hi[src, j]

    cdef void refresh_children(self, i64 x) noexcept:
        """Re-derive the boxes below ``x`` from its box (after ``x`` grew)."""
        cdef i64 lc = self.nd_left[x], rc = self.nd_right[x], ax
        if lc == -1:
            return
        ax = self.nd_axis[x]
        self.copy_box(lc, x)
        self.nd_hi[lc, ax] = self.nd_split[x]
        self.copy_box(rc, x)
        self.nd_lo[rc, ax] = self.nd_split[x]
        self.refresh_children(lc)
        self.refresh_children(rc)

    cdef i64 descend(self, i64 x, i64 c) noexcept:
        while self.nd_left[x] != -1:
            if self.c_pos[c, self.nd_axis[x]] < self.nd_split[x]:
                x = self.nd_left[x]
            else:
                x = self.nd_right[x]
        return x

    cdef void leaf_link(self, i64 L, i64 c) noexcept:
        cdef i64 f = self.nd_first[L]
        self.c_next[c] = f
        self.c_prev[c] = -1
        if f != -1:
            self.c_prev[f] = c
        self.nd_first[L] = c
        self.nd_count[L] += 1
        self.c_leaf[c] = L
        self.set_home(c)

    cdef void set_home(self, i64 c) noexcept:
        """Home box of ``c``: its kd leaf's box cut by its grid cell's."""
        cdef i64 L = self.c_leaf[c]
        cdef double h = self.r_h[self.c_region[c]], q
        cdef Py_ssize_t j
        for j in range(self.d):
            q = <double>self.c_cell[c, j]
            self.c_blo[c, j] = max(q * h, self.nd_lo[L, j])
            self.c_bhi[c, j] = min((q + 1.0) * h, self.nd_hi[L, j])

    cdef void rehome(self, i64 x) noexcept:
        """Refresh the home boxes of every cluster below node ``x``."""
        cdef i64 c
        if self.nd_left[x] != -1:
            self.rehome(self.nd_left[x])
            self.rehome(self.nd_right[x])
            return
        c = self.nd_first[x]
        while c != -1:
            self.set_home(c)
            c = self.c_next[c]

    cdef void leaf_remove(self, i64 c) noexcept:
        """Take cluster ``c`` out of its leaf; prune the leaf (and cell) if left empty."""
        cdef i64 L = self.c_leaf[c], p = self.c_prev[c], q = self.c_next[c]
        if p != -1:
            self.c_next[p] = q
        else:
            self.nd_first[L] = q
        if q != -1:
            self.c_prev[q] = p
        self.c_prev[c] = -1
        self.c_next[c] = -1
        self.c_leaf[c] = -1
        self.nd_count[L] -= 1
        if self.nd_count[L] == 0:
            self.prune(L)

    cdef void prune(self, i64 L) noexcept:
        """Remove the empty leaf ``L``: its sibling takes the parent's place."""
        cdef i64 P = self.nd_parent[L], S, G
        cdef int t
        if P == -1:
            self.h_del(&self.nd_key[L, 0])
            self.free_node(L)
            return
        S = self.nd_left[P] if self.nd_right[P] == L else self.nd_right[P]
        G = self.nd_parent[P]
        self.nd_parent[S] = G
        if G == -1:
            for t in range(KW):
                self.nd_key[S, t] = self.nd_key[P, t]
            self.h_val[self.h_find(&self.nd_key[S, 0])] = S
        elif self.nd_left[G] == P:
            self.nd_left[G] = S
        else:
            self.nd_right[G] = S
        self.copy_box(S, P)
        self.refresh_children(S)
        self.rehome(S)
        self.free_node(L)
        self.free_node(P)

    cdef int split_leaf(self, i64 L) except -1:
        """Split a leaf holding more than ``leaf_size`` clusters at the median CoM."""
        cdef Py_ssize_t m = self.nd_count[L], k, j, best_j = -1
        cdef i64 c, left, right
        cdef double lo, hi, spread, best = 0.0, v, v0, x
        self._reserve_work(m)
        c = self.nd_first[L]
        k = 0
        while c != -1:
            self.wbuf[k] = c
            k += 1
            c = self.c_next[c]
        for j in range(self.d):
            lo = INFINITY
            hi = -INFINITY
            for k in range(m):
                x = self.c_pos[self.wbuf[k], j]
                lo = min(lo, x)
                hi = max(hi, x)
            spread = hi - lo
            if spread > best:
                best = spread
                best_j = j
        if best_j < 0:
            return 0  # all centres coincide: cannot be separated
        for k in range(m):
            self.wval[k] = self.c_pos[self.wbuf[k], best_j]
        qsort(&self.wval[0], m, sizeof(double), cmp_double)
        v0 = self.wval[0]
        v = self.wval[m // 2]
        if v == v0:
            for k in range(m):
                if self.wval[k] > v0:
                    v = self.wval[k]
                    break
        left = self.new_node()
        right = self.new_node()
        self.nd_parent[left] = L
        self.nd_parent[right] = L
        self.copy_box(left, L)
        self.copy_box(right, L)
        self.nd_hi[left, best_j] = v
        self.nd_lo[right, best_j] = v
        self.nd_left[L] = left
        self.nd_right[L] = right
        self.nd_axis[L] = best_j
        self.nd_split[L] = v
        self.nd_first[L] = -1
        self.nd_count[L] = 0
        for k in range(m):
            c = self.wbuf[k]
            if self.c_pos[c, best_j] < v:
                self.leaf_link(left, c)
            else:
                self.leaf_link(right, c)
        if self.nd_count[left] > self.leaf_size:
            self.split_leaf(left)
        if self.nd_count[right] > self.leaf_size:
            self.split_leaf(right)
        return 0

    # ------------------------------------------------------------------ clusters
    cdef void key_of(self, i64 c, i64* key) noexcept:
        cdef i64 r = self.c_region[c]
        cdef Py_ssize_t j
        key[0] = r
        key[1] = mass_bin(self.c_mass[c], self.r_logq[r])
        key[2] = 0
        key[3] = 0
        key[4] = 0
        for j in range(self.d):
            key[2 + j] = cell_coord(self.c_pos[c, j], self.r_h[r])

    cdef void recompute(self, i64 c) noexcept:
        """Mass, centre of mass and bounding box of ``c`` from its members."""
        cdef Py_ssize_t j, d = self.d
        cdef i64 i = self.c_head[c], cnt = 0
        cdef double m, x, M = 0.0
        for j in range(d):
            self.c_pos[c, j] = 0.0
            self.c_vel[c, j] = 0.0
            self.c_lo[c, j] = INFINITY
            self.c_hi[c, j] = -INFINITY
        while i != -1:
            m = self.Mm[i]
            M += m
            cnt += 1
            self.single[i] = 0
            for j in range(d):
                x = self.P[i, j]
                self.c_pos[c, j] += m * x
                self.c_vel[c, j] += m * self.Vv[i, j]
                if x < self.c_lo[c, j]:
                    self.c_lo[c, j] = x
                if x > self.c_hi[c, j]:
                    self.c_hi[c, j] = x
            i = self.nxt[i]
        self.c_mass[c] = M
        self.c_count[c] = cnt
        if cnt == 1:
            i = self.c_head[c]
            self.single[i] = 1
            for j in range(d):
                self.c_pos[c, j] = self.P[i, j]
                self.c_vel[c, j] = self.Vv[i, j]
        else:
            for j in range(d):
                self.c_pos[c, j] = self.c_pos[c, j] / M
                self.c_vel[c, j] = self.c_vel[c, j] / M

    cdef bint violates(self, i64 c) noexcept nogil:
        cdef i64 r = self.c_region[c]
        cdef Py_ssize_t j
        if self.c_count[c] > self.r_K[r]:
            return True
        for j in range(self.d):
            if self.c_hi[c, j] - self.c_lo[c, j] > self.r_B[r]:
                return True
        return False

    cdef bint is_mover(self, i64 c) noexcept nogil:
        """Has the CoM of ``c`` left its home box (kd leaf within its grid cell)?"""
        cdef Py_ssize_t j
        cdef double x
        for j in range(self.d):
            x = self.c_pos[c, j]
            if not (self.c_blo[c, j] <= x < self.c_bhi[c, j]):
                return True
        return False

    cdef bint compatible(self, i64 a, i64 b) noexcept:
        """May clusters ``a`` and ``b`` merge (same region, limits, mass and velocity)?"""
        cdef i64 r = self.c_region[a]
        cdef Py_ssize_t j
        cdef double lo, hi, ma, mb, dv2 = 0.0, sa2 = 0.0, sb2 = 0.0, dot = 0.0, va, vb
        cdef double sa, sb
        if self.c_region[b] != r:
            return False
        if self.c_count[a] + self.c_count[b] > self.r_K[r]:
            return False
        for j in range(self.d):
            lo = min(self.c_lo[a, j], self.c_lo[b, j])
            hi = max(self.c_hi[a, j], self.c_hi[b, j])
            # members keep their own velocities (drift, affine): the merged box must
            # stay within the limit for hold_time while the two parts drift apart
            if hi - lo + fabs(self.c_vel[a, j] - self.c_vel[b, j]) * self.hold_time \
                    > self.r_Bm[r]:
                return False
        ma = self.c_mass[a]
        mb = self.c_mass[b]
        if max(ma, mb) > self.r_q[r] * min(ma, mb):
            return False
        for j in range(self.d):
            va = self.c_vel[a, j]
            vb = self.c_vel[b, j]
            dv2 += (va - vb) * (va - vb)
            sa2 += va * va
            sb2 += vb * vb
            dot += va * vb
        if dv2 <= self.r_rest[r] * self.r_rest[r]:
            return True
        sa = sqrt(sa2)
        sb = sqrt(sb2)
        if min(sa, sb) < self.r_ratio[r] * max(sa, sb):
            return False
        return dot >= self.r_cos[r] * sa * sb

    cdef i64 merge(self, i64 a, i64 b) except -1:
        """Merge two clusters (neither in a leaf); return the surviving slot."""
        cdef i64 keep = a, other = b, i
        cdef Py_ssize_t j
        cdef double mk, mo, M, dv2, t
        if self.c_count[b] > self.c_count[a]:
            keep = b
            other = a
        mk = self.c_mass[keep]
        mo = self.c_mass[other]
        if self.record_merges:
            self.merge_log.append((mk, mo, np.asarray(self.c_vel[keep]).copy(),
                                   np.asarray(self.c_vel[other]).copy(),
                                   int(self.c_region[keep])))
        if self.c_count[keep] == 1:
            self.single[self.c_head[keep]] = 0
        dv2 = 0.0
        for j in range(self.d):
            t = self.c_vel[keep, j] - self.c_vel[other, j]
            dv2 += t * t
        t = max(mk, mo) / (mk + mo) * sqrt(dv2)
        self.merge_dv_sum += t
        if t > self.merge_dv_max:
            self.merge_dv_max = t
        i = self.c_head[other]
        while i != -1:
            self.labels[i] = keep
            self.single[i] = 0
            i = self.nxt[i]
        self.nxt[self.c_tail[keep]] = self.c_head[other]
        self.prv[self.c_head[other]] = self.c_tail[keep]
        self.c_tail[keep] = self.c_tail[other]
        M = mk + mo
        for j in range(self.d):
            self.c_pos[keep, j] = (mk * self.c_pos[keep, j] + mo * self.c_pos[other, j]) / M
            self.c_vel[keep, j] = (mk * self.c_vel[keep, j] + mo * self.c_vel[other, j]) / M
            self.c_lo[keep, j] = min(self.c_lo[keep, j], self.c_lo[other, j])
            self.c_hi[keep, j] = max(self.c_hi[keep, j], self.c_hi[other, j])
        self.c_mass[keep] = M
        self.c_count[keep] += self.c_count[other]
        self.free_cluster(other)
        self.n_merges += 1
        self.version += 1
        return keep

    cdef int insert(self, i64 c) except -1:
        """Insert ``c`` (in no leaf) into its leaf, merging with the closest compatible one."""
        cdef i64 key[KW]
        cdef i64 root, L, q, best = -1
        cdef Py_ssize_t hs, j
        cdef double dv2, bestdv = INFINITY, t
        self.key_of(c, key)
        self.c_bin[c] = key[1]
        for j in range(3):
            self.c_cell[c, j] = key[2 + j]
        hs = self.h_find(key)
        if hs >= 0:
            root = self.h_val[hs]
        else:
            root = self.new_node()
            for j in range(KW):
                self.nd_key[root, j] = key[j]
            self.h_put(key, root)
        L = self.descend(root, c)
        self.n_inserts += 1
        # nothing can merge in a full-detail region (K = 1): skip the candidates
        q = -1 if (self.c_flag[c] & 4) or self.r_K[self.c_region[c]] <= 1 else self.nd_first[L]
        while q != -1:
            if not (self.c_flag[q] & 4) and self.compatible(c, q):
                dv2 = 0.0
                for j in range(self.d):
                    t = self.c_vel[c, j] - self.c_vel[q, j]
                    dv2 += t * t
                if dv2 < bestdv:
                    bestdv = dv2
                    best = q
            q = self.c_next[q]
        if best != -1:
            self.leaf_remove(best)
            self.push_ins(self.merge(c, best))
            return 0
        self.leaf_link(L, c)
        # kd splits only serve merges; in a full-detail region they would only make
        # the home boxes small, so that singletons leave them (and churn) every step
        if self.nd_count[L] > self.leaf_size and self.r_K[self.c_region[c]] > 1:
            self.split_leaf(L)
        return 0

    cdef void quickselect(self, Py_ssize_t a, Py_ssize_t b, Py_ssize_t k, Py_ssize_t ax) noexcept:
        """Reorder wbuf[a:b] so that wbuf[k] holds the k-th smallest along ``ax``."""
        cdef Py_ssize_t lo = a, hi = b - 1, i, j
        cdef double pivot
        cdef i64 tmp
        while lo < hi:
            pivot = self.P[self.wbuf[(lo + hi) // 2], ax]
            i = lo
            j = hi
            while i <= j:
                while self.P[self.wbuf[i], ax] < pivot:
                    i += 1
                while self.P[self.wbuf[j], ax] > pivot:
                    j -= 1
                if i <= j:
                    tmp = self.wbuf[i]
                    self.wbuf[i] = self.wbuf[j]
                    self.wbuf[j] = tmp
                    i += 1
                    j -= 1
            if k <= j:
                hi = j
            elif k >= i:
                lo = i
            else:
                break

    cdef int split_cluster(self, i64 c) except -1:
        """Split ``c`` (in no leaf) at the median of its longest axis until within limits."""
        cdef i64 r = self.c_region[c], i, s
        cdef Py_ssize_t cnt = self.c_count[c], k, a, b, t, j, ax, top, mid
        cdef Py_ssize_t lo_st[MAXSTACK]
        cdef Py_ssize_t hi_st[MAXSTACK]
        cdef double lo, hi, ext, bext, x
        cdef bint first = True
        cdef i64 parts = 0
        self._reserve_work(cnt)
        i = self.c_head[c]
        k = 0
        while i != -1:
            self.wbuf[k] = i
            k += 1
            i = self.nxt[i]
        top = 0
        lo_st[0] = 0
        hi_st[0] = cnt
        top = 1
        while top > 0:
            top -= 1
            a = lo_st[top]
            b = hi_st[top]
            bext = -1.0
            ax = 0
            for j in range(self.d):
                lo = INFINITY
                hi = -INFINITY
                for t in range(a, b):
                    x = self.P[self.wbuf[t], j]
                    lo = min(lo, x)
                    hi = max(hi, x)
                ext = hi - lo
                if ext > bext:
                    bext = ext
                    ax = j
            # pieces as narrow as a merge may make (r_Bm <= r_B): room to spread again
            if (b - a <= self.r_K[r] and bext <= self.r_Bm[r]) or b - a == 1 \
                    or top + 2 > MAXSTACK:
                s = c if first else self.new_cluster(r)
                first = False
                self.c_head[s] = self.wbuf[a]
                for t in range(a, b):
                    self.labels[self.wbuf[t]] = s
                    self.nxt[self.wbuf[t]] = self.wbuf[t + 1] if t + 1 < b else -1
                    self.prv[self.wbuf[t]] = self.wbuf[t - 1] if t > a else -1
                self.c_tail[s] = self.wbuf[b - 1]
                self.recompute(s)
                self.push_ins(s)
                parts += 1
                continue
            mid = (a + b) // 2
            self.quickselect(a, b, mid, ax)
            lo_st[top] = mid
            hi_st[top] = b
            lo_st[top + 1] = a
            hi_st[top + 1] = mid
            top += 2
        self.n_splits += parts - 1
        self.version += 1
        return 0

    # ------------------------------------------------------------------ API
    def set_region(self, Py_ssize_t r, i64 K, double B, double h, double rest, double ratio,
                   double cos_angle, double q, double merge_breadth=-1.0):
        """Set the limits of region ``r`` (0 = everything); grow the tables if needed.

        ``q`` is the mass ratio of the mass bins (``inf``: a single bin);
        ``merge_breadth`` (<= B; B if negative) the largest breadth a merge may make.
        """
        if r >= self.n_regions:
            self.r_K = _grow(self.r_K, r + 1, 0)
            self.r_B = _grow(self.r_B, r + 1, 0.0)
            self.r_h = _grow(self.r_h, r + 1, 1.0)
            self.r_rest = _grow(self.r_rest, r + 1, 0.0)
            self.r_ratio = _grow(self.r_ratio, r + 1, 1.0)
            self.r_cos = _grow(self.r_cos, r + 1, 1.0)
            self.r_logq = _grow(self.r_logq, r + 1, 0.0)
            self.r_q = _grow(self.r_q, r + 1, INFINITY)
            self.r_Bm = _grow(self.r_Bm, r + 1, 0.0)
            self.n_regions = r + 1
        self.r_K[r] = K
        self.r_B[r] = B
        self.r_Bm[r] = B if merge_breadth < 0 or merge_breadth > B else merge_breadth
        self.r_h[r] = h
        self.r_rest[r] = rest
        self.r_ratio[r] = ratio
        self.r_cos[r] = cos_angle
        self.r_q[r] = q
        self.r_logq[r] = 0.0 if q == INFINITY else log(q)

    cdef void _bind(self, const double[:, ::1] pos, const double[:, ::1] vel,
                    const double[::1] mass):
        self.P = pos
        self.Vv = vel
        self.Mm = mass

    def add_particles(self, Py_ssize_t start, Py_ssize_t stop, const double[:, ::1] pos,
                      const double[:, ::1] vel, const double[::1] mass,
                      const i64[::1] regions=None):
        """Rows ``start:stop`` (== the current n onwards) become singleton clusters.

        ``regions[k]`` is the region of row ``start + k`` (all 0 if None). They
        sit in no leaf until :meth:`maintain` inserts them.
        """
        cdef Py_ssize_t i
        cdef i64 s
        self._bind(pos, vel, mass)
        self._reserve_particles(stop)
        for i in range(start, stop):
            s = self.new_cluster(0 if regions is None else regions[i - start])
            self.labels[i] = s
            self.nxt[i] = -1
            self.prv[i] = -1
            self.c_head[s] = i
            self.c_tail[s] = i
            self.recompute(s)
            self.push_pend(s)
        self.n = stop
        if stop > start:
            self.version += 1

    def reduce(self, const double[:, ::1] pos, const double[:, ::1] vel,
               const double[::1] mass):
        """Centre of mass of every cluster: one pass over the particles, fixed order."""
        with nogil:
            self._reduce(pos, vel, mass)

    def reduce_into(self, const double[:, ::1] pos, const double[:, ::1] vel,
                    const double[::1] mass, const i64[::1] order, double[:, ::1] out_pos,
                    double[:, ::1] out_vel, double[::1] out_mass, bint refresh=True):
        """:meth:`reduce` (if ``refresh``), then copy slot ``order[k]``'s state to row k.

        Without ``refresh`` the stored centres of mass are used: every
        operation that changes a cluster's members or their state keeps them
        (recomputing from the members or by the merge formula), and the
        scatter moves the members by exactly the CoM's change.
        """
        cdef Py_ssize_t k, j, d = self.d, m = order.shape[0]
        cdef i64 s
        with nogil:
            if refresh:
                self._reduce(pos, vel, mass)
            for k in range(m):
                s = order[k]
                out_mass[k] = self.c_mass[s]
                for j in range(d):
                    out_pos[k, j] = self.c_pos[s, j]
                    out_vel[k, j] = self.c_vel[s, j]

    cdef void _reduce(self, const double[:, ::1] pos, const double[:, ::1] vel,
                      const double[::1] mass) noexcept nogil:
        # one interleaved accumulator row per slot: a member touches one cache line
        cdef Py_ssize_t i, j, s, d = self.d, n = self.n, w = 2 * d + 1
        cdef i64 c
        cdef double m
        cdef double[:, ::1] acc = self.c_acc
        cdef i64[::1] lab = self.labels
        cdef unsigned char[::1] sgl = self.single
        cdef double[:, ::1] cp = self.c_pos, cv = self.c_vel
        for s in range(self.s_used):
            for j in range(w):
                acc[s, j] = 0.0
        if d == 3:
            for i in range(n):
                if sgl[i]:
                    continue  # a singleton's state is copied from its particle below
                c = lab[i]
                m = mass[i]
                acc[c, 0] += m
                acc[c, 1] += m * pos[i, 0]
                acc[c, 2] += m * pos[i, 1]
                acc[c, 3] += m * pos[i, 2]
                acc[c, 4] += m * vel[i, 0]
                acc[c, 5] += m * vel[i, 1]
                acc[c, 6] += m * vel[i, 2]
        else:
            for i in range(n):
                if sgl[i]:
                    continue
                c = lab[i]
                m = mass[i]
                acc[c, 0] += m
                for j in range(d):
                    acc[c, 1 + j] += m * pos[i, j]
                    acc[c, 1 + d + j] += m * vel[i, j]
        for s in range(self.s_used):
            if not self.c_alive[s]:
                continue
            if self.c_count[s] == 1:
                i = self.c_head[s]
                for j in range(d):
                    cp[s, j] = pos[i, j]
                    cv[s, j] = vel[i, j]
            else:
                m = acc[s, 0]  # the mass itself changes only with the membership
                for j in range(d):
                    cp[s, j] = acc[s, 1 + j] / m
                    cv[s, j] = acc[s, 1 + d + j] / m

    cdef inline void assign_single(self, i64 s, const double* new_pos, const double* new_vel,
                                   double* pos, double* vel) noexcept nogil:
        """Singleton ``s``: its particle (row ``c_head[s]`` of ``pos``/``vel``, d per row)
        is assigned the stepped state ``new_pos[:d]``, ``new_vel[:d]`` (not moved by a
        difference, which rounds differently), so max_cluster_size=1 is bit-exact.
        Pointers, not memoryviews: this runs once per cluster in the scatter."""
        cdef Py_ssize_t j, d = self.d
        cdef i64 i = self.c_head[s]
        cdef double x
        for j in range(d):
            x = new_pos[j]
            pos[d * i + j] = x
            vel[d * i + j] = new_vel[j]
            self.c_pos[s, j] = x
            self.c_vel[s, j] = new_vel[j]
            self.c_lo[s, j] = x
            self.c_hi[s, j] = x

    cdef inline void queue_if_moved(self, i64 s) noexcept nogil:
        """Queue ``s`` for :meth:`maintain` if its CoM left its home box or its box broke
        the limits (once: flag bit 2), so maintenance never scans clusters that stayed."""
        if self.c_leaf[s] != -1 and not (self.c_flag[s] & 2) \
                and (self.is_mover(s) or self.violates(s)):
            if self.n_mov < self.st_mov.shape[0]:
                self.c_flag[s] |= 2
                self.st_mov[self.n_mov] = s
                self.n_mov += 1
            else:
                self.mov_overflow = True

    def scatter(self, const i64[::1] order, const double[:, ::1] new_pos,
                const double[:, ::1] new_vel, double[:, ::1] pos, double[:, ::1] vel,
                int nthreads):
        """Move members by their cluster's change of CoM position and velocity.

        ``new_pos``/``new_vel`` row k is the stepped state of slot ``order[k]``.
        A singleton's particle is assigned the new state (bit-exact full detail).
        Clusters whose CoM left its home box, or whose breadth grew past the
        limit by rounding, are queued for :meth:`maintain`, so that maintenance
        never scans the clusters that stayed.
        """
        cdef Py_ssize_t k, j, d = self.d, n = self.n, i, m = order.shape[0]
        cdef i64 s
        cdef double dp
        cdef i64[::1] lab = self.labels
        cdef double[:, ::1] sc = self.c_sc
        cdef unsigned char[::1] sgl = self.single
        with nogil:
            for k in range(m):
                s = order[k]
                if self.c_count[s] == 1:
                    self.assign_single(s, &new_pos[k, 0], &new_vel[k, 0], &pos[0, 0],
                                       &vel[0, 0])
                else:
                    for j in range(d):
                        dp = new_pos[k, j] - self.c_pos[s, j]
                        sc[s, 1 + j] = dp
                        sc[s, 1 + d + j] = new_vel[k, j] - self.c_vel[s, j]
                        self.c_pos[s, j] = new_pos[k, j]
                        self.c_vel[s, j] = new_vel[k, j]
                        self.c_lo[s, j] = self.c_lo[s, j] + dp
                        self.c_hi[s, j] = self.c_hi[s, j] + dp
                self.queue_if_moved(s)
        if nthreads <= 1 or n == 0:
            with nogil:
                _shift_members(0, n, d, lab, sgl, sc, pos, vel)
            return
        cdef const i64* lab_p = &lab[0]
        cdef const double* sc_p = &sc[0, 0]
        cdef double* pos_p = &pos[0, 0]
        cdef double* vel_p = &vel[0, 0]
        if d == 3:
            for i in prange(n, nogil=True, num_threads=nthreads, schedule='static'):
                if not sgl[i]:
                    _shift3(i, lab_p, sc_p, pos_p, vel_p)
            return
        for i in prange(n, nogil=True, num_threads=nthreads, schedule='static'):
            if sgl[i]:
                continue  # assigned its cluster's new state above
            s = lab[i]
            for j in range(d):
                pos[i, j] = pos[i, j] + sc[s, 1 + j]
                vel[i, j] = vel[i, j] + sc[s, 1 + d + j]

    def scatter_motion(self, const i64[::1] order, const double[:, ::1] new_pos,
                       const double[:, ::1] new_vel, double[:, ::1] pos, double[:, ::1] vel,
                       int mode, double dt, double e, double f1, double f2,
                       const double[:, :, ::1] jx, const double[:, :, ::1] jv, bint with_jv):
        """Members follow their cluster keeping their internal motion (``mode`` 1: drift,
        2: affine; see ``_drift_members`` and ``_affine_members``).

        ``new_pos``/``new_vel`` row k is the stepped state of slot ``order[k]``; with
        mode 2, ``jx[k]`` (and ``jv[k]`` if ``with_jv``) are the Jacobians of the
        acceleration in position and velocity at its centre of mass (the isotropic
        drag ``k`` excluded: it enters through ``e, f1, f2``). A singleton's particle
        is assigned the new state, as in :meth:`scatter`, so max_cluster_size=1 stays
        bit-exact. Every other cluster's box is recomputed from its moved members
        (they spread), and clusters whose CoM left their home box or whose box
        outgrew the limits are queued for :meth:`maintain`, which splits them.
        Serial: a slot's box is a reduction over members anywhere in the particle
        order.
        """
        cdef Py_ssize_t k, j, d = self.d, n = self.n, m = order.shape[0], a
        cdef Py_ssize_t w = 16 if mode == 1 else (32 if not with_jv or d == 2 else 48)
        cdef Py_ssize_t lo_at = 2 * d if mode == 1 else 0
        cdef i64 s
        if self.c_motion.shape[0] < self.s_used or self.c_motion.shape[1] != w:
            self.c_motion = _aligned_rows(max(self.s_cap, 16), w)
        cdef double[:, ::1] T = self.c_motion
        with nogil:
            for k in range(m):
                s = order[k]
                if self.c_count[s] == 1:
                    self.assign_single(s, &new_pos[k, 0], &new_vel[k, 0], &pos[0, 0],
                                       &vel[0, 0])
                    continue
                for j in range(d):
                    if mode == 1:
                        T[s, j] = (new_pos[k, j] - self.c_pos[s, j]) - self.c_vel[s, j] * dt
                        T[s, d + j] = new_vel[k, j] - self.c_vel[s, j]
                    else:
                        T[s, 2 * d + j] = self.c_pos[s, j]
                        T[s, 3 * d + j] = self.c_vel[s, j]
                        T[s, 4 * d + j] = new_pos[k, j]
                        T[s, 5 * d + j] = new_vel[k, j]
                        for a in range(d):
                            T[s, 6 * d + d * j + a] = jx[k, j, a]
                            if with_jv:
                                T[s, 6 * d + d * d + d * j + a] = jv[k, j, a]
                    T[s, lo_at + j] = INFINITY
                    T[s, lo_at + d + j] = -INFINITY
                    self.c_pos[s, j] = new_pos[k, j]
                    self.c_vel[s, j] = new_vel[k, j]
            if n > 0 and mode == 1:
                _drift_members(n, d, dt, &self.labels[0], &self.single[0], &T[0, 0], w,
                               &pos[0, 0], &vel[0, 0])
            elif n > 0:
                _affine_members(n, d, e, f1, f2, with_jv, &self.labels[0], &self.single[0],
                                &T[0, 0], w, &pos[0, 0], &vel[0, 0])
            for k in range(m):
                s = order[k]
                if self.c_count[s] > 1:
                    for j in range(d):
                        self.c_lo[s, j] = T[s, lo_at + j]
                        self.c_hi[s, j] = T[s, lo_at + d + j]
                self.queue_if_moved(s)

    def permute_rows(self, const i64[::1] order):
        """Follow a reordering of the particle rows: row ``r`` now holds old row
        ``order[r]`` (a permutation of ``range(n)``, checked by the caller). Labels,
        singleton flags and the member lists are renumbered; the clusters, their
        centres, boxes and the trees are untouched. O(n + clusters)."""
        cdef Py_ssize_t n = self.n, r, s
        cdef i64 o
        inv_arr = np.empty(max(n, 1), dtype=np.int64)
        lab_arr = np.empty(self.labels.shape[0], dtype=np.int64)
        nxt_arr = np.full(self.nxt.shape[0], -1, dtype=np.int64)
        prv_arr = np.full(self.prv.shape[0], -1, dtype=np.int64)
        sgl_arr = np.zeros(self.single.shape[0], dtype=np.uint8)
        cdef i64[::1] inv = inv_arr, lab = lab_arr, nx = nxt_arr, pv = prv_arr
        cdef unsigned char[::1] sg = sgl_arr
        with nogil:
            for r in range(n):
                inv[order[r]] = r
            for r in range(n):
                o = order[r]
                lab[r] = self.labels[o]
                sg[r] = self.single[o]
                nx[r] = -1 if self.nxt[o] == -1 else inv[self.nxt[o]]
                pv[r] = -1 if self.prv[o] == -1 else inv[self.prv[o]]
            for s in range(self.s_used):
                if self.c_alive[s]:
                    self.c_head[s] = inv[self.c_head[s]]
                    self.c_tail[s] = inv[self.c_tail[s]]
        self.labels = lab_arr
        self.nxt = nxt_arr
        self.prv = prv_arr
        self.single = sgl_arr

    def member_rows(self):
        """Every alive slot's members in slot order, each list walked in its own order
        (int64, (n,)): the row order that stores a cluster's members together, in list
        order, so later walks of the lists stream through memory. O(n)."""
        out = np.empty(self.n, dtype=np.int64)
        cdef i64[::1] o = out
        cdef Py_ssize_t s, k = 0
        cdef i64 i
        with nogil:
            for s in range(self.s_used):
                if not self.c_alive[s]:
                    continue
                i = self.c_head[s]
                while i != -1:
                    o[k] = i
                    k += 1
                    i = self.nxt[i]
        return out

    def counts_in(self, const i64[::1] order):
        """Members of slot ``order[k]`` for every k, int64 (m,)."""
        out = np.empty(order.shape[0], dtype=np.int64)
        cdef i64[::1] o = out
        cdef Py_ssize_t k
        for k in range(order.shape[0]):
            o[k] = self.c_count[order[k]]
        return out

    def split_hits(self, const i64[::1] idx, const unsigned char[::1] hit,
                   const double[:, ::1] pos, const double[:, ::1] vel,
                   const double[::1] mass):
        """Split the particles ``idx`` that a collider corrected off their clusters.

        Each becomes a singleton; the rest of its cluster stays together. All
        affected clusters leave their leaves (:meth:`maintain` reinserts them).
        """
        cdef Py_ssize_t t, m = 0, nh = idx.shape[0]
        cdef i64 i, c, s, r, nx, kh, kt, hh, ht
        self._bind(pos, vel, mass)
        self._reserve_work(nh)
        for t in range(nh):
            c = self.labels[idx[t]]
            if not self.c_mark[c]:
                self.c_mark[c] = 1
                self.wbuf[m] = c
                m += 1
        for t in range(m):
            c = self.wbuf[t]
            self.c_mark[c] = 0
            if self.c_count[c] == 1:
                # a singleton resting on a collider usually stays in its home box
                self.recompute(c)
                self.mark_contact(c)
                if self.c_leaf[c] == -1:
                    self.push_pend(c)
                elif self.is_mover(c):
                    self.leaf_remove(c)
                    self.push_pend(c)
                continue
            if self.c_leaf[c] != -1:
                self.leaf_remove(c)
            self.push_pend(c)
            r = self.c_region[c]
            kh = kt = hh = ht = -1
            i = self.c_head[c]
            while i != -1:
                nx = self.nxt[i]
                self.nxt[i] = -1
                if hit[i]:
                    if hh == -1:
                        hh = i
                    else:
                        self.nxt[ht] = i
                    self.prv[i] = ht
                    ht = i
                else:
                    if kh == -1:
                        kh = i
                    else:
                        self.nxt[kt] = i
                    self.prv[i] = kt
                    kt = i
                i = nx
            if kh == -1:  # every member was hit: c keeps the first one
                kh = kt = hh
                hh = self.nxt[hh]
                self.nxt[kh] = -1
                self.prv[kh] = -1
                self.mark_contact(c)
            self.c_head[c] = kh
            self.c_tail[c] = kt
            self.recompute(c)
            i = hh
            while i != -1:
                nx = self.nxt[i]
                self.nxt[i] = -1
                self.prv[i] = -1
                s = self.new_cluster(r)
                self.labels[i] = s
                self.c_head[s] = i
                self.c_tail[s] = i
                self.recompute(s)
                self.mark_contact(s)
                self.push_pend(s)
                self.n_splits += 1
                i = nx
        if m:
            self.version += 1

    def kill_rows(self, const i64[::1] dead, const i64[::1] holes, const i64[::1] sources,
                  Py_ssize_t n_new, const double[:, ::1] dead_pos, const double[:, ::1] dead_vel,
                  const double[::1] dead_mass, const double[:, ::1] pos,
                  const double[:, ::1] vel, const double[::1] mass):
        """Follow a swap-remove of the particles in O(dead + moved + touched clusters).

        ``dead`` = old rows removed (``dead_pos``/``dead_vel``/``dead_mass``:
        their state, row for row); old row ``sources[j]`` (>= ``n_new``) is
        now row ``holes[j]``; ``pos``/``vel``/``mass`` are the arrays after
        the move. Each dead particle is unlinked from its (doubly linked)
        member list and each moved one relinked under its new row, in O(1).
        A cluster that lost members has the dead subtracted from its sums;
        it is recomputed from its members instead when it lost half its mass
        or more (no cancellation), or when one member is left (a
        singleton's state is its particle's, bit for bit). Its bounding box
        is kept (it still holds the survivors, I2). It stays in its leaf
        unless its centre of mass left the leaf's box or its mass its mass
        bin; then it is requeued (merging on reinsertion). An empty cluster
        is freed with its leaf pruned.
        """
        cdef Py_ssize_t k = dead.shape[0], nm = sources.shape[0], d = self.d
        cdef Py_ssize_t t, j, nt = 0
        cdef i64 i, c, p, q, s, h
        cdef double m, x, Mn
        cdef bint moved
        cdef double[:, ::1] acc = self.c_acc
        self._bind(pos, vel, mass)
        self._reserve_work(k)
        # unlink the dead (rows in the old numbering: nothing has been relabelled yet)
        for t in range(k):
            i = dead[t]
            c = self.labels[i]
            if not self.c_mark[c]:
                self.c_mark[c] = 1
                self.wbuf[nt] = c
                nt += 1
                for j in range(2 * d + 1):
                    acc[c, j] = 0.0
            p = self.prv[i]
            q = self.nxt[i]
            if p != -1:
                self.nxt[p] = q
            else:
                self.c_head[c] = q
            if q != -1:
                self.prv[q] = p
            else:
                self.c_tail[c] = p
            self.c_count[c] -= 1
            m = dead_mass[t]
            acc[c, 0] += m
            for j in range(d):
                x = dead_pos[t, j]
                acc[c, 1 + j] += m * x
                acc[c, 1 + d + j] += m * dead_vel[t, j]
        # relink the moved under their new rows (their neighbours may move later: still right)
        for t in range(nm):
            s = sources[t]
            h = holes[t]
            c = self.labels[s]
            p = self.prv[s]
            q = self.nxt[s]
            self.labels[h] = c
            self.single[h] = self.single[s]
            self.prv[h] = p
            self.nxt[h] = q
            if p != -1:
                self.nxt[p] = h
            else:
                self.c_head[c] = h
            if q != -1:
                self.prv[q] = h
            else:
                self.c_tail[c] = h
        self.n = n_new
        for t in range(nt):
            c = self.wbuf[t]
            if self.c_count[c] == 0:
                self.c_mark[c] = 0
                if self.c_leaf[c] != -1:
                    self.leaf_remove(c)
                self.free_cluster(c)
                continue
            Mn = self.c_mass[c] - acc[c, 0]
            if self.c_count[c] == 1 or Mn <= 0.5 * self.c_mass[c]:
                self.recompute(c)  # exact again, box included
            else:
                for j in range(d):
                    self.c_pos[c, j] = (self.c_mass[c] * self.c_pos[c, j] - acc[c, 1 + j]) / Mn
                    self.c_vel[c, j] = ((self.c_mass[c] * self.c_vel[c, j] - acc[c, 1 + d + j])
                                        / Mn)
                self.c_mass[c] = Mn
                # the box is kept: it still holds every member (I2), and only a
                # recompute (a walk over all the members) could tighten it
            self.c_mark[c] = 0
            if self.c_leaf[c] == -1:
                self.push_pend(c)
                continue
            moved = self.is_mover(c)
            if moved or mass_bin(self.c_mass[c], self.r_logq[self.c_region[c]]) != self.c_bin[c]:
                # its CoM left its home box, or its mass its bin: move it (I4)
                self.n_moves += moved
                self.leaf_remove(c)
                self.push_pend(c)
        if k:
            self.version += 1

    def evict_all(self):
        """Take every cluster out of the tree (all get reinserted by :meth:`maintain`)."""
        cdef Py_ssize_t s
        for s in range(self.s_used):
            if self.c_alive[s]:
                if self.c_leaf[s] != -1:
                    self.leaf_remove(s)
                self.push_pend(s)

    def set_regions(self, const i64[::1] order, const i64[::1] regions):
        """Move cluster ``order[k]`` to region ``regions[k]``; requeue those that changed.

        Returns the number of clusters that changed region.
        """
        cdef Py_ssize_t k
        cdef i64 c, changed = 0
        for k in range(order.shape[0]):
            c = order[k]
            if self.c_region[c] == regions[k]:
                continue
            if self.c_leaf[c] != -1:
                self.leaf_remove(c)
            self.c_region[c] = regions[k]
            self.push_pend(c)
            changed += 1
        return changed

    def queue_violators(self):
        """Queue the clusters over their region's limits (after the limits were tightened)."""
        cdef Py_ssize_t s
        for s in range(self.s_used):
            if self.c_alive[s] and self.c_leaf[s] != -1 and self.violates(s):
                self.leaf_remove(s)
                self.push_pend(s)

    def maintain(self, const double[:, ::1] pos, const double[:, ::1] vel,
                 const double[::1] mass):
        """Incremental maintenance: reinsert movers, split oversized clusters, merge, prune.

        Works only on the clusters queued since the last call (movers found by
        :meth:`scatter`, new, changed or evicted clusters), so its cost follows
        the movers, not the number of clusters or particles.
        """
        cdef Py_ssize_t s, k
        cdef i64 c
        self._bind(pos, vel, mass)
        if self.mov_overflow:  # more queued than slots (scatter without maintain): scan
            self.n_mov = 0
            self.mov_overflow = False
            for s in range(self.s_used):
                self.c_flag[s] &= ~2
                if self.c_alive[s] and self.c_leaf[s] != -1 and (
                        self.is_mover(s) or self.violates(s)):
                    self.n_moves += self.is_mover(s)
                    self.leaf_remove(s)
                    self.push_pend(s)
        for k in range(self.n_mov):
            c = self.st_mov[k]
            self.c_flag[c] &= ~2
            if self.c_alive[c] and self.c_leaf[c] != -1 and (
                    self.is_mover(c) or self.violates(c)):
                self.n_moves += self.is_mover(c)
                self.leaf_remove(c)
                self.push_pend(c)
        self.n_mov = 0
        self.n_ins = 0
        for k in range(self.n_pend):
            c = self.st_pend[k]
            if not (self.c_flag[c] & 1):
                # freed since it was queued (a death), and perhaps reused by a split just
                # above or queued again under its new life: it must not be inserted twice
                continue
            self.c_flag[c] &= ~1
            if not self.c_alive[c] or self.c_leaf[c] != -1:
                continue
            if self.violates(c):
                self.split_cluster(c)
            else:
                self.push_ins(c)
        self.n_pend = 0
        while self.n_ins > 0:
            self.n_ins -= 1
            self.insert(self.st_ins[self.n_ins])
        for k in range(self.n_contact):
            self.c_flag[self.st_contact[k]] &= ~4
        self.n_contact = 0
        # compacting relabels every particle, O(n): only worth it once the unused
        # slots (which cost the slot loops a little each step) are many, not when
        # a step's emissions briefly took slots that their merges gave back
        if self.s_used > 2 * self.n_clusters + 64 and self.s_used - self.n_clusters > self.n // 4:
            self.compact()

    cdef int compact(self) except -1:
        """Renumber alive slots 0..n_clusters-1 keeping their order."""
        cdef Py_ssize_t s, k = 0, j, i, x
        cdef i64 t
        for s in range(self.s_used):
            if self.c_alive[s]:
                self.c_work[s] = k
                k += 1
            else:
                self.c_work[s] = -1
        for i in range(self.n):
            self.labels[i] = self.c_work[self.labels[i]]
        for s in range(self.s_used):
            if not self.c_alive[s]:
                continue
            t = self.c_work[s]
            self.c_head[t] = self.c_head[s]
            self.c_tail[t] = self.c_tail[s]
            self.c_count[t] = self.c_count[s]
            self.c_leaf[t] = self.c_leaf[s]
            self.c_prev[t] = -1 if self.c_prev[s] == -1 else self.c_work[self.c_prev[s]]
            self.c_next[t] = -1 if self.c_next[s] == -1 else self.c_work[self.c_next[s]]
            self.c_region[t] = self.c_region[s]
            self.c_bin[t] = self.c_bin[s]
            self.c_mass[t] = self.c_mass[s]
            for j in range(3):
                self.c_cell[t, j] = self.c_cell[s, j]
            for j in range(self.d):
                self.c_pos[t, j] = self.c_pos[s, j]
                self.c_vel[t, j] = self.c_vel[s, j]
                self.c_lo[t, j] = self.c_lo[s, j]
                self.c_hi[t, j] = self.c_hi[s, j]
                self.c_blo[t, j] = self.c_blo[s, j]
                self.c_bhi[t, j] = self.c_bhi[s, j]
            self.c_alive[t] = 1
            self.c_flag[t] = 0
            self.c_mark[t] = 0
        for s in range(k, self.s_used):
            self.c_alive[s] = 0
            self.c_count[s] = 0
        for x in range(self.nd_used):
            if self.nd_alive[x] and self.nd_left[x] == -1 and self.nd_first[x] != -1:
                self.nd_first[x] = self.c_work[self.nd_first[x]]
        self.s_used = k
        self.free_top = 0
        self.version += 1
        return 0

    # ------------------------------------------------------------------ state
    def get_state(self):
        """Every field needed to continue this index bit for bit, as a dict.

        Returns
        -------
        dict
            Plain numpy arrays (copies) and Python scalars, keyed by what they
            hold: the member lists (``member_*``, (n,)), the cluster pool
            (``cluster_*``, first ``slots_used`` slots; ``cluster_pos`` and the
            boxes (slots_used, d) in metres, velocities in m/s, masses in kg),
            the kd node pool (``node_*``, first ``nodes_used`` nodes), the cell
            hash (``cell_*``, all ``cell_cap`` slots: the probe sequence
            depends on them), the per-region tables (``region_*``), the free
            lists, the queues of clusters waiting for :meth:`maintain`
            (``pending``, ``movers``, ``in_contact``), the counters and the
            merge log. Scratch (reduce sums, scatter shifts, work buffers) is
            left out: every call clears what it reads of it.
        """
        cdef Py_ssize_t n = self.n, su = self.s_used, nu = self.nd_used

        def rows(x, k):
            return np.array(np.asarray(x)[:k])

        merges = self.merge_log
        d = self.d
        return {
            "state_format": STATE_FORMAT, "d": int(d), "leaf_size": int(self.leaf_size),
            "n": int(n), "cluster_cap": int(self.s_cap), "slots_used": int(su),
            "n_clusters": int(self.n_clusters), "cluster_free_top": int(self.free_top),
            "node_cap": int(self.nd_cap), "nodes_used": int(nu), "n_nodes": int(self.n_nodes),
            "node_free_top": int(self.nd_free_top), "cell_cap": int(self.h_cap),
            "cells_used": int(self.h_used), "cell_tombstones": int(self.h_tomb),
            "n_regions": int(self.n_regions), "n_pending": int(self.n_pend),
            "n_movers": int(self.n_mov), "n_in_contact": int(self.n_contact),
            "n_merge_log": len(merges), "n_moves": int(self.n_moves),
            "n_merges": int(self.n_merges), "n_splits": int(self.n_splits),
            "n_inserts": int(self.n_inserts), "version": int(self.version),
            "merge_dv_max": float(self.merge_dv_max), "merge_dv_sum": float(self.merge_dv_sum),
            "hold_time": float(self.hold_time), "movers_overflowed": bool(self.mov_overflow),
            "record_merges": bool(self.record_merges),
            "member_slot": rows(self.labels, n), "member_next": rows(self.nxt, n),
            "member_prev": rows(self.prv, n), "member_single": rows(self.single, n),
            "cluster_free": rows(self.c_free, self.free_top),
            "cluster_first_member": rows(self.c_head, su),
            "cluster_last_member": rows(self.c_tail, su),
            "cluster_count": rows(self.c_count, su), "cluster_leaf": rows(self.c_leaf, su),
            "cluster_leaf_prev": rows(self.c_prev, su),
            "cluster_leaf_next": rows(self.c_next, su),
            "cluster_region": rows(self.c_region, su), "cluster_mass_bin": rows(self.c_bin, su),
            "cluster_cell": rows(self.c_cell, su), "cluster_alive": rows(self.c_alive, su),
            "cluster_flags": rows(self.c_flag, su), "cluster_mass": rows(self.c_mass, su),
            "cluster_pos": rows(self.c_pos, su), "cluster_vel": rows(self.c_vel, su),
            "cluster_lo": rows(self.c_lo, su), "cluster_hi": rows(self.c_hi, su),
            "cluster_home_lo": rows(self.c_blo, su), "cluster_home_hi": rows(self.c_bhi, su),
            "node_free": rows(self.nd_free, self.nd_free_top),
            "node_parent": rows(self.nd_parent, nu), "node_left": rows(self.nd_left, nu),
            "node_right": rows(self.nd_right, nu), "node_axis": rows(self.nd_axis, nu),
            "node_first_cluster": rows(self.nd_first, nu), "node_count": rows(self.nd_count, nu),
            "node_split": rows(self.nd_split, nu), "node_lo": rows(self.nd_lo, nu),
            "node_hi": rows(self.nd_hi, nu), "node_key": rows(self.nd_key, nu),
            "node_alive": rows(self.nd_alive, nu),
            "cell_keys": rows(self.h_key, self.h_cap), "cell_root": rows(self.h_val, self.h_cap),
            "cell_state": rows(self.h_state, self.h_cap),
            "region_max_size": rows(self.r_K, self.n_regions),
            "region_max_breadth": rows(self.r_B, self.n_regions),
            "region_merge_breadth": rows(self.r_Bm, self.n_regions),
            "region_cell_size": rows(self.r_h, self.n_regions),
            "region_rest_speed": rows(self.r_rest, self.n_regions),
            "region_speed_ratio": rows(self.r_ratio, self.n_regions),
            "region_cos_angle": rows(self.r_cos, self.n_regions),
            "region_mass_ratio": rows(self.r_q, self.n_regions),
            "region_log_mass_ratio": rows(self.r_logq, self.n_regions),
            "pending": rows(self.st_pend, self.n_pend), "movers": rows(self.st_mov, self.n_mov),
            "in_contact": rows(self.st_contact, self.n_contact),
            "merge_log_mass_keep": np.array([e[0] for e in merges], dtype=np.float64),
            "merge_log_mass_other": np.array([e[1] for e in merges], dtype=np.float64),
            "merge_log_vel_keep": np.array([e[2] for e in merges],
                                           dtype=np.float64).reshape(len(merges), d),
            "merge_log_vel_other": np.array([e[3] for e in merges],
                                            dtype=np.float64).reshape(len(merges), d),
            "merge_log_region": np.array([e[4] for e in merges], dtype=np.int64),
        }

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
        """
        _check_state(state)
        cdef Py_ssize_t d = int(state["d"]), n = int(state["n"]), su = int(state["slots_used"])
        cdef Py_ssize_t nu = int(state["nodes_used"])

        def into(view, key, rows=None):  # copy state[key] into the first rows of a pool
            a = state[key]
            np.asarray(view)[: a.shape[0] if rows is None else rows] = a

        self.__init__(d, int(state["leaf_size"]))
        self.n = n
        self._reserve_particles(n)
        into(self.labels, "member_slot")
        into(self.nxt, "member_next")
        into(self.prv, "member_prev")
        into(self.single, "member_single")
        self.s_cap = 0
        self._alloc_clusters(int(state["cluster_cap"]))
        self.s_used = su
        self.n_clusters = int(state["n_clusters"])
        self.free_top = int(state["cluster_free_top"])
        for view, key in ((self.c_free, "cluster_free"), (self.c_head, "cluster_first_member"),
                          (self.c_tail, "cluster_last_member"), (self.c_count, "cluster_count"),
                          (self.c_leaf, "cluster_leaf"), (self.c_prev, "cluster_leaf_prev"),
                          (self.c_next, "cluster_leaf_next"), (self.c_region, "cluster_region"),
                          (self.c_bin, "cluster_mass_bin"), (self.c_cell, "cluster_cell"),
                          (self.c_alive, "cluster_alive"), (self.c_flag, "cluster_flags"),
                          (self.c_mass, "cluster_mass"), (self.c_pos, "cluster_pos"),
                          (self.c_vel, "cluster_vel"), (self.c_lo, "cluster_lo"),
                          (self.c_hi, "cluster_hi"), (self.c_blo, "cluster_home_lo"),
                          (self.c_bhi, "cluster_home_hi"), (self.st_mov, "movers")):
            into(view, key)
        self.nd_cap = 0
        self._alloc_nodes(int(state["node_cap"]))
        self.nd_used = nu
        self.n_nodes = int(state["n_nodes"])
        self.nd_free_top = int(state["node_free_top"])
        for view, key in ((self.nd_free, "node_free"), (self.nd_parent, "node_parent"),
                          (self.nd_left, "node_left"), (self.nd_right, "node_right"),
                          (self.nd_axis, "node_axis"), (self.nd_first, "node_first_cluster"),
                          (self.nd_count, "node_count"), (self.nd_split, "node_split"),
                          (self.nd_lo, "node_lo"), (self.nd_hi, "node_hi"),
                          (self.nd_key, "node_key"), (self.nd_alive, "node_alive")):
            into(view, key)
        self.h_cap = int(state["cell_cap"])
        self.h_used = int(state["cells_used"])
        self.h_tomb = int(state["cell_tombstones"])
        self.h_key = state["cell_keys"].copy()
        self.h_val = state["cell_root"].copy()
        self.h_state = state["cell_state"].copy()
        self.n_regions = int(state["n_regions"])
        self.r_K = state["region_max_size"].copy()
        self.r_B = state["region_max_breadth"].copy()
        self.r_Bm = state["region_merge_breadth"].copy()
        self.r_h = state["region_cell_size"].copy()
        self.r_rest = state["region_rest_speed"].copy()
        self.r_ratio = state["region_speed_ratio"].copy()
        self.r_cos = state["region_cos_angle"].copy()
        self.r_q = state["region_mass_ratio"].copy()
        self.r_logq = state["region_log_mass_ratio"].copy()
        self.n_pend = int(state["n_pending"])
        self.st_pend = _grow(state["pending"], max(self.n_pend, 16), 0)
        self.n_contact = int(state["n_in_contact"])
        self.st_contact = _grow(state["in_contact"], max(self.n_contact, 16), 0)
        self.n_mov = int(state["n_movers"])
        self.mov_overflow = bool(state["movers_overflowed"])
        self.n_moves = int(state["n_moves"])
        self.n_merges = int(state["n_merges"])
        self.n_splits = int(state["n_splits"])
        self.n_inserts = int(state["n_inserts"])
        self.version = int(state["version"])
        self.merge_dv_max = float(state["merge_dv_max"])
        self.merge_dv_sum = float(state["merge_dv_sum"])
        self.hold_time = float(state["hold_time"])
        self.record_merges = bool(state["record_merges"])
        self.merge_log = [(float(a), float(b), va.copy(), vb.copy(), int(r)) for a, b, va, vb, r
                          in zip(state["merge_log_mass_keep"], state["merge_log_mass_other"],
                                 state["merge_log_vel_keep"], state["merge_log_vel_other"],
                                 state["merge_log_region"])]
        owner, err = self.list_owner()
        if not err and not np.array_equal(owner, state["member_slot"]):
            err = "a particle's slot is not the list it is in"
        if not err and n and not np.array_equal(
                state["member_single"].astype(bool),
                state["cluster_count"][state["member_slot"]] == 1):
            err = "singleton flags differ from the cluster sizes"
        if not err:
            err = self.tree_errors(False)
        if err:
            self.__init__(d, int(state["leaf_size"]))
            raise ValueError(f"state: member lists or cells inconsistent: {err}")

    # ------------------------------------------------------------------ inspection
    def order(self):
        """Alive slots in increasing order (the order clusters are stepped in)."""
        return np.flatnonzero(np.asarray(self.c_alive[: self.s_used]))

    def arrays(self):
        """Copies of the slot arrays (first ``s_used`` slots) and the particle labels."""
        su = self.s_used
        return dict(
            alive=np.asarray(self.c_alive[:su]).astype(bool),
            count=np.asarray(self.c_count[:su]).copy(),
            mass=np.asarray(self.c_mass[:su]).copy(),
            pos=np.asarray(self.c_pos[:su]).copy(),
            vel=np.asarray(self.c_vel[:su]).copy(),
            lo=np.asarray(self.c_lo[:su]).copy(),
            hi=np.asarray(self.c_hi[:su]).copy(),
            region=np.asarray(self.c_region[:su]).copy(),
            leaf=np.asarray(self.c_leaf[:su]).copy(),
            head=np.asarray(self.c_head[:su]).copy(),
            labels=np.asarray(self.labels[: self.n]).copy(),
        )

    def slot_mass(self):
        return np.asarray(self.c_mass[: self.s_used])

    def slot_pos(self):
        return np.asarray(self.c_pos[: self.s_used])

    def slot_vel(self):
        return np.asarray(self.c_vel[: self.s_used])

    def slot_labels(self):
        return np.asarray(self.labels[: self.n])

    def slot_bounds(self):
        """Views of the members' bounding boxes ``(lo, hi)``, each (s_used, d)."""
        return np.asarray(self.c_lo[: self.s_used]), np.asarray(self.c_hi[: self.s_used])

    def alive_mask(self):
        """View of the alive flags of the slots (uint8, s_used)."""
        return np.asarray(self.c_alive[: self.s_used])

    def members_of(self, const unsigned char[::1] mask):
        """Rows of the members of every alive slot ``s`` with ``mask[s]``, each once.

        Walks the member lists of the slots picked when they hold few of the
        particles; when they hold more than an eighth, one sequential pass
        over the labels is cheaper than chasing the lists through memory
        (then the rows come out increasing, else slot by slot).
        """
        cdef Py_ssize_t s, k = 0, total = 0, su = min(self.s_used, mask.shape[0])
        cdef i64 i, c
        for s in range(su):
            if mask[s] and self.c_alive[s]:
                total += self.c_count[s]
        out = np.empty(total, dtype=np.int64)
        cdef i64[::1] o = out
        cdef i64[::1] lab = self.labels
        if 8 * total > self.n:
            with nogil:
                for i in range(self.n):
                    if k == total:
                        break
                    c = lab[i]
                    o[k] = i  # no branch on the mask: kept only if the slot is picked
                    if c < su:
                        k += <Py_ssize_t>(mask[c] != 0)
            return out
        for s in range(su):
            if mask[s] and self.c_alive[s]:
                i = self.c_head[s]
                while i != -1:
                    o[k] = i
                    k += 1
                    i = self.nxt[i]
        return out

    def singles(self):
        """The per-particle singleton flags (bool copy)."""
        return np.asarray(self.single[: self.n]).astype(bool)

    def members(self, i64 s):
        """Particle rows of slot ``s`` in list order."""
        out = []
        cdef i64 i = self.c_head[s]
        while i != -1:
            out.append(i)
            i = self.nxt[i]
        return np.array(out, dtype=np.int64)

    def list_owner(self):
        """Owner slot of each particle found by walking every member list (-1: none).

        Returns ``(owner, error)``; error is a message if a list is corrupt (count,
        tail, or a back link ``prv`` that is not the previous member).
        """
        owner = np.full(self.n, -1, dtype=np.int64)
        cdef i64[::1] ow = owner
        cdef Py_ssize_t s, steps
        cdef i64 i, last
        for s in range(self.s_used):
            if not self.c_alive[s]:
                continue
            i = self.c_head[s]
            steps = 0
            last = -1
            while i != -1:
                if i < 0 or i >= self.n:
                    return owner, f"slot {s}: member index {i} out of range"
                if self.prv[i] != last:
                    return owner, f"slot {s}: member {i} links back to {self.prv[i]}, not {last}"
                if ow[i] != -1:
                    return owner, f"particle {i} is in the lists of slots {ow[i]} and {s}"
                ow[i] = s
                steps += 1
                last = i
                if steps > self.c_count[s]:
                    return owner, f"slot {s}: list longer than its count {self.c_count[s]}"
                i = self.nxt[i]
            if steps != self.c_count[s]:
                return owner, f"slot {s}: list has {steps} members, count says {self.c_count[s]}"
            if last != self.c_tail[s]:
                return owner, f"slot {s}: tail {self.c_tail[s]} is not the last member {last}"
        return owner, ""

    def tree_errors(self, bint geometry=True):
        """Check the grid and kd-trees (I4, I5); return '' or the first violation.

        With ``geometry`` False only the links are checked (cells, nodes, leaf
        lists, counts), not where the centres of mass lie, and clusters out of
        the tree (queued for :meth:`maintain`) are allowed: what holds between
        any two calls, not only after :meth:`maintain`.
        """
        cdef Py_ssize_t hs, t, seen_nodes = 0, seen_clusters = 0, j
        cdef i64 root, x, c, prev, cnt, r
        cdef double v
        stack = []
        for hs in range(self.h_cap):
            if self.h_state[hs] != 1:
                continue
            root = self.h_val[hs]
            if root < 0 or not self.nd_alive[root]:
                return f"cell {list(self.h_key[hs])} points to a dead node {root}"
            if self.nd_parent[root] != -1:
                return f"cell root {root} has a parent"
            for t in range(KW):
                if self.nd_key[root, t] != self.h_key[hs, t]:
                    return f"root {root} key differs from its cell's"
            if self.h_find(&self.h_key[hs, 0]) != hs:
                return f"cell {list(self.h_key[hs])} not found by its own key"
            r = self.h_key[hs, 0]
            stack = [root]
            while stack:
                x = stack.pop()
                seen_nodes += 1
                if self.nd_left[x] != -1:
                    for c in (self.nd_left[x], self.nd_right[x]):
                        if c < 0 or not self.nd_alive[c] or self.nd_parent[c] != x:
                            return f"node {x}: bad child {c}"
                        stack.append(c)
                    if self.nd_first[x] != -1 or self.nd_count[x] != 0:
                        return f"internal node {x} holds clusters"
                    continue
                if self.nd_count[x] <= 0:
                    return f"empty leaf {x} kept"
                c = self.nd_first[x]
                prev = -1
                cnt = 0
                while c != -1:
                    if not self.c_alive[c]:
                        return f"leaf {x} lists dead slot {c}"
                    if self.c_leaf[c] != x or self.c_prev[c] != prev:
                        return f"slot {c}: leaf/prev links inconsistent"
                    if self.c_region[c] != r:
                        return f"slot {c} of region {self.c_region[c]} in a cell of region {r}"
                    if not geometry:
                        cnt += 1
                        prev = c
                        c = self.c_next[c]
                        if cnt > self.n_clusters:
                            return f"leaf {x}: cluster list cycles"
                        continue
                    if mass_bin(self.c_mass[c], self.r_logq[r]) != self.h_key[hs, 1]:
                        return f"slot {c}: mass {self.c_mass[c]} not in the cell's mass bin"
                    for j in range(self.d):
                        v = self.c_pos[c, j]
                        if cell_coord(v, self.r_h[r]) != self.h_key[hs, 2 + j]:
                            return f"slot {c}: centre of mass outside its grid cell"
                        if not (self.nd_lo[x, j] <= v < self.nd_hi[x, j]):
                            return f"slot {c}: centre of mass outside its kd leaf {x}"
                        if self.c_blo[c, j] != max(self.h_key[hs, 2 + j] * self.r_h[r],
                                                   self.nd_lo[x, j]) \
                                or self.c_bhi[c, j] != min((self.h_key[hs, 2 + j] + 1.0)
                                                           * self.r_h[r], self.nd_hi[x, j]):
                            return f"slot {c}: stale home box"
                    cnt += 1
                    prev = c
                    c = self.c_next[c]
                    if cnt > self.n_clusters:
                        return f"leaf {x}: cluster list cycles"
                if cnt != self.nd_count[x]:
                    return f"leaf {x}: count {self.nd_count[x]} but lists {cnt}"
                seen_clusters += cnt
        if seen_nodes != self.n_nodes:
            return f"{self.n_nodes} nodes alive but {seen_nodes} reachable from cells"
        cnt = self.n_clusters if geometry else self.n_clusters - self.pending()
        if seen_clusters != cnt:
            return f"{cnt} clusters alive (and in the tree) but {seen_clusters} in leaves"
        cnt = 0
        for hs in range(self.h_cap):
            cnt += self.h_state[hs] == 1
        if cnt != self.h_used:
            return f"hash says {self.h_used} cells, holds {cnt}"
        return ""

    def leaves(self):
        """Every kd leaf as ``(region, mass_bin, cell (3,), lo (d,), hi (d,), n_clusters)``.

        ``lo``/``hi`` are the leaf's kd bounds (-inf/inf where only the grid
        cell bounds it).
        """
        out = []
        cdef Py_ssize_t x
        cdef i64 y
        for x in range(self.nd_used):
            if not self.nd_alive[x] or self.nd_left[x] != -1:
                continue
            y = x
            while self.nd_parent[y] != -1:
                y = self.nd_parent[y]
            out.append((int(self.nd_key[y, 0]), int(self.nd_key[y, 1]),
                        np.asarray(self.nd_key[y, 2:]).copy(),
                        np.asarray(self.nd_lo[x]).copy(), np.asarray(self.nd_hi[x]).copy(),
                        int(self.nd_count[x])))
        return out

    def cell_size(self, Py_ssize_t r):
        return self.r_h[r]

    def pending(self):
        """Alive clusters in no leaf (0 after :meth:`maintain`)."""
        cdef Py_ssize_t s, k = 0
        for s in range(self.s_used):
            k += self.c_alive[s] and self.c_leaf[s] == -1
        return k
