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

from ..errors import InvalidInputError
from ..features import SparseRBFFeatures
from .base import OccupancyMap, ball_radius
from .hilbert import HilbertMap
from .online import balanced_weights, scan_points

HERMITE_NODES = 16  # Gauss-Hermite nodes for the moments of sigmoid(a), a Gaussian
OBSERVED_SCALE = 0.5  # summed feature mass of data at which a point counts as 63 % observed


class BayesianHilbertMap(OccupancyMap):
    """Occupancy ``sigmoid(mu . phi(x))`` with a Gaussian posterior over the weights.

    The mean map is a sparse-feature :class:`HilbertMap` (``self.hilbert``, usable and savable on
    its own); ``precision (M,)`` is the diagonal posterior precision of its weights. Features
    exist only in blocks near data seen (:meth:`HilbertMap.extend`); new ones start at the prior
    ``N(0, 1 / lambda_0)``. Far from all data the occupancy is the prior's 0.5 exactly, with
    variance 0: no weight is represented there.

    Args:
        resolution: feature grid spacing, metres; lengthscale: kernel radius (default 2 x resolution).
        prior_precision: ``lambda_0`` of every weight's prior ``N(0, 1 / lambda_0)``.
        steps: Newton steps per :meth:`update`.
        block: features come in blocks of ``block^d`` centres (see :class:`HilbertMap`).
        free_spacing: spacing of free points along a beam in :meth:`update_scan`, metres.
        dtype, device: of the weights.
    """

    def __init__(self, resolution: float = 0.1, lengthscale: float | None = None, prior_precision: float = 0.1,
                 steps: int = 3, free_spacing: float = 0.4, block: int = 8,
                 dtype: torch.dtype | None = None, device: torch.device | str | None = None):
        super().__init__()
        for name, value in (("prior_precision", prior_precision), ("free_spacing", free_spacing)):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise InvalidInputError(f"{name} must be a finite number > 0, got {value!r}")
        if not (isinstance(steps, int) and steps >= 1):
            raise InvalidInputError(f"steps must be an integer >= 1, got {steps!r}")
        self.hilbert = HilbertMap("sparse", resolution, lengthscale, block=block, dtype=dtype, device=device)
        self.resolution = self.hilbert.resolution
        self.prior_precision, self.steps, self.free_spacing = float(prior_precision), steps, float(free_spacing)
        self.register_buffer("precision", self.hilbert.weight.new_zeros(0))
        self.register_buffer("evidence", self.hilbert.weight.new_zeros(0))  # (M,) sum of phi_k over data seen

    @property
    def dim(self) -> int:
        return self.hilbert.dim

    @property
    def fitted(self) -> bool:
        return self.hilbert.fitted

    def bounds(self) -> torch.Tensor:
        """Extent of the data seen so far, ``(2, d)`` metres."""
        self._require_data()
        return self.hilbert.extent

    def _require_data(self) -> None:
        if not self.fitted:
            raise InvalidInputError("BayesianHilbertMap has seen no data: call update(), update_scan() or fit()")

    # ----------------------------------------------------------------------------------- learning
    @torch.no_grad()
    def update(self, points: torch.Tensor, labels: torch.Tensor, sample_weight: torch.Tensor | None = None
               ) -> "BayesianHilbertMap":
        """Take in labelled points ``(N, d)`` metres, ``labels (N,)`` in {0, 1}: the posterior so far
        is the prior, :meth:`HilbertMap.update` fits the points under it (its :meth:`~HilbertMap.learn` after :meth:`~HilbertMap.extend` (growing the map by whole
        blocks of features, which start at the prior), and their curvature is added to the
        precision. ``sample_weight (N,)`` defaults to equal total weight for both classes
        (:func:`~torchsgfp.maps.online.balanced_weights`). Returns self."""
        points, labels = self.hilbert.labelled(points, labels)
        added = self.hilbert.extend(points)
        if added:
            self.precision = torch.cat([self.precision, self.precision.new_full((added,), self.prior_precision)])
            self.evidence = torch.cat([self.evidence, self.evidence.new_zeros(added)])
        touched, curvature, density = self.hilbert.learn(points, labels, sample_weight, self.precision, self.steps)
        self.precision[touched] += curvature
        self.evidence[touched] += density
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
        self.hilbert.fit(points, labels, generator=generator)
        points, labels = self.hilbert.labelled(points, labels)
        c = balanced_weights(labels)
        feats, w = self.hilbert.features, self.hilbert.weight.detach()
        precision, evidence = torch.full_like(w, self.prior_precision), torch.zeros_like(w)
        with torch.no_grad():
            for x, cc in zip(points.split(chunk), c.split(chunk)):
                values, index = feats.sparse(x)
                p = torch.sigmoid((w[index] * values).sum(-1))
                precision.index_add_(0, index.reshape(-1), (values.square() * (cc * p * (1 - p)).unsqueeze(-1)).reshape(-1))
                evidence.index_add_(0, index.reshape(-1), values.reshape(-1))
        self.precision, self.evidence = precision, evidence
        return self

    # ----------------------------------------------------------------------------------- queries
    def posterior(self, points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The logit's posterior at ``points (..., d)``, from one feature lookup: three ``(...)`` tensors,

        - mean ``mu . phi(x)``;
        - variance ``sum_k phi_k(x)^2 / lambda_k`` (0 where no feature is);
        - coverage in ``[0, 1)``: ``1 - exp(-sum_k phi_k(x) e_k / OBSERVED_SCALE)``, ``e_k`` the
          summed feature values of all data seen (about the points within a kernel radius); 0
          where no data came near.
        """
        self._require_data()
        values, index = self.hilbert.features.sparse(points.to(self.precision.dtype))
        mean = (self.hilbert.weight[index] * values).sum(-1)
        variance = (values.square() / self.precision[index]).sum(-1)
        coverage = 1 - torch.exp(-(values * self.evidence[index]).sum(-1) / OBSERVED_SCALE)
        return mean.to(points.dtype), variance.to(points.dtype), coverage.to(points.dtype)

    def logit(self, points: torch.Tensor) -> torch.Tensor:
        """Posterior mean of the log-odds, ``points (..., d)`` -> ``(...)``."""
        return self.posterior(points)[0]

    def logit_variance(self, points: torch.Tensor) -> torch.Tensor:
        """Posterior variance of the log-odds ``w . phi(x)``, ``(...)``."""
        return self.posterior(points)[1]

    def prior_logit_variance(self, points: torch.Tensor) -> torch.Tensor:
        """Variance of ``w . phi(x)`` under the prior alone (no data), ``(...)``."""
        self._require_data()
        values, _ = self.hilbert.features.sparse(points.to(self.precision.dtype))
        return (values.square().sum(-1) / self.prior_precision).to(points.dtype)

    def observed(self, points: torch.Tensor) -> torch.Tensor:
        """The coverage of :meth:`posterior`, ``(...)`` in ``[0, 1)``."""
        return self.posterior(points)[2]

    def occupancy(self, points: torch.Tensor) -> torch.Tensor:
        """``sigmoid`` of the mean logit (the MAP map), ``(...)``."""
        return torch.sigmoid(self.logit(points))

    def occupancy_moments(self, points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Mean and variance of the occupancy ``sigmoid(a)``, ``a ~ N(mean, variance)`` of the logit,
        by Gauss-Hermite quadrature: ``points (..., d)`` -> two ``(...)`` tensors."""
        mu, var, _ = self.posterior(points)
        nodes, weights = np.polynomial.hermite.hermgauss(HERMITE_NODES)
        nodes = torch.as_tensor(nodes, dtype=mu.dtype, device=mu.device)
        weights = torch.as_tensor(weights / math.sqrt(math.pi), dtype=mu.dtype, device=mu.device)
        p = torch.sigmoid(mu.unsqueeze(-1) + math.sqrt(2.0) * var.clamp(min=0).sqrt().unsqueeze(-1) * nodes)
        mean = (p * weights).sum(-1)
        return mean, ((p - mean.unsqueeze(-1)).square() * weights).sum(-1)

    @staticmethod
    def quantile(mean: torch.Tensor, variance: torch.Tensor, k: float) -> torch.Tensor:
        """``mean + k sigma`` of a logit, ``(...)``: ``sigmoid`` of it is an upper quantile of the
        occupancy (``k = 1.645``: 95 %). Differentiable where the variance is 0 too."""
        return mean + k * (variance + torch.finfo(variance.dtype).tiny).sqrt()

    def quantile_bound(self, centres: torch.Tensor, radius: torch.Tensor | float, k: float = 0.0,
                       chunk: int = 1 << 20) -> torch.Tensor:
        """An upper bound of ``mean + k sigma`` of the logit over each closed ball, ``(...)``.

        ``centres (..., d)`` metres, ``radius`` float or ``(...)`` metres. The mean's bound is the
        features' :meth:`~torchsgfp.features.SparseRBFFeatures.weighted_sum_bound`; ``sigma`` is
        ``|diag(lambda)^(-1/2) phi(x)|``, so it moves by at most ``L r / sqrt(lambda_0)`` over the
        ball (:func:`feature_lipschitz` ``L``; precisions never fall below the prior's). Both are
        tight as the radius goes to 0, so a branch-and-bound certificate converges.
        """
        self._require_data()
        feats, dt = self.hilbert.features, self.precision.dtype
        x = centres.to(dt).reshape(-1, centres.shape[-1])
        r = ball_radius(centres, radius).reshape(-1).to(dt)
        slope = feature_lipschitz(feats) / math.sqrt(self.prior_precision)
        out = []
        for xc, rc in zip(x.split(chunk), r.split(chunk)):
            bound = feats.weighted_sum_bound(xc, rc, self.hilbert.weight.detach())
            if k:
                bound = bound + k * (self.posterior(xc)[1].clamp(min=0).sqrt() + slope * rc)
            out.append(bound)
        return torch.cat(out).reshape(centres.shape[:-1]).to(centres.dtype) if out else centres.new_zeros(centres.shape[:-1])

    def observed_bound(self, centres: torch.Tensor, radius: torch.Tensor | float) -> torch.Tensor:
        """An upper bound of :meth:`observed` over each closed ball, ``(...)`` (tight as the radius
        goes to 0: the coverage grows with a non-negative weighted sum of the features)."""
        self._require_data()
        x = centres.to(self.evidence.dtype).reshape(-1, centres.shape[-1])
        r = ball_radius(centres, radius).reshape(-1).to(x)
        total = self.hilbert.features.weighted_sum_bound(x, r, self.evidence) if len(x) else r
        return (1 - torch.exp(-total.clamp(min=0) / OBSERVED_SCALE)).reshape(centres.shape[:-1]).to(centres.dtype)

    @property
    def has_bound(self) -> bool:
        return self.hilbert.features.has_bound

    def occupancy_bound(self, centres: torch.Tensor, radius: torch.Tensor | float) -> torch.Tensor:
        """Upper bound of the (mean) occupancy over balls (:meth:`OccupancyMap.occupancy_bound`)."""
        return torch.sigmoid(self.quantile_bound(centres, radius))

    def upper(self, k: float = 1.645) -> "QuantileMap":
        """An :class:`OccupancyMap` reading the ``k``-sigma upper quantile of this map's occupancy."""
        return QuantileMap(self, k)


def feature_lipschitz(features: SparseRBFFeatures) -> float:
    """``L`` with ``|phi(x) - phi(x')| <= L |x - x'|`` (Euclidean norms) for sparse Wendland features.

    Each feature is a product over the ``d`` axes of ``psi(|x_i - c_i| / s)`` with ``psi <= 1`` and
    ``|psi'(r)| = 20 r (1 - r)^3 <= 2.11`` (at a quarter of the support ``s``); a point
    touches ``T`` centres per axis, so the squared Frobenius norm of the Jacobian is at most
    ``d T^d max|psi'|^2 / s^2``.
    """
    slope = 20 * 0.25 * 0.75**3  # max over r of |d/dr (1 - r)^4 (4 r + 1)| = 20 r (1 - r)^3
    taps = len(features.taps)
    return math.sqrt(features.dim * taps**features.dim) * slope / features.support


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
        mean, variance, _ = self.bayesian.posterior(points)
        return torch.sigmoid(self.bayesian.quantile(mean, variance, self.k))

    @property
    def has_bound(self) -> bool:
        return self.bayesian.has_bound

    def occupancy_bound(self, centres: torch.Tensor, radius: torch.Tensor | float) -> torch.Tensor:
        return torch.sigmoid(self.bayesian.quantile_bound(centres, radius, self.k))
