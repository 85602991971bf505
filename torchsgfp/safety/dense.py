"""Dense safety check of a path: the figure that decides ``PlanResult.success``."""
from __future__ import annotations

from dataclasses import dataclass

import torch

from ..maps.base import OccupancyMap
from ..robots.base import Robot

MAX_STEP_M = 0.01  # no body point moves further than this between two checked configurations
WAYPOINT_STEP_M = 0.05  # planners' results: largest body-point move between returned waypoints, at which
#                         PlanResult.max_occupancy is read (the footprint certificate covers the sweep between)
MAX_CONFIGURATIONS = 200_000  # per dense check; more means the path has wandered off wildly


@dataclass
class DenseCheck:
    """Result of :func:`dense_check` for ``B`` paths."""

    max_occupancy: torch.Tensor  # (B,) largest occupancy over every checked body point
    worst_point: torch.Tensor  # (B, d) workspace point where it occurs
    configurations: int  # configurations checked per path (the longest path's count)
    map_queries: int  # occupancy queries made (all paths)
    complete: torch.Tensor | bool = True  # (B,) false where the 1 cm rule needed > MAX_CONFIGURATIONS


def check_step(occupancy_map: OccupancyMap) -> float:
    """Largest allowed body-point move between checks: 1 cm, or one map cell where finer (metres)."""
    cell = getattr(occupancy_map, "resolution", None)
    return min(MAX_STEP_M, float(cell)) if cell else MAX_STEP_M


def subdivision(move: torch.Tensor, step: float, limit: int = MAX_CONFIGURATIONS
                ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """How to subdivide each of ``B`` polylines so that no body point moves more than ``step`` per piece.

    ``move (B, K - 1)``: the largest body-point move along each of the ``K - 1`` segments of ``K``
    consecutive configurations (:meth:`Robot.body_moves`). Each path gets its own
    subdivision, so a path's result never depends on the others in its batch. Returns ``segment
    (B, K')`` and ``fraction (B, K')``: new point ``j`` of path ``b`` lies ``fraction[b, j]`` of the way
    along segment ``segment[b, j]``; the last point of every row is the polyline's end, and shorter
    rows are padded with it. And ``complete (B,)``: whether ``step`` was met; a path that would need
    more than ``limit`` points is thinned to about ``limit``. One host synchronisation (``K'``).
    """
    pieces = torch.ceil(move / step).clamp(min=1)
    total = pieces.sum(-1)  # (B,) nan/inf where the path is not finite
    complete = torch.isfinite(total) & (total <= limit)
    thinned = torch.nan_to_num(pieces, nan=1.0, posinf=float(limit))
    budget = max(limit - pieces.shape[1], 0)  # a polyline already at the limit is not subdivided further
    thinned = torch.ceil(thinned * (budget / thinned.sum(-1, keepdim=True))).clamp(min=1)
    pieces = torch.where(complete.unsqueeze(-1), pieces, thinned).long()
    ends = pieces.cumsum(-1)  # (B, K-1): first new-point index past each segment
    count = int(ends[:, -1].max()) + 1  # the sync: the batch's longest subdivision, end point included
    j = torch.arange(count, device=move.device).expand(move.shape[0], -1).contiguous()
    segment = torch.searchsorted(ends, j, right=True).clamp(max=pieces.shape[1] - 1)  # (B, K')
    first = ends.gather(1, segment) - pieces.gather(1, segment)
    fraction = ((j - first) / pieces.gather(1, segment)).clamp(max=1.0)  # past the end: 1, the end point
    return segment, fraction.to(move.dtype), complete


def interpolate(waypoints: torch.Tensor, segment: torch.Tensor, fraction: torch.Tensor) -> torch.Tensor:
    """Points ``(B, K', D)`` at ``fraction`` along segments ``segment`` of polylines ``(B, K, D)``."""
    index = segment.unsqueeze(-1).expand(-1, -1, waypoints.shape[-1])
    a, b = waypoints.gather(1, index), waypoints.gather(1, index + 1)
    return a + fraction.unsqueeze(-1) * (b - a)


def densify(waypoints: torch.Tensor, robot: Robot, step: float) -> torch.Tensor:
    """Linearly subdivide ``waypoints (B, K, D)`` so that no body point moves more than ``step``.

    Returns ``(B, K', D)``, each path subdivided on its own and padded with its end point (at most
    about :data:`MAX_CONFIGURATIONS` configurations: see :func:`densify_checked`).
    """
    return densify_checked(waypoints, robot, step)[0]


def densify_checked(waypoints: torch.Tensor, robot: Robot, step: float) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`densify`, and whether ``step`` was met within :data:`MAX_CONFIGURATIONS`, ``(B,)``."""
    complete = torch.ones(waypoints.shape[0], dtype=torch.bool, device=waypoints.device)
    for _ in range(1 if robot.sweeps_linearly else 3):  # joint-space interpolation is not linear in the
        with torch.no_grad():                                # workspace: refine again
            segment, frac, complete = subdivision(robot.body_moves(waypoints), step)
        if segment.shape[1] == waypoints.shape[1]:
            return waypoints, complete
        waypoints = interpolate(waypoints, segment, frac)
    return waypoints, complete


def distinct_length(configurations: torch.Tensor) -> torch.Tensor:
    """``(B,)`` number of leading configurations of ``(B, K, D)`` that matter: up to the last one that
    differs from the row's final configuration, plus that final one. Rows padded with their end point
    (by :func:`subdivision`, to share a batch's tensor) lose the padding."""
    differs = (configurations != configurations[:, -1:]).any(-1)  # (B, K)
    index = torch.arange(1, configurations.shape[1] + 1, device=configurations.device)
    return (differs * index).amax(-1) + 1


def dense_check(occupancy_map: OccupancyMap, robot: Robot, waypoints: torch.Tensor,
                points_per_chunk: int = 1 << 20, step: float | None = None) -> DenseCheck:
    """Largest occupancy over every body point along ``waypoints (B, K, D)``, densely interpolated.

    Consecutive checked configurations are close enough that no body point moves more than ``step``
    (metres; default :func:`check_step`, 1 cm or one map cell if finer); ``complete[b]`` is false when that would take
    more than :data:`MAX_CONFIGURATIONS` configurations (a path that wanders off wildly).
    Each path's configurations are checked once (a short path padded to its batch's longest costs
    nothing for the padding), about ``points_per_chunk`` body points at a time, so memory stays
    bounded whatever the batch.
    """
    dense, complete = densify_checked(waypoints, robot, check_step(occupancy_map) if step is None else step)
    B, K = dense.shape[:2]
    U = robot.num_body_points
    length = distinct_length(dense)
    configurations = dense[torch.arange(K, device=dense.device) < length[:, None]]  # (N, D), path by path
    owner = torch.repeat_interleave(torch.arange(B, device=dense.device), length)  # (N,)
    best = dense.new_full((B,), -1.0)
    worst = dense.new_zeros(B, robot.workspace_dim)
    with torch.no_grad():
        for part, who in zip(configurations.split(max(1, points_per_chunk // U)), owner.split(max(1, points_per_chunk // U))):
            body = robot(part)  # (n, U, d)
            occ, where = occupancy_map.verdict_occupancy(body).max(dim=-1)  # (n,)
            top = best.scatter_reduce(0, who, occ, "amax")
            # the first configuration of each path attaining its new maximum (deterministic)
            position = torch.arange(len(who), device=who.device)
            first = torch.full_like(length, len(who)).scatter_reduce(
                0, who, torch.where(occ == top[who], position, len(who)), "amin")
            better = top > best
            point = body[first.clamp(max=len(who) - 1), where[first.clamp(max=len(who) - 1)]]  # (B, d)
            best, worst = top, torch.where(better.unsqueeze(-1), point, worst)
    return DenseCheck(best, worst, K, int(length.sum()) * U, complete)


def path_length(waypoints: torch.Tensor) -> torch.Tensor:
    """Length of polylines ``(B, K, D)`` in configuration space -> ``(B,)``."""
    return (waypoints[:, 1:] - waypoints[:, :-1]).norm(dim=-1).sum(-1)


__all__ = ["DenseCheck", "dense_check", "distinct_length", "densify", "densify_checked", "interpolate", "subdivision", "check_step", "path_length", "MAX_STEP_M", "WAYPOINT_STEP_M",
           "MAX_CONFIGURATIONS"]
