"""Where an arm plan's time goes: ours on the first pairs of ``bench_arms``' tasks, stage by stage.

    python -m experiments.profile_arms [--pairs 10] [--robots panda iiwa ur5 mobile] [--seed 0]

Plans the first ``--pairs`` start/goal pairs of each robot as ``bench_arms.py`` plans them
(``plan_ours``: ``plan()`` with the arm's preset, ``PlanOptions.for_robot``, on the scene's exact
cost map) and reads the wall seconds of each stage (a shared machine inflates them):

* ``validation``, ``route``, ``optimisation``, ``checks``: ``plan()``'s own ``PlanResult.timings``
  (the start and goal checks; the offset, ``via_offset``'s roadmap search (:mod:`torchsgfp.arm_offset`)
  and its fit; the iterations and convergence tests; the dense
  checks, self-collision sweeps and footprint certificates of the loop and of ``finish()``);
* ``other``: the rest of ``plan()``'s wall time.

Prints per robot the median and the total of every stage over the pairs, the median time per plan
and the iterations, and per pair its time, iterations and verdict.
"""
from __future__ import annotations

import argparse
import statistics

import torch

from experiments import bench_arms  # noqa: E402
import torchsgfp  # noqa: E402
from torchsgfp.result import STAGES as PLAN_STAGES  # noqa: E402
from torchsgfp.robots import load_robot  # noqa: E402

STAGES = PLAN_STAGES + ("other",)


def profile_pair(occupancy_map, robot, start, goal, seed: int) -> tuple[dict, dict]:
    """Plan one pair as bench_arms does -> ``(wall seconds per stage, {"time_s", "success", "reason",
    "iterations"})``."""
    like = occupancy_map.bounds()
    start, goal = start.to(like), goal.to(like)
    result = torchsgfp.plan(occupancy_map, start, goal, robot, seed=seed)
    seconds = {**result.timings, "other": result.time_s - sum(result.timings.values())}
    return seconds, {"time_s": result.time_s, "success": bool(result.success[0]), "reason": result.reason[0],
                     "iterations": int(result.iterations[0])}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pairs", type=int, default=10, help="first pairs per robot (default 10)")
    parser.add_argument("--robots", nargs="+", choices=tuple(bench_arms.TASKS), default=list(bench_arms.TASKS))
    parser.add_argument("--seed", type=int, default=0, help="as bench_arms --seed (default 0)")
    args = parser.parse_args()
    if args.pairs < 1:
        parser.error("--pairs must be >= 1")
    torch.set_num_threads(1)
    for name in args.robots:
        task = bench_arms.TASKS[name]
        scene = task.scene()
        occupancy_map = bench_arms.ours_map(task)
        exact = bench_arms.ExactScene(scene, load_robot(task.robot).to(torch.float64))
        robot = load_robot(task.robot).to(torch.float32)
        starts, goals = bench_arms.draw_pairs(exact, args.pairs, args.seed, scene.bounds(),
                                              bench_arms.sampling_box(exact.robot, task))
        rows = []
        for k, (start, goal) in enumerate(zip(starts, goals)):
            seconds, row = profile_pair(occupancy_map, robot, start, goal, args.seed + k)
            rows.append((seconds, row))
            parts = " ".join(f"{s}={1e3 * seconds.get(s, 0.0):.0f}" for s in STAGES)
            print(f"{name} pair {k}: {1e3 * row['time_s']:.0f} ms, {row['iterations']} iterations, "
                  f"success {row['success']} [ms: {parts}]"
                  + ("" if row["success"] else f" -- {row['reason'][:160]}"), flush=True)
        times = [r["time_s"] for _, r in rows]
        print(f"{name}: median {1e3 * statistics.median(times):.0f} ms per plan, "
              f"median {statistics.median(r['iterations'] for _, r in rows):.0f} iterations, "
              f"{sum(r['success'] for _, r in rows)}/{len(rows)} success")
        for s in STAGES:
            values = [sec.get(s, 0.0) for sec, _ in rows]
            print(f"  {s:15} median {1e3 * statistics.median(values):8.1f} ms  total {sum(values):7.2f} s "
                  f"({100 * sum(values) / sum(times):4.1f}%)")


if __name__ == "__main__":
    main()
