"""The differentiable planning layer, in float64 on the default Intel query.

Every gradient is checked against central finite differences of the same call (same seed): the
layer reruns the stochastic planner for each perturbed input, so these also test that the polished
stationary point, not the planner's stopping point, is what the gradient describes.
"""
import copy
import gc
import weakref

import pytest
import torch

import torchsgfp
from torchsgfp.errors import InvalidInputError
from torchsgfp.layer import PlanningLayer, _Objective
from torchsgfp.objective import path_energy

START, GOAL = (-2.0, -0.5), (12.0, -8.0)
REL = 0.05  # the required agreement with central differences


@pytest.fixture(scope="module")
def map64(intel_map):
    return copy.deepcopy(intel_map).double()


@pytest.fixture(scope="module")
def query():
    return (torch.tensor([START], dtype=torch.float64), torch.tensor([GOAL], dtype=torch.float64))


def occupancy_along(m, waypoints):
    """The loss of the map test: mean occupancy over the disc's body points along the path."""
    return m(torchsgfp.DiscRobot(0.2).double()(waypoints)).mean()


def central(f, eps):
    return (f(eps) - f(-eps)) / (2 * eps)


def test_hessian_is_exact(map64, query):
    """The structured Hessian equals autograd's dense Hessian of the same objective."""
    out = PlanningLayer(map64, polish_steps=0)(*query)
    p = out.path
    robot = torchsgfp.DiscRobot(0.2).double()
    obj = _Objective(p, map64, robot, 1e-3, 1e-2, 128, barrier=10.0, p_barrier=0.05)  # the barrier active
    fixed = {"path.start": p.start, "path.goal": p.goal, "path.offset_weight": p.offset_weight}
    w = p.weight.detach().clone()
    structured = obj.hessian(fixed, w)[0]
    dense = torch.autograd.functional.hessian(
        lambda x: torch.func.functional_call(obj, fixed, (x.view_as(w),), strict=False).sum(), w.reshape(-1))
    assert (structured - dense).abs().max() <= 1e-10 * dense.abs().max()


def test_polish_reaches_a_safe_stationary_point(map64, query):
    layer = PlanningLayer(map64)
    out = layer(*query)
    assert bool(out.converged.all()) and float(out.gradient_norm.max()) < 1e-9
    assert bool(out.success.all()) and float(out.max_occupancy.max()) <= 0.45
    # the polish moved the path (the planner does not stop at a stationary point of E) ...
    assert (out.waypoints[0, 0] - query[0][0]).abs().max() < 1e-9
    assert (out.waypoints[0, -1] - query[1][0]).abs().max() < 1e-9
    assert float(out.length) == pytest.approx(float(out.planned.length), rel=0.05)
    # ... and the same seed gives the same polished path
    again = layer(*query)
    assert torch.equal(again.waypoints, out.waypoints)


def test_length_gradient_matches_central_differences(map64, query):
    start, goal = query
    direction = torch.tensor([[0.6, -0.8]], dtype=torch.float64)
    layer = PlanningLayer(map64)
    g = goal.clone().requires_grad_(True)
    s = start.clone().requires_grad_(True)
    out = layer(s, g)
    out.length.sum().backward()
    analytic = float((g.grad * direction).sum())
    assert torch.isfinite(g.grad).all() and torch.isfinite(s.grad).all()
    numeric = central(lambda e: float(layer(start, goal + e * direction).length), 1e-4)
    assert analytic == pytest.approx(numeric, rel=REL)


def test_map_gradient_matches_central_differences(map64, query):
    """d(mean occupancy along the path) / d(map weights) along a random direction."""
    m = copy.deepcopy(map64)
    m.hilbert.weight.requires_grad_(True)
    direction = torch.randn(m.hilbert.weight.shape, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    out = PlanningLayer(m)(*query)
    assert m.hilbert.weight.grad is None  # the layer writes no .grad
    occupancy_along(m, out.waypoints).backward()
    analytic = float((m.hilbert.weight.grad * direction).sum())
    assert torch.isfinite(m.hilbert.weight.grad).all()

    def loss(eps):
        moved = copy.deepcopy(map64)
        with torch.no_grad():
            moved.hilbert.weight.add_(eps * direction)
        return float(occupancy_along(moved, PlanningLayer(moved)(*query).waypoints))

    numeric = central(loss, 1e-5)
    assert abs(numeric) > 1e-6  # the direction matters to the path
    assert analytic == pytest.approx(numeric, rel=REL)


def test_warm_start_gradient_matches_central_differences(map64, query):
    """Gradient of the length with respect to the interior of a warm start (offset waypoints)."""
    layer = PlanningLayer(map64)
    dense = layer(*query).waypoints.detach()
    base = torch.cat([dense[:, :-1:8], dense[:, -1:]], 1)  # a warm start of 33 waypoints near the path
    bend = torch.zeros_like(base)
    bend[:, 1:-1] = torch.randn(bend[:, 1:-1].shape, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    warm = base.clone().requires_grad_(True)
    layer(*query, warm_start=warm).length.sum().backward()
    analytic = float((warm.grad * bend).sum())
    numeric = central(lambda e: float(layer(*query, warm_start=base + e * bend).length), 1e-4)
    assert abs(numeric) > 1e-6
    assert analytic == pytest.approx(numeric, rel=REL)


def test_query_polished_alone_or_in_a_batch(map64, query):
    """Each query's polish is its own: batched with another query it gives the path it gives alone."""
    layer = PlanningLayer(map64)
    other = (torch.tensor([[-6.0, 0.3]], dtype=torch.float64), torch.tensor([[10.5, -2.5]], dtype=torch.float64))
    both = layer(torch.cat([other[0], query[0]]), torch.cat([other[1], query[1]]))
    alone = layer(*query)
    assert bool(both.converged.all()) and bool(alone.converged.all())
    assert (both.waypoints[1] - alone.waypoints[0]).abs().max() < 1e-9


def test_no_side_effects(map64, query):
    m = copy.deepcopy(map64)
    robot = torchsgfp.DiscRobot(0.2).float()  # the layer works on a float64 copy
    weight_before = m.hilbert.weight.detach().clone()
    offsets_before = robot.offsets.clone()
    start = query[0].clone().requires_grad_(True)
    out = PlanningLayer(m, robot)(start, query[1])
    assert start.grad is None and m.hilbert.weight.grad is None
    assert m.hilbert.weight.requires_grad == map64.hilbert.weight.requires_grad
    assert torch.equal(m.hilbert.weight, weight_before)
    assert robot.offsets.dtype == torch.float32 and torch.equal(robot.offsets, offsets_before)
    assert out.waypoints.requires_grad  # through the start only


def test_bad_input_names_the_argument(map64, query):
    with pytest.raises(InvalidInputError, match="backward"):
        PlanningLayer(map64, backward="unrolled-everything")
    with pytest.raises(InvalidInputError, match="ridge"):
        PlanningLayer(map64, ridge=0.0)
    with pytest.raises(InvalidInputError, match="waypoints"):
        PlanningLayer(map64)(*query, warm_start=torch.zeros(1, 5, 3, dtype=torch.float64))


def test_path_energy_of_a_straight_line(map64):
    """``U_dyn`` of a straight line is ``|goal - start|^2 / 2``; ``U_obs`` matches a fine quadrature."""
    start = torch.tensor([[-2.0, -0.5]], dtype=torch.float64)
    goal = torch.tensor([[3.0, -0.2]], dtype=torch.float64)
    path = torchsgfp.KernelPath(start, goal)
    robot = torchsgfp.DiscRobot(0.2).double()
    u_dyn = path_energy(path, map64, robot, 1.0) - path_energy(path, map64, robot, 0.0)
    assert float(u_dyn.detach()) == pytest.approx(0.5 * float((goal - start).square().sum()), rel=1e-12)
    t = torch.linspace(0, 1, 20001, dtype=torch.float64)
    line = start + t[:, None] * (goal - start)
    fine = torch.trapezoid(map64.occupancy(robot(line)).sum(-1), t)
    assert float(path_energy(path, map64, robot, 0.0).detach()) == pytest.approx(float(fine), rel=1e-3)


def test_offset_weight_for_is_differentiable(map64):
    """``KernelPath.offset_weight_for`` equals what ``fit_offset`` stores, and passes gradcheck."""
    start = torch.tensor([[0.0, 0.0]], dtype=torch.float64)
    goal = torch.tensor([[4.0, 1.0]], dtype=torch.float64)
    path = torchsgfp.KernelPath(start, goal, torchsgfp.time_features(num_features=8, lengthscale=0.2,
                                                                     dtype=torch.float64))
    u = torch.linspace(0, 1, 6, dtype=torch.float64)[None, :, None]
    wp = start[:, None] + u * (goal - start)[:, None] + torch.sin(3 * u) * torch.tensor([0.0, 1.0], dtype=torch.float64)
    path.fit_offset(wp)
    assert torch.allclose(path.offset_weight_for(wp), path.offset_weight)
    inner = wp[:, 1:-1].clone().requires_grad_(True)
    f = lambda x: path.offset_weight_for(torch.cat([wp[:, :1], x, wp[:, -1:]], 1))
    assert torch.autograd.gradcheck(f, (inner,))


def test_backward_memory_does_not_grow_with_iterations(map64, query):
    """What autograd keeps for backward is the same after 3 or 100 polish steps (nothing unrolled)."""
    def kept_bytes(steps):
        saved = []

        def pack(t):
            saved.append((weakref.ref(t), t.numel() * t.element_size()))
            return t

        goal = query[1].clone().requires_grad_(True)
        with torch.autograd.graph.saved_tensors_hooks(pack, lambda t: t):
            out = PlanningLayer(map64, polish_steps=steps, invalid_rows="keep")(query[0], goal)  # 3 steps: unconverged, unmasked
        gc.collect()  # the polish's own graphs are gone: what is left is kept for the backward
        alive = {id(r()): n for r, n in saved if r() is not None}
        return sum(alive.values()), out

    few, out_few = kept_bytes(3)
    many, out_many = kept_bytes(100)
    assert int(out_many.polish_steps) > int(out_few.polish_steps)
    assert 0 < few == many


def test_float32_polish_converges(intel_map, query):
    """In float32 the polish reaches the dtype's tolerance and the gradient is finite."""
    m = copy.deepcopy(intel_map).float()
    goal = query[1].float().requires_grad_(True)
    out = PlanningLayer(m)(query[0].float(), goal)
    assert out.waypoints.dtype == torch.float32
    assert bool(out.converged.all()) and bool(out.success.all())
    out.length.sum().backward()
    assert torch.isfinite(goal.grad).all() and goal.grad.abs().max() > 0
