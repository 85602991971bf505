"""What the Intel Research Lab experiments share: the query, the methods, clearance, repetitions.

Used by ``table1_intel.py`` (Table I and Fig. 3), ``fig4_convergence.py`` (Fig. 4) and
``scaling.py``. Everything random is drawn from the seeds passed in: a repetition ``r`` of every
method uses seed ``base_seed + r``.

* The query (:data:`START` -> :data:`GOAL`): about 20 m along the lab's northern corridor, then
  round the corner of the central block into the lobby. The straight line between the two crosses
  the corridor's southern wall and the block's corner (the paper's Fig. 3 setting: a corridor with
  a corner, planned by "ours" from the straight line), and the coarse-grid offset path follows the
  corridor (the planner's default).
* The robot: the planners' default 0.2 m disc (centre + 8 rim points), ``p_safe = 0.45``.
* Clearance (:class:`torchsgfp.clearance.WallPoints`): the least distance from a body point of the
  path, interpolated so that no body point moves more than 1 cm, to the nearest *wall point*. Wall points are either the
  centres of the cells of a dense raster of the map (default 2.5 cm) whose occupancy exceeds a
  threshold (default 0.65, confidently occupied), or the laser end points of the log.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import platform
import statistics
import subprocess
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from datetime import datetime, timezone

import numpy as np
import torch

import torchsgfp
from torchsgfp.baselines import plan_gp, plan_rrtstar
from torchsgfp.clearance import WallPoints, laser_walls, map_walls
from torchsgfp.maps.base import OccupancyMap
from torchsgfp.optim import RobbinsMonro
from torchsgfp.result import PlanResult
from torchsgfp.robots import DiscRobot, Robot

START = (-6.0, 0.3)  # m, in the northern corridor
GOAL = (10.5, -2.5)  # m, in the lobby past the corner of the central block
ROBOT_RADIUS = 0.2  # m
P_SAFE = torchsgfp.P_SAFE
WALL_THRESHOLD = 0.65  # occupancy above which a raster cell is a wall point
WALL_CELL = 0.025  # m, raster cell of the wall points
METRICS = ("max_occupancy", "length", "samples", "time_s", "min_clearance_m")
DATA = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "data")  # the repository's data/


def data_file(*parts: str) -> str:
    """Path of a file under the repository's ``data/``, e.g. ``data_file("carmen", "aces-corrected.log.gz")``."""
    return os.path.join(DATA, *parts)


# --------------------------------------------------------------------------------------------
# clearance


def walls_for(occupancy_map: OccupancyMap, source: str = "map", threshold: float = WALL_THRESHOLD,
              cell: float = WALL_CELL) -> WallPoints:
    """``source="map"``: :func:`torchsgfp.clearance.map_walls`; ``"laser"``:
    :func:`torchsgfp.clearance.laser_walls` of the bundled Intel log."""
    if source == "map":
        return map_walls(occupancy_map, threshold, cell)
    if source == "laser":
        return laser_walls(torchsgfp.read_carmen(torchsgfp.maps.intel_log()))
    raise ValueError(f"wall source must be 'map' or 'laser', got {source!r}")


# --------------------------------------------------------------------------------------------
# methods


@dataclass(frozen=True)
class Method:
    """One planner with fixed options; ``run(map, robot, seed)`` plans :data:`START` -> :data:`GOAL`."""

    key: str  # JSON key
    label: str  # legend / table label
    planner: str  # "ours", "gp" or "rrtstar"
    options: dict

    def run(self, occupancy_map: OccupancyMap, robot: Robot, seed: int,
            start: Sequence[float] = START, goal: Sequence[float] = GOAL) -> PlanResult:
        fn = PLANNERS[self.planner]
        return fn(occupancy_map, start, goal, robot=robot, seed=seed, p_safe=P_SAFE, **self.options)

    def describe(self) -> dict:
        """JSON-ready options (schedules as their repr)."""
        opts = {k: (repr(v) if isinstance(v, RobbinsMonro) else v) for k, v in self.options.items()}
        return {"label": self.label, "planner": PLANNER_NAMES[self.planner], "options": opts}


PLANNERS: dict[str, Callable[..., PlanResult]] = {"ours": torchsgfp.plan, "gp": plan_gp, "rrtstar": plan_rrtstar}
PLANNER_NAMES = {"ours": "torchsgfp.plan", "gp": "torchsgfp.baselines.plan_gp",
                 "rrtstar": "torchsgfp.baselines.plan_rrtstar (OMPL RRT*)"}

# the GP planner's options: its defaults (lengthscale 0.1 in path time, noise 1e-2, step
# RobbinsMonro(0.2, tau=100, kappa=0.75), smoothness 1e-3) and a budget of 300 iterations (6,000
# time samples; its updates grow as O(N^2)). A sweep on this query -- lengthscale 0.05/0.1/0.2 x
# eta0 0.02-0.5, noise 0.01/0.1, smoothness 1e-3/1e-2, 300-600 iterations, seed 0 -- found no
# setting that leaves the wall from the straight line; from the coarse-grid offset the defaults
# converge in 10 iterations
GP_OPTIONS = dict(lengthscale=0.1, noise=1e-2, max_iterations=300)


def intel_methods(rrt_iterations: int = 2000, rrt_edge_resolution: float = 0.2,
                  gp_max_iterations: int | None = None, include: Sequence[str] | None = None) -> list[Method]:
    """The methods compared on the Intel query, in table order.

    ``ours_line`` is the paper's setting (the straight line as offset); ``ours_offset`` the planner's
    default (a coarse-grid route, ``offset="auto"``); the GP planner likewise from the line (Francis
    2017) and from the same coarse-grid route; RRT* with ``rrt_iterations`` iterations, edges checked
    every ``rrt_edge_resolution`` metres of body-point motion. ``include`` keeps those keys only.
    """
    gp = dict(GP_OPTIONS)
    if gp_max_iterations is not None:
        gp["max_iterations"] = gp_max_iterations
    methods = [
        Method("ours_line", "ours (straight-line start)", "ours", {"offset": "line"}),
        Method("ours_offset", "ours (coarse-grid offset)", "ours", {"offset": "auto"}),
        Method("gp_line", "GP planner (straight-line start)", "gp", {**gp, "offset": "line"}),
        Method("gp_offset", "GP planner (coarse-grid offset)", "gp", {**gp, "offset": "auto"}),
        Method("rrtstar", "RRT* (OMPL)", "rrtstar",
               {"max_iterations": rrt_iterations, "edge_resolution": rrt_edge_resolution}),
    ]
    if include is not None:
        unknown = set(include) - {m.key for m in methods}
        if unknown:
            raise ValueError(f"unknown methods {sorted(unknown)}; choose from {[m.key for m in methods]}")
        methods = [m for m in methods if m.key in include]
    return methods


def intel_setup() -> tuple[OccupancyMap, DiscRobot]:
    """The bundled Intel Hilbert map (cached) and the 0.2 m disc robot in the map's dtype (a robot of
    another dtype is copied and converted in every planner call)."""
    occupancy_map = torchsgfp.load_map()
    return occupancy_map, DiscRobot(ROBOT_RADIUS).to(occupancy_map.bounds().dtype)


def warm_up(occupancy_map: OccupancyMap, robot: Robot) -> None:
    """Fill the caches a first call would otherwise pay for (the coarse grid of the offset search,
    OMPL's import), so that every timed repetition runs warm."""
    torchsgfp.plan(occupancy_map, START, GOAL, robot=robot, seed=0, max_iterations=1)
    plan_rrtstar(occupancy_map, START, GOAL, robot=robot, seed=0, max_iterations=10, edge_resolution=1.0)


# --------------------------------------------------------------------------------------------
# repetitions and statistics


def downsample(waypoints: torch.Tensor, num: int = 100) -> list[list[float]]:
    """``num`` configurations of ``waypoints (K, D)``, evenly by index, ends kept, rounded to 0.1 mm."""
    wp = waypoints.detach().double().cpu()
    pick = torch.linspace(0, len(wp) - 1, min(num, len(wp))).round().long()
    return [[round(v, 4) for v in row] for row in wp[pick].tolist()]


def run_method(method: Method, occupancy_map: OccupancyMap, robot: Robot, seeds: Sequence[int],
               walls: WallPoints | None = None, log: Callable[[str], None] | None = print) -> tuple[list[dict], list[PlanResult]]:
    """Run ``method`` once per seed. Returns per-repetition rows (the :meth:`PlanResult.summary`
    figures, ``min_clearance_m`` when ``walls`` is given, the seed) and the results themselves."""
    rows, results = [], []
    for seed in seeds:
        result = method.run(occupancy_map, robot, int(seed))
        row = {"seed": int(seed), **result.summary(0)}
        if walls is not None:
            row["min_clearance_m"] = float(walls.clearance(robot, result.waypoints[:1])[0])
        rows.append(row)
        results.append(result)
        if log:
            clear = f", clearance {row['min_clearance_m']:.3f} m" if walls is not None else ""
            log(f"{method.key:>12} seed {seed}: {'safe' if row['success'] else 'FAILED'}, max occupancy "
                f"{row['max_occupancy']:.3f}, length {row['length']:.2f} m, {row['samples']} samples, "
                f"{row['time_s']:.2f} s{clear}" + (f"  ({row['reason']})" if row["reason"] else ""))
    return rows, results


def mean_std(values: Sequence[float]) -> dict:
    """``{"mean", "std", "values"}``: the sample standard deviation (n - 1; 0 for one value)."""
    values = [float(v) for v in values]
    std = statistics.stdev(values) if len(values) > 1 else 0.0
    return {"mean": statistics.fmean(values), "std": std, "values": values}


def summarise(rows: Sequence[dict], metrics: Sequence[str] = METRICS) -> dict:
    """``metric -> {"mean", "std", "values"}`` over the repetitions, plus ``success_rate``."""
    out = {m: mean_std([r[m] for r in rows]) for m in metrics if all(m in r for r in rows)}
    out["success_rate"] = sum(bool(r["success"]) for r in rows) / len(rows)
    return out


def padded_history(results: Sequence[PlanResult], every: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Max occupancy against iteration for repetitions of one method: ``(iterations (n,), values
    (R, n))``. ``history`` row ``k`` was measured after iteration ``(k + 1) * every``; a repetition
    that converged early keeps its last value (its path no longer changes)."""
    series = [r.history[:, 0].double().cpu().numpy() for r in results]
    n = max(len(s) for s in series)
    values = np.stack([np.concatenate([s, np.full(n - len(s), s[-1])]) for s in series])
    return (np.arange(n) + 1) * every, values


# --------------------------------------------------------------------------------------------
# command line and output


def add_common_arguments(parser: argparse.ArgumentParser, reps: int = 5, rrt: bool = True) -> None:
    """Arguments every Intel experiment takes: repetitions, seed, output folder, threads, RRT* budget."""
    parser.add_argument("--reps", type=int, default=reps, help=f"repetitions per method (default {reps})")
    parser.add_argument("--seed", type=int, default=0, help="seed of the first repetition (default 0)")
    parser.add_argument("--out", help="output folder (default runs/<experiment>/)")
    parser.add_argument("--threads", type=int, default=1,
                        help="torch intra-op threads (default 1: timings on a shared machine)")
    if rrt:
        parser.add_argument("--rrt-iterations", type=int, default=2000, help="RRT* iterations (default 2000)")
        parser.add_argument("--rrt-edge-resolution", type=float, default=0.2,
                            help="RRT* edge check: largest body-point move between checked configurations, "
                                 "metres (default 0.2; the dense success check stays at 1 cm)")


def output_dir(path: str | None, name: str) -> str:
    """``path`` or ``runs/<name>`` under the repository root; created."""
    out = path or os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "runs", name)
    out = os.path.normpath(out)
    os.makedirs(out, exist_ok=True)
    return out


def write_json(path: str, data: dict) -> None:
    """Write ``data`` as indented JSON (non-finite floats as null), with a ``"measured"`` record of
    where and when (:func:`measured_on`) unless ``data`` has one."""
    data = {**data, "measured": data.get("measured") or measured_on()}
    def clean(v):
        if isinstance(v, float) and not math.isfinite(v):
            return None
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [clean(x) for x in v]
        return v

    with open(path, "w", encoding="utf-8") as fh:
        json.dump(clean(data), fh, indent=1, allow_nan=False)
        fh.write("\n")


def _git(*cmd: str) -> str:
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    return subprocess.run(["git", *cmd], cwd=root, capture_output=True, text=True, timeout=30).stdout.strip()


def git_state() -> dict:
    """The repository's commit and whether the working tree differs from it (None outside git)."""
    try:
        return {"commit": _git("rev-parse", "HEAD") or None, "dirty": bool(_git("status", "--porcelain", "--untracked-files=no"))}
    except (OSError, subprocess.SubprocessError):
        return {"commit": None, "dirty": None}


def measured_on() -> dict:
    """Where and when a result was measured: the command, the machine (platform, CPU count, torch
    threads, load average when written), the torch and torchsgfp versions, ``git describe --always
    --dirty`` and the UTC time."""
    try:
        describe = _git("describe", "--always", "--dirty") or None
    except (OSError, subprocess.SubprocessError):
        describe = None
    cuda = torch.cuda.get_device_name() if torch.cuda.is_available() else None
    return {"command": command_line(),
            "machine": f"{platform.system()} {platform.machine()} ({platform.processor() or 'cpu'}), "
                       f"{os.cpu_count()} CPUs" + (f", {cuda}" if cuda else ""),
            "python": platform.python_version(), "torch": torch.__version__, "torchsgfp": torchsgfp.__version__,
            "threads": torch.get_num_threads(), "load_average": [round(v, 1) for v in os.getloadavg()],
            "git_describe": describe,
            "date_utc": datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")}


def command_line() -> str:
    """How this run was started: ``python -m experiments.<script> ARGS`` (or ``python SCRIPT ARGS``)."""
    spec = getattr(sys.modules["__main__"], "__spec__", None)
    return " ".join(["python"] + (["-m", spec.name] if spec else sys.argv[:1]) + sys.argv[1:])


def run_info(args: argparse.Namespace) -> dict:
    """The command, the arguments, versions, git state and threads: the provenance part of every JSON."""
    return {"command": command_line(), "arguments": vars(args), "git": git_state(),
            "torch": torch.__version__, "torchsgfp": torchsgfp.__version__, "threads": torch.get_num_threads(),
            "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS")}


def query_info(robot: DiscRobot) -> dict:
    """The query for the JSON."""
    line = math.dist(START, GOAL)
    return {"start": list(START), "goal": list(GOAL), "straight_line_m": line, "p_safe": P_SAFE,
            "robot": f"DiscRobot(radius={robot.radius}, centre + {robot.offsets.shape[0] - 1} rim points)",
            "map": "torchsgfp.load_map(): bundled Intel Research Lab Hilbert map"}


def region_around(points: Sequence[Sequence[float]], margin: float = 1.5) -> torch.Tensor:
    """Bounding box ``(2, 2)`` of ``points`` grown by ``margin`` metres."""
    p = torch.tensor(points, dtype=torch.float64)
    return torch.stack([p.amin(0) - margin, p.amax(0) + margin])
