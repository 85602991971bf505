"""What a sweep worker does: plan one task (a batch of queries on one map) into dataset rows.

:class:`SweepWorker` is a plain class; the driver runs it as a Ray actor, one torch thread each.
It keeps every map it has loaded, with its robots and sampled queries, for the tasks that follow.
"""
from __future__ import annotations

import json
import math
import os
import socket
import subprocess
import traceback

import torch

from ..maps import load_map
from ..maps.base import OccupancyMap
from ..options import PlanOptions
from ..path import resample_by_arc_length
from ..problem import default_robot, start_goal_verdicts
from ..result import PlanResult, PlanStatus
from ..robots import DiscRobot, Robot, SphereRobot, load_robot
from ..queries import sample_queries
from .spec import PLANNER_FUNCTIONS, MapEntry, RobotEntry, Task, planner_function, planner_options


def code_version() -> str:
    """``torchsgfp <version>``, plus ``git describe --always --dirty`` when run from a git checkout."""
    import torchsgfp

    version = f"torchsgfp {torchsgfp.__version__}"
    root = os.path.dirname(os.path.dirname(os.path.abspath(torchsgfp.__file__)))
    try:
        top = subprocess.run(["git", "rev-parse", "--show-toplevel"], cwd=root, capture_output=True, text=True,
                             timeout=10).stdout.strip()
        if top and os.path.samefile(top, root):
            described = subprocess.run(["git", "describe", "--always", "--dirty"], cwd=root, capture_output=True,
                                       text=True, timeout=10).stdout.strip()
            return f"{version} git {described}" if described else version
    except (OSError, subprocess.SubprocessError):
        pass
    return version


class SweepWorker:
    """Plans :class:`Task` s; maps, robots and sampled queries are loaded once and kept.

    Args:
        threads: torch intra-op threads of this process (one per worker on a shared machine).
    """

    def __init__(self, threads: int = 1):
        torch.set_num_threads(threads)
        self.maps: dict[str, OccupancyMap] = {}
        self.robots: dict[tuple, Robot] = {}
        self.queries: dict[tuple, tuple[torch.Tensor, torch.Tensor]] = {}
        self.version = code_version()
        self.name = f"{socket.gethostname()}:{os.getpid()}"

    def map(self, entry: MapEntry, device: str) -> OccupancyMap:
        key = json.dumps([entry.path, entry.seed, entry.options, device], sort_keys=True, default=str)
        if key not in self.maps:
            self.maps[key] = load_map(entry.path, seed=entry.seed, **entry.options).to(device)
        return self.maps[key]

    def robot(self, entry: RobotEntry, occupancy_map: OccupancyMap) -> Robot:
        like = occupancy_map.bounds()
        key = (entry, occupancy_map.dim, like.dtype, like.device)
        if key not in self.robots:
            if entry.kind == "default":
                robot = default_robot(occupancy_map.dim)
            elif entry.kind == "file":
                robot = load_robot(entry.path)
            else:
                robot = DiscRobot(entry.radius) if entry.kind == "disc" else SphereRobot(entry.radius)
            dtype = like.dtype if like.is_floating_point() else torch.float64
            self.robots[key] = robot.to(device=like.device, dtype=dtype)
        return self.robots[key]

    def query_batch(self, task: Task, occupancy_map: OccupancyMap, robot: Robot) -> tuple[torch.Tensor, torch.Tensor]:
        """``start, goal``: the task's queries ``(count, D)`` (explicit, or drawn once per map and robot)."""
        like = occupancy_map.bounds()
        dtype = like.dtype if like.is_floating_point() else torch.float64
        q = task.queries
        if q.explicit is not None:
            pairs = torch.tensor(q.explicit[task.first:task.first + task.count], dtype=dtype, device=like.device)
            return pairs[:, 0], pairs[:, 1]
        key = (task.map.key, task.robot.key, task.device, task.p_safe, tuple(sorted(q.sampler_key().items())))
        if key not in self.queries or self.queries[key][0].shape[0] < task.first + task.count:
            generator = torch.Generator().manual_seed(q.seed)
            self.queries[key] = sample_queries(occupancy_map, q.count, robot, generator=generator, p_safe=task.p_safe,
                                               clearance=q.clearance, min_distance=q.min_distance)
        start, goal = self.queries[key]
        return start[task.first:task.first + task.count], goal[task.first:task.first + task.count]

    def run(self, task: Task) -> dict:
        """``{"task_id", "rows"}`` (dataset rows, :data:`~torchsgfp.sweep.store.SCHEMA`), or
        ``{"task_id", "error": {"type", "message", "traceback", "pid"}}`` when the task raised."""
        try:
            return {"task_id": task.id, "rows": self.plan(task)}
        except Exception as exc:  # a bad map or a crash in a planner: recorded, and the sweep goes on
            return {"task_id": task.id, "error": {"type": type(exc).__name__, "message": str(exc),
                                                  "traceback": traceback.format_exc(limit=-8), "pid": os.getpid()}}

    def plan(self, task: Task) -> list[dict]:
        """Plan the task's queries in one call; a query the planners would refuse gets a row of its own."""
        occupancy_map = self.map(task.map, task.device)
        robot = self.robot(task.robot, occupancy_map)
        start, goal = self.query_batch(task, occupancy_map, robot)
        problems, status = start_goal_verdicts(occupancy_map, robot, start, goal, task.p_safe)
        refused = {b: (PlanStatus(int(status[b])), "invalid query: " + problems[b])
                   for b in range(start.shape[0]) if status[b] != PlanStatus.SUCCESS}
        keep = [b for b in range(start.shape[0]) if b not in refused]
        result = None
        if keep:
            fn, options = planner_function(task.planner.planner), planner_options(task.planner.options)
            if task.planner.planner == "ours":  # the robot's preset, the spec's p_safe, then the spec's options
                options = PlanOptions.for_robot(robot).replace(p_safe=task.p_safe, **options)
                result = fn(occupancy_map, start[keep], goal[keep], robot, options, seed=task.seed)
            else:
                result = fn(occupancy_map, start[keep], goal[keep], robot=robot, seed=task.seed, p_safe=task.p_safe,
                            **options)
        planned = {b: i for i, b in enumerate(keep)}
        return [self.row(task, b, start[b], goal[b], result, planned.get(b), refused.get(b))
                for b in range(start.shape[0])]

    def row(self, task: Task, b: int, start: torch.Tensor, goal: torch.Tensor, result: PlanResult | None,
            i: int | None, refused: tuple[PlanStatus, str] | None) -> dict:
        """The dataset row of query ``b`` of the task (``i``: its index in ``result``, None if ``refused``:
        its status and reason)."""
        row = {"task_id": task.id, "query": task.first + b, "map": task.map.key, "robot": task.robot.key,
               "planner": task.planner.name, "planner_function": PLANNER_FUNCTIONS[task.planner.planner],
               "options": json.dumps(task.planner.options, sort_keys=True), "seed": task.seed, "p_safe": task.p_safe,
               "start": start.tolist(), "goal": goal.tolist(), "code_version": self.version, "worker": self.name}
        if i is None:
            return {**row, "success": False, "status": refused[0].name, "reason": refused[1], "max_occupancy": math.nan,
                    "length": math.nan, "samples": 0, "iterations": 0, "time_s": 0.0, "batch_size": 0, "waypoints": None}
        wp = resample_by_arc_length(result.waypoints[i:i + 1].detach().double(), task.waypoints)[0]
        return {**row, "success": bool(result.success[i]), "status": result.status_name(i),
                "reason": result.reason[i] if result.reason else "",
                "max_occupancy": float(result.max_occupancy[i]), "length": float(result.length[i]),
                "samples": int(result.samples[i]), "iterations": int(result.iterations[i]),
                "time_s": float(result.time_s), "batch_size": result.batch_size, "waypoints": wp.cpu().tolist()}


__all__ = ["SweepWorker", "code_version"]
