"""A sweep specification (YAML) and its expansion into tasks with deterministic ids.

A spec names maps, robots, queries, planners and seeds; :func:`expand_tasks` turns it into one
:class:`Task` per (map, robot, planner, seed, batch of queries). A task's id is a hash of what the
task plans, as written in the spec, so the same spec gives the same ids on every run, and a task
keeps its id when the spec grows (more seeds, more planners, more queries): finished tasks are
never planned twice. The format is in the README ("Sweeps on Ray").
"""
from __future__ import annotations

import hashlib
import inspect
import itertools
import json
import math
import os
import re
from dataclasses import dataclass, field
from typing import Any

import torch
import yaml

from ..errors import InvalidInputError, ScheduleError
from ..optim import RobbinsMonro
from ..options import FIELDS, P_SAFE, PlanOptions

PLANNER_FUNCTIONS = {
    "ours": "torchsgfp.plan",
    "gp": "torchsgfp.baselines.plan_gp",
    "stomp": "torchsgfp.baselines.plan_stomp",
    "rkhs": "torchsgfp.baselines.plan_rkhs",
    "rrtstar": "torchsgfp.baselines.plan_rrtstar",
}
"""Planner keys of a spec -> the function that plans (every one returns a :class:`PlanResult`)."""

BUNDLED_MAP = "intel"  # the map key of torchsgfp.load_map() with no file: the bundled Intel lab log
SPEC_KEYS = {"name", "maps", "robots", "queries", "planners", "seeds", "batch", "p_safe", "waypoints",
             "device", "worker"}
SAMPLE_KEYS = {"count", "seed", "clearance", "min_distance"}
CALL_KEYS = {"occupancy_map", "start", "goal", "robot", "seed", "p_safe", "progress"}  # set by the sweep


def planner_function(key: str):
    """The planning function named by a spec's planner key (:data:`PLANNER_FUNCTIONS`)."""
    import torchsgfp
    from torchsgfp import baselines

    return {"ours": torchsgfp.plan, "gp": baselines.plan_gp, "stomp": baselines.plan_stomp,
            "rkhs": baselines.plan_rkhs, "rrtstar": baselines.plan_rrtstar}[key]


@dataclass(frozen=True)
class MapEntry:
    """One map: ``path`` None for the bundled Intel log; ``seed``/``options`` for trained maps."""

    key: str  # label in the dataset's ``map`` column
    path: str | None  # absolute path, or None for the bundled log
    seed: int = 0  # training seed of a Hilbert map
    options: dict = field(default_factory=dict)  # training options of torchsgfp.load_map

    def describe(self) -> dict:
        return {"map": self.key, "seed": self.seed, "options": self.options}


@dataclass(frozen=True)
class RobotEntry:
    """One robot: ``kind`` "default" (the planner's own), "disc", "ball" (``radius`` metres) or "file"."""

    key: str  # label in the dataset's ``robot`` column
    kind: str
    radius: float | None = None
    path: str | None = None  # absolute path of a robots/*.yaml description

    def describe(self) -> dict:
        return {"robot": self.key, "kind": self.kind, "radius": self.radius}


@dataclass(frozen=True)
class PlannerEntry:
    """One planner with fixed options (a ``grid`` in the spec gives one entry per combination)."""

    name: str  # label in the dataset's ``planner`` column
    planner: str  # a key of PLANNER_FUNCTIONS
    options: dict  # keyword arguments as written (JSON values; ``lr`` may be {eta0, tau, kappa})

    def describe(self) -> dict:
        return {"planner": self.name, "function": PLANNER_FUNCTIONS[self.planner], "options": self.options}


@dataclass(frozen=True)
class QuerySource:
    """Queries of every (map, robot): ``explicit`` ``[(start, goal), ...]`` or a free-space sampler."""

    explicit: tuple | None = None  # ((start tuple, goal tuple), ...)
    count: int = 0  # sampler: pairs drawn per (map, robot)
    seed: int = 0  # sampler: generator seed
    clearance: float = 0.0  # sampler: metres of free space around every body point
    min_distance: float = 0.0  # sampler: least configuration-space distance from start to goal

    @property
    def size(self) -> int:
        return len(self.explicit) if self.explicit is not None else self.count

    def describe(self) -> dict:
        if self.explicit is not None:
            return {"explicit": [list(map(list, q)) for q in self.explicit]}
        return {"sample": {"count": self.count, "seed": self.seed, "clearance": self.clearance,
                           "min_distance": self.min_distance}}

    def sampler_key(self) -> dict:
        """What decides the sampled queries (not ``count``: more queries keep the first ones)."""
        return {"seed": self.seed, "clearance": self.clearance, "min_distance": self.min_distance}


@dataclass(frozen=True)
class SweepSpec:
    """A parsed sweep: the product maps x robots x planners x seeds x query batches."""

    name: str
    maps: tuple[MapEntry, ...]
    robots: tuple[RobotEntry, ...]
    queries: QuerySource
    planners: tuple[PlannerEntry, ...]
    seeds: tuple[int, ...]
    batch: int = 16  # queries per task
    p_safe: float = P_SAFE
    waypoints: int = 64  # configurations each path is resampled to in the dataset
    device: str = "cpu"  # torch device of the workers' maps and robots
    num_cpus: float = 1.0  # Ray resources per worker
    num_gpus: float = 0.0
    threads: int = 1  # torch threads per worker


@dataclass(frozen=True)
class Task:
    """One batch of queries ``[first, first + count)`` on one map, robot, planner and seed."""

    id: str
    map: MapEntry
    robot: RobotEntry
    planner: PlannerEntry
    seed: int
    queries: QuerySource
    first: int
    count: int
    p_safe: float
    waypoints: int
    device: str


def _fail(where: str, message: str):
    raise InvalidInputError(f"{where}: {message}")


def _number(where: str, value, lo: float = -math.inf, integer: bool = False, above: bool = False):
    ok = isinstance(value, int) if integer else isinstance(value, (int, float))
    if not ok or isinstance(value, bool) or not math.isfinite(value) or value < lo or (above and value == lo):
        kind = "an integer" if integer else "a finite number"
        _fail(where, f"must be {kind} {'>' if above else '>='} {lo}, got {value!r}")
    return value


def _resolve(where: str, path, base: str) -> str:
    if not isinstance(path, str) or not path:
        _fail(where, f"must be a file path, got {path!r}")
    return os.path.normpath(os.path.join(base, os.path.expanduser(path)))


def _unique(where: str, entries: tuple) -> tuple:
    keys = [e.key for e in entries]
    if len(set(keys)) != len(keys):
        _fail(where, f"labels must be unique (give a name to each), got {keys}")
    return entries


def _items(raw, key: str, string_key: str):
    """``(where, item)`` of the non-empty list ``raw`` (spec key ``key``); a string item ``s`` -> ``{string_key: s}``."""
    if not isinstance(raw, list) or not raw:
        _fail(key, "must be a non-empty list")
    for i, item in enumerate(raw):
        yield f"{key}[{i}]", ({string_key: item} if isinstance(item, str) else item)


def _maps(raw, base: str) -> tuple[MapEntry, ...]:
    out = []
    for where, item in _items(raw, "maps", "path"):
        if not isinstance(item, dict) or "path" not in item or set(item) - {"path", "name", "seed", "options"}:
            _fail(where, f"must be a path, '{BUNDLED_MAP}' or {{path, name, seed, options}}, got {item!r}")
        options = item.get("options", {})
        if not isinstance(options, dict):
            _fail(f"{where}.options", f"must be a mapping, got {options!r}")
        given = item["path"]
        path = None if given == BUNDLED_MAP else _resolve(f"{where}.path", given, base)
        out.append(MapEntry(str(item.get("name", given)), path, _number(f"{where}.seed", item.get("seed", 0), 0, True),
                            options))
    return _unique("maps", tuple(out))


def _robots(raw, base: str) -> tuple[RobotEntry, ...]:
    out = []
    for where, item in _items(["default"] if raw is None else raw, "robots", "file"):
        if item == {"file": "default"}:
            out.append(RobotEntry("default", "default"))
            continue
        kinds = set(item) & {"disc", "ball", "file"} if isinstance(item, dict) else set()
        if len(kinds) != 1 or set(item) - {"disc", "ball", "file", "name"}:
            _fail(where, f"must be 'default', a robot YAML path, {{disc: R}}, {{ball: R}} or {{file: PATH}}, got {item!r}")
        kind = kinds.pop()
        if kind == "file":
            entry = RobotEntry(str(item.get("name", item["file"])), "file", path=_resolve(f"{where}.file", item["file"], base))
        else:
            radius = float(_number(f"{where}.{kind}", item[kind], 0.0))
            entry = RobotEntry(str(item.get("name", f"{kind} {radius:g} m")), kind, radius=radius)
        out.append(entry)
    return _unique("robots", tuple(out))


def _configuration(where: str, value) -> tuple:
    if not isinstance(value, list) or not value:
        _fail(where, f"must be a list of numbers, got {value!r}")
    return tuple(float(_number(f"{where}[{j}]", v)) for j, v in enumerate(value))


def _queries(raw) -> QuerySource:
    if not isinstance(raw, dict) or len(raw) != 1 or not set(raw) <= {"explicit", "sample"}:
        _fail("queries", f"must be {{explicit: [{{start, goal}}, ...]}} or {{sample: {{count, seed, clearance, "
                         f"min_distance}}}}, got {raw!r}")
    if "explicit" in raw:
        items = raw["explicit"]
        if not isinstance(items, list) or not items:
            _fail("queries.explicit", "must be a non-empty list of {start, goal}")
        pairs = []
        for i, q in enumerate(items):
            if not isinstance(q, dict) or set(q) != {"start", "goal"}:
                _fail(f"queries.explicit[{i}]", f"must be {{start: [...], goal: [...]}}, got {q!r}")
            start, goal = (_configuration(f"queries.explicit[{i}].{k}", q[k]) for k in ("start", "goal"))
            if len(start) != len(goal):
                _fail(f"queries.explicit[{i}]", f"start has {len(start)} numbers, goal {len(goal)}")
            pairs.append((start, goal))
        return QuerySource(explicit=tuple(pairs))
    sample = raw["sample"]
    if not isinstance(sample, dict) or "count" not in sample or set(sample) - SAMPLE_KEYS:
        _fail("queries.sample", f"must be a mapping with count and any of {sorted(SAMPLE_KEYS - {'count'})}, got {sample!r}")
    return QuerySource(count=_number("queries.sample.count", sample["count"], 1, True),
                       seed=_number("queries.sample.seed", sample.get("seed", 0), 0, True),
                       clearance=float(_number("queries.sample.clearance", sample.get("clearance", 0.0), 0.0)),
                       min_distance=float(_number("queries.sample.min_distance", sample.get("min_distance", 0.0), 0.0)))


def planner_options(options: dict) -> dict:
    """A spec's planner options as keyword arguments (``lr: {eta0, tau, kappa}`` -> :class:`RobbinsMonro`)."""
    out = dict(options)
    if isinstance(out.get("lr"), dict):
        out["lr"] = RobbinsMonro(**out["lr"])
    return out


def _check_options(where: str, planner: str, options: dict) -> None:
    """Every key an option of ``planner`` (for ``ours`` a :class:`~torchsgfp.PlanOptions` field,
    each value validated there), none of them set by the sweep; ``lr`` a number or ``{eta0, tau, kappa}``."""
    params = FIELDS if planner == "ours" else inspect.signature(planner_function(planner)).parameters
    for key, value in options.items():
        if key in CALL_KEYS or key not in params:
            allowed = sorted(set(params) - CALL_KEYS)
            _fail(f"{where}.{key}", f"is not an option of {PLANNER_FUNCTIONS[planner]} (options: {allowed})")
        if key == "lr" and isinstance(value, dict) and set(value) != {"eta0", "tau", "kappa"}:
            _fail(f"{where}.lr", f"must be a number or {{eta0, tau, kappa}}, got {value!r}")
        if planner == "ours":
            try:
                PlanOptions().replace(**planner_options({key: value}))
            except (InvalidInputError, ScheduleError) as exc:
                _fail(f"{where}.{key}", str(exc))


def _planners(raw) -> tuple[PlannerEntry, ...]:
    out = []
    for where, item in _items(raw, "planners", "planner"):
        if not isinstance(item, dict) or item.get("planner") not in PLANNER_FUNCTIONS or \
                set(item) - {"planner", "name", "options", "grid"}:
            _fail(where, f"must be {{planner: one of {sorted(PLANNER_FUNCTIONS)}, name, options, grid}}, got {item!r}")
        options, grid = item.get("options", {}), item.get("grid", {})
        for key, value in (("options", options), ("grid", grid)):
            if not isinstance(value, dict):
                _fail(f"{where}.{key}", f"must be a mapping, got {value!r}")
        for key, values in grid.items():
            if not isinstance(values, list) or not values:
                _fail(f"{where}.grid.{key}", f"must be a non-empty list of values, got {values!r}")
        name = str(item.get("name", item["planner"]))
        for combo in itertools.product(*grid.values()):
            chosen = dict(zip(grid, combo))
            opts = {**options, **chosen}
            _check_options(f"{where}.options", item["planner"], opts)
            label = name + "".join(f" {k}={v}" for k, v in chosen.items())
            out.append(PlannerEntry(label, item["planner"], opts))
    names = [p.name for p in out]
    if len(set(names)) != len(names):
        _fail("planners", f"names must be unique, got {names}")
    return tuple(out)


def _seeds(raw) -> tuple[int, ...]:
    if isinstance(raw, int) and not isinstance(raw, bool):
        return tuple(range(_number("seeds", raw, 1, True)))
    if isinstance(raw, dict) and set(raw) <= {"count", "first"} and "count" in raw:
        first = _number("seeds.first", raw.get("first", 0), 0, True)
        return tuple(range(first, first + _number("seeds.count", raw["count"], 1, True)))
    if isinstance(raw, list) and raw:
        seeds = tuple(_number(f"seeds[{i}]", s, 0, True) for i, s in enumerate(raw))
        if len(set(seeds)) != len(seeds):
            _fail("seeds", f"must not repeat, got {list(seeds)}")
        return seeds
    _fail("seeds", f"must be a count, a list of seeds or {{count, first}}, got {raw!r}")


def parse_spec(raw: Any, base: str = ".", where: str = "spec") -> SweepSpec:
    """A :class:`SweepSpec` from the mapping of a YAML spec; relative paths are resolved against ``base``.

    Raises:
        InvalidInputError: a missing, unknown or malformed key, naming it (``maps[1].path`` ...).
    """
    try:
        if not isinstance(raw, dict):
            _fail("spec", f"must be a mapping, got {type(raw).__name__}")
        unknown = set(raw) - SPEC_KEYS
        if unknown:
            _fail(", ".join(sorted(unknown)), f"unknown key (keys: {sorted(SPEC_KEYS)})")
        for key in ("maps", "queries", "planners"):
            if key not in raw:
                _fail(key, "is required")
        worker = raw.get("worker", {})
        if not isinstance(worker, dict) or set(worker) - {"num_cpus", "num_gpus", "threads"}:
            _fail("worker", f"must be a mapping of num_cpus, num_gpus, threads, got {worker!r}")
        device = str(raw.get("device", "cpu"))
        try:
            torch.device(device)
        except RuntimeError:
            _fail("device", f"must be a torch device such as cpu or cuda:0, got {device!r}")
        p_safe = raw.get("p_safe", P_SAFE)
        if not (isinstance(p_safe, (int, float)) and 0 < p_safe < 1):
            _fail("p_safe", f"must be a probability in (0, 1), got {p_safe!r}")
        return SweepSpec(
            name=str(raw.get("name", "sweep")), maps=_maps(raw["maps"], base), robots=_robots(raw.get("robots"), base),
            queries=_queries(raw["queries"]), planners=_planners(raw["planners"]), seeds=_seeds(raw.get("seeds", 1)),
            batch=_number("batch", raw.get("batch", 16), 1, True), p_safe=float(p_safe),
            waypoints=_number("waypoints", raw.get("waypoints", 64), 2, True), device=device,
            num_cpus=float(_number("worker.num_cpus", worker.get("num_cpus", 1), 0)),
            num_gpus=float(_number("worker.num_gpus", worker.get("num_gpus", 0), 0)),
            threads=_number("worker.threads", worker.get("threads", 1), 1, True))
    except InvalidInputError as exc:
        raise InvalidInputError(f"{where}: {exc}") from None


class _SpecLoader(yaml.SafeLoader):
    """YAML's safe loader, reading ``1e-3`` as a number too (YAML 1.1 wants ``1.0e-3``)."""


_SpecLoader.add_implicit_resolver("tag:yaml.org,2002:float", re.compile(r"^[-+]?[0-9]+(\.[0-9]*)?[eE][-+]?[0-9]+$"),
                                  list("-+0123456789"))


def load_spec(path: str) -> SweepSpec:
    """Read and parse a YAML sweep spec (paths in it are relative to its folder).

    Raises:
        InvalidInputError: the file is missing, is not YAML, or a key is malformed (naming file and key).
    """
    path = os.fspath(path)
    try:
        with open(path, encoding="utf-8") as fh:
            raw = yaml.load(fh, Loader=_SpecLoader)
    except OSError as exc:
        raise InvalidInputError(f"sweep spec {path}: {exc.strerror}") from None
    except yaml.YAMLError as exc:
        raise InvalidInputError(f"sweep spec {path}: not YAML ({str(exc).splitlines()[0]})") from None
    return parse_spec(raw, os.path.dirname(os.path.abspath(path)), where=f"sweep spec {path}")


def task_id(content: dict) -> str:
    """16 hex digits of SHA-256 over ``content`` as canonical JSON."""
    text = json.dumps(content, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def expand_tasks(spec: SweepSpec) -> list[Task]:
    """Every task of ``spec``, maps outermost (a worker then keeps one map for a run of tasks).

    The id covers the map, robot, planner and options, seed, the query source (explicit queries of
    the batch, or the sampler's seed and settings) and the batch's query range, ``p_safe`` and the
    waypoint count: not the spec's name, order or the query count beyond the batch.
    """
    tasks = []
    for m, r, p, seed in itertools.product(spec.maps, spec.robots, spec.planners, spec.seeds):
        for first in range(0, spec.queries.size, spec.batch):
            count = min(spec.batch, spec.queries.size - first)
            q = spec.queries
            source = ({"explicit": q.describe()["explicit"][first:first + count]} if q.explicit is not None
                      else {"sample": q.sampler_key()})
            content = {**m.describe(), **r.describe(), **p.describe(), "seed": seed, "queries": source,
                       "first": first, "count": count, "p_safe": spec.p_safe, "waypoints": spec.waypoints}
            tasks.append(Task(task_id(content), m, r, p, seed, q, first, count, spec.p_safe, spec.waypoints, spec.device))
    return tasks


__all__ = ["SweepSpec", "MapEntry", "RobotEntry", "PlannerEntry", "QuerySource", "Task", "PLANNER_FUNCTIONS",
           "parse_spec", "load_spec", "expand_tasks", "task_id", "planner_function", "planner_options"]
