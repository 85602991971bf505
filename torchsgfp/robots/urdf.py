"""URDF robots: a batched FK moves body spheres fixed in the link frames.

The URDF is read by :func:`torchsgfp.robots.urdf_model.read_urdf`. At construction its tree is
reduced to one rigid *body* per moving elementary joint (links joined by fixed joints, or by
joints held at a fixed value, are merged into the body of the nearest moving ancestor) plus the
fixed base. A ``planar`` joint becomes three elementary joints (x, y along the plane, yaw about
its axis) and a ``floating`` joint six (x, y, z, then yaw, pitch, roll: the URDF's fixed-axis
roll-pitch-yaw), so a mobile base is part of the configuration. A mimic joint is a body whose
value follows its master (``multiplier * master + offset``), not a degree of freedom. Forward
kinematics is one small product per body over the whole batch and one matrix product that places
every sphere centre at once.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import torch

from ..errors import InvalidInputError, RobotDescriptionError
from .base import Robot
from .description import read_yaml
from .self_collision import colliding_links, penetration, sweep_penetration
from .spheres import DEFAULT_TOLERANCE, BodySphere, fit_spheres
from .urdf_model import Joint, URDFModel, read_urdf, rpy_matrix

DESCRIPTION_KEYS = {
    "spheres",
    "end_link",
    "fixed_joints",
    "base_xyz",
    "base_rpy",
    "workspace_dim",
    "surface_points",
    "sphere_tolerance",
    "self_collision_ignore",
    "type",
    "urdf",  # present in a robot YAML for load_robot; ignored here
}


def surface_directions(dim: int, count: int) -> torch.Tensor:
    """Unit directions ``(count, dim)`` (float64) at which a sphere's surface is sampled.

    ``dim == 3``: ``count`` in {0, 6, 14, 26}: the 6 axis directions, then the 8 cube diagonals,
    then the 12 edge midpoints. ``dim == 2``: ``count >= 0`` directions evenly spaced from +x.
    Directions are in the world frame: the samples translate with their sphere but do not rotate.
    """
    if dim == 2:
        if count < 0:
            raise InvalidInputError(f"surface_points must be >= 0 in 2D, got {count}")
        angle = torch.arange(count, dtype=torch.float64) * (2 * math.pi / max(count, 1))
        return torch.stack([angle.cos(), angle.sin()], -1)
    if count not in (0, 6, 14, 26):
        raise InvalidInputError(f"surface_points must be 0, 6, 14 or 26 in 3D, got {count}")
    grid = torch.cartesian_prod(*[torch.tensor([-1.0, 0.0, 1.0], dtype=torch.float64)] * 3)
    nonzero = (grid != 0).sum(-1)
    order = {0: [], 6: [1], 14: [1, 3], 26: [1, 3, 2]}[count]
    dirs = torch.cat([grid[nonzero == k] for k in order]) if order else torch.zeros(0, 3, dtype=torch.float64)
    return dirs / dirs.norm(dim=-1, keepdim=True)


class URDFRobot(Robot):
    """An articulated robot whose body is a set of spheres fixed in its link frames.

    ``forward(q (..., D))`` returns, for each of the ``S`` spheres, its centre followed by
    ``K = surface_points`` points on its surface: ``(..., S * (1 + K), d)`` metres, ordered sphere by
    sphere. ``d = workspace_dim``: 3, or 2 for a planar robot whose points are projected on the
    world x-y plane. ``D`` is the number of degrees of freedom (``joint_names``): every revolute,
    continuous or prismatic joint of the model, and the 3 / 6 elementary joints of each planar /
    floating joint (``NAME_x``, ``NAME_y``, ``NAME_yaw`` / ``NAME_x`` ... ``NAME_z``, ``NAME_yaw``,
    ``NAME_pitch``, ``NAME_roll``), in depth-first order over the tree (children in file order),
    less the ``fixed_joints`` and the mimic joints.

    Args:
        model: the URDF, from :func:`~torchsgfp.robots.urdf_model.read_urdf`.
        spheres: the body spheres; each link must be a link of the (possibly cut) tree.
        fixed_joints: degree-of-freedom name -> value (radians or metres) for joints held still
            (e.g. gripper fingers).
        end_link: keep only the links from the root to this one (a serial chain).
        base_xyz, base_rpy: pose of the root link in the world (map) frame, URDF convention.
        workspace_dim: 3, or 2 to project on the x-y plane.
        surface_points: ``K``; default 6 in 3D, 8 in 2D (see :func:`surface_directions`).
        self_collision_ignore: link pairs never checked against each other, besides adjacent
            ones (:mod:`torchsgfp.robots.self_collision`); ``None``: computed on first use.

    ``base_pose`` (buffer, ``(4, 4)``) is the root's pose in the world built from ``base_xyz`` and
    ``base_rpy``. All constants are float64 buffers cast to ``q``'s dtype and device at each call;
    ``.to(dtype, device)`` moves them once.
    """

    def __init__(
        self,
        model: URDFModel,
        spheres: Sequence[BodySphere],
        *,
        fixed_joints: Mapping[str, float] | None = None,
        end_link: str | None = None,
        base_xyz: Sequence[float] = (0.0, 0.0, 0.0),
        base_rpy: Sequence[float] = (0.0, 0.0, 0.0),
        workspace_dim: int = 3,
        surface_points: int | None = None,
        self_collision_ignore: Sequence[Sequence[str]] | None = None,
    ):
        super().__init__()
        if workspace_dim not in (2, 3):
            raise RobotDescriptionError(f"workspace_dim must be 2 or 3, got {workspace_dim}")
        if not spheres:
            raise RobotDescriptionError("a URDFRobot needs at least one body sphere")
        self.model = model
        self.workspace_dim = workspace_dim
        tree = _Tree(model, dict(fixed_joints or {}), end_link)
        self.joint_names = tree.dofs
        self.dof = len(tree.dofs)
        self.link_bodies = {link: body for link, (body, _) in tree.bodies.items()}  # link -> body, -1: base
        self._link_frames = {link: pose for link, (_, pose) in tree.bodies.items()}  # (4, 4) in its body
        self.body_parents = [m.parent for m in tree.motions]  # parent body of each body; -1: the base
        motions = tree.motions

        base = rpy_matrix(base_xyz, base_rpy)
        self.register_buffer("base_pose", base)  # (4, 4) the root link in the world frame
        coeffs = torch.zeros(len(motions), 4, 4, 4, dtype=torch.float64)  # local pose = sum_k coef_k * C_k
        for i, m in enumerate(motions):
            coeffs[i] = _motion_coefficients(m.offset, m.axis, m.revolute)
            if m.parent < 0:
                coeffs[i] = base @ coeffs[i]
        self.register_buffer("_coeffs", coeffs)
        self.register_buffer("_axes", torch.stack([m.axis for m in motions]) if motions else torch.zeros(0, 3))
        self.register_buffer("_revolute", torch.tensor([m.revolute for m in motions], dtype=torch.bool))
        self.register_buffer("_gain", tree.gain)  # (M, D): body values = q @ gain.T + bias
        self.register_buffer("_bias", tree.bias)  # (M,)
        self.register_buffer("_dof_body", torch.tensor(tree.dof_bodies, dtype=torch.long))  # (D,)
        self.register_buffer("_limits", torch.tensor(tree.limits, dtype=torch.float64).reshape(self.dof, 2).T.contiguous())

        # sphere centres = [pose_1 | ... | pose_M] (3, 4M) @ select (4M, S) + on_base (3, S)
        select = torch.zeros(4 * len(motions), len(spheres), dtype=torch.float64)
        on_base = torch.zeros(3, len(spheres), dtype=torch.float64)
        moves = torch.zeros(len(motions), len(spheres), dtype=torch.bool)  # body m moves sphere s
        for s, sphere in enumerate(spheres):
            if sphere.link not in tree.bodies:
                raise RobotDescriptionError(
                    f"body sphere {s} names link {sphere.link!r}, which is not in the chain; "
                    f"links: {sorted(tree.bodies)}"
                )
            body, pose = tree.bodies[sphere.link]
            local = pose @ torch.tensor([*sphere.centre, 1.0], dtype=torch.float64)
            if body < 0:
                on_base[:, s] = (base @ local)[:3]
                continue
            select[4 * body : 4 * body + 4, s] = local
            while body >= 0:
                moves[body, s] = True
                body = motions[body].parent
        self.register_buffer("_select", select)
        self.register_buffer("_on_base", on_base)
        self.register_buffer("_moves", moves)
        self.register_buffer("_levers", _lever_bounds(motions, coeffs, tree, select, moves))
        self.register_buffer("radii", torch.tensor([s.radius for s in spheres], dtype=torch.float64))
        self.spheres = list(spheres)
        self.self_collision_ignore = (
            None if self_collision_ignore is None else [tuple(p) for p in self_collision_ignore]
        )
        unknown = {name for pair in self.self_collision_ignore or [] for name in pair} - set(tree.bodies)
        if unknown:
            raise RobotDescriptionError(f"self_collision_ignore names links {sorted(unknown)}, not in the chain")
        self._self_pairs = None  # built on first use (torchsgfp.robots.self_collision)
        self._pair_cache: dict = {}  # pair_travel's constants for the last pairs (_pair_levers)

        count = surface_points if surface_points is not None else (8 if workspace_dim == 2 else 6)
        dirs = surface_directions(workspace_dim, count)
        offsets = torch.cat([torch.zeros(1, workspace_dim, dtype=torch.float64), dirs])  # (1 + K, d)
        self.register_buffer("_offsets", self.radii[:, None, None] * offsets)  # (S, 1 + K, d)

    @property
    def joint_limits(self) -> torch.Tensor:
        """``(2, D)``: lower row, upper row (radians / metres; +-inf where the URDF sets none)."""
        return self._limits

    @property
    def num_spheres(self) -> int:
        """``S``, the number of body spheres."""
        return self.radii.shape[0]

    # --- kinematics -------------------------------------------------------------------------
    def _check(self, q: torch.Tensor) -> None:
        if not isinstance(q, torch.Tensor) or not q.is_floating_point():
            raise InvalidInputError(f"q must be a floating-point torch.Tensor, got {type(q).__name__}")
        if q.ndim == 0 or q.shape[-1] != self.dof:
            raise InvalidInputError(
                f"q must have shape (..., {self.dof}) for joints {self.joint_names}, got {tuple(q.shape)}"
            )

    def _body_poses(self, q: torch.Tensor) -> list[torch.Tensor]:
        """``q (N, D)`` -> the world pose ``[R | t]`` ``(N, 3, 4)`` of each moving body, in tree order."""
        value = torch.addmm(self._bias.to(q), q, self._gain.to(q).T)  # (N, M) each body's joint value
        coef = torch.stack([torch.ones_like(value), value.sin(), 1 - value.cos(), value], -1)  # (N, M, 4)
        coeffs = self._coeffs.to(q)  # (M, 4, 4, 4)
        # parent -> body, (N, M, 4, 4): a product and a sum (an einsum costs several times as much for small N)
        local = (coef[..., None, None] * coeffs).sum(2)
        poses: list[torch.Tensor] = []
        for parent, pose in zip(self.body_parents, local.unbind(1)):
            poses.append(pose[:, :3] if parent < 0 else poses[parent] @ pose)
        return poses

    def _centres(self, poses: list[torch.Tensor], like: torch.Tensor) -> torch.Tensor:
        """Sphere centres ``(N, S, 3)`` from the body poses: one matrix product for all spheres."""
        base = self._on_base.to(like)  # (3, S)
        if not poses:
            return base.T.expand(like.shape[0], -1, -1)
        centres = torch.cat(poses, -1) @ self._select.to(like) + base  # (N, 3, 4M) @ (4M, S) -> (N, 3, S)
        return centres.transpose(-1, -2).contiguous()  # a strided last dim would make norms very slow

    def joint_poses(self, q: torch.Tensor) -> torch.Tensor:
        """World poses of the bodies the ``D`` degrees of freedom move: ``(..., D, 3, 4)``.

        Block ``[R | t]``: rotation, and position in metres; a point ``p`` of the body is at ``R p + t``.
        """
        self._check(q)
        flat = q.reshape(-1, self.dof)
        poses = self._body_poses(flat)
        out = torch.stack(poses, 1)[:, self._dof_body] if poses else flat.new_zeros(flat.shape[0], 0, 3, 4)
        return out.reshape(*q.shape[:-1], self.dof, 3, 4)

    def sphere_centres(self, q: torch.Tensor) -> torch.Tensor:
        """Sphere centres in the world frame, ``(..., S, 3)`` metres (3D even when ``workspace_dim`` is 2)."""
        self._check(q)
        flat = q.reshape(-1, self.dof)
        return self._centres(self._body_poses(flat), flat).reshape(*q.shape[:-1], self.num_spheres, 3)

    def forward(self, q: torch.Tensor) -> torch.Tensor:
        """Body points ``(..., S * (1 + K), d)`` metres: each sphere's centre, then its surface samples."""
        centres = self.sphere_centres(q)[..., : self.workspace_dim]  # (..., S, d)
        points = centres.unsqueeze(-2) + self._offsets.to(centres)  # (..., S, 1 + K, d)
        return points.reshape(*centres.shape[:-2], -1, self.workspace_dim)

    def sphere_jacobian(self, q: torch.Tensor) -> torch.Tensor:
        """``d centre / d q``, ``(..., S, 3, D)``.

        Body ``m`` contributes ``gain[m, j]`` times ``z_m x (c - o_m)`` (revolute) or ``z_m``
        (prismatic) to column ``j``, where ``z_m`` and ``o_m`` are its joint's world axis and origin
        (a mimic body's gain is its multiplier); zero for bodies that do not carry the sphere.
        """
        self._check(q)
        flat = q.reshape(-1, self.dof)
        poses = self._body_poses(flat)
        centres = self._centres(poses, flat)  # (N, S, 3)
        if not poses:
            return flat.new_zeros(*q.shape[:-1], self.num_spheres, 3, self.dof)
        stacked = torch.stack(poses, 1)  # (N, M, 3, 4)
        axes = (stacked[..., :3] @ self._axes.to(flat).unsqueeze(-1)).squeeze(-1)  # (N, M, 3)
        lever = centres.unsqueeze(1) - stacked[..., 3].unsqueeze(2)  # (N, M, S, 3)
        axes = axes.unsqueeze(2).expand_as(lever)
        rows = torch.where(
            self._revolute.to(flat.device)[:, None, None], torch.linalg.cross(axes, lever), axes
        )
        rows = rows * self._moves.to(rows)[..., None]
        jac = torch.einsum("nmsc,mj->nscj", rows, self._gain.to(rows))
        return jac.reshape(*q.shape[:-1], self.num_spheres, 3, self.dof)

    def jacobian(self, q: torch.Tensor) -> torch.Tensor:
        """``d forward(q) / d q``, ``(..., U, d, D)``: surface samples move with their sphere's centre."""
        jac = self.sphere_jacobian(q)[..., : self.workspace_dim, :]  # (..., S, d, D)
        k = self._offsets.shape[1]
        jac = jac.unsqueeze(-3).expand(*jac.shape[:-2], k, *jac.shape[-2:])
        return jac.reshape(*jac.shape[:-4], -1, self.workspace_dim, self.dof)

    def link_poses(self, q: torch.Tensor) -> dict[str, torch.Tensor]:
        """World pose ``(4, 4)`` (metres) of every link of the chain at one configuration ``q (D,)``."""
        self._check(q)
        flat = q.reshape(1, self.dof)
        poses = self._body_poses(flat)
        last = flat.new_tensor([[0.0, 0.0, 0.0, 1.0]])
        out = {}
        for link, body in self.link_bodies.items():
            world = self.base_pose.to(flat) if body < 0 else torch.cat([poses[body][0], last])
            out[link] = world @ self._link_frames[link].to(flat)
        return out

    # --- self-collision -----------------------------------------------------------------------
    def self_collision(self, q: torch.Tensor) -> torch.Tensor:
        """Largest penetration depth ``(...,)`` metres over the enabled sphere pairs, 0 when free.

        Differentiable in ``q (..., D)``; see :mod:`torchsgfp.robots.self_collision` for the pairs.
        """
        return penetration(self, q)

    def self_collision_pairs(self, q: torch.Tensor) -> list[tuple[str, str, float]]:
        """The link pairs in self-collision at one configuration ``q (D,)``: ``(link_a, link_b,
        depth metres)``, deepest first; ``[]`` when free."""
        return colliding_links(self, q)

    def self_collision_sweep(self, waypoints: torch.Tensor) -> torch.Tensor:
        """Self-penetration over the whole sweep of polylines ``waypoints (B, K, D)``: ``(B,)`` metres,
        0 only where the linear motion between every pair of consecutive waypoints is certified free
        (:func:`~torchsgfp.robots.self_collision.sweep_penetration`)."""
        return sweep_penetration(self, waypoints)

    def sphere_travel(self, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
        """Upper bound on the distance each sphere centre travels as the configuration moves linearly
        from ``a`` to ``b`` (``(..., D)``): ``(..., S)`` metres.

        A body's joint moves a sphere it carries at most ``|dv| * lever`` (revolute: the lever bounds
        the sphere's distance from the joint's origin over every configuration, the sum of the link
        offsets down the chain) or ``|dv|`` (prismatic), where ``dv`` is the body's change of joint
        value; the bound sums over the bodies carrying the sphere. Unbounded levers (a prismatic joint
        without limits below a revolute one) count as 1 km.
        """
        dv = ((b - a) @ self._gain.to(a).T).abs()  # (..., M)
        return dv @ self._levers.to(a)  # (..., S)

    def pair_travel(self, a: torch.Tensor, b: torch.Tensor, pairs: torch.Tensor, apart: torch.Tensor) -> torch.Tensor:
        """Upper bound on how far the vector between the centres of each sphere pair ``pairs (P, 2)``
        moves as the configuration moves linearly from ``a`` to ``b`` (``(n, D)``), given a bound
        ``apart (n, P)`` metres on the pair's distance along the way: ``(n, P)`` metres.

        A body carrying one sphere of the pair moves the vector as it moves that sphere
        (:meth:`sphere_travel`); one carrying both translates them together (no change) or turns
        them together, which moves the vector by at most the angle times the pair's distance.
        """
        dv = ((b - a) @ self._gain.to(a).T).abs()  # (n, M)
        own, turns = self._pair_levers(pairs, a)
        return dv @ own + (dv @ turns) * apart

    def _pair_levers(self, pairs: torch.Tensor, like: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """:meth:`pair_travel`'s constants for ``pairs (P, 2)``, ``(M, P)`` each in ``like``'s dtype: the
        lever of the bodies carrying one sphere of a pair, and 1 where a revolute body carries both.
        Kept for the last ``pairs`` asked for (the enabled pairs, asked for again and again)."""
        key = (id(pairs), pairs._version, like.dtype, like.device)
        if self._pair_cache.get(key, (None,))[0] is not pairs:
            moves, lever = self._moves.to(like.device), self._levers.to(like)
            i, j = pairs[:, 0].to(like.device), pairs[:, 1].to(like.device)
            only_i, only_j = moves[:, i] & ~moves[:, j], moves[:, j] & ~moves[:, i]  # (M, P)
            own = lever[:, i] * only_i + lever[:, j] * only_j
            turns = (moves[:, i] & moves[:, j] & self._revolute.to(like.device)[:, None]).to(like)
            self._pair_cache = {key: (pairs, own, turns)}
        return self._pair_cache[key][1:]

    def footprint_balls(self, q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The whole body as balls: centres ``(..., S, d)`` metres (``d = workspace_dim``) and radii ``(S,)``."""
        return self.sphere_centres(q)[..., : self.workspace_dim], self.radii

    # --- construction from files ------------------------------------------------------------
    @classmethod
    def from_urdf(
        cls,
        path: str | Path,
        body_points: str | Path | Mapping[str, Any] | None = None,
        end_link: str | None = None,
        surface_points: int | None = None,
        package_dirs: Sequence[str | Path] = (),
    ) -> "URDFRobot":
        """Build from a URDF file and a body-point description (YAML path or dict; ``robots/README.md``).

        ``body_points`` keys: ``spheres`` (list of ``{link, centre: [x, y, z], radius}``), and the
        optional ``end_link``, ``fixed_joints``, ``base_xyz``, ``base_rpy``, ``workspace_dim``,
        ``surface_points``, ``sphere_tolerance`` and ``self_collision_ignore``. Arguments given here
        override the description. Without ``spheres``, spheres are fitted to the links' collision
        geometry (:func:`torchsgfp.robots.spheres.fit_spheres`, cached on disk) with
        ``sphere_tolerance`` (default 0.01 m); mesh paths are resolved through ``package_dirs``
        and ``ROS_PACKAGE_PATH`` (:func:`~torchsgfp.robots.urdf_model.resolve_mesh`).
        """
        desc = _read_description(body_points)
        ignore = _link_pairs(desc.get("self_collision_ignore"))
        model = read_urdf(path)
        end_link = end_link if end_link is not None else desc.get("end_link")
        spheres = desc.get("spheres")
        if spheres is None:  # the kinematics are checked first: a fit takes seconds per link
            links = _Tree(model, dict(desc.get("fixed_joints") or {}), end_link).bodies
            tolerance = _vector([desc.get("sphere_tolerance", DEFAULT_TOLERANCE)], 1, "sphere_tolerance")[0]
            spheres = fit_spheres(model, tolerance=tolerance, package_dirs=package_dirs, links=list(links))
        else:
            spheres = _parse_spheres(spheres)
        try:
            return cls(
                model,
                spheres,
                fixed_joints=desc.get("fixed_joints"),
                end_link=end_link,
                base_xyz=_vector(desc.get("base_xyz", (0, 0, 0)), 3, "base_xyz"),
                base_rpy=_vector(desc.get("base_rpy", (0, 0, 0)), 3, "base_rpy"),
                workspace_dim=desc.get("workspace_dim", 3),
                surface_points=surface_points if surface_points is not None else desc.get("surface_points"),
                self_collision_ignore=ignore,
            )
        except InvalidInputError as e:
            raise RobotDescriptionError(f"{model.path.name}: {e}") from e


# --- kinematic reduction -----------------------------------------------------------------------
@dataclass
class _Motion:
    """One moving elementary joint, the body it moves, and where its value comes from."""

    name: str
    parent: int  # body index of the parent, -1 for the base
    offset: torch.Tensor  # (4, 4) parent body frame -> joint frame at value 0
    axis: torch.Tensor  # (3,) unit, in the joint frame
    revolute: bool
    joint: Joint  # the URDF joint it belongs to


def _elements(joint: Joint) -> list[tuple[str, torch.Tensor, bool, tuple[float, float] | None]]:
    """The elementary joints (name, axis, revolute, limits) of a moving URDF joint, base first."""
    axis = torch.tensor(joint.axis, dtype=torch.float64)
    if joint.type == "planar":
        helper = torch.eye(3, dtype=torch.float64)[int(axis.abs().argmin())]
        u = helper - (helper @ axis) * axis
        u = u / u.norm()
        v = torch.linalg.cross(axis, u)
        return [(f"{joint.name}_x", u, False, None), (f"{joint.name}_y", v, False, None),
                (f"{joint.name}_yaw", axis, True, None)]
    if joint.type == "floating":
        ex, ey, ez = torch.eye(3, dtype=torch.float64)
        names = ("x", "y", "z", "yaw", "pitch", "roll")
        axes = (ex, ey, ez, ez, ey, ex)
        return [(f"{joint.name}_{n}", a, k >= 3, None) for k, (n, a) in enumerate(zip(names, axes))]
    return [(joint.name, axis, joint.type != "prismatic", joint.limits)]


class _Tree:
    """The model reduced to moving bodies.

    ``bodies``: link -> (body, pose in the body frame (4, 4)), body -1 the base; ``motions``: the
    bodies, a parent before its children; ``dofs``, ``limits``, ``dof_bodies``: the degrees of
    freedom, their (lower, upper) limits and bodies; ``gain (M, D)``, ``bias (M,)``: each body's
    joint value is ``q @ gain.T + bias``.
    """

    def __init__(self, model: URDFModel, fixed: dict[str, float], end_link: str | None):
        self.model = model
        self.fixed = fixed
        keep = _path_to(model, end_link)
        movable = {
            name: joint for joint in model.joints if joint.type != "fixed" and (keep is None or joint.child in keep)
            for name, *_ in _elements(joint)
        }
        unknown = set(fixed) - set(movable)
        if unknown:
            raise RobotDescriptionError(
                f"fixed_joints names {sorted(unknown)}, not movable joints of {sorted(movable)}"
            )
        followers = sorted(n for n in fixed if movable[n].mimic is not None)
        if followers:
            raise RobotDescriptionError(
                f"fixed_joints names mimic joints {followers}: hold their masters "
                f"{[movable[n].mimic[0] for n in followers]} instead"
            )
        self.bodies: dict[str, tuple[int, torch.Tensor]] = {}
        self.motions: list[_Motion] = []
        self.dofs: list[str] = []
        self.limits: list[tuple[float, float]] = []
        self.dof_bodies: list[int] = []
        self._visit(model.root, -1, torch.eye(4, dtype=torch.float64), keep)
        if not self.dofs:  # a rigid object: an obstacle for a map, not a robot to plan for
            held = f" (fixed_joints holds {sorted(fixed)})" if fixed else ""
            raise RobotDescriptionError(
                f"{model.path}: no movable joint{held}, so there is no configuration to plan; a URDFRobot needs "
                f"at least one revolute, continuous, prismatic, planar or floating joint"
            )
        self.gain = torch.zeros(len(self.motions), len(self.dofs), dtype=torch.float64)
        self.bias = torch.zeros(len(self.motions), dtype=torch.float64)
        for m, motion in enumerate(self.motions):
            self.gain[m], self.bias[m] = self._source(motion.name, motion.joint, set())

    def _visit(self, link: str, body: int, pose: torch.Tensor, keep: set[str] | None) -> None:
        self.bodies[link] = (body, pose)
        for joint in self.model.children.get(link, []):
            if keep is not None and joint.child not in keep:
                continue
            offset = pose @ rpy_matrix(joint.origin.xyz, joint.origin.rpy)
            child = body
            for name, axis, revolute, limits in _elements(joint) if joint.type != "fixed" else []:
                if name in self.fixed:
                    value = float(self.fixed[name])
                    lo, hi = limits if limits is not None else (-math.inf, math.inf)
                    if not lo <= value <= hi:
                        raise RobotDescriptionError(f"fixed_joints: {name} = {value} outside its limits {limits}")
                    offset = offset @ _motion(axis, revolute, value)
                    continue
                self.motions.append(_Motion(name, child, offset, axis, revolute, joint))
                child = len(self.motions) - 1
                offset = torch.eye(4, dtype=torch.float64)
                if joint.mimic is None:
                    self.dofs.append(name)
                    self.limits.append(limits if limits is not None else (-math.inf, math.inf))
                    self.dof_bodies.append(child)
            self._visit(joint.child, child, offset, keep)

    def _source(self, name: str, joint: Joint, seen: set[str]) -> tuple[torch.Tensor, float]:
        """(gain row (D,), bias) giving the value of elementary joint ``name`` from ``q``."""
        row = torch.zeros(len(self.dofs), dtype=torch.float64)
        if joint.mimic is None:
            if name in self.fixed:
                return row, float(self.fixed[name])
            row[self.dofs.index(name)] = 1.0
            return row, 0.0
        master_name, multiplier, offset = joint.mimic
        master = self.model.joint(master_name)
        if master_name in seen or master.type not in ("revolute", "continuous", "prismatic"):
            raise RobotDescriptionError(
                f"{self.model.path.name}: mimic joint {joint.name!r} follows {master_name!r}, "
                f"which is not a revolute, continuous or prismatic joint (or the mimics form a cycle)"
            )
        if master.mimic is None and master_name not in self.fixed and master_name not in self.dofs:
            raise RobotDescriptionError(
                f"{self.model.path.name}: mimic joint {joint.name!r} follows {master_name!r}, "
                f"which end_link cut off"
            )
        master_row, master_bias = self._source(master_name, master, seen | {name})
        return multiplier * master_row, multiplier * master_bias + offset


def _path_to(model: URDFModel, end_link: str | None) -> set[str] | None:
    """The links from the root to ``end_link`` (None: keep every link)."""
    if end_link is None:
        return None
    if end_link not in model.links:
        raise RobotDescriptionError(
            f"end_link {end_link!r} is not a link of {model.path.name}; links: {list(model.links)}"
        )
    parent = {j.child: j.parent for j in model.joints}
    out, link = {end_link}, end_link
    while link in parent:
        link = parent[link]
        out.add(link)
    return out


LEVER_CAP_M = 1000.0  # an unbounded lever (see URDFRobot.sphere_travel) counts as this


def _lever_bounds(motions, coeffs: torch.Tensor, tree: "_Tree", select: torch.Tensor, moves: torch.Tensor
                  ) -> torch.Tensor:
    """``(M, S)`` float64: how far sphere ``s`` travels per unit change of body ``m``'s joint value,
    at most (:meth:`URDFRobot.sphere_travel`): the sphere's largest distance from the joint's origin
    for a revolute body, 1 for a prismatic one, 0 for a body that does not carry it."""
    M, S = moves.shape
    lever = torch.zeros(M, S, dtype=torch.float64)
    if M == 0:
        return lever
    limits = torch.tensor(tree.limits, dtype=torch.float64).reshape(-1, 2)
    largest = limits.abs().amax(-1)  # (D,) largest |q|, inf where unbounded
    terms = torch.where(tree.gain != 0, tree.gain.abs() * largest, torch.zeros_like(tree.gain))  # (M, D)
    value = terms.sum(-1) + tree.bias.abs()  # (M,) largest |v|
    # the translation of each body's frame in its parent's, at most: the offset, plus the slide of a prismatic joint
    slide = coeffs[:, 3, :3, 3].norm(dim=-1)
    shift = coeffs[:, 0, :3, 3].norm(dim=-1) + torch.where(slide > 0, value * slide, torch.zeros_like(slide))
    own = select.view(M, 4, S)[:, :3].norm(dim=1)  # (M, S): a sphere's distance from its own body's origin
    carrier = select.view(M, 4, S)[:, 3]  # (M, S): 1 where body m is sphere s's own body
    for s in range(S):
        body = int(carrier[:, s].argmax()) if bool(carrier[:, s].any()) else -1  # -1: fixed to the base
        reach = float(own[body, s]) if body >= 0 else 0.0
        while body >= 0:
            lever[body, s] = reach
            reach += float(shift[body])
            body = motions[body].parent
    revolute = torch.tensor([m.revolute for m in motions], dtype=torch.bool)
    lever = torch.where(revolute[:, None], lever.clamp(max=LEVER_CAP_M), torch.ones_like(lever))
    return lever * moves


def _motion(axis: torch.Tensor, revolute: bool, value: float) -> torch.Tensor:
    """``(4, 4)`` motion of a joint at ``value``: rotation about / translation along ``axis``."""
    out = _motion_coefficients(torch.eye(4, dtype=torch.float64), axis, revolute)
    coef = torch.tensor([1.0, math.sin(value), 1 - math.cos(value), value], dtype=torch.float64)
    return torch.einsum("k,kab->ab", coef, out)


def _motion_coefficients(offset: torch.Tensor, axis: torch.Tensor, revolute: bool) -> torch.Tensor:
    """``C (4, 4, 4)`` with ``offset @ motion(q) = C0 + sin q C1 + (1 - cos q) C2 + q C3`` (Rodrigues)."""
    skew = torch.zeros(3, 3, dtype=torch.float64)
    skew[0, 1], skew[0, 2], skew[1, 2] = -axis[2], axis[1], -axis[0]
    skew = skew - skew.T
    c = torch.zeros(4, 4, 4, dtype=torch.float64)
    c[0] = offset
    rot = offset[:3, :3]
    if revolute:
        c[1, :3, :3] = rot @ skew
        c[2, :3, :3] = rot @ skew @ skew
    else:
        c[3, :3, 3] = rot @ axis
    return c


# --- descriptions -----------------------------------------------------------------------------
def _read_description(body_points) -> dict:
    if body_points is None:
        return {}
    desc = dict(body_points) if isinstance(body_points, Mapping) else read_yaml(body_points)
    unknown = set(desc) - DESCRIPTION_KEYS
    if unknown:
        raise RobotDescriptionError(
            f"unknown body-point keys {sorted(unknown)}; allowed: {sorted(DESCRIPTION_KEYS)}"
        )
    return desc


def _vector(value, size: int, name: str) -> tuple[float, ...]:
    try:
        out = tuple(float(v) for v in value)
    except (TypeError, ValueError):
        out = ()
    if len(out) != size or not all(math.isfinite(v) for v in out):
        raise RobotDescriptionError(f"{name} must be {size} finite numbers, got {value!r}")
    return out


def _parse_spheres(entries) -> list[BodySphere]:
    if not isinstance(entries, list) or not entries:
        raise RobotDescriptionError("spheres must be a non-empty list of {link, centre, radius}")
    out = []
    for i, entry in enumerate(entries):
        if not isinstance(entry, Mapping) or set(entry) != {"link", "centre", "radius"}:
            raise RobotDescriptionError(
                f"sphere {i} must have exactly the keys link, centre, radius; got {entry!r}"
            )
        radius = _vector([entry["radius"]], 1, f"sphere {i} radius")[0]
        if radius < 0:
            raise RobotDescriptionError(f"sphere {i} radius must be >= 0, got {radius}")
        out.append(BodySphere(str(entry["link"]), _vector(entry["centre"], 3, f"sphere {i} centre"), radius))
    return out


def _link_pairs(entries) -> list[tuple[str, str]] | None:
    if entries is None:
        return None
    if not isinstance(entries, list) or not all(
        isinstance(p, (list, tuple)) and len(p) == 2 and all(isinstance(n, str) for n in p) for p in entries
    ):
        raise RobotDescriptionError(f"self_collision_ignore must be a list of [link_a, link_b] pairs, got {entries!r}")
    return [(a, b) for a, b in entries]


__all__ = ["URDFRobot", "BodySphere", "surface_directions", "rpy_matrix"]
