"""Stochastic functional-gradient descent as a ``torch.optim.Optimizer``."""
from __future__ import annotations

import math
from collections.abc import Callable, Iterable

import torch

from . import validate
from .errors import InvalidInputError, ScheduleError

P_SAFE = 0.45  # the default occupancy threshold of a safe body point, for every planner and check


class RobbinsMonro:
    """Step sizes ``eta_n = eta0 / (1 + n / tau)^kappa``, ``n = 0, 1, ...``.

    They satisfy the Robbins-Monro conditions (``sum eta = inf``, ``sum eta^2 < inf``) exactly
    when ``0.5 < kappa <= 1``; any other ``kappa`` raises :class:`ScheduleError`.
    """

    def __init__(self, eta0: float, tau: float = 50.0, kappa: float = 0.6):
        for name, value in (("eta0", eta0), ("tau", tau)):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ScheduleError(f"{name} must be a finite number > 0, got {value!r}")
        if not (isinstance(kappa, (int, float)) and 0.5 < kappa <= 1):
            raise ScheduleError(
                f"kappa must satisfy 0.5 < kappa <= 1 (Robbins-Monro: sum eta = inf and sum eta^2 < inf), got {kappa!r}"
            )
        self.eta0, self.tau, self.kappa = float(eta0), float(tau), float(kappa)

    def __call__(self, n: int) -> float:
        return self.eta0 / (1.0 + n / self.tau) ** self.kappa

    def __repr__(self) -> str:
        return f"RobbinsMonro(eta0={self.eta0}, tau={self.tau}, kappa={self.kappa})"

    def __eq__(self, other: object) -> bool:
        return isinstance(other, RobbinsMonro) and (self.eta0, self.tau, self.kappa) == (other.eta0, other.tau, other.kappa)

    def __hash__(self) -> int:
        return hash((self.eta0, self.tau, self.kappa))


Closure = Callable[[], tuple[torch.Tensor, torch.Tensor]]


def functional_step(weight: torch.Tensor, grad: torch.Tensor, eta: torch.Tensor | float,
                    metric_inverse: torch.Tensor | None = None) -> torch.Tensor:
    """One functional-gradient update, out of place: ``W - eta M^{-1} grad``.

    ``weight``, ``grad``: ``(R, M, D)`` (or any ``(..., M, D)``); ``eta`` a number or ``(R,)`` step
    sizes, one per path; ``metric_inverse`` ``(M, M)`` acts on the feature dimension ``-2``
    (``None``: the identity). The one update rule of :class:`StochasticFunctionalGradient` and of
    :func:`torchsgfp.plan`'s batched loop.
    """
    if metric_inverse is not None:
        grad = metric_inverse.to(grad) @ grad
    if isinstance(eta, torch.Tensor) and eta.ndim == 1:
        eta = eta.to(grad).view(-1, *([1] * (grad.ndim - 1)))
    return weight - eta * grad


def smoothing_metric_inverse(roughness: torch.Tensor, strength: float) -> torch.Tensor:
    """``M^{-1} = (I + strength R)^{-1}`` for roughness Grams ``R (..., M, M)``
    (:meth:`~torchsgfp.KernelPath.roughness`), solved in float64.

    A step preconditioned by it keeps the part of the gradient that moves the path broadly and
    damps the part that bends it sharply: one sample's gradient is a bump of the features' width
    around its time, and a sum of such bumps is what makes a path wiggle. ``strength = 0`` is the
    identity (the paper's plain step).
    """
    eye = torch.eye(roughness.shape[-1], dtype=torch.float64, device=roughness.device)
    # Cholesky (the matrix is symmetric positive definite): a batched LU fails on torch 2.13's CPU
    # build once torch.set_num_threads has lowered and raised the thread count (linalg.spd_solve)
    return torch.cholesky_inverse(torch.linalg.cholesky(eye + strength * roughness.double())).to(roughness.dtype)


def safe_gradient(cost: torch.Tensor, occupancy: torch.Tensor, p_safe: float,
                  params: list[torch.Tensor]) -> tuple[list[torch.Tensor], torch.Tensor]:
    """Gradients of the accepted samples' summed ``cost`` w.r.t. ``params`` only, and the mask.

    A sample ``(..., )`` is accepted when its ``occupancy`` is at or under ``p_safe``. The gradients
    come from :func:`torch.autograd.grad`: nothing else in the graph (a map's weights, a caller's
    tensors) gets a ``.grad``. Parameters the cost does not reach get zeros.
    """
    accepted = occupancy.detach() <= p_safe
    total = torch.where(accepted, cost, torch.zeros_like(cost)).sum()
    grads = torch.autograd.grad(total, params, allow_unused=True)
    return [torch.zeros_like(p) if g is None else g for p, g in zip(params, grads)], accepted


class StochasticFunctionalGradient(torch.optim.Optimizer):
    """Functional-gradient descent on a kernel-feature path, with the paper's safety rule.

    Each :meth:`step` takes a ``closure`` returning ``(cost, occupancy)`` for a mini-batch of
    samples, both of the same shape (e.g. ``(B, N, U)``: paths, time samples, body points).
    ``cost`` is a per-sample surrogate whose gradient with respect to the parameters is the
    sample's functional gradient projected on the features (see
    :func:`torchsgfp.objective.surrogate_cost`). Samples whose ``occupancy`` exceeds ``p_safe``
    are rejected: they contribute nothing. The update of each parameter ``W`` is
    ``W <- W - eta_n M^{-1} grad`` (:func:`functional_step`), then every ``projection`` runs (e.g.
    the path's boundary fix). Gradients are taken with :func:`torch.autograd.grad` with respect to
    the optimised parameters only: the closure's graph may reach a map's or a caller's tensors, and
    none of them gets a ``.grad``; the parameters' own ``.grad`` is left alone too.

    Args:
        params: parameters (or param groups) to optimise.
        lr: a :class:`RobbinsMonro` schedule, or a number used as its ``eta0``.
        p_safe: rejection threshold on occupancy.
        metric_inverse: ``M^{-1}``, an ``(M, M)`` matrix applied along dimension ``-2`` of each
            parameter's gradient (the feature dimension of a ``(B, M, D)`` weight); ``None`` is the
            identity.
        projections: callables run after every step, in order.

    ``state["step"]`` counts steps; after each step ``state["accepted"]`` holds the boolean mask of
    the accepted samples and ``state["accepted_total"]`` / ``state["rejected_total"]`` running
    counts (0-d tensors on the samples' device: reading them synchronises, updating them does not).
    """

    def __init__(self, params: Iterable, lr: RobbinsMonro | float = 0.01, p_safe: float = P_SAFE,
                 metric_inverse: torch.Tensor | None = None, projections: Iterable[Callable[[], None]] = ()):
        schedule = lr if isinstance(lr, RobbinsMonro) else RobbinsMonro(lr)
        p_safe = validate.real(p_safe, "p_safe", gt=0, lt=1)
        if metric_inverse is not None and (metric_inverse.ndim != 2 or
                                           metric_inverse.shape[0] != metric_inverse.shape[1]):
            raise InvalidInputError(f"metric_inverse must be a square matrix, got {tuple(metric_inverse.shape)}")
        super().__init__(params, dict(lr=schedule, p_safe=p_safe, metric_inverse=metric_inverse))
        self.projections = list(projections)
        self.state["step"] = 0
        self.state["accepted_total"] = 0
        self.state["rejected_total"] = 0

    @torch.no_grad()
    def step(self, closure: Closure) -> torch.Tensor:  # type: ignore[override]
        """Draw a mini-batch through ``closure``, reject unsafe samples, update. Returns the mask."""
        n = self.state["step"]
        with torch.enable_grad():
            cost, occupancy = closure()
            if cost.shape != occupancy.shape:
                raise InvalidInputError(f"closure must return cost and occupancy of one shape, "
                                        f"got {tuple(cost.shape)} and {tuple(occupancy.shape)}")
            params = [p for group in self.param_groups for p in group["params"]]
            grads, accepted = safe_gradient(cost, occupancy, self.param_groups[0]["p_safe"], params)
        grads = iter(grads)
        for group in self.param_groups:
            for p in group["params"]:
                p.copy_(functional_step(p, next(grads), group["lr"](n), group["metric_inverse"]))
        for project in self.projections:
            project()
        self.state["step"] = n + 1
        self.state["accepted"] = accepted
        self.state["accepted_total"] = self.state["accepted_total"] + accepted.sum()
        self.state["rejected_total"] = self.state["rejected_total"] + (~accepted).sum()
        return accepted
