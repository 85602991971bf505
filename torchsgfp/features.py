"""Kernel feature maps: finite features ``phi(x)`` with ``phi(x) . phi(x') ~ k(x, x')``.

Three families, all ``nn.Module``s whose state lives in buffers (so ``state_dict``, ``.to()``
and dtype changes just work):

- :class:`FourierFeatures`: random Fourier features of an RBF kernel (Rahimi & Recht).
- :class:`NystroemFeatures`: the Nystroem approximation on a set of centres.
- :class:`SparseRBFFeatures`: compactly supported RBF "hinges" on a regular grid; each point
  touches only the few nearest centres, so a weighted sum costs O(neighbours), not O(M).

Every feature map offers ``weighted_sum(x, weight)``: ``w . phi(x)`` for weights ``(M,)`` or
``(..., M, D)`` done the cheapest way for that family. For scalar inputs (time ``t`` of a path)
Fourier and Nystroem features also give analytic derivatives: ``forward(t, order=k)`` is
``d^k phi / dt^k``.
"""
from __future__ import annotations

import math
from collections.abc import Iterator

import torch
from torch import nn

from .errors import InvalidInputError
from .invariant import aligned, ordered_sum


_EPS_TERMS = 4.0  # bounds add this many machine epsilons per summed term (the map's own float rounding)


def _positive(value: float, name: str) -> float:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise InvalidInputError(f"{name} must be a finite number > 0, got {value!r}")
    return float(value)


class FeatureMap(nn.Module):
    """Base class: ``forward(x (..., d), order=0) -> phi (..., M)``."""

    dim: int
    num_features: int

    def weighted_sum(self, x: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
        """``w^T phi(x)``: ``x (..., d)``, ``weight (M,)`` -> ``(...)``."""
        return self(x) @ weight

    def combine(self, x: torch.Tensor, weight: torch.Tensor, order: int = 0) -> torch.Tensor:
        """``d^order phi(x) / dx^order @ W``, the way a path reads its weights: ``x (N, d)`` (shared)
        or ``(R, N, d)``, ``weight (R, M, D)`` -> ``(R, N, D)``. Families with a cheaper product
        than forming ``phi`` override it."""
        return self(x, order) @ weight

    @property
    def has_bound(self) -> bool:
        """Whether :meth:`weighted_sum_bound` is implemented (a map built on these features can be certified)."""
        return type(self).weighted_sum_bound is not FeatureMap.weighted_sum_bound

    def weighted_sum_bound(self, x: torch.Tensor, radius: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
        """An upper bound of ``w^T phi`` over the closed balls ``|x' - x| <= radius``.

        ``x (..., d)``, ``radius (...)`` (same units as ``x``, >= 0), ``weight (M,)`` -> ``(...)``.
        """
        raise NotImplementedError(f"{type(self).__name__} offers no bound of its weighted sum over a ball")


class FourierFeatures(FeatureMap):
    """Random Fourier features of the RBF kernel ``exp(-|x - x'|^2 / (2 l^2))``.

    ``phi(x) = sqrt(2 / M) cos(x Omega + b)``, ``Omega ~ N(0, l^-2)``, ``b ~ U[0, 2 pi)``.

    Args:
        dim: input dimension ``d``.
        num_features: ``M``.
        lengthscale: ``l``, in the input's units (metres for maps, path time for paths).
        generator: source of the random frequencies (a seed gives the same features).
    """

    def __init__(self, dim: int, num_features: int, lengthscale: float,
                 generator: torch.Generator | None = None, dtype: torch.dtype | None = None):
        super().__init__()
        if num_features < 1:
            raise InvalidInputError(f"num_features must be >= 1, got {num_features}")
        self.dim, self.num_features = dim, num_features
        self.lengthscale = _positive(lengthscale, "lengthscale")
        dtype = dtype or torch.get_default_dtype()
        device = generator.device if generator is not None else None  # draw where the generator lives
        omega = torch.randn(dim, num_features, generator=generator, dtype=torch.float64, device=device) / self.lengthscale
        phase = torch.rand(num_features, generator=generator, dtype=torch.float64, device=device) * 2 * math.pi
        self.register_buffer("omega", omega.to(dtype))
        self.register_buffer("phase", phase.to(dtype))

    def forward(self, x: torch.Tensor, order: int = 0) -> torch.Tensor:
        scale = math.sqrt(2.0 / self.num_features)
        arg = x @ self.omega + self.phase
        if order == 0:
            return scale * arg.cos()
        if self.dim != 1:
            raise InvalidInputError("derivatives are defined for scalar inputs (dim == 1) only")
        w = self.omega[0] ** order
        # d^k/dt^k cos(w t + b) = w^k cos(w t + b + k pi / 2)
        return scale * w * (arg + order * math.pi / 2).cos()

    def weighted_sum_bound(self, x: torch.Tensor, radius: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
        """Second-order bound ``f(x) + |grad f(x)| r + H r^2 / 2`` of ``f = w^T phi`` over each ball.

        ``H = sqrt(2 / M) sum_j |w_j| |omega_j|^2`` bounds the Hessian's norm everywhere, so the
        bound is sound and tight for small ``r``. Shapes as in :meth:`FeatureMap.weighted_sum_bound`.
        """
        scale = math.sqrt(2.0 / self.num_features)
        omega, a = self.omega.to(x), scale * weight.to(x)
        arg = x @ omega + self.phase.to(x)  # (..., M)
        value = arg.cos() @ a
        grad = -(arg.sin() * a) @ omega.T  # (..., d)
        curvature = (a.abs() * omega.square().sum(0)).sum()
        # float rounding of the map's own sum: M terms of size |a_j|, cosines of arguments up to |arg|
        rounding = _EPS_TERMS * torch.finfo(x.dtype).eps * a.abs().sum() * (self.num_features + arg.abs().amax(-1))
        return value + grad.norm(dim=-1) * radius + 0.5 * curvature * radius.square() + rounding


class NystroemFeatures(FeatureMap):
    """Nystroem features of the RBF kernel on centres ``C (M, d)``: ``phi(x) = k(x, C) V L^{-1/2}``.

    ``K_CC = V L V^T`` keeps only the eigenvalues above ``rtol`` times the largest, so near-duplicate
    centres cannot amplify rounding noise; ``num_features`` is the number kept (at most ``M``).
    Far from every centre ``phi -> 0``, so a linear model on these features returns its prior there.
    """

    def __init__(self, centres: torch.Tensor, lengthscale: float, rtol: float = 1e-4):
        super().__init__()
        if centres.ndim != 2 or centres.shape[0] < 1:
            raise InvalidInputError(f"centres must have shape (M, d), got {tuple(centres.shape)}")
        self.dim = centres.shape[1]
        self.lengthscale = _positive(lengthscale, "lengthscale")
        evals, evecs = torch.linalg.eigh(self._kernel(centres.double(), centres.double()))
        keep = evals > rtol * evals.max()
        whiten = evecs[:, keep] * evals[keep].rsqrt()
        self.num_features = int(keep.sum())
        self.register_buffer("centres", centres.clone())
        self.register_buffer("whiten", whiten.to(centres.dtype))

    def _kernel(self, x: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
        # direct differences, not the matrix-product shortcut cdist takes past 25 rows: exact, and a
        # point's features then do not depend on how many other points share the call
        dist = torch.cdist(x, c, compute_mode="donot_use_mm_for_euclid_dist")
        return aligned(torch.exp, -0.5 * dist.square() / self.lengthscale**2)

    def _kernel_derivative(self, x: torch.Tensor, order: int) -> torch.Tensor:
        """``d^order k(x, C) / dx^order``: ``x (..., d)`` -> ``(..., C)``."""
        shape = x.shape[:-1]
        flat = x.reshape(-1, self.dim)
        k = self._kernel(flat, self.centres.to(flat))
        if order > 0:
            if self.dim != 1:
                raise InvalidInputError("derivatives are defined for scalar inputs (dim == 1) only")
            u = (flat - self.centres.T.to(flat)) / self.lengthscale  # (n, C)
            l = self.lengthscale
            if order == 1:
                k = -u / l * k
            elif order == 2:
                k = (u.square() - 1) / l**2 * k
            else:
                raise InvalidInputError(f"order must be 0, 1 or 2, got {order}")
        return k.reshape(*shape, -1)

    def forward(self, x: torch.Tensor, order: int = 0) -> torch.Tensor:
        return self._kernel_derivative(x, order) @ self.whiten.to(x)

    def combine(self, x: torch.Tensor, weight: torch.Tensor, order: int = 0) -> torch.Tensor:
        """``k(x, C) (V L^-1/2 W)``: the weights are whitened once, ``(C, D)`` per path, instead of
        every point's ``M`` features formed (``O(N C D)`` rather than ``O(N C M)``)."""
        return self._kernel_derivative(x, order) @ (self.whiten.to(weight) @ weight)

    def weighted_sum_bound(self, x: torch.Tensor, radius: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
        """Exact-kernel bound of ``w^T phi = sum_c alpha_c k(x, c)``, ``alpha = V L^{-1/2} w``.

        The kernel falls with distance, so over a ball each positive ``alpha_c`` is taken at the
        ball's nearest point to centre ``c`` and each negative one at its farthest. Shapes as in
        :meth:`FeatureMap.weighted_sum_bound`.
        """
        shape = x.shape[:-1]
        flat, r = x.reshape(-1, self.dim), radius.reshape(-1, 1).to(x)
        alpha = self.whiten.to(flat) @ weight.to(flat)  # (C,)
        dist = torch.cdist(flat, self.centres.to(flat), compute_mode="donot_use_mm_for_euclid_dist")  # (n, C), as _kernel
        near = torch.exp(-0.5 * ((dist - r).clamp(min=0) / self.lengthscale).square())
        far = torch.exp(-0.5 * ((dist + r) / self.lengthscale).square())
        # float rounding of the map's own products k(x, C) V L^-1/2 w: terms bounded by |V L^-1/2| |w|
        magnitude = (self.whiten.to(flat).abs() @ weight.to(flat).abs()).sum()
        rounding = _EPS_TERMS * torch.finfo(flat.dtype).eps * magnitude * (self.whiten.shape[0] + self.num_features)
        return (torch.where(alpha > 0, alpha * near, alpha * far).sum(-1) + rounding).reshape(shape)


def _wendland(r: torch.Tensor) -> torch.Tensor:
    """Wendland C2 kernel ``(1 - r)^4 (4 r + 1)`` for ``r < 1``, zero beyond: smooth, compact."""
    s = (1 - r).clamp(min=0)
    return s.square().square() * (4 * r + 1)


def _axis_sum_range(unit: float, reach: int, samples: int = 4096) -> tuple[float, float]:
    """Least and largest value of ``sigma(u) = sum_k psi(|u - k| * unit)`` over ``u``, the sum along
    one axis of a full row of unit-spaced Wendland kernels of radius ``1 / unit`` (period 1).

    Sampled at ``samples`` points of a period and widened by ``|sigma'| / (2 samples)``, so both are
    guaranteed; ``|psi'| <= 2.11`` and at most ``2 reach`` kernels overlap.
    """
    u = torch.arange(samples, dtype=torch.float64) / samples
    k = torch.arange(-reach - 1, reach + 2, dtype=torch.float64)
    sigma = _wendland((u[:, None] - k).abs() * unit).sum(-1)
    slack = 2 * reach * 2.11 * unit / (2 * samples)
    return float(sigma.min()) - slack, float(sigma.max()) + slack


def _outer_sum(keys: torch.Tensor) -> torch.Tensor:
    """Per-axis integer keys ``(..., d, T)`` -> their sums over all ``T^d`` combinations ``(..., T^d)``."""
    total = keys[..., 0, :]
    for i in range(1, keys.shape[-2]):
        total = (total.unsqueeze(-1) + keys[..., i, None, :]).flatten(-2)
    return total


class SparseRBFFeatures(FeatureMap):
    """Compactly supported RBF features on a regular grid of centres ("hinges").

    Centres sit every ``spacing`` metres over ``[lower, upper]``; each carries a separable
    Wendland C2 kernel ``prod_i psi(|x_i - c_i| / support)`` (twice differentiable, exactly zero
    beyond ``support`` along any axis). A point touches only ``(2 ceil(support / spacing))^d``
    centres, whatever ``M`` is; outside the grid every feature is zero.

    With ``block`` set, storage costs what was observed: centres come in blocks of ``block^d``,
    and only *active* blocks (:meth:`activate`, :meth:`extend`: those near data) have features; a
    dense grid of int32 slots, one per block, points into the compact feature table. Centres of
    inactive blocks have no feature (a weighted sum reads 0 there: the prior). Without ``block``
    every centre of the grid is a feature, indexed in row-major order (``strides``).

    Args:
        lower, upper: corners of the grid, ``(d,)`` metres.
        spacing: distance between neighbouring centres, metres.
        support: kernel radius, metres (default ``2 * spacing``).
        block: centres per block side, or ``None`` for a dense grid.
    """

    def __init__(self, lower: torch.Tensor, upper: torch.Tensor, spacing: float,
                 support: float | None = None, block: int | None = None):
        super().__init__()
        self.spacing = _positive(spacing, "spacing")
        self.support = _positive(support if support is not None else 2.0 * spacing, "support")
        lower, upper = torch.as_tensor(lower), torch.as_tensor(upper)
        self.dim = int(lower.numel())
        shape = torch.floor((upper - lower) / self.spacing).long() + 1
        reach = math.ceil(self.support / self.spacing)
        self.register_buffer("taps", torch.arange(-reach + 1, reach + 1))  # (T,) offsets per axis
        self.block = None if block is None else int(block)
        if self.block is not None and self.block < 1:
            raise InvalidInputError(f"block must be >= 1 centres, got {block!r}")
        if self.block is not None:  # whole blocks: the grid is a multiple of the block
            shape = -(-shape // self.block) * self.block
        self.register_buffer("origin", lower.clone())
        self._set_shape(shape)
        if self.block is not None:
            blocks = shape // self.block
            self.register_buffer("block_slot", torch.full((int(blocks.prod()),), -1, dtype=torch.int32))
        self.axis_sum_range = _axis_sum_range(self.spacing / self.support, reach)
        self._count()

    def _set_shape(self, shape: torch.Tensor) -> None:
        strides = torch.ones(self.dim, dtype=torch.long)
        for i in range(self.dim - 2, -1, -1):
            strides[i] = strides[i + 1] * shape[i + 1]
        self.register_buffer("shape", shape)
        self.register_buffer("strides", strides)

    def _count(self) -> None:
        """Set ``num_features`` from the grid (dense) or the active blocks (blocked)."""
        if self.block is None:
            self.num_features = int(self.shape.prod())
        else:
            self.num_features = int(self.block_slot.max().clamp(min=-1) + 1) * self.block**self.dim

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs):
        slots = state_dict.get(prefix + "block_slot")
        if self.block is not None and slots is not None:  # the saved grid's size, not this one's
            self.block_slot = torch.empty_like(slots)
            self.shape = torch.empty_like(state_dict[prefix + "shape"])
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)
        if self.block is not None:
            self._set_shape(self.shape)
            self._count()

    @property
    def neighbours(self) -> int:
        """``K = T^d``: centres one point can touch."""
        return len(self.taps) ** self.dim

    def activate(self, points: torch.Tensor, chunk: int = 1 << 20) -> int:
        """Give features to the blocks holding a centre within ``support`` of some of ``points (N, d)``
        (metres; those outside the grid are ignored: see :meth:`extend`). Existing features keep
        their indices; new ones are appended. Returns the number of features added."""
        if self.block is None:
            raise InvalidInputError("a dense SparseRBFFeatures grid (block=None) has every feature already")
        blocks = (self.shape // self.block).to(points.device)
        reach = len(self.taps) // 2
        span = torch.arange((2 * reach - 1) // self.block + 2, device=points.device)  # blocks per axis
        touched = torch.zeros(len(self.block_slot), dtype=torch.bool, device=self.block_slot.device)
        for part in points.split(chunk):  # a mark per block, not a sort: linear in the points
            cell = torch.floor((part - self.origin.to(part)) / self.spacing).long()
            lo = (cell - reach + 1).clamp(min=0) // self.block
            hi = (cell + reach).minimum(self.shape.to(cell) - 1) // self.block
            key = (lo.unsqueeze(-1) + span).minimum(hi.unsqueeze(-1))  # (n, d, span)
            ok = (hi >= lo).all(-1)  # the point's window meets the grid
            flat = key[:, 0]
            for i in range(1, self.dim):
                flat = (flat.unsqueeze(-1) * blocks[i] + key[:, i, None, :]).flatten(-2)
            touched[flat[ok].to(touched.device)] = True
        new = torch.nonzero(touched & (self.block_slot < 0)).squeeze(1)
        first = int(self.block_slot.max().clamp(min=-1)) + 1
        self.block_slot[new.to(self.block_slot.device)] = torch.arange(
            first, first + len(new), dtype=torch.int32, device=self.block_slot.device)
        self._count()
        return len(new) * self.block**self.dim

    def extend(self, points: torch.Tensor) -> int:
        """Grow the grid (by whole blocks, so features keep their centres and indices) to hold
        ``points (N, d)`` metres and their windows, then :meth:`activate` them. Returns the number
        of features added (they start at zero weight)."""
        if self.block is None:
            raise InvalidInputError("only a blocked SparseRBFFeatures grid (block set) can grow")
        size = self.block * self.spacing
        lo, hi = points.amin(0).to(self.origin) - self.support, points.amax(0).to(self.origin) + self.support
        top = self.origin + self.shape.to(self.origin) * self.spacing
        below = torch.ceil((self.origin - lo).clamp(min=0) / size).long()
        above = torch.ceil((hi - top).clamp(min=0) / size).long()
        if bool((below > 0).any() or (above > 0).any()):
            old_blocks = self.shape // self.block
            blocks = old_blocks + below + above
            grown = torch.full(tuple(blocks.tolist()), -1, dtype=torch.int32, device=self.block_slot.device)
            window = tuple(slice(int(b), int(b + n)) for b, n in zip(below, old_blocks))
            grown[window] = self.block_slot.view(tuple(old_blocks.tolist()))
            self.block_slot = grown.flatten()
            self.origin = self.origin - below.to(self.origin) * size
            self._set_shape(blocks * self.block)
        return self.activate(points)

    def _axis_taps(self, rel: torch.Tensor, taps: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Grid coordinates ``rel (..., d)`` and key offsets ``taps (T,)`` -> per-axis centre keys
        ``(..., d, T)``, their distances from ``rel`` in grid units and whether each is on the grid."""
        i32 = torch.int32  # keys fit (a grid of 2^31 centres would not fit in memory): faster than int64
        cell = torch.floor(rel.detach()).to(i32).unsqueeze(-1) + taps.to(i32)  # (..., d, T)
        inside = (cell >= 0) & (cell < self.shape.to(i32).unsqueeze(-1))
        return cell, (rel.unsqueeze(-1) - cell.to(rel)).abs(), inside

    def _outer(self, axis_values: torch.Tensor, cell: torch.Tensor
               ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Per-axis values and keys ``(..., d, T)`` -> products, feature indices and whether each
        centre has a feature, over all ``T^d`` taps (indices of centres without one are 0)."""
        i32 = torch.int32
        cell = torch.minimum(cell.clamp(min=0), self.shape.to(i32).unsqueeze(-1) - 1)  # keys on the grid, per axis
        values = axis_values[..., 0, :]
        for i in range(1, self.dim):
            values = (values.unsqueeze(-1) * axis_values[..., i, None, :]).flatten(-2)
        if self.block is None:
            index = _outer_sum(cell.long() * self.strides.unsqueeze(-1))
            return values, index, torch.ones_like(index, dtype=torch.bool)
        b, n = self.block, self.block**self.dim
        block_strides = (self.strides // b ** torch.arange(self.dim - 1, -1, -1, device=cell.device)).to(i32)
        local_strides = (b ** torch.arange(self.dim - 1, -1, -1, device=cell.device)).to(i32)
        shift = b.bit_length() - 1 if b & (b - 1) == 0 else None  # a power of two (the default 8): shifts, masks
        if shift is not None:
            block, offset = cell >> shift, cell & (b - 1)
        else:
            block = cell // b
            offset = cell - block * b
        # block key * n + offset within the block, summed over the axes at once (int32: the grid's
        # centres number fewer than 2^31, or it would not fit in memory)
        packed = _outer_sum(block * (block_strides * n).unsqueeze(-1) + offset * local_strides.unsqueeze(-1))
        if shift is not None:
            key, local = packed >> (shift * self.dim), packed & (n - 1)
        else:
            key = packed // n
            local = packed - key * n
        slot = self.block_slot.index_select(0, key.reshape(-1)).view(key.shape)
        index = torch.add(local, slot, alpha=n).clamp_(min=0).long()  # no feature: slot -1, -n + local < 0 -> 0
        return values, index, slot >= 0

    def sparse(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``x (..., d)`` -> ``(values (..., K), indices (..., K))``; entries off the grid or
        without a feature are 0 at index 0."""
        rel = (x - self.origin.to(x)) / self.spacing
        cell, dist, inside = self._axis_taps(rel, self.taps)
        values, index, valid = self._outer(_wendland(dist * (self.spacing / self.support)) * inside, cell)
        return torch.where(valid, values, 0.0), index

    def weighted_sum_bound(self, x: torch.Tensor, radius: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
        """Upper bound of ``w^T phi`` over the boxes ``|x'_i - x_i| <= radius``, which hold the balls.

        Each feature is a product of per-axis kernels falling with the axis distance, so over the
        box it lies between ``low_j`` (every axis at its farthest distance) and ``high_j`` (nearest).
        For any level ``a``, ``w^T phi = a S + sum_j (w_j - a) phi_j`` with ``S = sum_j phi_j``, the
        sum of the window's features, which stays within ``[S_min, S_max]`` (per axis the sum of a
        full row of centres is a periodic function with known extremes). So ``a S_min`` (``S_max``
        for ``a > 0``) ``+ sum_j (w_j - a)^+ high_j - (a - w_j)^+ low_j`` bounds it; this is convex
        and piecewise linear in ``a``, and is minimised over its breakpoints ``a in {0, w_j}``
        (sorted, with cumulative sums). With ``a = 0`` it is the plain split into positive and
        negative weights, which loses the features' near-constant sum; levels near the weights keep
        it. The window of centres grows with the largest radius. Shapes as in
        :meth:`FeatureMap.weighted_sum_bound`.
        """
        rel = (x - self.origin.to(x)) / self.spacing
        r = (radius.to(x) / self.spacing)[..., None, None]  # grid units
        reach = math.ceil((self.support + (float(radius.max()) if radius.numel() else 0.0)) / self.spacing)
        cell, dist, inside = self._axis_taps(rel, torch.arange(-reach + 1, reach + 1, device=x.device))
        unit = self.spacing / self.support
        axis_high = _wendland((dist - r).clamp(min=0) * unit) * inside  # (..., d, T)
        axis_low = _wendland((dist + r) * unit) * inside
        full = inside.all(-1)  # a full row of centres along this axis: the periodic extremes hold
        sum_low = torch.where(full, self.axis_sum_range[0], axis_low.sum(-1)).prod(-1)  # (...,)
        sum_high = torch.where(full, self.axis_sum_range[1], axis_high.sum(-1)).prod(-1)
        high, index, valid = self._outer(axis_high, cell)
        low = self._outer(axis_low, cell)[0]
        w, order = (weight.to(x)[index] * valid).sort(-1)  # centres without a feature weigh 0
        high, low = high.gather(-1, order), low.gather(-1, order)
        split = torch.where(w > 0, w * high, w * low).sum(-1)
        # level a = w_m: weights above it take high, below it low (exclusive cumulative sums)
        above_w = (w * high).flip(-1).cumsum(-1).flip(-1) - w * high
        above = high.flip(-1).cumsum(-1).flip(-1) - high
        below_w = (w * low).cumsum(-1) - w * low
        below = low.cumsum(-1) - low
        level = torch.where(w < 0, w * sum_low[..., None], w * sum_high[..., None])
        pivot = level + above_w - w * above + below_w - w * below
        # float rounding of the map's own sum of K terms, each at most max |w| (features are <= 1)
        rounding = _EPS_TERMS * torch.finfo(x.dtype).eps * self.neighbours * w.abs().amax(-1)
        return torch.minimum(split, pivot.amin(-1)) + rounding

    def grid_weights(self, weight: torch.Tensor) -> torch.Tensor:
        """``weight (M,)`` -> the weight of every centre of the grid, in image order: of shape
        ``shape`` reversed (axis ``d - 1`` first, axis 0 last); 0 at centres without a feature."""
        shape = tuple(self.shape.tolist())
        if self.block is None:
            return weight.reshape(shape).permute(*range(self.dim - 1, -1, -1)).contiguous()
        b, d = self.block, self.dim
        blocks = (self.shape // b).tolist()
        active = torch.nonzero(self.block_slot >= 0).squeeze(1)  # block keys, row-major over blocks
        corner, rest = [], active.long()
        for n in blocks[::-1]:  # block coordinates, axis d - 1 first
            corner.append(rest % n)
            rest = rest // n
        out = weight.new_zeros(shape[::-1])
        # the grid as tiles: (blocks along axis d - 1, ..., along axis 0, then a block's cells in the same order)
        tiles = out.view(*[x for n in blocks[::-1] for x in (n, b)]).permute(*range(0, 2 * d, 2), *range(1, 2 * d, 2))
        rows = weight.view(-1, *[b] * d).index_select(0, self.block_slot[active].long())  # a block's cells: axis 0 first
        tiles.index_put_(tuple(corner), rows.permute(0, *range(d, 0, -1)))
        return out

    def lattice_sum(self, weight: torch.Tensor, lower: torch.Tensor, step: float, counts: list[int]) -> torch.Tensor:
        """``w^T phi`` at the centres ``lower + (k + 1/2) step`` of a lattice of ``counts[i]`` cells
        along axis ``i``, in image order ``(counts[d-1], ..., counts[0])`` (as
        :meth:`~torchsgfp.maps.base.OccupancyMap.raster`): :meth:`weighted_sum` at those points, up
        to float rounding. The strips of :meth:`lattice_strips`, put together."""
        return torch.cat([part for _, part in self.lattice_strips(weight, lower, step, counts)])

    def lattice_strips(self, weight: torch.Tensor, lower: torch.Tensor, step: float, counts: list[int],
                       rows: int | None = None) -> Iterator[tuple[int, torch.Tensor]]:
        """:meth:`lattice_sum` in strips of ``rows`` lattice points along the last axis (image dim 0;
        default: strips of about half a million points): yields ``(first, part)``, ``part`` of shape
        ``(rows, counts[d-2], ..., counts[0])`` (fewer rows at the end) for the points
        ``first, first + 1, ...`` along axis ``d - 1``.

        The kernels are separable, so each strip is one banded product per axis over the grid of
        weights (:meth:`grid_weights`, the rows the strip reaches):
        ``O(T (lattice + grid))`` in all, against ``O(T^d)`` per point; a strip is small enough to
        stay in cache while its axes are summed (a consumer can finish it there too)."""
        d, reach = self.dim, len(self.taps) // 2
        rows = rows or max(1, (1 << 19) // math.prod(counts[:-1]))
        grid = self.grid_weights(weight)  # axis i at dim d - 1 - i
        top, n = d - 1, grid.shape[0]
        for first in range(0, counts[top], rows):
            count = min(rows, counts[top] - first)
            start = float(lower[top]) + first * step
            near = [math.floor((start + (a + 0.5) * step - float(self.origin[top])) / self.spacing) for a in (0, count - 1)]
            j0, j1 = min(n, max(0, near[0] - reach)), min(n, max(0, near[1] + reach + 1))  # the rows it reaches
            part = self._axis_product(grid.narrow(0, j0, j1 - j0), 0, float(self.origin[top]) + j0 * self.spacing,
                                      start, step, count)
            for i in range(d - 2, -1, -1):
                part = self._axis_product(part, d - 1 - i, float(self.origin[i]), float(lower[i]), step, counts[i])
            yield first, part

    def _axis_product(self, grid: torch.Tensor, dim: int, origin: float, lower: float, step: float, count: int
                      ) -> torch.Tensor:
        """``out[a] = sum_j psi(|x_a - c_j| / support) grid[j]`` along dim ``dim`` of ``grid``, which
        holds centres ``c_j = origin + j spacing``, at ``x_a = lower + (a + 1/2) step`` for ``a < count``.

        Where ``spacing / step`` is a whole number ``R``, lattice points ``a = p + R q`` of one phase
        ``p`` share their ``T`` coefficients, so each phase is ``T`` scaled, shifted slices of the
        grid added up (no gathers; slices beyond the grid are left out: centres there have no
        feature); otherwise each lattice point gathers its ``T`` rows."""
        n, unit, T = grid.shape[dim], self.spacing / self.support, len(self.taps)
        ratio = self.spacing / step
        phases = round(ratio) if abs(ratio - round(ratio)) < 1e-9 and round(ratio) <= count else 0
        first = torch.arange(phases or count, dtype=torch.float64)
        rel = ((lower + (first + 0.5) * step) - origin) / self.spacing
        cell = torch.floor(rel).long()[:, None] + self.taps.cpu()  # (P, T)
        coef = _wendland((rel[:, None] - cell.double()).abs() * unit)
        shape = list(grid.shape)
        shape[dim] = count
        out = grid.new_zeros(shape)
        if n == 0:
            return out
        if phases:
            cells, coefs = cell.tolist(), coef.tolist()  # Python numbers: no tensor read per slice
            for p in range(phases):
                rows = len(range(p, count, phases))
                acc = out[(slice(None),) * dim + (slice(p, None, phases),)]
                for c, a in zip(cells[p], coefs[p]):
                    lo, hi = max(0, -c), min(rows, n - c)  # lattice points q whose centre c + q is on the grid
                    if hi > lo:
                        acc.narrow(dim, lo, hi - lo).add_(grid.narrow(dim, c + lo, hi - lo), alpha=a)
            return out
        inside = (cell >= 0) & (cell < n)
        coef = (coef * inside).to(grid)
        view = [1] * grid.ndim
        view[dim] = -1
        for t in range(T):
            rows = grid.index_select(dim, cell[:, t].clamp(0, n - 1).to(grid.device))
            out += coef[:, t].view(view) * rows
        return out

    def forward(self, x: torch.Tensor, order: int = 0) -> torch.Tensor:
        """Dense ``phi (..., M)``: for inspection and small inputs only (use :meth:`weighted_sum`)."""
        values, index = self.sparse(x)
        out = x.new_zeros(*x.shape[:-1], self.num_features)
        return out.scatter_add_(-1, index, values)

    def weighted_sum(self, x: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
        values, index = self.sparse(x)
        return ordered_sum(weight.index_select(0, index.reshape(-1)).view(index.shape) * values)

    def weighted_sum_jet(self, x: torch.Tensor, weight: torch.Tensor
                         ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """:meth:`weighted_sum` ``f = w^T phi(x)`` and its derivatives in closed form: ``x (n, d)``
        metres, ``weight (M,)`` -> ``f (n,)``, ``grad (n, d)`` per metre, ``hess (n, d, d)`` per metre
        squared; no autograd. Each kernel is a product of per-axis Wendland factors, so the window's
        ``T^d`` weights are contracted one axis at a time with that axis's factor and its first two
        derivatives (``3^d`` sums for ``O(3 T^d)`` products, batched products of small matrices)."""
        n, d = x.shape
        rel = (x - self.origin.to(x)) / self.spacing
        cell, dist, inside = self._axis_taps(rel, self.taps)
        r = dist * (self.spacing / self.support)
        s = (1 - r).clamp(min=0)
        slope = torch.where(rel.unsqueeze(-1) >= cell.to(rel), 1.0, -1.0).to(rel) / self.support  # dr/dx per metre
        base = _wendland(r) * inside
        factors = torch.stack([base, -20 * r * s.pow(3) * slope * inside,
                               20 * s.square() * (4 * r - 1) * inside / self.support**2], -1)  # (n, d, T, 3)
        _, index, valid = self._outer(base, cell)
        T = len(self.taps)
        window = torch.where(valid, weight.index_select(0, index.reshape(-1)).view(index.shape), 0.0)
        window = window.view(n, *[T] * d, 1)  # (n, T_0, ..., T_{d-1}, orders so far)
        for axis in range(d - 1, -1, -1):  # contract the last tap axis with its factors: orders (3, ...) in front
            lead = window.shape[1:axis + 1]
            part = window.movedim(axis + 1, -1).reshape(n, -1, T) @ factors[:, axis]  # (n, ... R, 3)
            window = part.view(n, *lead, -1, 3).transpose(-1, -2).flatten(-2)
        # window (n, 3^d): entry sum_a order_a 3^(d-1-a), the derivative orders per axis
        at = [3 ** (d - 1 - a) for a in range(d)]
        grad = window[:, at]
        hess = window[:, [[at[i] + at[j] for j in range(d)] for i in range(d)]]
        return window[:, 0], grad, hess
