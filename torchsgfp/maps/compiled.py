"""A map whose occupancy query runs under ``torch.compile``: :func:`compiled`."""
from __future__ import annotations

import weakref

import torch

from ..invariant import ALIGN
from .base import OccupancyMap

_COMPILED: "weakref.WeakKeyDictionary[OccupancyMap, CompiledMap]" = weakref.WeakKeyDictionary()


class CompiledMap(OccupancyMap):
    """``inner`` with its :meth:`occupancy` compiled (dynamic shapes: one compilation serves every
    batch and sample count; autograd runs through the compiled graph). Everything else (bounds,
    bounds over balls, resolution) is the inner map's. The inner map is a submodule: ``.to()``,
    ``state_dict()`` and gradients to its weights work as for the map itself.
    """

    def __init__(self, inner: OccupancyMap):
        super().__init__()
        self.inner = inner
        self._query = torch.compile(inner.occupancy, dynamic=True)

    @property
    def dim(self) -> int:
        return self.inner.dim

    def __getattr__(self, name: str):
        try:
            return super().__getattr__(name)
        except AttributeError:  # resolution, config, ...: the inner map's
            return getattr(self._modules["inner"], name)

    def occupancy(self, points: torch.Tensor) -> torch.Tensor:
        # one graph per grad mode: every call sees (N, d) points with N a multiple of ALIGN, so neither
        # the rank nor a size of 0 or 1 (which torch.compile specialises on) can trigger a recompile
        flat = points.reshape(-1, points.shape[-1])
        pad = ALIGN - flat.shape[0] % ALIGN
        flat = torch.cat([flat, flat.new_zeros(pad, flat.shape[1])])
        return self._query(flat)[: flat.shape[0] - pad].reshape(points.shape[:-1])

    def verdict_occupancy(self, points: torch.Tensor) -> torch.Tensor:
        return self.inner.verdict_occupancy(points)

    @property
    def has_bound(self) -> bool:
        return self.inner.has_bound

    def occupancy_bound(self, centres: torch.Tensor, radius: torch.Tensor | float) -> torch.Tensor:
        return self.inner.occupancy_bound(centres, radius)

    def bounds(self) -> torch.Tensor:
        return self.inner.bounds()


def compiled(occupancy_map: OccupancyMap) -> CompiledMap:
    """``occupancy_map`` with a compiled occupancy query, built once per map and kept for the life of
    the process (compiling takes tens of seconds on a CPU; every later query is faster:
    ``experiments/bench_core.py``)."""
    if isinstance(occupancy_map, CompiledMap):
        return occupancy_map
    if occupancy_map not in _COMPILED:
        _COMPILED[occupancy_map] = CompiledMap(occupancy_map)
    return _COMPILED[occupancy_map]


__all__ = ["CompiledMap", "compiled"]
