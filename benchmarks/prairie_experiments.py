"""The medium level against the near one, and the transitions: writes a results file.

Run::

    python benchmarks/prairie_experiments.py [--out benchmarks/results/prairie_experiments.h5]

* step response of the posture index against 256 physical blades (stiffness
  +-10 %) when a constant wind of 1.7, 4.3, 5.0 and 8.9 m/s starts;
* blade-tip RMS of the medium level against the near level under each wind
  primitive (8 m field, 40 blades per patch, 6 s at 60 Hz);
* vertex jumps at transitions against the wind's, under each primitive
  (30 m field, a walk at 1.5 m/s for 4 s at 30 Hz).

``slodpy figures benchmarks/results/prairie_experiments.h5`` draws the step
response from it. A JSON summary is written next to it, with the commit,
date, load averages and thread count.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import subprocess

from slodpy._core import _info
from slodpy.prairie import experiments as E
from slodpy.prairie.wind import PRIMITIVES


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "results",
                                                  "prairie_experiments.h5"))
    args = ap.parse_args(argv)
    load = os.getloadavg()
    steps = [E.step_response(u) for u in (1.7, 4.3, 5.0, 8.9)]
    for s in steps:
        p, m = s["physical_metrics"], s["medium_metrics"]
        print(f"step {s['wind_speed']:4.1f} m/s: overshoot {p['overshoot']:.3f} physical, "
              f"{m['overshoot']:.3f} medium; settling {p['settling_time']:.3f} s, "
              f"{m['settling_time']:.3f} s")
    rms = []
    for w in PRIMITIVES:
        r = E.tip_rms(w)
        rms.append(r)
        print(f"tip RMS {w:>9}: {r['rms_total']:.4f} h over the run, max {r['max']:.3f} h")
    jumps = []
    for w in PRIMITIVES:
        j = E.transition_jumps(w)
        jumps.append(j)
        print(f"jumps {w:>9}: transition own {1e3 * j['own']:.2f} mm, whole "
              f"{1e3 * j['whole']:.2f} mm; wind away from transitions {1e3 * j['wind']:.2f} mm "
              f"{j['kinds']}")
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    E.write_results(args.out, step=steps[2], rms=rms, jumps=jumps, extra_steps=steps)
    commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                            cwd=os.path.dirname(os.path.abspath(__file__))).stdout.strip()
    summary = {
        "commit": commit, "date": datetime.datetime.now(datetime.timezone.utc).isoformat(),
        "loadavg_before": load, "loadavg_after": os.getloadavg(),
        "threads": _info.max_threads(), "command": "python benchmarks/prairie_experiments.py",
        "step_response": [{"wind_speed": s["wind_speed"], "physical": s["physical_metrics"],
                           "medium": s["medium_metrics"]} for s in steps],
        "tip_rms": {r["wind"]: {"rms_total": r["rms_total"], "max": r["max"]} for r in rms},
        "transition_jumps": jumps,
    }
    with open(os.path.splitext(args.out)[0] + ".json", "w") as f:
        json.dump(summary, f, indent=1)
    print(f"written {args.out}")


if __name__ == "__main__":
    main()
