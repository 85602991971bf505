"""A network trained only through the planning layer's gradients proposes warm starts on an unseen map.

    python -m experiments.learn_through_layer [--out runs/learn_through_layer] [--steps 120] [--heldout 64]

1. Training queries: ``torchsgfp.sample_queries`` on the Intel map (``load_map()``), fixed seed.
   Held-out queries: ``sample_queries`` on the ACES log's map (``--heldout-map``), which nothing
   is trained on.
2. The network is :class:`experiments.learn_warm_start.Proposer`: the query's coarse-grid route,
   each interior point moved by a shared MLP of what it sees in its own frame (its neighbours and a
   patch of the coarse grid's clearance); its last layer starts at zero (the proposal is the route).
   Its only input from a map is that route and grid, so it runs on any map's.
3. Trained through :class:`torchsgfp.PlanningLayer` alone: the proposal is the layer's
   ``warm_start``; the layer plans from it, polishes to a stationary point ``W*`` of its energy
   ``E`` and differentiates implicitly. The loss, from the layer's outputs only (no planner path is
   ever a target), on the valid rows::

       loss = mean_b [ |W*_b|^2 / (M D) / move_scale^2 + length_b / |goal_b - start_b| ]

   ``W*`` is the polish's departure from the proposal (the ridge of ``E`` measures it from the
   proposal's own weights): zero when the proposal is itself stationary for ``E``, whose barrier
   keeps it clear of occupancy, so a proposal there passes plan()'s check as drawn. The length
   term asks for a short polished path. Adam, ``--batch`` queries a step.
4. Held out, one query per call, interleaved: ``plan()``'s defaults; the untrained network
   (``route``: its proposal is the coarse route itself, the same pipeline: what the network adds
   is measured against it); the imitation proposer of
   ``learn_warm_start.py`` (trained here by its own ``train`` on the planner's paths for
   ``--imitation-train`` of the same Intel training queries); and the network above, both through
   ``learn_warm_start.learned_plan`` (plan from the proposal with ``check_offset=True``, a short
   budget, the default's fallback; their time and samples include the route, the network and any
   fallback).

Writes ``result.json`` (``default``, ``imitation``, ``through_layer``: success rate, median samples
and wall time; the ratios to the default; the training curve; per-query rows) and
``learn_through_layer.png`` (training curve, samples per held-out query).
"""
from __future__ import annotations

import argparse
import math
import os
import time
import warnings

import torch

from experiments import common
from experiments.learn_warm_start import Proposer, crude_route, learned_plan, planned_targets, summary, timed, train

import torchsgfp
from torchsgfp.path import resample_by_arc_length as resample
from torchsgfp.problem import Query, route_grid

KEYS = ("default", "route", "imitation", "through_layer")  # the held-out pipelines
MOVE_SCALE = 0.02  # m: a polish departure of this rms weight costs as much as the length term's 1


def grid_of(occupancy_map, robot, start):
    """The planner's coarse grid of ``occupancy_map`` for ``robot`` (cached): the network's eyes."""
    return route_grid(occupancy_map, Query(start[:1], start[:1], robot, torchsgfp.P_SAFE, 0.0))


def layer_loss(result, start, goal):
    """The training loss of the module notes from a :class:`torchsgfp.LayerResult`: a scalar and the
    per-row ``(moved (B,), length ratio (B,))``; invalid rows count nothing."""
    moved = result.weight.square().mean(dim=(1, 2)) / MOVE_SCALE ** 2
    ratio = result.length / (goal - start).norm(dim=-1)
    valid = result.valid.to(moved.device)
    loss = torch.where(valid, moved + ratio, 0).sum() / valid.sum().clamp(min=1)
    return loss, moved.detach(), ratio.detach()


def train_through_layer(net, layer, routes, start, goal, steps: int, batch: int, lr: float, generator) -> list[dict]:
    """Adam on :func:`layer_loss`, ``batch`` random training queries a step: the curve, one record a step."""
    inputs = net.inputs(routes)
    opt = torch.optim.Adam(net.parameters(), lr=lr)
    curve = []
    for step in range(steps):
        t0 = time.perf_counter()
        pick = torch.randint(len(routes), (batch,), generator=generator)
        proposal = net(routes[pick], tuple(x[pick] for x in inputs))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the layer names its masked rows; counted below
            r = layer(start[pick], goal[pick], warm_start=proposal)
        loss, moved, ratio = layer_loss(r, start[pick], goal[pick])
        grads = torch.autograd.grad(loss, list(net.parameters()), allow_unused=True)
        for p, g in zip(net.parameters(), grads):
            p.grad = torch.zeros_like(p) if g is None else g
        grad_norm = float(torch.cat([p.grad.flatten() for p in net.parameters()]).norm())
        opt.step()
        valid = r.valid
        curve.append({"step": step, "loss": float(loss.detach()), "valid": int(valid.sum()),
                      "moved": float(moved[valid].mean()) if valid.any() else math.nan,
                      "length_ratio": float(ratio[valid].mean()) if valid.any() else math.nan,
                      "planner_samples": float(r.planned.samples.double().mean()),
                      "grad_norm": grad_norm, "time_s": time.perf_counter() - t0})
        print(f"step {step}: loss {curve[-1]['loss']:.3f} moved {curve[-1]['moved']:.3f} "
              f"length/dist {curve[-1]['length_ratio']:.3f} valid {curve[-1]['valid']}/{batch} "
              f"samples {curve[-1]['planner_samples']:.0f} |grad| {grad_norm:.2e} {curve[-1]['time_s']:.1f} s")
    return curve


def moving_mean(values, window: int = 10) -> list[float]:
    """The mean of each value and the ``window - 1`` before it (fewer at the start; NaNs skipped)."""
    out = []
    for i in range(len(values)):
        part = [v for v in values[max(0, i - window + 1):i + 1] if not math.isnan(v)]
        out.append(sum(part) / len(part) if part else math.nan)
    return out


def figure(curve, rows, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, bx) = plt.subplots(1, 2, figsize=(12, 5))
    steps = [c["step"] for c in curve]
    for key, scale, label in (("loss", 1, "loss"), ("moved", 1, "polish departure term"),
                              ("length_ratio", 1, "length / distance"),
                              ("planner_samples", 100, "layer's plan samples / 100")):
        line, = ax.plot(steps, [c[key] / scale for c in curve], lw=0.5, alpha=0.35)
        ax.plot(steps, moving_mean([c[key] / scale for c in curve]), lw=1.5, color=line.get_color(), label=label)
    ax.set_xlabel("training step (random Intel queries)")
    ax.set_title("training through the layer (thick: mean of the last 10 steps)")
    ax.legend()
    d = [r["default"]["samples"] for r in rows]
    top = max(d + [r[k]["samples"] for r in rows for k in KEYS[1:]]) * 1.05
    for key, colour in zip(KEYS[1:], ("tab:gray", "tab:orange", "tab:blue")):
        bx.scatter(d, [r[key]["samples"] for r in rows], s=12, c=colour, label=key)
    bx.plot([0, top], [0, top], "k:", lw=1)
    bx.plot([0, top], [0, top / 2], "k--", lw=0.8)
    bx.set_xlabel("samples, plan() defaults")
    bx.set_ylabel("samples from the proposal (incl. fallback)")
    bx.set_title("held-out queries, unseen map (dashed: 0.5x)")
    bx.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", help="output folder (default runs/learn_through_layer/)")
    parser.add_argument("--train", type=int, default=256, help="training queries on Intel (default 256)")
    parser.add_argument("--imitation-train", type=int, default=128,
                        help="of those, planned as the imitation proposer's targets (default 128)")
    parser.add_argument("--imitation-steps", type=int, default=1000, help="imitation training steps (default 1000)")
    parser.add_argument("--heldout", type=int, default=64, help="held-out queries (default 64)")
    parser.add_argument("--heldout-map", default=common.data_file("carmen", "aces-corrected.log.gz"),
                        help="map file of the held-out queries (default the ACES log)")
    parser.add_argument("--min-distance", type=float, default=3.0, help="least start-goal distance, m (default 3)")
    parser.add_argument("--waypoints", type=int, default=48, help="waypoints of a proposal (default 48)")
    parser.add_argument("--steps", type=int, default=120, help="training steps through the layer (default 120)")
    parser.add_argument("--batch", type=int, default=4, help="queries a training step (default 4)")
    parser.add_argument("--lr", type=float, default=1e-3, help="Adam's step (default 1e-3)")
    parser.add_argument("--num-times", type=int, default=256, help="the layer's energy grid (default 256)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the queries, the network and the planner")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    out = common.output_dir(args.out, "learn_through_layer")
    t_all = time.perf_counter()
    gen = torch.Generator().manual_seed(args.seed)
    torch.manual_seed(args.seed)  # the networks' initial weights
    m = torchsgfp.load_map()
    m.requires_grad_(False)  # this script's own map: only the network learns
    robot = torchsgfp.problem.default_robot(2).to(m.bounds().dtype)
    s_tr, g_tr = torchsgfp.sample_queries(m, args.train, robot, generator=gen, min_distance=args.min_distance)
    routes = resample(crude_route(m, robot, s_tr, g_tr), args.waypoints)
    grid = grid_of(m, robot, s_tr)
    dtype = m.bounds().dtype

    net = Proposer(grid, args.waypoints, dtype)
    layer = torchsgfp.PlanningLayer(m, robot, seed=args.seed, num_times=args.num_times, num_waypoints=64,
                                    max_iterations=15, check_every=1, step_smoothing=0.0, check_offset=True)
    t0 = time.perf_counter()
    curve = train_through_layer(net, layer, routes, s_tr, g_tr, args.steps, args.batch, args.lr, gen)
    t_layer = time.perf_counter() - t0

    imitation = Proposer(grid, args.waypoints, dtype)
    k = args.imitation_train
    r_im, w_im, t_plan = planned_targets(m, s_tr[:k], g_tr[:k], args.waypoints, args.seed)
    t0 = time.perf_counter()
    im_losses = train(imitation, r_im, w_im, args.imitation_steps, 1e-3, gen)
    t_imitation = time.perf_counter() - t0 + t_plan

    held = torchsgfp.load_map(args.heldout_map)
    s_ho, g_ho = torchsgfp.sample_queries(held, args.heldout, robot, generator=gen, min_distance=args.min_distance)
    route = Proposer(grid, args.waypoints, dtype)  # untrained: its proposal is the route itself
    net.grid = imitation.grid = route.grid = grid_of(held, robot, s_ho)
    torchsgfp.plan(held, s_ho[0], g_ho[0], robot, seed=args.seed)  # warm the caches for all three
    rows = []
    for b in range(len(s_ho)):
        s, g = s_ho[b:b + 1], g_ho[b:b + 1]
        default, t_d = timed(lambda: torchsgfp.plan(held, s, g, robot, seed=args.seed))
        row = {"start": s[0].tolist(), "goal": g[0].tolist(),
               "default": {"success": bool(default.success[0]), "samples": int(default.samples[0]), "time_s": t_d}}
        for key, proposer in (("route", route), ("imitation", imitation), ("through_layer", net)):
            (r, samples, _, fell_back), t_l = timed(lambda: learned_plan(proposer, held, robot, s, g, args.seed))
            row[key] = {"success": bool(r.success[0]), "samples": samples, "time_s": t_l, "fell_back": fell_back}
        rows.append(row)
        print(f"held-out {b}: " + "; ".join(f"{k} {row[k]['samples']} samples {row[k]['time_s']:.2f} s "
                                            f"{row[k]['success']}" for k in KEYS))
    result = {"heldout_queries": len(rows), "heldout_map": os.path.basename(args.heldout_map), "train_map": "intel",
              **{k: summary(rows, k) for k in KEYS},
              "fell_back": {k: sum(r[k]["fell_back"] for r in rows) for k in KEYS[1:]}}
    for key in KEYS:
        result[key]["mean_samples"] = sum(r[key]["samples"] for r in rows) / len(rows)
        result[key]["zero_sample_queries"] = sum(r[key]["samples"] == 0 for r in rows)
    for key in KEYS[1:]:
        for metric in ("samples", "time_s"):
            d = result["default"][f"median_{metric}"]
            result[key][f"ratio_median_{metric}"] = result[key][f"median_{metric}"] / d if d else math.nan
    result["training"] = {"through_layer_s": t_layer, "steps": args.steps, "batch": args.batch,
                          "imitation_s": t_imitation, "imitation_paths": len(r_im),
                          "imitation_loss_m2": im_losses, "curve": curve}
    result.update(total_s=time.perf_counter() - t_all, run=common.run_info(args), rows=rows,
                  timing_note="one query per call, the three interleaved, on the shared 2-core CPU")
    common.write_json(os.path.join(out, "result.json"), result)
    figure(curve, rows, os.path.join(out, "learn_through_layer.png"))
    print({k: result[k] for k in ("heldout_queries", *KEYS, "fell_back", "total_s")})
    print(f"wrote {out}/result.json and learn_through_layer.png")
    return result


if __name__ == "__main__":
    main()
