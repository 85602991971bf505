"""The objective ``U = U_obs + lambda U_dyn`` as per-sample surrogates for autograd.

For a time sample ``t_i`` and body point ``u`` the paper's functional gradient is
``J(t_i, u)^T grad_x c(x(xi(t_i), u)) - lambda xi''(t_i)`` with ``c`` the occupancy. Autograd of
:func:`surrogate_cost` with respect to the path weights gives exactly that gradient times
``phi(t_i)``: the occupancy term differentiates through the robot and the map, and the dynamics
term is ``-xi''(t_i) . xi(t_i)`` with ``xi''`` held fixed (split evenly over the ``U`` body points,
so that each (time, body point) pair is one sample that can be accepted or rejected on its own).
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch
from torch import nn

from .maps.base import OccupancyMap
from .robots.base import Robot
from .safety.limits import limit_excess


@dataclass
class Samples:
    """One mini-batch: ``cost (B, N, U)``, ``occupancy (B, N, U)``, workspace ``points (B, N, U, d)``."""

    cost: torch.Tensor
    occupancy: torch.Tensor
    points: torch.Tensor


def surrogate_cost(path: nn.Module, occupancy_map: OccupancyMap, robot: Robot, t: torch.Tensor,
                   smoothness: float, limit_weight: float = 100.0, rows: torch.Tensor | None = None,
                   weight: torch.Tensor | None = None, collision_weight: float = 100.0,
                   scale: int | None = None) -> Samples:
    """Per-sample surrogate costs at times ``t (R, N)`` for paths with ``forward(t, order, rows=, weight=)``.

    Robots with joint limits add ``limit_weight * |excess|^2``, pushing the path back inside them;
    robots that can collide with themselves add ``collision_weight * depth^2`` of their deepest
    self-penetration. ``rows`` (long ``(R,)``) keeps only those paths (default all, ``R = B``);
    ``weight`` ``(R, M, D)`` evaluates the paths with these weights (see :meth:`KernelPath.forward`),
    so that gradients can be taken with respect to them alone; ``scale``, when given, is passed on
    (:meth:`KernelPath.forward`: every path of ``rows`` has that feature scale).
    """
    known = {} if scale is None else {"scale": scale}  # only paths with scales take the hint
    q = path(t, rows=rows, weight=weight, **known)  # (R, N, D)
    with torch.no_grad():  # held fixed: no graph for it
        accel = path(t, 2, rows=rows, weight=weight, **known)
    points = robot(q)  # (R, N, U, d)
    occupancy = occupancy_map.occupancy(points)  # (R, N, U)
    per_sample = -smoothness * (accel * q).sum(-1, keepdim=True)
    if robot.joint_limits is not None:
        per_sample = per_sample + limit_weight * limit_excess(q, robot.joint_limits).square().sum(-1, keepdim=True)
    depth = robot.self_collision(q)
    if depth is not None:
        per_sample = per_sample + collision_weight * depth.square().unsqueeze(-1)
    return Samples(occupancy + per_sample / points.shape[-2], occupancy, points)


def midpoint_times(num: int, like: torch.Tensor) -> torch.Tensor:
    """The ``num`` midpoints ``(k + 1/2) / num`` of a uniform grid on ``[0, 1]``, ``(num,)`` like ``like``."""
    return (torch.arange(num, dtype=like.dtype, device=like.device) + 0.5) / num


def dynamics_energy(path: nn.Module, num: int = 512) -> torch.Tensor:
    """``U_dyn = 1/2 int |xi'(t)|^2 dt`` per path, ``(B,)`` (midpoint rule on ``num`` points)."""
    with torch.no_grad():
        return 0.5 * path.velocity(midpoint_times(num, path.start)).square().sum(-1).mean(-1)


def path_energy(path: nn.Module, occupancy_map: OccupancyMap, robot: Robot, smoothness: float,
                num_times: int = 512, weight: torch.Tensor | None = None,
                cost: Callable[[torch.Tensor], torch.Tensor] | None = None) -> torch.Tensor:
    """The true objective ``U = U_obs + lambda U_dyn`` of each path, ``(B,)``, differentiable.

    ``U_obs = int_0^1 sum_u p(x(xi(t), u)) dt`` (occupancy summed over the ``U`` body points) and
    ``U_dyn = 1/2 int_0^1 |xi'(t)|^2 dt`` (configuration units squared per unit path time), both by
    the midpoint rule on ``num_times`` fixed times (:func:`midpoint_times`); ``lambda = smoothness``.
    ``path`` is a :class:`~torchsgfp.KernelPath` (or any module with ``forward(t, order, weight=)``);
    ``weight (B, M, D)`` evaluates it with those weights instead of its own (a functional call).
    ``cost`` maps occupancy to the per-point obstacle cost (elementwise; default the occupancy
    itself, the paper's ``c = p``). Autograd flows to the path's weights, its start and goal, the map's parameters and ``weight``.
    No side effects: nothing is written to ``.grad``.
    """
    t = midpoint_times(num_times, path.start)
    q = path(t, weight=weight)  # (B, T, D)
    occupancy = occupancy_map.occupancy(robot(q))  # (B, T, U)
    u_obs = (occupancy if cost is None else cost(occupancy)).sum(-1).mean(-1)
    u_dyn = 0.5 * path(t, order=1, weight=weight).square().sum(-1).mean(-1)
    return u_obs + smoothness * u_dyn
