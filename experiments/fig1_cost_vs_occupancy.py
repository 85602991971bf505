"""Fig. 1 of the paper: planning on a precomputed cost map vs. on an occupancy map.

    python -m experiments.fig1_cost_vs_occupancy [--out runs/fig1_cost_vs_occupancy] [--seed 0]
                                                 [--seeds 5] [--no-sweep]

STOMP (:func:`~torchsgfp.baselines.plan_stomp`) and the RKHS planner
(:func:`~torchsgfp.baselines.plan_rkhs`), both with their defaults and Marinho's / STOMP's
straight-line start, and ours (:func:`torchsgfp.plan`, once with ``offset="line"`` for a
like-for-like comparison and once with its default coarse-grid offset) plan from (1, 5) to (9, 5)
in the Fig. 1 world (:mod:`fig_common`), on

* the cost map (CHOMP cost of the exact signed distance): success is the cost map's own
  ``p_safe = 0.5``, i.e. no body point inside an obstacle;
* the Hilbert map trained from simulated laser scans: success is ``max occupancy <= 0.45``.

Every path is also checked against the true scene (body points along a 1 cm interpolation,
``signed_distance < 0`` is a collision). The paper reports that both baselines succeed on the
cost map and fail on the occupancy map.

Besides the main table (``seed``), the JSON holds two diagnostics: the success rate of the
stochastic planners over ``--seeds`` seeds, and STOMP's outcome against its exploration noise
(the paper's remark that STOMP fails when its noise is smaller than the obstacles).

Writes ``fig1_cost_vs_occupancy.png`` (rows: cost map, occupancy map; columns: STOMP, RKHS,
ours; dashed obstacle borders) and ``fig1_cost_vs_occupancy.json``.
"""
from __future__ import annotations

import argparse
import os
import time

import torch


from experiments.fig_common import (
    COLOURBAR_LABELS,
    MAP_LABELS,
    command_line,
    draw_world,
    fig1_world,
    output_dir,
    plt,
    provenance,
    summarise,
    write_json,
)

import torchsgfp
from torchsgfp.baselines import plan_rkhs, plan_stomp

METHODS = {
    "stomp": (plan_stomp, {}),
    "rkhs": (plan_rkhs, {}),
    "ours_line": (torchsgfp.plan, {"offset": "line"}),
    "ours": (torchsgfp.plan, {}),
}
METHOD_LABELS = {"stomp": "STOMP", "rkhs": "RKHS (Marinho 2016)", "ours_line": "ours, straight-line start",
                 "ours": "ours, default (grid offset)"}
STOCHASTIC = ("stomp", "ours_line", "ours")
PAPER = {"cost": {"stomp": True, "rkhs": True}, "hilbert": {"stomp": False, "rkhs": False}}
STOMP_NOISE = (0.1, 0.25, 0.5, 1.0)  # m; the default is 1.0


def run(world, map_name: str, method: str, seed: int, **extra) -> dict:
    """Plan one query with ``method`` on ``map_name``; JSON-ready summary with ground truth."""
    fn, options = METHODS[method]
    result = fn(world.maps[map_name], world.start, world.goal, world.robot, seed=seed,
                p_safe=world.p_safe[map_name], **{**options, **extra})
    return summarise(result, world)


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default=None, help="output folder (default runs/fig1_cost_vs_occupancy)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the Hilbert map and of the main table")
    parser.add_argument("--seeds", type=int, default=5, help="seeds of the success-rate diagnostic (0 = skip)")
    parser.add_argument("--no-sweep", action="store_true", help="skip the STOMP noise diagnostic")
    args = parser.parse_args(argv)
    out_dir = output_dir(args.out, "fig1_cost_vs_occupancy")
    t0 = time.perf_counter()
    world = fig1_world(args.seed)

    results = {m: {k: run(world, m, k, args.seed) for k in METHODS} for m in world.maps}
    for m, rows in results.items():
        for k, r in rows.items():
            print(f"{m:>7} {k:>9}: success {r['success']!s:5}  max occ {r['max_occupancy']:.3f}  "
                  f"length {r['length']:5.2f} m  true collision {r['true_collision']!s:5} "
                  f"(clearance {r['min_clearance_m']:+.3f} m)  samples {r['samples']:6d}  {r['time_s']:.2f} s")

    seeds = {}
    if args.seeds > 0:
        for m in world.maps:
            seeds[m] = {}
            for k in STOCHASTIC:
                runs = [run(world, m, k, s) for s in range(args.seeds)]
                seeds[m][k] = {"seeds": list(range(args.seeds)), "success": sum(r["success"] for r in runs),
                               "true_collision": sum(r["true_collision"] for r in runs),
                               "max_occupancy": [r["max_occupancy"] for r in runs],
                               "length": [r["length"] for r in runs]}
                print(f"{m:>7} {k:>9}: {seeds[m][k]['success']}/{args.seeds} seeds succeed, "
                      f"{seeds[m][k]['true_collision']} collide")
    sweep = {}
    if not args.no_sweep:
        for m in world.maps:
            sweep[m] = {}
            for noise in STOMP_NOISE:
                r = run(world, m, "stomp", args.seed, noise_std=noise)
                sweep[m][str(noise)] = {k: r[k] for k in ("success", "max_occupancy", "length", "true_collision",
                                                          "min_clearance_m", "iterations", "samples")}
                print(f"{m:>7} STOMP noise {noise:4} m: success {r['success']!s:5} max occ {r['max_occupancy']:.3f} "
                      f"true collision {r['true_collision']}")

    agreement = {m: {k: results[m][k]["success"] == ok for k, ok in rows.items()} for m, rows in PAPER.items()}
    consistent = {m: {k: r["success"] == (not r["true_collision"]) for k, r in rows.items()}
                  for m, rows in results.items()}
    data = {
        "command": command_line(), "code": provenance(), "seed": args.seed, "world": world.info,
        "methods": {k: {"label": METHOD_LABELS[k], "function": f"{fn.__module__}.{fn.__name__}", "options": o}
                    for k, (fn, o) in METHODS.items()},
        "results": results,
        "paper": PAPER, "agrees_with_paper": agreement,
        "success_matches_ground_truth": consistent,
        "seed_diagnostic": seeds, "stomp_noise_diagnostic": sweep,
        "total_time_s": time.perf_counter() - t0,
    }
    png = os.path.join(out_dir, "fig1_cost_vs_occupancy.png")
    figure(world, results).savefig(png, dpi=130, bbox_inches="tight")
    write_json(os.path.join(out_dir, "fig1_cost_vs_occupancy.json"), data)
    print(f"wrote {png} and fig1_cost_vs_occupancy.json ({data['total_time_s']:.1f} s)")
    return data


def figure(world, results: dict):
    """Rows: cost map, occupancy map; columns: STOMP, RKHS, ours (straight-line start and default)."""
    columns = (("STOMP", ("stomp",)), ("RKHS (Marinho 2016)", ("rkhs",)), ("ours", ("ours_line", "ours")))
    styles = {"stomp": ("tab:orange", "-"), "rkhs": ("tab:orange", "-"), "ours_line": ("tab:blue", "-"),
              "ours": ("tab:cyan", ":")}
    fig, axes = plt.subplots(2, 3, figsize=(13, 10), constrained_layout=True)
    for i, m in enumerate(results):
        for j, (title, keys) in enumerate(columns):
            ax = axes[i, j]
            im = draw_world(ax, world, m)
            for k in keys:
                r = results[m][k]
                wp = torch.tensor(r["waypoints"])
                colour, style = styles[k]
                verdict = "safe" if r["success"] else "FAILS"
                hit = "collides" if r["true_collision"] else "no collision"
                label = (f"{METHOD_LABELS[k] if len(keys) > 1 else 'path'}: {verdict}, "
                         f"max occ {r['max_occupancy']:.2f}, {hit}")
                ax.plot(wp[:, 0], wp[:, 1], style, color=colour, lw=2.2, label=label)
            ax.set_title(f"{title} on the {MAP_LABELS[m]}", fontsize=10)
            ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.13), fontsize=7.5, frameon=False)
            ax.set_xlim(0, 10)
            ax.set_ylim(0, 10)
        fig.colorbar(im, ax=axes[i, :].tolist(), fraction=0.02, label=COLOURBAR_LABELS[m])
    return fig


if __name__ == "__main__":
    main()
