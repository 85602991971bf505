"""Where a Hilbert map's fit and coarse grid spend their time, on one log (the campus by default).

    OMP_NUM_THREADS=1 python -m experiments.profile_map_fit [--log PATH] [--out DIR] [--top 25]

Labels the log as :mod:`bench_maps` does (the same held-out split and seed), then runs
:meth:`torchsgfp.HilbertMap.fit` and :func:`torchsgfp.offset.coarse_grid` (bench_maps' disc) under
:mod:`cProfile` and prints each one's CPU time and the functions with the most time of their own.
``--log`` defaults to bench_maps' simulated campus log, written under ``--out`` (default
``runs/bench_maps``) if it is not there yet.
"""
from __future__ import annotations

import argparse
import cProfile
import pstats
import time

import torch
from experiments.bench_maps import GRID, campus_log
from experiments.common import output_dir

from torchsgfp.maps import HilbertMap, read_carmen, training_points
from torchsgfp.maps.evaluation import scan_block_split
from torchsgfp.offset import coarse_grid


def profiled(label: str, call, top: int):
    """``call()`` under cProfile; prints its CPU time and the ``top`` functions by own time."""
    profile = cProfile.Profile(time.process_time)
    c0 = time.process_time()
    result = profile.runcall(call)
    print(f"== {label}: {time.process_time() - c0:.2f} s CPU (profiled)")
    pstats.Stats(profile).sort_stats("tottime").print_stats(top)
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--log", default=None)
    parser.add_argument("--out", default=None)
    parser.add_argument("--top", type=int, default=25)
    args = parser.parse_args()
    path = args.log or campus_log(output_dir(args.out, "bench_maps"))
    gen = torch.Generator().manual_seed(0)
    train, _ = scan_block_split(read_carmen(path), 0.1, 40, gen)
    points, labels = training_points(train, generator=gen)
    print(f"{path}: {len(points)} training points")
    m = profiled("fit", lambda: HilbertMap().fit(points, labels, generator=torch.Generator().manual_seed(0)), args.top)
    profiled("coarse grid", lambda: coarse_grid(m, GRID["radius"], GRID["p_block"], GRID["cell"]), args.top)


if __name__ == "__main__":
    main()
