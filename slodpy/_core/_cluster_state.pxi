"""Room: the state of an index as plain data (included by ``_cluster.pyx``).

``state_of`` copies every field needed to continue bit for bit into a dict of
numpy arrays and Python scalars (keys named for what they hold, see
``_STATE_ARRAYS``); ``restore_state`` checks such a dict (keys, types,
dtypes, shapes, index ranges, then the member lists and the tree links) and
becomes it. Scratch is not stored: every call clears what it reads of it.
Invariant: ``restore_state(state_of(x))`` makes an index whose every later
output equals ``x``'s, bit for bit (``tests/test_index_state.py``).
"""


#: Version of the dict of :meth:`HybridIndex.get_state` (bumped if its keys change).
#: 2: the leaves' lists of full clusters (``node_first_full``, ``FLAG_FULL``) and the count
#: of merge candidates examined (``n_candidates``). A state of
#: format 1 is read as one whose full clusters all sit in the candidate lists (allowed).
#: 3: the most clusters alive at once lately (``cluster_high``, which decides when the
#: slots are compacted); a state of format 1 or 2 is read with it at ``n_clusters``.
STATE_FORMAT = 3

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
    ("node_first_full", np.int64, "nodes_used", None),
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
               "n_clusters", "cluster_high", "cluster_free_top", "node_cap", "nodes_used",
               "n_nodes",
               "node_free_top", "cell_cap", "cells_used", "cell_tombstones", "n_regions",
               "n_pending", "n_movers", "n_in_contact", "n_merge_log", "n_moves", "n_merges",
               "n_splits", "n_inserts", "n_candidates", "version")
_STATE_FLOATS = ("merge_dv_max", "merge_dv_sum", "hold_time")
_STATE_BOOLS = ("movers_overflowed", "record_merges")


def _upgrade_state(state):
    """A state of an older format as one of ``STATE_FORMAT`` (a shallow copy), else itself."""
    if isinstance(state, dict) and state.get("state_format") == 1 \
            and "node_first_full" not in state and "nodes_used" in state:
        state = dict(state)
        state["node_first_full"] = np.full(int(state["nodes_used"]), -1, dtype=np.int64)
        state["n_candidates"] = 0
        state["state_format"] = 2
    if isinstance(state, dict) and state.get("state_format") == 2 \
            and "cluster_high" not in state \
            and isinstance(state.get("n_clusters"), (int, np.integer)):
        state = dict(state)
        state["cluster_high"] = state["n_clusters"]
        state["state_format"] = STATE_FORMAT
    return state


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
              ("node_first_full", -1, su),
              ("node_count", 0, su + 1), ("cell_root", -1, nu), ("cell_state", 0, 3),
              ("member_single", 0, 2), ("cluster_alive", 0, 2), ("node_alive", 0, 2),
              ("cluster_flags", 0, 16), ("pending", 0, su), ("movers", 0, su),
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


cdef dict _views(HybridIndex self):
    """Every stored array of the index under its state key (views, not copies)."""
    return {
        "member_slot": self.member_slot, "member_next": self.member_next,
        "member_prev": self.member_prev, "member_single": self.member_single,
        "cluster_free": self.cluster_free,
        "cluster_first_member": self.cluster_first_member,
        "cluster_last_member": self.cluster_last_member,
        "cluster_count": self.cluster_count, "cluster_leaf": self.cluster_leaf,
        "cluster_leaf_prev": self.cluster_leaf_prev,
        "cluster_leaf_next": self.cluster_leaf_next,
        "cluster_region": self.cluster_region, "cluster_mass_bin": self.cluster_mass_bin,
        "cluster_cell": self.cluster_cell, "cluster_alive": self.cluster_alive,
        "cluster_flags": self.cluster_flags, "cluster_mass": self.cluster_mass,
        "cluster_pos": self.cluster_pos, "cluster_vel": self.cluster_vel,
        "cluster_lo": self.cluster_lo, "cluster_hi": self.cluster_hi,
        "cluster_home_lo": self.cluster_home_lo, "cluster_home_hi": self.cluster_home_hi,
        "node_free": self.node_free, "node_parent": self.node_parent,
        "node_left": self.node_left, "node_right": self.node_right,
        "node_axis": self.node_axis, "node_first_cluster": self.node_first_cluster,
        "node_first_full": self.node_first_full,
        "node_count": self.node_count, "node_split": self.node_split,
        "node_lo": self.node_lo, "node_hi": self.node_hi, "node_key": self.node_key,
        "node_alive": self.node_alive,
        "cell_keys": self.cell_keys, "cell_root": self.cell_root,
        "cell_state": self.cell_state,
        "region_max_size": self.region_max_size,
        "region_max_breadth": self.region_max_breadth,
        "region_merge_breadth": self.region_merge_breadth,
        "region_cell_size": self.region_cell_size,
        "region_rest_speed": self.region_rest_speed,
        "region_speed_ratio": self.region_speed_ratio,
        "region_cos_angle": self.region_cos_angle,
        "region_mass_ratio": self.region_mass_ratio,
        "region_log_mass_ratio": self.region_log_mass_ratio,
        "pending": self.pending_queue, "movers": self.mover_queue,
        "in_contact": self.contact_queue,
    }


cdef object state_of(HybridIndex self):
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
    merges = self.merge_log
    out = {
        "state_format": STATE_FORMAT, "d": int(self.d), "leaf_size": int(self.leaf_size),
        "n": int(self.n), "cluster_cap": int(self.cluster_cap), "slots_used": int(self.s_used),
        "n_clusters": int(self.n_clusters), "cluster_high": int(self.cluster_high),
        "cluster_free_top": int(self.cluster_free_top),
        "node_cap": int(self.node_cap), "nodes_used": int(self.nd_used),
        "n_nodes": int(self.n_nodes), "node_free_top": int(self.node_free_top),
        "cell_cap": int(self.h_cap), "cells_used": int(self.h_used),
        "cell_tombstones": int(self.h_tomb), "n_regions": int(self.n_regions),
        "n_pending": int(self.n_pending), "n_movers": int(self.n_movers),
        "n_in_contact": int(self.n_in_contact), "n_merge_log": len(merges),
        "n_moves": int(self.n_moves), "n_merges": int(self.n_merges),
        "n_splits": int(self.n_splits), "n_inserts": int(self.n_inserts),
        "n_candidates": int(self.n_candidates),
        "version": int(self.version), "merge_dv_max": float(self.merge_dv_max),
        "merge_dv_sum": float(self.merge_dv_sum), "hold_time": float(self.hold_time),
        "movers_overflowed": bool(self.movers_overflowed),
        "record_merges": bool(self.record_merges),
    }
    for key, view in _views(self).items():
        rows = next(r for k, _, r, _ in _STATE_ARRAYS if k == key)
        out[key] = np.array(np.asarray(view)[: out[rows]])
    d = self.d
    out["merge_log_mass_keep"] = np.array([e[0] for e in merges], dtype=np.float64)
    out["merge_log_mass_other"] = np.array([e[1] for e in merges], dtype=np.float64)
    out["merge_log_vel_keep"] = np.array([e[2] for e in merges],
                                         dtype=np.float64).reshape(len(merges), d)
    out["merge_log_vel_other"] = np.array([e[3] for e in merges],
                                          dtype=np.float64).reshape(len(merges), d)
    out["merge_log_region"] = np.array([e[4] for e in merges], dtype=np.int64)
    return out


cdef object restore_state(HybridIndex self, state):
    """Become the index ``state`` describes (see ``HybridIndex.set_state``)."""
    state = _upgrade_state(state)
    _check_state(state)
    cdef Py_ssize_t d = int(state["d"]), n = int(state["n"])
    cdef Py_ssize_t n_regions = int(state["n_regions"]), h_cap = int(state["cell_cap"])
    self.__init__(d, int(state["leaf_size"]))
    # pools at their stored capacities (the mover queue's overflow depends on it), the
    # tables at their stored sizes, then every stored array copied into its view
    reserve_particles(self, n)
    self.cluster_cap = 0
    alloc_clusters(self, int(state["cluster_cap"]))
    self.node_cap = 0
    alloc_nodes(self, int(state["node_cap"]))
    self.cell_keys = np.zeros((h_cap, KW), dtype=np.int64)
    self.cell_root = np.full(h_cap, -1, dtype=np.int64)
    self.cell_state = np.zeros(h_cap, dtype=np.int8)
    self.region_max_size = np.zeros(n_regions, dtype=np.int64)
    self.region_max_breadth = np.zeros(n_regions)
    self.region_merge_breadth = np.zeros(n_regions)
    self.region_cell_size = np.zeros(n_regions)
    self.region_rest_speed = np.zeros(n_regions)
    self.region_speed_ratio = np.zeros(n_regions)
    self.region_cos_angle = np.zeros(n_regions)
    self.region_mass_ratio = np.zeros(n_regions)
    self.region_log_mass_ratio = np.zeros(n_regions)
    self.pending_queue = np.zeros(max(int(state["n_pending"]), 16), dtype=np.int64)
    self.contact_queue = np.zeros(max(int(state["n_in_contact"]), 16), dtype=np.int64)
    for key, view in _views(self).items():
        a = state[key]
        np.asarray(view)[: a.shape[0]] = a
    self.n = n
    self.s_used = int(state["slots_used"])
    self.n_clusters = int(state["n_clusters"])
    self.cluster_high = int(state["cluster_high"])
    self.cluster_free_top = int(state["cluster_free_top"])
    self.nd_used = int(state["nodes_used"])
    self.n_nodes = int(state["n_nodes"])
    self.node_free_top = int(state["node_free_top"])
    self.h_cap = h_cap
    self.h_used = int(state["cells_used"])
    self.h_tomb = int(state["cell_tombstones"])
    self.n_regions = n_regions
    self.n_pending = int(state["n_pending"])
    self.n_in_contact = int(state["n_in_contact"])
    self.n_movers = int(state["n_movers"])
    self.movers_overflowed = bool(state["movers_overflowed"])
    self.n_moves = int(state["n_moves"])
    self.n_merges = int(state["n_merges"])
    self.n_splits = int(state["n_splits"])
    self.n_inserts = int(state["n_inserts"])
    self.n_candidates = int(state["n_candidates"])
    self.version = int(state["version"])
    self.merge_dv_max = float(state["merge_dv_max"])
    self.merge_dv_sum = float(state["merge_dv_sum"])
    self.hold_time = float(state["hold_time"])
    self.record_merges = bool(state["record_merges"])
    self.merge_log = [(float(a), float(b), va.copy(), vb.copy(), int(r)) for a, b, va, vb, r
                      in zip(state["merge_log_mass_keep"], state["merge_log_mass_other"],
                             state["merge_log_vel_keep"], state["merge_log_vel_other"],
                             state["merge_log_region"])]
    owner, err = list_owner_errors(self)
    if not err and not np.array_equal(owner, state["member_slot"]):
        err = "a particle's slot is not the list it is in"
    if not err and n and not np.array_equal(state["member_single"].astype(bool),
                                            state["cluster_count"][state["member_slot"]] == 1):
        err = "singleton flags differ from the cluster sizes"
    if not err:
        err = tree_structure_errors(self, False)
    if err:
        self.__init__(d, int(state["leaf_size"]))
        raise ValueError(f"state: member lists or cells inconsistent: {err}")
