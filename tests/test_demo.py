"""slodpy demo on small sizes: every section is written, and no bare nan/None."""

import json
import os
import re

from slodpy import demo


def test_demo_report_has_every_section_and_no_unexplained_nan(tmp_path, monkeypatch):
    monkeypatch.setattr(demo, "GALAXY_N", 1500)
    monkeypatch.setattr(demo, "GROWTH_N", (500, 1000))
    monkeypatch.setattr(demo, "GROWTH_STEPS", 12)
    monkeypatch.setattr(demo, "AUTO_SCENES", (("fountain", 2000), ("smoke", 2000)))
    monkeypatch.setattr(demo, "AUTO_STEPS", 30)
    out = tmp_path / "demo"
    assert demo.run_demo(str(out), steps=20, progress=False) == 0
    report = (out / "report.md").read_text()
    for heading in ("## Colliding galaxies", "## Frame rate as the galaxy grows",
                    "## What `slod=\"auto\"` decided, and why"):
        assert heading in report
    assert not re.search(r"\bnan\b|\bNone\b", report, flags=re.IGNORECASE)
    assert "ballistic baseline" in report and "frozen baseline" in report
    data = json.loads((out / "demo.json").read_text())
    g = data["galaxy"]
    assert g["speedup"] > 0 and g["errors"]["ballistic"]["pos_rms"] > 0
    assert {r["scene"] for r in data["auto"]} == {"fountain", "smoke"}
    assert all(r["decisions"] for r in data["auto"])
    # every auto speed beside its error and the three baselines' (density L1 is in [0, 2];
    # nothing moving is never exact once the scene has run)
    for r in data["auto"]:
        e = r["density_l1"]
        assert set(e) == {"auto", "frozen", "ballistic", "floor"}
        assert all(0.0 <= v <= 2.0 for v in e.values())
        assert e["frozen"] > 0.0
    assert "density L1: auto | frozen | ballistic | floor" in report
    assert os.path.exists(out / "figures" / "galaxy_growth.png")


def test_reproduce_explains_missing_values_in_words():
    from slodpy.reproduce import _num, _settled

    assert _settled(12) == "12"
    assert "never" in _settled(None) and "None" not in _settled(None)
    assert _num(float("nan"), ".3f", "none: no drop landed") == "none: no drop landed"
    assert _num(None, ".3f", "why") == "why"
    assert _num(0.25, ".2f", "why") == "0.25"


def test_demo_refuses_too_few_steps(tmp_path):
    import pytest

    with pytest.raises(ValueError, match="steps"):
        demo.run_demo(str(tmp_path), steps=5, progress=False)
