"""A network learns from the planning layer's gradients alone (every parameter gets one), and
experiments/learn_through_layer.py runs end to end on a tiny setting as a user runs it."""
from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest
import torch

import torchsgfp
from torchsgfp.path import resample_by_arc_length
from torchsgfp.problem import Query, offset_waypoints

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


class Bend(torch.nn.Module):
    """A small proposer: the coarse route plus a bend ``sin(pi s) * mlp(start, goal)``, ``(B, K, 2)``."""

    def __init__(self, points: int, dtype: torch.dtype):
        super().__init__()
        self.points = points
        self.mlp = torch.nn.Sequential(torch.nn.Linear(4, 16, dtype=dtype), torch.nn.Tanh(),
                                       torch.nn.Linear(16, 2 * points, dtype=dtype))

    def forward(self, route: torch.Tensor, start: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        s = torch.linspace(0, 1, self.points, dtype=route.dtype)[None, :, None]
        bend = self.mlp(torch.cat([start, goal], -1)).view(len(start), self.points, 2)
        return route + torch.sin(torch.pi * s) * bend


def test_every_network_parameter_gets_a_gradient_through_the_layer(intel_map):
    robot = torchsgfp.problem.default_robot(2).to(intel_map.bounds().dtype)
    start, goal = torchsgfp.sample_queries(intel_map, 2, robot, generator=torch.Generator().manual_seed(3),
                                           min_distance=3.0)
    route = offset_waypoints(intel_map, Query(start, goal, robot, torchsgfp.P_SAFE, 0.0), "search")[0]
    torch.manual_seed(0)
    net = Bend(16, start.dtype)
    with torch.no_grad():  # a small bend: the proposal stays near the route
        net.mlp[-1].weight.mul_(0.01)
        net.mlp[-1].bias.zero_()
    proposal = net(resample_by_arc_length(route, 16), start, goal)
    layer = torchsgfp.PlanningLayer(intel_map, robot, seed=0, num_times=256, num_waypoints=32,
                                    max_iterations=15, check_offset=True)
    result = layer(start, goal, warm_start=proposal)
    assert bool(result.valid.any())
    straight = (goal - start).norm(dim=-1)
    assert bool((result.length[result.valid] >= straight[result.valid]).all())  # never shorter than the line
    loss = result.length[result.valid].sum()
    grads = torch.autograd.grad(loss, list(net.parameters()))
    for (name, _), g in zip(net.named_parameters(), grads):
        assert torch.isfinite(g).all(), name
        assert float(g.abs().max()) > 0, f"{name} got no gradient through the layer"
    assert all(p.grad is None for p in intel_map.parameters())  # the map was not written to


@pytest.mark.slow
def test_the_script_runs_end_to_end_on_a_tiny_setting(tmp_path):
    argv = [sys.executable, "-m", "experiments.learn_through_layer", "--out", str(tmp_path), "--train", "8",
            "--imitation-train", "4", "--imitation-steps", "5", "--heldout", "2", "--steps", "2", "--batch", "2"]
    done = subprocess.run(argv, cwd=ROOT, capture_output=True, text=True, timeout=900,
                          env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert done.returncode == 0, done.stderr[-3000:]
    with open(tmp_path / "result.json") as fh:
        result = json.load(fh)
    assert result["heldout_queries"] == 2 and len(result["rows"]) == 2
    assert result["heldout_map"] == "aces-corrected.log.gz"
    curve = result["training"]["curve"]
    assert len(curve) == 2 and all(c["grad_norm"] > 0 for c in curve)
    for key in ("default", "route", "imitation", "through_layer"):
        assert 0 <= result[key]["success_rate"] <= 1
        assert all(row[key]["samples"] >= 0 for row in result["rows"])
    assert (tmp_path / "learn_through_layer.png").stat().st_size > 0
