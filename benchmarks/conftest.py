"""Benchmark set-up: every pytest-benchmark JSON carries the machine load and threads.

pytest-benchmark already writes the commit (``commit_info``), the date
(``datetime``) and the machine (``machine_info``); the load and the thread
count are added here, since the machine is shared and only ratios taken in
one run compare between runs. ``pytest benchmarks -m quick`` runs the quick
subset (the benchmarks marked ``quick``: the smallest size of each), which CI
runs after the tests and ``benchmarks/dashboard.py`` plots.
"""

import os

import pytest


@pytest.hookimpl(optionalhook=True)
def pytest_benchmark_update_json(config, benchmarks, output_json):
    from slodpy._core import _info

    # the commit at the top level too, where every results file of the project keeps it
    output_json["commit"] = (output_json.get("commit_info") or {}).get("id", "unknown")
    output_json["slodpy"] = {"load": list(os.getloadavg()), "threads": int(_info.max_threads()),
                             "omp_num_threads": os.environ.get("OMP_NUM_THREADS")}
