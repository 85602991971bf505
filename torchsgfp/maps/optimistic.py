"""The planning view of a partly observed Bayesian Hilbert map: unknown space reads optimistic."""
from __future__ import annotations

import itertools
import math

import torch

from ..errors import InvalidInputError
from .base import OccupancyMap
from .bayesian import OBSERVED_SCALE, BayesianHilbertMap


class OptimisticMap(OccupancyMap):
    """``s(x) p(x) + (1 - s(x)) p_unknown``: ``p`` the ``bayesian`` map's occupancy (mean, or its
    ``k``-sigma upper quantile), ``s`` its coverage (:meth:`~BayesianHilbertMap.posterior`).

    Args:
        bayesian: the map, updated as scans arrive (the view follows it).
        region: ``(2, d)`` metres, the box plans may use (e.g. the building's extent); it must
            hold the goal, which may not have been seen yet.
        k: ``None`` for the mean occupancy, else the quantile ``sigmoid(mean + k sigma)``.
        p_unknown: the occupancy assumed where nothing was observed. Near that of observed free
            space (about 0.02 on the bundled logs' maps) so that the edge of the observed region
            pushes a path little: at 0.3 the step from unknown to free space pushed paths that
            skirt the edge into the walls beside it, and fresh plans through Intel's doorways
            needed 130-230 iterations instead of 6.
    """

    def __init__(self, bayesian: BayesianHilbertMap, region: torch.Tensor, k: float | None = None,
                 p_unknown: float = 0.05):
        super().__init__()
        if not (isinstance(p_unknown, (int, float)) and 0 < p_unknown < 1):
            raise InvalidInputError(f"p_unknown must be a probability in (0, 1), got {p_unknown!r}")
        if k is not None and not (isinstance(k, (int, float)) and math.isfinite(k) and k >= 0):
            raise InvalidInputError(f"k must be None or a finite number >= 0, got {k!r}")
        region = torch.as_tensor(region)
        if region.ndim != 2 or region.shape[0] != 2 or not bool((region[1] > region[0]).all()):
            raise InvalidInputError(f"region must be (2, d) with its upper row above its lower, got {region.tolist()}")
        self.bayesian, self.k, self.p_unknown = bayesian, k, float(p_unknown)
        self.resolution = bayesian.resolution
        self.register_buffer("region", region.to(bayesian.hilbert.weight.dtype))

    @property
    def dim(self) -> int:
        return int(self.region.shape[1])

    def bounds(self) -> torch.Tensor:
        return self.region

    def occupancy(self, points: torch.Tensor) -> torch.Tensor:
        mean, variance, s = self.bayesian.posterior(points)
        logit = mean if self.k is None else self.bayesian.quantile(mean, variance, self.k)
        return s * torch.sigmoid(logit) + (1 - s) * self.p_unknown

    def raster(self, lower: torch.Tensor, step: float, counts: list[int], chunk: int = 1 << 18) -> torch.Tensor:
        """:meth:`OccupancyMap.raster`; the mean view's (``k`` None) by the features' separable
        lattice sums (:meth:`~torchsgfp.features.SparseRBFFeatures.lattice_strips`) of the weights
        and of the data's feature mass, not point queries (the coarse grid of every fresh plan is
        a raster of the map as it is then). The quantile view queries points."""
        if self.k is not None:
            return super().raster(lower, step, counts, chunk)
        feats, like = self.bayesian.hilbert.features, next(itertools.chain(self.parameters(), self.buffers()))
        mean, mass = (torch.cat([part for _, part in feats.lattice_strips(w, lower, step, counts)])
                      for w in (self.bayesian.hilbert.weight.detach(), self.bayesian.evidence))
        s = 1 - torch.exp(-mass / OBSERVED_SCALE)
        return (s * torch.sigmoid(mean) + (1 - s) * self.p_unknown).to(like)

    @property
    def has_bound(self) -> bool:
        return self.bayesian.has_bound

    def occupancy_bound(self, centres: torch.Tensor, radius: torch.Tensor | float) -> torch.Tensor:
        """``p_unknown + s (p - p_unknown)`` is at most ``p_unknown + s_max (p_max - p_unknown)^+``,
        with the map's bounds over the ball (:meth:`BayesianHilbertMap.quantile_bound`,
        :meth:`~BayesianHilbertMap.observed_bound`)."""
        p_max = torch.sigmoid(self.bayesian.quantile_bound(centres, radius, self.k or 0.0))
        s_max = self.bayesian.observed_bound(centres, radius)
        return self.p_unknown + s_max * (p_max - self.p_unknown).clamp(min=0)


__all__ = ["OptimisticMap"]
