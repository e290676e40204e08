"""Built-in scenes: they build, step, validate overrides, and their regions do their job."""

import numpy as np
import pytest

import slodpy
from slodpy.reproduce import _cone_errors


@pytest.mark.parametrize("name", ["fountain", "streams", "smoke", "galaxy"])
def test_every_scene_builds_and_steps_at_full_detail_and_under_slod(name):
    for slod in (False, True):
        sim = slodpy.scenes.build(name, n=400, seed=1)
        slodpy.scenes.configure_slod(sim, enabled=slod)
        stats = sim.run(5, progress=False)
        assert stats[-1]["step"] == 5 and sim.meta["scene"] == name
        p = sim.particles
        assert np.isfinite(p.pos).all() and np.isfinite(p.vel).all()
        for col in sim.colliders:
            assert not col.inside(p.pos).any()
        if slod:
            sim.clusters.check(p.pos, p.vel, p.mass)


def test_bad_scene_arguments():
    with pytest.raises(ValueError, match="unknown scene 'nope'; choose from"):
        slodpy.scenes.build("nope")
    with pytest.raises(ValueError, match="has no parameter 'bogus'"):
        slodpy.scenes.build("fountain", bogus=1)
    with pytest.raises(ValueError, match="n must be >= 0"):
        slodpy.scenes.build("smoke", n=-5)


def test_streams_coarse_cone_errs_more_than_the_fine_one():
    """The paper's close-up, measured: against full detail (same seed, matched by id), the
    stream on the cone in the coarse region ends further from the truth than the stream on
    the cone in the full-detail region."""
    full = slodpy.scenes.build("streams", n=2000, seed=0)
    full.run(240, progress=False)
    sim = slodpy.scenes.configure_slod(slodpy.scenes.build("streams", n=2000, seed=0),
                                       enabled=True)
    sim.run(240, progress=False)
    err = _cone_errors(full.particles.pos, full.particles.ids, sim.particles.pos,
                       sim.particles.ids)
    assert err["coarse"]["pos_rms"] > err["fine"]["pos_rms"]
    assert err["coarse"]["landing_w1_x"] > err["fine"]["landing_w1_x"]


def test_smoke_source_is_full_detail_only_under_a_controller():
    # static defaults that pay (no source region: the background's limits everywhere);
    # under a frame-rate controller the source is a region that starts at full detail
    scenes = slodpy.scenes
    static = scenes.scene_regions("smoke")
    assert "source" not in static.names
    assert scenes.scene_regions("smoke", controlled=True).params_of(
        "source").max_cluster_size == 1
    for fps in (None, 30.0):
        sim = scenes.build("smoke", n=200, seed=0)
        scenes.configure_slod(sim, enabled=True, target_fps=fps)
        assert ("source" in sim.slod.names) == (fps is not None)
    with pytest.raises(TypeError, match="controlled"):
        scenes.scene_regions("smoke", controlled="yes")
