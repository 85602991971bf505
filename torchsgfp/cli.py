"""The ``torchsgfp`` command line: ``torchsgfp plan``, ``map``, ``sweep``, ``spheres`` and ``list``.

Exit codes: 0 success, 1 no safe path found, 2 bad input (one line on stderr, no traceback).
"""
from __future__ import annotations

import argparse
import json
import os
import re
import sys

import torch

from . import bundled, validate
from .errors import MapFormatError, TorchSGFPError

DEFAULT_START = (-2.0, -0.5)
DEFAULT_GOAL = (12.0, -8.0)


class UsageError(TorchSGFPError):
    """A command-line argument is wrong."""


# Any float literal Python reads (-2e0, -.5, -1E-3, -inf): argparse's own pattern takes only
# -2 and -0.5 as numbers and reads "--start -2e0 -5e-1" as options.
NEGATIVE_NUMBER = re.compile(r"^-(\d+\.?\d*|\.\d+)(e[-+]?\d+)?$|^-(inf|infinity|nan)$", re.IGNORECASE)


class _Parser(argparse.ArgumentParser):
    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = NEGATIVE_NUMBER

    def error(self, message):  # one line and exit 2, as for every other bad input
        raise UsageError(message)


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog="torchsgfp", description="Stochastic functional-gradient path planning in occupancy maps.")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    pl = sub.add_parser("plan", help="plan a path (default: a query on the bundled Intel Research Lab map)")
    pl.add_argument("--map", help="CARMEN log, OctoMap .bt, scene .json, ROS map .yaml, MovingAI .map, saved "
                                  "map .pt, or a bundled scene's name (default: bundled Intel lab)")
    pl.add_argument("--map-resolution", type=float, metavar="METRES",
                    help="metres per cell of a MovingAI .map grid (default 0.1; 1 gives MovingAI's own units)")
    pl.add_argument("--robot", help="robot description YAML, or a bundled robot's name, e.g. panda "
                                    "(default: a disc of --radius)")
    pl.add_argument("--start", nargs="+", type=float, metavar="Q", help=f"start configuration (default {DEFAULT_START})")
    pl.add_argument("--goal", nargs="+", type=float, metavar="Q", help=f"goal configuration (default {DEFAULT_GOAL})")
    pl.add_argument("--radius", type=float, default=0.2, help="radius of the default robot (a disc in 2D maps, a ball in 3D), metres (default 0.2)")
    pl.add_argument("--p-safe", type=float, help="occupancy threshold of a safe point (default: the robot's preset)")
    pl.add_argument("--unknown", choices=("blocked", "free"), default="blocked",
                    help="space a log's beams never reached: blocked (reads unknown, 0.5; default) or free "
                         "(the verdict ignores it, judging the Hilbert map alone)")
    pl.add_argument("--clearance", type=float, default=0.0, metavar="METRES",
                    help="safety margin beyond the robot's footprint that a safe path keeps clear (default 0)")
    pl.add_argument("--offset", choices=("auto", "search", "line", "via"), default="auto",
                    help="offset path: coarse grid search for mobile bases, via configurations for arms (default "
                         "auto), or force one; via: sampled via configurations (arms, torchsgfp.arm_offset)")
    pl.add_argument("--lr", type=float, metavar="ETA0",
                    help="first step size eta0 (default: plan()'s for mobile bases, 2e-4 for arms)")
    pl.add_argument("--lengthscale", type=float,
                    help="path features' lengthscale in path time (default: plan()'s for mobile bases, 0.2 for arms)")
    pl.add_argument("--max-iterations", type=int, help="iteration limit (default: the robot's preset)")
    pl.add_argument("--seed", type=int, default=0)
    pl.add_argument("--out-dir", default="out", help="where plan.json and plan.png go (default ./out)")
    pl.add_argument("--no-picture", action="store_true",
                    help="write plan.json only, no plan.png")
    pl.add_argument("--device", default="cpu", help="torch device, e.g. cpu or cuda (default cpu)")
    pl.add_argument("--quiet", action="store_true", help="no progress bars or summary")
    sw = sub.add_parser("sweep", help="plan the maps x robots x queries x planners x seeds of a YAML spec on Ray")
    sw.add_argument("spec", help="sweep spec (YAML; README: Sweeps on Ray)")
    sw.add_argument("--out", required=True, help="output folder: Parquet shards; a rerun finishes what is left")
    sw.add_argument("--address", help="Ray cluster to join, e.g. HEAD:6379 (default: a local Ray instance)")
    sw.add_argument("--workers", type=int, help="Ray actors (default: one per CPU of the cluster)")
    sw.add_argument("--retry-failed", action="store_true", help="plan the tasks recorded as failed again")
    sw.add_argument("--quiet", action="store_true")
    sp = sub.add_parser("spheres", help="fit body spheres to a URDF's collision meshes; write an editable robot YAML")
    sp.add_argument("urdf", help="robot URDF (meshes: STL, OBJ, DAE; package:// paths through --package-dir)")
    sp.add_argument("--out", required=True, help="robot description to write (.yaml); a .png picture goes beside it")
    sp.add_argument("--tolerance", type=float, default=0.01, help="most a sphere may stick out of its link, metres")
    sp.add_argument("--package-dir", action="append", default=[], help="folder holding ROS packages (repeatable)")
    sp.add_argument("--fixed-joint", action="append", default=[], metavar="NAME=VALUE", help="hold a joint still")
    sp.add_argument("--end-link", help="keep only the chain from the root to this link")
    sp.add_argument("--quiet", action="store_true")
    sub.add_parser("list", help="print the bundled robots (--robot NAME) and scenes (--map NAME)")
    mp = sub.add_parser("map", help="train a Hilbert map from a CARMEN log, save it with its observed space and render it")
    mp.add_argument("log", help="CARMEN log (plain or gzipped)")
    mp.add_argument("--out", required=True, help="where to save the map (.pt); a .png is written beside it")
    mp.add_argument("--seed", type=int, default=0)
    mp.add_argument("--quiet", action="store_true")
    return p


def _device(name: str) -> torch.device:
    """The torch device ``name``, once a tensor made there has been read back (``meta`` holds no data)."""
    try:
        dev = torch.device(name)
        torch.zeros(1, device=dev).cpu()
    except (RuntimeError, AssertionError) as exc:  # NotImplementedError (meta) is a RuntimeError
        raise UsageError(f"--device {name}: not available ({str(exc).splitlines()[0]})") from None
    return dev


def _numbers(args) -> None:
    """Check the numeric flags of ``plan`` (those given), naming each: :mod:`torchsgfp.validate`."""
    validate.seed(args.seed, "--seed", error=UsageError)
    validate.real(args.radius, "--radius", ge=0, error=UsageError)
    if args.p_safe is not None:
        validate.real(args.p_safe, "--p-safe", gt=0, lt=1, error=UsageError)
    validate.real(args.clearance, "--clearance", ge=0, error=UsageError)
    if args.max_iterations is not None:
        validate.integer(args.max_iterations, "--max-iterations", ge=1, error=UsageError)
    for flag, value in (("--lr", args.lr), ("--lengthscale", args.lengthscale)):
        if value is not None:
            validate.real(value, flag, gt=0, error=UsageError)
    if args.map_resolution is not None:
        validate.real(args.map_resolution, "--map-resolution", gt=0, error=UsageError)
        if not (args.map or "").lower().endswith(".map"):
            given = args.map or "(the bundled Intel log)"
            raise UsageError(f"--map-resolution applies to MovingAI .map grids only, not to --map {given}")


def _load_map(args):
    """The map of ``--map`` (:func:`torchsgfp.maps.load_map`; a MovingAI grid at ``--map-resolution``)."""
    from .maps import load_map

    if args.map_resolution is not None:
        from .maps.movingai import read_movingai_map

        return read_movingai_map(args.map, args.map_resolution)
    return load_map(args.map, progress=not args.quiet)  # the map's own seed: one cache entry


def _robot(args, dim: int):
    from .robots import DiscRobot, SphereRobot

    if args.robot:
        from .robots import load_robot

        return load_robot(args.robot)
    return DiscRobot(args.radius) if dim == 2 else SphereRobot(args.radius)


def _options(args, robot):
    """The :class:`~torchsgfp.PlanOptions` of ``plan``: the robot's preset, then the flags given."""
    from .options import PlanOptions

    flags = {"p_safe": args.p_safe, "lr": args.lr, "lengthscale": args.lengthscale,
             "max_iterations": args.max_iterations}
    return PlanOptions.for_robot(robot).replace(
        offset=args.offset, unknown=args.unknown, clearance=args.clearance, progress=not args.quiet,
        record_samples=True, **{k: v for k, v in flags.items() if v is not None})


def _picture(args, result, occupancy_map, robot, path: str) -> None:
    """Write plan.png at ``path``: a mobile base's 2D plan drawn with Pillow (:func:`~torchsgfp.sketch.sketch_plan`,
    no matplotlib to import); a planar arm's, or the scene / occupied cells and the robot in 3D, with matplotlib."""
    if occupancy_map.dim == 2 and robot.mobile_base:
        from .sketch import sketch_plan

        sketch_plan(result, occupancy_map, robot).save(path)
        return
    if occupancy_map.dim == 2:
        from .viz import plot_robot_plan

        plot_robot_plan(result, occupancy_map, robot).savefig(path, dpi=130, bbox_inches="tight")
        return
    from .viz3d import plot_arm_plan_3d

    scene = None
    if args.map and args.map.lower().endswith(".json"):
        from .worlds import load_scene

        scene = load_scene(args.map).scene
    plot_arm_plan_3d(result, robot, scene=scene, occupancy_map=occupancy_map).savefig(path, dpi=100, bbox_inches="tight")


def _plan(args) -> int:
    from .planner import plan
    from .records import options_record, plan_record

    if args.map:  # a bundled scene by name: its file, for the checks and the picture below
        args.map = bundled.locate(args.map, "scenes", MapFormatError)
    _numbers(args)
    device = _device(args.device)
    os.makedirs(args.out_dir, exist_ok=True)
    occupancy_map = _load_map(args).to(device)
    robot = _robot(args, occupancy_map.dim).to(device)
    default = occupancy_map.dim == 2 and robot.dof == 2
    if (args.start is None or args.goal is None) and not default:
        raise UsageError("--start and --goal are required for this map and robot")
    start = args.start if args.start is not None else list(DEFAULT_START)
    goal = args.goal if args.goal is not None else list(DEFAULT_GOAL)
    for name, q in (("--start", start), ("--goal", goal)):
        if len(q) != robot.dof:
            raise UsageError(f"{name} needs {robot.dof} numbers for this robot, got {len(q)}")
    if args.offset == "via" and robot.mobile_base:  # plan() says so too, naming its option rather than the flag
        raise UsageError("--offset via is for arms; use search or line for a mobile base")
    options = _options(args, robot)
    result = plan(occupancy_map, start, goal, robot, options, seed=args.seed)
    record = plan_record(result, robot)  # summary, path (configurations), robot
    summary = result.summary(0)
    record.update({"radius": getattr(robot, "radius", None), "start": start, "goal": goal,
                   "map": args.map or "bundled:intel.gfs.log.gz", "robot_file": args.robot, "seed": args.seed,
                   "options": options_record(options.as_dict())})
    with open(os.path.join(args.out_dir, "plan.json"), "w") as fh:
        json.dump(record, fh, indent=1)
    written = ["plan.json"]
    if not args.no_picture:
        _picture(args, result, occupancy_map, robot, os.path.join(args.out_dir, "plan.png"))
        written.append("plan.png")
    if not args.quiet:
        state = "safe path found" if summary["success"] else f"NO SAFE PATH ({summary['status']}): {summary['reason']}"
        print(f"{state}\n  max occupancy {summary['max_occupancy']:.3f} (p_safe {summary['p_safe']})"
              f"\n  length {summary['length']:.2f}\n  {summary['samples']} samples, {summary['iterations']} "
              f"iterations, {summary['time_s']:.2f} s\n  wrote "
              f"{' and '.join(os.path.join(args.out_dir, name) for name in written)}")
    return 0 if summary["success"] else 1


def _map(args) -> int:
    from .maps import ObservedMap
    from .viz import plot_map

    validate.seed(args.seed, "--seed", error=UsageError)
    if os.path.isdir(args.out):
        raise UsageError(f"--out {args.out} is a folder: give the map's file name, e.g. {os.path.join(args.out, 'map.pt')}")
    m = ObservedMap.from_carmen(args.log, seed=args.seed, progress=not args.quiet)
    folder = os.path.dirname(os.path.abspath(args.out))
    os.makedirs(folder, exist_ok=True)
    m.save(args.out)
    png = os.path.splitext(args.out)[0] + ".png"
    plot_map(m, f"Hilbert map of {os.path.basename(args.log)}").savefig(png, dpi=130, bbox_inches="tight")
    if not args.quiet:
        print(f"wrote {args.out} and {png}")
    return 0


def _list() -> int:
    """Print the bundled robot descriptions and scenes, one name a line under each heading."""
    for kind, use in (("robots", "--robot NAME, load_robot(NAME)"), ("scenes", "--map NAME, load_map(NAME)")):
        print(f"{kind} ({use}):")
        for name in bundled.names(kind):
            print(f"  {name}")
    return 0


def _sweep(args) -> int:
    try:
        from .sweep.command import sweep_command
    except ImportError as exc:
        raise UsageError(f"torchsgfp sweep needs the sweep extra (pip install 'torchsgfp[sweep]'): {exc}") from None
    return sweep_command(args)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``torchsgfp`` console script."""
    try:
        args = _parser().parse_args(argv)
        if args.command == "sweep":
            return _sweep(args)
        if args.command == "list":
            return _list()
        if args.command == "spheres":
            from .robots.describe import spheres_command

            return spheres_command(args)
        return _plan(args) if args.command == "plan" else _map(args)
    except TorchSGFPError as exc:
        print(f"torchsgfp: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"torchsgfp: error: {where}{exc.strerror or str(exc).splitlines()[0]}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("torchsgfp: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
