"""The robot interface: configurations ``(..., D)`` to workspace body points ``(..., U, d)``."""
from __future__ import annotations

import math

import torch
from torch import nn

from ..errors import InvalidInputError, InvalidQueryError
from ..validate import check_points


class Robot(nn.Module):
    """Maps configurations to the workspace points at which occupancy is checked.

    ``forward(q)`` takes ``q (..., D)`` (metres / radians) and returns body points ``(..., U, d)``
    in metres, differentiably, so autograd gives ``J^T grad_x c`` for any cost ``c`` of the points.
    Subclasses set ``dof`` (``D``), ``workspace_dim`` (``d``) and may set ``joint_limits``
    (``(2, D)``: lower row, upper row; ``None`` when unbounded). ``mobile_base`` is true when the
    first ``d`` coordinates of ``q`` are the robot's position in the map (points, discs, SE(2)
    bases): the planner can then start from a route searched on a grid of the map.
    """

    dof: int
    workspace_dim: int
    joint_limits: torch.Tensor | None = None
    mobile_base: bool = False

    def forward(self, q: torch.Tensor) -> torch.Tensor:  # pragma: no cover - abstract
        raise NotImplementedError

    @property
    def has_footprint(self) -> bool:
        """Whether :meth:`footprint_balls` is implemented, so that this robot's paths can be certified
        (:mod:`torchsgfp.safety.certificate`). True where a subclass overrides it."""
        return type(self).footprint_balls is not Robot.footprint_balls

    def footprint_balls(self, q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The robot's whole body at ``q (..., D)`` as a union of balls: centres ``(..., S, d)`` and
        radii ``(S,)``, metres. Footprint certification (:mod:`torchsgfp.safety.certificate`) checks
        these; a robot without them (:attr:`has_footprint` false) cannot be certified."""
        raise NotImplementedError(f"{type(self).__name__} has no footprint_balls(q): its plans cannot be certified")

    def self_collision(self, q: torch.Tensor) -> torch.Tensor | None:
        """Largest self-penetration ``(...,)`` metres at ``q (..., D)`` (0 when free), or None for a
        robot that cannot collide with itself (the default: points, discs, rigid bases)."""
        return None

    def self_collision_sweep(self, waypoints: torch.Tensor) -> torch.Tensor | None:
        """Self-penetration ``(B,)`` metres over the whole linear sweep of polylines ``waypoints
        (B, K, D)``, 0 only where certified free, or None for a robot that cannot collide with itself."""
        return None

    # Body points are an affine function of the configuration (a translating body): a linear
    # interpolation in q moves every body point linearly, so the moves between the ends bound
    # the moves along it, and one subdivision (torchsgfp.safety.densify) suffices.
    sweeps_linearly: bool = False

    def body_moves(self, q: torch.Tensor) -> torch.Tensor:
        """Largest body-point move between consecutive configurations of ``q (B, K, D)``: ``(B, K - 1)``
        metres, measured at the configurations themselves (what happens between them is the
        caller's concern: see :attr:`sweeps_linearly`)."""
        body = self(q)  # (B, K, U, d)
        return (body[:, 1:] - body[:, :-1]).norm(dim=-1).amax(dim=-1)

    @property
    def num_body_points(self) -> int:
        """``U``, the number of body points per configuration."""
        return self(torch.zeros(1, self.dof, dtype=self.dtype)).shape[-2]

    @property
    def dtype(self) -> torch.dtype:
        """Floating dtype of the robot's tensors (the default dtype if it has none)."""
        for t in list(self.parameters()) + list(self.buffers()):
            if t.is_floating_point():
                return t.dtype
        return torch.get_default_dtype()

    def inflated(self, clearance: float) -> "Robot":
        """This robot grown by ``clearance`` metres all round (itself for 0): footprint balls ``clearance``
        larger, body points pushed out (:class:`InflatedRobot`); what reads it as safe keeps the real
        body at least ``clearance`` clear. The configurations, limits and self-collision are this robot's."""
        return self if clearance == 0 else InflatedRobot(self, clearance)

    def check_configuration(self, q: torch.Tensor, name: str) -> None:
        """Raise a specific error unless ``q (..., D)`` is finite and inside the joint limits."""
        check_points(q, self.dof, name)
        if self.joint_limits is not None:
            lo, hi = self.joint_limits.to(q)
            bad = (q < lo - 1e-9) | (q > hi + 1e-9)
            if bad.any():
                j = int(bad.reshape(-1, self.dof).any(0).nonzero()[0])
                raise InvalidQueryError(
                    f"{name} violates the joint limits of joint {j}: "
                    f"{q.reshape(-1, self.dof)[:, j].tolist()} not in [{lo[j].item():.4g}, {hi[j].item():.4g}]"
                )


def probe_directions(dim: int, like: torch.Tensor) -> torch.Tensor:
    """Unit vectors ``(K, dim)`` around a body point: 16 in a circle (2D), the 26 grid neighbours (3D)."""
    if dim == 2:
        a = torch.arange(16, dtype=like.dtype, device=like.device) * (2 * math.pi / 16)
        return torch.stack([a.cos(), a.sin()], -1)
    cube = torch.cartesian_prod(*[torch.tensor([-1.0, 0.0, 1.0], dtype=like.dtype, device=like.device)] * dim)
    cube = cube[cube.abs().sum(-1) > 0]
    return cube / cube.norm(dim=-1, keepdim=True)


class InflatedRobot(Robot):
    """``robot`` grown by ``clearance`` metres (:meth:`Robot.inflated`): its footprint balls are
    ``clearance`` larger and its body points are its own and, around each, ``clearance`` away in
    each :func:`probe_directions` (``U (K + 1)`` points). Configurations, joint limits and
    self-collision are ``robot``'s (the margin is to the map, not to itself)."""

    def __init__(self, robot: Robot, clearance: float):
        super().__init__()
        if not (isinstance(clearance, (int, float)) and 0 <= clearance < math.inf):
            raise InvalidInputError(f"clearance must be a finite number of metres >= 0, got {clearance!r}")
        self.robot, self.clearance = robot, float(clearance)
        self.dof, self.workspace_dim = robot.dof, robot.workspace_dim
        self.mobile_base, self.sweeps_linearly = robot.mobile_base, robot.sweeps_linearly

    @property
    def joint_limits(self) -> torch.Tensor | None:
        return self.robot.joint_limits

    def forward(self, q: torch.Tensor) -> torch.Tensor:
        body = self.robot(q)  # (..., U, d)
        rim = body.unsqueeze(-2) + self.clearance * probe_directions(body.shape[-1], body)  # (..., U, K, d)
        return torch.cat([body, rim.flatten(-3, -2)], -2)

    @property
    def has_footprint(self) -> bool:
        return self.robot.has_footprint

    def footprint_balls(self, q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        centres, radii = self.robot.footprint_balls(q)
        return centres, radii + self.clearance

    def self_collision(self, q: torch.Tensor) -> torch.Tensor | None:
        return self.robot.self_collision(q)

    def self_collision_sweep(self, waypoints: torch.Tensor) -> torch.Tensor | None:
        return self.robot.self_collision_sweep(waypoints)


class _TranslatingBody(Robot):
    """A rigid body that only translates: body points are ``q`` plus fixed ``offsets (U, d)``."""

    mobile_base = True
    sweeps_linearly = True

    def __init__(self, offsets: torch.Tensor, radius: float):
        super().__init__()
        self.dof = self.workspace_dim = offsets.shape[-1]
        self.radius = float(radius)
        self.register_buffer("offsets", offsets)

    def forward(self, q: torch.Tensor) -> torch.Tensor:
        return q.unsqueeze(-2) + self.offsets.to(q)

    def footprint_balls(self, q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """One ball of the body's radius at ``q``."""
        return q.unsqueeze(-2), q.new_full((1,), self.radius)

    def body_moves(self, q: torch.Tensor) -> torch.Tensor:
        """Every body point moves as the configuration does: ``|q_{k+1} - q_k|``, ``(B, K - 1)``."""
        return (q[:, 1:] - q[:, :-1]).norm(dim=-1)


class PointRobot(_TranslatingBody):
    """A point in ``R^d``: the body point is the configuration itself (``U = 1``)."""

    def __init__(self, dim: int = 2):
        Robot.__init__(self)  # no offsets: the body point is q itself
        if dim not in (2, 3):
            raise InvalidInputError(f"dim must be 2 or 3, got {dim}")
        self.dof = self.workspace_dim = dim

    def forward(self, q: torch.Tensor) -> torch.Tensor:
        return q.unsqueeze(-2)

    def footprint_balls(self, q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The point itself: one ball of radius 0."""
        return q.unsqueeze(-2), q.new_zeros(1)

    def inflated(self, clearance: float) -> Robot:
        """A disc (2D) or ball (3D) of radius ``clearance``."""
        _check_radius(clearance)
        if not clearance:
            return self
        return DiscRobot(clearance) if self.dof == 2 else SphereRobot(clearance)


def _check_radius(radius: float) -> None:
    if not (isinstance(radius, (int, float)) and 0 <= radius < float("inf")):
        raise InvalidInputError(f"radius must be a finite number >= 0, got {radius}")


class DiscRobot(_TranslatingBody):
    """A holonomic disc base in the plane: configuration ``(x, y)``, radius ``r`` metres.

    Body points: the centre and ``num_rim`` points evenly spaced on the rim (``U = num_rim + 1``).
    """

    def __init__(self, radius: float = 0.2, num_rim: int = 8):
        _check_radius(radius)
        if num_rim < 1 and radius > 0:
            raise InvalidInputError(f"num_rim must be >= 1, got {num_rim}")
        angle = torch.arange(num_rim, dtype=torch.float64) * (2 * torch.pi / max(num_rim, 1))
        rim = radius * torch.stack([angle.cos(), angle.sin()], -1) if radius > 0 else torch.zeros(0, 2)
        super().__init__(torch.cat([torch.zeros(1, 2, dtype=torch.float64), rim.double()]), radius)
        self.num_rim = num_rim

    def inflated(self, clearance: float) -> Robot:
        """A disc ``clearance`` metres larger, with as many rim points (pushed out to its rim)."""
        _check_radius(clearance)
        return DiscRobot(self.radius + clearance, self.num_rim or 8).to(self.offsets) if clearance else self


class SphereRobot(_TranslatingBody):
    """A ball moving freely in 3D: configuration ``(x, y, z)``, radius ``r`` metres.

    Body points: the centre and 14 surface points (the 6 axis directions and 8 cube diagonals).
    """

    def __init__(self, radius: float = 0.2):
        _check_radius(radius)
        axes = torch.cat([torch.eye(3), -torch.eye(3)]).double()
        corners = torch.tensor([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=torch.float64)
        directions = torch.cat([axes, corners / 3**0.5])
        super().__init__(torch.cat([torch.zeros(1, 3, dtype=torch.float64), radius * directions]), radius)

    def inflated(self, clearance: float) -> Robot:
        """A ball ``clearance`` metres larger."""
        _check_radius(clearance)
        return SphereRobot(self.radius + clearance).to(self.offsets) if clearance else self
