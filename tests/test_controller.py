"""FrameRateController against synthetic plants with a cost-model frame time (no clock)."""

import dataclasses
import math

import numpy as np
import pytest

from slodpy.slod import SLODParams
from slodpy.slod.controller import STAGES, FrameRateController, response_metrics
from slodpy.slod.regions import Box, Region, RegionSet, full_detail


class _Particles:
    d = 3


class PlantSim:
    """A fake simulation: ``sim.slod`` settings and a cost model of each frame.

    frame time = a * entities + b * n + noise, with entities = sum over regions of
    ceil(n_r / min(K_r, cap(B_r))), cap(B) = breadth_cap * B**3 (clusters cannot hold more
    than their breadth allows; None: no cap).
    """

    def __init__(self, slod, n, a, b=0.0, shares=None, breadth_cap=None, noise=0.0, seed=0):
        self.assignments = 0
        self.slod = slod
        self.particles = _Particles()
        self.n = n  # int or callable(step) -> int
        self.a, self.b = a, b
        self.shares = shares or {"background": 1.0}
        self.breadth_cap = breadth_cap
        self.noise = noise
        self.rng = np.random.default_rng(seed)
        self.step_count = 0

    @property
    def slod(self):
        return self._slod

    @slod.setter
    def slod(self, value):
        self._slod = value
        self.assignments += 1

    def params(self):
        s = self.slod
        if isinstance(s, RegionSet):
            return {name: s.params_of(name) for name in self.shares}
        return {"background": s}

    def entities(self, n):
        total = 0
        for name, p in self.params().items():
            k = p.max_cluster_size
            if self.breadth_cap is not None:
                k = min(k, max(1, int(self.breadth_cap * p.max_breadth ** 3)))
            total += math.ceil(n * self.shares[name] / k)
        return total

    def step(self, ctrl):
        self.step_count += 1
        n = self.n(self.step_count) if callable(self.n) else self.n
        ft = self.a * self.entities(n) + self.b * n
        if self.noise:
            ft *= 1.0 + self.noise * self.rng.standard_normal()
        stats = {"step": self.step_count, "wall_time": ft, "n_particles": n}
        ctrl(self, stats)
        return stats

    def run(self, ctrl, steps):
        return [self.step(ctrl) for _ in range(steps)]


TARGET_FPS = 50.0  # 20 ms
N = 10_000
A = 1e-5           # 10 us per body: full detail costs 0.1 s ...
B = 2e-7           # ... plus 2 ms bookkeeping: 0.102 s, 5.1x the 20 ms budget


def frame_times(stats):
    return np.array([s["wall_time"] for s in stats])


# settling bounds (steps) per law: the step law needs one window per size increment
# (K: 1 -> 6, so 5 windows + the first); the proportional and PI laws a few windows.
SETTLE_BOUND = {"step": 80, "proportional": 40, "pi": 60}


@pytest.mark.parametrize("mode", ["step", "proportional", "pi"])
def test_five_times_over_budget_settles_within_ten_percent_and_stays(mode):
    sim = PlantSim(SLODParams(max_cluster_size=1, max_breadth=1.0), N, A, B)
    ctrl = FrameRateController(TARGET_FPS, window=10, mode=mode,
                               region_bounds={"background": {"max_cluster_size": (1, 256)}})
    stats = sim.run(ctrl, 600)
    ft = frame_times(stats)
    target = 1.0 / TARGET_FPS
    assert ft[0] / target > 5.0
    m = response_metrics(ft, target, tol=0.10)
    assert m["settling_step"] is not None and m["settling_step"] <= SETTLE_BOUND[mode]
    assert m["overshoot"] <= 0.10
    assert abs(m["median_ratio"] - 1.0) <= 0.10 and m["p95_ratio"] <= 1.10
    # in the steady state the parameters hold still (no oscillation in a steady plant)
    changes = [h for h in ctrl.history if h["step"] > 200]
    assert len(changes) == 0
    assert stats[-1]["ctrl_max_cluster_size"] == sim.slod.max_cluster_size
    assert stats[-1]["ctrl_max_breadth"] == 1.0  # the size alone reached the goal


def test_step_law_changes_size_by_one_per_decision():
    sim = PlantSim(SLODParams(max_cluster_size=1, max_breadth=1.0), N, A, B)
    ctrl = FrameRateController(TARGET_FPS, window=10, mode="step",
                               region_bounds={"background": {"max_cluster_size": (1, 256)}})
    sim.run(ctrl, 200)
    sizes = [1] + [h["settings"]["background"][0] for h in ctrl.history]
    assert np.all(np.abs(np.diff(sizes)) == 1)
    steps = [h["step"] for h in ctrl.history]
    assert np.all(np.diff(steps) >= 10)  # a full window under each setting before the next


def test_refine_when_too_fast_without_overshooting_the_band():
    # start much too coarse: 20x under budget; the controller refines but never above band
    sim = PlantSim(SLODParams(max_cluster_size=200, max_breadth=1.0), N, A, B)
    ctrl = FrameRateController(TARGET_FPS, window=10, mode="proportional")
    stats = sim.run(ctrl, 400)
    ft = frame_times(stats)
    target = 1.0 / TARGET_FPS
    assert ft[0] / target < 0.2
    m = response_metrics(ft, target, tol=0.10)
    assert m["settling_step"] is not None and m["settling_step"] <= 60
    assert ft.max() <= target * 1.10  # the refine guard keeps every frame within budget + 10%


def test_integer_grid_straddling_target_does_not_oscillate():
    # a*n/K hits 0.93 target at K=6 and 1.12 target at K=5: the controller must rest at 6
    a = 0.02 * 5.6 / N
    sim = PlantSim(SLODParams(max_cluster_size=1, max_breadth=1.0), N, a, 0.0)
    ctrl = FrameRateController(TARGET_FPS, window=10, mode="step",
                               region_bounds={"background": {"max_cluster_size": (1, 64)}})
    sim.run(ctrl, 800)
    assert sim.slod.max_cluster_size == 6
    assert all(h["direction"] > 0 for h in ctrl.history)  # never refined back to 5


def test_noisy_plant_is_deterministic_and_calm():
    def run():
        sim = PlantSim(SLODParams(max_cluster_size=1, max_breadth=1.0), N, A, B,
                       noise=0.05, seed=7)
        ctrl = FrameRateController(TARGET_FPS, window=10, mode="step",
                                   region_bounds={"background": {"max_cluster_size": (1, 64)}})
        return frame_times(sim.run(ctrl, 800)), ctrl

    ft1, c1 = run()
    ft2, c2 = run()
    np.testing.assert_array_equal(ft1, ft2)
    assert c1.history == c2.history
    late = [h for h in c1.history if h["step"] > 200]
    assert len(late) <= 4  # 5% frame noise: a few corrections at most in 600 steps
    m = response_metrics(ft1, 1.0 / TARGET_FPS, tol=0.10, window=10)
    assert m["settling_step"] is not None and abs(m["median_ratio"] - 1.0) <= 0.10


def test_growing_particle_count_is_tracked():
    # the fountain: particles are added every step; SLOD keeps the frame time at the target
    def n_of(step):
        return 2000 + 20 * step

    sim = PlantSim(SLODParams(max_cluster_size=1, max_breadth=1.0), n_of, A, B)
    ctrl = FrameRateController(TARGET_FPS, window=10, mode="proportional")
    stats = sim.run(ctrl, 2000)
    ft = frame_times(stats)
    target = 1.0 / TARGET_FPS
    tail = ft[300:] / target  # past the point where full detail would exceed the budget
    assert abs(np.median(tail) - 1.0) <= 0.10 and np.percentile(tail, 95) <= 1.25
    full_detail_cost = A * n_of(2000) + B * n_of(2000)
    assert full_detail_cost / target > 20  # what it would cost without the controller


def test_breadth_moves_only_when_size_is_at_its_bound():
    sim = PlantSim(SLODParams(max_cluster_size=1, max_breadth=1.0), N, A, B)
    ctrl = FrameRateController(TARGET_FPS, window=5, mode="step",
                               bounds={"max_cluster_size": (1, 3),
                                       "max_breadth": (1.0, 4.0)})
    sim.run(ctrl, 600)
    hist = [(h["settings"]["background"]) for h in ctrl.history]
    first_breadth = next(i for i, (_, b) in enumerate(hist) if b > 1.0)
    assert all(k == 3 for k, _ in hist[first_breadth:])  # size was already at its bound
    assert [k for k, _ in hist[:first_breadth]] == [2, 3]
    # here breadth does not change the plant's cost (no breadth cap): it saturates, honestly
    assert sim.slod.max_breadth == 4.0
    assert sim.step(ctrl)["ctrl_saturated"] == 1
    # and says so on every step until a decision finds otherwise
    assert ctrl.at_floor and all(sim.step(ctrl)["ctrl_at_floor"] == 1 for _ in range(7))
    sim.a, sim.b = A / 100, B / 100  # the scene got cheap: under the band, it refines
    stats = sim.run(ctrl, 200)
    assert not ctrl.at_floor and stats[-1]["ctrl_at_floor"] == 0
    assert sim.slod.max_cluster_size < 3 or sim.slod.max_breadth < 4.0


def test_breadth_raised_when_size_stops_helping():
    # clusters are capped by breadth (cap = 2 B^3 particles): raising K past 2 does nothing
    sim = PlantSim(SLODParams(max_cluster_size=1, max_breadth=1.0), N, A, B, breadth_cap=2.0)
    ctrl = FrameRateController(TARGET_FPS, window=10, mode="step", patience=2)
    stats = sim.run(ctrl, 1500)
    hist = ctrl.history
    first_breadth = next(i for i, h in enumerate(hist) if h["settings"]["background"][1] > 1.0)
    # the size changes just before it gained nothing (same mean frame time), `patience` times
    stale = [h["mean_frame_time"] for h in hist[first_breadth - 2:first_breadth + 1]]
    assert stale[0] == pytest.approx(stale[1]) and stale[1] == pytest.approx(stale[2])
    assert hist[0]["mean_frame_time"] > 1.5 * hist[1]["mean_frame_time"]  # K 1 -> 2 helped
    assert all(h["settings"]["background"][1] == 1.0 for h in hist[:first_breadth])
    # the breadth got the cost under budget; this plant is too granular for +-10%
    # (cap jumps 3 -> 7 particles per cluster between two breadth steps), so say so
    ft = frame_times(stats)
    assert np.all(ft[-300:] <= 1.0 / TARGET_FPS * 1.05)
    assert len([h for h in hist if h["step"] > 1200]) == 0


class _Sizes:
    """What the controller reads of a cluster index: every cluster's size and region."""

    def __init__(self, sizes):
        self.sizes = np.asarray(sizes)
        self.region = np.zeros(len(self.sizes), dtype=np.int64)
        self.n_clusters = len(self.sizes)


class IndexedPlantSim(PlantSim):
    """A plant that also shows its clusters: ceil(n / min(K, cap(B))) of them, each holding
    min(K, cap(B)) particles (the last one the rest)."""

    @property
    def clusters(self):
        n = self.n(self.step_count) if callable(self.n) else self.n
        p = self.params()["background"]
        per = min(p.max_cluster_size, max(1, int(self.breadth_cap * p.max_breadth ** 3)))
        full, rest = divmod(n, per)
        return _Sizes([per] * full + ([rest] if rest else []))


def test_size_that_does_not_bind_is_passed_over_for_the_breadth():
    # clusters hold at most 2 B^3 particles: from K = 8 on no cluster holds a quarter of
    # K, so the size cannot be what limits them. With the index in view the controller
    # widens the breadth there, and the size stays; without it, only after `patience`
    # size steps that gained nothing (K = 3 + 10: the step to K = 3, the last that helped,
    # is not counted)
    def first_breadth(sim):
        ctrl = FrameRateController(TARGET_FPS, window=5, mode="step", patience=10)
        sim.run(ctrl, 400)
        i = next(i for i, h in enumerate(ctrl.history)
                 if h["settings"]["background"][1] > 1.0)
        return ctrl.history, i

    hist, i = first_breadth(IndexedPlantSim(SLODParams(max_cluster_size=1, max_breadth=1.0),
                                            N, A, B, breadth_cap=2.0))
    assert hist[i - 1]["settings"]["background"][0] == 8
    assert hist[i]["settings"]["background"][0] == 8
    assert hist[i]["idle_sizes"] == ["background"]
    assert all(h["idle_sizes"] == [] for h in hist[:i - 1])
    hist, i = first_breadth(PlantSim(SLODParams(max_cluster_size=1, max_breadth=1.0),
                                     N, A, B, breadth_cap=2.0))
    assert hist[i - 1]["settings"]["background"][0] == 13
    assert all(h["idle_sizes"] == [] for h in hist)


def test_breadth_that_does_not_bind_sends_refinements_to_the_size():
    # the plant's cost follows the size alone (no breadth cap); it starts too fast at a
    # coarse size and a wide breadth. One breadth narrowing that buys nothing, then the
    # size is refined; the breadth is not walked down to its bound for nothing
    fast = 1e-5 * N / 200 + B * N           # K = 200: 2.5 ms
    target = 1e-5 * N / 100 + B * N         # K = 100: 3.0 ms
    assert fast < 0.9 * target
    sim = PlantSim(SLODParams(max_cluster_size=200, max_breadth=4.0), N, 1e-5, B)
    ctrl = FrameRateController(1.0 / target, window=10, mode="proportional",
                               bounds={"max_cluster_size": (1, 200),
                                       "max_breadth": (1.0, 4.0)})
    stats = sim.run(ctrl, 400)
    down = [h for h in ctrl.history if h["direction"] < 0]
    assert [h["stage"] for h in down[:2]] == ["breadth", "size"]
    assert all(h["stage"] == "size" for h in down[1:])
    assert sim.slod.max_breadth > 3.0  # one narrowing, not the walk to 1.0
    late = frame_times(stats)[-100:] / target
    assert abs(np.median(late) - 1.0) <= 0.10


def test_size_refinement_leaves_coarsened_full_detail_regions_to_their_stage():
    # a full-detail source of 30 % costs 30 ms alone, over the 20 ms budget; with the
    # tests held and the breadth fixed, the source is coarsened to K = 4 (stage 4), which
    # leaves the frame at 0.91 of the budget, and K = 2 was measured too slow. The
    # background's size (204, capped at 8 by its breadth) is then refined by the law's
    # steps; the source keeps a size of its level (the size law would take it to 1)
    bg = SLODParams(max_cluster_size=1, max_breadth=0.5)
    rs = RegionSet(bg, [Region(Box([0.0, 0.0, 0.0], 1.0), full_detail(bg), "source")])
    sim = PlantSim(rs, N, A, B, shares={"background": 0.7, "source": 0.3}, breadth_cap=64.0)
    ctrl = FrameRateController(TARGET_FPS, window=10, mode="proportional", detail_floor=8,
                               relax=False, bounds={"max_cluster_size": (1, 256),
                                                    "max_breadth": (0.5, 0.5)})
    stats = sim.run(ctrl, 600)
    assert {s["ctrl_max_cluster_size.source"] for s in stats} <= {1, 2, 4, 8}
    assert all(h["settings"]["source"][0] in (1, 2, 4, 8) for h in ctrl.history)
    down = [h for h in ctrl.history if h["direction"] < 0]
    assert down and all(h["stage"] == "size" for h in down)
    sizes = [h["settings"]["background"][0] for h in down]
    assert sizes[0] < 200 and sizes[-1] < 8  # the law's steps, down to where it binds
    late = frame_times(stats)[-50:] * TARGET_FPS
    assert 0.95 <= np.median(late) <= 1.05


class DriftingPlant(PlantSim):
    """A plant whose cost per body drifts with the scene, not with the settings: ``A``,
    then 1.15 ``A`` from step 200, then 0.85 ``A`` from step 300."""

    def step(self, ctrl):
        s = self.step_count + 1
        self.a = A * (1.0 if s < 200 else 1.15 if s < 300 else 0.85)
        return super().step(ctrl)


def test_memory_follows_the_scene_cost_measured_at_an_unchanged_setting():
    # at 1e5 particles a*n/K meets the budget at K = 50, then 57.5, then 42.5. The sizes
    # measured too slow while the scene was dearer (50 and 53 from step 200) must not block
    # the refinement once it is cheaper: the same setting measured twice in a row says by
    # how much the scene's cost moved, and the memory moves with it
    n = 100_000
    sim = DriftingPlant(SLODParams(max_cluster_size=100, max_breadth=1.0), n, A, 0.0)
    ctrl = FrameRateController(TARGET_FPS, window=10, mode="proportional")
    stats = sim.run(ctrl, 700)
    late = frame_times(stats)[-150:] * TARGET_FPS
    assert abs(np.median(late) - 1.0) <= 0.05
    assert 40 <= sim.slod.max_cluster_size < 50
    dearer = [h["settings"]["background"][0] for h in ctrl.history if 200 <= h["step"] < 300]
    assert dearer and min(dearer) > 50  # the sizes that were too slow in the dear phase


class EdgePlant(PlantSim):
    """0.83 of the budget from K = 850 up, 1.08 below: clusters regroup at K = 850."""

    def step(self, ctrl):
        self.step_count += 1
        ft = (0.83 if self.slod.max_cluster_size >= 850 else 1.08) / TARGET_FPS
        stats = {"step": self.step_count, "wall_time": ft, "n_particles": self.n}
        ctrl(self, stats)
        return stats


def test_refinement_measured_too_slow_is_retried_with_a_fraction_of_the_step():
    # 1000 -> 830 is too slow, back to 896; the law's next step (744) and half of it (816)
    # were measured too slow (830), a quarter of it (855) was not: it is taken, where the
    # controller would otherwise step by one size (895)
    sim = EdgePlant(SLODParams(max_cluster_size=1000, max_breadth=1.0), N, 0.0)
    ctrl = FrameRateController(TARGET_FPS, window=10, mode="proportional",
                               bounds={"max_cluster_size": (1, 1000),
                                       "max_breadth": (1.0, 1.0)})
    sim.run(ctrl, 60)
    sizes = [h["settings"]["background"][0] for h in ctrl.history]
    assert sizes[:3] == [830, 896, 855]


def test_regions_all_leaves_full_detail_regions_alone_and_respects_bounds():
    coarse = SLODParams(max_cluster_size=1, max_breadth=1.0)
    rs = RegionSet(coarse, [
        Region(Box([0.0, 0.0, 0.0], 1.0), full_detail(coarse), "emitter"),
        Region(Box([5.0, 0.0, 0.0], 1.0), dataclasses.replace(coarse, max_cluster_size=2), "mid"),
    ])
    shares = {"background": 0.6, "emitter": 0.05, "mid": 0.35}
    sim = PlantSim(rs, N, A, B, shares=shares)
    ctrl = FrameRateController(TARGET_FPS, window=10, mode="proportional",
                               region_bounds={"mid": {"max_cluster_size": (1, 4)}})
    v0 = rs.version
    stats = sim.run(ctrl, 500)
    assert sim.slod is rs and rs.version > v0  # changed in place, reassigned
    assert rs.params_of("emitter").max_cluster_size == 1
    assert 1 <= rs.params_of("mid").max_cluster_size <= 4
    assert rs.params_of("background").max_cluster_size > 1
    last = stats[-1]
    assert last["ctrl_max_cluster_size.emitter"] == 1
    assert last["ctrl_max_cluster_size.mid"] == rs.params_of("mid").max_cluster_size
    m = response_metrics(frame_times(stats), 1.0 / TARGET_FPS, tol=0.10)
    assert m["settling_step"] is not None


def test_single_region_control_touches_only_that_region():
    p = SLODParams(max_cluster_size=1, max_breadth=1.0)
    rs = RegionSet(p, [Region(Box([0.0, 0.0, 0.0], 1.0), dataclasses.replace(p), "r")])
    sim = PlantSim(rs, N, A, B, shares={"background": 0.1, "r": 0.9})
    ctrl = FrameRateController(TARGET_FPS, region="r",
                               region_bounds={"r": {"max_cluster_size": (1, 100)}})
    sim.run(ctrl, 300)
    assert rs.background.max_cluster_size == 1 and rs["r"].params.max_cluster_size > 1
    assert set(ctrl.settings) == {"r"}


def test_stats_entries_and_no_change_in_band():
    target = 1.0 / TARGET_FPS
    sim = PlantSim(SLODParams(max_cluster_size=4, max_breadth=1.0), N, target * 4 / N, 0.0)
    ctrl = FrameRateController(TARGET_FPS, window=3)
    stats = sim.run(ctrl, 50)
    s = stats[-1]
    assert s["target_frame_time"] == target
    assert s["ctrl_mean_frame_time"] == pytest.approx(target)
    assert s["ctrl_max_cluster_size"] == 4 and s["ctrl_changed"] == 0
    assert ctrl.n_changes == 0 and sim.assignments == 1


def test_response_metrics_on_a_hand_built_series():
    target = 1.0
    ft = np.array([5.0, 3.0, 1.5, 0.85, 0.95, 1.05, 1.0, 1.0, 0.98])
    m = response_metrics(ft, target, tol=0.10)
    assert m["settling_step"] == 4          # 0.85 is the last frame outside +-10%
    assert m["overshoot"] == pytest.approx(0.15)
    assert m["median_ratio"] == pytest.approx(1.0)
    assert response_metrics([2.0, 2.0], 1.0)["settling_step"] is None
    assert response_metrics([1.0, 1.0], 1.0)["settling_step"] == 0


@pytest.mark.parametrize("kwargs", [
    {"target_fps": 0.0}, {"target_fps": -30.0}, {"target_fps": math.nan},
    {"target_fps": 30.0, "window": 0}, {"target_fps": 30.0, "mode": "bang-bang"},
    {"target_fps": 30.0, "hysteresis": 1.0}, {"target_fps": 30.0, "hysteresis": -0.1},
    {"target_fps": 30.0, "bounds": {"max_cluster_size": (8, 2)}},
    {"target_fps": 30.0, "bounds": {"max_breadth": (0.0, 2.0)}},
    {"target_fps": 30.0, "bounds": {"size": (1, 2)}},
    {"target_fps": 30.0, "breadth_factor": 1.0},
])
def test_bad_controller_arguments(kwargs):
    with pytest.raises(ValueError):
        FrameRateController(**kwargs)


def test_bad_types_and_bad_use():
    with pytest.raises(TypeError):
        FrameRateController("30")
    with pytest.raises(TypeError):
        FrameRateController(30.0, bounds={"max_cluster_size": 4})
    ctrl = FrameRateController(30.0)
    sim = PlantSim(None, N, A)
    with pytest.raises(ValueError, match="SLOD"):
        ctrl(sim, {"wall_time": 0.01})
    sim = PlantSim(SLODParams(max_cluster_size=8, max_breadth=1.0), N, A)
    with pytest.raises(ValueError, match="wall_time"):
        ctrl(sim, {"wall_time": math.nan})
    rs = RegionSet(SLODParams(max_cluster_size=8, max_breadth=1.0))
    with pytest.raises(ValueError, match="nowhere"):
        FrameRateController(30.0, region="nowhere")(PlantSim(rs, N, A), {"wall_time": 0.01})
    with pytest.raises(ValueError):
        response_metrics([1.0, math.nan], 1.0)


def test_with_the_real_slod_layer_no_limit_cycle_on_a_granular_plant():
    # real Simulation + SLODLayer + CostModelClock. Cluster sizes are granular here (clusters
    # of 4 merge pairwise only once K reaches 8: K = 7 costs +29%, K = 8 -25% of the target),
    # so +-10% is out of reach; the controller must settle on the setting under budget and stay.
    from slodpy.particles import ParticleSet
    from slodpy.simulation import CostModelClock, Simulation

    rng = np.random.default_rng(1)
    n = 3000
    pos = rng.uniform(0.0, 2.0, (n, 3))
    vel = np.tile([1.0, 0.0, 0.0], (n, 1)) + 0.01 * rng.standard_normal((n, 3))
    clock = CostModelClock(a=1e-5, b=2e-7)
    sim = Simulation(ParticleSet(pos, vel), dt=0.01, clock=clock,
                     slod=SLODParams(max_cluster_size=1, max_breadth=1.0))
    full = (1e-5 + 2e-7) * n
    ctrl = FrameRateController(5.0 / full, window=10, mode="step")
    sim.add_hook(ctrl)
    stats = sim.run(300, progress=False)
    assert stats[0]["wall_time"] == pytest.approx(full)
    assert [h for h in ctrl.history if h["step"] > 150] == []
    assert stats[-1]["wall_time"] <= full / 5 * (1 + ctrl.hysteresis)
    assert stats[-1]["ctrl_max_cluster_size"] == sim.slod.max_cluster_size > 1
    p = sim.particles
    sim.clusters.check(p.pos, p.vel, p.mass)  # the core's invariants hold after the changes


def test_smoke_scene_five_times_over_budget_is_held_within_ten_percent():
    """The issue's check on a real scene: the smoke's dynamics, the real SLOD layer, and a
    cost-model clock (seconds = 1e-5 x bodies stepped) that makes full detail 5x over budget.

    Stated bounds: settled (inside +-10% for good) by step 260 of 400, overshoot below
    the target at most 10%, and every frame after settling within +-10%.
    """
    import slodpy
    from slodpy.slod import response_metrics

    n = 4000
    sim = slodpy.scenes.build("smoke", n=n, seed=0, prefill=True)
    sim.emitters.clear()  # a fixed population: the plant is the clustering alone
    sim.particles.set_lifetime(np.inf)
    sim.clock = slodpy.CostModelClock(a=1e-5)
    sim.slod = SLODParams(4, 0.3, velocity_ratio=0.3, relative_angle=60.0, rest_speed=0.1)
    target = 1e-5 * n / 5
    ctrl = FrameRateController(1.0 / target, window=10, mode="proportional")
    sim.add_hook(ctrl)
    stats = sim.run(400, progress=False)
    wall = np.array([s["wall_time"] for s in stats])
    assert wall[0] >= 2.5 * target  # it starts far over budget
    m = response_metrics(wall, target, tol=0.1)
    assert m["settling_step"] <= 260
    assert m["overshoot"] <= 0.10
    after = wall[m["settling_step"]:] / target
    assert np.all(np.abs(after - 1.0) <= 0.10)
    p = sim.particles
    sim.clusters.check(p.pos, p.vel, p.mass)


# -- stages 3 and 4: secondary tests, then full-detail regions -----------------------------
class SecondaryTestsPlant(PlantSim):
    """A plant whose clusters are also limited by the secondary tests and a breadth cap.

    Effective cluster size of a region: min(K, breadth_cap * B**3, test_cap(r, angle)),
    test_cap = 4 * (angle / 15) * (0.8 / r): looser tests let larger clusters form
    (continuous: bodies = n_r / k with k real, so a setting in the band exists).
    """

    def entities(self, n):
        total = 0
        for name, p in self.params().items():
            k = min(p.max_cluster_size, self.breadth_cap * p.max_breadth ** 3)
            cap = 4.0 * (p.relative_angle / 15.0) * (0.8 / p.velocity_ratio)
            total += n * self.shares[name] / max(1.0, min(k, cap))
        return total


def _tests_plant(n, seed=0, noise=0.0, source=0.1):
    bg = SLODParams(max_cluster_size=8, max_breadth=0.5, velocity_ratio=0.8,
                    relative_angle=15.0)
    rs = RegionSet(bg, [Region(Box([0.0, 0.0, 0.0], 1.0), full_detail(bg), "source")])
    return SecondaryTestsPlant(rs, n, A, B, shares={"background": 1.0 - source, "source": source},
                      breadth_cap=64.0, noise=noise, seed=seed), rs


def _stage_run(n, steps=900, source=0.1, **kw):
    sim, rs = _tests_plant(n, source=source, **kw)
    ctrl = FrameRateController(TARGET_FPS, window=10, mode="proportional", detail_floor=8,
                               bounds={"max_cluster_size": (1, 256),
                                       "max_breadth": (0.5, 1.0)})
    return sim, rs, ctrl, sim.run(ctrl, steps)


def _coarsening_stages(ctrl):
    return [h["stage"] for h in ctrl.history if h["direction"] > 0]


def test_relaxes_the_tests_after_size_and_breadth_and_leaves_full_detail_alone():
    # start: 2250 (background, tests cap 4) + 1000 (source) bodies = 34.5 ms against 20 ms.
    # Size and breadth alone do nothing (the tests cap the clusters): the tests must be
    # relaxed, and that is enough, so the full-detail source is never coarsened.
    sim, rs, ctrl, stats = _stage_run(N)
    m = response_metrics(frame_times(stats), 1.0 / TARGET_FPS, tol=0.10)
    assert m["settling_step"] is not None and m["settling_step"] <= 400
    # one relaxation level is a discrete step (here 22.7 -> 18.0 ms, past the band's lower
    # edge), so the overshoot is that of one level, not of a proportional move
    assert m["overshoot"] <= 0.12
    assert abs(m["median_ratio"] - 1.0) <= 0.10 and m["p95_ratio"] <= 1.10
    stages = _coarsening_stages(ctrl)
    assert "tests" in stages and "detail" not in stages
    first = stages.index("tests")
    # the tests were relaxed only once size and breadth were at their bounds
    assert ctrl.history[first]["settings"]["background"] == (256, 1.0)
    assert rs.params_of("source").max_cluster_size == 1
    bg = rs.background
    assert 0.1 <= bg.velocity_ratio < 0.8 and 15.0 < bg.relative_angle <= 90.0


@pytest.mark.parametrize("mode", ["proportional", "step"])
def test_breadth_that_does_not_bind_is_widened_ever_faster_to_its_bound(mode):
    # on this plant the tests cap the clusters: a widening buys nothing. Far over the
    # budget (34.5 ms against 20), each widening after one that bought nothing is the
    # square of the one before, up to the bound (16x here); under the paper's step law
    # each widening is one breadth factor
    sim, rs = _tests_plant(N)
    ctrl = FrameRateController(TARGET_FPS, window=10, mode=mode,
                               bounds={"max_cluster_size": (1, 256), "max_breadth": (0.5, 8.0)})
    sim.run(ctrl, 600)
    widen = [h["settings"]["background"][1] for h in ctrl.history
             if h["direction"] > 0 and h["stage"] == "breadth"]
    assert widen and widen[-1] == 8.0
    if mode == "step":
        assert len(widen) >= 12  # 1.25 ** 12 < 16
        steps = np.array(widen[1:]) / np.array(widen[:-1])
        assert np.all(steps <= 1.25 + 1e-12)
    else:
        # the first after the sizes is not judged; from the second on each factor is the
        # square of the one before (the last one cut at the bound)
        factors = np.array(widen[1:]) / np.array(widen[:-1])
        assert len(widen) <= 6
        assert np.all(factors[2:-1] == pytest.approx(factors[1:-2] ** 2, rel=1e-9))
        assert factors[-1] <= factors[-2] ** 2 * (1 + 1e-9)


class SpreadingPlant(PlantSim):
    """Clusters that spread, as affine ones do: at a fixed setting the bodies grow by
    ``growth`` per step (splits), and a change of the limits takes effect gradually, with
    a lag of ``lag`` steps (clusters regroup only as they are reinserted)."""

    def __init__(self, *args, growth=0.02, lag=20.0, **kw):
        super().__init__(*args, **kw)
        self.growth, self.lag, self.cap_now = growth, lag, None

    def entities(self, n):
        p = self.params()["background"]
        cap = min(p.max_cluster_size, self.breadth_cap * p.max_breadth ** 3)
        if self.cap_now is None:
            self.cap_now = cap
        self.cap_now += (cap - self.cap_now) / self.lag
        return n / max(1.0, self.cap_now) * (1.0 + self.growth * self.step_count)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_widening_a_growing_plant_hides_is_not_thrown_to_the_bound(seed):
    # the size is at its bound, the breadth binds, and the bodies grow between decisions:
    # a widening that helped can look as if it bought nothing while the frame is far over.
    # Escalating widenings stay near the budget; a jump to the bound (4x the breadth, a
    # 64th of the bodies) would drop the frame to a fraction of it (seed 0 did: 0.24x)
    sim = SpreadingPlant(SLODParams(max_cluster_size=2048, max_breadth=1.0), 30_000, A,
                         breadth_cap=8.0, noise=0.05, seed=seed)
    ctrl = FrameRateController(TARGET_FPS, window=10, mode="proportional",
                               bounds={"max_cluster_size": (1, 2048), "max_breadth": (0.5, 4.0)})
    ft = frame_times(sim.run(ctrl, 300)) * TARGET_FPS
    assert ft[0] > 1.25  # it starts far over budget
    assert ft[50:].min() >= 0.5
    assert np.percentile(ft[150:], 95) <= 1.3 and abs(np.median(ft[150:]) - 1.0) <= 0.1


def test_coarsens_full_detail_regions_last_down_to_the_floor_and_settles():
    # a full-detail source of 30 % costs 30 ms alone, over the 20 ms budget: after the tests
    # are at their loosest the source is coarsened (K = 2), then the rest refined back
    sim, rs, ctrl, stats = _stage_run(N, source=0.3)
    m = response_metrics(frame_times(stats), 1.0 / TARGET_FPS, tol=0.10)
    assert m["settling_step"] is not None and m["settling_step"] <= 400
    assert m["overshoot"] <= 0.10
    assert abs(m["median_ratio"] - 1.0) <= 0.10 and m["p95_ratio"] <= 1.10
    stages = _coarsening_stages(ctrl)
    assert "detail" in stages
    first_detail = stages.index("detail")
    assert "tests" in stages[:first_detail]
    up = [h for h in ctrl.history if h["direction"] > 0]
    assert up[first_detail]["relax_level"] == ctrl.relax_levels  # tests at their loosest
    assert 1 < rs.params_of("source").max_cluster_size <= 8
    assert stats[-1]["ctrl_detail_level"] >= 1
    assert [h for h in ctrl.history if h["step"] > 450] == []  # holds still once settled


def test_refines_in_reverse_order_when_the_load_drops():
    # 10 000 particles, then 2 000 from step 300: far too fast; the source's detail is
    # given back first, then the tests, then the breadth
    sim, rs, ctrl, stats = _stage_run(lambda step: N if step < 300 else N // 5, steps=1000,
                                      source=0.3)
    down = [h for h in ctrl.history if h["step"] >= 300 and h["direction"] < 0]
    stages = [h["stage"] for h in down]
    assert stages and stages[0] == "detail"
    order = [STAGES.index(st) for st in stages]
    assert order == sorted(order, reverse=True)  # never back to a later stage
    assert rs.params_of("source").max_cluster_size == 1
    assert rs.background.velocity_ratio == 0.8 and rs.background.relative_angle == 15.0


def test_stages_are_deterministic_under_the_same_plant():
    a = _stage_run(N, steps=400, noise=0.03, seed=3)[2].history
    b = _stage_run(N, steps=400, noise=0.03, seed=3)[2].history
    assert a == b and len(a) > 3


def test_no_relaxation_and_no_detail_floor_by_request():
    sim, rs = _tests_plant(N)
    ctrl = FrameRateController(TARGET_FPS, window=10, mode="proportional", relax=False,
                               bounds={"max_cluster_size": (1, 256),
                                       "max_breadth": (0.5, 1.0)})
    stats = sim.run(ctrl, 300)
    assert rs.background.velocity_ratio == 0.8 and rs.background.relative_angle == 15.0
    assert rs.params_of("source").max_cluster_size == 1
    assert stats[-1]["ctrl_saturated"] == 1  # it says it cannot reach the budget


@pytest.mark.parametrize("kwargs", [{"relax": {"speed": 0.1}}, {"relax": {"velocity_ratio": 0}},
                                    {"relax": {"relative_angle": 200}}, {"relax_levels": 0},
                                    {"detail_floor": 0}])
def test_bad_relaxation_arguments(kwargs):
    with pytest.raises(ValueError):
        FrameRateController(30.0, **kwargs)
    with pytest.raises(TypeError):
        FrameRateController(30.0, relax=[0.1, 90])


def test_real_layer_under_cost_model_clock_relaxes_the_tests_deterministically():
    """The smoke's dynamics and the real SLOD layer with tests so tight (ratio 0.95,
    2 degrees) that size and breadth alone cannot reach the budget: the controller must
    relax the tests (only once the breadth is at its bound and the size at its bound or
    not binding), then it holds the budget; two runs make the same decisions."""
    import slodpy

    def run():
        n = 3000
        sim = slodpy.scenes.build("smoke", n=n, seed=0, prefill=True)
        sim.emitters.clear()
        sim.particles.set_lifetime(np.inf)
        sim.clock = slodpy.CostModelClock(a=1e-5)
        sim.slod = SLODParams(8, 0.3, velocity_ratio=0.95, relative_angle=2.0, rest_speed=0.0)
        target = 1e-5 * n / 4
        ctrl = FrameRateController(1.0 / target, window=10, mode="proportional",
                                   bounds={"max_cluster_size": (1, 512),
                                           "max_breadth": (0.3, 2.0)})
        sim.add_hook(ctrl)
        return sim, ctrl, sim.run(300, progress=False), target

    sim, ctrl, stats, target = run()
    up = [h for h in ctrl.history if h["direction"] > 0]
    first = next(i for i, h in enumerate(up) if h["stage"] == "tests")
    assert all(h["stage"] in ("size", "breadth") for h in up[:first])
    k, b = up[first - 1]["settings"]["background"]
    assert b == 2.0  # the breadth at its bound
    # and the size at its bound, or not binding: no cluster holds a quarter of it, which
    # the index confirms now (the tests still bind at this size)
    assert k == 512 or up[first]["idle_sizes"] == ["background"]
    assert k < 512  # with tests this tight the size never binds: it was not grown to 512
    wall = np.array([s["wall_time"] for s in stats])
    assert wall[0] > 2.0 * target
    late = wall[-50:] / target
    assert abs(np.median(late) - 1.0) <= 0.10 and late.max() <= 1.10
    assert sim.slod.velocity_ratio < 0.95 and sim.slod.relative_angle > 2.0
    assert run()[1].history == ctrl.history
    p = sim.particles
    sim.clusters.check(p.pos, p.vel, p.mass)


# -- stage 5: the members' motion ----------------------------------------------------------
class MotionPlant(SecondaryTestsPlant):
    """:class:`SecondaryTestsPlant` plus the members' pass: per particle, by motion mode."""

    MOTION_COST = {"affine": 1.5e-6, "drift": 0.6e-6, "rigid": 0.2e-6}

    def step(self, ctrl):
        n = self.n(self.step_count + 1) if callable(self.n) else self.n
        extra = self.MOTION_COST[self.params()["background"].motion] * n

        def hook(sim, st):  # the pass's cost joins the frame before the controller sees it
            st["wall_time"] += extra
            ctrl(sim, st)

        return super().step(hook)


def _motion_run(n, steps=900, motion_floor="rigid"):
    bg = SLODParams(max_cluster_size=8, max_breadth=0.5, velocity_ratio=0.8,
                    relative_angle=15.0, motion="affine")
    rs = RegionSet(bg, [Region(Box([0.0, 0.0, 0.0], 1.0), full_detail(bg), "source")])
    sim = MotionPlant(rs, n, A, B, shares={"background": 0.7, "source": 0.3},
                      breadth_cap=64.0)
    ctrl = FrameRateController(TARGET_FPS, window=10, mode="proportional", detail_floor=8,
                               motion_floor=motion_floor,
                               bounds={"max_cluster_size": (1, 256), "max_breadth": (0.5, 1.0)})
    return sim, rs, ctrl, sim.run(ctrl, steps)


def test_makes_the_motion_cheaper_last_and_only_as_far_as_needed():
    # at the loosest tests and the source at K = 8 the affine pass (15 ms) keeps the frame
    # over the 20 ms budget; drift (6 ms) is enough, so it never goes to rigid
    sim, rs, ctrl, stats = _motion_run(N)
    stages = _coarsening_stages(ctrl)
    assert "motion" in stages
    up = [h for h in ctrl.history if h["direction"] > 0]
    first = up[stages.index("motion")]
    assert first["detail_level"] == 3 and first["relax_level"] == ctrl.relax_levels
    assert rs.background.motion == "drift" and stats[-1]["ctrl_motion_level"] == 1
    m = response_metrics(frame_times(stats), 1.0 / TARGET_FPS, tol=0.10)
    assert m["settling_step"] is not None
    assert abs(m["median_ratio"] - 1.0) <= 0.10 and m["p95_ratio"] <= 1.10
    # without the stage the same plant cannot reach the budget
    _, rs0, ctrl0, stats0 = _motion_run(N, motion_floor=None)
    assert rs0.background.motion == "affine"
    assert "motion" not in _coarsening_stages(ctrl0)
    assert response_metrics(frame_times(stats0), 1.0 / TARGET_FPS)["median_ratio"] > 1.05


def test_gives_the_motion_back_first_when_the_load_drops():
    sim, rs, ctrl, stats = _motion_run(lambda step: N if step < 400 else N // 5, steps=1100)
    down = [h for h in ctrl.history if h["step"] >= 400 and h["direction"] < 0]
    assert down and down[0]["stage"] == "motion"
    order = [STAGES.index(h["stage"]) for h in down]
    assert order == sorted(order, reverse=True)
    assert rs.background.motion == "affine"


def test_motion_floor_is_validated():
    with pytest.raises(ValueError, match="motion_floor"):
        FrameRateController(TARGET_FPS, motion_floor="affine")
    with pytest.raises(ValueError, match="motion_floor"):
        FrameRateController(TARGET_FPS, motion_floor="frozen")


def test_relaxes_and_gives_back_tests_that_do_not_bind_all_at_once():
    # PlantSim ignores the secondary tests: once a level relaxed is seen to buy nothing,
    # the rest are relaxed in one change; once a level given back is seen to cost
    # nothing, the rest come back in one change
    bg = SLODParams(max_cluster_size=8, max_breadth=0.5, velocity_ratio=0.8,
                    relative_angle=15.0)
    rs = RegionSet(bg, [Region(Box([0.0, 0.0, 0.0], 1.0), full_detail(bg), "source")])
    sim = PlantSim(rs, lambda step: N if step < 400 else N // 5, A, B,
                   shares={"background": 0.7, "source": 0.3}, breadth_cap=64.0)
    ctrl = FrameRateController(TARGET_FPS, window=10, mode="proportional", detail_floor=8,
                               bounds={"max_cluster_size": (1, 256), "max_breadth": (0.5, 1.0)})
    sim.run(ctrl, 1100)
    up = [h for h in ctrl.history if h["direction"] > 0 and h["stage"] == "tests"]
    down = [h for h in ctrl.history if h["direction"] < 0 and h["stage"] == "tests"]
    assert [h["relax_level"] for h in up] == [1, ctrl.relax_levels]
    assert [h["relax_level"] for h in down] == [ctrl.relax_levels - 1, 0]
    assert rs.background.velocity_ratio == 0.8 and rs.background.relative_angle == 15.0


def test_coarsens_the_full_detail_regions_by_as_many_doublings_as_needed():
    # the source holds 90 % of the particles at full detail: at the loosest tests the
    # frame is over four times the budget, so stage 4 jumps more than one doubling at
    # once (proportional law), one at a time under the step law
    sim, rs, ctrl, stats = _stage_run(N, source=0.9)
    ups = [h["detail_level"] for h in ctrl.history if h["direction"] > 0
           and h["stage"] == "detail"]
    assert ups and ups[0] >= 2
    bg = SLODParams(max_cluster_size=8, max_breadth=0.5, velocity_ratio=0.8,
                    relative_angle=15.0)
    rs2 = RegionSet(bg, [Region(Box([0.0, 0.0, 0.0], 1.0), full_detail(bg), "source")])
    sim2 = SecondaryTestsPlant(rs2, N, A, B, shares={"background": 0.1, "source": 0.9},
                               breadth_cap=64.0)
    ctrl2 = FrameRateController(TARGET_FPS, window=10, mode="step", detail_floor=8,
                                bounds={"max_cluster_size": (1, 256),
                                        "max_breadth": (0.5, 1.0)})
    sim2.run(ctrl2, 1500)
    before, steps = 0, []
    for h in ctrl2.history:
        if h["direction"] > 0 and h["stage"] == "detail":
            steps.append(h["detail_level"] - before)
        before = h["detail_level"]
    assert steps and all(st == 1 for st in steps)


@pytest.mark.parametrize("jump, answered_within", [(1.5, 10), (1.18, None)])
def test_a_scene_far_over_budget_is_answered_whatever_the_back_off(jump, answered_within):
    # settled; at step 195 the state a reversal leaves (the window emptied, the back-off
    # at its longest: 8 windows); at step 200 the scene grows dearer. Far over (1.5x: more
    # than four dead bands) the first full window decides; near the band (1.18x of a
    # frame at 0.93x the target: 1.10x) the back-off still holds the decision back
    # (it damps a limit cycle)
    def n(step):
        return N if step <= 200 else int(round(jump * N))

    sim = PlantSim(SLODParams(max_cluster_size=1, max_breadth=1.0), n, A, B)
    ctrl = FrameRateController(TARGET_FPS, window=10, mode="proportional",
                               region_bounds={"background": {"max_cluster_size": (1, 256)}})
    for step in range(1, 321):
        if step == 195:
            assert [h for h in ctrl.history if h["step"] > 100] == []  # settled
            ctrl._frames.clear()
            ctrl._n_frames.clear()
            ctrl._since_change = 0
            ctrl._backoff = ctrl.max_backoff
        sim.step(ctrl)
    after = [h["step"] for h in ctrl.history if h["step"] > 195]
    assert after
    if answered_within is not None:
        assert after[0] <= 200 + answered_within
    else:
        assert after[0] >= 194 + ctrl.max_backoff * ctrl.window  # 80 frames from step 195
