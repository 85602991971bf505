"""Self-collision as the verdict reads it: at configurations, and over a path's whole sweep.

The geometry (which sphere pairs of a robot are checked, how deep they overlap, the sweep's bound)
belongs to the robot (:mod:`torchsgfp.robots.self_collision`, :meth:`Robot.self_collision`,
:meth:`Robot.self_collision_sweep`); this module is where the verdict asks it, with robots that
cannot collide with themselves reading 0.
"""
from __future__ import annotations

import torch

from ..robots.base import Robot


def configuration_depth(robot: Robot, q: torch.Tensor) -> torch.Tensor:
    """Self-penetration (metres) of ``robot`` at configurations ``q (..., D)``: ``(...)``, 0 when free
    and for robots that cannot collide with themselves (``robot.self_collision`` returns None)."""
    with torch.no_grad():
        depth = robot.self_collision(q)
    return q.new_zeros(q.shape[:-1]) if depth is None else depth


def self_collision_depth(robot: Robot, waypoints: torch.Tensor) -> torch.Tensor:
    """Largest self-penetration (metres) of ``robot`` over the whole linear sweep of ``waypoints
    (B, K, D)``: ``(B,)``, 0 only where certified free of self-collision between every pair of
    consecutive waypoints (``robot.self_collision_sweep``; where no overlap is found at a checked
    configuration, the value is the bound that could not be ruled out).

    Zero for robots that cannot collide with themselves (``robot.self_collision_sweep`` returns None).
    """
    with torch.no_grad():
        depth = robot.self_collision_sweep(waypoints.detach())
    return waypoints.new_zeros(waypoints.shape[0]) if depth is None else depth


__all__ = ["configuration_depth", "self_collision_depth"]
