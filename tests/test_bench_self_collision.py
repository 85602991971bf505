"""experiments/bench_self_collision.py, run as a user runs it: the pybullet judge of the Panda's
self-collision and floor verdicts, on a few configurations."""
from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def judged(tmp_path, uniform: int, near: int, floor_near: int, seed: int) -> dict:
    """``python -m experiments.bench_self_collision`` on the Panda alone; its result for the Panda."""
    pytest.importorskip("pybullet")
    argv = [sys.executable, "-m", "experiments.bench_self_collision", "--robots", "panda", "--uniform", str(uniform),
            "--near", str(near), "--floor-near", str(floor_near), "--seed", str(seed), "--out", str(tmp_path)]
    done = subprocess.run(argv, cwd=ROOT, capture_output=True, text=True, timeout=1200,
                          env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert done.returncode == 0, done.stderr[-3000:]
    with open(tmp_path / "result.json") as fh:
        return json.load(fh)["arms"]["panda"]


def test_the_judge_finds_contacts_and_none_is_called_free(tmp_path):
    panda = judged(tmp_path, uniform=20, near=12, floor_near=4, seed=1)
    near, floor = panda["near"], panda["floor_near"]
    assert near["configurations"] == 12 and floor["configurations"] == 4
    # near-contact configurations straddle contact: pybullet sees some penetrate, so it sees the meshes
    assert 1 <= near["pybullet_colliding"] < 12, near
    assert floor["pybullet_below_floor"] >= 1, floor
    for name in ("uniform", "near", "floor_near"):
        assert panda[name]["missed"] == 0 and panda[name]["floor_missed"] == 0, (name, panda[name])


@pytest.mark.slow
def test_no_panda_self_contact_deeper_than_a_millimetre_is_called_free(tmp_path):
    panda = judged(tmp_path, uniform=100, near=100, floor_near=20, seed=1)
    for name in ("uniform", "near", "floor_near"):
        assert panda[name]["missed"] == 0 and panda[name]["floor_missed"] == 0, panda[name]
    assert panda["near"]["pybullet_colliding"] >= 20 and panda["uniform"]["pybullet_colliding"] >= 5
