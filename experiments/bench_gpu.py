"""Batched planning on any device: per-query time, success and peak memory for batches of Intel queries.

    python -m experiments.bench_gpu --device cpu --batches 1 64 1024 4096 --singles 16
    python -m experiments.bench_gpu --device cuda --batches 1 64 1024 4096 --singles 16

Queries are random pairs of the Intel log's robot poses (positions where a 0.2 m disc reads at most
0.3; the robot drove between any two of them), drawn with a fixed seed. ``--singles N`` plans the first
``N`` queries one call each, in the same run, as the reference for the per-query time of a batch.
Every batch size runs in a fresh subprocess, so its peak memory is its own: CUDA's
``max_memory_allocated`` on a GPU, the process's peak resident memory on a CPU. The map is built
(or read from the cache) once in the parent. Writes ``bench_gpu.json`` under ``--out``.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time

import torch

import torchsgfp
from torchsgfp.maps.datasets import intel_log

from experiments.common import output_dir, write_json  # noqa: E402


def intel_queries(occupancy_map, n: int, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """``n`` random start/goal pairs of distinct log poses, ``(n, 2)`` each (repeats allowed past 450)."""
    scans = torchsgfp.read_carmen(intel_log())
    poses = scans.origin[torch.unique_consecutive(scans.scan, return_counts=True)[1].cumsum(0) - 1].float()
    robot = torchsgfp.DiscRobot(0.2)
    with torch.no_grad():
        poses = poses[occupancy_map.occupancy(robot(poses)).amax(-1) <= 0.3]
    gen = torch.Generator().manual_seed(seed)
    first = torch.randint(len(poses), (n,), generator=gen)
    second = (first + 1 + torch.randint(len(poses) - 1, (n,), generator=gen)) % len(poses)
    return poses[first], poses[second]


def run_one(batch: int, device: str, singles: int, seed: int, compile_map: bool) -> dict:
    """Plan one batch (and the single-query reference) in this process; returns its figures."""
    torch.manual_seed(0)
    occupancy_map = torchsgfp.load_map().to(device)
    start, goal = intel_queries(occupancy_map, batch, seed)
    start, goal = start.to(device), goal.to(device)
    options = {"seed": seed, "compile": compile_map}
    torchsgfp.plan(occupancy_map, start[:2], goal[:2], **options)  # warm-up: caches, coarse grid, compiling
    sync = torch.cuda.synchronize if device.startswith("cuda") else (lambda: None)
    out = {"batch": batch, "device": device, "compile": compile_map}
    if singles:
        sync()
        t0 = time.perf_counter()
        alone = [torchsgfp.plan(occupancy_map, start[i], goal[i], **options) for i in range(min(singles, batch))]
        sync()
        out["single_query_s"] = (time.perf_counter() - t0) / len(alone)
        out["single_success_rate"] = sum(bool(r.success[0]) for r in alone) / len(alone)
    if device.startswith("cuda"):
        torch.cuda.reset_peak_memory_stats()
    sync()
    t0 = time.perf_counter()
    result = torchsgfp.plan(occupancy_map, start, goal, **options)
    sync()
    wall = time.perf_counter() - t0
    out.update({
        "time_s": wall, "per_query_s": wall / batch, "success_rate": float(result.success.float().mean()),
        "successes": int(result.success.sum()), "iterations_max": int(result.iterations.max()),
        "iterations_median": float(result.iterations.float().median()),
        "failure_statuses": sorted({result.status_name(b) for b in range(batch) if not bool(result.success[b])}),
        "timings": result.timings,
    })
    if "single_query_s" in out:
        out["batch_over_single"] = out["per_query_s"] / out["single_query_s"]
    if device.startswith("cuda"):
        out["peak_memory_gb"] = torch.cuda.max_memory_allocated() / 1e9
        out["gpu"] = torch.cuda.get_device_name()
    else:
        out["peak_memory_gb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6  # kB on Linux
    return out


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--batches", type=int, nargs="+", default=[1, 64, 1024, 4096])
    parser.add_argument("--singles", type=int, default=16, help="single-query calls measured as the reference")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--compile", action="store_true", help="plan(compile=True): the compiled map query")
    parser.add_argument("--out", default=None, help="output folder (default runs/bench_gpu)")
    parser.add_argument("--one", type=int, default=None, help=argparse.SUPPRESS)  # a child process
    args = parser.parse_args(argv)
    if args.one is not None:
        print(json.dumps(run_one(args.one, args.device, args.singles, args.seed, args.compile)))
        return {}
    torchsgfp.load_map()  # build the cached map once, before the children read it
    rows = []
    for batch in args.batches:
        cmd = [sys.executable, "-m", __spec__.name, "--one", str(batch), "--device", args.device,
               "--singles", str(args.singles), "--seed", str(args.seed)] + (["--compile"] if args.compile else [])
        done = subprocess.run(cmd, capture_output=True, text=True, check=True)
        rows.append(json.loads(done.stdout.strip().splitlines()[-1]))
        r = rows[-1]
        ratio = f", {r['batch_over_single']:.3f}x single" if "batch_over_single" in r else ""
        print(f"B={batch:5d} on {args.device}: {r['time_s']:.2f} s, {1000 * r['per_query_s']:.1f} ms/query{ratio}, "
              f"{r['successes']}/{batch} safe, peak {r['peak_memory_gb']:.2f} GB")
    data = {"command": " ".join([os.path.basename(sys.executable), *sys.argv]), "torch": torch.__version__,
            "threads": torch.get_num_threads(), "rows": rows}
    write_json(os.path.join(output_dir(args.out, "bench_gpu"), "bench_gpu.json"), data)
    return data


if __name__ == "__main__":
    main()
