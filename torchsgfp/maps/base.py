"""The occupancy-map interface every map implements."""
from __future__ import annotations

import itertools
import math
from collections.abc import Iterator

import torch
from torch import nn

from ..validate import check_points


class OccupancyMap(nn.Module):
    """A differentiable map ``x -> P(occupied | x)``.

    Subclasses implement :meth:`occupancy` for points ``(..., d)`` and set ``dim`` (``d``) and
    :meth:`bounds`. Calling the module checks the input's type and shape and returns probabilities
    ``(...)`` in ``[0, 1]``; autograd through the call gives the spatial occupancy gradient. Unknown
    space (far from any data, outside the map) returns the prior 0.5. The call makes no check of the
    values (NaN in, NaN out), so it runs under ``torch.func`` transforms (``vmap``, ``grad``) and on the
    ``meta`` device with no host synchronisation; planners check their inputs once, at entry.
    """

    dim: int
    # occupancy_bound costs O(1) a ball (a grid's max-pooled tables): the coarse grid of the offset
    # search then also bounds the robot's disc at every free cell's centre (offset._certify_centres)
    cheap_bound: bool = False

    @property
    def has_bound(self) -> bool:
        """Whether :meth:`occupancy_bound` is implemented, so that this map's paths can be certified
        for the robot's whole footprint (:mod:`torchsgfp.safety.certificate`). True where a subclass
        overrides it; maps that wrap others answer for what they wrap."""
        return type(self).occupancy_bound is not OccupancyMap.occupancy_bound

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        check_points(points, self.dim, "points", values=False)
        return self.occupancy(points)

    def occupancy(self, points: torch.Tensor) -> torch.Tensor:  # pragma: no cover - abstract
        """``points (..., d)`` in metres -> occupancy probability ``(...)``; no validation. The smooth
        reading the planner follows (its gradients); the safety verdict reads :meth:`verdict_occupancy`."""
        raise NotImplementedError

    def occupancy_jet(self, points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """:meth:`occupancy` and its first two spatial derivatives at ``points (..., d)`` metres:
        ``p (...)``, ``grad (..., d)`` per metre and ``hess (..., d, d)`` per metre squared, detached
        (for Newton steps; no autograd flows through them). This default differentiates
        :meth:`occupancy` twice by autograd (``d`` second backward passes); maps with closed-form
        derivatives override it."""
        with torch.enable_grad():
            x = points.detach().requires_grad_(True)
            p = self.occupancy(x)
            (grad,) = torch.autograd.grad(p.sum(), x, create_graph=True)
            d = x.shape[-1]
            rows = [torch.autograd.grad(grad[..., k].sum(), x, retain_graph=k + 1 < d, allow_unused=True)[0]
                    for k in range(d)]
        rows = [torch.zeros_like(x) if r is None else r for r in rows]  # a map linear in x has no second derivative
        return p.detach(), grad.detach(), torch.stack(rows, -2).detach()

    def verdict_occupancy(self, points: torch.Tensor) -> torch.Tensor:
        """``points (..., d)`` metres -> ``(...)``: the occupancy the safety verdict reads (dense check,
        footprint certificate, start/goal validation, query sampling): the map as the user gave it
        (a grid's cells as whole squares, an octree's leaves as cubes, unobserved space unknown), where
        :meth:`occupancy` may be a smoothed reading of it. Not differentiable in general; no validation.
        This default is :meth:`occupancy` (maps whose reading is their definition, as a Hilbert map)."""
        return self.occupancy(points)

    def occupancy_bound(self, centres: torch.Tensor, radius: torch.Tensor | float) -> torch.Tensor:
        """A guaranteed upper bound of :meth:`verdict_occupancy` over each closed ball (no validation).

        ``centres (..., d)`` metres, ``radius (...)`` or a float, metres (>= 0) -> ``(...)`` in
        ``[0, 1]``: no point of ball ``i`` has a verdict occupancy above entry ``i``. Footprint
        certification (:mod:`torchsgfp.safety.certificate`) relies on it; a map without one
        (:attr:`has_bound` false) cannot be certified.
        """
        raise NotImplementedError(
            f"{type(self).__name__} has no occupancy_bound(centres, radius): its plans cannot be certified "
            "safe for the robot's whole footprint; implement one (an upper bound of the occupancy over a ball)"
        )

    def raster(self, lower: torch.Tensor, step: float, counts: list[int], chunk: int = 1 << 18) -> torch.Tensor:
        """The verdict's occupancy (:meth:`verdict_occupancy`, what route grids are built from) at the
        centres ``lower + (k + 1/2) step`` of a lattice of ``counts[i]`` cells along axis ``i``
        (``lower (d,)`` metres), in image order ``(counts[d-1], ..., counts[0])`` (``(H, W)`` in 2D),
        in the map's dtype and on its device. This default queries the points in chunks of
        ``chunk``; maps with a faster or a more faithful way (a grid's cells) override it."""
        like = next(itertools.chain(self.parameters(), self.buffers()))
        axes = [lower[i].to(like) + (torch.arange(n, dtype=like.dtype, device=like.device) + 0.5) * step
                for i, n in enumerate(counts)]
        mesh = torch.stack(torch.meshgrid(*axes[::-1], indexing="ij")[::-1], -1)  # (..., d), axis order x, y, z
        with torch.no_grad():
            flat = mesh.reshape(-1, len(counts))
            return torch.cat([self.verdict_occupancy(c) for c in flat.split(chunk)]).reshape(mesh.shape[:-1])

    def raster_strips(self, lower: torch.Tensor, step: float, counts: list[int], chunk: int = 1 << 18
                      ) -> Iterator[tuple[int, torch.Tensor]]:
        """:meth:`raster` in strips along its first image dimension (axis ``d - 1``), in order: yields
        ``(first, part)``, ``part`` the raster's rows ``first, first + 1, ...``, an even number of them
        where ``counts[d - 1]`` is even, about ``chunk`` cells in all. This default cuts the whole
        raster; maps that can rasterise a strip at a time (in cache, with no whole raster) override it."""
        rows = _strip_rows(counts, chunk)
        full = self.raster(lower, step, counts, chunk)
        for first in range(0, counts[-1], rows):
            yield first, full[first:first + rows]

    def bounds(self) -> torch.Tensor:  # pragma: no cover - abstract
        """Axis-aligned extent of the map's data, ``(2, d)``: row 0 the lower corner, row 1 the upper."""
        raise NotImplementedError

    def contains(self, points: torch.Tensor) -> torch.Tensor:
        """``points (..., d)`` -> bool ``(...)``: inside :meth:`bounds`."""
        b = self.bounds().to(points)
        return ((points >= b[0]) & (points <= b[1])).all(-1)


def _strip_rows(counts: list[int], chunk: int) -> int:
    """Rows of :meth:`OccupancyMap.raster_strips`: about ``chunk`` cells a strip, an even number."""
    return max(2, chunk // math.prod(counts[:-1])) // 2 * 2


def ball_radius(centres: torch.Tensor, radius: torch.Tensor | float) -> torch.Tensor:
    """``radius`` (a float or a tensor broadcasting to ``centres.shape[:-1]``) as a tensor of that shape."""
    return torch.as_tensor(radius, dtype=centres.dtype, device=centres.device).expand(centres.shape[:-1])

