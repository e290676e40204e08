"""Frame rate over time: full detail, fixed SLOD, SLOD with the controller, and the target.

    python paper_figures/frame_rate.py full.h5 slod.h5 controlled.h5 --out figs/frame_rate
    python paper_figures/frame_rate.py "full detail=full.h5" "SLOD=slod.h5" --target-fps 30

A log given as LABEL=PATH is drawn under that label; otherwise the label says
what kind of run the log holds.
"""

import argparse

from slodpy import figures


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("logs", nargs="+", metavar="[LABEL=]LOG")
    ap.add_argument("--target-fps", type=float, default=None, help="frames/s (default: from logs)")
    ap.add_argument("--smooth", type=int, default=5, help="steps in the moving mean")
    ap.add_argument("--out", default="frame_rate", help="output path without extension")
    args = ap.parse_args(argv)
    if all("=" in x for x in args.logs):
        logs = dict(x.split("=", 1) for x in args.logs)
    else:
        logs = args.logs
    figures.frame_rate(logs, target_fps=args.target_fps, smooth=args.smooth, out=args.out)


if __name__ == "__main__":
    main()
