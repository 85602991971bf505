"""Where a batch's time goes, against single queries: ``plan()`` on random Intel queries, stage by stage.

    OMP_NUM_THREADS=1 python -m experiments.profile_batch [--batch 256] [--singles 32] [--seed 0]

Plans ``--batch`` random Intel queries (``bench_gpu.intel_queries``) in one call, and the first
``--singles`` of them one call each, reading each call's wall seconds per stage from
``PlanResult.timings``:

* ``validation``: the queries' start and goal checks;
* ``route``: the coarse grid's routes, their smoothing and their fit into the time features;
* ``optimisation``: the optimiser's iterations, convergence tests and restarts (not their checks);
* ``checks``: the dense checks, self-collision sweeps and footprint certificates, in the loop and
  in ``finish()``;
* ``other``: the rest of the call's wall time (``time_s`` less the stages).

Prints wall milliseconds per query for each stage in the batch and in single calls, and each
stage's batch-over-single ratio: a stage whose work is the same per query either way (the
certificate's branch and bound, the dense check's map reads) bounds how far a batch can fall below
single queries on a CPU. Writes ``profile_batch.json`` under ``--out``.
"""
from __future__ import annotations

import argparse
import os
import sys

import torch

from experiments.bench_gpu import intel_queries  # noqa: E402
from experiments.common import output_dir, write_json  # noqa: E402
import torchsgfp  # noqa: E402
from torchsgfp.result import STAGES as PLAN_STAGES  # noqa: E402

STAGES = PLAN_STAGES + ("other",)


def timed_plans(occupancy_map, calls, seed: int) -> tuple[dict, float, int]:
    """Run ``calls`` (a list of ``(start, goal)``) through plan() -> (wall s per stage, wall s, successes)."""
    seconds, total, successes = dict.fromkeys(STAGES, 0.0), 0.0, 0
    for start, goal in calls:
        result = torchsgfp.plan(occupancy_map, start, goal, seed=seed)
        for name, s in result.timings.items():
            seconds[name] += s
        seconds["other"] += result.time_s - sum(result.timings.values())
        total += result.time_s
        successes += int(result.success.sum())
    return seconds, total, successes


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, default=256)
    parser.add_argument("--singles", type=int, default=32)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=None, help="output folder (default runs/profile_batch)")
    args = parser.parse_args(argv)
    if args.batch < 1 or not 1 <= args.singles <= args.batch:
        parser.error("need --batch >= 1 and 1 <= --singles <= --batch")
    occupancy_map = torchsgfp.load_map()
    start, goal = intel_queries(occupancy_map, args.batch, args.seed)
    torchsgfp.plan(occupancy_map, start[:2], goal[:2], seed=args.seed)  # warm-up: caches, coarse grid
    batch, batch_total, batch_ok = timed_plans(occupancy_map, [(start, goal)], args.seed)
    single, single_total, single_ok = timed_plans(
        occupancy_map, [(start[i], goal[i]) for i in range(args.singles)], args.seed)
    rows = {}
    print(f"{'stage':16} {'batch ms/query':>15} {'single ms/query':>16} {'ratio':>6}")
    for name in STAGES + ("total",):
        b = (batch_total if name == "total" else batch.get(name, 0.0)) / args.batch
        s = (single_total if name == "total" else single.get(name, 0.0)) / args.singles
        rows[name] = {"batch_ms": 1e3 * b, "single_ms": 1e3 * s, "ratio": b / s if s else None}
        print(f"{name:16} {1e3 * b:15.1f} {1e3 * s:16.1f} {b / s if s else float('nan'):6.2f}")
    print(f"safe: batch {batch_ok}/{args.batch}, singles {single_ok}/{args.singles}")
    data = {"command": " ".join([os.path.basename(sys.executable), *sys.argv]), "threads": torch.get_num_threads(),
            "batch": args.batch, "singles": args.singles, "batch_safe": batch_ok, "singles_safe": single_ok,
            "stages": rows}
    write_json(os.path.join(output_dir(args.out, "profile_batch"), "profile_batch.json"), data)
    return data


if __name__ == "__main__":
    main()
