"""What a planner returns."""
from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum

import torch
from torch import nn

STAGES = ("validation", "route", "optimisation", "checks")  # the keys of PlanResult.timings


class PlanStatus(IntEnum):
    """Why a query came out as it did (``PlanResult.status``), decided where the facts are known.

    Where several apply, the first in this order is reported, as ``reason`` lists them first:
    the query's validation (``INVALID_START``, ``OUTSIDE_LIMITS``, ``INVALID_GOAL``: its start
    before its goal, each its joint limits before the map), the planner's own verdict
    (``CUT_OFF``; ``STUCK`` before ``ITERATION_LIMIT``), then :func:`~torchsgfp.problem.finish`'s
    checks in turn (``DIVERGED``, ``UNSAFE``, ``OUTSIDE_LIMITS``, ``SELF_COLLISION``,
    ``UNCERTIFIED``). ``SUCCESS`` exactly where ``success`` is true.
    """

    SUCCESS = 0
    INVALID_START = 1  # the start is off the map, or its sampled body points or whole footprint are above p_safe
    INVALID_GOAL = 2  # ... the goal
    OUTSIDE_LIMITS = 3  # the start, the goal or the path leaves the joint limits
    CUT_OFF = 4  # the coarse search proved that no route joins start and goal
    STUCK = 5  # stopped for making no progress (after its restarts)
    ITERATION_LIMIT = 6  # the planner's iteration (or time) budget ran out before its path passed
    DIVERGED = 7  # the path is not finite, moves too far to check densely, or no longer joins start and goal
    UNSAFE = 8  # the dense check reads a body point above p_safe
    SELF_COLLISION = 9  # the robot collides with itself, or its sweep cannot be certified free of it
    UNCERTIFIED = 10  # the footprint certificate refused the path (or the map or robot offers no bound)


@dataclass
class PlanResult:
    """The outcome of planning ``B`` queries at once (every planner in torchsgfp returns one).

    Tensors lead with the batch dimension ``B``. ``success[b]`` is true only when path ``b`` passes
    :meth:`~torchsgfp.safety.ValidityChecker.path_verdict`: its dense check stays at or under
    ``p_safe``, its whole swept footprint is certified so, it stays inside the joint limits and
    clear of itself, and it joins start and goal; otherwise ``reason[b]`` says why not and
    ``status[b]`` names the first cause.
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
    status: torch.Tensor | None = None  # (B,) long PlanStatus values: SUCCESS where success, else why not
    timings: dict[str, float] = field(default_factory=dict)  # seconds per stage (STAGES) of the whole call

    @property
    def batch_size(self) -> int:
        return int(self.success.shape[0])

    def summary(self, b: int = 0) -> dict:
        """JSON-ready figures of query ``b``."""
        return {
            "success": bool(self.success[b]),
            "status": self.status_name(b),
            "reason": self.reason[b] if self.reason else "",
            "max_occupancy": float(self.max_occupancy[b]),
            "length": float(self.length[b]),
            "samples": int(self.samples[b]),
            "iterations": int(self.iterations[b]),
            "map_queries": int(self.map_queries),
            "time_s": float(self.time_s),
            "p_safe": float(self.p_safe),
            "timings": dict(self.timings),
        }

    def status_name(self, b: int = 0) -> str:
        """The :class:`PlanStatus` name of query ``b`` (e.g. ``"SUCCESS"``, ``"CUT_OFF"``)."""
        return PlanStatus(int(self.status[b])).name
