"""Guard rails: writes between steps, refused input, transactional settings, threads."""

import sys

import numpy as np
import pytest

import slodpy
from slodpy import _validate as V
from slodpy.emitters import BoxEmitter, ConeEmitter, DiskEmitter, PointEmitter
from slodpy.slod import ClusterIndex, SLODParams
from slodpy.slod.regions import Box, Region, RegionSet


def _cloud(rng, n=2000, z=1.0):
    pos = rng.uniform(-1, 1, size=(n, 3)) + [0, 0, z + 1.0]
    vel = np.tile([0.3, 0.0, 0.0], (n, 1)) + rng.normal(0, 1e-3, (n, 3))
    return slodpy.ParticleSet(pos, vel, rng.uniform(0.5, 2.0, n))


def _coarse(motion="rigid", **kw):
    return SLODParams(64, 2.0, relative_angle=90, velocity_ratio=0.5, motion=motion, **kw)


# -- writes between steps --------------------------------------------------------

def test_state_views_are_read_only():
    p = slodpy.ParticleSet(np.zeros((3, 3)))
    for name in ("pos", "vel", "mass"):
        view = getattr(p, name)
        assert not view.flags.writeable
        with pytest.raises(ValueError, match="read-only"):
            view[0] = 1.0
    assert p.write_count == 0


@pytest.mark.parametrize("rows", [None, slice(1, 4), [4, 0, 2], "mask"])
def test_set_state_writes_the_rows_given(rng, rows):
    n = 6
    p = slodpy.ParticleSet(rng.normal(size=(n, 3)), rng.normal(size=(n, 3)), 1.0)
    ref_pos, ref_vel, ref_mass = p.pos.copy(), p.vel.copy(), p.mass.copy()
    if isinstance(rows, str):
        rows = rng.random(n) < 0.5
        rows[0] = True
    sel = np.arange(n)[slice(None) if rows is None else rows]
    new_pos = rng.normal(size=(sel.size, 3))
    new_mass = rng.uniform(1, 2, sel.size)
    p.set_state(pos=new_pos, vel=[1.0, 2.0, 3.0], mass=new_mass, rows=rows)
    ref_pos[sel], ref_vel[sel], ref_mass[sel] = new_pos, [1.0, 2.0, 3.0], new_mass
    np.testing.assert_array_equal(p.pos, ref_pos)
    np.testing.assert_array_equal(p.vel, ref_vel)
    np.testing.assert_array_equal(p.mass, ref_mass)
    assert p.write_count == 1


@pytest.mark.parametrize("kw, name", [
    ({"pos": [[np.nan, 0, 0]]}, "pos"), ({"pos": [[np.inf, 0, 0]]}, "pos"),
    ({"vel": [[0, -np.inf, 0]]}, "vel"), ({"vel": [[0, np.nan, 0]]}, "vel"),
    ({"mass": 0.0}, "mass"), ({"mass": -1.0}, "mass"), ({"mass": np.nan}, "mass"),
    ({"mass": np.inf}, "mass"), ({"pos": np.zeros((2, 3))}, "pos"),
    ({"pos": np.zeros((1, 2))}, "pos"), ({"rows": [5], "mass": 1.0}, "rows"),
])
def test_set_state_refuses_bad_values_and_writes_nothing(kw, name):
    p = slodpy.ParticleSet(np.ones((4, 3)), np.ones((4, 3)), 2.0)
    kw = {"rows": [1], **kw}
    before = (p.pos.copy(), p.vel.copy(), p.mass.copy())
    with pytest.raises(ValueError, match=name):
        p.set_state(**kw)
    for a, b in zip(before, (p.pos, p.vel, p.mass), strict=True):
        np.testing.assert_array_equal(a, b)
    assert p.write_count == 0
    with pytest.raises(TypeError, match="rows"):
        p.set_state(mass=1.0, rows=[0.5])


@pytest.mark.parametrize("motion", ["rigid", "drift", "affine"])
@pytest.mark.parametrize("refresh", [1, 16])
def test_particles_moved_below_a_plane_between_steps_end_the_step_above_it(rng, motion,
                                                                          refresh):
    # the case: 2 000 particles written inside the ground between two SLOD steps
    p = _cloud(rng)
    ground = slodpy.Plane(restitution=0.5)
    sim = slodpy.Simulation(p, [slodpy.Gravity()], [ground], dt=0.02,
                            slod=_coarse(motion, com_refresh=refresh))
    sim.run(5, progress=False)
    assert sim.clusters.n_clusters < p.n / 4  # clustered coarsely: the write hits big clusters
    below = p.pos.copy()
    below[:, 2] = -rng.uniform(0.1, 1.0, p.n)
    p.set_state(pos=below)
    s = sim.step()
    assert np.all(p.pos[:, 2] >= 0.0), f"{np.count_nonzero(p.pos[:, 2] < 0)} inside"
    assert s["n_collisions"] >= p.n  # every particle was corrected (as a body or a member)
    sim.clusters.check(p.pos, p.vel, p.mass)
    sim.run(5, progress=False)  # and the clusters form again
    assert np.all(p.pos[:, 2] >= 0.0)
    sim.clusters.check(p.pos, p.vel, p.mass)


def test_partial_writes_of_position_velocity_and_mass_keep_the_index_exact(rng):
    p = _cloud(rng)
    regions = RegionSet(_coarse(), [Region(Box([0, 0, 2], [0.5, 0.5, 0.5]), SLODParams(2, 0.2),
                                           "near")])
    sim = slodpy.Simulation(p, [slodpy.Gravity()], dt=0.02, slod=regions)
    for _ in range(6):
        sim.step()
        rows = rng.choice(p.n, size=300, replace=False)
        p.set_state(pos=p.pos[rows] + rng.normal(0, 0.5, (300, 3)),
                    vel=rng.normal(size=(300, 3)), mass=rng.uniform(0.1, 5.0, 300), rows=rows)
        sim.step()
        sim.clusters.check(p.pos, p.vel, p.mass)  # sums, boxes, limits, regions' trees
    total = p.total_mass()
    assert sim.clusters.mass.sum() == pytest.approx(total, rel=1e-12)


def test_writes_under_size_one_clusters_equal_full_detail_bit_for_bit(rng):
    # max_cluster_size = 1 is bit-exact full detail, writes included
    base = _cloud(rng, n=500)
    full = slodpy.Simulation(base.copy(), [slodpy.Gravity(), slodpy.Drag(0.2)],
                             [slodpy.Plane(restitution=0.3)], dt=0.02)
    slod = slodpy.Simulation(base.copy(), [slodpy.Gravity(), slodpy.Drag(0.2)],
                             [slodpy.Plane(restitution=0.3)], dt=0.02,
                             slod=SLODParams(1, 1.0))
    for k in range(12):
        if k % 3 == 1:
            rows = rng.choice(base.n, size=100, replace=False)
            new = rng.normal(size=(100, 3)) + [0, 0, 1]
            for sim in (full, slod):
                sim.particles.set_state(pos=new, vel=-new, mass=2.0, rows=rows)
        full.step()
        slod.step()
        np.testing.assert_array_equal(full.particles.pos, slod.particles.pos)
        np.testing.assert_array_equal(full.particles.vel, slod.particles.vel)


def test_full_detail_write_drops_the_cached_acceleration(rng):
    # verlet reuses the last closing acceleration of position-only forces: a write must
    # invalidate it (reference: a fresh simulation of the written state, same time)
    turb = slodpy.Turbulence(2.0, 0.7, seed=3, time_scale=None)
    p = _cloud(rng, n=400)
    sim = slodpy.Simulation(p, [turb], dt=0.02)
    sim.run(3, progress=False)
    p.set_state(pos=p.pos + 0.3)
    fresh = slodpy.Simulation(p.copy(), [turb], dt=0.02)
    sim.step()
    fresh.step()
    np.testing.assert_array_equal(sim.particles.pos, fresh.particles.pos)
    np.testing.assert_array_equal(sim.particles.vel, fresh.particles.vel)


# -- refused input -----------------------------------------------------------------

BAD = [np.nan, np.inf, -np.inf]


@pytest.mark.parametrize("bad", BAD)
def test_particle_set_and_emit_refuse_non_finite_state(bad):
    pos = np.zeros((3, 3))
    pos[1, 2] = bad
    with pytest.raises(ValueError, match="pos"):
        slodpy.ParticleSet(pos)
    with pytest.raises(ValueError, match="vel"):
        slodpy.ParticleSet(np.zeros((3, 3)), pos)
    p = slodpy.ParticleSet(np.zeros((2, 3)))
    with pytest.raises(ValueError, match="pos"):
        p.emit(pos)
    with pytest.raises(ValueError, match="vel"):
        p.emit(np.zeros((3, 3)), pos)
    with pytest.raises(ValueError, match="mass"):
        p.emit(np.zeros((1, 3)), mass=bad)
    with pytest.raises(ValueError, match="lifetime"):
        p.emit(np.zeros((1, 3)), lifetime=np.nan)
    assert p.n == 2


@pytest.mark.parametrize("mass", [0.0, -1.0, np.nan, np.inf, [1.0, 0.0, 1.0]])
def test_masses_must_be_positive_and_finite_everywhere(mass):
    with pytest.raises(ValueError, match="mass"):
        slodpy.ParticleSet(np.zeros((3, 3)), mass=mass)
    with pytest.raises(ValueError, match="mass"):
        slodpy.ParticleSet(np.zeros((0, 3))).emit(np.zeros((3, 3)), mass=mass)
    m = np.broadcast_to(np.asarray(mass, dtype=float), (3,)).copy()
    with pytest.raises(ValueError, match="mass"):
        ClusterIndex.build(SLODParams(4, 1.0), np.zeros((3, 3)), np.zeros((3, 3)), m)


def test_cluster_index_refuses_non_finite_rows():
    idx = ClusterIndex(SLODParams(4, 1.0), 3)
    pos, vel, mass = np.zeros((2, 3)), np.zeros((2, 3)), np.ones(2)
    pos[1, 0] = np.nan
    with pytest.raises(ValueError, match="pos"):
        idx.add(0, 2, pos, vel, mass)
    with pytest.raises(ValueError, match="pos"):
        ClusterIndex.build(SLODParams(4, 1.0), pos, vel, mass)
    pos[1, 0] = 0.0
    mass[0] = 0.0
    with pytest.raises(ValueError, match="mass"):
        idx.add(0, 2, pos, vel, mass)
    assert idx.n_particles == 0


@pytest.mark.parametrize("make, name", [
    (lambda: PointEmitter([np.nan, 0, 0], rate=10), "position"),
    (lambda: PointEmitter([0, 0, 0], rate=np.inf), "rate"),
    (lambda: PointEmitter([0, 0, 0], rate=-1), "rate"),
    (lambda: PointEmitter([0, 0, 0], rate=10, mass=0.0), "mass"),
    (lambda: PointEmitter([0, 0, 0], rate=10, mass=np.nan), "mass"),
    (lambda: PointEmitter([0, 0, 0], rate=10, speed=np.inf), "speed"),
    (lambda: BoxEmitter([0, 0, 0], [1, np.inf, 1], rate=10), "high"),
    (lambda: DiskEmitter([0, 0, 0], np.nan, rate=10), "radius"),
    (lambda: ConeEmitter([0, 0, np.inf], rate=10), "apex"),
])
def test_emitters_refuse_bad_parameters(make, name):
    with pytest.raises(ValueError, match=name):
        make()


class _NaNEmitter:
    def generate(self, t, dt):
        return np.full((2, 3), np.nan), np.zeros((2, 3)), 1.0, np.inf


def test_simulation_refuses_what_a_custom_emitter_makes_non_finite():
    p = slodpy.ParticleSet(np.zeros((4, 3)))
    sim = slodpy.Simulation(p, emitters=[_NaNEmitter()], slod=SLODParams(4, 1.0))
    with pytest.raises(ValueError, match="pos"):
        sim.step()
    assert p.n == 4
    sim.clusters.check(p.pos, p.vel, p.mass)


class _Blowup(slodpy.Force):
    has_general = True

    def accumulate(self, pos, vel, mass, t, out, body_size=None):
        out += 1e308

    def jacobian(self, pos, vel, mass, t, body_size=None):
        n, d = pos.shape
        return np.zeros((n, d, d)), None


def test_a_step_that_would_make_nan_centres_is_refused_before_the_grid_sees_them(rng):
    p = _cloud(rng, n=200)
    sim = slodpy.Simulation(p, [_Blowup()], dt=10.0, slod=_coarse())  # v overflows
    before = p.pos.copy()
    with pytest.raises(ValueError, match="non-finite"):
        sim.step()
    np.testing.assert_array_equal(p.pos, before)
    sim.clusters.check(p.pos, p.vel, p.mass)


# -- settings: transactional, region sets of any size ------------------------------

def _regions(k, params=None):
    params = params or SLODParams(2, 0.3)
    return RegionSet(_coarse(), [Region(Box([0.4 * j - 0.6, 0, 2], [0.2, 1, 1]), params,
                                        f"r{j}") for j in range(k)])


def test_switching_between_region_sets_of_different_sizes(rng):
    p = _cloud(rng)
    sim = slodpy.Simulation(p, [slodpy.Gravity()], [slodpy.Plane()], dt=0.02, slod=_regions(4))
    for settings in (_regions(1), _regions(3), _regions(0), _coarse(), _regions(2)):
        sim.run(3, progress=False)
        sim.slod = settings
        assert sim.slod is settings
        idx = sim.clusters
        idx.check(p.pos, p.vel, p.mass)
        n_ids = 1 if isinstance(settings, SLODParams) else settings.n_ids
        assert idx.region.max(initial=0) < n_ids  # no cluster left in a dropped region
        if isinstance(settings, RegionSet) and len(settings):
            assert set(np.unique(idx.region)) > {0}  # the new regions hold clusters
        sim.run(3, progress=False)
        idx.check(p.pos, p.vel, p.mass)
        assert idx.region.max(initial=0) < n_ids


class _BrokenRegions(RegionSet):
    def assign(self, points):
        raise ValueError("assign failed")


@pytest.mark.parametrize("bad, exc", [
    ("coarse", TypeError), (object(), TypeError),
    (_BrokenRegions(_coarse(), [Region(Box([0, 0, 2], [1, 1, 1]), SLODParams(2, 0.3), "a")]),
     ValueError),
    (RegionSet(_coarse(), [Region(Box([0, 0], [1, 1]), SLODParams(2, 0.3), "flat")]),
     ValueError),
])
def test_a_failed_change_of_settings_leaves_the_simulation_as_it_was(rng, bad, exc):
    p = _cloud(rng)
    start = _regions(3)
    sim = slodpy.Simulation(p, [slodpy.Gravity()], dt=0.02, slod=start)
    sim.run(3, progress=False)
    before = (sim.clusters.labels.copy(), sim.clusters.region.copy(),
              list(sim.clusters.region_params))
    with pytest.raises(exc):
        sim.slod = bad
    assert sim.slod is start
    np.testing.assert_array_equal(sim.clusters.labels, before[0])
    np.testing.assert_array_equal(sim.clusters.region, before[1])
    assert sim.clusters.region_params == before[2]
    sim.run(3, progress=False)
    sim.clusters.check(p.pos, p.vel, p.mass)


# -- threads -------------------------------------------------------------------------

_NTHREADS_ARG = {"add_cos_modes": 5, "collide_plane": 7, "collide_heightfield": 10}


def _spy(monkeypatch, module, name, seen):
    """Record the thread counts ``module.name`` is called with."""
    real = getattr(module, name)

    def spy(*args):
        seen.setdefault(name, set()).add(args[_NTHREADS_ARG[name]])
        return real(*args)
    monkeypatch.setattr(module, name, spy)


def test_simulation_workers_reach_the_colliders_and_turbulence(monkeypatch, rng):
    from slodpy import colliders
    from slodpy._core import _fields

    n = 70_000
    assert V.threads_for(n, 2) == 2  # above every kernel's grain
    pos = rng.uniform(-3, 3, size=(n, 3)) + [0, 0, 0.3]
    vel = rng.normal(size=(n, 3))
    hf = slodpy.HeightField(rng.normal(scale=0.2, size=(17, 17)), (-4.0, 4.0, -4.0, 4.0))
    out = []
    for workers in (1, 2):
        seen = {}
        _spy(monkeypatch, _fields, "add_cos_modes", seen)
        _spy(monkeypatch, colliders._kernels, "collide_plane", seen)
        _spy(monkeypatch, colliders._kernels, "collide_heightfield", seen)
        sim = slodpy.Simulation(slodpy.ParticleSet(pos, vel),
                                [slodpy.Gravity(), slodpy.Turbulence(1.0, 1.0, seed=2)],
                                [slodpy.Plane(offset=-2.0), hf], dt=0.02, workers=workers)
        sim.run(4, progress=False)
        monkeypatch.undo()
        assert seen == {"add_cos_modes": {workers}, "collide_plane": {workers},
                        "collide_heightfield": {workers}}
        out.append((sim.particles.pos.copy(), sim.particles.vel.copy()))
    np.testing.assert_array_equal(out[0][0], out[1][0])
    np.testing.assert_array_equal(out[0][1], out[1][1])


def test_slod_run_is_thread_count_independent_above_the_grain(rng):
    n = 70_000
    pos = rng.uniform(-3, 3, size=(n, 3)) + [0, 0, 1.0]
    vel = rng.normal(scale=0.5, size=(n, 3))
    out = []
    for workers in (1, 2):
        sim = slodpy.Simulation(slodpy.ParticleSet(pos, vel),
                                [slodpy.Gravity(), slodpy.Turbulence(1.0, 1.0, seed=2)],
                                [slodpy.Plane()], dt=0.02, workers=workers,
                                slod=SLODParams(8, 0.3, motion="affine"))
        sim.run(4, progress=False)
        out.append((sim.particles.pos.copy(), sim.particles.vel.copy(),
                    sim.clusters.labels.copy()))
    for a, b in zip(out[0], out[1], strict=True):
        np.testing.assert_array_equal(a, b)


def test_thread_cap_limits_explicit_counts_and_nests():
    with V.thread_cap(1):
        assert V.threads(None) == 1 and V.threads(4) == 1
        with V.thread_cap(3):
            assert V.threads(2) == 2 and V.threads(None) == 3
        assert V.threads(-1) == 1
    assert V.threads(3) == 3
    with pytest.raises(ValueError, match="workers"):
        V.threads(0)


# -- progress bars -------------------------------------------------------------------

def test_no_progress_environment_variable_wins_over_progress_true(monkeypatch, capsys):
    p = slodpy.ParticleSet(np.zeros((3, 3)))
    monkeypatch.setenv("SLODPY_NO_PROGRESS", "1")
    assert not V.show_progress(True) and not V.show_progress(None)
    slodpy.Simulation(p).run(3, progress=True)
    assert capsys.readouterr().err == ""
    monkeypatch.delenv("SLODPY_NO_PROGRESS")
    assert V.show_progress(True) and not V.show_progress(False)
    slodpy.Simulation(p).run(3, progress=True)
    assert "simulate" in capsys.readouterr().err  # the bar is there without the variable


def test_every_progress_bar_in_the_package_asks_show_progress():
    import pathlib

    root = pathlib.Path(slodpy.__file__).parent
    offenders = []
    for path in root.rglob("*.py"):
        text = path.read_text()
        if "tqdm(" in text and "show_progress" not in text:
            offenders.append(str(path.relative_to(root)))
    assert offenders == []


_NO_SCRATCH = """
import resource, sys
import sys

import numpy as np
from slodpy._core import _fields
m, n = 4_000_000, 4  # 32 MB of scratch per thread
pos, out = np.zeros((n, 2)), np.zeros((n, 2, 2))
wt, ct, ph = np.zeros((2, m)), np.zeros((2, m)), np.zeros(m)
# the Jacobian's kernel takes a body at a time, with scratch for its modes per thread
_fields.add_cos_modes_jacobian(pos, wt[:, :8].copy(), ct[:, :8].copy(), ph[:8].copy(), out, 2)
with open("/proc/self/statm") as f:  # the address space in use, plus 16 MB
    lim = int(f.read().split()[0]) * resource.getpagesize() + 16 * 2**20
resource.setrlimit(resource.RLIMIT_AS, (lim, lim))
try:
    _fields.add_cos_modes_jacobian(pos, wt, ct, ph, out, 2)
except MemoryError:
    sys.exit(0)
sys.exit(3)
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="uses RLIMIT_AS and /proc")
def test_turbulence_kernel_raises_memory_error_when_scratch_cannot_be_had(tmp_path):
    # every thread's allocation fails: each must still reach the loop (no hang) and the
    # call must raise MemoryError instead of silently skipping its bodies. Run from an
    # empty folder: from the source tree, "-c" would import the uncompiled package
    import subprocess

    r = subprocess.run([sys.executable, "-c", _NO_SCRATCH], timeout=120,
                       capture_output=True, text=True, cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-2000:]


# -- the soak benchmark's own logic, on a short run --------------------------------

def test_soak_script_reports_a_clean_short_run(tmp_path):
    import importlib.util
    import json
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "soak.py"
    if not path.exists():
        pytest.skip("benchmarks/soak.py is not in this tree (an installed-only test run)")
    spec = importlib.util.spec_from_file_location("slodpy_soak", path)
    soak = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(soak)
    out = tmp_path / "soak.json"
    assert soak.main(["--steps", "30", "--n", "600", "--full-steps", "4",
                      "--out", str(out)]) == 0
    res = json.loads(out.read_text())
    assert res["meta"]["commit"] and "load" in res["meta"]
    assert [r["scene"] for r in res["rows"]] == ["smoke", "fountain"]
    for r in res["rows"]:
        assert r["check"] == "clean" and r["steps"] == 30
        assert r["emitted"] > 0 and r["killed"] > 0  # the steady state emits and kills
        assert r["rss_mb"]["start"] > 0 and r["drift_last_over_first"] > 0
        assert r["n_end"] > 0 and r["clusters_end"] > 0
    assert res["table"].count("\n") == 3  # header, rule, two rows


def test_a_checkpoint_taken_with_writes_pending_continues_bit_for_bit(rng, tmp_path):
    # set_state between steps, then save before the layer caught up: the restart must
    # re-cluster the same rows the uninterrupted run does
    p = _cloud(rng, n=800)
    sim = slodpy.Simulation(p, [slodpy.Gravity()], [slodpy.Plane()], dt=0.02,
                            slod=_coarse(), clock=slodpy.CostModelClock())
    sim.run(4, progress=False)
    rows = np.arange(0, p.n, 3)
    p.set_state(pos=p.pos[rows] - [0.0, 0.0, 3.0], mass=2.5, rows=rows)
    sim.save(tmp_path / "c.h5")
    other = slodpy.load(tmp_path / "c.h5")
    for k in range(3):
        a, b = sim.step(), other.step()
        assert a["n_collisions"] == b["n_collisions"]
        assert k or a["n_collisions"] >= rows.size // 2  # the written hit the ground
    for x, y in ((sim.particles.pos, other.particles.pos),
                 (sim.particles.vel, other.particles.vel),
                 (sim.clusters.labels, other.clusters.labels)):
        np.testing.assert_array_equal(x, y)
    assert np.all(other.particles.pos[:, 2] >= 0.0)
