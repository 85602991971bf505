"""Fig. 2 of the paper: our planner's state at several iterations, from a straight-line start.

    python -m experiments.fig2_iterations [--out runs/fig2_iterations] [--seed 0]
                                          [--snapshots auto | N [N ...]]

Plans (1, 5) -> (9, 5) on the Fig. 1 world's Hilbert map (:mod:`fig_common`) with
:func:`torchsgfp.plan` and ``offset="line"``; everything else is the planner's default. One run
to convergence gives the final iteration ``f``; each earlier snapshot ``n`` is the same call with
``max_iterations=n`` and the same seed. Because every random draw comes from that seed in the same
order, the first ``n`` iterations are identical; the script checks it (the snapshot's per-iteration
max-occupancy history must equal the long run's first ``n`` entries exactly) and fails otherwise.
``n = 0`` is the initial path, the straight line (a :class:`~torchsgfp.KernelPath` with zero weights).

``--snapshots auto`` (default) takes ``0``, ``f/2``, ``0.85 f`` and ``f``, the paper's spacing
(0, 30, 50, 59); explicit iterations at or past ``f`` are dropped and ``f`` is always shown.

Per snapshot column of ``fig2_iterations.png``:

* top: the path on the Hilbert map, with dashed obstacle borders;
* middle: the time samples drawn so far, at ``xi(t)``: green accepted (every body point at or under
  ``p_safe``), red rejected;
* bottom: the objective along the path time ``t`` (for presentation; the planner only sees
  samples): obstacle ``sum_u P(occupied | x(xi(t), u))`` over the 9 body points (each (t, u) pair
  weighs 1 in the planner's gradient), dynamics ``1/2 |xi'(t)|^2`` and total
  ``obstacle + lambda * dynamics`` with the planner's ``lambda`` (``smoothness``); log scale.

``fig2_iterations.json`` holds, per snapshot, the iteration, dense-check max occupancy, samples so
far, accepted / rejected counts, the integrated objective and the path (downsampled), plus the
long run's per-iteration history and the paper's figures (59 iterations, about 1200 samples).
"""
from __future__ import annotations

import argparse
import os
import time

import torch


from experiments.fig_common import (
    command_line,
    downsample,
    draw_world,
    fig1_world,
    ground_truth,
    output_dir,
    plt,
    provenance,
    write_json,
)

import torchsgfp
from torchsgfp.check import dense_check
from torchsgfp.objective import dynamics_energy

MAP = "hilbert"
PLAN_DEFAULTS = torchsgfp.PlanOptions()  # the disc's preset
SMOOTHNESS = PLAN_DEFAULTS.smoothness  # lambda, passed explicitly so the plot uses the planner's value
SAMPLES_PER_ITERATION = PLAN_DEFAULTS.samples_per_iteration
PAPER = {"iterations": 59, "samples": 1200, "samples_per_iteration": 20, "snapshots": [0, 30, 50, 59]}


def plan_until(world, seed: int, max_iterations: int):
    """:func:`torchsgfp.plan` from the straight line, stopped after ``max_iterations`` at most."""
    return torchsgfp.plan(world.maps[MAP], world.start, world.goal, world.robot, seed=seed,
                          p_safe=world.p_safe[MAP], offset="line", smoothness=SMOOTHNESS,
                          max_iterations=max_iterations, record_samples=True)


def pick_snapshots(requested: list[str], final: int) -> tuple[list[int], list[int]]:
    """Snapshot iterations (sorted, ``final`` last) and the requested ones dropped (``>= final``)."""
    if requested == ["auto"]:
        wanted = [0, round(final / 2), round(0.85 * final)]
    else:
        try:
            wanted = [int(v) for v in requested]
        except ValueError:
            raise SystemExit(f"--snapshots takes 'auto' or iterations, got {requested}") from None
        if any(n < 0 for n in wanted):
            raise SystemExit("--snapshots must be >= 0")
    keep = sorted({n for n in wanted if n < final} | {final})
    return keep, sorted({n for n in wanted if n >= final and n != final})


def cost_along_path(world, path, num: int = 400) -> dict[str, torch.Tensor]:
    """Obstacle, dynamics and total cost at ``num`` times along ``path`` (module docstring)."""
    hmap = world.maps[MAP]
    t = torch.linspace(0, 1, num, dtype=path.start.dtype)
    with torch.no_grad():
        q = path(t)  # (1, T, 2)
        obstacle = hmap.occupancy(world.robot(q)).sum(-1)[0]  # (T,)
        dynamics = 0.5 * path.velocity(t).square().sum(-1)[0]
    return {"t": t, "obstacle": obstacle, "dynamics": dynamics, "total": obstacle + SMOOTHNESS * dynamics}


def snapshot(world, n: int, result, path) -> dict:
    """JSON-ready state after ``n`` iterations (``result`` None for the initial path)."""
    hmap, robot = world.maps[MAP], world.robot
    with torch.no_grad():
        waypoints = path(torch.linspace(0, 1, 400, dtype=path.start.dtype))
    check = dense_check(hmap, robot, waypoints) if result is None else None
    accepted = len(result.accepted[0]) if result is not None and result.accepted else 0
    rejected = len(result.rejected[0]) if result is not None and result.rejected else 0
    costs = cost_along_path(world, path)
    u_obs = float(costs["obstacle"].mean())
    u_dyn = float(dynamics_energy(path)[0])
    return {
        "iteration": n,
        "max_occupancy": float(check.max_occupancy[0] if result is None else result.max_occupancy[0]),
        "safe": bool(check.max_occupancy[0] <= world.p_safe[MAP]) if result is None else bool(result.success[0]),
        "samples": n * SAMPLES_PER_ITERATION,
        "accepted": accepted, "rejected": rejected,
        "objective": {"obstacle": u_obs, "dynamics": u_dyn, "total": u_obs + SMOOTHNESS * u_dyn,
                      "note": "obstacle: mean over t of the sum over body points of P(occupied); "
                              "dynamics: 1/2 int |xi'|^2 dt; total = obstacle + lambda dynamics"},
        "length": float(torchsgfp.path_length(waypoints)[0]),
        **ground_truth(world, waypoints[0]),
        "waypoints": downsample(waypoints[0], 50),
    }


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default=None, help="output folder (default runs/fig2_iterations)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the Hilbert map and the planner")
    parser.add_argument("--snapshots", nargs="+", default=["auto"], help="'auto' or iterations, e.g. 0 30 50")
    args = parser.parse_args(argv)
    out_dir = output_dir(args.out, "fig2_iterations")
    t0 = time.perf_counter()
    world = fig1_world(args.seed)

    full = plan_until(world, args.seed, PLAN_DEFAULTS.max_iterations)
    final = int(full.iterations[0])
    print(f"converged: {bool(full.success[0])} after {final} iterations, {int(full.samples[0])} samples, "
          f"max occupancy {float(full.max_occupancy[0]):.3f} ({full.time_s:.2f} s)")
    iterations, dropped = pick_snapshots(args.snapshots, final)
    if dropped:
        print(f"dropped snapshots {dropped}: the run converged after {final} iterations")

    states, panels, prefix = [], [], {}
    for n in iterations:
        if n == 0:
            result = None
            path = torchsgfp.KernelPath(torch.tensor([world.start]), torch.tensor([world.goal])).to(
                full.waypoints.dtype)  # zero weights: exactly the straight line, as offset="line" starts
        else:
            result = full if n == final else plan_until(world, args.seed, n)
            path = result.path
            whole = n // PLAN_DEFAULTS.check_every  # convergence tests of whole cycles, in both runs
            same = result.history is not None and torch.equal(result.history[:whole], full.history[:whole])
            if n != final:
                prefix[str(n)] = same
            if not same or int(result.iterations[0]) != n:
                raise SystemExit(f"plan(max_iterations={n}) did not repeat the long run's first {n} iterations: "
                                 "snapshots would not be one run")
        states.append(snapshot(world, n, result, path))
        panels.append((n, path, result))
        s = states[-1]
        print(f"n = {n:3d}: max occupancy {s['max_occupancy']:.3f}, samples {s['samples']:4d} "
              f"({s['accepted']} accepted, {s['rejected']} rejected), length {s['length']:.2f} m, "
              f"true collision {s['true_collision']}")

    data = {
        "command": command_line(), "code": provenance(), "seed": args.seed, "world": world.info,
        "planner": {"function": "torchsgfp.plan", "offset": "line", "smoothness_lambda": SMOOTHNESS,
                    "samples_per_iteration": SAMPLES_PER_ITERATION, "p_safe": world.p_safe[MAP],
                    "other_options": "library defaults"},
        "converged": bool(full.success[0]), "iterations_to_convergence": final,
        "samples_to_convergence": int(full.samples[0]), "final": full.summary(0),
        "paper": PAPER, "snapshots": states, "dropped_snapshots": dropped,
        "prefix_identical": prefix,  # per snapshot n: its history equals the long run's over whole test cycles
        "history_max_occupancy": [round(float(v), 5) for v in full.history[:, 0]],
        "total_time_s": time.perf_counter() - t0,
    }
    png = os.path.join(out_dir, "fig2_iterations.png")
    figure(world, panels, states).savefig(png, dpi=120, bbox_inches="tight")
    write_json(os.path.join(out_dir, "fig2_iterations.json"), data)
    print(f"wrote {png} and fig2_iterations.json ({data['total_time_s']:.1f} s)")
    return data


def figure(world, panels, states):
    """Three rows (path, accumulated samples, cost along t) by one column per snapshot."""
    cols = len(panels)
    fig, axes = plt.subplots(3, cols, figsize=(3.6 * cols, 10.5), constrained_layout=True,
                             gridspec_kw={"height_ratios": [1, 1, 0.75]}, squeeze=False)
    for j, ((n, path, result), state) in enumerate(zip(panels, states)):
        wp = torch.tensor(state["waypoints"])
        top, middle, bottom = axes[:, j]
        draw_world(top, world, MAP)
        top.plot(wp[:, 0], wp[:, 1], "-", color="tab:blue", lw=2)
        verdict = "safe" if state["safe"] else "not safe"
        top.set_title(f"n = {n}: max occ {state['max_occupancy']:.2f} ({verdict})", fontsize=10)
        # middle: the map faded, the borders, and every sample drawn so far
        draw_world(middle, world, MAP).set_alpha(0.35)
        if result is not None and result.accepted:
            for pts, colour, label in ((result.accepted[0], "tab:green", "accepted"),
                                       (result.rejected[0], "tab:red", "rejected")):
                pts = pts.detach().double()
                if len(pts):
                    middle.scatter(pts[:, 0], pts[:, 1], s=5, c=colour, linewidths=0, label=label)
        middle.set_title(f"{state['samples']} samples: {state['accepted']} accepted, "
                         f"{state['rejected']} rejected", fontsize=9)
        middle.legend(loc="lower left", fontsize=7, markerscale=2)
        costs = cost_along_path(world, path)
        t = costs["t"]
        bottom.plot(t, costs["obstacle"], color="tab:red", label="obstacle")
        bottom.plot(t, SMOOTHNESS * costs["dynamics"], color="tab:green", label="lambda * dynamics")
        bottom.plot(t, costs["total"], "--", color="black", lw=1, label="total")
        bottom.set_yscale("log")
        bottom.set_ylim(1e-4, 20)
        bottom.set_xlabel("t")
        bottom.set_title(f"U_obs {state['objective']['obstacle']:.3f}, U_dyn {state['objective']['dynamics']:.1f}",
                         fontsize=9)
        if j == 0:
            bottom.set_ylabel(f"cost along t (lambda = {SMOOTHNESS:g})")
            bottom.legend(loc="lower left", fontsize=7)
    return fig


if __name__ == "__main__":
    main()
