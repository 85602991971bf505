"""The iterations of :func:`torchsgfp.plan`: Algorithm 1's loop, every query on its own.

:class:`Loop` runs ``check_every`` iterations without looking at the host, then tests
convergence (the one synchronisation per cycle) and compacts the working set to the queries still
optimising; a converged path is dense-checked and certified (:class:`~torchsgfp.safety.ValidityChecker`),
and goes on optimising when refused, its refusal kept as a witness. A path stuck without progress
restarts from its offset. Per-query state is a :class:`LoopState`.
"""
from __future__ import annotations

import functools
import weakref
from dataclasses import dataclass

import torch
import torch.fx.experimental._config
from tqdm.auto import tqdm

from . import rng
from .invariant import aligned
from .maps.base import OccupancyMap
from .objective import surrogate_cost
from .optim import RobbinsMonro, functional_step, safe_gradient
from .path import KernelPath
from .problem import Query
from .robots.base import Robot
from .safety import WAYPOINT_STEP_M, DenseCheck, ValidityChecker, Witnesses
from .safety.dense import interpolate, subdivision

CHECK_TIMES = 128  # times at which the convergence test reads each path
STUCK_TESTS = 20  # a path above p_safe whose max occupancy has not fallen for this many tests stops
STUCK_IMPROVEMENT = 1e-3  # ... by more than this
STUCK_REFUSALS = 20  # ... or whose footprint certificate refused it this many times with no progress in its bound
RESTARTS = 2  # a stuck path starts again from its offset (fresh samples, fresh step schedule) this many times


TIMES_QUANTUM = 256  # paths read at own times come in groups of multiples of this many (fit_route, sample_path):
#                     a group is evaluated together, its features once where its times are shared
READ_ROWS = 128  # fit_route reads this many rows at a time: (rows, reads, features) stays bounded


def quantised_reads(count: torch.Tensor) -> torch.Tensor:
    """Counts ``(R,)`` (long) rounded up to multiples of :data:`TIMES_QUANTUM`."""
    return (count + TIMES_QUANTUM - 1) // TIMES_QUANTUM * TIMES_QUANTUM


def _by_count(count: torch.Tensor):
    """``(n, mine)`` for each distinct value ``n`` of ``count (R,)`` and the positions holding it (one host read)."""
    for n in torch.unique(count).tolist():
        yield n, torch.nonzero(count == n).flatten()


def read_times(reads: torch.Tensor, dtype: torch.dtype):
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
    length = quantised_reads((t < 1).sum(-1) + 1).clamp(max=t.shape[1])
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


@dataclass
class LoopState:
    """What :class:`Loop` keeps per query (``B`` rows), on the queries' device."""

    n: torch.Tensor  # (B,) long: iterations run
    begun: torch.Tensor  # (B,) long: the iteration at which the current attempt began
    restarts: torch.Tensor  # (B,) long: attempts abandoned as stuck
    restart_offsets: torch.Tensor  # (B, M, D) the offset weights a restart fits (once asked for)
    restart_ready: torch.Tensor  # (B,) bool: restart_offsets made
    dense_occ: torch.Tensor  # (B,) the last dense check's largest occupancy; NaN: none yet
    dense_where: torch.Tensor  # (B, d) metres: where it was read
    dense_complete: torch.Tensor  # (B,) bool: the last dense check met its step
    collision: torch.Tensor  # (B,) metres: the last check's self-collision sweep depth
    stuck: torch.Tensor  # (B,) bool: stopped for making no progress
    certified: torch.Tensor  # (B,) bool: the last check's footprint certified
    refused_best: torch.Tensor  # (B,) the lowest bound at which the certificate refused the path
    refused_stale: torch.Tensor  # (B,) long: refusals since that bound last fell

    @classmethod
    def start(cls, path: KernelPath, dim: int) -> "LoopState":
        """The state before the first iteration of ``path``'s ``B`` queries in a ``dim``-D map."""
        n = torch.zeros(path.batch_size, dtype=torch.long, device=path.start.device)
        never = torch.zeros_like(n, dtype=torch.bool)
        return cls(n=n, begun=torch.zeros_like(n), restarts=torch.zeros_like(n),
                   restart_offsets=torch.zeros_like(path.offset_weight), restart_ready=never.clone(),
                   dense_occ=torch.full_like(path.start[:, 0], float("nan")),
                   dense_where=path.start.new_zeros(path.batch_size, dim), dense_complete=~never,
                   collision=torch.zeros_like(path.start[:, 0]), stuck=never.clone(), certified=never.clone(),
                   refused_best=torch.full_like(path.start[:, 0], float("inf")), refused_stale=torch.zeros_like(n))


class Loop:
    """One ``plan()`` call's iterations: the settings, the map queries counted, the dense checks'
    waypoints, and the per-query :class:`LoopState`."""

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
        self.plain_restarts = plain_restarts  # a restarted path steps without the metric
        device, dtype = query.start.device, query.start.dtype
        self.state = LoopState.start(path, occupancy_map.dim)
        self.check_t = torch.linspace(0, 1, CHECK_TIMES, dtype=dtype, device=device)
        self.queries = 0
        self.records: list[tuple[torch.Tensor, torch.Tensor, torch.Tensor]] = []  # (owner, centre, accepted) per sample
        self.checked: list[tuple[torch.Tensor, torch.Tensor]] = []  # (rows, their waypoints) per dense check
        self.checker = ValidityChecker(occupancy_map, query.robot, query.p_safe)
        self.certify = self.checker.certifiable  # the map and robot offer a bound: certify passing paths
        self.witnesses = Witnesses(query.batch_size, occupancy_map.dim, path.start)  # where certificates refused
        self.min_waypoints = 256  # sample_path's base: plan()'s min_waypoints

    def passed(self) -> torch.Tensor:
        """``(B,)`` bool: the last dense check of each path passed (the sampled body points at or under
        ``p_safe``, no self-collision, the footprint certified where the map and robot offer a bound)."""
        return (self.state.dense_occ <= self.query.p_safe) & (self.state.collision <= 0) & (self.state.certified | (not self.certify))

    def dense(self, rows: torch.Tensor) -> torch.Tensor:
        """Dense-check paths ``rows (R,)``, each on its own waypoints, and keep waypoints and verdicts.
        Returns their ``(R,)`` largest occupancy."""
        with self.query.clock.stage("checks"):
            return self._dense(rows)

    def _dense(self, rows: torch.Tensor) -> torch.Tensor:
        waypoints = sample_path(self.path, self.robot, WAYPOINT_STEP_M, rows, base=self.min_waypoints)
        sweep = self.checker.sweep(waypoints)
        check = sweep.check
        self.queries += check.map_queries
        self.state.dense_occ[rows], self.state.dense_where[rows] = check.max_occupancy, check.worst_point
        self.state.dense_complete[rows] = check.complete
        self.checked.append((rows, waypoints))
        self.state.collision[rows] = sweep.collision
        colliding = self.state.collision[rows] > 0  # finish() would refuse it: keep going
        self.state.certified[rows] = False
        if sweep.certificate is not None:  # the sampled body points passed: did the whole footprint?
            which, cert = sweep.tried, sweep.certificate
            self.state.certified[rows[which]] = cert.certified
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
        pending = torch.isnan(self.state.dense_occ)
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
        return out, DenseCheck(self.state.dense_occ, self.state.dense_where, K, 0, self.state.dense_complete)

    def iterate(self, rows: torch.Tensor, scale: int, live: torch.Tensor, record: bool,
                witnessed: torch.Tensor | None = None) -> None:
        """One iteration for paths ``rows (R,)``, all of feature ``scale``; rows with ``live`` false keep
        their path; ``witnessed`` (positions in ``rows``) are the paths with witnesses, pushed off
        them. No host sync."""
        path, n = self.path, self.state.n[rows]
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
        eta = aligned(self.lr, (n - self.state.begun[rows]).to(path.start.dtype)) * live
        with torch.no_grad():
            if self.metrics is not None:  # a stuck path's restart steps plainly: a tight doorway may need sharp moves
                smoothed = self.metrics[scale] @ grad
                grad = torch.where((self.state.restarts[rows] > 0).view(-1, 1, 1), grad, smoothed) if self.plain_restarts else smoothed
            path.weight[rows] = functional_step(weight.detach(), grad, eta)
            path.fix_boundary(rows)
            if self.robot.joint_limits is not None:  # the penalty alone lets obstacle gradients push past limits
                path.pull_inside(self.robot.joint_limits, self.check_t, rows=rows)
        self.state.n[rows] = n + live.long()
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
        stale = torch.zeros_like(self.state.n)  # tests since it last fell by more than STUCK_IMPROVEMENT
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
                    self.iterate(group, scale, self.state.n[group] < max_iterations, record, witnessed)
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
            stuck = ((worst[rows] > p_safe) & (stale[rows] >= STUCK_TESTS)) | (self.state.refused_stale[rows] >= STUCK_REFUSALS)
            self.restart(rows, stuck & (self.state.restarts[rows] < RESTARTS) & (self.state.n[rows] < max_iterations), best, stale)
            self.state.stuck[rows] = stuck & (self.state.restarts[rows] >= RESTARTS)
            capped = (self.state.n[rows] >= max_iterations) | self.state.stuck[rows]
            stopped = ((worst[rows] <= p_safe) & (moved < tolerance)) | capped
            if progress:
                bar.n = int(self.state.n[rows].max())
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
        improved = bound < self.state.refused_best[rows] - STUCK_IMPROVEMENT
        self.state.refused_best[rows] = torch.where(certified, float("inf"), torch.minimum(self.state.refused_best[rows], bound))
        self.state.refused_stale[rows] = torch.where(certified | improved, 0, self.state.refused_stale[rows] + 1)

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
                need = rows[again & ~self.state.restart_ready[rows]]
                if len(need):
                    self.state.restart_offsets[need] = self.fallback(need)
                    self.state.restart_ready[need] = True
                self.path.offset_weight[rows] = torch.where(again.view(-1, 1, 1), self.state.restart_offsets[rows],
                                                            self.path.offset_weight[rows])
            self.path.fix_boundary(rows)
        self.state.refused_stale[rows] = torch.where(again, 0, self.state.refused_stale[rows])
        self.state.refused_best[rows] = torch.where(again, float("inf"), self.state.refused_best[rows])
        self.state.begun[rows] = torch.where(again, self.state.n[rows], self.state.begun[rows])
        self.state.restarts[rows] += again.long()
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


__all__ = ["Loop", "LoopState", "sample_path", "sample_costs", "compiled_sample_costs"]
