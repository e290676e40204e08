"""SLOD parameters: the limits that create clusters and the tests that let them combine."""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

from slodpy import _validate as V

__all__ = ["SLODParams", "MOTIONS"]

#: How members follow their cluster (:attr:`SLODParams.motion`).
MOTIONS = ("rigid", "drift", "affine")


@dataclass(frozen=True)
class SLODParams:
    """Limits of the clusters of one region (region 0 = all of space, for now).

    Main parameters create clusters; secondary ones decide when two clusters
    may combine.

    Parameters
    ----------
    max_cluster_size : int
        At most this many particles per cluster, >= 1. ``1`` is full detail
        (bit for bit the same run as without SLOD).
    max_breadth : float
        At most this breadth in metres, > 0. The *breadth* of a cluster is the
        largest extent of its members' axis-aligned bounding box,
        ``max_j (max_i x_ij - min_i x_ij)``.
    velocity_ratio : float in (0, 1], default 0.5
        Speeds ``s_a = |v_a|``, ``s_b = |v_b|`` of two clusters' centres of
        mass are compatible when ``min(s_a, s_b) >= velocity_ratio * max(s_a, s_b)``.
    relative_angle : float in [0, 180], default 30
        Velocities are compatible when the angle between them is at most this
        many degrees, ``v_a . v_b >= cos(relative_angle) s_a s_b``.
    mass_ratio : float > 1 or inf, default 4
        Ratio of the log-spaced mass bins at the top of the subdivision
        (bin ``floor(log(m) / log(mass_ratio))`` of a cluster's mass ``m``):
        only clusters in the same bin, whose masses are within this ratio,
        merge. ``inf`` switches the mass subdivision off.
    rest_speed : float >= 0, default 1e-3
        Clusters *near rest relative to each other*, ``|v_a - v_b| <= rest_speed``
        (m/s), are compatible whatever their speeds and directions, so that
        clusters at (or near) rest, whose direction is meaningless, can merge.
        Two clusters both exactly at rest are always compatible.
    cell_size : float > 0, optional
        Edge of the uniform grid cells in metres (``max_breadth`` by default).
    leaf_size : int >= 1, default 8
        A kd leaf holding more clusters than this is split at the median
        centre of mass, so a merge looks at no more than this many neighbours.
    com_refresh : int >= 1, default 256
        Recompute every cluster's centre of mass from its members (one pass
        over the particles) every this many steps; ``1`` = every step, as in
        the paper. In between the stored centres are exact up to rounding:
        every change of a cluster's members or of their state recomputes or
        updates it, and the scatter moves the members by exactly the change
        of their centre. The refresh bounds the rounding drift, which stays
        near ``1e-15`` of the coordinates over hundreds of steps without it
        (tested). At 1e6 particles the pass makes its step visibly slower
        than the others; at the former default of 16 those steps were one
        frame in sixteen, enough to set a frame-rate budget's 95th
        percentile.
    motion : {"rigid", "drift", "affine"}, default "affine"
        How members follow their cluster over a step ``dt``, with ``X, V``
        the cluster's centre of mass and velocity before the step, ``X', V'``
        after it, and member ``i`` at offset ``r = x_i - X`` with relative
        velocity ``u = v_i - V``:

        * ``"rigid"`` (the paper): ``x_i' = x_i + (X' - X)``,
          ``v_i' = v_i + (V' - V)``. The cluster moves as a block; its
          members' own velocities never move them. Cost: one add per
          coordinate.
        * ``"drift"``: ``x_i' = X' + r + u dt``, ``v_i' = V' + u``. Each member
          keeps moving with its own velocity relative to the cluster; the
          force acting on it is the cluster's. Cost: the rigid update plus
          the cluster's box recomputed from its moved members (measured 1.8x
          the rigid members' pass), and the splits of clusters that spread.
        * ``"affine"``: the forces are linearised about the centre of mass,
          so the member feels ``a(X) + J_x r + J_v u`` (``J_x``, ``J_v`` the
          Jacobians of the general forces at ``X``, from
          :meth:`slodpy.Engine.jacobian`: analytic where the force has them,
          central differences otherwise) and the folded linear drag ``-k u``
          exactly: with ``g = J_x r + J_v u``, ``e = exp(-k dt)``,
          ``f1 = (1 - e) / k``, ``f2 = (dt - f1) / k`` (``dt`` and ``dt^2/2`` at
          ``k = 0``): ``u' = e u + f1 g``, ``r' = r + f1 u + f2 g``. Cost: one
          Jacobian per cluster (not per member) and ``2 d^2`` multiply-adds per
          member (measured 4-5.5x the rigid members' pass); stable for any ``k dt``.

        In every mode the mass-weighted offsets and relative velocities of a
        cluster sum to zero before and after the step (the map is linear in
        ``(r, u)``), so the cluster's mass, centre of mass and momentum are
        those the engine computed; singletons are assigned the engine's state,
        so ``max_cluster_size=1`` is bit for bit the full-detail run. With
        regions, the background's (region 0's) motion applies to every
        cluster. The default is the most accurate mode on the built-in scenes
        (``docs/benchmarks.md``).
    merge_fraction : float in (0, 1], optional
        A merge may make a cluster at most ``merge_fraction * max_breadth``
        across (:attr:`merge_breadth`), and a split cuts a cluster into
        pieces no broader than that, while a cluster is split only once it is
        over ``max_breadth``: a hysteresis that gives clusters whose members
        spread (drift, affine) room before the next split. Default 1 (the
        paper's test): on the built-in scenes a hysteresis made more, smaller
        clusters and no smaller error.
    hold_steps : int >= 0, optional
        Two clusters merge only if the merged box stays within
        :attr:`merge_breadth` for ``hold_steps`` steps while the two parts drift
        apart at the difference of their velocities: per axis,
        ``extent + |v_a - v_b| * hold_steps * dt <= merge_breadth``. Fewer
        merges are undone by a split a few steps later. Default 0 (no hold):
        on the built-in scenes a hold cut the splits but made more clusters.
        With regions, the background's value applies.
    reorder_every : int >= 0, default 0
        Every this many steps, store each cluster's members together in
        memory (:meth:`slodpy.ParticleSet.permute`, which the index follows):
        merges, splits and the members' pass then stream through memory
        instead of missing the cache on every member. Deaths (swap-remove) and
        emissions scramble the order as a run goes; this restores it, at one
        O(n) gather of the particle arrays. Rows move (ids do not): match
        particles by id. 0 (default): never. The background's value applies.

    Notes
    -----
    Two clusters ``a`` and ``b`` merge when they sit in the same kd leaf of
    the same cell (same region and mass bin) and all of these hold:
    ``n_a + n_b <= max_cluster_size``; the merged bounding box is at most
    ``max_breadth`` across; ``max(m_a, m_b) <= mass_ratio * min(m_a, m_b)``;
    and they are velocity compatible (``|v_a - v_b| <= rest_speed``, or both the
    speed-ratio and the angle test pass). Then
    ``|v_a - v_b| <= max(rest_speed, g * max(s_a, s_b))`` with
    ``g = sqrt(max(1 + r^2 - 2 r cos(theta), 2 - 2 cos(theta)))``
    (:meth:`velocity_bound`), and the merge shifts the lighter part's effective
    velocity by ``m_b / (m_a + m_b) |v_a - v_b| <= q / (1 + q) * velocity_bound``
    with ``q = mass_ratio`` (:meth:`shift_bound`).
    """

    max_cluster_size: int
    max_breadth: float
    velocity_ratio: float = 0.5
    relative_angle: float = 30.0
    mass_ratio: float = 4.0
    rest_speed: float = 1e-3
    cell_size: float | None = None
    leaf_size: int = 8
    com_refresh: int = 256
    motion: str = "affine"
    merge_fraction: float | None = None
    hold_steps: int | None = None
    reorder_every: int = 0

    def __post_init__(self):
        s = object.__setattr__
        s(self, "max_cluster_size", V.integer(self.max_cluster_size, "max_cluster_size",
                                              minimum=1))
        s(self, "max_breadth", V.positive(self.max_breadth, "max_breadth"))
        s(self, "velocity_ratio", V.in_range(self.velocity_ratio, "velocity_ratio", 0.0, 1.0,
                                             lo_open=True))
        s(self, "relative_angle", V.in_range(self.relative_angle, "relative_angle", 0.0, 180.0))
        q = self.mass_ratio
        if isinstance(q, bool) or not isinstance(q, numbers.Real):
            raise TypeError(f"mass_ratio must be a real number, got {type(q).__name__}")
        q = float(q)
        if math.isnan(q) or q <= 1.0:
            raise ValueError(f"mass_ratio must be > 1 (inf for no mass subdivision), got {q!r}")
        s(self, "mass_ratio", q)
        s(self, "rest_speed", V.positive(self.rest_speed, "rest_speed", allow_zero=True))
        if self.cell_size is not None:
            s(self, "cell_size", V.positive(self.cell_size, "cell_size"))
        s(self, "leaf_size", V.integer(self.leaf_size, "leaf_size", minimum=1))
        s(self, "com_refresh", V.integer(self.com_refresh, "com_refresh", minimum=1))
        if not isinstance(self.motion, str) or self.motion not in MOTIONS:
            raise ValueError(f"motion must be one of {MOTIONS}, got {self.motion!r}")
        s(self, "reorder_every", V.integer(self.reorder_every, "reorder_every", minimum=0))
        if self.hold_steps is not None:
            s(self, "hold_steps", V.integer(self.hold_steps, "hold_steps", minimum=0))
        if self.merge_fraction is not None:
            s(self, "merge_fraction", V.in_range(self.merge_fraction, "merge_fraction", 0.0,
                                                 1.0, lo_open=True))

    @property
    def hold(self) -> int:
        """The hold in steps in force (:attr:`hold_steps`, 0 by default)."""
        return 0 if self.hold_steps is None else self.hold_steps

    @property
    def merge_breadth(self) -> float:
        """Largest breadth (m) a merge may make: ``merge_fraction * max_breadth``."""
        f = 1.0 if self.merge_fraction is None else self.merge_fraction
        return f * self.max_breadth

    @property
    def grid_cell(self) -> float:
        """The grid cell edge in force, metres (``cell_size`` or ``max_breadth``)."""
        return self.max_breadth if self.cell_size is None else self.cell_size

    @property
    def speed_factor(self) -> float:
        """``g``: compatible velocities differ by at most ``g * max(s_a, s_b)``."""
        r = self.velocity_ratio
        c = math.cos(math.radians(self.relative_angle))
        return math.sqrt(max(1.0 + r * r - 2.0 * r * c, 2.0 - 2.0 * c, 0.0))

    def velocity_bound(self, s_max: float) -> float:
        """Largest ``|v_a - v_b|`` (m/s) of two compatible clusters, faster speed ``s_max``."""
        return max(self.rest_speed, self.speed_factor * float(s_max))

    def shift_bound(self, s_max: float) -> float:
        """Largest velocity shift (m/s) a merge may give either part.

        ``q / (1 + q) * velocity_bound(s_max)``, q = ``mass_ratio`` (1 when q is inf).
        """
        q = self.mass_ratio
        frac = 1.0 if math.isinf(q) else q / (1.0 + q)
        return frac * self.velocity_bound(s_max)

    def coarser_or_looser(self, other: SLODParams) -> bool:
        """True if some merge allowed by ``self`` was not allowed by ``other``."""
        return (self.max_cluster_size > other.max_cluster_size
                or self.max_breadth > other.max_breadth
                or self.merge_breadth > other.merge_breadth
                or self.velocity_ratio < other.velocity_ratio
                or self.relative_angle > other.relative_angle
                or self.rest_speed > other.rest_speed)
