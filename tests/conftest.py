"""Shared test set-up.

The tests must exercise the *installed*, compiled package. pytest runs in
importlib mode (pyproject.toml), which never puts the repository root on
sys.path; this guard makes the failure explicit if something else does.
"""

import importlib.util
import os
import sys
from pathlib import Path

import matplotlib
import pytest

matplotlib.use("Agg")

import slodpy  # noqa: E402
from slodpy._core import _info  # noqa: E402,F401  (fails fast if not compiled)

os.environ.setdefault("SLODPY_NO_PROGRESS", "1")


BENCH = Path(__file__).resolve().parent.parent / "benchmarks"


@pytest.fixture
def bench_script(monkeypatch):
    """Load a script of ``benchmarks/`` as a module, by name (its folder importable while it
    loads, for the helpers beside it), with progress bars off."""
    monkeypatch.setenv("SLODPY_NO_PROGRESS", "1")

    def load(name):
        sys.path.insert(0, str(BENCH))
        try:
            spec = importlib.util.spec_from_file_location(f"_bench_{name}", BENCH / f"{name}.py")
            mod = importlib.util.module_from_spec(spec)
            spec.loader.exec_module(mod)
            return mod
        finally:
            sys.path.remove(str(BENCH))

    return load


@pytest.fixture
def rng():
    """A fixed-seed random generator, so every test is deterministic."""
    import numpy as np

    return np.random.default_rng(12345)


def pytest_report_header(config):
    return f"slodpy {slodpy.__version__} from {os.path.dirname(slodpy.__file__)}, " \
           f"OpenMP {'on' if _info.openmp_enabled() else 'off'}, {_info.max_threads()} threads"
