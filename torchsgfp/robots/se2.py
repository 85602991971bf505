"""A mobile base in the plane: configuration (x, y, yaw), body points on its footprint."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Mapping, Sequence

import torch

from ..errors import InvalidInputError, RobotDescriptionError
from .base import Robot
from .description import read_yaml


class SE2Robot(Robot):
    """A rigid footprint moving in the plane.

    ``forward(q (..., 3))``, ``q = (x, y, yaw)`` in metres and radians, returns the footprint
    points rotated by ``yaw`` and moved to ``(x, y)``: ``(..., P, 2)`` metres. The yaw is unbounded
    (``joint_limits`` is ``None``). Build one with :meth:`rectangle`, :meth:`disc` or from a
    ``(P, 2)`` tensor of points in the base frame (x forward, y left, origin at the rotation centre).
    ``cover`` ``(S, 3)``: discs ``(x, y, radius)`` in the base frame whose union holds the whole
    footprint (:meth:`footprint_balls`); by default the points themselves, as discs of radius 0.
    """

    dof = 3
    workspace_dim = 2
    mobile_base = True

    def __init__(self, footprint: torch.Tensor | Sequence[Sequence[float]],
                 cover: torch.Tensor | None = None):
        super().__init__()
        points = torch.as_tensor(footprint, dtype=torch.float64)
        if (
            points.ndim != 2
            or points.shape[0] == 0
            or points.shape[1] != 2
            or not torch.isfinite(points).all()
        ):
            raise InvalidInputError(
                f"footprint must be a finite (P, 2) array with P >= 1, got {tuple(points.shape)}"
            )
        self.register_buffer("footprint", points)
        cover = torch.cat([points, points.new_zeros(len(points), 1)], 1) if cover is None else cover
        self.register_buffer("cover", cover.to(torch.float64))  # (S, 3): x, y, radius in the base frame

    @classmethod
    def rectangle(
        cls, length: float, width: float, spacing: float = 0.05, offset: Sequence[float] = (0.0, 0.0)
    ) -> "SE2Robot":
        """A ``length`` (along x) by ``width`` (along y) rectangle, metres, centred at ``offset``.

        Body points: the rectangle's centre, then its outline (corners included) with at most
        ``spacing`` metres between neighbours. Its footprint balls (:meth:`footprint_balls`) are
        the discs circumscribing a grid of cells of at most ``spacing`` a side, so they reach at
        most ``(hypot(a, b) - min(a, b)) / 2`` beyond the rectangle for ``a x b`` cells (``0.21 *
        spacing`` for square ones). ``offset`` places the rectangle's centre relative to
        the rotation centre (e.g. ``(-0.1, 0)`` for a differential drive whose axle is ahead of it).
        """
        for name, value in (("length", length), ("width", width), ("spacing", spacing)):
            if not (math.isfinite(value) and value > 0):
                raise InvalidInputError(f"{name} must be a finite number > 0, got {value}")
        hx, hy = length / 2, width / 2
        corners = torch.tensor([[hx, -hy], [hx, hy], [-hx, hy], [-hx, -hy]], dtype=torch.float64)
        outline = []
        for a, b in zip(corners, corners.roll(-1, 0), strict=True):
            n = math.ceil(float((b - a).norm()) / spacing)
            outline.append(a + (b - a) * torch.arange(n, dtype=torch.float64)[:, None] / n)
        points = torch.cat([torch.zeros(1, 2, dtype=torch.float64), *outline])
        nx, ny = math.ceil(length / spacing), math.ceil(width / spacing)
        ix, iy = torch.meshgrid(torch.arange(nx, dtype=torch.float64), torch.arange(ny, dtype=torch.float64),
                                indexing="ij")
        cells = torch.stack([(ix.flatten() + 0.5) * length / nx - hx, (iy.flatten() + 0.5) * width / ny - hy], -1)
        radius = torch.full((len(cells), 1), 0.5 * math.hypot(length / nx, width / ny), dtype=torch.float64)
        shift = torch.tensor([float(v) for v in offset], dtype=torch.float64)
        return cls(points + shift, torch.cat([cells + shift, radius], 1))

    @classmethod
    def disc(cls, radius: float, num_rim: int = 8) -> "SE2Robot":
        """A disc of ``radius`` metres: its centre and ``num_rim`` points evenly spaced on the rim."""
        if not (math.isfinite(radius) and radius > 0) or num_rim < 1:
            raise InvalidInputError(f"need radius > 0 and num_rim >= 1, got {radius}, {num_rim}")
        angle = torch.arange(num_rim, dtype=torch.float64) * (2 * math.pi / num_rim)
        rim = radius * torch.stack([angle.cos(), angle.sin()], -1)
        return cls(torch.cat([torch.zeros(1, 2, dtype=torch.float64), rim]),
                   torch.tensor([[0.0, 0.0, float(radius)]], dtype=torch.float64))

    @classmethod
    def from_description(cls, desc: Mapping[str, Any]) -> "SE2Robot":
        """Build from a mapping: ``footprint: rectangle | disc | points`` and its keys (robots/README.md)."""
        desc = {k: v for k, v in desc.items() if k != "type"}
        kind = desc.pop("footprint", None)
        builders = {"rectangle": cls.rectangle, "disc": cls.disc, "points": lambda points: cls(points)}
        if kind not in builders:
            raise RobotDescriptionError(f"footprint must be one of {sorted(builders)}, got {kind!r}")
        try:
            return builders[kind](**desc)
        except TypeError as e:  # unknown or missing keys
            raise RobotDescriptionError(f"footprint {kind}: {e}") from e
        except InvalidInputError as e:
            raise RobotDescriptionError(f"footprint {kind}: {e}") from e

    @classmethod
    def from_yaml(cls, path: str | Path) -> "SE2Robot":
        """Build from a YAML file with ``type: se2`` (the ``type`` key may be left out)."""
        desc = read_yaml(path)
        if desc.get("type", "se2") != "se2":
            raise RobotDescriptionError(f"{path}: type is {desc['type']!r}, expected 'se2'")
        return cls.from_description(desc)

    def _check_q(self, q: torch.Tensor) -> None:
        if not isinstance(q, torch.Tensor) or q.ndim == 0 or q.shape[-1] != 3:
            raise InvalidInputError(
                f"q must be a tensor (..., 3) of (x, y, yaw), got {getattr(q, 'shape', q)}"
            )

    def forward(self, q: torch.Tensor) -> torch.Tensor:
        self._check_q(q)
        return _place(self.footprint.to(q), q)

    def footprint_balls(self, q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Discs covering the footprint at ``q (..., 3)``: centres ``(..., S, 2)``, radii ``(S,)`` m.

        A rectangle: discs around a grid of cells; a disc: itself; bare points: discs of radius 0.
        """
        self._check_q(q)
        cover = self.cover.to(q)
        return _place(cover[:, :2], q), cover[:, 2]


def _place(points: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
    """Base-frame points ``(P, 2)`` rotated by ``q``'s yaw and moved to its ``(x, y)``: ``(..., P, 2)``."""
    c, s = q[..., 2:3].cos(), q[..., 2:3].sin()  # (..., 1)
    x = q[..., 0:1] + c * points[:, 0] - s * points[:, 1]
    y = q[..., 1:2] + s * points[:, 0] + c * points[:, 1]
    return torch.stack([x, y], -1)


__all__ = ["SE2Robot"]
