"""Compile an older commit's Cython extension beside the installed one.

Used by the A/B benchmarks (``core_split_ab.py``, ``nbody_ab.py``): the module
``slodpy/_core/<stem>.pyx`` of ``commit``, with the ``<stem>*.pxi`` it includes
and its ``<stem>.pxd``, is written to a work directory as ``<stem>_old`` and
compiled with the flags of ``meson.build`` (``-O3``, OpenMP, the same Cython
directives), so both versions can be loaded and timed in one process.
"""

from __future__ import annotations

import importlib.util
import subprocess
import sys
import sysconfig
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DIRECTIVES = ["-X", "boundscheck=False", "-X", "wraparound=False", "-X", "cdivision=True",
              "-X", "initializedcheck=False", "-X", "nonecheck=False"]


def git_show(commit: str, path: str) -> str:
    """The text of ``path`` at ``commit``."""
    return subprocess.run(["git", "-C", str(ROOT), "show", f"{commit}:{path}"], check=True,
                          capture_output=True, text=True).stdout


def compile_old_extension(commit: str, stem: str, workdir: Path):
    """Compile ``commit``'s ``slodpy/_core/<stem>.pyx`` as module ``<stem>_old``; return it."""
    names = subprocess.run(["git", "-C", str(ROOT), "ls-tree", "--name-only", commit,
                            "slodpy/_core/"], check=True, capture_output=True,
                           text=True).stdout.split()
    old = stem + "_old"
    for name in names:
        base = Path(name).name
        if base.startswith(stem) and base.endswith((".pyx", ".pxi", ".pxd")):
            target = base.replace(stem, old, 1) if base in (stem + ".pyx", stem + ".pxd") else base
            (workdir / target).write_text(git_show(commit, name))
    so = workdir / (old + sysconfig.get_config_var("EXT_SUFFIX"))
    for cmd in ([sys.executable, "-m", "cython", "-3", *DIRECTIVES, str(workdir / (old + ".pyx")),
                 "-o", str(workdir / (old + ".c"))],
                ["cc", "-shared", "-fPIC", "-O3", "-std=c11", "-DNDEBUG", "-fopenmp",
                 "-DNPY_NO_DEPRECATED_API=NPY_1_9_API_VERSION", "-DSLODPY_HAVE_OPENMP=1",
                 f"-I{sysconfig.get_paths()['include']}", f"-I{np.get_include()}",
                 str(workdir / (old + ".c")), "-o", str(so)]):
        done = subprocess.run(cmd, capture_output=True, text=True)
        if done.returncode:
            raise RuntimeError(f"{cmd[0]} failed:\n{done.stderr}")
    spec = importlib.util.spec_from_file_location(old, so)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod
