"""Inverse kinematics for :class:`~torchsgfp.robots.URDFRobot`: batched damped least squares.

Used to pose arms for experiments and tests ("the hand 10 cm above the table, pointing down"):
a point fixed in one moving body reaches a target position, and optionally one axis of that body
a target direction.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch

from ..errors import InvalidInputError
from ..linalg import spd_solve
from .urdf import URDFRobot


@dataclass
class IKResult:
    """``q (B, D)`` joint values (radians / metres) and per-query ``position_error (B,)`` metres and
    ``axis_error (B,)`` (``|axis - target axis|``, 0 when no axis was asked for)."""

    q: torch.Tensor
    position_error: torch.Tensor
    axis_error: torch.Tensor


def _residual(robot: URDFRobot, q, body, point, target, axis, direction, axis_weight):
    pose = robot.joint_poses(q)[:, body]  # (B, 3, 4)
    p = (pose[..., :3] @ point.unsqueeze(-1)).squeeze(-1) + pose[..., 3]
    parts = [p - target]
    if direction is not None:
        parts.append(axis_weight * ((pose[..., :3] @ axis.unsqueeze(-1)).squeeze(-1) - direction))
    return torch.cat(parts, -1)  # (B, 3) or (B, 6)


def solve_ik(robot: URDFRobot, target, q0, *, point=(0.0, 0.0, 0.0), body: int = -1, axis=(0.0, 0.0, 1.0),
             direction=None, free=None, axis_weight: float = 0.3, damping: float = 1e-3, iterations: int = 100,
             margin: float = 0.05) -> IKResult:
    """Move ``point`` of a moving body to ``target`` (and its ``axis`` to ``direction``) from ``q0``.

    Args:
        robot: the arm.
        target: ``(3,)`` or ``(B, 3)`` world position, metres.
        q0: ``(D,)`` or ``(B, D)`` initial configurations; the answer stays on their branch.
        point: ``(3,)`` in the body's frame (metres), e.g. the fingertips' midpoint.
        body: which moving body, as an index into ``robot.joint_names`` (default the last).
        axis, direction: a unit axis of the body's frame and the world direction it should take
            (``None``: position only).
        free: ``(D,)`` bool, joints the solver may move (default all); the others keep ``q0``.
        axis_weight: metres of position error one unit of axis error weighs as.
        damping: Levenberg-Marquardt damping of ``(J^T J + damping I) dq = -J^T e``.
        iterations: Gauss-Newton steps (no early stop: the result is a fixed function of the inputs).
        margin: the answer keeps this far inside the joint limits (radians / metres).

    Returns:
        :class:`IKResult`, in ``q0``'s dtype and device.
    """
    if not isinstance(robot, URDFRobot):
        raise InvalidInputError(f"solve_ik needs a URDFRobot, got {type(robot).__name__}")
    q = torch.atleast_2d(torch.as_tensor(q0)).clone()
    if not q.is_floating_point() or q.shape[-1] != robot.dof:
        raise InvalidInputError(f"q0 must be floating (D,) or (B, D) with D = {robot.dof}, got {tuple(q.shape)}")
    like = dict(dtype=q.dtype, device=q.device)
    target = torch.as_tensor(target, **like).expand(q.shape[0], 3)
    point = torch.as_tensor(point, **like)
    axis = torch.as_tensor(axis, **like)
    direction = None if direction is None else torch.as_tensor(direction, **like).expand(q.shape[0], 3)
    mask = torch.ones(robot.dof, dtype=torch.bool, device=q.device) if free is None else \
        torch.as_tensor(free, dtype=torch.bool, device=q.device)
    lo, hi = robot.joint_limits.to(**like)
    lo, hi = lo + margin, hi - margin
    eye = torch.eye(int(mask.sum()), **like)
    for _ in range(iterations):
        x = q.detach().requires_grad_()
        e = _residual(robot, x, body, point, target, axis, direction, axis_weight)  # (B, R)
        rows = [torch.autograd.grad(e[:, r].sum(), x, retain_graph=r < e.shape[1] - 1)[0] for r in range(e.shape[1])]
        J = torch.stack(rows, 1)[..., mask]  # (B, R, F)
        jt = J.transpose(1, 2)
        step = spd_solve(jt @ J + damping * eye, -(jt @ e.detach().unsqueeze(-1))).squeeze(-1)
        q = q.detach().clone()
        q[:, mask] = torch.minimum(torch.maximum(q[:, mask] + step, lo[mask]), hi[mask])
    with torch.no_grad():
        e = _residual(robot, q, body, point, target, axis, direction, 1.0)
    axis_error = e[:, 3:].norm(dim=-1) if direction is not None else e.new_zeros(q.shape[0])
    return IKResult(q, e[:, :3].norm(dim=-1), axis_error)


__all__ = ["solve_ik", "IKResult"]
