"""Plumbing shared by the baseline planners.

Every baseline goes through the same steps: :func:`~torchsgfp.problem.prepare_query` (validate
start/goal, pick the default robot, shared with :func:`torchsgfp.plan`), :class:`CostQuery` (the
obstacle cost the planner descends, counting every map query), :func:`body_cost_gradient`
(``J^T grad_x c`` per body point, with a rejection mask) and :func:`~torchsgfp.problem.finish`
(dense check and :class:`~torchsgfp.result.PlanResult`), the one place success is decided.
"""
from __future__ import annotations

import math
from collections.abc import Callable

import torch

from ..errors import InvalidInputError
from ..maps.base import OccupancyMap
from ..path import resample_by_arc_length
from ..problem import Query, default_robot, finish, offset_waypoints, prepare_query
from ..safety import ValidityChecker
from ..result import PlanStatus
from ..robots.base import Robot

__all__ = ["Query", "default_robot", "finish", "prepare_query", "configuration_bounds", "resolve_offset",
           "resample_by_arc_length", "CostQuery", "body_cost_gradient", "check_positive", "straight_line",
           "Convergence"]


def configuration_bounds(occupancy_map: OccupancyMap, robot: Robot, like: torch.Tensor) -> torch.Tensor:
    """Box of the configuration space, ``(2, D)`` like ``like``: the robot's joint limits when it has
    them, else the map's bounds (a mobile robot whose configuration is its position)."""
    if robot.joint_limits is not None:
        return robot.joint_limits.to(like)
    if robot.dof != occupancy_map.dim:
        raise InvalidInputError(
            f"robot has {robot.dof} DOF, no joint limits, and the map is {occupancy_map.dim}-D: "
            "cannot bound its configuration space"
        )
    return occupancy_map.bounds().to(like)


def resolve_offset(occupancy_map: OccupancyMap, query: Query, offset, num: int, grid_cell: float | None = None):
    """:func:`torchsgfp.problem.offset_waypoints` resampled to ``num`` waypoints by arc length, its notes,
    and ``(B,)`` ``CUT_OFF`` where the search proved no route (else ``SUCCESS``): the planner's own
    status for :func:`~torchsgfp.problem.finish` (such a query plans from the straight line)."""
    with query.clock.stage("route"):
        w, notes, cut_off = offset_waypoints(occupancy_map, query, offset, grid_cell)  # no route: the note says so
        w = None if w is None else resample_by_arc_length(w, num)
    return w, notes, torch.where(cut_off, PlanStatus.CUT_OFF, PlanStatus.SUCCESS)


class CostQuery:
    """The obstacle cost a planner descends, ``points (..., d) -> cost (...)``, counting queries.

    ``kind="auto"`` uses the map's ``cost`` method when it has one (a :class:`CostMap`: the CHOMP
    cost in metres) and its occupancy otherwise; ``"occupancy"`` and ``"cost"`` force one.
    ``queries`` counts the workspace points evaluated.
    """

    def __init__(self, occupancy_map: OccupancyMap, kind: str = "auto"):
        if kind not in ("auto", "occupancy", "cost"):
            raise InvalidInputError(f"cost must be 'auto', 'occupancy' or 'cost', got {kind!r}")
        has_cost = callable(getattr(occupancy_map, "cost", None))
        if kind == "cost" and not has_cost:
            raise InvalidInputError(f"{type(occupancy_map).__name__} has no cost(); use cost='occupancy'")
        self.uses_cost = has_cost and kind != "occupancy"
        self._fn = occupancy_map.cost if self.uses_cost else occupancy_map.occupancy
        self._map = occupancy_map
        self._dim = occupancy_map.dim
        self.queries = 0

    def __call__(self, points: torch.Tensor) -> torch.Tensor:
        self.queries += points.numel() // self._dim
        return self._fn(points)

    def occupancy(self, points: torch.Tensor) -> torch.Tensor:
        """The map's occupancy at ``points (..., d)`` (counted); equals ``self(points)`` for occupancy maps."""
        self.queries += points.numel() // self._dim
        return self._map.occupancy(points)


def body_cost_gradient(
    cost: CostQuery,
    robot: Robot,
    q: torch.Tensor,
    keep: Callable[[torch.Tensor, torch.Tensor], torch.Tensor] | None = None,
):
    """Cost at every body point and the configuration-space gradient of the kept ones.

    ``q (..., D)`` configurations. Returns ``(points (..., U, d), c (..., U), occ (..., U),
    mask (..., U) bool, grad (..., D))`` with ``grad = sum_u mask_u J_u^T grad_x c(x_u)``,
    where ``mask = keep(c, occ)`` (all true when ``keep`` is None). ``occ`` is the occupancy
    (the same tensor as ``c`` when the planner's cost is the occupancy). Two backward passes: one
    to the workspace points, one through the robot's kinematics with the masked workspace gradient.
    """
    q = q.detach().requires_grad_(True)
    with torch.enable_grad():
        x = robot(q)  # (..., U, d)
        xl = x.detach().requires_grad_(True)
        c = cost(xl)
        (gx,) = torch.autograd.grad(c.sum(), xl)
        occ = c.detach() if not cost.uses_cost else cost.occupancy(x.detach())
        mask = torch.ones_like(c, dtype=torch.bool) if keep is None else keep(c.detach(), occ)
        gx = torch.where(mask.unsqueeze(-1) & torch.isfinite(gx), gx, torch.zeros_like(gx))
        (gq,) = torch.autograd.grad(x, q, grad_outputs=gx)
    return x.detach(), c.detach(), occ, mask, gq.detach()


def check_positive(**values) -> None:
    """Raise :class:`InvalidInputError` unless every keyword value is a finite number > 0."""
    for name, v in values.items():
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise InvalidInputError(f"{name} must be a finite number > 0, got {v!r}")


def straight_line(start: torch.Tensor, goal: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """``start, goal (B, D)``, ``t (B, n)`` or ``(n,)`` -> points ``(B, n, D)`` on the segment."""
    t = (t.expand(start.shape[0], -1) if t.ndim == 1 else t).unsqueeze(-1)
    return (1 - t) * start.unsqueeze(1) + t * goal.unsqueeze(1)  # exact at t = 0 and t = 1


class Convergence:
    """Per-query stopping rule shared by the iterative baselines, the rule of :func:`torchsgfp.plan`.

    Every ``check_every`` iterations a planner calls :meth:`check` with its current waypoints. A
    query converges when its path is safe (dense-check maximum at or under ``p_safe``) *and* no
    waypoint moved more than ``tolerance`` (configuration units) since the previous check (or at
    once when safe, with ``stop_when_safe``). A query that never becomes safe runs its budget.
    Records the dense-check history ``(n_checks, B)`` and the map queries the checks made.
    """

    def __init__(self, occupancy_map: OccupancyMap, query: Query, tolerance: float, stop_when_safe: bool = False):
        self.map, self.query, self.tolerance, self.stop_when_safe = occupancy_map, query, tolerance, stop_when_safe
        self.checker = ValidityChecker(occupancy_map, query.robot, query.p_safe)
        B = query.batch_size
        self.done = torch.zeros(B, dtype=torch.bool, device=query.start.device)
        self.iterations = torch.zeros(B, dtype=torch.long)
        self.history: list[torch.Tensor] = []
        self.map_queries = 0
        self._previous = torch.full((B,), math.inf, dtype=query.start.dtype, device=query.start.device)
        self._waypoints: torch.Tensor | None = None

    def check(self, n: int, waypoints: torch.Tensor) -> torch.Tensor:
        """After iteration ``n`` (0-based) with waypoints ``(B, K, D)``: the bool ``(B,)`` mask of
        queries still running."""
        with self.query.clock.stage("checks"):
            result = self.checker.dense(waypoints)
        self.map_queries += result.map_queries
        occ = torch.where(self.done, self._previous, result.max_occupancy)  # finished queries keep their figure
        self.history.append(occ.detach().cpu())
        self._previous = occ
        if self._waypoints is None or self._waypoints.shape != waypoints.shape:
            moved = torch.full_like(occ, math.inf)
        else:
            moved = (waypoints - self._waypoints).norm(dim=-1).amax(-1)
        self._waypoints = waypoints.detach().clone()
        stop = (occ <= self.query.p_safe) & ((moved < self.tolerance) | self.stop_when_safe) & ~self.done
        self.iterations[stop.cpu()] = n + 1
        self.done |= stop
        return ~self.done

    def finalise(self, n_run: int) -> torch.Tensor:
        """Iterations of each query: its convergence iteration, or ``n_run`` if it never converged."""
        self.iterations[~self.done.cpu()] = n_run
        return self.iterations
