"""Simulated range sensors: beam patterns of 2D lasers and 3D depth cameras, and the scans they
return, labelled into the occupied and free points a Hilbert map is trained on."""
from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from ..errors import InvalidInputError
from .primitives import _positive

_GOLDEN_ANGLE = math.pi * (3.0 - math.sqrt(5.0))


@dataclass
class Scans:
    """``R`` sensor beams, flattened over viewpoints (``B`` beams per viewpoint, viewpoint-major).

    Attributes:
        origins: ``(R, d)`` sensor positions (m).
        directions: ``(R, d)`` unit beam directions.
        ranges: ``(R,)`` distance to the hit (m); for a no-return, how far the beam saw free space
            (the sensor's maximum range, cut where the beam leaves the scene's bounds).
        hits: ``(R,)`` bool, false for no-returns.
    """

    origins: torch.Tensor
    directions: torch.Tensor
    ranges: torch.Tensor
    hits: torch.Tensor

    def endpoints(self) -> torch.Tensor:
        """End points of the beams that hit something, ``(H, d)`` m."""
        return self.origins[self.hits] + self.ranges[self.hits, None] * self.directions[self.hits]

    def training_points(self, free_spacing: float, hit_margin: float = 0.0,
                        generator: torch.Generator | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """Label the beams for a Hilbert map: end points occupied (1), points along beams free (0).

        Free points are stratified along each beam, one at a uniformly random place in each
        ``free_spacing`` stretch, up to ``hit_margin`` before the end point (no-returns: over the
        whole free length, no end point).

        Returns:
            points ``(N, d)`` m (occupied first) and labels ``(N,)``, dtype/device of ``ranges``.
        """
        _positive(free_spacing, "free_spacing")
        if not (math.isfinite(hit_margin) and hit_margin >= 0):
            raise InvalidInputError(f"hit_margin must be a finite number >= 0, got {hit_margin!r}")
        occupied = self.endpoints()
        reach = torch.where(self.hits, self.ranges - hit_margin, self.ranges).clamp(min=0)
        count = torch.floor(reach / free_spacing).long()
        beam = torch.repeat_interleave(torch.arange(len(count), device=count.device), count)
        slot = torch.arange(len(beam), device=count.device) - (torch.cumsum(count, 0) - count)[beam]
        jitter = torch.rand(len(beam), generator=generator, dtype=self.ranges.dtype, device=self.ranges.device)
        free = self.origins[beam] + ((slot + jitter) * free_spacing)[:, None] * self.directions[beam]
        labels = torch.cat([torch.ones(len(occupied)), torch.zeros(len(free))]).to(self.ranges)
        return torch.cat([occupied, free]), labels


def _frames(look: torch.Tensor) -> torch.Tensor:
    """Unit ``look (V, d)`` -> rotations ``(V, d, d)`` whose first row is ``look``."""
    if look.shape[-1] == 2:
        return torch.stack([look, torch.stack([-look[:, 1], look[:, 0]], -1)], 1)
    helper = torch.zeros_like(look)
    helper[:, 2] = 1
    along_z = look[:, 2].abs() > 0.9
    helper[along_z] = look.new_tensor([1.0, 0.0, 0.0])
    side = torch.linalg.cross(helper, look)
    side = side / side.norm(dim=-1, keepdim=True)
    return torch.stack([look, side, torch.linalg.cross(look, side)], 1)


def _beam_pattern(num_beams: int, fov: float, dim: int, like: torch.Tensor) -> torch.Tensor:
    """``(B, d)`` unit beam directions about ``+x`` (see :meth:`Scene.simulate_scans`)."""
    k = torch.arange(num_beams, dtype=like.dtype, device=like.device)
    if dim == 2:
        if fov >= 2 * math.pi:  # full circle: the first and last beam must not coincide
            angle = (k / num_beams - 0.5) * fov
        else:  # both edges of the arc, like a 180 degree laser
            angle = (k / max(num_beams - 1, 1) - 0.5) * fov if num_beams > 1 else torch.zeros_like(k)
        return torch.stack([angle.cos(), angle.sin()], -1)
    cos_theta = 1 - (1 - math.cos(fov / 2)) * (k + 0.5) / num_beams
    sin_theta = (1 - cos_theta.square()).clamp(min=0).sqrt()
    phi = k * _GOLDEN_ANGLE
    return torch.stack([cos_theta, sin_theta * phi.cos(), sin_theta * phi.sin()], -1)
