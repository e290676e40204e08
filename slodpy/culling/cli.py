"""``slodpy run park``: the park of rides under one of the four culling modes.

Example::

    slodpy run park --rides 1000 --culling statistical --steps 900 --log park.h5
"""

from __future__ import annotations

import os

import numpy as np

__all__ = ["main", "default_model_path"]


def default_model_path() -> str:
    """Where the tilt-a-whirl re-entry model is cached: ``$SLODPY_CACHE`` or ~/.cache/slodpy."""
    base = os.environ.get("SLODPY_CACHE") or os.path.join(os.path.expanduser("~"), ".cache",
                                                          "slodpy")
    return os.path.join(base, "tiltawhirl_model.h5")


def _fraction(text):
    import argparse

    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--bumper-fraction must be a number, got {text!r}") \
            from None
    if not 0.0 <= v < 1.0:
        raise argparse.ArgumentTypeError(f"--bumper-fraction must be in [0, 1), got {text}")
    return v


def _parser(prog):
    from slodpy.cli import _nonneg_int, _Parser, _positive_float, _positive_int

    p = _Parser(prog=prog, description="A park of tilt-a-whirls, culled by view "
                "(Chenney & Forsyth 1997).")
    p.add_argument("--rides", type=_positive_int("--rides"), default=200, metavar="N",
                   help="systems in the park (default 200)")
    p.add_argument("--culling", choices=["off", "pause", "catchup", "statistical"],
                   default="statistical", help="what happens out of view (default statistical)")
    p.add_argument("--steps", type=_nonneg_int("--steps"), default=900,
                   help="frames (default 900)")
    p.add_argument("--dt", type=_positive_float("--dt"), default=1 / 30,
                   help="frame time and integrator step, s (default 1/30)")
    p.add_argument("--seed", type=_nonneg_int("--seed"), default=0, help="random seed")
    p.add_argument("--bumper-fraction", type=_fraction, default=0.2, metavar="F",
                   help="share of the systems that are bumper-car arenas (default 0.2)")
    p.add_argument("--log", default=None, metavar="FILE", help="write per-step stats (HDF5)")
    p.add_argument("--model", default=None, metavar="FILE",
                   help="re-entry model (distribution) file, built there if missing "
                   f"(default {default_model_path()})")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def main(argv=None, prog="slodpy run park") -> int:
    """Run the park; print a one-line summary; returns the exit code."""
    from slodpy.culling.park import Park, culling_model
    from slodpy.log import Recorder

    try:
        args = _parser(prog).parse_args(argv)
    except SystemExit as exc:       # usage errors (one line, code 2) and --help (code 0)
        return int(exc.code or 0)
    progress = False if args.no_progress else None
    model = None
    if args.culling == "statistical":
        path = args.model or default_model_path()
        os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
        model = culling_model(path, h=args.dt, progress=progress)
    park = Park(args.rides, args.culling, dt=args.dt, seed=args.seed, model=model,
                bumper_fraction=args.bumper_fraction)
    rec = None
    if args.log:
        rec = Recorder(args.log, scene="park", params=park.meta(), seed=args.seed)
    try:
        stats = park.run(args.steps, recorder=rec, progress=progress)
    finally:
        if rec is not None:
            rec.close()
    wall = np.array([s["wall_time"] for s in stats]) if stats else np.zeros(1)
    inv = np.array([s["n_in_view"] for s in stats]) if stats else np.zeros(1)
    re = sum(s["n_reentries"] for s in stats)
    print(f"park ({args.culling}): {park.rides.n_rides} tilt-a-whirls and "
          f"{park.arenas.n_arenas} bumper arenas, {len(stats)} steps, "
          f"t = {park.t:.2f} s, median {np.median(inv):.0f} in view, {re} re-entries, "
          f"median {1e3 * np.median(wall):.3f} ms/step, worst {1e3 * wall.max():.3f} ms"
          + (f"; log written to {args.log}" if args.log else ""))
    return 0
