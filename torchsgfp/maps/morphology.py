"""Grey morphology on rasters ``(...)`` of 2 or 3 axes, linear in the raster's size.

Used to inflate a map by a robot's radius (:mod:`torchsgfp.offset`): running maxima by doubling
(``O(log w)`` passes for a window of ``w`` cells, where a max-pool costs ``O(w)`` per cell), a ball
as a stack of such lines, and box maxima one axis at a time. Values beyond the raster read 0 (or
False): free, for occupancy in ``[0, 1]``.
"""
from __future__ import annotations

import itertools
import math

import torch


def line_max(x: torch.Tensor, half: int, axis: int) -> torch.Tensor:
    """Maximum of ``x`` over the ``2 half + 1`` cells centred on each cell along ``axis``; same shape."""
    if half < 1:
        return x
    n, width = x.shape[axis], 2 * half + 1
    edge = list(x.shape)
    edge[axis] = half
    zeros = x.new_zeros(edge)
    m, w = torch.cat([zeros, x, zeros], axis), 1
    while 2 * w <= width:  # m[i]: the maximum of the w cells from i
        m, w = torch.maximum(m.narrow(axis, 0, m.shape[axis] - w), m.narrow(axis, w, m.shape[axis] - w)), 2 * w
    return torch.maximum(m.narrow(axis, 0, n), m.narrow(axis, width - w, n))


def box_max(x: torch.Tensor, half: int) -> torch.Tensor:
    """Maximum of ``x`` over the cube of ``2 half + 1`` cells a side centred on each cell."""
    for axis in range(x.ndim):
        x = line_max(x, half, axis)
    return x


def ball_max(x: torch.Tensor, radius: float) -> torch.Tensor:
    """Maximum of ``x`` over the cells whose offset ``s`` (in cells) has ``|s| <= radius``: a disc in
    2D, a ball in 3D. Lines along the last axis, one per offset of the others, shifted into place."""
    k = math.floor(radius)
    if k < 1:
        return x
    lines: dict[int, torch.Tensor] = {}
    out = line_max(x, k, x.ndim - 1).clone()
    for step in itertools.product(range(-k, k + 1), repeat=x.ndim - 1):
        rest = radius**2 - sum(s * s for s in step)
        if rest < 0 or not any(step):
            continue
        half = math.floor(math.sqrt(rest))
        if half not in lines:
            lines[half] = line_max(x, half, x.ndim - 1)
        src, dst = lines[half], out
        for axis, s in enumerate(step):  # dst[i] = max(dst[i], src[i + s]) where both exist
            n = x.shape[axis] - abs(s)
            if n <= 0:
                break
            src, dst = src.narrow(axis, max(s, 0), n), dst.narrow(axis, max(-s, 0), n)
        else:
            torch.maximum(dst, src, out=dst)
    return out


def pool2(x: torch.Tensor) -> torch.Tensor:
    """Maximum over blocks of 2 cells a side (every axis of even length): half the size per axis."""
    out = None
    for corner in itertools.product((0, 1), repeat=x.ndim):
        part = x[tuple(slice(c, None, 2) for c in corner)]
        out = part.clone() if out is None else torch.maximum(out, part, out=out)
    return out


__all__ = ["line_max", "box_max", "ball_max", "pool2"]
