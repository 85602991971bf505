"""Functional-gradient motion planning in an RKHS (Marinho et al., RSS 2016), the paper's
``[Marinho2016]`` baseline.

The path is non-parametric, a sum of kernels at a **fixed, deterministic** set of support times
``tau_j = j / (S + 1)``, ``j = 1..S``::

    xi(t) = m(t) + sum_j k_b(t, tau_j) a_j        (a_j in R^D)

with ``m`` the straight line (or an offset path) and ``k_b`` the squared-exponential kernel that
vanishes at ``t = 0, 1`` (:mod:`.kernels`), so the start and goal are met exactly. The obstacle
functional is the *maximum* cost along the path (Marinho's max-cost reduce), evaluated at the
support times and every body point; its functional gradient at the maximiser ``(tau*, u*)`` is
``k_b(tau*, .) J^T grad_x c(x(xi(tau*), u*))``. Each iteration updates at the points where the cost
is largest -- the local maxima along the support grid of the per-time maximum over body points,
at most ``max_updates`` of them, largest first -- and applies the regulariser:

    a_j <- (1 - eta lam) a_j - eta [j updated] J^T grad c        (regulariser "rkhs": 1/2 |r|_H^2)
    a_j <- a_j - eta [j updated] J^T grad c + eta lam xi''(tau_j) (regulariser "velocity")

with a constant step ``eta`` (``lr``) and weight ``lam`` (``smoothness``).
The "rkhs" norm is Marinho's choice (it pulls the path back towards ``m``, the straight line).
Because the evaluation and support times never change, the path can only move where the support
sees a usable gradient: on an occupancy map, where the gradient is meaningless inside obstacles and
unknown space (set ``reject_above`` to ignore body points above an occupancy, as the stochastic
planners do, or leave the saturated occupancy to give ~zero gradient), the support points inside
an obstacle never push the path out. This is the failure the paper's Fig. 1 shows; on a CHOMP cost
map (:class:`~torchsgfp.maps.CostMap`) the cost is repulsive everywhere and the planner succeeds.
"""
from __future__ import annotations

import torch
from torch import nn

from ..optim import P_SAFE
from ..errors import InvalidInputError
from ..maps.base import OccupancyMap
from ..result import PlanResult
from ..robots.base import Robot
from ._common import (
    Convergence,
    CostQuery,
    body_cost_gradient,
    check_positive,
    finish,
    prepare_query,
    resolve_offset,
)
from .kernels import BridgedRBF
from .gp import OffsetMean


class RKHSPath(nn.Module):
    """``B`` paths ``xi(t) = m(t) + k_b(t, tau) a`` with fixed support ``tau (S,)`` and
    coefficients ``a (B, S, D)`` (module docstring)."""

    def __init__(self, mean: OffsetMean, kernel: BridgedRBF, support: torch.Tensor, coefficients: torch.Tensor):
        super().__init__()
        self.mean, self.kernel = mean, kernel
        self.register_buffer("support", support)
        self.register_buffer("coefficients", coefficients)

    def forward(self, t: torch.Tensor) -> torch.Tensor:
        """``t (n,)`` or ``(B, n)`` -> configurations ``(B, n, D)``."""
        B = self.coefficients.shape[0]
        tb = t.expand(B, -1) if t.ndim == 1 else t
        k = torch.stack([self.kernel(tb[b], self.support) for b in range(B)])  # (B, n, S)
        return self.mean(tb) + k @ self.coefficients

    def acceleration(self, t: torch.Tensor) -> torch.Tensor:
        """``d^2 xi / dt^2`` at ``t (n,)`` -> ``(B, n, D)`` (the piecewise-linear mean adds nothing)."""
        return self.kernel.d2(t, self.support) @ self.coefficients


def _largest_local_maxima(c: torch.Tensor, valid: torch.Tensor, max_updates: int):
    """Per-time cost over body points ``c (B, S, U)``, ``valid (B, S, U)`` -> mask ``(B, S, U)`` of the
    body point of largest cost at each selected time: the ``max_updates`` largest local maxima (along
    ``S``) of the per-time maximum among positive, valid costs."""
    masked = torch.where(valid, c, torch.full_like(c, -float("inf")))
    per_time, u_star = masked.max(-1)  # (B, S)
    pad = torch.full_like(per_time[:, :1], -float("inf"))
    left = torch.cat([pad, per_time[:, :-1]], 1)
    right = torch.cat([per_time[:, 1:], pad], 1)
    peak = (per_time >= left) & (per_time >= right) & (per_time > 0) & torch.isfinite(per_time)
    score = torch.where(peak, per_time, torch.full_like(per_time, -float("inf")))
    k = min(int(max_updates), score.shape[1])
    top = score.topk(k, dim=1)
    chosen = torch.zeros_like(peak)
    chosen.scatter_(1, top.indices, torch.isfinite(top.values))
    return chosen.unsqueeze(-1) & (torch.arange(c.shape[-1], device=c.device) == u_star.unsqueeze(-1))


def plan_rkhs(
    occupancy_map: OccupancyMap,
    start: torch.Tensor,
    goal: torch.Tensor,
    robot: Robot | None = None,
    seed: int = 0,
    p_safe: float = P_SAFE,
    *,
    num_support: int = 40,
    lengthscale: float = 0.1,
    lr: float = 0.05,
    smoothness: float = 0.02,
    regulariser: str = "rkhs",
    max_updates: int = 4,
    reject_above: float | None = None,
    cost: str = "auto",
    offset: str | torch.Tensor = "line",
    grid_cell: float = 0.2,
    max_iterations: int = 300,
    num_waypoints: int = 200,
    check_every: int = 3,
    tolerance: float = 0.05,
    stop_when_safe: bool = False,
) -> PlanResult:
    """Plan with the RKHS functional-gradient planner (module docstring), ``B`` queries at once.

    Args:
        occupancy_map, start, goal: the query (start and goal ``(D,)`` or ``(B, D)``).
        robot: default as :func:`torchsgfp.plan`: a 0.2 m disc in 2D, a point in 3D.
        p_safe: the dense-check success threshold.
        seed: unused -- the planner is deterministic (kept for the common signature).
        num_support: ``S`` fixed support (and evaluation) times; lengthscale: kernel lengthscale in
            path time.
        lr: Marinho's constant step size ``eta`` (metres per unit of cost gradient);
            smoothness: ``lambda``, the regulariser's weight.
        regulariser: ``"rkhs"`` (Marinho: RKHS norm of the residual) or ``"velocity"``.
        max_updates: support points updated per iteration (the largest local cost maxima).
        reject_above: ignore body points whose occupancy exceeds this (None: use every point).
        cost: ``"auto"`` (a cost map's CHOMP cost, else occupancy), ``"occupancy"`` or ``"cost"``.
        offset, grid_cell: the mean function, as :func:`~.gp.plan_gp` (default: Marinho's straight line).
        max_iterations, num_waypoints, check_every, tolerance, stop_when_safe: as :func:`~.gp.plan_gp`.

    ``samples`` counts the configurations evaluated (``S`` per iteration); ``path`` is the
    :class:`RKHSPath`.
    """
    del seed
    query = prepare_query(occupancy_map, start, goal, robot, p_safe)
    check_positive(num_support=num_support, lengthscale=lengthscale, lr=lr, max_updates=max_updates,
                   num_waypoints=num_waypoints, check_every=check_every, tolerance=tolerance)
    if regulariser not in ("rkhs", "velocity"):
        raise InvalidInputError(f"regulariser must be 'rkhs' or 'velocity', got {regulariser!r}")
    if smoothness < 0 or max_iterations < 0:
        raise InvalidInputError("smoothness and max_iterations must be >= 0")
    like, robot = query.start, query.robot
    B, D, S = query.batch_size, query.dof, int(num_support)
    opts = dict(dtype=like.dtype, device=like.device)
    kernel = BridgedRBF(lengthscale)
    support = torch.arange(1, S + 1, **opts) / (S + 1)
    mean, notes, status = resolve_offset(occupancy_map, query, offset, int(num_waypoints), grid_cell)
    path = RKHSPath(OffsetMean(query.start, query.goal, mean), kernel, support, torch.zeros(B, S, D, **opts))
    costq = CostQuery(occupancy_map, cost)
    grid = torch.linspace(0, 1, int(num_waypoints), **opts)
    conv = Convergence(occupancy_map, query, tolerance, stop_when_safe)
    running = torch.ones(B, dtype=torch.bool, device=like.device)
    samples = torch.zeros(B, dtype=torch.long)

    def keep(c: torch.Tensor, occ: torch.Tensor) -> torch.Tensor:
        valid = torch.ones_like(c, dtype=torch.bool) if reject_above is None else occ <= reject_above
        return _largest_local_maxima(c, valid, max_updates)

    n = 0
    query.clock.start("optimisation")  # its convergence tests' dense checks count as "checks"
    for n in range(int(max_iterations)):
        if not running.any():
            break
        with torch.no_grad():
            xi = path(support)  # (B, S, D)
        grad = body_cost_gradient(costq, robot, xi, keep)[-1]
        samples += running.cpu().long() * S
        a = path.coefficients
        if regulariser == "rkhs":
            new = (1 - lr * smoothness) * a - lr * grad
        else:
            new = a - lr * grad + lr * smoothness * path.acceleration(support)
        path.coefficients = torch.where(running.view(-1, 1, 1), new, a)
        if (n + 1) % int(check_every) == 0:
            with torch.no_grad():
                running = conv.check(n, path(grid))
    with torch.no_grad():
        waypoints = path(grid)
    iterations = conv.finalise(n + 1 if max_iterations else 0)
    query.clock.stop()
    return finish(occupancy_map, query, waypoints, samples=samples, iterations=iterations,
                  map_queries=costq.queries + conv.map_queries, path=path, notes=notes, history=conv.history,
                  status=status)


__all__ = ["plan_rkhs", "RKHSPath"]
