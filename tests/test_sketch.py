"""torchsgfp.sketch: the command line's Pillow picture of a 2D plan shows the map and the path where they are."""
from __future__ import annotations

import subprocess
import sys
import os

import pytest
import torch

from torchsgfp import DiscRobot, OccupancyGrid, plan
from torchsgfp.sketch import BLUE, occupancy_raster, sketch_plan

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.fixture(scope="module")
def walled():
    """A 6 m x 4 m grid (0.1 m cells) with a wall block at x 2.5-3.5 m, y 0-2.5 m, and a plan round it."""
    grid = torch.zeros(40, 60, dtype=torch.float64)
    grid[:25, 25:35] = 1.0
    occupancy_map = OccupancyGrid(grid, 0.1)
    robot = DiscRobot(0.2).double()
    result = plan(occupancy_map, [1.0, 1.0], [5.0, 1.0], robot, seed=0, record_samples=True)
    assert bool(result.success[0]), result.reason
    return occupancy_map, robot, result


def test_raster_reads_the_cells_it_covers(walled):
    occupancy_map = walled[0]
    occ = occupancy_raster(occupancy_map, torch.tensor([[0.0, 0.0], [6.0, 4.0]], dtype=torch.float64), 60)
    assert occ.shape == (40, 60)  # square cells, 60 along the longer side
    assert float(occ[10, 30]) == pytest.approx(1.0) and float(occ[35, 5]) == pytest.approx(0.0)


def test_picture_puts_the_path_and_the_wall_where_they_are(walled):
    occupancy_map, robot, result = walled
    picture = sketch_plan(result, occupancy_map, robot, margin=10.0, width=600).convert("RGB")
    top = 20  # the verdict's line above the map
    scale = 600 / 6.0  # pixels per metre: the whole map is shown

    def pixel(x: float, y: float):
        return picture.getpixel((round(x * scale), top + round((4.0 - y) * scale)))

    assert pixel(*result.waypoints[0, 0].tolist()) == BLUE  # the start's dot
    assert max(pixel(3.0, 1.0)) < 60  # inside the wall: dark
    assert min(pixel(0.3, 3.7)) > 200  # a free corner away from the path: white
    mid = result.waypoints[0, result.waypoints.shape[1] // 2].tolist()
    r, g, b = pixel(*mid)
    assert b > 150 and r < 100  # the path, blue, half-way along it (over the wall's top)


def test_the_picture_needs_no_matplotlib():
    code = ("import sys, torch; from torchsgfp import DiscRobot, OccupancyGrid, plan; from torchsgfp.sketch import sketch_plan; "
            "m = OccupancyGrid(torch.zeros(20, 20, dtype=torch.float64), 0.1); r = DiscRobot(0.1).double(); "
            "res = plan(m, [0.5, 0.5], [1.5, 1.5], r, seed=0); sketch_plan(res, m, r); "
            "print(sorted({n.split('.')[0] for n in sys.modules} & {'matplotlib', 'mpl_toolkits'}))")
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=300,
                          env={**os.environ, "PYTHONPATH": ROOT})
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.strip().splitlines()[-1] == "[]"
