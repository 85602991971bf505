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
    """Adam on the entries of a weight vector ``(M,)`` that each step names, the weights and their
    Adam state packed side by side.

    A ``(M, 4)`` table holds each weight, its two moment estimates and its step count in one row, so
    a step reads and writes each named weight's row once (on CPU a float32 row is copied as one
    16-byte element), not four tables in turn: a campus-scale map's tables are far larger than the
    caches, and each pass over scattered entries costs about as much as the arithmetic of the step.

    ``step(index, grad, lr)`` updates the named weights from ``grad (U,)``, the gradient of each
    (indices may repeat, with equal gradients: every copy computes and writes the same new row).
    Moments and step counts are kept per weight, so bias correction is exact for the steps each
    weight took (a weight no step names keeps its value and moments, where dense Adam would keep
    moving it by its momentum). ``weight_decay`` adds ``weight_decay * w`` to the gradient of the
    named weights (a lazy L2 penalty, as :class:`torch.optim.Adam`'s).

    The table has one more row, :attr:`scratch` (index ``M``): a step may name it for entries that
    should change no weight (it starts at 0 and stays there while its gradient is 0).

    Args:
        weight: the initial weights ``(M,)`` (copied; :attr:`weight` is the trained vector).
    """

    def __init__(self, weight: torch.Tensor, betas: tuple[float, float] = (0.9, 0.999), eps: float = 1e-8,
                 weight_decay: float = 0.0):
        self.betas, self.eps, self.weight_decay = betas, eps, weight_decay
        self.scratch = len(weight)
        self.table = weight.new_zeros(len(weight) + 1, 4)  # weight, mean, square, steps; the scratch row last
        self.table[:-1, 0] = weight
        wide = self.table.device.type == "cpu" and self.table.element_size() == 4
        self._rows = self.table.view(torch.complex128).squeeze(1) if wide else self.table  # (M,) 16-byte rows
        self.taken = 0  # steps taken: no weight has counted more
        self._correction = self.table.new_zeros(2, 0)  # (2, L): 1 - b1^t and 1 - b2^t for t < L

    @property
    def weight(self) -> torch.Tensor:
        """The weights ``(M,)``: a view of the table's first column."""
        return self.table[:-1, 0]

    def rows(self, index: torch.Tensor) -> torch.Tensor:
        """The table's rows ``(U, 4)`` (weight, mean, square, steps) of the weights ``index (U,)``."""
        return self._rows.index_select(0, index).view(self.table.dtype).view(-1, 4)

    def step(self, index: torch.Tensor, grad: torch.Tensor, lr: float, rows: torch.Tensor | None = None) -> None:
        """Update the weights ``index (U,)`` from ``grad (U,)``; ``rows`` are their :meth:`rows`
        when the caller has read them already (they are updated in place)."""
        b1, b2 = self.betas
        self.taken += 1
        rows = self.rows(index) if rows is None else rows
        old, mean, square, t = rows.unbind(1)
        grad = grad + self.weight_decay * old  # the L2 penalty's gradient, on these weights only
        mean.mul_(b1).add_(grad, alpha=1 - b1)
        square.mul_(b2).addcmul_(grad, grad, value=1 - b2)
        t.add_(1)
        correction = self._corrections().index_select(1, t.to(torch.int32))  # (2, U)
        denom = (square / correction[1]).sqrt_().add_(self.eps)
        old.sub_(lr * (mean / correction[0]) / denom)
        self._rows.index_copy_(0, index, rows.view(self._rows.dtype).view(-1, *self._rows.shape[1:]))

    def _corrections(self) -> torch.Tensor:
        """Bias corrections ``(2, L)``, ``1 - b^t`` for ``t < L`` (``L > taken``), in float64 as
        ``-expm1(t log b)`` and then in the table's dtype; a lookup is cheaper than a power per entry."""
        if self._correction.shape[1] <= self.taken:
            t = torch.arange(2 * self.taken + 16, dtype=torch.float64)
            logs = torch.tensor(self.betas, dtype=torch.float64).log()
            self._correction = (-torch.expm1(t * logs[:, None])).to(self.table)
        return self._correction


class TouchedGradient:
    """Gradients of ``mean_n c_n BCE(y_n, w . phi(x_n))`` on the touched weights of minibatches,
    for features of ``M`` weights held by a :class:`LazyAdam`.

    Sparse features: the minibatch's ``B K`` sparse entries are summed into a reused ``(M + 1,)``
    buffer, which is cleared on them after use. When ``M`` is below ``B K`` the touched weights are
    the buffer's nonzero entries (distinct; a weight whose gradient sums to exactly 0 counts as
    untouched); on larger maps, where finding them would scan all ``M``, they are the entries'
    indices themselves, repeats included (each repeat carries the summed gradient, which
    :class:`LazyAdam` allows), and their optimiser rows, read for the weights, are returned for its
    step. Entries of value 0 (no feature, or at a kernel's rim) touch nothing: they name the
    optimiser's scratch row (:attr:`LazyAdam.scratch`; no filtering pass over the entries).
    Other features touch every weight (autograd on a copy).
    """

    def __init__(self, features: FeatureMap, weights: LazyAdam):
        self.features, self.weights = features, weights
        self.sparse = isinstance(features, SparseRBFFeatures)
        if self.sparse:
            self.buffer = weights.table.new_zeros(len(weights.table))  # the scratch row's entry too

    def __call__(self, x: torch.Tensor, y: torch.Tensor, c: torch.Tensor
                 ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
        """Points ``x (B, d)``, labels ``y (B,)``, sample weights ``c (B,)`` -> ``(index (U,), grad
        (U,), rows)``: ``rows`` the :meth:`LazyAdam.rows` of ``index`` when they were read, else None;
        ``index`` may name the scratch row (with gradient 0)."""
        if not self.sparse:
            w = self.weights.weight.clone().requires_grad_(True)
            with torch.enable_grad():
                loss = torch.nn.functional.binary_cross_entropy_with_logits(
                    self.features.weighted_sum(x, w), y, weight=c)
                (grad,) = torch.autograd.grad(loss, w)
            return torch.arange(len(w), device=w.device), grad, None
        values, index = self.features.sparse(x)  # (B, K); entries without a feature are 0 at index 0
        index = index.reshape(-1).masked_fill_(values.reshape(-1) == 0, self.weights.scratch)
        small = len(self.buffer) < len(index)
        rows = None if small else self.weights.rows(index)
        weight = self.weights.table[:, 0].index_select(0, index) if small else rows[:, 0]
        residual = c * (torch.sigmoid(ordered_sum(weight.view(values.shape) * values)) - y) / len(x)
        contribution = (values * residual[:, None]).reshape(-1)
        self.buffer.index_add_(0, index, contribution)
        touched = self.buffer.nonzero().squeeze(1) if small else index  # the scratch row's sum is 0
        grad = self.buffer.index_select(0, touched)
        self.buffer.index_fill_(0, touched, 0)
        return touched, grad, rows


__all__ = ["one_cycle", "space_order", "LazyAdam", "TouchedGradient"]
