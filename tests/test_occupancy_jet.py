"""OccupancyMap.occupancy_jet: the closed form of a sparse Hilbert map against autograd's."""
import copy

import pytest
import torch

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
