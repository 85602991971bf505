"""Hilbert maps of real and campus-scale logs: held-out AUC, training time, peak memory, storage.

    python -m experiments.bench_maps [--logs intel aces freiburg campus] [--out DIR]

For each log, under the protocol of the original Hilbert-map work (10% of the scans held out in
blocks of 40 consecutive scans; ROC AUC on the hit and free points of the held-out scans, labelled
as the training scans are: :func:`torchsgfp.maps.training_points` with its defaults), with the
default map (:class:`torchsgfp.HilbertMap`). Each log runs in a fresh process, so its peak
resident memory is its own (after the fit, and after the coarse grid too). ``campus`` is a 300 x 300 m world driven and scanned by
:func:`torchsgfp.maps.datasets.write_campus_log` (written once under the output folder). The fit is
timed in wall and in CPU seconds (on a shared machine the CPU time is the quiet machine's wall time
at the same thread count, to within memory contention), with the load average when it ends; so is
the planner's coarse grid of the trained map (:func:`torchsgfp.offset.coarse_grid` for the CLI's
default 0.2 m disc at ``p_safe`` 0.45 on 0.1 m cells: raster, inflation and pooling).
Writes ``<out>/result.json`` (default ``runs/bench_maps``).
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
from experiments.common import data_file, output_dir, write_json

from torchsgfp.maps import HilbertMap, read_carmen, training_points
from torchsgfp.maps.datasets import intel_log, write_campus_log
from torchsgfp.maps.evaluation import roc_auc, scan_block_split
from torchsgfp.offset import coarse_grid

GRID = {"radius": 0.2, "p_block": 0.45, "cell": 0.1}  # the CLI's default disc, p_safe and plan()'s 2D grid_cell
LOGS = {"intel": lambda out: intel_log(),
        "aces": lambda out: data_file("carmen", "aces-corrected.log.gz"),
        "freiburg": lambda out: data_file("carmen", "freiburg-079-corrected.log.gz"),
        "campus": lambda out: campus_log(out)}


def campus_log(out: str) -> str:
    path = os.path.join(out, "campus.log.gz")
    if not os.path.isfile(path):
        write_campus_log(path + ".tmp.gz")
        os.replace(path + ".tmp.gz", path)
    return path


def one(path: str, seed: int = 0) -> dict:
    """Train and score one log (in this process)."""
    gen = torch.Generator().manual_seed(seed)
    t0 = time.perf_counter()
    scans = read_carmen(path)
    train, test = scan_block_split(scans, 0.1, 40, gen)
    points, labels = training_points(train, generator=gen)
    test_points, test_labels = training_points(test, generator=gen)
    t1, c1 = time.perf_counter(), time.process_time()
    m = HilbertMap().fit(points, labels, generator=torch.Generator().manual_seed(seed))
    t2, c2 = time.perf_counter(), time.process_time()
    fit_peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    with torch.no_grad():
        scores = torch.cat([m(c.float()) for c in test_points.split(1 << 20)])
    t3, c3 = time.perf_counter(), time.process_time()
    grid = coarse_grid(m, GRID["radius"], GRID["p_block"], GRID["cell"])
    t4, c4 = time.perf_counter(), time.process_time()
    extent = m.extent[1] - m.extent[0]
    return {"log": os.path.basename(path), "scans": scans.num_scans, "beams": len(scans.range),
            "usable_range_m": scans.usable_range, "train_points": len(points), "test_points": len(test_points),
            "auc": roc_auc(scores, test_labels), "read_and_label_s": t1 - t0, "fit_s": t2 - t1, "fit_cpu_s": c2 - c1,
            "features": m.features.num_features, "box_m": extent.tolist(),
            "box_cells": int((extent / m.resolution + 1).prod()),
            "peak_rss_mb": fit_peak, "peak_rss_with_grid_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
            "coarse_grid_s": t4 - t3, "coarse_grid_cpu_s": c4 - c3, "coarse_grid_cells": list(grid.blocked.shape),
            "load_average_1min": os.getloadavg()[0],
            "threads": torch.get_num_threads()}


def bench_logs(names=("intel", "aces", "freiburg", "campus"), out: str | None = None, timeout: float = 3600) -> dict:
    """:func:`one` for each named log, each in its own process; a log that fails or times out
    records why."""
    out = output_dir(out, "bench_maps")
    results = {}
    for name in names:
        path = LOGS[name](out)
        try:
            done = subprocess.run([sys.executable, "-m", __spec__.name, "--one", path], capture_output=True,
                                  text=True, timeout=timeout, check=True)
            results[name] = json.loads(done.stdout.strip().splitlines()[-1])
        except (subprocess.SubprocessError, ValueError, IndexError) as exc:
            results[name] = {"error": str(exc)[-500:]}
        r = results[name]
        print(f"{name}: " + (f"AUC {r['auc']:.4f}, fit {r['fit_s']:.1f} s ({r['fit_cpu_s']:.1f} s CPU), "
                             f"coarse grid {r['coarse_grid_s']:.1f} s ({r['coarse_grid_cpu_s']:.1f} s CPU), "
                             f"{r['features']} features "
                             f"({r['box_cells']} cells in the box), peak {r['peak_rss_mb']:.0f} MB"
                             if "auc" in r else r["error"]), flush=True)
    return results


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--logs", nargs="+", default=list(LOGS), choices=list(LOGS))
    parser.add_argument("--out", default=None)
    parser.add_argument("--one", default=None, help=argparse.SUPPRESS)  # internal: one log, JSON on stdout
    args = parser.parse_args()
    if args.one:
        print(json.dumps(one(args.one)))
        return
    result = bench_logs(args.logs, args.out)
    path = os.path.join(output_dir(args.out, "bench_maps"), "result.json")
    write_json(path, result)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
