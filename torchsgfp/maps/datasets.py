"""The bundled Intel Research Lab log, and one loader for every map file torchsgfp reads."""
from __future__ import annotations

import hashlib
import json
import os
from importlib import resources
from typing import Any, Callable

import torch

from .. import validate
from ..errors import InvalidInputError, MapFormatError
from .base import OccupancyMap
from .hilbert import HilbertMap

CARMEN_SUFFIXES = (".log", ".log.gz", ".clf", ".clf.gz", ".gfs", ".gz")
OCTOMAP_SUFFIXES = (".bt",)
SCENE_SUFFIXES = (".json",)
CACHE_VERSION = 1  # part of every cache key: bump when training changes for the same options

#: Defaults of :func:`train_octomap`: 0.16 m sparse features (2 voxels of an 0.08 m OctoMap,
#: lengthscale 0.32 m) on 300 000 voxel centres, half occupied, 3 epochs of 65 536-point batches.
OCTOMAP_DEFAULTS: dict[str, Any] = dict(max_points=300_000, occupied_fraction=0.5, crop=None, resolution=0.16,
                                        epochs=3, batch_size=65536)


def intel_log() -> str:
    """Path of the bundled ``intel.gfs.log.gz`` (Intel Research Lab, 910 scans; see PROVENANCE.md)."""
    return str(resources.files("torchsgfp.maps") / "data" / "intel.gfs.log.gz")


def cache_dir() -> str:
    """Where trained maps are cached: ``$TORCHSGFP_CACHE``, else ``$XDG_CACHE_HOME/torchsgfp``."""
    root = os.environ.get("TORCHSGFP_CACHE")
    if not root:
        root = os.path.join(os.environ.get("XDG_CACHE_HOME", os.path.expanduser("~/.cache")), "torchsgfp")
    return root


def cached_hilbert_map(path: str, kind: str, options: dict[str, Any], seed: int, cache: bool,
                       train: Callable[[], HilbertMap]) -> HilbertMap:
    """``train()``'s map for the file ``path``, from the cache when the same file, kind, options
    and seed were seen.

    The cache entry is ``<cache_dir()>/hilbert-<key>.pt``, the key a SHA-256 over the file's
    bytes, ``kind`` (the loader: ``"carmen"``, ``"octomap"``, ``"scene"``), ``options`` (JSON, any
    value ``str()``-ed), ``seed`` and :data:`CACHE_VERSION`. ``cache=False`` always trains and
    writes nothing; an unreadable entry is retrained and overwritten. Writes are atomic.

    Raises:
        MapFormatError: ``path`` is missing.
        InvalidInputError: ``seed`` is not a seed (:func:`torchsgfp.validate.seed`).
    """
    seed = validate.seed(seed)
    if not os.path.isfile(path):
        raise MapFormatError(f"map file not found: {path}")
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    digest.update(json.dumps({"kind": kind, "seed": seed, "cache_version": CACHE_VERSION, **options},
                             sort_keys=True, default=str).encode())
    cached = os.path.join(cache_dir(), f"hilbert-{digest.hexdigest()[:24]}.pt")
    if cache and os.path.isfile(cached):
        try:
            m = HilbertMap.load(cached)
            return m if options.get("device") is None else m.to(device=options["device"])
        except MapFormatError:
            pass  # a stale or partial cache entry: retrain below and overwrite it
    m = train()
    if cache:
        os.makedirs(cache_dir(), exist_ok=True)
        tmp = f"{cached}.{os.getpid()}.tmp"
        m.save(tmp)
        os.replace(tmp, cached)
    return m


def carmen_map(path: str, seed: int = 0, cache: bool = True, progress: bool = False, **options) -> HilbertMap:
    """A :class:`HilbertMap` trained on a CARMEN log (:meth:`HilbertMap.from_carmen` with
    ``options``), cached by :func:`cached_hilbert_map`."""
    return cached_hilbert_map(path, "carmen", options, seed, cache,
                              lambda: HilbertMap.from_carmen(path, seed=seed, progress=progress, **options))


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


def octomap_map(path: str, seed: int = 0, cache: bool = True, progress: bool = False, **options) -> HilbertMap:
    """A 3D :class:`HilbertMap` trained on an OctoMap ``.bt`` file (:func:`read_octomap`, then
    :func:`train_octomap` with ``options``), cached by :func:`cached_hilbert_map`.

    The cache key holds the options with :data:`OCTOMAP_DEFAULTS` filled in.

    Raises:
        MapFormatError: naming the file, when it is missing or not an OctoMap binary tree.
    """
    from .octomap import read_octomap

    options = {**OCTOMAP_DEFAULTS, **options}
    return cached_hilbert_map(path, "octomap", options, seed, cache,
                              lambda: train_octomap(read_octomap(path), seed=seed, progress=progress, **options))


def train_scene(scene_file, seed: int = 0, progress: bool = False, **options) -> HilbertMap:
    """Fit a :class:`HilbertMap` (2D or 3D, as the scene) to what a scene file's sensors see.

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
                                                                        progress=progress)


def scene_map(path: str, seed: int = 0, cache: bool = True, progress: bool = False, **options) -> HilbertMap:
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

    - ``None``: the bundled Intel Research Lab log, as a trained (cached) Hilbert map;
    - a CARMEN log (``.log``, ``.gz``, ``.clf``): a trained (cached) 2D Hilbert map (:func:`carmen_map`);
    - an OctoMap binary tree (``.bt``): a trained (cached) 3D Hilbert map (:func:`octomap_map`);
    - a scene (``.json``, :class:`torchsgfp.worlds.SceneFile`): a Hilbert map trained on
      simulated scans of it, 2D or 3D as the scene (cached; :func:`scene_map`);
    - a ROS map_server ``.yaml``: an :class:`OccupancyGrid`;
    - a MovingAI ``.map`` grid: an :class:`OccupancyGrid` of one unit a cell (:func:`read_movingai_map`);
    - a ``.pt`` written by :meth:`HilbertMap.save`.

    ``seed``, ``cache``, ``progress`` and ``options`` (training options of the loader named
    above) apply to the trained kinds; the cache key covers the file's bytes, options and seed.

    Raises:
        MapFormatError: missing file, unknown suffix, or a file that does not parse (naming it).
        InvalidInputError: ``options`` for a kind that is not trained.
    """
    if path is None:
        return carmen_map(intel_log(), seed=seed, cache=cache, progress=progress, **options)
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise MapFormatError(f"map file not found: {path}")
    lower = path.lower()
    for suffixes, loader in ((CARMEN_SUFFIXES, carmen_map), (OCTOMAP_SUFFIXES, octomap_map),
                             (SCENE_SUFFIXES, scene_map)):
        if lower.endswith(suffixes):
            return loader(path, seed=seed, cache=cache, progress=progress, **options)
    if options:
        raise InvalidInputError(f"{path}: training options {sorted(options)} apply only to logs, "
                                f"OctoMaps and scenes")
    if lower.endswith((".yaml", ".yml")):
        from .rosmap import read_ros_map

        return read_ros_map(path)
    if lower.endswith(".map"):
        from .movingai import read_movingai_map

        return read_movingai_map(path)
    if lower.endswith(".pt"):
        return HilbertMap.load(path)
    raise MapFormatError(f"{path}: unknown map format (expected a CARMEN log, an OctoMap .bt, a scene .json, "
                         f"a ROS map .yaml, a MovingAI .map or a saved .pt)")


__all__ = ["intel_log", "cache_dir", "cached_hilbert_map", "carmen_map", "train_octomap", "octomap_map",
           "train_scene", "scene_map", "load_map", "OCTOMAP_DEFAULTS"]
