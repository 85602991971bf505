"""The crude planner for the offset path ``xi0``: a shortest route on a coarse grid of the map.

A trajectory optimiser started on the straight line through a thick wall sees no gradient to
follow (samples inside the wall are rejected); the paper allows ``xi0`` to come from "a crude and
fast planner". This one rasterises the map once (cached per map and robot size), inflates
obstacles by the robot's radius, and runs Dijkstra over the free cells (penalised near obstacles
so routes keep to the middle of corridors).
"""
from __future__ import annotations

import itertools
import math
import weakref
from dataclasses import dataclass

import numpy as np
import torch

from . import cache as disk_cache
from .maps.base import OccupancyMap
from .maps.morphology import inflate_and_pool
from .robots.base import Robot


@dataclass
class CoarseGrid:
    """A rasterised, inflated map: ``blocked`` and ``penalty`` of shape ``(H, W)`` (or ``(Z, H, W)``)."""

    origin: torch.Tensor  # (d,) lower corner, metres
    cell: float  # metres
    blocked: torch.Tensor  # bool: some body point would exceed p_block with the robot centred here
    penalty: torch.Tensor  # [0, 1]: occupancy within a clearance band, steers routes to corridor middles
    graph: tuple | None = None  # (penalty weight, free cells (F, d), sparse edge matrix, k-d tree of the cells,
    #                             the cells' centres (F, d) float64 metres), built on first use
    components: np.ndarray | None = None  # (F,) connected component of each free cell, built on first use
    distance: torch.Tensor | None = None  # like blocked: metres from each cell to the nearest blocked one, built on first use

    def free(self, q: torch.Tensor) -> torch.Tensor:
        """Whether configurations ``q (..., D)`` (position first) lie in free cells: ``(...)`` bool;
        off the grid is not free."""
        d = self.blocked.ndim
        i = torch.floor((q[..., :d] - self.origin.to(q)) / self.cell).long().flip(-1)  # (..., d): row-major
        blocked = self.blocked.to(q.device).contiguous()
        size, stride = torch.tensor(blocked.shape, device=q.device), torch.tensor(blocked.stride(), device=q.device)
        inside = ((i >= 0) & (i < size)).all(-1)
        flat = torch.where(inside, (torch.minimum(i.clamp(min=0), size - 1) * stride).sum(-1), 0)
        return inside & ~blocked.reshape(-1)[flat]

    def clearance(self, q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Metres from positions ``q (..., D)`` (first ``d`` coordinates) to the nearest blocked cell, and
        its gradient: ``(...)`` and ``(..., d)`` in ``q``'s dtype. The grid's distance transform (centre to
        centre; the robot's radius is already inflated into the blocked cells), computed on first use,
        interpolated multilinearly between cell centres; off the grid it reads 0, as a blocked cell."""
        d = self.blocked.ndim
        if self.distance is None:
            from scipy.ndimage import distance_transform_edt
            blocked = self.blocked.cpu().numpy()
            field = distance_transform_edt(~blocked) * self.cell if blocked.any() else np.full(blocked.shape, 1e6)
            self.distance = torch.from_numpy(np.pad(field, 1)).float()  # a ring of zeros: off the grid
        self.distance = table = self.distance.to(q.device)  # kept where it was last used
        u = ((q[..., :d] - self.origin.to(q)) / self.cell + 0.5).flip(-1)  # (..., d) row-major, in padded cells
        size = torch.tensor(table.shape, device=q.device)
        u = torch.minimum(u.clamp(min=0), (size - 1).to(u))
        i0 = torch.minimum(u.floor().long(), size - 2)
        f = u - i0
        value, grad = torch.zeros_like(u[..., 0]), torch.zeros_like(u)
        for corner in itertools.product((0, 1), repeat=d):
            c = torch.tensor(corner, device=q.device)
            at = table[tuple((i0 + c).unbind(-1))].to(q.dtype)
            w = torch.where(c.bool(), f, 1 - f)  # (..., d) this corner's weight along each axis
            value = value + at * w.prod(-1)
            for k in range(d):  # the weight's derivative along axis k
                grad[..., k] += at * torch.cat([w[..., :k], w[..., k + 1:]], -1).prod(-1) * (1.0 if corner[k] else -1.0)
        return value, grad.flip(-1) / self.cell

    def centre(self, i: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
        return self.origin.to(like) + (i.to(like) + 0.5) * self.cell


_CACHE: "weakref.WeakKeyDictionary[OccupancyMap, dict]" = weakref.WeakKeyDictionary()


def robot_radius(robot: Robot) -> float:
    """Largest distance (metres) of a body point from a mobile base's position: the robot's body at
    its zero configuration, in float64 whatever the robot's dtype. For the rigid mobile bases
    (points, discs, SE(2) footprints) the same at every configuration, and one number per robot, so
    the coarse grid of every query of that robot is the same one."""
    device = next((t.device for t in itertools.chain(robot.parameters(), robot.buffers())), None)
    with torch.no_grad():
        body = robot(torch.zeros(1, robot.dof, dtype=torch.float64, device=device))  # (1, U, d)
        return float(body.norm(dim=-1).max())


ROUTE_CLEARANCE_M = 0.3  # metres past the robot's radius within which a route is penalised near obstacles.
# Wider bands (0.6 until 2026-12) made the route follow the middle of a cluttered corridor, which
# wiggles with the clutter; the push (_keep_clearance) now keeps the margin, so 0.3 m suffices:
# ACES turning ratio 1.40 -> 1.25, mean clearance 0.140 -> 0.152 m (bench_core --sections smooth)

RADIUS_DECIMALS = 6  # coarse_grid builds with the radius rounded to a micrometre: float noise in it
# (a float32 robot's 0.2000000030) names and builds the same grid


def coarse_grid(occupancy_map: OccupancyMap, radius: float, p_block: float, cell: float = 0.1,
                clearance: float = ROUTE_CLEARANCE_M, chunk: int = 1 << 20) -> CoarseGrid:
    """Rasterise ``occupancy_map`` at half the cell size, inflate by ``radius`` and max-pool to ``cell``.

    A cell is blocked when the map exceeds ``p_block`` within ``radius`` of some point of the cell
    (a disc-shaped inflation, so doorways a robot fits through stay open); ``radius`` is first
    rounded to :data:`RADIUS_DECIMALS` places and the grid built with the rounded value.

    Cached under exactly what builds it (the map's tensors, the rounded radius, threshold, cell
    size, clearance band and chunk): in memory per map (until its tensors change), and, for a map
    whose tensors are those it was last saved or loaded with (:func:`torchsgfp.cache.mark_saved`:
    :func:`torchsgfp.maps.load_map`'s trained maps, :meth:`HilbertMap.load`), also on disk
    (:mod:`torchsgfp.cache`, ``coarse-<key>.pt``) with its route graph (:func:`grid_route`'s
    default), so another process reads both instead of building them again. A map changed since
    (a training step, a finite difference) writes nothing.
    """
    radius = round(float(radius), RADIUS_DECIMALS)
    key = (radius, float(p_block), float(cell), float(clearance), int(chunk))
    entry = _CACHE.setdefault(occupancy_map, {})
    state = disk_cache.state_token(occupancy_map)
    if key in entry and entry[key][0] == state:
        return entry[key][1]
    disk = _disk_key(occupancy_map, key)
    grid = disk_cache.read("coarse", disk, ".pt", _read_grid) if disk else None
    if grid is None:
        grid = _rasterise(occupancy_map, radius, p_block, cell, clearance, chunk)
        if occupancy_map.cheap_bound:
            _certify_centres(grid, occupancy_map, radius, p_block, chunk)
        if disk:
            _route_graph(grid, PENALTY_WEIGHT)
            _components(grid)
            disk_cache.write("coarse", disk, ".pt", lambda path: _write_grid(path, grid))
    entry[key] = (state, grid)
    return grid


GRID_VERSION = 4  # of coarse_grid's output (2: _certify_centres; 3: rasters of the verdict; 4: saved with its
#                  route graph, no corner cutting); in the disk key


def _certify_centres(grid: CoarseGrid, occupancy_map: OccupancyMap, radius: float, p_block: float,
                     chunk: int) -> None:
    """Block the free cells of ``grid`` where a disc of ``radius`` at the cell's centre is not
    bounded at or under ``p_block`` (:meth:`OccupancyMap.occupancy_bound`), in place.

    The raster's inflation is a disc over lattice points half a cell apart, which can miss the
    corner of a blocked cell that the disc at a cell's centre meets (a grid's bound is exact over
    its squares), so a gap that the disc does not fit through would read as free. Only for maps
    whose bound is cheap (``cheap_bound``); a point robot (radius 0) keeps a one-cell passage."""
    free = torch.nonzero(~grid.blocked)  # (F, d) row-major indices; a host read, once per grid
    for part in free.split(chunk):
        centres = grid.centre(part.flip(-1), grid.origin.new_zeros((), dtype=torch.float64))
        over = occupancy_map.occupancy_bound(centres.to(occupancy_map.bounds()), radius) > p_block
        grid.blocked[tuple(part[over].unbind(-1))] = True


def _disk_key(occupancy_map: OccupancyMap, key: tuple) -> str | None:
    """The disk cache key of ``occupancy_map``'s grid for ``key``: its saved contents, where it is
    computed (a raster on another device may round differently), torch's version and
    :data:`GRID_VERSION`; None for a map not as last saved or loaded."""
    saved = disk_cache.saved_fingerprint(occupancy_map)
    if saved is None:
        return None
    return disk_cache.key("coarse grid", GRID_VERSION, torch.__version__, occupancy_map.bounds().device.type, saved, key)


def _write_grid(path, grid: CoarseGrid) -> None:
    """Save ``grid`` and its route graph (built) at ``path``."""
    weight, _, matrix, _, _ = grid.graph
    torch.save({"origin": grid.origin.cpu(), "cell": grid.cell, "blocked": grid.blocked.cpu(),
                "penalty": grid.penalty.cpu(), "weight": weight, "data": torch.from_numpy(matrix.data),
                "indices": torch.from_numpy(matrix.indices), "indptr": torch.from_numpy(matrix.indptr),
                "components": torch.from_numpy(grid.components)}, path)


def _read_grid(path) -> CoarseGrid:
    """The grid :func:`_write_grid` saved at ``path``, its route graph with it (cells and k-d tree rebuilt)."""
    from scipy.sparse import csr_matrix

    saved = torch.load(path, weights_only=True)
    n = len(saved["indptr"]) - 1
    grid = CoarseGrid(saved["origin"], saved["cell"], saved["blocked"], saved["penalty"],
                      components=saved["components"].numpy())
    matrix = csr_matrix((saved["data"].numpy(), saved["indices"].numpy(), saved["indptr"].numpy()), shape=(n, n))
    grid.graph = (saved["weight"], *_with_cells(grid, matrix))
    return grid


def _rasterise(occupancy_map: OccupancyMap, radius: float, p_block: float, cell: float, clearance: float,
               chunk: int) -> CoarseGrid:
    """:func:`coarse_grid`'s raster, inflation and pooling, uncached: the map's raster in strips
    (:meth:`OccupancyMap.raster_strips`), each inflated and pooled while in cache
    (:func:`~torchsgfp.maps.morphology.inflate_and_pool`); linear in the raster's cells."""
    b = occupancy_map.bounds().double()
    fine = cell / 2
    counts = [2 * max(2, math.ceil(float(b[1, i] - b[0, i]) / cell)) for i in range(b.shape[1])]
    strips = occupancy_map.raster_strips(b[0], fine, counts, chunk)  # (..., H, W) at half the cell
    # blocked: a disc's maximum above p_block; penalty: the box maximum of the cells' occupancy
    blocked, pooled = inflate_and_pool(strips, counts[-1], p_block, radius / fine, math.ceil((radius + clearance) / cell))
    return CoarseGrid(b[0].to(pooled), cell, blocked, pooled.clamp(0, 1))


def _neighbours(d: int) -> np.ndarray:
    return np.array([s for s in itertools.product((-1, 0, 1), repeat=d) if any(s)])  # (S, d), x, y[, z]


def _corners(step: np.ndarray) -> list[np.ndarray]:
    """The offsets ``(d,)`` of the cells a move by ``step`` (one of :func:`_neighbours`) touches: every
    nonzero part of it (a diagonal move passes the corner of the cells beside it), itself last."""
    axes = np.nonzero(step)[0]
    parts = []
    for mask in range(1, 1 << len(axes)):
        part = np.zeros_like(step)
        for k, axis in enumerate(axes):
            if mask >> k & 1:
                part[axis] = step[axis]
        parts.append(part)
    return parts


def _graph(grid: CoarseGrid, penalty_weight: float):
    """Sparse graph of the free cells: nodes ``(F,)`` free cells in row-major order, edges to free
    neighbours, a diagonal one only where the cells beside it are free too (no cutting of a blocked
    cell's corner, which a move between cell centres would pass through). Symmetric: an edge weighs
    its length times the mean cost of its two cells, both ways.
    Built row by row (a node's edges in order of their neighbour, as a sorted CSR holds them), one
    array operation per neighbour direction: linear in the cells."""
    from scipy.sparse import csr_matrix  # SciPy's graph code where a route is searched, not at import

    free = np.pad(~grid.blocked.cpu().numpy(), 1)  # a ring of blocked cells round the grid
    cost = np.pad(1.0 + penalty_weight * grid.penalty.double().cpu().numpy(), 1).reshape(-1)
    at = np.flatnonzero(free)  # (F,) the free cells, row-major, in the padded grid
    n = len(at)
    node = np.full(free.size, -1, dtype=np.int64)
    node[at] = np.arange(n)
    stride = np.array(free.strides[::-1]) // free.itemsize  # x, y[, z]
    steps = sorted(_neighbours(free.ndim).tolist(), key=lambda s: int(np.dot(s, stride)))  # by neighbour: ascending nodes
    columns, weights = np.empty((n, len(steps)), dtype=np.int64), np.empty((n, len(steps)))
    own = cost[at]
    for k, step in enumerate(steps):
        other = at + int(np.dot(step, stride))
        target = node[other]
        for part in _corners(np.array(step))[:-1]:  # the cells whose corner a diagonal move passes: free too
            target = np.where(node[at + int(np.dot(part, stride))] >= 0, target, -1)
        columns[:, k] = target
        weights[:, k] = np.linalg.norm(step) * grid.cell * 0.5 * (own + cost[other])
    edge = columns >= 0
    matrix = csr_matrix((weights[edge], columns[edge], np.concatenate([[0], np.cumsum(edge.sum(1))])), shape=(n, n))
    return _with_cells(grid, matrix)


def _with_cells(grid: CoarseGrid, matrix) -> tuple:
    """``(cells (F, d) x, y[, z] order, matrix, k-d tree of the cells, centres (F, d) float64 metres)``
    for the graph ``matrix`` of ``grid``'s free cells (row-major, as :func:`_graph` numbers them)."""
    from scipy.spatial import cKDTree

    cells = np.ascontiguousarray(np.argwhere(~grid.blocked.cpu().numpy())[:, ::-1])
    centres = grid.centre(torch.from_numpy(cells), torch.zeros((), dtype=torch.float64)).numpy()
    return cells, matrix, cKDTree(cells) if len(cells) else None, centres


def _components(grid: CoarseGrid) -> np.ndarray:
    """Connected component of every free cell, ``(F,)`` (computed once per grid)."""
    if grid.components is None:
        from scipy.sparse.csgraph import connected_components

        grid.components = connected_components(grid.graph[2], directed=False)[1]
    return grid.components


def _nearest_cells(grid: CoarseGrid, x: torch.Tensor) -> np.ndarray:
    """``(B,)`` index of the free cell whose centre is nearest to each position ``x (B, d)`` (metres)."""
    tree = grid.graph[3]
    return tree.query((x.detach().cpu().double().numpy() - grid.origin.double().cpu().numpy()) / grid.cell - 0.5)[1]


PENALTY_WEIGHT = 3.0  # grid_route's default: a cell's cost is 1 + this times its penalty


def _route_graph(grid: CoarseGrid, penalty_weight: float) -> tuple:
    """``grid.graph`` for ``penalty_weight``, built (and the components reset) when it is not that one."""
    if grid.graph is None or grid.graph[0] != penalty_weight:
        grid.graph = (penalty_weight, *_graph(grid, penalty_weight))
        grid.components = None
    return grid.graph


def free_region(grid: CoarseGrid, x: torch.Tensor) -> torch.Tensor:
    """``(B,)`` long: the connected free region of ``grid`` that each position ``x (B, d)`` (metres)
    joins, as :func:`grid_route` decides (its nearest free cell's component); -1 for all on a grid
    with no free cell. Two positions of the same region are joined by a route."""
    if grid.graph is None:  # any weight connects the same cells: the default's graph, for grid_route to reuse
        _route_graph(grid, PENALTY_WEIGHT)
    if len(grid.graph[1]) == 0:
        return torch.full((x.shape[0],), -1, dtype=torch.long, device=x.device)
    return torch.from_numpy(_components(grid)[_nearest_cells(grid, x)]).to(x.device)


def _slow_envelope(half: torch.Tensor, slope: float, spacing: torch.Tensor) -> torch.Tensor:
    """The largest ``h <= half`` (``(B, n)``, metres) that changes by at most ``slope`` metres per metre
    along routes of equally spaced points (``spacing (B,)`` metres): ``h_i = min_j half_j + slope |s_i - s_j|``,
    by two running minima."""
    s = torch.arange(half.shape[1], device=half.device, dtype=half.dtype) * (spacing[:, None] * slope)
    ahead = torch.cummin(half - s, 1).values + s
    behind = torch.flip(torch.cummin(torch.flip(half + s, [1]), 1).values, [1]) - s
    return torch.minimum(ahead, behind)


def _window_mean(x: torch.Tensor, half: torch.Tensor) -> torch.Tensor:
    """Each point of ``x (B, n, d)`` replaced by the mean of the points within ``half (B, n)`` points
    of it (at most ``n - 1``), ``x`` continued beyond each end by its point reflection through that
    end (``x_{-k} = 2 x_0 - x_k``), so that a window at an end averages to the end itself.
    Fractional half-widths interpolate between the two integer windows, so the result moves
    continuously as the window grows. Sums by running totals: O(n) whatever the windows. Works
    on ``(B, d, n)`` internally: gathers along the last dimension are several times faster."""
    B, n, d = x.shape
    xt = x.transpose(1, 2).contiguous()  # (B, d, n)
    total = torch.cat([torch.zeros_like(xt[..., :1]), xt.cumsum(-1)], -1)  # (B, d, n + 1): total[k] = sum of x[:k]
    i = torch.arange(n, device=x.device)
    first, last = xt[..., :1], xt[..., -1:]

    def at(table: torch.Tensor, k: torch.Tensor) -> torch.Tensor:  # table (B, d, m), k (B, n) -> (B, d, n)
        return table.gather(-1, k.unsqueeze(1).expand(-1, d, -1))

    def extended(j: torch.Tensor) -> torch.Tensor:  # x at indices j (B, n) of the reflected continuation
        below, above = (j < 0).unsqueeze(1), (j > n - 1).unsqueeze(1)
        g = at(xt, torch.where(j < 0, -j, torch.where(j > n - 1, 2 * (n - 1) - j, j)).clamp(0, n - 1))
        return torch.where(below, 2 * first - g, torch.where(above, 2 * last - g, g))

    h = half.clamp(max=n - 1).floor().long()  # (B, n)
    frac = (half.clamp(max=n - 1) - h).unsqueeze(1)
    before, after = (h - i).clamp(min=0), (i + h - (n - 1)).clamp(min=0)  # reflected points at each end
    inner = at(total, (i + h).clamp(max=n - 1) + 1) - at(total, (i - h).clamp(min=0))
    left = 2 * first * before.unsqueeze(1) - (at(total, before + 1) - total[..., 1:2])
    right = 2 * last * after.unsqueeze(1) - (total[..., n - 1:n] - at(total, n - 1 - after))
    width = (2 * h + 1).unsqueeze(1).to(x)
    narrow = inner + left + right  # sum over the 2h + 1 points
    wide = narrow + extended(i - h - 1) + extended(i + h + 1)  # ... and over 2h + 3
    return ((1 - frac) * narrow / width + frac * wide / (width + 2)).transpose(1, 2)


ROUTE_MARGIN_M = 0.165  # metres (past the robot's radius, on the coarse grid) a smoothed route is pushed away from obstacles


PUSH_GAIN_MAX = 8.0  # largest factor by which a push's averaged move is scaled up to meet a point's shortfall


def _keep_clearance(smooth: torch.Tensor, free, clearance, spacing: torch.Tensor, margin: float, window: float,
                    pushes: int) -> torch.Tensor:
    """``smooth (B, n, D)`` (routes of equally spaced points, ``spacing (B,)`` metres) pushed up to
    ``margin`` metres away from obstacles where the free space allows: a point nearer than that
    (``clearance``, e.g. :meth:`CoarseGrid.clearance`) moves up the clearance's gradient by its
    shortfall, the moves averaged over ``window`` metres of route (so a route bends away in one broad
    sweep, not point by point; the ends stay), up to ``pushes`` times. In a passage narrower than
    ``2 margin`` this centres the route. A point's move that would leave the ``free`` space, or bring
    it nearer an obstacle, is not made: on a one-cell aisle's centre line (the clearance's ridge,
    where its interpolated gradient points to one side or the other) moves would zigzag the route
    across the aisle.

    Averaging dilutes the move of a short stretch (a post, a corner) by the share of the window it
    fills, so each push would make up only that share of its shortfall. Each averaged move is
    therefore scaled by a gain: at a short point, its shortfall over the averaged move's component
    up its gradient, averaged over the window weighted by shortfall, so that the gain, like the
    move, varies smoothly along the route and the route meets the margin in a few pushes instead of
    a score. The gain is at most :data:`PUSH_GAIN_MAX`, halved for a route each time a push left its
    worst interior shortfall larger (a passage too narrow for the margin, overshot side to side).
    A route stops when its worst shortfall is under a hundredth of the margin, or changed by less
    than that in a push. The ends do not move; their own shortfall does not keep a route pushing."""
    half = (window / 2 / spacing)[:, None].expand(-1, smooth.shape[1])  # (B, n) points
    cap = torch.full_like(spacing, PUSH_GAIN_MAX)  # (B,) each route's largest gain
    worst = torch.full_like(spacing, math.inf)  # (B,) metres: its worst interior shortfall, last push
    rows = torch.arange(smooth.shape[0], device=smooth.device)  # routes still short somewhere
    for _ in range(pushes):
        value, grad = clearance(smooth[rows])
        short = (margin - value).clamp(min=0)  # (R, n) metres
        short[:, 0], short[:, -1] = 0, 0
        now = short.amax(-1)
        stalled = (worst[rows] - now).abs() < 0.01 * margin  # moved on by under a hundredth of the margin
        near = (now > 0.01 * margin) & ~stalled  # a host read per push, outside any iteration loop
        cap[rows] = torch.where(now > worst[rows], (cap[rows] / 2).clamp(min=1.0), cap[rows])
        worst[rows] = now
        rows, short, grad, value = rows[near], short[near], grad[near], value[near]
        if len(rows) == 0:
            break
        up = grad / grad.norm(dim=-1, keepdim=True).clamp_min(1e-9)  # (R, n, d) unit, away from obstacles
        h = half[rows]
        averaged = _window_mean(_window_mean(short.unsqueeze(-1) * up, h), h)  # (R, n, d)
        along = (averaged * up).sum(-1)  # (R, n) metres the averaged move makes up at each point
        limit = cap[rows, None]
        ratio = torch.where(short > 0, short / along.clamp_min(short / limit), torch.zeros_like(short))
        weights = _window_mean(_window_mean(torch.stack([short * ratio, short], -1), h), h)  # (R, n, 2)
        gain = (weights[..., 0] / weights[..., 1].clamp_min(1e-12)).clamp(min=1.0).minimum(limit)  # (R, n)
        move = torch.zeros_like(smooth[rows])
        move[..., : up.shape[-1]] = gain.unsqueeze(-1) * averaged
        move[:, 0], move[:, -1] = 0, 0
        moved = smooth[rows] + move
        ok = free(moved) & (clearance(moved)[0] >= value)  # nor nearer to an obstacle (over a passage's ridge)
        smooth[rows] = torch.where(ok.unsqueeze(-1), moved, smooth[rows])
        rows = rows[(move.norm(dim=-1) * ok).amax(-1) > 1e-3]  # routes that still moved a millimetre
    return smooth


def safe_smooth_route(waypoints: torch.Tensor, free, widest: float | torch.Tensor = 3.0, narrowest: float = 0.25,
                      slope: float = 0.5, passes: int = 3, rounds: int = 5, num: int = 2048, clearance=None,
                      margin: float = ROUTE_MARGIN_M, push_window: float = 3.0, pushes: int = 20) -> torch.Tensor:
    """Routes ``(B, K, D)`` smoothed as much as their surroundings allow: ``(B, num, D)``.

    Each route is resampled at ``num`` points equally spaced along it and averaged ``passes`` times
    over a window of its own length that varies along it: ``widest`` metres (a number, or one per
    route ``(B,)``) in the open, narrower where the averaged route would not be ``free``
    (``(B, n, D) -> (B, n)`` bool, e.g. :func:`route_free`): a window rounds a corner over its width
    and so may cut a doorway's jamb. The window changes by at most ``slope`` metres per metre of
    route, so the route bends gradually from one width to the next (switching widths point by point
    would leave kinks). Where a point is not free, its window is halved and the route averaged
    again, up to ``rounds`` times; under ``narrowest`` it closes (the route itself); a point still
    not free after that keeps the route's own point. Beyond its ends a route is continued by its
    point reflection through them, so that a window there averages to the end itself: the ends stay
    where they are and a jog next to them is smoothed like any other. Each route on its own.

    A window rounds a corner on its inner side and may graze it. With ``clearance`` (``(B, n, D) ->
    ((B, n), (B, n, d))`` metres to the nearest obstacle and its gradient, e.g.
    :meth:`CoarseGrid.clearance`), the smoothed route is then pushed out to ``margin`` metres where
    the free space allows, its moves averaged over ``push_window`` metres (:func:`_keep_clearance`).
    """
    from .path import resample_by_arc_length

    route = resample_by_arc_length(waypoints, num)
    length = (route[:, 1:] - route[:, :-1]).norm(dim=-1).sum(-1)  # (B,)
    spacing = (length / (num - 1)).clamp_min(torch.finfo(route.dtype).tiny)
    widest = torch.as_tensor(widest, dtype=route.dtype, device=route.device).expand(route.shape[0])
    half = (widest / 2).unsqueeze(-1).expand(-1, num).clone()  # (B, num) metres
    out = route.clone()
    rows = torch.arange(route.shape[0], device=route.device)  # routes with a point not yet free
    with torch.no_grad():
        for attempt in range(rounds + 1):
            h = _slow_envelope(half[rows], slope, spacing[rows])
            smooth = route[rows]
            for _ in range(passes):
                smooth = _window_mean(smooth, h / spacing[rows, None])
            blocked = ~free(smooth)  # (R, num)
            out[rows] = torch.where(blocked.unsqueeze(-1), route[rows], smooth)
            if attempt == rounds:
                break
            half[rows] = torch.where(blocked, torch.where(h > narrowest, h / 2, torch.zeros_like(h)), half[rows])
            rows = rows[blocked.any(-1)]  # a host read per round, outside any iteration loop
            if len(rows) == 0:
                break
        if clearance is not None:
            out = _keep_clearance(out, free, clearance, spacing, margin, push_window, pushes)
    out[:, 0], out[:, -1] = waypoints[:, 0], waypoints[:, -1]
    return out


ROUTE_SLACK_M = 0.015  # metres: on a map with a cheap bound, a route's footprint is kept this far off what
#                         the verdict blocks. The certificate covers a sweep to within half its 1 cm check
#                         step (and its 2 mm floor): a route grazing a blocked square could not be certified


def route_free(grid: CoarseGrid, occupancy_map: OccupancyMap, robot: Robot, p_safe: float):
    """``(B, n, D) -> (B, n)`` bool for :func:`safe_smooth_route`: a configuration is free when its
    cell of ``grid`` is, or, in a blocked cell (the grid's inflation is conservative, and a start
    near a wall may lie in one), when the robot there reads at most ``p_safe`` on the map. On a map
    whose bound is cheap (``cheap_bound``: a grid), a configuration in a free cell is free only when
    its footprint balls grown by :data:`ROUTE_SLACK_M` are bounded at or under ``p_safe``: a free
    cell beside a blocked one is free only that far off it (a one-cell door keeps all but 3 cm)."""
    slack = occupancy_map.cheap_bound

    def free(q: torch.Tensor) -> torch.Tensor:
        out = grid.free(q)
        doubt = torch.nonzero(~out, as_tuple=True)  # host reads: outside any iteration loop
        if slack:
            held = torch.nonzero(out, as_tuple=True)
            centres, radii = robot.footprint_balls(q[held])
            grown = (radii.to(centres) + ROUTE_SLACK_M).expand(centres.shape[:-1])
            out[held] = occupancy_map.occupancy_bound(centres.to(occupancy_map.bounds()), grown).amax(-1) <= p_safe
        if len(doubt[0]):
            out[doubt] = occupancy_map.verdict_occupancy(robot(q[doubt])).amax(-1) <= p_safe
        return out
    return free


SEARCH_RADIUS = 8.0  # penalised metres: the first Dijkstra search radius, doubled until the start is reached
GOALS_PER_SEARCH = 256  # distinct goals searched at once (memory: this many rows of the graph's nodes)


def _routes(matrix, s_node: np.ndarray, g_node: np.ndarray, straight: np.ndarray, connected: np.ndarray
            ) -> tuple[np.ndarray, np.ndarray]:
    """Shortest routes from ``s_node (B,)`` to ``g_node (B,)`` over the graph ``matrix``: ``found (B,)``
    and the node chains ``(B, K)`` (start's node ... goal's node, padded with the goal's node; a query
    with no route gets its goal's node throughout).

    Dijkstra from each distinct goal, stopped at a search radius of four times the straight distance
    (at least :data:`SEARCH_RADIUS`) and widened by doubling for the queries it did not reach, the
    last time without limit: distances within a radius are exact, so every route is a shortest one,
    and a short query does not pay for a search of the whole map. The loop is over radii, not queries.
    Queries whose ends are not ``connected (B,)`` (different components) are not searched.
    """
    from scipy.sparse.csgraph import dijkstra

    B = len(s_node)
    found = np.zeros(B, dtype=bool)
    chains: list[tuple[np.ndarray, np.ndarray]] = []
    level = np.ceil(np.log2(np.maximum(1.0, 4.0 * straight / SEARCH_RADIUS))).astype(np.int64)
    last = int(level.max()) + 2  # the level searched without a limit
    pending = connected.copy()
    chains.append((np.nonzero(~connected)[0], g_node[~connected, None]))
    while pending.any():
        k = int(level[pending].min())
        limit = np.inf if k >= last else SEARCH_RADIUS * 2.0**k
        rows = np.nonzero(pending & (level <= k))[0]
        goals, which = np.unique(g_node[rows], return_inverse=True)
        which = which.reshape(-1)
        for part in range(0, len(goals), GOALS_PER_SEARCH):
            mine = (which >= part) & (which < part + GOALS_PER_SEARCH)
            b, w = rows[mine], which[mine] - part
            # directed: the graph is symmetric by construction (_graph), and SciPy would otherwise
            # symmetrise it again on every call (1 to 1.5 ms of a 1 to 5 ms search on Intel's grid)
            dist, pred = dijkstra(matrix, directed=True, indices=goals[part:part + GOALS_PER_SEARCH],
                                  return_predecessors=True, limit=limit)
            reached = np.isfinite(dist[w, s_node[b]])
            done = reached | np.isinf(limit)
            b, w, reached = b[done], w[done], reached[done]
            found[b] = reached
            chain = [np.where(reached, s_node[b], g_node[b])]  # walk the routes back towards their goals at once
            while (chain[-1] != g_node[b]).any():
                here = chain[-1]
                chain.append(np.where(here == g_node[b], here, pred[w, here]))
            chains.append((b, np.stack(chain, 1)))
            pending[b] = False
        level[rows[pending[rows]]] = k + 1
    K = max(c.shape[1] for _, c in chains)
    nodes = np.repeat(g_node[:, None], K, 1)
    for b, c in chains:
        nodes[b, : c.shape[1]] = c
    return found, nodes


def grid_route(grid: CoarseGrid, start: torch.Tensor, goal: torch.Tensor,
               penalty_weight: float = PENALTY_WEIGHT) -> tuple[torch.Tensor, torch.Tensor, list[str]]:
    """Shortest penalised routes on ``grid`` for ``B`` queries: ``start, goal (B, d)`` metres.

    Dijkstra over the free cells (SciPy, on the CPU) from each distinct goal, within growing search
    radii (:func:`_routes`); the routes are then read back for many queries at once, one predecessor
    step per round. A start or goal whose own cell is
    blocked (the inflation is conservative) joins the route at its nearest free cell.

    Returns ``waypoints (B, K, d)`` (start, cell centres, goal; padded by repeating the goal), ``found
    (B,)`` and ``why (B,)``: "" where a route was found, else which side is cut off (the smaller of the
    two free regions the start and goal lie in, with its area). A query with no route gets the straight
    segment.
    """
    _, cells, matrix, _, centres = _route_graph(grid, penalty_weight)
    B, d = start.shape
    line = start[:, None] + torch.linspace(0, 1, 2, dtype=start.dtype, device=start.device)[:, None] * (goal - start)[:, None]
    if len(cells) == 0:
        return line, torch.zeros(B, dtype=torch.bool, device=start.device), ["the coarse grid has no free cell"] * B
    s_node, g_node = _nearest_cells(grid, start), _nearest_cells(grid, goal)
    component = _components(grid)
    found, nodes = _routes(matrix, s_node, g_node, np.linalg.norm(centres[s_node] - centres[g_node], axis=-1),
                           component[s_node] == component[g_node])
    route = torch.from_numpy(centres[nodes]).to(start)
    waypoints = torch.cat([start[:, None], route, goal[:, None]], 1)
    lost = torch.from_numpy(~found).to(start.device)
    straight = start[:, None] + torch.linspace(0, 1, waypoints.shape[1], dtype=start.dtype,
                                               device=start.device)[:, None] * (goal - start)[:, None]
    waypoints = torch.where(lost[:, None, None], straight, waypoints)
    why = [""] * B
    if not found.all():
        sizes = np.bincount(component)
        area = grid.cell ** d
        for b in np.nonzero(~found)[0].tolist():
            s_size, g_size = sizes[component[s_node[b]]], sizes[component[g_node[b]]]
            side, size = ("start", s_size) if s_size <= g_size else ("goal", g_size)
            unit = "m^2" if d == 2 else "m^3"
            why[b] = (f"no route on the coarse grid: the {side} lies in a free region of {size * area:.3g} {unit} "
                      f"cut off from the {'goal' if side == 'start' else 'start'} (robot radius inflated, "
                      f"{grid.cell} m cells)")
    return waypoints, torch.from_numpy(found).to(start.device), why
