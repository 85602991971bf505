"""MovingAI grid benchmarks (Sturtevant 2012): ``.map`` grids and their ``.scen`` scenario files.

A ``.map`` file is a header (``type octile``, ``height H``, ``width W``, ``map``) and ``H`` lines of
``W`` characters: ``.``, ``G`` and ``S`` are passable, ``@``, ``O``, ``T`` and ``W`` are not. Cell
``(x, y)`` is column ``x`` of line ``y`` (line 0 first, so ``y`` grows down the file). A ``.scen``
file (``version 1``) lists one scenario a line: bucket, map name, map width and height, start
``x y``, goal ``x y`` (cells) and the optimal octile length in cells (straight moves 1, diagonal
moves ``sqrt(2)``, no cutting of blocked corners).

The files carry no scale; the readers give the grid a metric ``resolution`` (metres per cell,
default :data:`RESOLUTION`), as a map_server map states its own, so that a planner's metric
settings (check steps, step sizes, clearances) mean the same on these maps as on any other:
cell ``(x, y)`` covers ``[x r, (x + 1) r) x [y r, (y + 1) r)`` metres, and scenario positions and
optimal lengths are scaled alike. ``resolution=1`` gives MovingAI's own units.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass

import torch

from .. import validate
from ..errors import MapFormatError
from .grid import OccupancyGrid

PASSABLE = frozenset(".GS")
BLOCKED = frozenset("@OTW")
LIMIT = 2**31  # bound of buckets, sizes and cells in a scenario file
RESOLUTION = 0.1  # metres per cell, unless the caller states another


def _read_text(path: str, what: str) -> list[str]:
    if not os.path.isfile(path):
        raise MapFormatError(f"{what} not found: {path}")
    try:
        with open(path, "rb") as fh:
            return fh.read().decode("ascii").splitlines()
    except UnicodeDecodeError as exc:
        raise MapFormatError(f"{path}: not a MovingAI {what} (byte {exc.start} is not ASCII)") from None
    except OSError as exc:
        raise MapFormatError(f"{path}: cannot read {what} ({exc.strerror or exc})") from None


def read_movingai_map(path: str | os.PathLike, resolution: float = RESOLUTION,
                      dtype: torch.dtype = torch.float64) -> OccupancyGrid:
    """Read a MovingAI ``.map`` grid as an :class:`OccupancyGrid` of ``resolution`` metres a cell at the origin.

    Grid row ``i`` is line ``i`` of the map (MovingAI's ``y``), so the scenario cell ``(x, y)`` has
    its centre at ``((x + 0.5) r, (y + 0.5) r)``: :func:`cell_centres`. Passable cells are 0, blocked 1.

    Raises:
        MapFormatError: naming the file, for a missing file, a bad header, a wrong number of lines
            or characters, or an unknown terrain character.
        InvalidInputError: ``resolution`` not a number > 0.
    """
    resolution = validate.real(resolution, "resolution", gt=0)
    path = os.fspath(path)
    lines = _read_text(path, "map")
    header: dict[str, str] = {}
    for n, line in enumerate(lines):
        key, _, value = line.strip().partition(" ")
        if key == "map":
            body = lines[n + 1:]
            break
        if key:
            header[key] = value.strip()
    else:
        raise MapFormatError(f"{path}: no 'map' line: not a MovingAI .map file")
    if header.get("type") != "octile":
        raise MapFormatError(f"{path}: expected 'type octile' in the header, got {header.get('type')!r}")
    try:
        height, width = int(header["height"]), int(header["width"])
    except (KeyError, ValueError):
        raise MapFormatError(f"{path}: header needs integer 'height' and 'width'") from None
    if height < 2 or width < 2:
        raise MapFormatError(f"{path}: a map needs at least 2 x 2 cells, got {width} x {height}")
    rows = [line.rstrip("\r") for line in body if line.strip()]
    if len(rows) != height:
        raise MapFormatError(f"{path}: header says {height} lines of cells, found {len(rows)}")
    for y, row in enumerate(rows):
        if len(row) != width:
            raise MapFormatError(f"{path}: line {y} of the map has {len(row)} cells, header says {width}")
        unknown = set(row) - PASSABLE - BLOCKED
        if unknown:
            raise MapFormatError(f"{path}: line {y} of the map holds unknown terrain {sorted(unknown)[0]!r}")
    blocked = torch.tensor([[c in BLOCKED for c in row] for row in rows], dtype=torch.bool)
    return OccupancyGrid(blocked.to(dtype), resolution, origin=[0.0, 0.0])


@dataclass
class Scenarios:
    """The ``N`` scenarios of a ``.scen`` file.

    Attributes:
        bucket: ``(N,)`` long, the file's difficulty bucket of each scenario.
        map_name: the map each line names (as written, e.g. ``maps/dao/arena.map``); one per line.
        size: ``(width, height)`` of the map, cells (the same on every line).
        start, goal: ``(N, 2)`` float64, world positions of the start and goal cell centres, metres.
        optimal: ``(N,)`` float64, the optimal octile length, metres.
        resolution: metres per cell.
    """

    bucket: torch.Tensor
    map_name: list[str]
    size: tuple[int, int]
    start: torch.Tensor
    goal: torch.Tensor
    optimal: torch.Tensor
    resolution: float

    def __len__(self) -> int:
        return int(self.bucket.numel())


def cell_centres(cells: torch.Tensor, resolution: float = RESOLUTION) -> torch.Tensor:
    """MovingAI cells ``(..., 2)`` (``x``, ``y`` integers) -> world positions of their centres ``(..., 2)``,
    metres on a grid of ``resolution`` metres a cell."""
    return (cells.double() + 0.5) * resolution


def read_scenarios(path: str | os.PathLike, resolution: float = RESOLUTION) -> Scenarios:
    """Read a MovingAI ``.scen`` file (``version 1``), positions and lengths in metres on a grid of
    ``resolution`` metres a cell (that of :func:`read_movingai_map`).

    Raises:
        InvalidInputError: ``resolution`` not a number > 0.
        MapFormatError: naming the file and line, for a missing file, a missing or unknown version
            line, a line without 9 fields, non-numeric fields, non-finite or negative lengths, or
            maps of different sizes, or values at or above :data:`LIMIT`.
    """
    resolution = validate.real(resolution, "resolution", gt=0)
    path = os.fspath(path)
    lines = [line for line in _read_text(path, "scenario file") if line.strip()]
    if not lines or lines[0].split()[:1] != ["version"]:
        raise MapFormatError(f"{path}: first line must be 'version 1': not a MovingAI .scen file")
    if lines[0].split()[1:] not in (["1"], ["1.0"]):
        raise MapFormatError(f"{path}: unsupported scenario version {' '.join(lines[0].split()[1:])!r}")
    buckets, names, sizes, cells, optimal = [], [], set(), [], []
    for n, line in enumerate(lines[1:], 2):
        fields = line.split("\t") if line.count("\t") == 8 else line.split()
        if len(fields) != 9:
            raise MapFormatError(f"{path}: line {n}: expected 9 fields, got {len(fields)}")
        try:
            bucket, width, height, sx, sy, gx, gy = (int(v) for v in fields[:1] + fields[2:8])
            length = float(fields[8])
        except ValueError:
            raise MapFormatError(f"{path}: line {n}: bucket, sizes and cells must be integers, the length "
                                 f"a number") from None
        if not (0 <= bucket < LIMIT and 0 < width < LIMIT and 0 < height < LIMIT):
            raise MapFormatError(f"{path}: line {n}: bucket must be >= 0 and sizes > 0, each under {LIMIT}")
        if not (math.isfinite(length) and length >= 0):
            raise MapFormatError(f"{path}: line {n}: optimal length must be a finite number >= 0, got {length}")
        if not (0 <= sx < width and 0 <= gx < width and 0 <= sy < height and 0 <= gy < height):
            raise MapFormatError(f"{path}: line {n}: start or goal outside the {width} x {height} map")
        buckets.append(bucket)
        names.append(fields[1].strip())
        sizes.add((width, height))
        cells.append((sx, sy, gx, gy))
        optimal.append(length)
    if not buckets:
        raise MapFormatError(f"{path}: no scenarios after the version line")
    if len(sizes) != 1:
        raise MapFormatError(f"{path}: scenarios name maps of {len(sizes)} different sizes")
    xy = cell_centres(torch.tensor(cells, dtype=torch.long).view(-1, 2, 2), resolution)
    return Scenarios(torch.tensor(buckets), names, sizes.pop(), xy[:, 0], xy[:, 1],
                     torch.tensor(optimal, dtype=torch.float64) * resolution, resolution)


__all__ = ["read_movingai_map", "read_scenarios", "cell_centres", "Scenarios", "PASSABLE", "BLOCKED", "RESOLUTION"]
