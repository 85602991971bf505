"""Fig. 4 of the paper: max occupancy along the path against iteration, ours and the GP planner.

    OMP_NUM_THREADS=1 python -m experiments.fig4_convergence [--reps 5] [--out runs/fig4_convergence]

The Table I query and methods (:mod:`common`), ``--reps`` repetitions each (seeds ``seed, seed +
1, ...``). What each planner records as it goes (``PlanResult.history``):

* ours (:func:`torchsgfp.plan`): every ``check_every`` (3) iterations, the largest occupancy over every
  body point at a fixed set of evenly spaced path times (the check its convergence test uses);
* the GP planner: every ``check_every`` (5) iterations, the dense check (1 cm) of its path.

A repetition that has converged keeps its last value for the later iterations. The curves are the
mean over repetitions with a band of one standard error (std / sqrt(reps)); the dashed line is
RRT*'s mean (dense-check) max occupancy, the dotted one ``p_safe``.

Writes ``fig4_convergence.json`` (per-method iterations, mean, standard error, every
repetition's series, the iterations and samples each needed) and ``fig4_convergence.png``.
"""
from __future__ import annotations

import argparse
import inspect
import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
import torchsgfp  # noqa: E402

from experiments import common  # noqa: E402

CURVES = ("ours_line", "ours_offset", "gp_line", "gp_offset")
STYLE = {"ours_line": ("tab:green", "-"), "ours_offset": ("tab:green", "--"),
         "gp_line": ("tab:red", "-"), "gp_offset": ("tab:red", "--")}


def convergence(results, every: int, until: int = 0) -> dict:
    """Mean and standard error of the max-occupancy history of repetitions ``results``, the last
    values carried on to iteration ``until`` (so that curves of every method span one axis)."""
    its, values = common.padded_history(results, every)
    extra = max(0, until // every - len(its))
    if extra:
        its = np.concatenate([its, (np.arange(extra) + len(its) + 1) * every])
        values = np.concatenate([values, np.repeat(values[:, -1:], extra, 1)], 1)
    se = values.std(0, ddof=1) / np.sqrt(len(values)) if len(values) > 1 else np.zeros(values.shape[1])
    return {"iterations": its.tolist(), "mean": values.mean(0).tolist(), "stderr": se.tolist(),
            "runs": values.tolist(), "record_every": every}


def plot(curves: dict, labels: dict, rrt_mean: float | None, path: str, reps: int) -> None:
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for key, c in curves.items():
        its, mean, se = (np.asarray(c[k]) for k in ("iterations", "mean", "stderr"))
        colour, ls = STYLE.get(key, ("tab:gray", "-"))
        ax.plot(its, mean, ls, color=colour, lw=1.6, label=labels[key])
        ax.fill_between(its, mean - se, mean + se, color=colour, alpha=0.2, lw=0)
    if rrt_mean is not None:
        ax.axhline(rrt_mean, color="tab:blue", ls="--", lw=1.2, label="RRT* (mean)")
    ax.axhline(common.P_SAFE, color="black", ls=":", lw=1.0, label=f"p_safe {common.P_SAFE}")
    ax.set_xlabel("iteration")
    ax.set_ylabel("max occupancy along the path")
    ax.set_ylim(0, 1.02)
    ax.set_title(f"Intel Research Lab: mean ± standard error over {reps} repetitions", fontsize=9)
    ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=150)
    plt.close(fig)


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    common.add_common_arguments(parser)
    parser.add_argument("--methods", nargs="+", default=list(CURVES), choices=CURVES,
                        help="curves to draw (default: all four)")
    parser.add_argument("--no-rrt", action="store_true", help="skip the RRT* reference line")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    out = common.output_dir(args.out, "fig4_convergence")
    occupancy_map, robot = common.intel_setup()
    common.warm_up(occupancy_map, robot)
    keys = list(args.methods) + ([] if args.no_rrt else ["rrtstar"])
    methods = common.intel_methods(args.rrt_iterations, args.rrt_edge_resolution, include=keys)
    seeds = list(range(args.seed, args.seed + args.reps))
    runs, summaries, rrt_mean = {}, {}, None
    for method in methods:
        rows, results = common.run_method(method, occupancy_map, robot, seeds)
        summaries[method.key] = {**common.summarise(rows, ("max_occupancy", "samples", "iterations")),
                                 **method.describe()}
        if method.planner == "rrtstar":
            rrt_mean = summaries[method.key]["max_occupancy"]["mean"]
        else:
            default = (torchsgfp.PlanOptions().check_every if method.planner == "ours" else
                       inspect.signature(common.PLANNERS[method.planner]).parameters["check_every"].default)
            every = int(method.options.get("check_every", default))
            runs[method.key] = (results, every)
    longest = max(len(r.history) * every for results, every in runs.values() for r in results)
    curves = {key: convergence(results, every, longest) for key, (results, every) in runs.items()}
    labels = {m.key: m.label for m in methods}
    plot(curves, labels, rrt_mean, os.path.join(out, "fig4_convergence.png"), args.reps)
    data = {
        "experiment": "Fig. 4: max occupancy against iteration",
        "query": common.query_info(robot),
        "seeds": seeds,
        "recorded": {"ours": "every check_every iterations: max occupancy over every body point at the planner's evenly spaced check times",
                     "gp": "every check_every iterations: the dense check (1 cm)",
                     "after convergence": "a repetition keeps its last value (to the longest run's end)",
                     "band": "one standard error of the mean over repetitions"},
        "curves": curves,
        "rrtstar_mean_max_occupancy": rrt_mean,
        "methods": summaries,
        "run": common.run_info(args),
    }
    common.write_json(os.path.join(out, "fig4_convergence.json"), data)
    for key, c in curves.items():
        print(f"{key:>12}: final mean max occupancy {c['mean'][-1]:.3f}; "
              f"mean iterations to converge {summaries[key]['iterations']['mean']:.0f}")
    if rrt_mean is not None:
        print(f"     rrtstar: mean max occupancy {rrt_mean:.3f}")
    print(f"wrote {out}/fig4_convergence.json, fig4_convergence.png")
    return data


if __name__ == "__main__":
    main()
