"""Regions of interest: parts of space with their own SLOD parameters.

A :class:`RegionSet` is the paper's *master node*: an ordered collection of
:class:`Region` objects (a shape, a parameter set, a name) over a *background*
parameter set that governs the rest of space. The SLOD layer asks it which
region holds each cluster's centre of mass (:meth:`RegionSet.assign`) and looks
up each region's limits by region id (:meth:`RegionSet.params_table`).

Region ids
    The background is id 0. Every region added gets the next id (1, 2, ...);
    ids are never reused and never change when other regions are added or
    removed, so ids stored in the cluster index stay meaningful. A region that
    is moved, resized, reshaped or given new parameters keeps its id.

Overlap rule (which region wins where two overlap)
    1. the higher ``priority`` wins;
    2. on equal priority the *finer* region wins: smaller ``max_cluster_size``,
       then smaller ``max_breadth``;
    3. then the region added first (smaller id) wins.
    Points inside no region belong to the background (id 0). Shapes are
    closed: a point on a region's surface is inside it.

Change tracking
    :attr:`RegionSet.version` increases on every change (add, remove, move,
    resize, reshape, new parameters, new background), so the SLOD layer knows
    when to re-check cluster membership and limits.

Shapes are immutable: :meth:`Box.move` and friends return a new shape, and the
region set swaps it in (bumping its version), so no change can slip past it.
"""

from __future__ import annotations

import dataclasses
import numbers

import numpy as np

from slodpy import _validate as V

__all__ = [
    "Shape", "Box", "Sphere", "Region", "RegionSet",
    "BACKGROUND", "SHAPE_ROW_WIDTH", "LOG_COLUMNS", "full_detail",
]

#: Name reserved for the background region (id 0).
BACKGROUND = "background"

#: Length of :meth:`Shape.to_row`: ``[kind, d, c0, c1, c2, e0, e1, e2]``.
SHAPE_ROW_WIDTH = 8

#: Columns of the rows returned by :meth:`RegionSet.log_rows`.
LOG_COLUMNS = ("step", "region_id", "priority", "kind", "d", "c0", "c1", "c2",
               "e0", "e1", "e2", "max_cluster_size", "max_breadth")

_KINDS: dict[int, type] = {}


def _register(kind: int):
    def deco(cls):
        cls.kind = kind
        _KINDS[kind] = cls
        return cls
    return deco


class Shape:
    """Base of region shapes (immutable). Subclasses: :class:`Box`, :class:`Sphere`.

    Attributes
    ----------
    kind : int
        Shape code in :meth:`to_row` (0 is the background, which has no shape).
    d : int
        Dimension, 2 or 3.
    center : ndarray, shape (d,)
        Centre in metres (a copy).
    """

    kind = -1
    __slots__ = ("_center",)

    @property
    def d(self) -> int:
        """Dimension (int), 2 or 3."""
        return self._center.shape[0]

    @property
    def center(self) -> np.ndarray:
        """Centre in metres, ndarray (d,) (a copy)."""
        return self._center.copy()

    def contains(self, points) -> np.ndarray:
        """Which points lie inside the (closed) shape.

        Parameters
        ----------
        points : array_like, shape (n, d)
            Positions in metres.

        Returns
        -------
        ndarray of bool, shape (n,)
        """
        pts = V.as_points(points, "points", d=self.d)
        return self._contains(pts)

    def move(self, center) -> Shape:
        """Return the same shape centred elsewhere.

        Parameters
        ----------
        center : array_like, shape (d,)
            The new centre in metres.

        Returns
        -------
        Shape
            A new shape of the same kind and size.
        """
        raise NotImplementedError

    def resize(self, *args, **kwargs) -> Shape:
        """Return the shape with new size parameters.

        Parameters
        ----------
        *args, **kwargs
            The subclass's size parameters (:meth:`Box.resize`,
            :meth:`Sphere.resize`).

        Returns
        -------
        Shape
            A new shape with the same centre.
        """
        raise NotImplementedError

    def scaled(self, factor) -> Shape:
        """Return the shape scaled about its centre.

        Parameters
        ----------
        factor : float
            Scale factor, > 0.

        Returns
        -------
        Shape
            A new shape with the same centre and kind.
        """
        raise NotImplementedError

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Axis-aligned bounding box ``(lo, hi)``, each shape (d,), metres."""
        raise NotImplementedError

    @property
    def volume(self) -> float:
        """Area (d = 2, m²) or volume (d = 3, m³)."""
        raise NotImplementedError

    def _extents(self) -> np.ndarray:
        raise NotImplementedError

    def _contains(self, pts: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def to_row(self) -> np.ndarray:
        """The shape as a flat float64 row ``[kind, d, c0, c1, c2, e0, e1, e2]``.

        Unused slots (``c2`` in 2-D, extents a shape does not have) are 0.
        Boxes store their half extents in ``e``, spheres their radius in ``e0``.

        Returns
        -------
        ndarray, shape (SHAPE_ROW_WIDTH,)
            The row (metres for centres and extents).
        """
        row = np.zeros(SHAPE_ROW_WIDTH)
        row[0] = self.kind
        row[1] = self.d
        row[2:2 + self.d] = self._center
        ext = self._extents()
        row[5:5 + ext.shape[0]] = ext
        return row

    @staticmethod
    def from_row(row) -> Shape:
        """Rebuild a shape from :meth:`to_row` output (inverse of ``to_row``).

        Parameters
        ----------
        row : array_like, shape (>= SHAPE_ROW_WIDTH,)
            A row as :meth:`to_row` writes it.

        Returns
        -------
        Shape
            A :class:`Box` or :class:`Sphere` equal to the one written.

        Raises
        ------
        ValueError
            If the row is too short, not finite, or names an unknown kind or
            a dimension other than 2 or 3.
        """
        arr = np.asarray(row, dtype=np.float64).ravel()
        if arr.shape[0] < SHAPE_ROW_WIDTH:
            raise ValueError(f"row must have {SHAPE_ROW_WIDTH} entries, got {arr.shape[0]}")
        V.check_finite(arr[:SHAPE_ROW_WIDTH], "row")
        kind, d = int(arr[0]), int(arr[1])
        if kind not in _KINDS or arr[0] != kind:
            raise ValueError(f"row[0] is not a known shape kind: {arr[0]!r}")
        if d not in (2, 3) or arr[1] != d:
            raise ValueError(f"row[1] must be the dimension 2 or 3, got {arr[1]!r}")
        return _KINDS[kind]._from_parts(arr[2:2 + d], arr[5:8])

    def __eq__(self, other):
        return type(other) is type(self) and np.array_equal(self.to_row(), other.to_row())

    def __hash__(self):
        return hash((type(self).__name__, self.to_row().tobytes()))


def _center_vector(center, d=None) -> np.ndarray:
    c = V.as_vector(center, "center", d)
    c.setflags(write=False)
    return c


@_register(1)
class Box(Shape):
    """An axis-aligned box.

    Parameters
    ----------
    center : array_like, shape (d,)
        Centre in metres, d = 2 or 3.
    half_extents : float or array_like, shape (d,)
        Half side lengths in metres, each > 0 (a scalar gives a cube).
    """

    __slots__ = ("_half",)

    def __init__(self, center, half_extents):
        self._center = _center_vector(center)
        self._half = _positive_vector(half_extents, "half_extents", self.d)

    @classmethod
    def _from_parts(cls, center, ext):
        return cls(center, ext[:center.shape[0]])

    @property
    def half_extents(self) -> np.ndarray:
        """Half side lengths, shape (d,), metres (a copy)."""
        return self._half.copy()

    def _extents(self):
        return self._half

    def _contains(self, pts):
        return np.all(np.abs(pts - self._center) <= self._half, axis=1)

    def move(self, center) -> Box:
        """Return the same box centred elsewhere.

        Parameters
        ----------
        center : array_like, shape (d,)
            The new centre in metres.

        Returns
        -------
        Box
            Same half extents, new centre.
        """
        return Box(_center_vector(center, self.d), self._half)

    def resize(self, half_extents) -> Box:
        """Return the box with new half extents.

        Parameters
        ----------
        half_extents : float or array_like, shape (d,)
            Half side lengths in metres, each > 0.

        Returns
        -------
        Box
            Same centre, new size.
        """
        return Box(self._center, half_extents)

    def scaled(self, factor) -> Box:
        """Return the box scaled about its centre.

        Parameters
        ----------
        factor : float
            Scale factor of the half extents, > 0.

        Returns
        -------
        Box
            Same centre, half extents times ``factor``.
        """
        return Box(self._center, self._half * V.positive(factor, "factor"))

    def bounds(self):
        """Axis-aligned bounding box: the box itself.

        Returns
        -------
        lo, hi : ndarray, shape (d,)
            Low and high corners in metres.
        """
        return self._center - self._half, self._center + self._half

    @property
    def volume(self) -> float:
        """Area (d = 2, m²) or volume (d = 3, m³), float."""
        return float(np.prod(2.0 * self._half))

    def __repr__(self):
        return f"Box(center={self._center.tolist()}, half_extents={self._half.tolist()})"


@_register(2)
class Sphere(Shape):
    """A ball (a disc in 2-D).

    Parameters
    ----------
    center : array_like, shape (d,)
        Centre in metres, d = 2 or 3.
    radius : float
        Radius in metres, > 0.
    """

    __slots__ = ("_radius",)

    def __init__(self, center, radius):
        self._center = _center_vector(center)
        self._radius = V.positive(radius, "radius")

    @classmethod
    def _from_parts(cls, center, ext):
        return cls(center, ext[0])

    @property
    def radius(self) -> float:
        """Radius in metres."""
        return self._radius

    def _extents(self):
        return np.array([self._radius])

    def _contains(self, pts):
        diff = pts - self._center
        return np.einsum("ij,ij->i", diff, diff) <= self._radius * self._radius

    def move(self, center) -> Sphere:
        """Return the same sphere centred elsewhere.

        Parameters
        ----------
        center : array_like, shape (d,)
            The new centre in metres.

        Returns
        -------
        Sphere
            Same radius, new centre.
        """
        return Sphere(_center_vector(center, self.d), self._radius)

    def resize(self, radius) -> Sphere:
        """Return the sphere with a new radius.

        Parameters
        ----------
        radius : float
            Radius in metres, > 0.

        Returns
        -------
        Sphere
            Same centre, new radius.
        """
        return Sphere(self._center, radius)

    def scaled(self, factor) -> Sphere:
        """Return the sphere scaled about its centre.

        Parameters
        ----------
        factor : float
            Scale factor of the radius, > 0.

        Returns
        -------
        Sphere
            Same centre, radius times ``factor``.
        """
        return Sphere(self._center, self._radius * V.positive(factor, "factor"))

    def bounds(self):
        """Axis-aligned bounding box of the ball.

        Returns
        -------
        lo, hi : ndarray, shape (d,)
            ``center - radius`` and ``center + radius`` in metres.
        """
        return self._center - self._radius, self._center + self._radius

    @property
    def volume(self) -> float:
        """Area (d = 2, m²) or volume (d = 3, m³), float."""
        r = self._radius
        return float(np.pi * r * r if self.d == 2 else 4.0 / 3.0 * np.pi * r ** 3)

    def __repr__(self):
        return f"Sphere(center={self._center.tolist()}, radius={self._radius!r})"


def _positive_vector(x, name, d) -> np.ndarray:
    if isinstance(x, numbers.Real) and not isinstance(x, bool):
        x = np.full(d, float(x))
    arr = V.as_vector(x, name, d)
    if not np.all(arr > 0):
        bad = int(np.flatnonzero(~(arr > 0))[0])
        raise ValueError(f"{name} must be > 0 in every component, got {arr[bad]!r} at {bad}")
    arr.setflags(write=False)
    return arr


def _check_params(params, name="params"):
    """Accept a SLODParams (any dataclass instance with the SLOD limit fields)."""
    if not dataclasses.is_dataclass(params) or isinstance(params, type):
        raise TypeError(f"{name} must be a SLODParams, got {type(params).__name__}")
    for field in ("max_cluster_size", "max_breadth"):
        if not hasattr(params, field):
            raise TypeError(f"{name} must be a SLODParams (it has no {field}), "
                            f"got {type(params).__name__}")
    return params


def full_detail(params):
    """Return ``params`` with ``max_cluster_size = 1``: a full-detail region's settings.

    Use it for regions where every particle must be simulated on its own:
    collisions on uneven surfaces, emitters (new particles must spread before
    they are clustered).

    Parameters
    ----------
    params : SLODParams
        Any settings.

    Returns
    -------
    SLODParams
        A copy with ``max_cluster_size=1`` and every other field unchanged.

    Raises
    ------
    TypeError
        If ``params`` is not a SLODParams.
    """
    return dataclasses.replace(_check_params(params), max_cluster_size=1)


class Region:
    """A region of interest: a shape with its own SLOD parameters.

    Regions are immutable; a :class:`RegionSet` replaces them when changed.

    Parameters
    ----------
    shape : Shape
        Where the region is (:class:`Box`, :class:`Sphere`).
    params : SLODParams
        Limits for the clusters whose centre of mass lies in the region. Use
        ``max_cluster_size=1`` (:func:`full_detail`) for a full-detail region.
    name : str
        Unique within its :class:`RegionSet`; not ``"background"``.
    priority : int, default 0
        Higher wins where regions overlap (see the module docs for ties).

    Raises
    ------
    TypeError
        If ``shape`` is not a :class:`Shape`, ``params`` not a SLODParams or
        ``name`` not a str.
    ValueError
        If ``name`` is empty or ``"background"``.
    """

    __slots__ = ("_shape", "_params", "_name", "_priority")

    def __init__(self, shape, params, name, priority=0):
        if not isinstance(shape, Shape):
            raise TypeError(f"shape must be a Box or Sphere, got {type(shape).__name__}")
        if not isinstance(name, str):
            raise TypeError(f"name must be a str, got {type(name).__name__}")
        if not name.strip():
            raise ValueError("name must be a non-empty string")
        if name == BACKGROUND:
            raise ValueError(f"name {BACKGROUND!r} is reserved for the background region")
        self._shape = shape
        self._params = _check_params(params)
        self._name = name
        self._priority = V.integer(priority, "priority")

    @property
    def shape(self) -> Shape:
        """Where the region is: a :class:`Box` or :class:`Sphere` (metres)."""
        return self._shape

    @property
    def params(self):
        """The region's limits, a SLODParams (for clusters whose centre of mass is inside)."""
        return self._params

    @property
    def name(self) -> str:
        """The region's name (str), unique within its :class:`RegionSet`."""
        return self._name

    @property
    def priority(self) -> int:
        """Overlap priority (int): where regions overlap, the higher wins."""
        return self._priority

    def replace(self, **changes) -> Region:
        """Return a copy with some fields changed.

        Parameters
        ----------
        **changes
            New values for any of ``shape``, ``params``, ``name``,
            ``priority``.

        Returns
        -------
        Region
            The copy (validated as a new Region).

        Raises
        ------
        TypeError
            If a field name is not one of the four.
        """
        kw = {"shape": self._shape, "params": self._params, "name": self._name,
              "priority": self._priority}
        unknown = set(changes) - set(kw)
        if unknown:
            raise TypeError(f"Region.replace got unknown fields {sorted(unknown)}")
        kw.update(changes)
        return Region(**kw)

    def __eq__(self, other):
        return (isinstance(other, Region) and self._shape == other._shape
                and self._params == other._params and self._name == other._name
                and self._priority == other._priority)

    __hash__ = None

    def __repr__(self):
        return (f"Region({self._shape!r}, {self._params!r}, name={self._name!r}, "
                f"priority={self._priority})")


def _table_columns(all_params) -> dict[str, type]:
    """Numeric fields (None allowed, e.g. an unset ``cell_size``) and their column dtype."""
    cols: dict[str, type] = {}
    for f in dataclasses.fields(all_params[0]):
        values = [getattr(p, f.name, None) for p in all_params]
        if not all(v is None or (isinstance(v, numbers.Real | np.number)
                                 and not isinstance(v, bool)) for v in values):
            continue
        if all(v is None for v in values):
            continue
        ints = all(isinstance(v, numbers.Integral | np.integer) for v in values)
        cols[f.name] = np.int64 if ints else np.float64
    return cols


class RegionSet:
    """The master node: ordered regions of interest over a background.

    Parameters
    ----------
    background : SLODParams
        Parameters of region 0, the part of space inside no region.
    regions : iterable of Region
        Initial regions, added in order (ids 1, 2, ...).

    Attributes
    ----------
    version : int
        Increases on every change of regions or parameters.

    Notes
    -----
    Where regions overlap, the higher ``priority`` wins; on a tie the finer
    region (smaller ``max_cluster_size``, then smaller ``max_breadth``); then
    the region added first. All regions share one dimension ``d``.
    """

    def __init__(self, background, regions=()):
        self._background = _check_params(background, "background")
        self._regions: dict[str, Region] = {}
        self._ids: dict[str, int] = {}
        self._next_id = 1
        self.version = 0
        self._order_cache = None
        for r in regions:
            self.add(r)

    # -- reading ----------------------------------------------------------------
    @property
    def background(self):
        """SLODParams of the background region (id 0)."""
        return self._background

    @property
    def d(self) -> int | None:
        """Dimension shared by the regions (None while there are none)."""
        for r in self._regions.values():
            return r.shape.d
        return None

    @property
    def names(self) -> list[str]:
        """Region names in the order they were added."""
        return list(self._regions)

    @property
    def n_ids(self) -> int:
        """Length of the id space: every id ever given is < n_ids."""
        return self._next_id

    def __len__(self):
        return len(self._regions)

    def __iter__(self):
        return iter(list(self._regions.values()))

    def __contains__(self, name):
        return name in self._regions

    def __getitem__(self, name) -> Region:
        return self._regions[self._known(name)]

    def region_id(self, name) -> int:
        """Stable id of a region.

        Parameters
        ----------
        name : str
            A region of the set, or ``"background"``.

        Returns
        -------
        int
            Its id (0 for the background).

        Raises
        ------
        KeyError
            If no region has that name.
        """
        if name == BACKGROUND:
            return 0
        return self._ids[self._known(name)]

    def name_of(self, region_id) -> str | None:
        """Name of the live region with this id.

        Parameters
        ----------
        region_id : int
            A region id.

        Returns
        -------
        str or None
            Its name, ``"background"`` for 0, None if it was removed or never
            given.
        """
        if region_id == 0:
            return BACKGROUND
        for name, i in self._ids.items():
            if i == region_id:
                return name
        return None

    def params_of(self, name):
        """Limits of a region.

        Parameters
        ----------
        name : str
            A region of the set, or ``"background"``.

        Returns
        -------
        SLODParams
            The region's limits.
        """
        if name == BACKGROUND:
            return self._background
        return self[name].params

    # -- changing ---------------------------------------------------------------
    def add(self, region: Region) -> int:
        """Add a region.

        Parameters
        ----------
        region : Region
            The region, with a name not yet in the set and the set's
            dimension.

        Returns
        -------
        int
            Its new id (never given before).

        Raises
        ------
        TypeError
            If ``region`` is not a :class:`Region`.
        ValueError
            If the name is taken or the dimension differs from the set's.
        """
        if not isinstance(region, Region):
            raise TypeError(f"region must be a Region, got {type(region).__name__}")
        if region.name in self._regions:
            raise ValueError(f"region name {region.name!r} is already in this RegionSet")
        d = self.d
        if d is not None and region.shape.d != d:
            raise ValueError(f"region {region.name!r} has d = {region.shape.d}, "
                             f"but the set's regions have d = {d}")
        rid = self._next_id
        self._next_id += 1
        self._regions[region.name] = region
        self._ids[region.name] = rid
        self._changed()
        return rid

    def remove(self, name) -> Region:
        """Delete a region; its id is never given again.

        Parameters
        ----------
        name : str
            A region of the set.

        Returns
        -------
        Region
            The region removed.
        """
        self._known(name)
        del self._ids[name]
        region = self._regions.pop(name)
        self._changed()
        return region

    def move(self, name, center) -> None:
        """Move a region, keeping its id, size and limits.

        Parameters
        ----------
        name : str
            A region of the set.
        center : array_like, shape (d,)
            Its new centre in metres.
        """
        self._swap(name, shape=self[name].shape.move(center))

    def resize(self, name, *args, **kwargs) -> None:
        """Resize a region, keeping its id, centre and limits.

        Parameters
        ----------
        name : str
            A region of the set.
        *args, **kwargs
            As the shape's ``resize``: ``half_extents`` for a :class:`Box`
            (metres, float or shape (d,)), ``radius`` for a :class:`Sphere`
            (metres).
        """
        self._swap(name, shape=self[name].shape.resize(*args, **kwargs))

    def reshape(self, name, shape) -> None:
        """Give a region a new shape, keeping its id and limits.

        Parameters
        ----------
        name : str
            A region of the set.
        shape : Shape
            The new shape, of the region's dimension.

        Raises
        ------
        TypeError
            If ``shape`` is not a :class:`Shape`.
        ValueError
            If its dimension differs.
        """
        if not isinstance(shape, Shape):
            raise TypeError(f"shape must be a Box or Sphere, got {type(shape).__name__}")
        if shape.d != self[name].shape.d:
            raise ValueError(f"shape has d = {shape.d}, region {name!r} has d = "
                             f"{self[name].shape.d}")
        self._swap(name, shape=shape)

    def set_params(self, name, params) -> None:
        """Give a region (or the background) new limits.

        Parameters
        ----------
        name : str
            A region of the set, or ``"background"``.
        params : SLODParams
            The new limits.
        """
        if name == BACKGROUND:
            self._background = _check_params(params)
            self._changed()
        else:
            self._swap(name, params=_check_params(params))

    def set_priority(self, name, priority) -> None:
        """Change the overlap priority of a region.

        Parameters
        ----------
        name : str
            A region of the set.
        priority : int
            The new priority (higher wins where regions overlap).
        """
        self._swap(name, priority=priority)

    def copy(self) -> RegionSet:
        """An independent copy with the same regions, ids and version.

        Returns
        -------
        RegionSet
            Changes to the copy do not reach this set (regions are immutable,
            so they are shared).
        """
        out = RegionSet(self._background)
        out._regions = dict(self._regions)
        out._ids = dict(self._ids)
        out._next_id = self._next_id
        out.version = self.version
        return out

    def _swap(self, name, **changes):
        self._regions[name] = self[name].replace(**changes)
        self._changed()

    def _changed(self):
        self.version += 1
        self._order_cache = None

    def _known(self, name) -> str:
        if not isinstance(name, str):
            raise TypeError(f"region name must be a str, got {type(name).__name__}")
        if name not in self._regions:
            raise KeyError(f"no region named {name!r} (have {self.names})")
        return name

    # -- queries ----------------------------------------------------------------
    def precedence(self) -> list[str]:
        """The order in which regions win overlaps.

        Returns
        -------
        list of str
            Region names from the one that wins overlaps to the one that
            loses (priority, then finer limits, then the one added first).
        """
        if self._order_cache is None:
            def key(name):
                r = self._regions[name]
                return (-r.priority, r.params.max_cluster_size, r.params.max_breadth,
                        self._ids[name])
            self._order_cache = sorted(self._regions, key=key)
        return list(self._order_cache)

    def assign(self, points) -> np.ndarray:
        """Region id of each point under the overlap rule (0 = background).

        Parameters
        ----------
        points : array_like, shape (n, d)
            Positions in metres (e.g. cluster centres of mass).

        Returns
        -------
        ndarray of int64, shape (n,)
        """
        d = self.d
        pts = V.as_points(points, "points", d=d)
        out = np.zeros(pts.shape[0], dtype=np.int64)
        todo = np.arange(pts.shape[0])
        # winners first: each point takes the first region holding it
        for name in self.precedence():
            if todo.size == 0:
                break
            inside = self._regions[name].shape._contains(pts[todo])
            out[todo[inside]] = self._ids[name]
            todo = todo[~inside]
        return out

    def params_table(self) -> dict[str, np.ndarray]:
        """Per-region-id parameter arrays for the compiled core.

        Returns
        -------
        dict of str to ndarray, each shape (n_ids,)
            One array per numeric field of the parameters (integer fields such
            as ``max_cluster_size`` as int64, the others float64; an unset
            optional field such as ``cell_size=None`` is NaN), indexed by
            region id; plus
            ``"active"`` (bool): False for ids of removed regions, whose rows
            hold the background's parameters (a stale id is then harmless
            until the cluster is reassigned).
        """
        n = self._next_id
        rows = [self._background] * n  # removed ids keep the background's limits
        active = np.zeros(n, dtype=bool)
        active[0] = True
        for name, r in self._regions.items():
            rows[self._ids[name]] = r.params
            active[self._ids[name]] = True
        table = {}
        for f, dtype in _table_columns(rows).items():
            col = [getattr(p, f) for p in rows]
            table[f] = np.array([np.nan if v is None else v for v in col], dtype=dtype)
        table["active"] = active
        return table

    def params_by_id(self) -> list:
        """Limits per region id.

        Returns
        -------
        list of SLODParams
            Index = region id, length :attr:`n_ids`; removed ids get the
            background's limits.
        """
        rows = [self._background] * self._next_id
        for name, r in self._regions.items():
            rows[self._ids[name]] = r.params
        return rows

    def install(self, index) -> None:
        """Install every region id's limits in a ClusterIndex (``set_region_params``).

        Only the tables: moving clusters to the region that now holds their
        centre of mass is the SLOD layer's job (see docs/regions.md).

        Parameters
        ----------
        index : ClusterIndex
            The index to install the limits in.
        """
        for rid, params in enumerate(self.params_by_id()):
            index.set_region_params(rid, params)

    def log_rows(self, step=None) -> dict[str, np.ndarray]:
        """Rows describing every region now, for the log's ``/series``.

        Parameters
        ----------
        step : int, optional
            Step index written in column 0 (NaN if not given), so rows of a
            region that was removed and re-added can be placed in time.

        Returns
        -------
        dict of str to ndarray, shape (len(LOG_COLUMNS),)
            Key ``"region.<name>"`` (``"region.background"`` included, with
            kind 0 and no shape); columns as :data:`LOG_COLUMNS`.
        """
        s = np.nan if step is None else float(step)

        def row(rid, priority, shape_row, params):
            return np.concatenate(([s, rid, priority], shape_row,
                                   [params.max_cluster_size, params.max_breadth]))

        out = {f"region.{BACKGROUND}": row(0, 0, np.zeros(SHAPE_ROW_WIDTH), self._background)}
        for name, r in self._regions.items():
            out[f"region.{name}"] = row(self._ids[name], r.priority, r.shape.to_row(), r.params)
        return out

    def __repr__(self):
        inner = ", ".join(f"{n}#{self._ids[n]}" for n in self._regions)
        return f"RegionSet(background={self._background!r}, regions=[{inner}], v{self.version})"
