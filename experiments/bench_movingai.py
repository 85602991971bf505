"""MovingAI grid benchmark: plan the bundled maps' scenarios for a point robot.

    python -m experiments.bench_movingai [--maps ...] [--per-bucket N ...] [--bucket-stride K ...] [--pairs P]
                                         [--resolution R] [--options JSON]

Maps: the repository's ``data/movingai/*.map``, read with cells of ``--resolution`` metres (default
the reader's, 0.1 m: :func:`torchsgfp.maps.movingai.read_movingai_map`), so that plan()'s metric
defaults apply as on any metric map. ``arena`` and ``maze512-32-9`` come with scenario files: every
``bucket-stride``-th bucket is kept and ``per-bucket`` of its scenarios are drawn (seeded).
``room-64-64-8`` and ``warehouse-10-20-10-2-1`` (one-cell doors and aisles) have none: ``--pairs``
random connected pairs (:func:`torchsgfp.sample_queries`, ``connected=True``, seeded) are moved to
their cells' centres, and their optimal octile length (8-connected moves, 1 straight and sqrt(2)
diagonal, no cutting of a blocked cell's corner, as MovingAI defines it) is computed here by
Dijkstra over the map's free cells (:func:`octile_lengths`, written apart from the planner's own
route search). Each query is planned by :func:`torchsgfp.plan` for a
:class:`~torchsgfp.robots.PointRobot` from the start cell's centre to the goal cell's centre, in
batches of ``--batch`` queries. The figures are the success rate (the planner's own safety
decision: every cell is a closed square) and the ratio of our path length to the optimal octile
length (a continuous path may cut across cells, so it can be shorter), per map and over all.
Targets: success >= 95%, median ratio <= 1.05.

plan()'s defaults keep a searched route 0.3 m off the walls where it can (``route_clearance``), give
a route longer than ``feature_reach`` (24 m) ``2^s`` times the 64 time features and ``smoothness / 4^s``;
``--options`` overrides them (the README gives the figures of both). A subset while developing:
``--maps maze512-32-9 --per-bucket 1 --bucket-stride 80`` (11 maze scenarios, routes 0 to 320 m).

Writes ``runs/bench_movingai/result.json``.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import time

import numpy as np
import torch
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from experiments.common import data_file, output_dir, run_info, write_json  # noqa: E402

import torchsgfp  # noqa: E402
from torchsgfp.maps.movingai import RESOLUTION, read_movingai_map, read_scenarios  # noqa: E402
from torchsgfp.optim import RobbinsMonro  # noqa: E402
from torchsgfp.robots import PointRobot  # noqa: E402

MAPS = ("arena", "maze512-32-9", "room-64-64-8", "warehouse-10-20-10-2-1")
PICKS = {"arena": (10, 1), "maze512-32-9": (1, 20)}  # default (per bucket, bucket stride) of the maps with scenarios


def pick(scenarios, per_bucket: int, stride: int, generator: torch.Generator) -> torch.Tensor:
    """Indices of ``per_bucket`` scenarios (drawn without replacement) of every ``stride``-th bucket."""
    chosen = []
    for bucket in torch.unique(scenarios.bucket)[::stride]:
        rows = torch.nonzero(scenarios.bucket == bucket).flatten()
        chosen.append(rows[torch.randperm(len(rows), generator=generator)[:per_bucket]].sort().values)
    return torch.cat(chosen)


def plan_options(text: str | None) -> dict:
    """plan() options from a JSON object (none: plan()'s defaults); ``"eta0"`` becomes
    ``lr=RobbinsMonro(eta0, tau=50, kappa=0.6)``."""
    options = json.loads(text) if text else {}
    if "eta0" in options:
        options["lr"] = RobbinsMonro(options.pop("eta0"), tau=50.0, kappa=0.6)
    return options


def octile_lengths(blocked: np.ndarray, start: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """Optimal octile lengths (cells) between cells ``start, goal (N, 2)`` (``x, y``) of a map whose
    ``blocked (H, W)`` bool cells are indexed ``[y, x]``: Dijkstra over 8-connected moves between free
    cells, straight 1, diagonal sqrt(2) only where both cells beside it are free. inf: no route."""
    h, w = blocked.shape
    free = ~blocked
    index = -np.ones((h, w), dtype=np.int64)
    index[free] = np.arange(int(free.sum()))
    rows, cols, weights = [], [], []
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            if dx == dy == 0:
                continue
            y, x = np.nonzero(free)
            ty, tx = y + dy, x + dx
            ok = (ty >= 0) & (ty < h) & (tx >= 0) & (tx < w)
            y, x, ty, tx = y[ok], x[ok], ty[ok], tx[ok]
            ok = free[ty, tx] & free[y, tx] & free[ty, x]  # no corner cutting (trivial for straight moves)
            rows.append(index[y[ok], x[ok]])
            cols.append(index[ty[ok], tx[ok]])
            weights.append(np.full(int(ok.sum()), np.hypot(dx, dy)))
    n = int(free.sum())
    graph = csr_matrix((np.concatenate(weights), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n))
    sources, inverse = np.unique(index[start[:, 1], start[:, 0]], return_inverse=True)
    dist = dijkstra(graph, indices=sources)
    return dist[inverse.reshape(-1), index[goal[:, 1], goal[:, 0]]]


def random_pairs(grid, count: int, resolution: float, seed: int):
    """``count`` random connected pairs of free cells of ``grid`` (a MovingAI map read at ``resolution``):
    world positions of their centres ``(count, 2)`` each, and their optimal octile lengths, metres."""
    start, goal = torchsgfp.sample_queries(grid, count, PointRobot(2), generator=torch.Generator().manual_seed(seed),
                                           connected=True)
    cells = [torch.floor(p / resolution).long() for p in (start, goal)]  # a sampled point's cell is free
    optimal = octile_lengths(grid.grid.numpy() > 0.5, cells[0].numpy(), cells[1].numpy()) * resolution
    return (cells[0].double() + 0.5) * resolution, (cells[1].double() + 0.5) * resolution, torch.from_numpy(optimal)


def bench_map(name: str, per_bucket: int, stride: int, pairs: int, batch: int, resolution: float, options: dict,
              seed: int) -> dict:
    """Plan the picked scenarios (or random pairs) of map ``name``; lengths in cells, per query and summed up."""
    grid = read_movingai_map(data_file("movingai", f"{name}.map"), resolution)
    scen = data_file("movingai", f"{name}.map.scen")
    if os.path.isfile(scen):
        scenarios = read_scenarios(scen, resolution)
        rows = pick(scenarios, per_bucket, stride, torch.Generator().manual_seed(seed))
        start, goal, optimal, buckets = scenarios.start, scenarios.goal, scenarios.optimal, scenarios.bucket
        source = {"scenarios_in_file": len(scenarios), "buckets_in_file": int(torch.unique(scenarios.bucket).numel())}
    else:
        start, goal, optimal = random_pairs(grid, pairs, resolution, seed)
        rows, buckets = torch.arange(pairs), torch.full((pairs,), -1)
        source = {"random_connected_pairs": pairs, "unreachable_octile": int(torch.isinf(optimal).sum())}
    robot = PointRobot(2)
    records = []
    for part in rows.split(batch):
        t0 = time.perf_counter()
        result = torchsgfp.plan(grid, start[part], goal[part], robot, seed=seed, **options)
        wall = time.perf_counter() - t0
        for k, i in enumerate(part.tolist()):
            best = float(optimal[i]) / resolution  # cells
            length = float(result.length[k]) / resolution
            records.append({"scenario": i, "bucket": int(buckets[i]), "optimal": best,
                            "start": start[i].tolist(), "goal": goal[i].tolist(),
                            "success": bool(result.success[k]), "length": length,
                            "ratio": length / best if 0 < best < float("inf") else None,
                            "max_occupancy": float(result.max_occupancy[k]), "reason": result.reason[k],
                            "batch_time_s": wall, "batch_size": len(part)})
        done = sum(r["success"] for r in records)
        print(f"{name}: {len(records)}/{len(rows)} planned, {done} safe, last batch {wall:.1f} s", flush=True)
    return {"map": name, "cells": list(grid.grid.shape[::-1]), **source, "planned": len(records),
            **summary(records), "records": records}


def summary(records: list[dict]) -> dict:
    """Success rate and the ratio of length to optimal over the safe plans (median, mean, max)."""
    ratios = [r["ratio"] for r in records if r["success"] and r["ratio"] is not None]
    return {"success_rate": sum(r["success"] for r in records) / len(records),
            "median_ratio": statistics.median(ratios) if ratios else None,
            "mean_ratio": statistics.fmean(ratios) if ratios else None,
            "max_ratio": max(ratios) if ratios else None,
            "time_s": sum(r["batch_time_s"] / r["batch_size"] for r in records)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--maps", nargs="+", default=list(MAPS), choices=MAPS)
    parser.add_argument("--per-bucket", type=int, nargs="+",
                        help="scenarios drawn per bucket, one number or one per map (default arena 10: all of it, "
                             "maze 1)")
    parser.add_argument("--bucket-stride", type=int, nargs="+",
                        help="keep every k-th bucket, one k per map in --maps order (default arena 1, maze 20)")
    parser.add_argument("--pairs", type=int, default=40,
                        help="random connected pairs on a map without a scenario file (default 40)")
    parser.add_argument("--batch", type=int, default=16, help="queries per plan() call (default 16)")
    parser.add_argument("--resolution", type=float, default=RESOLUTION,
                        help=f"metres per cell (default {RESOLUTION}, the reader's)")
    parser.add_argument("--options", help="plan() options as JSON over the grid options, e.g. "
                                          "'{\"smoothness\": 1e-5}' (\"eta0\": first step size)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--out", help="output folder (default runs/bench_movingai/)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    strides, counts = ([PICKS.get(name, (1, 1))[i] for name in args.maps] if v is None else v * len(args.maps) if len(v) == 1
                       else v for i, v in ((1, args.bucket_stride), (0, args.per_bucket)))
    if len(strides) != len(args.maps) or len(counts) != len(args.maps):
        parser.error("give one --bucket-stride and --per-bucket, or one per map")
    options = plan_options(args.options)
    maps = [bench_map(name, n, k, args.pairs, args.batch, args.resolution, options, args.seed)
            for name, n, k in zip(args.maps, counts, strides)]
    everything = [r for m in maps for r in m["records"]]
    out = {"run": run_info(args), "robot": "PointRobot(2)", "p_safe": 0.45, "resolution": args.resolution,
           "options": {k: repr(v) if isinstance(v, RobbinsMonro) else v for k, v in options.items()},
           "targets": {"success_rate": 0.95, "median_ratio": 1.05}, "total": summary(everything),
           "maps": {m["map"]: m for m in maps}}
    folder = output_dir(args.out, "bench_movingai")
    write_json(os.path.join(folder, "result.json"), out)
    for m in maps + [{"map": "both", **out["total"], "planned": len(everything)}]:
        print(f"{m['map']:>14}: {m['planned']} scenarios, success {m['success_rate']:.3f}, median ratio "
              f"{m['median_ratio'] if m['median_ratio'] is None else round(m['median_ratio'], 4)}")
    print(f"wrote {os.path.join(folder, 'result.json')}")


if __name__ == "__main__":
    main()
