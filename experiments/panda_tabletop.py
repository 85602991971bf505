"""The Panda reaches over a box on a table, in a 3D Hilbert map trained from simulated depth cameras.

    python -m experiments.panda_tabletop [--out runs/panda_tabletop] [--seed 0] [--offset line|via]

The task (``robot_tasks.panda_tabletop``): ``scenes/tabletop.json`` scanned by three depth cameras
(:func:`torchsgfp.maps.scene_hilbert_map` simulates them and trains a 0.05 m Hilbert map, cached), the Panda of
``robots/panda.yaml`` (342 body spheres fitted to its collision meshes, 2394 body points) from
fingertips 20 cm on one side of the box to 20 cm on the other, 10 cm below the box's top. The planner runs in joint space with
the arm preset (``PlanOptions.for_robot``) from the straight line in joint space (``--offset
line``, the default) or from via configurations found by ``via_offset`` (``--offset via``).

Writes ``result.json`` (success, the dense joint trajectory ``q``, max occupancy, samples, times,
the scene's primitives, seed, options, and the least distance of a body sphere to the true
primitives along the path) and ``panda_tabletop.png`` (the scene, the arm at five points of the
path and the hand's trace, from two views).
"""
from __future__ import annotations

import os

import torch

from experiments import common  # noqa: E402
from experiments import robot_tasks  # noqa: E402

from torchsgfp.arm_offset import via_offset  # noqa: E402
from torchsgfp.viz3d import plot_arm_plan_3d  # noqa: E402


def main() -> None:
    args = robot_tasks.arguments(__doc__.splitlines()[0], ("line", "via"), "line").parse_args()
    torch.set_num_threads(args.threads)
    out = common.output_dir(args.out, "panda_tabletop")
    task = robot_tasks.panda_tabletop()
    offset = "line" if args.offset == "line" else (
        lambda: via_offset(task.occupancy_map, task.robot, task.start, task.goal, seed=args.seed)[0])
    result, wall = robot_tasks.run(task, args.seed, offset)
    record = robot_tasks.write_result(out, task, result, args.seed, args.offset, wall, args)
    png = os.path.join(out, "panda_tabletop.png")
    plot_arm_plan_3d(result, task.robot, scene=task.scene).savefig(png, dpi=110, bbox_inches="tight")
    robot_tasks.report(record, out, png)


if __name__ == "__main__":
    main()
