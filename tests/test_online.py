"""Online map updates: one scan's labels, grid growth, the Newton steps, streaming the Intel log."""
import math

import pytest
import torch
from hypothesis import given, settings, strategies as st

from torchsgfp.errors import InvalidInputError
from torchsgfp.features import SparseRBFFeatures
from torchsgfp.maps import HilbertMap, intel_log, read_carmen, training_points
from torchsgfp.maps.bayesian import BayesianHilbertMap
from torchsgfp.maps.evaluation import roc_auc
from torchsgfp.maps.online import balanced_weights, newton_steps, scan_points


def wall_scan(distance=2.0, beams=31):
    """A scan from (1, -1) facing a wall at x = 1 + distance; the outer beams are no-returns."""
    angles = torch.linspace(-1.2, 1.2, beams, dtype=torch.float64)
    ranges = distance / angles.cos()
    max_range = 4.0
    return torch.tensor([1.0, -1.0], dtype=torch.float64), angles, ranges.clamp(max=max_range), max_range


def test_scan_points_put_hits_on_the_wall_and_free_points_before_it():
    origin, angles, ranges, max_range = wall_scan()
    points, labels = scan_points(origin, angles, ranges, max_range, free_spacing=0.25,
                                 generator=torch.Generator().manual_seed(0))
    hits = points[labels == 1]
    returns = int((ranges < max_range).sum())
    assert 0 < returns < len(ranges) and len(hits) == returns  # no-returns give no end point
    assert torch.allclose(hits[:, 0], torch.full_like(hits[:, 0], 3.0), atol=1e-9)
    free = points[labels == 0]
    assert len(free) > 4 * returns
    assert bool((free[:, 0] < 3.0).all())


@pytest.mark.parametrize("bad", ["angles", "ranges", "origin", "max_range"])
def test_scan_points_name_the_bad_argument(bad):
    origin, angles, ranges, max_range = wall_scan()
    args = dict(origin=origin, angles=angles, ranges=ranges, max_range=max_range)
    args[bad] = {"angles": angles[:-1], "ranges": ranges.clone().fill_(float("nan")),
                 "origin": origin[:1], "max_range": -1.0}[bad]
    with pytest.raises(InvalidInputError, match=bad if bad != "angles" else "angles"):
        scan_points(**args)


def test_hilbert_update_learns_new_ground_and_leaves_the_old_alone():
    """A map fitted on one wall, updated online with a scan of another wall 20 m away: the new
    wall is learned by growing the map (new features at the prior), the old one reads as before."""
    origin, angles, ranges, max_range = wall_scan()
    gen = torch.Generator().manual_seed(0)
    points, labels = scan_points(origin, angles, ranges, max_range, free_spacing=0.25, generator=gen)
    m = HilbertMap(dtype=torch.float64).fit(points, labels, generator=gen)
    probe = points[::7]
    before = m(probe)
    n_before = len(m.weight)
    far_points, far_labels = scan_points(origin + 20.0, angles, ranges, max_range, free_spacing=0.25, generator=gen)
    touched, curvature, density = m.update(far_points, far_labels, precision=0.1)
    assert len(m.weight) == m.features.num_features > n_before
    assert bool((touched >= n_before).all())  # only new features: the old wall is out of reach
    torch.testing.assert_close(m(probe), before, atol=1e-12, rtol=0)
    p = m(far_points)
    assert float(p[far_labels == 1].min()) > 0.5 > float(p[far_labels == 0].max())
    assert bool((curvature > 0).any()) and bool((density >= 0).all())
    with pytest.raises(InvalidInputError, match="precision"):
        m.update(far_points, far_labels, precision=torch.ones(3))
    with pytest.raises(InvalidInputError, match="sample_weight"):
        m.update(far_points, far_labels, sample_weight=-torch.ones(len(far_labels)))


def test_hilbert_update_builds_an_unfitted_map_and_refuses_dense_features():
    m = HilbertMap()
    m.update(torch.tensor([[0.0, 0.0], [0.5, 0.0]]), torch.tensor([1.0, 0.0]))
    assert m.fitted and float(m(torch.tensor([[0.0, 0.0]]))) > 0.5 > float(m(torch.tensor([[0.5, 0.0]])))
    with pytest.raises(InvalidInputError, match="blocked sparse"):
        HilbertMap(features="fourier").update(torch.zeros(2, 2), torch.tensor([1.0, 0.0]))


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), prior=st.floats(0.01, 10.0), steps=st.integers(1, 5))
def test_newton_steps_never_increase_the_objective(seed, prior, steps):
    gen = torch.Generator().manual_seed(seed)
    feats = SparseRBFFeatures(torch.zeros(2, dtype=torch.float64), torch.full((2,), 2.0, dtype=torch.float64), 0.1)
    points = torch.rand(400, 2, generator=gen, dtype=torch.float64) * 1.5  # leaves the grid's top corner untouched
    labels = (torch.rand(400, generator=gen, dtype=torch.float64) < 0.3).double()
    c = balanced_weights(labels)
    w0 = torch.randn(feats.num_features, generator=gen, dtype=torch.float64)
    precision = torch.full_like(w0, prior)

    def objective(w):
        logit = feats.weighted_sum(points, w)
        bce = torch.nn.functional.binary_cross_entropy_with_logits(logit, labels, weight=c, reduction="sum")
        return float(bce + 0.5 * (precision * (w - w0).square()).sum())

    before = objective(w0)
    touched, w_touched, curvature, density = newton_steps(feats, w0, precision, points, labels, c, steps)
    w = w0.clone()
    w[touched] = w_touched
    assert objective(w) <= before + 1e-9
    # the features no point touches have no value at any point
    untouched = torch.ones(feats.num_features, dtype=torch.bool)
    untouched[touched] = False
    assert bool(untouched.any()) and bool((feats(points)[:, untouched] == 0).all())
    assert bool((curvature >= 0).all()) and bool((density >= 0).all())
    # the density counts feature mass: each point's feature values sum into it
    assert math.isclose(float(density.sum()), float(feats.sparse(points)[0].sum()), rel_tol=1e-9)


def test_streaming_intel_scans_matches_a_batch_fit():
    """The first 300 scans of the Intel log, every 10th held out: the map streamed scan by scan
    scores within 0.01 AUC of the batch fit on the same training scans."""
    scans = read_carmen(intel_log()).select(torch.arange(300))
    test_ids = torch.arange(5, 300, 10)
    train = scans.select(torch.tensor([s for s in range(300) if s % 10 != 5]))
    test_points, test_labels = training_points(scans.select(test_ids), generator=torch.Generator().manual_seed(1))
    gen = torch.Generator().manual_seed(0)
    batch = HilbertMap().fit(*training_points(train, generator=gen), generator=gen)
    online = BayesianHilbertMap()
    for s in torch.unique(train.scan).tolist():
        keep = train.scan == s
        online.update_scan(train.origin[keep][0], train.angle[keep], train.range[keep], train.max_range, gen)
    with torch.no_grad():
        auc_batch = roc_auc(batch(test_points.float()), test_labels)
        auc_online = roc_auc(online(test_points), test_labels)
    assert auc_batch > 0.9
    assert auc_online >= auc_batch - 0.01
    # the grid grew with the data; far from it the prior 0.5 remains
    lo, hi = online.bounds()
    assert bool((lo <= train.origin.amin(0).float()).all() and (hi >= train.origin.amax(0).float()).all())
    far = hi + 50.0
    assert float(online.occupancy(far.unsqueeze(0))) == pytest.approx(0.5, abs=1e-6)


def test_update_rejects_bad_labels_and_shapes():
    m = BayesianHilbertMap()
    with pytest.raises(InvalidInputError, match="labels"):
        m.update(torch.zeros(3, 2), torch.tensor([0.0, 2.0, 1.0]))
    with pytest.raises(InvalidInputError, match="points"):
        m.update(torch.zeros(0, 2), torch.zeros(0))
    with pytest.raises(InvalidInputError, match="seen no data"):
        m.bounds()
    m.update(torch.zeros(3, 2), torch.tensor([0.0, 1.0, 1.0]))
    with pytest.raises(InvalidInputError, match="points"):
        m.update(torch.zeros(3, 3), torch.tensor([0.0, 1.0, 1.0]))
