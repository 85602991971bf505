"""URDFRobot: forward kinematics, Jacobians, body spheres, limits and errors."""

import math
import warnings
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
import pytorch_kinematics as pk
import torch

from torchsgfp.errors import InvalidInputError, InvalidQueryError, RobotDescriptionError
from torchsgfp.robots.loader import load_robot
from torchsgfp.robots.urdf import URDFRobot, surface_directions

ROBOTS = Path(__file__).resolve().parents[1] / "robots"
PANDA_URDF = ROBOTS / "franka_panda" / "panda.urdf"
PLANAR_URDF = ROBOTS / "planar_3link.urdf"
FINGERS = {"panda_finger_joint1": 0.04, "panda_finger_joint2": 0.04}


@pytest.fixture(scope="module")
def panda():
    return load_robot(ROBOTS / "panda.yaml").double()


@pytest.fixture(scope="module")
def planar():
    return load_robot(ROBOTS / "planar_3link.yaml").double()


def random_q(robot, n, seed=0):
    """``n`` configurations drawn uniformly inside the joint limits (float64)."""
    g = torch.Generator().manual_seed(seed)
    lo, hi = robot.joint_limits
    return lo + (hi - lo) * torch.rand(n, robot.dof, generator=g, dtype=torch.float64)


# --- forward kinematics -------------------------------------------------------------------------
def _rx(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1.0]])


def _rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])


def _tr(x, y, z):
    out = np.eye(4)
    out[:3, 3] = (x, y, z)
    return out


def hand_flange(q1: float) -> np.ndarray:
    """panda_link8 origin with joint 1 at q1, the others at 0, from panda.urdf's joint origins."""
    half = 1.57079632679  # the URDF's rpy value
    chain = [
        _tr(0, 0, 0.333) @ _rz(q1),  # panda_joint1: xyz 0 0 0.333, axis z
        _rx(-half),  # panda_joint2: rpy -pi/2 0 0
        _tr(0, -0.316, 0) @ _rx(half),  # panda_joint3
        _tr(0.0825, 0, 0) @ _rx(half),  # panda_joint4
        _tr(-0.0825, 0.384, 0) @ _rx(-half),  # panda_joint5
        _rx(half),  # panda_joint6
        _tr(0.088, 0, 0) @ _rx(half),  # panda_joint7
        _tr(0, 0, 0.107),  # panda_joint8 (fixed)
    ]
    pose = np.eye(4)
    for t in chain:
        pose = pose @ t
    return pose[:3, 3]


def test_panda_flange_matches_hand_computation():
    robot = URDFRobot.from_urdf(
        PANDA_URDF,
        {"spheres": [{"link": "panda_link8", "centre": [0, 0, 0], "radius": 0.0}]},
        end_link="panda_link8",
    ).double()
    assert robot.dof == 7
    np.testing.assert_allclose(hand_flange(0.0), [0.088, 0.0, 0.926], atol=1e-9)  # the hand sum itself
    for q1 in (0.0, math.pi / 2, -1.0):
        q = torch.zeros(7, dtype=torch.float64)
        q[0] = q1
        got = robot.sphere_centres(q)[0].numpy()
        np.testing.assert_allclose(got, hand_flange(q1), atol=1e-6)


def test_fk_agrees_with_pytorch_kinematics(panda):
    q = random_q(panda, 16)
    chain = pk.build_chain_from_urdf(PANDA_URDF.read_text()).to(dtype=torch.float64)
    names = chain.get_joint_parameter_names()
    full = torch.zeros(16, len(names), dtype=torch.float64)
    for i, name in enumerate(names):
        full[:, i] = q[:, panda.joint_names.index(name)] if name in panda.joint_names else FINGERS[name]  # mimic: equal
    frames = chain.forward_kinematics(full)
    expected = torch.stack(
        [
            frames[s.link].transform_points(torch.tensor([s.centre], dtype=torch.float64))[:, 0]
            for s in panda.spheres
        ],
        dim=1,
    )
    base = panda.base_pose  # the description's mounting plate
    expected = expected @ base[:3, :3].T + base[:3, 3]
    # pytorch-kinematics rounds the URDF's origins to float32 (about 1e-8 m); ours stay float64
    torch.testing.assert_close(panda.sphere_centres(q), expected, atol=1e-6, rtol=0)


def test_leading_dimensions_and_body_point_layout(panda):
    q = random_q(panda, 6).reshape(2, 3, 7)
    points = panda(q)
    k = 1 + 6
    assert points.shape == (2, 3, panda.num_spheres * k, 3)
    torch.testing.assert_close(points.reshape(6, -1, 3), panda(q.reshape(6, 7)))
    per_sphere = points.reshape(2, 3, panda.num_spheres, k, 3)
    centres = panda.sphere_centres(q)
    torch.testing.assert_close(per_sphere[..., 0, :], centres)
    dist = (per_sphere[..., 1:, :] - centres.unsqueeze(-2)).norm(dim=-1)
    torch.testing.assert_close(dist, panda.radii[:, None].expand_as(dist[0, 0]).expand_as(dist))


def test_planar_points_are_projected_discs(planar):
    q = random_q(planar, 4)
    points = planar(q).reshape(4, planar.num_spheres, 9, 2)
    centres = planar.sphere_centres(q)
    torch.testing.assert_close(centres[..., 2], torch.zeros_like(centres[..., 2]))  # arm stays in its plane
    offsets = planar.radii[:, None, None] * torch.cat(
        [torch.zeros(1, 2, dtype=torch.float64), surface_directions(2, 8)]
    )
    torch.testing.assert_close(points, centres[..., None, :2] + offsets)


def test_base_pose_moves_every_point():
    spheres = {"spheres": [{"link": "tool", "centre": [0, 0, 0], "radius": 0.0}], "workspace_dim": 2}
    moved = {**spheres, "base_xyz": [1.0, 2.0, 0.0], "base_rpy": [0, 0, math.pi / 2]}
    plain = URDFRobot.from_urdf(PLANAR_URDF, spheres).double()
    shifted = URDFRobot.from_urdf(PLANAR_URDF, moved).double()
    q = torch.tensor([0.3, -0.2, 0.5], dtype=torch.float64)
    x, y = plain(q)[0]
    torch.testing.assert_close(shifted(q)[0], torch.stack([1.0 - y, 2.0 + x]))
    # tool tip at the zero configuration: 0.6 + 0.5 + 0.4 m along x
    torch.testing.assert_close(
        plain(torch.zeros(3, dtype=torch.float64))[0], torch.tensor([1.5, 0.0]).double()
    )


# --- Jacobians ----------------------------------------------------------------------------------
def finite_difference(robot, q, eps=1e-6):
    cols = []
    for j in range(robot.dof):
        dq = torch.zeros_like(q)
        dq[j] = eps
        cols.append((robot(q + dq) - robot(q - dq)) / (2 * eps))
    return torch.stack(cols, -1)  # (U, d, D)


@pytest.mark.parametrize("name", ["panda", "planar"])
def test_jacobian_matches_finite_differences(name, panda, planar):
    robot = {"panda": panda, "planar": planar}[name]
    for q in random_q(robot, 3, seed=1):
        fd = finite_difference(robot, q)
        torch.testing.assert_close(robot.jacobian(q), fd, atol=1e-7, rtol=0)
        # autograd through forward gives J^T g for a random g
        g = torch.randn(fd.shape[:-1], generator=torch.Generator().manual_seed(2), dtype=torch.float64)
        qq = q.clone().requires_grad_()
        (robot(qq) * g).sum().backward()
        torch.testing.assert_close(qq.grad, torch.einsum("ud,udj->j", g, fd), atol=1e-7, rtol=0)


def test_prismatic_and_mimic_joint_jacobian():
    """The Panda's finger joint left active; the second finger mimics the first (not a DOF)."""
    spheres = [
        {"link": "panda_leftfinger", "centre": [0, 0.01, 0.02], "radius": 0.01},
        {"link": "panda_rightfinger", "centre": [0, 0.01, 0.02], "radius": 0.01},
    ]
    robot = URDFRobot.from_urdf(PANDA_URDF, {"spheres": spheres, "surface_points": 0}).double()
    assert robot.dof == 8 and robot.joint_names[7:] == ["panda_finger_joint1"]
    q = random_q(robot, 1, seed=3)[0]
    torch.testing.assert_close(robot.jacobian(q), finite_difference(robot, q), atol=1e-7, rtol=0)
    jac = robot.jacobian(q)[:, :, 7]  # both fingers move with the one finger joint, in opposite directions
    torch.testing.assert_close(jac[0], -jac[1])
    assert jac[0].norm() == pytest.approx(1.0)
    q2 = q.clone()
    q2[7] += 0.01  # the gap between the finger spheres opens by 2 x 1 cm
    gap = [(robot.sphere_centres(x)[0] - robot.sphere_centres(x)[1]).norm() for x in (q, q2)]
    assert float(gap[1] - gap[0]) == pytest.approx(0.02, abs=1e-9)


# --- body spheres -------------------------------------------------------------------------------
def test_spheres_move_rigidly_with_their_links(panda):
    centres = panda.sphere_centres(random_q(panda, 20, seed=4))  # (20, S, 3)
    links = [s.link for s in panda.spheres]
    checked = 0
    for link in set(links):
        idx = [i for i, name in enumerate(links) if name == link]
        if len(idx) < 2:
            continue
        d = torch.cdist(centres[:, idx], centres[:, idx], compute_mode="donot_use_mm_for_euclid_dist")  # (20, n, n)
        torch.testing.assert_close(d, d[:1].expand_as(d), atol=1e-9, rtol=0)
        checked += 1
    assert checked >= 8
    # and a sphere of one link does move relative to a sphere of the next one
    a, b = links.index("panda_link3"), links.index("panda_link5")
    gap = (centres[:, a] - centres[:, b]).norm(dim=-1)
    assert gap.max() - gap.min() > 0.05


# --- joint limits -------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "urdf, yaml_name", [(PANDA_URDF, "panda.yaml"), (ROBOTS / "kuka_iiwa" / "model.urdf", "kuka_iiwa.yaml")]
)
def test_joint_limits_match_the_xml(urdf, yaml_name):
    robot = load_robot(ROBOTS / yaml_name)
    joints = {j.get("name"): j.find("limit") for j in ET.parse(urdf).getroot().iter("joint")}
    expected = [
        [float(joints[n].get("lower")) for n in robot.joint_names],
        [float(joints[n].get("upper")) for n in robot.joint_names],
    ]
    assert robot.joint_limits.shape == (2, 7)
    torch.testing.assert_close(robot.joint_limits, torch.tensor(expected, dtype=torch.float64))


def test_check_configuration_rejects_limit_violations(panda):
    q = torch.zeros(7, dtype=torch.float64)
    q[3] = -1.0
    panda.check_configuration(q, "start")  # inside
    q[3] = 0.5  # panda_joint4 upper limit is 0.0
    with pytest.raises(InvalidQueryError, match="joint 3"):
        panda.check_configuration(q, "start")


# --- dtype and device ---------------------------------------------------------------------------
def test_dtype_follows_module_and_input(panda):
    q = random_q(panda, 5)
    ref = panda(q)
    single = load_robot(ROBOTS / "panda.yaml").to(torch.float32)
    out = single(q.float())
    assert out.dtype == torch.float32 and single.radii.dtype == torch.float32
    torch.testing.assert_close(out.double(), ref, atol=1e-5, rtol=0)
    assert single(q).dtype == torch.float64  # float64 input on a float32 module still works


# --- errors -------------------------------------------------------------------------------------
def test_missing_and_malformed_files(tmp_path):
    with pytest.raises(RobotDescriptionError, match="not found"):
        URDFRobot.from_urdf(tmp_path / "nope.urdf")
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot name='x'><link name='a'/>")
    with pytest.raises(RobotDescriptionError, match="malformed"):
        URDFRobot.from_urdf(bad)
    with pytest.raises(RobotDescriptionError, match="not found"):
        URDFRobot.from_urdf(PLANAR_URDF, tmp_path / "nope.yaml")
    broken = tmp_path / "broken.yaml"
    broken.write_text("spheres: [unclosed")
    with pytest.raises(RobotDescriptionError, match="malformed YAML"):
        URDFRobot.from_urdf(PLANAR_URDF, broken)


@pytest.mark.parametrize(
    "desc, end_link, match",
    [
        (
            {"spheres": [{"link": "hand", "centre": [0, 0, 0], "radius": 0.1}]},
            None,
            "'hand', which is not in the chain",
        ),
        (
            {"spheres": [{"link": "panda_hand", "centre": [0, 0, 0], "radius": 0.1}]},
            "panda_link4",
            "not in the chain",
        ),
        (
            {"spheres": [{"link": "panda_link1", "centre": [0, 0, 0], "radius": 0.1}]},
            "panda_flange",
            "end_link 'panda_flange'",
        ),
        (
            {"spheres": [{"link": "panda_link1", "center": [0, 0, 0], "radius": 0.1}]},
            None,
            "exactly the keys",
        ),
        ({"spheres": [{"link": "panda_link1", "centre": [0, 0], "radius": 0.1}]}, None, "3 finite numbers"),
        ({"spheres": [{"link": "panda_link1", "centre": [0, 0, 0], "radius": -1}]}, None, ">= 0"),
        ({"fixed_joints": {"panda_joint9": 0.0}}, None, "panda_joint9"),
        ({"fixed_joints": {"panda_finger_joint1": 0.5}}, None, "outside its limits"),
        ({"sphere": []}, None, "unknown body-point keys"),
        (
            {"spheres": [{"link": "panda_link1", "centre": [0, 0, 0], "radius": 0.1}], "surface_points": 5},
            None,
            "0, 6, 14 or 26",
        ),
        ({"sphere_tolerance": 0}, None, "sphere_tolerance must be > 0"),
        ({"self_collision_ignore": [["panda_link1"]]}, None, "pairs"),
    ],
)
def test_bad_descriptions_raise(desc, end_link, match):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(RobotDescriptionError, match=match):
            URDFRobot.from_urdf(PANDA_URDF, desc, end_link=end_link)


def test_wrong_number_of_joints(panda):
    with pytest.raises(InvalidInputError, match=r"shape \(\.\.\., 7\)"):
        panda(torch.zeros(9, dtype=torch.float64))
    with pytest.raises(InvalidInputError, match="floating-point"):
        panda(torch.zeros(7, dtype=torch.long))
    with pytest.raises(InvalidInputError, match=r"shape \(\.\.\., 7\)"):
        panda.jacobian(torch.zeros(2, 6, dtype=torch.float64))


def test_load_robot_errors(tmp_path):
    with pytest.raises(RobotDescriptionError, match="not found"):
        load_robot(tmp_path / "none.yaml")
    f = tmp_path / "r.yaml"
    f.write_text("type: urdf\nspheres: []\n")
    with pytest.raises(RobotDescriptionError, match="'urdf' key"):
        load_robot(f)
    f.write_text("type: urdf\nurdf: missing.urdf\n")
    with pytest.raises(RobotDescriptionError, match="missing.urdf"):
        load_robot(f)
