"""Training that costs what a minibatch touches (torchsgfp.maps.training) and lattice rasters."""
import math

import pytest
import torch

from torchsgfp.features import SparseRBFFeatures
from torchsgfp.maps import HilbertMap
from torchsgfp.maps.base import OccupancyMap
from torchsgfp.maps.training import LazyAdam, TouchedGradient, one_cycle


def _blocked_features(generator):
    """A blocked 2D grid with some blocks active (points in two clusters) and others not."""
    f = SparseRBFFeatures(torch.tensor([0.0, 0.0], dtype=torch.float64), torch.tensor([6.0, 4.0], dtype=torch.float64),
                          0.1, block=8)
    cluster = torch.cat([torch.rand(300, 2, generator=generator, dtype=torch.float64) + 0.5,
                         torch.rand(300, 2, generator=generator, dtype=torch.float64) * 0.5 + 4.0])
    f.activate(cluster)
    return f, cluster


def test_lazy_adam_matches_adam_where_every_weight_is_touched():
    gen = torch.Generator().manual_seed(0)
    w0 = torch.randn(50, generator=gen, dtype=torch.float64)
    grads = [torch.randn(50, generator=gen, dtype=torch.float64) for _ in range(40)]  # past the first corrections
    ref = w0.clone().requires_grad_(True)
    opt = torch.optim.Adam([ref], lr=0.05, weight_decay=0.01)
    lazy = LazyAdam(w0, weight_decay=0.01)
    for g in grads:
        ref.grad = g.clone()
        opt.step()
        lazy.step(torch.arange(50), g, 0.05)
    assert torch.allclose(lazy.weight, ref.detach(), rtol=0, atol=1e-12)


def test_lazy_adam_leaves_untouched_weights_and_counts_steps_per_weight():
    opt = LazyAdam(torch.zeros(6, dtype=torch.float64))
    opt.step(torch.tensor([1, 3]), torch.tensor([1.0, -2.0], dtype=torch.float64), 0.1)
    opt.step(torch.tensor([3]), torch.tensor([-2.0], dtype=torch.float64), 0.1)
    w = opt.weight
    assert w[[0, 2, 4, 5]].eq(0).all()
    # Adam's first bias-corrected step is lr * sign(g) for each weight, whenever it comes
    assert w[1].item() == pytest.approx(-0.1, rel=1e-6)
    assert w[3].item() == pytest.approx(0.2, rel=1e-6)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])  # rows copied as 16-byte elements, or not
def test_lazy_adam_repeated_indices_update_once(dtype):
    a, b = LazyAdam(torch.ones(4, dtype=dtype)), LazyAdam(torch.ones(4, dtype=dtype))
    g = torch.tensor([0.5, -1.0], dtype=dtype)
    for _ in range(3):
        a.step(torch.tensor([0, 2]), g, 0.1)
        b.step(torch.tensor([0, 2, 2, 0, 2]), g[[0, 1, 1, 0, 1]], 0.1)
    assert torch.equal(a.weight, b.weight) and torch.equal(a.table, b.table)
    assert a.weight[[1, 3]].eq(1).all() and a.weight[[0, 2]].ne(1).all()


@pytest.mark.parametrize("large", [False, True])
def test_touched_gradient_is_the_loss_gradient(large):
    gen = torch.Generator().manual_seed(1)
    f, cluster = _blocked_features(gen)
    w = torch.randn(f.num_features, generator=gen, dtype=torch.float64)
    idx = torch.randperm(len(cluster), generator=gen)[: (40 if large else 600)]
    x, y = cluster[idx], (torch.rand(len(idx), generator=gen) < 0.3).double()
    c = torch.rand(len(idx), generator=gen, dtype=torch.float64) + 0.5
    assert (f.num_features > len(idx) * f.neighbours) == large  # both ways of finding the touched weights
    x[0, 0] = f.origin[0] + 13 * f.spacing  # on a centre's column: the entries at the rim are 0
    leaf = w.clone().requires_grad_(True)
    loss = torch.nn.functional.binary_cross_entropy_with_logits(f.weighted_sum(x, leaf), y, weight=c) \
        + 0.5 * 1e-3 * leaf.square().sum()
    (dense,) = torch.autograd.grad(loss, leaf)
    index, grad, rows = TouchedGradient(f, LazyAdam(w))(x, y, c)
    real = index < len(w)  # the rest name the optimiser's scratch row, with gradient 0
    assert bool(real.all()) != large and grad[~real].eq(0).all()
    index, grad = index[real], grad[real]
    if large:  # the optimiser's rows were read for the weights, and go to its step
        assert torch.equal(rows[real, 0], w[index])
    else:
        assert rows is None
    assert torch.allclose(grad + 1e-3 * w[index], dense[index], atol=1e-12)
    rest = torch.ones(len(w), dtype=torch.bool)
    rest[index] = False
    assert torch.allclose(dense[rest], 1e-3 * w[rest], atol=1e-12)  # untouched: the penalty only
    assert rest.any()


def test_one_cycle_schedule():
    total, peak = 100, 0.5
    lrs = [one_cycle(s, total, peak) for s in range(total)]
    assert lrs[0] == pytest.approx(peak / 25)
    assert max(lrs) == pytest.approx(peak)
    assert lrs.index(max(lrs)) == 10
    assert lrs[-1] == pytest.approx(peak / 25 / 1e4)
    assert all(a >= b for a, b in zip(lrs[10:], lrs[11:]))


def test_fit_leaves_weights_no_minibatch_touches_at_zero():
    gen = torch.Generator().manual_seed(2)
    points = torch.cat([torch.rand(2000, 2, generator=gen) * 2, torch.rand(2000, 2, generator=gen) * 2 + 10])
    labels = (points.norm(dim=-1) % 1 < 0.3).float()
    m = HilbertMap(batch_size=512).fit(points, labels, generator=gen)
    assert m.weight.requires_grad  # a fitted parameter, as any module's (issue 23)
    assert m.occupancy(torch.tensor([[6.0, 6.0]])).item() == 0.5  # between the clusters: the prior


@pytest.mark.parametrize("block", [8, None])
@pytest.mark.parametrize("step", [0.037, 0.05, 0.1])  # a spacing (0.1) over the step that is whole, or not
def test_lattice_sum_and_raster_match_point_queries(block, step):
    gen = torch.Generator().manual_seed(3)
    f, cluster = _blocked_features(gen)
    points = torch.cat([cluster, torch.rand(500, 2, generator=gen, dtype=torch.float64) * torch.tensor([6.0, 4.0])])
    labels = (torch.rand(len(points), generator=gen) < 0.4).double()
    m = HilbertMap(block=block, batch_size=256, dtype=torch.float64).fit(points, labels, generator=gen)
    lower = torch.tensor([-0.7, -0.3], dtype=torch.float64)  # the lattice reaches past the grid of centres
    counts = [round(7.0 / step), round(4.8 / step)]
    fast = m.raster(lower, step, counts)
    slow = OccupancyMap.raster(m, lower, step, counts)
    assert fast.shape == (counts[1], counts[0])
    assert torch.allclose(fast, slow, rtol=0, atol=1e-12)
    assert not torch.allclose(fast, torch.full_like(fast, 0.5))


def test_grid_weights_places_each_feature_at_its_centre():
    gen = torch.Generator().manual_seed(4)
    f, _ = _blocked_features(gen)
    w = torch.randn(f.num_features, generator=gen, dtype=torch.float64)
    grid = f.grid_weights(w)
    centres = torch.rand(200, 2, generator=gen, dtype=torch.float64) * torch.tensor([6.0, 4.0])
    cell = torch.floor((centres - f.origin) / f.spacing + 0.5)
    at_centre = f.origin + cell * f.spacing  # exactly on a centre: only that feature is 1 there
    values, index = f.sparse(at_centre)
    expect = (w[index] * (values == 1)).sum(-1)
    assert grid.shape == tuple(f.shape.tolist())[::-1]  # image order: axis 1 (y) first
    got = grid[cell[:, 1].long(), cell[:, 0].long()]
    assert torch.equal(got, expect)
    assert math.isclose(float(grid.abs().sum()), float(w.abs().sum()))


@pytest.mark.parametrize("dim", [2, 3])
def test_lattice_strips_of_any_height_are_point_queries(dim):
    gen = torch.Generator().manual_seed(5)
    upper = torch.tensor([3.0, 2.0, 1.0][:dim], dtype=torch.float64)
    f = SparseRBFFeatures(torch.zeros(dim, dtype=torch.float64), upper, 0.1, block=8)
    f.activate(torch.rand(400, dim, generator=gen, dtype=torch.float64) * upper)
    w = torch.randn(f.num_features, generator=gen, dtype=torch.float64)
    lower, step = torch.full((dim,), -0.4, dtype=torch.float64), 0.05  # strips start beyond the grid too
    counts = [round((float(u) + 0.8) / step) for u in upper]
    axes = [lower[i] + (torch.arange(n, dtype=torch.float64) + 0.5) * step for i, n in enumerate(counts)]
    points = torch.stack(torch.meshgrid(*axes[::-1], indexing="ij")[::-1], -1)  # image order, (x, y[, z]) last
    expect = f.weighted_sum(points, w)
    strips = list(f.lattice_strips(w, lower, step, counts, rows=7))
    assert [first for first, _ in strips] == list(range(0, counts[-1], 7))
    assert torch.allclose(torch.cat([part for _, part in strips]), expect, rtol=0, atol=1e-12)
    assert torch.allclose(f.lattice_sum(w, lower, step, counts), expect, rtol=0, atol=1e-12)


@pytest.mark.parametrize("features", ["sparse", "fourier"])
def test_raster_strips_are_the_raster_cut_along_its_first_image_dim(features):
    gen = torch.Generator().manual_seed(6)
    points = torch.rand(3000, 2, generator=gen, dtype=torch.float64) * torch.tensor([3.0, 2.0])
    labels = (points[:, 0] > 1.5).double()
    m = HilbertMap(features=features, num_features=200, batch_size=512, dtype=torch.float64).fit(points, labels, generator=gen)
    lower, counts = torch.tensor([-0.2, -0.1], dtype=torch.float64), [68, 44]
    whole = m.raster(lower, 0.05, counts)
    assert torch.allclose(whole, OccupancyMap.raster(m, lower, 0.05, counts), rtol=0, atol=1e-12)
    strips = list(m.raster_strips(lower, 0.05, counts, chunk=68 * 6))
    assert [first for first, _ in strips] == list(range(0, 44, 6))  # about `chunk` cells a strip, rows even
    assert torch.allclose(torch.cat([part for _, part in strips]), whole, rtol=0, atol=1e-12)
