"""What a new process pays for a map's coarse grid and route graph, with a cold and a warm disk cache.

    python -m experiments.bench_route_cache [--maps intel freiburg] [--repeats 2] [--out DIR]

For each map (trained once into a private cache folder), each repetition runs two fresh processes:
``cold`` (the folder holds only the trained map: the grid is rasterised, its route graph built and
both written) and ``warm`` (the entry the cold one wrote is read). Each process times
:func:`torchsgfp.offset.coarse_grid` for the CLI's default disc (0.2 m, ``p_safe`` 0.45, 0.1 m
cells) and then the route graph of :func:`torchsgfp.offset.grid_route` (built by
:func:`~torchsgfp.offset.free_region`; already there when read);
the record holds those seconds, the free cells and the entry's size on disk. Writes
``result.json`` under ``--out`` (default ``runs/bench_route_cache``).
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time

from experiments.common import data_file, output_dir, write_json

MAPS = {"intel": None, "freiburg": data_file("carmen", "freiburg-079-corrected.log.gz")}


def child(path: str | None) -> dict:
    """One process's first coarse grid and route graph of the map at ``path`` (None: the bundled Intel log)."""
    import torchsgfp
    from torchsgfp import offset

    m = torchsgfp.load_map(path, progress=False)
    t0 = time.perf_counter()
    grid = offset.coarse_grid(m, offset.robot_radius(torchsgfp.DiscRobot(0.2)), 0.45)
    t1 = time.perf_counter()
    offset.free_region(grid, grid.origin[None])  # builds the route graph and its components when not read
    t2 = time.perf_counter()
    return {"grid_s": t1 - t0, "graph_s": t2 - t1, "total_s": t2 - t0, "free_cells": len(grid.graph[1])}


def run(folder: str, path: str | None) -> dict:
    env = {**os.environ, "TORCHSGFP_CACHE": folder}
    done = subprocess.run([sys.executable, "-m", __spec__.name, "--child", path or ""], env=env,
                          capture_output=True, text=True, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--maps", nargs="+", default=list(MAPS), choices=list(MAPS))
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--out", default=None)
    parser.add_argument("--child", default=None, help=argparse.SUPPRESS)  # internal: one process's timings
    args = parser.parse_args()
    if args.child is not None:
        print(json.dumps(child(args.child or None)))
        return
    out = output_dir(args.out, "bench_route_cache")
    import torch

    result = {"torch": torch.__version__, "threads": torch.get_num_threads(), "maps": {}}
    for name in args.maps:
        folder = os.path.join(out, f"cache-{name}")
        os.makedirs(folder, exist_ok=True)
        run(folder, MAPS[name])  # trains the map into the folder once
        rows = []
        for _ in range(args.repeats):
            for f in os.listdir(folder):
                if f.startswith("coarse-"):
                    os.remove(os.path.join(folder, f))
            cold = run(folder, MAPS[name])
            entry = [f for f in os.listdir(folder) if f.startswith("coarse-")]
            warm = run(folder, MAPS[name])
            rows.append({"cold": cold, "warm": warm,
                         "entry_mb": sum(os.path.getsize(os.path.join(folder, f)) for f in entry) / 1e6,
                         "load_average_1min": os.getloadavg()[0]})
            print(f"{name}: cold {cold['total_s']:.2f} s (grid {cold['grid_s']:.2f}, graph {cold['graph_s']:.2f}), "
                  f"warm {warm['total_s']:.2f} s, {cold['free_cells']} free cells, entry {rows[-1]['entry_mb']:.1f} MB",
                  flush=True)
        result["maps"][name] = rows
        shutil.rmtree(folder)
    write_json(os.path.join(out, "result.json"), result)


if __name__ == "__main__":
    main()
