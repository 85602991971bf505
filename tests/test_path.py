import pytest
import torch

from torchsgfp import KernelPath
from torchsgfp.errors import InvalidInputError
from torchsgfp.path import time_features


def make_path(kind="nystroem", dtype=torch.float64):
    start = torch.tensor([[0.0, 0.0], [1.0, -2.0]], dtype=dtype)
    goal = torch.tensor([[3.0, 1.0], [-1.0, 4.0]], dtype=dtype)
    return KernelPath(start, goal, time_features(kind, 48, 0.08, torch.Generator().manual_seed(0), dtype))


def test_straight_line_without_weights():
    path = make_path()
    t = torch.linspace(0, 1, 11, dtype=torch.float64)
    q = path(t)
    line = path.start[:, None] + t[None, :, None] * (path.goal - path.start)[:, None]
    assert torch.allclose(q, line, atol=1e-12)


def test_boundary_is_exact_after_every_change(generator):
    for kind, dtype, tol in (("nystroem", torch.float64, 1e-9), ("fourier", torch.float32, 1e-5)):
        path = make_path(kind, dtype)
        for _ in range(5):
            with torch.no_grad():
                path.weight.add_(torch.randn(path.weight.shape, generator=generator).to(dtype))
            assert path.boundary_error().max() > 1e-3  # the perturbation broke the boundary...
            path.fix_boundary()
            assert path.boundary_error().max() < tol  # ...and the fix restores it


def test_velocity_and_acceleration_match_finite_differences(generator):
    path = make_path()
    with torch.no_grad():
        path.weight.normal_(generator=generator)
    path.fix_boundary()
    t = torch.linspace(0.1, 0.9, 9, dtype=torch.float64)
    h = 1e-4
    with torch.no_grad():
        v = (path(t + h) - path(t - h)) / (2 * h)
        a = (path(t + h) - 2 * path(t) + path(t - h)) / h**2
        assert torch.allclose(path.velocity(t), v, rtol=1e-5, atol=1e-4)
        assert torch.allclose(path.acceleration(t), a, rtol=1e-4, atol=1e-2)


def test_fit_offset_follows_waypoints():
    path = make_path()
    s = torch.linspace(0, 1, 100, dtype=torch.float64)
    arc = torch.stack([3 * s, torch.sin(torch.pi * s) + s], -1)  # a bump from (0,0) to (3,1)
    other = path.start[1] + s[:, None] * (path.goal[1] - path.start[1])
    path.fit_offset(torch.stack([arc, other]))
    assert path.boundary_error().max() < 1e-9
    with torch.no_grad():
        dense = path(torch.linspace(0, 1, 400, dtype=torch.float64))[0]
    # every waypoint of the bump lies within 2 cm of the fitted path
    gap = torch.cdist(arc, dense).amin(-1)
    assert gap.max() < 0.02


def test_paths_of_several_scales_each_equal_their_own_single_scale_path(generator):
    """A batch whose paths use different time features (a long route needs more per unit time):
    each path's values, fitted offset and boundary are those of the same path alone with its own
    features, so the batch's other scales change nothing."""
    dtype = torch.float64
    fine, coarse = (time_features("nystroem", m, ls, dtype=dtype) for m, ls in ((96, 0.04), (24, 0.16)))
    start = torch.tensor([[0.0, 0.0], [1.0, -2.0], [2.0, 2.0]], dtype=dtype)
    goal = torch.tensor([[3.0, 1.0], [-1.0, 4.0], [5.0, -3.0]], dtype=dtype)
    scale = torch.tensor([1, 0, 1])
    mixed = KernelPath(start, goal, [coarse, fine], scale)
    assert mixed.num_features == fine.num_features > coarse.num_features
    s = torch.linspace(0, 1, 64, dtype=dtype)
    k = torch.tensor([0.5, -1.0, 2.0], dtype=dtype).view(3, 1, 1)
    bumps = start[:, None] + s[None, :, None] * (goal - start)[:, None] + k * torch.sin(torch.pi * s)[None, :, None]
    mixed.fit_offset(bumps)
    t = torch.rand(3, 17, generator=generator, dtype=dtype)
    for b, features in enumerate([fine, coarse, fine]):
        alone = KernelPath(start[b:b + 1], goal[b:b + 1], features)
        alone.fit_offset(bumps[b:b + 1])
        M = features.num_features
        assert torch.allclose(mixed.offset_weight[b, :M], alone.offset_weight[0], atol=1e-10)
        assert mixed.offset_weight[b, M:].abs().sum() == 0  # the padding stays empty
        for order in (0, 1, 2):
            with torch.no_grad():
                assert torch.allclose(mixed(t, order)[b], alone(t[b:b + 1], order)[0], atol=1e-9)
                assert torch.allclose(mixed(s, order, rows=torch.tensor([b]))[0], alone(s, order)[0], atol=1e-9)
    assert mixed.boundary_error().max() < 1e-9
    limits = torch.tensor([[-1.5, -3.5], [5.5, 4.5]], dtype=dtype)
    with torch.no_grad():
        assert (mixed(s) > limits[1]).any()  # the third bump leaves the box
    mixed.pull_inside(limits, s)
    with torch.no_grad():
        q = mixed(s)
    assert (q >= limits[0] - 1e-6).all() and (q <= limits[1] + 1e-6).all()
    assert mixed.weight[1, coarse.num_features:].abs().sum() == 0  # a coarse path never uses fine slots


def test_bad_scales_are_refused():
    start, goal = torch.zeros(2, 2), torch.ones(2, 2)
    for scale in (torch.tensor([0, 2]), torch.tensor([0.0, 1.0]), torch.tensor([0])):
        with pytest.raises(InvalidInputError, match="scale"):
            KernelPath(start, goal, [time_features(num_features=8), time_features(num_features=16)], scale)
