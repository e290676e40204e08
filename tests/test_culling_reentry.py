"""Lyapunov exponent, horizon, the state distribution and re-entry against full simulation."""

import math

import numpy as np
import pytest
from scipy import stats

from slodpy.culling import Schedule, TiltAWhirl, TiltParams
from slodpy.culling.distribution import StateDistribution, build_distribution, load_or_build
from slodpy.culling.lyapunov import divergence, horizon, largest_lyapunov
from slodpy.culling.reentry import ReentryModel, decay_start_energies
from slodpy.culling.tiltawhirl import equilibrium

P1 = TiltParams(n_cars=1)


@pytest.fixture(scope="module")
def dist():
    return build_distribution(n_rides=32, duration=1200.0, v_max=4.5, bins=(24, 36, 36),
                              progress=False)


def test_lyapunov_positive_in_the_chaotic_run_and_negative_when_periodic():
    chaotic = largest_lyapunov(TiltParams(rpm=6.5), n_pairs=4, duration=600.0)
    assert 0.12 < chaotic["lambda"] < 0.25
    assert chaotic["stderr"] < 0.02
    slow = largest_lyapunov(TiltParams(rpm=1.0), n_pairs=1, duration=300.0)
    assert slow["lambda"] < 0.0


def test_horizon_formula_and_bad_input():
    assert horizon(0.2, 0.01, 1.0) == pytest.approx(math.log(100) / 0.2)
    with pytest.raises(ValueError, match="lam"):
        horizon(-0.1)
    with pytest.raises(ValueError, match="delta_max"):
        horizon(0.2, 1.0, 0.5)


def test_two_cars_ten_degrees_apart_diverge():
    d = divergence(duration=60.0)
    sep = np.array(d["separation"])
    assert sep[0] == pytest.approx(math.radians(10.0))
    t = np.array(d["t"])
    assert sep[t < 2.0].max() < 0.6          # close at first
    late = sep[t > 30.0]                     # unrelated later (uniform has mean pi/2)
    assert late.mean() > 4 * sep[0] and late.max() > 2.0


def test_distribution_normalised_converging_and_stored(tmp_path, dist):
    assert dist.P.sum() == pytest.approx(1.0)
    assert np.all(dist.P >= 0)
    fr, l1 = dist.convergence()
    assert l1[-1] < l1[0]                    # halves agree better with more data
    assert l1[-1] < 0.25
    path = tmp_path / "d.h5"
    dist.save(path)
    back = StateDistribution.load(path)
    np.testing.assert_array_equal(back.counts, dist.counts)
    assert back.meta == dist.meta
    again = load_or_build(path, n_rides=32, duration=1200.0, seed=0)
    np.testing.assert_array_equal(again.counts, dist.counts)   # loaded, not rebuilt
    with pytest.raises(ValueError, match="chunks"):
        StateDistribution(np.zeros((2, 3, 3, 3)), 1.0)


def test_samples_fall_in_visited_cells_at_their_hill_phase(dist):
    rng = np.random.default_rng(0)
    x = rng.uniform(0, 2 * np.pi, 5000)
    phi, dphi = dist.sample(x, rng)
    ix, ip, iv = dist.cell_index(x, phi, dphi)
    assert np.all(dist.counts[ix, ip, iv] > 0)
    # cell frequencies follow P for one hill-phase bin
    x0 = np.full(20000, dist.x_edges[5] + 1e-3)
    phi, dphi = dist.sample(x0, rng)
    _, ip, iv = dist.cell_index(x0, phi, dphi)
    got = np.bincount(ip * dist.shape[2] + iv, minlength=dist.shape[1] * dist.shape[2])
    want = dist.counts[5].ravel() / dist.counts[5].sum()
    assert 0.5 * np.abs(got / got.sum() - want).sum() < 0.08


def _ensemble(n, t0, phi0, dphi0, absence, seed):
    rng = np.random.default_rng(seed)
    e = TiltAWhirl(n, P1, Schedule.run_only(), t0=t0,
                   phi=phi0 + 1e-3 * rng.standard_normal((n, 1)),
                   dphi=dphi0 + 1e-3 * rng.standard_normal((n, 1)))
    e.advance(int(round(absence * 30)), 1 / 30, threads=1)
    return e


def test_beyond_horizon_sampled_states_match_an_ensemble_of_full_simulations(dist):
    n, t0, absence = 400, 37.0, 200.0
    rng = np.random.default_rng(5)
    ens = _ensemble(n, t0, 0.5, 0.2, absence, 1)
    r = TiltAWhirl(n, P1, Schedule.run_only(), t0=t0, phi=np.full((n, 1), 0.5),
                   dphi=np.full((n, 1), 0.2))
    model = ReentryModel(dist, horizon=17.0, h=1 / 30)
    counts, cost = model.reenter(r, np.arange(n), t0 + absence, rng)
    assert counts["sampled"] == n and cost == 0
    for a, b in ((np.angle(np.exp(1j * ens.phi[:, 0])), r.phi[:, 0]),
                 (ens.dphi[:, 0], r.dphi[:, 0])):
        assert stats.ks_2samp(a, b).pvalue > 1e-3
        halves, cross = [], []
        for _ in range(40):
            p, q = rng.permutation(n), rng.permutation(n)
            halves.append(stats.wasserstein_distance(a[p[: n // 2]], a[p[n // 2:]]))
            cross.append(stats.wasserstein_distance(b[q[: n // 2]], a[p[n // 2:]]))
        assert np.mean(cross) <= np.mean(halves) + 2 * np.std(halves)


def test_within_horizon_forward_integration_equals_uninterrupted(dist):
    sched = Schedule()
    t0 = np.array([15.0, 60.0, 139.0])    # run, run, stop
    rng = np.random.default_rng(2)
    phi = rng.uniform(-3, 3, (3, 7))
    full = TiltAWhirl(3, TiltParams(), sched, t0=t0, phi=phi)
    culled = TiltAWhirl(3, TiltParams(), sched, t0=t0, phi=phi)
    for _ in range(300):                    # 10 s in view, one frame at a time
        full.advance(1, 1 / 30, threads=1)
    model = ReentryModel(dist, horizon=17.0, h=1 / 30, decay_energies=[0.1])
    counts, cost = model.reenter(culled, np.arange(3), full.t, rng)
    assert counts["forward"] == 3 and cost == 3 * 7 * 300
    np.testing.assert_array_equal(culled.phi, full.phi)
    np.testing.assert_array_equal(culled.dphi, full.dphi)


def test_reentry_cost_is_bounded_whatever_the_absence(dist):
    sched = Schedule(start=10.0, run=120.0, stop=10.0, decay=60.0, stationary=20.0)
    params = TiltParams()
    e0 = decay_start_energies(dist, params, sched, n=256)
    assert np.all(e0 >= 0) and e0.mean() > 0
    model = ReentryModel(dist, horizon=17.0, h=1 / 30, decay_energies=e0)
    rng = np.random.default_rng(4)
    n = 64
    for absence in (1.0, 10.0, 60.0, 600.0, 3600.0):
        r = TiltAWhirl(n, params, sched, t0=rng.uniform(0, sched.cycle, n))
        t_now = r.t + absence
        counts, cost = model.reenter(r, np.arange(n), t_now, rng)
        assert sum(counts.values()) == n
        assert cost <= n * params.n_cars * model.max_steps(sched)
        np.testing.assert_allclose(r.t, t_now, atol=1e-6)
        assert np.all(np.isfinite(r.phi)) and np.all(np.isfinite(r.dphi))
        ph = r.phase()
        if absence > 17.0:
            # stationary rides are at rest at equilibrium; decaying ones below the start energy
            th = r.theta()[:, None] + params.car_offsets[None]
            phi_eq, kappa = equilibrium(th, params)
            st = ph == 4
            np.testing.assert_allclose(r.phi[st], phi_eq[st])
            dec = (ph == 3)
            if counts["decay_energy"]:
                e = 0.5 * r.dphi[dec] ** 2 + kappa[dec] * (1 - np.cos(r.phi[dec] - phi_eq[dec]))
                assert e.max() <= 1.05 * 2 * e0.max()


def test_reentry_bad_input(dist):
    with pytest.raises(ValueError, match="horizon"):
        ReentryModel(dist, horizon=-1.0, h=0.1)
    with pytest.raises(TypeError, match="dist"):
        ReentryModel("nope", horizon=1.0, h=0.1)
    with pytest.raises(ValueError, match="decay"):
        ReentryModel(dist, horizon=5.0, h=0.1).reenter(TiltAWhirl(1), [0], 100.0,
                                                        np.random.default_rng(0))
    r = TiltAWhirl(2, P1, Schedule.run_only(), t0=10.0)
    model = ReentryModel(dist, horizon=5.0, h=0.1)
    with pytest.raises(ValueError, match="rows"):
        model.reenter(r, [5], 20.0, np.random.default_rng(0))
    with pytest.raises(ValueError, match="before"):
        model.reenter(r, [0, 1], 5.0, np.random.default_rng(0))
    with pytest.raises(ValueError, match="t_now"):
        model.reenter(r, [0, 1], np.nan, np.random.default_rng(0))


def test_cycle_tables_match_full_simulation_from_rest(dist):
    from slodpy.culling.reentry import cycle_tables

    params, sched, h = TiltParams(), Schedule(), 1 / 30
    assert sched.returns_to_start(params)
    assert not Schedule(run=100.0).returns_to_start(params)
    tab = cycle_tables(dist, params, sched, 17.0, h=h, n_members=8)
    model = ReentryModel(dist, 17.0, h, decay_energies=tab["decay"], tables=tab)
    # a ride last seen at rest in the 3rd cycle's stationary phase, back 12 s into the 4th cycle
    t_obs = 3 * sched.cycle - 25.0
    full = TiltAWhirl(1, params, sched, t0=t_obs)
    full.advance(1, h, threads=1)   # to rest (stationary snap)
    culled = TiltAWhirl(1, params, sched, t0=full.t.copy(), phi=full.phi, dphi=full.dphi)
    full.advance(int(round(37.0 / h)) - 1, h, threads=1)
    counts, cost = model.reenter(culled, [0], full.t, np.random.default_rng(0))
    assert counts["from_rest"] == 1 and cost == 0
    np.testing.assert_allclose(culled.phi, full.phi, atol=1e-9)
    np.testing.assert_allclose(culled.dphi, full.dphi, atol=1e-9)
    # a stop re-entry is one of the precomputed stops at that time
    r = TiltAWhirl(1, params, sched, t0=0.0)
    t_stop = 2 * sched.cycle + sched.bounds()[2] + 4.0
    counts, _ = model.reenter(r, [0], t_stop, np.random.default_rng(1))
    assert counts["sampled_stop"] == 1
    k = int(round(4.0 / h))
    assert np.any(np.all(tab["stop"][:, k, :, 0] == r.phi[0], axis=1))


def test_compare_tells_shifted_from_same_distribution():
    from slodpy.culling.plausibility import compare

    rng = np.random.default_rng(0)
    a = rng.normal(size=600)
    assert compare(a, rng.normal(size=600), rng)["plausible"]
    assert not compare(a, rng.normal(0.5, 1.0, size=600), rng)["plausible"]


def test_mixing_time_is_beyond_the_lyapunov_horizon(dist):
    from slodpy.culling.plausibility import mixing_time

    r = mixing_time(dist, absences=(10.0, 120.0, 150.0), n=200, n_starts=1)
    assert r["converged"] and r["mixing_time"] >= 120.0   # 10 s: still remembers the start
    with pytest.raises(ValueError, match="absences"):
        mixing_time(dist, absences=(30.0, 20.0))
