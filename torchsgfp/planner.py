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

from . import rng, validate
from .errors import InvalidInputError
from .features import FeatureMap
from .maps.base import OccupancyMap
from .maps.compiled import compiled
from .maps.observed import unknown_view
from .loop import RESTARTS, STUCK_REFUSALS, STUCK_TESTS, Loop, _quantised, _read_times, compiled_sample_costs
from .optim import RobbinsMonro, smoothing_metric_inverse
from .path import KernelPath, time_features
from .offset import ROUTE_CLEARANCE_M, ROUTE_MARGIN_M, route_free, safe_smooth_route
from .problem import Query, finish, offset_waypoints, prepare_query, route_grid
from .result import PlanResult, PlanStatus
from .robots.base import Robot
from .safety import path_length
from .grad_mode import with_own_autograd

ROUTE_WINDOW_M = 3.0  # metres: a searched route is averaged over up to this much of its length where that stays
#                      free (safe_smooth_route) before it is fitted
RESTART_WINDOW_M = 1.0  # ... and over up to this much for a restart (a wide window may round a corner into a wall)
FEATURE_REACH_M = 24.0  # metres of a mobile base's route that ``num_features`` time features cover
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
    reads = _quantised((2 * path_length(smooth[..., :d]) / cell).ceil().long().clamp(min=smooth.shape[1]))
    with torch.no_grad():
        rows = torch.nonzero(~unplanned & free(smooth).all(-1)).flatten()  # a host read, before any iteration
        while len(rows):
            probe = KernelPath(query.start[rows], query.goal[rows], list(maps), scale[rows])
            probe.fit_offset(smooth[rows])
            left = torch.zeros_like(rows, dtype=torch.bool)
            for mine, times in _read_times(reads[rows], query.start.dtype):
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
    reads = _quantised((2 * path_length(waypoints[..., : grid.origin.numel()]) / grid.cell).ceil().long()
                       .clamp(min=waypoints.shape[1]))
    rows = torch.arange(route.shape[0], device=route.device)[~keep[:, 0, 0]]
    for k in range(1, widen + 1):
        if len(rows) == 0:
            return
        with torch.no_grad():
            left = torch.zeros_like(rows, dtype=torch.bool)
            for mine, times in _read_times(reads[rows], path.start.dtype):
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


def _options(samples_per_iteration, max_iterations, check_every, tolerance, smoothness, lr, metric_inverse,
             num_features):
    """Validate plan()'s numeric options (``p_safe`` is the query's: :func:`prepare_query`); returns
    them as plain numbers and a schedule."""
    samples_per_iteration = validate.integer(samples_per_iteration, "samples_per_iteration", ge=1)
    max_iterations = validate.integer(max_iterations, "max_iterations", ge=1)
    check_every = validate.integer(check_every, "check_every", ge=1)
    tolerance = validate.real(tolerance, "tolerance", gt=0)
    smoothness = validate.real(smoothness, "smoothness", ge=0)
    lr = lr if isinstance(lr, RobbinsMonro) else RobbinsMonro(validate.real(lr, "lr", gt=0))
    if metric_inverse is not None:
        if not isinstance(metric_inverse, torch.Tensor) or metric_inverse.shape != (num_features, num_features):
            shape = tuple(metric_inverse.shape) if isinstance(metric_inverse, torch.Tensor) else type(metric_inverse).__name__
            raise InvalidInputError(f"metric_inverse must be ({num_features}, {num_features}) (the path's "
                                    f"features kept), got {shape}")
    return samples_per_iteration, max_iterations, check_every, tolerance, smoothness, lr


@with_own_autograd
def plan(
    occupancy_map: OccupancyMap,
    start,
    goal,
    robot: Robot | None = None,
    *,
    seed=0,
    p_safe: float = 0.45,
    unknown: str = "blocked",
    clearance: float = 0.0,
    offset: str | torch.Tensor = "auto",
    features: str = "nystroem",
    num_features: int = 64,
    lengthscale: float = 0.05,
    samples_per_iteration: int = 20,
    lr: RobbinsMonro | float = RobbinsMonro(0.01, tau=50.0, kappa=0.6),
    smoothness: float = 1e-3,
    metric_inverse: torch.Tensor | None = None,
    step_smoothing: float | None = None,
    max_iterations: int = 500,
    check_every: int = 3,
    tolerance: float = 0.05,
    grid_cell: float | None = None,
    route_clearance: float = ROUTE_CLEARANCE_M,
    feature_reach: float | None = FEATURE_REACH_M,
    progress: bool = False,
    record_samples: bool = False,
    compile: bool = False,
    check_offset: bool = False,
    min_waypoints: int = 256,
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
        unknown: ``"blocked"`` (default): space the map's data did not observe reads unknown (0.5,
            above the default ``p_safe``) to the verdict, so no path through it succeeds (a map from
            a log, :class:`~torchsgfp.maps.ObservedMap`); ``"free"``: the verdict ignores where the
            data reached and judges the Hilbert map's occupancy alone (the behaviour before
            observed space; exploration plans in maps being built with ``OptimisticMap`` instead).
        clearance: metres beyond the robot's footprint (>= 0, default 0): a success keeps the robot
            grown by ``clearance`` (:meth:`~torchsgfp.Robot.inflated`) safe: its start and goal, its
            dense check and its footprint certificate; the path is planned for the grown robot.
        offset: ``"search"`` (fit ``xi0`` to a shortest route on a coarse grid of the map, averaged
            over up to :data:`ROUTE_WINDOW_M` of its length where that stays on the grid's free
            cells (:func:`~torchsgfp.offset.safe_smooth_route`) to drop the grid's staircase, then pushed
            out to :data:`~torchsgfp.offset.ROUTE_MARGIN_M` from obstacles where there is room; a restart fits
            it averaged over up to :data:`RESTART_WINDOW_M`; mobile bases only, whose first
            ``d`` coordinates are their position), ``"line"`` (straight line
            in configuration space), ``"auto"`` (default: search for mobile bases, line for arms), or
            waypoints ``(B, K, D)`` of your own (a warm start, e.g. a network's proposal).
        features, num_features, lengthscale: the path's time features (lengthscale in path time), for
            a mobile base's route of up to ``feature_reach`` metres.
        feature_reach: metres of offset route that ``num_features`` features cover: a query whose
            route is longer gets ``2^s`` times as many, of lengthscale ``lengthscale / 2^s``, for the
            least ``s`` (at most :data:`MAX_FEATURE_SCALE`) that makes them reach, so that the
            features per metre do not thin out on long routes. Chosen from each query's own route,
            so queries stay independent; a route whose offset, so fitted, would leave the free space
            (a one-cell aisle's corner) gets the next scale until it does not (:func:`fitted_scales`).
            ``None`` (and arms, and a given ``metric_inverse``): the same features for every query.
        smoothness: ``lambda``, weight of the dynamics gradient ``-xi''``; a query of feature scale ``s``
            (``feature_reach``) uses ``lambda / 4^s``: its path is ``2^s`` times as long in the same path time.
        metric_inverse: ``M^{-1}`` over the features kept (``(M, M)``, ``M = path.num_features``);
            default ``(I + step_smoothing R)^{-1}`` per feature scale, ``R`` the features' roughness
            Gram (:func:`~torchsgfp.optim.smoothing_metric_inverse`).
        step_smoothing: how strongly each step is smoothed when no ``metric_inverse`` is given: a
            sample's gradient is a bump around its time, and the sum of such bumps makes the path
            wiggle; the metric damps the bending part of each step and keeps the broad moves. 0: the
            identity, the paper's plain step; default :data:`STEP_SMOOTHING` for mobile bases, 0 for
            arms (whose few broad features, ``lengthscale`` 0.2 in :data:`~torchsgfp.arm_offset.ARM_OPTIONS`,
            need their bending moves to get around obstacles). A path restarted as stuck takes plain
            steps: a tight doorway may need the sharp moves the metric damps.
        max_iterations, check_every, tolerance: the convergence test.
        grid_cell: cell of the coarse grid for ``offset="search"`` (metres; default 0.1 in 2D, 0.25 in 3D).
        route_clearance: metres past the robot's radius within which the searched route pays for
            nearing obstacles (keeping it to corridor middles); 0 for the shortest route.
        record_samples: keep every sample's position for pictures (``accepted``/``rejected``);
            off by default, since it costs memory in proportion to batch x samples.
        compile: run the per-iteration step (the samples' surrogate costs through path, robot and
            map, and their backward: :func:`compiled_sample_costs`) and the map's occupancy query
            (:func:`torchsgfp.maps.compiled`) under ``torch.compile``, with dynamic shapes: compiled
            once per process, no recompiles across iterations, batch sizes or calls. Pays off for
            long runs and large batches; the first call compiles (tens of seconds on a CPU).
        check_offset: dense-check every path once before the first iteration: one whose offset
            (pulled inside the joint limits) already passes the dense check, the self-collision
            sweep and the footprint certificate returns as it is, after 0 iterations (arms: a clear
            straight line, or ``via_offset``'s route, is often safe as drawn); the others iterate
            as usual.
        min_waypoints: the dense checks read each path at this many evenly spaced times, and more
            where a body point would move over 5 cm between them (:func:`sample_path`): the waypoints
            that the dense check, the self-collision sweep, the certificate and the result use.
            Arms take fewer (``ARM_OPTIONS``): each waypoint costs all their body points three times.

    Returns:
        :class:`~torchsgfp.PlanResult`; ``success[b]`` only when the dense check of path ``b`` is at or
        under ``p_safe`` and its whole swept footprint is certified so (:mod:`torchsgfp.certify`).
        Waypoints that leave the joint limits by at most
        :data:`~torchsgfp.safety.LIMIT_TOLERANCE` (1e-3 rad or m) are clamped onto them before
        every check, so a returned path lies inside the limits exactly; one that leaves them by
        more fails.

    Raises:
        InvalidInputError: malformed arguments. InvalidQueryError: a single query whose start or goal
        is off the map, in an obstacle or outside joint limits.
    """
    occupancy_map = unknown_view(occupancy_map, unknown)
    query = prepare_query(occupancy_map, start, goal, robot, p_safe, clearance)
    seeds = rng.query_seeds(seed, query.batch_size, query.start.device)
    query.clock.start("route")  # the offset: search, smoothing and fit (a restart's offset: in the loop's time)
    waypoints, notes, cut_off = offset_waypoints(occupancy_map, query, offset, grid_cell, route_clearance)
    if feature_reach is not None:
        feature_reach = validate.real(feature_reach, "feature_reach", gt=0)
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
    N, max_iterations, check_every, tolerance, smoothness, lr = _options(
        samples_per_iteration, max_iterations, check_every, tolerance, smoothness, lr, metric_inverse,
        path.num_features)
    step_smoothing = (STEP_SMOOTHING if query.robot.mobile_base else 0.0) if step_smoothing is None else validate.real(
        step_smoothing, "step_smoothing", ge=0)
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
    loop = Loop(compiled(occupancy_map) if compile else occupancy_map, query, path, seeds, N, lr, smoothness,
                 metrics, plain_restarts, fallback, compiled_sample_costs(occupancy_map) if compile else None)
    if not isinstance(check_offset, bool):
        raise InvalidInputError(f"check_offset must be True or False, got {check_offset!r}")
    loop.min_waypoints = validate.integer(min_waypoints, "min_waypoints", ge=2)
    with query.clock.stage("optimisation"):  # its dense checks and certificates count as "checks"
        history = loop.run(~unplanned & ~still, max_iterations, check_every, tolerance, progress, record_samples,
                           check_offset)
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
