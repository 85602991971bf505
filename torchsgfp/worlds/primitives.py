"""Obstacle primitives: axis-aligned boxes / rectangles, spheres / circles, z-aligned cylinders.

Each gives its exact signed distance and the interval along which a ray is inside it. Primitives
hold plain floats (JSON-ready); every tensor method works in the dtype and on the device of its
input. Units are metres.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any, ClassVar, Sequence

import torch

from ..errors import InvalidInputError


def _vector(values: Sequence[float], dim: int, name: str) -> tuple[float, ...]:
    try:
        out = tuple(float(v) for v in values)
    except (TypeError, ValueError):
        raise InvalidInputError(f"{name} must be a sequence of {dim} numbers, got {values!r}") from None
    if len(out) != dim or not all(math.isfinite(v) for v in out):
        raise InvalidInputError(f"{name} must be {dim} finite numbers, got {values!r}")
    return out


def _positive(value: float, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (math.isfinite(value) and value > 0):
        raise InvalidInputError(f"{name} must be a finite number > 0, got {value!r}")
    return float(value)


def _slab_interval(o: torch.Tensor, u: torch.Tensor, lo: torch.Tensor, hi: torch.Tensor):
    """Ray ``o + t u`` (``(R, k)`` each) within ``lo <= x <= hi`` (``(k,)``): ``(t_in, t_out)``, ``(R,)``."""
    parallel = u == 0
    inside = (o >= lo) & (o <= hi)
    safe_u = torch.where(parallel, torch.ones_like(u), u)
    t1, t2 = (lo - o) / safe_u, (hi - o) / safe_u
    inf = torch.full_like(o, math.inf)
    t_in = torch.where(parallel, torch.where(inside, -inf, inf), torch.minimum(t1, t2))
    t_out = torch.where(parallel, torch.where(inside, inf, -inf), torch.maximum(t1, t2))
    return t_in.amax(-1), t_out.amin(-1)


def _ball_interval(o: torch.Tensor, u: torch.Tensor, centre: torch.Tensor, radius: float):
    """Ray ``o + t u`` (``(R, k)``, ``u`` not necessarily unit) within ``|x - centre| <= radius``."""
    oc = o - centre
    a, b = (u * u).sum(-1), (oc * u).sum(-1)
    c = (oc * oc).sum(-1) - radius ** 2
    disc = b * b - a * c
    root = disc.clamp(min=0).sqrt()
    safe_a = torch.where(a > 0, a, torch.ones_like(a))
    inf = torch.full_like(a, math.inf)
    # a == 0: the ray runs along the axis of a cylinder; inside for all t or never.
    t_in = torch.where(a > 0, torch.where(disc >= 0, (-b - root) / safe_a, inf), torch.where(c <= 0, -inf, inf))
    t_out = torch.where(a > 0, torch.where(disc >= 0, (-b + root) / safe_a, -inf), torch.where(c <= 0, inf, -inf))
    return t_in, t_out


def _norm(parts: Sequence[torch.Tensor]) -> torch.Tensor:
    """Euclidean norm of the vectors whose components are ``parts`` (tensors of one shape), with a
    zero gradient (not NaN) at the zero vector."""
    total = sum(p.square() for p in parts)
    return total.clamp(min=torch.finfo(total.dtype).tiny).sqrt()


def _box_distance(q: Sequence[torch.Tensor]) -> torch.Tensor:
    """Signed distance of a centred box from ``q[i] = |p_i - centre_i| - half_size_i``, one tensor per axis."""
    inside = q[0]
    for qi in q[1:]:
        inside = torch.maximum(inside, qi)
    return _norm([qi.clamp(min=0) for qi in q]) + inside.clamp(max=0)


def _columns(rows: torch.Tensor, coords: torch.Tensor) -> list[torch.Tensor]:
    """The columns of ``rows (n, k)``, each shaped ``(n, 1, ...)`` to broadcast against one of
    ``coords (d, ...)``'s components."""
    shape = (rows.shape[0],) + (1,) * (coords.ndim - 1)
    return [rows[:, j].reshape(shape) for j in range(rows.shape[1])]


class Primitive:
    """A convex obstacle. Subclasses are frozen dataclasses of floats with a JSON ``kind``.

    Each kind computes its signed distance for many primitives of that kind at once
    (:meth:`distances`, from their :meth:`parameters` stacked into rows), so that a scene costs one
    batched evaluation per kind, not one per primitive.
    """

    kind: ClassVar[str]
    dim: ClassVar[int]

    def parameters(self) -> tuple[float, ...]:  # pragma: no cover - abstract
        """The primitive as one row of numbers for :meth:`distances` (metres)."""
        raise NotImplementedError

    @staticmethod
    def distances(coords: torch.Tensor, rows: torch.Tensor) -> torch.Tensor:  # pragma: no cover - abstract
        """Points given coordinate first, ``coords (d, ...)``, and ``rows (n, k)`` (:meth:`parameters`
        of ``n`` primitives of this kind) -> exact signed distances ``(n, ...)`` (m), negative inside.
        (Coordinate first, every operation runs over long contiguous rows of points.)"""
        raise NotImplementedError

    def signed_distance(self, points: torch.Tensor) -> torch.Tensor:
        """``points (..., d)`` -> exact signed distance ``(...)`` (m), negative inside."""
        rows = torch.tensor([self.parameters()], dtype=points.dtype, device=points.device)
        return self.distances(points.movedim(-1, 0), rows)[0]

    def ray_interval(self, origins: torch.Tensor, directions: torch.Tensor):  # pragma: no cover - abstract
        """Rays ``(R, d)``, unit ``directions`` -> ``(t_in, t_out)`` ``(R,)``: the ray is inside for
        ``t_in <= t <= t_out`` (empty when ``t_in > t_out``; may start at negative ``t``)."""
        raise NotImplementedError

    def outline(self, num: int = 96) -> torch.Tensor:
        """Closed boundary polyline ``(K, 2)`` m (first point repeated last) of a 2D primitive.

        Raises:
            InvalidInputError: for 3D primitives (they have surfaces, not outlines).
        """
        raise InvalidInputError(f"{type(self).__name__} is 3D: outlines exist for 2D primitives only")

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description: ``{"type": kind, <parameter>: value, ...}``."""
        return {"type": self.kind, **{k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}}


@dataclass(frozen=True)
class _AxisAlignedBox(Primitive):
    centre: tuple[float, ...]
    size: tuple[float, ...]

    def __post_init__(self):
        object.__setattr__(self, "centre", _vector(self.centre, self.dim, "centre"))
        size = _vector(self.size, self.dim, "size")
        for s in size:
            _positive(s, "size")
        object.__setattr__(self, "size", size)

    def _corners(self, like: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        c = torch.tensor(self.centre, dtype=like.dtype, device=like.device)
        h = torch.tensor(self.size, dtype=like.dtype, device=like.device) / 2
        return c - h, c + h

    def parameters(self) -> tuple[float, ...]:
        """Centre, then half sizes."""
        return (*self.centre, *(s / 2 for s in self.size))

    @staticmethod
    def distances(coords: torch.Tensor, rows: torch.Tensor) -> torch.Tensor:
        d, col = coords.shape[0], _columns(rows, coords)
        return _box_distance([(coords[i] - col[i]).abs() - col[d + i] for i in range(d)])

    def ray_interval(self, origins: torch.Tensor, directions: torch.Tensor):
        return _slab_interval(origins, directions, *self._corners(origins))


@dataclass(frozen=True)
class Box(_AxisAlignedBox):
    """Axis-aligned 3D box: ``centre (3,)`` and edge lengths ``size (3,)``, metres."""

    kind: ClassVar[str] = "box"
    dim: ClassVar[int] = 3


@dataclass(frozen=True)
class Rectangle(_AxisAlignedBox):
    """Axis-aligned 2D rectangle: ``centre (2,)`` and side lengths ``size (2,)``, metres."""

    kind: ClassVar[str] = "rectangle"
    dim: ClassVar[int] = 2

    def outline(self, num: int = 96) -> torch.Tensor:
        """The four corners, counter-clockwise from the lower left, and the first again: ``(5, 2)``
        m (``num`` is ignored: the edges are straight)."""
        (cx, cy), (hx, hy) = self.centre, (self.size[0] / 2, self.size[1] / 2)
        corners = [(cx - hx, cy - hy), (cx + hx, cy - hy), (cx + hx, cy + hy), (cx - hx, cy + hy)]
        return torch.tensor(corners + corners[:1], dtype=torch.float64)


@dataclass(frozen=True)
class _Ball(Primitive):
    centre: tuple[float, ...]
    radius: float

    def __post_init__(self):
        object.__setattr__(self, "centre", _vector(self.centre, self.dim, "centre"))
        object.__setattr__(self, "radius", _positive(self.radius, "radius"))

    def parameters(self) -> tuple[float, ...]:
        """Centre, then radius."""
        return (*self.centre, self.radius)

    @staticmethod
    def distances(coords: torch.Tensor, rows: torch.Tensor) -> torch.Tensor:
        col = _columns(rows, coords)
        return _norm([coords[i] - col[i] for i in range(coords.shape[0])]) - col[-1]

    def ray_interval(self, origins: torch.Tensor, directions: torch.Tensor):
        c = torch.tensor(self.centre, dtype=origins.dtype, device=origins.device)
        return _ball_interval(origins, directions, c, self.radius)


@dataclass(frozen=True)
class Sphere(_Ball):
    """3D ball: ``centre (3,)``, ``radius``, metres."""

    kind: ClassVar[str] = "sphere"
    dim: ClassVar[int] = 3


@dataclass(frozen=True)
class Circle(_Ball):
    """2D disc: ``centre (2,)``, ``radius``, metres."""

    kind: ClassVar[str] = "circle"
    dim: ClassVar[int] = 2

    def outline(self, num: int = 96) -> torch.Tensor:
        """``num + 1`` points on the circle, counter-clockwise from angle 0, closed: ``(num + 1, 2)`` m."""
        if isinstance(num, bool) or not isinstance(num, int) or num < 3:
            raise InvalidInputError(f"num must be an integer >= 3, got {num!r}")
        angle = torch.arange(num + 1, dtype=torch.float64) * (2 * math.pi / num)
        ring = torch.stack([angle.cos(), angle.sin()], -1) * self.radius + torch.tensor(self.centre, dtype=torch.float64)
        ring[-1] = ring[0]
        return ring


@dataclass(frozen=True)
class Cylinder(Primitive):
    """Solid cylinder with its axis along z: ``centre (3,)`` (mid-height), ``radius``, ``height``, metres."""

    centre: tuple[float, ...]
    radius: float
    height: float
    kind: ClassVar[str] = "cylinder"
    dim: ClassVar[int] = 3

    def __post_init__(self):
        object.__setattr__(self, "centre", _vector(self.centre, 3, "centre"))
        object.__setattr__(self, "radius", _positive(self.radius, "radius"))
        object.__setattr__(self, "height", _positive(self.height, "height"))

    def parameters(self) -> tuple[float, ...]:
        """Centre, radius, half height."""
        return (*self.centre, self.radius, self.height / 2)

    @staticmethod
    def distances(coords: torch.Tensor, rows: torch.Tensor) -> torch.Tensor:
        cx, cy, cz, radius, half = _columns(rows, coords)
        return _box_distance([_norm([coords[0] - cx, coords[1] - cy]) - radius, (coords[2] - cz).abs() - half])

    def ray_interval(self, origins: torch.Tensor, directions: torch.Tensor):
        c = torch.tensor(self.centre, dtype=origins.dtype, device=origins.device)
        r_in, r_out = _ball_interval(origins[:, :2], directions[:, :2], c[:2], self.radius)
        half = origins.new_tensor([self.height / 2])
        z_in, z_out = _slab_interval(origins[:, 2:], directions[:, 2:], c[2:] - half, c[2:] + half)
        return torch.maximum(r_in, z_in), torch.minimum(r_out, z_out)


PRIMITIVES: dict[str, type[Primitive]] = {p.kind: p for p in (Box, Rectangle, Sphere, Circle, Cylinder)}
