"""Minibatch training of a Hilbert map's weights that costs what a minibatch touches.

A minibatch of ``B`` points touches at most ``B K`` of a sparse map's ``M`` weights (``K`` centres
per point), and on a campus-scale map ``M`` is millions while ``B K`` is about a million: a dense
optimiser step over all ``M`` weights would cost more than the minibatch itself. Here

- :class:`TouchedGradient` returns the gradient of the weighted logistic loss on the touched
  weights only (computed from the features' sparse rows, no dense gradient);
- :class:`LazyAdam` updates only those weights, with its moments and bias correction per weight:
  each weight's moments follow Adam over the minibatches that touched it (a weight a minibatch does
  not touch keeps its value and moments, where dense Adam would keep moving it by its momentum);
- :func:`space_order` sorts the training points by block, so that a minibatch's reads and writes of
  weights stay local in memory;
- :func:`one_cycle` is the learning-rate schedule (warm-up over the first tenth, then cosine decay).

The L2 penalty is lazy too (:class:`LazyAdam`'s ``weight_decay``): it adds ``regularisation * w``
to the gradient of the touched weights only.
"""
from __future__ import annotations

import math

import torch

from ..features import FeatureMap, SparseRBFFeatures
from ..invariant import ordered_sum


def one_cycle(step: int, total: int, peak: float, warm: float = 0.1, start: float = 25.0,
              end: float = 1e4) -> float:
    """Learning rate of step ``step`` of ``total``: cosine from ``peak / start`` up to ``peak`` over
    the first ``warm`` of the steps, then cosine down to ``peak / start / end``."""
    up = max(1, round(warm * total))
    low, floor = peak / start, peak / start / end
    if step < up:
        return low + (peak - low) * 0.5 * (1 - math.cos(math.pi * step / up))
    frac = (step - up) / max(1, total - 1 - up)
    return floor + (peak - floor) * 0.5 * (1 + math.cos(math.pi * min(frac, 1.0)))


def space_order(features: FeatureMap, points: torch.Tensor) -> torch.Tensor | None:
    """A permutation ``(N,)`` that sorts ``points (N, d)`` by the block of sparse features holding
    them (row-major over blocks), or None for other features. A minibatch drawn from sorted points
    and taken in index order reads and writes its weights block by block, not at random."""
    if not isinstance(features, SparseRBFFeatures):
        return None
    cell = torch.floor((points - features.origin.to(points)) / (features.spacing * (features.block or 1))).long()
    key = cell[:, 0]
    for i in range(1, features.dim):
        key = key * (int(features.shape[i]) + 1) + cell[:, i]
    return torch.argsort(key)


class LazyAdam:
    """Adam on the entries of a weight vector ``(M,)`` that each step names.

    ``step(weight, index, grad, lr)`` updates ``weight[index]`` in place from ``grad (U,)``, the
    gradient of each named entry (indices may repeat, with equal gradients: every copy computes and
    writes the same new value). Moment estimates and step counts are kept per weight, so bias
    correction is exact for the steps each weight took. ``weight_decay`` adds ``weight_decay * w``
    to the gradient of the named weights (a lazy L2 penalty, as :class:`torch.optim.Adam`'s).
    """

    def __init__(self, weight: torch.Tensor, betas: tuple[float, float] = (0.9, 0.999), eps: float = 1e-8,
                 weight_decay: float = 0.0):
        self.betas, self.eps, self.weight_decay = betas, eps, weight_decay
        self.mean, self.square, self.steps = (torch.zeros_like(weight) for _ in range(3))

    def step(self, weight: torch.Tensor, index: torch.Tensor, grad: torch.Tensor, lr: float) -> None:
        b1, b2 = self.betas
        old = weight.index_select(0, index)
        grad = grad + self.weight_decay * old  # the L2 penalty's gradient, on these weights only
        mean = self.mean.index_select(0, index).mul_(b1).add_(grad, alpha=1 - b1)
        square = self.square.index_select(0, index).mul_(b2).addcmul_(grad, grad, value=1 - b2)
        t = self.steps.index_select(0, index).add_(1)
        for table, new in ((self.mean, mean), (self.square, square), (self.steps, t)):
            table.index_copy_(0, index, new)
        # bias corrections 1 - b^t, as -expm1(t log b): a vector power of a scalar is slow on CPUs
        denom = (square / -torch.expm1(t * math.log(b2))).sqrt_().add_(self.eps)
        weight.index_copy_(0, index, old - lr * (mean / -torch.expm1(t * math.log(b1))) / denom)


class TouchedGradient:
    """Gradients of ``mean_n c_n BCE(y_n, w . phi(x_n))`` on the touched weights of minibatches,
    for features of ``M`` weights.

    Sparse features: the minibatch's ``B K`` sparse entries are summed into a reused ``(M,)``
    buffer, which is cleared on them after use. When ``M`` is below ``B K`` the touched weights are
    the buffer's nonzero entries (distinct; a weight whose gradient sums to exactly 0 counts as
    untouched); on larger maps, where finding them would scan all ``M``, they are the entries'
    indices themselves, repeats included (each repeat carries the summed gradient, which
    :class:`LazyAdam` allows). Entries of value 0 (no feature, or at a kernel's rim) touch nothing.
    Other features touch every weight (autograd on a copy).
    """

    def __init__(self, features: FeatureMap, weight: torch.Tensor):
        self.features = features
        self.sparse = isinstance(features, SparseRBFFeatures)
        if self.sparse:
            self.buffer = torch.zeros_like(weight)

    def __call__(self, weight: torch.Tensor, x: torch.Tensor, y: torch.Tensor, c: torch.Tensor
                 ) -> tuple[torch.Tensor, torch.Tensor]:
        """``weight (M,)``, points ``x (B, d)``, labels ``y (B,)``, sample weights ``c (B,)`` ->
        ``(index (U,), grad (U,))``."""
        if not self.sparse:
            w = weight.detach().clone().requires_grad_(True)
            with torch.enable_grad():
                loss = torch.nn.functional.binary_cross_entropy_with_logits(
                    self.features.weighted_sum(x, w), y, weight=c)
                (grad,) = torch.autograd.grad(loss, w)
            return torch.arange(len(weight), device=weight.device), grad
        values, index = self.features.sparse(x)  # (B, K); entries without a feature are 0 at index 0
        residual = c * (torch.sigmoid(ordered_sum(weight.index_select(0, index.reshape(-1)).view(index.shape) * values))
                        - y) / len(x)
        index, contribution = index.reshape(-1), (values * residual[:, None]).reshape(-1)
        self.buffer.index_add_(0, index, contribution)
        if len(weight) < len(index):
            touched = self.buffer.nonzero().squeeze(1)
        else:
            live = values.reshape(-1) != 0
            touched = index if bool(live.all()) else index[live]
        grad = self.buffer.index_select(0, touched)
        self.buffer.index_fill_(0, touched, 0)
        return touched, grad


__all__ = ["one_cycle", "space_order", "LazyAdam", "TouchedGradient"]
