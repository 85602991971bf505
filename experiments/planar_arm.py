"""The planar 3-link arm swings past two obstacles in a 2D Hilbert map of simulated laser scans.

    python -m experiments.planar_arm [--out runs/planar_arm] [--seed 0] [--offset via|line]

The task (``robot_tasks.planar_arm``): ``robots/planar_3link.yaml`` (links 0.6, 0.5, 0.4 m; 29
discs, 261 body points) at the origin of ``robot_tasks.PLANAR_SCENE`` (a disc and two blocks,
scanned by a 360-degree laser from four viewpoints, Hilbert map at 0.05 m) from
``(-1.6, 0.7, 0.7)`` to ``(1.6, -0.5, -0.6)`` rad. Swinging straight there sweeps the stretched-out
arm through a block and the disc: the arm must fold to pass. From the straight line in joint
space (``--offset line``) the optimiser stalls against the block (samples inside it are rejected
and give no gradient); the default ``--offset via`` starts from via configurations found by
``torchsgfp.arm_offset.via_offset``. Options: the arm preset, ``PlanOptions.for_robot``.

Writes ``result.json`` (as ``panda_tabletop.py``) and ``planar_arm.png`` (the map, the arm at six
points of the path, the trace of its last disc).
"""
from __future__ import annotations

import os

import torch

from experiments import common  # noqa: E402
from experiments import robot_tasks  # noqa: E402

from torchsgfp.arm_offset import via_offset  # noqa: E402
from torchsgfp.viz import plot_arm_plan  # noqa: E402


def main() -> None:
    args = robot_tasks.arguments(__doc__.splitlines()[0], ("via", "line"), "via").parse_args()
    torch.set_num_threads(args.threads)
    out = common.output_dir(args.out, "planar_arm")
    task = robot_tasks.planar_arm(seed=args.seed)
    offset = "line" if args.offset == "line" else (
        lambda: via_offset(task.occupancy_map, task.robot, task.start, task.goal, seed=args.seed)[0])
    result, wall = robot_tasks.run(task, args.seed, offset)
    record = robot_tasks.write_result(out, task, result, args.seed, args.offset, wall, args)
    png = os.path.join(out, "planar_arm.png")
    plot_arm_plan(result, task.occupancy_map, task.robot).savefig(png, dpi=120, bbox_inches="tight")
    robot_tasks.report(record, out, png)


if __name__ == "__main__":
    main()
