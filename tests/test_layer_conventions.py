"""The planning layer and plan() under torch's conventions: grad modes, masks of invalid rows,
double backward, dtypes kept through state dicts, parameters that require grad."""
import copy

import pytest
import torch

import torchsgfp
from torchsgfp.layer import PlanningLayer

from test_layer import GOAL, START, map64, query  # noqa: F401  (the layer tests' float64 map and query)


@pytest.mark.parametrize("mode", [torch.no_grad, torch.inference_mode])
def test_plan_runs_under_no_grad_and_inference_mode(intel_map, mode):
    start, goal = torch.tensor([START]), torch.tensor([GOAL])
    plain = torchsgfp.plan(intel_map, start, goal)
    with mode():
        quiet = torchsgfp.plan(intel_map, start, goal)
    assert bool(quiet.success.all()) and torch.equal(quiet.waypoints, plain.waypoints)
    assert torch.is_grad_enabled()  # the caller's mode is back


@pytest.mark.parametrize("mode", [torch.no_grad, torch.inference_mode])
def test_layer_runs_under_no_grad_and_inference_mode(map64, query, mode):
    layer = PlanningLayer(map64)
    plain = layer(*query)
    with mode():
        quiet = layer(*query)
    assert bool(quiet.valid.all()) and not quiet.waypoints.requires_grad
    assert torch.allclose(quiet.waypoints, plain.waypoints.detach(), atol=1e-12)


def test_invalid_rows_carry_no_gradient_and_are_counted(map64, query):
    start = query[0].clone().requires_grad_(True)
    with pytest.warns(UserWarning, match="1 of 1 rows are not valid"):
        out = PlanningLayer(map64, polish_steps=0)(start, query[1])  # no polish: not converged
    assert not bool(out.valid.any())
    out.length.sum().backward()
    assert start.grad is not None and float(start.grad.abs().max()) == 0.0


def test_keep_gives_the_invalid_rows_gradient(map64, query):
    start = query[0].clone().requires_grad_(True)
    out = PlanningLayer(map64, polish_steps=0, invalid_rows="keep")(start, query[1])
    out.length.sum().backward()
    assert float(start.grad.abs().max()) > 0


def test_valid_rows_keep_their_gradient_beside_invalid_ones(map64, query):
    """A start in a wall (invalid) next to a good query: the good row's gradient is untouched."""
    wall = torch.tensor([[-10.4, 0.0]], dtype=torch.float64)
    with torch.no_grad():
        inside = map64.verdict_occupancy(torchsgfp.DiscRobot(0.2).double()(wall)).amax()
    assert float(inside) > 0.45  # the premise: that start is unsafe
    start = torch.cat([query[0], wall]).requires_grad_(True)
    goal = torch.cat([query[1], query[1]])
    with pytest.warns(UserWarning, match="1 of 2 rows"):
        out = PlanningLayer(map64)(start, goal)
    assert out.valid.tolist() == [True, False]
    out.length.sum().backward()
    assert float(start.grad[0].abs().max()) > 0 and float(start.grad[1].abs().max()) == 0.0


def test_double_backward_raises(map64, query):
    goal = query[1].clone().requires_grad_(True)
    out = PlanningLayer(map64)(query[0], goal)
    with pytest.raises(RuntimeError, match="first order"):
        torch.autograd.grad(out.length.sum(), goal, create_graph=True)


def test_load_state_dict_keeps_the_modules_dtype(intel_map):
    target = copy.deepcopy(intel_map).double()
    target.load_state_dict(intel_map.state_dict())  # a float32 state into a float64 map
    assert target.hilbert.extent.dtype == torch.float64 and target.hilbert.weight.dtype == torch.float64
    assert all(t.dtype == torch.float64 for t in target.state_dict().values()
               if isinstance(t, torch.Tensor) and t.is_floating_point())


def test_loaded_maps_parameters_require_grad(intel_map, tmp_path):
    assert all(p.requires_grad for p in intel_map.parameters())
    intel_map.save(tmp_path / "m.pt")
    again = torchsgfp.HilbertMap.load(str(tmp_path / "m.pt"))
    assert all(p.requires_grad for p in again.parameters())
    assert torch.equal(again.weight, intel_map.hilbert.weight)


def test_energy_function_works_under_torch_func(map64, query):
    from torch.func import grad, jvp, vmap

    from torchsgfp.layer import energy_function
    two = (torch.cat([query[0], query[0] + 0.3]), torch.cat([query[1], query[1]]))
    out = PlanningLayer(map64)(*two)
    energy, params = energy_function(out)
    w = out.weight.detach()
    g = grad(lambda x: energy(params, x).sum())(w)
    assert float(g.abs().max()) < 1e-6  # W* is stationary
    # d E / d goal by torch.func against central differences
    dg = grad(lambda goal: energy({**params, "path.goal": goal}, w).sum())(params["path.goal"])
    eps = 1e-5
    step = torch.zeros_like(params["path.goal"])
    step[0, 0] = eps
    fd = (energy({**params, "path.goal": params["path.goal"] + step}, w).sum()
          - energy({**params, "path.goal": params["path.goal"] - step}, w).sum()) / (2 * eps)
    assert float(dg[0, 0]) == pytest.approx(float(fd), rel=1e-4, abs=1e-8)
    # forward mode: the directional derivative in a map direction equals grad . direction
    direction = torch.randn_like(params["map.reading.weight"], generator=torch.Generator().manual_seed(0))
    _, tangent = jvp(lambda mw: energy({**params, "map.reading.weight": mw}, w).sum(), (params["map.reading.weight"],), (direction,))
    gm = grad(lambda mw: energy({**params, "map.reading.weight": mw}, w).sum())(params["map.reading.weight"])
    assert float(tangent) == pytest.approx(float((gm * direction).sum()), rel=1e-8)
    # vmap over queries equals the batched call
    per = {k: v for k, v in params.items() if k.startswith("path.")}
    shared = {k: v for k, v in params.items() if k.startswith("map.")}
    mapped = vmap(lambda st, go, ow, wi: energy({**shared, "path.start": st[None], "path.goal": go[None],
                                                 "path.offset_weight": ow[None]}, wi[None])[0])(
        per["path.start"], per["path.goal"], per["path.offset_weight"], w)
    assert torch.allclose(mapped, energy(params, w), rtol=1e-10)
