"""The stochastic GP path planner of Francis, Ott & Ramos, ICRA 2017 ("Stochastic functional
gradient for motion planning in continuous occupancy maps"), the paper's ``[Francis2017]``.

The path is the posterior mean of a Gaussian process over ``t in [0, 1]``::

    xi(t) = m(t) + k_b(t, T) (K_b(T, T) + s2 I)^{-1} (Y - m(T))

``m`` is the mean function (the straight line from start to goal, or an offset path given as
waypoints), ``k_b`` the squared-exponential kernel conditioned on zero residual at ``t = 0, 1``
(:mod:`.kernels`: the start and goal are noise-free observations, so the boundary conditions are
exact), and ``(T, Y)`` are *all* the observations accepted so far. Each iteration draws a
mini-batch of times ``t_i ~ U[0, 1]`` and evaluates every body point ``u`` at ``xi(t_i)``:

* a body point whose occupancy exceeds ``p_safe`` is rejected (its gradient points the wrong way
  inside obstacles and unknown space); a time with every body point rejected adds nothing;
* otherwise the functional gradient is ``g(t_i) = sum_u J_u^T grad_x p(x_u) + lambda * (-xi''(t_i))``
  (obstacle cost = occupancy; dynamics ``U_dyn = 1/2 int |xi'|^2 dt``, ``xi''`` from the kernel's
  second derivative; a piecewise-linear offset contributes no ``m''``);
* the observation ``(t_i, xi_n(t_i) - eta_n g(t_i))`` -- the functional-gradient step at ``t_i`` --
  is added, and the GP is conditioned on all accepted observations, old and new.

``eta_n`` follows a Robbins-Monro schedule. Because the new path is a posterior mean over every
observation ever accepted, the cost of an update grows with their number ``N``: this is the
scaling the paper's approximate-kernel planner removes.

Linear algebra (the figure the scaling experiment measures)
------------------------------------------------------------
One lower Cholesky factor ``L`` of ``A = K_b(T, T) + s2 I`` (``N x N``) is kept per query. Two
solvers, chosen by ``solver=``:

* ``"append"`` (default): adding ``k`` observations is a block (rank-``k``) extension of the factor:
  ``L21 = (L11^{-1} K12)^T`` (one triangular solve, ``O(N^2 k)``), ``L22 = chol(K22 - L21 L21^T)``
  (``O(k^3)``); ``z = L^{-1} (Y - m(T))`` is extended by forward substitution (``O(N k D)``) and
  ``alpha = L^{-T} z`` is one backward triangular solve (``O(N^2 D)``; every ``alpha`` changes).
  Growing the contiguous factor copies it (``O(N^2)``). An update is therefore *quadratic* in
  ``N``; the factor is never recomputed.
* ``"refactor"``: rebuild ``A`` and refactorise it from scratch at every update (``O(N^3)``), the
  cubic cost the paper attributes to the GP planner.

Both give the same path to round-off (tested against a dense ``torch.linalg.solve`` of the joint
system with explicit boundary observations). Memory is ``O(N^2)``: 3.2 GB per factor in float64
at ``N = 20,000`` (twice that during an update). Evaluating the path at ``n`` times costs
``O(n N D)``. :func:`time_gp_update` times one update at a given ``N`` for the scaling experiment.
"""
from __future__ import annotations

import time

import torch
from torch import nn

from ..errors import InvalidInputError
from ..maps.base import OccupancyMap
from ..optim import P_SAFE, RobbinsMonro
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

SOLVERS = ("append", "refactor")
DEFAULT_LR = RobbinsMonro(0.2, tau=100.0, kappa=0.75)


class IncrementalGP:
    """GP regression of a ``D``-dimensional residual on time, conditioned incrementally.

    Holds the observation times ``T (N,)``, residual targets ``R (N, D)``, the lower Cholesky
    factor ``L`` of ``A = K_b(T, T) + noise I``, ``z = L^{-1} R`` and ``alpha = A^{-1} R = L^{-T} z``.
    See the module docstring for the two solvers. ``noise`` is the observation variance relative to
    the prior variance (1). The factor is kept contiguous (BLAS reads it without a copy) and grown by
    block concatenation, an ``O(N^2)`` copy, of the same order as the solves.
    """

    def __init__(self, kernel: BridgedRBF, noise: float, dof: int, dtype: torch.dtype,
                 device: torch.device, solver: str = "append"):
        if solver not in SOLVERS:
            raise InvalidInputError(f"solver must be one of {SOLVERS}, got {solver!r}")
        self.kernel, self.noise, self.solver = kernel, float(noise), solver
        self.dof, self.dtype, self.device = dof, dtype, device
        opts = dict(dtype=dtype, device=device)
        self.times = torch.zeros(0, **opts)  # (N,)
        self.targets = torch.zeros(0, dof, **opts)  # (N, D) residual targets
        self.factor = torch.zeros(0, 0, **opts)  # (N, N) lower Cholesky factor of A
        self._z = torch.zeros(0, dof, **opts)  # (N, D) L^{-1} R
        self.alpha = torch.zeros(0, dof, **opts)  # (N, D) A^{-1} R

    @property
    def n(self) -> int:
        """``N``, the number of observations conditioned on."""
        return int(self.times.shape[0])

    def _eye(self, k: int) -> torch.Tensor:
        return torch.eye(k, dtype=self.dtype, device=self.device)

    def _cholesky(self, a: torch.Tensor) -> torch.Tensor:
        jitter = 0.0
        for _ in range(6):
            L, info = torch.linalg.cholesky_ex(a + jitter * self._eye(a.shape[-1]) if jitter else a)
            if int(info) == 0:
                return L
            jitter = max(jitter * 10, 1e-10 * float(a.diagonal().abs().max()) + 1e-12)
        raise torch.linalg.LinAlgError("GP kernel matrix is not positive definite even with jitter")

    def add(self, t: torch.Tensor, residual: torch.Tensor) -> None:
        """Condition on ``k`` new observations: times ``t (k,)``, residual targets ``(k, D)``."""
        k, n = int(t.shape[0]), self.n
        if k == 0:
            return
        t, residual = t.to(self.dtype), residual.to(self.dtype)
        if self.solver == "refactor" or n == 0:
            self.times = torch.cat([self.times, t])
            self.targets = torch.cat([self.targets, residual])
            A = self.kernel(self.times, self.times)
            A.diagonal().add_(self.noise)
            self.factor = self._cholesky(A)
            del A
            self._z = torch.linalg.solve_triangular(self.factor, self.targets, upper=False)
        else:
            w = torch.linalg.solve_triangular(self.factor, self.kernel(self.times, t), upper=False)  # (n, k)
            l22 = self._cholesky(self.kernel(t, t) + self.noise * self._eye(k) - w.mT @ w)  # Schur complement
            L = torch.empty(n + k, n + k, dtype=self.dtype, device=self.device)
            L[:n, :n], L[:n, n:], L[n:, :n], L[n:, n:] = self.factor, 0, w.mT, l22
            z_new = torch.linalg.solve_triangular(l22, residual - w.mT @ self._z, upper=False)
            self.factor, self._z = L, torch.cat([self._z, z_new])
            self.times = torch.cat([self.times, t])
            self.targets = torch.cat([self.targets, residual])
        self.alpha = torch.linalg.solve_triangular(self.factor.mT, self._z, upper=True)

    def residual(self, t: torch.Tensor) -> torch.Tensor:
        """Posterior-mean residual at ``t (n,)`` -> ``(n, D)``."""
        return self.kernel(t, self.times) @ self.alpha

    def residual_d2(self, t: torch.Tensor) -> torch.Tensor:
        """Second time derivative of the residual at ``t (n,)`` -> ``(n, D)`` (per time^2)."""
        return self.kernel.d2(t, self.times) @ self.alpha


class OffsetMean(nn.Module):
    """Mean function ``m(t)`` of ``B`` paths: piecewise-linear through waypoints ``(B, K, D)`` at
    uniform times ``j / (K - 1)`` (None: the straight line, ``K = 2``). The first and last knots are
    set to the start and goal, so ``m(0)`` and ``m(1)`` hit them exactly; ``m'' = 0`` between knots."""

    def __init__(self, start: torch.Tensor, goal: torch.Tensor, waypoints: torch.Tensor | None = None):
        super().__init__()
        knots = torch.stack([start, goal], 1) if waypoints is None else waypoints.to(start).clone()
        knots[:, 0], knots[:, -1] = start, goal
        self.register_buffer("knots", knots)

    def forward(self, t: torch.Tensor) -> torch.Tensor:
        """``t (B, n)`` -> ``(B, n, D)``."""
        K = self.knots.shape[1]
        s = t * (K - 1)
        i = s.floor().long().clamp(0, K - 2)
        f = (s - i).unsqueeze(-1)
        idx = i.unsqueeze(-1).expand(-1, -1, self.knots.shape[2])
        a, b = self.knots.gather(1, idx), self.knots.gather(1, idx + 1)
        return (1 - f) * a + f * b


class GPPath(nn.Module):
    """``B`` GP paths ``xi_b(t) = m_b(t) + r_b(t)`` (module docstring), evaluable at any ``t``."""

    def __init__(self, mean: OffsetMean, gps: list[IncrementalGP]):
        super().__init__()
        self.mean = mean
        self.gps = gps

    def _times(self, t: torch.Tensor) -> torch.Tensor:
        return t.expand(len(self.gps), -1) if t.ndim == 1 else t

    def forward(self, t: torch.Tensor) -> torch.Tensor:
        """``t (n,)`` or ``(B, n)`` in ``[0, 1]`` -> configurations ``(B, n, D)``."""
        t = self._times(t)
        r = torch.stack([gp.residual(t[b]) for b, gp in enumerate(self.gps)])
        return self.mean(t) + r

    def acceleration(self, t: torch.Tensor) -> torch.Tensor:
        """``d^2 xi / dt^2`` at ``t (n,)`` or ``(B, n)`` -> ``(B, n, D)`` (per time^2)."""
        t = self._times(t)
        return torch.stack([gp.residual_d2(t[b]) for b, gp in enumerate(self.gps)])

    def condition(self, b: int, t: torch.Tensor, y: torch.Tensor) -> None:
        """Add observations ``(t (k,), configurations y (k, D))`` to path ``b``."""
        self.gps[b].add(t, y - self.mean(t.unsqueeze(0).expand(len(self.gps), -1))[b])

    @property
    def num_observations(self) -> list[int]:
        return [gp.n for gp in self.gps]


def plan_gp(
    occupancy_map: OccupancyMap,
    start: torch.Tensor,
    goal: torch.Tensor,
    robot: Robot | None = None,
    seed: int = 0,
    p_safe: float = P_SAFE,
    *,
    offset: str | torch.Tensor = "line",
    grid_cell: float | None = None,
    lengthscale: float = 0.1,
    noise: float = 1e-2,
    samples_per_iteration: int = 20,
    max_iterations: int = 300,
    lr: RobbinsMonro | float = DEFAULT_LR,
    smoothness: float = 1e-3,
    solver: str = "append",
    num_waypoints: int = 200,
    check_every: int = 3,
    tolerance: float = 0.05,
    stop_when_safe: bool = False,
) -> PlanResult:
    """Plan with the stochastic GP planner (module docstring), ``B`` queries at once.

    Args:
        occupancy_map: the map; its occupancy is the obstacle cost and decides rejection.
        start, goal: ``(D,)`` or ``(B, D)`` configurations.
        robot: default as :func:`torchsgfp.plan`: a 0.2 m disc in 2D, a point in 3D.
        seed: seeds the ``torch.Generator`` that draws every sample time.
        p_safe: rejection threshold for samples and success threshold for the dense check.
        offset: the mean function: ``"line"`` (Francis 2017's straight line), ``"search"`` / ``"auto"``
            (the coarse-grid route :func:`torchsgfp.plan` starts from; grid_cell its cell, metres),
            or waypoints ``(K, D)`` / ``(B, K, D)`` from start to goal.
        lengthscale: kernel lengthscale in path time; noise: observation variance / prior variance.
        samples_per_iteration: times drawn per iteration; max_iterations: budget.
        lr: the step size ``eta_n = eta0 / (1 + n / tau) ** kappa`` as a
            :class:`~torchsgfp.optim.RobbinsMonro` schedule, or a number used as its ``eta0``
            (m^2 per unit of occupancy gradient); smoothness: ``lambda``, weight of ``-xi''``.
        solver: ``"append"`` (block Cholesky extension, O(N^2) per update) or ``"refactor"`` (O(N^3)).
        num_waypoints: waypoints returned (``t`` uniform in [0, 1]).
        check_every, tolerance, stop_when_safe: every ``check_every`` iterations the path is
            dense-checked; a query stops once it is safe and no waypoint moved more than ``tolerance``
            (configuration units) since the last check (the rule of :func:`torchsgfp.plan`), or at
            once when safe if ``stop_when_safe``.

    Returns a :class:`PlanResult` whose ``path`` is the :class:`GPPath`, ``samples`` the times drawn,
    ``accepted``/``rejected`` the workspace points of accepted/rejected body-point samples.
    """
    query = prepare_query(occupancy_map, start, goal, robot, p_safe)
    check_positive(lengthscale=lengthscale, noise=noise, samples_per_iteration=samples_per_iteration,
                   num_waypoints=num_waypoints, check_every=check_every, tolerance=tolerance)
    if smoothness < 0:
        raise InvalidInputError(f"smoothness must be >= 0, got {smoothness}")
    if max_iterations < 0:
        raise InvalidInputError(f"max_iterations must be >= 0, got {max_iterations}")
    step = lr if isinstance(lr, RobbinsMonro) else RobbinsMonro(lr, tau=100.0, kappa=0.75)
    B, D = query.batch_size, query.dof
    like, robot = query.start, query.robot
    kernel = BridgedRBF(lengthscale)
    mean, notes, status = resolve_offset(occupancy_map, query, offset, int(num_waypoints), grid_cell)
    path = GPPath(
        OffsetMean(query.start, query.goal, mean),
        [IncrementalGP(kernel, noise, D, like.dtype, like.device, solver) for _ in range(B)],
    )
    cost = CostQuery(occupancy_map, "occupancy")
    gen = torch.Generator(device=like.device).manual_seed(int(seed))
    grid = torch.linspace(0, 1, int(num_waypoints), dtype=like.dtype, device=like.device)
    conv = Convergence(occupancy_map, query, tolerance, stop_when_safe)
    samples = torch.zeros(B, dtype=torch.long)
    accepted: list[list[torch.Tensor]] = [[] for _ in range(B)]
    rejected: list[list[torch.Tensor]] = [[] for _ in range(B)]
    running = torch.ones(B, dtype=torch.bool, device=like.device)
    n = 0
    query.clock.start("optimisation")  # its convergence tests' dense checks count as "checks"
    for n in range(int(max_iterations)):
        if not running.any():
            break
        t = torch.rand(B, int(samples_per_iteration), generator=gen, dtype=like.dtype, device=like.device)
        with torch.no_grad():
            xi, acc = path(t), path.acceleration(t)  # (B, S, D) each
        points, _, _, keep, g_obs = body_cost_gradient(cost, robot, xi, lambda c, o: o <= query.p_safe)
        take = keep.any(-1) & running.unsqueeze(-1)  # (B, S): times with an accepted body point
        y = xi - step(n) * (g_obs - smoothness * acc)
        for b in range(B):
            if not bool(running[b]):
                continue
            samples[b] += t.shape[1]
            path.condition(b, t[b][take[b]], y[b][take[b]])
            accepted[b].append(points[b][keep[b]])
            rejected[b].append(points[b][~keep[b]])
        if (n + 1) % int(check_every) == 0:
            with torch.no_grad():
                running = conv.check(n, path(grid))
    with torch.no_grad():
        waypoints = path(grid)
    iterations = conv.finalise(n + 1 if max_iterations else 0)
    query.clock.stop()
    d = occupancy_map.dim
    cat = lambda chunks: torch.cat(chunks) if chunks else torch.zeros(0, d, dtype=like.dtype, device=like.device)
    return finish(
        occupancy_map, query, waypoints,
        samples=samples, iterations=iterations, map_queries=cost.queries + conv.map_queries, path=path, notes=notes,
        history=conv.history, accepted=[cat(a) for a in accepted], rejected=[cat(r) for r in rejected], status=status,
    )


def time_gp_update(
    num_samples: int,
    new_samples: int = 20,
    *,
    solver: str = "append",
    dof: int = 2,
    lengthscale: float = 0.1,
    noise: float = 1e-2,
    repeats: int = 3,
    dtype: torch.dtype = torch.float64,
    device: torch.device | str | None = None,
    seed: int = 0,
) -> float:
    """Wall time (seconds, median of ``repeats``) of one GP-planner update at ``num_samples``
    accepted observations: conditioning on ``new_samples`` more (factor update + ``alpha`` solve with
    ``solver``) and evaluating the path and its acceleration at the next ``new_samples`` times.

    The state with ``num_samples`` observations (random times, random targets) is built once by a
    single Cholesky factorisation and is not timed. CUDA work is synchronised before reading the clock.
    """
    device = torch.device(device) if device is not None else torch.device("cpu")
    gen = torch.Generator(device=device).manual_seed(seed)
    opts = dict(dtype=dtype, device=device)
    gp = IncrementalGP(BridgedRBF(lengthscale), noise, dof, dtype, device, solver)
    gp.add(torch.rand(num_samples, generator=gen, **opts), torch.randn(num_samples, dof, generator=gen, **opts))
    saved = (gp.times, gp.targets, gp.factor, gp._z, gp.alpha)
    sync = torch.cuda.synchronize if device.type == "cuda" else (lambda: None)
    times = []
    for _ in range(int(repeats)):
        t_new = torch.rand(new_samples, generator=gen, **opts)
        y_new = torch.randn(new_samples, dof, generator=gen, **opts)
        t_next = torch.rand(new_samples, generator=gen, **opts)
        sync()
        t0 = time.perf_counter()
        gp.add(t_new, y_new)
        gp.residual(t_next), gp.residual_d2(t_next)
        sync()
        times.append(time.perf_counter() - t0)
        gp.times, gp.targets, gp.factor, gp._z, gp.alpha = saved  # roll back to N observations
    return sorted(times)[len(times) // 2]


__all__ = ["plan_gp", "time_gp_update", "GPPath", "IncrementalGP", "OffsetMean"]
