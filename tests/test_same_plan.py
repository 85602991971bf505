"""The same map, robot, query, options and seed give the same plan bit for bit, whatever ran before:
alone, after other queries or sample_queries, in a fresh process, with a cold or warm disk cache,
from the CLI or the library; and a map whose weights changed writes nothing to disk."""
import copy
import json
import os
import shutil
import subprocess
import sys

import pytest
import torch

import torchsgfp
from torchsgfp import DiscRobot, offset, plan
from torchsgfp.records import plan_record

# Intel queries (float32, as sample_queries draws them); X and Z gave the robot's radius as 0.1999999434
# and 0.2000000477 when it was computed from the query (Y, which gave 0.2000007629, lies outside the
# space the log observed, so another query stands in for it; X's goal is moved 5 cm in x to where the
# observed grid, on the world's 5 cm lattice, calls the disc observed)
X = ([9.91208267211914, -4.3236236572265625], [5.543259620666504, -7.312427520751953])
Y = ([-2.0, -0.5], [12.0, -8.0])
Z = ([-6.504491806030273, 2.2929954528808594], [14.128894805908203, 1.24298095703125])
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def waypoints(m, query, seed=3):
    start, goal = (torch.tensor(q) for q in query)
    return plan(m, start, goal, DiscRobot(0.2), seed=seed).waypoints


def fresh(m):
    """A copy of map ``m`` with empty caches: a new object (the in-memory cache is per map object), and
    not as saved or loaded (no disk cache)."""
    m = copy.deepcopy(m)
    m.cache_file = None
    return m


def coarse_files(folder) -> list[str]:
    return sorted(f for f in os.listdir(folder) if f.startswith("coarse-")) if os.path.isdir(folder) else []


@pytest.fixture
def cold_cache(tmp_path, monkeypatch, intel_map):
    """A cache folder holding only the trained Intel map (no coarse grid yet)."""
    folder = tmp_path / "cache"
    folder.mkdir()
    shutil.copy(intel_map.cache_file, folder / os.path.basename(intel_map.cache_file))
    monkeypatch.setenv("TORCHSGFP_CACHE", str(folder))
    return folder


def test_a_plan_does_not_depend_on_the_queries_planned_before(intel_map):
    alone = waypoints(fresh(intel_map), X)
    after = fresh(intel_map)
    waypoints(after, Y)
    waypoints(after, Z)
    sampled = fresh(intel_map)
    torchsgfp.sample_queries(sampled, 16, DiscRobot(0.2), generator=torch.Generator().manual_seed(1), connected=True)
    assert torch.equal(waypoints(after, X), alone)
    assert torch.equal(waypoints(sampled, X), alone)


def test_a_batch_plans_the_same_whatever_ran_before(intel_map):
    start, goal = (torch.tensor([q[i] for q in (X, Y, Z)]) for i in (0, 1))
    first = plan(fresh(intel_map), start, goal, DiscRobot(0.2), seed=3).waypoints
    other = fresh(intel_map)
    waypoints(other, Y)
    assert torch.equal(plan(other, start, goal, DiscRobot(0.2), seed=3).waypoints, first)


def test_the_robot_radius_comes_from_the_robot_and_names_one_grid(intel_map):
    m = fresh(intel_map)
    assert offset.robot_radius(DiscRobot(0.2)) == pytest.approx(0.2, abs=1e-12)
    assert offset.robot_radius(DiscRobot(0.2).float()) == pytest.approx(0.2, abs=1e-7)
    grid = offset.coarse_grid(m, offset.robot_radius(DiscRobot(0.2).float()), 0.45)
    assert offset.coarse_grid(m, 0.2, 0.45) is grid  # float noise in the radius: the same key and grid
    wider = offset.coarse_grid(m, 0.2 + 4e-4, 0.45)  # shared a key with 0.2 when radii were rounded to 4 places
    assert wider is not grid and offset.coarse_grid(m, 0.2, 0.45) is grid


def test_a_cold_and_a_warm_disk_cache_give_the_same_plan_and_grid(cold_cache):
    cold = torchsgfp.load_map()
    built = offset.coarse_grid(cold, offset.robot_radius(DiscRobot(0.2)), 0.45)
    first = waypoints(cold, X)
    assert len(coarse_files(cold_cache)) == 1  # the map as loaded: its grid and route graph on disk
    warm = torchsgfp.load_map()  # a new map object, as in a second process: the grid is read, not built
    read = offset.coarse_grid(warm, offset.robot_radius(DiscRobot(0.2)), 0.45)
    assert read is not built and torch.equal(read.blocked, built.blocked) and torch.equal(read.penalty, built.penalty)
    assert read.graph[0] == built.graph[0] and (read.graph[2] != built.graph[2]).nnz == 0
    for a, b in ((read.graph[1], built.graph[1]), (read.graph[4], built.graph[4]), (read.components, built.components)):
        assert a.dtype == b.dtype and (a == b).all()
    assert torch.equal(waypoints(warm, X), first)
    again = torchsgfp.load_map()
    waypoints(again, Y)
    assert torch.equal(waypoints(again, X), first)


def test_a_map_whose_weights_changed_writes_nothing_to_disk(cold_cache, tmp_path):
    m = torchsgfp.load_map()
    with torch.no_grad():
        m.hilbert.weight.add_(1e-6)
    waypoints(m, X)
    assert coarse_files(cold_cache) == []
    with torch.no_grad():
        m.hilbert.weight.add_(1e-3)  # each change: a new grid in memory for the new weights, still none on disk
    waypoints(m, X)
    assert coarse_files(cold_cache) == []
    assert torch.equal(waypoints(fresh(m), X), waypoints(m, X))  # memory cache follows the weights
    m.save(str(tmp_path / "saved.pt"))
    loaded = torchsgfp.load_map(str(tmp_path / "saved.pt"))  # a map read from a file may be cached on disk
    assert torch.equal(waypoints(loaded, X), waypoints(m, X))
    assert len(coarse_files(cold_cache)) == 1


CHILD = """
import sys, torch, torchsgfp
m, robot, out = torchsgfp.load_map(), torchsgfp.DiscRobot(0.2), None
for step in sys.argv[2:]:
    if step == "sample":
        torchsgfp.sample_queries(m, 16, robot, generator=torch.Generator().manual_seed(1), connected=True)
    else:
        start, goal = (torch.tensor(q) for q in {queries}[int(step)])
        out = torchsgfp.plan(m, start, goal, robot, seed=3).waypoints
torch.save(out, sys.argv[1])
""".format(queries=repr([X, Y, Z]))


@pytest.mark.slow
def test_a_fresh_process_plans_as_one_that_planned_other_queries_first(tmp_path, intel_map):
    """Query X alone in a fresh process (cold disk cache), after Y (cold), after sample_queries (cold),
    and alone again with the disk cache the others left (warm): the same waypoints."""
    def run(name: str, steps: list[str], warm: bool) -> torch.Tensor:
        folder = tmp_path / ("warm" if warm else f"cold-{name}")
        folder.mkdir(exist_ok=True)
        shutil.copy(intel_map.cache_file, folder / os.path.basename(intel_map.cache_file))
        env = {**os.environ, "TORCHSGFP_CACHE": str(folder), "OMP_NUM_THREADS": "1", "PYTHONPATH": ROOT}
        subprocess.run([sys.executable, "-c", CHILD, str(tmp_path / f"{name}.pt"), *steps], env=env, check=True,
                       cwd=ROOT, timeout=600)
        return torch.load(tmp_path / f"{name}.pt")

    alone = run("alone", ["0"], warm=False)
    assert torch.equal(run("after", ["1", "2", "0"], warm=True), alone)  # fills the warm folder: Y's grid first
    assert torch.equal(run("sampled", ["sample", "0"], warm=False), alone)
    assert torch.equal(run("warm", ["0"], warm=True), alone)


@pytest.mark.slow
def test_the_cli_plans_what_the_library_plans(cold_cache, tmp_path):
    (start, goal), seed = X, 3
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": ROOT}
    done = subprocess.run([sys.executable, "-m", "torchsgfp.cli", "plan", "--start", *map(repr, start), "--goal",
                           *map(repr, goal), "--seed", str(seed), "--quiet", "--out-dir", str(tmp_path / "out")],
                          env=env, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    with open(tmp_path / "out" / "plan.json") as fh:
        cli = json.load(fh)
    robot = DiscRobot(0.2)
    result = plan(torchsgfp.load_map(), start, goal, robot, seed=seed, record_samples=True)
    library = plan_record(result, robot)
    assert cli["path"] == library["path"]  # every configuration, to the record's 5 decimals
    assert cli["length"] == library["length"] and cli["iterations"] == library["iterations"]
