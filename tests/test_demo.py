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
    assert os.path.exists(out / "figures" / "galaxy_growth.png")
