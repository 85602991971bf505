"""``plan()``: the paper's Algorithm 1, batched over queries, every query on its own.

Each query has its own random stream (:mod:`torchsgfp.rng`, keyed by its seed and its own iteration
count), its own step-size schedule, its own convergence test and its own dense check, so its plan
is the same alone or at any position of any batch. This module validates the query, finds and fits
the offset path; the iterations are :mod:`torchsgfp.loop`'s.
"""
from __future__ import annotations

import copy
import functools

import torch

from . import rng
from .arm_offset import via_routes
from .errors import InvalidInputError
from .features import FeatureMap
from .maps.base import OccupancyMap
from .maps.compiled import compiled
from .maps.observed import unknown_view
from .loop import RESTARTS, STUCK_REFUSALS, STUCK_TESTS, Loop, quantised_reads, read_times, compiled_sample_costs
from .optim import smoothing_metric_inverse
from .path import KernelPath, time_features
from .offset import ROUTE_CLEARANCE_M, ROUTE_MARGIN_M, route_free, safe_smooth_route
from .options import PlanOptions, plan_options
from .problem import Query, finish, offset_waypoints, prepare_query, route_grid
from .result import PlanResult, PlanStatus
from .robots.base import Robot
from .safety import path_length
from .grad_mode import with_own_autograd

ROUTE_WINDOW_M = 3.0  # metres: a searched route is averaged over up to this much of its length where that stays
#                      free (safe_smooth_route) before it is fitted
RESTART_WINDOW_M = 1.0  # ... and over up to this much for a restart (a wide window may round a corner into a wall)
MAX_FEATURE_SCALE = 4  # a longer route gets 2, 4, ... up to 2^4 times as many, their lengthscale shrunk alike
STEP_SMOOTHING = 8.0  # the default strength of a mobile base's step smoothing metric (smoothing_metric_inverse)
STUCK_NOTE = (f"stopped after {{n}} iterations: the path's max occupancy stayed above p_safe with no progress "
              f"over {STUCK_TESTS} convergence tests, or its footprint certificate refused it {STUCK_REFUSALS} times "
              f"with no progress, {RESTARTS + 1} times (restarted from the offset)")
LIMIT_NOTE = "stopped at the iteration limit ({n}) before the path passed its checks"


def fitted_scales(query: Query, smooth: torch.Tensor, free, cell: float, scale: torch.Tensor,
                  unplanned: torch.Tensor, kind: tuple) -> torch.Tensor:
    """Each query's feature scale ``(B,)``, raised from ``scale`` until the offset fitted to its
    smoothed route ``smooth (B, n, D)`` stays in the ``free`` space (read every half ``cell`` of the
    route), up to :data:`MAX_FEATURE_SCALE`: features too broad for a route's turns (a one-cell
    aisle's corners) fit it through the walls beside it, however short the route. Only rows whose
    route is free and whose fit leaves it pay for a finer fit; ``unplanned (B,)`` rows keep theirs.
    ``kind``: :func:`scaled_time_features`' arguments but the number of scales."""
    d = query.robot.workspace_dim
    maps = scaled_time_features(kind[0], kind[1], kind[2], MAX_FEATURE_SCALE + 1, *kind[3:])
    scale = scale.clone()
    reads = quantised_reads((2 * path_length(smooth[..., :d]) / cell).ceil().long().clamp(min=smooth.shape[1]))
    with torch.no_grad():
        rows = torch.nonzero(~unplanned & free(smooth).all(-1)).flatten()  # a host read, before any iteration
        while len(rows):
            probe = KernelPath(query.start[rows], query.goal[rows], list(maps), scale[rows])
            probe.fit_offset(smooth[rows])
            left = torch.zeros_like(rows, dtype=torch.bool)
            for mine, times in read_times(reads[rows], query.start.dtype):
                left[mine] = ~free(probe(times, rows=mine)).all(-1)
            rows = rows[left & (scale[rows] < MAX_FEATURE_SCALE)]
            scale[rows] += 1
    return scale


def fit_route(path: KernelPath, route: torch.Tensor, free, grid, keep: torch.Tensor, widen: int = 2,
              search=None, smooth: torch.Tensor | None = None) -> None:
    """Fit ``path``'s offset to searched routes ``route (B, K, D)``, smoothed and pushed off the walls
    (:func:`~torchsgfp.offset.safe_smooth_route`); ``keep (B, 1, 1)`` bool rows get their start throughout.

    The time features follow a route only as tightly as their lengthscale allows: a hairpin round
    the end of a thin wall (a maze's) is fitted through the wall, where every sample is rejected and
    the path cannot move out. Rows whose fitted offset leaves the grid's ``free`` space where their
    route does not are widened and fitted again, up to ``widen`` times: their route is pushed out to
    ``2^k`` times the margin at the ``k``-th widening, and, given ``search`` (``(rows (R,), k) ->
    routes (R, K', D)``), searched again first with a penalty band ``2^k`` times as wide, so that it
    turns round the wall's end in a wider arc. Only those rows pay. ``smooth``: the routes already
    smoothed so (default: smoothed here)."""
    waypoints = safe_smooth_route(route, free, ROUTE_WINDOW_M, clearance=grid.clearance) if smooth is None else smooth
    path.fit_offset(torch.where(keep, waypoints[:, :1], waypoints))
    # each fitted offset is read at least every half cell of its own route, so that it cannot step over a one-cell wall
    reads = quantised_reads((2 * path_length(waypoints[..., : grid.origin.numel()]) / grid.cell).ceil().long()
                       .clamp(min=waypoints.shape[1]))
    rows = torch.arange(route.shape[0], device=route.device)[~keep[:, 0, 0]]
    for k in range(1, widen + 1):
        if len(rows) == 0:
            return
        with torch.no_grad():
            left = torch.zeros_like(rows, dtype=torch.bool)
            for mine, times in read_times(reads[rows], path.start.dtype):
                left[mine] = ~free(path(times, rows=rows[mine])).all(-1)
            cut = left & free(waypoints[rows]).all(-1)
        rows = rows[cut]  # host reads per widening, outside any iteration loop
        if len(rows) == 0:
            return
        wider = route[rows] if search is None else search(rows, k)
        waypoints[rows] = safe_smooth_route(wider, free, ROUTE_WINDOW_M, clearance=grid.clearance,
                                            margin=ROUTE_MARGIN_M * 2**k)
        with torch.no_grad():
            path.offset_weight[rows] = path.offset_weight_for(waypoints[rows], rows=rows)
        path.fix_boundary(rows)


def feature_scales(query: Query, waypoints: torch.Tensor | None, reach: float | None,
                   unplanned: torch.Tensor) -> torch.Tensor:
    """Each query's time-feature scale ``s`` ``(B,)``: the least with its offset route's length (in
    the map's coordinates, mobile bases only) at most ``reach * 2^s``, capped at
    :data:`MAX_FEATURE_SCALE`; 0 for all when ``reach`` is None, for arms, for the straight line and
    for the ``unplanned (B,)`` queries (invalid or cut off: their route means nothing)."""
    scale = torch.zeros(query.batch_size, dtype=torch.long, device=query.start.device)
    if reach is None or waypoints is None or not query.robot.mobile_base:
        return scale
    d = query.robot.workspace_dim
    length = torch.nan_to_num(path_length(waypoints[..., :d]), nan=0.0)
    need = torch.ceil(torch.log2((length / reach).clamp(min=1.0))).clamp(0, MAX_FEATURE_SCALE)
    return torch.where(unplanned, 0, need.long())


@functools.lru_cache(maxsize=32)
def scaled_time_features(kind: str, num_features: int, lengthscale: float, scales: int, dtype: torch.dtype,
                         device: torch.device) -> tuple[FeatureMap, ...]:
    """The time features of scales ``0 .. scales - 1`` (``num_features * 2^s`` of lengthscale
    ``lengthscale / 2^s``, each drawn from a generator seeded ``s``), built once per process: Nystroem
    features eigendecompose their ``(C, C)`` kernel matrix (about 1 s at 1,024 centres). Shared: a
    caller takes copies (``plan()`` deep-copies them into each path)."""
    return tuple(time_features(kind, num_features * 2**s, lengthscale / 2**s,
                               torch.Generator(device=device).manual_seed(s), dtype) for s in range(scales))


@functools.lru_cache(maxsize=32)
def step_metrics(kind: str, num_features: int, lengthscale: float, scales: int, dtype: torch.dtype,
                 device: torch.device, strength: float) -> torch.Tensor:
    """``(I + strength R_s)^{-1}`` per scale of :func:`scaled_time_features` (``(S, M, M)``,
    :func:`~torchsgfp.optim.smoothing_metric_inverse`), built once per process. Read only."""
    maps = scaled_time_features(kind, num_features, lengthscale, scales, dtype, device)
    zero = torch.zeros(1, 1, dtype=dtype, device=device)
    return smoothing_metric_inverse(KernelPath(zero, zero, list(maps)).roughness(), strength)


def _check_metric(metric_inverse: torch.Tensor | None, num_features: int) -> None:
    """``metric_inverse`` must be ``None`` or ``(M, M)``, ``M`` the path's features kept."""
    if metric_inverse is not None and metric_inverse.shape != (num_features, num_features):
        raise InvalidInputError(f"metric_inverse must be ({num_features}, {num_features}) (the path's "
                                f"features kept), got {tuple(metric_inverse.shape)}")


@with_own_autograd
def plan(
    occupancy_map: OccupancyMap,
    start,
    goal,
    robot: Robot | None = None,
    options: PlanOptions | None = None,
    *,
    seed=0,
    **overrides,
) -> PlanResult:
    """Plan ``B`` paths from ``start`` to ``goal`` by stochastic functional-gradient descent.

    Each iteration draws ``samples_per_iteration`` times ``t ~ U[0, 1]`` per path, evaluates the
    occupancy at every body point of ``xi(t)``, rejects samples above ``p_safe``, updates the path
    weights (Robbins-Monro steps ``lr``) and restores the boundary conditions. Every ``check_every``
    iterations the largest occupancy of each path at 128 times is recorded (``history``); a path stops
    when that is at or under ``p_safe`` and no configuration at those times moved more than
    ``tolerance`` (configuration units: metres for a base) since the last test. A path whose largest
    occupancy stays above ``p_safe`` without progress for :data:`STUCK_TESTS` tests, or whose footprint
    certificate refuses it :data:`STUCK_REFUSALS` times with no progress in its bound, starts again
    from its offset, with fresh samples and a fresh step schedule, up to :data:`RESTARTS` times, then
    stops. A dense check and the footprint certificate then decide success; a path they refuse goes
    back to optimising while iterations remain, each refusal's point kept as a witness that pushes
    the path's footprint away from it (:mod:`torchsgfp.witness`). Only
    paths still optimising cost map queries.

    Queries are independent: each has its own random stream (``seed``, and its own iteration count),
    its own schedule and its own convergence, so a query's plan is the same alone or in any batch.
    In a batch, a query whose start or goal is invalid (off the map, unsafe for a sampled body point
    or for the whole footprint, outside the joint limits)
    or that the coarse search proves cut off comes back ``success=False`` with its ``reason`` and the
    others are planned; a single invalid query raises :class:`InvalidQueryError`. ``start == goal``
    gives a zero-length path. The caller's tensors and modules are left as they were: gradients are
    taken with respect to the planner's own path weights only.

    Args:
        occupancy_map: any :class:`~torchsgfp.maps.OccupancyMap` (Hilbert map, grid, ...).
        start, goal: configurations ``(D,)`` or ``(B, D)`` (metres / radians).
        robot: configurations -> body points; default a disc of radius 0.2 m in 2D maps, a point in 3D.
        seed: an integer for every query, or ``B`` integers (one stream per query); the same seed
            gives the same plan.
        options: a :class:`~torchsgfp.PlanOptions` (every setting, with units); default
            :meth:`PlanOptions.for_robot(robot) <torchsgfp.PlanOptions.for_robot>`, the preset the
            benchmarks report (a mobile base's, or an arm's).
        overrides: fields of :class:`~torchsgfp.PlanOptions` to change for this call
            (``plan(m, a, b, p_safe=0.4)`` is ``plan(m, a, b, options=PlanOptions.for_robot(None).replace(p_safe=0.4))``).

    Returns:
        :class:`~torchsgfp.PlanResult`; ``success[b]`` only when the dense check of path ``b`` is at or
        under ``p_safe`` and its whole swept footprint is certified so (:mod:`torchsgfp.certify`).
        Waypoints that leave the joint limits by at most
        :data:`~torchsgfp.safety.LIMIT_TOLERANCE` (1e-3 rad or m) are clamped onto them before
        every check, so a returned path lies inside the limits exactly; one that leaves them by
        more fails.

    Raises:
        InvalidInputError: malformed arguments, a bad option value or an unknown option (naming it).
        InvalidQueryError: a single query whose start or goal
        is off the map, in an obstacle or outside joint limits.
    """
    options = plan_options(robot, options, overrides)
    occupancy_map = unknown_view(occupancy_map, options.unknown)
    query = prepare_query(occupancy_map, start, goal, robot, options.p_safe, options.clearance)
    seeds = rng.query_seeds(seed, query.batch_size, query.start.device)
    query.clock.start("route")  # the offset: search, smoothing and fit (a restart's offset: in the loop's time)
    offset, grid_cell, route_clearance = options.offset, options.grid_cell, options.route_clearance
    if isinstance(offset, str) and (offset == "via" or offset == "auto" and not query.robot.mobile_base):
        if query.robot.mobile_base:
            raise InvalidInputError("offset='via' is for arms; use 'search' or 'line' for a mobile base")
        offset = via_routes(occupancy_map, query, seeds)
    waypoints, notes, cut_off = offset_waypoints(occupancy_map, query, offset, grid_cell, route_clearance)
    features, num_features, lengthscale = options.features, options.num_features, options.lengthscale
    metric_inverse, feature_reach = options.metric_inverse, options.feature_reach
    unplanned = cut_off | ~query.valid  # (B,): these get a placeholder path (start throughout), scale 0
    reach = None if metric_inverse is not None else feature_reach
    scale = feature_scales(query, waypoints, reach, unplanned)
    searched = waypoints is not None and isinstance(offset, str)
    if searched:  # the search's own grid (cached) and the free space its routes keep to
        grid = route_grid(occupancy_map, query, grid_cell, route_clearance)
        free = route_free(grid, occupancy_map, query.robot, query.p_safe)
        smooth = safe_smooth_route(waypoints, free, ROUTE_WINDOW_M, clearance=grid.clearance)
        if reach is not None and query.robot.mobile_base:
            scale = fitted_scales(query, smooth, free, grid.cell, scale, unplanned,
                                  (features, num_features, lengthscale, query.start.dtype, query.start.device))
    kind = (features, num_features, lengthscale, int(scale.max()) + 1, query.start.dtype, query.start.device)
    path = KernelPath(query.start, query.goal, copy.deepcopy(scaled_time_features(*kind)), scale)  # one host read
    _check_metric(metric_inverse, path.num_features)
    N, max_iterations, lr = options.samples_per_iteration, options.max_iterations, options.lr
    step_smoothing = options.step_smoothing
    if step_smoothing is None:
        step_smoothing = STEP_SMOOTHING if query.robot.mobile_base else 0.0
    metrics = (metric_inverse.to(query.start)[None] if metric_inverse is not None  # (S, M, M) per scale, or None
               else step_metrics(*kind, step_smoothing) if step_smoothing > 0 else None)
    plain_restarts = metric_inverse is None  # the smoothing metric is for first attempts only
    fallback = None  # rows (R,) -> the offset weights (R, M, D) they restart from, when not the first attempt's
    if waypoints is not None:
        keep = unplanned[:, None, None]  # their placeholder path: the start throughout
        if searched:  # a searched route: fit it smoothed; a restart gets it smoothed less
            route = waypoints

            def fallback(rows: torch.Tensor) -> torch.Tensor:  # only for the paths that restart: most never do
                restart = safe_smooth_route(route[rows], free, RESTART_WINDOW_M, clearance=grid.clearance)
                return path.offset_weight_for(torch.where(keep[rows], restart[:, :1], restart), rows=rows)

            def search(rows: torch.Tensor, k: int) -> torch.Tensor:  # fit_route's wider routes, for the few it widens
                band = (ROUTE_CLEARANCE_M if route_clearance is None else route_clearance) * 2**k
                sub = Query(query.start[rows], query.goal[rows], query.robot, query.p_safe, query.t0)
                return offset_waypoints(occupancy_map, sub, "search", grid_cell, band)[0]

            fit_route(path, route, free, grid, keep, search=search, smooth=smooth)
        else:
            path.fit_offset(torch.where(keep, waypoints[:, :1], waypoints))
    still = (query.start == query.goal).all(-1)
    if still.any():  # a query that goes nowhere: a path that stays put, nothing to optimise
        path.offset_weight[still] = 0.0
        path.fix_boundary()
    query.clock.stop()
    compile, record_samples = options.compile, options.record_samples
    loop = Loop(compiled(occupancy_map) if compile else occupancy_map, query, path, seeds, N, lr, options.smoothness,
                metrics, plain_restarts, fallback, compiled_sample_costs(occupancy_map) if compile else None)
    loop.min_waypoints = options.min_waypoints
    with query.clock.stage("optimisation"):  # its dense checks and certificates count as "checks"
        history = loop.run(~unplanned & ~still, max_iterations, options.check_every, options.tolerance,
                           options.progress, record_samples, options.check_offset)
    with query.clock.stage("checks"):
        waypoints, final = loop.final_check(unplanned)
    accepted, rejected = loop.trail(query.batch_size) if record_samples else ([], [])
    failures = [why if cut else "" for why, cut in zip(notes, cut_off.tolist())]
    state = loop.state
    stuck = [STUCK_NOTE.format(n=n) if s else "" for n, s in zip(state.n.tolist(), state.stuck.tolist())]
    capped = (state.n >= max_iterations) & ~state.stuck & ~loop.passed()
    stuck = [LIMIT_NOTE.format(n=max_iterations) if c else s for s, c in zip(stuck, capped.tolist())]
    notes = ["; ".join(x for x in pair if x) for pair in zip(notes, stuck)]
    status = torch.where(cut_off, PlanStatus.CUT_OFF, torch.where(
        state.stuck, PlanStatus.STUCK, torch.where(capped, PlanStatus.ITERATION_LIMIT, PlanStatus.SUCCESS)))
    return finish(occupancy_map, query, waypoints, samples=state.n * loop.samples, iterations=state.n, certified=state.certified,
                  collision=state.collision,
                  map_queries=loop.queries, path=path, failures=failures, notes=notes, history=history,
                  accepted=accepted, rejected=rejected, check=final, status=status)


__all__ = ["plan", "feature_scales"]
