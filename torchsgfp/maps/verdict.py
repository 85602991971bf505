"""A smooth reading for the planner, the user's own map for the safety verdict: :class:`VerdictMap`."""
from __future__ import annotations

import torch

from ..errors import InvalidInputError
from .base import OccupancyMap

COMBINES = ("max", "verdict")


class VerdictMap(OccupancyMap):
    """``reading`` answers :meth:`occupancy` (the smooth, differentiable field the planner follows);
    the safety verdict (:meth:`verdict_occupancy`, :meth:`occupancy_bound`) reads ``verdict`` too.

    Args:
        reading: the map whose occupancy the planner's costs and gradients read (a trained Hilbert map).
        verdict: a map of the same dimension standing for what the user's data calls blocked (an
            OctoMap's leaves as cubes, the space a log did not observe as unknown).
        combine: ``"max"``: the verdict reads the larger of the two (``verdict`` adds what ``reading``
            does not know, as unobserved space); ``"verdict"``: ``verdict`` alone decides (it is the
            user's map, ``reading`` only a smooth stand-in for it).

    Both are submodules: ``.to()``, ``state_dict()`` and ``parameters()`` cover both; gradients of
    :meth:`occupancy` reach ``reading``'s weights only. :meth:`bounds` is ``verdict``'s with
    ``combine="verdict"`` (the user's map), else ``reading``'s.
    """

    def __init__(self, reading: OccupancyMap, verdict: OccupancyMap, combine: str = "max"):
        super().__init__()
        if combine not in COMBINES:
            raise InvalidInputError(f"combine must be one of {COMBINES}, got {combine!r}")
        if reading.dim != verdict.dim:
            raise InvalidInputError(f"reading is {reading.dim}D but verdict is {verdict.dim}D")
        self.reading, self.verdict, self.combine = reading, verdict, combine
        self.cheap_bound = verdict.cheap_bound and (combine == "verdict" or reading.cheap_bound)

    @property
    def dim(self) -> int:
        return self.reading.dim

    @property
    def resolution(self):
        """The finer of the two maps' cells (metres), where either has one: the dense check's step."""
        cells = [r for r in (getattr(self.reading, "resolution", None), getattr(self.verdict, "resolution", None)) if r]
        return min(cells) if cells else None

    def bounds(self) -> torch.Tensor:
        return (self.verdict if self.combine == "verdict" else self.reading).bounds()

    def occupancy(self, points: torch.Tensor) -> torch.Tensor:
        return self.reading.occupancy(points)

    def occupancy_jet(self, points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        return self.reading.occupancy_jet(points)

    def verdict_occupancy(self, points: torch.Tensor) -> torch.Tensor:
        mine = self.verdict.verdict_occupancy(points)
        return mine if self.combine == "verdict" else torch.maximum(self.reading.verdict_occupancy(points), mine)

    @property
    def has_bound(self) -> bool:
        return self.verdict.has_bound and (self.combine == "verdict" or self.reading.has_bound)

    def occupancy_bound(self, centres: torch.Tensor, radius: torch.Tensor | float) -> torch.Tensor:
        mine = self.verdict.occupancy_bound(centres, radius)
        return mine if self.combine == "verdict" else torch.maximum(self.reading.occupancy_bound(centres, radius), mine)

    def raster(self, lower: torch.Tensor, step: float, counts: list[int], chunk: int = 1 << 18) -> torch.Tensor:
        """The verdict's view at the lattice's cell centres (:meth:`OccupancyMap.raster`): the route
        grids are built from what the verdict blocks."""
        mine = self.verdict.raster(lower, step, counts, chunk)
        if self.combine == "verdict":
            return mine
        return torch.maximum(self.reading.raster(lower, step, counts, chunk).to(mine), mine)
