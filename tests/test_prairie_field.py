"""The prairie: levels, culling, frames, determinism, transitions and the medium level's error."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from slodpy import Camera, HeightField
from slodpy.prairie import experiments as E
from slodpy.prairie import scene
from slodpy.prairie.blade import BLADE_GRAIN
from slodpy.prairie.field import QUALITIES, Prairie, Quality
from slodpy.prairie.wind import Breeze, WindField


@pytest.fixture(scope="module")
def ground():
    return scene.terrain(24.0, seed=3)


@pytest.fixture(scope="module")
def table():
    from slodpy.prairie.posture import PostureTable

    return PostureTable.build(rows=41, duration=8.0)


def _camera(ground):
    return scene.walk(ground, 4.0).at(0.0)


@pytest.mark.parametrize("qname", ["low", "medium", "high"])
def test_frame_levels_counts_and_shapes(ground, table, qname):
    p = Prairie(ground, quality=qname, wind=Breeze((1, 0), 3.0), table=table)
    cam = _camera(ground)
    f = p.step(cam, 1 / 60)
    q = QUALITIES[qname]
    B = q.blades_per_patch
    assert f.n_near + f.n_medium + f.n_far == f.n_blades == f.n_patches * B
    assert f.near_polylines.shape == (f.n_near, q.segments + 1, 3)
    assert f.near_polylines.dtype == np.float32 and f.strip_controls.dtype == np.float32
    assert f.n_near > 0 and f.n_medium > 0 and f.n_far > 0
    # the levels follow the distances of the preset
    c, r = p.patch_center, p.patch_radius
    d = cam.distance(c)
    near = f.near_patches
    assert np.all(d[near] - r[near] < q.near)
    strips = np.unique(f.strip_patch)
    assert np.all(d[strips] - r[strips] < q.medium) and not np.isin(strips, near).any()
    assert np.all(d[f.far_patches] + r[f.far_patches] > q.medium - p.far_band)
    assert np.all((f.strip_grow >= 0) & (f.strip_grow <= 1))
    assert np.all((f.far_alpha >= 0) & (f.far_alpha <= 1))
    # polylines start at the roots of the near patches' blades
    roots = p.blades(near)["root"]
    np.testing.assert_allclose(f.near_polylines[:, 0], roots, atol=1e-5)
    stats = f.stats()
    assert set(stats) >= {"n_blades", "n_near", "n_medium", "n_far", "wall_time"}


def test_culling_is_conservative_against_sampled_points(ground, table):
    p = Prairie(ground, quality="low", table=table)
    cam = Camera.look_at((-8.0, -3.0, 2.5), (5.0, 4.0, 0.0), fov=40.0, far=60.0)
    f = p.step(cam, 1 / 60)
    shown = np.zeros(p.n_patches, dtype=bool)
    shown[f.near_patches] = True
    shown[f.strip_patch] = True
    shown[f.far_patches] = True
    # brute force: the blades' roots and tips at rest
    blades = p.blades(np.arange(p.n_patches))
    tips = blades["root"] + np.column_stack([0 * blades["height"], 0 * blades["height"],
                                             blades["height"]])
    seen = cam.points_in_view(blades["root"]) | cam.points_in_view(tips)
    seen_patch = np.zeros(p.n_patches, dtype=bool)
    seen_patch[blades["patch"][seen]] = True
    assert seen_patch.any() and not seen_patch.all()
    assert np.all(shown[seen_patch])                      # nothing visible is culled
    assert f.n_patches < p.n_patches                      # and something was culled


def test_blades_are_regenerated_identically_in_any_order(ground, table):
    p = Prairie(ground, quality="low", table=table, seed=7)
    both = p.blades([11, 5])
    a, b = p.blades([11]), p.blades([5])
    for k in both:
        np.testing.assert_array_equal(both[k], np.concatenate([a[k], b[k]]))
    other = Prairie(ground, quality="low", table=table, seed=8).blades([11])
    assert not np.array_equal(other["root"], a["root"])
    # attributes within their ranges and inside the patch
    x0, y0 = p.patch_origin[11]
    assert np.all((a["root"][:, 0] >= x0) & (a["root"][:, 0] < x0 + p.patch_size))
    assert np.all((a["height"] >= 0.3) & (a["height"] <= 0.6))
    np.testing.assert_allclose(a["root"][:, 2], ground.height(a["root"][:, :2]))


def test_frames_are_deterministic_and_thread_independent(ground, table):
    path = scene.walk(ground, 2.0)
    runs = []
    for workers in (1, 2):
        dense = Quality("dense", 2500, 3.0, 20.0, 4)
        p = Prairie(ground, quality=dense, wind=scene.make_wind("gust", ground.extent),
                    table=table, workers=workers)
        frames = [p.step(path.at(k / 30), 1 / 30) for k in range(4)]
        runs.append(frames)
    assert runs[0][-1].n_near >= 2 * BLADE_GRAIN       # above the threading grain
    for fa, fb in zip(*runs, strict=True):
        np.testing.assert_array_equal(fa.near_polylines, fb.near_polylines)
        np.testing.assert_array_equal(fa.strip_controls, fb.strip_controls)
        np.testing.assert_array_equal(fa.far_patches, fb.far_patches)


def _jumps(p, path, frames, fps):
    """Largest vertex jump between frames: of transitions (their own move) and of the wind."""
    ids = np.arange(p.n_patches)
    B = p.quality.blades_per_patch
    prev = vprev = None
    own, away, raw = 0.0, 0.0, 0.0
    kinds = set()
    for k in range(frames):
        cam = path.at(k / fps)
        p.step(cam, 1 / fps)
        vis = np.repeat(cam.sphere_in_view(p.patch_center, p.patch_radius), B)
        cur = p.blade_curves(ids)
        if prev is not None:
            both = vis & vprev
            jump = np.linalg.norm(cur["lines"] - prev["lines"], axis=2).max(axis=1)
            same = cur["level"] == prev["level"]
            moving = (((cur["level"] == 0) & (cur["alpha"] != prev["alpha"]))
                      | ((cur["level"] == 1) & (cur["grow"] != prev["grow"])))
            blend = (cur["level"] == 0) & (cur["alpha"] > 0)
            growing = (cur["level"] == 1) & (cur["grow"] < 1)
            trans = both & (~same | moving | blend | growing)
            steady = both & ~trans & (cur["level"] < 2)
            # the same frame drawn with the previous blends and growths: the wind's part
            frozen = p.blade_curves(ids, alpha=prev["alpha"], grow=prev["grow"])
            part = np.linalg.norm(cur["lines"] - frozen["lines"], axis=2).max(axis=1)
            part = np.where(same, part, jump)      # a change of level counts whole
            if trans.any():
                own = max(own, float(part[trans].max()))
                raw = max(raw, float(jump[trans].max()))
            if steady.any():
                away = max(away, float(jump[steady].max()))
            kinds.update(zip(prev["level"][trans & ~same].tolist(),
                             cur["level"][trans & ~same].tolist(), strict=True))
        prev, vprev = cur, vis
    return own, away, raw, kinds


SPARSE = Quality("sparse-low", 24, 3.0, 8.0, 3)


@pytest.mark.parametrize("wind", ["gust", "blast"])
def test_transitions_jump_no_more_than_the_wind(table, wind):
    """Target of issue 13: at a transition no vertex jumps more than the wind moves one away."""
    ground = scene.terrain(30.0, seed=1)
    gust = scene.make_wind(wind, ground.extent, start=0.0)
    p = Prairie(ground, quality=SPARSE, wind=gust, table=table)
    own, away, raw, kinds = _jumps(p, scene.walk(ground, 4.0, speed=1.5), 120, 30)
    assert {(2, 1), (1, 0)} <= kinds                  # far -> medium and medium -> near seen
    assert away > 0.0
    assert own <= away
    assert raw <= 1.5 * away                          # wind and transition together


def test_the_jump_test_sees_a_pop(table):
    """Without blends and growth bands, levels switch at once: the same measure catches it."""
    ground = scene.terrain(30.0, seed=1)
    gust = scene.make_wind("gust", ground.extent, start=0.0)
    p = Prairie(ground, quality=SPARSE, wind=gust, table=table, near_band=0.0, far_band=0.0,
                min_rate=1e9, calm_speed=1e9)
    own, away, _, _ = _jumps(p, scene.walk(ground, 2.0, speed=1.5), 40, 30)
    assert own > 3 * away


@pytest.mark.parametrize("wind", ["breeze", "gust", "whirlwind", "blast"])
def test_medium_tips_follow_the_near_blades(wind):
    """Target of issue 13: blade-tip RMS of the medium level against the near one <= 10 %."""
    r = E.tip_rms(wind, size=6.0, blades_per_patch=16, duration=3.0)
    assert r["rms_total"] <= 0.10
    assert r["rms"].max() > 0              # the wind did move the blades apart somewhere


def test_bad_input_gives_clear_errors(ground, table):
    with pytest.raises(ValueError, match="height"):
        Prairie(ground, height=(-0.1, 0.4), table=table)
    with pytest.raises(ValueError, match="blades_per_patch"):
        Quality("x", 0, 1.0, 5.0, 3)
    with pytest.raises(ValueError, match="patch_size"):
        Prairie(ground, patch_size=-1.0, table=table)
    with pytest.raises(ValueError, match="quality"):
        Prairie(ground, quality="ultra", table=table)
    with pytest.raises(ValueError, match="fov"):
        Camera.look_at((0, -5, 2), (0, 0, 0), fov=0.0)
    with pytest.raises(TypeError, match="terrain"):
        Prairie(np.zeros((4, 4)), table=table)
    with pytest.raises(ValueError, match="near"):
        Quality("x", 10, 5.0, 4.0, 3)

    class NaNWind(WindField):
        def _add_velocity(self, pos, t, out):
            out[:] = np.nan

    p = Prairie(ground, quality="low", wind=NaNWind(), table=table)
    with pytest.raises(ValueError, match="wind"):
        p.step(_camera(ground), 1 / 60)
    with pytest.raises(ValueError, match="dt"):
        Prairie(ground, quality="low", table=table).step(_camera(ground), 0.0)
    with pytest.raises(ValueError, match="patch_size"):
        Prairie(HeightField(np.zeros((3, 3)), (0, 1, 0, 1)), patch_size=2.0, table=table)


@settings(max_examples=25, deadline=None)
@given(st.floats(-11.0, 11.0), st.floats(-11.0, 11.0), st.floats(0.5, 6.0),
       st.floats(0.0, 2 * np.pi), st.floats(20.0, 100.0))
def test_any_camera_gives_a_consistent_frame(ground, table, x, y, height, heading, fov):
    """Levels are disjoint, counts add up, nothing shown is culled, geometry is finite."""
    p = Prairie(ground, quality=Quality("tiny", 12, 2.0, 6.0, 3), table=table,
                wind=Breeze((1, 1), 4.0))
    eye = np.array([x, y, float(ground.height([[x, y]])[0]) + height])
    cam = Camera(eye, (np.cos(heading), np.sin(heading), -0.3), fov=fov, far=50.0)
    for _ in range(3):
        f = p.step(cam, 1 / 30)
    near, strips, far = f.near_patches, np.unique(f.strip_patch), f.far_patches
    assert not np.intersect1d(near, strips).size and not np.intersect1d(near, far).size
    assert f.n_near + f.n_medium + f.n_far == f.n_blades == 12 * f.n_patches
    visible = np.flatnonzero(cam.sphere_in_view(p.patch_center, p.patch_radius))
    assert np.isin(np.concatenate([near, strips, far]), visible).all()
    for arr in (f.near_polylines, f.strip_controls, f.far_alpha, f.strip_grow):
        assert np.isfinite(arr).all()
    # blade tips stay above their roots
    if f.n_near:
        lines = f.near_polylines.astype(np.float64)
        assert np.all(lines[:, -1, 2] >= lines[:, 0, 2] - 1e-5)
