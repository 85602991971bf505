"""How much a planar path wiggles: turning against a smoothed copy, and curvature sign changes.

Both figures are read along arc length, on the path's position (its first two coordinates):

- :func:`turning_ratio`: the total turning ``int |dtheta|`` of the path's heading, over that of the
  same path averaged over a ``window`` (3 m) of arc length. A path that follows its route's shape
  scores near 1; one that oscillates about it scores higher.
- :func:`sign_changes_per_10m`: how often the curvature, averaged over ``window`` (0.5 m), changes
  sign where its magnitude exceeds ``threshold`` (0.05 per metre), per 10 m of path.
"""
from __future__ import annotations

import torch

from .path import resample_by_arc_length

STEP_M = 0.02  # metres between the resampled points


def _resampled(waypoints: torch.Tensor) -> torch.Tensor:
    """``(K, >=2)`` waypoints -> ``(n, 2)`` positions every :data:`STEP_M` of arc length (float64)."""
    xy = waypoints[..., :2].detach().double().reshape(-1, waypoints.shape[-1])[:, :2]
    length = float((xy[1:] - xy[:-1]).norm(dim=-1).sum())
    n = max(3, int(length / STEP_M) + 1)
    return resample_by_arc_length(xy.unsqueeze(0), n)[0]


def _moving_average(x: torch.Tensor, points: int) -> torch.Tensor:
    """Centred moving average of ``x (n, c)`` over ``points`` samples, the window shrunk at the ends."""
    if points <= 1:
        return x
    c = torch.cat([x.new_zeros(1, x.shape[1]), x.cumsum(0)])
    i = torch.arange(len(x), device=x.device)
    lo, hi = (i - points // 2).clamp(min=0), (i + points // 2 + 1).clamp(max=len(x))
    return (c[hi] - c[lo]) / (hi - lo).unsqueeze(-1).to(x)


def _headings(xy: torch.Tensor) -> torch.Tensor:
    """Unwrapped heading (rad) of each segment of ``xy (n, 2)``: ``(n - 1,)``."""
    d = xy[1:] - xy[:-1]
    theta = torch.atan2(d[:, 1], d[:, 0])
    jump = torch.remainder(theta[1:] - theta[:-1] + torch.pi, 2 * torch.pi) - torch.pi
    return torch.cat([theta[:1], theta[:1] + jump.cumsum(0)])


def total_turning(xy: torch.Tensor) -> float:
    """``int |dtheta|`` along ``xy (n, 2)``, radians."""
    return float(_headings(xy).diff().abs().sum()) if len(xy) > 2 else 0.0


def turning_ratio(waypoints: torch.Tensor, window: float = 3.0) -> float:
    """Total turning of ``waypoints (K, D)`` over that of the same path averaged over ``window`` metres."""
    xy = _resampled(waypoints)
    smooth = _moving_average(xy, round(window / STEP_M))
    base = total_turning(smooth)
    return total_turning(xy) / base if base > 1e-9 else float("inf") if total_turning(xy) > 1e-6 else 1.0


def sign_changes_per_10m(waypoints: torch.Tensor, window: float = 0.5, threshold: float = 0.05) -> float:
    """Sign changes of the curvature averaged over ``window`` metres, counted where it exceeds
    ``threshold`` (1/m), per 10 m of the path ``waypoints (K, D)``."""
    xy = _resampled(waypoints)
    length = float((xy[1:] - xy[:-1]).norm(dim=-1).sum())
    if length < STEP_M * 3:
        return 0.0
    curvature = _headings(xy).diff() / STEP_M  # (n - 2,) 1/m
    curvature = _moving_average(curvature.unsqueeze(-1), round(window / STEP_M))[:, 0]
    signs = torch.sign(curvature[curvature.abs() > threshold])
    return float((signs[1:] != signs[:-1]).sum()) * 10.0 / length


__all__ = ["turning_ratio", "sign_changes_per_10m", "total_turning"]
