"""Observed space: where a log's laser beams reached, and a Hilbert map judged only there.

A Hilbert map reads about its prior far from its data, but between the beams of a log and just
past its walls it can read 0.2-0.3 where no beam ever went. :func:`observed_space` rasterises what
the beams of a log saw: a cell is *observed* when some beam passed through it or ended in it
(every cell a beam's segment crosses, found exactly from its crossings with the grid lines).

No-returns (readings at or beyond the sensor's max range, :class:`LaserScans` ``hit`` false) carry
free space along the beam but no end point: they observe the cells along the beam up to
``no_return_range``, by default the log's usable range (:attr:`LaserScans.usable_range`, the
farthest reading that returned), the same range :func:`~torchsgfp.maps.carmen.training_points`
labels free along them, so the map's free labels all lie in observed space. A beam that returned
observes its whole length and its end cell, never the cells behind it.

:class:`ObservedMap` is the map the loaders give for a log: the Hilbert map's smooth occupancy for
the planner, and for the safety verdict the larger of it and the observed-space grid (0 observed,
0.5 unobserved), so a path reported safe stays in space the log observed.
"""
from __future__ import annotations

import math

import torch
import torch.nn.functional as F

from .. import validate
from ..cache import mark_saved
from ..errors import InvalidInputError, MapFormatError
from .base import OccupancyMap
from .carmen import LaserScans, read_carmen
from .grid import OccupancyGrid
from .hilbert import HilbertMap, read_state
from .verdict import VerdictMap

OBSERVED_CELL_M = 0.05  # metres: the default side of an observed-space cell
UNKNOWN = ("blocked", "free")  # plan(unknown=...): what the verdict makes of unobserved space


def beam_ends(scans: LaserScans, no_return_range: float | None = None) -> torch.Tensor:
    """Where each beam's observation ends, ``(R, 2)`` metres: its end point for a return, the point
    ``no_return_range`` (default :attr:`LaserScans.usable_range`) along it for a no-return (or its
    reading, if shorter)."""
    reach = scans.usable_range if no_return_range is None else validate.real(no_return_range, "no_return_range", ge=0)
    length = torch.where(scans.hit, scans.range, scans.range.clamp(min=0, max=reach))  # a reading < 0 sees nothing
    return scans.origin + length[:, None] * torch.stack([scans.angle.cos(), scans.angle.sin()], -1)


def observed_cells(origin: torch.Tensor, end: torch.Tensor, lower: torch.Tensor, cell: float,
                   shape: tuple[int, int], chunk: int = 1 << 22) -> torch.Tensor:
    """``(W, H)`` bool, indexed ``[ix, iy]`` (cell ``lower + (ix, iy) * cell``): the cells that the
    segments ``origin (R, 2)`` -> ``end (R, 2)`` metres cross or end in. Each segment's cells are
    its own two end cells and the cells on both sides of each crossing with a grid line, so no
    cell it enters is missed; segments are taken about ``chunk`` crossings at a time (no padding)."""
    a, b = (origin - lower) / cell, (end - lower) / cell  # grid units
    seen = torch.zeros(shape[0] * shape[1], dtype=torch.bool, device=origin.device)

    def mark(ix: torch.Tensor, iy: torch.Tensor) -> None:
        seen[ix.clamp(0, shape[0] - 1) * shape[1] + iy.clamp(0, shape[1] - 1)] = True

    for p in (a, b):
        mark(*torch.floor(p).long().unbind(-1))
    for axis in range(2):
        other = 1 - axis
        pa, qa = a[:, axis].contiguous(), b[:, axis].contiguous()  # along the axis
        po, slope = a[:, other].contiguous(), ((b[:, other] - a[:, other]) / (qa - pa)).contiguous()
        fa, fb = torch.floor(pa).long(), torch.floor(qa).long()
        count = (fb - fa).abs()  # grid lines crossed along this axis
        step = torch.where(fb > fa, 1, -1)
        near = torch.where(fb > fa, fa + 1, fa)  # the first line crossed
        ends = torch.cumsum(count, 0)
        first = 0
        while first < len(count):
            base = int(ends[first] - count[first])
            stop = max(int(torch.searchsorted(ends, base + chunk, right=True)), first + 1)
            rays = torch.repeat_interleave(torch.arange(first, stop, device=origin.device), count[first:stop])
            j = torch.arange(len(rays), device=origin.device) + base - (ends - count).index_select(0, rays)
            line = near.index_select(0, rays) + step.index_select(0, rays) * j  # the line's coordinate
            across = torch.floor(po.index_select(0, rays) + (line - pa.index_select(0, rays)) * slope.index_select(0, rays)).long()
            for side in (line - 1, line):  # the cells on both sides of the crossing
                mark(side, across) if axis == 0 else mark(across, side)
            first = stop
    return seen.view(shape)


def observed_space(scans: LaserScans, cell: float = OBSERVED_CELL_M, no_return_range: float | None = None,
                   dtype: torch.dtype | None = None, device: torch.device | str | None = None) -> OccupancyGrid:
    """The observed space of ``scans`` (module doc) as an :class:`OccupancyGrid` of ``cell``-metre
    cells: 0 where observed, 0.5 (unknown) elsewhere and outside the grid, which covers every beam's
    origin and observed end plus one cell. The cells are those of the lattice anchored at the world's
    origin (cell ``(i, j)`` spans ``[i, i + 1] x [j, j + 1]`` times ``cell``), so a log's observed
    space does not depend on how far its beams reach. ``dtype`` (default torch's) and ``device`` of the grid.

    Raises:
        InvalidInputError: ``scans`` hold no beams, or ``cell`` or ``no_return_range`` is not a length.
    """
    cell = validate.real(cell, "cell", gt=0)
    if len(scans.range) == 0:
        raise InvalidInputError("scans hold no beams: there is no observed space")
    end = beam_ends(scans, no_return_range)
    lower = (torch.floor(torch.minimum(scans.origin.amin(0), end.amin(0)) / cell) - 1) * cell  # on the lattice
    upper = torch.maximum(scans.origin.amax(0), end.amax(0)) + cell
    shape = tuple(max(2, math.ceil(float(v))) for v in (upper - lower) / cell)
    seen = observed_cells(scans.origin, end, lower, cell, shape)
    grid = torch.where(seen, 0.0, 0.5).T.to(dtype or torch.get_default_dtype())  # (H, W): rows along y
    return OccupancyGrid(grid, cell, origin=lower).to(device=device)


def grown_unknown(observed: OccupancyGrid) -> OccupancyGrid:
    """``observed`` with every unobserved cell's 8 neighbours unobserved too (off the grid counts as
    unobserved): read bilinearly, as :class:`OccupancyGrid` reads between cell centres, a lone
    unobserved cell reads 0.25 at its edges and one beside observed cells under 0.45 on its outer
    0.4 cell; grown by one cell, every point of an unobserved cell reads 0.5. (Where a grid's verdict
    reads its cells as whole squares this costs a one-cell ring of observed space.)"""
    padded = F.pad(observed.grid[None, None], (1, 1, 1, 1), value=0.5)
    return OccupancyGrid(F.max_pool2d(padded, 3, stride=1)[0, 0], observed.resolution, origin=observed.origin)


class ObservedMap(VerdictMap):
    """A Hilbert map judged only inside the space its scans observed.

    :meth:`occupancy` is ``hilbert``'s (the planner's smooth reading); the verdict (dense check,
    certificate, start/goal validation, query sampling, route grids) reads the larger of it and
    ``observed`` (:func:`observed_space`: 0 observed, 0.5 unknown; its unknown cells grown by one,
    :func:`grown_unknown`), so unobserved space reads unknown and ``p_safe`` under 0.5 keeps paths
    out of it. ``plan(..., unknown="free")`` plans on ``hilbert`` alone. :meth:`save` and
    :meth:`load` keep both; :attr:`hilbert` and :attr:`observed` (the grid as given) name the parts.
    """

    def __init__(self, hilbert: HilbertMap, observed: OccupancyGrid):
        if not isinstance(hilbert, HilbertMap) or not isinstance(observed, OccupancyGrid):
            raise InvalidInputError(f"ObservedMap needs a HilbertMap and an OccupancyGrid, got "
                                    f"{type(hilbert).__name__} and {type(observed).__name__}")
        super().__init__(hilbert, grown_unknown(observed), combine="max")
        self.observed = observed

    @property
    def hilbert(self) -> HilbertMap:
        return self.reading

    @classmethod
    def from_scans(cls, scans: LaserScans, observed_cell: float = OBSERVED_CELL_M,
                   no_return_range: float | None = None, **kwargs) -> "ObservedMap":
        """A :class:`HilbertMap` fitted to ``scans`` (:meth:`HilbertMap.from_scans` with ``kwargs``:
        ``free_spacing``, ``seed``, ``progress`` and the map's options) paired with their observed
        space (:func:`observed_space` at ``observed_cell`` metres); no-returns count up to
        ``no_return_range`` for both (default the usable range)."""
        hilbert = HilbertMap.from_scans(scans, no_return_range=no_return_range, **kwargs)
        like = hilbert.weight
        return cls(hilbert, observed_space(scans, observed_cell, no_return_range, like.dtype, like.device))

    @classmethod
    def from_carmen(cls, path: str, max_range: float | None = None, seed: int = 0, **kwargs) -> "ObservedMap":
        """:meth:`from_scans` of a CARMEN log (:func:`read_carmen` with ``max_range``); a bad seed is named first."""
        seed = validate.seed(seed)
        return cls.from_scans(read_carmen(path, max_range), seed=seed, **kwargs)

    def save(self, path: str) -> None:
        """Write the Hilbert map (as :meth:`HilbertMap.save`) and the observed-space grid to ``path``;
        :meth:`HilbertMap.load` of the file reads the Hilbert map alone."""
        grid = self.observed
        torch.save({**self.hilbert.state_dict(), "observed_grid": grid.grid.cpu(), "observed_origin": grid.origin.cpu(),
                    "observed_cell": torch.tensor(grid.resolution, dtype=torch.float64)}, path)
        mark_saved(self)

    @classmethod
    def load(cls, path: str, map_location: str | torch.device | None = None) -> "ObservedMap":
        """Read a map written by :meth:`save`.

        Raises:
            MapFormatError: naming ``path``, as :meth:`HilbertMap.load`, or when the file holds no
                observed-space grid (a bare :meth:`HilbertMap.save`).
        """
        state = read_state(path, map_location)
        if "observed_grid" not in state:
            raise MapFormatError(f"{path}: a saved HilbertMap without observed space (not written by ObservedMap.save)")
        return cls.from_state(state, path)

    @classmethod
    def from_state(cls, state: dict, path: str) -> "ObservedMap":
        """The map of a state read by :func:`~torchsgfp.maps.hilbert.read_state` holding an observed grid."""
        try:
            grid = OccupancyGrid(state["observed_grid"], float(state["observed_cell"]), origin=state["observed_origin"])
        except (KeyError, InvalidInputError, TypeError, ValueError) as exc:
            raise MapFormatError(f"{path}: malformed observed-space grid ({exc})") from None
        m = cls(HilbertMap.from_state(state, path), grid.to(state["weight"].device))
        mark_saved(m)
        return m


def load_saved(path: str, map_location: str | torch.device | None = None) -> HilbertMap | ObservedMap:
    """A map written by :meth:`HilbertMap.save` or :meth:`ObservedMap.save`, as what was saved."""
    state = read_state(path, map_location)
    return ObservedMap.from_state(state, path) if "observed_grid" in state else HilbertMap.from_state(state, path)


def unknown_view(occupancy_map: OccupancyMap, unknown: str) -> OccupancyMap:
    """The map whose verdict ``plan(..., unknown=unknown)`` reads: ``"blocked"`` the map as it is
    (unobserved space reads unknown, 0.5), ``"free"`` an :class:`ObservedMap`'s Hilbert map alone
    (the verdict ignores where the data reached; other maps are unchanged)."""
    if unknown not in UNKNOWN:
        raise InvalidInputError(f"unknown must be one of {UNKNOWN}, got {unknown!r}")
    return occupancy_map.hilbert if unknown == "free" and isinstance(occupancy_map, ObservedMap) else occupancy_map


__all__ = ["beam_ends", "observed_cells", "observed_space", "grown_unknown", "ObservedMap", "load_saved", "unknown_view",
           "OBSERVED_CELL_M", "UNKNOWN"]
