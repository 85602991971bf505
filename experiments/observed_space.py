"""Plans through space no beam reached: before (``unknown="free"``) and after (the default) observed space.

For each log (``--logs``; the bundled Intel lab and the repository's ``data/carmen`` logs), ``--n``
random pairs are drawn the old way (``sample_queries`` on the Hilbert map alone, connected on its
route grid: what the planner saw before) and planned in one batch with ``unknown="free"`` (the old
verdict) and with the default (the verdict reads unobserved space as unknown). A third batch draws
pairs the new way (``sample_queries`` on the map as loaded: observed and connected) and plans them
with the default. Each safe path is judged on its own, apart from the planner: densified to 1 cm,
it passes through unobserved space where the robot's disc meets a cell of the log's observed-space
grid (its cells as squares) that no beam passed through or ended in.

Run from the repository root: ``python -m experiments.observed_space [--n 24] [--logs intel aces freiburg-079]``;
writes ``experiments/observed_space.json``.
"""
from __future__ import annotations

import argparse
import json
import os
import time

import torch

import torchsgfp
from torchsgfp.check import densify
from torchsgfp.maps import intel_log
from torchsgfp.robots import DiscRobot

DATA = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "data", "carmen")
LOGS = {"intel": intel_log(), "aces": os.path.join(DATA, "aces-corrected.log.gz"),
        "freiburg-079": os.path.join(DATA, "freiburg-079-corrected.log.gz")}
RADIUS = 0.2


def unobserved_length(grid: torchsgfp.OccupancyGrid, waypoints: torch.Tensor) -> float:
    """Metres of the path ``waypoints (K, 2)`` (densified to 1 cm) along which the robot's disc meets
    an unobserved cell of ``grid`` (0.5; cells as squares, off the grid unobserved)."""
    dense = densify(waypoints[None].double(), DiscRobot(RADIUS).double(), 0.01)[0]
    dense = dense[: int(torchsgfp.check.distinct_length(dense[None])[0])]
    cell, origin = grid.resolution, grid.origin.double()
    unseen = grid.grid > 0.25  # (H, W)
    reach = int(RADIUS / cell) + 2
    k = torch.arange(-reach, reach + 1)
    offsets = torch.stack(torch.meshgrid(k, k, indexing="ij"), -1).reshape(-1, 2)
    bad = torch.zeros(len(dense), dtype=torch.bool)
    for rows in torch.arange(len(dense)).split(4096):
        p = dense[rows]
        ij = torch.floor((p - origin) / cell).long()[:, None] + offsets  # (n, C, 2) cells near each point
        lo = origin + ij.double() * cell
        gap = torch.maximum(lo - p[:, None], p[:, None] - (lo + cell)).clamp(min=0).norm(dim=-1)
        inside = ((ij >= 0) & (ij < torch.tensor([unseen.shape[1], unseen.shape[0]]))).all(-1)
        value = torch.where(inside, unseen[ij[..., 1].clamp(0, unseen.shape[0] - 1),
                                           ij[..., 0].clamp(0, unseen.shape[1] - 1)], True)
        bad[rows] = ((gap < RADIUS) & value).any(-1)
    step = (dense[1:] - dense[:-1]).norm(dim=-1)
    return float((step * (bad[1:] | bad[:-1])).sum())


def batch(m, start, goal, seed: int, **options) -> dict:
    t0 = time.perf_counter()
    r = torchsgfp.plan(m, start, goal, seed=seed, **options)
    return {"result": r, "wall_s": time.perf_counter() - t0}


def judge(grid, run: dict) -> dict:
    r = run["result"]
    unseen = [unobserved_length(grid, w) for w, ok in zip(r.waypoints, r.success.tolist()) if ok]
    length = [float(r.length[b]) for b, ok in enumerate(r.success.tolist()) if ok]
    through = [u for u in unseen if u > 0]
    return {"successes": int(r.success.sum()), "queries": len(r.success),
            "successes_through_unobserved": len(through),
            "unobserved_m": [round(u, 3) for u in through],
            "unobserved_share": [round(u / l, 3) for u, l in zip(unseen, length) if u > 0],
            "failures": [why[:160] for why, ok in zip(r.reason, r.success.tolist()) if not ok],
            "wall_s": round(run["wall_s"], 1)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=24)
    ap.add_argument("--logs", nargs="+", default=list(LOGS), choices=list(LOGS))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=os.path.join(os.path.dirname(os.path.abspath(__file__)), "observed_space.json"))
    args = ap.parse_args()
    out = {"n": args.n, "seed": args.seed, "robot_radius_m": RADIUS, "machine": "shared CPU (times indicative only)"}
    for log in args.logs:
        m = torchsgfp.load_map(LOGS[log] if log != "intel" else None)
        grid = m.observed
        row = out[log] = {"observed_m2": float((grid.grid < 0.25).sum()) * grid.resolution ** 2,
                          "observed_cell_m": grid.resolution}
        gen = torch.Generator().manual_seed(args.seed)
        start, goal = torchsgfp.sample_queries(m.hilbert, args.n, generator=gen, connected=True)
        row["old_pairs"] = {"before (unknown='free')": judge(grid, batch(m, start, goal, args.seed, unknown="free")),
                            "after (default)": judge(grid, batch(m, start, goal, args.seed))}
        gen = torch.Generator().manual_seed(args.seed)
        start, goal = torchsgfp.sample_queries(m, args.n, generator=gen)
        row["new_pairs (observed, connected), after"] = judge(grid, batch(m, start, goal, args.seed))
        print(log, json.dumps(row), flush=True)
    with open(args.out, "w") as fh:
        json.dump(out, fh, indent=1)


if __name__ == "__main__":
    main()
