"""What the Fig. 1 and Fig. 2 experiments share: the world, its two maps, ground truth, drawing.

The world is :func:`torchsgfp.worlds.fig1_scene` with a 0.2 m disc robot going from
:data:`~torchsgfp.worlds.FIG1_START` to :data:`~torchsgfp.worlds.FIG1_GOAL`, seen as

* ``"cost"``: the precomputed CHOMP cost map of the scene's exact signed distance
  (:meth:`Scene.cost_map`, ``epsilon`` 0.5 m). Its occupancy is 0.5 on obstacle surfaces, so
  ``p_safe = 0.5`` there means "no body point inside an obstacle" (the cost map's own semantics);
* ``"hilbert"``: a Hilbert map trained on simulated 360 degree laser scans from
  :data:`~torchsgfp.worlds.FIG1_VIEWPOINTS` (the ``fig1`` scene file); unobserved space keeps the
  0.5 prior, and ``p_safe = 0.45`` (the planner's default) keeps paths out of it.

Ground truth for any planned path is :meth:`Scene.path_clearance`: the least signed distance of
the robot's body points along a dense (1 cm) interpolation; the path collides when it is < 0.
"""
from __future__ import annotations

import os
import subprocess
import time
from dataclasses import dataclass, field

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: F401  (re-exported for the scripts)
import torch

from experiments.common import command_line, output_dir, write_json  # noqa: F401  (shared by every experiment)
from torchsgfp.maps.base import OccupancyMap
from torchsgfp.maps.datasets import train_scene
from torchsgfp.result import PlanResult
from torchsgfp.robots import DiscRobot, PointRobot
from torchsgfp.viz import draw_map
from torchsgfp.worlds import (
    FIG1_GOAL,
    FIG1_START,
    Scene,
    SceneFile,
    example_scene_files,
)

ROBOT_RADIUS = 0.2  # m, the planners' default disc
COST_EPSILON = 0.5  # m, reach of the CHOMP cost outside obstacles
P_SAFE = {"cost": 0.5, "hilbert": 0.45}
MAP_LABELS = {"cost": "precomputed cost map", "hilbert": "occupancy (Hilbert) map"}
COLOURBAR_LABELS = {"cost": "cost-map occupancy 1 - 2^(-2c/eps)", "hilbert": "P(occupied)"}


@dataclass
class Fig1World:
    """The Fig. 1 world and its two maps (module docstring)."""

    scene_file: SceneFile
    robot: DiscRobot
    maps: dict[str, OccupancyMap]
    p_safe: dict[str, float]
    start: tuple[float, float] = FIG1_START
    goal: tuple[float, float] = FIG1_GOAL
    info: dict = field(default_factory=dict)

    @property
    def scene(self) -> Scene:
        return self.scene_file.scene


def fig1_world(seed: int = 0, epsilon: float = COST_EPSILON) -> Fig1World:
    """Build the world: the cost map (exact) and the Hilbert map (scans and fit seeded by ``seed``)."""
    scene_file = example_scene_files()["fig1"]
    t0 = time.perf_counter()
    hilbert = train_scene(scene_file, seed=seed)
    fit_s = time.perf_counter() - t0
    points, labels = scene_file.training_points(torch.Generator().manual_seed(seed))
    info = {
        "scene": scene_file.to_dict(),
        "start": list(FIG1_START), "goal": list(FIG1_GOAL), "robot": f"DiscRobot({ROBOT_RADIUS})",
        "cost_map": {"kind": "CHOMP cost of the exact signed distance", "epsilon_m": epsilon},
        "hilbert_map": {"options": scene_file.hilbert_options(), "training_points": len(points),
                        "occupied_fraction": float(labels.mean()), "fit_s": fit_s, "seed": seed},
        "p_safe": dict(P_SAFE),
    }
    maps = {"cost": scene_file.scene.cost_map(epsilon), "hilbert": hilbert}
    return Fig1World(scene_file, DiscRobot(ROBOT_RADIUS), maps, dict(P_SAFE), info=info)


def ground_truth(world: Fig1World, waypoints: torch.Tensor) -> dict:
    """Collision of one path ``(K, 2)`` with the true scene: body points, and the exact disc footprint."""
    wp = waypoints.detach().double().reshape(1, -1, 2)
    body = world.scene.path_clearance(world.robot, wp)
    centre = world.scene.path_clearance(PointRobot(2), wp)
    return {
        "true_collision": bool(body.collides[0]),
        "min_clearance_m": float(body.distance[0]),  # of the body points (centre + 8 rim points)
        "worst_point": [round(v, 4) for v in body.worst_point[0].tolist()],
        "footprint_clearance_m": float(centre.distance[0]) - world.robot.radius,  # the whole disc
    }


def summarise(result: PlanResult, world: Fig1World, num_waypoints: int = 100) -> dict:
    """JSON-ready figures of query 0 of ``result``, with ground truth and a downsampled path."""
    out = result.summary(0)
    out.update(ground_truth(world, result.waypoints[0]))
    out["waypoints"] = downsample(result.waypoints[0], num_waypoints)
    return out


def downsample(waypoints: torch.Tensor, num: int) -> list[list[float]]:
    """``num`` configurations of ``waypoints (K, D)``, evenly by index, ends kept, rounded to 0.1 mm."""
    wp = waypoints.detach().double().cpu()
    pick = torch.linspace(0, len(wp) - 1, min(num, len(wp))).round().long()
    return [[round(v, 4) for v in row] for row in wp[pick].tolist()]


def draw_borders(ax, scene: Scene, colour: str = "black") -> None:
    """Obstacle borders of a 2D scene as dashed lines (the paper's figures)."""
    for k, ring in enumerate(scene.outlines()):
        ax.plot(ring[:, 0], ring[:, 1], "--", color=colour, lw=1.0, label="obstacle border" if k == 0 else None)


def draw_world(ax, world: Fig1World, map_name: str, cells: int = 300):
    """The map ``map_name`` with dashed obstacle borders, start and goal; returns the image."""
    im = draw_map(world.maps[map_name], ax, world.scene.bounds(), cells=cells)
    draw_borders(ax, world.scene)
    ax.plot(*world.start, "o", color="tab:blue", ms=6)
    ax.plot(*world.goal, "*", color="tab:purple", ms=10)
    return im


def provenance() -> dict:
    """The code a run used: git commit and whether library files differed from it (None outside git)."""
    root = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True,
                                check=True).stdout.strip()
        changed = subprocess.run(["git", "status", "--porcelain", "--", "torchsgfp"], cwd=root,
                                 capture_output=True, text=True, check=True).stdout.split("\n")
    except (OSError, subprocess.CalledProcessError):
        return {"git_commit": None, "library_changed_files": None}
    return {"git_commit": commit, "library_changed_files": sorted(line[3:] for line in changed if line.strip()),
            "torch": torch.__version__}
