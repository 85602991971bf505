"""plan(compile=True): the map query under torch.compile, compiled once for every batch size."""
import torch
from torch._dynamo.utils import counters

import torchsgfp
from torchsgfp.maps import compiled


def test_compiled_plans_match_eager_ones_and_do_not_recompile(intel_map, intel_poses):
    start, goal = intel_poses[:4], intel_poses[-4:]
    eager = torchsgfp.plan(intel_map, start, goal)
    fast = torchsgfp.plan(intel_map, start, goal, compile=True)  # compiles: one graph per grad mode
    assert fast.success.all() and eager.success.all(), (fast.reason, eager.reason)
    assert torch.allclose(fast.length, eager.length, rtol=0.05)
    graphs = counters["stats"]["unique_graphs"]
    assert graphs > 0  # it did compile
    again = torchsgfp.plan(intel_map, intel_poses[4:7], intel_poses[-7:-4], compile=True)  # another batch size
    assert again.success.all(), again.reason
    assert counters["stats"]["unique_graphs"] == graphs  # nothing compiled again
    x = torch.rand(1000, 2, dtype=intel_map.bounds().dtype) * 10
    assert torch.allclose(compiled(intel_map).occupancy(x), intel_map.occupancy(x), atol=1e-6)
