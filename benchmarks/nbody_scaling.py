"""slodpy against pytreegrav: time against N, and error against time.

Both codes run side by side in one process on the same Plummer spheres, on
the same number of threads, and every timing is the best of ``--repeats``
rounds (the rounds interleave the codes, so they share the machine's noise).
The error is the relative acceleration error ``|a - a_exact| / |a_exact|``
over 2000 random bodies, against exact direct summation (slodpy's, which the
tests check against scipy to 1e-12).

slodpy runs at its own theta: the fastest of a grid (monopole and quadrupole)
whose p99 error is no worse than pytreegrav's at its default theta = 0.7.

Usage::

    python benchmarks/nbody_scaling.py                 # N = 1e4, 1e5, 1e6
    python benchmarks/nbody_scaling.py --sizes 1e4 1e5 --repeats 5
    python benchmarks/nbody_scaling.py --plot-only     # redraw from the JSON
    python benchmarks/nbody_scaling.py --tidal-cost    # cost of tidal=True (JSON only)
    python benchmarks/nbody_scaling.py --hard-cases    # clump, two spheres, thin disk

Writes ``benchmarks/results/nbody.json`` and ``docs/img/nbody_scaling.png``
and prints a markdown table.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from functools import partial
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
JSON_PATH = ROOT / "benchmarks" / "results" / "nbody.json"
TIDAL_JSON = ROOT / "benchmarks" / "results" / "nbody_tidal.json"
HARD_JSON = ROOT / "benchmarks" / "results" / "nbody_hard.json"
PNG_PATH = ROOT / "docs" / "img" / "nbody_scaling.png"

#: slodpy's theta grid (monopole, quadrupole) and pytreegrav's (its default first)
SLOD_GRID = [(t, False) for t in (0.5, 0.6, 0.7, 0.75, 0.8, 0.85, 0.9, 1.0)] + \
            [(t, True) for t in (0.7, 0.8, 0.9, 1.0, 1.1)]
PTG_THETAS = (0.7, 0.5, 0.9)
DIRECT_MAX_N = 100_000      # direct summation only up to here (pytreegrav: ~20 s at 1e5)
N_CHECK = 2000              # bodies the error is measured on

FIRST_CALL_SNIPPET = r"""
import time, sys
t0 = time.perf_counter()
import numpy as np
{imports}
t1 = time.perf_counter()
rng = np.random.default_rng(0)
pos = rng.normal(size=({n}, 3)); m = np.full({n}, 1.0 / {n}); h = np.zeros({n})
t2 = time.perf_counter(); {call}; t3 = time.perf_counter()
t4 = time.perf_counter(); {call}; t5 = time.perf_counter()
print(t1 - t0, t3 - t2, t5 - t4)
"""

FIRST_CALL_CODES = {
    "slodpy": ("import slodpy.nbody as nb",
               "nb.accelerations(pos, m, method='barnes-hut', workers={threads})"),
    "pytreegrav": ("import pytreegrav",
                   "pytreegrav.Accel(pos, m, h, theta=0.7, parallel=True, method='tree')"),
}


def thread_env(threads: int) -> dict:
    env = dict(os.environ)
    for var in ("OMP_NUM_THREADS", "NUMBA_NUM_THREADS"):
        env[var] = str(threads)
    return env


def first_call(code: str, threads: int, n: int = 10_000) -> dict:
    """Import time, first and second call of ``code`` in a fresh Python process (seconds)."""
    imports, call = FIRST_CALL_CODES[code]
    src = FIRST_CALL_SNIPPET.format(imports=imports, call=call.format(threads=threads), n=n)
    out = subprocess.run([sys.executable, "-c", src], capture_output=True, text=True,
                         env=thread_env(threads), check=True, cwd="/")
    imp, first, second = (float(v) for v in out.stdout.split())
    return {"n": n, "import_s": imp, "first_call_s": first, "second_call_s": second,
            "overhead_s": imp + first - second}


def measure(sizes, threads, repeats, seed=2024):
    import numpy as np
    import pytreegrav

    import slodpy.nbody as nb

    def rel_p(a, exact, idx):
        e = np.linalg.norm(a[idx] - exact, axis=1) / np.linalg.norm(exact, axis=1)
        return float(np.median(e)), float(np.percentile(e, 99))

    # pytreegrav compiles on its first call: do that before any timing
    warm = np.random.default_rng(0).normal(size=(5000, 3))
    pytreegrav.Accel(warm, np.ones(5000), np.zeros(5000), theta=0.7, parallel=True,
                     method="tree")
    pytreegrav.Accel(warm, np.ones(5000), np.zeros(5000), parallel=True, method="bruteforce")

    runs = []
    for n in sizes:
        pos, _, mass = nb.plummer_sphere(n, seed=seed)
        h = np.zeros(n)
        idx = np.sort(np.random.default_rng(1).choice(n, min(n, N_CHECK), replace=False))
        exact = nb.accelerations(pos, mass, method="direct", targets=idx, workers=threads)
        jobs = {}
        for th in PTG_THETAS:
            jobs["pytreegrav", th, False] = partial(pytreegrav.Accel, pos, mass, h, theta=th,
                                                    parallel=True, method="tree")
        # mixed precision: the monopole only (the quadrupole's cells stay double)
        for code, extra in (("slodpy", {}), ("slodpy-mixed", {"precision": "mixed"})):
            for th, q in SLOD_GRID:
                if not (q and extra):
                    jobs[code, th, q] = partial(nb.accelerations, pos, mass,
                                                method="barnes-hut", theta=th, quadrupole=q,
                                                workers=threads, **extra)
        if n <= DIRECT_MAX_N:
            jobs["pytreegrav-brute", None, False] = partial(
                pytreegrav.Accel, pos, mass, h, parallel=True, method="bruteforce")
            jobs["slodpy-direct", None, False] = partial(
                nb.accelerations, pos, mass, method="direct", workers=threads)
        best = dict.fromkeys(jobs, np.inf)
        errs = {}
        # heavy direct sums once only at the largest direct size
        for r in range(repeats):
            for key, fn in jobs.items():
                if key[0].endswith(("brute", "direct")) and n >= DIRECT_MAX_N and r > 0:
                    continue
                time.sleep(0.2)  # let the other code's idle worker threads stop spinning
                t0 = time.perf_counter()
                a = fn()
                dt = time.perf_counter() - t0
                best[key] = min(best[key], dt)
                if key not in errs:
                    errs[key] = rel_p(a, exact, idx)
                print(f"  N={n:>8d} {key[0]:>17s} theta={key[1]} quad={key[2]}: "
                      f"{dt:.4f} s  median {errs[key][0]:.2e}  p99 {errs[key][1]:.2e}",
                      flush=True)
        for key in jobs:
            runs.append({"n": n, "code": key[0], "theta": key[1], "quadrupole": key[2],
                         "time_s": best[key], "median_err": errs[key][0],
                         "p99_err": errs[key][1]})
    return runs


def _fastest_within(runs, code, p99):
    """The fastest of ``code``'s runs whose p99 error is at most ``p99``, or None."""
    ok = [r for r in runs if r["code"] == code and r["p99_err"] <= p99]
    return min(ok, key=lambda r: r["time_s"]) if ok else None


def summarize(runs, sizes):
    """Per N: pytreegrav at 0.7, slodpy's matched configuration, and the direct sums."""
    import numpy as np

    rows = []
    for n in sizes:
        at = [r for r in runs if r["n"] == n]
        ptg = next(r for r in at if r["code"] == "pytreegrav" and r["theta"] == 0.7)
        slod = _fastest_within(at, "slodpy", ptg["p99_err"])
        mixed = _fastest_within(at, "slodpy-mixed", ptg["p99_err"])
        brute = next((r for r in at if r["code"] == "pytreegrav-brute"), None)
        direct = next((r for r in at if r["code"] == "slodpy-direct"), None)
        rows.append({"n": n, "pytreegrav": ptg, "slodpy": slod, "pytreegrav_brute": brute,
                     "slodpy_direct": direct,
                     "tree_ratio": slod["time_s"] / ptg["time_s"] if slod else None,
                     "slodpy_mixed": mixed,
                     "mixed_ratio": mixed["time_s"] / ptg["time_s"] if mixed else None,
                     "direct_ratio": (direct["time_s"] / brute["time_s"]
                                      if brute and direct else None)})
    slopes = {}
    for name, pick in (("slodpy barnes-hut (matched theta)", lambda r: r["slodpy"]),
                       ("slodpy barnes-hut, mixed precision (matched theta)",
                        lambda r: r["slodpy_mixed"]),
                       ("pytreegrav tree (theta 0.7)", lambda r: r["pytreegrav"]),
                       ("slodpy direct", lambda r: r["slodpy_direct"]),
                       ("pytreegrav brute force", lambda r: r["pytreegrav_brute"])):
        pts = [(r["n"], pick(r)["time_s"]) for r in rows if pick(r)]
        if len(pts) >= 2:
            x, y = np.log10(np.array(pts, dtype=float)).T
            slopes[name] = float(np.polyfit(x, y, 1)[0])
    return rows, slopes


def markdown(result) -> str:
    rows, slopes, fc = result["summary"], result["slopes"], result["first_call"]
    out = [f"Plummer sphere, G = 1, no softening, {result['threads']} threads, best of "
           f"{result['repeats']}; error = relative acceleration error on {N_CHECK} bodies "
           "against exact direct summation.", "",
           "| N | pytreegrav tree θ=0.7: time (p99) | slodpy Barnes-Hut: θ, time (p99) | "
           "ratio | mixed precision: θ, time (p99) | ratio | pytreegrav brute | "
           "slodpy direct | ratio |",
           "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]

    def arm(s):
        return (f"{s['theta']}{' quad' if s['quadrupole'] else ''}, {s['time_s']:.3f} s "
                f"({s['p99_err']:.1e})") if s else "none matched"

    for r in rows:
        p = r["pytreegrav"]
        ratio = f"{r['tree_ratio']:.2f}x" if r["tree_ratio"] else "-"
        mratio = f"{r['mixed_ratio']:.2f}x" if r.get("mixed_ratio") else "-"
        b, d = r["pytreegrav_brute"], r["slodpy_direct"]
        bt = f"{b['time_s']:.3f} s" if b else "-"
        dt = f"{d['time_s']:.3f} s" if d else "-"
        dr = f"{r['direct_ratio']:.2f}x" if r["direct_ratio"] else "-"
        out.append(f"| {r['n']:.0e} | {p['time_s']:.3f} s ({p['p99_err']:.1e}) | "
                   f"{arm(r['slodpy'])} | {ratio} | {arm(r.get('slodpy_mixed'))} | {mratio} | "
                   f"{bt} | {dt} | {dr} |")
    out += ["", "Slope of log time against log N:", ""]
    out += [f"- {k}: {v:.2f}" for k, v in slopes.items()]
    out += ["", f"First call in a fresh process (N = {fc['slodpy']['n']}, seconds):", "",
            "| code | import | first call | second call | overhead (import + first - second) |",
            "| --- | --- | --- | --- | --- |"]
    for code, f in fc.items():
        out.append(f"| {code} | {f['import_s']:.2f} | {f['first_call_s']:.2f} | "
                   f"{f['second_call_s']:.3f} | {f['overhead_s']:.2f} |")
    return "\n".join(out)


def plot(result, path=PNG_PATH):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs, rows = result["runs"], result["summary"]
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.3))
    series = (("slodpy Barnes-Hut (matched θ)", "slodpy", "C0", "o-"),
              ("slodpy Barnes-Hut, mixed precision (matched θ)", "slodpy_mixed", "C3", "d-"),
              ("pytreegrav tree (θ = 0.7)", "pytreegrav", "C1", "s-"),
              ("slodpy direct", "slodpy_direct", "C0", "o--"),
              ("pytreegrav brute force", "pytreegrav_brute", "C1", "s--"))
    for label, key, color, style in series:
        pts = [(r["n"], r[key]["time_s"]) for r in rows if r.get(key)]
        if pts:
            x, y = zip(*pts, strict=True)
            slope = result["slopes"].get(_slope_name(key))
            lab = label + (f", slope {slope:.2f}" if slope is not None else "")
            ax1.loglog(x, y, style, color=color, label=lab)
    ax1.set_xlabel("N (bodies)")
    ax1.set_ylabel(f"time per evaluation (s), {result['threads']} threads")
    ax1.set_title("Time against N, Plummer sphere")
    ax1.grid(True, which="both", alpha=0.3)
    ax1.legend(fontsize=8)
    nmax = max(r["n"] for r in runs)
    for code, quad, color, style, label in (
            ("slodpy", False, "C0", "o-", "slodpy monopole"),
            ("slodpy", True, "C2", "^-", "slodpy quadrupole"),
            ("slodpy-mixed", False, "C3", "d-", "slodpy monopole, mixed precision"),
            ("pytreegrav", False, "C1", "s-", "pytreegrav")):
        pts = sorted((r["time_s"], r["p99_err"], r["theta"]) for r in runs
                     if r["n"] == nmax and r["code"] == code and r["quadrupole"] == quad)
        if pts:
            t, e, th = zip(*pts, strict=True)
            ax2.loglog(t, e, style, color=color, label=label)
            for ti, ei, thi in pts:
                ax2.annotate(f"{thi:g}", (ti, ei), fontsize=7, xytext=(3, 3),
                             textcoords="offset points")
    ax2.set_xlabel("time per evaluation (s)")
    ax2.set_ylabel("p99 relative force error")
    ax2.set_title(f"Error against time, N = {nmax:.0e} (labels: θ)")
    ax2.grid(True, which="both", alpha=0.3)
    ax2.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _slope_name(key):
    return {"slodpy": "slodpy barnes-hut (matched theta)",
            "slodpy_mixed": "slodpy barnes-hut, mixed precision (matched theta)",
            "pytreegrav": "pytreegrav tree (theta 0.7)",
            "slodpy_direct": "slodpy direct",
            "pytreegrav_brute": "pytreegrav brute force"}[key]


def provenance(threads: int) -> dict:
    """Commit, date, machine load, thread count and pair-kernel level, for every results file.

    The fields of :func:`slodpy.log.provenance` (slodpy's version among them), then
    this script's: the commit marked ``-dirty`` with uncommitted changes, the
    threads the run uses, the machine, and ``kernels``: the n-body pair kernels
    the run used (``"avx512"``, ``"avx2"`` or ``"portable"``) and the levels the
    CPU has (``kernel_levels``).
    """
    import datetime

    import slodpy.log
    import slodpy.nbody as nb

    commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                            cwd=ROOT).stdout.strip()
    dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                           capture_output=True, text=True, cwd=ROOT).stdout.strip()
    return {**slodpy.log.provenance(),
            "commit": commit + ("-dirty" if dirty else ""),
            "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
            "loadavg": list(os.getloadavg()), "threads": threads,
            "kernels": nb.simd_level(), "kernel_levels": list(nb.simd_levels()),
            "machine": {"cpu": platform.processor() or platform.machine(),
                        "cpu_model": _cpu_model(),
                        "cores": os.cpu_count(), "python": platform.python_version()}}


def _cpu_model() -> str:
    """'model name (family F, model M)' from /proc/cpuinfo, or '' where there is none."""
    try:
        info = Path("/proc/cpuinfo").read_text().splitlines()
    except OSError:
        return ""
    fields = {}
    for line in info:
        key, _, value = line.partition(":")
        fields.setdefault(key.strip(), value.strip())
    if "model name" not in fields:
        return ""
    return f"{fields['model name']} (family {fields.get('cpu family', '?')}, " \
           f"model {fields.get('model', '?')})"


def tidal_cost(sizes, threads, repeats, seed=2024):
    """Time of accelerations with and without ``tidal=True``, arms interleaved.

    Also the tidal tensor's error against direct summation's on N_CHECK bodies
    (relative Frobenius norm), at theta = 0.7 and 0.5.
    """
    import numpy as np

    import slodpy.nbody as nb

    rows = []
    for n in sizes:
        pos, _, mass = nb.plummer_sphere(n, seed=seed)
        idx = np.sort(np.random.default_rng(1).choice(n, min(n, N_CHECK), replace=False))
        _, exact = nb.accelerations(pos, mass, method="direct", targets=idx, tidal=True,
                                    workers=threads)
        norm = np.linalg.norm(exact, axis=(1, 2))
        for theta in (0.7, 0.5):
            for quad in (False, True):
                kw = dict(method="barnes-hut", theta=theta, quadrupole=quad, workers=threads)
                best = {False: np.inf, True: np.inf}
                for _ in range(repeats):
                    for tidal in (False, True):   # ABAB: both arms share the noise
                        t0 = time.perf_counter()
                        res = nb.accelerations(pos, mass, tidal=tidal, **kw)
                        best[tidal] = min(best[tidal], time.perf_counter() - t0)
                e = np.linalg.norm(res[1][idx] - exact, axis=(1, 2)) / norm
                row = {"n": n, "theta": theta, "quadrupole": quad, "time_acc_s": best[False],
                       "time_acc_tidal_s": best[True], "ratio": best[True] / best[False],
                       "tidal_median_err": float(np.median(e)),
                       "tidal_p99_err": float(np.percentile(e, 99))}
                rows.append(row)
                print(f"  N={n:>8d} theta={theta} quad={quad}: acc {best[False]:.3f} s, "
                      f"acc+tidal {best[True]:.3f} s ({row['ratio']:.2f}x); tidal error "
                      f"median {row['tidal_median_err']:.1e} p99 {row['tidal_p99_err']:.1e}",
                      flush=True)
    return rows


# ---------------------------------------------------------------------------
# hard cases (issue 14): where a plain size/distance opening test fails
# ---------------------------------------------------------------------------

def off_centre_clump(n, seed=0):
    """A Plummer sphere (a = 1, mass 1, 90 % of the bodies) and a dense Plummer
    clump (a = 0.01, mass 0.5, 10 % of the bodies) 3 units off-centre."""
    import numpy as np

    import slodpy.nbody as nb

    nc = n // 10
    pos, _, m = nb.plummer_sphere(n - nc, seed=seed)
    pc, _, mc = nb.plummer_sphere(nc, seed=seed + 1, a=0.01, mass=0.5)
    return np.vstack([pos, pc + np.array([3.0, 0.4, -0.2])]), np.r_[m, mc]


def two_spheres(n, seed=0):
    """Two Plummer spheres of equal mass and body count, a = 1 and a = 0.02
    (densities 1.25e5 apart), 5.2 units apart."""
    import numpy as np

    import slodpy.nbody as nb

    h = n // 2
    p1, _, m1 = nb.plummer_sphere(n - h, seed=seed, a=1.0)
    p2, _, m2 = nb.plummer_sphere(h, seed=seed + 1, a=0.02)
    return np.vstack([p1, p2 + np.array([5.0, 1.0, 0.5])]), np.r_[m1, m2]


def thin_disk(n, seed=0):
    """An exponential disk (surface density ~ exp(-R), scale length 1) with a
    sech^2 vertical profile of scale height 0.01: aspect ratio 1:100."""
    import numpy as np

    rng = np.random.default_rng(seed)
    R = rng.gamma(2.0, 1.0, n)          # p(R) ~ R exp(-R): exponential surface density
    phi = rng.uniform(0.0, 2.0 * np.pi, n)
    z = 0.01 * np.arctanh(rng.uniform(-1.0, 1.0, n))
    return np.column_stack([R * np.cos(phi), R * np.sin(phi), z]), np.full(n, 1.0 / n)


def plain_plummer(n, seed=0):
    """The reference: one Plummer sphere."""
    import slodpy.nbody as nb

    pos, _, m = nb.plummer_sphere(n, seed=seed)
    return pos, m


HARD_CASES = {"plummer": plain_plummer, "off-centre clump": off_centre_clump,
              "two spheres": two_spheres, "thin disk": thin_disk}
#: arms of the hard-case run: (theta, quadrupole), each in double and mixed precision
#: (the monopole in steps of 0.05: at coarse theta a step of 0.1 moves p99 by half,
#: so the equal-p99 search would otherwise stop well short of pytreegrav's p99)
HARD_SLOD = [(round(0.3 + 0.05 * k, 2), False) for k in range(19)] + \
            [(t, True) for t in (0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.1, 1.2)]
#: the codes of the hard-case run: double, precision="mixed", the old opening test
HARD_CODES = ("slodpy", "slodpy-mixed", "slodpy-old")
HARD_PTG = (0.9, 0.7, 0.5, 0.4, 0.3)


def hard_cases(n, threads, repeats, seed=2024, with_old=True):
    """slodpy (robust, in double and in mixed precision, and for reference the old
    opening test in double) against pytreegrav.

    Every arm of a case runs once per round, the rounds interleave the codes;
    time is the best round. Error: median, p99 and max of the relative
    acceleration error on N_CHECK bodies against exact direct summation.
    """
    import numpy as np
    import pytreegrav

    import slodpy.nbody as nb

    warm = np.random.default_rng(0).normal(size=(5000, 3))
    pytreegrav.Accel(warm, np.ones(5000), np.zeros(5000), theta=0.7, parallel=True,
                     method="tree")
    runs = []
    for name, make in HARD_CASES.items():
        pos, mass = make(n, seed=seed)
        h = np.zeros(n)
        idx = np.sort(np.random.default_rng(1).choice(n, min(n, N_CHECK), replace=False))
        exact = nb.accelerations(pos, mass, method="direct", targets=idx, workers=threads)
        norm = np.linalg.norm(exact, axis=1)
        jobs = {}
        for th in HARD_PTG:
            jobs["pytreegrav", th, False] = partial(pytreegrav.Accel, pos, mass, h, theta=th,
                                                    parallel=True, method="tree")
        for th, q in HARD_SLOD:
            jobs["slodpy", th, q] = partial(nb.accelerations, pos, mass, method="barnes-hut",
                                            theta=th, quadrupole=q, workers=threads)
            jobs["slodpy-mixed", th, q] = partial(nb.accelerations, pos, mass,
                                                  method="barnes-hut", theta=th,
                                                  quadrupole=q, workers=threads,
                                                  precision="mixed")
            if with_old and th <= 1.0 and round(th, 1) == th:   # the old test: every 0.1
                jobs["slodpy-old", th, q] = partial(_old_opening, pos, mass, theta=th,
                                                    quadrupole=q, workers=threads)
        best = dict.fromkeys(jobs, np.inf)
        errs = {}
        for _ in range(repeats):
            for key, fn in jobs.items():
                time.sleep(0.05)  # let the other code's idle worker threads stop spinning
                t0 = time.perf_counter()
                a = fn()
                best[key] = min(best[key], time.perf_counter() - t0)
                if key not in errs:
                    e = np.linalg.norm(a[idx] - exact, axis=1) / norm
                    errs[key] = (float(np.median(e)), float(np.percentile(e, 99)),
                                 float(e.max()))
        for key in jobs:
            r = {"case": name, "n": n, "code": key[0], "theta": key[1], "quadrupole": key[2],
                 "time_s": best[key], "median_err": errs[key][0], "p99_err": errs[key][1],
                 "max_err": errs[key][2]}
            runs.append(r)
            print(f"  {name:>16s} {key[0]:>12s} theta={key[1]} quad={key[2]:d}: "
                  f"{r['time_s']:.3f} s  median {r['median_err']:.1e}  p99 {r['p99_err']:.2e}"
                  f"  max {r['max_err']:.1e}", flush=True)
    return runs


def _old_opening(pos, mass, **kw):
    import slodpy.nbody as nb

    nb._ROBUST_OPENING = False
    try:
        return nb.accelerations(pos, mass, method="barnes-hut", **kw)
    finally:
        nb._ROBUST_OPENING = True


def hard_summary(runs):
    """Per case: each code at equal theta, and at equal p99 (the fastest slodpy
    arm at least as accurate as each pytreegrav theta)."""
    out = []
    for case in HARD_CASES:
        at = [r for r in runs if r["case"] == case]
        for ptg in (r for r in at if r["code"] == "pytreegrav"):
            row = {"case": case, "pytreegrav": ptg}
            for code in HARD_CODES:
                for q in (False, True):
                    same = [r for r in at if r["code"] == code and r["quadrupole"] == q
                            and r["theta"] == ptg["theta"]]
                    row[f"{code}{'-quad' if q else ''}@theta"] = same[0] if same else None
                fast = _fastest_within(at, code, ptg["p99_err"])
                row[f"{code}@p99"] = fast
                row[f"{code}@p99_ratio"] = fast["time_s"] / ptg["time_s"] if fast else None
            out.append(row)
    return out


def hard_markdown(result) -> str:
    def e(r):
        return "-" if r is None else f"{r['median_err']:.1e} / {r['p99_err']:.1e} / " \
                                     f"{r['max_err']:.1e}"

    def arm(r):
        if r is None:
            return "none"
        return f"{r['theta']}{' quad' if r['quadrupole'] else ''}, {r['time_s']:.3f} s " \
               f"(p99 {r['p99_err']:.1e})"

    rows = result["summary"]
    out = [f"N = {result['n']:.0e}, {result['threads']} threads, best of {result['repeats']}; "
           "error = median / p99 / max of |a - a_exact| / |a_exact| on "
           f"{N_CHECK} bodies.", "", "Equal theta:", "",
           "| case | θ | pytreegrav | slodpy monopole | slodpy quadrupole | "
           "slodpy monopole, mixed | slodpy monopole, old test |",
           "| --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        out.append(f"| {r['case']} | {r['pytreegrav']['theta']} | {e(r['pytreegrav'])} | "
                   f"{e(r['slodpy@theta'])} | {e(r['slodpy-quad@theta'])} | "
                   f"{e(r.get('slodpy-mixed@theta'))} | {e(r.get('slodpy-old@theta'))} |")

    def ratio(x):
        return "-" if x is None else f"{x:.2f}x"

    out += ["", "Equal p99 (fastest slodpy arm of each code with p99 <= pytreegrav's):", "",
            "| case | pytreegrav θ, time (p99) | double: arm | ratio | mixed: arm | ratio | "
            "old test: arm | ratio |", "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        p = r["pytreegrav"]
        cells = " | ".join(f"{arm(r.get(f'{c}@p99'))} | {ratio(r.get(f'{c}@p99_ratio'))}"
                           for c in HARD_CODES)
        out.append(f"| {r['case']} | {p['theta']}, {p['time_s']:.3f} s (p99 {p['p99_err']:.1e})"
                   f" | {cells} |")
    return "\n".join(out)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=float, nargs="+", default=[1e4, 1e5, 1e6])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", type=Path, default=JSON_PATH)
    ap.add_argument("--png", type=Path, default=PNG_PATH)
    ap.add_argument("--plot-only", action="store_true", help="redraw from the JSON")
    ap.add_argument("--hard-cases", action="store_true",
                    help="off-centre clump, two spheres, thin disk against pytreegrav "
                         "(N = first --sizes, default 1e5); writes nbody_hard.json")
    ap.add_argument("--tidal-cost", action="store_true",
                    help="time tidal=True against plain accelerations; writes nbody_tidal.json")
    ap.add_argument("--kernels", default="best", choices=["best", "portable", "avx2", "avx512"],
                    help="n-body pair kernels (default: the best the CPU has; recorded in "
                         "the JSON as 'kernels')")
    args = ap.parse_args(argv)
    if not args.plot_only:
        import slodpy.nbody as nb

        nb.use_simd(True if args.kernels == "best" else args.kernels)
    cmd = "python benchmarks/nbody_scaling.py " + " ".join(
        argv if argv is not None else sys.argv[1:])
    if args.hard_cases:
        os.environ.update({k: v for k, v in thread_env(args.threads).items()
                           if k in ("OMP_NUM_THREADS", "NUMBA_NUM_THREADS")})
        n = int(args.sizes[0]) if args.sizes != [1e4, 1e5, 1e6] else 100_000
        runs = hard_cases(n, args.threads, args.repeats)
        result = {**provenance(args.threads), "command": cmd, "repeats": args.repeats,
                  "n": n, "runs": runs, "summary": hard_summary(runs)}
        HARD_JSON.parent.mkdir(parents=True, exist_ok=True)
        HARD_JSON.write_text(json.dumps(result, indent=1))
        print(hard_markdown(result))
        print(f"wrote {HARD_JSON}")
        return
    if args.tidal_cost:
        os.environ.update({k: v for k, v in thread_env(args.threads).items()
                           if k in ("OMP_NUM_THREADS", "NUMBA_NUM_THREADS")})
        sizes = [int(s) for s in args.sizes]
        result = {**provenance(args.threads), "command": cmd, "repeats": args.repeats,
                  "runs": tidal_cost(sizes, args.threads, args.repeats)}
        TIDAL_JSON.parent.mkdir(parents=True, exist_ok=True)
        TIDAL_JSON.write_text(json.dumps(result, indent=1))
        print(f"wrote {TIDAL_JSON}")
        return
    if args.plot_only:
        result = json.loads(args.json.read_text())
    else:
        os.environ.update({k: v for k, v in thread_env(args.threads).items()
                           if k in ("OMP_NUM_THREADS", "NUMBA_NUM_THREADS")})
        sizes = [int(s) for s in args.sizes]
        fc = {code: first_call(code, args.threads) for code in FIRST_CALL_CODES}
        print("first call:", fc, flush=True)
        runs = measure(sizes, args.threads, args.repeats)
        summary, slopes = summarize(runs, sizes)
        result = {**provenance(args.threads), "repeats": args.repeats, "sizes": sizes,
                  "command": cmd, "first_call": fc, "runs": runs, "summary": summary,
                  "slopes": slopes}
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=1))
    plot(result, args.png)
    print(markdown(result))


if __name__ == "__main__":
    main()
