"""What the robot experiments share: their tasks, an independent clearance measure and the output.

Used by ``panda_tabletop.py``, ``planar_arm.py``, ``se2_intel.py`` and ``bench_robots.py``.

* :func:`panda_tabletop`: the Panda (``robots/panda.yaml``) reaches over the box on the table of
  ``scenes/tabletop.json``, in the 3D Hilbert map :func:`torchsgfp.maps.scene_hilbert_map` trains
  on that file's simulated depth cameras. Start and goal put the fingertips 10 cm above the table
  top, 20 cm either side of the box (whose top is 10 cm above them), hand pointing down; they are solved by
  :func:`torchsgfp.robots.ik.solve_ik` from one seed configuration, so the task is a fixed
  function of the files. The straight line between them in joint space drives the hand through
  the box.
* :func:`planar_arm`: the planar 3-link arm (``robots/planar_3link.yaml``, base at the origin)
  swings from one side of a 2D scene to the other past a disc and a block that its stretched-out
  arm would hit; the map is trained on simulated 360-degree laser scans (:data:`PLANAR_SCENE`).
* :func:`se2_intel`: the differential-drive base (``robots/diff_drive_base.yaml``) on the Intel
  lab query of ``common.py``, with a heading at each end.

Clearance (:func:`sphere_clearance`) is measured against the scene's primitives, independently of
any map: the least signed distance of a body sphere's surface along the path, interpolated so that
no body point moves more than 5 mm.
"""
from __future__ import annotations

import argparse
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

import torchsgfp
from torchsgfp.check import densify
from torchsgfp.maps.base import OccupancyMap
from torchsgfp.maps.datasets import scene_hilbert_map, train_scene
from torchsgfp.records import options_record, plan_record
from torchsgfp.result import PlanResult
from torchsgfp.robots import Robot, load_robot
from torchsgfp.robots.ik import solve_ik
from torchsgfp.worlds import Circle, Rectangle, Scene, SceneFile, load_scene

from experiments import common  # noqa: E402  (the lead's experiment helpers: output folder, JSON, provenance)

ROOT = Path(__file__).resolve().parents[1]
TABLETOP_FILE = ROOT / "scenes" / "tabletop.json"

# Panda tabletop: fingertip midpoint in panda_link7's frame (flange 0.107 m, hand 0.0584 m, the
# fingertip spheres' centres about 0.045 m beyond), targets in the world (m), and the IK seed
PANDA_FINGERTIPS = (0.0, 0.0, 0.21)
PANDA_START_TIPS = (0.5, -0.5, 0.3)
PANDA_GOAL_TIPS = (0.5, 0.1, 0.3)
PANDA_IK_SEED = (0.0, 0.2, 0.0, -2.2, 0.0, 2.4, 0.785)  # joint 7 stays at 0.785 rad (hand square to x)

# planar arm: a 2D scene around the arm's base at the origin, four laser viewpoints
PLANAR_SCENE = SceneFile(
    Scene([Circle((0.8, 0.6), 0.15), Rectangle((-0.3, 1.05), (0.5, 0.2)), Rectangle((0.95, -0.65), (0.3, 0.4))],
          bounds=[[-1.8, -1.8], [1.8, 1.8]]),
    viewpoints=[[0.0, -0.3], [1.5, 1.5], [-1.4, -1.4], [1.5, 0.0]],
    sensor={"num_beams": 720, "max_range": 6.0, "free_spacing": 0.025},
    map_options={"resolution": 0.05},
)
PLANAR_START = (-1.6, 0.7, 0.7)  # rad
PLANAR_GOAL = (1.6, -0.5, -0.6)

# SE(2) base on the Intel query, heading east at the start and south at the goal
SE2_START = (*common.START, 0.0)
SE2_GOAL = (*common.GOAL, -math.pi / 2)


@dataclass
class Task:
    """One planning problem of the robot experiments, ready for :func:`torchsgfp.plan`."""

    name: str
    occupancy_map: OccupancyMap
    robot: Robot
    start: torch.Tensor  # (D,)
    goal: torch.Tensor  # (D,)
    options: torchsgfp.PlanOptions  # plan()'s options (the offset is set per run)
    scene: Scene | None = None  # ground truth, when the map was made from one
    info: dict[str, Any] = field(default_factory=dict)


def panda_tabletop() -> Task:
    """The Panda reaching over the box on the table (see the module notes)."""
    scene_file = load_scene(TABLETOP_FILE)
    occupancy_map = scene_hilbert_map(str(TABLETOP_FILE))
    dtype = occupancy_map.bounds().dtype
    robot = load_robot(ROOT / "robots" / "panda.yaml").to(dtype)
    seed_q = torch.tensor(PANDA_IK_SEED, dtype=torch.float64)
    free = torch.tensor([True] * 6 + [False])
    ik = solve_ik(robot, torch.tensor([PANDA_START_TIPS, PANDA_GOAL_TIPS], dtype=torch.float64),
                  seed_q.expand(2, -1), point=PANDA_FINGERTIPS, direction=(0.0, 0.0, -1.0), free=free)
    if float(ik.position_error.max()) > 1e-4 or float(ik.axis_error.max()) > 1e-3:
        raise RuntimeError(f"inverse kinematics did not converge: {ik.position_error.tolist()}")
    q = ik.q.to(dtype)
    return Task("panda_tabletop", occupancy_map, robot, q[0], q[1], torchsgfp.PlanOptions.for_robot(robot), scene_file.scene,
                {"map": f"torchsgfp.maps.scene_hilbert_map({TABLETOP_FILE.relative_to(ROOT)})", "robot": "robots/panda.yaml",
                 "fingertips_start_m": list(PANDA_START_TIPS), "fingertips_goal_m": list(PANDA_GOAL_TIPS)})


def planar_arm(seed: int = 0) -> Task:
    """The planar 3-link arm swinging past two obstacles (see the module notes)."""
    occupancy_map = train_scene(PLANAR_SCENE, seed=seed)
    dtype = occupancy_map.bounds().dtype
    robot = load_robot(ROOT / "robots" / "planar_3link.yaml").to(dtype)
    return Task("planar_arm", occupancy_map, robot, torch.tensor(PLANAR_START, dtype=dtype),
                torch.tensor(PLANAR_GOAL, dtype=dtype), torchsgfp.PlanOptions.for_robot(robot), PLANAR_SCENE.scene,
                {"map": f"HilbertMap trained (seed {seed}) on simulated scans of PLANAR_SCENE",
                 "robot": "robots/planar_3link.yaml", "sensing": PLANAR_SCENE.to_dict()})


def se2_intel() -> Task:
    """The differential-drive base on the Intel lab query, with the planner's defaults."""
    occupancy_map = torchsgfp.load_map()
    dtype = occupancy_map.bounds().dtype
    robot = load_robot(ROOT / "robots" / "diff_drive_base.yaml").to(dtype)
    return Task("se2_intel", occupancy_map, robot, torch.tensor(SE2_START, dtype=dtype),
                torch.tensor(SE2_GOAL, dtype=dtype), torchsgfp.PlanOptions.for_robot(robot), None,
                {"map": "torchsgfp.load_map(): bundled Intel Research Lab Hilbert map",
                 "robot": "robots/diff_drive_base.yaml"})


@torch.no_grad()
def sphere_clearance(scene: Scene, robot: Robot, waypoints: torch.Tensor, step: float = 0.005) -> float:
    """Least distance (metres, negative: penetration) from a body sphere's surface to the scene's
    primitives along ``waypoints (K, D)``, interpolated so no body point moves more than ``step``."""
    dense = densify(waypoints.detach().unsqueeze(0).to(robot.dtype), robot, step)[0]
    centres = robot.sphere_centres(dense)[..., : scene.dim].double()  # (K', S, d)
    return float((scene.signed_distance(centres) - robot.radii.double().cpu()).min())


def run(task: Task, seed: int, offset) -> tuple[PlanResult, float]:
    """Plan ``task`` once with ``offset`` (a ``plan()`` offset, or a callable returning one, whose
    search then counts in the wall time, seconds, returned with the result)."""
    t0 = time.perf_counter()
    waypoints = offset() if callable(offset) else offset
    result = torchsgfp.plan(task.occupancy_map, task.start, task.goal, task.robot, task.options, seed=seed,
                            offset=waypoints)
    return result, time.perf_counter() - t0


def write_result(out: str, task: Task, result: PlanResult, seed: int, offset_name: str, wall_s: float,
                 args, extra: dict | None = None) -> dict:
    """``result.json`` in ``out``: success, dense ``q``, max occupancy, samples, times, scene, seed,
    options (and the rest of the plan's summary, the clearance to the scene, the provenance)."""
    record = plan_record(result, task.robot, key="q", max_points=2000)
    record.update({
        "task": task.name, "wall_s": wall_s, "start": task.start.tolist(), "goal": task.goal.tolist(),
        "scene": task.scene.to_dict() if task.scene is not None else None, "seed": seed,
        "options": {**options_record(task.options.as_dict()), "offset": offset_name},
        "clearance_m": sphere_clearance(task.scene, task.robot, result.waypoints[0]) if task.scene else None,
        **task.info, **(extra or {}), "run": common.run_info(args),
    })
    common.write_json(os.path.join(out, "result.json"), record)
    return record


def report(record: dict, out: str, png: str) -> None:
    """One paragraph on stdout."""
    state = "safe path found" if record["success"] else f"NO SAFE PATH: {record['reason']}"
    clear = f", clearance to the scene {record['clearance_m']:.3f} m" if record.get("clearance_m") is not None else ""
    print(f"{record['task']}: {state}\n  max occupancy {record['max_occupancy']:.3f} (p_safe {record['p_safe']})"
          f"{clear}\n  {record['samples']} samples, {record['iterations']} iterations, plan {record['time_s']:.2f} s "
          f"(with offset search {record['wall_s']:.2f} s)\n  wrote {out}/result.json and {png}")


def arguments(description: str, offsets: tuple[str, ...], default_offset: str):
    """The command line every robot experiment takes: ``--out``, ``--seed``, ``--offset``, ``--threads``."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--out", help="output folder (default runs/<experiment>/)")
    parser.add_argument("--seed", type=int, default=0, help="planner seed (default 0)")
    parser.add_argument("--offset", choices=offsets, default=default_offset,
                        help=f"offset path (default {default_offset})")
    parser.add_argument("--threads", type=int, default=1,
                        help="torch intra-op threads (default 1: timings on a shared machine)")
    return parser


__all__ = ["Task", "panda_tabletop", "planar_arm", "se2_intel", "sphere_clearance", "run", "write_result",
           "report", "arguments", "PLANAR_SCENE"]
