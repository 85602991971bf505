"""Matplotlib 3D pictures: scenes of primitives, occupied space of a 3D map, arms along a plan.

Every function takes and returns matplotlib objects; nothing here changes a robot, map or result.
Units are metres.
"""
from __future__ import annotations

import math

import matplotlib

matplotlib.use("Agg", force=False)
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Poly3DCollection  # noqa: E402

from .maps.base import OccupancyMap  # noqa: E402
from .result import PlanResult  # noqa: E402
from .robots.base import Robot  # noqa: E402
from .worlds import Box, Cylinder, Scene, Sphere  # noqa: E402

_CUBE_FACES = ((0, 1, 3, 2), (4, 5, 7, 6), (0, 1, 5, 4), (2, 3, 7, 6), (0, 2, 6, 4), (1, 3, 7, 5))


def _sphere_mesh(centre, radius: float, n: int = 10):
    u, v = np.meshgrid(np.linspace(0, 2 * math.pi, n + 1), np.linspace(0, math.pi, n // 2 + 1))
    return (centre[0] + radius * np.cos(u) * np.sin(v), centre[1] + radius * np.sin(u) * np.sin(v),
            centre[2] + radius * np.cos(v))


def draw_scene(ax, scene: Scene, color: str = "tab:brown", alpha: float = 0.35) -> None:
    """Draw every box, cylinder and sphere of a 3D ``scene`` on a 3D axis."""
    for p in scene.primitives:
        if isinstance(p, Box):
            c, h = np.array(p.centre), np.array(p.size) / 2
            corners = np.array([[c[0] + sx * h[0], c[1] + sy * h[1], c[2] + sz * h[2]]
                                for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
            faces = [[corners[i] for i in face] for face in _CUBE_FACES]
            ax.add_collection3d(Poly3DCollection(faces, facecolor=color, edgecolor="k", linewidths=0.2,
                                                 alpha=alpha))
        elif isinstance(p, Cylinder):
            a, z = np.meshgrid(np.linspace(0, 2 * math.pi, 16), [-p.height / 2, p.height / 2])
            ax.plot_surface(p.centre[0] + p.radius * np.cos(a), p.centre[1] + p.radius * np.sin(a),
                            p.centre[2] + z, color=color, alpha=alpha, linewidth=0)
        elif isinstance(p, Sphere):
            ax.plot_surface(*_sphere_mesh(p.centre, p.radius, 16), color=color, alpha=alpha, linewidth=0)


@torch.no_grad()
def draw_occupied(ax, occupancy_map: OccupancyMap, threshold: float = 0.5, cells: int = 40,
                  region: torch.Tensor | None = None, color: str = "tab:brown", size: float = 4.0) -> None:
    """Scatter the centres of the grid cells (``cells`` per axis over ``region (2, 3)``, default the
    map's bounds) whose occupancy exceeds ``threshold``: a picture of a map without primitives."""
    b = (occupancy_map.bounds() if region is None else region).detach().double().cpu()
    axes = [torch.linspace(float(b[0, i]), float(b[1, i]), cells, dtype=torch.float64) for i in range(3)]
    grid = torch.stack(torch.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    like = occupancy_map.bounds()
    occ = occupancy_map.occupancy(grid.to(device=like.device,
                                          dtype=like.dtype if like.is_floating_point() else torch.float64))
    pts = grid[(occ > threshold).cpu()].numpy()
    if len(pts):
        ax.scatter(pts[:, 0], pts[:, 1], pts[:, 2], s=size, c=color, alpha=0.3, linewidths=0, depthshade=False)


@torch.no_grad()
def draw_arm(ax, robot: Robot, q: torch.Tensor, color="tab:blue", alpha: float = 0.25, spheres: bool = True,
             label: str | None = None) -> None:
    """Draw the arm at configuration ``q (D,)``: a line through its joint origins and its body spheres.

    Robots without ``sphere_centres`` (not URDF robots) are drawn as their body points.
    """
    q = q.reshape(1, -1).to(robot.dtype)
    if hasattr(robot, "joint_poses"):
        origins = robot.joint_poses(q)[0, :, :, 3].cpu().numpy()  # (D, 3)
        base = robot.base_pose[:3, 3].reshape(1, 3).cpu().numpy()
        chain = np.concatenate([base, origins])
        ax.plot(chain[:, 0], chain[:, 1], chain[:, 2], "-o", color=color, lw=2, ms=3, label=label)
    if hasattr(robot, "sphere_centres"):
        centres = robot.sphere_centres(q)[0].cpu().numpy()
        if spheres:
            for c, r in zip(centres, robot.radii.cpu().numpy()):
                ax.plot_surface(*_sphere_mesh(c, float(r), 8), color=color, alpha=alpha, linewidth=0)
    else:
        pts = robot(q)[0].cpu().numpy()
        ax.scatter(pts[:, 0], pts[:, 1], pts[:, 2], s=3, c=[color], label=label)


def equal_aspect(ax, lo: np.ndarray, hi: np.ndarray) -> None:
    """Axes limits ``lo, hi (3,)`` metres, with equal scale on all three, and labelled."""
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_box_aspect(tuple(hi - lo))
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")


def plot_arm_plan_3d(result: PlanResult, robot: Robot, scene: Scene | None = None,
                     occupancy_map: OccupancyMap | None = None, b: int = 0, poses: int = 7, sphere_every: int = 3,
                     views: tuple[tuple[float, float], ...] = ((25.0, -60.0), (8.0, 0.0)),
                     margin: float = 1.0, title: str | None = None):
    """Path ``b`` of an arm in 3D: the scene's primitives (or the map's occupied cells), the arm's
    joints at ``poses`` configurations evenly spaced along the dense path (blue at the start to red
    at the goal; every ``sphere_every``-th with its body spheres) and the trace of its last body
    sphere, seen from each ``(elevation, azimuth)`` of ``views`` (degrees). Without a scene the
    picture covers the robot's reach along the path plus ``margin`` metres, within the map.

    Returns the matplotlib figure.
    """
    wp = result.waypoints[b].detach()
    fig = plt.figure(figsize=(6.5 * len(views), 6.5))
    pick = torch.linspace(0, len(wp) - 1, poses).round().long()
    colours = plt.cm.coolwarm(np.linspace(0, 1, poses))
    with torch.no_grad():
        trace = (robot.sphere_centres(wp.to(robot.dtype))[:, -1] if hasattr(robot, "sphere_centres")
                 else robot(wp.to(robot.dtype)).mean(-2)).cpu().numpy()
    region = None
    if scene is not None:
        lo, hi = np.array(scene.lower), np.array(scene.upper)
    else:  # around everywhere the robot went, within the map
        with torch.no_grad():
            body = robot(wp[pick].to(robot.dtype)).reshape(-1, 3).double().cpu().numpy()
        lo, hi = np.minimum(body.min(0), trace.min(0)) - margin, np.maximum(body.max(0), trace.max(0)) + margin
        if occupancy_map is not None:
            bounds = occupancy_map.bounds().detach().double().cpu().numpy()
            lo, hi = np.maximum(lo, bounds[0]), np.minimum(hi, bounds[1])
            region = torch.tensor(np.stack([lo, hi]))
    for k, (elev, azim) in enumerate(views):
        ax = fig.add_subplot(1, len(views), k + 1, projection="3d")
        if scene is not None:
            draw_scene(ax, scene)
        elif occupancy_map is not None:
            draw_occupied(ax, occupancy_map, region=region)
        for k, (i, colour) in enumerate(zip(pick.tolist(), colours)):
            which = "start" if k == 0 else "goal" if k == poses - 1 else None
            draw_arm(ax, robot, wp[i], color=colour, alpha=0.15, spheres=k % sphere_every == 0 or k == poses - 1,
                     label=which)
        ax.plot(trace[:, 0], trace[:, 1], trace[:, 2], "-", color="k", lw=1.5, label="hand trace")
        equal_aspect(ax, lo, hi)
        ax.view_init(elev=elev, azim=azim)
        if k == 0:
            ax.legend(loc="upper left", fontsize=7)
    state = "safe" if bool(result.success[b]) else "NOT SAFE"
    fig.suptitle(title or f"{state}: max occupancy {float(result.max_occupancy[b]):.3f} (p_safe {result.p_safe}), "
                 f"{int(result.samples[b])} samples, {result.time_s:.2f} s", fontsize=10)
    fig.tight_layout()
    return fig


__all__ = ["draw_scene", "draw_occupied", "draw_arm", "plot_arm_plan_3d"]
