"""What an installed torchsgfp carries and loads: the bundled robots and scenes by name, from any
working directory, the ``torchsgfp list`` command, and what ``import torchsgfp`` imports."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

import torchsgfp
from torchsgfp.cli import main
from torchsgfp.errors import MapFormatError, RobotDescriptionError

REPO = Path(__file__).resolve().parents[1]
PACKAGE_PARENT = Path(torchsgfp.__file__).resolve().parents[1]  # where the imported torchsgfp lies


def python(code: str, cwd: Path) -> str:
    """Run ``code`` in a fresh interpreter in ``cwd`` that imports this torchsgfp; its stdout."""
    paths = [str(PACKAGE_PARENT)] + ([os.environ["PYTHONPATH"]] if os.environ.get("PYTHONPATH") else [])
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(paths), "OMP_NUM_THREADS": "1"}
    done = subprocess.run([sys.executable, "-c", code], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=600)
    assert done.returncode == 0, done.stderr
    return done.stdout


def test_robots_and_scenes_load_by_name_from_another_directory(tmp_path):
    (tmp_path / "panda.yaml").write_text("type: disc\nradius: 0.3\n")  # a file of that name comes first
    (tmp_path / "panda").mkdir()  # a folder does not (`torchsgfp plan --out-dir panda --robot panda`)
    (tmp_path / "tabletop").mkdir()
    out = python(
        "import json, torchsgfp\n"
        "panda, local = torchsgfp.load_robot('panda'), torchsgfp.load_robot('panda.yaml')\n"
        "scene = torchsgfp.load_map('tabletop')\n"
        "print(json.dumps({'panda': [type(panda).__name__, panda.dof, panda.num_body_points],\n"
        "                  'local': [type(local).__name__, local.radius], 'scene_dim': scene.dim}))\n",
        tmp_path)
    found = json.loads(out.splitlines()[-1])
    assert found["panda"] == ["URDFRobot", 7, 342 * 7]  # robots/panda.yaml: 342 fitted spheres x (centre + 6 surface points)
    assert found["local"] == ["DiscRobot", 0.3]
    assert found["scene_dim"] == 3


def test_an_unknown_name_lists_what_is_bundled():
    with pytest.raises(RobotDescriptionError, match=r"pandas: not found .*kuka_iiwa, .*panda, "):
        torchsgfp.load_robot("pandas")
    with pytest.raises(MapFormatError, match=r"table: not found .*fig1, tabletop"):
        torchsgfp.load_map("table")


def test_list_prints_the_bundled_robots_and_scenes(capsys):
    assert main(["list"]) == 0
    out = capsys.readouterr().out.splitlines()
    robots_at = next(i for i, line in enumerate(out) if line.startswith("robots"))
    scenes_at = next(i for i, line in enumerate(out) if line.startswith("scenes"))
    robots = [line.strip() for line in out[robots_at + 1:scenes_at]]
    scenes = [line.strip() for line in out[scenes_at + 1:]]
    assert robots == sorted(p.stem for p in (REPO / "robots").glob("*.yaml"))
    assert {"panda", "kuka_iiwa", "ur5", "mobile_ur5", "disc_base"} <= set(robots)
    assert scenes == ["fig1", "tabletop"]


def test_import_leaves_the_heavy_libraries_unloaded(tmp_path):
    """A 2D plan needs none of them at import; each comes in where it is used (a URDF, a mesh, a
    picture, a sweep, a route search)."""
    heavy = ["pytorch_kinematics", "trimesh", "matplotlib", "ray", "pyarrow", "scipy.sparse.csgraph"]
    out = python(f"import sys, torchsgfp\nprint([m for m in {heavy!r} if m in sys.modules])\n"
                 "torchsgfp.load_robot('panda')\nprint('pytorch_kinematics' in sys.modules)\n", tmp_path)
    assert out.split() == ["[]", "True"]
