"""The error-budget controller: its residual estimate, its calibration and its control."""

import numpy as np
import pytest

from slodpy import scenes
from slodpy.forces import Gravity, Turbulence
from slodpy.particles import ParticleSet
from slodpy.simulation import CostModelClock, Simulation
from slodpy.slod import FrameRateController, SLODParams
from slodpy.slod.error_budget import ErrorBudgetController, calibrate, linearisation_residual


def _cloud(forces, motion, n=3000, seed=0):
    rng = np.random.default_rng(seed)
    pos = rng.uniform(0.0, 2.0, (n, 3))
    vel = np.tile([0.3, 0.0, 0.0], (n, 1))
    sim = Simulation(ParticleSet(pos, vel), forces=forces, dt=0.02,
                     slod=SLODParams(64, 0.5, motion=motion))
    sim.step()
    return sim


def test_uniform_field_leaves_no_residual():
    for motion in ("rigid", "affine"):
        sim = _cloud([Gravity()], motion)
        r = linearisation_residual(sim)
        assert r["n_sampled"] > 0 and r["residual"] == pytest.approx(0.0, abs=1e-12)


def test_residual_matches_a_brute_force_recomputation_and_affine_is_smaller():
    turb = Turbulence(2.0, scale=1.5, octaves=2, seed=3)
    out = {}
    for motion in ("rigid", "affine"):
        sim = _cloud([turb], motion)
        r = linearisation_residual(sim, n_sample=10**6)  # every clustered member
        idx, p = sim.clusters, sim.particles
        lab = idx.labels
        rows = np.flatnonzero(idx.sizes[lab] > 1)
        k = lab[rows]
        x, v, m = p.pos[rows], p.vel[rows], p.mass[rows]
        cx, cv = idx.com_pos[k], idx.com_vel[k]
        a = turb.acceleration(x, v, m, sim.t) if hasattr(turb, "acceleration") else None
        if a is None:
            a = sim.engine.general_acceleration(x, v, m, sim.t)
        given = sim.engine.general_acceleration(cx, cv, m, sim.t)
        if motion == "affine":
            jx, _, _ = sim.engine.jacobian(cx, cv, m, sim.t)
            given = given + np.einsum("nij,nj->ni", jx, x - cx)
        assert r["residual"] == pytest.approx(np.linalg.norm(a - given, axis=1).mean(),
                                              rel=1e-9)
        out[motion] = r["residual"]
    assert 0 < out["affine"] < out["rigid"]


def test_refuses_nbody_forces_and_full_detail():
    sim = scenes.build("galaxy", n=200, seed=0)
    sim.slod = SLODParams(8, 1.0)
    sim.step()
    with pytest.raises(ValueError, match="point"):
        linearisation_residual(sim)
    with pytest.raises(ValueError, match="SLOD"):
        linearisation_residual(scenes.build("smoke", n=100))


def test_calibrate_recovers_a_power_law():
    r = np.array([0.2, 0.5, 1.0, 3.0])
    fit = calibrate(r, 0.4 * r ** 0.5)
    assert fit["gain"] == pytest.approx(0.4) and fit["exponent"] == pytest.approx(0.5)
    assert fit["spread"] == pytest.approx(1.0)
    with pytest.raises(ValueError):
        calibrate([1.0, 0.0], [1.0, 1.0])
    with pytest.raises(ValueError):
        calibrate([1.0], [1.0, 2.0])


def _smoke(k, b, n=3000):
    sim = scenes.build("smoke", n=n, seed=0, prefill=True)
    sim.emitters.clear()
    sim.particles.set_lifetime(np.inf)
    sim.slod = SLODParams(k, b, velocity_ratio=0.3, relative_angle=60.0, rest_speed=0.1)
    return sim


def test_holds_the_estimate_under_the_bound_and_repeats_exactly():
    def run():
        sim = _smoke(2048, 2.0)
        ctrl = ErrorBudgetController(1.0, window=10, bounds={"max_breadth": (0.1, 2.0)})
        sim.add_hook(ctrl)
        stats = sim.run(150, progress=False)
        return sim, ctrl, stats

    sim, ctrl, stats = run()
    first = ctrl.estimates[0][1]
    assert first > 1.0  # the coarse start is over the bound
    assert ctrl.history and ctrl.history[0]["direction"] == -1
    late = [e for s, e in ctrl.estimates if s > 100]
    assert late and max(late) <= 1.0 * 1.3  # back under the bound (one level of slack)
    assert sim.slod.max_breadth < 2.0
    assert run()[1].history == ctrl.history  # deterministic for a given seed


def test_with_a_frame_rate_budget_the_error_bound_takes_over_when_reached():
    sim = _smoke(8, 0.2)
    sim.clock = CostModelClock(a=1e-5)
    fr = FrameRateController(1.0 / (1e-5 * 3000 / 50), window=5, mode="proportional",
                             bounds={"max_breadth": (0.2, 2.0)}, relax=False)
    ctrl = ErrorBudgetController(1.0, window=5, frame_rate=fr)
    sim.add_hook(ctrl)
    stats = sim.run(200, progress=False)
    charge = np.array([s["err_in_charge"] for s in stats])
    assert charge[:10].sum() == 0  # the frame rate steers first (fine start, error small)
    assert charge.any()  # the budget pushed coarser until the error bound was reached
    assert any(h["in_charge"] == "error" for h in ctrl.history)


def test_bad_error_budget_arguments():
    with pytest.raises(ValueError):
        ErrorBudgetController(0.0)
    with pytest.raises(ValueError, match="calibration"):
        ErrorBudgetController(0.5, metric="density_l1")
    with pytest.raises(ValueError):
        ErrorBudgetController(0.5, factor=1.0)
    with pytest.raises(TypeError):
        ErrorBudgetController(0.5, frame_rate=3)
    ok = ErrorBudgetController(0.5, metric="density_l1",
                               calibration={"gain": 0.4, "exponent": 0.5})
    assert ok.exponent == 0.5
