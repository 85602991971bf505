"""Nothing changed by accident: fingerprint the plans of a fixed, seeded set of queries, and compare.

    python -m experiments.compare_plans [--out FILE] [--reference FILE] [--sections ...]

Sections (every query planned as a user would, each section's queries drawn from fixed seeds):

* ``intel``: 256 queries drawn by ``sample_queries(load_map(), 256, generator=seed 0)`` on the
  default Intel map, planned with plan()'s defaults (default robot, ``seed=0``) in batches of
  :data:`INTEL_BATCH`.
* ``panda_bench``: the first :data:`PANDA_PAIRS` tabletop Panda pairs of ``experiments/bench_arms.py``
  (``draw_pairs``, seed 0), planned one at a time as bench_arms plans "ours" at 50810f5: its exact
  map with the floor over the scene's bounds grown by :data:`BENCH_MAP_MARGIN` (:func:`bench_map`),
  ``via_offset(..., seed=k)``, and :data:`BENCH_ARM_OPTIONS`
  (bench_arms' ``ARM_OPTIONS`` and ``p_safe`` 0.5, written out so that they stay what they were).
* ``panda_defaults``: the first :data:`PANDA_DEFAULT_PAIRS` of them, one batch, ``plan(load_map("scenes/tabletop.json"), starts,
  goals, load_robot("robots/panda.yaml"), seed=[0, 1, ...])`` with no options.
* ``movingai``: :data:`SCENARIOS_PER_MAP` scenarios of each of ``data/movingai/arena.map.scen`` and
  ``maze512-32-9.map.scen``: those at positions ``round(k (n - 1) / 15)``, ``k = 0 .. 15``, of the
  file's ``n`` (evenly spread over its buckets, short routes to long), for a point robot (the
  scenarios' agent, as in ``bench_movingai.py``) with plan()'s defaults, one batch per map, ``seed=0``.

Per query: the SHA-256 of its start and goal, of its waypoints (float bytes, without the padding a
batch adds: :func:`torchsgfp.check.distinct_length`), ``success``, ``status``, ``samples`` and
``iterations``; :data:`KEPT_WAYPOINTS` of its waypoints (at evenly spaced positions; zlib, base64)
so that a comparison can say how far apart two plans are. A query whose planning raised records the error's type and message instead.

Writes ``--out`` (default ``runs/compare_plans/result.json``) with ``git describe``, the git tree of
``torchsgfp/`` (and whether it had uncommitted changes), the torch version and each section's wall
and CPU seconds. ``--reference FILE`` then compares, query by query: it
prints how many plans differ (any fingerprint field, bit for bit) and the largest waypoint
difference (metres or radians, over the kept waypoints; for waypoint lists of different lengths,
the Hausdorff distance between them), and exits 1 when any differs or the query sets differ, else 0.
The committed reference, ``experiments/compare_plans_reference.json``, was written by torchsgfp/ at
50810f5 (one thread, a shared 2-core machine): CPU seconds intel 59, panda_bench 20, panda_defaults 336
(plan()'s defaults for arms at 50810f5), movingai 27; ``--sections`` runs a part.
"""
from __future__ import annotations

import argparse
import base64
import functools
import hashlib
import json
import os
import subprocess
import sys
import time
import zlib

import numpy as np
import torch

import torchsgfp
from experiments import bench_arms
from torchsgfp.arm_offset import via_offset
from torchsgfp.maps.costmap import SCENE_EPSILON, CostMap
from torchsgfp.safety.dense import distinct_length
from torchsgfp.errors import TorchSGFPError
from torchsgfp.maps.movingai import read_movingai_map, read_scenarios
from torchsgfp.optim import RobbinsMonro
from torchsgfp.robots import PointRobot, load_robot
from torchsgfp.worlds import CulledDistance

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SECTIONS = ("intel", "panda_bench", "panda_defaults", "movingai")
INTEL_QUERIES, INTEL_BATCH, INTEL_SEED = 256, 32, 0
PANDA_PAIRS = 16
PANDA_DEFAULT_PAIRS = 8  # plan()'s defaults take minutes of CPU per arm query at 50810f5
KEPT_WAYPOINTS = 64  # waypoints kept per plan (evenly spaced positions) to measure how far two plans lie apart
SCENARIOS_PER_MAP = 16
MOVINGAI_MAPS = ("arena", "maze512-32-9")
BENCH_ARM_OPTIONS = {"p_safe": 0.5, "lr": RobbinsMonro(2e-4, tau=50.0, kappa=0.6), "lengthscale": 0.2,
                     "check_offset": True, "min_waypoints": 32}
BENCH_MAP_MARGIN = ((-1.0, -1.0, -0.2), (1.0, 1.0, 1.0))  # m, bench_arms' map bounds beyond the scene's at 50810f5


def bench_map() -> CostMap:
    """bench_arms' map for ours at 50810f5: the tabletop's exact cost map with the floor, over the
    scene's bounds grown by :data:`BENCH_MAP_MARGIN`, its distance culled far from obstacles."""
    scene = bench_arms.tabletop_scene()
    bounds = scene.bounds(torch.float32) + torch.tensor(BENCH_MAP_MARGIN, dtype=torch.float32)
    return CostMap.from_signed_distance(CulledDistance(scene, bounds, SCENE_EPSILON), bounds, SCENE_EPSILON)


def digest(x: torch.Tensor) -> str:
    """SHA-256 of a tensor's dtype, shape and bytes."""
    x = x.detach().cpu().contiguous()
    h = hashlib.sha256(f"{x.dtype} {tuple(x.shape)}".encode())
    h.update(x.numpy().tobytes())
    return h.hexdigest()


def fingerprints(result, start: torch.Tensor, goal: torch.Tensor) -> list[dict]:
    """One record per query of a batch's :class:`~torchsgfp.PlanResult` (module notes)."""
    keep = distinct_length(result.waypoints).tolist()
    out = []
    for b, k in enumerate(keep):
        w = result.waypoints[b, :k].detach().cpu().contiguous()
        kept = w[torch.linspace(0, k - 1, min(k, KEPT_WAYPOINTS)).round().long()]
        out.append({"query": digest(torch.stack([start[b], goal[b]])), "waypoints_sha256": digest(w),
                    "success": bool(result.success[b]), "status": int(result.status[b]),
                    "samples": int(result.samples[b]), "iterations": int(result.iterations[b]),
                    "waypoints": {"count": k, "dtype": str(w.dtype).removeprefix("torch."), "shape": list(kept.shape),
                                  "zlib_b64": base64.b64encode(zlib.compress(kept.numpy().tobytes(), 9)).decode()}})
    return out


def failure(error: Exception, start: torch.Tensor, goal: torch.Tensor) -> dict:
    """The record of a query whose planning raised."""
    return {"query": digest(torch.stack([start, goal])), "error": f"{type(error).__name__}: {error}"}


def intel() -> list[dict]:
    occupancy_map = torchsgfp.load_map()
    start, goal = torchsgfp.sample_queries(occupancy_map, INTEL_QUERIES,
                                           generator=torch.Generator().manual_seed(INTEL_SEED))
    out = []
    for rows in torch.arange(INTEL_QUERIES).split(INTEL_BATCH):
        out += fingerprints(torchsgfp.plan(occupancy_map, start[rows], goal[rows]), start[rows], goal[rows])
    return out


@functools.lru_cache(maxsize=1)
def panda_pairs() -> tuple[torch.Tensor, torch.Tensor]:
    """bench_arms' first :data:`PANDA_PAIRS` tabletop Panda pairs (float64)."""
    task = bench_arms.TASKS["panda"]
    scene = task.scene()
    exact = bench_arms.ExactScene(scene, load_robot(task.robot).to(torch.float64))
    return bench_arms.draw_pairs(exact, PANDA_PAIRS, 0, scene.bounds(), bench_arms.sampling_box(exact.robot, task))


def panda_bench() -> list[dict]:
    occupancy_map = bench_map()
    robot = load_robot(bench_arms.TASKS["panda"].robot).to(torch.float32)
    like = occupancy_map.bounds()
    out = []
    for k, (start, goal) in enumerate(zip(*(x.to(like) for x in panda_pairs()))):
        try:
            waypoints = via_offset(occupancy_map, robot, start, goal, seed=k)[0]
            result = torchsgfp.plan(occupancy_map, start, goal, robot, seed=k, offset=waypoints, **BENCH_ARM_OPTIONS)
        except TorchSGFPError as err:
            out.append(failure(err, start, goal))
            continue
        out += fingerprints(result, start[None], goal[None])
    return out


def panda_defaults() -> list[dict]:
    occupancy_map = torchsgfp.load_map(os.path.join(ROOT, "scenes", "tabletop.json"))
    robot = load_robot(os.path.join(ROOT, "robots", "panda.yaml"))
    start, goal = (x[:PANDA_DEFAULT_PAIRS].to(occupancy_map.bounds()) for x in panda_pairs())
    result = torchsgfp.plan(occupancy_map, start, goal, robot, seed=list(range(len(start))))
    return fingerprints(result, start, goal)


def picked(n: int) -> list[int]:
    """The scenario positions kept of a file of ``n``: ``round(k (n - 1) / 15)``, ``k = 0 .. 15``."""
    last = SCENARIOS_PER_MAP - 1
    return [round(k * (n - 1) / last) for k in range(SCENARIOS_PER_MAP)]


def movingai() -> list[dict]:
    out = []
    for name in MOVINGAI_MAPS:
        path = os.path.join(ROOT, "data", "movingai", f"{name}.map")
        grid, scenarios = read_movingai_map(path), read_scenarios(path + ".scen")
        rows = torch.tensor(picked(len(scenarios)))
        start, goal = scenarios.start[rows], scenarios.goal[rows]
        out += fingerprints(torchsgfp.plan(grid, start, goal, PointRobot(2)), start, goal)
    return out


def git(*command: str) -> str:
    """A git command's output in this repository ("unknown" without git)."""
    try:
        return subprocess.run(["git", *command], cwd=ROOT, capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def waypoints_of(record: dict) -> np.ndarray:
    w = record["waypoints"]
    return np.frombuffer(zlib.decompress(base64.b64decode(w["zlib_b64"])), dtype=w["dtype"]).reshape(w["shape"])


def waypoint_gap(a: dict, b: dict) -> float:
    """Largest distance between two records' waypoints: pointwise for equal shapes, else Hausdorff."""
    x, y = waypoints_of(a).astype(np.float64), waypoints_of(b).astype(np.float64)
    if x.shape == y.shape:
        return float(np.linalg.norm(x - y, axis=-1).max()) if len(x) else 0.0
    near = lambda p, q: max(float(np.linalg.norm(q - c, axis=-1).min()) for c in p)  # noqa: E731
    return max(near(x, y), near(y, x))


FIELDS = ("error", "waypoints_sha256", "success", "status", "samples", "iterations")


def compare(result: dict, reference: dict) -> int:
    """Print the differences of ``result`` from ``reference``; the number of differing queries
    (a query set that differs counts all its section's queries)."""
    total = 0
    for name, section in result["sections"].items():
        mine, theirs = section["records"], reference["sections"].get(name)
        if theirs is None:
            print(f"{name}: not in the reference")
            continue
        if [r["query"] for r in mine] != [r["query"] for r in theirs["records"]]:
            print(f"{name}: the queries differ from the reference's: not comparable")
            total += len(mine)
            continue
        differ = [i for i, (a, b) in enumerate(zip(mine, theirs["records"]))
                  if any(a.get(f) != b.get(f) for f in FIELDS)]
        gaps = [waypoint_gap(mine[i], theirs["records"][i]) for i in differ
                if "waypoints" in mine[i] and "waypoints" in theirs["records"][i]]
        fields = sorted({f for i in differ for f in FIELDS if mine[i].get(f) != theirs["records"][i].get(f)})
        print(f"{name}: {len(differ)} of {len(mine)} plans differ"
              + (f" (fields {fields}; largest waypoint difference {max(gaps, default=0.0):.3g}; "
                 f"first queries {differ[:8]})" if differ else " (bit for bit the same)"))
        total += len(differ)
    return total


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sections", nargs="+", choices=SECTIONS, default=list(SECTIONS))
    parser.add_argument("--reference", help="a result file to compare against (exit 1 when a plan differs)")
    parser.add_argument("--out", default=os.path.join(ROOT, "runs", "compare_plans", "result.json"))
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads (default 1)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    result = {"git_describe": git("describe", "--always", "--dirty"), "torchsgfp_tree": git("rev-parse", "HEAD:torchsgfp"),
              "torchsgfp_changed": git("status", "--porcelain", "torchsgfp") not in ("", "unknown"),
              "torch": torch.__version__, "threads": args.threads}  # before planning: what the plans came from
    sections = {}
    for name in args.sections:
        t0, c0 = time.perf_counter(), time.process_time()
        records = globals()[name]()
        sections[name] = {"wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0, "records": records}
        print(f"{name}: {len(records)} plans in {sections[name]['wall_s']:.1f} s "
              f"({sections[name]['cpu_s']:.1f} s CPU)", flush=True)
    result["sections"] = sections
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out, "w") as fh:
        json.dump(result, fh, indent=1)
    print(f"wrote {args.out}")
    if args.reference:
        with open(args.reference) as fh:
            reference = json.load(fh)
        print(f"against {args.reference} (at {reference['git_describe']}):")
        sys.exit(1 if compare(result, reference) else 0)


if __name__ == "__main__":
    main()
