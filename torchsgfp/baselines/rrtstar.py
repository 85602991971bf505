"""RRT* (Karaman & Frazzoli, IJRR 2011) through OMPL's own Python bindings (``pip install ompl``,
OMPL >= 1.7; tested with 2.0.1), the paper's sampling-based baseline.

Per query: a ``RealVectorStateSpace`` bounded by the configuration bounds (the map's bounds for a
mobile robot, the joint limits for an arm); a state validity checker that accepts a configuration
when every body point of the robot has occupancy at or under ``p_safe``; and a motion validator
that checks an edge by linear interpolation fine enough that no body point moves more than
``edge_resolution`` between checked configurations, all of them checked in one batched map query.
By default ``edge_resolution`` is ``check_step(map)`` (1 cm, or a map cell), exactly how
:func:`~torchsgfp.safety.dense_check` checks a path; a coarser one (OMPL's own default is 1% of the
space's extent) checks far fewer configurations but may accept an edge that grazes an obstacle
between two checks -- the returned path is still dense-checked, so such a plan is not a success. The objective
is path length. The budget is ``max_iterations`` RRT* iterations (deterministic) and optionally a
wall-clock ``time_limit_s`` (not reproducible). OMPL is seeded with ``ompl.util.RNG.setSeed`` from
a ``torch.Generator(seed)`` before each query, which makes a seed reproduce the plan exactly.

``samples`` counts every configuration whose validity was checked (states and edge points);
``waypoints`` is OMPL's solution path (optionally simplified) interpolated by OMPL to
``num_waypoints`` states (more if the solution has more vertices).
"""
from __future__ import annotations

import math

import torch

from ..optim import P_SAFE
from ..safety import ValidityChecker, check_step, densify
from ..errors import InvalidInputError
from ..maps.base import OccupancyMap
from ..result import PlanResult, PlanStatus
from ..robots.base import Robot
from ._common import configuration_bounds, finish, prepare_query, straight_line

INSTALL_HINT = "the RRT* baseline needs OMPL's Python bindings: pip install torchsgfp[ompl]  (or: pip install ompl)"


def import_ompl():
    """``(ompl.base, ompl.geometric, ompl.util)``, or an ImportError that says how to install them."""
    try:
        from ompl import base as ob
        from ompl import geometric as og
        from ompl import util as ou
    except ImportError as err:
        raise ImportError(f"{INSTALL_HINT} ({err})") from err
    return ob, og, ou


class _Validity:
    """Counts and answers validity questions for one query (states and edges), in torch."""

    def __init__(self, occupancy_map: OccupancyMap, robot: Robot, p_safe: float, like: torch.Tensor,
                 step: float | None = None):
        self.checker, self.robot, self.like = ValidityChecker(occupancy_map, robot, p_safe), robot, like
        self.body_points = robot.num_body_points
        self.step = check_step(occupancy_map) if step is None else float(step)
        self.checks = 0  # configurations checked
        self.queries = 0  # body-point occupancy queries

    def _valid(self, q: torch.Tensor) -> bool:
        """All configurations ``q (n, D)`` valid?"""
        self.checks += q.shape[0]
        self.queries += q.shape[0] * self.body_points
        return bool((self.checker.body_occupancy(q) <= self.checker.p_safe).all())

    def state(self, s, dof: int) -> bool:
        return self._valid(torch.tensor([[s[i] for i in range(dof)]], dtype=self.like.dtype, device=self.like.device))

    def motion(self, s1, s2, dof: int) -> bool:
        ends = torch.tensor([[[s1[i] for i in range(dof)], [s2[i] for i in range(dof)]]],
                            dtype=self.like.dtype, device=self.like.device)
        return self._valid(densify(ends, self.robot, self.step)[0, 1:])  # s1 is already valid


def _motion_validator(ob, si, validity: _Validity, dof: int):
    class DenseMotionValidator(ob.MotionValidator):
        """Checks an edge at ``validity.step`` (the dense check's resolution by default), in one
        batched map query."""

        def checkMotion(self, s1, s2, *args):  # OMPL's method name
            return validity.motion(s1, s2, dof)

    return DenseMotionValidator(si)


def seed_ompl(ou, seed: int) -> None:
    """Seed OMPL's random numbers (``ou``: ``ompl.util`` from :func:`import_ompl`; ``seed`` > 0), as
    ``RNG.setSeed`` does, without its "already started" error line (the reseed still takes effect)."""
    level = ou.getLogLevel()
    ou.setLogLevel(ou.LOG_NONE)
    try:
        ou.RNG.setSeed(int(seed))
    finally:
        ou.setLogLevel(level)


def plan_rrtstar(
    occupancy_map: OccupancyMap,
    start: torch.Tensor,
    goal: torch.Tensor,
    robot: Robot | None = None,
    seed: int = 0,
    p_safe: float = P_SAFE,
    *,
    max_iterations: int = 5000,
    time_limit_s: float | None = None,
    range_m: float | None = None,
    goal_bias: float = 0.05,
    rewire_factor: float = 1.1,
    simplify: bool = False,
    num_waypoints: int = 200,
    edge_resolution: float | None = None,
) -> PlanResult:
    """Plan with OMPL's RRT* (module docstring), one query after the other.

    Args:
        occupancy_map, start, goal: the query (start and goal ``(D,)`` or ``(B, D)``).
        robot: default as :func:`torchsgfp.plan`: a 0.2 m disc in 2D, a point in 3D.
        seed: seeds the ``torch.Generator`` that draws each query's OMPL seed.
        p_safe: a configuration is valid when every body point's occupancy is at or under it.
        max_iterations: RRT* iterations per query; time_limit_s: optional wall-clock limit too.
        range_m: RRT*'s maximum edge length (OMPL's default when None: 20% of the space's extent).
        goal_bias, rewire_factor: RRT* parameters; simplify: run OMPL's path simplifier.
        num_waypoints: OMPL interpolates the solution to at least this many states.
        edge_resolution: largest body-point move between two configurations checked along an edge
            (metres in the workspace); None: the dense check's step, ``check_step(map)``.

    ``success`` needs an exact OMPL solution *and* a dense check at or under ``p_safe``.
    """
    ob, og, ou = import_ompl()
    query = prepare_query(occupancy_map, start, goal, robot, p_safe)
    if not (isinstance(max_iterations, int) and max_iterations >= 1):
        raise InvalidInputError(f"max_iterations must be an int >= 1, got {max_iterations!r}")
    if time_limit_s is not None and not (time_limit_s > 0 and math.isfinite(time_limit_s)):
        raise InvalidInputError(f"time_limit_s must be a finite number > 0 or None, got {time_limit_s!r}")
    if not (isinstance(num_waypoints, int) and num_waypoints >= 2):
        raise InvalidInputError(f"num_waypoints must be an int >= 2, got {num_waypoints!r}")
    if edge_resolution is not None and not (isinstance(edge_resolution, (int, float))
                                            and math.isfinite(edge_resolution) and edge_resolution > 0):
        raise InvalidInputError(f"edge_resolution must be a finite number > 0 or None, got {edge_resolution!r}")
    like, robot = query.start, query.robot
    lo, hi = configuration_bounds(occupancy_map, robot, like).tolist()
    gen = torch.Generator().manual_seed(int(seed))
    level, threads = ou.getLogLevel(), torch.get_num_threads()
    ou.setLogLevel(ou.LOG_WARN)  # OMPL logs every planning start at INFO by default
    # every callback is a handful of tiny tensor ops: intra-op threads only add wake-up latency
    # (tens of times slower on a busy machine), so plan single-threaded and restore afterwards
    torch.set_num_threads(1)
    query.clock.start("optimisation")  # the search, its validity checks included
    try:
        paths, failures, samples, iterations, queries = _solve_all(
            ob, og, ou, occupancy_map, query, gen, lo, hi, max_iterations, time_limit_s, range_m,
            goal_bias, rewire_factor, simplify, num_waypoints, edge_resolution)
    finally:
        query.clock.stop()
        ou.setLogLevel(level)
        torch.set_num_threads(threads)
    K = max([num_waypoints] + [p.shape[0] for p in paths if p is not None])
    line = torch.linspace(0, 1, K, dtype=like.dtype, device=like.device)
    waypoints = straight_line(query.start, query.goal, line).clone()
    for b, p in enumerate(paths):
        if p is not None:
            waypoints[b] = _resample(p, K)
    waypoints[:, 0], waypoints[:, -1] = query.start, query.goal
    # no exact solution: its iteration or time budget ran out
    status = torch.tensor([PlanStatus.ITERATION_LIMIT if f else PlanStatus.SUCCESS for f in failures])
    return finish(occupancy_map, query, waypoints, samples=torch.tensor(samples),
                  iterations=torch.tensor(iterations), map_queries=queries, failures=failures, status=status)


def _solve_all(ob, og, ou, occupancy_map, query, gen, lo, hi, max_iterations, time_limit_s, range_m,
               goal_bias, rewire_factor, simplify, num_waypoints, edge_resolution=None):
    """Run RRT* on each query; returns per-query paths ``(n_b, D)`` (or None), failure strings,
    configurations checked, iterations, and body-point map queries."""
    ompl_seeds = torch.randint(1, 2**31 - 1, (query.batch_size,), generator=gen).tolist()
    paths, failures, samples, iterations, queries = [], [], [], [], 0
    for b in range(query.batch_size):
        seed_ompl(ou, ompl_seeds[b])
        validity = _Validity(occupancy_map, query.robot, query.p_safe, query.start, edge_resolution)
        path, failure, iters = _solve_one(
            ob, og, validity, query.start[b], query.goal[b], lo, hi, max_iterations, time_limit_s,
            range_m, goal_bias, rewire_factor, simplify, num_waypoints)
        paths.append(path)
        failures.append(failure)
        samples.append(validity.checks)
        iterations.append(iters)
        queries += validity.queries
    return paths, failures, samples, iterations, queries


def simple_setup(ob, og, validity, start, goal, lo, hi):
    """An OMPL ``SimpleSetup`` for one query ``start, goal (D,)`` in the box ``[lo, hi]`` (``D`` floats
    each), states checked by ``validity.state`` and motions by ``validity`` (see :func:`_motion_validator`),
    minimising path length. Returns ``(setup, si, validator)``: keep ``validator`` referenced until the
    query is done (OMPL holds it only weakly through SWIG)."""
    D = start.shape[0]
    space = ob.RealVectorStateSpace(D)
    bounds = ob.RealVectorBounds(D)
    for i in range(D):
        bounds.setLow(i, lo[i])
        bounds.setHigh(i, hi[i])
    space.setBounds(bounds)
    si = ob.SpaceInformation(space)
    si.setStateValidityChecker(lambda s: validity.state(s, D))
    validator = _motion_validator(ob, si, validity, D)  # referenced here until the query is done
    si.setMotionValidator(validator)
    si.setup()
    setup = og.SimpleSetup(si)
    s, g = space.allocState(), space.allocState()
    for i in range(D):
        s[i], g[i] = float(start[i]), float(goal[i])
    setup.setStartAndGoalStates(s, g)
    setup.setOptimizationObjective(ob.PathLengthOptimizationObjective(si))
    return setup, si, validator


def _solve_one(ob, og, validity, start, goal, lo, hi, max_iterations, time_limit_s, range_m,
               goal_bias, rewire_factor, simplify, num_waypoints):
    """One RRT* query ``start, goal (D,)`` -> ``(path (n, D) or None, failure str, iterations)``."""
    D = start.shape[0]
    setup, si, validator = simple_setup(ob, og, validity, start, goal, lo, hi)  # validator: kept alive here
    planner = og.RRTstar(si)
    planner.setGoalBias(goal_bias)
    planner.setRewireFactor(rewire_factor)
    if range_m is not None:
        planner.setRange(range_m)
    setup.setPlanner(planner)
    ptc = ob.PlannerTerminationCondition(lambda: planner.numIterations() >= max_iterations)
    if time_limit_s is not None:
        ptc = ob.plannerOrTerminationCondition(ptc, ob.timedPlannerTerminationCondition(time_limit_s))
    status = setup.solve(ptc)
    exact = setup.haveExactSolutionPath()
    path = None
    if setup.haveSolutionPath():
        if simplify and exact:
            setup.simplifySolution()
        sol = setup.getSolutionPath()
        sol.interpolate(num_waypoints)
        pts = [[st[i] for i in range(D)] for st in sol.getStates()]
        path = torch.tensor(pts, dtype=start.dtype, device=start.device)
        if not exact:  # an approximate solution stops short of the goal: close it for the check
            path = torch.cat([path, goal.unsqueeze(0)])
    failure = "" if exact else f"RRT* (OMPL) found no exact solution in the budget: {status.asString()}"
    return path, failure, int(planner.numIterations())


def _resample(points: torch.Tensor, K: int) -> torch.Tensor:
    """Polyline ``(n, D)`` -> ``(K, D)`` with ``K >= n``: keeps every vertex and splits the longest
    segments (the path is unchanged as a curve)."""
    pts = list(points)
    while len(pts) < K:
        seg = torch.stack([(pts[i + 1] - pts[i]).norm() for i in range(len(pts) - 1)])
        i = int(seg.argmax())
        pts.insert(i + 1, 0.5 * (pts[i] + pts[i + 1]))
    return torch.stack(pts)


__all__ = ["plan_rrtstar", "import_ompl", "seed_ompl", "simple_setup", "INSTALL_HINT"]
