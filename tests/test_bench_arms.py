"""experiments/bench_arms.py, run as a user runs it on two tabletop Panda pairs: the pairs it draws
are valid by a hand-rolled check on the scene's primitives and floor, its summary counts only the
successes it measured, and a rerun draws and plans the same first pair."""
from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest
import torch

from torchsgfp.robots import load_robot
from torchsgfp.robots.self_collision import penetration
from torchsgfp.worlds import load_scene

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def bench(out, *argv: str) -> dict:
    """``python -m experiments.bench_arms --robots panda --out out ARGV``: its result.json."""
    done = subprocess.run([sys.executable, "-m", "experiments.bench_arms", "--robots", "panda", "--out", str(out), *argv],
                          cwd=ROOT, capture_output=True, text=True, timeout=1200, env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert done.returncode == 0, done.stderr[-3000:]
    with open(os.path.join(out, "result.json")) as fh:
        return json.load(fh)


@pytest.fixture(scope="module")
def two_pairs(tmp_path_factory):
    pytest.importorskip("ompl")
    return bench(tmp_path_factory.mktemp("arms"), "--pairs", "2", "--time-limit", "1.0")


def test_drawn_pairs_clear_the_table_the_floor_and_the_arm_itself(two_pairs):
    robot = load_robot(os.path.join(ROOT, "robots", "panda.yaml")).to(torch.float64)
    scene = load_scene(os.path.join(ROOT, "scenes", "tabletop.json")).scene
    rows = two_pairs["queries"]["panda"]["ours"]
    assert len(rows) == 2 and two_pairs["pairs_done"]["panda"] == 2
    q = torch.tensor([r[k] for r in rows for k in ("start", "goal")], dtype=torch.float64)
    centres = robot.sphere_centres(q)  # (4, S, 3)
    gaps = torch.stack([p.signed_distance(centres) for p in scene.primitives]).amin(0) - robot.radii
    assert bool((gaps > 0).all())  # clear of every primitive, sphere by sphere
    moving = torch.tensor([robot.link_bodies[s.link] >= 0 for s in robot.spheres])
    assert bool((centres[:, moving, 2] - robot.radii[moving] > 0).all())  # above the floor, z = 0
    assert bool((penetration(robot, q) == 0).all())
    lo, hi = robot.joint_limits
    assert bool(((q >= lo) & (q <= hi)).all())
    for planner, planned in two_pairs["queries"]["panda"].items():  # every planner on the same pairs
        assert [r["start"] for r in planned] == [r["start"] for r in rows], planner


def test_summary_counts_only_the_measured_successes(two_pairs):
    for planner, rows in two_pairs["queries"]["panda"].items():
        summary = two_pairs["summary"]["panda"][planner]
        for r in rows:
            if r["success"]:  # a success is a claimed path measured clear, free of self-contact, within limits
                assert r["claimed"] and r["clearance_m"] > 0 and r["self_collision_free"] and r["inside_limits"], r
        assert summary["queries"] == 2
        assert summary["success_rate"] == pytest.approx(sum(r["success"] for r in rows) / 2), planner
        assert summary["claimed_rate"] == pytest.approx(sum(r["claimed"] for r in rows) / 2), planner


@pytest.mark.slow
def test_a_rerun_draws_and_plans_the_same_first_pair(two_pairs, tmp_path):
    again = bench(tmp_path, "--pairs", "1", "--planners", "ours")
    first, rerun = two_pairs["queries"]["panda"]["ours"][0], again["queries"]["panda"]["ours"][0]
    assert rerun["start"] == first["start"] and rerun["goal"] == first["goal"]
    assert rerun["success"] == first["success"] and rerun.get("length_rad") == first.get("length_rad")
