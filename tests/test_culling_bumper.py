"""Bumper cars: collisions keep the mutual centre, determinism, uncertainty, re-entry."""

import numpy as np
import pytest

from slodpy.culling.bumper import (
    BumperArenas,
    BumperDistribution,
    BumperParams,
    uncertainty_growth,
)


def test_collision_pushes_apart_keeping_the_mutual_centre():
    p = BumperParams(n_cars=2, v0=0.0, sigma=0.0, sigw=0.0, kn=1e-12, kv=1e-12)
    st = np.zeros((1, 2, 6))
    st[0, 0, :2] = [12.0, 0.0]
    st[0, 1, :2] = [12.0, 1.2]            # 0.8 m of overlap (radius 1)
    st[0, 0, 3], st[0, 1, 3] = 0.5, -0.5  # approaching
    a = BumperArenas(1, p, state=st)
    mid = a.state[0, :, :2].mean(axis=0).copy()
    mom = a.state[0, :, 2:4].sum(axis=0).copy()
    a.advance(1, 1e-6)
    np.testing.assert_allclose(a.state[0, :, :2].mean(axis=0), mid, atol=1e-9)
    np.testing.assert_allclose(a.state[0, :, 2:4].sum(axis=0), mom, atol=1e-9)   # momentum
    assert a.min_gap()[0] >= -1e-9                                               # apart
    vrel = a.state[0, 1, 3] - a.state[0, 0, 3]
    assert vrel == pytest.approx(0.8 * 1.0, rel=1e-6)    # reflected with restitution 0.8


def test_deterministic_split_steps_and_threads():
    a = BumperArenas(40, seed=3)
    b = BumperArenas(40, seed=3)
    c = BumperArenas(40, seed=3)
    a.advance(90, 1 / 30, threads=1)
    for _ in range(90):
        b.advance(1, 1 / 30, threads=1)
    c.advance(90, 1 / 30, threads=2)
    np.testing.assert_array_equal(a.state, b.state)
    np.testing.assert_array_equal(a.state, c.state)
    d = BumperArenas(40, seed=4)
    d.advance(90, 1 / 30)
    assert not np.array_equal(a.state, d.state)          # the seed matters


def test_long_run_stays_on_track_and_apart():
    a = BumperArenas(8, seed=1)
    a.advance(1800, 1 / 30)
    assert np.all(np.isfinite(a.state))
    assert a.min_gap().min() > -0.5
    p = a.params
    rad = np.hypot(a.state[..., 0] / p.a, a.state[..., 1] / p.b)
    assert np.all((rad > 0.6) & (rad < 1.4))              # near the elliptical centre line


def test_uncertainty_grows_and_reentry():
    u = uncertainty_growth(n=24, duration=40.0)
    sp = np.array(u["spread"])
    assert sp[0] == 0 and sp[-1] > 1.0 and 1.0 < u["horizon"] < 40.0
    assert np.all(np.diff(sp[:10]) > 0)
    dist = BumperDistribution.build(n_arenas=4, duration=60.0)
    rng = np.random.default_rng(0)
    h = 1 / 30
    hs = int(round(u["horizon"] / h))
    full = BumperArenas(6, seed=2)
    full.advance(60, h)
    culled = BumperArenas(6, seed=2, state=full.state)
    culled.step[:] = full.step
    full.advance(hs // 2, h)
    nf, ns, cost = dist.reenter(culled, np.arange(6), hs // 2, hs, rng, h)
    assert nf == 6 and ns == 0 and cost == 6 * 12 * (hs // 2)
    np.testing.assert_array_equal(culled.state, full.state)       # forward: exact
    nf, ns, cost = dist.reenter(culled, np.arange(6), 10 * hs, hs, rng, h)
    assert ns == 6 and cost == 0
    assert np.all(culled.step == full.step + 10 * hs)
    assert culled.min_gap().min() > -1e-9                          # sampled cars do not overlap


def test_bad_params():
    with pytest.raises(ValueError, match="v0"):
        BumperParams(v0=-1.0)
    with pytest.raises(ValueError, match="fit"):
        BumperParams(n_cars=40)
    with pytest.raises(ValueError, match="state"):
        BumperArenas(2, state=np.full((2, 12, 6), np.nan))
