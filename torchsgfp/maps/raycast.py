"""Exact grid ray casting: a log-odds occupancy grid built from laser scans, and a simulated laser.

Independent of the Hilbert maps by design (no features, no learning): it is the ground truth an
online experiment judges its collisions against. Every beam is traced through the cells it
crosses exactly (the crossings of the beam with the grid lines, in order), so no cell is skipped
or counted twice by one beam.

- :class:`LogOddsGrid` :meth:`~LogOddsGrid.from_scans`: each cell sums ``l_occ`` for every beam
  ending in it and ``l_free`` for every beam passing through it.
- :meth:`LogOddsGrid.cast`: the range at which each ray first enters a solid cell.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
from scipy import ndimage
from scipy.spatial import cKDTree

from ..errors import InvalidInputError
from .carmen import LaserScans
from .grid import OccupancyGrid


def traverse(origin: torch.Tensor, direction: torch.Tensor, length: torch.Tensor, lower: torch.Tensor,
             cell: float, shape: tuple[int, int]) -> tuple[torch.Tensor, ...]:
    """The cells ``R`` rays cross, in order from their origins.

    Args:
        origin ``(R, 2)`` metres, direction ``(R, 2)`` unit vectors, length ``(R,)`` metres.
        lower ``(2,)``: grid corner; ``cell``: side, metres; ``shape``: cells along ``(x, y)``.

    Returns:
        ``(ray (P,), index (P,), enter (P,), last (P,))``: one entry per (ray, cell) crossed inside
        the grid, ``index`` the flat cell index ``ix * shape[1] + iy``, ``enter`` the distance along
        the ray where it enters the cell, ``last`` whether the ray ends in that cell.
    """
    n = math.ceil(float(length.max()) / cell) + 2 if len(length) else 0
    k = torch.arange(n + 1, dtype=origin.dtype, device=origin.device)
    rel = (origin - lower) / cell  # grid units
    crossings = []
    for axis in range(2):
        d = direction[:, axis:axis + 1]
        step = torch.where(d >= 0, 1.0, -1.0)
        first = torch.where(d >= 0, torch.floor(rel[:, axis:axis + 1]) + 1, torch.ceil(rel[:, axis:axis + 1]) - 1)
        lines = first + step * k  # grid lines crossed in order, (R, n + 1)
        t = (lines - rel[:, axis:axis + 1]) * cell / d.abs().clamp(min=1e-12) * step
        crossings.append(torch.where(d.abs() > 1e-12, t, torch.full_like(t, math.inf)))
    t = torch.cat([torch.zeros_like(length)[:, None], *crossings], 1).sort(-1).values
    t = torch.minimum(t, length[:, None])
    t = torch.cat([t, length[:, None]], 1)
    enter, leave = t[:, :-1], t[:, 1:]
    mid = origin[:, None] + (0.5 * (enter + leave))[..., None] * direction[:, None]
    ij = torch.floor((mid - lower) / cell).long()
    inside = ((ij >= 0) & (ij < torch.tensor(shape, device=ij.device))).all(-1)
    real = leave > enter + 1e-9 * cell
    last = real & (leave >= length[:, None])
    keep = real & inside
    ray = torch.arange(len(origin), device=origin.device)[:, None].expand_as(enter)
    return ray[keep], (ij[..., 0] * shape[1] + ij[..., 1])[keep], enter[keep], last[keep]


@dataclass
class LogOddsGrid:
    """Summed log-odds of occupancy on a regular 2D grid.

    ``log_odds (W, H)`` indexed ``[ix, iy]``, cell ``[ix, iy]`` covering
    ``lower + (ix, iy) * cell`` to ``lower + (ix + 1, iy + 1) * cell``; ``hits`` and ``passes``
    ``(W, H)``: beams that ended in, and passed through, each cell.
    """

    log_odds: torch.Tensor
    hits: torch.Tensor
    passes: torch.Tensor
    lower: torch.Tensor
    cell: float

    @classmethod
    def from_scans(cls, scans: LaserScans, cell: float = 0.05, l_occ: float = 0.85, l_free: float = -0.4,
                   max_free_range: float = 20.0, pad: float = 1.0, chunk: int = 4096) -> "LogOddsGrid":
        """Trace every beam of ``scans`` on a grid of ``cell`` metres over all origins and end points
        (plus ``pad``). No-returns mark free space up to ``max_free_range``."""
        if not (cell > 0 and l_occ > 0 and l_free < 0 and max_free_range > 0):
            raise InvalidInputError("need cell > 0, l_occ > 0, l_free < 0 and max_free_range > 0")
        if len(scans.range) == 0:
            raise InvalidInputError("scans hold no beams")
        direction = torch.stack([scans.angle.cos(), scans.angle.sin()], -1)
        length = torch.where(scans.hit, scans.range, scans.range.clamp(max=max_free_range))
        ends = scans.origin + length[:, None] * direction
        lower = torch.minimum(scans.origin.amin(0), ends.amin(0)) - pad
        upper = torch.maximum(scans.origin.amax(0), ends.amax(0)) + pad
        shape = tuple(int(v) for v in torch.ceil((upper - lower) / cell).long())
        hits = torch.zeros(shape[0] * shape[1], dtype=torch.long)
        passes = torch.zeros_like(hits)
        for sl in torch.argsort(length).split(chunk):  # rays of like length together: little padding
            ray, index, _, last = traverse(scans.origin[sl], direction[sl], length[sl], lower, cell, shape)
            ended = last & scans.hit[sl][ray]
            hits += torch.bincount(index[ended], minlength=len(hits))
            passes += torch.bincount(index[~ended], minlength=len(hits))
        hits, passes = hits.view(shape), passes.view(shape)
        return cls(l_occ * hits + l_free * passes, hits, passes, lower, float(cell))

    @property
    def known(self) -> torch.Tensor:
        """``(W, H)`` bool: some beam ended in or crossed the cell."""
        return (self.hits + self.passes) > 0

    @property
    def occupied(self) -> torch.Tensor:
        """``(W, H)`` bool: positive log-odds."""
        return self.log_odds > 0

    def solid(self) -> torch.Tensor:
        """``(W, H)`` bool: what a simulated laser stops at: occupied cells and cells never observed
        (no beam ever saw through them, so nothing says the laser could)."""
        return self.occupied | ~self.known

    def occupancy_grid(self) -> OccupancyGrid:
        """The grid as an :class:`OccupancyGrid` (``sigmoid`` of the log-odds; unknown 0.5)."""
        p = torch.sigmoid(self.log_odds.double())
        return OccupancyGrid(p.T.contiguous(), self.cell, origin=self.lower)

    def cells_of(self, points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``points (..., 2)`` -> ``(ix, iy)`` cell indices (clamped to the grid) and ``inside (...)``."""
        ij = torch.floor((points.double() - self.lower) / self.cell).long()
        size = torch.tensor(self.log_odds.shape)
        inside = ((ij >= 0) & (ij < size)).all(-1)
        ij = torch.minimum(ij.clamp(min=0), size - 1)
        return ij, inside

    def cast(self, origin: torch.Tensor, angles: torch.Tensor, max_range: float,
             solid: torch.Tensor | None = None, segment: float = 2.0) -> torch.Tensor:
        """Exact ranges of rays from ``origin (2,)`` at world ``angles (R,)`` to the first entry into a
        ``solid`` cell (default :meth:`solid`), metres ``(R,)``; ``max_range`` where none is met
        (and beyond the grid). Rays are traced ``segment`` metres at a time."""
        solid = (self.solid() if solid is None else solid).reshape(-1)
        direction = torch.stack([angles.double().cos(), angles.double().sin()], -1)
        out = torch.full((len(angles),), float(max_range), dtype=torch.float64)
        open_rays = torch.arange(len(angles))
        reached = 0.0
        while len(open_rays) and reached < max_range:  # stretches of `segment` m: most rays stop early
            length = min(segment, max_range - reached)
            o = origin.double().reshape(1, 2) + reached * direction[open_rays]
            ray, index, enter, _ = traverse(o, direction[open_rays], torch.full((len(open_rays),), length,
                                            dtype=torch.float64), self.lower, self.cell, tuple(self.log_odds.shape))
            blocked = solid[index]
            hit = torch.full((len(open_rays),), math.inf, dtype=torch.float64)
            hit.scatter_reduce_(0, ray[blocked], enter[blocked], "amin")
            done = torch.isfinite(hit)
            out[open_rays[done]] = reached + hit[done]
            open_rays, reached = open_rays[~done], reached + length
        return out

    def wall_distance(self, walls: torch.Tensor | None = None) -> "WallDistance":
        """Distances to the ``walls (W, H)`` cells, default :meth:`solid` (see :class:`WallDistance`)."""
        return WallDistance(self, self.solid() if walls is None else walls)


class WallDistance:
    """Distance from points to the nearest ``walls (W, H)`` cell of a :class:`LogOddsGrid`, metres.

    The exact Euclidean distance to the nearest wall cell's centre (a k-d tree over the wall cells
    that border a free one, the only ones that can be nearest from outside), less half a cell
    diagonal: a lower bound of the distance to the wall squares, so no collision is missed.
    Points inside a wall read 0.
    """

    def __init__(self, grid: LogOddsGrid, walls: torch.Tensor):
        w = walls.numpy()
        inner = ndimage.binary_erosion(w, structure=np.ones((3, 3), dtype=bool), border_value=1)
        border = np.argwhere(w & ~inner)
        self.grid, self.walls = grid, walls
        self.tree = cKDTree(grid.lower.numpy() + (border + 0.5) * grid.cell)

    def __call__(self, points: torch.Tensor) -> torch.Tensor:
        """``points (..., 2)`` -> ``(...)`` metres, float64."""
        flat = points.detach().double().reshape(-1, 2)
        dist, _ = self.tree.query(flat.cpu().numpy())
        out = (torch.from_numpy(dist) - self.grid.cell * math.sqrt(0.5)).clamp(min=0)
        ij, inside = self.grid.cells_of(flat)
        out[inside & self.walls[ij[:, 0], ij[:, 1]]] = 0.0
        return out.reshape(points.shape[:-1])


def range_noise(scans: LaserScans, grid: LogOddsGrid, max_range: float) -> float:
    """The laser's range noise (metres), estimated against ``grid``: the median absolute deviation
    (times 1.4826) of recorded minus cast ranges over the hits whose cast range agrees within
    0.5 m. It includes the grid's quantisation and any pose error, so it is an upper estimate."""
    residuals = []
    for s in torch.unique(scans.scan).tolist():
        keep = (scans.scan == s) & scans.hit
        if not bool(keep.any()):
            continue
        cast = grid.cast(scans.origin[keep][0], scans.angle[keep], max_range, solid=grid.occupied)
        residuals.append(scans.range[keep] - cast)
    r = torch.cat(residuals)
    r = r[r.abs() < 0.5]
    return float(1.4826 * (r - r.median()).abs().median())


__all__ = ["LogOddsGrid", "WallDistance", "traverse", "range_noise"]
