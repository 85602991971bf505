"""An independent safety judge for tests: does a returned path keep the robot clear of what the map blocks?

Written apart from the planner's own checks: nothing here calls ``torchsgfp.check``, ``certify``,
``witness``, ``problem`` or a map's ``occupancy`` / ``occupancy_bound`` to decide, except a trained
Hilbert map's ``occupancy``, which *is* that map's definition of blocked (:class:`LogJudge`). The
robot model (``robot.footprint_balls``, ``robot(q)``) gives the body; file readers
(``read_carmen``, ``read_octomap``) give the data; everything else is numpy, float64.

The rule, per map kind (a ball is one of the robot's footprint discs / spheres):

- a path is the polyline through its waypoints ``(K, D)``, densified (:func:`densify`) so that no
  ball centre moves more than :data:`STEP_M` between consecutive configurations; each checked ball
  is inflated by half its largest move to a neighbour, so the checked balls cover the sweep between
  them (exactly for a translating body; for an arm, whose centres move on curves, up to the arc's
  excess over its chord, second order in a 1 cm move);
- occupancy grid (:class:`GridJudge`): every cell holds its value over its whole closed square
  (cube); a cell is blocked when its value is above ``p_safe``, or is unknown (0.5) unless
  ``unknown_blocked=False``; outside the grid is unknown. A ball violates when it touches a blocked
  cell (distance <= radius);
- OctoMap (:func:`octomap_judge`): each leaf is a cube of its own size; occupied leaves are
  blocked, and so (by default) is space no leaf covers (unobserved);
- scene file (:class:`SceneJudge`): exact signed distance to each primitive; the scene's bounds
  are walls (the floor included) for every ball that moves; for an arm, also no self-contact of
  its real collision meshes deeper than 1 mm (:class:`SelfContact`, pybullet);
- Hilbert map of a CARMEN log (:class:`LogJudge`): occupancy at the robot's body points of the
  densified path at most ``p_safe``, and every ball inside space the log observed (see there).

Depth is ``radius - distance`` (metres, signed distance inside primitives): a violation is depth >= 0.
"""
from __future__ import annotations

import itertools
import json
import math
from dataclasses import dataclass

import numpy as np
import torch

STEP_M = 0.01  # largest ball-centre move between two checked configurations, metres
MAX_REFINEMENTS = 20
SELF_CONTACT_M = 1e-3  # self-penetration of the real meshes allowed before a configuration self-collides, metres


def _numpy(x) -> np.ndarray:
    return x.detach().cpu().double().numpy() if isinstance(x, torch.Tensor) else np.asarray(x, dtype=np.float64)


def robot_balls(robot, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The robot's footprint at configurations ``q (N, D)``: centres ``(N, S, d)``, radii ``(S,)``, metres."""
    with torch.no_grad():
        centres, radii = robot.footprint_balls(torch.as_tensor(q, dtype=robot.dtype))
    return _numpy(centres), _numpy(radii)


def densify(robot, waypoints, step: float = STEP_M) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The polyline ``waypoints (K, D)`` subdivided (linearly in configuration space) until no ball
    centre moves more than ``step`` metres between consecutive configurations.

    Returns ``q (N, D)``, ball centres ``(N, S, d)``, radii ``(S,)`` and ``half (N, S)``: half each
    ball's largest centre move to the previous or next configuration, metres (the inflation that
    makes the checked balls cover the sweep between them).
    """
    q = _numpy(waypoints)
    for _ in range(MAX_REFINEMENTS):
        centres, radii = robot_balls(robot, q)
        move = np.linalg.norm(centres[1:] - centres[:-1], axis=-1)  # (N - 1, S)
        pieces = np.maximum(np.ceil(move.max(-1, initial=0.0) / step), 1).astype(np.int64)  # (N - 1,)
        if (pieces == 1).all():
            break
        seg = np.repeat(np.arange(len(pieces)), pieces)
        first = np.cumsum(pieces) - pieces
        frac = (np.arange(int(pieces.sum())) - first[seg] + 1) / pieces[seg]
        q = np.concatenate([q[:1], q[seg] + frac[:, None] * (q[seg + 1] - q[seg])])
    else:
        raise RuntimeError(f"densify: body moves still above {step} m after {MAX_REFINEMENTS} refinements")
    pad = np.zeros((1, move.shape[1]))
    return q, centres, radii, 0.5 * np.maximum(np.concatenate([pad, move]), np.concatenate([move, pad]))


@dataclass
class Verdict:
    """One path's judgement. ``depth``: worst ball depth at a checked configuration (m; ``-inf`` when
    no ball came near anything blocked); ``where``: that ball's centre ``(d,)``; ``occupancy``: largest
    trained-map occupancy at a body point (:class:`LogJudge` only, else NaN); ``self_contact``: deepest
    self-penetration of the real meshes at a checked configuration (m, :class:`SelfContact`; 0 when
    none or not checked); ``violation``: a checked ball touches something blocked (depth >= 0), a
    sweep between checked configurations may touch it at the finest step, the occupancy is above
    ``p_safe``, or the self-contact is deeper than its tolerance."""

    violation: bool
    depth: float
    where: np.ndarray
    occupancy: float = math.nan
    self_contact: float = 0.0


def judge_path(judge, robot, waypoints, step: float = STEP_M, finest: float = 1e-4) -> Verdict:
    """Judge the polyline ``waypoints (K, D)``: every ball of :func:`densify` at ``step`` metres.

    Where only a ball's inflation (half its move, which covers the sweep) touches something blocked,
    the two segments beside that configuration are densified again at a tenth of the step, down to
    ``finest``: a path a few millimetres clear is not called unsafe for the judge's own step.
    """
    q, centres, radii, half = densify(robot, waypoints, step)
    occupancy = judge.occupancy(robot, q) if hasattr(judge, "occupancy") else math.nan
    contact = getattr(judge, "contact", None)
    self_contact = 0.0 if contact is None else float(contact.depth(q).max())
    worst, where, unsure = -np.inf, centres[0, 0], False
    while True:
        bare = judge.depth(centres, np.broadcast_to(radii, half.shape))  # (N, S)
        n, s = np.unravel_index(int(np.argmax(bare)), bare.shape)
        if bare[n, s] > worst:
            worst, where = float(bare[n, s]), centres[n, s]
        if worst >= 0:
            break
        near = (judge.depth(centres, radii + half) >= 0).any(-1)  # (N,) configurations whose sweep may touch
        if not near.any():
            break
        if step <= finest:
            unsure = True
            break
        step /= 10
        pieces = [densify(robot, q[max(k - 1, 0):k + 2], step) for k in np.flatnonzero(near)]
        q = np.concatenate([p[0] for p in pieces])
        centres, half = np.concatenate([p[1] for p in pieces]), np.concatenate([p[3] for p in pieces])
    bad = (worst >= 0 or unsure or (not math.isnan(occupancy) and occupancy > judge.p_safe)
           or (contact is not None and self_contact > contact.tolerance))
    return Verdict(bool(bad), worst, np.asarray(where), occupancy, self_contact)


def judge_result(judge, robot, result) -> list[Verdict | None]:
    """A :class:`~torchsgfp.PlanResult`'s successful paths judged (``None`` for the failed ones), ``(B,)``."""
    return [judge_path(judge, robot, result.waypoints[b]) if bool(result.success[b]) else None
            for b in range(result.batch_size)]


class GridJudge:
    """A regular grid of cell values, each a closed square (2D) or cube (3D).

    Args:
        values: ``(H, W)`` or ``(Z, H, W)``, row ``i`` at ``y`` from ``origin_y + i * resolution`` to
            ``+ (i + 1) * resolution`` (columns along x, layers along z), occupancy in ``[0, 1]``.
        resolution: cell side, metres.
        origin: the grid's lower corner ``(d,)``, metres.
        yaw: the grid's rotation about its origin (2D), radians.
        p_safe: known cells above it are blocked.
        unknown_blocked: cells of exactly 0.5 (unknown), and everything outside the grid, are blocked
            (``False``: free, whatever ``p_safe``).
    """

    def __init__(self, values, resolution: float, origin, yaw: float = 0.0, p_safe: float = 0.45,
                 unknown_blocked: bool = True):
        values = _numpy(values)
        self.dim = values.ndim
        unknown = values == 0.5
        self.blocked = np.where(unknown, unknown_blocked, values > p_safe)
        self.outside_blocked = bool(unknown_blocked)
        self.resolution = float(resolution)
        self.origin = _numpy(origin).reshape(self.dim)
        self.yaw = float(yaw)
        self.p_safe = p_safe

    @classmethod
    def of(cls, occupancy_grid, **options) -> "GridJudge":
        """The cells of an :class:`~torchsgfp.OccupancyGrid` (its raw ``grid`` values, ``resolution``,
        ``origin`` and ``yaw``)."""
        return cls(occupancy_grid.grid, occupancy_grid.resolution, occupancy_grid.origin, occupancy_grid.yaw,
                   **options)

    def to_cells(self, points: np.ndarray) -> np.ndarray:
        """World points ``(..., d)`` -> continuous cell coordinates (cell ``i`` spans ``[i, i + 1]``)."""
        rel = points - self.origin
        if self.yaw:
            c, s = math.cos(self.yaw), math.sin(self.yaw)
            rel = np.stack([c * rel[..., 0] + s * rel[..., 1], -s * rel[..., 0] + c * rel[..., 1]], -1)
        return rel / self.resolution

    def depth(self, centres: np.ndarray, radii: np.ndarray) -> np.ndarray:
        """Ball depth ``radius - signed distance to the nearest blocked cell`` for centres ``(..., d)`` and
        radii ``(...)``, metres; ``-inf`` where no blocked cell lies within the ball's bounding box. A centre
        inside blocked cells adds its distance to the boundary of the cell holding it (a lower bound of its
        depth in their union)."""
        shape = radii.shape
        x = self.to_cells(centres.reshape(-1, self.dim))
        r = radii.reshape(-1, 1) / self.resolution
        lo = np.ceil(x - r).astype(np.int64) - 1  # every cell whose closed square meets the ball's box
        hi = np.floor(x + r).astype(np.int64)
        size = np.array(self.blocked.shape[::-1])  # cells along x, y(, z)
        best = np.full(len(x), -np.inf)
        for offset in itertools.product(*(range(int(w) + 1) for w in (hi - lo).max(0))):
            cell = lo + np.array(offset)
            near = (cell <= hi).all(-1)
            inside = ((cell >= 0) & (cell < size)).all(-1)
            index = tuple(np.clip(cell, 0, size - 1).T[::-1])
            blocked = np.where(inside, self.blocked[index], self.outside_blocked) & near
            d = radii.reshape(-1) - _box_sdf(x - (cell + 0.5), 0.5) * self.resolution
            best = np.where(blocked, np.maximum(best, d), best)
        return best.reshape(shape)


def octomap_judge(data, unobserved_blocked: bool = True) -> GridJudge:
    """An OctoMap's leaves (:class:`~torchsgfp.maps.OctoMapData`, from ``torchsgfp.read_octomap``) on a
    grid of its finest voxels: a leaf of side ``2^k`` voxels fills its ``2^k`` voxels per axis (so the
    union of their closed cubes is the leaf's cube), occupied 1, free 0, no leaf 0.5 (unobserved,
    blocked unless ``unobserved_blocked=False``)."""
    res = float(data.resolution)
    centres, sizes, occupied = _numpy(data.centres), _numpy(data.sizes), data.occupied.cpu().numpy()
    lower = (centres - sizes[:, None] / 2).min(0)
    upper = (centres + sizes[:, None] / 2).max(0)
    shape = np.round((upper - lower) / res).astype(np.int64)  # voxels along x, y, z
    values = np.full(tuple(shape[::-1]), 0.5, dtype=np.float32)
    first = np.round((centres - sizes[:, None] / 2 - lower) / res).astype(np.int64)
    side = np.round(sizes / res).astype(np.int64)
    for n in np.unique(side):
        rows = side == n
        for (x, y, z), value in zip(first[rows], occupied[rows].astype(np.float32)):
            values[z:z + n, y:y + n, x:x + n] = value
    return GridJudge(values, res, lower, unknown_blocked=unobserved_blocked)


def _box_sdf(p: np.ndarray, half: np.ndarray) -> np.ndarray:
    """Signed distance from points ``p (..., k)`` (relative to the box centre) to a box of half sides ``half``."""
    q = np.abs(p) - half
    return np.linalg.norm(np.maximum(q, 0.0), axis=-1) + np.minimum(q.max(-1), 0.0)


def primitive_sdf(primitive: dict, points: np.ndarray) -> np.ndarray:
    """Signed distance (m, negative inside) from points ``(..., d)`` to one scene-file primitive (a dict
    as in ``scenes/*.json``: ``box``/``rectangle`` (centre, size), ``sphere``/``circle`` (centre,
    radius), ``cylinder`` (centre at mid-height, radius, height; axis along z))."""
    kind, centre = primitive["type"], np.asarray(primitive["centre"], dtype=np.float64)
    p = points - centre
    if kind in ("box", "rectangle"):
        return _box_sdf(p, np.asarray(primitive["size"], dtype=np.float64) / 2)
    if kind in ("sphere", "circle"):
        return np.linalg.norm(p, axis=-1) - primitive["radius"]
    if kind == "cylinder":
        radial = np.linalg.norm(p[..., :2], axis=-1)
        return _box_sdf(np.stack([radial, p[..., 2]], -1), np.array([primitive["radius"], primitive["height"] / 2]))
    raise ValueError(f"scene primitive type {kind!r} has no distance function in the judge")


class SceneJudge:
    """A scene ``.json`` file's primitives (exact signed distances) and its bounds, for ``robot``.

    The bounds are walls (the floor included) for every ball of the robot but its mounting: the
    balls whose centres do not move with the configuration (checked at 8 random configurations
    within the joint limits) are judged against the primitives only. ``contact`` (a
    :class:`SelfContact`) also judges the arm's self-contact at every checked configuration.
    """

    def __init__(self, path: str, robot, contact: "SelfContact | None" = None):
        self.contact = contact
        with open(path) as fh:
            spec = json.load(fh)
        self.primitives = spec["primitives"]
        self.bounds = np.asarray(spec["bounds"], dtype=np.float64)  # (2, d)
        self.dim = self.bounds.shape[1]
        self.mounted = np.zeros(0, dtype=bool)
        if robot.joint_limits is not None and not robot.mobile_base:
            lo, hi = _numpy(robot.joint_limits)
            u = np.random.default_rng(0).random((8, len(lo)))
            centres, _ = robot_balls(robot, lo + u * (hi - lo))
            self.mounted = np.ptp(centres, axis=0).max(-1) < 1e-12  # (S,)

    def depth(self, centres: np.ndarray, radii: np.ndarray) -> np.ndarray:
        """``(N, S)`` metres for balls ``(N, S, d)``, radii ``(N, S)``."""
        depth = np.full(radii.shape, -np.inf)
        for primitive in self.primitives:
            depth = np.maximum(depth, radii - primitive_sdf(primitive, centres))
        inside = np.minimum(centres - self.bounds[0], self.bounds[1] - centres).min(-1)  # to the nearest wall
        walls = np.maximum(depth, radii - inside)
        return walls if len(self.mounted) == 0 else np.where(self.mounted, depth, walls)


class LogJudge:
    """A Hilbert map trained on a CARMEN log, judged inside the space the log observed.

    A path is safe when the trained map's occupancy at every body point (``robot(q)``) of the
    densified path is at most ``p_safe``, and every ball (the whole disc) lies in observed cells.
    Observed cells (:func:`observed_cells`, ``cell`` metres) are those a beam passed through or
    ended in. A no-return (a reading at or beyond the sensor's max range, ``read_carmen``'s
    ``max_range``: the log's no-return code) carries free space along its beam up to the log's
    farthest return (the farthest the sensor is seen to reach), but no end point.
    """

    def __init__(self, trained_map, scans, p_safe: float = 0.45, cell: float = 0.05):
        self.map = trained_map
        self.p_safe = p_safe
        seen, origin = observed_cells(scans, cell)
        self.cells = GridJudge(np.where(seen, np.float32(0.0), np.float32(0.5)), cell, origin, p_safe=p_safe)

    def depth(self, centres: np.ndarray, radii: np.ndarray) -> np.ndarray:
        """How far each ball ``(..., d)`` reaches into unobserved cells, metres."""
        return self.cells.depth(centres, radii)

    def occupancy(self, robot, q: np.ndarray) -> float:
        """Largest trained-map occupancy at the body points of configurations ``q (N, D)``."""
        with torch.no_grad():
            points = robot(torch.as_tensor(q, dtype=robot.dtype))
            return float(self.map.occupancy(points.to(self.map_dtype)).max())

    @property
    def map_dtype(self) -> torch.dtype:
        return next(t.dtype for t in list(self.map.parameters()) + list(self.map.buffers()) if t.is_floating_point())


def observed_cells(scans, cell: float = 0.05, chunk: int = 1 << 21) -> tuple[np.ndarray, np.ndarray]:
    """Cells (side ``cell`` m) that a log's beams (``torchsgfp.read_carmen``'s ``LaserScans``) passed
    through or ended in: ``seen (H, W)`` bool (rows along y) and the grid's lower corner ``(2,)``.

    A beam runs from its sensor origin to its end point (hits: readings in ``(0, scans.max_range)``)
    or, for a no-return, as far along it as the log's farthest hit reached; readings <= 0 are
    skipped. The cells are those of the lattice anchored at the world origin (cell ``k`` spans
    ``[k, k + 1] * cell``). Cells crossed exactly: the beam's first and last cell, and at every
    crossing of a grid line the two cells that share it there (a beam through a cell corner exactly
    marks only the cells on its two sides).
    """
    origin, angle, rng = _numpy(scans.origin), _numpy(scans.angle), _numpy(scans.range)
    keep = rng > 0
    hit = rng < scans.max_range
    farthest = rng[keep & hit].max(initial=0.0)
    origin, angle = origin[keep], angle[keep]
    length = np.where(hit[keep], rng[keep], farthest)
    end = origin + length[:, None] * np.stack([np.cos(angle), np.sin(angle)], -1)
    lower = (np.floor(np.minimum(origin.min(0), end.min(0)) / cell) - 1) * cell
    upper = np.maximum(origin.max(0), end.max(0))
    size = (np.ceil((upper - lower) / cell) + 2).astype(np.int64)  # cells along x, y
    seen = np.zeros(tuple(size[::-1]), dtype=bool)
    a, b = (origin - lower) / cell, (end - lower) / cell  # beams in cell units
    for p in (a, b):
        i = np.floor(p).astype(np.int64)
        seen[i[:, 1], i[:, 0]] = True
    crossings = np.ceil(np.abs(b - a)).max(-1).astype(np.int64) + 1  # grid lines a beam crosses, per axis at most
    order = np.argsort(crossings)  # similar lengths together: little padding per batch
    start = 0
    while start < len(order):
        n = max(1, chunk // int(crossings[order[start]]))
        while n > 1 and n * int(crossings[order[min(start + n, len(order)) - 1]]) > chunk:
            n //= 2
        rows = order[start:start + n]
        start += len(rows)
        for axis in (0, 1):
            _mark_crossings(seen, a[rows], b[rows], axis)
    return seen, lower


def _mark_crossings(seen: np.ndarray, a: np.ndarray, b: np.ndarray, axis: int) -> None:
    """Mark the two cells either side of every crossing of beams ``a -> b (R, 2)`` (cell units) with the
    grid lines ``coordinate[axis] = integer``."""
    lo, hi = np.minimum(a[:, axis], b[:, axis]), np.maximum(a[:, axis], b[:, axis])
    first = np.floor(lo).astype(np.int64) + 1  # integer lines strictly inside (lo, hi]
    count = np.floor(hi).astype(np.int64) - first + 1
    k = np.arange(max(int(count.max(initial=0)), 0))
    if len(k) == 0:
        return
    row, k = np.nonzero(k < count[:, None])  # the R x K crossings that exist
    line = first[row] + k
    t = (line - a[row, axis]) / (b[row, axis] - a[row, axis])
    other = 1 - axis
    across = np.floor(a[row, other] + t * (b[row, other] - a[row, other])).astype(np.int64)
    for side in (line - 1, line):
        if axis == 0:
            seen[across, side] = True
        else:
            seen[side, across] = True


class SelfContact:
    """Self-contact of an arm's real collision meshes, measured by pybullet (loaded from ``urdf``, a
    URDF with meshes, e.g. pybullet_data's; its joints named as ``robot.joint_names``).

    Link pairs checked: all but parent and child, and but the pairs already in contact at the
    reference configuration (the middle of the joint limits: parts that touch by design).
    ``fixed`` joint values (m / rad) are set once (held fingers; mimic joints named too).
    ``tolerance``: self-penetration (m) allowed before a configuration counts as self-colliding.
    """

    def __init__(self, robot, urdf: str, fixed: dict[str, float] | None = None, tolerance: float = SELF_CONTACT_M):
        import pybullet

        self.pb, self.tolerance = pybullet, tolerance
        self.client = pybullet.connect(pybullet.DIRECT)
        flags = pybullet.URDF_USE_SELF_COLLISION | pybullet.URDF_USE_SELF_COLLISION_EXCLUDE_PARENT
        self.body = pybullet.loadURDF(urdf, useFixedBase=True, flags=flags, physicsClientId=self.client)
        index = {pybullet.getJointInfo(self.body, i, physicsClientId=self.client)[1].decode(): i
                 for i in range(pybullet.getNumJoints(self.body, physicsClientId=self.client))}
        self.joints = [index[name] for name in robot.joint_names]
        for name, value in (fixed or {}).items():
            pybullet.resetJointState(self.body, index[name], value, physicsClientId=self.client)
        lo, hi = _numpy(robot.joint_limits)
        self.ignored: set[tuple[int, int]] = set()
        self.ignored = {pair for pair, _ in self._contacts((lo + hi) / 2)}

    def _contacts(self, q: np.ndarray) -> list[tuple[tuple[int, int], float]]:
        """``((link a, link b), penetration m)`` of every self-contact at configuration ``q (D,)``."""
        pb = self.pb
        for joint, value in zip(self.joints, q):
            pb.resetJointState(self.body, joint, float(value), physicsClientId=self.client)
        pb.performCollisionDetection(physicsClientId=self.client)
        out = []
        for c in pb.getContactPoints(self.body, self.body, physicsClientId=self.client):
            pair = (min(c[3], c[4]), max(c[3], c[4]))
            if c[8] < 0 and pair not in self.ignored:
                out.append((pair, -c[8]))
        return out

    def depth(self, q: np.ndarray) -> np.ndarray:
        """Deepest self-penetration (m, 0 when none) at each configuration of ``q (N, D)``: ``(N,)``."""
        return np.array([max((d for _, d in self._contacts(row)), default=0.0) for row in _numpy(q)])
