"""Spheres fitted to collision geometry: coverage and protrusion checked with independent oracles
(analytic boxes, trimesh's own sampling and signed distance), exact sphere shapes, the cache."""

import json
from pathlib import Path

import numpy as np
import pytest
import trimesh

from torchsgfp.cli import main
from torchsgfp.errors import RobotDescriptionError
from torchsgfp.robots import load_robot
from torchsgfp.robots.spheres import fit_link, fit_spheres
from torchsgfp.robots.urdf_model import Origin, Shape, read_urdf

ROBOTS = Path(__file__).resolve().parents[1] / "robots"
PANDA_URDF = ROBOTS / "franka_panda" / "panda.urdf"


@pytest.fixture(autouse=True)
def private_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("TORCHSGFP_CACHE", str(tmp_path / "cache"))
    return tmp_path / "cache"


def union_boundary(spheres, per_m2=3e5, seed=0):
    """Points uniform on the boundary of a union of spheres ``[(centre, radius)]``: ``(N, 3)``."""
    rng = np.random.default_rng(seed)
    centres = np.array([c for c, _ in spheres])
    radii = np.array([r for _, r in spheres])
    out = []
    for c, r in zip(centres, radii):
        d = rng.normal(size=(max(20, int(per_m2 * 4 * np.pi * r * r)), 3))
        p = c + r * d / np.linalg.norm(d, axis=1, keepdims=True)
        inner = (np.linalg.norm(p[:, None] - centres[None], axis=-1) < radii - 1e-9).any(1)
        out.append(p[~inner])
    return np.concatenate(out)


def covered(points, spheres):
    centres = np.array([c for c, _ in spheres])
    radii = np.array([r for _, r in spheres])
    return (np.linalg.norm(points[:, None] - centres[None], axis=-1) <= radii + 1e-12).any(1)


def box_distance(points, size, centre):
    """Signed distance to an axis-aligned box (the textbook formula), metres."""
    q = np.abs(points - centre) - np.asarray(size) / 2
    return np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(1), 0)


def test_box_links_are_covered_within_tolerance():
    model = read_urdf(ROBOTS / "planar_3link.urdf")
    shapes = model.links["link2"]  # a 0.5 x 0.07 x 0.05 box
    assert [s.kind for s in shapes] == ["box"]
    size, centre = np.array(shapes[0].size), np.array(shapes[0].origin.xyz)
    spheres = fit_link(shapes, model.path, tolerance=0.01)
    box = trimesh.creation.box(extents=size)
    box.apply_translation(centre)
    surface, _ = trimesh.sample.sample_surface(box, 20000, seed=1)
    assert covered(surface, spheres).mean() >= 0.99
    protrusion = np.maximum(box_distance(union_boundary(spheres), size, centre), 0)
    assert np.percentile(protrusion, 95) <= 0.01
    assert protrusion.max() <= 0.01 + 1e-6


def test_mesh_link_is_covered_within_tolerance():
    model = read_urdf(PANDA_URDF)
    spheres = fit_link(model.links["panda_hand"], model.path, tolerance=0.01)
    mesh = trimesh.load(ROBOTS / "franka_panda" / "meshes" / "collision" / "hand.obj", force="mesh")
    surface, _ = trimesh.sample.sample_surface(mesh, 20000, seed=2)
    assert covered(surface, spheres).mean() >= 0.99
    outside = -trimesh.proximity.signed_distance(mesh, union_boundary(spheres))  # trimesh: + inside
    assert np.percentile(np.maximum(outside, 0), 95) <= 0.01
    # every sphere centre is inside the hand
    assert (trimesh.proximity.signed_distance(mesh, np.array([c for c, _ in spheres])) > 0).all()


def test_tolerance_trades_spheres_for_protrusion():
    model = read_urdf(PANDA_URDF)
    counts = [len(fit_link(model.links["panda_leftfinger"], model.path, tolerance=t)) for t in (0.002, 0.005, 0.02)]
    assert counts[0] > counts[1] > counts[2] >= 1


def test_sphere_shapes_are_kept_exactly(tmp_path):
    ball = Shape("sphere", Origin((0.1, -0.2, 0.3)), (0.07,))
    assert fit_link([ball], tmp_path / "r.urdf") == [([0.1, -0.2, 0.3], 0.07)]


def test_fits_are_cached_by_content_and_options(private_cache):
    model = read_urdf(ROBOTS / "planar_3link.urdf")
    first = fit_link(model.links["link2"], model.path, tolerance=0.02)
    files = list(private_cache.glob("spheres-*.json"))
    assert len(files) == 1
    marker = [([9.0, 9.0, 9.0], 0.5)]
    files[0].write_text(json.dumps(marker))  # a second fit with the same inputs reads the file
    assert fit_link(model.links["link2"], model.path, tolerance=0.02) == marker
    files[0].unlink()
    assert fit_link(model.links["link2"], model.path, tolerance=0.02) == first  # same seed: same fit
    fit_link(model.links["link2"], model.path, tolerance=0.03)
    assert len(list(private_cache.glob("spheres-*.json"))) == 2


def test_missing_and_unreadable_meshes_are_named(tmp_path):
    urdf = tmp_path / "r.urdf"
    urdf.write_text("<robot name='r'><link name='a'><collision><geometry><mesh filename='part.stl'/>"
                    "</geometry></collision></link></robot>")
    with pytest.raises(RobotDescriptionError, match="mesh 'part.stl' not found"):
        fit_spheres(read_urdf(urdf))
    (tmp_path / "part.stl").write_bytes(b"\x00\x01 not a mesh")
    with pytest.raises(RobotDescriptionError, match="part.stl"):
        fit_spheres(read_urdf(urdf))
    bare = tmp_path / "bare.urdf"
    bare.write_text("<robot name='r'><link name='a'/></robot>")
    with pytest.raises(RobotDescriptionError, match="no link has collision geometry"):
        fit_spheres(read_urdf(bare))


def test_spheres_command_writes_a_loadable_description_and_picture(tmp_path, capsys):
    out = tmp_path / "desc" / "arm.yaml"
    assert main(["spheres", str(ROBOTS / "planar_3link.urdf"), "--out", str(out), "--tolerance", "0.05"]) == 0
    robot = load_robot(out)  # the urdf path is written relative to the description
    model = read_urdf(ROBOTS / "planar_3link.urdf")
    expected = sum(len(fit_link(shapes, model.path, tolerance=0.05)) for shapes in model.links.values() if shapes)
    assert robot.num_spheres == expected
    assert robot.self_collision_ignore is not None
    assert out.with_suffix(".png").stat().st_size > 10_000
    assert "spheres" in capsys.readouterr().out


@pytest.mark.parametrize(
    "extra, match",
    [
        (["--fixed-joint", "joint1"], "NAME=VALUE"),
        (["--tolerance", "0"], "--tolerance"),
        (["--fixed-joint", "nojoint=0.1"], "nojoint"),
    ],
)
def test_spheres_command_refuses_bad_input_in_one_line(tmp_path, capsys, extra, match):
    args = ["spheres", str(ROBOTS / "planar_3link.urdf"), "--out", str(tmp_path / "a.yaml"), *extra]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert match in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert main(["spheres", str(tmp_path / "none.urdf"), "--out", str(tmp_path / "a.yaml")]) == 2
    assert main(["spheres", str(ROBOTS / "planar_3link.urdf"), "--out", str(tmp_path)]) == 2


def test_dae_meshes_are_read_through_package_paths():
    from importlib import metadata

    from torchsgfp.robots.spheres import shape_mesh

    erd = Path(metadata.distribution("example-robot-data").locate_file("cmeel.prefix/share/example-robot-data"))
    urdf = next(erd.rglob("kinova.urdf"))
    shape = read_urdf(urdf).links["j2s6s200_link_base"][0]
    assert shape.filename.endswith(".dae") and shape.filename.startswith("package://")
    mesh = shape_mesh(shape, urdf)
    direct = trimesh.load(erd / "robots" / "kinova_description" / "meshes" / "base.dae", force="mesh")
    assert mesh.is_watertight  # not watertight as shipped: fitted as its convex hull
    np.testing.assert_allclose(mesh.bounds, direct.bounds, atol=1e-9)
