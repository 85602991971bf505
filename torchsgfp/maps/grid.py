"""Occupancy grids in 2D and 3D: cells as squares (cubes) for the safety verdict, interpolated
(bi/trilinear) for the planner's gradients."""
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
    """A regular grid of occupancy probabilities.

    The safety verdict (:meth:`verdict_occupancy`, :meth:`occupancy_bound`) reads each cell as holding
    its value over its whole closed square (cube in 3D); the planner's smooth reading
    (:meth:`occupancy`) interpolates linearly between cell centres, for its gradients.

    Args:
        probabilities: ``(H, W)`` (2D, row ``i`` at ``y = origin_y + (i + 0.5) * resolution``, column
            ``j`` at ``x``) or ``(Z, H, W)`` (3D, likewise with ``z``); values in ``[0, 1]``, unknown
            cells 0.5 (NaN is read as unknown).
        resolution: cell size, metres.
        origin: world position of the grid's lower corner, ``(d,)`` metres.
        yaw: rotation of the grid about z (2D only), radians (ROS map_server's origin yaw).

    Outside the grid both read the prior 0.5 (so do unknown cells: blocked at a ``p_safe`` under 0.5).
    """

    cheap_bound = True  # occupancy_bound reads max-pooled tables, then at most EXACT_CELLS cells: O(1) a ball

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

    def verdict_occupancy(self, points: torch.Tensor) -> torch.Tensor:
        """The grid as given (:meth:`OccupancyMap.verdict_occupancy`): each cell holds its value over its
        closed square (cube in 3D). ``points (..., d)`` metres -> ``(...)``: the value of the cell holding
        the point; on a boundary that cells share (to within rounding), the largest of them; outside
        the grid the prior 0.5."""
        u = self._to_grid_frame(points.reshape(-1, self.dim)) / self.resolution  # cell units from the corner
        lo, hi = self._cells(u, u, u.new_zeros(()))
        return self._range_max(lo, hi, points.dtype, points.device).reshape(points.shape[:-1])

    def occupancy_bound(self, centres: torch.Tensor, radius: torch.Tensor | float) -> torch.Tensor:
        """The largest :meth:`verdict_occupancy` over closed balls (:meth:`OccupancyMap.occupancy_bound`):
        the largest value of the cells whose closed squares (cubes) meet each ball.

        The cells meeting the ball's bounding box give an upper bound, those meeting its inscribed
        box a lower one, each from ``2^d`` windows of a max-pooled table (O(1) a ball). Where the two
        differ (a ball near a corner or wall) and the box holds at most :data:`EXACT_CELLS` cells, each
        of its cells is tested against the ball exactly (the distance from the centre to the cell's
        square); a larger ball keeps the box's bound, which is conservative.
        """
        d = self.dim
        shape = centres.shape[:-1]
        u = self._to_grid_frame(centres.reshape(-1, d)) / self.resolution
        r = (ball_radius(centres, radius).reshape(-1, 1) / self.resolution).to(u)
        lo, hi = self._cells(u - r, u + r, r)
        out = self._range_max(lo, hi, centres.dtype, centres.device)
        inner = self._range_max(*self._cells(u - r / math.sqrt(d), u + r / math.sqrt(d), r), centres.dtype, centres.device,
                                within=True)
        doubt = (out > inner) & ((hi - lo + 1).prod(-1) <= EXACT_CELLS)
        if doubt.any():
            out[doubt] = self._ball_max(u[doubt], r[doubt, 0], lo[doubt], hi[doubt]).to(out)
        return out.reshape(shape)

    def raster(self, lower: torch.Tensor, step: float, counts: list[int], chunk: int = 1 << 18) -> torch.Tensor:
        """:meth:`OccupancyMap.raster` read over the lattice's cells, not at their centres: each lattice
        cell gets the largest value of the grid's cells that meet its interior (its bounding box in
        the grid's frame, for a yawed grid), so that no blocked cell lies between lattice points. A
        lattice cell that only touches a grid cell, to within :data:`RASTER_SLACK` of a cell, does not
        read it: a lattice aligned with the grid reads each cell's own value."""
        d = self.dim
        axes = [lower[i].to(self.grid) + (torch.arange(n, dtype=self.grid.dtype, device=self.grid.device) + 0.5) * step
                for i, n in enumerate(counts)]
        mesh = torch.stack(torch.meshgrid(*axes[::-1], indexing="ij")[::-1], -1)  # (..., d), axis order x, y, z
        spread = abs(math.cos(self.yaw)) + abs(math.sin(self.yaw)) if self.yaw else 1.0
        half = step / 2 * spread / self.resolution - RASTER_SLACK  # cell units
        last = torch.tensor(self.grid.shape[::-1], device=mesh.device) + 1
        out = []
        for part in mesh.reshape(-1, d).split(chunk):
            u = self._to_grid_frame(part) / self.resolution
            lo = (torch.floor(u - half).long() + 1).clamp(min=0).minimum(last)  # padded index: cell + 1
            hi = (torch.ceil(u + half).long()).clamp(min=0).minimum(last).maximum(lo)
            out.append(self._range_max(lo, hi, self.grid.dtype, self.grid.device))
        return torch.cat(out).reshape(mesh.shape[:-1])

    def _cells(self, a: torch.Tensor, b: torch.Tensor, r: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Indices into the padded grid (:meth:`_max_table`) of the first and last cell, along each axis,
        whose closed extent meets ``[a, b]`` (``(P, d)`` cell units from the grid's corner; ``r`` the
        boxes' half-widths, for the rounding tolerance), widened by that tolerance; the ring stands for
        everything beyond the grid. Returns ``lo, hi`` long ``(P, d)``."""
        tol = _tolerance(a, b, r)
        last = torch.tensor(self.grid.shape[::-1], device=a.device) + 1  # the far ring, x, y(, z)
        lo = torch.ceil(a - tol).long().clamp(min=0).minimum(last)  # cell ceil(a) - 1, +1 for the ring
        hi = (torch.floor(b + tol).long() + 1).clamp(min=0).minimum(last)
        return lo, hi

    def _range_max(self, lo: torch.Tensor, hi: torch.Tensor, dtype: torch.dtype, device: torch.device,
                   within: bool = False) -> torch.Tensor:
        """Largest padded-grid value over the boxes of cells ``lo .. hi`` (``(P, d)``, inclusive) -> ``(P,)``,
        from ``2^d`` windows of the max-pooled table of side ``2^k``, the largest not above the box's
        shortest side: exact where no side exceeds ``2^(k+1)`` (a ball's box, off the grid's edge).
        Otherwise the windows cover more than the box (an upper bound), or, ``within``, only the
        box's first ``2^(k+1)`` cells along its longer sides (a lower bound)."""
        length = hi - lo + 1
        level = _log2(length.amin(-1))
        if within:
            hi = hi.minimum(lo + (2 << level)[:, None] - 1)
        else:
            level = torch.where(length.amax(-1) > 2 << level, _log2(length.amax(-1)), level)
        out = torch.empty(len(lo), dtype=dtype, device=device)
        for k in torch.unique(level).tolist():
            rows = level == k
            table = self._max_table(k, dtype, device)
            limit = torch.tensor(table.shape[::-1], device=lo.device) - 1
            first = lo[rows].minimum(limit)  # a window clamped into the table still covers the box's cells
            last = (hi[rows] - (1 << k) + 1).clamp(min=0).minimum(limit)
            best = torch.full((int(rows.sum()),), -1.0, dtype=dtype, device=device)
            for corner in range(1 << self.dim):
                pick = [last[:, i] if corner >> i & 1 else first[:, i] for i in range(self.dim)]
                best = torch.maximum(best, table[tuple(reversed(pick))].to(best))
            out[rows] = best
        return out

    def _ball_max(self, u: torch.Tensor, r: torch.Tensor, lo: torch.Tensor, hi: torch.Tensor) -> torch.Tensor:
        """Largest value of the cells ``lo .. hi`` (padded indices, ``(P, d)``) whose closed squares meet
        the balls ``u (P, d)``, ``r (P,)`` (cell units) -> ``(P,)``; the ring's cells extend to infinity."""
        d = self.dim
        padded = self._max_table(0, u.dtype, u.device)
        last = torch.tensor(padded.shape[::-1], device=u.device) - 1
        side = int((hi - lo + 1).amax())  # a host read, once a call
        offsets = torch.stack(torch.meshgrid(*[torch.arange(side, device=u.device)] * d, indexing="ij"), -1).view(-1, d)
        reach = (r + _tolerance(u, u, r[:, None]).amax(-1)) ** 2
        out = []
        for rows in torch.arange(len(u), device=u.device).split(max(1, (1 << 20) // len(offsets))):
            cell = lo[rows, None] + offsets  # (A, M, d)
            inside = (cell <= hi[rows, None]).all(-1)
            cell = cell.minimum(last)
            low = torch.where(cell == 0, -math.inf, cell - 1.0).to(u)  # the cell's extent, cell units
            high = torch.where(cell == last, math.inf, cell.to(u))
            centre = u[rows, None]
            gap = (low - centre).clamp(min=0) + (centre - high).clamp(min=0)
            meets = inside & ((gap**2).sum(-1) <= reach[rows, None])
            value = padded[tuple(reversed(cell.unbind(-1)))].to(u)
            out.append(torch.where(meets, value, torch.full_like(value, -1.0)).amax(-1))
        return torch.cat(out)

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


RASTER_SLACK = 1e-3  # cells: how far a lattice cell may overlap a grid cell in raster() without reading it
EXACT_CELLS = 1024  # most cells of a ball's box that occupancy_bound tests one by one (32 x 32, about 10^3)


def _tolerance(a: torch.Tensor, b: torch.Tensor, r: torch.Tensor) -> torch.Tensor:
    """Cell units by which boxes ``[a, b]`` are widened against rounding (of the frame change and the
    division by the resolution): a few units in the last place of the largest coordinate."""
    return 8 * torch.finfo(a.dtype).eps * (torch.maximum(a.abs(), b.abs()) + r + 1)


def _log2(n: torch.Tensor) -> torch.Tensor:
    """``floor(log2 n)`` of positive integers ``n``."""
    return torch.floor(torch.log2(n.to(torch.float64))).long()


def _tensor(value, name: str) -> torch.Tensor:
    """``value`` (a tensor, array or nested list of numbers) as a tensor; :class:`InvalidInputError` naming
    ``name`` otherwise."""
    try:
        return torch.as_tensor(value)
    except (TypeError, ValueError, RuntimeError) as exc:
        raise InvalidInputError(f"{name} must be an array of numbers, got {type(value).__name__} ({exc})") from None
