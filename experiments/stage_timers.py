"""Exclusive CPU time per planner stage, by wrapping the functions ``plan()`` calls (for the profile scripts).

A stage's time excludes the wrapped stages it calls; times are the process's CPU time, which other
jobs on a shared machine inflate far less than the wall clock.
"""
from __future__ import annotations

import time
from collections import defaultdict
from contextlib import contextmanager

import torchsgfp
import torchsgfp.planner as planner
import torchsgfp.problem as problem
from torchsgfp.path import KernelPath

# (owner, attribute, stage): the stages every plan() has
PLANNER_TARGETS = [
    (torchsgfp, "plan", "other"), (planner._Loop, "run", "monitor"), (planner._Loop, "iterate", "iterate"),
    (planner, "sample_path", "sample_path"), (planner, "dense_check", "dense_check"),
    (problem, "dense_check", "dense_check"), (planner, "self_collision_depth", "self_collision"),
    (problem, "self_collision_depth", "self_collision"), (planner, "certify_path", "certify"),
    (problem, "footprint_verdict", "certify"),
]
# ... and a mobile base's searched offset
ROUTE_TARGETS = [
    (planner, "offset_waypoints", "route_search"), (planner, "safe_smooth_route", "route_smoothing"),
    (KernelPath, "offset_weight_for", "offset_fit"),
]


class Timers:
    """Exclusive CPU seconds per stage: a wrapped call's time, less that of the wrapped calls it makes."""

    def __init__(self):
        self.seconds: dict[str, float] = defaultdict(float)
        self.inner = [0.0]  # per open call: time spent in wrapped calls it made

    def wrap(self, name: str, fn):
        def timed(*args, **kwargs):
            self.inner.append(0.0)
            t0 = time.process_time()
            try:
                return fn(*args, **kwargs)
            finally:
                elapsed = time.process_time() - t0
                self.seconds[name] += elapsed - self.inner.pop()
                self.inner[-1] += elapsed
        return timed


@contextmanager
def patched(timers: Timers, targets):
    """Wrap ``targets`` (``(owner, attribute, stage)``) for the duration of the block."""
    saved = [(owner, attr, getattr(owner, attr)) for owner, attr, _ in targets]
    try:
        for owner, attr, name in targets:
            setattr(owner, attr, timers.wrap(name, getattr(owner, attr)))
        yield
    finally:
        for owner, attr, fn in reversed(saved):
            setattr(owner, attr, fn)
