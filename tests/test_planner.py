import math

import pytest
import torch

import torchsgfp
from torchsgfp import DiscRobot, InvalidInputError, InvalidQueryError, plan

START, GOAL = [-2.0, -0.5], [12.0, -8.0]


def independent_max_occupancy(occupancy_map, result, b=0, n=40000):
    """Occupancy at every body point of the path module sampled at n times (denser than 1 cm here)."""
    robot = DiscRobot(0.2, num_rim=32)  # finer rim than the planner's robot
    with torch.no_grad():
        q = result.path(torch.linspace(0, 1, n))[b]
        return occupancy_map(robot(q)).max().item()


@pytest.fixture(scope="module")
def default_plan(intel_map):
    return plan(intel_map, START, GOAL, seed=0)


def test_default_intel_query_is_safe_and_reasonable(intel_map, default_plan):
    r = default_plan
    assert bool(r.success[0]), r.reason
    assert r.max_occupancy[0] <= r.p_safe
    assert independent_max_occupancy(intel_map, r) <= r.p_safe + 0.02
    straight = math.dist(START, GOAL)
    assert straight < r.length[0] < 1.5 * straight
    assert r.path.boundary_error().max() < 1e-5
    assert torch.allclose(r.waypoints[0, 0], torch.tensor(START), atol=1e-5)
    assert torch.allclose(r.waypoints[0, -1], torch.tensor(GOAL), atol=1e-5)
    assert r.samples[0] == r.iterations[0] * 20
    assert r.history is not None and r.history.shape[1] == 1
    assert r.map_queries > int(r.samples[0])


def test_waypoints_are_dense_and_max_occupancy_is_read_at_them(intel_map, default_plan):
    body = DiscRobot(0.2)(default_plan.waypoints[0])
    assert (body[1:] - body[:-1]).norm(dim=-1).max() <= torchsgfp.safety.dense.WAYPOINT_STEP_M + 1e-6
    # max_occupancy is read at the waypoints' body points (the certificate covers the sweep between)
    at = intel_map.occupancy(body).max()
    assert float(at) == float(default_plan.max_occupancy[0])
    # and a 1 cm re-check of the polyline between them stays under p_safe (the certificate's promise)
    again = torchsgfp.dense_check(intel_map, DiscRobot(0.2), default_plan.waypoints)
    assert again.configurations >= default_plan.length[0] / 0.01
    assert float(again.max_occupancy[0]) <= default_plan.p_safe


def test_same_seed_same_plan_other_seed_other_samples(intel_map, default_plan):
    again = plan(intel_map, START, GOAL, seed=0)
    assert torch.equal(again.waypoints, default_plan.waypoints)
    other = plan(intel_map, START, GOAL, seed=1)
    assert not torch.equal(other.path.weight, default_plan.path.weight)


def test_a_result_owns_its_features_and_changing_them_changes_no_later_plan(intel_map, default_plan):
    # time features are built once per process and copied into each plan's path
    again = plan(intel_map, START, GOAL, seed=0)
    assert again.path.feature_maps[0] is not default_plan.path.feature_maps[0]
    with torch.no_grad():
        again.path.feature_maps[0].whiten.mul_(2.0)
        again.path.to(torch.float64)
    third = plan(intel_map, START, GOAL, seed=0)
    assert third.path.feature_maps[0].whiten.dtype == torch.float32
    assert torch.equal(third.waypoints, default_plan.waypoints)


def test_batch_of_queries_in_one_call(intel_map):
    starts = torch.tensor([START, [5.0, 0.5], [-2.0, -0.5]])
    goals = torch.tensor([GOAL, [12.0, -8.0], [5.0, 0.3]])
    r = plan(intel_map, starts, goals, seed=0)
    assert r.success.all(), r.reason
    assert r.waypoints.shape[0] == 3 and r.max_occupancy.shape == (3,)
    for b in range(3):
        assert torch.allclose(r.waypoints[b, -1], goals[b], atol=1e-5)


def test_unsafe_plan_is_never_a_success(intel_map):
    # a straight line through the building's central block and almost no iterations
    r = plan(intel_map, START, GOAL, seed=0, offset="line", max_iterations=5)
    assert not bool(r.success[0])
    assert r.max_occupancy[0] > r.p_safe
    assert "dense check" in r.reason[0]


def test_optimiser_moves_a_path_off_a_wall(intel_map):
    # a short straight segment grazing a wall corner: the optimiser must push it clear
    start, goal = torch.tensor([[9.0, -4.4]]), torch.tensor([[12.3, -6.9]])
    line = start[:, None] + torch.linspace(0, 1, 50)[:, None] * (goal - start)[:, None]
    grazing = torchsgfp.dense_check(intel_map, torchsgfp.DiscRobot(0.2), line).max_occupancy[0]
    assert grazing > 0.45
    r = plan(intel_map, start, goal, offset="line", max_iterations=400, seed=3)
    assert bool(r.success[0]), r.reason
    assert r.max_occupancy[0] <= 0.45 < grazing and int(r.iterations[0]) > 0


@pytest.mark.parametrize("start,goal,error,match", [
    ([100.0, 100.0], GOAL, InvalidQueryError, "start .* outside the map"),
    (START, [3.0, -3.0], InvalidQueryError, "goal .* not safe"),
    ([math.nan, 0.0], GOAL, InvalidInputError, "start contains NaN"),
    ([1.0, 2.0, 3.0], GOAL, InvalidInputError, r"start must have shape \(\.\.\., 2\)"),
    ([], GOAL, InvalidInputError, "start is empty"),
    ("here", GOAL, InvalidInputError, "start must be a tensor"),
])
def test_bad_queries_raise_specific_errors(intel_map, start, goal, error, match):
    with pytest.raises(error, match=match):
        plan(intel_map, start, goal)


def test_bad_options_raise(intel_map):
    with pytest.raises(InvalidInputError, match="p_safe"):
        plan(intel_map, START, GOAL, p_safe=1.2)
    with pytest.raises(InvalidInputError, match="offset"):
        plan(intel_map, START, GOAL, offset="teleport")
    with pytest.raises(InvalidInputError, match="occupancy_map"):
        plan("map.png", START, GOAL)
    with pytest.raises(torchsgfp.ScheduleError):
        plan(intel_map, START, GOAL, lr=torchsgfp.RobbinsMonro(0.1, kappa=2.0))


def test_float64_and_grid_maps_plan_too():
    g = torch.zeros(40, 60, dtype=torch.float64)
    g[0, :] = g[-1, :] = g[:, 0] = g[:, -1] = 1.0
    g[:25, 25:28] = 1.0  # a wall with a 1.4 m gap at the top
    m = torchsgfp.OccupancyGrid(g, 0.1)
    r = plan(m, [1.0, 1.0], [5.0, 1.0], seed=0)
    assert r.waypoints.dtype == torch.float64
    assert bool(r.success[0]), r.reason
    assert r.waypoints[0, :, 1].max() > 2.5 + 0.2  # it went round the wall (top at 2.5 m) through the gap


def test_readme_hand_written_loop_clears_a_wall(intel_map):
    from torchsgfp import KernelPath, RobbinsMonro, StochasticFunctionalGradient, surrogate_cost

    robot = DiscRobot(0.2)
    path = KernelPath(torch.tensor([[9.0, -4.4]]), torch.tensor([[12.3, -6.9]]))
    opt = StochasticFunctionalGradient(path.parameters(), lr=RobbinsMonro(0.02, tau=50, kappa=0.6),
                                       p_safe=0.45, projections=[path.fix_boundary])
    gen = torch.Generator().manual_seed(0)
    check = torch.linspace(0, 1, 500)

    def worst():
        with torch.no_grad():
            return intel_map(robot(path(check))).max().item()

    before = worst()
    for _ in range(300):
        t = torch.rand(1, 20, generator=gen)

        def closure():
            s = surrogate_cost(path, intel_map, robot, t, smoothness=2e-4)
            return s.cost, s.occupancy

        opt.step(closure)
    assert before > 0.45 and worst() < 0.45
    assert opt.state["rejected_total"] > 0 and opt.state["accepted_total"] > 0


def test_occupancy_along_a_path_is_differentiable_in_the_map_weights(intel_map):
    # learning code can train a map (or anything upstream) through the planner's objective
    from torchsgfp import surrogate_cost

    m = torchsgfp.HilbertMap()
    m.load_state_dict(intel_map.hilbert.state_dict())
    m.weight.requires_grad_(True)
    r = plan(m, START, GOAL, seed=0)
    r.path.zero_grad(set_to_none=True)
    s = surrogate_cost(r.path, m, DiscRobot(0.2), torch.rand(1, 50, generator=torch.Generator().manual_seed(0)), 0.0)
    s.occupancy.sum().backward()
    assert m.weight.grad is not None and m.weight.grad.abs().sum() > 0
    assert r.path.weight.grad.abs().sum() > 0  # and in the path's weights


def test_a_path_that_wanders_off_is_not_checked_forever_and_fails(intel_map):
    from torchsgfp.safety.dense import MAX_CONFIGURATIONS, dense_check

    wild = torch.tensor([[[-2.0, -0.5], [1e6, 1e6], [12.0, -8.0]]])
    check = dense_check(intel_map, DiscRobot(0.2), wild)
    assert not check.complete and check.configurations <= 1.1 * MAX_CONFIGURATIONS


def test_plan_leaves_the_callers_robot_alone(intel_map):
    robot = DiscRobot(0.2).double()
    plan(intel_map, START, GOAL, robot, seed=0, max_iterations=3)
    assert robot.offsets.dtype == torch.float64


def test_sphere_robot_surface_points_lie_at_its_radius():
    robot = torchsgfp.SphereRobot(0.3)
    q = torch.tensor([[1.0, -2.0, 0.5]])
    body = robot(q)[0]
    assert torch.allclose(body[0], q[0])
    assert torch.allclose((body[1:] - q[0]).norm(dim=-1), torch.full((14,), 0.3))
    with pytest.raises(InvalidInputError, match="radius"):
        torchsgfp.SphereRobot(-1.0)
