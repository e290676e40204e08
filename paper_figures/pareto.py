"""Speed against error: the Pareto front of a sweep (a table saved by slodpy.sweep).

    python paper_figures/pareto.py sweep_fountain.h5 --error pos_rms --out figs/pareto
"""

import argparse

from slodpy import figures


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sweep", help="HDF5 sweep table")
    ap.add_argument("--error", default="pos_rms", help="metric column (see slodpy.metrics)")
    ap.add_argument("--out", default="pareto")
    args = ap.parse_args(argv)
    figures.pareto(args.sweep, error=args.error, out=args.out)


if __name__ == "__main__":
    main()
