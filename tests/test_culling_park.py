"""The park scene: culling modes against full simulation, stats, bad input, the CLI."""

import h5py
import numpy as np
import pytest

from slodpy.camera import Camera
from slodpy.culling.park import MODES, Park, culling_model


@pytest.fixture(scope="module")
def model(tmp_path_factory):
    path = tmp_path_factory.mktemp("model") / "model.h5"
    return culling_model(path, n_rides=16, duration=400.0, progress=False)


def _cams(park, frames):
    return [park.camera_path.at((k + 1) * park.dt) for k in range(frames)]


@pytest.mark.parametrize("mode", MODES)
def test_stats_and_in_view_rides_are_simulated(mode, model):
    p = Park(120, mode, model=model, seed=1)
    st = p.run(60, progress=False)
    s = st[-1]
    assert set(s) >= {"n_systems", "n_in_view", "n_reentries", "reentry_cost", "wall_time"}
    assert all(x["n_systems"] == 120 for x in st)
    assert 0 < s["n_in_view"] < 120
    assert s["n_simulated"] == 120 if mode == "off" else s["n_simulated"] >= s["n_in_view"]
    if mode == "off":
        np.testing.assert_allclose(p.rides.t, p.t0 + p.t, atol=1e-9)
    elif mode == "pause":
        # a paused ride's clock falls behind by the time it spent out of view
        assert np.all(p.rides.t <= p.t0 + p.t + 1e-9)
        assert np.any(p.rides.t < p.t0 + p.t - 1.0)
    else:
        vis = p.in_view
        np.testing.assert_allclose(p.rides.t[vis], (p.t0 + p.t)[vis], atol=1e-9)


def test_catchup_and_statistical_within_horizon_equal_full_simulation(model):
    off = Park(150, "off", model=model, seed=3)
    cat = Park(150, "catchup", model=model, seed=3)
    sta = Park(150, "statistical", model=model, seed=3, guard_margin=0.0)
    seen_forward = 0
    for k in range(240):   # 8 s: every absence is within the ~17 s horizon
        cam = off.camera_path.at((k + 1) * off.dt)
        off.step(cam)
        cat.step(cam)
        s = sta.step(cam)
        seen_forward += s["n_reentries"]
        v = off.in_view
        np.testing.assert_array_equal(cat.rides.phi[v], off.rides.phi[v])
        np.testing.assert_array_equal(sta.rides.phi[v], off.rides.phi[v])
        np.testing.assert_array_equal(sta.rides.dphi[v], off.rides.dphi[v])
    assert seen_forward > 0


def test_pause_freezes_out_of_view_rides(model):
    p = Park(100, "pause", model=model)
    away = Camera.look_at((-500, -500, 10), (-600, -600, 0))   # sees no ride
    before = p.rides.phi.copy()
    s = p.step(away)
    assert s["n_in_view"] == 0 and s["car_steps"] == 0
    np.testing.assert_array_equal(p.rides.phi, before)


def test_statistical_reentry_cost_is_bounded_after_a_long_absence(model):
    p = Park(100, "statistical", model=model, seed=2, guard_margin=0.0)
    away = Camera.look_at((-500, -500, 10), (-600, -600, 0))
    look = Camera.look_at((-60, 90, 30), (90, 90, 0), far=400.0)
    p.step(look)
    for _ in range(3000):          # 100 s away: beyond the horizon
        p.step(away)
    s = p.step(look)
    assert s["n_reentries"] == s["n_in_view"] > 0
    assert s["reentry_cost"] <= s["n_reentries"] * 7 * model.max_steps(p.rides.schedule)
    np.testing.assert_allclose(p.rides.t[p.in_view], (p.t0 + p.t)[p.in_view], atol=1e-6)


def test_guard_volume_spreads_catchup_over_frames(model):
    p = Park(400, "statistical", model=model, seed=4, catchup_budget=4)
    st = p.run(300, progress=False)
    assert max(s["n_simulated"] for s in st) >= max(s["n_in_view"] for s in st)
    # in view means caught up: every visible ride is at the park time
    np.testing.assert_allclose(p.rides.t[p.in_view], (p.t0 + p.t)[p.in_view], atol=1e-6)


def test_bad_input(model):
    with pytest.raises(ValueError, match="empty park"):
        Park(0, "off")
    with pytest.raises(ValueError, match="mode"):
        Park(10, "sometimes")
    with pytest.raises(ValueError, match="model"):
        Park(10, "statistical")
    with pytest.raises(ValueError, match="dt"):
        Park(10, "off", dt=-1.0)
    with pytest.raises(ValueError, match="dt"):
        Park(10, "statistical", model=model, dt=0.1)


def test_cli_writes_a_log(tmp_path, capsys, model):
    from slodpy import cli

    log = tmp_path / "park.h5"
    dist = tmp_path / "model.h5"
    model.dist.save(dist)
    rc = cli.main(["run", "park", "--rides", "50", "--culling", "statistical", "--steps", "20",
                   "--log", str(log), "--model", str(dist), "--no-progress"])
    assert rc == 0
    out = capsys.readouterr().out
    assert "park (statistical)" in out
    with h5py.File(log) as f:
        assert f["stats/n_in_view"].shape == (20,)
        assert f.attrs["scene"] == "park"
    assert cli.main(["run", "park", "--rides", "0", "--steps", "1", "--no-progress"]) == 2
    assert cli.main(["run", "park", "--culling", "maybe"]) == 2
    err = capsys.readouterr().err
    assert "error" in err and err.count("\n") <= 3


def test_background_budget_keeps_occluded_rides_current(model):
    cam = Camera.look_at((-60, 90, 30), (90, 90, 0), far=400.0)
    off = Park(100, "off", model=model, seed=6)
    bg = Park(100, "statistical", model=model, seed=6, background_budget=8)
    vis, _ = bg._visible(cam)
    probes = np.flatnonzero(vis)[:3]
    hidden = np.zeros(100, dtype=bool)
    for k in range(200):                       # seen, then hidden for 5 s (within the horizon)
        hidden[probes] = 10 <= k < 160
        off.step(cam)
        s = bg.step(cam, hidden=hidden)
        if k == 160:
            assert s["n_reentries"] == 3 and s["reentry_cost"] == 0
    np.testing.assert_array_equal(bg.rides.phi[probes], off.rides.phi[probes])
    with pytest.raises(ValueError, match="hidden"):
        bg.step(cam, hidden=np.zeros(5, dtype=bool))


def test_park_with_bumper_arenas(model):
    off = Park(120, "off", model=model, seed=3, bumper_fraction=0.25)
    cat = Park(120, "catchup", model=model, seed=3, bumper_fraction=0.25)
    sta = Park(120, "statistical", model=model, seed=3, bumper_fraction=0.25, guard_margin=0.0)
    assert off.arenas.n_arenas == 30 and off.rides.n_rides == 90
    for k in range(120):   # 4 s: within both horizons
        cam = off.camera_path.at((k + 1) * off.dt)
        off.step(cam)
        cat.step(cam)
        sta.step(cam)
    va = off.in_view[off._arena_sys]
    assert va.any()
    np.testing.assert_array_equal(cat.arenas.state[va], off.arenas.state[va])
    np.testing.assert_array_equal(sta.arenas.state[va], off.arenas.state[va])
    # a long absence: arenas are sampled, apart, with their step count at the park's frame
    away = Camera.look_at((-500, -500, 10), (-600, -600, 0))
    for _ in range(900):
        sta.step(away)
    s = sta.step(off.camera_path.at(sta.t + sta.dt))
    back = sta.in_view[sta._arena_sys]
    assert s["n_sampled"] >= back.sum() > 0
    assert np.all(sta.arenas.step[back] == sta.frame)
    assert sta.arenas.min_gap()[back].min() > -1e-9
