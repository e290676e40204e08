"""Car-steps per second of the compiled tilt-a-whirl RK4 kernel, on 1 and 2 threads.

Run::

    python benchmarks/culling_integrator.py --out benchmarks/results/culling_integrator.json

1000 rides x 7 cars in the run state, 300 steps of 1/30 s per call; the arms
(1 thread, 2 threads) are interleaved in one process over several rounds and
the median of each arm is reported, in wall time and, for one thread, in the
thread's CPU time (the per-core rate, which the shared machine's load does
not dilute).
"""

import argparse
import json
import time

import numpy as np

from slodpy.culling import Schedule, TiltAWhirl
from slodpy.culling._bench import meta


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="benchmarks/results/culling_integrator.json")
    ap.add_argument("--rounds", type=int, default=7)
    args = ap.parse_args(argv)
    rng = np.random.default_rng(0)
    n_rides, steps, h = 1000, 300, 1 / 30
    rides = TiltAWhirl(n_rides, schedule=Schedule.run_only(), t0=rng.uniform(0, 100, n_rides),
                       phi=rng.uniform(-3, 3, (n_rides, 7)), dphi=rng.uniform(-1, 1, (n_rides, 7)))
    rates = {1: [], 2: []}
    cpu_rates = []
    for _ in range(args.rounds):
        for nt in (1, 2):
            t0 = time.perf_counter()
            c0 = time.thread_time()
            n = rides.advance(steps, h, threads=nt)
            rates[nt].append(n / (time.perf_counter() - t0))
            if nt == 1:   # CPU time of this thread: the per-core rate, whatever the load
                cpu_rates.append(n / (time.thread_time() - c0))
    res = meta()
    res.update({
        "benchmark": "tilt-a-whirl RK4 kernel", "n_rides": n_rides, "n_cars": 7,
        "steps_per_call": steps, "h": h,
        "car_steps_per_s_1_thread": float(np.median(rates[1])),
        "car_steps_per_s_2_threads": float(np.median(rates[2])),
        "car_steps_per_cpu_s_1_thread": float(np.median(cpu_rates)),
        "rounds_1_thread": rates[1], "rounds_2_threads": rates[2],
    })
    with open(args.out, "w") as f:
        json.dump(res, f, indent=1)
    print(f"1 thread: {res['car_steps_per_s_1_thread']:.3g} car-steps/s "
          f"({res['car_steps_per_cpu_s_1_thread']:.3g} per CPU-second), "
          f"2 threads: {res['car_steps_per_s_2_threads']:.3g}  -> {args.out}")


if __name__ == "__main__":
    main()
