"""Kernels on path time ``t in [0, 1]`` for the non-parametric baselines (GP and RKHS paths).

Both baselines write a path as ``xi(t) = m(t) + r(t)``: a mean ``m`` that meets the start and goal,
plus a residual ``r`` in the RKHS of a kernel that *vanishes at the boundary*. That kernel is the
squared-exponential kernel conditioned on noise-free zeros at ``t = 0`` and ``t = 1``:

    k_b(t, t') = k(t, t') - k(t, B) K_BB^{-1} k(B, t'),   B = {0, 1}.

A GP with kernel ``k_b`` is exactly the GP with kernel ``k`` conditioned on ``r(0) = r(1) = 0``
(the start and goal as noise-free observations), so the boundary conditions hold by construction;
rows and columns at ``t in {0, 1}`` are set to exact zeros to remove round-off.
"""
from __future__ import annotations

import torch


class BridgedRBF:
    """``k_b`` above for a squared-exponential ``k(t, t') = exp(-(t - t')^2 / (2 l^2))``.

    ``lengthscale`` ``l`` is in units of path time (the path runs over ``t in [0, 1]``); the prior
    variance is 1 (only its ratio to the observation noise matters for a posterior mean).
    """

    def __init__(self, lengthscale: float):
        self.lengthscale = float(lengthscale)

    def _rbf(self, t1: torch.Tensor, t2: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        diff = t1.unsqueeze(-1) - t2.unsqueeze(-2)
        return torch.exp(-0.5 * (diff / self.lengthscale) ** 2), diff

    def _rbf_d2(self, t1: torch.Tensor, t2: torch.Tensor) -> torch.Tensor:
        """``d^2/dt1^2 k(t1, t2)``."""
        k, diff = self._rbf(t1, t2)
        l2 = self.lengthscale**2
        return (diff**2 / l2**2 - 1.0 / l2) * k

    def _ends(self, like: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        ends = torch.tensor([0.0, 1.0], dtype=like.dtype, device=like.device)
        kbb, _ = self._rbf(ends, ends)
        return ends, torch.linalg.inv(kbb)

    @staticmethod
    def _on_boundary(t: torch.Tensor) -> torch.Tensor:
        return (t == 0) | (t == 1)

    def __call__(self, t1: torch.Tensor, t2: torch.Tensor) -> torch.Tensor:
        """``t1 (n,)``, ``t2 (m,)`` -> ``k_b(t1, t2)`` ``(n, m)``.

        Built in place in one ``n x m`` buffer (the GP planner's ``N x N`` matrices are large)."""
        ends, kinv = self._ends(t1)
        k = t1.unsqueeze(-1) - t2.unsqueeze(-2)
        k.div_(self.lengthscale).square_().mul_(-0.5).exp_()
        k.addmm_(self._rbf(t1, ends)[0] @ kinv, self._rbf(ends, t2)[0], alpha=-1.0)
        k[self._on_boundary(t1)] = 0.0
        k[:, self._on_boundary(t2)] = 0.0
        return k

    def d2(self, t1: torch.Tensor, t2: torch.Tensor) -> torch.Tensor:
        """``t1 (n,)``, ``t2 (m,)`` -> ``d^2/dt1^2 k_b(t1, t2)`` ``(n, m)`` (units 1 / time^2)."""
        ends, kinv = self._ends(t1)
        k = self._rbf_d2(t1, t2) - self._rbf_d2(t1, ends) @ kinv @ self._rbf(ends, t2)[0]
        zero = self._on_boundary(t2).unsqueeze(-2).expand_as(k)
        return torch.where(zero, torch.zeros_like(k), k)

    def plain(self, t1: torch.Tensor, t2: torch.Tensor) -> torch.Tensor:
        """The unconditioned kernel ``k(t1, t2)`` ``(n, m)`` (for tests and reference solves)."""
        return self._rbf(t1, t2)[0]
