"""The smoke-floor and A/B benchmark scripts (emitter, death queue, index fields, field
forces) run end to end at a small size and write what docs/benchmarks.md reads from their
results (the real runs are at 1e6)."""

import json


def test_smoke_floor_times_every_call_of_the_step(tmp_path, bench_script):
    mod = bench_script("smoke_floor")
    out = tmp_path / "floor.json"
    mod.main(["--n", "20000", "--warm", "30", "--steps", "4", "--budget-ms", "0.01",
              "--out", str(out)])
    res = json.loads(out.read_text())
    assert res["meta"]["commit"] and res["meta"]["threads"] >= 1
    med = res["median_ms"]
    for label in ("step", "emitter sampling", "clustering the new rows", "layer step",
                  "death queue expiry", "swap-remove", "index following deaths",
                  "layer: scatter", "layer: engine"):
        assert label in med and med[label] >= 0.0
    assert med["step"] > 0.0 and res["bodies"] > 0
    # a budget no setting reaches: the controller has coarsened by the end of the warm-up
    assert res["final_stage"]["stage"] is not None
    assert res["final_stage"]["settings"]["background"][0] > 1


def test_emitter_span_ab_draws_the_same_bits_in_both_arms(tmp_path, capsys, bench_script):
    mod = bench_script("emitter_span_ab")
    out = tmp_path / "span.json"
    mod.main(["--rows", "300", "--rounds", "4", "--out", str(out)])
    res = json.loads(out.read_text())
    assert res["same_bits"] is True
    assert res["old_ms"] > 0 and res["new_ms"] > 0 and res["new_over_old"] > 0
    assert "same bits True" in capsys.readouterr().out


def test_death_queue_ab_ends_both_arms_with_the_same_bits(tmp_path, bench_script):
    """The former chunked queue (kept in the script) and the compiled one find the same
    dead, so both smokes end bit for bit the same, at full detail and under SLOD."""
    mod = bench_script("death_queue_ab")
    for extra in ([], ["--slod"]):
        out = tmp_path / "dq.json"
        mod.main(["--n", "3000", "--warm", "190", "--rounds", "4", "--out", str(out), *extra])
        res = json.loads(out.read_text())
        assert res["same_bits"] is True and res["slod"] == bool(extra)
        assert res["expiry"]["old_ms"] > 0 and res["step"]["new_over_old"] > 0
        assert res["queue_entries"]["new"] > 0


def test_index_fields_ab_reads_the_same_arrays_both_ways(tmp_path, bench_script):
    mod = bench_script("index_fields_ab")
    out = tmp_path / "fields.json"
    mod.main(["--n", "5000", "--steps", "3", "--rounds", "4", "--out", str(out)])
    res = json.loads(out.read_text())
    assert res["same_arrays"] is True and res["clusters"] > 0
    assert res["old_ms"] > 0 and res["new_ms"] > 0


def test_field_forces_ab_ends_both_smokes_with_the_same_bits(tmp_path, bench_script):
    mod = bench_script("field_forces_ab")
    out = tmp_path / "ff.json"
    mod.main(["--n", "3000", "--warm", "2", "--rounds", "4", "--out", str(out)])
    res = json.loads(out.read_text())
    assert res["same_bits"] is True
    for part in ("step", "Wind", "Buoyancy"):
        assert res[part]["old_ms"] > 0 and res[part]["new_ms"] > 0
