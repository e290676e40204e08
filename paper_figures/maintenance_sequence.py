"""The maintenance sequence (e.g. max cluster size switching from 4 to 2) as small multiples.

    python paper_figures/maintenance_sequence.py switch.h5 --steps 10 11 12 13 --out figs/maint
"""

import argparse

from slodpy import figures


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("log")
    ap.add_argument("--steps", type=int, nargs="*", default=None,
                    help="snapshot steps to draw (default: spread over the log)")
    ap.add_argument("--axes", type=int, nargs=2, default=(0, 2))
    ap.add_argument("--ncols", type=int, default=4)
    ap.add_argument("--out", default="maintenance_sequence")
    args = ap.parse_args(argv)
    figures.maintenance_sequence(args.log, steps=args.steps or None, axes=tuple(args.axes),
                                 ncols=args.ncols, out=args.out)


if __name__ == "__main__":
    main()
