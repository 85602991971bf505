"""STOMP: Stochastic Trajectory Optimisation for Motion Planning (Kalakrishnan et al., ICRA 2011).

A path is ``K`` waypoints ``theta`` (start and goal fixed, ``N = K - 2`` free), equally spaced in
time ``t_i = i / (K - 1)``. With ``A`` the second-difference operator on the free waypoints
(accelerations ``(theta_{i-1} - 2 theta_i + theta_{i+1}) / dt^2``, fixed ends as constants) and
``R = dt A^T A`` (so ``1/2 theta^T R theta`` approximates ``1/2 int |xi''|^2 dt``), each iteration:

1. draws ``num_rollouts`` perturbations ``eps_k ~ N(0, Sigma)``, ``Sigma`` = ``R^{-1}`` scaled so
   that the largest per-waypoint standard deviation is ``noise_std`` metres (smooth noise that
   vanishes at the fixed ends);
2. costs every waypoint of every noisy path ``theta + eps_k``:
   ``S_ki = sum_u c(x(theta_ki, u)) + control_weight * 1/2 |acc_ki|^2 dt`` with ``c`` the obstacle
   cost at the robot's body points (the CHOMP cost of a :class:`~torchsgfp.maps.CostMap`, else the map's
   occupancy) and ``acc`` the finite-difference acceleration;
3. weights each rollout per waypoint by ``P_ki = softmax_k(-h (S_ki - min_k S) / (max_k S - min_k S))``
   (``h = 10`` as in the paper) and averages the noise: ``d_i = sum_k P_ki eps_ki``;
4. smooths the update through ``M``: ``R^{-1}`` with each column scaled so that its largest entry is
   ``1 / N``: ``theta <- theta + M d``;
5. keeps the path with the lowest total cost ``Q = sum_i S_i`` of the noise-free path seen so far.

No gradient of the map is used, so STOMP works on any cost; on occupancy maps it needs noise larger
than the obstacles (the paper's remark). Noisy paths are clamped into the configuration bounds.
"""
from __future__ import annotations

import torch

from ..optim import P_SAFE
from ..errors import InvalidInputError
from ..maps.base import OccupancyMap
from ..result import PlanResult
from ..robots.base import Robot
from ._common import (
    Convergence,
    CostQuery,
    check_positive,
    configuration_bounds,
    finish,
    prepare_query,
    resolve_offset,
    straight_line,
)


def smoothness_matrices(num_free: int, dtype: torch.dtype, device: torch.device):
    """For ``N = num_free`` free waypoints: ``(A (N, N) / dt^2, R (N, N), R^{-1}, M (N, N))``.

    ``A`` is the tridiagonal second difference ``[1, -2, 1] / dt^2`` with ``dt = 1 / (N + 1)``;
    ``R = dt A^T A``; ``M`` is ``R^{-1}`` with every column scaled to a maximum of ``1 / N``.
    """
    n, dt = num_free, 1.0 / (num_free + 1)
    eye = torch.eye(n, dtype=dtype, device=device)
    A = (-2 * eye + torch.diag(torch.ones(n - 1, dtype=dtype, device=device), 1)
         + torch.diag(torch.ones(n - 1, dtype=dtype, device=device), -1)) / dt**2
    R = dt * A.mT @ A
    R_inv = torch.cholesky_inverse(torch.linalg.cholesky(R))
    R_inv = 0.5 * (R_inv + R_inv.mT)
    M = R_inv / (R_inv.amax(0, keepdim=True) * n)
    return A, R, R_inv, M


def plan_stomp(
    occupancy_map: OccupancyMap,
    start: torch.Tensor,
    goal: torch.Tensor,
    robot: Robot | None = None,
    seed: int = 0,
    p_safe: float = P_SAFE,
    *,
    num_waypoints: int = 50,
    num_rollouts: int = 20,
    noise_std: float = 1.0,
    control_weight: float = 1e-3,
    sensitivity: float = 10.0,
    max_iterations: int = 200,
    cost: str = "auto",
    offset: str | torch.Tensor = "line",
    grid_cell: float = 0.2,
    check_every: int = 3,
    tolerance: float = 0.05,
    stop_when_safe: bool = False,
) -> PlanResult:
    """Plan with STOMP (module docstring), ``B`` queries at once.

    Args:
        occupancy_map, start, goal: the query (start and goal ``(D,)`` or ``(B, D)``).
        robot: default as :func:`torchsgfp.plan`: a 0.2 m disc in 2D, a point in 3D.
        seed: seeds the ``torch.Generator`` of all noise; p_safe: the dense-check success threshold.
        num_waypoints: ``K``, including start and goal; num_rollouts: noisy paths per iteration.
        noise_std: largest per-waypoint exploration standard deviation (metres / radians).
        control_weight: weight of the acceleration cost (obstacle cost is unit-weighted).
        sensitivity: ``h`` of the per-waypoint softmax.
        cost: ``"auto"`` (a cost map's CHOMP cost, else occupancy), ``"occupancy"`` or ``"cost"``.
        offset, grid_cell: the initial path: ``"line"`` (STOMP's straight line), ``"search"`` /
            ``"auto"`` (the coarse-grid route :func:`torchsgfp.plan` starts from), or waypoints
            ``(K', D)`` / ``(B, K', D)`` from start to goal (resampled to ``K`` by arc length).
        check_every, tolerance, stop_when_safe: every ``check_every`` iterations the best path is
            dense-checked; a query stops once it is safe and no waypoint moved more than ``tolerance``
            (configuration units) since the previous check (the rule of :func:`torchsgfp.plan`), or
            at once when safe if ``stop_when_safe``.

    ``samples`` counts configurations costed (rollouts and noise-free path).
    """
    query = prepare_query(occupancy_map, start, goal, robot, p_safe)
    check_positive(num_rollouts=num_rollouts, noise_std=noise_std, sensitivity=sensitivity,
                   check_every=check_every, tolerance=tolerance)
    if not (isinstance(num_waypoints, int) and num_waypoints >= 3):
        raise InvalidInputError(f"num_waypoints must be an int >= 3, got {num_waypoints!r}")
    if control_weight < 0 or max_iterations < 0:
        raise InvalidInputError("control_weight and max_iterations must be >= 0")
    like, robot = query.start, query.robot
    B, D, K, Kr = query.batch_size, query.dof, int(num_waypoints), int(num_rollouts)
    N, dt = K - 2, 1.0 / (K - 1)
    A, _, R_inv, M = smoothness_matrices(N, like.dtype, like.device)
    chol = torch.linalg.cholesky(R_inv * (noise_std**2 / R_inv.diagonal().max()))
    lo, hi = configuration_bounds(occupancy_map, robot, like)
    costq = CostQuery(occupancy_map, cost)
    gen = torch.Generator(device=like.device).manual_seed(int(seed))

    theta, notes, status = resolve_offset(occupancy_map, query, offset, K, grid_cell)
    if theta is None:
        theta = straight_line(query.start, query.goal, torch.linspace(0, 1, K, dtype=like.dtype, device=like.device))
    theta[:, 0], theta[:, -1] = query.start, query.goal
    ends = torch.zeros(B, N, D, dtype=like.dtype, device=like.device)  # boundary terms of A theta
    ends[:, 0] += query.start / dt**2
    ends[:, -1] += query.goal / dt**2

    def waypoint_costs(free: torch.Tensor) -> torch.Tensor:
        """Free waypoints ``(B, R, N, D)`` -> per-waypoint cost ``(B, R, N)``."""
        with torch.no_grad():
            obstacle = costq(robot(free)).sum(-1)
            acc = torch.einsum("ij,brjd->brid", A, free) + ends.unsqueeze(1)
            return obstacle + control_weight * 0.5 * dt * (acc**2).sum(-1)

    free = theta[:, 1:-1].clone()
    best = theta.clone()
    best_q = torch.full((B,), float("inf"), dtype=like.dtype, device=like.device)
    conv = Convergence(occupancy_map, query, tolerance, stop_when_safe)
    running = torch.ones(B, dtype=torch.bool, device=like.device)
    samples = torch.zeros(B, dtype=torch.long)
    n = 0
    query.clock.start("optimisation")  # its convergence tests' dense checks count as "checks"
    for n in range(int(max_iterations)):
        if not running.any():
            break
        eps = chol @ torch.randn(B, Kr, N, D, generator=gen, dtype=like.dtype, device=like.device)
        noisy = torch.maximum(torch.minimum(free.unsqueeze(1) + eps, hi), lo)
        eps = noisy - free.unsqueeze(1)
        S = waypoint_costs(torch.cat([free.unsqueeze(1), noisy], 1))  # (B, 1 + Kr, N)
        samples += (running.cpu().long() * (Kr + 1) * N)
        q_now = S[:, 0].sum(-1)  # total cost of the current (noise-free) path
        better = running & (q_now < best_q)
        best[better, 1:-1], best_q = free[better], torch.where(better, q_now, best_q)
        Sk = S[:, 1:]
        lo_s, hi_s = Sk.amin(1, keepdim=True), Sk.amax(1, keepdim=True)
        P = torch.softmax(-sensitivity * (Sk - lo_s) / (hi_s - lo_s).clamp_min(1e-12), dim=1)  # (B, Kr, N)
        step = (P.unsqueeze(-1) * eps).sum(1)  # (B, N, D)
        update = torch.einsum("ij,bjd->bid", M, step)
        free = torch.where(running.view(-1, 1, 1), torch.maximum(torch.minimum(free + update, hi), lo), free)
        if (n + 1) % int(check_every) == 0:
            running = conv.check(n, best)
    # the final iterate competes with the best seen
    final = theta.clone()
    final[:, 1:-1] = free
    q_final = waypoint_costs(free.unsqueeze(1))[:, 0].sum(-1)
    use = q_final < best_q
    best[use] = final[use]
    iterations = conv.finalise(n + 1 if max_iterations else 0)
    query.clock.stop()
    return finish(occupancy_map, query, best, samples=samples, iterations=iterations,
                  map_queries=costq.queries + conv.map_queries, notes=notes, history=conv.history, status=status)


__all__ = ["plan_stomp", "smoothness_matrices"]
