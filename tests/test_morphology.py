"""Raster morphology (torchsgfp.maps.morphology) against brute-force maxima over shifted copies."""
import itertools
import math

import pytest
import torch
import torch.nn.functional as F

from torchsgfp.maps.morphology import ball_max, box_max, inflate_and_pool, line_max, pool2


def _shifted_max(x, offsets):
    """Brute force: the maximum over ``offsets`` of ``x`` shifted (0 beyond the edges)."""
    k = max(max(abs(s) for s in o) for o in offsets)
    pad = F.pad(x, (k, k) * x.ndim)
    out = torch.zeros_like(x)
    for o in offsets:
        window = tuple(slice(k + s, k + s + n) for s, n in zip(o, x.shape))
        out = torch.maximum(out, pad[window])
    return out


@pytest.mark.parametrize("shape", [(37, 53), (3, 40), (11, 13, 17)])
@pytest.mark.parametrize("radius", [0.5, 1.0, 2.5, 4.2, 7.0])
def test_ball_max_is_the_maximum_over_the_ball(shape, radius):
    x = torch.rand(shape, generator=torch.Generator().manual_seed(0)) ** 6
    k = math.floor(radius)
    offsets = [o for o in itertools.product(range(-k, k + 1), repeat=len(shape)) if math.hypot(*o) <= radius]
    assert torch.equal(ball_max(x, radius), _shifted_max(x, offsets))
    assert torch.equal(ball_max(x > 0.5, radius), _shifted_max(x, offsets) > 0.5)  # booleans too


@pytest.mark.parametrize("half", [0, 1, 2, 3, 8, 20])
def test_line_and_box_max(half):
    x = torch.rand(23, 31, generator=torch.Generator().manual_seed(1))
    along = [(0, s) for s in range(-half, half + 1)]
    assert torch.equal(line_max(x, half, 1), _shifted_max(x, along))
    box = list(itertools.product(range(-half, half + 1), repeat=2))
    assert torch.equal(box_max(x, half), _shifted_max(x, box))


def test_pool2_is_a_2x2_max_pool():
    x = torch.rand(6, 10, 8, generator=torch.Generator().manual_seed(2))
    assert torch.equal(pool2(x), F.max_pool3d(x[None, None], 2)[0, 0])
    assert torch.equal(pool2(x[0]), F.max_pool2d(x[0][None, None], 2)[0, 0])


@pytest.mark.parametrize("shape", [(40, 54), (12, 10, 16)])
@pytest.mark.parametrize("rows", [2, 4, 6, 40])  # strips thinner than the ball's reach, and one strip
@pytest.mark.parametrize("radius", [0.7, 4.0, 5.5])
def test_inflate_and_pool_of_strips_is_the_whole_raster_calls(shape, rows, radius):
    x = torch.rand(shape, generator=torch.Generator().manual_seed(2)) * 0.5
    x[(1,) * len(shape)] = x[(5,) * len(shape)] = 0.9  # two cells above 0.5
    strips = [(first, x[first:first + rows]) for first in range(0, shape[0], rows)]
    blocked, pooled = inflate_and_pool(iter(strips), shape[0], 0.5, radius, 3)
    expect = pool2(ball_max(x > 0.5, radius))
    assert expect.any() and not expect.all()
    assert torch.equal(blocked, expect)
    assert torch.equal(pooled, box_max(pool2(x), 3))
