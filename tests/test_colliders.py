"""Colliders: nobody inside after a step; positions and responses against references."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from slodpy.colliders import Cone, HeightField, Plane, Sphere
from slodpy.forces import Gravity
from slodpy.integrate import Engine


def bodies(n, d, seed=0, lo=-1.5, hi=1.5):
    rng = np.random.default_rng(seed)
    return rng.uniform(lo, hi, (n, d)), rng.normal(size=(n, d))


def plane_response(vel, normal, restitution, friction):
    """Reference: the compiled Plane kernel applied to one body resting on a tangent plane."""
    out = np.empty_like(vel)
    for i in range(len(vel)):
        p = np.zeros((1, vel.shape[1]))
        p -= 1e-3 * normal[i]                              # just below the plane through 0
        v = vel[i:i + 1].copy()
        Plane(normal[i], 0.0, restitution, friction).collide(p, v)
        out[i] = v[0]
    return out


# -- sphere ----------------------------------------------------------------------

@pytest.mark.parametrize("d", [2, 3])
@pytest.mark.parametrize("container", [False, True])
def test_sphere_projects_radially_and_reflects(d, container):
    center = np.linspace(0.1, 0.3, d)
    ball = Sphere(center, 0.9, inside=container, restitution=0.6, friction=0.3)
    pos, vel = bodies(2000, d)
    before_pos, before_vel = pos.copy(), vel.copy()
    was_in = ball.inside(pos)
    hit = ball.collide(pos, vel)
    np.testing.assert_array_equal(hit, was_in)
    assert hit.any() and not hit.all()
    assert not ball.inside(pos).any()
    np.testing.assert_array_equal(pos[~hit], before_pos[~hit])
    np.testing.assert_array_equal(vel[~hit], before_vel[~hit])
    rel = pos[hit] - center
    np.testing.assert_allclose(np.linalg.norm(rel, axis=1), 0.9, rtol=1e-14)
    # moved along the ray from the centre
    old = before_pos[hit] - center
    cross = rel[:, 0] * old[:, 1] - rel[:, 1] * old[:, 0]
    np.testing.assert_allclose(cross, 0.0, atol=1e-12)
    normal = rel / 0.9 * (-1 if container else 1)
    np.testing.assert_allclose(vel[hit], plane_response(before_vel[hit], normal, 0.6, 0.3),
                               atol=1e-12)


def test_sphere_elastic_frictionless_keeps_speed():
    ball = Sphere([0.0, 0.0, 0.0], 1.0, restitution=1.0)
    pos, vel = bodies(3000, 3)
    speed = np.linalg.norm(vel, axis=1)
    hit = ball.collide(pos, vel)
    np.testing.assert_allclose(np.linalg.norm(vel, axis=1), speed, rtol=1e-12)
    # no hit body leaves moving inwards
    assert np.all(np.einsum("ij,ij->i", vel[hit], pos[hit]) >= -1e-12)


def test_sphere_body_at_the_centre_leaves_upwards():
    ball = Sphere([0.0, 0.0, 0.0], 2.0)
    pos, vel = np.zeros((1, 3)), np.zeros((1, 3))
    ball.collide(pos, vel)
    np.testing.assert_allclose(pos, [[0.0, 0.0, 2.0]])


# -- cone ------------------------------------------------------------------------

def segment_distance(p, a, b):
    """Distance from points p (n, 2) to the segment [a, b]."""
    ab = b - a
    t = np.clip((p - a) @ ab / (ab @ ab), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[:, None] * ab), axis=1)


@pytest.mark.parametrize("half_angle", [15.0, 40.0, 70.0])
def test_cone_2d_moves_to_the_nearest_boundary_point(half_angle):
    apex, height = np.array([0.2, 1.0]), 1.2
    cone = Cone(apex, half_angle=half_angle, height=height, restitution=0.0)
    pos, vel = bodies(4000, 2, seed=1, lo=-1.0, hi=1.2)
    before = pos.copy()
    hit = cone.collide(pos, vel)
    assert hit.sum() > 50
    assert not cone.inside(pos).any()
    # reference: distance to the triangle's three sides, computed independently
    w = height * np.tan(np.radians(half_angle))
    left, right = apex + [-w, -height], apex + [w, -height]
    ref = np.min([segment_distance(before[hit], apex, left),
                  segment_distance(before[hit], apex, right),
                  segment_distance(before[hit], left, right)], axis=0)
    np.testing.assert_allclose(np.linalg.norm(pos[hit] - before[hit], axis=1), ref, atol=1e-12)


def test_cone_3d_tilted_nearest_point_and_response():
    rng = np.random.default_rng(2)
    axis = np.array([0.3, -0.2, 1.0]) / np.linalg.norm([0.3, -0.2, 1.0])
    apex, height, half = np.array([0.1, 0.0, 1.0]), 1.5, 30.0
    cone = Cone(apex, axis=axis, half_angle=half, height=height, restitution=0.4, friction=0.2)
    pos = apex + rng.uniform(-1.5, 1.5, (5000, 3)) - axis
    vel = rng.normal(size=(5000, 3))
    before_pos, before_vel = pos.copy(), vel.copy()
    hit = cone.collide(pos, vel)
    assert hit.sum() > 100
    assert not cone.inside(pos).any()
    # the nearest point lies in the meridian plane: reduce to (axial, radial) and use 2-D
    rel = before_pos[hit] - apex
    along = rel @ axis
    rho = np.linalg.norm(rel - np.outer(along, axis), axis=1)
    w = height * np.tan(np.radians(half))
    q = np.stack([rho, along], axis=1)
    ref = np.min([segment_distance(q, np.zeros(2), np.array([w, -height])),
                  segment_distance(q, np.array([0.0, -height]), np.array([w, -height]))], axis=0)
    moved = np.linalg.norm(pos[hit] - before_pos[hit], axis=1)
    np.testing.assert_allclose(moved, ref, atol=1e-12)
    # velocity response about the outward normal = direction of the move
    normal = (pos[hit] - before_pos[hit]) / moved[:, None]
    np.testing.assert_allclose(vel[hit], plane_response(before_vel[hit], normal, 0.4, 0.2),
                               atol=1e-9)


# -- height field ----------------------------------------------------------------

def test_heightfield_bilinear_reference():
    rng = np.random.default_rng(3)
    heights = rng.uniform(-1, 1, (4, 6))
    hf = HeightField(heights, (0.0, 5.0, -1.0, 2.0))       # unit spacing: node (j, i) at (i, j - 1)
    jj, ii = np.meshgrid(np.arange(4), np.arange(6), indexing="ij")
    nodes = np.stack([ii.ravel(), jj.ravel() - 1.0], axis=1)
    np.testing.assert_allclose(hf.height(nodes), heights.ravel(), atol=1e-15)
    centres = nodes.reshape(4, 6, 2)[:-1, :-1].reshape(-1, 2) + 0.5
    quad = (heights[:-1, :-1] + heights[1:, :-1] + heights[:-1, 1:] + heights[1:, 1:]) / 4
    np.testing.assert_allclose(hf.height(centres), quad.ravel(), atol=1e-15)
    # beyond the extent the edge continues flat
    np.testing.assert_allclose(hf.height([[-3.0, -5.0], [9.0, 7.0], [2.0, 9.0]]),
                               [heights[0, 0], heights[-1, -1], heights[-1, 2]])
    np.testing.assert_array_equal(hf.gradient([[-3.0, -5.0]]), [[0.0, 0.0]])


def test_planar_heightfield_matches_a_plane():
    a, b, c = 0.3, -0.5, 0.2
    xs, ys = np.linspace(-2, 2, 5), np.linspace(-1, 3, 4)
    heights = a * xs[None, :] + b * ys[:, None] + c
    hf = HeightField(heights, (-2.0, 2.0, -1.0, 3.0), restitution=0.7, friction=0.4)
    rng = np.random.default_rng(4)
    pos = np.stack([rng.uniform(-1.9, 1.9, 3000), rng.uniform(-0.9, 2.9, 3000),
                    rng.uniform(-3.0, 3.0, 3000)], axis=1)
    vel = rng.normal(size=(3000, 3))
    np.testing.assert_allclose(hf.height(pos[:, :2]), a * pos[:, 0] + b * pos[:, 1] + c,
                               atol=1e-12)
    np.testing.assert_allclose(hf.gradient(pos[:, :2]), np.tile([a, b], (3000, 1)), atol=1e-12)
    normal = np.array([-a, -b, 1.0]) / np.linalg.norm([-a, -b, 1.0])
    plane_vel = vel.copy()
    hit_ref = Plane(normal, normal @ [0.0, 0.0, c], 0.7, 0.4).collide(pos.copy(), plane_vel)
    before = pos.copy()
    hit = hf.collide(pos, vel)
    np.testing.assert_array_equal(hit, hit_ref)
    np.testing.assert_allclose(vel, plane_vel, atol=1e-12)
    np.testing.assert_array_equal(pos[:, :2], before[:, :2])      # lifted vertically


@settings(max_examples=60, deadline=None)
@given(
    heights=st.integers(2, 6).flatmap(lambda ny: st.integers(2, 6).flatmap(
        lambda nx: arrays(np.float64, (ny, nx), elements=st.floats(-2.0, 2.0)))),
    seed=st.integers(0, 2**31),
    restitution=st.floats(0.0, 1.0),
    friction=st.floats(0.0, 2.0),
)
def test_property_nobody_inside_a_random_heightfield(heights, seed, restitution, friction):
    hf = HeightField(heights, (-1.0, 1.5, -2.0, 0.5), restitution, friction)
    rng = np.random.default_rng(seed)
    pos = rng.uniform(-3.0, 3.0, (500, 3))
    vel = rng.normal(size=(500, 3))
    before = pos.copy()
    hit = hf.collide(pos, vel)
    assert not hf.inside(pos).any()
    np.testing.assert_array_equal(pos[:, :2], before[:, :2])
    np.testing.assert_array_equal(pos[hit, 2], hf.height(pos[hit, :2]))
    np.testing.assert_array_equal(pos[~hit], before[~hit])
    assert np.isfinite(vel).all()


@settings(max_examples=40, deadline=None)
@given(profile=st.integers(2, 8).flatmap(lambda n: arrays(np.float64, (n,),
                                                          elements=st.floats(-1.0, 1.0))),
       seed=st.integers(0, 2**31))
def test_property_2d_profile_after_engine_steps(profile, seed):
    hf = HeightField(profile, (-1.0, 1.0), restitution=0.5, friction=0.3)
    engine = Engine([Gravity(9.81)], [hf], integrator="verlet", workers=1)
    rng = np.random.default_rng(seed)
    pos = np.stack([rng.uniform(-1.5, 1.5, 300), rng.uniform(-0.5, 2.0, 300)], axis=1)
    vel = rng.normal(size=(300, 2))
    for s in range(20):
        engine.step(pos, vel, np.ones(300), s * 0.02, 0.02)
        assert not hf.inside(pos).any()


def test_heightfield_2d_reference():
    hf = HeightField([0.0, 1.0, 0.0], (0.0, 2.0))
    np.testing.assert_allclose(hf.height([0.5, 1.0, 1.5, -1.0, 5.0]), [0.5, 1.0, 0.5, 0.0, 0.0])
    np.testing.assert_allclose(hf.gradient([0.5, 1.5, -1.0]), [[1.0], [-1.0], [0.0]])
    pos, vel = np.array([[0.5, 0.2]]), np.array([[0.0, -1.0]])
    HeightField([0.0, 1.0, 0.0], (0.0, 2.0), restitution=1.0).collide(pos, vel)
    np.testing.assert_allclose(pos, [[0.5, 0.5]])
    # falling straight down onto a 45 degree slope, elastic: leaves horizontally
    np.testing.assert_allclose(vel, [[-1.0, 0.0]], atol=1e-15)


def test_restitution_and_friction_limits():
    hf = HeightField(np.zeros((2, 2)), (0.0, 1.0, 0.0, 1.0), restitution=0.0, friction=10.0)
    pos = np.array([[0.5, 0.5, -0.1]])
    vel = np.array([[2.0, 0.0, -1.0]])
    hf.collide(pos, vel)
    np.testing.assert_array_equal(vel, 0.0)                # dead stop, sliding stopped
    slide = HeightField(np.zeros((2, 2)), (0.0, 1.0, 0.0, 1.0), restitution=0.5, friction=0.5)
    vel = np.array([[2.0, 0.0, -1.0]])
    slide.collide(np.array([[0.5, 0.5, -0.1]]), vel)
    # Coulomb: |dv_t| = mu (1 + e) |v_n| = 0.75
    np.testing.assert_allclose(vel, [[1.25, 0.0, 0.5]])


# -- in the engine ---------------------------------------------------------------

def test_engine_step_leaves_nobody_inside():
    cols = [Sphere([0.0, 0.0, 0.5], 0.5, restitution=0.8),
            Cone([1.5, 0.0, 1.0], half_angle=35.0, height=1.0, restitution=0.3)]
    engine = Engine([Gravity(9.81)], cols)
    rng = np.random.default_rng(5)
    pos = np.stack([rng.uniform(-1, 2.5, 2000), rng.uniform(-1, 1, 2000),
                    rng.uniform(0.2, 3.0, 2000)], axis=1)
    pos = pos[~cols[0].inside(pos) & ~cols[1].inside(pos)].copy()
    vel = np.zeros_like(pos)
    n_hit = 0
    for s in range(100):
        n_hit += engine.step(pos, vel, np.ones(len(pos)), s * 0.01, 0.01).sum()
        for c in cols:
            assert not c.inside(pos).any()
    assert n_hit > 100


# -- bad input -------------------------------------------------------------------

@pytest.mark.parametrize("make,name", [
    (lambda: Sphere([0.0, 0.0], 0.0), "radius"),
    (lambda: Sphere([0.0, np.nan], 1.0), "center"),
    (lambda: Sphere([0.0, 0.0], 1.0, restitution=1.5), "restitution"),
    (lambda: Sphere([0.0, 0.0], 1.0, friction=-0.1), "friction"),
    (lambda: Cone([0.0, 0.0, 1.0], half_angle=0.0), "half_angle"),
    (lambda: Cone([0.0, 0.0, 1.0], half_angle=90.0), "half_angle"),
    (lambda: Cone([0.0, 0.0, 1.0], height=-1.0), "height"),
    (lambda: Cone([0.0, 0.0, 1.0], axis=[0.0, 0.0, 0.0]), "axis"),
    (lambda: Cone([0.0, 0.0, 1.0], axis=[0.0, 1.0]), "axis"),
    (lambda: HeightField([[0.0, np.nan], [0.0, 0.0]], (0, 1, 0, 1)), "heights"),
    (lambda: HeightField([[0.0, 1.0]], (0, 1, 0, 1)), "heights"),
    (lambda: HeightField(np.zeros((2, 2, 2)), (0, 1, 0, 1)), "heights"),
    (lambda: HeightField(np.zeros((2, 2)), (0, 1)), "extent"),
    (lambda: HeightField(np.zeros((2, 2)), (0, 1, 1, 0)), "extent"),
    (lambda: HeightField(np.zeros(3), (0, np.inf)), "extent"),
])
def test_invalid_parameters(make, name):
    with pytest.raises((ValueError, TypeError), match=name):
        make()


@pytest.mark.parametrize("col", [Sphere([0.0, 0.0, 0.0], 1.0), Cone([0.0, 0.0, 1.0]),
                                 HeightField(np.zeros((2, 2)), (0, 1, 0, 1))],
                         ids=["sphere", "cone", "heightfield"])
def test_dimension_mismatch_and_nan(col):
    pos, vel = bodies(5, 2)
    with pytest.raises(ValueError):
        col.collide(pos, vel)
    bad = np.zeros((2, 3))
    bad[0, 0] = np.nan
    with pytest.raises(ValueError, match="pos"):
        col.inside(bad)


@pytest.mark.parametrize("d", [2, 3])
def test_compiled_heightfield_matches_numpy_reference(d):
    """The compiled collide/inside agree with the NumPy reference implementation."""
    rng = np.random.default_rng(11)
    if d == 3:
        hf = HeightField(rng.normal(scale=0.3, size=(9, 13)), (-2.0, 3.0, -1.0, 2.0),
                         restitution=0.4, friction=0.3)
    else:
        hf = HeightField(rng.normal(scale=0.3, size=17), (-2.0, 3.0), restitution=0.4,
                         friction=0.3)
    pos = rng.uniform(-3, 4, size=(5000, d))
    pos[:, -1] = rng.uniform(-1.0, 1.0, 5000)
    vel = rng.normal(size=(5000, d))
    np.testing.assert_array_equal(hf._heights_under(pos), hf._eval(pos[:, :-1]))
    p1, v1, p2, v2 = pos.copy(), vel.copy(), pos.copy(), vel.copy()
    h1 = hf.collide(p1, v1)
    h2 = hf.collide_reference(p2, v2)
    assert h1.any()
    np.testing.assert_array_equal(h1, h2)
    np.testing.assert_array_equal(p1, p2)
    np.testing.assert_allclose(v1, v2, rtol=1e-13, atol=1e-13)
    assert not hf.inside(p1).any()


def test_compiled_heightfield_is_thread_count_independent():
    rng = np.random.default_rng(5)
    hf = HeightField(rng.normal(scale=0.3, size=(33, 33)), (-4.0, 4.0, -4.0, 4.0),
                     restitution=0.3, friction=0.5)
    n = 200_000  # big enough for the kernel to use every thread
    pos = rng.uniform(-5, 5, size=(n, 3))
    pos[:, 2] = rng.uniform(-1, 1, n)
    vel = rng.normal(size=(n, 3))
    out = []
    for threads in (1, 2):
        hf._nthreads = threads
        p, v = pos.copy(), vel.copy()
        hit = hf.collide(p, v)
        out.append((hit, p, v))
    for a, b in zip(out[0], out[1], strict=True):
        np.testing.assert_array_equal(a, b)
    p, v = pos.copy(), vel.copy()
    hf.collide_reference(p, v)
    np.testing.assert_allclose(out[1][2], v, rtol=1e-13, atol=1e-13)


def test_heightfield_box_pretest_never_misses_a_body_inside():
    """boxes_may_touch is conservative: every box holding a body below ground says True."""
    rng = np.random.default_rng(21)
    hf = HeightField(rng.normal(scale=0.4, size=(17, 17)), (-2.0, 2.0, -2.0, 2.0))
    centres = rng.uniform(-3, 3, size=(400, 3))
    half = rng.uniform(0.01, 0.5, size=(400, 3))
    lo, hi = centres - half, centres + half
    may = hf.boxes_may_touch(lo, hi)
    assert may.any() and not may.all()
    for k in range(400):  # brute force: sample points in each box
        pts = lo[k] + rng.random((200, 3)) * (hi[k] - lo[k])
        if hf.inside(pts).any():
            assert may[k]


@pytest.mark.parametrize("make", [
    lambda: Plane((0.2, -0.1, 1.0), 0.1, restitution=0.6, friction=0.3),
    lambda: HeightField(np.random.default_rng(4).uniform(-0.3, 0.3, (9, 7)),
                        [-2.0, 2.0, -1.5, 1.5], restitution=0.4, friction=0.2),
    lambda: Sphere((0.0, 0.0, 0.0), 1.0, restitution=0.5),  # the gather/scatter default
], ids=["plane", "heightfield", "sphere-default"])
def test_collide_rows_equals_collide_on_those_rows_and_leaves_the_rest(make):
    col = make()
    rng = np.random.default_rng(9)
    pos = rng.uniform(-2.0, 2.0, (500, 3))
    vel = rng.normal(size=(500, 3))
    rows = np.sort(rng.choice(500, 180, replace=False)).astype(np.int64)[::-1].copy()
    ref_p, ref_v = pos[rows].copy(), vel[rows].copy()
    ref_hit = col.collide(ref_p, ref_v)
    p, v = pos.copy(), vel.copy()
    hit = col.collide_rows(p, v, rows)
    assert ref_hit.any() and not ref_hit.all()
    np.testing.assert_array_equal(hit, ref_hit)
    np.testing.assert_array_equal(p[rows], ref_p)  # bit for bit, in place
    np.testing.assert_array_equal(v[rows], ref_v)
    rest = np.setdiff1d(np.arange(500), rows)
    np.testing.assert_array_equal(p[rest], pos[rest])
    np.testing.assert_array_equal(v[rest], vel[rest])
    assert col.collide_rows(p, v, np.zeros(0, dtype=np.int64)).shape == (0,)


@pytest.mark.parametrize("col", [Plane(), HeightField(np.zeros((3, 3)), [-1, 1, -1, 1]),
                                 Sphere((0, 0, 0), 1.0)], ids=["plane", "heightfield", "sphere"])
def test_collide_rows_rejects_bad_rows_and_mismatched_velocities(col):
    pos, vel = np.zeros((4, 3)), np.zeros((4, 3))
    with pytest.raises(ValueError, match=r"rows must lie in \[0, 4\)"):
        col.collide_rows(pos, vel, np.array([0, 4]))
    with pytest.raises(ValueError, match="rows must lie in"):
        col.collide_rows(pos, vel, np.array([-1]))
    with pytest.raises(ValueError, match="rows must be 1-D"):
        col.collide_rows(pos, vel, np.zeros((2, 2), dtype=np.int64))
    with pytest.raises(ValueError, match="vel must have the shape of pos"):
        col.collide_rows(pos, vel[:2], np.array([0]))
    if not isinstance(col, Sphere):  # the compiled kernels write vel row for row
        with pytest.raises(ValueError, match="vel must have the shape of pos"):
            col.collide(pos, vel[:2])
