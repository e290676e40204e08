"""Frame time against the number of alive particles, one series per run.

    python paper_figures/frame_time_vs_particles.py full.h5 slod.h5 --out figs/frame_time
"""

import argparse

from slodpy import figures


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("logs", nargs="+", metavar="[LABEL=]LOG")
    ap.add_argument("--target-fps", type=float, default=None)
    ap.add_argument("--out", default="frame_time_vs_particles")
    args = ap.parse_args(argv)
    logs = dict(x.split("=", 1) for x in args.logs) if all("=" in x for x in args.logs) \
        else args.logs
    figures.frame_time_vs_particles(logs, target_fps=args.target_fps, out=args.out)


if __name__ == "__main__":
    main()
