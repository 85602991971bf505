"""A :class:`Scene`: a union of primitives inside axis-aligned bounds, with exact signed distance,
ray casting, simulated scans, cost map, path clearance and outlines."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Sequence

import torch

from ..errors import InvalidInputError
from ..validate import check_points
from .primitives import PRIMITIVES, Primitive, _positive, _slab_interval, _vector
from .sensors import Scans, _beam_pattern, _frames


@dataclass
class PathClearance:
    """Result of :meth:`Scene.path_clearance` for ``B`` paths.

    Attributes:
        distance: ``(B,)`` m, least signed distance of any body point along each path (negative:
            that deep inside an obstacle).
        worst_point: ``(B, d)`` m, the body point where it occurs.
        collides: ``(B,)`` bool, ``distance < 0``.
        configurations: configurations checked per path after densification.
    """

    distance: torch.Tensor
    worst_point: torch.Tensor
    collides: torch.Tensor
    configurations: int


class Scene:
    """A union of primitives inside axis-aligned ``bounds``.

    Args:
        primitives: obstacles, all of the scene's dimension.
        bounds: ``[[lower...], [upper...]]``, ``(2, d)`` m: the world the sensors see (beams end
            where they leave it). The bounds are not walls.
    """

    def __init__(self, primitives: Sequence[Primitive], bounds: Sequence[Sequence[float]]):
        try:
            lower, upper = (list(row) for row in bounds)
        except (TypeError, ValueError):
            raise InvalidInputError(f"bounds must be [[lower...], [upper...]], got {bounds!r}") from None
        dim = len(lower)
        if dim not in (2, 3):
            raise InvalidInputError(f"bounds must be 2D or 3D, got {bounds!r}")
        self.lower, self.upper = _vector(lower, dim, "bounds[0]"), _vector(upper, dim, "bounds[1]")
        if not all(lo < hi for lo, hi in zip(self.lower, self.upper)):
            raise InvalidInputError(f"bounds need lower < upper on every axis, got {bounds!r}")
        self.primitives = tuple(primitives)
        self._row_cache: dict[tuple, dict[type, torch.Tensor]] = {}
        for p in self.primitives:
            if not isinstance(p, Primitive) or p.dim != dim:
                raise InvalidInputError(f"a {dim}D scene needs {dim}D primitives, got {p!r}")

    @property
    def dim(self) -> int:
        return len(self.lower)

    def __repr__(self) -> str:
        return f"Scene({list(self.primitives)!r}, bounds={[list(self.lower), list(self.upper)]})"

    def bounds(self, dtype: torch.dtype = torch.float64, device: torch.device | str | None = None) -> torch.Tensor:
        """``(2, d)`` m: row 0 the lower corner, row 1 the upper."""
        return torch.tensor([self.lower, self.upper], dtype=dtype, device=device)

    # ------------------------------------------------------------------------------ geometry
    def signed_distance(self, points: torch.Tensor) -> torch.Tensor:
        """``points (..., d)`` -> ``(...)`` m: distance to the nearest obstacle, negative inside.

        Exact outside obstacles; inside, minus the distance to the surface of the deepest primitive
        (exact unless primitives overlap). ``inf`` in a scene without obstacles.
        """
        check_points(points, self.dim, "points")
        return self.distance(points)

    def distance(self, points: torch.Tensor) -> torch.Tensor:
        """:meth:`signed_distance` without the input check (no host synchronisation): one batched
        evaluation per kind of primitive, differentiable in ``points (..., d)``."""
        sdf = torch.full(points.shape[:-1], math.inf, dtype=points.dtype, device=points.device)
        coords = points.movedim(-1, 0).contiguous()  # (d, ...)
        for kind, rows in self._rows(points).items():
            sdf = torch.minimum(sdf, kind.distances(coords, rows).amin(0))
        return sdf

    def _rows(self, like: torch.Tensor) -> dict[type, torch.Tensor]:
        """The primitives' parameter rows ``(n, k)`` per kind, in ``like``'s dtype and device (cached)."""
        key = (like.dtype, like.device)
        if key not in self._row_cache:
            kinds: dict[type, list[tuple[float, ...]]] = {}
            for p in self.primitives:
                kinds.setdefault(type(p), []).append(p.parameters())
            self._row_cache[key] = {k: torch.tensor(v, dtype=like.dtype, device=like.device) for k, v in kinds.items()}
        return self._row_cache[key]

    def contains(self, points: torch.Tensor) -> torch.Tensor:
        """``points (..., d)`` -> bool ``(...)``: strictly inside an obstacle."""
        return self.signed_distance(points) < 0

    def outlines(self, num: int = 96) -> list[torch.Tensor]:
        """The obstacle borders of a 2D scene: one closed polyline ``(K, 2)`` m per primitive, in order
        (:meth:`Primitive.outline`; ``num`` points on each circle). Raises InvalidInputError in 3D."""
        if self.dim != 2:
            raise InvalidInputError("outlines exist for 2D scenes only")
        return [p.outline(num) for p in self.primitives]

    def cost_map(self, epsilon: float = 0.5, dtype: torch.dtype = torch.float64):
        """The precomputed cost map of the scene: the CHOMP cost of its exact signed distance over its
        bounds, a :class:`~torchsgfp.maps.CostMap` (an occupancy map that is exactly 0.5 on
        obstacle surfaces, so ``p_safe = 0.5`` means "no body point inside an obstacle").

        Args:
            epsilon: the cost's reach outside obstacles (m).
            dtype: of the map's bounds, hence of the plans made on it.
        """
        from ..maps.costmap import CostMap

        return CostMap.from_signed_distance(self.distance, self.bounds(dtype), epsilon)

    def path_clearance(self, robot, waypoints: torch.Tensor, step: float | None = None) -> PathClearance:
        """Ground truth for planned paths: the least signed distance of any body point along them.

        The polylines are densified (:func:`torchsgfp.safety.densify`) so that no body point moves
        more than ``step`` between checked configurations, as the planners' dense check does; a
        path collides when some body point lies strictly inside an obstacle.

        Args:
            robot: a :class:`~torchsgfp.robots.Robot` working in this scene's dimension (its body
                points are what is checked; for a disc, :class:`~torchsgfp.robots.PointRobot`
                clearance minus the radius is the exact footprint's clearance).
            waypoints: ``(B, K, D)`` or ``(K, D)`` configurations.
            step: metres; default :data:`torchsgfp.safety.dense.MAX_STEP_M` (1 cm).

        Returns:
            :class:`PathClearance` with ``(B,)`` fields.
        """
        from ..safety.dense import MAX_STEP_M, densify

        step = MAX_STEP_M if step is None else _positive(step, "step")
        if robot.workspace_dim != self.dim:
            raise InvalidInputError(f"robot works in {robot.workspace_dim}D but the scene is {self.dim}D")
        if not isinstance(waypoints, torch.Tensor) or waypoints.ndim not in (2, 3):
            raise InvalidInputError(f"waypoints must be a (B, K, D) or (K, D) tensor, got "
                                    f"{getattr(waypoints, 'shape', type(waypoints).__name__)}")
        waypoints = waypoints.detach()
        waypoints = waypoints.unsqueeze(0) if waypoints.ndim == 2 else waypoints
        check_points(waypoints, robot.dof, "waypoints")
        with torch.no_grad():
            dense = densify(waypoints, robot, step)
            body = robot(dense)  # (B, K', U, d)
            flat = body.reshape(body.shape[0], -1, self.dim)
            distance, where = self.signed_distance(flat).min(dim=1)
        worst = flat[torch.arange(flat.shape[0]), where]
        return PathClearance(distance, worst, distance < 0, int(dense.shape[1]))

    def ray_cast(self, origins: torch.Tensor, directions: torch.Tensor, max_range: float = math.inf) -> torch.Tensor:
        """Exact distance along each ray to the first obstacle surface.

        Args:
            origins: ``(R, d)`` m. A ray starting inside an obstacle has range 0.
            directions: ``(R, d)``, any non-zero length (normalised here).
            max_range: hits further than this (m) are no-hits.

        Returns:
            ``(R,)`` m; ``inf`` where the ray hits nothing within ``max_range``. The bounds are ignored.
        """
        u = self._check_rays(origins, directions)
        ranges = torch.full(origins.shape[:1], math.inf, dtype=origins.dtype, device=origins.device)
        for p in self.primitives:
            t_in, t_out = p.ray_interval(origins, u)
            hit = (t_in <= t_out) & (t_out >= 0)
            ranges = torch.minimum(ranges, torch.where(hit, t_in.clamp(min=0), math.inf))
        return torch.where(ranges <= max_range, ranges, math.inf)

    def _check_rays(self, origins: torch.Tensor, directions: torch.Tensor) -> torch.Tensor:
        """Validate rays ``(R, d)``; return unit directions."""
        check_points(origins, self.dim, "origins")
        check_points(directions, self.dim, "directions")
        if origins.ndim != 2 or directions.shape != origins.shape:
            raise InvalidInputError(f"origins and directions must both be (R, {self.dim}), got "
                                    f"{tuple(origins.shape)} and {tuple(directions.shape)}")
        length = directions.norm(dim=-1, keepdim=True)
        if (length == 0).any():
            raise InvalidInputError("directions contain a zero vector")
        return directions / length

    # ------------------------------------------------------------------------------- sensing
    def simulate_scans(self, viewpoints: torch.Tensor, num_beams: int, max_range: float,
                       fov: float = 2 * math.pi, look_directions: torch.Tensor | None = None,
                       range_noise: float = 0.0, generator: torch.Generator | None = None) -> Scans:
        """Simulate a 2D laser (``d = 2``) or a 3D lidar / depth sensor (``d = 3``) at each viewpoint.

        2D: ``num_beams`` beams evenly over an arc of ``fov`` radians centred on the look direction
        (the full circle by default, like a 360 degree laser). 3D: ``num_beams`` directions evenly
        (Fibonacci lattice) over the cone of apex angle ``fov`` about the look direction; the
        default ``2 pi`` is the whole sphere, about 1 rad a depth camera.

        Args:
            viewpoints: ``(V, d)`` sensor positions (m), in free space inside the bounds.
            num_beams: beams per viewpoint, ``B``.
            max_range: sensor range (m); further surfaces give no return.
            fov: field of view (rad), in ``(0, 2 pi]``.
            look_directions: ``(V, d)`` centre of each field of view; default ``+x``.
            range_noise: standard deviation (m) of Gaussian noise on the hit ranges.
            generator: source of the range noise.

        Returns:
            :class:`Scans` of ``V * B`` beams, dtype/device of ``viewpoints``.
        """
        check_points(viewpoints, self.dim, "viewpoints")
        if viewpoints.ndim != 2:
            raise InvalidInputError(f"viewpoints must be (V, {self.dim}), got {tuple(viewpoints.shape)}")
        if isinstance(num_beams, bool) or not isinstance(num_beams, int) or num_beams < 1:
            raise InvalidInputError(f"num_beams must be a positive integer, got {num_beams!r}")
        if not max_range > 0:
            raise InvalidInputError(f"max_range must be > 0 (inf allowed), got {max_range!r}")
        if not 0 < fov <= 2 * math.pi:
            raise InvalidInputError(f"fov must lie in (0, 2 pi], got {fov!r}")
        if not (math.isfinite(range_noise) and range_noise >= 0):
            raise InvalidInputError(f"range_noise must be a finite number >= 0, got {range_noise!r}")
        b = self.bounds(viewpoints.dtype, viewpoints.device)
        if not ((viewpoints >= b[0]) & (viewpoints <= b[1])).all():
            raise InvalidInputError("viewpoints must lie inside the scene's bounds")
        if self.contains(viewpoints).any():
            raise InvalidInputError("viewpoints must lie in free space, not inside an obstacle")
        if look_directions is None:
            look_directions = torch.zeros_like(viewpoints)
            look_directions[:, 0] = 1
        frames = _frames(self._check_rays(viewpoints, look_directions))  # (V, d, d)
        local = _beam_pattern(num_beams, fov, self.dim, viewpoints)  # (B, d)
        directions = torch.einsum("bj,vjk->vbk", local, frames).reshape(-1, self.dim)
        origins = viewpoints.repeat_interleave(num_beams, 0)
        ranges = self.ray_cast(origins, directions, max_range)
        _, exit_ = _slab_interval(origins, directions, b[0], b[1])
        hits = ranges <= exit_
        if range_noise > 0:
            noise = torch.randn(ranges.shape, generator=generator, dtype=ranges.dtype, device=ranges.device)
            ranges = torch.where(hits, (ranges + range_noise * noise).clamp(min=0), ranges)
        free_length = exit_.clamp(max=max_range)
        return Scans(origins, directions, torch.where(hits, ranges, free_length), hits)

    # ------------------------------------------------------------------------------- saving
    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description: ``{"bounds": [[...], [...]], "primitives": [{"type": ...}, ...]}``."""
        return {"bounds": [list(self.lower), list(self.upper)], "primitives": [p.to_dict() for p in self.primitives]}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "Scene":
        """Inverse of :meth:`to_dict`. Raises :class:`InvalidInputError` on a malformed description."""
        if not isinstance(data, dict) or not {"bounds", "primitives"} <= data.keys():
            raise InvalidInputError("a scene description needs 'bounds' and 'primitives'")
        if not isinstance(data["primitives"], (list, tuple)):
            raise InvalidInputError(f"'primitives' must be a list, got {data['primitives']!r}")
        primitives = []
        for spec in data["primitives"]:
            kind = spec.get("type") if isinstance(spec, dict) else None
            if kind not in PRIMITIVES:
                raise InvalidInputError(f"primitive {spec!r}: 'type' must be one of {sorted(PRIMITIVES)}")
            try:
                primitives.append(PRIMITIVES[kind](**{k: v for k, v in spec.items() if k != "type"}))
            except TypeError as exc:
                raise InvalidInputError(f"primitive {spec!r}: {exc}") from None
        return cls(primitives, data["bounds"])
