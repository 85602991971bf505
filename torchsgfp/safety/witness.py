"""Witnesses: the points where the footprint certificate refused a path, fed back to the optimiser.

The optimiser reads the map at a few body points (a disc's centre and rim); the certificate bounds
the whole body. A one-cell obstacle between two rim points (an isolated unknown cell of a ROS map,
0.15 m between the rim points of a 0.2 m disc against 0.1 m cells) is refused by the certificate
and never seen by the samples: the path passes the dense check, is refused, and iterates without
moving until it stops stuck. Each refusal names a point (:attr:`Certificate.where`); the planner
keeps the last :data:`KEPT` of each path's, and every iteration adds to its samples' costs
``GAIN * relu(r_s + CLEARANCE_M - |c_s - w|)`` over the robot's footprint balls ``(c_s, r_s)``
(:meth:`Robot.footprint_balls`) and its witnesses ``w``: a push of the footprint away from the
point the certificate found, through the robot's kinematics, for any certifiable robot.
"""
from __future__ import annotations

import torch

from ..robots.base import Robot

KEPT = 4  # witnesses kept per path (the latest)
GAIN = 5.0  # occupancy per metre of intrusion: about the steepest wall of a Hilbert map
CLEARANCE_M = 0.05  # metres the footprint is pushed clear of a witness
_FAR = 1e6  # an empty slot: a witness no footprint reaches (finite, so its gradient is an exact 0)


class Witnesses:
    """Per path, the last :data:`KEPT` refusal points ``(B, KEPT, d)`` metres (empty slots far away)."""

    def __init__(self, batch: int, dim: int, like: torch.Tensor):
        self.points = like.new_full((batch, KEPT, dim), _FAR)
        self.count = torch.zeros(batch, dtype=torch.long, device=like.device)
        self.any = False  # some path has one: only then do iterations pay for the penalty

    def record(self, rows: torch.Tensor, where: torch.Tensor) -> None:
        """Keep ``where (R, d)`` as a witness of paths ``rows (R,)`` (distinct), over their oldest."""
        if len(rows) == 0:
            return
        self.points[rows, self.count[rows] % KEPT] = where.to(self.points)
        self.count[rows] += 1
        self.any = True

    def among(self, rows: torch.Tensor) -> torch.Tensor | None:
        """Positions in ``rows (R,)`` of the paths that have a witness (long), or None when no path
        of the batch has one yet (no host read then)."""
        return torch.nonzero(self.count[rows] > 0).flatten() if self.any else None

    def penalty(self, robot: Robot, q: torch.Tensor, rows: torch.Tensor) -> torch.Tensor:
        """The summed push cost of configurations ``q (R, N, D)`` of paths ``rows (R,)`` (a scalar,
        differentiable in ``q``; exactly 0 with no gradient for paths without witnesses; the planner
        passes only paths that have one: :meth:`among`)."""
        centres, radii = robot.footprint_balls(q)  # (R, N, S, d), (S,)
        w = self.points[rows]  # (R, K, d)
        gap = (centres.unsqueeze(-2) - w[:, None, None]).norm(dim=-1)  # (R, N, S, K)
        intrusion = (radii.to(gap)[:, None] + CLEARANCE_M - gap).clamp(min=0)
        return GAIN * intrusion.sum()


__all__ = ["Witnesses", "KEPT", "GAIN", "CLEARANCE_M"]
