"""PlanResult.status and PlanResult.timings from real queries: each status where its facts arise."""
import pytest
import torch

from torchsgfp import DiscRobot, OccupancyGrid, PlanStatus, plan
from torchsgfp.baselines import plan_stomp
from torchsgfp.problem import prepare_query


def rooms(door: bool) -> OccupancyGrid:
    """10 x 6 m at 0.1 m cells, outer walls, split at x = 5 m by a wall (with a 1.2 m door at the top)."""
    grid = torch.zeros(60, 100, dtype=torch.float64)
    grid[:, 49:51] = 1.0
    if door:
        grid[42:54, 49:51] = 0.0
    grid[[0, -1], :] = 1.0
    grid[:, [0, -1]] = 1.0
    return OccupancyGrid(grid, 0.1)


LEFT, RIGHT, LEFT2 = [2.0, 1.5], [8.0, 1.5], [3.5, 4.0]
WALL, OFF_MAP = [5.0, 3.0], [20.0, 3.0]


@pytest.fixture(scope="module")
def closed():
    return rooms(door=False)


@pytest.fixture(scope="module")
def batch(closed):
    """A plannable query, a cut-off one, a start in the wall and a goal off the map, in one call."""
    start = torch.tensor([LEFT, LEFT, WALL, LEFT], dtype=torch.float64)
    goal = torch.tensor([LEFT2, RIGHT, LEFT2, OFF_MAP], dtype=torch.float64)
    return start, goal, plan(closed, start, goal, seed=0)


def names(result):
    return [result.status_name(b) for b in range(result.batch_size)]


def test_each_query_of_a_batch_gets_the_status_of_its_own_fault(batch):
    _, _, result = batch
    assert names(result) == ["SUCCESS", "CUT_OFF", "INVALID_START", "INVALID_GOAL"], result.reason
    assert result.status.dtype == torch.long and result.status.shape == (4,)
    assert torch.equal(result.status == PlanStatus.SUCCESS, result.success)
    assert result.reason[1].startswith("no route on the coarse grid") and "start[2]" in result.reason[2]


def test_a_query_alone_has_the_status_it_has_in_a_batch(closed, batch):
    start, goal, result = batch
    for b in range(2):  # the two a single call plans (the invalid ones raise alone)
        alone = plan(closed, start[b], goal[b], seed=0)
        assert int(alone.status[0]) == int(result.status[b])
    for b, side in ((2, "start"), (3, "goal")):  # validation alone: the same verdict as in the batch
        query = prepare_query(closed, start[b:b + 1].expand(2, -1), goal[b:b + 1].expand(2, -1), None, 0.45)
        assert query.status.tolist() == [int(result.status[b])] * 2 and side in query.failures[0]


def test_the_iteration_limit_is_reported_before_the_check_that_failed():
    world = rooms(door=True)
    result = plan(world, LEFT, RIGHT, offset="line", max_iterations=1, seed=0)  # a line through the wall
    assert result.status_name(0) == "ITERATION_LIMIT" and int(result.iterations[0]) == 1
    assert result.reason[0].startswith("stopped at the iteration limit (1)") and "dense check" in result.reason[0]
    assert plan(world, LEFT, RIGHT, seed=0).status_name(0) == "SUCCESS"  # through the door


def test_the_default_query_is_a_success_with_its_stage_times(intel_map):
    result = plan(intel_map, (-2.0, -0.5), (12.0, -8.0))
    assert result.status_name(0) == "SUCCESS" and bool(result.success[0])
    assert set(result.timings) == {"validation", "route", "optimisation", "checks"}
    assert all(s >= 0 for s in result.timings.values())
    assert result.timings["route"] > 0 and result.timings["checks"] > 0  # a searched route, a dense check
    assert sum(result.timings.values()) <= result.time_s
    summary = result.summary(0)
    assert summary["status"] == "SUCCESS" and summary["timings"] == result.timings


def test_a_baseline_reports_the_dense_check_as_unsafe_and_its_times():
    world = rooms(door=True)
    result = plan_stomp(world, LEFT, RIGHT, offset="line", max_iterations=1, seed=0, robot=DiscRobot(0.2))
    assert result.status_name(0) == "UNSAFE" and result.reason[0].startswith("dense check")
    assert result.timings["optimisation"] > 0 and result.timings["checks"] > 0
    assert sum(result.timings.values()) <= result.time_s


def test_finish_refuses_a_planner_failure_without_a_status(closed):
    from torchsgfp.problem import finish
    query = prepare_query(closed, LEFT, LEFT2, None, 0.45)
    line = torch.stack([query.start, query.goal], 1)
    with pytest.raises(ValueError, match="without a status"):
        finish(closed, query, line, samples=torch.zeros(1), iterations=torch.zeros(1), map_queries=0,
               failures=["it gave up"])
    out = finish(closed, query, line, samples=torch.zeros(1), iterations=torch.zeros(1), map_queries=0,
                 failures=["it gave up"], status=torch.tensor([PlanStatus.ITERATION_LIMIT]))
    assert out.status_name(0) == "ITERATION_LIMIT" and not bool(out.success[0])
