"""OccupancyMap.occupancy_jet and the layer's cost jet: the closed forms against autograd's."""
import copy

import pytest
import torch

import torchsgfp
from torchsgfp.layer import _Objective
from torchsgfp.maps.base import OccupancyMap


@pytest.fixture(scope="module")
def hilbert64(intel_map):
    return copy.deepcopy(intel_map.hilbert).double()


def random_points(m, n, seed):
    lo, hi = m.extent
    u = torch.rand(n, m.dim, generator=torch.Generator().manual_seed(seed), dtype=torch.float64)
    return lo - 0.5 + (hi - lo + 1.0) * u  # some outside the data's extent: the envelope's derivatives too


def test_closed_form_jet_equals_autograds(hilbert64):
    x = random_points(hilbert64, 4000, 0).view(40, 100, 2)
    p, g, h = hilbert64.occupancy_jet(x)
    p0, g0, h0 = OccupancyMap.occupancy_jet(hilbert64, x)  # the default: twice differentiated by autograd
    assert p.shape == (40, 100) and g.shape == (40, 100, 2) and h.shape == (40, 100, 2, 2)
    assert (p - hilbert64.occupancy(x)).abs().max() <= 1e-14
    assert (g - g0).abs().max() <= 1e-11 * g0.abs().max()
    assert (h - h0).abs().max() <= 1e-11 * h0.abs().max()
    assert h.abs().max() > 1.0 and torch.equal(h, h.transpose(-1, -2))


def test_jet_of_an_observed_map_is_its_readings(intel_map):
    x = random_points(intel_map.hilbert, 50, 1).float()
    for a, b in zip(intel_map.occupancy_jet(x), intel_map.hilbert.occupancy_jet(x)):
        assert torch.equal(a, b)


def test_jet_carries_no_graph(hilbert64):
    x = random_points(hilbert64, 10, 2).requires_grad_(True)
    assert not any(t.requires_grad for t in hilbert64.occupancy_jet(x))


class _Disc(torchsgfp.robots.base.Robot):
    """The 0.2 m disc's body points, but not a translating body: the layer's autograd fallback."""

    def __init__(self):
        super().__init__()
        self.disc = torchsgfp.DiscRobot(0.2).double()
        self.dof = self.workspace_dim = 2

    def forward(self, q):
        return self.disc(q)


def test_layer_cost_jet_closed_form_equals_its_autograd_fallback(intel_map):
    m = copy.deepcopy(intel_map).double()
    q = random_points(m.hilbert, 300, 3).view(3, 100, 2)
    path = torchsgfp.KernelPath(q[:, 0], q[:, -1])
    args = (1e-3, 1.0, 64, 10.0, 0.25)
    closed = _Objective(path, m, torchsgfp.DiscRobot(0.2).double(), *args).cost_jet(q)
    fallback = _Objective(path, m, _Disc(), *args).cost_jet(q)
    for a, b in zip(closed, fallback):
        assert a.shape == b.shape and (a - b).abs().max() <= 1e-10 * (1 + b.abs().max())
    assert closed[2].abs().max() > 1.0
