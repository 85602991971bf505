"""A planner-in-the-loop loss fine-tunes the Intel Hilbert map to a "something blocks the way here" label.

    python -m experiments.learn_map [--out runs/learn_map] [--steps 12]

The default query (-2.0, -0.5) -> (12.0, -8.0) runs east along the lab's northern corridor. A user
marks a box left in that corridor, on the path, at x = 6 m: occupied labels on a 0.8 m square (the
kind of points a few new scans of it give). The map's weights are then fine-tuned, in float64, by
Adam on

    BCE(new labels) + gamma / 2 |w - w_original|^2
        + beta * mean_k exp(-|xi_k - nearest label|^2 / (2 sigma^2))

where ``xi_k`` are the waypoints of :class:`torchsgfp.layer.PlanningLayer`'s path: the last term
reaches the map's weights only through the planner (its implicit gradient), and pushes occupancy
up where the planned path still meets the box. The proximal term keeps every weight that
neither the labels nor the path touch where it was. Each step replans with the current map.

"Judged on the updated data": the path before and after is checked against the fine-tuned map
(its dense max occupancy and ``success`` for ``p_safe``) and against the labels themselves (the
least distance from a body point to a labelled point); how much the rest of the map moved is the
cross-entropy on a fixed sample of the log's own training points, before and after. Writes
``result.json`` and ``learn_map.png``.
"""
from __future__ import annotations

import argparse
import copy
import os
import time

import torch
import torch.nn.functional as F

from experiments import common  # noqa: E402

import torchsgfp  # noqa: E402
from torchsgfp.layer import PlanningLayer  # noqa: E402
from torchsgfp.maps import intel_log, read_carmen, training_points  # noqa: E402
from torchsgfp.safety import densify  # noqa: E402
from torchsgfp.viz import draw_map  # noqa: E402

START, GOAL = (-2.0, -0.5), (12.0, -8.0)
BOX_CENTRE = (6.0, 0.4)  # m, on the default path in the northern corridor
BOX_HALF = 0.4  # m, half the side of the square box


def blocked_labels(dtype) -> torch.Tensor:
    """Occupied label points ``(N, 2)`` filling the box, 5 cm apart."""
    side = torch.arange(-BOX_HALF, BOX_HALF + 1e-9, 0.05, dtype=dtype)
    xs, ys = side + BOX_CENTRE[0], side + BOX_CENTRE[1]
    return torch.stack(torch.meshgrid(xs, ys, indexing="xy"), -1).reshape(-1, 2)


def judge(occupancy_map, robot, labels, waypoints: torch.Tensor) -> dict:
    """The path ``(1, K, 2)`` on the updated data: dense check on the map, clearance to the labels."""
    with torch.no_grad():
        check = torchsgfp.dense_check(occupancy_map, robot, waypoints)
        body = robot(densify(waypoints, robot, 0.01)).reshape(-1, 2)
        clearance = torch.cdist(body, labels).min()
    return {"max_occupancy": float(check.max_occupancy[0]), "safe": bool(check.max_occupancy[0] <= 0.45),
            "length_m": float(torchsgfp.path_length(waypoints)[0]), "clearance_to_labels_m": float(clearance)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", help="output folder (default runs/learn_map/)")
    parser.add_argument("--steps", type=int, default=12, help="Adam steps (default 12)")
    parser.add_argument("--lr", type=float, default=0.3, help="Adam step on the map weights (default 0.3)")
    parser.add_argument("--gamma", type=float, default=1e-4, help="weight of the proximal term (default 1e-4)")
    parser.add_argument("--beta", type=float, default=5.0, help="weight of the planner term (default 5)")
    parser.add_argument("--sigma", type=float, default=0.5, help="reach of the planner term, m (default 0.5)")
    parser.add_argument("--score-points", type=int, default=50_000, help="original training points scored (default 50k)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the planner and the scored sample")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    out = common.output_dir(args.out, "learn_map")
    t_all = time.perf_counter()
    gen = torch.Generator().manual_seed(args.seed)
    original = torchsgfp.load_map().double()
    robot = torchsgfp.DiscRobot(0.2).double()
    labels = blocked_labels(torch.float64)
    points, old_labels = training_points(read_carmen(intel_log()), generator=gen)
    keep = torch.randperm(len(points), generator=gen)[: args.score_points]
    points, old_labels = points[keep].double(), old_labels[keep].double()
    start, goal = (torch.tensor([v], dtype=torch.float64) for v in (START, GOAL))

    before = PlanningLayer(copy.deepcopy(original), robot, seed=args.seed)(start, goal)
    m = copy.deepcopy(original)
    m.weight.requires_grad_(True)
    layer = PlanningLayer(m, robot, seed=args.seed)
    opt = torch.optim.Adam([m.weight], lr=args.lr)
    log = []
    for step in range(args.steps):
        t0 = time.perf_counter()
        data = F.binary_cross_entropy_with_logits(m.logit(labels), torch.ones(len(labels), dtype=torch.float64))
        proximal = 0.5 * args.gamma * (m.weight - original.weight).square().sum()
        planned = layer(start, goal)
        near = torch.cdist(robot(planned.waypoints).reshape(-1, 2), labels).min(-1).values
        plan_term = torch.exp(-0.5 * (near / args.sigma).square()).mean()
        loss = data + proximal + args.beta * plan_term
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        log.append({"step": step, "loss": float(loss.detach()), "data": float(data.detach()),
                    "proximal": float(proximal.detach()), "planner_term": float(plan_term.detach()), "length_m": float(planned.length[0]),
                    "success": bool(planned.success[0]), "seconds": time.perf_counter() - t0})
        print(f"step {step}: loss {log[-1]['loss']:.4f} (labels {log[-1]['data']:.4f}, proximal "
              f"{log[-1]['proximal']:.4f}, planner {log[-1]['planner_term']:.4f}), path {float(planned.length[0]):.2f} m, "
              f"{'safe' if planned.success[0] else 'unsafe'}, {log[-1]['seconds']:.1f} s")
    m.weight.requires_grad_(False)
    after = PlanningLayer(m, robot, seed=args.seed)(start, goal)
    with torch.no_grad():
        label_occupancy = {"before": float(original.occupancy(labels).mean()), "after": float(m.occupancy(labels).mean())}
        original_bce = {"before": float(F.binary_cross_entropy_with_logits(original.logit(points), old_labels)),
                        "after": float(F.binary_cross_entropy_with_logits(m.logit(points), old_labels))}
    result = {
        "query": {"start": START, "goal": GOAL, "robot": "DiscRobot(0.2)", "p_safe": 0.45},
        "label": {"kind": "box in the corridor", "centre_m": BOX_CENTRE, "side_m": 2 * BOX_HALF,
                  "points": len(labels), "mean_occupancy": label_occupancy},
        "before": {"judged_on_updated_map": judge(m, robot, labels, before.waypoints.detach()),
                   "on_original_map": {"success": bool(before.success[0]), "max_occupancy": float(before.max_occupancy[0]),
                                       "reason": before.reason[0]}},
        "after": {"judged_on_updated_map": judge(m, robot, labels, after.waypoints.detach()),
                  "success": bool(after.success[0]), "max_occupancy": float(after.max_occupancy[0]),
                  "reason": after.reason[0], "planner_success": bool(after.planned.success[0]),
                  "planner_reason": after.planned.reason[0]},
        "weights_moved_over_0.01": int(((m.weight - original.weight).abs() > 0.01).sum()),
        "weights": int(m.weight.numel()),
        "original_points_bce": original_bce, "steps": log, "total_s": time.perf_counter() - t_all,
        "run": common.run_info(args),
    }
    common.write_json(os.path.join(out, "result.json"), result)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(13, 6.5))
    region = torch.tensor([[-12.0, -22.0], [20.0, 5.0]], dtype=torch.float64)
    for ax, occ, title in ((axes[0], original, "original map"), (axes[1], m, "fine-tuned map")):
        draw_map(occ, ax, region)
        ax.plot(labels[:, 0], labels[:, 1], ".", color="tab:orange", ms=1, label="blocked label")
        for res, style, name in ((before, "r-", "path before"), (after, "b-", "path after")):
            w = res.waypoints.detach()[0]
            ax.plot(w[:, 0], w[:, 1], style, lw=1.5, label=name)
        ax.set_title(title)
    axes[0].legend(loc="lower left")
    fig.tight_layout()
    fig.savefig(os.path.join(out, "learn_map.png"), dpi=110)
    print({k: result[k] for k in ("before", "after", "total_s")})
    print(f"wrote {out}/result.json and learn_map.png")


if __name__ == "__main__":
    main()
