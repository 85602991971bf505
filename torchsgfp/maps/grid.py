"""Occupancy grids in 2D and 3D, interpolated (bi/trilinear) so they have spatial gradients."""
from __future__ import annotations

import math
from typing import TYPE_CHECKING

import torch
import torch.nn.functional as F

from .. import validate
from ..errors import InvalidInputError
from .base import OccupancyMap, ball_radius

if TYPE_CHECKING:
    from .octomap import OctoMapData


class OccupancyGrid(OccupancyMap):
    """A regular grid of occupancy probabilities, linearly interpolated between cell centres.

    Args:
        probabilities: ``(H, W)`` (2D, row ``i`` at ``y = origin_y + (i + 0.5) * resolution``, column
            ``j`` at ``x``) or ``(Z, H, W)`` (3D, likewise with ``z``); values in ``[0, 1]``, unknown
            cells 0.5 (NaN is read as unknown).
        resolution: cell size, metres.
        origin: world position of the grid's lower corner, ``(d,)`` metres.
        yaw: rotation of the grid about z (2D only), radians (ROS map_server's origin yaw).

    Outside the grid the occupancy is the prior 0.5.
    """

    cheap_bound = True  # occupancy_bound reads max-pooled tables: O(1) a ball

    def __init__(self, probabilities: torch.Tensor, resolution: float, origin=None, yaw: float = 0.0):
        super().__init__()
        probabilities = _tensor(probabilities, "probabilities")
        if probabilities.ndim not in (2, 3) or min(probabilities.shape) < 2:
            raise InvalidInputError(
                f"probabilities must be a (H, W) or (Z, H, W) grid of at least 2 cells per axis, "
                f"got shape {tuple(probabilities.shape)}"
            )
        if probabilities.is_complex():
            raise InvalidInputError(f"probabilities must be real, got {probabilities.dtype}")
        if not probabilities.is_floating_point():
            probabilities = probabilities.double()
        probabilities = torch.nan_to_num(probabilities, nan=0.5)
        if (probabilities < 0).any() or (probabilities > 1).any():
            raise InvalidInputError("probabilities must lie in [0, 1]")
        resolution = validate.real(resolution, "resolution", gt=0)
        yaw = validate.real(yaw, "yaw")
        if yaw and probabilities.ndim == 3:
            raise InvalidInputError("yaw is supported for 2D grids only")
        d = probabilities.ndim
        origin = torch.zeros(d) if origin is None else _tensor(origin, "origin").double().flatten()
        if origin.numel() != d or not torch.isfinite(origin).all():
            raise InvalidInputError(f"origin must be {d} finite numbers, got {origin.tolist()}")
        self.resolution = resolution
        self.yaw = yaw
        self.register_buffer("grid", probabilities.clone())
        self.register_buffer("origin", origin.to(probabilities.dtype))

    @classmethod
    def from_octomap(cls, data: "OctoMapData", resolution: float | None = None,
                     dtype: torch.dtype = torch.float32, chunk: int = 1 << 22) -> "OccupancyGrid":
        """A 3D grid of an OctoMap's leaves (:func:`read_octomap`): occupied 1, free 0, unknown 0.5.

        Values are the leaves' maximum-likelihood states (``.bt`` files keep no log-odds), so
        interpolation gives 0.5 half-way between a free and an occupied voxel centre.

        The grid covers ``data.bounds()``: ``origin`` is its lower corner and ``grid`` has shape
        ``(Z, H, W)`` = cells along ``(z, y, x)``, ``ceil(extent / resolution)`` each (at least 2).
        Each leaf stands for its voxels of side ``data.resolution``; a cell takes the maximum over
        the voxels whose centres lie in it (occupied wins, as in OctoMap's inner nodes), 0.5 if it
        holds none (a centre on a cell boundary counts in the upper cell). With the default
        ``resolution = data.resolution`` the cells are the voxels, and a query at a voxel centre
        returns that voxel's value.

        Args:
            data: the OctoMap leaves, on any device (the grid is built there).
            resolution: cell side (m), at least ``data.resolution``; default ``data.resolution``.
            dtype: of the grid (float32: 4 bytes a cell, about 15 MB for the 0.08 m geb079 map).
            chunk: most (leaf, cell) pairs held at once while rasterising, bounding the memory
                beyond the grid itself to about ``40 * chunk`` bytes.

        Raises:
            InvalidInputError: an empty map, or a resolution below the map's.
        """
        if len(data) == 0:
            raise InvalidInputError("the OctoMap has no leaves to make a grid of")
        voxel = float(data.resolution)
        res = voxel if resolution is None else float(resolution)
        if not (math.isfinite(res) and res >= voxel * (1 - 1e-9)):
            raise InvalidInputError(f"resolution must be at least the OctoMap's {voxel} m, got {resolution!r}")
        dev = data.centres.device
        bounds = data.bounds().double()
        lower = bounds[0]
        shape = torch.ceil((bounds[1] - lower) / res - 1e-6).long().clamp(min=2)  # cells along x, y, z
        sizes = data.sizes.double()
        # Voxel keys (from the lower corner) of each leaf's first voxel, and its side in voxels.
        first_key = torch.round((data.centres.double() - sizes[:, None] / 2 - lower) / voxel).long()
        side = torch.round(sizes / voxel).long()[:, None]
        ratio = voxel / res
        # Cell of the leaf's first and last voxel centre; a centre on a cell boundary (up to
        # rounding) counts in the upper cell.
        first = torch.floor((first_key + 0.5) * ratio + 1e-9).long()
        span = torch.floor((first_key + side - 0.5) * ratio + 1e-9).long() - first + 1  # (L, 3) cells touched
        count = span.prod(-1)
        value = data.occupied.to(device=dev, dtype=dtype)
        flat = torch.full((int(shape.prod()),), -1.0, dtype=dtype, device=dev)  # -1: no voxel yet
        strides = torch.stack([torch.ones_like(shape[0]), shape[0], shape[0] * shape[1]])
        ends = torch.cumsum(count, 0)
        start = 0
        while start < len(count):  # chunks of whole leaves with about `chunk` pairs
            base = ends[start] - count[start]
            stop = max(int(torch.searchsorted(ends, base + chunk, right=True)), start + 1)
            n = count[start:stop]
            leaf = torch.repeat_interleave(torch.arange(start, stop, device=dev), n)
            local = torch.arange(int(n.sum()), device=dev) - (torch.cumsum(n, 0) - n).repeat_interleave(n)
            sx, sy = span[leaf, 0], span[leaf, 1]
            offset = torch.stack([local % sx, local // sx % sy, local // (sx * sy)], -1)
            cell = (first[leaf] + offset).minimum(shape - 1)
            flat.scatter_reduce_(0, (cell * strides).sum(-1), value[leaf], "amax")
            start = stop
        flat[flat < 0] = 0.5
        grid = flat.view(int(shape[2]), int(shape[1]), int(shape[0]))
        return cls(grid, res, origin=lower)

    @property
    def dim(self) -> int:
        return self.grid.ndim

    def _to_grid_frame(self, x: torch.Tensor) -> torch.Tensor:
        rel = x - self.origin.to(x)
        if self.yaw:
            c, s = math.cos(self.yaw), math.sin(self.yaw)
            rel = torch.stack([c * rel[..., 0] + s * rel[..., 1], -s * rel[..., 0] + c * rel[..., 1]], -1)
        return rel

    def occupancy(self, points: torch.Tensor) -> torch.Tensor:
        return self._interpolate(self._to_grid_frame(points.reshape(-1, self.dim))).reshape(points.shape[:-1])

    def _interpolate(self, rel: torch.Tensor) -> torch.Tensor:
        """Occupancy at points ``rel (P, d)`` given in the grid's frame (metres from its corner) -> ``(P,)``."""
        shape = rel.shape[:-1]
        size = torch.tensor(self.grid.shape[::-1], dtype=rel.dtype, device=rel.device) * self.resolution
        norm = 2 * rel / size - 1  # grid_sample coordinates: -1 / +1 at the outer cell edges
        grid = (self.grid.to(rel.dtype) - 0.5)[(None,) * 2]  # zero padding -> prior 0.5 outside
        where = norm.view(1, -1, *([1] * (self.dim - 1)), self.dim)
        out = F.grid_sample(grid, where, mode="bilinear", padding_mode="zeros", align_corners=False)
        return (out.reshape(shape) + 0.5).clamp(0, 1)

    def occupancy_bound(self, centres: torch.Tensor, radius: torch.Tensor | float) -> torch.Tensor:
        """Upper bound of the occupancy over balls (:meth:`OccupancyMap.occupancy_bound`), O(1) each.

        Bounded over the ball's box in the grid's frame. A box narrower than a cell is exact: the
        interpolation is multilinear between the grid lines through the cell centres, so its
        maximum over the box lies at a corner of the box cut by those lines (``3^d`` points). A
        wider box takes the largest cell whose centre lies within one cell of it along every axis
        (the interpolated value is a convex combination of those; outside the grid cells read 0.5):
        the maximum over a cube of ``n`` cells comes from ``2^d`` overlapping windows of a
        max-pooled table of side ``2^floor(log2 n)``.
        """
        d = self.dim
        shape = centres.shape[:-1]
        rel = self._to_grid_frame(centres.reshape(-1, d))
        x = rel / self.resolution - 0.5  # continuous cell index
        r = (ball_radius(centres, radius).reshape(-1, 1) / self.resolution).to(x)
        padded = self._max_table(0, centres.dtype, centres.device)
        size = torch.tensor(padded.shape[::-1], device=x.device)  # cells along x, y(, z), with the 0.5 ring
        lo = torch.floor(x - r).long() + 1  # +1: the ring
        n = (torch.ceil(x + r).long() + 1 - lo).amax(-1) + 1  # (P,) cube side in cells
        out = torch.full((len(x),), float(padded.max()), dtype=centres.dtype, device=centres.device)
        narrow = r[:, 0] < 0.5
        small = (n < size.min()) & ~narrow  # a larger cube sees the whole grid and its ring
        level = torch.floor(torch.log2(n.clamp(min=1).to(torch.float64))).long()
        for k in torch.unique(level[small]).tolist():
            rows = small & (level == k)
            table = self._max_table(k, centres.dtype, centres.device)
            limit = torch.tensor(table.shape[::-1], device=x.device) - 1
            first = lo[rows].clamp(min=0).minimum(limit)
            last = (lo[rows] + n[rows, None] - (1 << k)).clamp(min=0).minimum(limit)
            best = torch.full((int(rows.sum()),), -1.0, dtype=centres.dtype, device=centres.device)
            for corner in range(1 << d):  # the 2^d windows whose union is the cube
                pick = [last[:, i] if corner >> i & 1 else first[:, i] for i in range(d)]
                best = torch.maximum(best, table[tuple(reversed(pick))].to(best))
            out[rows] = best
        if narrow.any():
            out[narrow] = self._box_max(x[narrow], r[narrow]).to(out)
        return out.reshape(shape)

    def _box_max(self, x: torch.Tensor, r: torch.Tensor) -> torch.Tensor:
        """Exact largest occupancy over boxes ``x +- r`` (cell-index units, ``r (P, 1) < 0.5``)."""
        line = torch.floor(x + r).clamp(min=x - r)  # the grid line (cell centre) in each box, if any
        ticks = torch.stack([x - r, line, x + r], -1)  # (P, d, 3)
        corners = torch.cartesian_prod(*[torch.arange(3, device=x.device)] * self.dim).view(1, -1, self.dim)
        vertex = ticks.gather(-1, corners.expand(len(x), -1, -1).transpose(1, 2)).transpose(1, 2)  # (P, 3^d, d)
        value = self._interpolate(((vertex + 0.5) * self.resolution).reshape(-1, self.dim))
        return value.view(len(x), -1).amax(-1)

    def _max_table(self, level: int, dtype: torch.dtype, device: torch.device) -> torch.Tensor:
        """The grid padded by one ring of 0.5 and max-pooled over windows of side ``2^level`` at
        stride 1 (window ``j`` covers padded cells ``j .. j + 2^level - 1`` along each axis); cached."""
        key = (self.grid._version, self.grid.data_ptr(), dtype, device)
        if getattr(self, "_tables_key", None) != key:
            self._tables_key, self._tables = key, [F.pad(self.grid.to(dtype=dtype, device=device), [1, 1] * self.dim,
                                                        value=0.5)]
        while len(self._tables) <= level:
            table, step = self._tables[-1], 1 << (len(self._tables) - 1)
            for axis in range(self.dim):
                length = table.shape[axis] - step
                table = torch.maximum(table.narrow(axis, 0, length), table.narrow(axis, step, length))
            self._tables.append(table)
        return self._tables[level]

    def bounds(self) -> torch.Tensor:
        size = torch.tensor(self.grid.shape[::-1], dtype=self.origin.dtype, device=self.origin.device)
        if not self.yaw:
            return torch.stack([self.origin, self.origin + size * self.resolution])
        like = dict(dtype=self.origin.dtype, device=self.origin.device)
        corners = torch.tensor([[0, 0], [1, 0], [0, 1], [1, 1]], **like) * size * self.resolution
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        rot = torch.tensor([[c, s], [-s, c]], **like)
        world = corners @ rot + self.origin
        return torch.stack([world.amin(0), world.amax(0)])


def _tensor(value, name: str) -> torch.Tensor:
    """``value`` (a tensor, array or nested list of numbers) as a tensor; :class:`InvalidInputError` naming
    ``name`` otherwise."""
    try:
        return torch.as_tensor(value)
    except (TypeError, ValueError, RuntimeError) as exc:
        raise InvalidInputError(f"{name} must be an array of numbers, got {type(value).__name__} ({exc})") from None
