"""OctoMaps planned on as the user gave them: the verdict's grid, and random queries judged by voxels.

    python -m experiments.octomap_verdict [--pairs 24] [--seed 0] [--maps geb079 fr_078_tidyup]
                                          [--out runs/octomap_verdict]

For each OctoMap of ``data/octomap``: the time to read the file and to build the verdict's grid
(``OccupancyGrid.from_octomap`` at the map's own resolution, pruned leaves expanded), the grid's
cells and bytes; then ``--pairs`` random connected queries (``torchsgfp.sample_queries(...,
connected=True)``, ``torch.Generator(--seed)``) for the 0.2 m ball that ``torchsgfp plan`` uses on
3D maps, each planned with ``torchsgfp.plan``'s defaults on ``torchsgfp.load_map(file)``.

Every reported success is judged apart from the planner: the path is cut into steps of at most 1 cm,
and at each point every voxel of the OctoMap (side ``res``; a pruned leaf stands for its voxels)
whose cube meets the ball is looked up among the leaves: a voxel that is occupied, or that no leaf
covers (unknown), within the ball by more than 1e-9 m is a violation. Writes ``result.json`` under
``--out``. Wall times on a shared machine.
"""
from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import numpy as np
import torch

import torchsgfp
from torchsgfp.maps import OccupancyGrid
from torchsgfp.maps.octomap import OctoMapData, read_octomap
from torchsgfp.robots import SphereRobot

ROOT = Path(__file__).resolve().parents[1]
RADIUS = 0.2  # m, the CLI's default ball on a 3D map
STEP = 0.01  # m, the judge's path step
FREE, OCCUPIED, UNKNOWN = 0, 1, 2


class VoxelJudge:
    """The OctoMap's leaves expanded to voxels, looked up by integer key."""

    def __init__(self, data: OctoMapData):
        self.res = data.resolution
        side = np.rint(data.sizes.numpy() / self.res).astype(np.int64)
        corner = np.rint((data.centres.numpy() - data.sizes.numpy()[:, None] / 2) / self.res).astype(np.int64)
        keys, states = [], []
        for s in np.unique(side):
            rows = side == s
            offsets = np.stack(np.meshgrid(*[np.arange(s)] * 3, indexing="ij"), -1).reshape(-1, 3)
            keys.append((corner[rows][:, None] + offsets).reshape(-1, 3))
            states.append(np.repeat(data.occupied.numpy()[rows].astype(np.int8), len(offsets)))
        keys, states = np.concatenate(keys), np.concatenate(states)
        self.low = keys.min(0) - 64
        self.code = self._encode(keys)
        order = np.argsort(self.code)
        self.code, self.state = self.code[order], states[order]

    def _encode(self, keys: np.ndarray) -> np.ndarray:
        k = keys - self.low
        return (k[..., 0] << 42) | (k[..., 1] << 21) | k[..., 2]

    def states(self, keys: np.ndarray) -> np.ndarray:
        code = self._encode(keys)
        at = np.searchsorted(self.code, code).clip(max=len(self.code) - 1)
        return np.where(self.code[at] == code, self.state[at], UNKNOWN)

    def worst(self, points: np.ndarray, radius: float) -> tuple[int, int]:
        """``points (P, 3)`` ball centres -> (points whose ball meets an occupied voxel, ... an unknown one)."""
        reach = int(np.ceil(radius / self.res)) + 1
        offsets = np.stack(np.meshgrid(*[np.arange(-reach, reach + 1)] * 3, indexing="ij"), -1).reshape(-1, 3)
        occupied = unknown = 0
        for p in points:
            keys = np.floor(p / self.res).astype(np.int64) + offsets
            gap = np.linalg.norm(np.clip(np.abs(p - (keys + 0.5) * self.res) - self.res / 2, 0, None), axis=-1)
            state = self.states(keys[gap < radius - 1e-9])
            occupied += bool((state == OCCUPIED).any())
            unknown += bool((state == UNKNOWN).any())
        return occupied, unknown


def dense_points(waypoints: torch.Tensor) -> np.ndarray:
    w = waypoints.detach().double().numpy()
    out = [w[:1]]
    for a, b in zip(w[:-1], w[1:]):
        n = max(1, int(np.ceil(np.linalg.norm(b - a) / STEP)))
        out.append(a + np.arange(1, n + 1)[:, None] / n * (b - a))
    return np.concatenate(out)


def one_map(name: str, pairs: int, seed: int) -> dict:
    path = ROOT / "data" / "octomap" / f"{name}.bt"
    t0 = time.perf_counter()
    data = read_octomap(path)
    t1 = time.perf_counter()
    grid = OccupancyGrid.from_octomap(data)
    t2 = time.perf_counter()
    info = {"leaves": len(data), "occupied_leaves": int(data.occupied.sum()), "resolution_m": data.resolution,
            "read_s": t1 - t0, "grid_build_s": t2 - t1, "grid_cells": list(grid.grid.shape),
            "grid_mb": grid.grid.numel() * grid.grid.element_size() / 1e6,
            "unknown_fraction": float((grid.grid == 0.5).double().mean())}
    m = torchsgfp.load_map(str(path))
    robot = SphereRobot(RADIUS)
    starts, goals = torchsgfp.sample_queries(m, pairs, robot, generator=torch.Generator().manual_seed(seed),
                                             connected=True)
    judge = VoxelJudge(data)
    rows = []
    for a, b in zip(starts, goals):
        t0 = time.perf_counter()
        result = torchsgfp.plan(m, a, b, robot)
        row = {"start": a.tolist(), "goal": b.tolist(), "success": bool(result.success[0]),
               "reason": result.reason[0], "wall_s": time.perf_counter() - t0}
        if row["success"]:
            row["length_m"] = float(result.length[0])
            row["occupied_points"], row["unknown_points"] = judge.worst(dense_points(result.waypoints[0]), RADIUS)
        rows.append(row)
        print(name, {k: v for k, v in row.items() if k not in ("start", "goal")})
    ok = [r for r in rows if r["success"]]
    return {**info, "pairs": pairs, "successes": len(ok),
            "violations_occupied": sum(r["occupied_points"] > 0 for r in ok),
            "violations_unknown": sum(r["unknown_points"] > 0 for r in ok),
            "median_wall_s": statistics.median(r["wall_s"] for r in rows), "queries": rows}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pairs", type=int, default=24)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--maps", nargs="+", default=["geb079", "fr_078_tidyup"])
    ap.add_argument("--out", default=str(ROOT / "runs" / "octomap_verdict"))
    args = ap.parse_args()
    out = {"torch": torch.__version__, "maps": {}}
    for name in args.maps:
        out["maps"][name] = one_map(name, args.pairs, args.seed)
        print(name, {k: v for k, v in out["maps"][name].items() if k != "queries"})
        Path(args.out).mkdir(parents=True, exist_ok=True)
        (Path(args.out) / "result.json").write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
