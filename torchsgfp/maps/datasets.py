"""The bundled Intel Research Lab log, and one loader for every map file torchsgfp reads."""
from __future__ import annotations

import functools
import json
import os
from importlib import resources
from pathlib import Path
from typing import Any, Callable

import torch

from .. import bundled, validate
from .. import cache as disk_cache
from ..cache import cache_dir
from ..errors import InvalidInputError, MapFormatError
from .base import OccupancyMap
from .costmap import SCENE_EPSILON, CostMap
from .grid import OccupancyGrid
from .hilbert import HilbertMap
from .verdict import VerdictMap
from .observed import ObservedMap, load_saved

CARMEN_SUFFIXES = (".log", ".log.gz", ".clf", ".clf.gz", ".gfs", ".gz")
OCTOMAP_SUFFIXES = (".bt",)
SCENE_SUFFIXES = (".json",)
SCENE_OPTIONS = ("dtype", "device", "epsilon")  # load_map's options for a scene (scene_map's)
CACHE_VERSION = 8  # part of every cache key: bump when training changes for the same options
# (3: LazyAdam; 4: LazyAdam's packed rows and looked-up bias corrections, which round differently;
# 5: HilbertMap's schedule of 2 epochs of 32 768 points at peak 0.3; 7: logs' entries hold their observed space;
# 8: observed space on the world-anchored lattice)

#: Defaults of :func:`train_octomap`: 0.16 m sparse features (2 voxels of an 0.08 m OctoMap,
#: lengthscale 0.32 m) on 300 000 voxel centres, half occupied, 3 epochs of 65 536-point batches.
OCTOMAP_DEFAULTS: dict[str, Any] = dict(max_points=300_000, occupied_fraction=0.5, crop=None, resolution=0.16,
                                        epochs=3, batch_size=65536)


def intel_log() -> str:
    """Path of the bundled ``intel.gfs.log.gz`` (Intel Research Lab, 910 scans; see PROVENANCE.md)."""
    return str(resources.files("torchsgfp.maps") / "data" / "intel.gfs.log.gz")


def cached_hilbert_map(path: str, kind: str, options: dict[str, Any], seed: int, cache: bool,
                       train: Callable[[], HilbertMap | ObservedMap],
                       load: Callable[[str], HilbertMap | ObservedMap] = HilbertMap.load) -> HilbertMap | ObservedMap:
    """``train()``'s map for the file ``path``, from the cache when the same file, kind, options
    and seed were seen.

    The cache entry is ``hilbert-<key>.pt`` of :mod:`torchsgfp.cache` (atomic, bounded, least
    recently used evicted first), the key a SHA-256 over the file's bytes, ``kind`` (the loader:
    ``"carmen"``, ``"octomap"``, ``"scene"``), ``options`` (JSON, any value ``str()``-ed), ``seed``
    and :data:`CACHE_VERSION`; the entry is written by the map's ``save`` and read by ``load``
    (:meth:`HilbertMap.load`, or :meth:`ObservedMap.load` for a map that keeps its observed space).
    ``cache=False`` always trains and writes nothing; an unreadable
    entry is retrained and overwritten. A cached map's ``cache_file`` names its entry; a map read
    from or written to the cache (:meth:`HilbertMap.load`, :meth:`HilbertMap.save`) has its coarse
    grid (:mod:`torchsgfp.offset`) disk-cached too, until its weights change.

    Raises:
        MapFormatError: ``path`` is missing.
        InvalidInputError: ``seed`` is not a seed (:func:`torchsgfp.validate.seed`).
    """
    seed = validate.seed(seed)
    if not os.path.isfile(path):
        raise MapFormatError(f"map file not found: {path}")
    entry = disk_cache.key(Path(path), json.dumps({"kind": kind, "seed": seed, "cache_version": CACHE_VERSION,
                                                   **options}, sort_keys=True, default=str))
    m = disk_cache.read("hilbert", entry, ".pt", lambda file: load(str(file))) if cache else None
    if m is not None:
        m.cache_file = str(disk_cache.entry_path("hilbert", entry, ".pt"))
        return m if options.get("device") is None else m.to(device=options["device"])
    m = train()
    if cache:
        written = disk_cache.write("hilbert", entry, ".pt", lambda file: m.save(str(file)))
        m.cache_file = None if written is None else str(written)
    return m


def carmen_map(path: str, seed: int = 0, cache: bool = True, progress: bool = False, **options) -> ObservedMap:
    """A :class:`HilbertMap` trained on a CARMEN log, judged only in the space its beams observed
    (:meth:`ObservedMap.from_carmen` with ``options``, e.g. ``observed_cell``, ``no_return_range``),
    cached by :func:`cached_hilbert_map`."""
    return cached_hilbert_map(path, "carmen", options, seed, cache,
                              lambda: ObservedMap.from_carmen(path, seed=seed, progress=progress, **options),
                              ObservedMap.load)


def train_octomap(data, seed: int = 0, progress: bool = False, **options) -> HilbertMap:
    """Fit a 3D :class:`HilbertMap` to the voxels of an OctoMap.

    Args:
        data: :class:`~torchsgfp.maps.OctoMapData` (from :func:`read_octomap`).
        seed: seeds one ``torch.Generator`` for the draw of training voxels and the fit: the
            draw is ``octomap_training_points(data, max_points, occupied_fraction,
            torch.Generator().manual_seed(seed))`` (after the crop).
        progress: show a progress bar while training.
        **options: over :data:`OCTOMAP_DEFAULTS`: ``max_points`` (voxel centres drawn, ``None``
            every voxel once), ``occupied_fraction`` (share of occupied ones, ``None`` the map's
            ratio), ``crop`` (``(lower (3,), upper (3,))`` m: keep leaves with centres in the box,
            or ``None``); everything else goes to :class:`HilbertMap` (``resolution``,
            ``lengthscale``, ``epochs``, ``dtype``, ``device`` ...).

    Returns:
        the fitted map, ``dim == 3``; about 1.5 s of CPU on geb079 (39 m x 15 m x 3 m) with the
        defaults.
    """
    from .octomap import octomap_training_points

    options = {**OCTOMAP_DEFAULTS, **options}
    max_points, fraction, crop = options.pop("max_points"), options.pop("occupied_fraction"), options.pop("crop")
    if crop is not None:
        try:
            lower, upper = crop
        except (TypeError, ValueError):
            raise InvalidInputError(f"crop must be (lower, upper), got {crop!r}") from None
        data = data.crop(lower, upper)
    gen = torch.Generator().manual_seed(seed)
    points, labels = octomap_training_points(data.to(device="cpu"), max_points, fraction, generator=gen)
    return HilbertMap(**options).fit(points, labels, generator=gen, progress=progress)


def octomap_map(path: str, seed: int = 0, cache: bool = True, progress: bool = False, **options) -> VerdictMap:
    """An OctoMap ``.bt`` file as a map: the planner follows a 3D :class:`HilbertMap` trained on its
    leaves (:func:`read_octomap`, then :func:`train_octomap` with ``options``), the safety verdict
    reads the OctoMap itself (:func:`octomap_grid`: occupied leaves are cubes of their own size, 1;
    free leaves 0; space no leaf covers unknown, 0.5). So under the default ``p_safe`` 0.45 a path is
    safe when the robot's whole footprint stays in free leaves; a ``p_safe`` of 0.5 or more lets it
    through unknown space too (exploration), never into an occupied leaf.

    Returns:
        ``VerdictMap(hilbert, grid, combine="verdict")``; both parts cached (:func:`cached_hilbert_map`,
        whose key holds the options with :data:`OCTOMAP_DEFAULTS` filled in, and :func:`octomap_grid`),
        and marked saved (its coarse grid is disk-cached too). Its bounds are the grid's (the OctoMap's
        leaves, whole cells).

    Raises:
        MapFormatError: naming the file, when it is missing or not an OctoMap binary tree.
    """
    from .octomap import read_octomap

    options = {**OCTOMAP_DEFAULTS, **options}
    leaves = functools.cache(lambda: read_octomap(path))  # read once, only if something is built
    reading = cached_hilbert_map(path, "octomap", options, seed, cache,
                                 lambda: train_octomap(leaves(), seed=seed, progress=progress, **options))
    grid = octomap_grid(path, cache, leaves).to(device=options.get("device"), dtype=reading.bounds().dtype)
    m = VerdictMap(reading, grid, combine="verdict")
    if cache:
        disk_cache.mark_saved(m)  # both parts rebuilt the same from the file: its coarse grid may be disk-cached
    return m


def octomap_grid(path: str, cache: bool = True, leaves: Callable[[], Any] | None = None) -> OccupancyGrid:
    """:meth:`OccupancyGrid.from_octomap` of an OctoMap ``.bt`` file at its own resolution (pruned
    leaves expanded into their voxels), float32, cached as the entry ``octogrid-<key>.pt`` of :mod:`torchsgfp.cache`
    (the key over the file's bytes; one byte a cell on disk). ``leaves``: a callable
    giving the file's :class:`~torchsgfp.maps.OctoMapData`, when the caller has read it.

    Raises:
        MapFormatError: naming the file, when it is missing or not an OctoMap binary tree.
    """
    from .octomap import read_octomap

    entry = disk_cache.key(Path(path), "octomap-grid", CACHE_VERSION)
    grid = disk_cache.read("octogrid", entry, ".pt", _read_octogrid) if cache else None
    if grid is not None:
        return grid
    grid = OccupancyGrid.from_octomap(leaves() if leaves else read_octomap(path))
    if cache:
        disk_cache.write("octogrid", entry, ".pt", lambda file: _write_octogrid(grid, file))
    return grid


def _write_octogrid(grid: OccupancyGrid, file) -> None:
    codes = (grid.grid * 2).round().to(torch.uint8)  # 0 free, 1 unknown, 2 occupied: one byte a cell
    torch.save({"codes": codes, "resolution": torch.tensor(grid.resolution, dtype=torch.float64),
                "origin": grid.origin}, file)


def _read_octogrid(file) -> OccupancyGrid:
    saved = torch.load(file, weights_only=True)
    return OccupancyGrid(saved["codes"].float() / 2, float(saved["resolution"]), saved["origin"])


def train_scene(scene_file, seed: int = 0, progress: bool = False, **options) -> HilbertMap:
    """Fit a :class:`HilbertMap` (2D or 3D, as the scene) to what a scene file's sensors see.
    Its bounds are the scene file's (grown only where a simulated point falls outside them).

    Args:
        scene_file: :class:`torchsgfp.worlds.SceneFile`.
        seed: seeds one ``torch.Generator`` for the simulation (range noise, free points) and the fit.
        progress: show a progress bar while training.
        **options: :class:`HilbertMap` keyword arguments over the file's ``map`` options
            (e.g. ``dtype``, ``device``, ``epochs``).
    """
    gen = torch.Generator().manual_seed(seed)
    points, labels = scene_file.training_points(generator=gen)
    return HilbertMap(**{**scene_file.hilbert_options(), **options}).fit(points, labels, generator=gen,
                                                                        progress=progress,
                                                                        extent=scene_file.scene.bounds(points.dtype))


def scene_map(path: str, dtype: torch.dtype = torch.float32, device: torch.device | str | None = None,
              epsilon: float = SCENE_EPSILON) -> CostMap:
    """The exact map of a scene ``.json`` file (schema: :class:`torchsgfp.worlds.SceneFile`): the
    CHOMP cost map of its primitives and, in 3D, the floor it stands on
    (:meth:`~torchsgfp.worlds.SceneFile.exact_map`, reach ``epsilon`` metres), over the file's
    bounds, in ``dtype`` on ``device``. The map the arm benchmark plans on; nothing is trained. The Hilbert map of the
    file's simulated scans is :func:`scene_hilbert_map`.

    Raises:
        MapFormatError: naming the file, when it is missing, not JSON or not a valid scene file.
    """
    from ..worlds import load_scene

    return load_scene(path).exact_map(epsilon, dtype).to(device=device)


def scene_hilbert_map(path: str, seed: int = 0, cache: bool = True, progress: bool = False, **options) -> HilbertMap:
    """A :class:`HilbertMap` of a scene ``.json`` file (schema: :class:`torchsgfp.worlds.SceneFile`),
    trained by :func:`train_scene` on simulated scans and cached by :func:`cached_hilbert_map`.

    Raises:
        MapFormatError: naming the file, when it is missing, not JSON or not a valid scene file.
    """
    from ..worlds import load_scene

    scene_file = load_scene(path)  # fails on a bad file even when a cache entry exists
    return cached_hilbert_map(path, "scene", options, seed, cache,
                              lambda: train_scene(scene_file, seed=seed, progress=progress, **options))


def load_map(path: str | None = None, seed: int = 0, cache: bool = True, progress: bool = False,
             **options) -> OccupancyMap:
    """Open any map torchsgfp reads, chosen by file name.

    - ``None``: the bundled Intel Research Lab log, as a trained (cached) Hilbert map judged in
      the space the log observed (:class:`ObservedMap`);
    - a CARMEN log (``.log``, ``.gz``, ``.clf``): a trained (cached) 2D Hilbert map and its observed
      space (:func:`carmen_map`);
    - an OctoMap binary tree (``.bt``): a trained (cached) 3D Hilbert map for the planner, the
      OctoMap's own leaves for the safety verdict (:func:`octomap_map`);
    - a scene (``.json``, :class:`torchsgfp.worlds.SceneFile`): its exact geometry (primitives
      and, in 3D, the floor), 2D or 3D as the scene (:func:`scene_map`; ``options``: ``dtype``,
      ``device``, ``epsilon``); :func:`scene_hilbert_map` trains a Hilbert map on its scans; a
      bundled scene by name (``"tabletop"``: ``scenes/tabletop.json``, listed by ``torchsgfp list``)
      when no file of that name exists;
    - a ROS map_server ``.yaml``: an :class:`OccupancyGrid`;
    - a MovingAI ``.map`` grid: an :class:`OccupancyGrid` of 0.1 m a cell (:func:`read_movingai_map`);
    - a ``.pt`` written by :meth:`HilbertMap.save` or :meth:`ObservedMap.save`, as saved.

    ``seed``, ``cache``, ``progress`` and ``options`` (training options of the loader named
    above) apply to the trained kinds (logs and OctoMaps); the cache key covers the file's bytes,
    options and seed.

    Raises:
        MapFormatError: missing file, unknown suffix, or a file that does not parse (naming it).
        InvalidInputError: ``options`` for a kind that is not trained.
    """
    if path is None:
        return carmen_map(intel_log(), seed=seed, cache=cache, progress=progress, **options)
    path = bundled.locate(path, "scenes", MapFormatError)
    if not os.path.isfile(path):
        raise MapFormatError(f"map file not found: {path}")
    lower = path.lower()
    for suffixes, loader in ((CARMEN_SUFFIXES, carmen_map), (OCTOMAP_SUFFIXES, octomap_map)):
        if lower.endswith(suffixes):
            return loader(path, seed=seed, cache=cache, progress=progress, **options)
    if lower.endswith(SCENE_SUFFIXES):
        unknown = sorted(set(options) - set(SCENE_OPTIONS))
        if unknown:
            raise InvalidInputError(f"{path}: options {unknown} do not apply to a scene's exact map (it takes "
                                    f"{list(SCENE_OPTIONS)}; scene_hilbert_map trains a Hilbert map of its scans)")
        return scene_map(path, **options)
    if options:
        raise InvalidInputError(f"{path}: training options {sorted(options)} apply only to logs and "
                                f"OctoMaps (and a scene takes {list(SCENE_OPTIONS)})")
    if lower.endswith((".yaml", ".yml")):
        from .rosmap import read_ros_map

        return read_ros_map(path)
    if lower.endswith(".map"):
        from .movingai import read_movingai_map

        return read_movingai_map(path)
    if lower.endswith(".pt"):
        return load_saved(path)
    raise MapFormatError(f"{path}: unknown map format (expected a CARMEN log, an OctoMap .bt, a scene .json, "
                         f"a ROS map .yaml, a MovingAI .map or a saved .pt)")


def campus_scene(size: float = 300.0, block: float = 50.0, road: float = 12.0, seed: int = 0):
    """A campus-scale 2D world (:class:`torchsgfp.worlds.Scene`), ``size`` metres square.

    Roads ``road`` metres wide run every ``block`` metres both ways (the outer ones along the
    edges); each block between them holds one to three buildings (rectangles) and the roads are
    lined with trees (discs of 0.3 to 0.6 m) every 15 to 25 m. Drawn from ``seed``.
    """
    from ..worlds import Circle, Rectangle, Scene

    gen = torch.Generator().manual_seed(seed)
    rand = lambda *shape: torch.rand(*shape, generator=gen, dtype=torch.float64)  # noqa: E731
    lines = torch.arange(0.0, size + 1e-9, block)
    half = road / 2
    shapes = []
    for x0, x1 in zip(lines[:-1].tolist(), lines[1:].tolist()):
        for y0, y1 in zip(lines[:-1].tolist(), lines[1:].tolist()):
            lo, hi = torch.tensor([x0 + half + 2, y0 + half + 2]), torch.tensor([x1 - half - 2, y1 - half - 2])
            count = 1 + int(rand(1) * 3)
            for k in range(count):  # buildings side by side along x, random depth and set-back
                a = lo[0] + (hi[0] - lo[0]) * k / count
                b = lo[0] + (hi[0] - lo[0]) * (k + 1) / count
                w = (b - a) * (0.55 + 0.35 * float(rand(1)))
                h = (hi[1] - lo[1]) * (0.4 + 0.5 * float(rand(1)))
                cx = float(a + (b - a - w) * rand(1) + w / 2)
                cy = float(lo[1] + (hi[1] - lo[1] - h) * rand(1) + h / 2)
                shapes.append(Rectangle((cx, cy), (float(w), float(h))))
    for line in lines.tolist():  # trees along both sides of every road
        for side in (-1, 1):
            offset = line + side * (half - 1.0)
            if not 0 < offset < size:
                continue
            t = float(5 + 10 * rand(1))
            while t < size - 5:
                r = 0.3 + 0.3 * float(rand(1))
                shapes.append(Circle((t, offset), r))
                shapes.append(Circle((offset, t), r))
                t += 15 + 10 * float(rand(1))
    return Scene(shapes, bounds=[[0.0, 0.0], [size, size]])


def write_campus_log(path: str, size: float = 300.0, spacing: float = 3.0, beams: int = 180,
                     max_range: float = 80.0, noise: float = 0.02, seed: int = 0) -> str:
    """Drive every road of :func:`campus_scene` and write the laser scans as a CARMEN log.

    The robot runs along the middle of each road (all of one direction, then the other), one scan
    every ``spacing`` metres: ``beams`` FLASER readings over 180 degrees about the heading, cast in
    the scene (:meth:`torchsgfp.worlds.Scene.ray_cast`) with Gaussian range noise ``noise`` m;
    nothing within ``max_range`` reads ``max_range + 1.9`` (a no-return code, as SICK logs do).
    ``path`` ending in ``.gz`` is gzipped. Returns ``path``.
    """
    import gzip
    import math

    scene = campus_scene(size, seed=seed)
    lines = torch.arange(0.0, size + 1e-9, 50.0).clamp(6.0, size - 6.0)
    t = torch.arange(6.0, size - 6.0, spacing, dtype=torch.float64)
    poses = []
    for i, line in enumerate(lines.tolist()):  # alternate directions, lawn-mower style
        run = t if i % 2 == 0 else t.flip(0)
        heading = 0.0 if i % 2 == 0 else math.pi
        poses.append(torch.stack([run, torch.full_like(run, line), torch.full_like(run, heading)], -1))
        poses.append(torch.stack([torch.full_like(run, line), run, torch.full_like(run, heading + math.pi / 2)], -1))
    pose = torch.cat(poses)
    angle = pose[:, 2:3] - math.pi / 2 + torch.arange(beams, dtype=torch.float64) * (math.pi / beams)  # (S, n)
    origins = pose[:, None, :2].expand(-1, beams, -1).reshape(-1, 2)
    directions = torch.stack([angle.cos(), angle.sin()], -1).reshape(-1, 2)
    gen = torch.Generator().manual_seed(seed)
    ranges = scene.ray_cast(origins, directions, max_range)
    ranges = ranges + noise * torch.randn(ranges.shape, generator=gen, dtype=ranges.dtype)
    ranges = torch.where(torch.isfinite(ranges), ranges.clamp(min=0.0), max_range + 1.9).view(-1, beams)
    opener = gzip.open if path.endswith(".gz") else open
    with opener(path, "wt") as fh:
        for k, (p, r) in enumerate(zip(pose.tolist(), ranges.tolist())):
            x, y, th = p
            readings = " ".join(f"{v:.2f}" for v in r)
            fh.write(f"FLASER {beams} {readings} {x:.4f} {y:.4f} {th:.5f} {x:.4f} {y:.4f} {th:.5f} "
                     f"{k * 0.2:.3f} sim {k * 0.2:.3f}\n")
    return path


__all__ = ["intel_log", "cache_dir", "cached_hilbert_map", "carmen_map", "train_octomap", "octomap_map",
           "octomap_grid", "train_scene", "scene_map", "scene_hilbert_map", "load_map", "OCTOMAP_DEFAULTS",
           "campus_scene", "write_campus_log"]
