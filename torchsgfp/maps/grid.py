"""Occupancy grids in 2D and 3D, interpolated (bi/trilinear) so they have spatial gradients."""
from __future__ import annotations

import math
from typing import TYPE_CHECKING

import torch
import torch.nn.functional as F

from .. import validate
from ..errors import InvalidInputError
from .base import OccupancyMap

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
        shape = points.shape[:-1]
        rel = self._to_grid_frame(points.reshape(-1, self.dim))
        size = torch.tensor(self.grid.shape[::-1], dtype=rel.dtype, device=rel.device) * self.resolution
        norm = 2 * rel / size - 1  # grid_sample coordinates: -1 / +1 at the outer cell edges
        grid = (self.grid.to(points.dtype) - 0.5)[(None,) * 2]  # zero padding -> prior 0.5 outside
        where = norm.view(1, -1, *([1] * (self.dim - 1)), self.dim)
        out = F.grid_sample(grid, where, mode="bilinear", padding_mode="zeros", align_corners=False)
        return (out.reshape(shape) + 0.5).clamp(0, 1)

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
