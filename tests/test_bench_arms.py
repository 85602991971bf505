"""experiments/bench_arms.py: the exact clearance, the smoothness measure, the drawn queries and an
OMPL plan it reports as valid, on the real tabletop scene and Panda description."""
from __future__ import annotations

import math
import os
import sys

import pytest
import torch

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "experiments"))
import bench_arms  # noqa: E402

from torchsgfp.check import densify  # noqa: E402
from torchsgfp.robots import load_robot  # noqa: E402
from torchsgfp.robots.self_collision import penetration  # noqa: E402
from torchsgfp.worlds import Box, Cylinder, Scene  # noqa: E402


def test_sphere_clearance_matches_hand_computation():
    scene = Scene([Box((0.0, 0.0, 0.0), (2.0, 2.0, 2.0)), Cylinder((5.0, 0.0, 0.0), 1.0, 2.0)],
                  bounds=[[-10, -10, -10], [10, 10, 10]])
    # each row one sphere alone: beside the box face, off its edge, inside it, beyond the cylinder's rim corner
    centres = torch.tensor([[[2.5, 0.0, 0.0]], [[2.0, 2.0, 0.5]], [[0.5, 0.0, 0.0]], [[5.0, 3.0, 2.0]]],
                           dtype=torch.float64)
    radii = torch.tensor([0.5], dtype=torch.float64)
    got = bench_arms.sphere_clearance(scene, centres, radii)
    # box: 2.5 - 1 - 0.5; edge (1, 1) away in x and y: sqrt(2) - 0.5; inside, 0.5 from the face:
    # -0.5 - 0.5; cylinder: 2 out radially, 1 above the top: sqrt(5) - 0.5 (the box is farther)
    want = torch.tensor([1.0, math.sqrt(2) - 0.5, -1.0, math.sqrt(5) - 0.5], dtype=torch.float64)
    torch.testing.assert_close(got, want)
    # several spheres at once: the least of them
    both = bench_arms.sphere_clearance(scene, centres[[0, 2], 0][None], torch.tensor([0.5, 0.1], dtype=torch.float64))
    assert float(both[0]) == pytest.approx(-0.6)


def test_smoothness_of_a_line_and_an_arc():
    line = torch.linspace(0, 1, 7, dtype=torch.float64)[:, None] * torch.tensor([1.0, -2.0, 0.5], dtype=torch.float64)
    assert bench_arms.smoothness(line) == pytest.approx(0.0, abs=1e-9)
    rho = 0.8
    theta = torch.linspace(0, math.pi / 2, 2001, dtype=torch.float64)
    arc = rho * torch.stack([theta.cos(), theta.sin()], -1)
    L = rho * math.pi / 2
    # |d^2q/ds^2| = L^2 / rho along the whole arc, s in [0, 1]
    assert bench_arms.smoothness(arc) == pytest.approx(L ** 4 / rho ** 2, rel=0.02)


@pytest.fixture(scope="module")
def panda_exact():
    return bench_arms.ExactScene(bench_arms.tabletop_scene(), load_robot(bench_arms.TASKS["panda"].robot).to(torch.float64))


def test_drawn_pairs_are_valid_and_reproducible(panda_exact):
    starts, goals = bench_arms.draw_pairs(panda_exact, 3, 5, panda_exact.scene.bounds())
    again, _ = bench_arms.draw_pairs(panda_exact, 1, 5, panda_exact.scene.bounds())
    torch.testing.assert_close(again[0], starts[0])  # the first pairs of a larger run
    q = torch.cat([starts, goals])
    robot, scene = panda_exact.robot, panda_exact.scene
    centres = robot.sphere_centres(q)
    # hand-rolled per primitive, independently of Scene.signed_distance
    gaps = torch.stack([p.signed_distance(centres) for p in scene.primitives]).amin(0) - robot.radii
    assert bool((gaps > 0).all())
    assert bool((penetration(robot, q) == 0).all())
    lo, hi = robot.joint_limits
    assert bool(((q >= lo) & (q <= hi)).all())
    assert bool(((robot(q) >= scene.bounds()[0]) & (robot(q) <= scene.bounds()[1])).all())


def test_ompl_plan_reported_valid_is_collision_free(panda_exact):
    starts, goals = bench_arms.draw_pairs(panda_exact, 1, 0, panda_exact.scene.bounds())
    claimed, waypoints, reason = bench_arms.plan_ompl(panda_exact, "rrtconnect", starts[0], goals[0], 5.0, seed=0)
    assert claimed, reason
    torch.testing.assert_close(waypoints[0], starts[0])
    torch.testing.assert_close(waypoints[-1], goals[0])
    robot, scene = panda_exact.robot, panda_exact.scene
    dense = densify(waypoints.unsqueeze(0), robot, 0.002)[0]  # finer than the validator's 1 cm
    gaps = torch.stack([p.signed_distance(robot.sphere_centres(dense)) for p in scene.primitives]).amin(0)
    assert float((gaps - robot.radii).min()) > 0
    assert float(penetration(robot, dense).max()) == 0
    row = bench_arms.measure(panda_exact, waypoints)
    assert row["clearance_m"] > 0 and row["self_collision_free"] and row["inside_limits"]


def test_an_edge_through_an_obstacle_is_refused(panda_exact):
    robot = panda_exact.robot
    q = bench_arms.draw_pairs(panda_exact, 1, 1, panda_exact.scene.bounds())[0][0].clone()
    q[0] = 0.0  # joint 1 turns the whole arm about z: nothing else changes, self-collision included
    centres = robot.sphere_centres(q)
    far = int(centres[:, :2].norm(dim=-1).argmax())  # the sphere farthest from the axis
    box = Scene([Box(tuple(centres[far].tolist()), (0.01, 0.01, 0.01))], bounds=[[-2, -2, -2], [2, 2, 2]])
    exact = bench_arms.ExactScene(box, robot)
    a, b = q.clone(), q.clone()
    a[0], b[0] = -1.0, 1.0  # both ends clear of the box, the middle of the edge (q) in it
    assert exact.state(a.tolist(), robot.dof) and exact.state(b.tolist(), robot.dof)
    assert not exact.state(q.tolist(), robot.dof)
    assert not exact.motion(a.tolist(), b.tolist(), robot.dof)
    assert exact.motion(a.tolist(), a.tolist(), robot.dof)


def test_summary_counts_only_measured_successes():
    rows = [{"success": True, "claimed": True, "time_s": 1.0, "cpu_s": 0.5, "clearance_m": 0.05,
             "self_collision_free": True, "length_rad": 2.0, "smoothness": 4.0},
            {"success": False, "claimed": True, "time_s": 3.0, "cpu_s": 0.1, "clearance_m": -0.01,
             "self_collision_free": False, "length_rad": 1.0, "smoothness": 1.0},
            {"success": False, "claimed": False, "time_s": 5.0, "cpu_s": 2.0}]
    s = bench_arms.summarise(rows)
    assert s["success_rate"] == pytest.approx(1 / 3) and s["claimed_rate"] == pytest.approx(2 / 3)
    assert s["median_time_s"] == 3.0 and s["median_success_time_s"] == 1.0  # every query; the successes
    assert s["median_cpu_s"] == 0.5  # every query's CPU time
    assert s["min_clearance_m"] == 0.05 and s["median_length_rad"] == 2.0  # over the successes only
    assert s["self_collision_free_rate"] == 0.5  # over the two paths returned


def test_tabletop_has_its_floor_and_the_arms_bases_clear_it():
    scene = bench_arms.tabletop_scene()
    assert float(scene.signed_distance(torch.tensor([[1.5, 1.5, -0.01]], dtype=torch.float64))) < 0  # under the floor
    for name in ("panda", "iiwa", "ur5"):
        exact = bench_arms.ExactScene(scene, load_robot(bench_arms.TASKS[name].robot).to(torch.float64))
        assert 0 < exact.base_clearance() < 0.02, name  # the base spheres stand just above the floor


def test_mobile_pairs_move_the_base_within_its_box_and_are_valid():
    task = bench_arms.TASKS["mobile"]
    scene = task.scene()
    exact = bench_arms.ExactScene(scene, load_robot(task.robot).to(torch.float64))
    box = bench_arms.sampling_box(exact.robot, task)
    assert box.shape == (2, 9) and bool(box.isfinite().all())
    starts, goals = bench_arms.draw_pairs(exact, 4, 0, scene.bounds(), box)
    q = torch.cat([starts, goals])
    assert bool(((q >= box[0]) & (q <= box[1])).all())
    assert float(q[:, :2].std(0).min()) > 0.3  # the base goes places: not all at the origin
    centres = exact.robot.sphere_centres(q)
    gaps = torch.stack([p.signed_distance(centres) for p in scene.primitives]).amin(0) - exact.robot.radii
    assert bool((gaps > 0).all()) and bool((penetration(exact.robot, q) == 0).all())


def test_pairs_that_must_put_the_upper_arm_into_the_floor_are_not_drawn():
    task = bench_arms.TASKS["mobile"]
    scene = task.scene()
    exact = bench_arms.ExactScene(scene, load_robot(task.robot).to(torch.float64))
    box = bench_arms.sampling_box(exact.robot, task)
    blocking = bench_arms.blocking_values(exact, box)
    lift = exact.robot.joint_names.index("shoulder_lift_joint")
    assert any(abs(v - math.pi / 2) < 1e-9 for v in blocking[lift])  # pointing straight down
    assert all(not values for j, values in enumerate(blocking) if j != lift)
    # with the lift at pi / 2 the upper arm is in the floor whatever the other joints
    q = box[0] + (box[1] - box[0]) * torch.rand(200, 9, generator=torch.Generator().manual_seed(3), dtype=torch.float64)
    q[:, lift] = math.pi / 2
    assert not bool(exact.valid(q).any())
    start, goal = q[0].clone(), q[1].clone()
    start[lift], goal[lift] = 1.0, 2.0
    assert not bench_arms.feasible(blocking, start, goal)
    goal[lift] = 1.2
    assert bench_arms.feasible(blocking, start, goal)
    starts, goals = bench_arms.draw_pairs(exact, 20, 0, scene.bounds(), box)
    assert all(bench_arms.feasible(blocking, a, b) for a, b in zip(starts, goals))
