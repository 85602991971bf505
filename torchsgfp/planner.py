"""``plan()``: the paper's Algorithm 1, batched over queries, every query on its own.

Each query has its own random stream (:mod:`torchsgfp.rng`, keyed by its seed and its own iteration
count), its own step-size schedule, its own convergence test and its own dense check, so its plan
is the same alone or at any position of any batch. The loop runs ``check_every`` iterations without
looking at the host, then tests convergence (the one synchronisation per cycle) and compacts the
working set to the queries still optimising.
"""
from __future__ import annotations

import copy
import functools
import weakref

import torch
import torch.fx.experimental._config
from tqdm.auto import tqdm

from . import rng, validate
from .certify import certify_path
from .check import WAYPOINT_STEP_M, DenseCheck, dense_check, interpolate, path_length, subdivision
from .errors import InvalidInputError
from .features import FeatureMap
from .invariant import aligned
from .maps.base import OccupancyMap
from .maps.compiled import compiled
from .maps.observed import unknown_view
from .objective import surrogate_cost
from .optim import RobbinsMonro, functional_step, safe_gradient, smoothing_metric_inverse
from .path import KernelPath, time_features
from .offset import ROUTE_CLEARANCE_M, ROUTE_MARGIN_M, route_free, safe_smooth_route
from .problem import Query, finish, offset_waypoints, prepare_query, route_grid, self_collision_depth
from .result import PlanResult, PlanStatus
from .robots.base import Robot
from .witness import Witnesses
from .grad_mode import with_own_autograd

CHECK_TIMES = 128  # times at which the convergence test reads each path
STUCK_TESTS = 20  # a path above p_safe whose max occupancy has not fallen for this many tests stops
STUCK_IMPROVEMENT = 1e-3  # ... by more than this
STUCK_REFUSALS = 20  # ... or whose footprint certificate refused it this many times with no progress in its bound
RESTARTS = 2  # a stuck path starts again from its offset (fresh samples, fresh step schedule) this many times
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


TIMES_QUANTUM = 256  # paths read at own times come in groups of multiples of this many (fit_route, sample_path):
#                     a group is evaluated together, its features once where its times are shared
READ_ROWS = 128  # fit_route reads this many rows at a time: (rows, reads, features) stays bounded


def _quantised(count: torch.Tensor) -> torch.Tensor:
    """Counts ``(R,)`` (long) rounded up to multiples of :data:`TIMES_QUANTUM`."""
    return (count + TIMES_QUANTUM - 1) // TIMES_QUANTUM * TIMES_QUANTUM


def _by_count(count: torch.Tensor):
    """``(n, mine)`` for each distinct value ``n`` of ``count (R,)`` and the positions holding it (one host read)."""
    for n in torch.unique(count).tolist():
        yield n, torch.nonzero(count == n).flatten()


def _read_times(reads: torch.Tensor, dtype: torch.dtype):
    """``(mine, times (N,))`` for rows needing ``reads (R,)`` (multiples of :data:`TIMES_QUANTUM`) reads:
    the rows ``mine`` (indices into ``reads``, at most :data:`READ_ROWS`) with the same count share
    ``N = count + 1`` evenly spaced times in ``[0, 1]`` (``dtype``), so their features are evaluated once."""
    for n, rows in _by_count(reads):
        for mine in rows.split(READ_ROWS):
            yield mine, torch.arange(n + 1, device=reads.device, dtype=dtype) / n


def sample_path(path: KernelPath, robot: Robot, step: float, rows: torch.Tensor | None = None,
                base: int = 256, refinements: int = 2) -> torch.Tensor:
    """Configurations along paths ``rows`` (default all) close enough that no body point moves more
    than ``step``: ``(R, K, D)``, each path on its own time grid (shorter grids padded with the goal).

    Path time is subdivided where the body moves fast, and checked again ``refinements`` times.
    Configurations at ``t = 0`` and ``t = 1`` are the start and goal themselves: the path meets them
    up to float rounding, which many iterations can grow past the end tolerance of
    :func:`~torchsgfp.problem.finish`.
    """
    with torch.no_grad():
        R = path.batch_size if rows is None else len(rows)
        grid = torch.linspace(0, 1, base, dtype=path.start.dtype, device=path.start.device)
        q = path(grid, rows=rows)  # shared times: the features are evaluated once for all paths
        t = grid.expand(R, -1)
        for _ in range(refinements):
            move = robot.body_moves(q)
            segment, frac, _ = subdivision(move, step * 0.9)
            if segment.shape[1] == t.shape[1]:
                break
            # a row that needs no more points keeps its times and configurations, as it would alone
            done = (torch.ceil(move / (step * 0.9)) <= 1).all(-1)  # (R,): subdivision's own piece count, 1 each
            pad = segment.shape[1] - t.shape[1]
            kept_t, kept_q = torch.nn.functional.pad(t, (0, pad), value=1.0), torch.cat([q, q[:, -1:].expand(-1, pad, -1)], 1)
            t = torch.where(done.unsqueeze(-1), kept_t, interpolate(t.unsqueeze(-1), segment, frac).squeeze(-1))
            q = torch.where(done.view(-1, 1, 1), kept_q, _path_by_length(path, t, rows))
        start, goal = (path.start, path.goal) if rows is None else (path.start[rows], path.goal[rows])
        q = torch.where((t == 0).unsqueeze(-1), start.unsqueeze(1), q)
        return torch.where((t == 1).unsqueeze(-1), goal.unsqueeze(1), q)


def _path_by_length(path: KernelPath, t: torch.Tensor, rows: torch.Tensor | None) -> torch.Tensor:
    """``path(t, rows=rows)`` for own times ``t (R, K)`` per path, each row ending in ``t = 1`` and padded
    with it: rows of about the same length (in :data:`TIMES_QUANTUM` steps) are evaluated together up
    to their own end, so a batch's short paths do not pay for its longest; the padding is the goal
    (one host read of the lengths)."""
    rows = torch.arange(path.batch_size, device=t.device) if rows is None else rows
    length = _quantised((t < 1).sum(-1) + 1).clamp(max=t.shape[1])
    out = path.goal[rows].unsqueeze(1).expand(-1, t.shape[1], -1).clone()
    for n, mine in _by_count(length):
        out[mine, :n] = path(t[mine, :n], rows=rows[mine])
    return out


def sample_costs(occupancy_map: OccupancyMap, path: KernelPath, robot: Robot, t: torch.Tensor, smoothness: float,
                 rows: torch.Tensor, weight: torch.Tensor, scale: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """One iteration's samples (:func:`~torchsgfp.objective.surrogate_cost` at times ``t (R, N)`` of
    paths ``rows``, all of feature ``scale``, with weights ``weight``): ``cost (R, N, U)``,
    ``occupancy (R, N, U)``, body ``points (R, N, U, d)``."""
    s = surrogate_cost(path, occupancy_map, robot, t, smoothness, rows=rows, weight=weight, scale=scale)
    return s.cost, s.occupancy, s.points


_COMPILED_COSTS: "weakref.WeakKeyDictionary[OccupancyMap, object]" = weakref.WeakKeyDictionary()


def compiled_sample_costs(occupancy_map: OccupancyMap):
    """:func:`sample_costs` on ``occupancy_map`` under ``torch.compile`` (dynamic shapes; autograd
    runs through the compiled graph), built once per map and kept for the life of the process.

    Path, robot and weights are arguments. torch.compile would take the sizes of a module's buffers
    as fixed (a new plan's path of another batch size would compile again); here they are dynamic
    like any other input. One graph serves every iteration and call of the same kind: single
    queries, or batches, per feature scale.
    """
    if occupancy_map not in _COMPILED_COSTS:
        _COMPILED_COSTS[occupancy_map] = torch.compile(functools.partial(sample_costs, occupancy_map), dynamic=True)
    step = _COMPILED_COSTS[occupancy_map]

    def call(path, robot, t, smoothness, rows, weight, scale):
        if len(rows) == 1 < path.batch_size:  # a size of 1 is specialised: the last path of a batch goes twice
            return tuple(x[:1] for x in call(path, robot, t.repeat(2, 1), smoothness, rows.repeat(2),
                                             weight.repeat(2, 1, 1), scale))
        # no duck sizing either: the working set's rows would be guarded equal to the batch's path size
        with torch._dynamo.config.patch(force_parameter_static_shapes=False,
                                        force_nn_module_property_static_shapes=False), \
                torch.fx.experimental._config.patch(use_duck_shape=False):
            return step(path, robot, t, smoothness, rows.clone(), weight, scale)  # rows: not a view (its base is guarded)
    return call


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
        :data:`~torchsgfp.problem.LIMIT_TOLERANCE` (1e-3 rad or m) are clamped onto them before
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
    loop = _Loop(compiled(occupancy_map) if compile else occupancy_map, query, path, seeds, N, lr, smoothness,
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
    stuck = [STUCK_NOTE.format(n=n) if s else "" for n, s in zip(loop.n.tolist(), loop.stuck.tolist())]
    capped = (loop.n >= max_iterations) & ~loop.stuck & ~loop.passed()
    stuck = [LIMIT_NOTE.format(n=max_iterations) if c else s for s, c in zip(stuck, capped.tolist())]
    notes = ["; ".join(x for x in pair if x) for pair in zip(notes, stuck)]
    status = torch.where(cut_off, PlanStatus.CUT_OFF, torch.where(
        loop.stuck, PlanStatus.STUCK, torch.where(capped, PlanStatus.ITERATION_LIMIT, PlanStatus.SUCCESS)))
    return finish(occupancy_map, query, waypoints, samples=loop.n * loop.samples, iterations=loop.n, certified=loop.certified,
                  collision=loop.collision,
                  map_queries=loop.queries, path=path, failures=failures, notes=notes, history=history,
                  accepted=accepted, rejected=rejected, check=final, status=status)


class _Loop:
    """The state of one ``plan()`` call's iterations: per query, its iteration count and its last test."""

    def __init__(self, occupancy_map: OccupancyMap, query: Query, path: KernelPath, seeds: torch.Tensor,
                 samples: int, lr: RobbinsMonro, smoothness: float, metrics: torch.Tensor | None,
                 plain_restarts: bool, fallback=None, costs=None):
        self.map, self.query, self.path, self.robot = occupancy_map, query, path, query.robot
        # (path, robot, t, smoothness, rows, weight, scale) -> (cost, occupancy, points): eager or compiled
        self.costs = costs or functools.partial(sample_costs, occupancy_map)
        self.seeds, self.lr, self.smoothness = seeds, lr, smoothness
        self.base_samples = samples  # per iteration at scale 0; 2^s times as many at scale s
        self.samples = samples * 2**path.scale  # (B,): as many per feature at every scale
        self.metrics = metrics  # (S, M, M) step metric per feature scale
        self.fallback = fallback  # rows (R,) -> (R, M, D) offset weights to restart from, or None: the first attempt's
        self.restart_offsets = torch.zeros_like(path.offset_weight)  # (B, M, D) fallback's, once asked for
        self.restart_ready = torch.zeros(query.batch_size, dtype=torch.bool, device=query.start.device)  # (B,)
        self.plain_restarts = plain_restarts  # a restarted path steps without the metric
        device, dtype = query.start.device, query.start.dtype
        self.n = torch.zeros(query.batch_size, dtype=torch.long, device=device)
        self.begun = torch.zeros_like(self.n)  # (B,) iteration at which the current attempt began
        self.restarts = torch.zeros_like(self.n)  # (B,) attempts abandoned as stuck
        self.check_t = torch.linspace(0, 1, CHECK_TIMES, dtype=dtype, device=device)
        self.queries = 0
        self.records: list[tuple[torch.Tensor, torch.Tensor, torch.Tensor]] = []  # (owner, centre, accepted) per sample
        self.dense_occ = torch.full_like(path.start[:, 0], float("nan"))  # (B,) last dense check; nan: none yet
        self.dense_where = path.start.new_zeros(query.batch_size, occupancy_map.dim)
        self.dense_complete = torch.ones_like(self.n, dtype=torch.bool)
        self.collision = torch.zeros_like(path.start[:, 0])  # (B,) last check's self-collision sweep depth
        self.checked: list[tuple[torch.Tensor, torch.Tensor]] = []  # (rows, their waypoints) per dense check
        self.stuck = torch.zeros_like(self.n, dtype=torch.bool)  # (B,) stopped for making no progress
        self.certified = torch.zeros_like(self.n, dtype=torch.bool)  # (B,) last check's footprint certified
        self.refused_best = torch.full_like(path.start[:, 0], float("inf"))  # (B,) lowest refused bound
        self.refused_stale = torch.zeros_like(self.n)  # (B,) refusals since that bound last fell
        self.certify = True  # until the map or robot turns out to have no bound
        self.witnesses = Witnesses(query.batch_size, occupancy_map.dim, path.start)  # where certificates refused
        self.min_waypoints = 256  # sample_path's base: plan()'s min_waypoints

    def passed(self) -> torch.Tensor:
        """``(B,)`` bool: the last dense check of each path passed (the sampled body points at or under
        ``p_safe``, no self-collision, the footprint certified where the map and robot offer a bound)."""
        return (self.dense_occ <= self.query.p_safe) & (self.collision <= 0) & (self.certified | (not self.certify))

    def dense(self, rows: torch.Tensor) -> torch.Tensor:
        """Dense-check paths ``rows (R,)``, each on its own waypoints, and keep waypoints and verdicts.
        Returns their ``(R,)`` largest occupancy."""
        with self.query.clock.stage("checks"):
            return self._dense(rows)

    def _dense(self, rows: torch.Tensor) -> torch.Tensor:
        waypoints = sample_path(self.path, self.robot, WAYPOINT_STEP_M, rows, base=self.min_waypoints)
        check = dense_check(self.map, self.robot, waypoints, step=WAYPOINT_STEP_M)
        self.queries += check.map_queries
        self.dense_occ[rows], self.dense_where[rows] = check.max_occupancy, check.worst_point
        self.dense_complete[rows] = check.complete
        self.checked.append((rows, waypoints))
        self.collision[rows] = self_collision_depth(self.robot, waypoints)
        colliding = self.collision[rows] > 0  # finish() would refuse it: keep going
        passed = (check.max_occupancy <= self.query.p_safe) & ~colliding
        self.certified[rows] = False
        which = torch.nonzero(passed).flatten()
        if self.certify and len(which):  # the sampled body points passed: does the whole footprint?
            try:
                cert = certify_path(self.map, self.robot, waypoints[which], self.query.p_safe)
            except NotImplementedError:  # no bound for this map or robot: finish() says so, once
                self.certify = False
                return check.max_occupancy
            self.certified[rows[which]] = cert.certified
            self.count_refusals(rows[which], cert.certified, cert.bound)
            refused = ~cert.certified
            self.witnesses.record(rows[which][refused], cert.where[refused])
            failed = colliding.clone()
            failed[which] = ~cert.certified
            return torch.where(failed, torch.ones_like(check.max_occupancy), check.max_occupancy)  # keep going
        return torch.where(colliding, torch.ones_like(check.max_occupancy), check.max_occupancy)

    def final_check(self, unplanned: torch.Tensor) -> tuple[torch.Tensor, DenseCheck]:
        """Every path's waypoints ``(B, K, D)`` (each padded with its goal) and dense check: a path keeps
        those of its last check; the others (never optimised) are checked now, except the ``unplanned
        (B,)`` ones (invalid or cut off: they fail whatever their placeholder path reads)."""
        pending = torch.isnan(self.dense_occ)
        checked = torch.nonzero(pending & ~unplanned).flatten()
        if len(checked):
            self.dense(checked)
        skipped = torch.nonzero(pending & unplanned).flatten()
        if len(skipped):
            self.checked.append((skipped, sample_path(self.path, self.robot, WAYPOINT_STEP_M, skipped, refinements=0)))
        K = max(w.shape[1] for _, w in self.checked)
        out = self.path.start.new_zeros(self.path.batch_size, K, self.path.dof)
        for rows, w in self.checked:  # one entry per dense check (a few per call), later ones win
            out[rows] = torch.cat([w, w[:, -1:].expand(-1, K - w.shape[1], -1)], 1)
        return out, DenseCheck(self.dense_occ, self.dense_where, K, 0, self.dense_complete)

    def iterate(self, rows: torch.Tensor, scale: int, live: torch.Tensor, record: bool,
                witnessed: torch.Tensor | None = None) -> None:
        """One iteration for paths ``rows (R,)``, all of feature ``scale``; rows with ``live`` false keep
        their path; ``witnessed`` (positions in ``rows``) are the paths with witnesses, pushed off
        them. No host sync."""
        path, n = self.path, self.n[rows]
        t = rng.uniform(self.seeds[rows], n, self.base_samples * 2**scale, path.start.dtype)  # (R, N)
        weight = path.weight.detach()[rows].requires_grad_(True)
        with torch.enable_grad():
            # lambda per scale: a path 2^s times as long has 4^s times the acceleration in path time, so that
            # the dynamics gradient pulls about as hard per metre as on a route within feature_reach
            cost, occupancy, points = self.costs(path, self.robot, t, self.smoothness / 4**scale, rows, weight, scale)
            (grad,), accepted = safe_gradient(cost, occupancy, self.query.p_safe, [weight])
            if witnessed is not None and len(witnessed):  # push footprints off the points their certificates refused
                q = path(t[witnessed], rows=rows[witnessed], weight=weight[witnessed], scale=scale)
                penalty = self.witnesses.penalty(self.robot, q, rows[witnessed])
                grad = grad + torch.autograd.grad(penalty, weight)[0]
        # each its own schedule (pow on one code path for every row: torchsgfp.invariant); 0 once stopped
        eta = aligned(self.lr, (n - self.begun[rows]).to(path.start.dtype)) * live
        with torch.no_grad():
            if self.metrics is not None:  # a stuck path's restart steps plainly: a tight doorway may need sharp moves
                smoothed = self.metrics[scale] @ grad
                grad = torch.where((self.restarts[rows] > 0).view(-1, 1, 1), grad, smoothed) if self.plain_restarts else smoothed
            path.weight[rows] = functional_step(weight.detach(), grad, eta)
            path.fix_boundary(rows)
            if self.robot.joint_limits is not None:  # the penalty alone lets obstacle gradients push past limits
                path.pull_inside(self.robot.joint_limits, self.check_t, rows=rows)
        self.n[rows] = n + live.long()
        self.queries += occupancy.numel()
        if record:  # boolean indexing synchronises: only when the caller asked for the trail
            self.records.append((rows[live].repeat_interleave(t.shape[1]), points.detach()[live].mean(-2).flatten(0, 1),
                                 accepted[live].all(-1).flatten()))

    def run(self, active: torch.Tensor, max_iterations: int, check_every: int, tolerance: float,
            progress: bool, record: bool, test_first: bool = False) -> list[torch.Tensor]:
        """Iterate the ``active (B,)`` queries until each has converged and passed its dense check or
        run ``max_iterations`` (``test_first``: dense-check them once before iterating; those that pass
        are done). Returns the history: ``(B,)`` max occupancy at 128 times per test."""
        path, p_safe, limits = self.path, self.query.p_safe, self.robot.joint_limits
        with torch.no_grad():
            anchor = path(self.check_t)  # (B, 128, D): configurations at the last test
        first = torch.nonzero(active).flatten() if test_first else active.new_zeros(0, dtype=torch.long)
        if len(first) and limits is not None:  # an offset fitted near a limit can overshoot it
            lo, hi = limits.to(anchor)
            over = first[((anchor[first] < lo) | (anchor[first] > hi)).flatten(1).any(-1)]
            if len(over):  # pulled inside, as every iteration's step is
                with torch.no_grad():
                    path.pull_inside(limits, self.check_t, rows=over)
                    anchor[over] = path(self.check_t, rows=over)
        worst = torch.ones_like(path.start[:, 0])
        best = torch.full_like(worst, float("inf"))  # lowest max occupancy seen at a test
        stale = torch.zeros_like(self.n)  # tests since it last fell by more than STUCK_IMPROVEMENT
        history = []
        bar = tqdm(total=max_iterations, desc="planning", disable=not progress, leave=False)
        active = active.clone()
        if len(first):  # the offset as drawn: the dense check and the certificate decide at once
            active[first] = self.dense(first) > p_safe
        while True:
            rows = torch.nonzero(active).flatten()  # the synchronisation of this cycle
            if len(rows) == 0:
                break
            for scale, group in self.by_scale(rows):
                witnessed = self.witnesses.among(group)  # a host read per cycle, once some path has one
                for _ in range(check_every):
                    self.iterate(group, scale, self.n[group] < max_iterations, record, witnessed)
            with torch.no_grad():
                q = path(self.check_t, rows=rows)  # (R, 128, D)
                worst[rows] = self.map.occupancy(self.robot(q)).amax(dim=(1, 2))
                moved = (q - anchor[rows]).norm(dim=-1).amax(-1)
                anchor[rows] = q
            self.queries += q.shape[0] * q.shape[1] * self.robot.num_body_points
            history.append(worst.clone())
            improved = worst[rows] < best[rows] - STUCK_IMPROVEMENT
            best[rows] = torch.minimum(best[rows], worst[rows])
            stale[rows] = torch.where(improved, 0, stale[rows] + 1)
            stuck = ((worst[rows] > p_safe) & (stale[rows] >= STUCK_TESTS)) | (self.refused_stale[rows] >= STUCK_REFUSALS)
            self.restart(rows, stuck & (self.restarts[rows] < RESTARTS) & (self.n[rows] < max_iterations), best, stale)
            self.stuck[rows] = stuck & (self.restarts[rows] >= RESTARTS)
            capped = (self.n[rows] >= max_iterations) | self.stuck[rows]
            stopped = ((worst[rows] <= p_safe) & (moved < tolerance)) | capped
            if progress:
                bar.n = int(self.n[rows].max())
                bar.set_postfix(max_occupancy=f"{float(worst[rows].max()):.3f}", active=len(rows))
            if bool(stopped.any()):
                done = rows[stopped]
                active[done] = (self.dense(done) > p_safe) & ~capped[stopped]  # missed a spot: keep going
        bar.close()
        return history

    def by_scale(self, rows: torch.Tensor) -> list[tuple[int, torch.Tensor]]:
        """``rows (R,)`` split by feature scale: ``[(scale, rows of that scale)]``, so that each group
        draws its own number of samples and evaluates only its own features (one host read of the
        counts when the path has several scales)."""
        if len(self.path.feature_maps) == 1:
            return [(0, rows)]
        scale = self.path.scale[rows]
        order = torch.argsort(scale, stable=True)
        counts = torch.bincount(scale, minlength=len(self.path.feature_maps)).tolist()
        return [(s, part) for s, part in enumerate(rows[order].split(counts)) if len(part)]

    def count_refusals(self, rows: torch.Tensor, certified: torch.Tensor, bound: torch.Tensor) -> None:
        """Track paths ``rows (R,)`` whose sampled points pass but whose footprint the certificate
        refuses (``certified (R,)``, failing ``bound (R,)``): a refusal whose bound did not fall by
        :data:`STUCK_IMPROVEMENT` counts towards :data:`STUCK_REFUSALS`; a certified path resets."""
        improved = bound < self.refused_best[rows] - STUCK_IMPROVEMENT
        self.refused_best[rows] = torch.where(certified, float("inf"), torch.minimum(self.refused_best[rows], bound))
        self.refused_stale[rows] = torch.where(certified | improved, 0, self.refused_stale[rows] + 1)

    def restart(self, rows: torch.Tensor, again: torch.Tensor, best: torch.Tensor, stale: torch.Tensor) -> None:
        """Put the paths ``rows[again]`` back on their offset (``W = 0``; a searched route smoothed
        over at most :data:`RESTART_WINDOW_M`) with a fresh step schedule and plain steps; their random stream goes on (the
        iteration count is kept), so the new attempt draws new samples. Masked, not indexed, except
        that a searched route's restart offset is made the first time a path needs it (one host read
        when some path restarts)."""
        with torch.no_grad():
            keep = (~again).to(self.path.weight.dtype).view(-1, 1, 1)
            self.path.weight[rows] = self.path.weight[rows] * keep
            if self.fallback is not None and bool(again.any()):  # a host read at the convergence test
                need = rows[again & ~self.restart_ready[rows]]
                if len(need):
                    self.restart_offsets[need] = self.fallback(need)
                    self.restart_ready[need] = True
                self.path.offset_weight[rows] = torch.where(again.view(-1, 1, 1), self.restart_offsets[rows],
                                                            self.path.offset_weight[rows])
            self.path.fix_boundary(rows)
        self.refused_stale[rows] = torch.where(again, 0, self.refused_stale[rows])
        self.refused_best[rows] = torch.where(again, float("inf"), self.refused_best[rows])
        self.begun[rows] = torch.where(again, self.n[rows], self.begun[rows])
        self.restarts[rows] += again.long()
        stale[rows] = torch.where(again, 0, stale[rows])
        best[rows] = torch.where(again, float("inf"), best[rows])

    def trail(self, batch: int) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
        """Per query, the workspace centres of its accepted and of its rejected samples: ``(B,)`` lists."""
        if not self.records:
            empty = [self.path.start.new_zeros(0, self.map.dim) for _ in range(batch)]
            return empty, list(empty)
        owner, centres, ok = (torch.cat(part) for part in zip(*self.records))
        order = torch.argsort(owner * 2 + (~ok).long(), stable=True)  # by query, accepted first
        counts = torch.bincount(owner * 2 + (~ok).long(), minlength=2 * batch).tolist()
        parts = centres[order].split(counts)
        return list(parts[0::2]), list(parts[1::2])


__all__ = ["plan", "sample_path", "sample_costs", "compiled_sample_costs", "feature_scales"]
