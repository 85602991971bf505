"""What a planner returns."""
from __future__ import annotations

from dataclasses import dataclass, field

import torch
from torch import nn


@dataclass
class PlanResult:
    """The outcome of planning ``B`` queries at once (every planner in torchsgfp returns one).

    Tensors lead with the batch dimension ``B``. ``success[b]`` is true only when the dense check
    of path ``b`` (every body point, no body point moving more than 1 cm between checks) stays at
    or under ``p_safe``; otherwise ``reason[b]`` says why not.
    """

    success: torch.Tensor  # (B,) bool
    path: nn.Module | None  # the optimised path module (None for waypoint planners)
    waypoints: torch.Tensor  # (B, K, D) configurations from start to goal (no body point moves > 5 cm between
    #                          two; shorter paths padded with their goal); success checks the polyline at 1 cm
    max_occupancy: torch.Tensor  # (B,) over every body point at the waypoints (<= 5 cm apart); success needs the certificate too
    length: torch.Tensor  # (B,) configuration-space length (metres for a mobile base)
    samples: torch.Tensor  # (B,) time samples drawn (validity checks for sampling planners)
    map_queries: int  # occupancy queries made, dense checks included
    iterations: torch.Tensor  # (B,) iterations run until each query converged
    time_s: float  # wall time of the whole call, seconds
    p_safe: float
    reason: list[str] = field(default_factory=list)  # (B,) "" on success
    history: torch.Tensor | None = None  # (n, B) max occupancy of each path after each check
    accepted: list[torch.Tensor] = field(default_factory=list)  # (B,) of (n_b, d) accepted sample points
    rejected: list[torch.Tensor] = field(default_factory=list)  # (B,) of (n_b, d) rejected sample points

    @property
    def batch_size(self) -> int:
        return int(self.success.shape[0])

    def summary(self, b: int = 0) -> dict:
        """JSON-ready figures of query ``b``."""
        return {
            "success": bool(self.success[b]),
            "reason": self.reason[b] if self.reason else "",
            "max_occupancy": float(self.max_occupancy[b]),
            "length": float(self.length[b]),
            "samples": int(self.samples[b]),
            "iterations": int(self.iterations[b]),
            "map_queries": int(self.map_queries),
            "time_s": float(self.time_s),
            "p_safe": float(self.p_safe),
        }
