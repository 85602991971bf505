"""Reading real URDFs: example-robot-data and pybullet_data robots, joint kinds, paths, faults."""

import math
from importlib import metadata
from pathlib import Path

import pybullet_data
import pytest
import pytorch_kinematics as pk
import torch

from torchsgfp.errors import RobotDescriptionError
from torchsgfp.robots.urdf import URDFRobot, rpy_matrix
from torchsgfp.robots.urdf_model import read_urdf, resolve_mesh

ERD = Path(metadata.distribution("example-robot-data").locate_file("cmeel.prefix/share/example-robot-data"))
ERD_URDFS = sorted(ERD.rglob("*.urdf"))
PYBULLET = Path(pybullet_data.getDataPath())
ROBOTS = Path(__file__).resolve().parents[1] / "robots"


def one_sphere(path: Path) -> dict:
    """A description with one sphere on the root link: loading without a sphere fit."""
    return {"spheres": [{"link": read_urdf(path).root, "centre": [0, 0, 0], "radius": 0.1}]}


def test_example_robot_data_loads():
    assert len(ERD_URDFS) == 69
    failed, loaded = {}, []
    for path in ERD_URDFS:
        try:
            robot = URDFRobot.from_urdf(path, one_sphere(path))
            assert robot.dof == len(robot.joint_names)
            loaded.append(robot.dof)
        except RobotDescriptionError as e:
            failed[path.name] = str(e)
            assert str(path) in str(e)  # every refusal names its file
    assert len(failed) <= 4, failed
    assert sum(d >= 6 for d in loaded) >= 50  # arms, legged robots, humanoids: real joint spaces
    # the two real faults in the set: an empty <robot>, a mimic joint whose master does not exist
    assert "no <link> elements" in failed.get("ur3.urdf", "")
    # and two rigid bodies (drones) with no movable joint: nothing to plan
    assert "no movable joint" in failed.get("iris_simple.urdf", "") and "no movable joint" in failed.get(
        "quadrotor_base.urdf", "")


@pytest.mark.parametrize(
    "rel, dof",
    [
        ("kuka_iiwa/model.urdf", 7),
        ("franka_panda/panda.urdf", 8),  # 7 arm joints + 1 finger joint; the second finger mimics it
        ("husky/husky.urdf", 4),  # leftover xacro text: $(optenv ...)
        ("r2d2.urdf", None),
        ("racecar/racecar.urdf", None),
    ],
)
def test_pybullet_data_robots_load(rel, dof):
    path = PYBULLET / rel
    robot = URDFRobot.from_urdf(path, one_sphere(path))
    if dof is not None:
        assert robot.dof == dof


@pytest.mark.parametrize("rel", ["cube.urdf", "objects/mug.urdf", "sphere2.urdf"])
def test_a_urdf_without_a_movable_joint_is_refused_at_load_time(rel):
    path = PYBULLET / rel
    with pytest.raises(RobotDescriptionError, match=rf"{path}: no movable joint"):
        URDFRobot.from_urdf(path, one_sphere(path))
    with pytest.raises(RobotDescriptionError, match="no movable joint"):  # before any sphere fit
        URDFRobot.from_urdf(path)


def test_holding_every_joint_still_leaves_no_configuration():
    path = PYBULLET / "kuka_iiwa" / "model.urdf"
    held = {f"lbr_iiwa_joint_{i}": 0.0 for i in range(1, 8)}
    with pytest.raises(RobotDescriptionError, match="no movable joint .fixed_joints holds"):
        URDFRobot.from_urdf(path, {**one_sphere(path), "fixed_joints": held})


def test_continuous_joints_are_unbounded_without_a_position_limit():
    path = PYBULLET / "r2d2.urdf"
    robot = URDFRobot.from_urdf(path, one_sphere(path))
    wheels = [i for i, n in enumerate(robot.joint_names) if "wheel" in n]
    assert len(wheels) == 4
    assert torch.isinf(robot.joint_limits[:, wheels]).all()
    assert (robot.joint_limits[0, wheels] < 0).all()


def test_xacro_optenv_takes_its_default():
    model = read_urdf(PYBULLET / "husky" / "husky.urdf")
    imu = next(j for j in model.joints if j.child == "imu_link")
    assert imu.origin.xyz == (0.19, 0.0, 0.149)
    assert imu.origin.rpy == (0.0, -1.5708, 3.1416)


NAMED = ["ur5_robot.urdf", "panda.urdf", "xarm7.urdf", "kinova.urdf", "tiago.urdf"]


@pytest.mark.parametrize("name", NAMED)
def test_fk_matches_pytorch_kinematics(name):
    path = next(p for p in ERD_URDFS if p.name == name)
    model = read_urdf(path)
    links = [link for link in model.links]
    desc = {"spheres": [{"link": link, "centre": [0.01, 0.02, 0.03], "radius": 0.0} for link in links]}
    robot = URDFRobot.from_urdf(path, desc).double()
    chain = pk.build_chain_from_urdf(path.read_bytes()).to(dtype=torch.float64)
    g = torch.Generator().manual_seed(0)
    lo, hi = robot.joint_limits.clamp(-math.pi, math.pi)
    q = lo + (hi - lo) * torch.rand(8, robot.dof, generator=g, dtype=torch.float64)
    value = dict(zip(robot.joint_names, q.T))
    full = []
    for n in chain.get_joint_parameter_names():  # mimic joints: multiplier * master + offset
        joint = model.joint(n)
        full.append(value[n] if joint.mimic is None else joint.mimic[1] * value[joint.mimic[0]] + joint.mimic[2])
    frames = chain.forward_kinematics(torch.stack(full, -1))
    local = torch.tensor([[0.01, 0.02, 0.03]], dtype=torch.float64)
    expected = torch.stack([frames[link].transform_points(local)[:, 0] for link in links], 1)
    # pytorch-kinematics holds the URDF's origins in float32 (about 1e-7 m of rounding)
    torch.testing.assert_close(robot.sphere_centres(q), expected, atol=2e-6, rtol=0)


def panda_on(base_joint: str, tmp_path: Path) -> Path:
    """pybullet_data's Panda on a ``planar`` / ``floating`` joint from a world link (a mobile manipulator)."""
    text = (PYBULLET / "franka_panda" / "panda.urdf").read_text()
    joint = (
        f'<link name="world"/><joint name="base" type="{base_joint}"><parent link="world"/>'
        f'<child link="panda_link0"/><axis xyz="0 0 1"/></joint>'
    )
    out = tmp_path / "franka_panda" / f"panda_{base_joint}.urdf"
    out.parent.mkdir()
    out.write_text(text.replace('<link name="panda_link0">', joint + '<link name="panda_link0">', 1))
    return out


def test_planar_base_joins_the_configuration(tmp_path):
    path = panda_on("planar", tmp_path)
    desc = {"spheres": [{"link": "panda_hand", "centre": [0, 0, 0.1], "radius": 0.05}]}
    mobile = URDFRobot.from_urdf(path, desc).double()
    fixed = URDFRobot.from_urdf(PYBULLET / "franka_panda" / "panda.urdf", desc).double()
    assert mobile.joint_names[:3] == ["base_x", "base_y", "base_yaw"] and mobile.dof == 3 + fixed.dof
    g = torch.Generator().manual_seed(1)
    arm = torch.rand(5, fixed.dof, generator=g, dtype=torch.float64) * 0.5
    base = torch.tensor([1.5, -2.0, 0.7], dtype=torch.float64)
    got = mobile.sphere_centres(torch.cat([base.expand(5, 3), arm], -1))
    c, s = math.cos(0.7), math.sin(0.7)
    rot = torch.tensor([[c, -s, 0], [s, c, 0], [0, 0, 1]], dtype=torch.float64)
    expected = fixed.sphere_centres(arm) @ rot.T + torch.tensor([1.5, -2.0, 0.0], dtype=torch.float64)
    torch.testing.assert_close(got, expected, atol=1e-12, rtol=0)
    q = torch.cat([base, arm[0]]).requires_grad_()
    jac = mobile.sphere_jacobian(q.detach())[0]  # (3, D)
    mobile.sphere_centres(q)[0].sum().backward()
    torch.testing.assert_close(q.grad, jac.sum(0))


def test_floating_base_is_six_degrees_of_freedom(tmp_path):
    path = panda_on("floating", tmp_path)
    desc = {"spheres": [{"link": "panda_link0", "centre": [0.1, 0.2, 0.3], "radius": 0.05}]}
    robot = URDFRobot.from_urdf(path, desc).double()
    assert robot.joint_names[:6] == ["base_x", "base_y", "base_z", "base_yaw", "base_pitch", "base_roll"]
    q = torch.zeros(robot.dof, dtype=torch.float64)
    q[:6] = torch.tensor([0.5, -0.4, 0.3, 0.9, -0.3, 0.2], dtype=torch.float64)
    pose = rpy_matrix([0.5, -0.4, 0.3], [0.2, -0.3, 0.9])  # URDF rpy = (roll, pitch, yaw)
    expected = (pose @ torch.tensor([0.1, 0.2, 0.3, 1.0], dtype=torch.float64))[:3]
    torch.testing.assert_close(robot.sphere_centres(q)[0], expected, atol=1e-12, rtol=0)


def test_package_paths_resolve_through_package_dirs_and_ros_package_path(tmp_path, monkeypatch):
    share = tmp_path / "share"
    mesh = share / "my_robot" / "meshes" / "part.stl"
    mesh.parent.mkdir(parents=True)
    mesh.write_bytes((PYBULLET / "kuka_iiwa" / "meshes" / "link_1.stl").read_bytes())
    urdf = tmp_path / "elsewhere" / "robot.urdf"
    urdf.parent.mkdir()
    urdf.write_text("<robot name='r'><link name='a'/></robot>")
    name = "package://my_robot/meshes/part.stl"
    monkeypatch.delenv("ROS_PACKAGE_PATH", raising=False)
    with pytest.raises(RobotDescriptionError, match="my_robot/meshes/part.stl.*package_dirs"):
        resolve_mesh(name, urdf)
    assert resolve_mesh(name, urdf, [share]) == mesh
    assert resolve_mesh(name, urdf, [share / "my_robot"]) == mesh  # a package folder itself
    monkeypatch.setenv("ROS_PACKAGE_PATH", f"/nonexistent:{share}")
    assert resolve_mesh(name, urdf) == mesh
    assert resolve_mesh("../share/my_robot/meshes/part.stl", urdf) == urdf.parent / "../share/my_robot/meshes/part.stl"


def test_example_robot_data_meshes_resolve_from_the_folders_above():
    path = next(p for p in ERD_URDFS if p.name == "ur5_robot.urdf")
    model = read_urdf(path)  # also: its first line is an XML declaration with an encoding
    meshes = [s for shapes in model.links.values() for s in shapes if s.kind == "mesh"]
    assert len(meshes) >= 6
    for s in meshes:
        assert resolve_mesh(s.filename, path).is_file()


@pytest.mark.parametrize(
    "text, match",
    [
        ("<robot name='x'><link name='a'/>", "not XML"),
        ("<model><link name='a'/></model>", "root element is <model>"),
        ("<robot name='x'><link name='a'/><joint name='j' type='revolute'><parent link='a'/>"
         "<child link='b'/></joint></robot>", "joint 'j': child link 'b' is not defined"),
        ("<robot name='x'><link name='a'/><link name='b'/><joint name='j' type='hinge'><parent link='a'/>"
         "<child link='b'/></joint></robot>", "joint 'j': type 'hinge'"),
        ("<robot name='x'><link name='a'/><link name='b'/><joint name='j' type='fixed'><parent link='a'/>"
         "<child link='b'/><origin xyz='0 zero 0'/></joint></robot>", "joint 'j' origin xyz"),
        ("<robot name='x'><link name='a'/><link name='b'/></robot>", "root links: \\['a', 'b'\\]"),
        ("<robot name='x'><link name='a'><collision><geometry><box size='1 1'/></geometry></collision></link>"
         "</robot>", "link 'a' collision box size"),
    ],
)
def test_malformed_urdf_names_file_and_element(tmp_path, text, match):
    path = tmp_path / "bad.urdf"
    path.write_text(text)
    with pytest.raises(RobotDescriptionError, match=match) as info:
        read_urdf(path)
    assert str(path) in str(info.value)
