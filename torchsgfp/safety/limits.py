"""Joint limits: how far configurations leave them, and the clamp of paths that leave them by a hair."""
from __future__ import annotations

import torch

LIMIT_TOLERANCE = 1e-3  # rad or m: waypoints leaving a joint limit by at most this are clamped onto it
LIMIT_SLACK = 1e-9  # rad or m: a start, goal or sampled configuration may leave a limit by this (rounding)


def limit_excess(q: torch.Tensor, joint_limits: torch.Tensor | None) -> torch.Tensor:
    """How far configurations ``q (..., D)`` lie outside ``joint_limits (2, D)``, per joint ``(..., D)``."""
    if joint_limits is None:
        return torch.zeros_like(q)
    lo, hi = joint_limits.to(q)
    return (q - hi).clamp(min=0) + (lo - q).clamp(min=0)


def clamp_to_limits(waypoints: torch.Tensor, joint_limits: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor]:
    """``waypoints (B, K, D)`` with the paths that leave ``joint_limits (2, D)`` by at most
    :data:`LIMIT_TOLERANCE` clamped onto them, and which paths were clamped ``(B,)`` bool; paths
    that leave them by more (or hold NaN) are returned unchanged."""
    if joint_limits is None:
        return waypoints, torch.zeros(waypoints.shape[0], dtype=torch.bool, device=waypoints.device)
    excess = limit_excess(waypoints, joint_limits).amax(dim=(1, 2))
    near = (excess > 0) & (excess <= LIMIT_TOLERANCE)
    if not bool(near.any()):
        return waypoints, near
    lo, hi = joint_limits.to(waypoints)
    return torch.where(near.view(-1, 1, 1), torch.minimum(torch.maximum(waypoints, lo), hi), waypoints), near


__all__ = ["limit_excess", "clamp_to_limits", "LIMIT_TOLERANCE", "LIMIT_SLACK"]
