"""Barnes-Hut force error against the opening parameter theta (compute, then plot).

For a Plummer sphere and a uniform cube of N bodies, the relative acceleration
error ``|a_BH - a_direct| / |a_direct|`` over a random subset of bodies, its
median and 99th percentile, monopole and quadrupole, for a grid of theta.

Usage::

    python paper_figures/nbody_error_vs_theta.py            # compute and plot
    python paper_figures/nbody_error_vs_theta.py --plot-only

Writes ``paper_figures/data/nbody_error_vs_theta.json`` and
``docs/img/nbody_error_vs_theta.{png,pdf}``, and prints the table that the
docstring of :mod:`slodpy.nbody` quotes. (The figures module will draw this
figure from the same JSON once it exists.)
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
JSON_PATH = ROOT / "paper_figures" / "data" / "nbody_error_vs_theta.json"
FIG_PATH = ROOT / "docs" / "img" / "nbody_error_vs_theta"
THETAS = (0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.2)


def compute(n: int, n_check: int, seed: int) -> dict:
    import slodpy.nbody as nb

    rng = np.random.default_rng(seed)
    systems = {"plummer": nb.plummer_sphere(n, seed=seed)[0],
               "cube": rng.uniform(-1.0, 1.0, (n, 3))}
    mass = np.full(n, 1.0 / n)
    idx = np.sort(rng.choice(n, min(n, n_check), replace=False))
    out = {"n": n, "n_check": len(idx), "seed": seed, "thetas": list(THETAS), "systems": {}}
    for name, pos in systems.items():
        exact = nb.accelerations(pos, mass, method="direct", targets=idx)
        rows = []
        for quad in (False, True):
            for theta in THETAS:
                a = nb.accelerations(pos, mass, method="barnes-hut", theta=theta,
                                     quadrupole=quad)[idx]
                e = np.linalg.norm(a - exact, axis=1) / np.linalg.norm(exact, axis=1)
                rows.append({"theta": theta, "quadrupole": quad,
                             "median": float(np.median(e)),
                             "p99": float(np.percentile(e, 99))})
                print(f"{name:8s} theta={theta:<4} quad={quad!s:5} median {rows[-1]['median']:.2e}"
                      f"  p99 {rows[-1]['p99']:.2e}", flush=True)
        out["systems"][name] = rows
    return out


def plot(data: dict, path: Path = FIG_PATH) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
    for ax, (name, rows) in zip(axes, data["systems"].items(), strict=True):
        for quad, color in ((False, "C0"), (True, "C2")):
            sel = [r for r in rows if r["quadrupole"] == quad]
            th = [r["theta"] for r in sel]
            label = "quadrupole" if quad else "monopole"
            ax.loglog(th, [r["p99"] for r in sel], "o-", color=color, label=f"{label}, p99")
            ax.loglog(th, [r["median"] for r in sel], "o--", color=color, mfc="none",
                      label=f"{label}, median")
        ax.set_title(f"{'Plummer sphere' if name == 'plummer' else 'uniform cube'}, "
                     f"N = {data['n']:.0e}")
        ax.set_xlabel("opening parameter θ")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("relative acceleration error")
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    for ext in ("png", "pdf"):
        fig.savefig(path.with_suffix("." + ext), dpi=130)
    plt.close(fig)


def table(data: dict, system: str = "plummer") -> str:
    rows = {(r["theta"], r["quadrupole"]): r for r in data["systems"][system]}
    lines = ["theta  median mono  p99 mono   median quad  p99 quad"]
    for th in data["thetas"]:
        m, q = rows[th, False], rows[th, True]
        lines.append(f"{th:<5}  {m['median']:.1e}      {m['p99']:.1e}    "
                     f"{q['median']:.1e}      {q['p99']:.1e}")
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=100_000)
    ap.add_argument("--n-check", type=int, default=5000)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--json", type=Path, default=JSON_PATH)
    ap.add_argument("--plot-only", action="store_true")
    args = ap.parse_args(argv)
    if args.plot_only:
        data = json.loads(args.json.read_text())
    else:
        data = compute(args.n, args.n_check, args.seed)
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(data, indent=1))
    plot(data)
    for name in data["systems"]:
        print(f"\n{name}:\n" + table(data, name))


if __name__ == "__main__":
    main()
