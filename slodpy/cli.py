"""The ``slodpy`` command: run and resume scenes, the demo, and report the build."""

from __future__ import annotations

import argparse
import os
import platform
import sys

__all__ = ["main"]

#: Scenes of the other systems, each run by its own subpackage's command line:
#: ``slodpy run park ...`` calls ``slodpy.culling.cli.main(argv, prog)``.
SYSTEM_SCENES = {"park": "slodpy.culling.cli", "prairie": "slodpy.prairie.cli"}


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line and exit with code 2."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message}\n")


def _int_arg(name, minimum):
    """An argparse type: an integer >= ``minimum``, errors naming the option."""
    def conv(text):
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be an integer, got {text!r}") from None
        if v < minimum:
            raise argparse.ArgumentTypeError(f"{name} must be >= {minimum}, got {v}")
        return v
    return conv


def _positive_int(name):
    return _int_arg(name, 1)


def _nonneg_int(name):
    return _int_arg(name, 0)


def _positive_float(name):
    def conv(text):
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number, got {text!r}") from None
        if not (v > 0) or v == float("inf"):
            raise argparse.ArgumentTypeError(f"{name} must be a finite number > 0, got {text}")
        return v
    return conv


def _build_parser():
    from slodpy import scenes

    parser = _Parser(prog="slodpy", description="Simulation Level of Detail for particle systems.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True

    run = sub.add_parser("run", help="run a built-in scene")
    run.add_argument("scene", metavar="SCENE", choices=scenes.names(),
                     help="one of: " + ", ".join(scenes.names() + list(SYSTEM_SCENES))
                     + f" ({', '.join(SYSTEM_SCENES)}: see 'slodpy run NAME --help')")
    run.add_argument("--steps", type=_nonneg_int("--steps"), default=None,
                     help="steps to take (scene default if omitted)")
    run.add_argument("--dt", type=_positive_float("--dt"), default=None, help="step in seconds")
    run.add_argument("--seed", type=_nonneg_int("--seed"), default=0, help="random seed")
    run.add_argument("--n", type=_positive_int("--n"), default=None, dest="n",
                     help="particle count (scene-specific meaning: initial or target)")
    run.add_argument("--log", default=None, metavar="FILE", help="write an HDF5 log here")
    run.add_argument("--snapshot-every", type=_nonneg_int("--snapshot-every"), default=0,
                     metavar="K", help="store particle snapshots every K steps in the log")
    _add_slod_args(run)
    run.add_argument("--checkpoint-every", type=_positive_int("--checkpoint-every"),
                     default=None, metavar="K",
                     help="write a checkpoint every K steps (and at the end) into --out; "
                          "continue one with 'slodpy resume'")
    run.add_argument("--out", default=None, metavar="DIR",
                     help="folder of the checkpoints (default: the log's folder, else the "
                          "current one)")
    run.add_argument("--no-progress", action="store_true", help="no progress bar")

    res = sub.add_parser("resume", help="continue a run from a checkpoint, bit for bit")
    res.add_argument("checkpoint", metavar="CHECKPOINT", help="a checkpoint file (.h5)")
    res.add_argument("--steps", type=_nonneg_int("--steps"), required=True,
                     help="steps to take after the checkpoint")
    res.add_argument("--no-progress", action="store_true", help="no progress bar")

    demo = sub.add_parser("demo", help="run the demonstration and draw its figures")
    demo.add_argument("--out", default="slodpy-demo", metavar="DIR", help="output folder")
    demo.add_argument("--steps", type=_positive_int("--steps"), default=None)
    demo.add_argument("--no-progress", action="store_true", help="no progress bar")

    figs = sub.add_parser("figures", help="draw every figure a set of logs supports")
    figs.add_argument("logs", nargs="+", metavar="LOG",
                      help="HDF5 run logs, sweep tables (.h5) or n-body benchmark JSON")
    figs.add_argument("--out", default="figures", metavar="DIR", help="output folder")

    rep = sub.add_parser("reproduce", help="run every scene, draw every figure, write report.md")
    rep.add_argument("--out", default="slodpy-reproduce", metavar="DIR", help="output folder")
    rep.add_argument("--quick", action="store_true", help="small sizes (for CI)")
    rep.add_argument("--no-progress", action="store_true", help="no progress bar")

    sub.add_parser("info", help="versions, OpenMP and threads")

    sw = sub.add_parser("sweep", help="run a grid of SLOD settings; keeps results, resumes")
    sw.add_argument("scene", metavar="SCENE", choices=scenes.names(),
                    help="one of: " + ", ".join(scenes.names()))
    sw.add_argument("--grid", required=True, metavar="FILE.json",
                    help="JSON: a dict of SLODParams field -> list of values, or a list of dicts")
    sw.add_argument("--out", required=True, metavar="TABLE.h5", help="the table (HDF5)")
    sw.add_argument("--scheduler", default=None, metavar="ADDRESS",
                    help="a dask.distributed scheduler (default: local processes)")
    sw.add_argument("--workers", type=_nonneg_int("--workers"), default=2,
                    help="local processes without --scheduler (0: serial, in this process)")
    sw.add_argument("--steps", type=_positive_int("--steps"), default=None,
                    help="steps of each run (scene default if omitted)")
    sw.add_argument("--n", type=_positive_int("--n"), default=None, dest="n",
                    help="particle count passed to the scene")
    sw.add_argument("--seed", type=_nonneg_int("--seed"), default=0, help="random seed")
    sw.add_argument("--no-progress", action="store_true", help="no progress bar")
    return parser


def _add_slod_args(p):
    p.add_argument("--slod", nargs="?", const=True, default=False,
                   type=lambda v: v if v == "auto" else _bad_slod(v),
                   help="simulate with SLOD (scene's own regions); '--slod auto': only where "
                        "measured costs say it pays")
    p.add_argument("--max-cluster-size", type=_positive_int("--max-cluster-size"), default=None,
                   metavar="K")
    p.add_argument("--max-breadth", type=_positive_float("--max-breadth"), default=None,
                   metavar="B", help="metres")
    p.add_argument("--velocity-ratio", type=_positive_float("--velocity-ratio"), default=None)
    p.add_argument("--relative-angle", type=_positive_float("--relative-angle"), default=None,
                   help="degrees")
    p.add_argument("--target-fps", type=_positive_float("--target-fps"), default=None,
                   metavar="F", help="hold this frame rate by coarsening/refining")


def _bad_slod(value):
    raise argparse.ArgumentTypeError(f"--slod takes no value or 'auto', got {value!r}")


def _info() -> int:
    import h5py
    import numpy as np
    import scipy

    import slodpy
    from slodpy._core import _info

    rows = [
        ("slodpy", slodpy.__version__),
        ("python", platform.python_version()),
        ("platform", platform.platform()),
        ("numpy", np.__version__),
        ("scipy", scipy.__version__),
        ("h5py", f"{h5py.__version__} (HDF5 {h5py.version.hdf5_version})"),
        ("openmp", (f"yes (_OPENMP {_info.openmp_version()})" if _info.openmp_enabled()
                    else "no (compiled without OpenMP: kernels run on one thread)")),
        ("threads", str(_info.max_threads())),
        ("installed at", os.path.dirname(slodpy.__file__)),
    ]
    width = max(len(k) for k, _ in rows)
    for k, v in rows:
        print(f"{k:<{width}}  {v}")
    return 0


def _run(args) -> int:
    from slodpy import scenes
    from slodpy.log import Recorder

    overrides = {"seed": args.seed}
    if args.dt is not None:
        overrides["dt"] = args.dt
    if args.n is not None:
        overrides["n"] = args.n
    sim = scenes.build(args.scene, **overrides)
    scenes.configure_slod(sim, enabled=args.slod, max_cluster_size=args.max_cluster_size,
                          max_breadth=args.max_breadth, velocity_ratio=args.velocity_ratio,
                          relative_angle=args.relative_angle, target_fps=args.target_fps)
    steps = sim.meta["steps"] if args.steps is None else args.steps
    if args.out is not None and args.checkpoint_every is None:
        raise ValueError("--out is the folder of the checkpoints: it needs --checkpoint-every")
    out = args.out
    if out is None:
        out = os.path.dirname(os.path.abspath(args.log)) if args.log else os.getcwd()
    # what 'slodpy resume' needs to produce the same outputs, kept in the checkpoint
    sim.meta["cli"] = {"scene": args.scene,
                       "log": None if not args.log else os.path.abspath(args.log),
                       "snapshot_every": args.snapshot_every,
                       "checkpoint_every": args.checkpoint_every,
                       "out": os.path.abspath(out)}
    rec = None
    if args.log:
        os.makedirs(os.path.dirname(os.path.abspath(args.log)), exist_ok=True)
        rec = Recorder(args.log, scene=args.scene, params=sim.meta, seed=args.seed,
                       snapshot_every=args.snapshot_every)
        sim.add_hook(rec)
    try:
        stats = _advance(sim, steps, args.no_progress)
    finally:
        if rec is not None:
            rec.close()
    _summary(args.scene, sim, stats, args.log)
    if sim.auto is not None:
        for line in sim.auto.summary():
            print(f"auto: {line}")
    return 0


def checkpoint_path(folder, step) -> str:
    """Where ``slodpy run --checkpoint-every`` writes the checkpoint of ``step``.

    Parameters
    ----------
    folder : str
        The run's output folder (``--out``).
    step : int
        The step count the checkpoint is taken at.

    Returns
    -------
    str
        ``folder/checkpoint-<step, 9 digits>.h5``.
    """
    return os.path.join(folder, f"checkpoint-{step:09d}.h5")


def _advance(sim, steps, no_progress):
    """Take ``steps`` steps, saving a checkpoint at every multiple of the run's period."""
    cli = sim.meta["cli"]
    every = cli["checkpoint_every"]
    progress = not no_progress and None
    if not every:
        return sim.run(steps, progress=progress)
    os.makedirs(cli["out"], exist_ok=True)
    stats = []
    end = sim.step_count + steps
    while sim.step_count < end:
        upto = min(end, (sim.step_count // every + 1) * every)
        stats += sim.run(upto - sim.step_count, progress=progress)
        if sim.step_count % every == 0 or sim.step_count == end:
            sim.save(checkpoint_path(cli["out"], sim.step_count))
    return stats


def _resume(args) -> int:
    from slodpy.checkpoint import load
    from slodpy.log import Recorder

    sim = load(args.checkpoint)
    cli = (getattr(sim, "meta", None) or {}).get("cli")
    if not cli:
        raise ValueError(f"{args.checkpoint!r} was not written by 'slodpy run "
                         "--checkpoint-every': load it with slodpy.load in Python")
    rec = None
    if cli["log"]:
        rec = Recorder(cli["log"], snapshot_every=cli["snapshot_every"],
                       resume_at=sim.step_count)
        sim.add_hook(rec)
    start = sim.step_count
    try:
        stats = _advance(sim, args.steps, args.no_progress)
    finally:
        if rec is not None:
            rec.close()
    print(f"resumed {args.checkpoint} at step {start}")
    _summary(cli["scene"], sim, stats, cli["log"])
    return 0


def _summary(name, sim, stats, log):
    import numpy as np

    wall = np.array([s["wall_time"] for s in stats]) if stats else np.zeros(1)
    ent = stats[-1]["n_entities"] if stats else 0
    mode = "SLOD" if sim.slod is not None else "full detail"
    fps = 1.0 / np.median(wall) if np.median(wall) > 0 else float("inf")
    print(f"{name} ({mode}): {sim.step_count} steps, t = {sim.t:.3f} s simulated, "
          f"{sim.particles.n} particles, {ent} bodies stepped, "
          f"median {1e3 * np.median(wall):.2f} ms/step ({fps:.0f} fps)")
    last = stats[-1] if stats else {}
    if "target_frame_time" in last:
        print(_target_line(wall, last))
    if log:
        print(f"log written to {log}")


def _target_line(wall, last):
    """What became of ``--target-fps``: the second half's median frame against it, and
    whether the controller ended with nothing left to coarsen."""
    import numpy as np

    target = float(last["target_frame_time"])
    half = np.median(wall[len(wall) // 2:])
    line = (f"frame-rate target {1.0 / target:.0f} fps ({1e3 * target:.2f} ms): second half "
            f"median {1e3 * half:.2f} ms ({half / target:.2f}x the budget)")
    if last.get("ctrl_at_floor"):
        return (line + "; the controller has nothing left to coarsen: SLOD cannot go "
                "faster on this scene and machine (a lower --target-fps, or fewer particles)")
    if half > 1.1 * target:
        return line + "; the controller had coarsenings left when the run ended (more --steps)"
    return line
def _figures(args) -> int:
    from slodpy import figures

    paths = figures.draw_all(args.logs, args.out)
    for p in paths:
        print(p)
    print(f"{len(paths)} files written to {args.out}")
    return 0


def _demo(args) -> int:
    from slodpy import demo

    return demo.run_demo(args.out, steps=args.steps, progress=not args.no_progress and None)


def _sweep(args) -> int:
    import json

    from slodpy import scenes
    from slodpy.resumable import run_sweep

    try:
        with open(args.grid) as f:
            grid = json.load(f)
    except json.JSONDecodeError as exc:
        raise ValueError(f"--grid {args.grid}: not valid JSON: {exc}") from None
    steps = args.steps
    if steps is None:
        steps = scenes.build(args.scene, seed=args.seed, **({"n": args.n} if args.n else {})
                             ).meta["steps"]
    try:
        result, ex = run_sweep(args.scene, grid, out=args.out, steps=steps, n=args.n,
                               seed=args.seed, scheduler=args.scheduler, workers=args.workers,
                               progress=False if args.no_progress else None)
    except TypeError as exc:
        raise ValueError(str(exc)) from None
    except RuntimeError as exc:
        print(f"slodpy sweep: error: {exc}".splitlines()[0], file=sys.stderr)
        print(f"finished tasks are kept; rerun the same command to resume ({args.out})",
              file=sys.stderr)
        return 1
    print(result.to_markdown(), end="")
    print(f"{len(result)} rows written to {args.out}; {ex.reused} tasks reused from an "
          f"earlier run, {ex.submitted} submitted, {len(ex.retried)} retried after a lost worker")
    for line in ex.retried:
        print(f"  retried: {line}".splitlines()[0])
    return 0


def _run_system(name, argv) -> int:
    """``slodpy run NAME ...`` for a scene of another system (its own options)."""
    import importlib

    module = importlib.import_module(SYSTEM_SCENES[name])
    try:
        return int(module.main(argv, prog=f"slodpy run {name}"))
    except (ValueError, TypeError, OSError) as exc:
        print(f"slodpy run {name}: error: {exc}".splitlines()[0], file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("slodpy: interrupted", file=sys.stderr)
        return 130


def main(argv=None) -> int:
    """Entry point of the ``slodpy`` command; returns the exit code."""
    argv = sys.argv[1:] if argv is None else list(argv)
    if len(argv) >= 2 and argv[0] == "run" and argv[1] in SYSTEM_SCENES:
        return _run_system(argv[1], argv[2:])
    parser = _build_parser()
    args = parser.parse_args(argv)
    try:
        if args.command == "info":
            return _info()
        if args.command == "run":
            return _run(args)
        if args.command == "resume":
            return _resume(args)
        if args.command == "demo":
            return _demo(args)
        if args.command == "figures":
            return _figures(args)
        if args.command == "sweep":
            return _sweep(args)
        if args.command == "reproduce":
            from slodpy.reproduce import reproduce

            reproduce(args.out, quick=args.quick, progress=False if args.no_progress else None)
            print(f"report, logs and figures in {args.out}/ (see {args.out}/report.md)")
            return 0
    except (ValueError, OSError) as exc:
        print(f"slodpy {args.command}: error: {exc}".splitlines()[0], file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("slodpy: interrupted", file=sys.stderr)
        return 130
    parser.error(f"unknown command {args.command!r}")
    return 2
