"""Table I and Fig. 3 of the paper: ours, the GP planner and RRT* on the Intel Research Lab map.

    OMP_NUM_THREADS=1 python -m experiments.table1_intel [--reps 5] [--out runs/table1_intel]

One query of about 20 m with a corner (:mod:`common`: :data:`~common.START` ->
:data:`~common.GOAL`), ``--reps`` repetitions per method with seeds ``seed, seed + 1, ...``:

* ``ours_line`` / ``ours_offset``: :func:`torchsgfp.plan` from the straight line (the paper) and
  from its default coarse-grid offset path;
* ``gp_line`` / ``gp_offset``: the stochastic GP planner (Francis et al. 2017) from the same two;
* ``rrtstar``: OMPL's RRT*, ``--rrt-iterations`` iterations, edges checked every
  ``--rrt-edge-resolution`` metres of body-point motion.

Every path is judged by the same dense check (1 cm); metrics (mean +- sample std over the
repetitions, failed ones included): max occupancy, length, samples (time samples drawn for the
functional-gradient planners, configurations checked for RRT*), wall time (warm caches), and the
least clearance of a body point to the nearest wall point (:class:`torchsgfp.clearance.WallPoints`).

Writes ``table1.json`` (``methods -> key -> metric -> {mean, std, values}``, per-repetition rows
with downsampled paths, the query, seeds, options), ``table1.md`` and ``fig3_intel_paths.png``
(one panel per method, every repetition's path on the map).
"""
from __future__ import annotations

import argparse
import os
import time

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import torch  # noqa: E402

from experiments import common  # noqa: E402
from torchsgfp.viz import draw_map  # noqa: E402

ROWS = (("max_occupancy", "Max. occupancy", "{:.2f} ± {:.2f}"), ("length", "Path length [m]", "{:.2f} ± {:.2f}"),
        ("samples", "Samples", "{:.0f} ± {:.0f}"), ("time_s", "Wall time [s]", "{:.2f} ± {:.2f}"),
        ("min_clearance_m", "Min. clearance [m]", "{:.2f} ± {:.2f}"))


def markdown_table(summary: dict, labels: dict) -> str:
    """Table I as markdown: one column per method, ``mean ± std`` per metric, and the success count."""
    keys = list(summary)
    lines = ["| | " + " | ".join(labels[k] for k in keys) + " |", "|---" * (len(keys) + 1) + "|"]
    for metric, name, fmt in ROWS:
        cells = [fmt.format(summary[k][metric]["mean"], summary[k][metric]["std"]) for k in keys]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    n = len(summary[keys[0]]["max_occupancy"]["values"])
    lines.append("| Safe paths | " + " | ".join(f"{round(summary[k]['success_rate'] * n)}/{n}" for k in keys) + " |")
    return "\n".join(lines)


def draw_paths(occupancy_map, robot, methods, results: dict, summary: dict, path: str) -> None:
    """Fig. 3: one panel per method, every repetition's path on the map (dashed when unsafe)."""
    region = common.region_around([common.START, common.GOAL], margin=1.8)
    fig, axes = plt.subplots(len(methods), 1, figsize=(9, 2.9 * len(methods)), squeeze=False)
    colours = plt.get_cmap("tab10").colors
    for ax, method in zip(axes[:, 0], methods):
        draw_map(occupancy_map, ax, region.float(), cells=600)
        if method.options.get("offset") == "line":
            ax.plot(*zip(common.START, common.GOAL), ":", color="0.4", lw=1, label="initial path (line)")
        for i, r in enumerate(results[method.key]):
            wp = r.waypoints[0].detach().cpu()
            safe = bool(r.success[0])
            ax.plot(wp[:, 0], wp[:, 1], "-" if safe else "--", color=colours[i % 10], lw=1.4,
                    label=f"seed {summary[method.key]['seeds'][i]}" + ("" if safe else " (unsafe)"))
        ax.plot(*common.START, "o", color="tab:blue", ms=7)
        ax.plot(*common.GOAL, "*", color="tab:purple", ms=11)
        s = summary[method.key]
        ax.set_title(f"{method.label}: max occupancy {s['max_occupancy']['mean']:.2f}, length "
                     f"{s['length']['mean']:.2f} m, {s['samples']['mean']:.0f} samples, "
                     f"safe {round(s['success_rate'] * len(results[method.key]))}/{len(results[method.key])}",
                     fontsize=8)
        ax.legend(fontsize=6, loc="lower left", ncol=5)
        ax.set_xlim(float(region[0, 0]), float(region[1, 0]))
        ax.set_ylim(float(region[0, 1]), float(region[1, 1]))
    fig.suptitle(f"Intel Research Lab, {robot.radius} m disc, p_safe {common.P_SAFE}", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    common.add_common_arguments(parser)
    parser.add_argument("--methods", nargs="+", help="only these method keys (default: all)")
    parser.add_argument("--wall-source", choices=("map", "laser"), default="map",
                        help="wall points for the clearance: the map raster (default) or the laser end points")
    parser.add_argument("--wall-threshold", type=float, default=common.WALL_THRESHOLD,
                        help=f"occupancy of a wall cell in the raster (default {common.WALL_THRESHOLD})")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    out = common.output_dir(args.out, "table1_intel")
    occupancy_map, robot = common.intel_setup()
    t0 = time.perf_counter()
    walls = common.walls_for(occupancy_map, args.wall_source, args.wall_threshold)
    walls.info["build_s"] = time.perf_counter() - t0
    ends = torch.tensor([[common.START, common.START], [common.GOAL, common.GOAL]], dtype=torch.float64)
    walls.info["start_goal_clearance_m"] = walls.clearance(robot, ends).tolist()  # no path can beat the least
    common.warm_up(occupancy_map, robot)
    methods = common.intel_methods(args.rrt_iterations, args.rrt_edge_resolution, include=args.methods)
    seeds = list(range(args.seed, args.seed + args.reps))
    summary, rows, results = {}, {}, {}
    for method in methods:
        rows[method.key], results[method.key] = common.run_method(method, occupancy_map, robot, seeds, walls)
        summary[method.key] = {**common.summarise(rows[method.key]), "seeds": seeds}
    labels = {m.key: m.label for m in methods}
    table = markdown_table(summary, labels)
    print(table)
    data = {
        "experiment": "Table I / Fig. 3: Intel Research Lab comparison",
        "query": common.query_info(robot),
        "seeds": seeds,
        "methods": {m.key: {**summary[m.key], **m.describe(),
                            "runs": [{**row, "waypoints": common.downsample(r.waypoints[0])}
                                     for row, r in zip(rows[m.key], results[m.key])]}
                    for m in methods},
        "definitions": {
            "max_occupancy": "largest occupancy over every body point of the dense check (1 cm)",
            "length": "length of the returned waypoints, metres",
            "samples": "time samples drawn (ours, GP planner); configurations validity-checked (RRT*)",
            "time_s": "wall time of the planner call, caches warm, torch threads as in run.threads",
            "min_clearance_m": "least distance of a body point along the path (1 cm interpolation) to the "
                               "nearest wall point (see walls)",
            "std": "sample standard deviation over the repetitions (n - 1); failed runs included",
        },
        "walls": walls.info,
        "run": common.run_info(args),
        "markdown": table,
    }
    common.write_json(os.path.join(out, "table1.json"), data)
    with open(os.path.join(out, "table1.md"), "w", encoding="utf-8") as fh:
        fh.write(table + "\n")
    draw_paths(occupancy_map, robot, methods, results, summary, os.path.join(out, "fig3_intel_paths.png"))
    print(f"wrote {out}/table1.json, table1.md, fig3_intel_paths.png")
    return data


if __name__ == "__main__":
    main()
