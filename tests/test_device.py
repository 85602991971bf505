"""The library on the test device: ``TORCHSGFP_TEST_DEVICE=cuda pytest`` runs these on a GPU.

Without the variable they run on the CPU. Asking for CUDA on a machine without it skips them, saying so.
"""
import os

import pytest
import torch

import torchsgfp
from torchsgfp import DiscRobot, rng

DEVICE = os.environ.get("TORCHSGFP_TEST_DEVICE", "cpu")


@pytest.fixture(scope="module")
def device():
    if DEVICE.startswith("cuda") and not torch.cuda.is_available():
        pytest.skip(f"TORCHSGFP_TEST_DEVICE={DEVICE} but CUDA is not available on this machine")
    return torch.device(DEVICE)


@pytest.fixture(scope="module")
def device_map(intel_map, device):
    return intel_map.to(device) if device.type != "cpu" else intel_map


def test_random_streams_are_drawn_on_the_device_and_match_the_cpu(device):
    seeds, counter = rng.query_seeds(7, 3, device), torch.tensor([0, 1, 2], device=device)
    u = rng.uniform(seeds, counter, 50, torch.float64)
    assert u.device.type == device.type and ((u >= 0) & (u < 1)).all()
    cpu = rng.uniform(seeds.cpu(), counter.cpu(), 50, torch.float64)
    assert torch.equal(u.cpu(), cpu)  # integer hashing: the same draws on every device


def test_map_query_and_its_gradient_stay_on_the_device(device_map, device):
    x = torch.tensor([[-2.0, -0.5], [12.0, -8.0]], device=device, requires_grad=True)
    p = device_map(x)
    (g,) = torch.autograd.grad(p.sum(), x)
    assert p.device.type == device.type and g.device.type == device.type and torch.isfinite(g).all()
    assert device_map.bounds().device.type == device.type


def test_map_call_works_under_vmap_and_on_meta(intel_map):
    x = torch.randn(4, 5, 2)
    batched = torch.func.vmap(intel_map)(x)
    assert torch.allclose(batched, intel_map.occupancy(x))
    grid = torchsgfp.OccupancyGrid(torch.rand(20, 30), resolution=0.1).to("meta")
    assert grid(torch.zeros(7, 2, device="meta")).shape == (7,)


def test_plan_on_the_device(device_map, device, intel_poses):
    start, goal = intel_poses[:3].to(device), intel_poses[-3:].to(device)
    result = torchsgfp.plan(device_map, start, goal, DiscRobot(0.2))
    assert result.waypoints.device.type == device.type
    assert result.max_occupancy.device.type == device.type
    assert result.success.all(), result.reason
    cpu = torchsgfp.plan(device_map.cpu() if device.type != "cpu" else device_map, start.cpu(), goal.cpu())
    assert torch.allclose(result.length.cpu(), cpu.length, rtol=0.05)  # different kernels, same plans


def test_sample_queries_on_the_device(device_map, device):
    gen = torch.Generator(device=device).manual_seed(0)
    start, goal = torchsgfp.sample_queries(device_map, 5, DiscRobot(0.2), generator=gen)
    assert start.device.type == device.type and start.shape == (5, 2) and goal.shape == (5, 2)
