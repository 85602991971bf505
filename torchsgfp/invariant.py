"""Batch-invariant arithmetic: a point's value never depends on how many other points share the call.

ATen evaluates a transcendental function (``exp``, ``sigmoid``) with vector instructions over the
body of a tensor and with scalar code over its tail, and it splits large tensors between threads
at arbitrary offsets; ``Tensor.sum`` picks its vectorisation from the tensor's shape. The two code
paths round differently in the last bit, so the same point evaluated alone or inside a batch can
differ by 1e-7 in float32, and a planner's iterations amplify that. The functions here keep every
element on one code path: :func:`aligned` pads the flattened input to a multiple of
:data:`ALIGN` elements (a whole number of vectors for every thread's share), and
:func:`ordered_sum` adds in a fixed pairwise order.
"""
from __future__ import annotations

from collections.abc import Callable

import torch

ALIGN = 1024  # elements: vectors of up to 64 lanes, times up to 16 threads' equal shares


def aligned(fn: Callable[[torch.Tensor], torch.Tensor], x: torch.Tensor) -> torch.Tensor:
    """``fn(x)`` for an elementwise ``fn``, with every element of ``x`` on the same code path."""
    flat = x.reshape(-1)
    pad = ALIGN - flat.numel() % ALIGN  # 1 to ALIGN, never 0: no branch for torch.compile to guard on
    return fn(torch.cat([flat, flat.new_zeros(pad)]))[: x.numel()].reshape(x.shape)


def ordered_sum(x: torch.Tensor) -> torch.Tensor:
    """``x.sum(-1)`` added in a fixed pairwise order: ``(..., K) -> (...)``."""
    while x.shape[-1] > 1:
        if x.shape[-1] % 2:
            x = torch.cat([x, torch.zeros_like(x[..., :1])], -1)
        half = x.shape[-1] // 2
        x = x[..., :half] + x[..., half:]
    return x[..., 0]


__all__ = ["ALIGN", "aligned", "ordered_sum"]
