"""Online Hilbert map on the Intel log: stream the training scans one at a time, score as in bench_core.

The held-out-scan protocol of ``bench_core.py`` (10 % of the scans held out in blocks of 40, ROC
AUC on their hit and free points). The batch map is :class:`HilbertMap`'s default fit on all the
training points; the online map is a :class:`BayesianHilbertMap` fed the training scans in log
order, one :meth:`~BayesianHilbertMap.update_scan` each, timed per scan (labelling included).

    python -m experiments.bench_online [--out DIR]
    python -m experiments.bench_online --replan 3 [--out DIR]

``--replan N`` measures warm replanning instead: the first ``N`` Intel pairs of
``explore.py`` driven closed loop, routes and driving on the online map's mean (the 0.2 m disc,
a replan every 0.1 s of simulated time), and every replan's CPU and wall time (its time budgets
included), with each episode's reach and collisions.
Writes ``DIR/result.json`` (default ``runs/bench_online``, or ``runs/bench_online_replan``).
"""
from __future__ import annotations

import argparse
import os
import statistics
import time

import torch

from experiments.common import git_state, output_dir, write_json
from torchsgfp.maps import HilbertMap, intel_log, read_carmen, training_points
from torchsgfp.maps.bayesian import BayesianHilbertMap
from torchsgfp.maps.evaluation import roc_auc, scan_block_split


def stream(scans, seed: int, **options) -> tuple[BayesianHilbertMap, list[float], list[float]]:
    """Feed ``scans`` one scan at a time into a new map; returns it and the wall and CPU seconds per scan."""
    m = BayesianHilbertMap(**options)
    gen = torch.Generator().manual_seed(seed)
    seconds, cpu = [], []
    for s in torch.unique(scans.scan).tolist():
        keep = scans.scan == s
        t0, c0 = time.perf_counter(), time.process_time()
        m.update_scan(scans.origin[keep][0], scans.angle[keep], scans.range[keep], scans.max_range, gen)
        seconds.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return m, seconds, cpu


def replan_rate(pairs: int, seed: int) -> dict:
    """Replans per CPU and per wall second over the first ``pairs`` Intel pairs of ``explore.py``
    (mean mode), with each episode's reach and collisions with the ground truth."""
    from experiments import explore

    _, world, walls, laser, box, chosen, _ = explore.setup("intel", pairs, seed)
    cpu, wall, per_pair = [], [], []
    for p, pair in enumerate(chosen):
        ep = explore.drive(world, walls, laser, box, pair, None, seed + p)
        cpu += ep.latency_cpu
        wall += ep.latency
        per_pair.append({"pair": p, "reached": ep.reached, "reason": ep.reason, "collisions": ep.collisions,
                         "min_clearance_m": ep.min_clearance, "sim_time_s": ep.steps * explore.PERIOD, "replans": ep.replans,
                         "replans_per_cpu_s": len(ep.latency_cpu) / sum(ep.latency_cpu),
                         "replans_per_s": len(ep.latency) / sum(ep.latency)})
        print(f"pair {p}: reached {ep.reached}, {ep.collisions} collisions, {ep.replans}, "
              f"{per_pair[-1]['replans_per_cpu_s']:.1f} replans per CPU s ({per_pair[-1]['replans_per_s']:.1f} per s)",
              flush=True)
    return {"pairs": per_pair, "reached": sum(r["reached"] for r in per_pair), "collisions": sum(r["collisions"] for r in per_pair),
            "replans": len(cpu), "replans_per_cpu_s": len(cpu) / sum(cpu), "replans_per_s": len(wall) / sum(wall),
            "replan_cpu_ms": explore.stats_ms(cpu), "replan_latency_ms": explore.stats_ms(wall)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", default=None)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--replan", type=int, default=0, metavar="N",
                        help="measure warm replanning on the first N Intel pairs of explore.py instead")
    args = parser.parse_args()
    if args.replan:
        out = output_dir(args.out, "bench_online_replan")
        load_start = os.getloadavg()[0]
        result = {"load_average_1min_start": load_start, "torch": torch.__version__, "threads": torch.get_num_threads(), "git": git_state(), **replan_rate(args.replan, args.seed),
                  "load_average_1min": os.getloadavg()[0]}
        print(f"{result['reached']}/{len(result['pairs'])} reached, {result['collisions']} collisions; "
              f"{result['replans_per_cpu_s']:.1f} replans per CPU second ({result['replans_per_s']:.1f} per wall second); "
              f"CPU per replan median {result['replan_cpu_ms']['median']:.1f} ms, p95 {result['replan_cpu_ms']['p95']:.1f} ms "
              f"(load average {result['load_average_1min']:.1f})")
        write_json(f"{out}/result.json", result)
        return
    out = output_dir(args.out, "bench_online")
    gen = torch.Generator().manual_seed(args.seed)
    scans = read_carmen(intel_log())
    train, test = scan_block_split(scans, 0.1, 40, gen)
    test_points, test_labels = training_points(test, generator=gen)
    points, labels = training_points(train, generator=gen)
    t0 = time.perf_counter()
    batch = HilbertMap().fit(points, labels, generator=torch.Generator().manual_seed(args.seed))
    batch_s = time.perf_counter() - t0
    online, seconds, cpu = stream(train, args.seed)
    with torch.no_grad():
        auc_batch = roc_auc(batch(test_points), test_labels)
        auc_online = roc_auc(online(test_points), test_labels)
    beams = torch.unique(train.scan, return_counts=True)[1]
    result = {
        "torch": torch.__version__, "threads": torch.get_num_threads(),
        "train_scans": len(seconds), "beams_per_scan": int(beams.max()), "test_points": len(test_points),
        "auc_batch": auc_batch, "auc_online": auc_online, "auc_gap": auc_batch - auc_online,
        "batch_fit_s": batch_s, "online_total_s": sum(seconds),
        "per_scan_ms": {"median": 1e3 * statistics.median(seconds),
                        "p95": 1e3 * sorted(seconds)[int(0.95 * len(seconds))], "max": 1e3 * max(seconds)},
        "per_scan_cpu_ms": {"median": 1e3 * statistics.median(cpu), "p95": 1e3 * sorted(cpu)[int(0.95 * len(cpu))]},
        "load_average_1min": os.getloadavg()[0],
        "features": online.hilbert.features.num_features,
    }
    print(f"AUC batch {auc_batch:.4f}, online {auc_online:.4f} (gap {auc_batch - auc_online:+.4f}); "
          f"per scan median {result['per_scan_ms']['median']:.2f} ms, p95 {result['per_scan_ms']['p95']:.2f} ms "
          f"(CPU {result['per_scan_cpu_ms']['median']:.2f} ms; load average {result['load_average_1min']:.1f})")
    write_json(f"{out}/result.json", result)


if __name__ == "__main__":
    main()
