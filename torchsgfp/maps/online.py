"""Maps that learn while the robot drives: one laser scan at a time.

The pieces, each small:

- :func:`scan_points`: one scan (origin, beam angles, ranges, max range) -> labelled points, with
  the same labelling as a whole log (:func:`~torchsgfp.maps.carmen.training_points`).
- :func:`newton_steps`: a few steps of diagonally preconditioned Newton (majorise-minimise) on
  new labelled points, starting from the current weights and pulled towards them by a Gaussian
  prior of given precision. Cost and memory are linear in the new points; nothing of past scans
  is kept but the weights and their precision.

:meth:`HilbertMap.update <torchsgfp.maps.HilbertMap.update>` grows the map by whole blocks of
features (:meth:`~torchsgfp.maps.HilbertMap.extend`) and takes the Newton steps;
:class:`~torchsgfp.maps.bayesian.BayesianHilbertMap` adds the precision.
"""
from __future__ import annotations

import torch

from ..errors import InvalidInputError
from ..features import SparseRBFFeatures
from ..validate import check_points
from .carmen import LaserScans, training_points


def scan_points(origin: torch.Tensor, angles: torch.Tensor, ranges: torch.Tensor, max_range: float,
                free_spacing: float = 0.4, generator: torch.Generator | None = None, **labelling
                ) -> tuple[torch.Tensor, torch.Tensor]:
    """Label one laser scan: end points occupied (1), points along each beam free (0).

    Args:
        origin: sensor position ``(2,)``, metres.
        angles: world direction of each beam ``(R,)``, radians.
        ranges: readings ``(R,)``, metres; readings at or beyond ``max_range`` (or not above 0)
            are no-returns: free space along the beam, no end point.
        max_range: the sensor's no-return reading, metres.
        free_spacing, generator, labelling: as :func:`~torchsgfp.maps.carmen.training_points`
            (``hit_margin``, ``max_free_range``).

    Returns:
        points ``(N, 2)`` metres and labels ``(N,)`` in {0, 1}, float64.

    Raises:
        InvalidInputError: naming the argument that is malformed.
    """
    check_points(origin, 2, "origin")
    if origin.ndim != 1:
        raise InvalidInputError(f"origin must have shape (2,), got {tuple(origin.shape)}")
    for name, value in (("angles", angles), ("ranges", ranges)):
        if not isinstance(value, torch.Tensor) or value.ndim != 1 or not value.is_floating_point():
            raise InvalidInputError(f"{name} must be a 1-D floating tensor, got "
                                    f"{getattr(value, 'shape', type(value).__name__)}")
        if not torch.isfinite(value).all():
            raise InvalidInputError(f"{name} contains NaN or inf")
    if angles.shape != ranges.shape:
        raise InvalidInputError(f"angles {tuple(angles.shape)} and ranges {tuple(ranges.shape)} differ in shape")
    if not (isinstance(max_range, (int, float)) and max_range > 0):
        raise InvalidInputError(f"max_range must be > 0, got {max_range!r}")
    r = ranges.double().cpu()
    scans = LaserScans(origin.double().cpu().expand(len(r), 2), angles.double().cpu(), r,
                       (r < max_range) & (r > 0), torch.zeros(len(r), dtype=torch.long), float(max_range))
    return training_points(scans, free_spacing, generator=generator, **labelling)


def newton_steps(features: SparseRBFFeatures, weight: torch.Tensor, precision: torch.Tensor,
                 points: torch.Tensor, labels: torch.Tensor, sample_weight: torch.Tensor,
                 steps: int = 3) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Fit new labelled points starting from ``weight``, under the prior ``N(weight, diag(1/precision))``.

    Minimises ``sum_n c_n BCE(y_n, w . phi(x_n)) + 1/2 sum_k precision_k (w_k - weight_k)^2`` by
    ``steps`` majorise-minimise steps: the logistic curvature is bounded by 1/4 and the Hessian by
    its row sums (features are non-negative), so each step is a diagonal Newton step that cannot
    increase the objective, however strongly neighbouring features overlap. Only the features the
    points touch change, and only they are computed: the cost is linear in the points, whatever
    the size of the map.

    Args:
        features: the sparse grid; ``weight, precision (M,)``.
        points ``(N, d)`` metres, labels ``(N,)`` in {0, 1}, sample_weight ``(N,)`` (``c_n``).

    Returns:
        ``(touched (T,), new weight (T,), curvature (T,), density (T,))`` for the touched feature
        indices: the curvature ``sum_n c_n p_n (1 - p_n) phi_nk^2`` at the new weights is what
        these points add to the precision (a diagonal Laplace update); the density
        ``sum_n phi_nk`` counts the points each feature saw.
    """
    values, index = features.sparse(points.to(weight))  # (N, K)
    touched, local = torch.unique(index.reshape(-1), return_inverse=True)
    local = local.view(index.shape)
    flat = local.reshape(-1)
    c, y = sample_weight.to(weight), labels.to(weight)
    w0, lam = weight[touched], precision[touched]
    empty = w0.new_zeros(len(touched))
    bound = values * (0.25 * c * values.sum(-1)).unsqueeze(-1)  # (N, K) majoriser rows
    h = lam + empty.index_add(0, flat, bound.reshape(-1))
    w = w0
    for _ in range(steps):
        p = torch.sigmoid((w[local] * values).sum(-1))
        g = empty.index_add(0, flat, (values * (c * (p - y)).unsqueeze(-1)).reshape(-1))
        w = w - (g + lam * (w - w0)) / h
    p = torch.sigmoid((w[local] * values).sum(-1))
    curvature = empty.index_add(0, flat, (values.square() * (c * p * (1 - p)).unsqueeze(-1)).reshape(-1))
    return touched, w, curvature, empty.index_add(0, flat, values.reshape(-1))


def balanced_weights(labels: torch.Tensor) -> torch.Tensor:
    """Per-point weights ``(N,)`` that give occupied and free points equal total weight, mean 1.

    With one class only, every weight is 1.
    """
    frac = labels.double().mean()
    if frac <= 0 or frac >= 1:
        return torch.ones_like(labels)
    return torch.where(labels > 0, 0.5 / frac, 0.5 / (1 - frac)).to(labels)
