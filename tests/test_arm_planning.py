"""Planning for arms: the Panda in 3D, the planar 3-link arm in 2D, joint limits, the CLI with --robot.

Safety is judged independently of the planner's own dense check: body spheres against the scene's
exact primitives (``scene.signed_distance(centre) > radius``) along densely interpolated paths.
Fast tests plan in :class:`SceneMap`, an analytic occupancy map of a scene; the slow ones in the
Hilbert map that ``scene_hilbert_map`` trains on ``scenes/tabletop.json`` (``load_map`` of the file
gives its exact geometry).
"""
from __future__ import annotations

import copy
import json
import math
from pathlib import Path

import pytest
import torch

import torchsgfp
from torchsgfp import InvalidInputError, InvalidQueryError, URDFRobot, load_robot, worlds
from torchsgfp.arm_offset import segment_occupancy, via_offset
from torchsgfp.options import ARM_PRESET
from torchsgfp.path import resample_by_arc_length
from torchsgfp.safety.dense import densify
from torchsgfp.cli import main
from torchsgfp.maps.base import OccupancyMap
from torchsgfp.problem import finish, prepare_query
from torchsgfp.robots.ik import solve_ik

ROBOTS = Path(__file__).resolve().parents[1] / "robots"
SCENES = Path(__file__).resolve().parents[1] / "scenes"
F64 = torch.float64

# fingertips 10 cm above the table, 20 cm either side of the box (see experiments/robot_tasks.py)
PANDA_START = (-0.4592, 0.5656, -0.4355, -1.3904, 0.2415, 1.9035, 0.7850)
PANDA_GOAL = (0.1043, -0.0811, 0.0917, -2.2403, 0.0089, 2.1595, 0.7850)
PLANAR_START = (-1.6, 0.7, 0.7)
PLANAR_GOAL = (1.6, -0.5, -0.6)


class SceneMap(OccupancyMap):
    """``P(occupied | x) = sigmoid((margin - sdf(x)) / width)`` of a scene: exact, smooth, instant."""

    def __init__(self, scene: worlds.Scene, margin: float = 0.04, width: float = 0.01):
        super().__init__()
        self.scene, self.margin, self.width, self.dim = scene, margin, width, scene.dim
        self.register_buffer("_bounds", scene.bounds(F64))

    def occupancy(self, points: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid((self.margin - self.scene.signed_distance(points)) / self.width)

    def occupancy_bound(self, points: torch.Tensor, radius) -> torch.Tensor:  # the sdf is 1-Lipschitz
        least = self.scene.signed_distance(points) - torch.as_tensor(radius).to(points)
        return torch.sigmoid((self.margin - least) / self.width)

    def bounds(self) -> torch.Tensor:
        return self._bounds


def planar_scene() -> worlds.Scene:
    return worlds.Scene([worlds.Circle((0.8, 0.6), 0.15), worlds.Rectangle((-0.3, 1.05), (0.5, 0.2)),
                         worlds.Rectangle((0.95, -0.65), (0.3, 0.4))], bounds=[[-1.8, -1.8], [1.8, 1.8]])


def sphere_clearance(scene: worlds.Scene, robot: URDFRobot, waypoints: torch.Tensor, step: float = 0.005):
    """Least ``sdf(centre) - radius`` over every body sphere along ``waypoints (K, D)``, densified to
    ``step`` metres of body-point motion; also the number of configurations measured."""
    dense = densify(waypoints.detach().unsqueeze(0).to(F64), robot, step)[0]
    with torch.no_grad():
        centres = robot.sphere_centres(dense)[..., : scene.dim]
    return float((scene.signed_distance(centres) - robot.radii).min()), dense.shape[0]


@pytest.fixture(scope="module")
def panda():
    return load_robot(ROBOTS / "panda.yaml").double()


@pytest.fixture(scope="module")
def panda14():
    """The Panda with 14 surface samples per sphere (axes and cube diagonals)."""
    return URDFRobot.from_urdf(ROBOTS / "franka_panda" / "panda.urdf", ROBOTS / "panda.yaml",
                               surface_points=14).double()


@pytest.fixture(scope="module")
def planar():
    return load_robot(ROBOTS / "planar_3link.yaml").double()


def unlimited(robot: URDFRobot) -> URDFRobot:
    """The same robot without joint limits."""
    twin = copy.deepcopy(robot)
    twin._limits[0], twin._limits[1] = -math.inf, math.inf  # noqa: SLF001
    return twin


# ------------------------------------------------------------------------------------ Panda
def test_panda_reaches_over_the_box_in_a_small_scene(panda14):
    scene = worlds.tabletop_scene()
    occupancy_map = SceneMap(scene)
    start, goal = torch.tensor(PANDA_START, dtype=F64), torch.tensor(PANDA_GOAL, dtype=F64)
    line = start + torch.linspace(0, 1, 64, dtype=F64)[:, None] * (goal - start)
    assert sphere_clearance(scene, panda14, line)[0] < -0.02  # the straight line runs through the box
    result = torchsgfp.plan(occupancy_map, start, goal, panda14, seed=0, offset="line")
    assert bool(result.success[0]), result.reason[0]
    wp = result.waypoints[0]
    assert wp.shape[-1] == 7
    torch.testing.assert_close(wp[0], start)
    torch.testing.assert_close(wp[-1], goal)
    clearance, checked = sphere_clearance(scene, panda14, wp)
    assert clearance > 0 and checked > 100
    lo, hi = panda14.joint_limits
    assert bool(((wp >= lo) & (wp <= hi)).all())


@pytest.mark.slow
@pytest.mark.parametrize("offset", ["line", "via"])
def test_panda_tabletop_in_the_trained_hilbert_map(panda, offset):
    """The experiment's task: the map trained on the tabletop scene's simulated depth cameras (float32)."""
    occupancy_map = torchsgfp.maps.scene_hilbert_map(str(SCENES / "tabletop.json"))
    start, goal = torch.tensor(PANDA_START), torch.tensor(PANDA_GOAL)
    way = "line" if offset == "line" else via_offset(occupancy_map, panda, start, goal, seed=0)[0]
    for seed in range(3):
        result = torchsgfp.plan(occupancy_map, start, goal, panda, seed=seed, offset=way)
        assert result.waypoints.dtype == torch.float32
        assert bool(result.success[0]), result.reason[0]
        clearance, _ = sphere_clearance(worlds.tabletop_scene(), panda, result.waypoints[0])
        assert clearance > 0, f"seed {seed}: a sphere reaches {-clearance:.3f} m into an obstacle"


def test_panda_ik_puts_the_fingertips_where_asked(panda):
    targets = torch.tensor([[0.5, -0.5, 0.3], [0.5, 0.1, 0.3]], dtype=F64) + panda.base_pose[:3, 3]  # on its plate
    seed_q = torch.tensor([0.0, 0.2, 0.0, -2.2, 0.0, 2.4, 0.785], dtype=F64).expand(2, -1)
    free = torch.tensor([True] * 6 + [False])
    ik = solve_ik(panda, targets, seed_q, point=(0, 0, 0.21), direction=(0, 0, -1.0), free=free)
    assert float(ik.position_error.max()) < 1e-5 and float(ik.axis_error.max()) < 1e-5
    assert torch.equal(ik.q[:, 6], seed_q[:, 6])  # joint 7 was not free
    torch.testing.assert_close(ik.q, torch.tensor([PANDA_START, PANDA_GOAL], dtype=F64), atol=1e-3, rtol=0)


# ------------------------------------------------------------------------------- bad queries
def test_wrong_number_of_joints_is_an_input_error(panda):
    occupancy_map = SceneMap(worlds.tabletop_scene())
    with pytest.raises(InvalidInputError, match=r"start must have shape \(\.\.\., 7\)"):
        torchsgfp.plan(occupancy_map, PANDA_START[:6], PANDA_GOAL, panda)
    with pytest.raises(InvalidInputError, match=r"goal must have shape \(\.\.\., 7\)"):
        torchsgfp.plan(occupancy_map, PANDA_START, (*PANDA_GOAL, 0.0), panda)


@pytest.mark.parametrize("which, joint, value", [("start", 3, 0.5), ("goal", 5, -0.5), ("goal", 0, 3.5)])
def test_configuration_outside_the_joint_limits_is_a_query_error(panda, which, joint, value):
    q = {"start": list(PANDA_START), "goal": list(PANDA_GOAL)}
    q[which][joint] = value
    with pytest.raises(InvalidQueryError, match=rf"{which} violates the joint limits of joint {joint}"):
        torchsgfp.plan(SceneMap(worlds.tabletop_scene()), q["start"], q["goal"], panda)


def test_a_batch_outside_the_joint_limits_reads_outside_limits(planar):
    """In a batch, a start or goal outside the joint limits is OUTSIDE_LIMITS (before any map verdict)."""
    inside, outside = list(PLANAR_START), [PLANAR_START[0], 3.5, PLANAR_START[2]]  # joint 1 past its 2.6 rad
    result = torchsgfp.plan(SceneMap(planar_scene()), torch.tensor([outside, inside], dtype=F64),
                            torch.tensor([PLANAR_GOAL, [PLANAR_GOAL[0], PLANAR_GOAL[1], -3.5]], dtype=F64), planar)
    assert [result.status_name(b) for b in range(2)] == ["OUTSIDE_LIMITS", "OUTSIDE_LIMITS"]
    assert not result.success.any() and "violates the joint limits of joint 1" in result.reason[0]


def test_a_stalled_planar_arm_is_stuck_and_says_so_first(planar):
    result = torchsgfp.plan(SceneMap(planar_scene()), PLANAR_START, PLANAR_GOAL, planar, seed=0, offset="line")
    assert result.status_name(0) == "STUCK" and result.reason[0].startswith("stopped after")


# ------------------------------------------------------------------------------ planar arm
def test_via_offset_gets_the_planar_arm_past_what_stalls_the_straight_line(planar):
    scene = planar_scene()
    occupancy_map = SceneMap(scene, margin=0.05)
    start, goal = torch.tensor(PLANAR_START, dtype=F64), torch.tensor(PLANAR_GOAL, dtype=F64)
    options = {"max_iterations": 150}
    stalled = torchsgfp.plan(occupancy_map, start, goal, planar, seed=0, offset="line", **options)
    assert not bool(stalled.success[0])
    assert stalled.status_name(0) in ("STUCK", "ITERATION_LIMIT"), stalled.reason[0]
    waypoints, _ = via_offset(occupancy_map, planar, start, goal, seed=0)
    result = torchsgfp.plan(occupancy_map, start, goal, planar, seed=0, offset=waypoints, **options)
    assert bool(result.success[0]), result.reason[0]
    assert sphere_clearance(scene, planar, result.waypoints[0])[0] > 0


def test_via_offset_shapes_ends_limits_and_seed(planar):
    occupancy_map = SceneMap(planar_scene(), margin=0.05)
    start = torch.tensor([PLANAR_START, (-2.5, 0.5, 0.5)], dtype=F64)
    goal = torch.tensor([PLANAR_GOAL, (-2.2, 0.5, 0.5)], dtype=F64)
    a, clear = via_offset(occupancy_map, planar, start, goal, seed=3, points=40)
    b, _ = via_offset(occupancy_map, planar, start, goal, seed=3, points=40)
    assert a.shape == (2, 40, 3) and clear.shape == (2,) and torch.equal(a, b)
    torch.testing.assert_close(a[:, 0], start)
    torch.testing.assert_close(a[:, -1], goal)
    lo, hi = planar.joint_limits
    assert bool(((a >= lo - 1e-12) & (a <= hi + 1e-12)).all())
    # the second query's straight segment is clear: kept as it is (evenly resampled)
    assert bool(clear[1])
    line = start[1] + torch.linspace(0, 1, 40, dtype=F64)[:, None] * (goal[1] - start[1])
    torch.testing.assert_close(a[1], line)
    with pytest.raises(InvalidInputError, match="p_block"):
        via_offset(occupancy_map, planar, start, goal, p_block=1.5)
    with pytest.raises(InvalidInputError, match="samples"):
        via_offset(occupancy_map, planar, start, goal, samples=-1)
    with pytest.raises(InvalidInputError, match="edge_step"):
        via_offset(occupancy_map, planar, start, goal, edge_step=0.0)
    with pytest.raises(InvalidInputError, match="start"):
        via_offset(occupancy_map, planar, start[:, :2], goal)


def test_segment_occupancy_and_resample(planar):
    occupancy_map = SceneMap(planar_scene(), margin=0.05)
    start, goal = torch.tensor(PLANAR_START, dtype=F64), torch.tensor(PLANAR_GOAL, dtype=F64)
    per = segment_occupancy(occupancy_map, planar, start, goal, checks=9, reduce=False)
    assert per.shape == (9,) and float(per.max()) > 0.9  # the straight swing hits something
    torch.testing.assert_close(segment_occupancy(occupancy_map, planar, start, goal, checks=9), per.max())
    chain = torch.tensor([[0.0, 0.0], [1.0, 0.0], [1.0, 2.0]], dtype=F64)
    out = resample_by_arc_length(chain[None], 4)[0]
    torch.testing.assert_close(out, torch.tensor([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [1.0, 2.0]], dtype=F64))


# ----------------------------------------------------------------------------- joint limits
def folded_query():
    """The planar arm folded (joint 2 at 2.5 rad of its 2.6 limit) swings past a disc that folding
    further avoids: the unconstrained optimum leaves joint 2's limit."""
    scene = worlds.Scene([worlds.Circle((-0.05, 0.6), 0.1)], bounds=[[-1.6, -1.6], [1.6, 1.6]])
    return SceneMap(scene, margin=0.03), (-0.5, 2.5, 0.0), (0.5, 2.5, 0.0)


def test_a_path_that_leaves_the_joint_limits_is_not_a_success(planar):
    occupancy_map, start, goal = folded_query()
    free = torchsgfp.plan(occupancy_map, start, goal, unlimited(planar), seed=0, offset="line")
    assert bool(free.success[0]) and float(free.waypoints[0, :, 1].max()) > 2.65  # wants to leave
    result = torchsgfp.plan(occupancy_map, start, goal, planar, seed=0, offset="line")
    lo, hi = planar.joint_limits
    inside = bool(((result.waypoints >= lo) & (result.waypoints <= hi)).all())
    assert bool(result.success[0]) == inside
    if not inside:
        assert "joint limits" in result.reason[0]


def test_joint_limits_hold_along_a_planned_path(planar):
    occupancy_map, start, goal = folded_query()
    for seed in range(2):
        result = torchsgfp.plan(occupancy_map, start, goal, planar, seed=seed, offset="line")
        lo, hi = planar.joint_limits
        assert bool(((result.waypoints >= lo) & (result.waypoints <= hi)).all())
        assert bool(result.success[0]), result.reason[0]


def test_a_path_just_past_a_limit_is_clamped_onto_it_and_checked_there(planar):
    """A path leaving joint 2's limit by 4.8e-5 rad (as optimised paths did) comes back inside it
    exactly, a success; one leaving it by 0.01 rad fails naming the limits."""
    occupancy_map = SceneMap(worlds.Scene([worlds.Circle((1.2, -1.2), 0.1)], bounds=[[-1.6, -1.6], [1.6, 1.6]]))
    hi = float(planar.joint_limits[1, 1])
    start, goal = torch.tensor([-0.3, 2.5, 0.0], dtype=F64), torch.tensor([0.3, 2.5, 0.0], dtype=F64)
    query = prepare_query(occupancy_map, start, goal, planar, 0.45)
    for past, ok in ((4.8e-5, True), (1e-2, False)):
        u = torch.linspace(0, 1, 41, dtype=F64)[:, None]
        waypoints = start + u * (goal - start)
        waypoints[:, 1] = 2.5 + (hi + past - 2.5) * torch.sin(math.pi * u[:, 0])  # up past the limit and back
        result = finish(occupancy_map, query, waypoints.unsqueeze(0), samples=torch.zeros(1), iterations=torch.zeros(1),
                        map_queries=0)
        assert bool(result.success[0]) == ok, result.reason[0]
        if ok:
            assert float(result.waypoints[0, :, 1].max()) == hi  # on the limit, not past it
            assert float(result.waypoints[0, 0, 1]) == 2.5 and torch.equal(result.waypoints[0, :, [0, 2]],
                                                                           waypoints[:, [0, 2]])
        else:
            assert "leaves the joint limits by up to 0.01" in result.reason[0]


# ---------------------------------------------------------------------------- check_offset
def test_check_offset_returns_a_safe_straight_line_as_drawn_and_changes_nothing_else(planar):
    occupancy_map = SceneMap(planar_scene())
    options = {"offset": "line"}  # the arm preset otherwise
    start, goal = torch.tensor((-1.6, 0.7, 0.7), dtype=F64), torch.tensor((-1.2, 0.5, 0.3), dtype=F64)
    iterated = torchsgfp.plan(occupancy_map, start, goal, planar, seed=0, check_offset=False, **options)
    drawn = torchsgfp.plan(occupancy_map, start, goal, planar, seed=0, check_offset=True, **options)
    assert int(iterated.iterations[0]) >= 3 and bool(iterated.success[0])
    assert int(drawn.iterations[0]) == 0 and bool(drawn.success[0]), drawn.reason[0]
    along = (drawn.waypoints[0] - start) @ (goal - start) / float((goal - start).norm() ** 2)  # (K,) fraction
    torch.testing.assert_close(drawn.waypoints[0], start + along[:, None] * (goal - start))  # the line itself
    assert sphere_clearance(planar_scene(), planar, drawn.waypoints[0])[0] > 0
    # an offset the check refuses: the same iterations, samples and path as without the check
    start, goal = torch.tensor(PLANAR_START, dtype=F64), torch.tensor(PLANAR_GOAL, dtype=F64)
    options["max_iterations"] = 12
    plain = torchsgfp.plan(occupancy_map, start, goal, planar, seed=1, check_offset=False, **options)
    checked = torchsgfp.plan(occupancy_map, start, goal, planar, seed=1, check_offset=True, **options)
    assert int(checked.iterations[0]) == int(plain.iterations[0]) == 12
    torch.testing.assert_close(checked.path.weight, plain.path.weight, rtol=0, atol=0)
    K = plain.waypoints.shape[1]  # the checked offset may have had more waypoints: the rest pads with the goal
    torch.testing.assert_close(checked.waypoints[:, :K], plain.waypoints)
    assert bool((checked.waypoints[:, K:] == goal).all())
    with pytest.raises(InvalidInputError, match="check_offset"):
        torchsgfp.plan(occupancy_map, start, goal, planar, check_offset="yes", **options)


def test_min_waypoints_samples_a_path_no_denser_than_5_cm_needs(planar):
    occupancy_map = SceneMap(planar_scene())
    start, goal = torch.tensor((-1.6, 0.7, 0.7), dtype=F64), torch.tensor((-1.2, 0.5, 0.3), dtype=F64)
    options = {"offset": "line", "min_waypoints": 8}
    few = torchsgfp.plan(occupancy_map, start, goal, planar, seed=0, **options)
    many = torchsgfp.plan(occupancy_map, start, goal, planar, seed=0, **{**options, "min_waypoints": 256})
    assert bool(few.success[0]) and bool(many.success[0])
    assert 8 <= few.waypoints.shape[1] < 64 and many.waypoints.shape[1] >= 256
    body = planar(few.waypoints[0])  # (K, U, 2): no body point moves more than 5 cm between waypoints
    assert float((body[1:] - body[:-1]).norm(dim=-1).max()) <= 0.05
    with pytest.raises(InvalidInputError, match="min_waypoints"):
        torchsgfp.plan(occupancy_map, start, goal, planar, **{**options, "min_waypoints": 1})


# ------------------------------------------------------------------------------------- CLI
def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture
def planar_scene_file(tmp_path, monkeypatch):
    monkeypatch.setenv("TORCHSGFP_CACHE", str(tmp_path / "cache"))
    path = tmp_path / "planar.json"
    worlds.save_scene(planar_scene(), path, viewpoints=[[0.0, -0.3], [1.5, 1.5], [-1.4, -1.4], [1.5, 0.0]],
                      sensor={"num_beams": 720, "max_range": 6.0, "free_spacing": 0.025},
                      map_options={"resolution": 0.05})
    return path


def test_cli_plans_the_planar_arm_in_a_scene_file(tmp_path, capsys, planar_scene_file, planar):
    code, out, err = run(capsys, "plan", "--robot", ROBOTS / "planar_3link.yaml", "--map", planar_scene_file,
                         "--start", *PLANAR_START, "--goal", *PLANAR_GOAL, "--offset", "via",
                         "--out-dir", tmp_path / "out", "--quiet")
    assert code == 0, err
    assert out == "" and err == ""
    record = json.loads((tmp_path / "out" / "plan.json").read_text())
    assert record["success"] is True and record["max_occupancy"] <= 0.45
    assert record["path"][0] == pytest.approx(list(PLANAR_START), abs=1e-4)
    assert record["path"][-1] == pytest.approx(list(PLANAR_GOAL), abs=1e-4)
    assert all(len(q) == 3 for q in record["path"]) and len(record["path"]) >= ARM_PRESET["min_waypoints"]
    body = planar(torch.tensor(record["path"], dtype=F64))  # waypoints no body point moves 5 cm between
    assert float((body[1:] - body[:-1]).norm(dim=-1).max()) <= 0.05
    assert record["robot"]["joint_names"] == ["joint1", "joint2", "joint3"]
    assert record["options"]["lengthscale"] == ARM_PRESET["lengthscale"] and record["options"]["offset"] == "via"
    assert (tmp_path / "out" / "plan.png").read_bytes()[:4] == b"\x89PNG"


def test_cli_plans_the_se2_base_in_the_intel_map(tmp_path, capsys, intel_map):
    code, out, err = run(capsys, "plan", "--robot", ROBOTS / "diff_drive_base.yaml", "--start", -6.0, 0.3, 0.0,
                         "--goal", 10.5, -2.5, -1.5708, "--out-dir", tmp_path, "--quiet")
    assert code == 0, err
    record = json.loads((tmp_path / "plan.json").read_text())
    assert record["success"] is True and all(len(q) == 3 for q in record["path"])
    assert record["path"][-1] == pytest.approx([10.5, -2.5, -1.5708], abs=1e-4)
    assert record["robot"]["type"] == "SE2Robot" and record["options"]["offset"] == "auto" and record["options"]["p_safe"] == 0.45
    assert record["options"]["lengthscale"] == 0.05 and record["options"]["step_smoothing"] is None  # a base's preset
    assert (tmp_path / "plan.png").read_bytes()[:4] == b"\x89PNG"


@pytest.mark.slow
def test_cli_plans_the_panda_in_the_tabletop_scene(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)  # the bundled robot and scene by name, from a folder without them
    code, out, err = run(capsys, "plan", "--robot", "panda", "--map", "tabletop",
                         "--start", *PANDA_START, "--goal", *PANDA_GOAL, "--out-dir", tmp_path, "--quiet")
    assert code == 0, err
    record = json.loads((tmp_path / "plan.json").read_text())
    assert record["success"] is True and all(len(q) == 7 for q in record["path"])
    assert record["robot"]["body_points"] == 342 * 7  # fitted spheres x (centre + 6 surface points)
    assert (tmp_path / "plan.png").read_bytes()[:4] == b"\x89PNG"


def bad_robot(tmp_path, text: str) -> Path:
    path = tmp_path / "bad_robot.yaml"
    path.write_text(text)
    return path


@pytest.mark.parametrize("case, match", [
    ("short start", "--start needs 3 numbers"),
    ("no goal", "--start and --goal are required"),
    ("off limits", "start violates the joint limits of joint 1"),
    ("via for a base", "--offset via is for arms"),
    ("unknown key", "unknown key 'wheels'"),
    ("no urdf key", "needs a 'urdf' key"),
    ("bad yaml", "bad_robot.yaml"),
    ("missing urdf", "URDF file not found"),
    ("bad lr", "--lr must be"),
])
def test_cli_bad_robot_input_exits_2_with_one_line(tmp_path, capsys, planar_scene_file, case, match):
    planar_yaml = ROBOTS / "planar_3link.yaml"
    argv = ["plan", "--map", planar_scene_file, "--out-dir", tmp_path / "out", "--quiet", "--robot", planar_yaml,
            "--start", *PLANAR_START, "--goal", *PLANAR_GOAL]
    if case == "short start":
        argv[argv.index("--start") + 1:argv.index("--goal")] = [0.0, 0.0]
    elif case == "no goal":
        argv = argv[:argv.index("--goal")]
    elif case == "off limits":
        argv[argv.index("--start") + 2] = 2.9
    elif case == "via for a base":
        argv[argv.index("--robot") + 1] = ROBOTS / "disc_base.yaml"
        argv[argv.index("--start") + 1:] = [-1.0, -1.5, "--goal", 1.0, -1.5, "--offset", "via"]
    elif case == "bad lr":
        argv += ["--lr", "-1"]
    else:
        text = {"unknown key": "type: disc\nradius: 0.2\nwheels: 2\n",
                "no urdf key": "type: urdf\nspheres: []\n",
                "bad yaml": "type: [disc\n",
                "missing urdf": "type: urdf\nurdf: nowhere.urdf\n"}[case]
        argv[argv.index("--robot") + 1] = bad_robot(tmp_path, text)
    code, out, err = run(capsys, *argv)
    assert code == 2, (out, err)
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert match in err, err


def test_segment_occupancy_counts_self_collision_as_blocked(panda):
    empty = SceneMap(worlds.Scene([], bounds=[[-2, -2, -1], [2, 2, 2]]))  # nothing to hit: occupancy ~0
    q = torch.rand(512, 7, generator=torch.Generator().manual_seed(0), dtype=F64)
    lo, hi = panda.joint_limits
    q = lo + (hi - lo) * q
    colliding = panda.self_collision(q) > 0
    assert 0 < int(colliding.sum()) < len(q)
    occ = segment_occupancy(empty, panda, q, q, checks=1)
    assert bool((occ[colliding] == 1).all()) and float(occ[~colliding].max()) < 0.01


def test_via_offset_takes_a_start_that_reads_above_p_block(planar):
    start, goal = torch.tensor(PLANAR_START, dtype=F64), torch.tensor(PLANAR_GOAL, dtype=F64)
    with torch.no_grad():
        tip = planar.sphere_centres(start)[-1, :2]
    outward = tip / tip.norm()
    disc = worlds.Circle(tuple((tip + (0.054 + 0.1 + float(planar.radii[-1])) * outward).tolist()), 0.1)
    occupancy_map = SceneMap(worlds.Scene([disc], bounds=[[-1.8, -1.8], [1.8, 1.8]]), margin=0.05)
    with torch.no_grad():
        at_start = float(occupancy_map.occupancy(planar(start)).max())
    assert 0.3 < at_start < 0.45  # above the default p_block, under p_safe: a valid start
    waypoints, clear = via_offset(occupancy_map, planar, start, goal, seed=0)
    assert bool(clear[0])
    assert float(segment_occupancy(occupancy_map, planar, waypoints[0, :-1], waypoints[0, 1:], 8).max()) <= at_start + 0.05
