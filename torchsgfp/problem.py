"""A planning problem: validated queries in, a checked :class:`PlanResult` out.

As in OMPL, the problem (start, goal, robot, validity threshold) is kept apart from the planners:
:func:`prepare_query` validates a batch of queries once for every planner, :func:`offset_waypoints`
gives the shared starting path, and :func:`finish` wraps every planner's answer into a
:class:`PlanResult`, success decided by :class:`~torchsgfp.safety.ValidityChecker`.
"""
from __future__ import annotations

import copy
import time
from dataclasses import dataclass, field

import torch

from . import validate
from .errors import InvalidInputError, InvalidQueryError
from .maps.base import OccupancyMap
from .result import PlanResult, PlanStatus
from .robots.base import DiscRobot, PointRobot, Robot
from .safety import DenseCheck, ValidityChecker, path_length
from .timing import StageClock
from .validate import check_points


@dataclass
class Query:
    """A validated batch of ``B`` planning queries."""

    start: torch.Tensor  # (B, D) configurations (metres / radians)
    goal: torch.Tensor  # (B, D)
    robot: Robot
    p_safe: float
    t0: float  # time.perf_counter() at the start of the call
    failures: list[str] = field(default_factory=list)  # (B,): "" for a query to plan, else why it is not
    status: torch.Tensor | None = None  # (B,) long PlanStatus of the failures (SUCCESS: none); None: all SUCCESS
    clock: StageClock = field(default_factory=StageClock)  # the call's seconds per stage, validation included

    @property
    def batch_size(self) -> int:
        return int(self.start.shape[0])

    @property
    def dof(self) -> int:
        return int(self.start.shape[1])

    @property
    def valid(self) -> torch.Tensor:
        """``(B,)`` bool on the queries' device: the queries whose start and goal passed validation."""
        return torch.tensor([not f for f in self.failures] or [True] * self.batch_size, device=self.start.device)


def default_robot(dim: int) -> Robot:
    """The robot :func:`torchsgfp.plan` uses when none is given: a 0.2 m disc in 2D, a point in 3D."""
    return DiscRobot(0.2) if dim == 2 else PointRobot(dim)


def as_queries(value, dof: int, name: str, like: torch.Tensor) -> torch.Tensor:
    """A start or goal given as ``(D,)``, ``(B, D)`` or a sequence -> ``(B, D)`` tensor like ``like``."""
    if not isinstance(value, torch.Tensor):
        try:
            value = torch.tensor(value, dtype=like.dtype)
        except (TypeError, ValueError):
            raise InvalidInputError(f"{name} must be a tensor or a sequence of numbers, got {value!r}") from None
    if value.numel() == 0:
        raise InvalidInputError(f"{name} is empty")
    value = torch.atleast_2d(value.to(dtype=like.dtype, device=like.device))
    if value.ndim != 2:
        raise InvalidInputError(f"{name} must be (D,) or (B, D) with D = {dof}, got {tuple(value.shape)}")
    check_points(value, dof, name)
    return value


def query_problems(occupancy_map: OccupancyMap, robot: Robot, q: torch.Tensor, name: str | list[str],
                   p_safe: float) -> list[str]:
    """Why each configuration of ``q (B, D)`` cannot be a start or goal: ``(B,)`` strings, "" when it can
    (:func:`query_verdicts`' prose)."""
    return query_verdicts(occupancy_map, robot, q, name, p_safe)[0]


def query_verdicts(occupancy_map: OccupancyMap, robot: Robot, q: torch.Tensor, name: str | list[str],
                   p_safe: float) -> tuple[list[str], list[bool]]:
    """Why each configuration of ``q (B, D)`` cannot be a start or goal: ``(B,)`` strings, "" when it
    can, and ``(B,)`` whether that is because it is outside the joint limits
    (:meth:`ValidityChecker.configuration_problems`; ``name`` labels the configurations:
    :meth:`~torchsgfp.safety.ConfigurationVerdict.reasons`)."""
    verdict = ValidityChecker(occupancy_map, robot, p_safe).configuration_problems(q)
    return verdict.reasons(name), verdict.outside_limits.tolist()


def start_goal_problems(occupancy_map: OccupancyMap, robot: Robot, start: torch.Tensor, goal: torch.Tensor,
                        p_safe: float) -> list[str]:
    """Why each query of ``start, goal (B, D)`` cannot be planned: ``(B,)`` strings, "" when it can
    (its start's and its goal's :func:`query_problems`, joined), both checked in one pass."""
    return start_goal_verdicts(occupancy_map, robot, start, goal, p_safe)[0]


def start_goal_verdicts(occupancy_map: OccupancyMap, robot: Robot, start: torch.Tensor, goal: torch.Tensor,
                        p_safe: float) -> tuple[list[str], torch.Tensor]:
    """:func:`start_goal_problems` and each query's :class:`~torchsgfp.result.PlanStatus` ``(B,)``
    (long, on the host): the start's verdict before the goal's, ``OUTSIDE_LIMITS`` for a
    configuration outside the joint limits, else ``INVALID_START`` / ``INVALID_GOAL``; ``SUCCESS``
    for a query that can be planned."""
    B = start.shape[0]
    labels = ["start", "goal"] if B == 1 else [f"{side}[{b}]" for side in ("start", "goal") for b in range(B)]
    both, limits = query_verdicts(occupancy_map, robot, torch.cat([start, goal]), labels, p_safe)
    status = []
    for b in range(B):
        side = b if both[b] else B + b if both[B + b] else None
        status.append(PlanStatus.SUCCESS if side is None else PlanStatus.OUTSIDE_LIMITS if limits[side]
                      else PlanStatus.INVALID_START if side < B else PlanStatus.INVALID_GOAL)
    return [", ".join(p for p in pair if p) for pair in zip(both[:B], both[B:])], torch.tensor(status, dtype=torch.long)


def check_query(occupancy_map: OccupancyMap, robot: Robot, q: torch.Tensor, name: str, p_safe: float) -> None:
    """Raise :class:`InvalidQueryError` for the first configuration of ``q (B, D)`` that cannot be used."""
    robot.check_configuration(q, name)
    bad = [p for p in query_problems(occupancy_map, robot, q, name, p_safe) if p]
    if bad:
        raise InvalidQueryError(bad[0])


def prepare_query(
    occupancy_map: OccupancyMap,
    start,
    goal,
    robot: Robot | None,
    p_safe: float,
    clearance: float = 0.0,
) -> Query:
    """Validate a query exactly as :func:`torchsgfp.plan` does and return it batched.

    ``clearance`` (metres, >= 0): the query's robot is ``robot`` grown by it (:meth:`Robot.inflated`),
    so every check that reads ``Query.robot`` (start/goal validation, the dense check, the footprint
    certificate, the route grid) keeps the real body ``clearance`` clear of what the map blocks.

    ``start``/``goal``: ``(D,)`` or ``(B, D)`` (a batch of one broadcasts), converted to the dtype and
    device of the map's bounds. ``robot`` defaults to :func:`default_robot`. Raises
    :class:`InvalidInputError` for malformed arguments (not finite, wrong shape, ``p_safe`` outside
    ``(0, 1)``). A start or goal that is off the map, has a body point above ``p_safe`` or violates the
    joint limits raises :class:`InvalidQueryError` for a single query; in a batch (``B > 1``) that query
    is recorded in ``Query.failures`` instead, and comes back ``success=False`` with that reason while
    the others are planned.
    """
    t0 = time.perf_counter()
    if not isinstance(occupancy_map, OccupancyMap):
        raise InvalidInputError(f"occupancy_map must be an OccupancyMap, got {type(occupancy_map).__name__}")
    p_safe = validate.real(p_safe, "p_safe", gt=0, lt=1)
    clearance = validate.real(clearance, "clearance", ge=0)
    own_robot = robot is None
    robot = default_robot(occupancy_map.dim) if own_robot else robot
    if not isinstance(robot, Robot):
        raise InvalidInputError(f"robot must be a torchsgfp Robot, got {type(robot).__name__}")
    if robot.workspace_dim != occupancy_map.dim:
        raise InvalidInputError(f"robot works in {robot.workspace_dim}D but the map is {occupancy_map.dim}D")
    like = occupancy_map.bounds()
    like = like if like.is_floating_point() else like.double()
    start = as_queries(start, robot.dof, "start", like)
    goal = as_queries(goal, robot.dof, "goal", like)
    if start.shape != goal.shape:
        if start.shape[0] == 1:
            start = start.expand_as(goal)
        elif goal.shape[0] == 1:
            goal = goal.expand_as(start)
        else:
            raise InvalidInputError(f"start {tuple(start.shape)} and goal {tuple(goal.shape)} batch sizes differ")
    start, goal = start.detach().clone(), goal.detach().clone()  # the planner's own copies: never the caller's
    if own_robot:  # built here: converted in place, no copy
        robot = robot.to(dtype=start.dtype, device=start.device)
    elif robot.dtype != start.dtype or any(t.device != start.device for t in robot.buffers()):
        robot = copy.deepcopy(robot).to(dtype=start.dtype, device=start.device)  # leave the caller's robot as it is
    robot = robot.inflated(clearance)  # a new robot where clearance > 0: the caller's is left as it is
    failures, status = start_goal_verdicts(occupancy_map, robot, start, goal, p_safe)
    if start.shape[0] == 1 and failures[0]:
        raise InvalidQueryError(failures[0])
    if start.device.type == "cuda":  # the validation's kernels, waited for where the stage ends (CUDA only)
        torch.cuda.synchronize(start.device)
    clock = StageClock(start.device, validation=time.perf_counter() - t0)
    return Query(start, goal, robot, float(p_safe), t0, failures, status, clock)


OFFSETS = ("line", "search", "auto")


def route_grid(occupancy_map: OccupancyMap, query: Query, grid_cell: float | None = None,
               route_clearance: float | None = None):
    """The coarse grid (:func:`torchsgfp.offset.coarse_grid`, cached) that ``offset="search"`` routes
    ``query`` on: obstacles inflated by the robot's radius at ``query.p_safe``, cells of ``grid_cell``
    metres (default 0.1 in 2D, 0.25 in 3D), penalised within ``route_clearance`` metres."""
    from .offset import ROUTE_CLEARANCE_M, coarse_grid, robot_radius

    cell = grid_cell or (0.1 if occupancy_map.dim == 2 else 0.25)  # a 3D raster at 5 cm would be millions of queries
    return coarse_grid(occupancy_map, robot_radius(query.robot), query.p_safe,
                       cell, ROUTE_CLEARANCE_M if route_clearance is None else route_clearance)


def offset_waypoints(occupancy_map: OccupancyMap, query: Query, offset, grid_cell: float | None = None,
                     route_clearance: float | None = None):
    """The starting (offset) path of every trajectory planner, as waypoints from start to goal.

    ``offset``: ``"line"`` (the straight line), ``"search"`` (the shortest route on a coarse grid of
    the map, :mod:`torchsgfp.offset`, penalised within ``route_clearance`` metres past the robot's
    radius of obstacles, default :data:`~torchsgfp.offset.ROUTE_CLEARANCE_M`; mobile bases only),
    ``"auto"`` (search for mobile bases, line otherwise), or waypoints ``(K, D)`` / ``(B, K, D)``
    from start to goal. Returns
    ``(waypoints (B, K, D), or None for the straight line; notes (B,) of str; cut_off (B,) bool)``:
    ``cut_off[b]`` when the search proved that no route joins query ``b``'s start and goal on the
    coarse grid, and ``notes[b]`` then says which side is cut off (that query gets the straight line).
    """
    if route_clearance is not None:
        route_clearance = validate.real(route_clearance, "route_clearance", ge=0)
    B, D = query.batch_size, query.dof
    notes = [""] * B
    none_cut = torch.zeros(B, dtype=torch.bool, device=query.start.device)
    if isinstance(offset, torch.Tensor):
        if not offset.is_floating_point() or offset.ndim not in (2, 3):
            raise InvalidInputError(f"offset waypoints must be a floating (K, D) or (B, K, D) tensor, got {tuple(offset.shape)}")
        w = offset.detach().to(query.start)
        w = w.expand(B, -1, -1) if w.ndim == 2 else w
        if w.shape[0] != B or w.shape[2] != D or w.shape[1] < 2 or not torch.isfinite(w).all():
            raise InvalidInputError(f"offset must be finite waypoints of shape (B={B}, K>=2, D={D}), got {tuple(offset.shape)}")
        gap = torch.maximum((w[:, 0] - query.start).abs().amax(), (w[:, -1] - query.goal).abs().amax())
        if gap > 1e-3 * (1 + float(query.start.abs().max())):
            raise InvalidInputError(f"offset waypoints must run from start to goal (off by {float(gap):.3g})")
        return w, notes, none_cut
    if offset not in OFFSETS:
        raise InvalidInputError(f"offset must be one of {OFFSETS} or a waypoint tensor, got {offset!r}")
    robot = query.robot
    if offset == "auto":
        offset = "search" if robot.mobile_base else "line"
    if offset == "line":
        return None, notes, none_cut
    if not robot.mobile_base:
        raise InvalidInputError("offset='search' needs a mobile base; use offset='line' or pass waypoints")
    from .offset import grid_route

    d = occupancy_map.dim
    start, goal = query.start, query.goal
    route, found, why = grid_route(route_grid(occupancy_map, query, grid_cell, route_clearance), start[:, :d], goal[:, :d])
    u = torch.linspace(0, 1, route.shape[1], dtype=start.dtype, device=start.device).view(1, -1, 1)
    rest = start[:, None, d:] + u * (goal - start)[:, None, d:]  # the other coordinates: linear
    w = torch.cat([route.to(start), rest], -1)
    w[:, 0], w[:, -1] = start, goal
    return w, why, ~found


def finish(
    occupancy_map: OccupancyMap,
    query: Query,
    waypoints: torch.Tensor,
    *,
    samples: torch.Tensor,
    iterations: torch.Tensor,
    map_queries: int,
    path: torch.nn.Module | None = None,
    failures: list[str] | None = None,
    notes: list[str] | None = None,
    history: list[torch.Tensor] | None = None,
    accepted: list[torch.Tensor] | None = None,
    rejected: list[torch.Tensor] | None = None,
    check: DenseCheck | None = None,
    certified: torch.Tensor | None = None,
    collision: torch.Tensor | None = None,
    status: torch.Tensor | None = None,
) -> PlanResult:
    """Judge ``waypoints (B, K, D)`` (body points at most :data:`~torchsgfp.safety.WAYPOINT_STEP_M`
    apart) by :meth:`ValidityChecker.path_verdict` and wrap everything into a :class:`PlanResult`.

    ``success[b]`` is true only when the query was valid (``query.failures[b] == ""``), the planner
    reported no failure (``failures[b] == ""``) and the path passes the checker: finite, joining the
    query's start and goal, the dense check at or under ``p_safe``, the whole swept footprint
    certified at or under it, inside the joint limits (paths leaving them by at most
    :data:`~torchsgfp.safety.LIMIT_TOLERANCE` are first clamped onto them, and every verdict is on
    the clamped path) and never in contact with itself (the rules of :func:`torchsgfp.plan`);
    otherwise ``reason[b]`` says every reason why not, after the planner's ``notes[b]`` (e.g. "no
    grid route found"). ``check``: a dense check of these waypoints already made; ``certified
    (B,)``: paths whose footprint along these waypoints is already certified; ``collision (B,)``:
    their self-collision sweep depth, if already computed along with ``check``. ``status (B,)``: the
    planner's own :class:`~torchsgfp.result.PlanStatus` per query (``SUCCESS`` where it has none),
    reported where the query fails, before the checks' (``CUT_OFF``, ``STUCK``,
    ``ITERATION_LIMIT``); needed for every query with a ``failures`` entry. ``PlanResult.status``
    follows the precedence of :class:`~torchsgfp.result.PlanStatus`.
    """
    B = query.batch_size
    failures = [", ".join(f for f in pair if f) for pair in zip(query.failures or [""] * B, failures or [""] * B)]
    query.clock.start("checks")
    planned = torch.tensor([not f for f in failures], device=waypoints.device)
    verdict = ValidityChecker(occupancy_map, query.robot, query.p_safe).path_verdict(
        waypoints, query.start, query.goal, planned=planned, check=check, certified=certified, collision=collision)
    query.clock.stop()
    status = _status(query, failures, status, verdict.success, verdict.status)
    reason = []
    for b in range(B):
        problems = [failures[b]] if failures[b] else list(verdict.problems[b])
        if problems and notes and notes[b] and notes[b] not in problems[0]:
            problems.insert(0, notes[b])
        reason.append("; ".join(problems))
    success, waypoints, occ, check = verdict.success, verdict.waypoints, verdict.max_occupancy, verdict.check
    return PlanResult(
        success=success.cpu(),
        path=path,
        waypoints=waypoints,
        max_occupancy=occ,
        length=path_length(waypoints),
        samples=samples.cpu().long(),
        iterations=iterations.cpu().long(),
        map_queries=int(map_queries + check.map_queries),
        time_s=time.perf_counter() - query.t0,
        p_safe=query.p_safe,
        reason=reason,
        history=torch.stack(history) if history else None,
        accepted=accepted or [],
        rejected=rejected or [],
        status=status,
        timings=dict(query.clock.seconds),
    )


def _status(query: Query, failures: list[str], planner: torch.Tensor | None, success: torch.Tensor,
            checks: torch.Tensor) -> torch.Tensor:
    """``(B,)`` long :class:`PlanStatus` on the host: the first of the query's validation, the
    ``planner``'s own verdict and the ``checks``' (:attr:`~torchsgfp.safety.PathVerdict.status`),
    ``SUCCESS`` where ``success``. Raises ``ValueError`` for a ``failures`` entry without a status."""
    B = query.batch_size
    zero = torch.zeros(B, dtype=torch.long)
    given = [zero if query.status is None else query.status.cpu().long(),
             zero if planner is None else planner.cpu().long()]
    out = zero.clone()
    for code in reversed(given + [checks.cpu().long()]):
        out = torch.where(code != 0, code, out)  # the earliest non-SUCCESS wins
    out = torch.where(success.cpu(), 0, out)
    unexplained = [b for b, f in enumerate(failures) if f and int(out[b]) == PlanStatus.SUCCESS]
    if unexplained:
        raise ValueError(f"finish(): queries {unexplained} failed ({failures[unexplained[0]]!r}) without a status")
    return out
