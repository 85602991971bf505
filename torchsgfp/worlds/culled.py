"""A scene's signed distance, exact near its obstacles and a cheap lower bound far from them.

A cost map reads the signed distance only within its reach ``epsilon`` of obstacles (its cost is 0
farther out), yet :meth:`Scene.distance` evaluates every primitive at every point. A
:class:`CulledDistance` first looks each point up in a voxel grid that stores, per voxel, a lower
bound on the signed distance anywhere in it (the distance at its centre less half its diagonal: a
signed distance is 1-Lipschitz). Points whose bound is at least ``reach`` get that bound (a value
below the true distance, and itself at least ``reach``); the others, and points outside the grid,
get the exact distance. So every value is at most the true distance, equal to it wherever the true
distance is under ``reach``, and at least ``reach`` wherever it is not: a cost or occupancy that
vanishes beyond ``reach`` is exactly the scene's, and a ball bound built on it (``distance - r``)
stays a valid, if looser, bound.
"""
from __future__ import annotations

import math

import torch

from ..errors import InvalidInputError
from .scene import Scene


class CulledDistance:
    """``points (..., d) -> (...)`` metres, callable like :meth:`Scene.distance` (module notes).

    Args:
        scene: the primitives.
        bounds: ``(2, d)`` metres, the box the voxel grid covers (points outside get the exact distance).
        reach: metres: the distance under which values are exact (at least the cost map's ``epsilon``).
        cell: voxel edge, metres.
    """

    def __init__(self, scene: Scene, bounds: torch.Tensor, reach: float, cell: float = 0.05):
        for name, value in (("reach", reach), ("cell", cell)):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise InvalidInputError(f"{name} must be a finite number > 0 (metres), got {value!r}")
        bounds = torch.as_tensor(bounds, dtype=torch.float64)
        if bounds.shape != (2, scene.dim) or not bool((bounds[1] > bounds[0]).all()):
            raise InvalidInputError(f"bounds must be (2, {scene.dim}) with upper > lower, got {bounds.tolist()}")
        self.scene, self.reach, self.cell = scene, float(reach), float(cell)
        self.origin = bounds[0]
        self.shape = torch.ceil((bounds[1] - bounds[0]) / cell).long().clamp(min=1)  # (d,) voxels per axis
        sizes = [int(n) + 2 for n in self.shape]  # with a border voxel either side
        if math.prod(sizes) >= 1 << 24:  # voxel indices are summed in float32: exact below 2^24
            raise InvalidInputError(f"cell {cell} m makes a voxel grid of {sizes}, over 2^24 voxels; use a larger cell")
        axes = [self.origin[i] + cell * (torch.arange(int(n), dtype=torch.float64) + 0.5) for i, n in enumerate(self.shape)]
        centres = torch.stack(torch.meshgrid(*axes, indexing="ij"), -1)  # (n_0, ..., n_{d-1}, d)
        half_diagonal = 0.5 * cell * math.sqrt(scene.dim)
        # one voxel of -inf all round: a point outside the grid is clamped into it, and gets the exact distance
        padded = torch.nn.functional.pad(scene.distance(centres) - half_diagonal, (1, 1) * scene.dim, value=-math.inf)
        self.lower_bound = padded.reshape(-1)  # (voxels,)
        self.strides = torch.tensor([math.prod(sizes[i + 1:]) for i in range(scene.dim)], dtype=torch.float64)
        self._cache: dict[tuple, tuple[torch.Tensor, ...]] = {}

    def _constants(self, like: torch.Tensor) -> tuple[torch.Tensor, ...]:
        key = (like.dtype, like.device)
        if key not in self._cache:
            self._cache[key] = (self.lower_bound.to(like), self.origin.to(like),
                                (self.shape + 1).to(like), self.strides.to(like))
        return self._cache[key]

    def __call__(self, points: torch.Tensor) -> torch.Tensor:
        bound, origin, top, strides = self._constants(points)
        # voxel (i + 1) per axis of the padded grid, clamped into its border; whole numbers, summed exactly
        index = ((points.detach() - origin) / self.cell).floor_().add_(1).clamp_(min=torch.zeros_like(top), max=top)
        value = bound[(index @ strides).long()]  # (...)
        near = (value < self.reach).nonzero(as_tuple=True)  # exact there; the bound elsewhere (no gradient: the cost is flat)
        if len(near[0]):
            value = value.index_put(near, self.scene.distance(points[near]))
        return value


__all__ = ["CulledDistance"]
