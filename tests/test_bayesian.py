"""Bayesian Hilbert map: moments against Monte Carlo over the weights, quantiles, bounds, planning."""
import math

import pytest
import torch

import torchsgfp
from torchsgfp.safety.dense import dense_check
from torchsgfp.errors import InvalidInputError
from torchsgfp.maps import intel_log, read_carmen, training_points
from torchsgfp.maps.bayesian import BayesianHilbertMap


@pytest.fixture(scope="module")
def corridor_map():
    """A map streamed from the first 120 scans of the Intel log (float64)."""
    scans = read_carmen(intel_log()).select(torch.arange(120))
    m = BayesianHilbertMap(dtype=torch.float64)
    gen = torch.Generator().manual_seed(0)
    for s in range(120):
        keep = scans.scan == s
        m.update_scan(scans.origin[keep][0], scans.angle[keep], scans.range[keep], scans.max_range, gen)
    return m, scans


def probe_points(m, n=64, seed=0):
    """``n`` random points of the data's box where the map has features (elsewhere the logit is 0)."""
    lo, hi = m.bounds()
    x = lo + torch.rand(20 * n, 2, generator=torch.Generator().manual_seed(seed), dtype=torch.float64) * (hi - lo)
    x = x[m.prior_logit_variance(x) > 0][:n]
    assert len(x) == n
    return x


def weight_samples(m, x, draws=20000, seed=1):
    """Logits ``(draws, n)`` at ``x`` under weights drawn from the diagonal Gaussian posterior."""
    values, index = m.hilbert.features.sparse(x)  # (n, K)
    mean, sd = m.hilbert.weight[index], m.precision[index].rsqrt()
    eps = torch.randn(draws, *index.shape, generator=torch.Generator().manual_seed(seed), dtype=torch.float64)
    return ((mean + sd * eps) * values).sum(-1)


def test_moments_match_monte_carlo_over_the_weights(corridor_map):
    m, _ = corridor_map
    x = probe_points(m)
    logits = weight_samples(m, x)
    mean, var = m.occupancy_moments(x)
    mc = torch.sigmoid(logits)
    assert torch.allclose(mean, mc.mean(0), atol=0.01)
    assert torch.allclose(var, mc.var(0), atol=0.005)
    mu, lvar, _ = m.posterior(x)
    assert torch.allclose(mu, logits.mean(0), atol=0.05 + 0.05 * float(lvar.sqrt().max()))


@pytest.mark.parametrize("k", [0.0, 1.0, 1.645])
def test_upper_quantile_covers_its_probability(corridor_map, k):
    m, _ = corridor_map
    x = probe_points(m, 200, seed=3)
    logits = weight_samples(m, x, draws=4000)
    upper = m.upper(k).occupancy(x)
    share = (torch.sigmoid(logits) <= upper).double().mean(0)  # per point, over weight draws
    expected = 0.5 * (1 + math.erf(k / math.sqrt(2)))
    assert abs(float(share.mean()) - expected) < 0.02


def test_data_shrinks_the_variance_and_far_space_keeps_the_prior(corridor_map):
    m, scans = corridor_map
    hits = scans.endpoints()[:500]
    post, prior = m.logit_variance(hits), m.prior_logit_variance(hits)
    assert bool((post < prior).all()) and float((post / prior).median()) < 0.5
    assert float(m.observed(hits).min()) > 0.5
    corner = m.hilbert.features.origin + 0.01  # on the grid but metres from any data
    assert float(m.observed(corner[None])) == 0.0
    assert float(m.logit_variance(corner[None])) == pytest.approx(float(m.prior_logit_variance(corner[None])))
    assert float(m.occupancy(corner[None])) == pytest.approx(0.5)


def test_quantile_gradient_matches_central_differences(corridor_map):
    m, scans = corridor_map
    x = scans.endpoints()[:6] + 0.07
    x.requires_grad_(True)
    q = m.upper(1.645)
    assert torch.autograd.gradcheck(lambda p: q.occupancy(p), (x,), eps=1e-6, atol=1e-5)


@pytest.mark.parametrize("k", [0.0, 1.645])
def test_bounds_hold_over_balls_and_tighten(corridor_map, k):
    m, scans = corridor_map
    centres = torch.cat([scans.endpoints()[:40] + 0.05, probe_points(m, 40)])
    for radius in (0.0, 0.03, 0.15):
        bound = m.upper(k).occupancy_bound(centres, radius)
        angle = torch.rand(40, 300, generator=torch.Generator().manual_seed(5), dtype=torch.float64) * 2 * math.pi
        rad = radius * torch.rand(40, 300, generator=torch.Generator().manual_seed(6), dtype=torch.float64).sqrt()
        inside = centres[:40, None] + rad[..., None] * torch.stack([angle.cos(), angle.sin()], -1)
        inside = torch.cat([inside, centres[40:, None].expand(-1, 300, -1)])
        assert bool((m.upper(k).occupancy(inside).amax(-1) <= bound + 1e-9).all())
    exact = m.upper(k).occupancy(centres)
    assert torch.allclose(m.upper(k).occupancy_bound(centres, 0.0), exact, atol=1e-9)


@pytest.mark.slow
def test_plan_on_the_upper_quantile_is_safe_there(corridor_map):
    m, scans = corridor_map
    q = m.upper(1.0)
    first = torch.unique_consecutive(scans.scan, return_counts=True)[1].cumsum(0) - 1
    poses = scans.origin[first]
    robot = torchsgfp.DiscRobot(0.2).to(dtype=torch.float64)
    ok = poses[q.occupancy(robot(poses)).amax(-1) < 0.3]
    start = ok[0]
    gap = (ok - start).norm(dim=-1)
    goal = ok[torch.nonzero((gap > 3.0) & (gap < 6.0)).flatten()[0]]
    r = torchsgfp.plan(q, start, goal, robot, seed=0)
    assert bool(r.success[0]), r.reason
    check = dense_check(q, robot, r.waypoints)
    assert float(check.max_occupancy[0]) <= 0.45
    # the mean map reads lower than the quantile along the path: the constraint is the stricter one
    body = robot(r.waypoints[0])
    assert bool((m.occupancy(body) <= q.occupancy(body) + 1e-12).all())


def test_batch_fit_gives_a_laplace_posterior():
    scans = read_carmen(intel_log()).select(torch.arange(60))
    points, labels = training_points(scans, generator=torch.Generator().manual_seed(0))
    m = BayesianHilbertMap(dtype=torch.float64).fit(points, labels, generator=torch.Generator().manual_seed(0))
    hits = scans.endpoints()[:300]
    assert float(m.occupancy(hits).median()) > 0.7
    assert bool((m.logit_variance(hits) < m.prior_logit_variance(hits)).all())
    assert bool((m.bounds()[0] <= points.amin(0)).all()) and bool((m.bounds()[1] >= points.amax(0)).all())


def test_bad_arguments_are_named():
    with pytest.raises(InvalidInputError, match="prior_precision"):
        BayesianHilbertMap(prior_precision=0.0)
    with pytest.raises(InvalidInputError, match="steps"):
        BayesianHilbertMap(steps=0)
    m = BayesianHilbertMap().update(torch.zeros(2, 2), torch.tensor([0.0, 1.0]))
    with pytest.raises(InvalidInputError, match="k must"):
        m.upper(-1.0)
    with pytest.raises(InvalidInputError, match="sample_weight"):
        m.update(torch.zeros(2, 2), torch.tensor([0.0, 1.0]), sample_weight=torch.tensor([1.0, -1.0]))
