"""A region snapshot: particles coloured by cluster, region outlines, grid cells and kd splits.

    python paper_figures/region_snapshot.py fountain.h5 --index -1 --axes 0 2 --out figs/region
"""

import argparse

from slodpy import figures


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("log")
    ap.add_argument("--index", type=int, default=-1, help="snapshot index (-1: the last)")
    ap.add_argument("--axes", type=int, nargs=2, default=(0, 2), help="coordinates to project on")
    ap.add_argument("--out", default="region_snapshot")
    args = ap.parse_args(argv)
    figures.region_snapshot(args.log, index=args.index, axes=tuple(args.axes), out=args.out)


if __name__ == "__main__":
    main()
