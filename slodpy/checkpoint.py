"""Checkpoints: save a Simulation to HDF5 and load it back so it continues bit for bit.

:meth:`slodpy.Simulation.save` writes, and :func:`slodpy.load` reads, one HDF5
file holding plain arrays and one JSON document, never a pickle::

    /                 attrs: format ("slodpy-checkpoint"), format_version,
                             slodpy_version, commit, created, step, time,
                             sha256 (of the JSON document)
    /state.json       the JSON document (uint8 bytes, Fletcher-32 checksummed)
    /arrays/a<k>      every array the document refers to, bit for bit
                      (Fletcher-32 checksummed)

What is stored
--------------
Everything the next step reads: the particles (positions, velocities,
masses, ids, next id, birth times, lifetimes, the death queue), the clock
(``t``, ``step_count``, a :class:`slodpy.CostModelClock`'s reading), the
engine (forces, colliders, integrator and velocity Verlet's cached closing
acceleration), the emitters (their NumPy generators as
``bit_generator.state``, carried fractions, bursts fired), under SLOD the
layer (settings, RegionSet with ids and per-region parameters, counters) and
the cluster index (``ClusterIndex.get_state``), and the controllers among the
hooks (:class:`slodpy.FrameRateController`, :class:`slodpy.slod.auto.AutoSLOD`,
:class:`slodpy.slod.error_budget.ErrorBudgetController`).

The rule for objects
--------------------
An object of one of slodpy's own classes is stored as its class and every
attribute (configuration and state together), so :func:`load` rebuilds it
without running any user code; a class may narrow what is stored by
defining ``state_dict()`` (returning a dict of plain values, arrays,
generators and slodpy objects) and ``load_state_dict(state)``.

An object of a class defined outside slodpy (a user's force, collider,
emitter, hook or clock) cannot be rebuilt from a file without running its
code. Its class name is stored, with ``obj.state_dict()`` if it has that
method. Loading such a checkpoint needs ``factory``: a callable returning a
Simulation set up the same way; :func:`load` takes each user object from the
factory's simulation at the same place (``forces[i]``, ``colliders[i]``,
``emitters[i]``, the i-th hook, the clock) and calls its
``load_state_dict(state)`` when a state was stored. A user class that holds
mutable state must therefore define the two methods; one without them is
taken as stateless.

A :class:`slodpy.Recorder` among the hooks is an output, not state: it is not
stored (attach a new one after loading; ``slodpy resume`` reopens its log in
append mode).
"""

from __future__ import annotations

import collections
import datetime
import hashlib
import importlib
import json
import math
import os
import time

import h5py
import numpy as np

__all__ = ["save", "load", "read_info", "CHECKPOINT_FORMAT", "FORMAT_NAME"]

#: Version of the checkpoint layout (root attribute ``format_version``).
CHECKPOINT_FORMAT = 1

#: Root attribute ``format`` of every checkpoint.
FORMAT_NAME = "slodpy-checkpoint"


_PLAIN = (bool, int, float, str, list, tuple, dict, np.ndarray, np.generic)


class _UserObject(Exception):
    """Raised inside the writer for an object whose class is not slodpy's own."""


def _class_path(cls) -> str:
    return f"{cls.__module__}:{cls.__qualname__}"


def _is_slodpy_class(cls) -> bool:
    return cls.__module__ == "slodpy" or cls.__module__.startswith("slodpy.")


def _attributes(obj) -> dict:
    """Every attribute of ``obj``: its ``__dict__`` and its ``__slots__`` (set ones)."""
    out = dict(vars(obj)) if hasattr(obj, "__dict__") else {}
    for cls in type(obj).__mro__:
        for name in getattr(cls, "__slots__", ()):
            if name not in ("__dict__", "__weakref__") and hasattr(obj, name):
                out[name] = getattr(obj, name)
    return out


class _Writer:
    """Turns a tree of values into JSON, arrays into datasets, objects into tagged dicts.

    Shared objects are stored once (``{"__ref__": k}`` afterwards), so an
    object reachable from two places (the RegionSet of the layer and of a
    controller) is one object again after loading.
    """

    def __init__(self, arrays: h5py.Group, custom=None):
        self.arrays = arrays
        self.custom = custom or {}  # id(obj) -> state to store instead of its attributes
        self.memo = {}
        self.alive = []  # keeps every memoised object alive, so no id is reused meanwhile
        self.n_arrays = 0

    def array(self, a: np.ndarray) -> dict:
        if a.dtype.hasobject or a.dtype.fields is not None:
            raise TypeError(f"arrays of dtype {a.dtype} cannot be checkpointed")
        name = f"a{self.n_arrays}"
        self.n_arrays += 1
        kw = {"chunks": True, "fletcher32": True} if a.size else {}
        self.arrays.create_dataset(name, data=a, **kw)
        return {"__array__": name, "dtype": a.dtype.str, "ro": not a.flags.writeable}

    def value(self, v):
        if v is None or isinstance(v, bool | str):
            return v
        if type(v) is int:
            return v
        if type(v) is float:
            return v if math.isfinite(v) else {"__float__": repr(v)}
        if isinstance(v, np.ndarray):
            return self.array(v)
        if isinstance(v, np.generic):
            return {"__scalar__": v.dtype.str, "v": self.value(v.item())}
        if type(v) is list:
            return [self.value(x) for x in v]
        if type(v) is tuple:
            return {"__tuple__": [self.value(x) for x in v]}
        if isinstance(v, tuple) and hasattr(type(v), "_fields"):  # a NamedTuple
            if not _is_slodpy_class(type(v)):
                raise _UserObject(type(v))
            return {"__namedtuple__": _class_path(type(v)), "items": [self.value(x) for x in v]}
        if isinstance(v, collections.deque):
            return {"__deque__": [self.value(x) for x in v], "maxlen": v.maxlen}
        if isinstance(v, dict):
            if type(v) is dict and all(isinstance(k, str) and not k.startswith("__") for k in v):
                return {k: self.value(x) for k, x in v.items()}
            if type(v) is not dict:
                raise _UserObject(type(v))
            return {"__dict__": [[self.value(k), self.value(x)] for k, x in v.items()]}
        if isinstance(v, np.random.Generator):
            bg = v.bit_generator
            return {"__generator__": type(bg).__name__, "state": self.value(bg.state)}
        return self.obj(v)

    def obj(self, v):
        k = self.memo.get(id(v))
        if k is not None:
            return {"__ref__": k}
        cls = type(v)
        if not _is_slodpy_class(cls) or isinstance(v, type):
            raise _UserObject(cls)
        k = len(self.memo)
        self.memo[id(v)] = k
        self.alive.append(v)
        if id(v) in self.custom:
            state = self.custom[id(v)]
        elif hasattr(v, "state_dict"):
            state = v.state_dict()
        else:
            state = _attributes(v)
        return {"__object__": _class_path(cls), "id": k, "state": self.value(state)}

    def user(self, v):
        """An object of a user class: its class and, if it has one, its ``state_dict()``."""
        state = v.state_dict() if hasattr(v, "state_dict") else None
        try:
            state = None if state is None else self.value(state)
        except _UserObject as exc:
            raise TypeError(f"{_class_path(type(v))}.state_dict() holds a "
                            f"{_class_path(exc.args[0])}: a state_dict must hold plain "
                            "values, arrays, NumPy Generators or slodpy objects") from None
        return {"__user__": _class_path(type(v)), "state": state}

    def slot(self, v, where):
        """A top-level object (force, emitter, hook...): slodpy's own, or a user's."""
        if not (v is None or isinstance(v, _PLAIN) or _is_slodpy_class(type(v))):
            return self.user(v)
        try:
            return self.value(v)
        except _UserObject as exc:
            raise TypeError(f"cannot checkpoint {where}: it holds a {_class_path(exc.args[0])}, "
                            "which is neither a plain value, an array, a NumPy Generator nor "
                            "an object of slodpy's classes") from None


class _Reader:
    """The inverse of :class:`_Writer`."""

    def __init__(self, arrays: h5py.Group, path: str):
        self.arrays = arrays
        self.path = path
        self.memo = {}

    def bad(self, what):
        return ValueError(f"{self.path!r} is not a valid slodpy checkpoint: {what}")

    def value(self, v):
        if v is None or isinstance(v, bool | int | float | str):
            return v
        if isinstance(v, list):
            return [self.value(x) for x in v]
        if not isinstance(v, dict):
            raise self.bad(f"unexpected JSON value {v!r}")
        if "__array__" in v:
            name = v["__array__"]
            if name not in self.arrays:
                raise self.bad(f"array {name!r} is missing")
            try:
                a = self.arrays[name][()]
            except OSError as exc:  # a failed Fletcher-32 check lands here
                raise ValueError(f"{self.path!r} is corrupt: array {name!r} cannot be read "
                                 f"({exc})") from None
            a = np.asarray(a, dtype=np.dtype(v["dtype"]))
            if v.get("ro"):
                a.setflags(write=False)
            return a
        if "__float__" in v:
            return float(v["__float__"])
        if "__scalar__" in v:
            return np.dtype(v["__scalar__"]).type(self.value(v["v"]))
        if "__tuple__" in v:
            return tuple(self.value(x) for x in v["__tuple__"])
        if "__namedtuple__" in v:
            return self.resolve(v["__namedtuple__"])(*(self.value(x) for x in v["items"]))
        if "__deque__" in v:
            return collections.deque((self.value(x) for x in v["__deque__"]), maxlen=v["maxlen"])
        if "__dict__" in v:
            return {self.value(k): self.value(x) for k, x in v["__dict__"]}
        if "__generator__" in v:
            bg_cls = getattr(np.random, v["__generator__"], None)
            if not (isinstance(bg_cls, type) and issubclass(bg_cls, np.random.BitGenerator)):
                raise self.bad(f"unknown bit generator {v['__generator__']!r}")
            bg = bg_cls()
            bg.state = self.value(v["state"])
            return np.random.Generator(bg)
        if "__ref__" in v:
            k = v["__ref__"]
            if k not in self.memo:
                raise self.bad(f"reference to object {k} before its definition")
            return self.memo[k]
        if "__object__" in v:
            return self.obj(v)
        if "__user__" in v:
            raise self.bad("a user object below the top level")
        return {k: self.value(x) for k, x in v.items()}

    def resolve(self, path):
        module, _, qualname = path.partition(":")
        if not (module == "slodpy" or module.startswith("slodpy.")):
            raise self.bad(f"class {path!r} is not one of slodpy's")
        try:
            obj = importlib.import_module(module)
            for part in qualname.split("."):
                obj = getattr(obj, part)
        except (ImportError, AttributeError):
            raise self.bad(f"class {path!r} does not exist in this slodpy") from None
        if not isinstance(obj, type):
            raise self.bad(f"{path!r} is not a class")
        return obj

    def obj(self, v):
        cls = self.resolve(v["__object__"])
        out = cls.__new__(cls)
        self.memo[v["id"]] = out
        state = self.value(v["state"])
        if hasattr(out, "load_state_dict"):
            out.load_state_dict(state)
        else:
            for name, x in state.items():
                object.__setattr__(out, name, x)  # frozen dataclasses and slots too
        return out


# -- the simulation ---------------------------------------------------------------------------

def _is_recorder(hook) -> bool:
    from slodpy.log import Recorder

    return isinstance(hook, Recorder)


def _cache_state(sim):
    """Velocity Verlet's cached closing acceleration, if the next step would use it.

    The engine keys its cache by the body set (``sim._version`` at full
    detail, the cluster core's identity and version under SLOD) and by the
    identities of the forces; neither identity survives a restart, so the
    file says only whether the key still matched (``current``).
    """
    cached = sim.engine._cached
    if cached is None:
        return None
    key, signature, acc = cached
    if sim._slod is None:
        current = key == sim._version
    else:
        core = sim._slod.index._core
        current = key == ("slod", id(core), core.version)
    current = current and signature == sim.engine._cached_forces()[1]
    return {"acc": acc, "current": bool(current)}


def _restore_cache(sim, state):
    if state is None or not state["current"]:
        sim.engine._cached = None
        return
    if sim._slod is None:
        key = sim._version
    else:
        core = sim._slod.index._core
        key = ("slod", id(core), core.version)
    sim.engine._cached = (key, sim.engine._cached_forces()[1], state["acc"])


def _layer_state(layer) -> dict:
    state = _attributes(layer)
    state.pop("index")
    state.pop("_declined", None)  # transient within a step (Simulation settles it)
    return {"layer": state, "index": layer.index.get_state()}


def _clock_state(w, clock):
    if clock is time.perf_counter:
        return "perf_counter"
    return w.slot(clock, "the clock")


#: Attributes of a Simulation stored part by part (user objects, Recorders, the layer).
_SIM_PARTS = ("engine", "emitters", "clock", "_hooks", "_slod", "auto")


def _document(sim, w: _Writer) -> dict:
    engine = sim.engine
    # the engine's attributes with its cache made restart-safe
    engine_state = _attributes(engine)
    engine_state["_cached"] = None
    engine_state["forces"] = engine_state["colliders"] = []  # stored one by one below
    w.custom[id(engine)] = engine_state
    # every attribute of the simulation but the parts stored one by one below (so an
    # attribute added to Simulation is kept without a change here); the particles first,
    # as the SLOD layer refers to them
    rest = _attributes(sim)
    general = {"particles": rest.pop("particles")}
    general.update((k, v) for k, v in rest.items() if k not in _SIM_PARTS)
    doc = {
        "sim": {k: w.slot(v, f"sim.{k}") for k, v in general.items()},
        "engine": w.slot(engine, "the engine"),
        "forces": [w.slot(f, f"forces[{i}]") for i, f in enumerate(engine.forces)],
        "colliders": [w.slot(c, f"colliders[{i}]") for i, c in enumerate(engine.colliders)],
        "emitters": [w.slot(e, f"emitters[{i}]") for i, e in enumerate(sim.emitters)],
        "cache": w.value(_cache_state(sim)),
        "clock": _clock_state(w, sim.clock),
    }
    doc["slod"] = (None if sim._slod is None else
                   w.slot(_layer_state(sim._slod), "the SLOD layer"))
    doc["hooks"] = [None if _is_recorder(h) else w.slot(h, f"hooks[{i}]")
                    for i, h in enumerate(sim._hooks)]
    doc["auto"] = w.slot(sim.auto, "sim.auto")
    return doc


def save(sim, path) -> None:
    """Write a checkpoint of ``sim`` to ``path`` (HDF5, see the module notes).

    The file is written next to ``path`` and renamed into place, so a crash
    while saving never leaves a half-written checkpoint under that name.

    Parameters
    ----------
    sim : Simulation
        The simulation to save (not changed).
    path : str or os.PathLike
        File to create (replaced if it exists).
    """
    from slodpy import __version__
    from slodpy.log import provenance
    from slodpy.simulation import Simulation

    if not isinstance(sim, Simulation):
        raise TypeError(f"sim must be a Simulation, got {type(sim).__name__}")
    path = os.fspath(path)
    tmp = f"{path}.tmp{os.getpid()}"
    try:
        with h5py.File(tmp, "w") as f:
            w = _Writer(f.create_group("arrays"))
            text = json.dumps(_document(sim, w), allow_nan=False, separators=(",", ":"))
            data = np.frombuffer(text.encode(), dtype=np.uint8)
            f.create_dataset("state.json", data=data, **({"chunks": True, "fletcher32": True}
                                                          if data.size else {}))
            a = f.attrs
            a["format"] = FORMAT_NAME
            a["format_version"] = CHECKPOINT_FORMAT
            a["slodpy_version"] = __version__
            a["commit"] = provenance()["commit"]
            a["created"] = datetime.datetime.now(datetime.timezone.utc).isoformat()
            a["step"] = sim.step_count
            a["time"] = sim.t
            a["sha256"] = hashlib.sha256(text.encode()).hexdigest()
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def _take_user(saved, reader, theirs, where, factory_given):
    """The object at ``where``: decoded, or (a user's) taken from the factory's simulation."""
    if not (isinstance(saved, dict) and "__user__" in saved):
        return reader.value(saved)
    cls = saved["__user__"]
    if not factory_given:
        raise ValueError(f"{reader.path!r} holds a {cls} at {where}, a class defined outside "
                         "slodpy: pass factory= (a callable building the same simulation) to "
                         "slodpy.load so it can be rebuilt")
    if theirs is None or _class_path(type(theirs)) != cls:
        got = "nothing" if theirs is None else f"a {_class_path(type(theirs))}"
        raise ValueError(f"factory's simulation has {got} at {where}, the checkpoint "
                         f"{reader.path!r} a {cls}")
    if saved["state"] is not None:
        if not hasattr(theirs, "load_state_dict"):
            raise ValueError(f"{cls} at {where} saved a state_dict() but has no "
                             "load_state_dict(state) to restore it")
        theirs.load_state_dict(reader.value(saved["state"]))
    return theirs


def _open(path):
    """Open a checkpoint, check its format and integrity; return ``(file, document)``."""
    if not os.path.exists(path):
        raise FileNotFoundError(f"no checkpoint at {path!r}")
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise ValueError(f"{path!r} is not a readable HDF5 file (truncated or corrupt?): "
                         f"{exc}") from None
    try:
        a = f.attrs
        fmt = a.get("format")
        fmt = fmt.decode() if isinstance(fmt, bytes) else fmt
        if fmt != FORMAT_NAME:
            raise ValueError(f"{path!r} is not a slodpy checkpoint (format attribute "
                             f"{fmt!r}, expected {FORMAT_NAME!r})")
        version = int(a.get("format_version", -1))
        if version != CHECKPOINT_FORMAT:
            newer = "a newer" if version > CHECKPOINT_FORMAT else "an older"
            raise ValueError(f"{path!r} is checkpoint format {version} (written by {newer} "
                             f"slodpy, {a.get('slodpy_version', '?')}); this slodpy reads "
                             f"format {CHECKPOINT_FORMAT} only")
        if "state.json" not in f or "arrays" not in f:
            raise ValueError(f"{path!r} is truncated or corrupt: its state is missing")
        try:
            raw = f["state.json"][()].tobytes()
        except OSError as exc:
            raise ValueError(f"{path!r} is corrupt: its state cannot be read ({exc})") from None
        if hashlib.sha256(raw).hexdigest() != a.get("sha256"):
            raise ValueError(f"{path!r} is corrupt: its state does not match its checksum")
        return f, json.loads(raw.decode())
    except BaseException:
        f.close()
        raise


def load(path, factory=None):
    """Load a checkpoint written by :meth:`slodpy.Simulation.save`.

    The simulation returned continues bit for bit as the saved one would
    have: the same positions, velocities, ids and clusters after any number
    of further steps.

    Parameters
    ----------
    path : str or os.PathLike
        The checkpoint file.
    factory : callable, optional
        ``factory()`` returns a Simulation set up as the saved one was.
        Needed only when the checkpoint holds objects of classes defined
        outside slodpy (see the module notes); those are taken from the
        factory's simulation and given their saved ``state_dict()``.

    Returns
    -------
    Simulation
        Without the Recorders the saved one had (attach new ones).

    Raises
    ------
    ValueError
        If the file is not a slodpy checkpoint, is of another format
        version, is truncated or corrupt (the message names the path and
        what is wrong), or needs a ``factory`` that is missing or differs.
    """
    from slodpy.simulation import Simulation
    from slodpy.slod.index import ClusterIndex

    path = os.fspath(path)
    if factory is not None and not callable(factory):
        raise TypeError("factory must be a callable returning a Simulation")
    f, doc = _open(path)
    with f:
        theirs = None
        if factory is not None:
            theirs = factory()
            if not isinstance(theirs, Simulation):
                raise TypeError(f"factory must return a Simulation, got {type(theirs).__name__}")
        r = _Reader(f["arrays"], path)
        try:
            sim = Simulation.__new__(Simulation)
            for name, x in doc["sim"].items():
                setattr(sim, name, _take_user(x, r, getattr(theirs, name, None), f"sim.{name}",
                                              factory is not None))
            sim.engine = r.value(doc["engine"])

            def pick(kind, saved, mine):
                out = []
                for i, s in enumerate(saved):
                    other = mine[i] if mine is not None and i < len(mine) else None
                    out.append(_take_user(s, r, other, f"{kind}[{i}]", factory is not None))
                return out

            sim.engine.forces = pick("forces", doc["forces"], theirs and theirs.forces)
            sim.engine.colliders = pick("colliders", doc["colliders"],
                                        theirs and theirs.colliders)
            sim.emitters = pick("emitters", doc["emitters"], theirs and theirs.emitters)
            cache = r.value(doc["cache"])
            clock = doc["clock"]
            sim.clock = (time.perf_counter if clock == "perf_counter" else
                         _take_user(clock, r, theirs and theirs.clock, "clock",
                                    factory is not None))
            if doc["slod"] is None:
                sim._slod = None
            else:
                saved = r.value(doc["slod"])
                from slodpy.slod.layer import SLODLayer

                layer = SLODLayer.__new__(SLODLayer)
                for name, x in saved["layer"].items():
                    setattr(layer, name, x)
                layer.index = ClusterIndex.from_state(saved["index"])
                layer._set_hold()  # the merge hold of drift/affine motion, from dt and params
                sim._slod = layer
            mine = None if theirs is None else [h for h in theirs._hooks if not _is_recorder(h)]
            hooks, j = [], 0
            for i, h in enumerate(doc["hooks"]):
                if h is None:
                    continue  # a Recorder: not state
                other = mine[j] if mine is not None and j < len(mine) else None
                hooks.append(_take_user(h, r, other, f"hooks[{i}]", factory is not None))
                j += 1
            sim._hooks = hooks
            sim.auto = _take_user(doc["auto"], r, theirs and theirs.auto, "auto",
                                  factory is not None)
        except (KeyError, TypeError, AttributeError) as exc:
            raise ValueError(f"{path!r} is not a valid slodpy checkpoint: cannot rebuild the "
                             f"simulation ({type(exc).__name__}: {exc})") from None
        _restore_cache(sim, cache)
    return sim


def read_info(path) -> dict:
    """The root attributes of a checkpoint (format, versions, commit, step, time), checked.

    Parameters
    ----------
    path : str or os.PathLike

    Returns
    -------
    dict
    """
    path = os.fspath(path)
    f, doc = _open(path)
    with f:
        out = {k: (v.decode() if isinstance(v, bytes) else
                   v.item() if isinstance(v, np.generic) else v) for k, v in f.attrs.items()}
        meta = doc["sim"].get("meta")
        out["meta"] = None if meta is None else _Reader(f["arrays"], path).value(meta)
    return out

