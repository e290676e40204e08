"""Barnes-Hut error against theta and time against N, from the n-body benchmark JSON.

    python paper_figures/nbody_accuracy.py nbody_theta.json nbody_scaling.json --out figs/nbody

The JSON is written by paper_figures/nbody_error_vs_theta.py and
benchmarks/nbody_scaling.py.
"""

import argparse

from slodpy import figures


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("json", nargs="+")
    ap.add_argument("--out", default="nbody_accuracy")
    args = ap.parse_args(argv)
    figures.nbody_accuracy(args.json, out=args.out)


if __name__ == "__main__":
    main()
