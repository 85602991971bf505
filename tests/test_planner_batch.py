"""plan() as a library call in a batch: no side effects, independent queries, per-query failures."""
import copy

import pytest
import torch

import torchsgfp
from torchsgfp import DiscRobot, InvalidQueryError, OccupancyGrid, plan
from torchsgfp.safety.dense import distinct_length

WALL = [3.0, -3.0]  # inside the central block of the Intel lab
OFF_MAP = [100.0, 100.0]


@pytest.fixture(scope="module")
def queries(intel_poses):
    pick = torch.randperm(len(intel_poses), generator=torch.Generator().manual_seed(7))[:8]
    return intel_poses[pick[:4]], intel_poses[pick[4:]]


def test_sample_queries_are_free_reproducible_and_far_enough(intel_map):
    robot = DiscRobot(0.2)
    a = torchsgfp.sample_queries(intel_map, 16, robot, generator=torch.Generator().manual_seed(3), min_distance=2.0)
    b = torchsgfp.sample_queries(intel_map, 8, robot, generator=torch.Generator().manual_seed(3), min_distance=2.0)
    assert a[0].shape == (16, 2) and a[1].shape == (16, 2)
    assert torch.equal(a[0][:8], b[0]) and torch.equal(a[1][:8], b[1])  # the first pairs do not depend on n
    assert ((a[1] - a[0]).norm(dim=-1) >= 2.0).all()
    for q in a:
        assert (intel_map.occupancy(robot(q)).amax(-1) <= 0.45).all()
        assert intel_map.contains(robot(q)).all()


def test_plan_leaves_the_callers_tensors_and_modules_alone(intel_map, queries):
    occupancy_map = copy.deepcopy(intel_map)
    weight = occupancy_map.hilbert.weight
    weight.requires_grad_(True)
    robot = DiscRobot(0.2)
    start = queries[0][:1].clone().requires_grad_(True)
    goal = queries[1][:1].clone()
    def tensors(module):
        return {k: v.detach().clone() for k, v in [*module.named_parameters(), *module.named_buffers()]}

    before_map, before_robot = tensors(occupancy_map), tensors(robot)
    result = plan(occupancy_map, start, goal, robot)
    assert result.iterations[0] > 0
    assert weight.grad is None and weight.requires_grad and start.grad is None and start.requires_grad
    assert not goal.requires_grad
    for module, before in ((occupancy_map, before_map), (robot, before_robot)):
        after = tensors(module)
        assert after.keys() == before.keys()
        assert all(torch.equal(after[k], before[k]) for k in before)


def _plans(result):
    """Per query: its waypoints without the padding its batch adds, success, status, iterations, samples."""
    keep = distinct_length(result.waypoints).tolist()
    return [(result.waypoints[b, :k], bool(result.success[b]), int(result.status[b]), int(result.iterations[b]),
             int(result.samples[b])) for b, k in enumerate(keep)]


def _same(a, b) -> bool:
    return torch.equal(a[0], b[0]) and a[1:] == b[1:]


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_a_query_plans_the_same_bit_for_bit_alone_anywhere_in_a_batch(intel_map, dtype):
    # 20 queries: wider than a vector of float32 (16 lanes of AVX-512), so rows meet the vectorised code
    # paths; routes long and short, so the batch mixes feature scales and dense checks that need more points
    start, goal = (q.to(dtype) for q in torchsgfp.sample_queries(
        intel_map, 20, DiscRobot(0.2), generator=torch.Generator().manual_seed(1)))
    result = plan(intel_map, start, goal, seed=5)
    together = _plans(result)
    assert result.success.sum() >= 18 and len(result.path.feature_maps) > 1
    assert len({p[0].shape[0] for p in together}) > 1
    order = torch.randperm(20, generator=torch.Generator().manual_seed(0))
    shuffled = _plans(plan(intel_map, start[order], goal[order], seed=5))
    assert all(_same(shuffled[k], together[i]) for k, i in enumerate(order.tolist()))
    part = _plans(plan(intel_map, start[:6], goal[:6], seed=5))  # rows that need more dense-check points and rows that do not
    for i in (0, 4, 5, 19):  # alone, after the batches above
        alone = _plans(plan(intel_map, start[i], goal[i], seed=5))[0]
        assert _same(alone, together[i]) and (i >= 6 or _same(alone, part[i])), i
    other = _plans(plan(intel_map, start[:4], goal[:4], seed=6))
    assert not all(_same(other[i], together[i]) for i in range(4))  # the seed matters


def test_per_query_seeds_are_per_query_streams(intel_map, queries):
    start, goal = queries
    mixed = _plans(plan(intel_map, start[:2], goal[:2], seed=[5, 6]))
    assert _same(mixed[0], _plans(plan(intel_map, start[:1], goal[:1], seed=5))[0])
    assert _same(mixed[1], _plans(plan(intel_map, start[1:2], goal[1:2], seed=6))[0])
    with pytest.raises(torchsgfp.InvalidInputError, match="seed"):
        plan(intel_map, start[:2], goal[:2], seed=[1, 2, 3])
    with pytest.raises(torchsgfp.InvalidInputError, match="seed"):
        plan(intel_map, start[:1], goal[:1], seed=2**70)


def test_invalid_queries_in_a_batch_fail_alone(intel_map, queries):
    start, goal = queries
    bad_start = torch.cat([start[:2], torch.tensor([WALL, OFF_MAP])])
    bad_goal = torch.cat([goal[:2], goal[2:4]])
    result = plan(intel_map, bad_start, bad_goal)
    assert result.success[:2].all(), result.reason
    assert not result.success[2] and "start[2]" in result.reason[2] and "not safe" in result.reason[2]
    assert not result.success[3] and "outside the map" in result.reason[3]
    assert (result.iterations[2:] == 0).all()
    alone = plan(intel_map, start[:2], goal[:2])
    assert all(_same(x, y) for x, y in zip(_plans(alone), _plans(result)[:2]))
    with pytest.raises(InvalidQueryError, match="not safe"):  # a single query still raises
        plan(intel_map, WALL, goal[0])


def test_start_equal_to_goal_is_a_zero_length_success(intel_map, queries):
    start = queries[0][:1]
    result = plan(intel_map, start, start.clone())
    assert bool(result.success[0]) and float(result.length[0]) == 0.0 and int(result.iterations[0]) == 0
    assert torch.equal(result.waypoints[0], start.expand_as(result.waypoints[0]))


def test_a_query_with_no_route_fails_fast_and_names_the_cut_off_side():
    grid = torch.full((60, 100), 0.05)  # 6 m x 10 m of free space at 0.1 m cells
    grid[[0, -1], :] = grid[:, [0, -1]] = 0.95  # outer walls
    grid[20:41, 60] = grid[20:41, 80] = 0.95  # a closed 2 m x 2 m room
    grid[20, 60:81] = grid[40, 60:81] = 0.95
    world = OccupancyGrid(grid, resolution=0.1)
    start, room = torch.tensor([[1.0, 3.0], [1.0, 3.0]]), torch.tensor([[7.0, 3.0], [4.0, 1.0]])
    result = plan(world, start, room)  # how fast: experiments/bench_core.py
    assert not result.success[0] and "the goal lies in a free region" in result.reason[0]
    assert int(result.iterations[0]) == 0
    assert bool(result.success[1]), result.reason[1]


@pytest.mark.parametrize("robot", [DiscRobot(0.3), torchsgfp.PointRobot(2), torchsgfp.SphereRobot(0.1)],
                         ids=["disc", "point", "sphere"])
def test_translating_bodies_move_as_their_body_points_do(robot):
    """A translating body's shortcut (``|dq|``) is the largest body-point move, as the robot's points say."""
    gen = torch.Generator().manual_seed(3)
    q = torch.randn(4, 50, robot.dof, generator=gen, dtype=torch.float64)
    body = robot(q)
    expected = (body[:, 1:] - body[:, :-1]).norm(dim=-1).amax(-1)
    assert robot.sweeps_linearly
    torch.testing.assert_close(robot.body_moves(q), expected, rtol=1e-12, atol=1e-12)


def test_sample_path_reads_each_path_as_the_path_itself_does(intel_map, queries):
    """Rows of different lengths are evaluated in groups up to their own end: every returned
    configuration is the path at its own time (times recovered from the path's own samples)."""
    from torchsgfp.loop import sample_path
    start, goal = queries
    result = plan(intel_map, start, goal, seed=0, max_iterations=3)
    path = result.path
    robot = DiscRobot(0.2).to(start.dtype)
    waypoints = sample_path(path, robot, 0.05)
    lengths = torchsgfp.safety.dense.distinct_length(waypoints)
    assert lengths.min() < lengths.max()  # the batch mixes lengths: some rows padded
    for b in range(len(start)):
        own = sample_path(path, robot, 0.05, rows=torch.tensor([b]))[0]
        assert torch.equal(waypoints[b, : own.shape[0]], own)  # bit for bit: a row's arithmetic is its own
        assert torch.equal(waypoints[b, own.shape[0]:], goal[b].expand(waypoints.shape[1] - own.shape[0], -1))


def _two_rooms() -> OccupancyGrid:
    """10 x 6 m, 0.1 m cells, split by a wall with no door at x = 5 m."""
    grid = torch.zeros(60, 100, dtype=torch.float64)
    grid[:, 49:51] = 1.0
    grid[[0, -1], :] = 1.0
    grid[:, [0, -1]] = 1.0
    return OccupancyGrid(grid, 0.1)


def test_sample_queries_connected_draws_only_pairs_a_route_joins():
    rooms, robot = _two_rooms(), DiscRobot(0.2)
    draw = lambda connected: torchsgfp.sample_queries(  # noqa: E731
        rooms, 32, robot, generator=torch.Generator().manual_seed(1), connected=connected)
    start, goal = draw(False)
    straddle = (start[:, 0] < 5) != (goal[:, 0] < 5)
    assert 4 <= int(straddle.sum()) <= 28  # about half of free pairs lie in two rooms
    start, goal = draw(True)
    assert not ((start[:, 0] < 5) != (goal[:, 0] < 5)).any()
    result = plan(rooms, start[:8], goal[:8], robot, seed=0)
    assert not (result.status == torchsgfp.PlanStatus.CUT_OFF).any(), result.reason


def test_sample_queries_connected_needs_a_mobile_base():
    class Arm(torchsgfp.Robot):
        dof, workspace_dim = 2, 2
        joint_limits = torch.tensor([[-1.0, -1.0], [1.0, 1.0]])

        def forward(self, q):
            return q.unsqueeze(-2)

    with pytest.raises(torchsgfp.InvalidInputError, match="mobile base"):
        torchsgfp.sample_queries(_two_rooms(), 4, Arm(), generator=torch.Generator().manual_seed(0), connected=True)
