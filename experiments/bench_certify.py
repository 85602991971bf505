"""Cost of footprint certification (torchsgfp.certify) on the Intel map.

Plans the default query (-2.0, -0.5) -> (12.0, -8.0) and a batch of 64 random queries (robot poses
from the log) with the default 0.2 m disc, then times, on the planned waypoints, the certification
alone and the dense check alone (median of ``--reps`` runs each). Also counts the ball bounds
evaluated and the share of the certification's time spent inside ``occupancy_bound``.
Writes runs/bench_certify/result.json.
"""
from __future__ import annotations

import argparse
import os
import statistics
import time

import torch
from experiments.common import output_dir, write_json

import torchsgfp
from torchsgfp.certify import certify_path
from torchsgfp.check import dense_check
from torchsgfp.maps import read_carmen
from torchsgfp.maps.datasets import intel_log

P_SAFE = torchsgfp.P_SAFE


def log_queries(occupancy_map, batch: int, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    """``batch`` random start/goal pairs among the log's robot poses where the disc reads <= 0.3."""
    scans = read_carmen(intel_log())
    poses = scans.origin[torch.unique_consecutive(scans.scan, return_counts=True)[1].cumsum(0) - 1].float()
    with torch.no_grad():
        poses = poses[occupancy_map(torchsgfp.DiscRobot(0.2)(poses)).amax(-1) <= 0.3]
    pick = torch.randperm(len(poses), generator=torch.Generator().manual_seed(seed))[: 2 * batch]
    return poses[pick[:batch]], poses[pick[batch:]]


def timed(fn, reps: int) -> tuple[float, object]:
    times, out = [], None
    for _ in range(reps):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def measure(occupancy_map, waypoints: torch.Tensor, reps: int) -> dict:
    robot = torchsgfp.DiscRobot(0.2)
    spent = [0.0]
    bound = occupancy_map.occupancy_bound

    def counted(centres, radius):
        t0 = time.perf_counter()
        out = bound(centres, radius)
        spent[0] += time.perf_counter() - t0
        return out

    occupancy_map.occupancy_bound = counted
    try:
        cert_s, cert = timed(lambda: certify_path(occupancy_map, robot, waypoints, P_SAFE), reps)
    finally:
        del occupancy_map.occupancy_bound
    check_s, check = timed(lambda: dense_check(occupancy_map, robot, waypoints), reps)
    B = waypoints.shape[0]
    return {"paths": B, "certified": int(cert.certified.sum()), "refuted": int(cert.refuted.sum()),
            "certify_s": cert_s, "certify_ms_per_path": 1e3 * cert_s / B,
            "bound_share_of_certify": spent[0] / reps / cert_s, "bound_evaluations": cert.evaluations,
            "configurations_per_path": cert.configurations, "dense_check_s": check_s,
            "dense_check_max_occupancy": float(check.max_occupancy.max()),
            "largest_certified_bound": float(cert.bound[cert.certified].max()) if cert.certified.any() else None}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", default=None, help="output folder (default runs/bench_certify)")
    parser.add_argument("--reps", type=int, default=5)
    args = parser.parse_args()
    occupancy_map = torchsgfp.load_map()
    with torch.no_grad():
        single = torchsgfp.plan(occupancy_map, (-2.0, -0.5), (12.0, -8.0), seed=0)
        start, goal = log_queries(occupancy_map, 64, seed=0)
        batch = torchsgfp.plan(occupancy_map, start, goal, seed=0)
    result = {"torch": torch.__version__, "threads": torch.get_num_threads(),
              "default_query": measure(occupancy_map, single.waypoints, args.reps),
              "batch_64": measure(occupancy_map, batch.waypoints, args.reps),
              "batch_64_plan_s": batch.time_s, "batch_64_successes": int(batch.success.sum())}
    for key in ("default_query", "batch_64"):
        r = result[key]
        print(f"{key}: certify {r['certify_s'] * 1e3:.0f} ms ({r['certify_ms_per_path']:.1f} ms a path, "
              f"{r['bound_evaluations']} bounds, {100 * r['bound_share_of_certify']:.0f}% in occupancy_bound), "
              f"dense check {r['dense_check_s'] * 1e3:.0f} ms; {r['certified']}/{r['paths']} certified")
    path = os.path.join(output_dir(args.out, "bench_certify"), "result.json")
    write_json(path, result)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
