"""A Bayesian Hilbert map: a Gaussian over the weights, fitted in batch or one scan at a time.

After Senanayake & Ramos (2017), with a diagonal Laplace approximation instead of their
variational bound: the posterior over the sparse-feature weights is ``N(mu, diag(1 / lambda))``.
Online, the posterior after one scan is the prior of the next (:meth:`BayesianHilbertMap.update`),
so memory is one mean and one precision per feature, whatever the number of scans seen.

The logit ``a(x) = w . phi(x)`` is then Gaussian, ``N(mu . phi(x), sum_k phi_k(x)^2 / lambda_k)``,
which gives the mean and variance of the occupancy ``sigmoid(a)`` (Gauss-Hermite quadrature) and
its upper quantiles ``sigmoid(mu . phi + k sigma)`` (exact: the sigmoid is monotone), all
differentiable in ``x``. :meth:`BayesianHilbertMap.upper` wraps a quantile as an ordinary
:class:`~torchsgfp.maps.OccupancyMap`, so :func:`torchsgfp.plan` plans a chance constraint as it is.
"""
from __future__ import annotations

import math

import numpy as np
import torch
from torch import nn

from ..errors import InvalidInputError
from ..features import SparseRBFFeatures
from .base import OccupancyMap, check_points
from .hilbert import HilbertMap
from .online import balanced_weights, grow_grid, newton_steps, regrid, scan_points

HERMITE_NODES = 16  # Gauss-Hermite nodes for the moments of sigmoid(a), a Gaussian


class BayesianHilbertMap(OccupancyMap):
    """Occupancy ``sigmoid(mu . phi(x))`` with a Gaussian posterior over the weights.

    The mean map is a sparse-feature :class:`HilbertMap` (``self.hilbert``, usable and savable on
    its own); ``precision (M,)`` is the diagonal posterior precision of its weights. Space no
    data touched keeps the prior: mean 0.5 and the prior's variance.

    Args:
        resolution: feature grid spacing, metres; lengthscale: kernel radius (default 2 x resolution).
        prior_precision: ``lambda_0`` of every weight's prior ``N(0, 1 / lambda_0)``.
        steps: Newton steps per :meth:`update`.
        margin: metres the feature grid grows by beyond new data, so that growth is rare.
        free_spacing: spacing of free points along a beam in :meth:`update_scan`, metres.
        dtype, device: of the weights.
    """

    def __init__(self, resolution: float = 0.1, lengthscale: float | None = None, prior_precision: float = 1.0,
                 steps: int = 3, margin: float = 4.0, free_spacing: float = 0.4,
                 dtype: torch.dtype | None = None, device: torch.device | str | None = None):
        super().__init__()
        for name, value in (("prior_precision", prior_precision), ("margin", margin), ("free_spacing", free_spacing)):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise InvalidInputError(f"{name} must be a finite number > 0, got {value!r}")
        if not (isinstance(steps, int) and steps >= 1):
            raise InvalidInputError(f"steps must be an integer >= 1, got {steps!r}")
        self.hilbert = HilbertMap("sparse", resolution, lengthscale, dtype=dtype, device=device)
        self.resolution = self.hilbert.resolution
        self.prior_precision, self.steps = float(prior_precision), steps
        self.margin, self.free_spacing = float(margin), float(free_spacing)
        self.register_buffer("precision", self.hilbert.weight.new_zeros(0))

    @property
    def dim(self) -> int:
        return self.hilbert.dim

    @property
    def fitted(self) -> bool:
        return self.hilbert.fitted

    def bounds(self) -> torch.Tensor:
        """Extent of the data seen so far, ``(2, d)`` metres."""
        self._require_data()
        return self.hilbert.bounds()

    def _require_data(self) -> None:
        if not self.fitted:
            raise InvalidInputError("BayesianHilbertMap has seen no data: call update(), update_scan() or fit()")

    # ----------------------------------------------------------------------------------- learning
    def _set(self, features: SparseRBFFeatures, weight: torch.Tensor, precision: torch.Tensor,
             extent: torch.Tensor) -> None:
        self.hilbert.features = features
        self.hilbert.weight = nn.Parameter(weight, requires_grad=False)
        self.hilbert.extent = extent
        self.precision = precision

    def _cover(self, points: torch.Tensor) -> None:
        """Grow the extent and the feature grid so that they cover ``points (N, d)``."""
        lo, hi = points.amin(0).detach(), points.amax(0).detach()
        pad = self.hilbert.config["lengthscale"]
        if not self.fitted:
            lower, upper = lo - pad - self.margin, hi + pad + self.margin
            feats = SparseRBFFeatures(lower, upper, self.resolution, pad).to(device=points.device)
            w = points.new_zeros(feats.num_features)
            self._set(feats, w, torch.full_like(w, self.prior_precision), torch.stack([lo, hi]))
            return
        extent = torch.stack([torch.minimum(self.hilbert.extent[0], lo), torch.maximum(self.hilbert.extent[1], hi)])
        feats, where = grow_grid(self.hilbert.features, extent[0] - pad, extent[1] + pad, self.margin)
        if where is None:
            self.hilbert.extent = extent
            return
        n = feats.num_features
        self._set(feats, regrid(self.hilbert.weight.detach(), where, n, 0.0),
                  regrid(self.precision, where, n, self.prior_precision), extent)

    def _validate(self, points: torch.Tensor, labels: torch.Tensor, sample_weight: torch.Tensor | None):
        if not isinstance(points, torch.Tensor) or points.ndim != 2 or points.shape[0] == 0:
            raise InvalidInputError(f"points must be a non-empty (N, d) tensor, got "
                                    f"{getattr(points, 'shape', type(points).__name__)}")
        check_points(points, points.shape[1] if not self.fitted else self.dim, "points")
        if not isinstance(labels, torch.Tensor) or labels.shape != points.shape[:1]:
            raise InvalidInputError(f"labels must be a tensor of shape ({points.shape[0]},), got "
                                    f"{getattr(labels, 'shape', type(labels).__name__)}")
        if not ((labels == 0) | (labels == 1)).all():
            raise InvalidInputError("labels must be 0 (free) or 1 (occupied)")
        like = self.hilbert.weight
        points, labels = points.to(like), labels.to(like)
        if sample_weight is None:
            return points, labels, balanced_weights(labels)
        if (not isinstance(sample_weight, torch.Tensor) or sample_weight.shape != labels.shape
                or not torch.isfinite(sample_weight).all() or (sample_weight < 0).any()):
            raise InvalidInputError(f"sample_weight must be finite, >= 0 and of shape ({len(labels)},)")
        return points, labels, sample_weight.to(like)

    @torch.no_grad()
    def update(self, points: torch.Tensor, labels: torch.Tensor, sample_weight: torch.Tensor | None = None
               ) -> "BayesianHilbertMap":
        """Take in labelled points ``(N, d)`` metres, ``labels (N,)`` in {0, 1}: the posterior so far
        is the prior, :func:`~torchsgfp.maps.online.newton_steps` fits the points, and their
        curvature is added to the precision. ``sample_weight (N,)`` defaults to equal total weight
        for both classes (:func:`~torchsgfp.maps.online.balanced_weights`). Grows the map to cover
        the points. Returns self."""
        points, labels, c = self._validate(points, labels, sample_weight)
        self._cover(points)
        w, curvature = newton_steps(self.hilbert.features, self.hilbert.weight.detach(), self.precision,
                                    points, labels, c, self.steps)
        self.hilbert.weight.copy_(w)
        self.precision.add_(curvature)
        return self

    def update_scan(self, origin: torch.Tensor, angles: torch.Tensor, ranges: torch.Tensor, max_range: float,
                    generator: torch.Generator | None = None) -> "BayesianHilbertMap":
        """Take in one laser scan (see :func:`~torchsgfp.maps.online.scan_points`). Returns self."""
        points, labels = scan_points(origin, angles, ranges, max_range, self.free_spacing, generator)
        return self.update(points, labels)

    def fit(self, points: torch.Tensor, labels: torch.Tensor, generator: torch.Generator | None = None,
            chunk: int = 1 << 18) -> "BayesianHilbertMap":
        """Batch fit: the mean by :meth:`HilbertMap.fit` on all points, then the Laplace precision
        ``lambda_0 + sum_n c_n p_n (1 - p_n) phi_nk^2`` at that mean (class-balanced ``c_n``).
        Replaces whatever the map held. Returns self."""
        points, labels, c = self._validate(points, labels, None)
        self.hilbert.fit(points, labels, generator=generator)
        feats, w = self.hilbert.features, self.hilbert.weight.detach()
        precision = torch.full_like(w, self.prior_precision)
        with torch.no_grad():
            for x, cc in zip(points.split(chunk), c.split(chunk)):
                values, index = feats.sparse(x)
                p = torch.sigmoid((w[index] * values).sum(-1))
                precision.index_add_(0, index.reshape(-1), (values.square() * (cc * p * (1 - p)).unsqueeze(-1)).reshape(-1))
        self.precision = precision
        return self

    # ----------------------------------------------------------------------------------- queries
    def logit(self, points: torch.Tensor) -> torch.Tensor:
        """Posterior mean of the log-odds, ``points (..., d)`` -> ``(...)``."""
        self._require_data()
        return self.hilbert.logit(points)

    def logit_variance(self, points: torch.Tensor) -> torch.Tensor:
        """Posterior variance of ``w . phi(x)``, ``points (..., d)`` -> ``(...)``; 0 off the feature grid."""
        self._require_data()
        x = points.to(self.precision.dtype)
        values, index = self.hilbert.features.sparse(x)
        return (values.square() / self.precision[index]).sum(-1).to(points.dtype)

    def prior_logit_variance(self, points: torch.Tensor) -> torch.Tensor:
        """Variance of ``w . phi(x)`` under the prior alone (no data), ``(...)``."""
        self._require_data()
        values, _ = self.hilbert.features.sparse(points.to(self.precision.dtype))
        return (values.square().sum(-1) / self.prior_precision).to(points.dtype)

    def occupancy(self, points: torch.Tensor) -> torch.Tensor:
        """``sigmoid`` of the mean logit (the MAP map), ``(...)``."""
        return torch.sigmoid(self.logit(points))

    def occupancy_moments(self, points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Mean and variance of the occupancy ``sigmoid(a)``, ``a ~ N(mean, variance)`` of the logit,
        by Gauss-Hermite quadrature: ``points (..., d)`` -> two ``(...)`` tensors."""
        mu, var = self.logit(points), self.logit_variance(points)
        nodes, weights = np.polynomial.hermite.hermgauss(HERMITE_NODES)
        nodes = torch.as_tensor(nodes, dtype=mu.dtype, device=mu.device)
        weights = torch.as_tensor(weights / math.sqrt(math.pi), dtype=mu.dtype, device=mu.device)
        p = torch.sigmoid(mu.unsqueeze(-1) + math.sqrt(2.0) * var.clamp(min=0).sqrt().unsqueeze(-1) * nodes)
        mean = (p * weights).sum(-1)
        return mean, ((p - mean.unsqueeze(-1)).square() * weights).sum(-1)

    def quantile_logit(self, points: torch.Tensor, k: float) -> torch.Tensor:
        """``mean + k sigma`` of the logit, ``(...)``: ``sigmoid`` of it is an upper quantile of the
        occupancy (``k = 1.645``: 95 %)."""
        var = self.logit_variance(points)
        return self.logit(points) + k * (var + torch.finfo(var.dtype).tiny).sqrt()

    def upper(self, k: float = 1.645) -> "QuantileMap":
        """An :class:`OccupancyMap` reading the ``k``-sigma upper quantile of this map's occupancy."""
        return QuantileMap(self, k)


class QuantileMap(OccupancyMap):
    """``sigmoid(mean + k sigma)`` of a :class:`BayesianHilbertMap`'s logit: a planner that keeps this
    under ``p_safe`` keeps the occupancy under ``p_safe`` with probability ``Phi(k)`` at each point.

    Follows the map it wraps (updates to it show here). ``k >= 0``.
    """

    def __init__(self, bayesian: BayesianHilbertMap, k: float = 1.645):
        super().__init__()
        if not (isinstance(k, (int, float)) and math.isfinite(k) and k >= 0):
            raise InvalidInputError(f"k must be a finite number >= 0, got {k!r}")
        self.bayesian, self.k = bayesian, float(k)
        self.resolution = bayesian.resolution

    @property
    def dim(self) -> int:
        return self.bayesian.dim

    def bounds(self) -> torch.Tensor:
        return self.bayesian.bounds()

    def occupancy(self, points: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid(self.bayesian.quantile_logit(points, self.k))
