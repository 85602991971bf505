"""Autograd the planner needs for itself, whatever the caller's grad mode."""
from __future__ import annotations

import contextlib
import functools

import torch


@contextlib.contextmanager
def own_autograd():
    """Run the planner's internal gradients under a caller's ``torch.no_grad()`` or
    ``torch.inference_mode()``: both are lifted inside, and the caller's mode is back on exit.
    What the planner returns is detached, so nothing of the inner graphs reaches the caller."""
    with torch.inference_mode(False), torch.enable_grad():
        yield


def usable(x):
    """``x`` as a tensor autograd may record (a copy of an inference-mode tensor, else ``x`` itself)."""
    return x.clone() if isinstance(x, torch.Tensor) and x.is_inference() else x


def with_own_autograd(fn):
    """Decorate ``fn(occupancy_map, start, goal, ...)`` to run under :func:`own_autograd`, its
    tensor start and goal made :func:`usable`."""
    @functools.wraps(fn)
    def call(occupancy_map, start, goal, *args, **kwargs):
        with own_autograd():
            return fn(occupancy_map, usable(start), usable(goal), *args, **kwargs)
    return call
