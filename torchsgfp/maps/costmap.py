"""A precomputed CHOMP-style cost map (Zucker et al., IJRR 2013) from *known* geometry.

The cost of a workspace point at signed distance ``d`` (metres, negative inside obstacles) is

    c(d) = -d + eps/2               d < 0
           (d - eps)^2 / (2 eps)    0 <= d <= eps
           0                        d > eps

continuous with a continuous first derivative, defined (and repulsive) everywhere: the "well
behaved" cost of the paper's Fig. 2a that occupancy maps lack. :class:`CostMap` builds it from a
signed-distance callable (e.g. a scene's ``signed_distance``) or from a boolean occupancy grid
through an exact Euclidean distance transform, and differentiates through both.

How ``p_safe`` applies
----------------------
A cost is not a probability. So that the cost map drops into every planner, dense check and
``p_safe`` threshold of torchsgfp, :class:`CostMap` is an :class:`~torchsgfp.maps.OccupancyMap`
whose ``occupancy`` is a fixed monotone map of the cost to ``[0, 1)``::

    occupancy(x) = 1 - 2 ** (-c(x) / (eps / 2))

It is 0 where the cost is 0 (farther than ``eps`` from every obstacle), exactly **0.5 on obstacle
surfaces** (``c = eps / 2``), and tends to 1 deep inside. Hence ``p_safe = 0.5`` means "outside
every obstacle" (``d >= 0``), and a smaller ``p_safe = 1 - 2**(-(eps - d0)^2 / eps^2)`` means
"at least ``d0`` from every obstacle" for ``0 <= d0 <= eps`` (:meth:`CostMap.p_safe_for_clearance`).
Planners that descend a cost (STOMP, the RKHS planner) use :meth:`CostMap.cost` directly when
given a cost map; the occupancy planners (SGFP, the GP planner) see only ``occupancy``.
"""
from __future__ import annotations

import math
from collections.abc import Callable

import torch
import torch.nn.functional as F

from ..errors import InvalidInputError
from .base import OccupancyMap

SCENE_EPSILON = 0.1  # m, reach outside obstacles of a scene file's exact map (load_map), as the arm benchmark's


def chomp_cost(d: torch.Tensor, epsilon: float) -> torch.Tensor:
    """CHOMP obstacle cost of signed distances ``d (...)`` (metres) -> ``(...)`` metres."""
    inside = -d + 0.5 * epsilon
    band = (d - epsilon) ** 2 / (2 * epsilon)
    return torch.where(d < 0, inside, torch.where(d <= epsilon, band, torch.zeros_like(d)))


def _min_plus(f: torch.Tensor, axis: int, chunk_elems: int = 1 << 24) -> torch.Tensor:
    """``g[i] = min_j f[j] + (i - j)^2`` along ``axis`` (one pass of the separable squared EDT)."""
    f = f.movedim(axis, -1)
    shape, n = f.shape, f.shape[-1]
    rows = f.reshape(-1, n)
    idx = torch.arange(n, dtype=f.dtype, device=f.device)
    offset = (idx.view(-1, 1) - idx.view(1, -1)) ** 2  # (i, j)
    step = max(1, chunk_elems // (n * n))
    out = torch.cat([(r.unsqueeze(1) + offset).amin(-1) for r in rows.split(step)])
    return out.reshape(shape).movedim(-1, axis)


def distance_to(mask: torch.Tensor) -> torch.Tensor:
    """Exact Euclidean distance (in cells) from every cell to the nearest ``True`` cell of ``mask``.

    ``mask (n_0, ..., n_{d-1})`` bool. Uses SciPy's ``distance_transform_edt`` when importable, else
    an exact separable transform in torch (``O(n^{d+1})`` for an ``n^d`` grid, chunked). Cells with no
    ``True`` cell anywhere get the grid diagonal (finite).
    """
    cap = float(math.sqrt(sum(s * s for s in mask.shape)))
    if not bool(mask.any()):
        return torch.full(mask.shape, cap, dtype=torch.float64, device=mask.device)
    try:
        from scipy.ndimage import distance_transform_edt

        return torch.from_numpy(distance_transform_edt(~mask.cpu().numpy())).to(mask.device)
    except ImportError:  # pragma: no cover - exercised where SciPy is absent
        pass
    f = torch.where(mask, 0.0, float("inf")).to(torch.float64)
    for axis in range(mask.ndim):
        f = _min_plus(f, axis)
    return f.sqrt()


def grid_signed_distance(occupied: torch.Tensor, resolution: float) -> torch.Tensor:
    """Signed distance (metres) at the cell centres of a boolean grid, negative inside obstacles.

    A free cell next to an occupied one gets ``+resolution / 2`` and the occupied one
    ``-resolution / 2``, so the zero level set lies on the shared cell edge.
    """
    d_occ = distance_to(occupied)  # free cells: distance to the nearest occupied centre
    d_free = distance_to(~occupied)
    return torch.where(occupied, -(d_free - 0.5), d_occ - 0.5) * resolution


class CostMap(OccupancyMap):
    """CHOMP cost map as a differentiable :class:`~torchsgfp.maps.OccupancyMap` (module docstring).

    Build it with :meth:`from_signed_distance` or :meth:`from_grid`. ``cost(points)`` is the CHOMP
    cost (metres), ``signed_distance(points)`` the distance used, ``occupancy(points)`` the monotone
    map of the cost to ``[0, 1)`` that ``p_safe`` and the dense check read; ``forward`` validates
    and returns the occupancy. All are differentiable in the points.
    """

    def __init__(
        self,
        signed_distance: Callable[[torch.Tensor], torch.Tensor] | None,
        bounds: torch.Tensor,
        epsilon: float = 0.5,
        *,
        _grid: torch.Tensor | None = None,
        _origin: torch.Tensor | None = None,
        _resolution: float | None = None,
    ):
        super().__init__()
        if not (isinstance(epsilon, (int, float)) and math.isfinite(epsilon) and epsilon > 0):
            raise InvalidInputError(f"epsilon must be a finite number > 0 (metres), got {epsilon!r}")
        bounds = torch.as_tensor(bounds)
        bounds = bounds if bounds.is_floating_point() else bounds.double()  # planners follow its dtype
        if bounds.ndim != 2 or bounds.shape[0] != 2 or bounds.shape[1] not in (2, 3):
            raise InvalidInputError(f"bounds must have shape (2, d) with d in (2, 3), got {tuple(bounds.shape)}")
        if not (torch.isfinite(bounds).all() and (bounds[1] > bounds[0]).all()):
            raise InvalidInputError(f"bounds must be finite with upper > lower, got {bounds.tolist()}")
        if signed_distance is None and _grid is None:
            raise InvalidInputError("give a signed_distance callable or use CostMap.from_grid")
        self.dim = int(bounds.shape[1])
        self.epsilon = float(epsilon)
        self._sdf = signed_distance
        self.register_buffer("_bounds", bounds)
        self.resolution = _resolution  # read by dense_check for its step
        if _grid is not None:
            self.register_buffer("grid_sdf", _grid)  # (n_0, ..., n_{d-1}) metres at cell centres
            self.register_buffer("origin", _origin)

    @classmethod
    def from_signed_distance(
        cls, signed_distance: Callable[[torch.Tensor], torch.Tensor], bounds: torch.Tensor, epsilon: float = 0.5
    ) -> CostMap:
        """From any callable ``points (..., d) -> signed distance (...)`` in metres (negative inside),
        e.g. ``Scene.signed_distance``; ``bounds (2, d)`` the map's extent."""
        if not callable(signed_distance):
            raise InvalidInputError("signed_distance must be callable: points (..., d) -> (...)")
        return cls(signed_distance, bounds, epsilon)

    @classmethod
    def from_grid(
        cls, occupied: torch.Tensor, resolution: float, origin: torch.Tensor | tuple = (0.0, 0.0), epsilon: float = 0.5
    ) -> CostMap:
        """From a boolean grid ``occupied[i_0, i_1(, i_2)]`` indexed along x, y(, z) (not image
        rows): cell ``i`` covers ``origin + [i, i + 1) * resolution`` metres. The signed distance at
        cell centres (exact EDT) is interpolated (bi/trilinearly) and clamped at the border."""
        occupied = torch.as_tensor(occupied)
        if occupied.dtype != torch.bool or occupied.ndim not in (2, 3) or min(occupied.shape) < 2:
            raise InvalidInputError(f"occupied must be a bool grid of 2 or 3 dims, each >= 2, got {occupied.dtype} {tuple(occupied.shape)}")
        if not (isinstance(resolution, (int, float)) and math.isfinite(resolution) and resolution > 0):
            raise InvalidInputError(f"resolution must be a finite number > 0 (metres), got {resolution!r}")
        origin = torch.as_tensor(origin, dtype=torch.float64).reshape(-1)
        if origin.shape[0] != occupied.ndim or not torch.isfinite(origin).all():
            raise InvalidInputError(f"origin must be {occupied.ndim} finite numbers, got {origin.tolist()}")
        size = torch.tensor(occupied.shape, dtype=torch.float64) * resolution
        bounds = torch.stack([origin, origin + size])
        sdf = grid_signed_distance(occupied, float(resolution)).to(torch.float64)
        return cls(None, bounds, epsilon, _grid=sdf, _origin=origin, _resolution=float(resolution))

    def bounds(self) -> torch.Tensor:
        return self._bounds

    def signed_distance(self, points: torch.Tensor) -> torch.Tensor:
        """``points (..., d)`` metres -> signed distance ``(...)`` metres (negative inside)."""
        if self._sdf is not None:
            return self._sdf(points)
        return self._interpolate(points)

    def _interpolate(self, points: torch.Tensor) -> torch.Tensor:
        grid = self.grid_sdf.to(points)
        n = torch.tensor(grid.shape, dtype=points.dtype, device=points.device)
        first = self.origin.to(points) + 0.5 * self.resolution  # centre of cell 0
        u = 2 * (points - first) / ((n - 1) * self.resolution) - 1  # [-1, 1] over the centres
        lead = points.shape[:-1]
        flat = u.reshape(*([1] * self.dim), -1, self.dim)  # (1, [1,] 1, P, d): x first, as grid_sample reads
        image = grid.permute(*reversed(range(self.dim))).unsqueeze(0).unsqueeze(0)  # (1, 1, [z,] y, x)
        out = F.grid_sample(image, flat, mode="bilinear", padding_mode="border", align_corners=True)
        return out.reshape(lead)

    def cost(self, points: torch.Tensor) -> torch.Tensor:
        """CHOMP cost ``(...)`` (metres) at ``points (..., d)``."""
        return chomp_cost(self.signed_distance(points), self.epsilon)

    def occupancy(self, points: torch.Tensor) -> torch.Tensor:
        """``1 - 2 ** (-cost / (eps / 2))`` in ``[0, 1)``: 0.5 on obstacle surfaces."""
        return self._cost_to_occupancy(self.cost(points))

    def _cost_to_occupancy(self, cost: torch.Tensor) -> torch.Tensor:
        return 1 - torch.exp(-math.log(2.0) * cost / (0.5 * self.epsilon))

    def verdict_occupancy(self, points: torch.Tensor) -> torch.Tensor:
        """:meth:`occupancy` inside :meth:`bounds`; outside them the map describes nothing: unknown,
        at least the prior 0.5 (blocked under a ``p_safe`` below it)."""
        occupancy = self.occupancy(points)
        return torch.where(self.contains(points), occupancy, occupancy.clamp(min=0.5))

    def occupancy_bound(self, centres: torch.Tensor, radius: torch.Tensor | float) -> torch.Tensor:
        """Upper bound of :meth:`verdict_occupancy` over balls: the occupancy falls with the signed
        distance, which changes by at most ``L r`` over a ball of radius ``r`` (``L = 1`` for a true
        distance function, ``sqrt(d)`` for the interpolated grid, whose centre values differ by at
        most one cell per cell); a ball not wholly inside :meth:`bounds` is bounded by at least 0.5."""
        lipschitz = 1.0 if self._sdf is not None else math.sqrt(self.dim)
        r = torch.as_tensor(radius, dtype=centres.dtype, device=centres.device)
        least = self.signed_distance(centres) - lipschitz * r
        bound = self._cost_to_occupancy(chomp_cost(least, self.epsilon))
        box = self.bounds().to(centres)
        reach = r.unsqueeze(-1) if r.ndim else r
        inside = ((centres - reach >= box[0]) & (centres + reach <= box[1])).all(-1)
        return torch.where(inside, bound, bound.clamp(min=0.5))

    def p_safe_for_clearance(self, clearance: float) -> float:
        """The ``p_safe`` that demands ``clearance`` metres (``0 <= clearance <= eps``) from obstacles."""
        if not 0 <= clearance <= self.epsilon:
            raise InvalidInputError(f"clearance must be in [0, epsilon={self.epsilon}], got {clearance}")
        c = (clearance - self.epsilon) ** 2 / (2 * self.epsilon)
        return 1 - 2 ** (-c / (0.5 * self.epsilon))


__all__ = ["CostMap", "chomp_cost", "grid_signed_distance", "distance_to", "SCENE_EPSILON"]
