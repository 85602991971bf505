"""A planning problem: validated queries in, a checked :class:`PlanResult` out.

As in OMPL, the problem (start, goal, robot, validity threshold) is kept apart from the planners:
:func:`prepare_query` validates a batch of queries once for every planner, :func:`offset_waypoints`
gives the shared starting path, and :func:`finish` is the one place where success is decided
(the dense check at or under ``p_safe``, inside the joint limits, joining start and goal).
"""
from __future__ import annotations

import copy
import time
from dataclasses import dataclass, field

import torch

from .certify import certify_path, footprint_verdict
from .check import WAYPOINT_STEP_M, DenseCheck, dense_check, path_length
from . import validate
from .errors import InvalidInputError, InvalidQueryError
from .maps.base import OccupancyMap, check_points
from .objective import limit_excess
from .result import PlanResult, PlanStatus
from .robots.base import DiscRobot, PointRobot, Robot
from .timing import StageClock

LIMIT_TOLERANCE = 1e-3  # rad or m: waypoints leaving a joint limit by at most this are clamped onto it (finish)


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


def standing_footprint(occupancy_map: OccupancyMap, robot: Robot, q: torch.Tensor, p_safe: float,
                       rows: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Certify the robot's whole footprint at configurations ``q (B, D)`` (:func:`certify_path` of a
    path that stays put), for ``rows (B,)`` bool (default all): ``certified (B,)`` (true for the
    other rows, and for every row when the map or robot offers no bound), ``bound (B,)`` and
    ``where (B, d)`` of a failure. The sampled body points can all read under ``p_safe`` while the
    whole body does not: a one-cell obstacle between two rim points of a disc."""
    certified = torch.ones(q.shape[0], dtype=torch.bool, device=q.device)
    bound = q.new_zeros(q.shape[0])
    where = q.new_zeros(q.shape[0], occupancy_map.dim)
    rows = certified if rows is None else rows
    try:
        with torch.no_grad():  # first each body ball's bound as a whole: most configurations pass here
            centres, radii = robot.footprint_balls(q)  # (B, S, d), (S,)
            whole = occupancy_map.occupancy_bound(centres, radii.to(centres).expand(centres.shape[:-1])).amax(-1)
    except NotImplementedError:  # no bound: the planner's own certificate says so at the end
        return certified, bound, where
    pick = torch.nonzero(rows & (whole > p_safe)).flatten()  # a host read: validation, not a loop
    if len(pick):  # branch and bound for the rest
        cert = certify_path(occupancy_map, robot, q[pick].unsqueeze(1).expand(-1, 2, -1), p_safe)
        certified[pick], bound[pick], where[pick] = cert.certified, cert.bound.to(bound), cert.where.to(where)
    return certified, bound, where


def query_problems(occupancy_map: OccupancyMap, robot: Robot, q: torch.Tensor, name: str | list[str],
                   p_safe: float) -> list[str]:
    """Why each configuration of ``q (B, D)`` cannot be a start or goal: ``(B,)`` strings, "" when it can
    (:func:`query_verdicts`' prose)."""
    return query_verdicts(occupancy_map, robot, q, name, p_safe)[0]


def query_verdicts(occupancy_map: OccupancyMap, robot: Robot, q: torch.Tensor, name: str | list[str],
                   p_safe: float) -> tuple[list[str], list[bool]]:
    """Why each configuration of ``q (B, D)`` cannot be a start or goal: ``(B,)`` strings, "" when it
    can, and ``(B,)`` whether that is because it is outside the joint limits.

    Outside the joint limits, a body point off the map, a body point above ``p_safe``, the robot in
    contact with itself, or the whole footprint not certified at or under ``p_safe``
    (:func:`standing_footprint`: no path from or to it could be). ``name`` labels the configurations (``name`` for one, ``name[b]`` in a batch), or
    is a list of ``B`` labels. Checked for the whole batch at once; one host transfer of the verdicts.
    """
    B = q.shape[0]
    labels = list(name) if not isinstance(name, str) else [name] if B == 1 else [f"{name}[{b}]" for b in range(B)]
    with torch.no_grad():
        body = robot(q)  # (B, U, d)
        inside = occupancy_map.contains(body).all(-1)
        occ = occupancy_map.verdict_occupancy(body).amax(-1)
        excess = limit_excess(q, robot.joint_limits)  # (B, D)
        depth = robot.self_collision(q)  # (B,) metres of self-penetration, or None (a rigid base)
        depth = torch.zeros_like(occ) if depth is None else depth.to(occ)
    off_limits = excess.amax(-1) > 1e-9
    sampled_ok = ~off_limits & inside & (occ <= p_safe) & (depth <= 0)
    certified, bound, spot = standing_footprint(occupancy_map, robot, q, p_safe, sampled_ok)
    if bool(certified.all()) and bool(sampled_ok.all()):
        return [""] * B, [False] * B
    lo_hi = robot.joint_limits.tolist() if robot.joint_limits is not None else None
    joint = (excess > 1e-9).to(torch.int8).argmax(-1).tolist()
    off_limits, inside, occ, values = off_limits.tolist(), inside.tolist(), occ.tolist(), q.tolist()
    depth = depth.tolist()
    certified, bound, spot = certified.tolist(), bound.tolist(), spot.tolist()
    problems = []
    for b, label in enumerate(labels):
        where = [round(v, 4) for v in values[b]]
        if off_limits[b]:
            j = joint[b]
            problems.append(f"{label} violates the joint limits of joint {j}: {values[b][j]:.4g} not in "
                            f"[{lo_hi[0][j]:.4g}, {lo_hi[1][j]:.4g}]")
        elif not inside[b]:
            problems.append(f"{label} {where} lies outside the map (bounds {occupancy_map.bounds().tolist()})")
        elif occ[b] > p_safe:
            problems.append(f"{label} {where} is not safe: occupancy {occ[b]:.3f} > p_safe {p_safe}")
        elif depth[b] > 0:
            problems.append(f"{label} {where} is not safe: the robot collides with itself ({depth[b]:.3g} m deep)")
        elif not certified[b]:
            problems.append(f"{label} {where} is not safe for the robot's whole footprint: occupancy bound "
                            f"{bound[b]:.3f} > p_safe {p_safe} at {[round(v, 3) for v in spot[b]]} (its sampled "
                            f"body points read {occ[b]:.3f} at most)")
        else:
            problems.append("")
    return problems, off_limits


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
    """Dense-check ``waypoints (B, K, D)`` (body points at most :data:`~torchsgfp.check.WAYPOINT_STEP_M`
    apart) and wrap everything into a :class:`PlanResult`.

    ``success[b]`` is true only when the query was valid (``query.failures[b] == ""``), the planner
    reported no failure (``failures[b] == ""``), the waypoints are finite, they start and end at the
    query's start and goal, the dense check stays at or under ``p_safe``, the whole swept footprint
    is certified at or under it (:func:`torchsgfp.certify.footprint_verdict`), no waypoint leaves the joint
    limits (paths leaving them by at most :data:`LIMIT_TOLERANCE` are first clamped onto them, and every
    verdict is on the clamped path: :func:`clamp_to_limits`) and the robot never collides with itself
    (the rules of :func:`torchsgfp.plan`); otherwise
    ``reason[b]`` says every reason why not, after the planner's ``notes[b]`` (e.g. "no grid route
    found"). ``check``: a dense check of these waypoints already made; ``certified (B,)``: paths whose
    footprint along these waypoints is already certified (:func:`torchsgfp.certify.certify_path`);
    ``collision (B,)``: their self-collision sweep depth (:func:`self_collision_depth`), if already
    computed along with ``check``. ``status (B,)``: the planner's own
    :class:`~torchsgfp.result.PlanStatus` per query (``SUCCESS`` where it has none), reported where
    the query fails, before the checks' (``CUT_OFF``, ``STUCK``, ``ITERATION_LIMIT``); needed for
    every query with a ``failures`` entry. ``PlanResult.status`` follows the precedence of
    :class:`~torchsgfp.result.PlanStatus`. The verdicts are computed for
    the whole batch at once; only the reason strings are assembled per query, on the host.
    """
    waypoints = waypoints.detach()
    B = query.batch_size
    waypoints, clamped = clamp_to_limits(waypoints, query.robot.joint_limits)
    if bool(clamped.any()):  # the verdicts made before the clamp were for another path
        check = collision = None
        certified = None if certified is None else certified & ~clamped.to(certified.device)
    failures = [", ".join(f for f in pair if f) for pair in zip(query.failures or [""] * B, failures or [""] * B)]
    query.clock.start("checks")
    finite = torch.isfinite(waypoints).all(-1).all(-1)
    safe_wp = torch.where(finite.view(-1, 1, 1), waypoints, query.start.unsqueeze(1).expand_as(waypoints))
    if check is None or not bool(finite.all()):
        check, collision = dense_check(occupancy_map, query.robot, safe_wp, step=WAYPOINT_STEP_M), None
    complete = torch.as_tensor(check.complete, device=waypoints.device).expand(B)
    occ = torch.where(finite, check.max_occupancy, torch.full_like(check.max_occupancy, float("nan")))
    # the ends are solved for in the path's dtype: allow its rounding (32 ulp), at least 1e-6 relative
    tol = max(1e-6, 32 * torch.finfo(waypoints.dtype).eps)
    scale = tol * (1 + torch.maximum(query.start.abs(), query.goal.abs()).amax(-1))
    ends_ok = ((waypoints[:, 0] - query.start).abs().amax(-1) <= scale) & (
        (waypoints[:, -1] - query.goal).abs().amax(-1) <= scale
    )
    excess = limit_excess(safe_wp, query.robot.joint_limits).amax(dim=(1, 2))
    if collision is None:
        collision = self_collision_depth(query.robot, safe_wp)  # (B,) metres, 0 when free
    planned = torch.tensor([not f for f in failures], device=waypoints.device)
    success = planned & finite & complete & ends_ok & (occ <= query.p_safe) & (excess <= 0) & (collision <= 0)
    known = torch.zeros_like(success) if certified is None else certified.to(success.device) & finite
    verdict, uncertified = footprint_verdict(occupancy_map, query.robot, safe_wp, query.p_safe, success & ~known)
    success = success & (verdict | known)
    query.clock.stop()
    status = _status(query, failures, status, success, [
        (~(finite & complete & ends_ok), PlanStatus.DIVERGED), (~(occ <= query.p_safe), PlanStatus.UNSAFE),
        (excess > 0, PlanStatus.OUTSIDE_LIMITS), (collision > 0, PlanStatus.SELF_COLLISION),
        (~(verdict | known), PlanStatus.UNCERTIFIED)])
    flags = torch.stack([finite, complete, ends_ok, occ <= query.p_safe, excess <= 0, collision <= 0], -1)
    flags, occ_l, excess_l, depth_l = flags.tolist(), occ.tolist(), excess.tolist(), collision.tolist()
    where_l = check.worst_point.tolist()
    reason = []
    for b in range(B):
        is_finite, is_complete, joins, safe, inside, free = flags[b]
        problems = [failures[b]] if failures[b] else []
        if problems:  # not planned: the checks of its placeholder path say nothing more
            pass
        elif not is_finite:
            problems.append("path contains NaN or inf")
        elif not is_complete:
            problems.append("the path moves too far to check densely (it has diverged)")
        elif not joins:
            problems.append("path does not join the start and goal")
        else:
            if not safe:
                where = [round(v, 3) for v in where_l[b]]
                problems.append(f"dense check: max occupancy {occ_l[b]:.3f} > p_safe {query.p_safe} at {where}")
            if not inside:
                problems.append(f"the path leaves the joint limits by up to {excess_l[b]:.4g}")
            if not free:
                problems.append(f"the robot collides with itself, or its sweep cannot be certified free of it "
                                f"(penetration up to {depth_l[b]:.3g} m)")
        if uncertified[b]:
            problems.append(uncertified[b])
        if problems and notes and notes[b] and notes[b] not in problems[0]:
            problems.insert(0, notes[b])
        reason.append("; ".join(problems))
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
            checks: list[tuple[torch.Tensor, PlanStatus]]) -> torch.Tensor:
    """``(B,)`` long :class:`PlanStatus` on the host: the first of the query's validation, the
    ``planner``'s own verdict and the failed ``checks`` (``(failed (B,) bool, status)`` in order),
    ``SUCCESS`` where ``success``. Raises ``ValueError`` for a ``failures`` entry without a status."""
    B = query.batch_size
    zero = torch.zeros(B, dtype=torch.long)
    given = [zero if query.status is None else query.status.cpu().long(),
             zero if planner is None else planner.cpu().long()]
    out = zero.clone()
    for code in reversed(given + [torch.where(failed.cpu(), int(s), 0) for failed, s in checks]):
        out = torch.where(code != 0, code, out)  # the earliest non-SUCCESS wins
    out = torch.where(success.cpu(), 0, out)
    unexplained = [b for b, f in enumerate(failures) if f and int(out[b]) == PlanStatus.SUCCESS]
    if unexplained:
        raise ValueError(f"finish(): queries {unexplained} failed ({failures[unexplained[0]]!r}) without a status")
    return out


def clamp_to_limits(waypoints: torch.Tensor, joint_limits: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor]:
    """``waypoints (B, K, D)`` with the paths that leave ``joint_limits (2, D)`` by at most
    :data:`LIMIT_TOLERANCE` clamped onto them, and which paths were clamped ``(B,)`` bool; paths
    that leave them by more (or hold NaN) are returned unchanged."""
    if joint_limits is None:
        return waypoints, torch.zeros(waypoints.shape[0], dtype=torch.bool, device=waypoints.device)
    excess = limit_excess(waypoints, joint_limits).amax(dim=(1, 2))
    near = (excess > 0) & (excess <= LIMIT_TOLERANCE)
    if not bool(near.any()):
        return waypoints, near
    lo, hi = joint_limits.to(waypoints)
    return torch.where(near.view(-1, 1, 1), torch.minimum(torch.maximum(waypoints, lo), hi), waypoints), near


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
