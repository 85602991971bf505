"""A path's clearance: the least distance from the robot's body points to the nearest wall point.

Wall points come from a 2D map (:func:`map_walls`: the centres of a dense raster's cells whose
occupancy exceeds a threshold) or from a log's laser end points (:func:`laser_walls`);
:meth:`WallPoints.clearance` measures paths against them through a k-d tree (SciPy, imported here only).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import torch

from .check import densify
from .errors import InvalidInputError
from .maps.base import OccupancyMap
from .robots.base import Robot

CLEARANCE_STEP_M = 0.01  # largest body-point move between two configurations measured


@dataclass
class WallPoints:
    """Wall points ``points (P, d)`` (metres) and a k-d tree over them; ``info`` says where they came from."""

    points: np.ndarray
    info: dict
    tree: object = field(init=False, repr=False)  # scipy.spatial.cKDTree

    def __post_init__(self):
        from scipy.spatial import cKDTree

        if len(self.points) == 0:
            raise InvalidInputError("no wall points: lower the threshold or use another source")
        self.tree = cKDTree(self.points)

    def clearance(self, robot: Robot, waypoints: torch.Tensor, step: float = CLEARANCE_STEP_M) -> torch.Tensor:
        """Least distance (metres) from any body point along ``waypoints (B, K, D)`` or ``(K, D)``
        to the nearest wall point -> ``(B,)`` float64 on the CPU. The path is linearly interpolated
        so that no body point moves more than ``step`` metres between two measured configurations."""
        wp = waypoints.detach().to(robot.offsets.dtype if hasattr(robot, "offsets") else waypoints.dtype)
        wp = wp.unsqueeze(0) if wp.ndim == 2 else wp
        with torch.no_grad():
            body = robot(densify(wp, robot, step))  # (B, K', U, d)
        flat = body.reshape(-1, body.shape[-1]).cpu().double().numpy()
        dist, _ = self.tree.query(flat)
        return torch.from_numpy(dist).reshape(body.shape[0], -1).amin(-1)


def map_walls(occupancy_map: OccupancyMap, threshold: float, cell: float, region: torch.Tensor | None = None,
              chunk: int = 1 << 18) -> WallPoints:
    """Wall points of a 2D map: the centres of the cells of ``cell`` metres over ``region (2, 2)``
    (default: the map's bounds) whose occupancy exceeds ``threshold``. A distance to them is exact
    to within half a cell diagonal (``cell / sqrt 2``)."""
    region = (occupancy_map.bounds() if region is None else region).detach().double().cpu()
    axes = [torch.arange(float(region[0, i]) + cell / 2, float(region[1, i]), cell, dtype=torch.float64)
            for i in range(2)]
    centres = torch.stack(torch.meshgrid(*axes, indexing="xy"), -1).reshape(-1, 2)
    like = occupancy_map.bounds()
    dtype = like.dtype if like.is_floating_point() else torch.float64
    with torch.no_grad():
        occ = torch.cat([occupancy_map.occupancy(c.to(device=like.device, dtype=dtype)).cpu()
                         for c in centres.split(chunk)])
    points = centres[occ > threshold].numpy()
    info = {"source": "map raster", "threshold": threshold, "cell_m": cell,
            "max_error_m": cell / math.sqrt(2), "region": region.tolist(), "wall_points": len(points)}
    return WallPoints(points, info)


def laser_walls(scans) -> WallPoints:
    """Wall points from the end points of the laser beams of ``scans`` (:class:`~torchsgfp.maps.LaserScans`) that hit something."""
    points = scans.endpoints().double().cpu().numpy()
    return WallPoints(points, {"source": "laser end points of the log", "wall_points": len(points)})


__all__ = ["WallPoints", "map_walls", "laser_walls", "CLEARANCE_STEP_M"]
