"""Warm replanning on a map that grows while the robot drives.

The map planned on is usually an :class:`~torchsgfp.maps.OptimisticMap` (space no data came
near reads ``p_unknown``, below ``p_safe``: a route may be planned through it).

- :class:`Replanner`: keeps its path between calls. :meth:`Replanner.replan` re-anchors the path
  at the robot's configuration, continues optimising it for a few iterations (the time budget),
  and falls back to a fresh coarse-grid search when the warm path does not come out safe. A fresh
  plan has a time budget of its own per call: one that runs out of it goes on at the next call
  (the robot meanwhile drives what is safe of the old path). After a fresh plan fails, the next
  ones wait (a doubling number of calls); when the search keeps proving the goal cut off on the
  known map, it gives up with that reason.
- :func:`safe_prefix`: how far along a path the robot may drive, judged on the map itself
  (unknown space reads 0.5, above ``p_safe``) by :meth:`ValidityChecker.safe_prefix`: what the
  robot executes is never the optimism.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import torch

from .errors import InvalidInputError
from .maps.base import OccupancyMap
from .offset import coarse_grid, grid_route, robot_radius
from .optim import RobbinsMonro
from .options import PlanOptions, plan_options
from .path import resample_by_arc_length
from .planner import plan
from .problem import default_robot
from .result import PlanResult, PlanStatus
from .robots.base import Robot
from .safety import WAYPOINT_STEP_M, ValidityChecker, path_length, standing_footprint


def reanchor(waypoints: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
    """The rest of the path ``waypoints (K, D)`` from its point nearest ``q (D,)``, starting at ``q``."""
    nearest = int((waypoints - q).norm(dim=-1).argmin())
    return torch.cat([q.unsqueeze(0), waypoints[nearest + 1:]]) if nearest + 1 < len(waypoints) else \
        torch.stack([q, waypoints[-1]])


def safe_prefix(occupancy_map: OccupancyMap, robot: Robot, waypoints: torch.Tensor, distance: float,
                p_safe: float, tries: int = 6) -> torch.Tensor:
    """How far the robot may drive along ``waypoints (K, D)`` on ``occupancy_map``: at most
    ``distance`` metres (configuration units), judged by :meth:`ValidityChecker.safe_prefix`
    (stopping before the first dense configuration with a body point above ``p_safe``, the stretch
    certified, shortened by a fifth up to ``tries`` times until it is).

    Returns ``(K', D)`` configurations from ``waypoints[0]``, no body point moving more than the
    map's check step between two; just ``waypoints[:1]`` when no stretch is safe.
    """
    return ValidityChecker(occupancy_map, robot, p_safe).safe_prefix(waypoints, distance, tries)


@dataclass
class Replan:
    """One :meth:`Replanner.replan`. ``kind``:

    - ``"kept"``: the kept path, re-anchored, still passes the dense check at the planners'
      waypoint step (:data:`~torchsgfp.safety.WAYPOINT_STEP_M`) on the map now: nothing to optimise;
    - ``"warm"``: optimised on from the kept path; ``"fresh"``: a new coarse-grid search and plan
      that ended in this call (safe, or failed in all its stages);
    - ``"partial"``: a fresh plan ran out of its budget in this call; the next call goes on with it
      (``waypoints`` None: the kept path, if any, is the one to drive);
    - ``"held"``: the kept path failed and a fresh plan is not due yet (the last one failed), or
      the footprint at the robot is not certified (no plan from there could be);
    - ``"unreachable"``: the search proved the goal cut off on the known map too often; given up.

    ``success``: the path from the robot to the goal (``waypoints (K, D)``) passes on the map now;
    ``certified``: and its whole swept footprint is certified (warm and fresh plans; a kept path is
    only re-checked, not certified again: what the robot executes is certified on its own,
    :func:`safe_prefix`). ``reason`` why not; ``seconds`` wall time. ``status``: the
    :class:`~torchsgfp.result.PlanStatus` behind it, for a program (``SUCCESS`` for a kept or safe
    path, a fresh plan's own, ``INVALID_START`` when held for an uncertified start, ``CUT_OFF`` once
    unreachable; None when nothing was decided: partial, or held while waiting)."""

    kind: str
    success: bool
    waypoints: torch.Tensor | None
    reason: str
    seconds: float
    certified: bool = False
    status: PlanStatus | None = None


class Replanner:
    """A path to ``goal`` kept between calls, replanned warm as the map changes.

    Args:
        occupancy_map: the map planned on; it may change between calls (e.g. an
            :class:`OptimisticMap` over a :class:`BayesianHilbertMap` being updated).
        goal: ``(D,)`` configuration.
        robot: default the 0.2 m disc in 2D.
        budget_s: time budget of a warm replan, seconds; turned into an iteration count from the
            measured seconds per iteration of past plans (at least ``min_iterations``).
        fresh_budget_s: seconds of fresh planning per call: a stage (below) starts only within
            it, and the full plan runs as many iterations as fit in what is left (at least
            ``min_iterations``), then goes on from its path at the next call, its step sizes
            going on where they stopped.
        quick_iterations: a fresh plan is first run to each of these iteration limits in turn
            (from the searched route, not converged: stopped at the limit), and the first that
            comes out safe (certified) is taken; only when none does, the full plan of
            ``fresh_iterations`` follows (the coarse grid is not rasterised again while the map
            stays the same). Most fresh plans are safe long before they converge.
        fresh_iterations: iteration limit of a full fresh (coarse-grid search) plan, over all the
            calls it takes.
        fine_grid_cell: when a fresh plan on ``grid_cell`` (a plan option) fails, one more on this
            finer coarse grid (metres; ``None``: none). A coarse grid whose cells are a large part
            of a doorway's width closes it; the finer one costs more, so it is only the fallback.
        max_wait: after a failed fresh plan the next ``1, 2, 4, ...`` (at most ``max_wait``) calls
            make none (kind ``"held"``); a success resets the wait.
        give_up: after this many failed fresh plans in a row whose search proved the goal cut off
            (on the finest grid tried), every call answers ``"unreachable"`` with that reason.
        num_waypoints: points the kept path is resampled to as the next warm start's offset.
        seed: seeds every plan: call ``n`` uses ``seed + n``.
        options: the plans' :class:`~torchsgfp.PlanOptions` (default
            :meth:`~torchsgfp.PlanOptions.for_robot`); each plan sets its own ``offset``,
            ``max_iterations`` and (for a stage) ``grid_cell`` and ``lr``.
        overrides: fields of :class:`~torchsgfp.PlanOptions` to change (``p_safe``, ``grid_cell``, ...).
    """

    def __init__(self, occupancy_map: OccupancyMap, goal, robot: Robot | None = None, *, budget_s: float = 0.03,
                 fresh_budget_s: float = 0.25, min_iterations: int = 3, quick_iterations: tuple[int, ...] = (6, 30), fresh_iterations: int = 300,
                 fine_grid_cell: float | None = None, max_wait: int = 16, give_up: int = 5,
                 num_waypoints: int = 48, seed: int = 0, options: PlanOptions | None = None, **overrides):
        for name, value in (("budget_s", budget_s), ("fresh_budget_s", fresh_budget_s)):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise InvalidInputError(f"{name} must be a finite number of seconds > 0, got {value!r}")
        if not (isinstance(quick_iterations, tuple) and all(isinstance(n, int) and n >= 1 for n in quick_iterations)):
            raise InvalidInputError(f"quick_iterations must be a tuple of integers >= 1, got {quick_iterations!r}")
        for name, value, least in (("min_iterations", min_iterations, 1), ("fresh_iterations", fresh_iterations, 1), ("max_wait", max_wait, 0),
                                   ("give_up", give_up, 1), ("num_waypoints", num_waypoints, 2)):
            if not (isinstance(value, int) and not isinstance(value, bool) and value >= least):
                raise InvalidInputError(f"{name} must be an integer >= {least}, got {value!r}")
        if fine_grid_cell is not None and not (isinstance(fine_grid_cell, (int, float)) and fine_grid_cell > 0):
            raise InvalidInputError(f"fine_grid_cell must be None or a cell size > 0 (metres), got {fine_grid_cell!r}")
        self.fine_grid_cell = fine_grid_cell
        self.map, self.robot = occupancy_map, robot or default_robot(occupancy_map.dim)
        self.goal = torch.as_tensor(goal, dtype=occupancy_map.bounds().dtype)
        self.budget_s, self.fresh_budget_s, self.min_iterations = float(budget_s), float(fresh_budget_s), min_iterations
        self.quick_iterations, self.fresh_iterations = quick_iterations, fresh_iterations
        self.max_wait, self.give_up = max_wait, give_up
        self.num_waypoints, self.seed = num_waypoints, seed
        self.options = plan_options(self.robot, options, overrides)  # the plans' options
        self.waypoints: torch.Tensor | None = None  # (K, D) the kept path, from the last start to the goal
        self.calls, self.fresh_plans = 0, 0
        self.warm_failures: list[str] = []  # why each warm attempt that fell back failed
        self.unreachable = ""  # the reason, once given up
        self._iteration_s = budget_s / 10  # until measured
        self._distrusted = False  # the kept path failed downstream (reject()): not kept again until replaced
        self._wait, self._hold, self._cut_off = 1, 0, 0  # next wait, calls still held, cut-off failures in a row
        self._stage: int | None = None  # the stage of the fresh plan under way (None: none)
        self._partial: tuple[int, torch.Tensor] | None = None  # its full plan so far: iterations, waypoints (K, D)
        self._closed: set = set()  # the grid cells on which its search found no route

    @property
    def p_safe(self) -> float:
        return self.options.p_safe

    @property
    def checker(self) -> ValidityChecker:
        """The rule the kept path and the robot's start are judged by, on the map as it is now."""
        return ValidityChecker(self.map, self.robot, self.p_safe)

    def _plan(self, q: torch.Tensor, offset, iterations: int, **override) -> PlanResult:
        options = self.options.replace(offset=offset, max_iterations=iterations, record_samples=False, **override)
        return plan(self.map, q, self.goal, self.robot, options, seed=self.seed + self.calls)

    def reject(self) -> None:
        """Say that the kept path failed where it was used (e.g. the robot could not drive along
        it): it is not kept again until a warm or fresh plan replaces it (a fresh plan under way
        goes on instead of being dropped for it)."""
        self._distrusted = True

    def replan(self, q) -> Replan:
        """Plan from ``q (D,)`` to the goal, warm from the kept path when there is one.

        The kept path, re-anchored at ``q``, is kept as it is when its dense check passes on the
        map now (it was optimised and converged before) and was not :meth:`reject`-ed since; a fresh
        plan under way is then dropped. Otherwise a fresh plan under way goes on (:meth:`fresh`);
        else the kept path is optimised on for the time budget, and when that is not safe (or
        there is no kept path) a fresh plan begins, unless one failed lately (then ``"held"``).
        The kept path becomes the result's when that is safe; otherwise the old one stays.
        When there is something to plan but the footprint at ``q`` is not certified safe, nothing
        is planned (``"held"``, with that reason): no plan from there could be certified.
        Raises :class:`~torchsgfp.InvalidQueryError` when ``q`` or the goal is not safe on the map.
        """
        t0 = time.perf_counter()
        q = torch.as_tensor(q, dtype=self.goal.dtype)
        self.calls += 1
        if self.unreachable:
            return Replan("unreachable", False, None, self.unreachable, time.perf_counter() - t0,
                          status=PlanStatus.CUT_OFF)
        if self.waypoints is not None:
            warm = reanchor(self.waypoints, q)
            warm[-1] = self.goal
            if not self._distrusted:
                check = self.checker.dense(warm.unsqueeze(0), step=WAYPOINT_STEP_M)
                if bool(torch.as_tensor(check.complete).all()) and float(check.max_occupancy[0]) <= self.p_safe:
                    self.waypoints, self._stage, self._partial = warm, None, None
                    return Replan("kept", True, warm, "", time.perf_counter() - t0, status=PlanStatus.SUCCESS)
        why = self._uncertified(q)
        if why:
            return Replan("held", False, None, why, time.perf_counter() - t0, status=PlanStatus.INVALID_START)
        if self.waypoints is not None and self._stage is None:
            result = self._timed(q, resample_by_arc_length(warm[None], self.num_waypoints),
                                 max(self.min_iterations, int(self.budget_s / self._iteration_s)))
            if bool(result.success[0]):
                self.waypoints, self._distrusted = result.waypoints[0], False
                return Replan("warm", True, self.waypoints, "", time.perf_counter() - t0, certified=True,
                              status=PlanStatus.SUCCESS)
            self.warm_failures.append(result.reason[0])
        if self._stage is None and self._hold > 0:
            self._hold -= 1
            return Replan("held", False, None, f"a fresh plan failed lately; the next in {self._hold + 1} calls",
                          time.perf_counter() - t0)
        result = self.fresh(q)
        if result is None:
            return Replan("partial", False, None, f"fresh plan under way (stage {self._stage + 1} of "
                          f"{len(self._stages())})", time.perf_counter() - t0)
        ok = bool(result.success[0])
        if ok:
            self.waypoints, self._distrusted = result.waypoints[0], False
            self._wait, self._cut_off = 1, 0
        else:
            self._hold, self._wait = min(self._wait, self.max_wait), min(2 * self._wait, max(1, self.max_wait))
            self._cut_off = self._cut_off + 1 if result.status[0] == PlanStatus.CUT_OFF else 0
            if self._cut_off >= self.give_up:
                self.unreachable = f"given up after {self._cut_off} fresh plans in a row: {result.reason[0]}"
        return Replan("fresh", ok, result.waypoints[0] if ok else None, result.reason[0], time.perf_counter() - t0,
                      certified=ok, status=PlanStatus(int(result.status[0])))

    def _uncertified(self, q: torch.Tensor) -> str:
        """Why no plan from ``q (D,)`` could be safe: its sampled body points pass but its
        footprint is not certified at or under ``p_safe``; ``""`` otherwise (a start whose sampled
        points fail is :func:`torchsgfp.plan`'s to refuse)."""
        q = q.unsqueeze(0)
        if float(self.checker.body_occupancy(q).max()) > self.p_safe:
            return ""
        certified, bound, _ = standing_footprint(self.map, self.robot, q, self.p_safe)
        return "" if bool(certified[0]) else (
            f"the footprint at the start is not certified at or under p_safe {self.p_safe} (occupancy bound "
            f"{float(bound[0]):.3f}): nothing planned")

    def _stages(self) -> list[tuple[float | None, str, int]]:
        """A fresh plan's stages, ``(grid cell, offset, iterations)``: on the ``grid_cell`` coarse
        grid and then on the ``fine_grid_cell`` one, the smoothed searched route (``"auto"``) and
        the route itself (``"route"``, whose corners the smoothing does not cut) to the
        ``quick_iterations`` limits; only then the full plan (``"full"``) on each. Where the coarser
        grid's cells make a doorway a squeeze, the finer grid's quick stages usually pass and its
        full plan does not."""
        cells = [self.options.grid_cell] + ([self.fine_grid_cell] if self.fine_grid_cell else [])
        quick = [(c, "auto", self.quick_iterations[0]) for c in cells]
        stages = [s for c, first in zip(cells, quick) for s in [first] + [(c, "route", n) for n in self.quick_iterations]]
        return stages + [(c, "full", self.fresh_iterations) for c in cells]

    def fresh(self, q: torch.Tensor) -> PlanResult | None:
        """A fresh plan from ``q (D,)``, its :meth:`_stages` in turn until one is safe, from the
        stage where the last call left off: ``None`` when :attr:`fresh_budget_s` ran out first (the
        next call goes on), else the safe result or the last failure. A cell's remaining stages
        are skipped once its search finds no route."""
        t0 = time.perf_counter()
        if self._stage is None:
            self._stage, self._partial, self._closed = 0, None, set()
            self.fresh_plans += 1
        stages, result = self._stages(), None
        while self._stage < len(stages):
            cell, offset, iterations = stages[self._stage]
            if cell in self._closed:
                self._stage += 1
                continue
            left = self.fresh_budget_s - (time.perf_counter() - t0)
            if result is not None and left <= 0:
                return None
            if offset == "full":
                done, path = self._partial or (0, None)
                chunk = min(iterations - done, max(self.min_iterations, int(left / self._iteration_s)))
                start = "auto" if path is None else reanchor(path, q).unsqueeze(0)
                result = self._timed(q, start, chunk, grid_cell=cell, lr=self._schedule(done))
                done += int(result.iterations[0])
                stopped = int(result.iterations[0]) < chunk  # stuck (restarted and stopped), or a start == goal
                if not (bool(result.success[0]) or result.status[0] == PlanStatus.CUT_OFF or done >= iterations or stopped):
                    self._partial = (done, result.waypoints[0])
                    continue
            else:
                result = self._plan(q, self._route(q, cell) if offset == "route" else offset, iterations, grid_cell=cell)
            if bool(result.success[0]):
                break
            self._partial = None
            self._stage += 1
            if result.status[0] == PlanStatus.CUT_OFF:
                self._closed.add(cell)
        self._stage, self._partial = None, None
        return result

    def _timed(self, q: torch.Tensor, offset, iterations: int, **override) -> PlanResult:
        """:meth:`_plan`, measuring the seconds per iteration (a running mean) that turn budgets into iterations."""
        t1 = time.perf_counter()
        result = self._plan(q, offset, iterations, **override)
        self._iteration_s = 0.7 * self._iteration_s + 0.3 * (time.perf_counter() - t1) / max(1, int(result.iterations[0]))
        return result

    def _schedule(self, done: int) -> RobbinsMonro:
        """The plans' step-size schedule (the options' ``lr``) from iteration ``done`` on:
        ``eta0 / (1 + (done + n) / tau)^kappa`` at its ``n``-th."""
        lr = self.options.lr
        return RobbinsMonro(lr(done), lr.tau + done, lr.kappa)

    def _route(self, q: torch.Tensor, cell: float | None) -> torch.Tensor:
        """The searched route from ``q (D,)`` to the goal on the ``cell`` coarse grid (the one
        :func:`torchsgfp.plan` searched, read from its cache), not smoothed: ``(1, K, D)``."""
        d = self.map.dim
        radius = robot_radius(self.robot)
        grid = coarse_grid(self.map, radius, self.p_safe, cell or (0.1 if d == 2 else 0.25), self.options.route_clearance)
        route = grid_route(grid, q[None, :d], self.goal[None, :d])[0][0]
        keep = torch.cat([torch.ones(1, dtype=torch.bool), (route[1:] != route[:-1]).any(-1)])  # no repeated points
        route = route[keep]
        rest = q[d:] + torch.linspace(0, 1, len(route), dtype=q.dtype)[:, None] * (self.goal - q)[d:]
        return torch.cat([route, rest], -1).unsqueeze(0)

    def remaining(self) -> float:
        """Length of the kept path (configuration units), ``inf`` without one."""
        return math.inf if self.waypoints is None else float(path_length(self.waypoints.unsqueeze(0))[0])
