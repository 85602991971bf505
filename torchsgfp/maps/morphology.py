"""Grey morphology on rasters ``(...)`` of 2 or 3 axes, linear in the raster's size.

Used to inflate a map by a robot's radius (:mod:`torchsgfp.offset`): running maxima by doubling
(``O(log w)`` passes for a window of ``w`` cells, where a max-pool costs ``O(w)`` per cell), a ball
as a stack of lines of every half-width up to its radius (grown one cell a pass), and box maxima
one axis at a time. Values beyond the raster read 0 (or
False): free, for occupancy in ``[0, 1]``. :func:`inflate_and_pool` does what a coarse grid needs of
a raster that comes in strips (:meth:`~torchsgfp.maps.base.OccupancyMap.raster_strips`), each strip
while it is in cache, with no whole raster held.
"""
from __future__ import annotations

import itertools
import math
from collections.abc import Iterable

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
    spare, length = torch.empty_like(m), m.shape[axis]  # two buffers, in turn: no allocation a pass
    while 2 * w <= width:  # m[i]: the maximum of the w cells from i, for i < length
        torch.maximum(m.narrow(axis, 0, length - w), m.narrow(axis, w, length - w), out=spare.narrow(axis, 0, length - w))
        m, spare, length, w = spare, m, length - w, 2 * w
    return torch.maximum(m.narrow(axis, 0, n), m.narrow(axis, width - w, n))


def box_max(x: torch.Tensor, half: int) -> torch.Tensor:
    """Maximum of ``x`` over the cube of ``2 half + 1`` cells a side centred on each cell."""
    return line_max(_box_max_rest(x, half), half, 0)


def ball_max(x: torch.Tensor, radius: float) -> torch.Tensor:
    """Maximum of ``x`` over the cells whose offset ``s`` (in cells) has ``|s| <= radius``: a disc in
    2D, a ball in 3D. Lines along the last axis, one per offset of the others, shifted into place;
    the lines of every half-width up to ``radius`` are grown one cell at a time (:func:`_widen`),
    one pass over the raster each."""
    k = math.floor(radius)
    if k < 1:
        return x
    lines = [x]
    while len(lines) <= k:
        lines.append(_widen(lines[-1], len(lines) == 1))
    out = lines[k].clone()
    for step in itertools.product(range(-k, k + 1), repeat=x.ndim - 1):
        rest = radius**2 - sum(s * s for s in step)
        if rest < 0 or not any(step):
            continue
        src, dst = lines[math.floor(math.sqrt(rest))], out
        for axis, s in enumerate(step):  # dst[i] = max(dst[i], src[i + s]) where both exist
            n = x.shape[axis] - abs(s)
            if n <= 0:
                break
            src, dst = src.narrow(axis, max(s, 0), n), dst.narrow(axis, max(-s, 0), n)
        else:
            torch.maximum(dst, src, out=dst)
    return out


def _widen(line: torch.Tensor, first: bool) -> torch.Tensor:
    """The maxima over ``2 h + 3`` cells along the last axis from those over ``2 h + 1`` cells
    (``line``): ``max(line[i - 1], line[i + 1])``, whose windows meet when ``h >= 1``; ``first``
    (``h = 0``, the raster itself): ``max(line[i - 1], line[i], line[i + 1])``."""
    n = line.shape[-1]
    if n < 2:
        return line.clone()
    out = line.clone() if first else torch.empty_like(line)
    if first:
        torch.maximum(out[..., 1:], line[..., :-1], out=out[..., 1:])
        torch.maximum(out[..., :-1], line[..., 1:], out=out[..., :-1])
        return out
    torch.maximum(line[..., :-2], line[..., 2:], out=out[..., 1:-1])
    out[..., 0], out[..., -1] = line[..., 1], line[..., -2]  # beyond the raster: 0 (free), never the maximum
    return out


def pool2(x: torch.Tensor) -> torch.Tensor:
    """Maximum over blocks of 2 cells a side (every axis of even length): half the size per axis.
    One axis at a time, outermost first, so each pass reads whole rows and the later passes read
    less."""
    for axis in range(x.ndim):
        pairs = x.unflatten(axis, (-1, 2))
        x = torch.maximum(pairs.select(axis + 1, 0), pairs.select(axis + 1, 1))
    return x


def inflate_and_pool(strips: Iterable[tuple[int, torch.Tensor]], height: int, threshold: float, radius: float,
                     half: int) -> tuple[torch.Tensor, torch.Tensor]:
    """``pool2(ball_max(x > threshold, radius))`` and ``box_max(pool2(x), half)`` of a raster ``x``
    of ``height`` cells along dim 0 and an even number along every dim, given as ``strips``: pairs
    ``(first, part)`` in order, ``part`` the rows ``first, first + 1, ...`` of ``x``, an even number
    of them (:meth:`~torchsgfp.maps.base.OccupancyMap.raster_strips`). The same values as those calls
    on the whole raster (maxima are exact).

    Each strip is thresholded, inflated with the ``floor(radius)`` rows of its neighbours that the
    ball reaches (kept from the strip before, or waited for from the next) and pooled, and its
    pooled values are maximised along the other dims; the box's maximum along dim 0 is taken last,
    on the pooled raster. Returns ``blocked`` (bool) and ``pooled`` (``x``'s dtype), half the size
    per dim."""
    k = math.floor(radius)
    blocked, pooled = [], []
    done, carry = 0, None  # rows below `done` are inflated; `carry` holds the thresholded rows from done - k on
    for first, part in strips:
        pooled.append(_box_max_rest(pool2(part), half))
        above = part > threshold
        window = above if carry is None else torch.cat([carry, above])
        start, end = first + len(part) - len(window), first + len(part)  # the window's rows
        ready = end if end >= height else (end - k) // 2 * 2  # rows whose ball lies in the window
        if ready > done:
            blocked.append(pool2(ball_max(window, radius).narrow(0, done - start, ready - done)))
            done = ready
        carry = window.narrow(0, max(0, done - k - start), end - max(start, done - k))
    return torch.cat(blocked), line_max(torch.cat(pooled), half, 0)


def _box_max_rest(x: torch.Tensor, half: int) -> torch.Tensor:
    """:func:`box_max` along every dim but the first."""
    for axis in range(1, x.ndim):
        x = line_max(x, half, axis)
    return x


__all__ = ["line_max", "box_max", "ball_max", "pool2", "inflate_and_pool"]
