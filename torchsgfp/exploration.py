"""Closed-loop exploration: a robot that sees a scan at a time, maps online, replans warm and drives.

The world is a :class:`~torchsgfp.maps.raycast.LogOddsGrid` built from a whole log (the ground
truth, independent of the Hilbert maps). :class:`SimulatedLaser` casts exact rays in it;
:func:`explore` runs one start -> goal episode:

1. scan at the current pose, update the :class:`BayesianHilbertMap`;
2. :meth:`Replanner.replan` on an :class:`OptimisticMap` over the map's mean;
3. drive ``speed * period`` metres along the kept path, but only as far as :func:`safe_prefix`
   allows on the map itself (its mean, or its upper quantile for a chance constraint; unknown
   space is never driven into); a robot that cannot move turns its laser a quarter turn and
   looks again;
4. a robot whose own spot now reads unsafe, or whose footprint there is no longer certified (the
   replanner refuses it either way), or that could not move for
   a whole turn, backs up along the way it came (:func:`retreat`): space its footprint has
   physically occupied is free. A kept path the robot could not drive along is rejected (the next
   replan optimises it);
5. the episode ends at the goal, at its time limit, or when the replanner gives up (the goal
   proven cut off on the known map again and again: :attr:`Episode.reason`).

The driven trajectory is judged against the ground truth: collisions (a body point inside a wall
cell) and the clearance of the footprint, overall and where the robot's surroundings were partly
observed when it drove there (:func:`partly_observed`).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import torch

from .errors import InvalidQueryError
from .maps.bayesian import BayesianHilbertMap
from .maps.raycast import LogOddsGrid, WallDistance
from .maps.optimistic import OptimisticMap
from .options import PlanOptions
from .replan import Replanner, reanchor, safe_prefix
from .result import PlanStatus
from .robots.base import DiscRobot

SURROUNDINGS_M = (0.1, 0.3, 0.5)  # rings past the footprint that make a configuration's surroundings
SURROUNDING_ANGLES = 16  # points per ring
PARTLY_OBSERVED = 0.9  # coverage under which a truly free point of the surroundings counts as unobserved


@dataclass
class SimulatedLaser:
    """A planar laser in a :class:`LogOddsGrid` world: ``beams`` over ``fov`` radians centred on the
    heading, exact ranges to the first solid cell plus Gaussian noise of ``noise`` metres; rays
    meeting nothing within ``max_range`` (metres) read ``max_range`` (no-returns)."""

    world: LogOddsGrid
    max_range: float = 20.0
    noise: float = 0.01
    beams: int = 180
    fov: float = math.pi

    def __post_init__(self):
        self.solid = self.world.solid()  # (W, H) what the rays stop at

    def scan(self, pose: torch.Tensor, heading: float, generator: torch.Generator
             ) -> tuple[torch.Tensor, torch.Tensor]:
        """``pose (2,)`` metres, ``heading`` radians -> ``(angles (beams,), ranges (beams,))``, float64."""
        angles = heading - self.fov / 2 + self.fov * (torch.arange(self.beams, dtype=torch.float64) + 0.5) / self.beams
        exact = self.world.cast(pose, angles, self.max_range, solid=self.solid)
        noisy = exact + self.noise * torch.randn(self.beams, generator=generator, dtype=torch.float64)
        return angles, torch.where(exact >= self.max_range, torch.full_like(exact, self.max_range),
                                   noisy.clamp(min=0.0, max=self.max_range - 1e-6))


def retreat(trail: torch.Tensor, distance: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Back up ``distance`` metres along ``trail (T, D)``, the way driven from the start to here
    (last row: the robot now), without its earlier retreats.

    Returns ``(moved (K, D), trail (T', D))``: the configurations passed, from here backwards, and
    the trail that is left (its last row where the robot stops; the start is never left behind).
    """
    back = trail.flip(0)
    s = torch.cat([back.new_zeros(1), (back[1:] - back[:-1]).norm(dim=-1).cumsum(0)])
    k = max(1, int((s <= distance).sum()))
    return back[:k], trail[: len(trail) - k + 1]


def partly_observed(bhm: BayesianHilbertMap, world: LogOddsGrid, configurations: torch.Tensor, radius: float,
                    solid: torch.Tensor | None = None) -> torch.Tensor:
    """Whether each of ``configurations (N, 2)`` has partly observed surroundings on the map as it
    is now: some point of the rings :data:`SURROUNDINGS_M` past the footprint (``radius``) that is
    truly free (not solid in the ground truth ``world``) has a coverage
    (:meth:`~BayesianHilbertMap.observed`) under :data:`PARTLY_OBSERVED`. Free space the robot has
    not seen well, beside it, as opposed to the unseen inside and behind walls. ``solid``: the
    world's :meth:`~LogOddsGrid.solid`, when the caller has it. ``(N,)`` bool."""
    angle = torch.arange(SURROUNDING_ANGLES, dtype=torch.float64) * (2 * math.pi / SURROUNDING_ANGLES)
    ring = torch.tensor(SURROUNDINGS_M, dtype=torch.float64)[:, None] + radius
    offsets = torch.stack([ring * angle.cos(), ring * angle.sin()], -1).reshape(-1, 2)  # (P, 2)
    points = configurations.double()[:, None] + offsets  # (N, P, 2)
    ij, inside = world.cells_of(points)
    free = inside & ~(world.solid() if solid is None else solid)[ij[..., 0], ij[..., 1]]
    with torch.no_grad():
        seen = bhm.observed(points)
    return ((seen < PARTLY_OBSERVED) & free).any(-1)


@dataclass
class Episode:
    """What one :func:`explore` run did. Distances in metres, times in seconds."""

    reached: bool
    steps: int  # control periods simulated
    driven: float  # metres driven
    trajectory: torch.Tensor  # (T, 2) configurations driven, at most 1 cm apart
    latency: list[float]  # wall seconds of each replan
    latency_cpu: list[float]  # CPU seconds of this process in each replan (all threads)
    replans: dict  # replans by kind (Replan.kind; "refused": the robot's spot read unsafe or uncertified)
    reason: str  # why the goal was not reached ("" when it was)
    status: PlanStatus  # SUCCESS: reached; CUT_OFF: the replanner gave up (goal cut off); ITERATION_LIMIT: time limit
    stuck_steps: int  # control periods the robot could not move
    retreat_steps: int  # control periods spent backing up (:func:`retreat`)
    min_clearance: float  # least distance from the footprint to a true wall cell
    collisions: int  # driven configurations whose footprint overlaps a true wall cell
    near_misses: int  # driven configurations whose footprint is within near_miss of one
    partly_observed: torch.Tensor  # (T,) bool: trajectory[i]'s surroundings were partly observed (:func:`partly_observed`)
    partly_near_misses: int  # near misses among those
    partly_min_clearance: float  # least clearance among those (inf: none)
    frames: list[dict] = field(default_factory=list)  # snapshots for an animation, when asked for


def explore(world: LogOddsGrid, walls: WallDistance, laser: SimulatedLaser, start: torch.Tensor, goal: torch.Tensor,
            region: torch.Tensor, *, quantile: float | None = None, radius: float = 0.2, speed: float = 1.0,
            period: float = 0.1, time_limit: float = 120.0, seed: int = 0, near_miss: float = 0.05,
            budget_s: float = 0.03, fine_grid_cell: float | None = 0.1, frame_every: int = 0,
            map_options: dict | None = None, plan_options: PlanOptions | None = None) -> Episode:
    """Drive a disc of ``radius`` from ``start (2,)`` to ``goal (2,)`` knowing only what it scans.

    Args:
        world, walls, laser: the ground truth, its wall distances and the simulated sensor.
        region: ``(2, 2)`` box plans may use.
        quantile: ``None`` drives where the map's mean is safe; ``k`` where its ``mean + k sigma``
            upper quantile is (a chance constraint on what is executed; routes are planned on the mean).
        speed, period: metres per second driven, seconds between scans and replans.
        time_limit: simulated seconds before the episode is given up.
        seed: seeds the laser noise, the scan labelling and every plan.
        budget_s, fine_grid_cell: of the :class:`Replanner` (warm time budget, fallback coarse grid).
        frame_every: keep a snapshot every that many steps (0: none).
        plan_options: the plans' :class:`~torchsgfp.PlanOptions` (default ``grid_cell`` 0.2 m on a
            disc's preset).
    """
    gen = torch.Generator().manual_seed(seed)
    robot = DiscRobot(radius).to(dtype=torch.float32)
    bhm = BayesianHilbertMap(**(map_options or {}))
    # routes are planned optimistically on the mean; what is driven must be safe on the mean or,
    # for a chance constraint, on the upper quantile (partly observed space then waits for more scans)
    driving = bhm if quantile is None else bhm.upper(quantile)
    view = OptimisticMap(bhm, region.float())
    options = PlanOptions(grid_cell=0.2) if plan_options is None else plan_options
    p_safe = options.p_safe
    pose, goal = start.float().clone(), goal.float()
    heading = float(torch.atan2(goal[1] - pose[1], goal[0] - pose[0]))
    replanner = Replanner(view, goal, robot, budget_s=budget_s, fine_grid_cell=fine_grid_cell, seed=seed, options=options)
    driven, latency, cpu, stuck, frames = [pose.unsqueeze(0)], [], [], 0, []
    partly = [torch.zeros(1, dtype=torch.bool)]  # the start: judged before the first scan, not counted
    trail, retreats, still = pose.unsqueeze(0), 0, 0  # the way back; periods in a row without moving
    kinds = {"kept": 0, "warm": 0, "fresh": 0, "partial": 0, "held": 0, "refused": 0, "unreachable": 0}
    steps, reached, reason, status = 0, False, "", PlanStatus.SUCCESS
    while steps * period < time_limit:
        angles, ranges = laser.scan(pose.double(), heading, gen)
        bhm.update_scan(pose.double(), angles, ranges, laser.max_range, gen)
        if float((pose - goal).norm()) < 1e-3:
            reached = True
            break
        t0, c0 = time.perf_counter(), time.process_time()
        try:
            answer = replanner.replan(pose)
            kind = answer.kind
        except InvalidQueryError:
            kind = "refused"  # the robot's own spot reads unsafe, or is not certified, now
        kinds[kind] += 1
        latency.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
        steps += 1
        if kind == "unreachable":
            reason, status = answer.reason, answer.status
            break
        moved = pose.unsqueeze(0)
        backing = (kind == "refused" or still >= 4) and len(trail) > 1
        if backing:
            moved, trail = retreat(trail, speed * period)
            retreats += 1
        elif replanner.waypoints is not None:
            moved = safe_prefix(driving, robot, reanchor(replanner.waypoints, pose), speed * period, p_safe)
            trail = torch.cat([trail, moved[1:]])
        if len(moved) > 1 and float((moved[-1] - pose).norm()) > 1e-4:
            step = moved[-1] - moved[max(0, len(moved) - 6)]
            heading = float(torch.atan2(step[1], step[0]))
            pose = moved[-1].clone()
            driven.append(moved[1:])
            partly.append(partly_observed(bhm, world, moved[1:], radius, laser.solid))
            still = 0
        else:
            if kind == "kept":
                replanner.reject()  # it passed the check but could not be driven: optimise it next time
            stuck += 1
            still += 1
            heading += math.pi / 2  # look around
        if frame_every and steps % frame_every == 1:
            frames.append({"time": steps * period, "pose": pose.clone(), "path": None if replanner.waypoints is None else replanner.waypoints.clone(),
                           "trajectory": torch.cat(driven)})
    trajectory, partly = torch.cat(driven), torch.cat(partly)
    clearance = walls(trajectory) - radius
    if not reached and not reason:
        reason, status = f"time limit ({time_limit:g} s simulated)", PlanStatus.ITERATION_LIMIT
    return Episode(reached=reached, steps=steps, driven=float((trajectory[1:] - trajectory[:-1]).norm(dim=-1).sum()),
                   trajectory=trajectory, latency=latency, latency_cpu=cpu, replans=kinds, reason=reason,
                   status=status, stuck_steps=stuck, retreat_steps=retreats,
                   min_clearance=float(clearance.min()), collisions=int((clearance < 0).sum()),
                   near_misses=int((clearance < near_miss).sum()), partly_observed=partly,
                   partly_near_misses=int((clearance[partly] < near_miss).sum()),
                   partly_min_clearance=float(clearance[partly].min()) if bool(partly.any()) else math.inf,
                   frames=frames)
