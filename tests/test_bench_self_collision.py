"""experiments/bench_self_collision.py: the pybullet judge of the shipped arms' self-collision."""
from __future__ import annotations

import os
import sys

import pytest
import torch

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "experiments"))
import bench_self_collision as bench  # noqa: E402

from torchsgfp.robots import load_robot  # noqa: E402
from torchsgfp.robots.self_collision import reference_configuration  # noqa: E402


def test_the_judge_sees_the_folded_hand_and_a_link_in_the_floor():
    robot = load_robot(bench.ARMS["panda"]).double()
    judge = bench.Judge(bench.ARMS["panda"], robot)
    try:
        home = reference_configuration(robot)  # the middle of the joint limits
        folded = torch.tensor([2.771, -1.131, 2.638, -3.117, 0.147, 0.507, -0.321], dtype=torch.float64)
        assert judge.self_distance(home)[0] > 0.01 and judge.floor_distance(home) == bench.REACH_M  # far
        depth, pairs = judge.self_distance(folded)
        assert depth < -0.01 and "panda_link2-panda_hand" in pairs
        zero = torch.zeros(7, dtype=torch.float64)  # joint 6 at its stop: link 5 and the hand's meshes overlap
        depth, pairs = judge.self_distance(zero)
        assert depth < -0.04 and "panda_link5-panda_hand" in pairs and not judge.reference
        down = torch.tensor([0.0, 1.8, 0.0, -0.1, 0.0, 1.0, 0.0], dtype=torch.float64)  # reaching into the floor
        assert judge.floor_distance(down) < -0.05
    finally:
        judge.close()


@pytest.mark.slow
def test_no_panda_self_contact_deeper_than_a_millimetre_is_called_free():
    result = bench.run_arm("panda", uniform=100, near=100, floor_near=20, seed=1)
    for name in ("uniform", "near", "floor_near"):
        assert result[name]["missed"] == 0 and result[name]["floor_missed"] == 0, result[name]
    assert result["near"]["pybullet_colliding"] >= 20 and result["uniform"]["pybullet_colliding"] >= 5
