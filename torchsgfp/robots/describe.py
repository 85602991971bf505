"""``torchsgfp spheres``: a robot description (YAML) with spheres fitted to a URDF's meshes.

:func:`describe_urdf` fits the spheres (:mod:`torchsgfp.robots.spheres`), computes the default
self-collision ignore list (:func:`torchsgfp.robots.self_collision.default_ignore`), writes a
description the user can edit and load with :func:`torchsgfp.robots.load_robot`, and draws the
spheres over the collision meshes at the home configuration.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from ..errors import InvalidInputError
from .self_collision import default_ignore, home_configuration
from .spheres import DEFAULT_TOLERANCE, shape_mesh
from .urdf import URDFRobot


def describe_urdf(
    urdf: str | Path,
    out: str | Path,
    *,
    tolerance: float = DEFAULT_TOLERANCE,
    package_dirs: Sequence[str | Path] = (),
    fixed_joints: Mapping[str, float] | None = None,
    end_link: str | None = None,
    picture: bool = True,
) -> tuple[URDFRobot, Path, Path | None]:
    """Fit, write ``out`` (YAML) and, with ``picture``, ``out`` with suffix ``.png``.

    Returns the robot, the YAML path and the picture path (None without a picture).
    """
    urdf, out = Path(urdf), Path(out)
    desc = {"sphere_tolerance": tolerance, "fixed_joints": dict(fixed_joints or {})}
    if end_link is not None:
        desc["end_link"] = end_link
    robot = URDFRobot.from_urdf(urdf, desc, package_dirs=package_dirs)
    ignore = default_ignore(robot.double())
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(_yaml(robot, urdf, out, desc, ignore))
    png = out.with_suffix(".png") if picture else None
    if png is not None:
        draw_fit(robot, package_dirs).savefig(png, dpi=120)
    return robot, out, png


def spheres_command(args) -> int:
    """``torchsgfp spheres URDF --out YAML``: the CLI's part (``args`` from its parser); exit code 0."""
    out = Path(args.out)
    if out.is_dir():
        raise InvalidInputError(f"--out {out} is a folder; give the robot description file to write (.yaml)")
    if not (args.tolerance > 0 and math.isfinite(args.tolerance)):
        raise InvalidInputError(f"--tolerance must be a positive number of metres, got {args.tolerance}")
    fixed = {}
    for item in args.fixed_joint:
        name, sep, value = item.partition("=")
        try:
            fixed[name] = float(value)
        except ValueError:
            sep = ""
        if not sep or not name:
            raise InvalidInputError(f"--fixed-joint {item!r}: expected NAME=VALUE, e.g. panda_finger_joint1=0.04")
    robot, yaml_path, png = describe_urdf(args.urdf, out, tolerance=args.tolerance, package_dirs=args.package_dir,
                                          fixed_joints=fixed, end_link=args.end_link)
    if not args.quiet:
        print(f"{len(robot.spheres)} spheres on {len({s.link for s in robot.spheres})} links; wrote {yaml_path} and {png}")
    return 0


def _yaml(robot: URDFRobot, urdf: Path, out: Path, desc: dict, ignore) -> str:
    lines = [
        f"# {robot.model.name}: {len(robot.spheres)} body spheres fitted to the collision geometry of",
        f"# {urdf.name} by `torchsgfp spheres` (sphere_tolerance {desc['sphere_tolerance']} m: no sphere sticks out",
        "# of its link by more than that). Edit freely: centres are in each link's frame, metres.",
        "# self_collision_ignore: link pairs never overlapping in random configurations (recompute after",
        "# editing spheres); a sphere pair overlapping at the middle of the joint limits may overlap that much.",
        "type: urdf",
        f"urdf: {os.path.relpath(urdf.resolve(), out.resolve().parent)}",
    ]
    if desc["fixed_joints"]:
        lines.append("fixed_joints: {" + ", ".join(f"{k}: {v}" for k, v in desc["fixed_joints"].items()) + "}")
    if "end_link" in desc:
        lines.append(f"end_link: {desc['end_link']}")
    lines += ["workspace_dim: 3", "surface_points: 6", f"sphere_tolerance: {desc['sphere_tolerance']}"]
    lines.append("self_collision_ignore:" + ("" if ignore else " []"))
    lines += [f"  - [{a}, {b}]" for a, b in ignore]
    lines.append("spheres:")
    previous = None
    for s in robot.spheres:
        if s.link != previous:
            lines.append(f"  # {s.link}")
            previous = s.link
        centre = ", ".join(f"{v:.5g}" for v in s.centre)
        lines.append(f"  - {{link: {s.link}, centre: [{centre}], radius: {s.radius:.5g}}}")
    return "\n".join(lines) + "\n"


def draw_fit(robot: URDFRobot, package_dirs: Sequence[str | Path] = ()):
    """A matplotlib figure: the collision meshes (grey) and the body spheres (blue) at home."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    from ..viz3d import draw_arm, equal_aspect

    home = home_configuration(robot).to(robot.radii)
    poses = robot.link_poses(home)
    fig = plt.figure(figsize=(6, 7))
    ax = fig.add_subplot(projection="3d")
    corners = []
    for link, shapes in robot.model.links.items():
        if link not in poses:
            continue
        pose = poses[link].detach().cpu().double().numpy()
        for shape in shapes:
            mesh = shape_mesh(shape, robot.model.path, package_dirs)
            mesh.apply_transform(pose)
            ax.add_collection3d(Poly3DCollection(mesh.triangles, facecolor="0.6", edgecolor="none", alpha=0.35))
            corners.append(mesh.bounds)
    draw_arm(ax, robot, home, alpha=0.3)
    centres = robot.sphere_centres(home).detach().cpu().numpy()
    radii = robot.radii.detach().cpu().numpy()[:, None]
    corners.append(np.stack([(centres - radii).min(0), (centres + radii).max(0)]))
    lo, hi = np.min([c[0] for c in corners], 0), np.max([c[1] for c in corners], 0)
    equal_aspect(ax, lo, hi)
    ax.set_title(f"{robot.model.name}: {len(robot.spheres)} spheres over the collision meshes")
    return fig


__all__ = ["describe_urdf", "draw_fit", "spheres_command"]
