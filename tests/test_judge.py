"""The independent safety judge (tests/judge.py): hand-built cases with answers computed by hand, then
random queries planned with the defaults on every shipped map, whose successes must all be judged safe."""
import gzip
import math

import numpy as np
import pytest
import torch

import torchsgfp
from torchsgfp.maps.octomap import OctoMapData
from torchsgfp.robots.base import SphereRobot

import judge
from judge_maps import CASES, plan_random, repo_file, self_contact

DISC = torchsgfp.DiscRobot(0.2)


def block_grid() -> judge.GridJudge:
    """20 x 20 cells of 0.1 m from the origin, a 3 x 3 block of occupied cells at x, y in [0.8, 1.1]."""
    values = np.zeros((20, 20))
    values[8:11, 8:11] = 1.0
    return judge.GridJudge(values, 0.1, (0.0, 0.0))


def corner_offset(distance: float) -> np.ndarray:
    """A point ``distance`` m from the block's corner (1.1, 1.1), out along the diagonal."""
    return np.array([1.1, 1.1]) + distance / math.sqrt(2)


def test_disc_overlapping_a_corner_by_15_mm_violates():
    depth = block_grid().depth(corner_offset(0.185)[None], np.array([0.2]))
    assert depth[0] == pytest.approx(0.015, abs=1e-12)


def test_disc_1_mm_clear_of_a_corner_does_not():
    depth = block_grid().depth(corner_offset(0.201)[None], np.array([0.2]))
    assert depth[0] == pytest.approx(-0.001, abs=1e-12)
    v = judge.judge_path(block_grid(), DISC, torch.tensor(np.stack([corner_offset(0.201)] * 2)))
    assert not v.violation


@pytest.mark.parametrize("y, depth", [(1.29, 0.01), (1.2999, 1e-4), (1.3001, None), (1.302, None)])
def test_disc_sliding_along_the_block(y, depth):
    # the block's top face is y = 1.1: a 0.2 m disc along y overlaps it by 1.3 - y
    v = judge.judge_path(block_grid(), DISC, torch.tensor([[0.3, y], [1.7, y]], dtype=torch.float64))
    assert v.violation == (depth is not None)
    if depth is not None:
        assert v.depth == pytest.approx(depth, abs=1e-9)
        assert 0.8 - 1e-9 <= v.where[0] <= 1.1 + 1e-9


def test_a_jump_over_the_block_is_caught_between_waypoints():
    # both waypoints are 0.3 m clear; the segment runs along the middle of the block's middle row, whose cell
    # centres (x 0.85, 0.95, 1.05; y 0.95) are 0.05 m inside their cells
    v = judge.judge_path(block_grid(), DISC, torch.tensor([[0.5, 0.95], [1.4, 0.95]], dtype=torch.float64))
    assert v.violation and v.depth == pytest.approx(0.25)
    assert v.where[1] == pytest.approx(0.95) and min(abs(v.where[0] - x) for x in (0.85, 0.95, 1.05)) < 1e-9


def test_densify_moves_every_arm_sphere_at_most_1_cm():
    robot = torchsgfp.load_robot(repo_file("robots", "panda.yaml"))
    lo, hi = robot.joint_limits
    q, centres, radii, half = judge.densify(robot, torch.stack([lo * 0.9, hi * 0.9]).double())
    moves = np.linalg.norm(np.diff(centres, axis=0), axis=-1)
    assert moves.max() <= judge.STEP_M + 1e-12
    assert np.allclose(half[1:-1], 0.5 * np.maximum(moves[:-1], moves[1:]))
    assert np.allclose(q[[0, -1]], torch.stack([lo * 0.9, hi * 0.9]).numpy())


def test_outside_the_grid_is_unknown_and_blocked_unless_told():
    values = np.zeros((20, 20))
    centre, radius = np.array([[0.15, 1.0]]), np.array([0.2])  # 0.05 m past the grid's edge x = 0
    assert block_free_depth(values, centre, radius) == pytest.approx(0.05)
    assert judge.GridJudge(values, 0.1, (0, 0), unknown_blocked=False).depth(centre, radius)[0] == -np.inf
    values[10, 4] = 0.5  # an unknown cell, x in [0.4, 0.5], y in [1.0, 1.1]
    assert block_free_depth(values, np.array([[0.7, 1.05]]), radius) == pytest.approx(0.0)


def block_free_depth(values, centre, radius) -> float:
    return float(judge.GridJudge(values, 0.1, (0.0, 0.0)).depth(centre, radius)[0])


def test_yawed_ros_map_read_from_the_file(tmp_path):
    # a 10 x 10 image of 0.1 m cells, origin (1, 2), yaw 30 degrees; the pixel in image row 2, column 7 is
    # occupied: in the map's frame it spans x in [0.7, 0.8], y in [0.7, 0.8] (image rows run down from y = 1.0)
    pixels = np.full((10, 10), 254, dtype=np.uint8)
    pixels[2, 7] = 0
    (tmp_path / "m.pgm").write_bytes(b"P5\n10 10\n255\n" + pixels.tobytes())
    (tmp_path / "m.yaml").write_text("image: m.pgm\nresolution: 0.1\norigin: [1.0, 2.0, 0.5235987755982988]\n"
                                     "negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n")
    jd = judge.GridJudge.of(torchsgfp.read_ros_map(str(tmp_path / "m.yaml")))
    c, s = math.cos(math.pi / 6), math.sin(math.pi / 6)
    corner = np.array([1.0 + 0.8 * c - 0.8 * s, 2.0 + 0.8 * s + 0.8 * c])  # the cell's far corner (0.8, 0.8)
    out = np.array([c - s, s + c]) / math.sqrt(2)  # the map frame's diagonal, in the world
    radius = np.array([0.05])
    assert jd.depth((corner + 0.04 * out)[None], radius)[0] == pytest.approx(0.01, abs=1e-9)
    assert jd.depth((corner + 0.06 * out)[None], radius)[0] == pytest.approx(-0.01, abs=1e-9)
    # without the yaw the same world point would be clear of the cell
    unyawed = judge.GridJudge(jd.blocked * 1.0, 0.1, (1.0, 2.0), unknown_blocked=False)
    assert unyawed.depth((corner + 0.04 * out)[None], radius)[0] < 0


def cube_leaf_map() -> OctoMapData:
    """Free 0.1 m leaves filling [0, 1]^3 but for one occupied 0.2 m leaf, the cube [0.4, 0.6]^3."""
    axis = np.arange(10) * 0.1 + 0.05
    grid = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), -1).reshape(-1, 3)
    free = grid[~((grid > 0.4) & (grid < 0.6)).all(-1)]
    centres = torch.tensor(np.concatenate([free, [[0.5, 0.5, 0.5]]]))
    sizes = torch.tensor([0.1] * len(free) + [0.2], dtype=torch.float64)
    occupied = torch.tensor([False] * len(free) + [True])
    return OctoMapData(0.1, len(centres), "OcTree", centres, sizes, occupied)


@pytest.mark.parametrize("centre, depth", [
    ((0.68, 0.5, 0.5), 0.02),  # 0.08 m from the leaf's face x = 0.6
    ((0.75, 0.5, 0.5), -np.inf),  # nothing blocked within the ball's bounding box
    ((0.6 + 0.09 / math.sqrt(3),) * 3, 0.01),  # 0.09 m from the corner (0.6, 0.6, 0.6)
    ((0.5, 0.5, 0.62), 0.08),
    ((0.5, 0.5, 0.5), 0.1),  # the centre inside the leaf: distance 0
])
def test_a_cube_leaf(centre, depth):
    got = judge.octomap_judge(cube_leaf_map()).depth(np.array([centre]), np.array([0.1]))
    assert got[0] == pytest.approx(depth, abs=1e-9)


def test_space_no_leaf_covers_is_blocked_unless_told():
    centre, radius = np.array([[0.95, 0.2, 0.2]]), np.array([0.1])  # 0.05 m past the leaves at x = 1
    assert judge.octomap_judge(cube_leaf_map()).depth(centre, radius)[0] == pytest.approx(0.05)
    assert judge.octomap_judge(cube_leaf_map(), unobserved_blocked=False).depth(centre, radius)[0] == -np.inf


def test_the_issue_s_octomap_point_is_inside_an_occupied_leaf():
    # issue 21: at (-4.843, 1.811, 2.36) a 0.2 m ball is 0.126 m from the centre of the occupied 5 cm leaf at
    # (-4.875, 1.725, 2.225), i.e. 0.1260 m from its cube [-4.9, -4.85] x [1.7, 1.75] x [2.2, 2.25]
    jd = judge.octomap_judge(torchsgfp.read_octomap(repo_file("data", "octomap", "fr_078_tidyup.bt")))
    gap = math.dist((-4.843, 1.811, 2.36), (-4.85, 1.75, 2.25))
    depth = jd.depth(np.array([[-4.843, 1.811, 2.36]]), np.array([0.2]))[0]
    assert depth >= 0.2 - gap - 1e-9 > 0.07


def test_primitive_distances():
    box = {"type": "box", "centre": [0, 0, 0], "size": [2, 4, 6]}
    assert judge.primitive_sdf(box, np.array([[4.0, 6.0, 3.0], [0.5, 0, 0]])).tolist() == pytest.approx([5.0, -0.5])
    cyl = {"type": "cylinder", "centre": [1, 1, 1], "radius": 0.5, "height": 2}
    got = judge.primitive_sdf(cyl, np.array([[1 + 3.5, 1, 1], [1, 1, 2 + 0.3], [1 + 3.5, 1, 2 + 4], [1.1, 1, 1]]))
    assert got.tolist() == pytest.approx([3.0, 0.3, 5.0, -0.4])
    ball = {"type": "circle", "centre": [1, 2], "radius": 1}
    assert judge.primitive_sdf(ball, np.array([[4.0, 6.0]])).tolist() == pytest.approx([4.0])
    with pytest.raises(ValueError, match="'torus'"):
        judge.primitive_sdf({"type": "torus", "centre": [0, 0, 0]}, np.zeros((1, 3)))


def test_scene_table_top_and_floor():
    # tabletop.json's table top is the box centred (0.55, -0.15, 0.18) of height 0.04: its top face is z = 0.2
    jd = judge.SceneJudge(repo_file("scenes", "tabletop.json"), SphereRobot(0.1))
    depth = jd.depth(np.array([[[0.7, -0.4, 0.29], [0.0, 0.5, 0.05], [0.0, 0.5, 0.5]]]), np.full((1, 3), 0.1))
    assert depth[0].tolist() == pytest.approx([0.01, 0.05, -0.3])  # the table; the floor z = 0; the wall x = -0.4


def test_the_shipped_panda_stands_clear_of_the_floor():
    robot = torchsgfp.load_robot(repo_file("robots", "panda.yaml"))  # fitted spheres on a 2 cm plate
    jd = judge.SceneJudge(repo_file("scenes", "tabletop.json"), robot)
    centres, radii = judge.robot_balls(robot, np.zeros((1, robot.dof)))
    assert not (centres[0, :, 2] < radii).any()  # no sphere dips below z = 0, upright at q = 0
    depth = jd.depth(centres, np.broadcast_to(radii, centres.shape[:-1]))
    assert depth.max() < 0


def test_the_issue_s_panda_self_contact_is_caught():
    # issue 21: a default-option tabletop plan reported safe has a 2.4 cm contact of panda_link1 and panda_link5
    # (pybullet, real meshes) at this configuration
    robot = torchsgfp.load_robot(repo_file("robots", "panda.yaml"))
    contact = self_contact(robot)
    q = np.array([[-2.2434, 1.4473, -1.8631, -3.0946, -0.5076, 2.2671, 1.7184]])
    assert contact.depth(q)[0] > 0.02
    lo, hi = robot.joint_limits.numpy()
    assert contact.depth(((lo + hi) / 2)[None])[0] == 0.0
    jd = judge.SceneJudge(repo_file("scenes", "tabletop.json"), robot, contact)
    v = judge.judge_path(jd, robot, torch.tensor(np.repeat(q, 2, 0)))
    assert v.violation and v.self_contact > 0.02


def write_log(path, lines):
    with gzip.open(path, "wt") as fh:
        for ranges in lines:
            fh.write(f"FLASER {len(ranges)} {' '.join(f'{r:.2f}' for r in ranges)} 0 0 0 0 0 0 0 sim 0\n")


def test_observed_cells_of_a_hand_made_log(tmp_path):
    # one scan from (0, 0) heading +x: 180 beams 1 degree apart from -90 degrees; beams 85-94 (-5 to +4 degrees)
    # read 81.9 (the recurring top reading: a no-return), the others hit at 2 m
    ranges = [2.0] * 180
    ranges[85:95] = [81.9] * 10
    write_log(tmp_path / "one.log.gz", [ranges])
    scans = torchsgfp.read_carmen(str(tmp_path / "one.log.gz"))
    seen, lower = judge.observed_cells(scans, 0.05)

    def at(x, y):  # outside the grid: not seen
        i, j = int((y - lower[1]) // 0.05), int((x - lower[0]) // 0.05)
        return 0 <= i < seen.shape[0] and 0 <= j < seen.shape[1] and bool(seen[i, j])

    assert at(1.01, 1.01) and at(1.414, 1.414) and at(0.3, -0.3)  # along hit beams (45 degrees), end cells included
    four, five = math.radians(4), math.radians(5)
    # no-returns: free along the beam up to the farthest return of the log (2 m), no end point
    assert at(1.9 * math.cos(four), 1.9 * math.sin(four)) and at(1.5 * math.cos(five), -1.5 * math.sin(five))
    assert not at(2.2 * math.cos(four), 2.2 * math.sin(four)) and not at(50.0, 50.0 * math.tan(four))
    assert not at(84.0, 0.0)  # past the sensor's max range (81.85 m) too
    assert not at(1.5, 1.5) and not at(-0.5, -0.5)  # beyond a hit, behind the sensor
    assert lower.tolist() == pytest.approx([-0.05, -2.05])  # on the lattice of 5 cm cells from the world's origin


def test_observed_cells_agree_with_the_intel_map_cell_by_cell(intel_map):
    # the judge's raycast and the map's observed-space grid, each on the 5 cm lattice from the world's origin
    seen, lower = judge.observed_cells(torchsgfp.read_carmen(torchsgfp.maps.datasets.intel_log()), 0.05)
    grid = intel_map.observed
    assert grid.resolution == 0.05
    k = np.round((grid.origin.double().numpy() - lower) / 0.05).astype(np.int64)  # the map's first cell in the judge's
    assert np.allclose(grid.origin.double().numpy(), lower + k * 0.05, atol=1e-9)
    mine = np.zeros_like(seen)
    h, w = grid.grid.shape
    mine[k[1]:k[1] + h, k[0]:k[0] + w] = grid.grid.cpu().numpy() == 0
    assert int(seen.sum()) > 600_000
    assert int((seen != mine).sum()) == 0


def test_a_straight_line_through_intel_walls_is_judged_unsafe(intel_map, intel_poses):
    jd = judge.LogJudge(intel_map, torchsgfp.read_carmen(torchsgfp.maps.datasets.intel_log()))
    far = (intel_poses[:, None] - intel_poses[None]).norm(dim=-1).argmax()
    a, b = intel_poses[far // len(intel_poses)], intel_poses[far % len(intel_poses)]
    v = judge.judge_path(jd, DISC, torch.stack([a, b]).double())
    assert v.violation and v.occupancy > 0.45
    here = judge.judge_path(jd, DISC, torch.stack([a, a]).double())
    assert not here.violation  # a pose the robot stood at, where a 0.2 m disc reads at most 0.3


def assert_judged_safe(case, n: int, seed: int):
    m, robot, jd = case.load()
    result = plan_random(m, robot, n, seed)
    assert bool(result.success.any()), f"{case.name}: no query succeeded ({set(result.reason)})"
    bad = [(b, v) for b, v in enumerate(judge.judge_result(jd, robot, result)) if v is not None and v.violation]
    assert not bad, (f"{case.name}: {len(bad)} of {int(result.success.sum())} successes unsafe, e.g. query "
                     f"{bad[0][0]} depth {bad[0][1].depth:.4f} m at {np.round(bad[0][1].where, 3).tolist()}, "
                     f"occupancy {bad[0][1].occupancy:.3f}")


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_random_successes_are_safe(case):
    assert_judged_safe(case, 3 if case.arm else 2, seed=21)


@pytest.mark.slow
@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_many_random_successes_are_safe(case):
    assert_judged_safe(case, case.slow_n, seed=2100)
