"""Regions of interest: geometry, the overlap rule and stable ids against a brute-force model."""


import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from slodpy.slod import SLODParams
from slodpy.slod.regions import (
    BACKGROUND,
    LOG_COLUMNS,
    SHAPE_ROW_WIDTH,
    Box,
    Region,
    RegionSet,
    Shape,
    Sphere,
    full_detail,
)


def P(k=8, b=1.0):
    return SLODParams(max_cluster_size=k, max_breadth=b)


# -- brute-force reference: one point at a time, from the test's own model ----------------
def inside_ref(kind, center, ext, x):
    if kind == "box":
        return all(abs(x[j] - center[j]) <= ext[j] for j in range(len(x)))
    s = 0.0
    for j in range(len(x)):
        s += (x[j] - center[j]) ** 2
    return s <= ext[0] ** 2


def assign_ref(model, points):
    """model: name -> dict(id, kind, center, ext, priority, k, b)."""
    out = []
    for x in points:
        best = None
        for m in model.values():
            if inside_ref(m["kind"], m["center"], m["ext"], x):
                key = (-m["priority"], m["k"], m["b"], m["id"])
                if best is None or key < best:
                    best = key
        out.append(0 if best is None else best[3])
    return np.array(out, dtype=np.int64)


def make_shape(kind, center, size, d):
    if kind == "box":
        return Box(center, size[:d]), list(size[:d])
    return Sphere(center, size[0]), [size[0]]


# -- geometry -------------------------------------------------------------------------
def test_box_contains_is_closed_and_axis_aligned():
    b = Box([0.0, 0.0], [1.0, 2.0])
    pts = np.array([[1.0, 2.0], [-1.0, -2.0], [1.0, 2.0 + 1e-12], [0.0, 0.0], [1.5, 0.0]])
    assert b.contains(pts).tolist() == [True, True, False, True, False]
    lo, hi = b.bounds()
    assert lo.tolist() == [-1.0, -2.0] and hi.tolist() == [1.0, 2.0]
    assert b.volume == 8.0


def test_sphere_contains_bounds_volume():
    s = Sphere([1.0, 1.0, 1.0], 2.0)
    pts = np.array([[3.0, 1.0, 1.0], [3.0, 3.0, 1.0], [1.0, 1.0, -1.0]])
    assert s.contains(pts).tolist() == [True, False, True]
    lo, hi = s.bounds()
    assert lo.tolist() == [-1.0] * 3 and hi.tolist() == [3.0] * 3
    assert s.volume == pytest.approx(4 / 3 * np.pi * 8)
    assert Sphere([0.0, 0.0], 2.0).volume == pytest.approx(4 * np.pi)


def test_shapes_are_immutable_move_resize_return_new():
    b = Box([0.0, 0.0, 0.0], 1.0)
    b2 = b.move([5.0, 0.0, 0.0]).resize([1.0, 2.0, 3.0])
    assert b.center.tolist() == [0.0, 0.0, 0.0] and b.half_extents.tolist() == [1.0] * 3
    assert b2.center.tolist() == [5.0, 0.0, 0.0] and b2.half_extents.tolist() == [1, 2, 3]
    c = b.center
    c[0] = 99.0
    assert b.center[0] == 0.0
    s = Sphere([0.0, 0.0], 1.0).scaled(3.0)
    assert s.radius == 3.0


@given(d=st.sampled_from([2, 3]), kind=st.sampled_from(["box", "sphere"]),
       c=st.lists(st.floats(-1e3, 1e3), min_size=3, max_size=3),
       e=st.lists(st.floats(1e-3, 1e3), min_size=3, max_size=3))
def test_row_round_trip(d, kind, c, e):
    shape, _ = make_shape(kind, c[:d], e, d)
    row = shape.to_row()
    assert row.shape == (SHAPE_ROW_WIDTH,) and row.dtype == np.float64
    assert Shape.from_row(row) == shape
    assert type(Shape.from_row(row)) is type(shape)


# -- the master node against a model -------------------------------------------------
coord = st.floats(-2.0, 2.0, allow_nan=False)
size = st.lists(st.floats(0.5, 4.0), min_size=3, max_size=3)
op = st.one_of(
    st.tuples(st.just("add"), st.sampled_from(["box", "sphere"]),
              st.lists(coord, min_size=3, max_size=3), size, st.integers(-1, 1),
              st.integers(1, 4), st.sampled_from([0.5, 1.0])),
    st.tuples(st.just("remove"), st.integers(0, 50)),
    st.tuples(st.just("move"), st.integers(0, 50), st.lists(coord, min_size=3, max_size=3)),
    st.tuples(st.just("resize"), st.integers(0, 50), size),
    st.tuples(st.just("reshape"), st.integers(0, 50), st.sampled_from(["box", "sphere"]), size),
    st.tuples(st.just("params"), st.integers(0, 50), st.integers(1, 4),
              st.sampled_from([0.5, 1.0])),
    st.tuples(st.just("background"), st.integers(1, 64)),
)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(d=st.sampled_from([2, 3]), ops=st.lists(op, max_size=25), seed=st.integers(0, 2**31))
def test_assign_matches_brute_force_after_any_edit_sequence(d, ops, seed):
    rng = np.random.default_rng(seed)
    rs = RegionSet(P(16, 2.0))
    model, next_id, counter = {}, 1, 0
    bg_k = 16
    for o in ops:
        v0 = rs.version
        names = list(model)
        if o[0] == "add":
            _, kind, c, e, prio, k, b = o
            shape, ext = make_shape(kind, c[:d], e, d)
            name = f"r{counter}"
            counter += 1
            rid = rs.add(Region(shape, P(k, b), name, priority=prio))
            assert rid == next_id
            model[name] = dict(id=next_id, kind=kind, center=c[:d], ext=ext, priority=prio,
                               k=k, b=b)
            next_id += 1
        elif o[0] == "background":
            rs.set_params(BACKGROUND, P(o[1], 2.0))
            bg_k = o[1]
        elif not names:
            continue
        else:
            name = names[o[1] % len(names)]
            m = model[name]
            if o[0] == "remove":
                assert rs.remove(name).name == name
                del model[name]
            elif o[0] == "move":
                rs.move(name, o[2][:d])
                m["center"] = o[2][:d]
            elif o[0] == "resize":
                if m["kind"] == "box":
                    rs.resize(name, o[2][:d])
                    m["ext"] = list(o[2][:d])
                else:
                    rs.resize(name, o[2][0])
                    m["ext"] = [o[2][0]]
            elif o[0] == "reshape":
                shape, ext = make_shape(o[2], m["center"], o[3], d)
                rs.reshape(name, shape)
                m["kind"], m["ext"] = o[2], ext
            elif o[0] == "params":
                rs.set_params(name, P(o[2], o[3]))
                m["k"], m["b"] = o[2], o[3]
        assert rs.version > v0
        # ids are stable: every live region keeps the id it was given
        assert {n: rs.region_id(n) for n in rs.names} == {n: m["id"] for n, m in model.items()}
    pts = rng.uniform(-6.0, 6.0, size=(300, d))
    # also the regions' own centres, which must be inside (unless a winner covers them)
    cents = np.array([m["center"] for m in model.values()]).reshape(-1, d)
    pts = np.vstack([pts, cents])
    got = rs.assign(pts)
    assert got.dtype == np.int64
    np.testing.assert_array_equal(got, assign_ref(model, pts))
    # points outside every region are background; nothing else is
    in_any = np.array([any(inside_ref(m["kind"], m["center"], m["ext"], x)
                           for m in model.values()) for x in pts], dtype=bool)
    np.testing.assert_array_equal(got == 0, ~in_any)
    # the parameter table answers by id
    tab = rs.params_table()
    assert tab["max_cluster_size"].shape == (next_id,)
    assert tab["max_cluster_size"].dtype == np.int64 and tab["max_breadth"].dtype == np.float64
    expected_k = np.full(next_id, bg_k)
    active = np.zeros(next_id, dtype=bool)
    active[0] = True
    for m in model.values():
        expected_k[m["id"]] = m["k"]
        active[m["id"]] = True
    np.testing.assert_array_equal(tab["max_cluster_size"], expected_k)
    np.testing.assert_array_equal(tab["active"], active)
    # log rows rebuild the shapes
    rows = rs.log_rows(step=7)
    assert set(rows) == {f"region.{n}" for n in model} | {"region.background"}
    for n in model:
        row = rows[f"region.{n}"]
        assert row.shape == (len(LOG_COLUMNS),) and row[0] == 7 and row[1] == model[n]["id"]
        assert Shape.from_row(row[3:3 + SHAPE_ROW_WIDTH]) == rs[n].shape
        assert row[LOG_COLUMNS.index("max_cluster_size")] == model[n]["k"]


def test_overlap_rule_priority_then_finer_then_earlier():
    pt = np.zeros((1, 3))
    rs = RegionSet(P(32))
    rs.add(Region(Sphere([0.0, 0, 0], 1.0), P(8, 1.0), "a"))
    rs.add(Region(Box([0.0, 0, 0], 1.0), P(4, 1.0), "b"))          # finer wins the tie
    assert rs.assign(pt)[0] == rs.region_id("b")
    rs.add(Region(Box([0.0, 0, 0], 2.0), P(4, 0.5), "c"))          # same size, smaller breadth
    assert rs.assign(pt)[0] == rs.region_id("c")
    rs.add(Region(Box([0.0, 0, 0], 2.0), P(4, 0.5), "d"))          # exact tie: earlier wins
    assert rs.assign(pt)[0] == rs.region_id("c")
    rs.add(Region(Box([0.0, 0, 0], 2.0), P(3, 5.0), "e"))          # size before breadth
    assert rs.assign(pt)[0] == rs.region_id("e")
    rs.remove("e")
    rs.set_priority("a", 1)                                          # priority beats fineness
    assert rs.assign(pt)[0] == rs.region_id("a")
    assert rs.precedence() == ["a", "c", "d", "b"]
    rs.remove("a")
    assert rs.assign(pt)[0] == rs.region_id("c")
    assert rs.assign(np.array([[5.0, 5.0, 5.0]]))[0] == 0


def test_removed_ids_are_never_reused_and_table_falls_back_to_background():
    rs = RegionSet(P(32, 3.0))
    ra = rs.add(Region(Sphere([0.0, 0.0], 1.0), P(2), "a"))
    rs.remove("a")
    rb = rs.add(Region(Sphere([0.0, 0.0], 1.0), P(4), "a"))
    assert (ra, rb) == (1, 2)
    tab = rs.params_table()
    assert tab["max_cluster_size"].tolist() == [32, 32, 4]
    assert tab["max_breadth"].tolist() == [3.0, 3.0, 1.0]
    assert tab["active"].tolist() == [True, False, True]
    assert rs.name_of(1) is None and rs.name_of(2) == "a" and rs.name_of(0) == BACKGROUND


def test_full_detail_region_and_copy_independence():
    fine = full_detail(P(8, 2.0))
    assert fine.max_cluster_size == 1 and fine.max_breadth == 2.0
    rs = RegionSet(P(), [Region(Box([0.0, 0.0], 1.0), fine, "emitter")])
    cp = rs.copy()
    cp.move("emitter", [3.0, 3.0])
    assert rs["emitter"].shape.center.tolist() == [0.0, 0.0]
    assert cp.version == rs.version + 1
    assert rs.assign(np.array([[0.5, 0.5]]))[0] == 1


def test_empty_set_assigns_background_in_any_dimension():
    rs = RegionSet(P())
    assert rs.d is None and len(rs) == 0
    assert rs.assign(np.zeros((4, 2))).tolist() == [0] * 4
    assert rs.assign(np.zeros((0, 3))).shape == (0,)
    assert rs.params_table()["max_cluster_size"].tolist() == [8]


# -- bad input ---------------------------------------------------------------------------
@pytest.mark.parametrize("make", [
    lambda: Box([0.0, 0.0], 0.0),
    lambda: Box([0.0, 0.0], [1.0, -1.0]),
    lambda: Box([0.0, 0.0], [1.0, np.nan]),
    lambda: Box([0.0, np.nan], 1.0),
    lambda: Box([0.0, 0.0, 0.0, 0.0], 1.0),
    lambda: Box([0.0, 0.0], [1.0, 1.0, 1.0]),
    lambda: Sphere([0.0, 0.0, 0.0], 0.0),
    lambda: Sphere([0.0, 0.0, 0.0], -2.0),
    lambda: Sphere([0.0, 0.0, 0.0], np.inf),
    lambda: Sphere([np.inf, 0.0, 0.0], 1.0),
    lambda: Sphere([0.0, 0.0, 0.0], 1.0).scaled(0.0),
    lambda: Sphere([0.0, 0.0, 0.0], 1.0).move([1.0, 2.0]),
    lambda: Box([0.0, 0.0], 1.0).resize(-1.0),
    lambda: Shape.from_row([7, 3, 0, 0, 0, 1, 1, 1]),
    lambda: Shape.from_row([1, 4, 0, 0, 0, 1, 1, 1]),
    lambda: Shape.from_row([1, 3, 0]),
    lambda: Region(Box([0.0, 0.0], 1.0), P(), "background"),
    lambda: Region(Box([0.0, 0.0], 1.0), P(), "  "),
    lambda: RegionSet(P(), [Region(Box([0.0, 0.0], 1.0), P(), "a"),
                            Region(Sphere([1.0, 1.0], 1.0), P(), "a")]),
    lambda: RegionSet(P(), [Region(Box([0.0, 0.0], 1.0), P(), "a"),
                            Region(Sphere([1.0, 1.0, 1.0], 1.0), P(), "b")]),
    lambda: RegionSet(P(), [Region(Box([0.0, 0.0], 1.0), P(), "a")]).assign(np.zeros((2, 3))),
    lambda: RegionSet(P()).assign([[0.0, np.nan]]),
    lambda: RegionSet(P(), [Region(Box([0.0, 0.0], 1.0), P(), "a")]).reshape(
        "a", Sphere([0.0, 0.0, 0.0], 1.0)),
])
def test_bad_values_raise_value_error(make):
    with pytest.raises(ValueError):
        make()


@pytest.mark.parametrize("make", [
    lambda: Box("abc", 1.0),
    lambda: Sphere([0.0, 0.0], "1"),
    lambda: Sphere([0.0, 0.0], True),
    lambda: Region("box", P(), "a"),
    lambda: Region(Box([0.0, 0.0], 1.0), {"max_cluster_size": 4}, "a"),
    lambda: Region(Box([0.0, 0.0], 1.0), P(), 3),
    lambda: Region(Box([0.0, 0.0], 1.0), P(), "a", priority=1.5),
    lambda: RegionSet("coarse"),
    lambda: RegionSet(P(), ["not a region"]),
    lambda: RegionSet(P()).set_params(BACKGROUND, SLODParams),
])
def test_bad_types_raise_type_error(make):
    with pytest.raises(TypeError):
        make()


def test_unknown_names_raise_key_error():
    rs = RegionSet(P(), [Region(Box([0.0, 0.0], 1.0), P(), "a")])
    for call in (lambda: rs["b"], lambda: rs.remove("b"), lambda: rs.move("b", [0.0, 0.0]),
                 lambda: rs.set_params("b", P())):
        with pytest.raises(KeyError):
            call()
    assert rs.version == 1


def test_install_puts_every_id_in_the_cluster_index_tables():
    from slodpy.slod import ClusterIndex

    rs = RegionSet(P(16, 2.0), [Region(Box([0.0, 0.0, 0.0], 1.0), P(2, 0.5), "a"),
                                Region(Sphere([3.0, 0.0, 0.0], 1.0), P(4, 1.0), "b")])
    rs.remove("a")
    idx = ClusterIndex(rs.background, 3)
    rs.install(idx)
    assert idx.region_params == [P(16, 2.0), P(16, 2.0), P(4, 1.0)]
    assert idx.region_params == rs.params_by_id()


def test_particles_leaving_every_region_land_in_the_background_none_lost():
    """A fine region the particles fly out of: afterwards every cluster outside it is in the
    background (id 0) with the background's limits, and the ids are exactly the ones put in."""
    import slodpy
    from slodpy.slod import Box as RBox
    from slodpy.slod import Region as RRegion
    from slodpy.slod import RegionSet as RSet

    rng = np.random.default_rng(8)
    n = 2000
    pos = rng.uniform(-0.5, 0.5, (n, 3))
    vel = np.tile([2.0, 0.0, 0.0], (n, 1)) + rng.normal(0, 0.05, (n, 3))
    p = slodpy.ParticleSet(pos, vel)
    ids_before = np.sort(p.ids.copy())
    rs = RSet(SLODParams(12, 0.4, rest_speed=0.05),
              [RRegion(RBox([0.0, 0.0, 0.0], [0.6, 0.6, 0.6]), SLODParams(2, 0.2), "start")])
    sim = slodpy.Simulation(p, dt=0.05, slod=rs)
    idx = sim.clusters
    for _ in range(30):  # 3 m at 2 m/s: everyone leaves the box
        sim.step()
        idx.check(p.pos, p.vel, p.mass)
    np.testing.assert_array_equal(np.sort(p.ids), ids_before)  # none lost, none duplicated
    assert len(np.unique(p.ids)) == n
    outside = ~rs["start"].shape.contains(idx.com_pos)
    assert outside.all()
    assert np.all(idx.region == 0)
    assert idx.sizes.max() <= 12 and idx.sizes.max() > 2  # background limits now apply
