"""The shipped maps the judge runs on (:mod:`judge`): each with the robot planned on it, how to load
it and how to judge it, and random queries planned on it with ``plan()``'s defaults.

Used by ``tests/test_judge.py`` and ``experiments/judge_sweep.py``.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Callable

import numpy as np
import torch

import torchsgfp
from torchsgfp.robots.base import SphereRobot

import judge

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")


def repo_file(*parts: str) -> str:
    """A file of the repository (``data/...``, ``scenes/...``, ``robots/...``), which must exist."""
    path = os.path.join(ROOT, *parts)
    if not os.path.isfile(path):
        raise FileNotFoundError(f"repository file missing: {path}")
    return path


@dataclass
class MapCase:
    """One shipped map and the robot planned on it: ``robot()`` builds the robot, ``judge(m, path,
    robot)`` the judge of the loaded map ``m``; ``arm``: the robot is an arm (far slower to plan);
    ``lenient``: the judge with unknown / unobserved space free (grids, OctoMaps), to tell the two
    kinds of violation apart."""

    name: str
    path: tuple[str, ...]
    robot: Callable[[], torchsgfp.Robot]
    judge: Callable[[torchsgfp.OccupancyMap, str, torchsgfp.Robot], object]
    arm: bool = False
    lenient: Callable[[torchsgfp.OccupancyMap, str, torchsgfp.Robot], object] | None = None
    slow_n: int = 200  # random queries of the slow test (CI): fewer on arms, where each costs about 10 CPU seconds

    def load(self):
        """``(map, robot, judge)``."""
        path = repo_file(*self.path)
        m = torchsgfp.load_map(path)
        robot = self.robot()
        return m, robot, self.judge(m, path, robot)


def _grid(m, path, robot):
    return judge.GridJudge.of(m)


def _octomap(m, path, robot):
    return judge.octomap_judge(torchsgfp.read_octomap(path))


def _grid_known(m, path, robot):
    return judge.GridJudge.of(m, unknown_blocked=False)


def _octomap_observed(m, path, robot):
    return judge.octomap_judge(torchsgfp.read_octomap(path), unobserved_blocked=False)


def _scene(m, path, robot):
    return judge.SceneJudge(path, robot, self_contact(robot))


#: pybullet_data URDFs with meshes of the shipped arms (by first joint; the kinematics of robots/), joints held still
MESH_URDFS = {"panda_joint1": ("franka_panda/panda.urdf", {"panda_finger_joint1": 0.04, "panda_finger_joint2": 0.04}),
              "lbr_iiwa_joint_1": ("kuka_iiwa/model.urdf", {})}


def self_contact(robot) -> judge.SelfContact | None:
    """The real-mesh self-contact judge of a shipped arm, or None for a mobile base."""
    if robot.mobile_base:
        return None
    import pybullet_data

    urdf, fixed = MESH_URDFS[robot.joint_names[0]]
    return judge.SelfContact(robot, os.path.join(pybullet_data.getDataPath(), urdf), fixed)


def _log(m, path, robot):
    return judge.LogJudge(m, torchsgfp.read_carmen(path))


def _disc():
    return torchsgfp.DiscRobot(0.2)


def _point():
    return torchsgfp.PointRobot(2)


def _ball():
    return SphereRobot(0.2)


def _arm(name: str):
    return lambda: torchsgfp.load_robot(repo_file("robots", name))


CASES = [
    MapCase("willow", ("data", "ros_maps", "willow-2010-02-18-0.10.yaml"), _disc, _grid, lenient=_grid_known),
    MapCase("arena", ("data", "movingai", "arena.map"), _disc, _grid, lenient=_grid_known),
    MapCase("maze512-32-9", ("data", "movingai", "maze512-32-9.map"), _disc, _grid, lenient=_grid_known),
    MapCase("room-64-64-8", ("data", "movingai", "room-64-64-8.map"), _point, _grid, lenient=_grid_known),
    MapCase("warehouse-10-20-10-2-1", ("data", "movingai", "warehouse-10-20-10-2-1.map"), _point, _grid,
            lenient=_grid_known),
    MapCase("geb079", ("data", "octomap", "geb079.bt"), _ball, _octomap, lenient=_octomap_observed),
    MapCase("fr_078_tidyup", ("data", "octomap", "fr_078_tidyup.bt"), _ball, _octomap, lenient=_octomap_observed),
    MapCase("fig1", ("scenes", "fig1.json"), _disc, _scene),
    MapCase("tabletop-panda", ("scenes", "tabletop.json"), _arm("panda.yaml"), _scene, arm=True, slow_n=12),
    MapCase("tabletop-iiwa", ("scenes", "tabletop.json"), _arm("kuka_iiwa.yaml"), _scene, arm=True, slow_n=12),
    MapCase("intel", ("data", "carmen", "intel.gfs.log.gz"), _disc, _log),
    MapCase("aces", ("data", "carmen", "aces-corrected.log.gz"), _disc, _log),
    MapCase("freiburg-079", ("data", "carmen", "freiburg-079-corrected.log.gz"), _disc, _log),
]


def plan_random(m, robot, n: int, seed: int):
    """``n`` random queries (``sample_queries`` from ``seed``; connected pairs for mobile bases)
    planned in one batch with ``plan()``'s defaults (the robot's preset) -> ``PlanResult``."""
    gen = torch.Generator().manual_seed(seed)
    start, goal = torchsgfp.sample_queries(m, n, robot, generator=gen, connected=robot.mobile_base)
    return torchsgfp.plan(m, start, goal, robot)


def sweep(case: MapCase, n: int, seed: int = 0) -> dict:
    """Plan ``n`` random queries on ``case`` and judge every success: counts and the worst depth (m)."""
    m, robot, jd = case.load()
    result = plan_random(m, robot, n, seed)
    verdicts = [v for v in judge.judge_result(jd, robot, result) if v is not None]
    bad = [v for v in verdicts if v.violation]
    known = None if case.lenient is None else case.lenient(m, repo_file(*case.path), robot)
    known_bad = None if known is None else sum(v.violation for v in judge.judge_result(known, robot, result)
                                                if v is not None)
    depth = max((v.depth for v in bad), default=None)
    worst = max(bad, key=lambda v: v.depth) if bad else None
    occupancy = [v.occupancy for v in verdicts if not np.isnan(v.occupancy)]
    return {
        "queries": n,
        "successes": len(verdicts),
        "violations": len(bad),
        "violations_unknown_free": known_bad,
        "violations_by": {"depth": sum(v.depth >= 0 for v in bad),
                          "occupancy": sum(v.occupancy > jd.p_safe for v in bad if not np.isnan(v.occupancy)),
                          "self_contact": sum(v.self_contact > judge.SELF_CONTACT_M for v in bad)},
        "worst_depth_m": None if depth is None or not np.isfinite(depth) else round(float(depth), 5),
        "worst_at": None if worst is None else [round(float(x), 4) for x in worst.where],
        "max_occupancy": round(max(occupancy), 4) if occupancy else None,
        "max_self_contact_m": round(max(v.self_contact for v in verdicts), 5) if verdicts else None,
        "reasons": sorted({r for r in result.reason if r})[:5],
    }
