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
        axes = [self.origin[i] + cell * (torch.arange(int(n), dtype=torch.float64) + 0.5) for i, n in enumerate(self.shape)]
        centres = torch.stack(torch.meshgrid(*axes, indexing="ij"), -1)  # (n_0, ..., n_{d-1}, d)
        half_diagonal = 0.5 * cell * math.sqrt(scene.dim)
        self.lower_bound = (scene.distance(centres) - half_diagonal).reshape(-1)  # (voxels,)
        self.strides = torch.tensor([int(torch.prod(self.shape[i + 1:])) for i in range(scene.dim)])
        self._cache: dict[tuple, tuple[torch.Tensor, ...]] = {}

    def _constants(self, like: torch.Tensor) -> tuple[torch.Tensor, ...]:
        key = (like.dtype, like.device)
        if key not in self._cache:
            self._cache[key] = (self.lower_bound.to(like), self.origin.to(like), self.shape.to(like.device),
                                self.strides.to(like.device))
        return self._cache[key]

    def __call__(self, points: torch.Tensor) -> torch.Tensor:
        bound, origin, shape, strides = self._constants(points)
        index = torch.floor((points.detach() - origin) / self.cell).long()  # (..., d)
        inside = ((index >= 0) & (index < shape)).all(-1)
        flat = (index.clamp(min=0) * strides).sum(-1).clamp(max=bound.numel() - 1)
        value = torch.where(inside, bound[flat], torch.full_like(bound[flat], -math.inf))
        near = value < self.reach  # exact there; the bound elsewhere (no gradient: the cost is flat)
        out = value.clone()
        if bool(near.any()):
            out = out.index_put((near,), self.scene.distance(points[near]))
        return out


__all__ = ["CulledDistance"]
