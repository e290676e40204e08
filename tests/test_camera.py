"""Camera and CameraPath against brute-force geometry."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from slodpy.camera import Camera, CameraPath


def _cam():
    return Camera.look_at((1.0, -8.0, 3.0), (0.5, 0.0, 0.5), fov=50, aspect=1.5, near=0.5, far=40)


def test_frame_is_orthonormal():
    c = _cam()
    R = c.rotation
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    # (right, up, forward) is the image frame with depth: left-handed in a right-handed world
    np.testing.assert_allclose(np.cross(c.right, c.up), -c.forward, atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(-1.0)
    np.testing.assert_allclose(c.forward, [-0.5, 8.0, -2.5] / np.linalg.norm([-0.5, 8, -2.5]))
    assert c.up[2] > 0


def test_points_in_view_matches_projection():
    c = _cam()
    rng = np.random.default_rng(0)
    p = rng.uniform(-30, 30, size=(20_000, 3))
    ndc, z = c.project(p)
    with np.errstate(invalid="ignore"):
        ref = (z >= c.near) & (z <= c.far) & (np.abs(ndc[:, 0]) <= 1) & (np.abs(ndc[:, 1]) <= 1)
    assert np.array_equal(c.points_in_view(p), ref)
    assert ref.any() and (~ref).any()


def test_planes_agree_with_points_in_view():
    c = _cam()
    rng = np.random.default_rng(1)
    p = rng.uniform(-30, 30, size=(20_000, 3))
    pl = c.planes()
    np.testing.assert_allclose(np.linalg.norm(pl[:, :3], axis=1), 1.0)
    inside = np.all(p @ pl[:, :3].T + pl[:, 3] >= -1e-9, axis=1)
    exact = c.points_in_view(p)
    # the two agree except within rounding of a plane
    s = np.abs(p @ pl[:, :3].T + pl[:, 3]).min(axis=1)
    assert np.array_equal(inside[s > 1e-6], exact[s > 1e-6])


def _sphere_visible_brute(c, center, r, n=4000, seed=0):
    """Does a dense sample of the ball contain a point in view?"""
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1)[:, None]
    pts = center + d * r * rng.uniform(0, 1, size=(n, 1)) ** (1 / 3)
    pts = np.vstack([pts, center + d * r])
    return bool(c.points_in_view(pts).any())


def test_sphere_test_is_conservative():
    c = _cam()
    rng = np.random.default_rng(2)
    centers = rng.uniform(-40, 40, size=(400, 3))
    radii = rng.uniform(0.1, 6, size=400)
    got = c.sphere_in_view(centers, radii)
    for k in range(400):
        if _sphere_visible_brute(c, centers[k], radii[k], seed=k):
            assert got[k], k  # never cull a visible sphere
    # and it does cull: spheres wholly behind the camera are out
    behind = c.position - 10 * c.forward
    assert not c.sphere_in_view([behind], [1.0])[0]


def test_box_test_is_conservative_and_tight_for_far_boxes():
    c = _cam()
    rng = np.random.default_rng(3)
    lo = rng.uniform(-40, 40, size=(300, 3))
    hi = lo + rng.uniform(0.1, 5, size=(300, 3))
    got = c.box_in_view(lo, hi)
    for k in range(300):
        pts = rng.uniform(lo[k], hi[k], size=(3000, 3))
        corners = np.array(np.meshgrid(*zip(lo[k], hi[k], strict=True))).reshape(3, -1).T
        if c.points_in_view(np.vstack([pts, corners])).any():
            assert got[k]
    # a box containing the whole frustum's apex region is in view
    assert c.box_in_view([c.position - 1], [c.position + 1])[0]


def test_distance_and_depth():
    c = _cam()
    p = np.array([[0.0, 0.0, 0.0], [5.0, 1.0, -2.0]])
    np.testing.assert_allclose(c.distance(p), np.linalg.norm(p - c.position, axis=1))
    np.testing.assert_allclose(c.depth(p), (p - c.position) @ c.forward)
    np.testing.assert_allclose(c.to_camera(p)[:, 2], c.depth(p))


@settings(max_examples=60, deadline=None)
@given(st.floats(5, 170), st.floats(0.2, 5), st.floats(-3, 3), st.floats(-3, 3))
def test_image_corners_project_to_unit_square(fov, aspect, ax, ay):
    c = Camera((0, 0, 0), (1.0, ax, ay), fov=fov, aspect=aspect, near=0.1, far=100)
    # a point on the ray through the image corner (1, 1) at depth 10
    tx, ty = np.tan(np.radians(fov) / 2) * aspect, np.tan(np.radians(fov) / 2)
    p = c.position + 10 * (c.forward + tx * c.right + ty * c.up)
    ndc, z = c.project(p[None])
    np.testing.assert_allclose(ndc[0], [1.0, 1.0], rtol=1e-9)
    assert z[0] == pytest.approx(10.0)


@pytest.mark.parametrize("kw, match", [
    ({"fov": 0.0}, "fov"), ({"fov": 180.0}, "fov"), ({"fov": float("nan")}, "fov"),
    ({"near": 0.0}, "near"), ({"near": 5.0, "far": 1.0}, "far"), ({"aspect": -1.0}, "aspect"),
])
def test_bad_camera_settings(kw, match):
    with pytest.raises(ValueError, match=match):
        Camera((0, 0, 0), (1, 0, 0), **kw)


def test_bad_vectors():
    with pytest.raises(ValueError, match="direction"):
        Camera((0, 0, 0), (0, 0, 0))
    with pytest.raises(ValueError, match="parallel"):
        Camera((0, 0, 0), (0, 0, 1))
    with pytest.raises(ValueError, match="position"):
        Camera((0, 0, np.nan), (1, 0, 0))
    with pytest.raises(ValueError, match="target"):
        Camera.look_at((1, 1, 1), (1, 1, 1))
    with pytest.raises(ValueError, match="radii"):
        _cam().sphere_in_view([[0, 0, 0]], [-1.0])
    with pytest.raises(ValueError, match="lo"):
        _cam().box_in_view([[1, 1, 1]], [[0, 0, 0]])


def test_path_linear_passes_keyframes_and_interpolates():
    path = CameraPath([0, 2, 4], [[0, -10, 2], [10, -10, 2], [10, 0, 2]],
                      [[0, 0, 0], [10, 0, 0], [20, 0, 0]])
    np.testing.assert_allclose(path.at(2.0).position, [10, -10, 2])
    np.testing.assert_allclose(path.at(1.0).position, [5, -10, 2])
    np.testing.assert_allclose(path.at(-5).position, [0, -10, 2])   # holds before
    np.testing.assert_allclose(path.at(99).position, [10, 0, 2])    # and after


def test_path_smooth_is_continuous_through_keyframes():
    path = CameraPath.orbit((0, 0, 0), 10.0, 3.0, period=8.0)
    for t in np.linspace(0, 16, 33):
        cam = path.at(t)
        r = np.hypot(*cam.position[:2])
        assert r == pytest.approx(10.0, rel=2e-3)
        assert cam.position[2] == pytest.approx(3.0)
    a, b = path.at(2.0 - 1e-6).position, path.at(2.0 + 1e-6).position
    assert np.linalg.norm(a - b) < 1e-4
    np.testing.assert_allclose(path.at(1.0).position, path.at(9.0).position, atol=1e-9)


def test_path_bad_input():
    with pytest.raises(ValueError, match="increasing"):
        CameraPath([0, 0], [[0, 0, 0], [1, 0, 0]], [[0, 1, 0], [1, 1, 0]])
    with pytest.raises(ValueError, match="differ"):
        CameraPath([0], [[0, 0, 0]], [[0, 0, 0]])
    with pytest.raises(ValueError, match="fov"):
        CameraPath([0], [[0, 0, 0]], [[1, 0, 0]], fov=0)
    with pytest.raises(ValueError, match="interpolation"):
        CameraPath([0], [[0, 0, 0]], [[1, 0, 0]], interpolation="cubic")
