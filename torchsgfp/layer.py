"""A differentiable planning layer: plan, polish to a stationary point, differentiate implicitly.

:class:`PlanningLayer` is an ``nn.Module`` whose output path carries autograd to the start, the
goal, every parameter of the occupancy map and a warm start. What it differentiates, exactly:

1. :func:`torchsgfp.plan` runs under ``no_grad`` from the offset path (the coarse-grid route, or
   the caller's warm start). Its output is used **only as the initial point** of step 2; the
   stochastic iterations carry no gradient (the same seed gives the same result).
2. A deterministic polish moves the planner's weights ``W (B, M, D)`` to a stationary point
   ``W*`` of the deterministic objective, per query::

       E(W) = int sum_u c(p(x(xi(t), u))) dt + lambda U_dyn + rho / 2 |W|^2,
       c(p) = p + kappa tau softplus((p - p_barrier) / tau)

   (:func:`torchsgfp.objective.path_energy` with that cost, on a fixed midpoint grid of
   ``num_times`` times, for the path ``xi = line + psi (W0 + W)`` whose offset weights ``W0`` are
   fitted to the offset waypoints; the ridge ``rho`` on ``W`` makes the offset matter and the Hessian
   well conditioned, and the smooth barrier ``kappa`` from ``p_barrier = p_safe - 0.2`` keeps the
   ridge from pulling the path towards occupancy near ``p_safe``). The polish is damped Newton
   (Levenberg-Marquardt per query) with exact Hessians, assembled from the map's closed-form
   occupancy derivatives (:meth:`~torchsgfp.maps.base.OccupancyMap.occupancy_jet`) at the
   ``num_times x U`` body points, one evaluation a step; a first stage on every
   :data:`COARSE`-th time gives the exact stage its start. Only the exact stage's end point, at
   the tolerance, is returned.
3. The gradient is that of ``W*`` as an implicit function of ``theta = (start, goal, W0, map
   parameters)``: ``grad_W E(W*, theta) = 0`` gives ``dW*/dtheta = -H^-1 d(grad_W E)/dtheta``. The
   backward pass solves ``H v = dL/dW*`` with the polish's own exact Hessians at ``W*`` (one per
   feature-scale group, kept from its last step) and takes one vector-Jacobian product of ``grad_W
   E`` with ``-v``: in closed form for the start, goal and ``W0`` (:meth:`_Objective.pullback`), by
   autograd through the map alone for its parameters. Nothing else of the polish iterations is
   stored: backward memory does not depend on how many iterations either stage ran.

Success follows the project's one rule (:func:`torchsgfp.problem.finish`): the polished path's
dense check, not the stochastic planner's.

A row is ``valid`` when its polish converged (stationary, Hessian positive definite) and its
polished path is safe: only there is step 3's gradient the gradient of a well-defined function. By
default an invalid row's outputs carry no gradient (zeros reach its inputs, and nothing of it the
map's weights) and a warning says how many rows were masked; ``invalid_rows="keep"`` keeps them.
The backward is first order: differentiating it again (``create_graph=True``) raises.
Under ``torch.no_grad()`` or ``torch.inference_mode()`` the layer still plans and polishes (it
lifts the mode for its own gradients) and returns plain tensors.

What each ``backward`` mode is the gradient of:

* ``"implicit"``: of the polished output ``y(theta)`` itself (step 3), holding the polish's start
  (the planner's output) and the offset's route fixed. Exact, but only while both stay put: without
  a warm start the offset is the coarse grid's route, whose interior moves a whole grid cell when the
  start or goal crosses one (and the ridge ties ``W*`` to it), and a polish started elsewhere may
  land at another minimum; either makes ``y`` jump. A warm start (a network's proposal, or a route
  held while its ends follow the start and goal) takes out the route's jumps.
* ``"smoothed"``: of ``y_K(theta) = sum_k a_k y(theta + sigma eps_k)``, the ``K``-sample estimate of
  the Gaussian-smoothed output ``E_eps y(theta + sigma eps)``. ``eps_k`` perturbs the start, the goal
  and a warm start's waypoints (``sigma`` in configuration units: metres for a base) in ``K / 2``
  antithetic pairs ``+eps, -eps`` drawn from ``seed`` (the same pairs for every row and call, so the
  forward is a deterministic function of its inputs and finite differences of it use common random
  numbers); the map's parameters are not perturbed. ``a_k`` is ``1 / (2 n)`` on the ``n`` pairs whose
  two samples are both ``valid``, 0 on the others (``1 / K`` everywhere with ``invalid_rows="keep"``).
  The forward returns ``y_K`` and the backward is the average of the samples' implicit gradients:
  the pathwise estimator, the exact derivative of ``y_K`` wherever no sample changes minimum, and an
  unbiased estimate of ``grad E_eps y`` wherever ``y`` is continuous (kinks allowed). Where samples
  jump between minima, ``grad E_eps y`` also has a jump term (the jump times the density of the
  perturbations at the jump) that this estimate leaves out; a score-function estimate would include
  it at a variance of order ``Var y / (K sigma^2)`` and without the map's parameters.
  ``LayerResult.grad_variance`` gets the estimate's variance (over pairs) once backward has run.
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass

import torch
from torch import nn

from . import validate
from .safety import WAYPOINT_STEP_M, path_length
from .errors import InvalidInputError
from .grad_mode import own_autograd, usable
from .linalg import spd_solve
from .maps.base import OccupancyMap
from .objective import midpoint_times, path_energy
from .options import PlanOptions, plan_options
from .path import KernelPath
from .loop import sample_path
from .planner import plan
from .problem import as_queries, finish, offset_waypoints, prepare_query
from .result import PlanResult
from .robots.base import Robot, _TranslatingBody

BACKWARDS = ("implicit", "smoothed")  # what the backward differentiates: the module notes
INITIAL_DAMPING = 1e-3  # Levenberg-Marquardt damping of the first step, times the ridge
SOFTPLUS_THRESHOLD = 20.0  # torch.nn.functional.softplus's default: linear beyond it
COARSE, MIN_COARSE_TIMES = 4, 64  # the coarse stage's time grid: every 4th time, when that leaves 64
MAX_DAMPING = 1e12  # times the ridge: a query rejected step after step stops there (not inf: H + inf I fails Cholesky)
SHRINK = 0.1  # the most an accepted step shrinks the damping by (Nielsen: 1/3)
INVALID_ROWS = ("zero", "keep")  # what an invalid row's outputs carry back: nothing, or their gradient


@dataclass
class LayerResult:
    """The output of :class:`PlanningLayer` for ``B`` queries.

    ``waypoints``, ``length``, ``weight`` and ``offset_weight`` carry autograd (see the module notes
    for what the gradient is the gradient of); the rest are plain tensors. With ``backward="smoothed"``
    those four are the ``a_k``-weighted means of the samples' (``length``: of their lengths, not the
    length of the mean path); ``success``, ``max_occupancy``, ``reason`` and ``status`` are the
    verdict of the mean ``waypoints`` (the checks of :func:`torchsgfp.problem.finish`); ``valid``: the
    row has a valid pair of samples; ``converged``: all its samples did; ``energy`` the weighted mean,
    ``gradient_norm`` and ``polish_steps`` the samples' largest; ``planned`` the samples' plans.
    """

    waypoints: torch.Tensor  # (B, K, D) polished path at K fixed times linspace(0, 1, K)
    length: torch.Tensor  # (B,) polyline length of ``waypoints`` (metres for a mobile base)
    weight: torch.Tensor  # (B, M, D) W*: the planner's weights at the stationary point
    offset_weight: torch.Tensor  # (B, M, D) W0: the offset path's weights
    path: KernelPath | None  # the polished path as a module (detached); None for backward="smoothed"
    energy: torch.Tensor  # (B,) E(W*), detached
    gradient_norm: torch.Tensor  # (B,) largest |grad_W E| at W*
    converged: torch.Tensor  # (B,) bool: gradient_norm <= tolerance and the Hessian positive definite
    valid: torch.Tensor  # (B,) bool: converged and success; the rows whose gradients are the module notes'
    polish_steps: torch.Tensor  # (B,) accepted Newton steps
    success: torch.Tensor  # (B,) bool: the polished path's dense check (torchsgfp.problem.finish)
    max_occupancy: torch.Tensor  # (B,) of that dense check
    reason: list[str]  # (B,) "" on success
    status: torch.Tensor  # (B,) long PlanStatus of the polished path (its query's validation, then finish()'s checks)
    planned: PlanResult  # the stochastic planner's result (samples, time, its own path)
    objective: nn.Module | None = None  # E of the module notes for these queries (see energy_function)
    # backward="smoothed" (module notes): the K perturbed samples of each row, their weights a_k, and the
    # variance of the smoothed gradient, filled by backward: {"start": (B, D), "goal": (B, D), "warm_start": (B, K', D)}
    samples: "LayerResult | None" = None  # B K rows, row b's sample k at b K + k; waypoints etc. above are their weighted mean
    sample_weight: torch.Tensor | None = None  # (B, K) a_k
    grad_variance: dict | None = None


class _Objective(nn.Module):
    """``E(W) (B,)`` of the module notes, called through ``torch.func.functional_call`` with the
    path's start, goal and offset weights and the map's parameters substituted."""

    def __init__(self, path: KernelPath, occupancy_map: OccupancyMap, robot: Robot, smoothness: float,
                 ridge: float, num_times: int, barrier: float = 0.0, p_barrier: float = 0.35, width: float = 0.02):
        super().__init__()
        self.path, self.map, self.robot = path, occupancy_map, robot
        self.smoothness, self.ridge, self.num_times = smoothness, ridge, num_times
        self.barrier, self.p_barrier, self.width = barrier, p_barrier, width

    def point_cost(self, occupancy: torch.Tensor) -> torch.Tensor:
        """``c(p)`` of the module notes, elementwise (twice differentiable)."""
        excess = torch.nn.functional.softplus((occupancy - self.p_barrier) / self.width)
        return occupancy + self.barrier * self.width * excess

    def forward(self, weight: torch.Tensor) -> torch.Tensor:
        energy = path_energy(self.path, self.map, self.robot, self.smoothness, self.num_times, weight=weight,
                             cost=self.point_cost)
        return energy + 0.5 * self.ridge * weight.square().sum(dim=(1, 2))

    def cost_jet(self, q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The summed body-point cost ``sum_u c(p(x(q, u)))`` at ``q (..., D)`` and its gradient
        ``(..., D)`` and Hessian ``(..., D, D)`` in ``q``, detached. A translating body (``x = q +
        offset``) reads the map's :meth:`~torchsgfp.maps.base.OccupancyMap.occupancy_jet` (closed
        form for a sparse Hilbert map) through ``c``; other robots differentiate by autograd."""
        if isinstance(self.robot, _TranslatingBody):
            p, grad, hess = self.map.occupancy_jet(self.robot(q))  # (..., U), (..., U, d), (..., U, d, d)
            z = (p - self.p_barrier) / self.width
            linear = z > SOFTPLUS_THRESHOLD  # where softplus returns z itself: slope 1, no curvature
            s = torch.where(linear, 1.0, torch.sigmoid(z))
            slope = (1 + self.barrier * s)[..., None]  # c'(p), c''(p)
            bend = torch.where(linear, 0.0, self.barrier / self.width * s * (1 - s))[..., None, None]
            hess = bend * grad[..., :, None] * grad[..., None, :] + slope[..., None] * hess
            return self.point_cost(p).sum(-1), (slope * grad).sum(-2), hess.sum(-3)
        with torch.enable_grad():
            q = q.detach().requires_grad_(True)
            cost = self.point_cost(self.map.occupancy(self.robot(q))).sum(-1)
            (grad,) = torch.autograd.grad(cost.sum(), q, create_graph=True)
            D = q.shape[-1]
            rows = [torch.autograd.grad(grad[..., k].sum(), q, retain_graph=k + 1 < D)[0] for k in range(D)]
        return cost.detach(), grad.detach(), torch.stack(rows, -2).detach()

    def hessian(self, overrides: dict, weight: torch.Tensor) -> torch.Tensor:
        """Exact ``d^2 E / dW^2`` per query, ``(B, M D, M D)`` (index ``m * D + d``; :meth:`_Along.terms`)."""
        return _Along(self, overrides).terms(weight)[2]


    def pullback(self, overrides: dict, weight: torch.Tensor, v: torch.Tensor, need: dict,
                 curvature: torch.Tensor) -> dict:
        """``d(v . grad_W E)/dtheta`` at ``weight (B, M, D)`` for ``v (B, M, D)``: a dict over the
        ``overrides`` keys whose ``need`` is true (``path.start``, ``path.goal``, ``path.offset_weight``
        and ``map.<name>``; a map parameter the map does not use gets None), detached; ``curvature``:
        ``H_c (B, T, D, D)`` at ``weight`` (:meth:`_Along.terms`).

        With ``u(t) = psi(t) v`` and ``q(t) = xi(t)`` (:class:`_Along`): ``v . grad_W E = 1/T sum_t
        u . g_c(q) + lambda / T sum_t (psi' v) . xi' + rho v . W``, so its derivative in ``xi(t)`` is
        ``a = H_c(q) u / T``, in ``xi'(t)`` it is ``b = lambda psi' v / T``, and the line and offset
        carry these to the start (``(1 - t) a - b``), goal (``t a + b``) and ``W0`` (``psi^T a +
        psi'^T b``) in closed form; the map's parameters see ``1/T sum_t u . g_c(q)`` at fixed ``q``,
        by autograd through the map alone (first derivative of its ``q``-gradient)."""
        along = _Along(self, overrides)
        B = weight.shape[0]
        out = {}
        with torch.no_grad():
            q, _ = along.configurations(weight)
            T = q.shape[1]
            psi, dpsi = (x.expand(B, -1, -1) for x in (along.psi, along.dpsi))
            u = psi @ v  # (B, T, D)
            if any(need.get(k) for k in ("path.start", "path.goal", "path.offset_weight")):
                a = (curvature @ u.unsqueeze(-1)).squeeze(-1) / T
                b = self.smoothness / T * (dpsi @ v)
                t = midpoint_times(T, q).view(1, -1, 1)
                sa, sb = a.sum(1), b.sum(1)
                out["path.start"], out["path.goal"] = sa - (t * a).sum(1) - sb, (t * a).sum(1) + sb
                out["path.offset_weight"] = psi.transpose(1, 2) @ a + dpsi.transpose(1, 2) @ b
        wanted = [k for k in overrides if k.startswith("map.") and need.get(k)]
        if wanted:
            leaves = {k[len("map."):]: overrides[k].detach().requires_grad_(True) for k in wanted}
            with torch.enable_grad():
                x = q.detach().requires_grad_(True)
                occupancy = torch.func.functional_call(self.map, leaves, (self.robot(x),), strict=False)
                (g,) = torch.autograd.grad(self.point_cost(occupancy).sum(), x, create_graph=True)
                grads = torch.autograd.grad((g * u).sum() / T, list(leaves.values()), allow_unused=True)
            out.update(zip(wanted, grads))
        return out

class _Along:
    """What ``E`` of an :class:`_Objective`'s queries keeps fixed while ``W`` moves, for the polish.

    ``xi = line + psi (W0 + W)`` with ``psi (T, M)`` (or ``(B, T, M)`` for paths of several
    scales) the path's features at the fixed times, the boundary correction folded in, and
    ``psi'`` its time derivative: both are evaluated once, as is the part of the Hessian that does
    not depend on ``W`` (dynamics and ridge). Everything is detached (``overrides``: ``functional_call`` keys of
    :class:`_Objective` to substitute); :meth:`rows` selects queries without evaluating anything.
    ``rows (R,)`` and ``scale``: those queries alone, all of that feature scale, on its own ``M_s``
    weights (the others are padding with zero features: their only term is the ridge, zero at 0).
    """

    def __init__(self, objective: _Objective, overrides: dict | None = None, num_times: int | None = None,
                 rows: torch.Tensor | None = None, scale: int | None = None, *, parts: tuple | None = None):
        self.objective = objective
        if parts is not None:
            self.line, self.slope, self.offset, self.psi, self.dpsi, self.fixed = parts
            return
        values = {k[len("path."):]: v.detach() for k, v in overrides.items() if k.startswith("path.")}
        path = objective.path
        start, goal = values.get("start", path.start), values.get("goal", path.goal)
        self.offset = values.get("offset_weight", path.offset_weight)
        if rows is not None:  # queries ``rows`` alone, all of feature scale ``scale``: its own M_s weights
            start, goal, self.offset = start[rows], goal[rows], self.offset[rows, :path.feature_maps[scale].num_features]
        t = midpoint_times(num_times or objective.num_times, start)
        with torch.no_grad():
            self.psi, self.dpsi = (path.basis(t, order, rows=rows, boundary=True, scale=scale)[..., :self.offset.shape[1]]
                                   for order in (0, 1))
            self.slope = (goal - start).unsqueeze(1)  # (B, 1, D): the line's velocity
            self.line = start.unsqueeze(1) + t.view(-1, 1) * self.slope  # (B, T, D)
            B, T, D = self.line.shape
            dpsi = self.dpsi.expand(B, -1, -1)
            gram = dpsi.transpose(1, 2) @ dpsi  # (B, M, M)
            M = gram.shape[-1]
            eye = torch.eye(D, dtype=start.dtype, device=start.device)
            dyn = objective.smoothness / T * gram[:, :, None, :, None] * eye[:, None, :]
            self.fixed = dyn.reshape(B, M * D, M * D) + objective.ridge * torch.eye(
                M * D, dtype=start.dtype, device=start.device)

    def rows(self, index: torch.Tensor) -> "_Along":
        """The same for queries ``index (R,)`` alone."""
        per = [x[index] for x in (self.line, self.slope, self.offset)]
        basis = [x if x.ndim == 2 else x[index] for x in (self.psi, self.dpsi)]
        return _Along(self.objective, parts=(*per, *basis, self.fixed[index]))

    def configurations(self, weight: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``xi(t) (R, T, D)`` and ``xi'(t) (R, T, D)`` at the fixed times for weights ``W (R, M, D)``."""
        total = self.offset + weight
        return self.line + self.psi @ total, self.slope + self.dpsi @ total

    def _energy(self, cost, velocity, weight):
        o = self.objective
        energy = cost.mean(-1) + o.smoothness * (0.5 * velocity.square().sum(-1).mean(-1))
        return energy + 0.5 * o.ridge * weight.square().sum(dim=(1, 2))

    def terms(self, weight: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """``E (R,)``, ``grad_W E (R, M, D)``, the exact ``d^2 E / dW^2 (R, M D, M D)`` (index
        ``m * D + d``) and ``H_c (R, T, D, D)`` at ``weight (R, M, D)``, from one
        :meth:`_Objective.cost_jet` along the path.

        ``xi`` is linear in ``W`` (``dxi(t)/dW = psi(t)``), so ``grad_W E = 1/T sum_t psi(t) g_c(q_t)
        + lambda / T psi'^T xi' + rho W`` and the obstacle term's Hessian is ``1/T sum_t psi(t)
        psi(t)^T (x) H_c(q_t)`` with ``g_c``, ``H_c`` the configuration-space gradient and Hessian of
        the summed body-point cost at ``q_t = xi(t)``; the dynamics term gives ``lambda / T psi'^T
        psi' (x) I``.
        """
        o, w = self.objective, weight.detach()
        with torch.no_grad():
            q, velocity = self.configurations(w)
            cost, gc, hc = o.cost_jet(q)  # (R, T), (R, T, D), (R, T, D, D)
            R, T, D = q.shape
            psi, dpsi = (x.expand(R, -1, -1) for x in (self.psi, self.dpsi))
            M = psi.shape[-1]
            grad = (psi.transpose(1, 2) @ gc + o.smoothness * dpsi.transpose(1, 2) @ velocity) / T + o.ridge * w
            # obs[b, m, d, n, e] = 1/T sum_t psi[b,t,m] psi[b,t,n] hc[b,t,d,e], as one batched matrix product
            # (a three-operand einsum forms the (B, T, M, M, D, D) product first: ten times slower)
            weighted = (psi[..., :, None, None] * hc[:, :, None]).reshape(R, T, M * D * D)
            obs = (weighted.transpose(1, 2) @ psi).reshape(R, M, D, D, M).permute(0, 1, 2, 4, 3) / T
            return self._energy(cost, velocity, w), grad, obs.reshape(R, M * D, M * D) + self.fixed, hc


class _ImplicitStationary(torch.autograd.Function):
    """Identity on ``W*`` forward; backward ``dL/dtheta = -v^T d(grad_W E)/dtheta``, ``H v = dL/dW*``.

    ``groups``: the polish's ``(rows, M_s)`` per feature scale (``rows`` None: all), ``hessians`` its
    exact Hessians at ``W*`` on those weights and ``curvature`` their ``H_c (B, T, D, D)``
    (:meth:`PlanningLayer._polish`), so the backward evaluates no map for the path's inputs; a padding
    weight's Hessian is the ridge."""

    @staticmethod
    def forward(ctx, objective: _Objective, names: tuple, groups: list, w_star: torch.Tensor, *tensors: torch.Tensor):
        ctx.objective, ctx.names, ctx.groups = objective, names, groups
        ctx.save_for_backward(w_star, *tensors)
        return w_star.clone()

    @staticmethod
    def backward(ctx, grad_w: torch.Tensor):
        if torch.is_grad_enabled():  # create_graph=True: the engine runs backward with grad mode on
            raise RuntimeError("PlanningLayer's implicit backward is first order: create_graph=True (a second "
                               "derivative through the layer) is not supported")
        w_star, *tensors = ctx.saved_tensors
        n = len(ctx.names)
        theta, curvature, hessians = tensors[:n], tensors[n], tensors[n + 1:]
        need = ctx.needs_input_grad[4:4 + len(theta)]
        objective = ctx.objective
        v = grad_w / objective.ridge  # the padding weights': H = ridge I there
        for (rows, size), h in zip(ctx.groups, hessians):  # h: positive definite at a converged minimum
            index = slice(None) if rows is None else rows
            part = grad_w[index, :size]
            v[index, :size] = spd_solve(h, part.reshape(len(part), -1, 1)).reshape_as(part)
        overrides = dict(zip(ctx.names, (t.detach() for t in theta)))
        out = objective.pullback(overrides, w_star.detach(), v, dict(zip(ctx.names, need)), curvature)
        return (None, None, None, None, *[-out[k] if n and out.get(k) is not None else None
                                          for k, n in zip(ctx.names, need)], None, *[None] * len(hessians))


class _SampleGradient(torch.autograd.Function):
    """Identity on a perturbed input ``x (B K, ...)`` of the smoothed mode; its backward records in
    ``holder[key]`` the variance ``(B, ...)`` of the smoothed gradient that reaches ``x``'s input.

    The gradient reaching sample ``k`` is ``a_k J_k^T v``; each antithetic pair ``j`` with weight
    ``s_j = a_2j + a_2j+1 > 0`` gives the estimate ``e_j = (a_2j J_2j + a_2j+1 J_2j+1)^T v / s_j``, and
    the gradient ``sum_j s_j e_j`` (equal shares ``1 / n``) has variance ``Var_j(e_j) / n`` (NaN for
    ``n < 2``). ``weight (B, K)``: the ``a_k``, filled in by the forward once the samples are known."""

    @staticmethod
    def forward(ctx, x: torch.Tensor, holder: dict, key: str, weight: torch.Tensor):
        ctx.holder, ctx.key, ctx.weight = holder, key, weight
        return x.clone()

    @staticmethod
    def backward(ctx, grad: torch.Tensor):
        B, K = ctx.weight.shape
        share = ctx.weight.view(B, K // 2, 2).sum(-1)  # (B, P)
        g = grad.reshape(B, K // 2, 2, -1).sum(2)  # (B, P, n): each pair's part of the gradient
        used = share > 0
        count = used.sum(-1, keepdim=True)  # (B, 1)
        estimate = torch.where(used[..., None], g / share.clamp(min=torch.finfo(share.dtype).tiny)[..., None], 0)
        centre = g.sum(1, keepdim=True)
        spread = torch.where(used[..., None], estimate - centre, 0).square().sum(1)
        variance = spread / ((count - 1) * count).to(spread)
        variance = torch.where(count >= 2, variance, torch.nan)
        ctx.holder[ctx.key] = variance.view(B, *grad.shape[1:]).detach()
        return grad, None, None, None


class PlanningLayer(nn.Module):
    """Plan ``B`` queries and return a polished path differentiable in its inputs (module notes).

    Args:
        occupancy_map: a twice-differentiable map (e.g. :class:`~torchsgfp.HilbertMap`); registered
            as a submodule, so ``layer.parameters()`` are the map's parameters.
        robot: default as in :func:`torchsgfp.plan`.
        backward: ``"implicit"`` (exact, at the polished stationary point) or ``"smoothed"`` (the
            mean over ``smoothing_samples`` perturbed inputs and its gradient); module notes.
        options: the stochastic planner's :class:`~torchsgfp.PlanOptions` (default
            :meth:`~torchsgfp.PlanOptions.for_robot`); its ``p_safe``, ``smoothness`` (``lambda`` of
            ``E`` too), ``offset``, ``grid_cell`` and ``route_clearance`` also set the polish's.
        ridge: ``rho`` of ``E``, on the planner's weights ``W`` (not on the offset).
        barrier: ``kappa`` of ``E``'s cost (0 for the paper's ``c = p``), from ``p_safe - 0.2``.
        num_times: ``T``, the fixed midpoint grid of ``E``.
        num_waypoints: ``K``, times of the returned ``waypoints`` (``linspace(0, 1, K)``).
        polish_steps: most Newton steps per query.
        tolerance: the polish's stationarity test on ``max |grad_W E|``; default ``eps ** (2/3)`` of
            the dtype (the planner's convergence tolerance is ``options.tolerance``).
        invalid_rows: ``"zero"`` (default): outputs of rows that are not ``valid`` carry no gradient,
            with a warning naming how many; ``"keep"``: they carry the implicit gradient anyway.
        smoothing_sigma: ``sigma`` of ``backward="smoothed"``, configuration units (metres for a base).
        smoothing_samples: ``K`` of ``backward="smoothed"``: an even number, ``K / 2`` antithetic pairs.
        seed: passed to :func:`torchsgfp.plan`; also draws the smoothed mode's perturbations.
        overrides: fields of :class:`~torchsgfp.PlanOptions` to change (``p_safe=0.4``, ...).
    """

    def __init__(self, occupancy_map: OccupancyMap, robot: Robot | None = None, options: PlanOptions | None = None, *,
                 backward: str = "implicit", seed: int = 0, ridge: float = 1.0, barrier: float = 10.0,
                 num_times: int = 512, num_waypoints: int = 256, polish_steps: int = 100,
                 tolerance: float | None = None, invalid_rows: str = "zero", smoothing_sigma: float = 0.05,
                 smoothing_samples: int = 8, **overrides):
        super().__init__()
        if backward not in BACKWARDS:
            raise InvalidInputError(f"backward must be one of {BACKWARDS}, got {backward!r}")
        self.smoothing_sigma = validate.real(smoothing_sigma, "smoothing_sigma", gt=0)
        self.smoothing_samples = validate.integer(smoothing_samples, "smoothing_samples", ge=2)
        if self.smoothing_samples % 2:
            raise InvalidInputError(f"smoothing_samples must be even (antithetic pairs), got {smoothing_samples}")
        if not isinstance(occupancy_map, OccupancyMap):
            raise InvalidInputError(f"occupancy_map must be an OccupancyMap, got {type(occupancy_map).__name__}")
        self.occupancy_map, self.robot, self.backward = occupancy_map, robot, backward
        self.options = plan_options(robot, options, overrides)
        self.seed, self.p_safe, self.offset = seed, self.options.p_safe, self.options.offset
        self.smoothness = self.options.smoothness
        self.ridge = validate.real(ridge, "ridge", gt=0)
        self.barrier = validate.real(barrier, "barrier", ge=0)
        self.num_times = validate.integer(num_times, "num_times", ge=2)
        self.num_waypoints = validate.integer(num_waypoints, "num_waypoints", ge=2)
        self.polish_steps = validate.integer(polish_steps, "polish_steps", ge=0)
        self.tolerance = None if tolerance is None else validate.real(tolerance, "tolerance", gt=0)
        if invalid_rows not in INVALID_ROWS:
            raise InvalidInputError(f"invalid_rows must be one of {INVALID_ROWS}, got {invalid_rows!r}")
        self.invalid_rows = invalid_rows

    def forward(self, start: torch.Tensor, goal: torch.Tensor, warm_start: torch.Tensor | None = None) -> LayerResult:
        """Plan from ``start`` to ``goal`` (``(B, D)`` or ``(D,)``; autograd flows into both).

        ``warm_start (B, K, D)``: offset waypoints from start to goal, e.g. a network's proposal
        (autograd flows into them; path weights ``W`` of a :class:`KernelPath` ``p`` become such
        waypoints through ``p(t, weight=W)``). Without one the offset is the planner's (``offset``),
        its end points tied to ``start`` and ``goal`` and its interior held fixed.
        """
        run = self._forward if self.backward == "implicit" else self._smoothed
        if torch.is_inference_mode_enabled():  # plain tensors out, as the mode promises; the polish's autograd inside
            with torch.inference_mode(False), torch.no_grad():
                return run(usable(start), usable(goal), usable(warm_start))
        return run(start, goal, warm_start)

    def _forward(self, start, goal, warm_start, mask: bool = True) -> LayerResult:
        m = self.occupancy_map
        query = prepare_query(m, _detached(start), _detached(goal), self.robot, self.p_safe)
        start = as_queries(start, query.dof, "start", query.start).expand_as(query.start)
        goal = as_queries(goal, query.dof, "goal", query.goal).expand_as(query.goal)
        waypoints = warm_start
        if waypoints is None:
            route = offset_waypoints(m, query, self.offset, self.options.grid_cell, self.options.route_clearance)[0]
            if route is not None:
                waypoints = torch.cat([start[:, None], route[:, 1:-1], goal[:, None]], 1)
        with torch.no_grad():
            planned = plan(m, query.start, query.goal, query.robot, self.options, seed=self.seed,
                           offset="line" if waypoints is None else waypoints.detach())
        path = planned.path.like(start, goal)  # start, goal (and so W0) keep their graph
        offset = path.offset_weight if waypoints is None else path.offset_weight_for(waypoints)
        objective = _Objective(path, m, query.robot, self.smoothness, self.ridge, self.num_times, self.barrier,
                               self.p_safe - 0.2)
        init = (planned.path.offset_weight + planned.path.weight - offset).detach()
        names, theta = self._inputs(start, goal, offset)
        with own_autograd():
            w_star, stats = self._polish(objective, {k: usable(v.detach()) for k, v in zip(names, theta)}, usable(init))
        w = _ImplicitStationary.apply(objective, names, stats["groups"], w_star, *theta, stats["curvature"],
                                      *stats["hessians"])
        t = torch.linspace(0, 1, self.num_waypoints, dtype=w.dtype, device=w.device)
        waypoints = torch.func.functional_call(path, {"start": start, "goal": goal, "offset_weight": offset},
                                               (t,), {"weight": w})
        return self._result(query, planned, objective, waypoints, w, offset, w_star, stats, mask)

    def _smoothed(self, start, goal, warm_start) -> LayerResult:
        """``backward="smoothed"`` (module notes): :meth:`_forward` on ``K`` perturbed copies of each
        row, their outputs averaged with weights ``a_k``; the averaged path checked as plan() checks."""
        m, K, sigma = self.occupancy_map, self.smoothing_samples, self.smoothing_sigma
        if not isinstance(self.seed, int):
            raise InvalidInputError(f"backward='smoothed' needs one integer seed, got {self.seed!r}")
        query = prepare_query(m, _detached(start), _detached(goal), self.robot, self.p_safe)  # raises as plan() does
        B, D = query.start.shape
        start = as_queries(start, D, "start", query.start).expand_as(query.start)
        goal = as_queries(goal, D, "goal", query.goal).expand_as(query.goal)
        if warm_start is not None and (not isinstance(warm_start, torch.Tensor) or warm_start.ndim != 3
                                       or warm_start.shape[0] != B or warm_start.shape[2] != D):
            raise InvalidInputError(f"warm_start waypoints must be (B={B}, K, D={D}), got "
                                    f"{tuple(warm_start.shape) if isinstance(warm_start, torch.Tensor) else warm_start!r}")
        generator = torch.Generator().manual_seed(self.seed)

        def pairs(*shape):  # (K, *shape): sample 2j is +eps_j, sample 2j + 1 is -eps_j
            eps = torch.randn(K // 2, *shape, generator=generator, dtype=torch.float64)
            return torch.stack([eps, -eps], 1).reshape(K, *shape).to(query.start)

        noise = {"start": pairs(D), "goal": pairs(D)}
        if warm_start is not None:  # its ends move with the start and goal, its interior on its own
            noise["warm_start"] = torch.cat([noise["start"][:, None], pairs(warm_start.shape[1] - 2, D),
                                             noise["goal"][:, None]], 1)
        holder, weight = {}, torch.empty(B, K, dtype=query.start.dtype, device=query.start.device)
        moved = {}
        for key, x in (("start", start), ("goal", goal), ("warm_start", warm_start)):
            if x is not None:
                x = (x[:, None] + sigma * noise[key]).flatten(0, 1)  # (B K, ...)
                moved[key] = _SampleGradient.apply(x, holder, key, weight) if x.requires_grad else x
        r = self._forward(moved["start"], moved["goal"], moved.get("warm_start"), mask=False)
        pair_ok = r.valid.view(B, K // 2, 2).all(-1)  # (B, K / 2): both samples valid
        n = pair_ok.sum(-1, keepdim=True)
        if self.invalid_rows == "keep":
            live = torch.ones(B, K, dtype=torch.bool, device=pair_ok.device)
            weight.fill_(1 / K)
        else:
            live = pair_ok.repeat_interleave(2, -1)
            weight.copy_(torch.where(n > 0, live / (2 * n.clamp(min=1)), 1 / K))
        if self.invalid_rows == "zero" and torch.is_grad_enabled() and r.waypoints.requires_grad:
            dropped, bare = int((~live).sum()), int((n == 0).sum())  # one host read per forward
            if dropped:
                warnings.warn(f"PlanningLayer (smoothed): {dropped} of {B * K} perturbed samples are not in a valid "
                              f"pair and carry no weight; {bare} of {B} rows have no valid pair and carry no gradient "
                              "(invalid_rows='keep' keeps them)", stacklevel=3)

        def mean(x):  # (B K, ...) -> (B, ...): sum_k a_k x_k, nothing of a sample out of ``live`` differentiated
            x = x.view(B, K, *x.shape[1:])
            shape = (B, K) + (1,) * (x.ndim - 2)
            x = torch.where(live.view(shape), x, x.detach())
            return torch.where(weight.view(shape) > 0, x, 0).mul(weight.view(shape)).sum(1)

        waypoints = mean(r.waypoints)
        samples, iterations = r.planned.samples.view(B, K), r.planned.iterations.view(B, K)
        checked = finish(m, query, waypoints.detach(), samples=samples.sum(1), iterations=iterations.amax(1),
                         map_queries=r.planned.map_queries)
        return LayerResult(waypoints=waypoints, length=mean(r.length), weight=mean(r.weight),
                           offset_weight=mean(r.offset_weight), path=None, energy=mean(r.energy).detach(),
                           gradient_norm=r.gradient_norm.view(B, K).amax(1), converged=r.converged.view(B, K).all(1),
                           valid=n[:, 0] > 0, polish_steps=r.polish_steps.view(B, K).amax(1),
                           success=checked.success, max_occupancy=checked.max_occupancy, reason=checked.reason,
                           status=checked.status, planned=r.planned, samples=r, sample_weight=weight,
                           grad_variance=holder)

    # ------------------------------------------------------------------------------------------ pieces
    def _inputs(self, start, goal, offset):
        """Names (as ``functional_call`` keys of :class:`_Objective`) and tensors of ``theta``."""
        names = ["path.start", "path.goal", "path.offset_weight"]
        theta = [start, goal, offset]
        for name, p in self.occupancy_map.named_parameters():
            names.append("map." + name)
            theta.append(p)
        return tuple(names), theta

    def _polish(self, objective: _Objective, fixed: dict, w: torch.Tensor):
        """Newton's method per query from ``w (B, M, D)`` to a stationary point of ``E``: ``(W*, stats)``,
        no autograd. A coarse stage first (``E`` on every :data:`COARSE`-th time, to a looser
        tolerance: a start for the next stage at a fraction of the cost), then ``E`` itself to the
        tolerance (:meth:`_newton`). Queries of each feature scale are polished together on that
        scale's own weights (a batch's longest route does not size every query's Hessian); the
        padding weights are set to zero, their stationary point. The end point's Hessian decides
        positive definiteness (``converged``)."""
        B = w.shape[0]
        tol = self.tolerance or torch.finfo(w.dtype).eps ** (2 / 3)
        path = objective.path
        start_w, w = w, torch.zeros_like(w)
        energy, gnorm = w.new_zeros(B), w.new_zeros(B)
        steps = torch.zeros(B, dtype=torch.long, device=w.device)
        positive = torch.zeros(B, dtype=torch.bool, device=w.device)
        hessians, kept, curvature = [], [], None  # for the backward: (rows, M_s), Hessians, H_c at W*
        groups = [(None, None)] if len(path.feature_maps) == 1 else [
            (torch.nonzero(path.scale == s).flatten(), s) for s in range(len(path.feature_maps))]
        for rows, scale in groups:  # a host read per scale, once per forward
            index = slice(None) if rows is None else rows
            if rows is not None and not len(rows):
                continue
            along = _Along(objective, fixed, None, rows, scale)
            mine, count = start_w[index, :along.offset.shape[1]], torch.zeros_like(steps[index])
            if objective.num_times // COARSE >= MIN_COARSE_TIMES:
                mine, *_ = self._newton(_Along(objective, fixed, objective.num_times // COARSE, rows, scale), mine,
                                        tol ** (1 / 3), count)
            mine, energy[index], grad, hessian, bend = self._newton(along, mine, tol, count)
            curvature = bend.new_empty(B, *bend.shape[1:]) if curvature is None else curvature
            curvature[index] = bend
            w[index, :mine.shape[1]], steps[index] = mine, count
            positive[index] = torch.linalg.cholesky_ex(hessian).info == 0
            kept.append((rows, mine.shape[1]))
            hessians.append(hessian)
            gnorm[index] = grad.abs().amax(dim=(1, 2))
        return w.detach(), dict(energy=energy, gradient_norm=gnorm, steps=steps, converged=(gnorm <= tol) & positive,
                                  groups=kept, hessians=hessians, curvature=curvature)

    def _newton(self, along: "_Along", w: torch.Tensor, tol: float, steps: torch.Tensor):
        """Levenberg-Marquardt per query from ``w (B, M, D)`` until ``max |grad_W E| <= tol``: ``W``,
        ``E (B,)``, ``grad_W E``, the Hessian and ``H_c`` (:meth:`_Along.terms`) there; accepted steps are
        added to ``steps (B,)``.

        A step costs one :meth:`_Along.terms` (energy, gradient and exact Hessian) at the trial points
        of the queries still polishing: the energy decides acceptance, and an accepted trial's
        gradient and Hessian are the next step's (far from the solution, rejections are rare enough
        that an energy-only trial saves less than it costs); the damping follows Nielsen's rule from how well the quadratic
        model predicted the decrease. A query leaves as soon as it is stationary (the others' steps
        cost it nothing); a query whose trial was rejected keeps its Hessian. The damped system is
        solved by Cholesky, an indefinite query's curvature shifted by its least eigenvalue."""
        B = w.shape[0]
        slack = 100 * torch.finfo(w.dtype).eps
        damping = torch.full((B,), self.ridge * INITIAL_DAMPING, dtype=w.dtype, device=w.device)
        growth = torch.full_like(damping, 2.0)
        energy, grad, hessian, curvature = along.terms(w)
        w, active, sub = w.clone(), torch.arange(B, device=w.device), along
        for _ in range(self.polish_steps):
            still = grad[active].abs().amax(dim=(1, 2)) > tol
            if not bool(still.all()):  # a host read per step, as the loop's own stopping test
                active, sub = active[still], None
            if len(active) == 0:
                break
            if sub is None:  # the queries still polishing
                sub = along.rows(active)
            h, g, mu, e = hessian[active], grad[active], damping[active], energy[active]
            delta = _damped_newton(h, g, mu)
            e_new, g_new, h_new, c_new = sub.terms(w[active] + delta)
            flat = delta.reshape(len(active), -1, 1)
            predicted = -(g.reshape_as(flat) + 0.5 * h @ flat).mT @ flat  # the quadratic model's decrease
            gain = (e - e_new) / predicted.view(-1).clamp(min=torch.finfo(w.dtype).tiny)
            accept = e_new <= e + slack * (1 + e.abs())
            a3 = accept.view(-1, 1, 1)
            w[active] = torch.where(a3, w[active] + delta, w[active])
            grad[active] = torch.where(a3, g_new, g)
            hessian[active] = torch.where(a3, h_new, h)
            curvature[active] = torch.where(accept.view(-1, 1, 1, 1), c_new, curvature[active])
            energy[active] = torch.where(accept, e_new, e)
            # Nielsen's update: shrink the damping by how well the model predicted the step, grow it
            # geometrically (by 2, 4, 8, ...) over consecutive rejections
            shrink = (1 - (2 * gain.clamp(max=1) - 1).pow(3)).clamp(min=SHRINK)
            damping[active] = torch.where(accept, mu * shrink, mu * growth[active]).clamp(
                min=self.ridge * 1e-6, max=self.ridge * MAX_DAMPING)
            growth[active] = torch.where(accept, 2.0, growth[active] * 2)
            steps[active] += accept.long()
        return w, energy, grad, hessian, curvature

    def _result(self, query, planned, objective, waypoints, w, offset, w_star, stats, mask=True) -> LayerResult:
        polished = objective.path.like(query.start, query.goal)
        with torch.no_grad():
            polished.offset_weight.copy_(offset.detach())
            polished.weight.copy_(w_star)
            polished.fix_boundary()
            # finish()'s waypoints, read as plan() reads its own (its certificate covers the sweep between)
            dense = sample_path(polished, query.robot, WAYPOINT_STEP_M, base=self.options.min_waypoints)
        checked = finish(self.occupancy_map, query, dense, samples=planned.samples, iterations=planned.iterations,
                         map_queries=planned.map_queries, path=polished)
        valid = stats["converged"] & checked.success.to(stats["converged"].device)
        if mask and self.invalid_rows == "zero" and torch.is_grad_enabled() and waypoints.requires_grad:
            masked = int((~valid).sum())  # one host read per forward, outside any loop
            if masked:
                warnings.warn(f"PlanningLayer: {masked} of {len(valid)} rows are not valid (not converged, not "
                              "safe or the Hessian not positive definite); their outputs carry no gradient "
                              "(invalid_rows='keep' keeps it)", stacklevel=3)
                waypoints, w = _masked(waypoints, valid), _masked(w, valid)
        return LayerResult(waypoints=waypoints, length=path_length(waypoints), weight=w, offset_weight=offset,
                           path=polished, energy=stats["energy"], gradient_norm=stats["gradient_norm"],
                           converged=stats["converged"], valid=valid, polish_steps=stats["steps"],
                           success=checked.success, max_occupancy=checked.max_occupancy, reason=checked.reason,
                           status=checked.status,
                           planned=planned, objective=objective)


def energy_function(result: LayerResult):
    """``E`` of the module notes for ``result``'s queries as a pure function, for ``torch.func``.

    Returns ``(energy, params)``: ``energy(params, weight)`` -> ``(B,)`` with ``weight (B, M, D)`` the
    planner's weights (``result.weight`` is the polished ``W*``) and ``params`` a dict of tensors: the
    path's ``"path.start" (B, D)``, ``"path.goal" (B, D)``, ``"path.offset_weight" (B, M, D)`` and the
    map's parameters under ``"map.<name>"`` (detached copies of the current values). Every entry may
    be replaced, so ``torch.func.grad``, ``jacrev``, ``jvp`` and ``vmap`` (over a leading query axis
    of one-row params and weights) apply to it; ``grad`` of ``energy(...).sum()`` in ``weight`` is
    zero at a converged ``W*``. The planner itself is not traceable by ``torch.func`` (data-dependent
    stopping, random samples): this is the layer's differentiable part.
    """
    objective = result.objective
    if objective is None:
        raise InvalidInputError("result carries no objective (not a PlanningLayer result)")
    params = {"path.start": result.path.start.detach(), "path.goal": result.path.goal.detach(),
              "path.offset_weight": result.offset_weight.detach()}
    params.update({"map." + k: v.detach() for k, v in objective.map.named_parameters()})

    def energy(values: dict, weight: torch.Tensor) -> torch.Tensor:
        return torch.func.functional_call(objective, values, (weight,), strict=False)
    return energy, params


def _damped_newton(h: torch.Tensor, grad: torch.Tensor, damping: torch.Tensor) -> torch.Tensor:
    """The step ``-(H + mu I)^-1 g`` of each query: ``h (R, M D, M D)``, ``grad (R, M, D)``, ``damping
    (R,)`` -> ``(R, M, D)``. ``mu`` is ``damping``, plus 1.5 times ``-lambda_min(H)`` for a query whose
    damped ``H`` is not positive definite (found by a failed Cholesky factorisation)."""
    eye = torch.eye(h.shape[-1], dtype=h.dtype, device=h.device)
    chol, info = torch.linalg.cholesky_ex(h + damping.view(-1, 1, 1) * eye)
    bad = torch.nonzero(info).flatten()  # a host read per step: the rare indefinite queries
    if len(bad):
        least = torch.linalg.eigvalsh(h[bad])[:, 0]
        shift = (-least).clamp(min=0) * 1.5 + damping[bad]
        chol[bad] = torch.linalg.cholesky(h[bad] + shift.view(-1, 1, 1) * eye)
    return -torch.cholesky_solve(grad.reshape(grad.shape[0], -1, 1), chol).reshape_as(grad)


def _masked(x: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """``x (B, ...)`` with the rows where ``valid (B,)`` is false detached (the same values, no gradient)."""
    return torch.where(valid.view(-1, *[1] * (x.ndim - 1)), x, x.detach())


def _detached(x):
    return x.detach() if isinstance(x, torch.Tensor) else x


__all__ = ["PlanningLayer", "LayerResult", "energy_function"]
