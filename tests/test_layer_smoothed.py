"""The planning layer's backward="smoothed" mode: its gradient is that of the forward it returns
(the average over its own perturbation samples), its variance estimate, validation, no side effects."""
import copy

import pytest
import torch

from torchsgfp.errors import InvalidInputError
from torchsgfp.layer import PlanningLayer, _SampleGradient

from test_layer import map64, query  # noqa: F401  (the layer tests' float64 map and query)


def test_smoothed_gradient_is_that_of_the_averaged_forward(map64, query):
    """Against central differences of the smoothed forward itself: the same seed draws the same
    perturbations (common random numbers), so at a step small beside the output's jumps the two agree."""
    start, goal = query
    m = copy.deepcopy(map64)
    weight_before = m.hilbert.weight.detach().clone()
    layer = PlanningLayer(m, backward="smoothed", smoothing_samples=4, smoothing_sigma=0.05)
    direction = torch.tensor([[0.6, -0.8]], dtype=torch.float64)
    rng = torch.get_rng_state()
    g = goal.clone().requires_grad_(True)
    out = layer(start, g)
    assert torch.equal(torch.get_rng_state(), rng)  # the perturbations come from the layer's seed only
    assert g.grad is None and m.hilbert.weight.grad is None and torch.equal(m.hilbert.weight, weight_before)
    # the forward is the weighted mean of its samples, whose ends average back to the query's
    K = out.sample_weight.shape[1]
    assert out.samples.length.shape == (K,) and bool(out.valid.all()) and bool(out.success.all())
    assert float(out.length.detach()) == pytest.approx(float((out.sample_weight[0] * out.samples.length.detach()).sum()), rel=1e-14)
    assert not torch.allclose(out.samples.waypoints[0, -1], out.samples.waypoints[1, -1])  # the goal was perturbed
    assert (out.waypoints[0, -1] - goal[0]).abs().max() < 1e-12 and (out.waypoints[0, 0] - start[0]).abs().max() < 1e-12
    out.length.sum().backward()
    analytic = float((g.grad * direction).sum())
    eps = 1e-5
    with torch.no_grad():
        plus, minus = layer(start, goal + eps * direction), layer(start, goal - eps * direction)
    assert (plus.samples.length - out.samples.length).abs().max() < 1e-3  # the same samples, moved a little
    numeric = float(plus.length - minus.length) / (2 * eps)
    assert abs(numeric) > 1e-3
    assert analytic == pytest.approx(numeric, rel=1e-3)
    variance = out.grad_variance["goal"]
    assert variance.shape == (1, 2) and bool(torch.isfinite(variance).all()) and float(variance.max()) > 0
    assert set(out.grad_variance) == {"goal"}  # the start did not require grad


def test_sample_gradient_variance_over_pairs():
    """``_SampleGradient``'s variance: the spread of the antithetic pairs' estimates, over their count."""
    B, K, D = 2, 6, 3
    gen = torch.Generator().manual_seed(0)
    weight = torch.tensor([[1 / 6] * 6, [0.25, 0.25, 0.0, 0.0, 0.25, 0.25]], dtype=torch.float64)
    x = torch.randn(B * K, D, generator=gen, dtype=torch.float64, requires_grad=True)
    per_sample = torch.randn(B * K, D, generator=gen, dtype=torch.float64)  # J_k^T v of each sample
    holder = {}
    y = _SampleGradient.apply(x, holder, "goal", weight)
    (grad,) = torch.autograd.grad((y * per_sample * weight.reshape(-1, 1)).sum(), x)
    assert torch.equal(grad, per_sample * weight.reshape(-1, 1))  # the gradient passes unchanged
    for b, pairs in ((0, [(0, 1), (2, 3), (4, 5)]), (1, [(0, 1), (4, 5)])):
        rows = per_sample[b * K:(b + 1) * K]
        estimates = torch.stack([(rows[i] + rows[j]) / 2 for i, j in pairs])  # equal weights within a pair
        expected = estimates.var(0, unbiased=True) / len(pairs)
        assert torch.allclose(holder["goal"][b], expected, rtol=1e-12)


def test_backward_modes_are_validated(map64, query):
    with pytest.raises(InvalidInputError, match="backward must be one of .*'implicit', 'smoothed'"):
        PlanningLayer(map64, backward="unrolled")
    with pytest.raises(InvalidInputError, match="smoothing_samples must be even"):
        PlanningLayer(map64, backward="smoothed", smoothing_samples=3)
    with pytest.raises(InvalidInputError, match="smoothing_samples"):
        PlanningLayer(map64, backward="smoothed", smoothing_samples=0)
    with pytest.raises(InvalidInputError, match="smoothing_sigma"):
        PlanningLayer(map64, backward="smoothed", smoothing_sigma=-0.1)
    with pytest.raises(InvalidInputError, match="one integer seed"):
        PlanningLayer(map64, backward="smoothed", seed=[0, 1])(*query)
    with pytest.raises(InvalidInputError, match="warm_start"):
        PlanningLayer(map64, backward="smoothed")(*query, warm_start=torch.zeros(1, 5, 3, dtype=torch.float64))


def test_smoothed_rows_without_a_valid_pair_carry_no_gradient(map64, query):
    """No polish: no sample converges, so the row has no valid pair; it is counted and gets zeros."""
    start = query[0].clone().requires_grad_(True)
    with pytest.warns(UserWarning, match="2 of 2 perturbed samples .* 1 of 1 rows have no valid pair"):
        out = PlanningLayer(map64, backward="smoothed", smoothing_samples=2, polish_steps=0)(start, query[1])
    assert not bool(out.valid.any()) and not bool(out.samples.valid.any())
    out.length.sum().backward()
    assert start.grad is not None and float(start.grad.abs().max()) == 0.0
    assert bool(torch.isnan(out.grad_variance["start"]).all())  # one pair: no spread to estimate
