"""Certified footprints: prove that a path's whole swept body stays at or under ``p_safe``.

The dense check (:mod:`torchsgfp.safety.dense`) reads the map at a few body points; a wall corner can fit
between them. :func:`certify_path` instead bounds the occupancy over the robot's whole body
(:meth:`Robot.footprint_balls`) with the map's guaranteed ball bound
(:meth:`OccupancyMap.occupancy_bound`), by branch and bound:

1. The waypoints are densified (:func:`torchsgfp.safety.dense.densify`) so that no body point moves more
   than the check step (1 cm) between consecutive configurations.
2. Each footprint ball is inflated by half the larger of its centre's moves to the neighbouring
   configurations (times :data:`CHORD_MARGIN`): every configuration on the segment between two
   checked ones is then inside the inflated balls at one end or the other, so the continuous sweep
   is covered, not only the checked configurations.
3. Runs of :data:`GROUP` consecutive balls of one body sphere are first bounded by one ball that
   holds them all; a run at or under ``p_safe`` is certified at once. Otherwise the run is searched
   as one region (the union of its balls, so the space that consecutive balls share is bounded
   once, not once per ball): its ball's bounding cube splits into ``2^d`` children (children that
   meet none of the run's balls are dropped), each bounded over its circumscribed ball, down to
   cubes of side ``floor``. A cube still above ``p_safe`` at the
   floor leaves the path uncertified; so does a cube centre inside the uninflated body whose
   occupancy itself exceeds ``p_safe`` (a counter-example: the path is unsafe, ``refuted``).

Everything is batched over paths, configurations and balls; work is done depth first in chunks, so
memory stays bounded, and a path's remaining cubes are dropped as soon as it fails.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from ..maps.base import OccupancyMap
from ..robots.base import Robot
from .dense import check_step, densify, distinct_length

FLOOR_M = 2e-3  # smallest cube side (metres) branch and bound splits down to
# Arc length over chord of a ball centre's motion between two checked configurations. No body point
# moves more than 1 cm per step, so a joint turns at most 0.5 rad per step for a body 2 cm from its
# axis, where an arc exceeds its chord by under 1 %.
CHORD_MARGIN = 1.01
GROUP = 8  # consecutive balls first bounded together, by one ball holding them all


@dataclass
class Certificate:
    """Result of :func:`certify_path` for ``B`` paths."""

    certified: torch.Tensor  # (B,) bool: the whole swept footprint is at or under p_safe
    refuted: torch.Tensor  # (B,) bool: a point of the body at a checked configuration exceeds p_safe
    bound: torch.Tensor  # (B,) certified: the largest bound used; otherwise the failing bound or occupancy
    where: torch.Tensor  # (B, d) metres: where that value holds (a cube centre)
    evaluations: int  # ball bounds and point occupancies evaluated
    configurations: int  # checked configurations per path


def certify_path(occupancy_map: OccupancyMap, robot: Robot, waypoints: torch.Tensor, p_safe: float,
                 floor: float = FLOOR_M, chunk: int = 1 << 15) -> Certificate:
    """Certify that robots moving along ``waypoints (B, K, D)`` stay at or under ``p_safe`` (module doc).

    Args:
        occupancy_map: a map with :meth:`~OccupancyMap.occupancy_bound`.
        robot: a robot with :meth:`~Robot.footprint_balls`.
        waypoints: ``(B, K, D)`` configurations, linearly interpolated between.
        p_safe: the occupancy threshold.
        floor: smallest cube side, metres.
        chunk: most balls or cubes bounded at once (memory is about ``chunk * 4^d`` tensor entries
            for sparse Hilbert maps).

    Raises:
        NotImplementedError: the map has no occupancy bound or the robot no footprint balls
            (:func:`uncertifiable` says so without raising).
    """
    with torch.no_grad():
        dense = densify(waypoints, robot, check_step(occupancy_map))
        B, K = dense.shape[:2]
        length = distinct_length(dense)  # (B,): configurations past it repeat the goal's
        state = _Search(occupancy_map, p_safe, floor, chunk, dense)
        _, radii = robot.footprint_balls(dense[:1, :1])
        per_step = GROUP * max(1, chunk // (B * len(radii) * GROUP))
        for first in range(0, K, per_step):
            lo, hi = max(first - 1, 0), min(first + per_step + 1, K)
            centres, radii = robot.footprint_balls(dense[:, lo:hi])  # (B, k, S, d), (S,)
            move = (centres[:, 1:] - centres[:, :-1]).norm(dim=-1)  # (B, k - 1, S)
            pad = move.new_zeros(B, 1, move.shape[-1])
            reach = 0.5 * CHORD_MARGIN * torch.maximum(torch.cat([pad, move], 1), torch.cat([move, pad], 1))
            own = slice(first - lo, first - lo + min(per_step, K - first))
            real = torch.arange(first, first + reach[:, own].shape[1], device=dense.device) < length[:, None]
            state.run(centres[:, own], radii.to(dense).expand_as(reach[:, own]), reach[:, own], real)
    return state.certificate(K)


def uncertifiable(occupancy_map: OccupancyMap, robot: Robot) -> str:
    """Why no path of ``robot`` on ``occupancy_map`` can be certified (:attr:`Robot.has_footprint`,
    :attr:`OccupancyMap.has_bound`), or ``""`` when both offer what :func:`certify_path` needs."""
    if not robot.has_footprint:
        return f"{type(robot).__name__} has no footprint_balls(q): its plans cannot be certified"
    if not occupancy_map.has_bound:
        return (f"{type(occupancy_map).__name__} has no occupancy_bound(centres, radius): its plans cannot be "
                "certified safe for the robot's whole footprint; implement one (an upper bound of the occupancy "
                "over a ball)")
    return ""


def footprint_verdict(occupancy_map: OccupancyMap, robot: Robot, waypoints: torch.Tensor, p_safe: float,
                      candidates: torch.Tensor) -> tuple[torch.Tensor, list[str]]:
    """Certify the ``candidates (B,) bool`` rows of ``waypoints (B, K, D)``; the others pass untouched.

    Returns ``certified (B,) bool`` and a reason per path ("" where certified or not a candidate),
    e.g. ``"footprint not certified: occupancy bound 0.47 > p_safe 0.45 at [x, y]"``. A map or robot
    that offers no bound (:func:`uncertifiable`) gets every candidate refused, with the reason why.
    """
    certified = torch.ones_like(candidates)
    reasons = [""] * len(candidates)
    rows = torch.nonzero(candidates).flatten()
    if len(rows) == 0:
        return certified, reasons
    why = uncertifiable(occupancy_map, robot)
    if why:
        certified[rows] = False
        for b in rows.tolist():
            reasons[b] = f"footprint not certified: {why}"
        return certified, reasons
    cert = certify_path(occupancy_map, robot, waypoints[rows], p_safe)
    certified[rows] = cert.certified.to(certified.device)
    what = ["occupancy", "occupancy bound"]
    for i, b in enumerate(rows.tolist()):
        if not bool(cert.certified[i]):
            where = [round(v, 3) for v in cert.where[i].tolist()]
            reasons[b] = (f"footprint not certified: {what[not bool(cert.refuted[i])]} {float(cert.bound[i]):.3f} "
                          f"> p_safe {p_safe} at {where}")
    return certified, reasons


def standing_footprint(occupancy_map: OccupancyMap, robot: Robot, q: torch.Tensor, p_safe: float,
                       rows: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Certify the robot's whole footprint at configurations ``q (B, D)`` (:func:`certify_path` of a
    path that stays put), for ``rows (B,)`` bool (default all): ``certified (B,)`` (true for the
    other rows, and for every row when the map or robot offers no bound: :func:`uncertifiable`),
    ``bound (B,)`` and ``where (B, d)`` of a failure. The sampled body points can all read under
    ``p_safe`` while the whole body does not: a one-cell obstacle between two rim points of a disc."""
    certified = torch.ones(q.shape[0], dtype=torch.bool, device=q.device)
    bound = q.new_zeros(q.shape[0])
    where = q.new_zeros(q.shape[0], occupancy_map.dim)
    rows = certified if rows is None else rows
    if uncertifiable(occupancy_map, robot):  # no bound: the planner's own certificate says so at the end
        return certified, bound, where
    with torch.no_grad():  # first each body ball's bound as a whole: most configurations pass here
        centres, radii = robot.footprint_balls(q)  # (B, S, d), (S,)
        whole = occupancy_map.occupancy_bound(centres, radii.to(centres).expand(centres.shape[:-1])).amax(-1)
    pick = torch.nonzero(rows & (whole > p_safe)).flatten()  # a host read: validation, not a loop
    if len(pick):  # branch and bound for the rest
        cert = certify_path(occupancy_map, robot, q[pick].unsqueeze(1).expand(-1, 2, -1), p_safe)
        certified[pick], bound[pick], where[pick] = cert.certified, cert.bound.to(bound), cert.where.to(where)
    return certified, bound, where


class _Search:
    """Branch-and-bound state shared over the configuration chunks of one :func:`certify_path` call."""

    def __init__(self, occupancy_map: OccupancyMap, p_safe: float, floor: float, chunk: int, like: torch.Tensor):
        B = like.shape[0]
        self.map, self.p_safe, self.floor, self.chunk = occupancy_map, float(p_safe), float(floor), chunk
        self.failed = torch.zeros(B, dtype=torch.bool, device=like.device)
        self.refuted = torch.zeros_like(self.failed)
        self.bound = like.new_full((B,), -1.0)
        self.where = like.new_zeros(B, occupancy_map.dim)
        self.evaluations = 0

    def certificate(self, configurations: int) -> Certificate:
        return Certificate(~self.failed, self.refuted, self.bound, self.where, self.evaluations, configurations)

    def run(self, centres: torch.Tensor, radii: torch.Tensor, reach: torch.Tensor, real: torch.Tensor) -> None:
        """Certify balls ``centres (B, k, S, d)`` of body radius ``radii (B, k, S)`` inflated by ``reach``;
        configurations where ``real (B, k)`` is false repeat a path's last one and are skipped."""
        B, k, S, d = centres.shape
        pad = (-k) % GROUP
        if pad:  # repeat the last configuration: it adds nothing to a run
            centres = torch.cat([centres, centres[:, -1:].expand(B, pad, S, d)], 1)
            radii = torch.cat([radii, radii[:, -1:].expand(B, pad, S)], 1)
            reach = torch.cat([reach, reach[:, -1:].expand(B, pad, S)], 1)
            real = torch.cat([real, real.new_zeros(B, pad)], 1)
        # runs: (path, run of GROUP configurations, sphere) -> (G, GROUP, ...), padding-only runs dropped
        needed = real.view(B, -1, GROUP).any(-1).unsqueeze(-1).expand(-1, -1, S).reshape(-1)
        members = centres.view(B, -1, GROUP, S, d).transpose(2, 3).reshape(-1, GROUP, d)[needed]
        body = radii.view(B, -1, GROUP, S).transpose(2, 3).reshape(-1, GROUP)[needed]
        inflated = body + reach.view(B, -1, GROUP, S).transpose(2, 3).reshape(-1, GROUP)[needed]
        path = torch.arange(B, device=centres.device).view(B, 1, 1).expand(B, needed.numel() // (B * S), S)
        path = path.reshape(-1)[needed]
        mid = 0.5 * (members.amax(1) + members.amin(1))  # (G, d)
        radius = ((members - mid[:, None]).norm(dim=-1) + inflated).amax(1)  # (G,): the run's ball
        group = _Runs(members, body, inflated)
        # Items: (run index, cube centre, half side); a negative half side means "the run's ball".
        stack = [(torch.arange(len(path), device=path.device), mid, -torch.ones_like(radius))]
        while stack:
            index, centre, half = stack.pop()
            if len(index) > self.chunk:
                stack.append((index[self.chunk:], centre[self.chunk:], half[self.chunk:]))
                index, centre, half = index[: self.chunk], centre[: self.chunk], half[: self.chunk]
            live = ~self.failed[path[index]]
            index, centre, half = index[live], centre[live], half[live]
            if len(index) == 0:
                continue
            is_ball = half < 0
            bound = self.map.occupancy_bound(centre, torch.where(is_ball, radius[index], half * math.sqrt(d)))
            self.evaluations += len(index)
            done = bound <= self.p_safe
            self._record_certified(path[index[done]], bound[done], centre[done])
            open_ = ~done
            index, centre, half, bound = index[open_], centre[open_], half[open_], bound[open_]
            if len(index) == 0:
                continue
            # A cube centre inside the uninflated body is a point of the robot: if it reads above
            # p_safe the path is unsafe, whatever the bound.
            inside = group.inside(index, centre)
            value = torch.where(inside, self.map.verdict_occupancy(centre), torch.zeros_like(bound))
            self.evaluations += int(inside.sum())
            refute = inside & (value > self.p_safe)
            stuck = ~refute & (half >= 0) & (2 * half <= self.floor)
            self._record_failure(path[index[refute]], value[refute], centre[refute], refuted=True)
            self._record_failure(path[index[stuck]], bound[stuck], centre[stuck], refuted=False)
            split = ~refute & ~stuck
            if split.any():
                half = torch.where(half[split] < 0, radius[index[split]], half[split])  # a ball's first cube: its bounding cube
                stack.append(group.children(index[split], centre[split], half))

    def _record_certified(self, path, bound, centre) -> None:
        """Keep, per path, the largest bound that certified a cube, and its centre."""
        self._keep_max(path, bound, centre, ~self.failed)

    def _record_failure(self, path, value, centre, refuted: bool) -> None:
        """Mark paths failed; the first failure's largest value (and where) is kept."""
        if len(path) == 0:
            return
        newly = torch.zeros_like(self.failed)
        newly[path] = True
        newly &= ~self.failed
        self.bound = torch.where(newly, -1.0, self.bound)
        self._keep_max(path, value, centre, newly)
        self.failed |= newly
        if refuted:
            self.refuted |= newly

    def _keep_max(self, path, value, centre, allowed) -> None:
        if len(path) == 0:
            return
        best = self.bound.new_full(self.bound.shape, -1.0).scatter_reduce(0, path, value, "amax")
        better = allowed & (best > self.bound)
        if not better.any():
            return
        # the centre of an item attaining each path's maximum
        hit = value == best[path]
        pick = torch.zeros(len(self.bound), dtype=torch.long, device=path.device)
        pick[path[hit]] = torch.nonzero(hit).flatten()
        self.where = torch.where(better[:, None], centre[pick], self.where)
        self.bound = torch.where(better, best, self.bound)


class _Runs:
    """The swept balls of :data:`GROUP` consecutive configurations of one body sphere, searched together:
    ``members (G, GROUP, d)`` centres, ``body (G, GROUP)`` radii, ``inflated (G, GROUP)`` radii plus the
    motion margin."""

    def __init__(self, members, body, inflated):
        self.members, self.body, self.inflated = members, body, inflated

    def inside(self, index: torch.Tensor, point: torch.Tensor) -> torch.Tensor:
        """``(n,)``: ``point (n, d)`` lies in the uninflated body at some configuration of run ``index (n,)``."""
        return ((point[:, None] - self.members[index]).norm(dim=-1) <= self.body[index]).any(-1)

    def children(self, index, centre, half):
        """The ``2^d`` half-size children of cubes ``(centre (n, d), half (n,))``, keeping those that meet
        some inflated ball of their run."""
        d = centre.shape[-1]
        half = half / 2
        signs = torch.tensor([[1.0 if c >> i & 1 else -1.0 for i in range(d)] for c in range(1 << d)],
                             dtype=centre.dtype, device=centre.device)  # (2^d, d)
        child = centre[:, None] + signs * half[:, None, None]  # (n, 2^d, d)
        gap = ((child[:, :, None] - self.members[index][:, None]).abs() - half[:, None, None, None]).clamp(min=0)
        keep = (gap.norm(dim=-1) <= self.inflated[index][:, None]).any(-1)  # (n, 2^d)
        n = keep.sum(-1)
        return index.repeat_interleave(n), child[keep], half.repeat_interleave(n)


__all__ = ["Certificate", "certify_path", "footprint_verdict", "standing_footprint", "uncertifiable", "FLOOR_M",
           "CHORD_MARGIN"]
