"""Free start/goal pairs drawn at random in a map: training data, benchmarks and sweeps."""
from __future__ import annotations

import math

import torch

from .optim import P_SAFE
from . import validate
from .errors import InvalidInputError, InvalidQueryError
from .maps.base import OccupancyMap
from .offset import free_region
from .problem import Query, default_robot, route_grid
from .robots.base import Robot, probe_directions
from .safety import ValidityChecker


def configuration_box(occupancy_map: OccupancyMap, robot: Robot) -> torch.Tensor:
    """Where configurations are drawn: ``(2, D)`` lower and upper rows (metres / radians).

    A mobile base's position spans the map's bounds; its other coordinates (an SE(2) heading) span
    the joint limits, or ``[-pi, pi]`` without. An arm spans its joint limits.

    Raises:
        InvalidInputError: an arm without joint limits (nowhere to draw from).
    """
    like = occupancy_map.bounds().detach()
    like = like if like.is_floating_point() else like.double()
    d, D = occupancy_map.dim, robot.dof
    limits = robot.joint_limits.to(like) if robot.joint_limits is not None else None
    if robot.mobile_base:
        rest = limits[:, d:] if limits is not None else torch.tensor([[-math.pi], [math.pi]]).to(like).expand(2, D - d)
        return torch.cat([like, rest], 1)
    if limits is None:
        raise InvalidInputError(f"{type(robot).__name__} has no joint limits: its queries cannot be sampled")
    return limits


def free_mask(occupancy_map: OccupancyMap, robot: Robot, q: torch.Tensor, p_safe: float,
              clearance: float = 0.0) -> torch.Tensor:
    """``(N,)`` true where configuration ``q (N, D)`` of ``robot`` grown by ``clearance`` metres
    (:meth:`Robot.inflated`) is valid by :meth:`ValidityChecker.configuration_problems` (inside the
    joint limits, every body point inside the map at or under ``p_safe``, no contact of the robot
    with itself, its whole footprint certified so where the map and robot give a bound): the
    configurations ``plan(..., clearance=clearance)`` accepts as a start or goal."""
    return ValidityChecker(occupancy_map, robot.inflated(clearance), p_safe).configuration_problems(q).valid


def sample_queries(occupancy_map: OccupancyMap, n: int, robot: Robot | None = None, *, generator: torch.Generator,
                   p_safe: float = P_SAFE, clearance: float = 0.0, min_distance: float = 0.0, connected: bool | None = None,
                   chunk: int = 1024, max_draws: int = 1 << 20) -> tuple[torch.Tensor, torch.Tensor]:
    """``n`` start/goal pairs, each drawn uniformly in :func:`configuration_box` and kept when both
    ends are free for the robot grown by ``clearance`` metres (:func:`free_mask`: what the map's
    verdict reads, so never in space a log did not observe) and at least ``min_distance`` apart
    (configuration units).

    ``robot`` defaults to the planner's (:func:`torchsgfp.problem.default_robot`). Pairs are drawn
    ``chunk`` at a time from ``generator`` and kept in draw order, so the first ``k`` pairs are the same
    whatever ``n >= k``. ``connected`` (default true for mobile bases, false for arms, which have no
    route grid) keeps only pairs whose ends join the same free region of the coarse grid that
    ``plan(..., clearance=clearance)``'s default route search uses (:func:`~torchsgfp.offset.free_region`):
    none is cut off for it, though it may still fail (that grid's own judgement, not a proof that a
    path exists or not). ``connected=False``: free in the map, not connected (a pair may lie in two
    rooms that no route joins; the planner then says which side is cut off). Returns ``start,
    goal``, each ``(n, D)`` in the dtype and device of the map's bounds.

    Raises:
        InvalidInputError: ``connected`` for a robot that is not a mobile base (arms have no route grid).
        InvalidQueryError: fewer than ``n`` pairs after ``max_draws`` draws (naming the map's bounds).
    """
    robot = default_robot(occupancy_map.dim) if robot is None else robot
    connected = robot.mobile_base if connected is None else connected
    if connected and not robot.mobile_base:
        raise InvalidInputError(f"connected=True needs a mobile base (a route grid); {type(robot).__name__} is not one")
    box = configuration_box(occupancy_map, robot)
    grown = robot.inflated(validate.real(clearance, "clearance", ge=0))
    low, span = box[0], box[1] - box[0]
    kept: list[torch.Tensor] = []
    found = drawn = 0
    while found < n:
        if drawn >= max_draws:
            raise InvalidQueryError(f"only {found} of {n} free query pairs in {drawn} draws within "
                                    f"{box.tolist()} (clearance {clearance} m, min_distance {min_distance})")
        u = torch.rand(chunk, 2, box.shape[1], generator=generator, dtype=torch.float64, device=generator.device)
        pairs = low + u.to(box) * span  # (chunk, 2, D)
        ok = free_mask(occupancy_map, grown, pairs.flatten(0, 1), p_safe).view(chunk, 2).all(-1)
        ok &= (pairs[:, 1] - pairs[:, 0]).norm(dim=-1) >= min_distance
        if connected and bool(ok.any()):
            ok &= _same_region(occupancy_map, grown, pairs, ok, p_safe)
        kept.append(pairs[ok])
        found += int(ok.sum())  # the loop's one synchronisation per chunk
        drawn += chunk
    pairs = torch.cat(kept)[:n]
    return pairs[:, 0].contiguous(), pairs[:, 1].contiguous()


def _same_region(occupancy_map: OccupancyMap, robot: Robot, pairs: torch.Tensor, ok: torch.Tensor, p_safe: float
                 ) -> torch.Tensor:
    """``(chunk,)``: the ends of ``pairs (chunk, 2, D)`` join one free region of plan()'s default route
    grid (checked where ``ok``; false elsewhere)."""
    rows = torch.nonzero(ok).flatten()
    start, goal = pairs[rows, 0], pairs[rows, 1]
    grid = route_grid(occupancy_map, Query(start, goal, robot, float(p_safe), 0.0, [""] * len(rows)))
    d = occupancy_map.dim
    same = torch.zeros_like(ok)
    same[rows] = free_region(grid, start[:, :d]) == free_region(grid, goal[:, :d])
    return same


__all__ = ["configuration_box", "probe_directions", "free_mask", "sample_queries"]
