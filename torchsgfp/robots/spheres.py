"""Body spheres fitted to a URDF's collision geometry.

Each link's collision shapes (meshes read with trimesh: STL, OBJ, DAE; boxes, cylinders and
capsules built from their dimensions; a sphere shape is kept as that exact sphere) form one
solid. The fit is a greedy set cover of points sampled on the solid's surface by candidate
spheres centred inside it: a candidate at depth ``d`` below the surface gets radius
``d + tolerance``, so no point of it lies farther than ``tolerance`` outside the solid (its
protrusion is at most ``tolerance``), and spheres are added, most newly covered points first,
until ``coverage`` of the surface points lie in the union.

The trade-off (:data:`DEFAULT_TOLERANCE` = 1 cm): a larger tolerance lets each sphere stick out
farther and cover more, so fewer spheres are needed (cheaper planning, more conservative
clearance); a smaller one hugs the surface with more, smaller spheres. ``experiments/fit_spheres.py``
measures count, coverage, protrusion and volume for several tolerances.

A mesh that is not watertight is replaced by its convex hull (its inside is otherwise undefined).
Fits are cached on disk (:mod:`torchsgfp.cache`, entries ``spheres-<key>.json``), one JSON file per
link, keyed by the shapes (mesh file bytes included), the options and :data:`FIT_VERSION`.
"""

from __future__ import annotations

import hashlib
import json
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np
import torch
import trimesh

from .. import cache as disk_cache
from ..errors import RobotDescriptionError
from .urdf_model import Shape, URDFModel, resolve_mesh, rpy_matrix

log = logging.getLogger(__name__)

DEFAULT_TOLERANCE = 0.01  # metres: the most a fitted sphere sticks out of its link
DEFAULT_COVERAGE = 0.995  # fraction of the fitting sample covered (>= 99% on a fresh sample)
SURFACE_SAMPLES = 3000  # points sampled on each link's surface for the fit
CANDIDATES = 3000  # candidate sphere centres per link drawn in its bounding box
REFINE_ROUNDS = 4  # fresh-sample checks of a cover (see fit_solid)
FIT_VERSION = 1  # part of the cache key: bump when the fit changes


@dataclass(frozen=True)
class BodySphere:
    """A sphere fixed in a link frame: ``centre`` (x, y, z) in that frame and ``radius``, metres."""

    link: str
    centre: tuple[float, float, float]
    radius: float


# --- link solids ---------------------------------------------------------------------------------
def _origin_matrix(shape: Shape) -> np.ndarray:
    return rpy_matrix(shape.origin.xyz, shape.origin.rpy).numpy()


def shape_mesh(shape: Shape, urdf_path: Path, package_dirs: Sequence[str | Path] = ()) -> trimesh.Trimesh:
    """A collision shape as a closed triangle mesh in its link's frame (metres)."""
    if shape.kind == "box":
        mesh = trimesh.creation.box(extents=shape.size)
    elif shape.kind == "cylinder":
        mesh = trimesh.creation.cylinder(radius=shape.size[0], height=shape.size[1], sections=128)
    elif shape.kind == "capsule":
        mesh = trimesh.creation.capsule(height=shape.size[1], radius=shape.size[0], count=[64, 64])
    elif shape.kind == "sphere":
        mesh = trimesh.creation.icosphere(subdivisions=4, radius=shape.size[0])
    else:
        path = resolve_mesh(shape.filename, urdf_path, package_dirs)
        try:
            loaded = trimesh.load(path, force="mesh")
        except Exception as e:  # trimesh's readers raise many kinds; all mean an unreadable mesh
            raise RobotDescriptionError(f"{urdf_path}: mesh {path} cannot be read ({type(e).__name__}: {e})") from e
        if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
            raise RobotDescriptionError(f"{urdf_path}: mesh {path} holds no triangles")
        mesh = loaded.copy()
        mesh.merge_vertices()
        mesh.apply_scale(shape.scale)
        if not mesh.is_watertight:
            log.info("%s: mesh %s is not watertight; fitting its convex hull", urdf_path.name, path.name)
            mesh = mesh.convex_hull
    mesh.apply_transform(_origin_matrix(shape))
    return mesh


class Solid:
    """The union of a link's shape meshes (closed, in the link frame): surface sampling and signed
    distance (metres; trimesh's exact point-to-triangle distance, signed by inside tests)."""

    def __init__(self, meshes: Sequence[trimesh.Trimesh]):
        self.meshes = list(meshes)
        self.triangles = torch.cat([torch.tensor(m.triangles, dtype=torch.float64) for m in meshes])  # (F, 3, 3)
        self.normals = torch.cat([torch.tensor(m.face_normals, dtype=torch.float64) for m in meshes])  # (F, 3)
        self.areas = torch.cat([torch.tensor(m.area_faces, dtype=torch.float64) for m in meshes])  # (F,)

    @property
    def bounds(self) -> torch.Tensor:
        """``(2, 3)``: lower and upper corner of the bounding box."""
        pts = self.triangles.reshape(-1, 3)
        return torch.stack([pts.min(0).values, pts.max(0).values])

    def signed_distance(self, points: torch.Tensor) -> torch.Tensor:
        """``points (N, 3)`` -> ``(N,)``: negative inside the union, positive outside."""
        inside = np.max([trimesh.proximity.signed_distance(m, points.numpy()) for m in self.meshes], axis=0)
        return -torch.as_tensor(inside, dtype=torch.float64)

    def sample_surface(self, count: int, generator: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
        """``count`` points ``(n, 3)`` uniform by area on the union's surface and their normals;
        points buried inside another shape of the union are dropped (so ``n <= count``)."""
        face = torch.multinomial(self.areas, count, replacement=True, generator=generator)
        u, v = torch.rand(2, count, 1, generator=generator, dtype=torch.float64)
        flip = (u + v) > 1
        u, v = torch.where(flip, 1 - u, u), torch.where(flip, 1 - v, v)
        t = self.triangles[face]
        points = t[:, 0] + u * (t[:, 1] - t[:, 0]) + v * (t[:, 2] - t[:, 0])
        if len(self.meshes) > 1:
            keep = self.signed_distance(points) > -1e-6
            points, face = points[keep], face[keep]
        return points, self.normals[face]


# --- the fit -------------------------------------------------------------------------------------
def fit_solid(solid: Solid, tolerance: float, coverage: float, generator: torch.Generator) -> list[tuple[list[float], float]]:
    """Greedy sphere cover of ``solid``'s surface: ``[(centre [x, y, z], radius)]`` in its frame.

    The cover is fitted to one surface sample, then checked on fresh samples: points a fresh
    sample finds uncovered join the fitting sample and the cover grows, up to :data:`REFINE_ROUNDS`
    times, so the coverage holds beyond the points it was fitted to.
    """
    surface, normals = solid.sample_surface(SURFACE_SAMPLES, generator)
    lo, hi = solid.bounds
    box = lo + (hi - lo) * torch.rand(CANDIDATES, 3, generator=generator, dtype=torch.float64)
    centres, radius = _candidates(solid, box, tolerance)
    chosen: list[int] = []
    for _ in range(REFINE_ROUNDS):
        depth = torch.rand(surface.shape[0], 1, generator=generator, dtype=torch.float64) * tolerance
        more = _candidates(solid, surface - depth * normals, tolerance)  # just below: every point coverable
        centres, radius = torch.cat([centres, more[0]]), torch.cat([radius, more[1]])
        covers = (torch.cdist(centres, surface) <= radius[:, None]).double()  # (C, P)
        chosen = _greedy_cover(covers, coverage, chosen)
        fresh, fresh_normals = solid.sample_surface(4 * SURFACE_SAMPLES, generator)
        inside = (torch.cdist(fresh, centres[chosen]) <= radius[chosen]).any(1)
        if inside.double().mean() >= coverage:
            break
        surface, normals = torch.cat([surface, fresh[~inside]]), torch.cat([normals, fresh_normals[~inside]])
    return [(centres[i].tolist(), float(radius[i])) for i in chosen]


def _candidates(solid: Solid, points: torch.Tensor, tolerance: float) -> tuple[torch.Tensor, torch.Tensor]:
    """The ``points`` inside ``solid`` and their radii: depth below the surface + ``tolerance``."""
    sd = solid.signed_distance(points)
    inside = sd < 0
    return points[inside], tolerance - sd[inside]


def _greedy_cover(covers: torch.Tensor, coverage: float, chosen: list[int]) -> list[int]:
    """Add rows of ``covers (C, P)`` (1: candidate covers point), most new points first, to ``chosen``
    until ``coverage`` of the points are covered; then drop the rows the others make redundant."""
    chosen = list(chosen)
    count = covers[chosen].sum(0) if chosen else covers.new_zeros(covers.shape[1])  # spheres per point
    while (count > 0).double().mean() < coverage:
        gain = covers @ (count == 0).double()
        best = int(gain.argmax())
        if gain[best] == 0:
            break
        chosen.append(best)
        count += covers[best]
    for i in sorted(chosen, key=lambda i: float(covers[i] @ (count == 1).double())):
        if ((count - covers[i]) > 0).double().mean() >= coverage:
            chosen.remove(i)
            count -= covers[i]
    return chosen


def fit_link(
    shapes: Sequence[Shape],
    urdf_path: Path,
    *,
    tolerance: float = DEFAULT_TOLERANCE,
    coverage: float = DEFAULT_COVERAGE,
    package_dirs: Sequence[str | Path] = (),
) -> list[tuple[list[float], float]]:
    """Spheres ``[(centre, radius)]`` (link frame, metres) for one link's collision ``shapes``; cached."""
    exact = [(list(s.origin.xyz), s.size[0]) for s in shapes if s.kind == "sphere"]
    others = [s for s in shapes if s.kind != "sphere"]
    if not others:
        return exact
    meshes = [shape_mesh(s, urdf_path, package_dirs) for s in others]
    key = _cache_key(others, urdf_path, package_dirs, tolerance, coverage)
    cached = disk_cache.read("spheres", key, ".json", lambda path: [(c, r) for c, r in json.loads(path.read_text())])
    if cached is not None:
        return exact + cached
    generator = torch.Generator().manual_seed(int(key[:12], 16))
    fitted = fit_solid(Solid(meshes), tolerance, coverage, generator)
    fitted = [([round(v, 5) for v in c], round(r, 5)) for c, r in fitted]
    disk_cache.write("spheres", key, ".json", lambda path: path.write_text(json.dumps(fitted)))
    return exact + fitted


def fit_spheres(
    model: URDFModel,
    *,
    tolerance: float = DEFAULT_TOLERANCE,
    coverage: float = DEFAULT_COVERAGE,
    package_dirs: Sequence[str | Path] = (),
    links: Sequence[str] | None = None,
) -> list[BodySphere]:
    """Body spheres for the ``links`` of ``model`` (default: all) that have collision geometry.

    See the module docstring. Raises :class:`RobotDescriptionError` when none of them has
    collision geometry or a mesh cannot be found or read.
    """
    if not tolerance > 0:
        raise RobotDescriptionError(f"sphere_tolerance must be > 0 metres, got {tolerance}")
    keep = set(model.links if links is None else links)
    out = []
    for link, shapes in model.links.items():
        if shapes and link in keep:
            spheres = fit_link(shapes, model.path, tolerance=tolerance, coverage=coverage, package_dirs=package_dirs)
            out += [BodySphere(link, tuple(c), r) for c, r in spheres]
    if not out:
        raise RobotDescriptionError(
            f"{model.path}: no link has collision geometry to fit spheres to; give spheres in the description"
        )
    return out


def _cache_key(shapes, urdf_path, package_dirs, tolerance, coverage) -> str:
    """The fit's cache key (and its generator's seed): a SHA-256 over the fit's version and options,
    each shape, and each mesh file's bytes."""
    h = hashlib.sha256(f"v{FIT_VERSION} tol={tolerance!r} cov={coverage!r} n={SURFACE_SAMPLES},{CANDIDATES},{REFINE_ROUNDS}".encode())
    for s in shapes:
        h.update(repr((s.kind, s.origin, s.size, s.scale)).encode())
        if s.kind == "mesh":
            h.update(resolve_mesh(s.filename, urdf_path, package_dirs).read_bytes())
    return h.hexdigest()


__all__ = ["BodySphere", "DEFAULT_TOLERANCE", "DEFAULT_COVERAGE", "Solid", "shape_mesh", "fit_solid", "fit_link",
           "fit_spheres"]
