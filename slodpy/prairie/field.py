"""The prairie: patches of grass on a terrain, three levels of detail, one frame per step.

The terrain (a :class:`slodpy.colliders.HeightField`) is covered by square
patches of ``patch_size`` m. Every blade has a root, height, width,
stiffness and orientation drawn from a counter-based hash of
``(seed, patch, blade)``: any patch's blades can be regenerated at any time,
identically, without storing the whole field.

Each :meth:`Prairie.step` takes the camera and:

1. culls the patches outside the view (conservative bounding spheres);
2. chooses a level per patch by its distance from the eye (the quality
   preset's ranges): **near** when any part is closer than ``near``,
   **medium** up to ``medium``, **far** beyond;
3. advances the posture index of every strip of the near and medium patches
   (:class:`~slodpy.prairie.posture.PostureTable`) under the wind at the
   strip's centre;
4. steps every blade of the near patches in the compiled kernel
   (:mod:`slodpy.prairie.blade`), each blended toward its strip's posture
   across the band ``[near - near_band, near]`` (``alpha`` from 0 to 1), so
   a blade leaves the near level already in its medium pose;
5. grows the strips out of the ground across ``[medium - far_band, medium]``
   (``grow`` from 1 to 0) while the far level fades in (``far_alpha`` = 1 - grow);
6. returns a :class:`Frame`: the geometry a renderer draws.

State is kept only for what is in view: a patch that enters the near level
starts its blades in its strips' posture (at rest relative to it), a strip
that enters the view starts at its steady posture under the local wind.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from slodpy import _validate as V
from slodpy.camera import Camera
from slodpy.colliders import HeightField
from slodpy.prairie.blade import BladeParams, polylines
from slodpy.prairie.blade import step as blade_step
from slodpy.prairie.posture import PostureTable
from slodpy.prairie.wind import Calm, WindField

__all__ = ["Quality", "QUALITIES", "Frame", "Prairie", "quality"]


@dataclass(frozen=True)
class Quality:
    """A quality preset (Perbet & Cani 2001, sec. 6): density, ranges, segments.

    Parameters
    ----------
    name : str
    blades_per_patch : int
        Blades in every patch (>= 1).
    near : float
        Distance (m, >= 0) where the medium level starts: closer is near.
    medium : float
        Distance (m, > near) where the far level starts.
    segments : int
        Segments of a near blade's polyline (>= 1).
    """

    name: str
    blades_per_patch: int
    near: float
    medium: float
    segments: int

    def __post_init__(self):
        object.__setattr__(self, "blades_per_patch",
                           V.integer(self.blades_per_patch, "blades_per_patch", minimum=1))
        object.__setattr__(self, "near", V.positive(self.near, "near", allow_zero=True))
        object.__setattr__(self, "medium", V.positive(self.medium, "medium"))
        object.__setattr__(self, "segments", V.integer(self.segments, "segments", minimum=1))
        if not self.medium > self.near:
            raise ValueError(f"medium ({self.medium}) must be > near ({self.near})")


#: The source's presets: blades per patch, medium range (m), segments per blade.
QUALITIES = {
    "low": Quality("low", 160, 3.0, 8.0, 3),
    "medium": Quality("medium", 320, 2.0, 12.0, 4),
    "high": Quality("high", 500, 3.0, 20.0, 8),
}


def quality(q) -> Quality:
    """A :class:`Quality` from a preset name (``"low"``, ``"medium"``, ``"high"``) or itself."""
    if isinstance(q, Quality):
        return q
    if q not in QUALITIES:
        raise ValueError(f"quality must be one of {tuple(QUALITIES)} or a Quality, got {q!r}")
    return QUALITIES[q]


@dataclass
class Frame:
    """One frame of the prairie: the geometry to draw, renderer-agnostic.

    Attributes
    ----------
    t : float
        Simulated time at the end of the frame, s.
    near_polylines : ndarray, float32, shape (n_near, segments + 1, 3)
        Every near blade as a polyline from root to tip, m (blades of the
        patches in ``near_patches``, patch by patch, ``blades_per_patch`` each).
    near_width : ndarray, float32, shape (n_near,)
        Blade widths at the root, m.
    near_patches : ndarray, int64, shape (k,)
        Ids of the near patches (row-major in the patch grid).
    strip_controls : ndarray, float32, shape (n_strips, 3, 3)
        Each medium strip's centre-line as quadratic Bezier control points
        (root, guide, tip), m: the posture already applied, scaled by the
        strip's growth. A strip spans ``strip_half_length`` m either side of
        its root along ``x``; its texture holds the blades it stands for.
    strip_posture : ndarray, float32, shape (n_strips, 2)
        Posture index of each strip (tip lean vector, in blade heights).
    strip_grow : ndarray, float32, shape (n_strips,)
        Growth in [0, 1] (0: vanished into the ground).
    strip_patch : ndarray, int64, shape (n_strips,)
    strip_half_length : float
    far_patches : ndarray, int64, shape (m,)
        Patches drawn by the far level (a static texture on the ground).
    far_alpha : ndarray, float32, shape (m,)
        Opacity of each far patch in [0, 1] (fading in behind the strips).
    n_blades, n_near, n_medium, n_far : int
        Blades in view, and in the patches at each level.
    n_patches : int
        Patches in view.
    wall_time : float
        Seconds of wall-clock time the frame took.
    extra : dict
        Diagnostics: ``wind_move``, the largest recent move (m) the wind gave
        a blade away from transitions, which paces the transitions.
    """

    t: float
    near_polylines: np.ndarray
    near_width: np.ndarray
    near_patches: np.ndarray
    strip_controls: np.ndarray
    strip_posture: np.ndarray
    strip_grow: np.ndarray
    strip_patch: np.ndarray
    strip_half_length: float
    far_patches: np.ndarray
    far_alpha: np.ndarray
    n_blades: int = 0
    n_near: int = 0
    n_medium: int = 0
    n_far: int = 0
    n_patches: int = 0
    wall_time: float = 0.0
    extra: dict = field(default_factory=dict)

    def stats(self) -> dict:
        """Per-step statistics: ``t``, ``n_blades``, ``n_near``, ``n_medium``, ``n_far``,
        ``n_patches``, ``n_strips``, ``wall_time``."""
        return {"t": float(self.t), "n_blades": int(self.n_blades), "n_near": int(self.n_near),
                "n_medium": int(self.n_medium), "n_far": int(self.n_far),
                "n_patches": int(self.n_patches), "n_strips": int(self.strip_grow.shape[0]),
                "wall_time": float(self.wall_time)}


# -- a counter-based generator: blade attributes by (seed, patch, blade), in any order --------
_M1 = np.uint64(0x9E3779B97F4A7C15)
_M2 = np.uint64(0xBF58476D1CE4E5B9)
_M3 = np.uint64(0x94D049BB133111EB)


def _hash_uniform(seed, patches, blades, stream):
    """Uniform [0, 1) numbers (len(patches), len(blades)) from a splitmix64 of the counters."""
    p = np.asarray(patches, dtype=np.uint64)[:, None]
    b = np.asarray(blades, dtype=np.uint64)[None, :]
    key = np.full((1, 1), (seed * 4 + stream) & 0xFFFFFFFFFFFFFFFF, dtype=np.uint64)
    z = (key * _M2) ^ (p * _M3) ^ (b * _M1 + np.uint64(stream + 1))
    z = z + _M1
    z = (z ^ (z >> np.uint64(30))) * _M2
    z = (z ^ (z >> np.uint64(27))) * _M3
    z = z ^ (z >> np.uint64(31))
    return (z >> np.uint64(11)).astype(np.float64) * (1.0 / 9007199254740992.0)


def _smoothstep(x):
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def _carry(old_ids, new_ids):
    """Rows of ``old_ids`` (sorted) that hold each of ``new_ids`` (sorted), and which are new."""
    if old_ids.size == 0:
        return np.zeros(new_ids.size, dtype=np.intp), np.ones(new_ids.size, dtype=bool)
    pos = np.searchsorted(old_ids, new_ids)
    pos_c = np.minimum(pos, old_ids.size - 1)
    fresh = old_ids[pos_c] != new_ids
    return pos_c, fresh


class Prairie:
    """A field of grass on a terrain, animated with three levels of detail.

    Parameters
    ----------
    terrain : HeightField
        The ground (3-D height field); patches cover its extent.
    quality : {"low", "medium", "high"} or Quality, default "high"
    wind : WindField, optional
        The wind (calm by default).
    patch_size : float, default 1.0
        Side of a square patch, m (> 0).
    strips_per_patch : int, default 4
        Medium-level strips per patch, parallel to ``x`` (>= 1).
    height : (float, float), default (0.3, 0.6)
        Range of blade heights, m (0 < lo <= hi).
    width : (float, float), default (0.005, 0.01)
        Range of blade widths at the root, m (0 < lo <= hi).
    stiffness : float, default 60.0
        Mean blade stiffness, 1/s^2 (> 0); blades spread by ``stiffness_spread``.
    stiffness_spread : float, default 0.1
        Relative half-range of the stiffness, in [0, 1).
    near_band, far_band : float, optional
        Widths (m) of the near-to-medium blend and of the medium-to-far
        growth band; by default a quarter of ``near`` and of ``medium``.
    min_rate : float, default 0.25
        Pace of a transition in calm air, 1/s (> 0): a blend or growth
        changes by ``min_rate dt`` per frame when nothing moves; in wind, as
        fast as the wind moves the grass (see *Transitions*).
    memory : float, default 2.0
        Time (s, > 0) over which the pace forgets the largest move the wind made.
    calm_speed : float, default 0.02
        Tip speed (m/s, > 0) below which the air counts as calm.
    blade : BladeParams, optional
    table : PostureTable, optional
        Built from ``blade`` and ``stiffness`` when omitted.
    seed : int, default 0
    workers : int, optional
        Threads of the blade kernels (all by default); results do not depend on it.

    Notes
    -----
    *Transitions.* The blend ``alpha`` of a near blade and the growth of a
    strip follow their distance-given targets at a bounded pace: per frame a
    vertex in a transition moves (wind and transition together) by at most
    the largest move the wind gave a blade away from transitions in the last
    ``memory`` seconds (exponentially forgotten); in calm air it advances by
    ``min_rate dt`` per frame. A patch keeps its
    level until its transition is over and becomes near only once its strips
    have grown, so a transition is never cut short by a pop.
    """

    def __init__(self, terrain, *, quality="high", wind=None, patch_size=1.0, strips_per_patch=4,
                 height=(0.3, 0.6), width=(0.005, 0.01), stiffness=60.0, stiffness_spread=0.1,
                 near_band=None, far_band=None, min_rate=0.25, memory=2.0, calm_speed=0.02,
                 blade=None, table=None, seed=0, workers=None):
        if not isinstance(terrain, HeightField) or terrain.d != 3:
            raise TypeError("terrain must be a 3-D slodpy.HeightField")
        self.terrain = terrain
        self.quality = globals()["quality"](quality)
        self.wind = Calm() if wind is None else wind
        if not isinstance(self.wind, WindField):
            raise TypeError(f"wind must be a WindField, got {type(self.wind).__name__}")
        self.patch_size = V.positive(patch_size, "patch_size")
        self.strips_per_patch = V.integer(strips_per_patch, "strips_per_patch", minimum=1)
        self.height = self._range(height, "height")
        self.width = self._range(width, "width")
        self.stiffness = V.positive(stiffness, "stiffness")
        self.stiffness_spread = V.in_range(stiffness_spread, "stiffness_spread", 0.0, 1.0,
                                           hi_open=True)
        q = self.quality
        self.near_band = (0.25 * q.near if near_band is None
                          else V.positive(near_band, "near_band", allow_zero=True))
        self.far_band = (0.25 * q.medium if far_band is None
                         else V.positive(far_band, "far_band", allow_zero=True))
        self.min_rate = V.positive(min_rate, "min_rate")
        self.memory = V.positive(memory, "memory")
        self.calm_speed = V.positive(calm_speed, "calm_speed")
        if self.near_band > q.near:
            raise ValueError(f"near_band ({self.near_band}) must be <= near ({q.near})")
        if q.medium - self.far_band < q.near:
            raise ValueError(f"the far band [{q.medium - self.far_band}, {q.medium}] m must "
                             f"start beyond near ({q.near} m)")
        self.blade = BladeParams() if blade is None else blade
        if not isinstance(self.blade, BladeParams):
            raise TypeError("blade must be a BladeParams")
        self.table = (PostureTable.build(self.blade, self.stiffness) if table is None else table)
        if not isinstance(self.table, PostureTable):
            raise TypeError("table must be a PostureTable")
        self.seed = V.integer(seed, "seed", minimum=0)
        self._workers = workers
        V.threads(workers)
        self._build_patches()
        self.t = 0.0
        self.frame_count = 0
        self._near_ids = np.zeros(0, dtype=np.int64)
        self._strip_ids = np.zeros(0, dtype=np.int64)
        self._near = None
        self._q = np.zeros((0, self.strips_per_patch, 2))
        self._qdot = np.zeros((0, self.strips_per_patch, 2))
        self._gr = np.zeros((0, self.strips_per_patch))
        self._visible = np.zeros(0, dtype=np.int64)
        self._wind_ref = 0.0

    @staticmethod
    def _range(x, name):
        arr = V._as_float_array(x, name, copy=True)
        if arr.shape != (2,):
            raise ValueError(f"{name} must be a (lo, hi) pair, got shape {arr.shape}")
        V.check_finite(arr, name)
        if not (arr[0] > 0 and arr[1] >= arr[0]):
            raise ValueError(f"{name} must satisfy 0 < lo <= hi, got {arr.tolist()}")
        return float(arr[0]), float(arr[1])

    # -- patches ------------------------------------------------------------------
    def _build_patches(self):
        x0, x1, y0, y1 = self.terrain.extent
        a = self.patch_size
        self.nx = int((x1 - x0) // a)
        self.ny = int((y1 - y0) // a)
        if self.nx < 1 or self.ny < 1:
            raise ValueError(f"patch_size {a} m is larger than the terrain "
                             f"({x1 - x0} x {y1 - y0} m)")
        ix, iy = np.meshgrid(np.arange(self.nx), np.arange(self.ny))
        self.patch_origin = np.stack([x0 + a * ix.ravel(), y0 + a * iy.ravel()], axis=1)
        self.n_patches = self.patch_origin.shape[0]
        # ground relief within each patch, sampled on a 5 x 5 grid (plus a margin)
        g = np.linspace(0.0, a, 5)
        gx, gy = np.meshgrid(g, g)
        pts = (self.patch_origin[:, None, :] + np.stack([gx.ravel(), gy.ravel()], 1)[None])
        z = self.terrain.height(pts.reshape(-1, 2)).reshape(self.n_patches, -1)
        zlo, zhi = z.min(axis=1), z.max(axis=1) + self.height[1]
        self.patch_center = np.column_stack([self.patch_origin + 0.5 * a, 0.5 * (zlo + zhi)])
        self.patch_radius = np.sqrt(0.5 * a * a + 0.25 * (zhi - zlo) ** 2) + 0.05 * a
        self.patch_ground = z[:, 12]
        # strips: parallel to x, centred in their band of y
        s = self.strips_per_patch
        sy = (np.arange(s) + 0.5) * (a / s)
        sc = np.empty((self.n_patches, s, 3))
        sc[:, :, 0] = self.patch_origin[:, 0, None] + 0.5 * a
        sc[:, :, 1] = self.patch_origin[:, 1, None] + sy[None, :]
        sc[:, :, 2] = self.terrain.height(sc[:, :, :2].reshape(-1, 2)).reshape(self.n_patches, s)
        self.strip_center = sc

    def patch_corners(self, patch_ids) -> np.ndarray:
        """Ground corners of the given patches, (k, 4, 3) m, counter-clockwise from above."""
        ids = np.asarray(patch_ids, dtype=np.int64).ravel()
        a = self.patch_size
        o = self.patch_origin[ids]
        corners = np.empty((ids.size, 4, 3))
        for j, (dx, dy) in enumerate(((0, 0), (a, 0), (a, a), (0, a))):   # four corners
            corners[:, j, 0] = o[:, 0] + dx
            corners[:, j, 1] = o[:, 1] + dy
        if ids.size:
            corners[:, :, 2] = self.terrain.height(corners[:, :, :2].reshape(-1, 2)).reshape(-1, 4)
        return corners

    @property
    def n_blades_total(self) -> int:
        """Blades in the whole field."""
        return self.n_patches * self.quality.blades_per_patch

    def blades(self, patch_ids) -> dict:
        """The blades of the given patches, regenerated from the seed.

        Parameters
        ----------
        patch_ids : array_like of int, shape (k,)

        Returns
        -------
        dict of arrays, blades patch by patch (``k * blades_per_patch`` rows)
            ``root`` (n, 3) m, ``height`` (n,) m, ``width`` (n,) m, ``stiffness``
            (n,) 1/s^2, ``orientation`` (n,) rad, ``strip`` (n,) strip index in
            its patch, ``patch`` (n,).
        """
        ids = np.asarray(patch_ids, dtype=np.int64).ravel()
        if ids.size and (ids.min() < 0 or ids.max() >= self.n_patches):
            raise ValueError(f"patch ids must be in [0, {self.n_patches})")
        b = np.arange(self.quality.blades_per_patch)
        u = [_hash_uniform(self.seed, ids, b, k).ravel() for k in range(6)]
        a = self.patch_size
        org = np.repeat(self.patch_origin[ids], b.size, axis=0)
        root = np.empty((u[0].size, 3))
        root[:, 0] = org[:, 0] + a * u[0]
        root[:, 1] = org[:, 1] + a * u[1]
        root[:, 2] = self.terrain.height(root[:, :2]) if root.shape[0] else 0.0
        hl, hh = self.height
        wl, wh = self.width
        return {
            "root": root,
            "height": hl + (hh - hl) * u[2],
            "width": wl + (wh - wl) * u[3],
            "stiffness": self.stiffness * (1.0 + self.stiffness_spread * (2.0 * u[4] - 1.0)),
            "orientation": 2.0 * np.pi * u[5],
            "strip": np.minimum((u[1] * self.strips_per_patch).astype(np.int64),
                                self.strips_per_patch - 1),
            "patch": np.repeat(ids, b.size),
        }

    # -- the step -------------------------------------------------------------------
    def _wind_at(self, pos, t):
        w = self.wind.velocity(pos, t) if pos.shape[0] else np.zeros((0, 3))
        if not np.isfinite(w).all():
            raise ValueError(f"the wind {self.wind!r} is not finite at t = {t}")
        return w

    def _classify(self, camera):
        visible = np.flatnonzero(camera.sphere_in_view(self.patch_center, self.patch_radius))
        d = camera.distance(self.patch_center[visible])
        closest = np.maximum(d - self.patch_radius[visible], 0.0)
        q = self.quality
        return visible, d, closest < q.near, closest < q.medium

    def _strip_rows(self, patches):
        return np.searchsorted(self._strip_ids, patches)

    def _strip_q(self, patches, strips):
        """Posture index (n, 2) and rate of the strips ``(patch, strip)`` (patches with state)."""
        rows = self._strip_rows(patches)
        return self._q[rows, strips], self._qdot[rows, strips]

    def _table_targets(self, blades, q):
        guide, tip = self.table.pose(q)
        h = blades["height"][:, None]
        return blades["root"] + h * guide, blades["root"] + h * tip

    def _advance_strips(self, strip_ids, was_visible, t, dt):
        """Carry and advance the strips' posture; return each strip's tip move (blade heights)."""
        rows, fresh = _carry(self._strip_ids, strip_ids)
        s = self.strips_per_patch
        if self._q.shape[0]:
            q, qdot, grow = self._q[rows], self._qdot[rows], self._gr[rows]
        else:
            q = np.zeros((strip_ids.size, s, 2))
            qdot, grow = np.zeros_like(q), np.zeros((strip_ids.size, s))
        w = self._wind_at(self.strip_center[strip_ids].reshape(-1, 3), t)[:, :2]
        q = q.reshape(-1, 2)
        qdot = qdot.reshape(-1, 2)
        fresh_s = np.repeat(fresh, s)
        q[fresh_s] = self.table.equilibrium(w[fresh_s])
        qdot[fresh_s] = 0.0
        # a strip that comes out of the far level grows from the ground; one that
        # comes into view starts as it should be (nobody saw it before)
        grow = grow.reshape(-1)
        grow[fresh_s] = np.where(np.repeat(was_visible[fresh], s), 0.0, -1.0)
        before = self.table.pose(q)[1]
        self.table.respond(q, qdot, w, dt)
        moved = np.linalg.norm(self.table.pose(q)[1] - before, axis=1)
        moved[fresh_s] = 0.0
        self._strip_ids = strip_ids
        self._q = q.reshape(-1, s, 2)
        self._qdot = qdot.reshape(-1, s, 2)
        self._gr = grow.reshape(-1, s)
        return moved

    def _advance_near(self, near_ids, t, dt):
        """Carry and step the near blades; return them and each one's largest control move (m)."""
        old = self._near
        B = self.quality.blades_per_patch
        if old is not None and np.array_equal(near_ids, self._near_ids):
            # the same near patches as last frame (most frames): step the state in place
            blades, v1, v2, vel = old["blades"], old["v1"], old["v2"], old["vel"]
            before1, before2 = v1.copy(), v2.copy()
            wind = self._wind_at(blades["root"], t)
            blade_step(blades["root"], blades["height"], blades["stiffness"], v1, v2, vel, wind,
                       dt, self.blade, workers=self._workers)
            moved = np.maximum(np.linalg.norm(v2 - before2, axis=1),
                               np.linalg.norm(v1 - before1, axis=1))
            return blades, moved
        rows, fresh = _carry(self._near_ids, near_ids)
        n = near_ids.size * B
        keep = np.repeat(~fresh, B)
        new = ~keep
        # blades of the patches that stay near are carried, only the new ones generated
        made = self.blades(near_ids[fresh])
        blades = {k: np.empty((n,) + v.shape[1:], dtype=v.dtype) for k, v in made.items()}
        v1 = np.empty((n, 3))
        v2 = np.empty((n, 3))
        vel = np.empty((n, 3))
        alpha = np.ones(n)
        if old is not None and keep.any():
            src = (rows[~fresh][:, None] * B + np.arange(B)[None, :]).ravel()
            for k in blades:
                blades[k][keep] = old["blades"][k][src]
            v1[keep] = old["v1"][src]
            v2[keep] = old["v2"][src]
            vel[keep] = old["vel"][src]
            alpha[keep] = old["alpha"][src]
        for k in blades:
            blades[k][new] = made[k]
        if new.any():
            # start in the strip's posture, moving with it: the blade was drawn there already
            q, qdot = self._strip_q(blades["patch"][new], blades["strip"][new])
            sub = {k: v[new] for k, v in blades.items()}
            t1, t2 = self._table_targets(sub, q)
            v1[new] = t1
            v2[new] = t2
            vel[new] = 0.0
            vel[new, :2] = sub["height"][:, None] * qdot
        before1, before2 = v1.copy(), v2.copy()
        wind = self._wind_at(blades["root"], t)
        blade_step(blades["root"], blades["height"], blades["stiffness"], v1, v2, vel, wind, dt,
                   self.blade, workers=self._workers)
        moved = np.maximum(np.linalg.norm(v2 - before2, axis=1),
                           np.linalg.norm(v1 - before1, axis=1))
        moved[new] = 0.0
        self._near_ids = near_ids
        self._near = {"v1": v1, "v2": v2, "vel": vel, "alpha": alpha, "blades": blades}
        return blades, moved

    def _near_alpha(self, roots, camera):
        q = self.quality
        d = camera.distance(roots) if roots.shape[0] else np.zeros(0)
        if self.near_band == 0:
            return (d >= q.near).astype(np.float64)
        return _smoothstep((d - (q.near - self.near_band)) / self.near_band)

    def _grow(self, d):
        q = self.quality
        if self.far_band == 0:
            return (d < q.medium).astype(np.float64)
        return 1.0 - _smoothstep((d - (q.medium - self.far_band)) / self.far_band)

    def _pace(self, value, target, own, reach, wind_move, dt):
        """Move ``value`` toward ``target`` no faster than the wind moves the grass.

        ``reach`` (m) is how far a vertex moves for a unit change of the value
        and ``own`` (m) how far the wind already moved it this frame: the
        change is at most ``(wind_move - own) / reach``, so the vertex moves no
        more than ``wind_move`` (the largest recent move the wind gave a blade
        away from transitions). In calm air (``wind_move`` below ``calm_speed
        dt``) nothing moves to hide a transition and it advances by
        ``min_rate dt``.
        """
        gap = target - value
        if not gap.size:
            return value
        if wind_move < self.calm_speed * dt:
            allowed = self.min_rate * dt
        else:
            with np.errstate(divide="ignore", invalid="ignore"):
                allowed = np.where(reach > 0, np.maximum(wind_move - own, 0.0) / reach, np.inf)
        return value + np.clip(gap, -allowed, allowed)

    def step(self, camera, dt) -> Frame:
        """Advance the prairie by ``dt`` seconds as seen from ``camera``; return the frame.

        Parameters
        ----------
        camera : slodpy.Camera
        dt : float
            Frame time, s (> 0).
        """
        if not isinstance(camera, Camera):
            raise TypeError(f"camera must be a slodpy.Camera, got {type(camera).__name__}")
        dt = V.positive(dt, "dt")
        tic = time.perf_counter()
        t = self.t
        q = self.quality
        B = q.blades_per_patch
        s = self.strips_per_patch
        visible, d, is_near, has_strips = self._classify(camera)
        # patches still in a transition keep their level until it is over
        vis_old_near = np.intersect1d(self._near_ids, visible, assume_unique=True)
        if vis_old_near.size:
            a = self._near["alpha"].reshape(-1, B)[np.searchsorted(self._near_ids,
                                                                    vis_old_near)]
            vis_old_near = vis_old_near[(a < 1.0).any(axis=1)]
        # a patch becomes near once its strips have grown (its blades start in their pose)
        cand = np.setdiff1d(visible[is_near], self._near_ids, assume_unique=True)
        if cand.size:
            ok = np.isin(cand, self._strip_ids)
            grown = np.zeros(cand.size, dtype=bool)
            grown[ok] = (self._gr[self._strip_rows(cand[ok])] >= 1.0).all(axis=1)
            unseen = ~np.isin(cand, self._visible)
            cand = cand[grown | unseen]
        stay = np.intersect1d(visible[is_near], self._near_ids, assume_unique=True)
        near_ids = np.union1d(np.union1d(stay, cand), vis_old_near)
        vis_old_strip = np.intersect1d(self._strip_ids, visible, assume_unique=True)
        if vis_old_strip.size:
            g = self._gr[self._strip_rows(vis_old_strip)]
            vis_old_strip = vis_old_strip[(g > 0.0).any(axis=1)]
        strip_ids = np.union1d(np.union1d(visible[has_strips], vis_old_strip), near_ids)
        was_visible = np.isin(strip_ids, self._visible)
        move_s = self._advance_strips(strip_ids, was_visible, t, dt)
        fresh_near = ~np.isin(near_ids, np.intersect1d(self._near_ids, self._visible))
        blades, move_n = self._advance_near(near_ids, t, dt)
        nb = self._near
        hmax = self.height[1]
        # the largest move the wind gave a blade away from transitions this frame
        near_strip = np.repeat(np.isin(strip_ids, near_ids), s)
        steady_s = (self._gr.reshape(-1) >= 1.0) & ~near_strip
        steady_n = nb["alpha"] <= 0.0
        # (a strip's tallest blades, of height ~hmax, move by hmax times its tip's move)
        wind_move = max(float(move_n[steady_n].max()) if steady_n.any() else 0.0,
                        hmax * float(move_s[steady_s].max()) if steady_s.any() else 0.0)
        # the pace follows the largest recent move, forgotten over ``memory`` seconds
        self._wind_ref = max(wind_move, self._wind_ref * float(np.exp(-dt / self.memory)))
        wind_move = self._wind_ref
        # near blades, paced toward their strips' posture across the band
        qb, _ = self._strip_q(blades["patch"], blades["strip"])
        t1, t2 = self._table_targets(blades, qb)
        target = self._near_alpha(blades["root"], camera)
        # blades of a patch nobody saw last frame start at their blend: nothing to hide
        unseen_n = np.repeat(fresh_near & ~np.isin(near_ids, self._visible), B)
        nb["alpha"][unseen_n] = target[unseen_n]
        reach = np.maximum(np.linalg.norm(t2 - nb["v2"], axis=1),
                           np.linalg.norm(t1 - nb["v1"], axis=1))
        srow = self._strip_rows(blades["patch"]) * s + blades["strip"]
        own = np.maximum(move_n, blades["height"] * move_s[srow])
        nb["alpha"] = self._pace(nb["alpha"], target, own, reach, wind_move, dt)
        near_lines = polylines(blades["root"], nb["v1"], nb["v2"], q.segments,
                               t1=t1, t2=t2, alpha=nb["alpha"], workers=self._workers)
        # strips: growth paced toward the distance's; -1 marks a strip new in view
        centers = self.strip_center[strip_ids].reshape(-1, 3)
        gtarget = self._grow(camera.distance(centers)) if centers.shape[0] else np.zeros(0)
        gtarget[np.repeat(np.isin(strip_ids, near_ids), s)] = 1.0
        grow = self._gr.reshape(-1)
        unseen = grow < 0
        grow[unseen] = gtarget[unseen]
        reach = hmax * np.linalg.norm(self.table.pose(self._q.reshape(-1, 2))[1], axis=1)
        own = hmax * move_s
        seen = ~unseen
        grow[seen] = self._pace(grow[seen], gtarget[seen], own[seen], reach[seen], wind_move, dt)
        self._gr = grow.reshape(-1, s)
        # medium strips: the patches with strips that are not near
        med = ~np.isin(strip_ids, near_ids)
        med_ids = strip_ids[med]
        sel = np.repeat(med, s)
        sq = self._q.reshape(-1, 2)[sel]
        mgrow = grow[sel]
        mcent = centers[sel]
        guide, tip = self.table.pose(sq)
        hs = 0.5 * (self.height[0] + self.height[1]) * mgrow[:, None]
        controls = np.stack([mcent, mcent + hs * guide, mcent + hs * tip], axis=1)
        # far patches: visible, not near, not fully covered by grown strips
        mean_grow = np.zeros(visible.size)
        in_strip = np.isin(visible, med_ids)
        mean_grow[in_strip] = self._gr[self._strip_rows(visible[in_strip])].mean(axis=1)
        far_sel = ~np.isin(visible, near_ids) & (mean_grow < 1.0)
        far_ids = visible[far_sel]
        far_alpha = 1.0 - mean_grow[far_sel]
        n_near = near_ids.size * B
        n_medium = np.count_nonzero(in_strip & (mean_grow > 0)) * B
        self._visible = visible
        self.t = t + dt
        self.frame_count += 1
        frame = Frame(
            t=self.t,
            near_polylines=near_lines,
            near_width=blades["width"].astype(np.float32),
            near_patches=near_ids,
            strip_controls=controls.astype(np.float32),
            strip_posture=sq.astype(np.float32),
            strip_grow=mgrow.astype(np.float32),
            strip_patch=np.repeat(med_ids, s),
            strip_half_length=0.5 * self.patch_size,
            far_patches=far_ids,
            far_alpha=far_alpha.astype(np.float32),
            n_blades=int(visible.size * B),
            n_near=int(n_near),
            n_medium=int(n_medium),
            n_far=int(visible.size * B - n_near - n_medium),
            n_patches=int(visible.size),
            extra={"wind_move": wind_move},
        )
        frame.wall_time = time.perf_counter() - tic
        return frame

    # -- inspection ---------------------------------------------------------------------
    def blade_curves(self, patch_ids, *, alpha=None, grow=None) -> dict:
        """Every blade of ``patch_ids`` as it is drawn after the last step.

        Near blades are their blended curves, blades of patches with strips
        take their strip's posture scaled by its growth, any other blade
        (far, or out of view) lies flat at its root. For tests of transitions
        and of the medium level against the near one.

        Parameters
        ----------
        patch_ids : array_like of int, shape (k,)
        alpha, grow : array_like, shape (n,), optional
            Blends and growths to draw with instead of the current ones (as
            returned by an earlier call): the blades as they would be had the
            transitions not advanced, to tell a transition's own move from
            the wind's.

        Returns
        -------
        dict
            ``lines`` float64 (n, segments + 1, 3) m, ``alpha`` (n,), ``grow`` (n,),
            ``level`` (n,) int (0 near, 1 strip, 2 flat), ``height`` (n,) m.
        """
        ids = np.asarray(patch_ids, dtype=np.int64).ravel()
        blades = self.blades(ids)
        n = blades["root"].shape[0]
        B = self.quality.blades_per_patch
        level = np.full(n, 2, dtype=np.int64)
        v1 = blades["root"].copy()
        v2 = blades["root"].copy()
        out_alpha = np.ones(n)
        out_grow = np.zeros(n)
        has_s = np.repeat(np.isin(ids, self._strip_ids), B)
        if has_s.any():
            sub = {k: v[has_s] for k, v in blades.items()}
            sq, _ = self._strip_q(sub["patch"], sub["strip"])
            g = (self._gr[self._strip_rows(sub["patch"]), sub["strip"]] if grow is None
                 else np.asarray(grow, dtype=np.float64)[has_s])
            guide, tip = self.table.pose(sq)
            hg = (sub["height"] * g)[:, None]
            v1[has_s] = sub["root"] + hg * guide
            v2[has_s] = sub["root"] + hg * tip
            out_grow[has_s] = g
            level[has_s] = 1
        is_n = np.repeat(np.isin(ids, self._near_ids), B)
        if is_n.any():
            sub = {k: v[is_n] for k, v in blades.items()}
            rows = np.searchsorted(self._near_ids, sub["patch"])
            src = rows * B + np.tile(np.arange(B), rows.size // B)
            a = self._near["alpha"][src] if alpha is None else np.asarray(alpha)[is_n]
            sq, _ = self._strip_q(sub["patch"], sub["strip"])
            t1, t2 = self._table_targets(sub, sq)
            al = a[:, None]
            v1[is_n] = (1 - al) * self._near["v1"][src] + al * t1
            v2[is_n] = (1 - al) * self._near["v2"][src] + al * t2
            out_alpha[is_n] = a
            out_grow[is_n] = 1.0
            level[is_n] = 0
        m = self.quality.segments
        u = np.arange(m + 1) / m
        b0, b1, b2 = (1 - u) ** 2, 2 * u * (1 - u), u * u
        lines = (b0[None, :, None] * blades["root"][:, None] + b1[None, :, None] * v1[:, None]
                 + b2[None, :, None] * v2[:, None])
        return {"lines": lines, "alpha": out_alpha, "grow": out_grow, "level": level,
                "height": blades["height"]}

    def __repr__(self):
        return (f"Prairie({self.nx} x {self.ny} patches of {self.patch_size} m, "
                f"quality={self.quality.name!r}, {self.n_blades_total} blades, wind={self.wind!r})")
