"""A differential-drive base (an SE(2) footprint) on the Intel Research Lab query.

    python -m experiments.se2_intel [--out runs/se2_intel] [--seed 0]

The task (``robot_tasks.se2_intel``): ``robots/diff_drive_base.yaml`` (a 0.45 x 0.35 m rectangle,
centre and outline every 5 cm; configuration ``(x, y, yaw)``) in the bundled Intel lab map
(``torchsgfp.load_map()``), from the corridor start of ``common.py`` heading east (yaw 0) to its
lobby goal heading south (yaw -pi/2), with the planner's defaults: the coarse-grid offset for the
position, the heading interpolated linearly (the planner treats the base as holonomic in SE(2);
no non-holonomic constraint is imposed).

Writes ``result.json`` (success, the dense trajectory ``q`` of ``(x, y, yaw)``, max occupancy,
samples, times, seed, options; ``scene`` is null: the map comes from a real log) and
``se2_intel.png`` (the map, the path, the footprint at twelve places, the samples).
"""
from __future__ import annotations

import os

import torch

from experiments import common  # noqa: E402
from experiments import robot_tasks  # noqa: E402

from torchsgfp.viz import plot_plan  # noqa: E402


def main() -> None:
    args = robot_tasks.arguments(__doc__.splitlines()[0], ("auto", "line"), "auto").parse_args()
    torch.set_num_threads(args.threads)
    out = common.output_dir(args.out, "se2_intel")
    task = robot_tasks.se2_intel()
    result, wall = robot_tasks.run(task, args.seed, args.offset)
    record = robot_tasks.write_result(out, task, result, args.seed, args.offset, wall, args)
    png = os.path.join(out, "se2_intel.png")
    plot_plan(result, task.occupancy_map, task.robot).savefig(png, dpi=120, bbox_inches="tight")
    robot_tasks.report(record, out, png)


if __name__ == "__main__":
    main()
