"""Sweeps: spec parsing, task ids, the query sampler, a worker's rows, the store, the dataset, and
one short run on a real local Ray instance (a bad map recorded, the sweep going on, a rerun skipping)."""
import json
import os

import pytest
import torch
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

pytest.importorskip("ray")
pytest.importorskip("pyarrow")

import torchsgfp  # noqa: E402
import torchsgfp.sweep  # noqa: E402
from torchsgfp import DiscRobot, InvalidInputError, InvalidQueryError  # noqa: E402
from torchsgfp.check import path_length  # noqa: E402
from torchsgfp.cli import main  # noqa: E402
from torchsgfp.problem import check_query  # noqa: E402
from torchsgfp.sweep import (PlanDataset, SweepStore, SweepWorker, expand_tasks, parse_spec,  # noqa: E402
                             read_sweep, run_sweep)

FREE_A, FREE_B = [-2.0, -0.5], [5.0, 0.5]  # free points of the Intel map (the README's queries)
IN_WALL = [-6.0, 0.8]  # inside the northern corridor's wall (occupancy 0.996)


def spec_dict(**changes) -> dict:
    base = {"name": "t", "maps": ["intel"], "robots": [{"disc": 0.2}],
            "queries": {"explicit": [{"start": FREE_A, "goal": FREE_B}]},
            "planners": [{"planner": "ours", "name": "ours", "options": {"max_iterations": 60}}],
            "seeds": 1, "batch": 2, "waypoints": 16}
    base.update(changes)
    return base


def write_spec(folder, data) -> str:
    path = os.path.join(folder, "spec.yaml")
    with open(path, "w") as fh:
        yaml.safe_dump(data, fh)
    return path


@pytest.mark.parametrize("changes, named", [
    ({"planners": [{"planner": "ours", "options": {"warp": 1}}]}, "planners[0].options.warp"),
    ({"planners": [{"planner": "nope"}]}, "planners[0]"),
    ({"planners": [{"planner": "ours", "options": {"seed": 3}}]}, "planners[0].options.seed"),
    ({"planners": [{"planner": "gp", "options": {"lr": {"eta0": 0.1}}}]}, "planners[0].options.lr"),
    ({"planners": ["ours", "ours"]}, "planners"),
    ({"seeds": [1, 1]}, "seeds"),
    ({"seeds": 0}, "seeds"),
    ({"queries": {"sample": {"count": 0}}}, "queries.sample.count"),
    ({"queries": {"sample": {"count": 4, "clearence": 0.1}}}, "queries.sample"),
    ({"queries": {"explicit": [{"start": [0, 0], "goal": [1.0]}]}}, "queries.explicit[0]"),
    ({"robots": [{"disc": -1}]}, "robots[0].disc"),
    ({"maps": []}, "maps"),
    ({"batch": 1.5}, "batch"),
    ({"p_safe": 1.0}, "p_safe"),
    ({"colour": "red"}, "colour"),
    ({"device": "tpu:x"}, "device"),
])
def test_a_malformed_spec_names_its_key(changes, named):
    with pytest.raises(InvalidInputError, match=r"\b" + named.replace("[", r"\[").replace("]", r"\]").replace(".", r"\.")):
        parse_spec(spec_dict(**changes))


json_values = st.recursive(st.none() | st.booleans() | st.integers(-3, 3) | st.floats(allow_nan=True) | st.text(max_size=4),
                           lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=8), inner, max_size=3),
                           max_leaves=12)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(key=st.sampled_from(["maps", "robots", "queries", "planners", "seeds", "batch", "waypoints", "worker", "p_safe"]),
       value=json_values)
def test_fuzzed_spec_values_parse_or_raise_invalid_input(key, value):
    try:
        spec = parse_spec(spec_dict(**{key: value}))
    except InvalidInputError as exc:
        assert key in str(exc) or "spec" in str(exc)
    else:
        assert len(expand_tasks(spec)) >= 1


def test_task_ids_are_deterministic_and_survive_a_growing_spec():
    queries = {"sample": {"count": 5, "seed": 3}}
    small = expand_tasks(parse_spec(spec_dict(queries=queries, seeds=2)))
    again = expand_tasks(parse_spec(spec_dict(queries=queries, seeds=2)))
    grown = expand_tasks(parse_spec(spec_dict(queries={"sample": {"count": 6, "seed": 3}}, seeds=3)))
    assert len(small) == 2 * 3 and [t.id for t in small] == [t.id for t in again]
    assert len({t.id for t in small}) == len(small)
    # more seeds and a sixth query: the finished full batches keep their ids, the partial last one does not
    kept = {t.id for t in small if t.count == 2}
    assert kept <= {t.id for t in grown} and len(grown) == 3 * 3
    other = expand_tasks(parse_spec(spec_dict(queries=queries, seeds=2,
                                              planners=[{"planner": "ours", "name": "ours", "options": {"max_iterations": 61}}])))
    assert not {t.id for t in other} & {t.id for t in small}


def test_a_grid_gives_one_planner_per_combination():
    spec = parse_spec(spec_dict(planners=[{"planner": "ours", "name": "o", "options": {"offset": "line"},
                                           "grid": {"max_iterations": [10, 20], "smoothness": [1e-3, 2e-3]}}]))
    assert len(spec.planners) == 4 and len({p.name for p in spec.planners}) == 4
    assert {(p.options["max_iterations"], p.options["smoothness"]) for p in spec.planners} == \
        {(10, 1e-3), (10, 2e-3), (20, 1e-3), (20, 2e-3)}
    assert all(p.options["offset"] == "line" for p in spec.planners)


def test_sampled_queries_are_free_apart_and_a_stable_prefix(intel_map):
    robot = DiscRobot(0.2)
    draw = lambda n, seed: torchsgfp.sample_queries(intel_map, n, robot, generator=torch.Generator().manual_seed(seed),  # noqa: E731
                                               clearance=0.1, min_distance=4.0)
    start, goal = draw(12, 5)
    assert start.shape == goal.shape == (12, 2)
    assert bool(((goal - start).norm(dim=-1) >= 4.0).all())
    check_query(intel_map, robot, start, "start", 0.45)  # the planners' own validation: raises if not free
    check_query(intel_map, robot, goal, "goal", 0.45)
    wider = DiscRobot(0.3)  # a 0.1 m clearance around the 0.2 m disc: the sampled rim of a 0.3 m disc is free too
    with torch.no_grad():
        assert bool((intel_map(wider(torch.cat([start, goal]))).amax(-1) <= 0.45).all())
    first, _ = draw(5, 5)
    assert torch.equal(first, start[:5])
    assert not torch.equal(draw(5, 6)[0], first)


def test_an_impossible_sampler_raises(intel_map):
    with pytest.raises(InvalidQueryError, match="free query pairs"):
        torchsgfp.sample_queries(intel_map, 3, DiscRobot(0.2), generator=torch.Generator().manual_seed(0),
                            min_distance=1e3, max_draws=2048)


def test_worker_rows_plan_good_queries_and_refuse_a_bad_one(intel_map):
    spec = parse_spec(spec_dict(queries={"explicit": [{"start": FREE_A, "goal": FREE_B},
                                                      {"start": IN_WALL, "goal": FREE_B}]}))
    (task,) = expand_tasks(spec)
    out = SweepWorker().run(task)
    assert "error" not in out, out.get("error")
    good, bad = out["rows"]
    assert (good["query"], bad["query"]) == (0, 1) and good["task_id"] == bad["task_id"] == task.id
    assert good["success"] is True and good["max_occupancy"] <= 0.45 and good["reason"] == ""
    assert good["status"] == "SUCCESS" and bad["status"] == "INVALID_START"
    wp = torch.tensor(good["waypoints"], dtype=torch.float64)
    assert wp.shape == (16, 2)
    assert wp[0].tolist() == pytest.approx(FREE_A, abs=1e-4) and wp[-1].tolist() == pytest.approx(FREE_B, abs=1e-4)
    steps = (wp[1:] - wp[:-1]).norm(dim=-1)
    arc = good["length"] / 15  # evenly spaced along the path: every chord spans an arc of length / (K - 1)
    assert float(steps.max()) <= arc + 1e-4 and float(steps.min()) >= 0.8 * arc
    assert 0.95 * good["length"] <= float(path_length(wp[None])[0]) <= good["length"] + 1e-4
    assert good["samples"] > 0 and good["batch_size"] == 1 and json.loads(good["options"]) == {"max_iterations": 60}
    assert bad["success"] is False and bad["reason"].startswith("invalid query") and "start" in bad["reason"]
    assert bad["waypoints"] is None and bad["start"] == pytest.approx(IN_WALL)


def test_worker_records_a_bad_map_as_an_error(tmp_path):
    broken = tmp_path / "broken.yaml"
    broken.write_text("image: nowhere.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n")
    (task,) = expand_tasks(parse_spec(spec_dict(maps=[str(broken)])))
    out = SweepWorker().run(task)
    assert out["error"]["type"] == "MapFormatError" and "nowhere.pgm" in out["error"]["message"]


def test_store_writes_whole_shards_and_the_dataset_reads_them(tmp_path, intel_map):
    spec = parse_spec(spec_dict(queries={"explicit": [{"start": FREE_A, "goal": FREE_B},
                                                      {"start": IN_WALL, "goal": FREE_B},
                                                      {"start": FREE_B, "goal": [12.0, -8.0]}]}, seeds=[0, 1]))
    tasks = expand_tasks(spec)
    assert len(tasks) == 4
    store = SweepStore(tmp_path / "out")
    (tmp_path / "out" / "shards").mkdir(parents=True)
    (tmp_path / "out" / "shards" / ".left-by-a-killed-run.tmp").write_bytes(b"PAR1 half")
    store.prepare({"tasks": [t.id for t in tasks]})
    assert os.listdir(tmp_path / "out" / "shards") == []
    worker = SweepWorker()
    for t in tasks:
        store.write_shard(t.id, worker.run(t)["rows"])
    assert store.finished() == {t.id for t in tasks}
    table = read_sweep(tmp_path / "out")
    assert table.num_rows == 6 and len(set(zip(table["task_id"].to_pylist(), table["query"].to_pylist()))) == 6
    for status, success, reason in zip(*(table[c].to_pylist() for c in ("status", "success", "reason"))):
        assert (status == "SUCCESS") == success and (status == "INVALID_START") == reason.startswith("invalid query")
    data = PlanDataset(tmp_path / "out")
    assert len(data) == 4  # the refused query (twice, one per seed) has no path
    item = data[0]
    assert item["waypoints"].shape == (16, 2) and item["start"].shape == (2,) and item["waypoints"].dtype == torch.float32
    assert torch.allclose(item["waypoints"][0], item["start"], atol=1e-4)
    assert {data[i]["seed"] for i in range(len(data))} == {0, 1}
    safe = PlanDataset(tmp_path / "out", success_only=True, dtype=torch.float64)
    assert all(bool(safe[i]["success"]) and float(safe[i]["max_occupancy"]) <= 0.45 for i in range(len(safe)))
    assert len(PlanDataset(tmp_path / "out", planner="other")) == 0
    assert {data[i]["status"] for i in range(len(data))} <= {"SUCCESS", "STUCK", "ITERATION_LIMIT", "UNSAFE"}
    assert len(PlanDataset(tmp_path / "out", status="SUCCESS")) == len(safe)
    loader = torch.utils.data.DataLoader(data, batch_size=2)
    assert next(iter(loader))["waypoints"].shape == (2, 16, 2)


def test_cli_bad_spec_and_bad_workers_exit_2(tmp_path, capsys):
    assert main(["sweep", str(tmp_path / "missing.yaml"), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "missing.yaml" in err
    path = write_spec(tmp_path, spec_dict(planners=[{"planner": "ours", "options": {"warp": 1}}]))
    assert main(["sweep", path, "--out", str(tmp_path / "o")]) == 2
    assert "planners[0].options.warp" in capsys.readouterr().err
    assert main(["sweep", write_spec(tmp_path, spec_dict()), "--out", str(tmp_path / "o"), "--workers", "0"]) == 2
    assert "workers" in capsys.readouterr().err


def test_ray_sweep_records_a_bad_map_goes_on_and_a_rerun_skips_everything(tmp_path, intel_map):
    broken = tmp_path / "broken.yaml"
    broken.write_text("image: nowhere.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n")
    spec = spec_dict(maps=["intel", {"path": str(broken), "name": "broken"}],
                     queries={"sample": {"count": 2, "seed": 0, "min_distance": 2.0}})
    path = write_spec(tmp_path, spec)
    assert main(["sweep", path, "--out", str(tmp_path / "out"), "--workers", "2", "--quiet"]) == 1  # a task failed
    report = json.loads((tmp_path / "out" / "last_run.json").read_text())
    store = SweepStore(tmp_path / "out")
    failed = store.failed()
    assert report["tasks"] == 2 and report["finished"] == 1 and report["failed"] == list(failed) and len(failed) == 1
    assert all(f["map"] == "broken" and f["type"] == "MapFormatError" and "nowhere.pgm" in f["message"]
               for f in failed.values())
    table = read_sweep(tmp_path / "out")
    assert set(table["map"].to_pylist()) == {"intel"} and table.num_rows == 2
    assert sorted(table["query"].to_pylist()) == [0, 1]
    assert all(m <= 0.45 for m, s in zip(table["max_occupancy"].to_pylist(), table["success"].to_pylist()) if s)
    again = run_sweep(path, tmp_path / "out")  # nothing left to do: no Ray start, nothing written twice
    assert (again.skipped, again.finished, again.workers) == (2, 0, 0)
    assert read_sweep(tmp_path / "out").num_rows == 2


def test_a_yaml_spec_reads_exponents_as_numbers_and_paths_relative_to_itself(tmp_path):
    (tmp_path / "maps").mkdir()
    path = tmp_path / "spec.yaml"
    path.write_text("maps: [intel, maps/a.yaml]\nqueries: {sample: {count: 2}}\n"
                    "planners: [{planner: ours, options: {smoothness: 1e-3, lr: {eta0: 2E-2, tau: 50, kappa: 0.6}}}]\n")
    spec = torchsgfp.sweep.load_spec(str(path))
    assert spec.planners[0].options == {"smoothness": 0.001, "lr": {"eta0": 0.02, "tau": 50, "kappa": 0.6}}
    assert spec.maps[0].path is None and spec.maps[1].path == str(tmp_path / "maps" / "a.yaml")


def test_an_unreachable_address_is_bad_input(tmp_path):
    with pytest.raises(InvalidInputError, match=r"--address 127\.0\.0\.1:1: no Ray cluster answers"):
        run_sweep(write_spec(tmp_path, spec_dict()), tmp_path / "out", address="127.0.0.1:1")
