"""Cluster count and the frame-rate controller's parameters over time, from one SLOD log.

    python paper_figures/clusters_and_params.py controlled.h5 --out figs/clusters
"""

import argparse

from slodpy import figures


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("log")
    ap.add_argument("--out", default="clusters_and_params")
    args = ap.parse_args(argv)
    figures.clusters_and_params(args.log, out=args.out)


if __name__ == "__main__":
    main()
