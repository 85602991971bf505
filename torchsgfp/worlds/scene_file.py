"""Scene ``.json`` files: a :class:`Scene` with the viewpoints, sensor settings and Hilbert-map
options that :func:`torchsgfp.load_map` turns into a trained map."""
from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from typing import Any, Sequence

import torch

from ..errors import InvalidInputError, MapFormatError
from ..maps.costmap import SCENE_EPSILON, CostMap
from .culled import CulledDistance
from .primitives import Box, _positive, _vector
from .scene import Scene


SCENE_FORMAT = "torchsgfp-scene"
SCENE_VERSION = 1
SENSOR_KEYS = ("num_beams", "max_range", "fov", "look_at", "look_directions", "range_noise", "free_spacing",
               "hit_margin")
MAP_KEYS = ("features", "resolution", "lengthscale", "num_features", "regularisation", "epochs", "batch_size", "lr")
_FILE_KEYS = ("format", "version", "bounds", "primitives", "viewpoints", "sensor", "map")


def _non_negative(value: float, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (math.isfinite(value) and value >= 0):
        raise InvalidInputError(f"{name} must be a finite number >= 0, got {value!r}")
    return float(value)


def _rows(values: Any, dim: int, name: str) -> tuple[tuple[float, ...], ...]:
    if isinstance(values, torch.Tensor):
        values = values.tolist()
    if not isinstance(values, (list, tuple)) or not values:
        raise InvalidInputError(f"{name} must be a non-empty list of {dim}-vectors, got {values!r}")
    return tuple(_vector(v, dim, f"{name}[{i}]") for i, v in enumerate(values))


@dataclass(eq=False)
class SceneFile:
    """A scene with the sensing that maps it: what a scene ``.json`` file holds.

    :func:`torchsgfp.load_map` turns such a file into a trained Hilbert map: it simulates the
    sensor at every viewpoint (:meth:`Scene.simulate_scans`), labels the beams
    (:meth:`Scans.training_points`) and fits a :class:`~torchsgfp.maps.HilbertMap` with
    ``map_options``. Without viewpoints the scene counts as fully observed: one labelled point
    in each ``free_spacing`` cell of the bounds, occupied where it lies inside an obstacle.

    File schema (JSON object; only ``bounds`` and ``primitives`` are required, so a bare
    :meth:`Scene.to_dict` dump is a valid file; unknown keys are errors)::

        {
          "format": "torchsgfp-scene", "version": 1,       # optional header; checked if present
          "bounds": [[x0, y0(, z0)], [x1, y1(, z1)]],      # m, as Scene.to_dict
          "primitives": [{"type": "box", "centre": [...], "size": [...]}, ...],
          "viewpoints": [[x, y(, z)], ...],                # (V, d) m, sensor positions; optional
          "sensor": {                                      # optional, every key optional
            "num_beams": 360,          # beams per viewpoint (default 360 in 2D, 2000 in 3D)
            "max_range": 10.0,         # m (default: unlimited, beams end at the bounds)
            "fov": 6.283185,           # rad, arc (2D) / cone apex angle (3D) (default 2 pi)
            "look_at": [x, y(, z)],    # every sensor looks at this point, or
            "look_directions": [[...], ...],  # (V, d) one direction per viewpoint (default +x)
            "range_noise": 0.0,        # m, std of Gaussian noise on hit ranges
            "free_spacing": 0.05,      # m, free points along beams (default resolution / 2)
            "hit_margin": 0.0          # m, no free points this close before a hit
          },
          "map": {"resolution": 0.1, "epochs": 3, ...}     # HilbertMap options (MAP_KEYS); default
                                                           # resolution: longest side / 100 (2D), / 40 (3D)
        }

    Attributes:
        scene: the world.
        viewpoints: ``(V, d)`` sensor positions (m) inside the bounds and in free space, or
            ``None`` (fully observed).
        sensor: sensor settings, keys :data:`SENSOR_KEYS` (see the schema); missing keys take
            the defaults above (:meth:`sensor_settings`).
        map_options: :class:`HilbertMap` keyword arguments, keys :data:`MAP_KEYS`
            (:meth:`hilbert_options` fills in the default resolution).

    Raises:
        InvalidInputError: on construction, for any malformed field.
    """

    scene: Scene
    viewpoints: Sequence[Sequence[float]] | torch.Tensor | None = None
    sensor: dict[str, Any] = field(default_factory=dict)
    map_options: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self):
        if not isinstance(self.scene, Scene):
            raise InvalidInputError(f"scene must be a Scene, got {type(self.scene).__name__}")
        d = self.scene.dim
        if self.viewpoints is not None:
            self.viewpoints = _rows(self.viewpoints, d, "viewpoints")
            vp = torch.tensor(self.viewpoints, dtype=torch.float64)
            b = self.scene.bounds()
            if not ((vp >= b[0]) & (vp <= b[1])).all():
                raise InvalidInputError("viewpoints must lie inside the scene's bounds")
            if self.scene.contains(vp).any():
                raise InvalidInputError("viewpoints must lie in free space, not inside an obstacle")
        self.sensor = self._check_sensor(dict(self.sensor))
        self.map_options = self._check_map_options(dict(self.map_options))

    def _check_sensor(self, sensor: dict[str, Any]) -> dict[str, Any]:
        unknown = sorted(set(sensor) - set(SENSOR_KEYS))
        if unknown:
            raise InvalidInputError(f"unknown sensor settings {unknown}; known: {list(SENSOR_KEYS)}")
        d = self.scene.dim
        for key, value in sensor.items():
            if key == "num_beams":
                if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                    raise InvalidInputError(f"sensor num_beams must be a positive integer, got {value!r}")
            elif key == "max_range":
                if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
                    raise InvalidInputError(f"sensor max_range must be a number > 0, got {value!r}")
                sensor[key] = float(value)
            elif key == "fov":
                if not _positive(value, "sensor fov") <= 2 * math.pi + 1e-12:
                    raise InvalidInputError(f"sensor fov must lie in (0, 2 pi], got {value!r}")
                sensor[key] = min(float(value), 2 * math.pi)
            elif key == "look_at":
                sensor[key] = _vector(value, d, "sensor look_at")
            elif key == "look_directions":
                rows = _rows(value, d, "sensor look_directions")
                if self.viewpoints is not None and len(rows) != len(self.viewpoints):
                    raise InvalidInputError(f"sensor look_directions has {len(rows)} rows for "
                                            f"{len(self.viewpoints)} viewpoints")
                if any(not any(r) for r in rows):
                    raise InvalidInputError("sensor look_directions contain a zero vector")
                sensor[key] = rows
            elif key == "free_spacing":
                sensor[key] = _positive(value, "sensor free_spacing")
            else:  # range_noise, hit_margin
                sensor[key] = _non_negative(value, f"sensor {key}")
        if "look_at" in sensor and "look_directions" in sensor:
            raise InvalidInputError("give sensor look_at or look_directions, not both")
        if self.viewpoints is None and {"look_at", "look_directions"} & sensor.keys():
            raise InvalidInputError("sensor look_at / look_directions need viewpoints")
        if "look_at" in sensor and any(tuple(v) == sensor["look_at"] for v in self.viewpoints or ()):
            raise InvalidInputError("sensor look_at coincides with a viewpoint")
        return sensor

    def _check_map_options(self, options: dict[str, Any]) -> dict[str, Any]:
        from ..maps.hilbert import HilbertMap

        unknown = sorted(set(options) - set(MAP_KEYS))
        if unknown:
            raise InvalidInputError(f"unknown map options {unknown}; known: {list(MAP_KEYS)}")
        try:
            HilbertMap(**self._with_default_resolution(options))  # validates the values
        except TypeError as exc:
            raise InvalidInputError(f"map options {options!r}: {exc}") from None
        return options

    def _with_default_resolution(self, options: dict[str, Any]) -> dict[str, Any]:
        if "resolution" in options:
            return dict(options)
        side = max(hi - lo for lo, hi in zip(self.scene.lower, self.scene.upper))
        return {"resolution": side / (100 if self.scene.dim == 2 else 40), **options}

    def hilbert_options(self) -> dict[str, Any]:
        """``map_options`` with the default resolution filled in: :class:`HilbertMap` kwargs."""
        return self._with_default_resolution(self.map_options)

    def sensor_settings(self) -> dict[str, Any]:
        """``sensor`` with every default filled in (``max_range`` may be ``inf``)."""
        defaults = {"num_beams": 360 if self.scene.dim == 2 else 2000, "max_range": math.inf, "fov": 2 * math.pi,
                    "range_noise": 0.0, "free_spacing": self.hilbert_options()["resolution"] / 2, "hit_margin": 0.0}
        return {**defaults, **self.sensor}

    def __eq__(self, other: object) -> bool:
        """Equal when the files they make are: same scene, viewpoints and settings."""
        return isinstance(other, SceneFile) and self.to_dict() == other.to_dict()

    # ------------------------------------------------------------------------------- exact map
    def grounded(self) -> Scene:
        """The world a map of the file stands for: the scene's primitives and, in 3D, the floor the
        scene stands on: a box whose top is the plane ``z = lower z bound``, reaching the bounds'
        longest side ``s`` beyond them in x and y, and ``s`` deep. A 2D scene as it is."""
        scene = self.scene
        if scene.dim == 2:
            return scene
        (x0, y0, z0), (x1, y1, _) = scene.lower, scene.upper
        side = max(hi - lo for lo, hi in zip(scene.lower, scene.upper))
        floor = Box(((x0 + x1) / 2, (y0 + y1) / 2, z0 - side / 2), (x1 - x0 + 2 * side, y1 - y0 + 2 * side, side))
        return Scene([*scene.primitives, floor], [list(scene.lower), list(scene.upper)])

    def exact_map(self, epsilon: float = SCENE_EPSILON, dtype: torch.dtype = torch.float32) -> CostMap:
        """The exact cost map of :meth:`grounded` (:class:`~torchsgfp.maps.CostMap` of its signed
        distance, culled far from obstacles by :class:`CulledDistance`), over the file's bounds: its
        occupancy is 0.5 on every obstacle surface, above inside and within ``epsilon`` m of it below
        (under the default ``p_safe`` 0.45 a body point keeps 0.071 ``epsilon`` clear), 0 farther.
        The geometry holds beyond the bounds too (they are not walls). ``dtype``: of its bounds, hence
        of the plans made on it."""
        bounds = self.scene.bounds(dtype)
        return CostMap.from_signed_distance(CulledDistance(self.grounded(), bounds, epsilon), bounds, epsilon)

    # ------------------------------------------------------------------------------- sensing
    def training_points(self, generator: torch.Generator | None = None, dtype: torch.dtype = torch.float64,
                        device: torch.device | str | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """Labelled points for a Hilbert map: what the sensors saw, or the whole scene.

        Args:
            generator: randomness of range noise and of where free points fall (on ``device``).
            dtype, device: of the simulation and the result.

        Returns:
            points ``(N, d)`` m and labels ``(N,)`` (1.0 occupied, 0.0 free).
        """
        s = self.sensor_settings()
        if self.viewpoints is None:
            return self._lattice_points(s["free_spacing"], generator, dtype, device)
        vp = torch.tensor(self.viewpoints, dtype=dtype, device=device)
        look = None
        if "look_at" in s:
            look = torch.tensor(s["look_at"], dtype=dtype, device=device) - vp
        elif "look_directions" in s:
            look = torch.tensor(s["look_directions"], dtype=dtype, device=device)
        scans = self.scene.simulate_scans(vp, s["num_beams"], s["max_range"], s["fov"], look, s["range_noise"],
                                          generator)
        return scans.training_points(s["free_spacing"], s["hit_margin"], generator)

    def _lattice_points(self, spacing: float, generator, dtype, device) -> tuple[torch.Tensor, torch.Tensor]:
        """One uniformly random point per cell of a lattice (cells about ``spacing`` m) over the bounds."""
        b = self.scene.bounds(dtype, device)
        counts = [max(1, math.ceil((hi - lo) / spacing)) for lo, hi in zip(self.scene.lower, self.scene.upper)]
        axes = [torch.arange(n, dtype=dtype, device=device) for n in counts]
        cells = torch.stack(torch.meshgrid(*axes, indexing="ij"), -1).reshape(-1, self.scene.dim)
        jitter = torch.rand(cells.shape, generator=generator, dtype=dtype, device=device)
        step = (b[1] - b[0]) / torch.tensor(counts, dtype=dtype, device=device)
        points = b[0] + (cells + jitter) * step
        return points, self.scene.contains(points).to(dtype)

    # ------------------------------------------------------------------------------- saving
    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description (the schema above), empty parts and an unlimited range left out."""
        out: dict[str, Any] = {"format": SCENE_FORMAT, "version": SCENE_VERSION, **self.scene.to_dict()}
        if self.viewpoints is not None:
            out["viewpoints"] = [list(v) for v in self.viewpoints]
        sensor = {k: [list(r) for r in v] if k == "look_directions" else list(v) if k == "look_at" else v
                  for k, v in self.sensor.items() if not (k == "max_range" and math.isinf(v))}
        if sensor:
            out["sensor"] = sensor
        if self.map_options:
            out["map"] = dict(self.map_options)
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "SceneFile":
        """Inverse of :meth:`to_dict`; also takes a bare :meth:`Scene.to_dict`. Raises InvalidInputError."""
        if not isinstance(data, dict):
            raise InvalidInputError(f"a scene file must hold a JSON object, got {type(data).__name__}")
        if data.get("format", SCENE_FORMAT) != SCENE_FORMAT:
            raise InvalidInputError(f"format is {data['format']!r}, expected {SCENE_FORMAT!r}")
        version = data.get("version", SCENE_VERSION)
        if isinstance(version, bool) or not isinstance(version, int) or not 1 <= version <= SCENE_VERSION:
            raise InvalidInputError(f"unsupported scene file version {version!r} (this reader: {SCENE_VERSION})")
        unknown = sorted(set(data) - set(_FILE_KEYS))
        if unknown:
            raise InvalidInputError(f"unknown keys {unknown}; known: {list(_FILE_KEYS)}")
        for key in ("sensor", "map"):
            if not isinstance(data.get(key, {}), dict):
                raise InvalidInputError(f"{key!r} must be a JSON object, got {data[key]!r}")
        return cls(Scene.from_dict(data), data.get("viewpoints"), data.get("sensor", {}), data.get("map", {}))

    def save(self, path: str | os.PathLike) -> None:
        """Write the file: one line per top-level key, primitive and viewpoint (small, diff-friendly)."""
        lines = []
        for key, value in self.to_dict().items():
            if key in ("primitives", "viewpoints") and value:
                items = ",\n".join(f"    {json.dumps(v, allow_nan=False)}" for v in value)
                lines.append(f'  "{key}": [\n{items}\n  ]')
            else:
                lines.append(f"  {json.dumps(key)}: {json.dumps(value, allow_nan=False)}")
        with open(path, "w", encoding="utf-8") as fh:
            fh.write("{\n" + ",\n".join(lines) + "\n}\n")

    @classmethod
    def load(cls, path: str | os.PathLike) -> "SceneFile":
        """Read a scene ``.json`` file.

        Raises:
            MapFormatError: naming the file: missing or unreadable, not JSON, or not a valid scene
                file (wrong ``format``, unknown primitive type or key, bad values).
        """
        path = os.fspath(path)
        try:
            with open(path, encoding="utf-8") as fh:
                data = json.load(fh)
        except OSError as exc:
            raise MapFormatError(f"{path}: cannot read scene file ({exc.strerror or exc})") from None
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise MapFormatError(f"{path}: not a JSON scene file ({exc})") from None
        try:
            return cls.from_dict(data)
        except InvalidInputError as exc:
            raise MapFormatError(f"{path}: bad scene file: {exc}") from None


def save_scene(scene: Scene, path: str | os.PathLike,
               viewpoints: Sequence[Sequence[float]] | torch.Tensor | None = None,
               sensor: dict[str, Any] | None = None, map_options: dict[str, Any] | None = None) -> None:
    """Write ``scene`` (with optional viewpoints ``(V, d)`` m, sensor settings and Hilbert-map
    options, see :class:`SceneFile`) to a ``.json`` file that :func:`torchsgfp.load_map` opens."""
    SceneFile(scene, viewpoints, sensor or {}, map_options or {}).save(path)


def load_scene(path: str | os.PathLike) -> SceneFile:
    """Read a scene ``.json`` file (:meth:`SceneFile.load`); ``.scene`` is the :class:`Scene`."""
    return SceneFile.load(path)
