"""A crude planner for the offset path ``xi0`` of arms: via configurations found on a lazy roadmap.

For a mobile base the planner starts from a route searched on a coarse grid of the map
(:mod:`torchsgfp.offset`); an arm's configuration space has no such grid, so ``plan()`` starts arms
on the straight line in joint space. When that line runs deep through an obstacle, most samples
along it are rejected and the optimiser can stall (the planar arm of ``experiments/planar_arm.py``
pushes against a block for 500 iterations). :func:`via_offset` finds a few *via configurations*
instead, with a small lazy probabilistic roadmap in joint space:

1. A segment ``a -> b`` in joint space is *clear* when no body point exceeds the occupancy
   ``p_block`` and the robot does not collide with itself at configurations spaced at most
   ``edge_step`` apart along it (both ends included).
   A clear straight line from start to goal is returned as it is.
2. Otherwise configurations are drawn in batches of ``samples`` (at most :data:`DRAW_ROUNDS` batches,
   until ``samples`` of them are clear), a fraction ``uniform`` of them uniformly within
   the joint limits (less a ``margin``, so that the smooth ``xi0`` fitted through them stays inside
   the limits; where a joint has no limits, within the start-goal distance of both) and the rest
   around random points of the straight line (Gaussian, standard deviation ``spread`` times the
   start-goal distance). Those whose body points are all clear become nodes, with the start and
   the goal; each is joined to its ``neighbours`` nearest nodes (joint-space distance). A roadmap
   of a quarter of ``samples`` nodes (at least :data:`SMALL_ROADMAP`) is tried first, most detours
   need no more; the full roadmap is drawn when it finds no route.
3. Lazy search: the shortest route on the roadmap is found (Dijkstra, SciPy), its unchecked edges
   are checked in one batched query and blocked ones removed, until a route of clear edges is
   found or ``rounds`` run out (then the straight line is returned, marked not clear). Each batch
   also checks the unchecked edges of the route the search would take next were those blocked: most
   rounds find a blocked edge, and the next round's edges are then already known.
4. Via configurations that a clear straight segment can skip are dropped, and the polyline is
   resampled to ``points`` configurations evenly spaced in joint space: the waypoints
   ``plan(..., offset=waypoints)`` fits ``xi0`` to.

Randomness comes only from ``seed``. The search is crude on purpose: its checks are sparse and its
answer need not be safe. The optimiser makes it so, and ``plan()``'s dense check decides.
"""
from __future__ import annotations

import math

import numpy as np
import torch

from .errors import InvalidInputError
from .maps.base import OccupancyMap
from .validate import check_points
from .path import resample_by_arc_length
from .robots.base import Robot

SMALL_ROADMAP = 16  # via_offset first tries a roadmap of a quarter of `samples` nodes (at least this many)
VIA_POINTS = 64  # waypoints via_offset returns per query by default
DRAW_ROUNDS = 8  # batches of `samples` configurations the roadmap draws at most, to find `samples` clear ones

@torch.no_grad()
def segment_occupancy(occupancy_map: OccupancyMap, robot: Robot, a: torch.Tensor, b: torch.Tensor,
                      checks: int = 12, reduce: bool = True) -> torch.Tensor:
    """Largest occupancy over the body points of ``checks`` configurations on each segment ``a -> b``.

    Args:
        a, b: ``(..., D)`` segment ends (radians / metres), broadcast together.
        checks: configurations per segment, both ends included.
        reduce: take the largest over the segment too.

    Returns:
        ``(...)``, or ``(checks, ...)`` per configuration when not ``reduce``; ``1`` where some body
        point leaves the map's bounds (unknown space counts as blocked) or the robot collides with
        itself.
    """
    s = torch.linspace(0, 1, checks, dtype=a.dtype, device=a.device).view(-1, *([1] * (a.ndim)))
    q = a + s * (b - a)  # (checks, ..., D)
    body = robot(q)  # (checks, ..., U, d)
    occ = occupancy_map.verdict_occupancy(body).masked_fill(~occupancy_map.contains(body), 1.0).amax(-1)
    depth = robot.self_collision(q)  # (checks, ...) or None
    if depth is not None:
        occ = occ.masked_fill(depth > 0, 1.0)
    return occ.amax(0) if reduce else occ


def _steps(a: torch.Tensor, b: torch.Tensor, edge_step: float) -> int:
    """Configurations to check on the segments ``a -> b`` (``(..., D)``): at most ``edge_step`` apart."""
    return min(256, max(2, math.ceil(float((b - a).norm(dim=-1).max()) / edge_step) + 1))


def _clear(occupancy_map, robot, a, b, p_block: float, edge_step: float) -> torch.Tensor:
    """``(...)`` bool: the segments ``a -> b`` pass the check of step 1 of the module notes."""
    return segment_occupancy(occupancy_map, robot, a, b, _steps(a, b, edge_step)) <= p_block


def _roadmap(occupancy_map, robot, a, b, lo, hi, p_block, samples, neighbours, uniform, spread, edge_step,
             rounds, gen) -> list[torch.Tensor] | None:
    """Via configurations of a clear roadmap route ``a -> b`` (ends excluded), or ``None``."""
    D = a.shape[-1]
    length = float((b - a).norm())
    like = dict(dtype=a.dtype, device=a.device)
    box_lo = torch.where(torch.isfinite(lo), lo, torch.minimum(a, b) - length)
    box_hi = torch.where(torch.isfinite(hi), hi, torch.maximum(a, b) + length)
    n_far = int(samples * uniform)
    n_near = samples - n_far
    kept: list[torch.Tensor] = []
    for _ in range(DRAW_ROUNDS):  # draw until `samples` clear nodes (or DRAW_ROUNDS batches)
        far = box_lo + (box_hi - box_lo) * torch.rand(n_far, D, generator=gen, **like)
        t = torch.rand(n_near, 1, generator=gen, **like)
        near = a + t * (b - a) + spread * length * torch.randn(n_near, D, generator=gen, **like)
        c = torch.minimum(torch.maximum(torch.cat([far, near]), lo), hi)
        kept.append(c[segment_occupancy(occupancy_map, robot, c, c, 1) <= p_block])
        if sum(len(k) for k in kept) >= samples:
            break
    nodes = torch.cat([a[None], b[None], *kept])[: samples + 2]  # (n, D): 0 the start, 1 the goal
    n = len(nodes)
    dist = torch.cdist(nodes.double(), nodes.double()).cpu().numpy()
    k = min(neighbours, n - 1)
    near_idx = np.argsort(dist, axis=1)[:, 1:k + 1]
    weight = np.full((n, n), np.inf)
    rows = np.repeat(np.arange(n), k)
    weight[rows, near_idx.reshape(-1)] = dist[rows, near_idx.reshape(-1)]
    weight = np.minimum(weight, weight.T)  # undirected
    weight[0, 1] = weight[1, 0] = np.inf  # the straight line, found blocked before the roadmap
    checked = np.zeros((n, n), dtype=bool)
    for _ in range(rounds):
        route = _shortest(weight)
        if route is None:
            return None
        edges = [(i, j) for i, j in zip(route[:-1], route[1:]) if not checked[i, j]]
        if not edges:
            return [nodes[i] for i in route[1:-1]]
        # checked in the same batch: the unchecked edges of the route the search would take next,
        # were these blocked (most rounds find a blocked edge; a clear route wastes the extra checks)
        trial = weight.copy()
        for u, v in edges:
            trial[u, v] = trial[v, u] = np.inf
        second = _shortest(trial) or []
        edges += [(i, j) for i, j in zip(second[:-1], second[1:])
                  if not checked[i, j] and (i, j) not in edges and (j, i) not in edges]
        i, j = (torch.tensor(v, device=a.device) for v in zip(*edges))
        ok = _clear(occupancy_map, robot, nodes[i], nodes[j], p_block, edge_step).cpu().numpy()
        for (u, v), good in zip(edges, ok):
            checked[u, v] = checked[v, u] = True
            if not good:
                weight[u, v] = weight[v, u] = np.inf
    return None


def _shortest(weight: np.ndarray) -> list[int] | None:
    """The shortest route from node 0 to node 1 of the undirected graph ``weight (n, n)`` (``inf``: no
    edge), as node indices, or ``None`` when none joins them."""
    from scipy.sparse import csr_matrix  # SciPy's graph code where a roadmap is searched, not at import
    from scipy.sparse.csgraph import dijkstra

    finite = np.isfinite(weight)
    graph = csr_matrix((weight[finite], np.nonzero(finite)), shape=weight.shape)
    cost, pred = dijkstra(graph, directed=False, indices=0, return_predecessors=True)
    if not np.isfinite(cost[1]):
        return None
    route = [1]
    while route[-1] != 0:
        route.append(int(pred[route[-1]]))
    return route[::-1]


def _shortcut(occupancy_map, robot, chain: list[torch.Tensor], p_block: float, edge_step: float) -> list[torch.Tensor]:
    """Drop via configurations whose neighbours a clear straight segment joins (greedy, from the start:
    from each kept configuration, the farthest one a clear segment reaches, all candidates checked at once).
    The chain's own ends are not joined: that straight line was found blocked before the roadmap."""
    nodes = torch.stack(chain)
    out, i = [chain[0]], 0
    while i < len(chain) - 1:
        last = len(chain) - (i == 0)  # from the start, the goal is not a candidate
        later = torch.arange(i + 2, last, device=nodes.device)  # i + 1 is joined by the route itself
        j = i + 1
        if len(later):
            ok = _clear(occupancy_map, robot, nodes[i].expand(len(later), -1), nodes[later], p_block, edge_step)
            if bool(ok.any()):
                j = int(later[ok].max())
        out.append(chain[j])
        i = j
    return out


def via_offset(occupancy_map: OccupancyMap, robot: Robot, start, goal, *, p_block: float = 0.3,
               samples: int = 256, neighbours: int = 10, uniform: float = 0.5, spread: float = 0.3,
               edge_step: float = 0.1, rounds: int = 200, points: int = VIA_POINTS, margin: float = 0.1,
               seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """Waypoints from ``start`` to ``goal`` through via configurations of a lazy roadmap (module notes).

    Args:
        occupancy_map, robot: as for :func:`torchsgfp.plan`.
        start, goal: ``(D,)`` or ``(B, D)`` configurations (radians / metres).
        p_block: a checked configuration is clear when none of its body points exceeds this occupancy
            (or, for a query whose start or goal reads more, that occupancy).
        samples: clear configurations wanted per query, the roadmap's nodes (drawn in batches of
            this size, at most :data:`DRAW_ROUNDS` batches).
        neighbours: each node's edges to its nearest nodes.
        uniform: the fraction of samples drawn uniformly within the joint limits (the rest near the
            straight line); far samples find detours such as folding an arm to pass an obstacle.
        spread: standard deviation of the samples near the line, in start-goal distances.
        edge_step: largest joint-space step between checked configurations of a segment (rad / m).
        rounds: lazy search rounds (each checks the unchecked edges of one shortest route).
        points: waypoints returned per query.
        margin: samples keep this far inside each joint's limits (radians / metres; at most a tenth
            of the joint's range).
        seed: seeds the draws.

    Returns:
        ``waypoints (B, points, D)`` (start first, goal last) for ``plan(..., offset=waypoints)``, and
        ``clear (B,)`` bool: a clear route was found (else the waypoints are the straight line).
    """
    if not (isinstance(p_block, (int, float)) and 0 < p_block < 1):
        raise InvalidInputError(f"p_block must be a probability in (0, 1), got {p_block!r}")
    for name, value in (("uniform", uniform), ("spread", spread), ("margin", margin)):
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0) or (
                name == "uniform" and value > 1):
            raise InvalidInputError(f"{name} must be a finite number >= 0{' and <= 1' if name == 'uniform' else ''}, "
                                    f"got {value!r}")
    if not (isinstance(edge_step, (int, float)) and math.isfinite(edge_step) and edge_step > 0):
        raise InvalidInputError(f"edge_step must be a finite number > 0, got {edge_step!r}")
    for name, value, least in (("samples", samples, 0), ("neighbours", neighbours, 1), ("rounds", rounds, 1),
                               ("points", points, 2)):
        if isinstance(value, bool) or not (isinstance(value, int) and value >= least):
            raise InvalidInputError(f"{name} must be an integer >= {least}, got {value!r}")
    like = occupancy_map.bounds()
    dtype = like.dtype if like.is_floating_point() else torch.float64
    start = torch.atleast_2d(torch.as_tensor(start, dtype=dtype, device=like.device))
    goal = torch.atleast_2d(torch.as_tensor(goal, dtype=dtype, device=like.device))
    check_points(start, robot.dof, "start")
    check_points(goal, robot.dof, "goal")
    if start.shape[0] != goal.shape[0]:
        start, goal = torch.broadcast_tensors(start, goal)
    limits = robot.joint_limits
    if limits is None:
        limits = torch.tensor([[-math.inf], [math.inf]], dtype=dtype, device=like.device).expand(2, robot.dof)
    lo, hi = limits.to(start)
    inset = torch.minimum(torch.full_like(lo, float(margin)), 0.1 * (hi - lo))
    lo, hi = lo + inset, hi - inset
    gen = torch.Generator(device=start.device).manual_seed(seed)
    out, clear = [], []
    for a, b in zip(start, goal):
        with torch.no_grad():  # a start or goal near an obstacle must not block its own edges
            limit = max(p_block, float(occupancy_map.verdict_occupancy(robot(torch.stack([a, b]))).max()))
        via: list[torch.Tensor] | None = []
        if not bool(_clear(occupancy_map, robot, a, b, limit, edge_step)):
            for size in (max(SMALL_ROADMAP, samples // 4), samples)[int(samples <= SMALL_ROADMAP):]:
                via = _roadmap(occupancy_map, robot, a, b, lo, hi, limit, size, neighbours, uniform, spread,
                               edge_step, rounds, gen)
                if via is not None:  # a small roadmap is enough for most detours; the full one otherwise
                    break
        clear.append(via is not None)
        chain = _shortcut(occupancy_map, robot, [a, *via, b], limit, edge_step) if via else [a, b]
        out.append(resample_by_arc_length(torch.stack(chain)[None], points)[0])
    return torch.stack(out), torch.tensor(clear)


def via_routes(occupancy_map: OccupancyMap, query, seeds: torch.Tensor) -> torch.Tensor:
    """``plan(offset="via")``: :func:`via_offset`'s waypoints for each query of a validated
    :class:`~torchsgfp.problem.Query`, each seeded by its own seed (``seeds (B,)``), so a query's route
    is the same alone or in any batch; a query that failed validation gets the straight line.
    Returns ``(B, points, D)``."""
    u = torch.linspace(0, 1, VIA_POINTS, dtype=query.start.dtype, device=query.start.device)[:, None]
    routes = [via_offset(occupancy_map, query.robot, a, b, seed=int(s))[0][0] if ok else a + u * (b - a)
              for a, b, s, ok in zip(query.start, query.goal, seeds.tolist(), query.valid.tolist())]
    return torch.stack(routes)


__all__ = ["via_offset", "via_routes", "segment_occupancy"]
