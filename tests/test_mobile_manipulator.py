"""The mobile manipulator of robots/: a box base on a planar joint carrying the UR5, in one configuration space."""
import math
from pathlib import Path

import torch

from torchsgfp.robots import load_robot

ROBOTS = Path(__file__).resolve().parents[1] / "robots"


def test_the_base_joints_move_the_whole_robot_rigidly():
    robot = load_robot(ROBOTS / "mobile_ur5.yaml").double()
    assert robot.dof == 9 and robot.joint_names[:3] == ["base_x", "base_y", "base_yaw"]
    lo, hi = robot.joint_limits
    assert bool(lo[:3].isinf().all() and hi[:3].isinf().all())  # the base goes anywhere on the floor
    arm = torch.tensor([0.3, -1.0, 1.2, -0.5, 0.8, 0.1], dtype=torch.float64)
    home = robot.sphere_centres(torch.cat([torch.zeros(3, dtype=torch.float64), arm]))
    x, y, yaw = 1.5, -0.7, 0.6
    moved = robot.sphere_centres(torch.cat([torch.tensor([x, y, yaw], dtype=torch.float64), arm]))
    c, s = math.cos(yaw), math.sin(yaw)
    turn = torch.tensor([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]], dtype=torch.float64)
    torch.testing.assert_close(moved, home @ turn.T + torch.tensor([x, y, 0.0], dtype=torch.float64))


def test_the_arm_stands_on_the_base_box():
    robot = load_robot(ROBOTS / "mobile_ur5.yaml").double()
    poses = robot.link_poses(torch.zeros(9, dtype=torch.float64))
    # the UR5's base link sits on the box's top face: 10 cm of wheel clearance + 30 cm of box
    torch.testing.assert_close(poses["base_link"][:3, 3], torch.tensor([0.15, 0.0, 0.4], dtype=torch.float64))
    base = [i for i, s in enumerate(robot.spheres) if s.link == "base_footprint"]
    centres = robot.sphere_centres(torch.zeros(9, dtype=torch.float64))[base]
    assert float((centres[:, 2] - robot.radii[base]).min()) > 0.05  # clear of the floor
