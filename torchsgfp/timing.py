"""Wall seconds per stage of one planner call (``PlanResult.timings``)."""
from __future__ import annotations

import time
from contextlib import contextmanager

import torch

from .result import STAGES


class StageClock:
    """Exclusive wall seconds per stage, by :func:`time.perf_counter`: a stage entered inside
    another pauses it (the loop's dense checks count as ``"checks"``, not ``"optimisation"``).

    On a CUDA ``device`` the queued kernels are waited for where a stage's stretch ends (on leaving
    it, and on entering a stage inside it), so that each stage is charged its own GPU work; on any
    other device nothing is synchronised (CPU work is done when the call returns).
    """

    def __init__(self, device: torch.device | None = None, validation: float = 0.0):
        self.device = device
        self.seconds = dict.fromkeys(STAGES, 0.0)
        self.seconds["validation"] = validation
        self._open: list[list] = []  # per open stage: [name, start of its current stretch]

    def _sync(self) -> None:
        if self.device is not None and self.device.type == "cuda":
            torch.cuda.synchronize(self.device)

    def start(self, name: str) -> None:
        """Enter stage ``name`` (one of :data:`~torchsgfp.result.STAGES`), pausing the open one."""
        if self._open:
            self._sync()
            outer = self._open[-1]
            self.seconds[outer[0]] += time.perf_counter() - outer[1]
        self._open.append([name, time.perf_counter()])

    def stop(self) -> None:
        """Leave the stage entered last, resuming the one it paused."""
        self._sync()
        now = time.perf_counter()
        name, began = self._open.pop()
        self.seconds[name] += now - began
        if self._open:
            self._open[-1][1] = now

    @contextmanager
    def stage(self, name: str):
        """Charge the block's time to stage ``name`` (:meth:`start`, then :meth:`stop`)."""
        self.start(name)
        try:
            yield
        finally:
            self.stop()


__all__ = ["StageClock"]
