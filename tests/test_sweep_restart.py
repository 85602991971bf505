"""Nothing lost, nothing twice: a real local Ray sweep (``torchsgfp sweep`` in a subprocess) whose
worker process or driver is killed mid-sweep; every planned row must then appear exactly once."""
import json
import os
import signal
import subprocess
import sys
import time

import pytest
import yaml

pytest.importorskip("ray")
pytest.importorskip("pyarrow")

from torchsgfp.sweep import SweepStore, expand_tasks, load_spec, read_sweep  # noqa: E402

pytestmark = pytest.mark.slow

SPEC = {"name": "restart", "maps": ["intel"], "robots": [{"disc": 0.2}],
        "queries": {"sample": {"count": 12, "seed": 4, "min_distance": 3.0}},
        "planners": [{"planner": "ours", "options": {"max_iterations": 60}}], "seeds": 2, "batch": 2, "waypoints": 8}


def children(pid: int) -> list[int]:
    """Every live descendant of process ``pid`` (from /proc)."""
    parent = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as fh:
                    parent[int(entry)] = int(fh.read().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                pass
    found, frontier = [], [pid]
    while frontier:
        p = frontier.pop()
        kids = [c for c, pp in parent.items() if pp == p]
        found += kids
        frontier += kids
    return found


def title(pid: int) -> str:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as fh:
            return fh.read().replace(b"\0", b" ").decode(errors="replace").strip()
    except OSError:
        return ""


def wait_for(condition, timeout: float, what: str):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = condition()
        if value:
            return value
        time.sleep(0.2)
    pytest.fail(f"timed out after {timeout} s waiting for {what}")


def start_driver(spec_path: str, out: str, log) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "torchsgfp.cli", "sweep", spec_path, "--out", out, "--workers", "2",
                             "--quiet"], stdout=log, stderr=subprocess.STDOUT, env={**os.environ, "OMP_NUM_THREADS": "1"})


def kill_all(pids) -> None:
    for pid in pids:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


@pytest.fixture
def sweep(tmp_path, intel_map):
    spec_path = str(tmp_path / "spec.yaml")
    with open(spec_path, "w") as fh:
        yaml.safe_dump(SPEC, fh)
    expected = {t.id for t in expand_tasks(load_spec(spec_path))}
    assert len(expected) == 12
    return spec_path, str(tmp_path / "out"), expected, open(tmp_path / "driver.log", "w+")


def assert_every_row_once(out: str, expected: set[str]) -> None:
    assert SweepStore(out).finished() == expected and SweepStore(out).failed() == {}
    table = read_sweep(out)
    keys = list(zip(table["seed"].to_pylist(), table["query"].to_pylist()))
    assert table.num_rows == 24 and len(set(keys)) == 24 == len(set(zip(table["task_id"].to_pylist(),
                                                                        table["query"].to_pylist())))
    assert set(keys) == {(s, q) for s in (0, 1) for q in range(12)}
    assert not [f for f in os.listdir(os.path.join(out, "shards")) if f.endswith(".tmp")]


def test_a_killed_worker_is_replaced_and_its_task_planned_once(sweep):
    spec_path, out, expected, log = sweep
    driver = start_driver(spec_path, out, log)
    try:
        wait_for(lambda: SweepStore(out).finished(), 240, "a first shard")
        busy = wait_for(lambda: [p for p in children(driver.pid) if title(p).startswith("ray::SweepWorker.run")], 60,
                        "a worker running a task")
        done_at_kill = len(SweepStore(out).finished())
        os.kill(busy[0], signal.SIGKILL)
        rc = driver.wait(timeout=300)
        assert rc == 0, f"driver exit {rc}: " + (log.seek(0) or log.read())
    finally:
        kill_all(children(driver.pid) + [driver.pid])
    assert done_at_kill < len(expected)
    with open(os.path.join(out, "last_run.json")) as fh:
        assert json.load(fh)["retried"] >= 1  # the killed worker's task was sent again
    assert_every_row_once(out, expected)


def test_a_killed_driver_restarts_with_only_the_remaining_tasks(sweep):
    spec_path, out, expected, log = sweep
    driver = start_driver(spec_path, out, log)
    try:
        wait_for(lambda: len(SweepStore(out).finished()) >= 2, 240, "two shards")
        family = children(driver.pid)
        os.kill(driver.pid, signal.SIGKILL)
        driver.wait(timeout=30)
        before = {f: os.stat(os.path.join(out, "shards", f)).st_mtime_ns for f in os.listdir(os.path.join(out, "shards"))
                  if f.endswith(".parquet")}
    finally:
        kill_all(children(driver.pid) + family)  # Ray's processes a killed driver leaves behind
    assert 2 <= len(before) < len(expected)
    again = start_driver(spec_path, out, log)
    try:
        rc = again.wait(timeout=300)
        assert rc == 0, f"driver exit {rc}: " + (log.seek(0) or log.read())
    finally:
        kill_all(children(again.pid))
    after = {f: os.stat(os.path.join(out, "shards", f)).st_mtime_ns for f in before}
    assert after == before  # the finished shards were not planned or written again
    assert_every_row_once(out, expected)
