"""A small network learns to turn the crude route into the planned path; the planner starts from it.

    python -m experiments.learn_warm_start [--out runs/learn_warm_start] [--train 512] [--heldout 64]

1. Random queries: pairs of the log's robot poses (free for the 0.2 m disc, at least
   ``--min-distance`` apart), split into training pairs and held-out pairs that share no pair.
2. Targets: ``torchsgfp.plan`` (defaults, batches of 64) on the training queries. Each safe
   path's target for a route point is the path's nearest point to it: where the planner took that
   stretch of the route.
3. The network (:class:`Proposer`): the query's crude route (the planner's own coarse-grid route,
   :func:`torchsgfp.problem.offset_waypoints`), resampled at ``--waypoints`` points; each interior
   point moves by a small MLP of what it sees in its own frame (along the route and across it):
   its neighbours' offsets and a 9 x 9 patch, 2 m across, of the coarse grid's clearance. One
   MLP serves every point, so 512 training paths give some 23,000 examples, and the network learns
   local moves (round a corner, off a wall) rather than the map's coordinates. Trained by mean
   squared error; its last layer starts at zero: before training the proposal is the route itself.
4. Held out, one query per call, default and learned interleaved: the default is
   ``plan(map, start, goal)``; the learned pipeline searches the route, runs the network and plans
   from its proposal (``plan(..., offset=proposal, lr=WARM_LR, max_iterations=WARM_ITERATIONS,
   check_every=WARM_CHECK_EVERY, step_smoothing=0, check_offset=True)``: a proposal that passes
   the dense check and the footprint certificate as drawn comes back after 0 iterations; one near
   the answer takes a 5x smaller first step, is tested for convergence after every iteration, gets
   a short budget, and steps plainly: the smoothing metric damps the small local corrections a
   proposal needs); if that plan is not a success it falls back to the default's own call
   (``plan(map, start, goal)``: the same route, options and seed). Its time and samples include the route search, the network and
   any fallback.

Writes ``result.json`` (``heldout_queries``, ``default`` and ``learned``: success rate, median
samples, median wall time; per-query rows; training figures) and ``learn_warm_start.png``.
"""
from __future__ import annotations

import argparse
import math
import os
import statistics
import time

import torch
from torch import nn

from experiments import common  # noqa: E402

import torchsgfp  # noqa: E402
from torchsgfp.maps import intel_log, read_carmen  # noqa: E402
from torchsgfp.optim import RobbinsMonro  # noqa: E402
from torchsgfp.path import resample_by_arc_length as resample  # noqa: E402
from torchsgfp.problem import Query, default_robot, offset_waypoints, route_grid  # noqa: E402
from torchsgfp.viz import draw_map  # noqa: E402

WARM_LR = RobbinsMonro(0.002, tau=50.0, kappa=0.6)  # the default schedule starts at 0.01
WARM_ITERATIONS = 15  # budget of a plan from a proposal before falling back (300 samples)
WARM_CHECK_EVERY = 1  # a proposal near the answer converges at once: test after every iteration (default 3)
DENSE = 1024  # points a planned path is resampled at before its nearest points are taken


def log_poses(occupancy_map, robot, p_free: float = 0.3) -> torch.Tensor:
    """The robot's position at the end of each scan of the Intel log where the disc is free, ``(P, 2)``."""
    scans = read_carmen(intel_log())
    poses = scans.origin[torch.unique_consecutive(scans.scan, return_counts=True)[1].cumsum(0) - 1]
    poses = poses.to(occupancy_map.bounds())
    with torch.no_grad():
        return poses[occupancy_map(robot(poses)).amax(-1) <= p_free]


def draw_pairs(poses: torch.Tensor, n_train: int, n_heldout: int, min_distance: float, generator):
    """Disjoint training and held-out index pairs ``(n, 2)`` of distinct poses ``min_distance`` apart."""
    seen, pairs = set(), []
    while len(pairs) < n_train + n_heldout:
        i, j = torch.randint(len(poses), (2,), generator=generator).tolist()
        if i == j or (i, j) in seen or float((poses[i] - poses[j]).norm()) < min_distance:
            continue
        seen.add((i, j))
        pairs.append((i, j))
    pairs = torch.tensor(pairs)
    return pairs[:n_train], pairs[n_train:]


class Proposer(nn.Module):
    """A crude route ``(B, K, 2)`` (metres, from start to goal) -> a proposed path ``(B, K, 2)``.

    Each interior point ``i`` is described in its own frame (unit tangent ``(p[i+1] - p[i-1])`` and
    its normal): the offsets of its ``neighbours`` on either side, and the planner's coarse grid
    (:func:`torchsgfp.problem.route_grid`: the map inflated by the robot's radius) on a ``patch x
    patch`` grid of ``step`` metres around it, read as ``1 - min(clearance, 1 m)`` (its distance
    transform, :meth:`~torchsgfp.offset.CoarseGrid.clearance`: cheaper than the map and already
    about the robot). A shared MLP maps that to a move of at most ``reach`` metres per axis in the
    same frame; the ends stay exact. The grid is read, not trained.
    """

    def __init__(self, grid, num_waypoints: int, dtype: torch.dtype, hidden: int = 128, reach: float = 1.0,
                 patch: int = 9, step: float = 0.25, neighbours: int = 3):
        super().__init__()
        self.grid = grid
        self.num_waypoints, self.reach, self.neighbours = num_waypoints, reach, neighbours
        side = (torch.arange(patch, dtype=dtype) - (patch - 1) / 2) * step
        self.register_buffer("patch", torch.stack(torch.meshgrid(side, side, indexing="ij"), -1).reshape(-1, 2))
        self.mlp = nn.Sequential(nn.Linear(4 * neighbours + patch * patch, hidden), nn.SiLU(),
                                 nn.Linear(hidden, hidden), nn.SiLU(), nn.Linear(hidden, 2)).to(dtype)
        nn.init.zeros_(self.mlp[-1].weight)
        nn.init.zeros_(self.mlp[-1].bias)

    def inputs(self, route: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``route (B, K, 2)`` -> per interior point ``(B, K - 2, 4 n + patch^2)`` inputs and frames
        ``(B, K - 2, 2, 2)`` (columns: tangent, normal)."""
        K = route.shape[1]
        tangent = route[:, 2:] - route[:, :-2]
        tangent = tangent / tangent.norm(dim=-1, keepdim=True).clamp_min(1e-9)
        frame = torch.stack([tangent, torch.stack([-tangent[..., 1], tangent[..., 0]], -1)], -1)
        point = route[:, 1:-1]
        inner = torch.arange(1, K - 1, device=route.device)
        shifts = [j for j in range(-self.neighbours, self.neighbours + 1) if j]
        near = [((route[:, (inner + j).clamp(0, K - 1)] - point).unsqueeze(-2) @ frame).squeeze(-2) for j in shifts]
        with torch.no_grad():
            where = point.unsqueeze(-2) + self.patch @ frame.transpose(-1, -2)  # (B, K - 2, patch^2, 2)
            seen = 1 - self.grid.clearance(where)[0].clamp(max=1.0)
        return torch.cat(near + [2 * seen - 1], -1), frame

    def forward(self, route: torch.Tensor, inputs: tuple[torch.Tensor, torch.Tensor] | None = None) -> torch.Tensor:
        x, frame = self.inputs(route) if inputs is None else inputs
        move = (frame @ (self.reach * torch.tanh(self.mlp(x))).unsqueeze(-1)).squeeze(-1)
        return torch.cat([route[:, :1], route[:, 1:-1] + move, route[:, -1:]], 1)


def nearest_points(routes: torch.Tensor, paths: torch.Tensor) -> torch.Tensor:
    """For each point of ``routes (B, K, 2)``, the nearest of ``paths (B, P, 2)`` (densely sampled)."""
    i = torch.cdist(routes, paths).argmin(-1)
    return paths.gather(1, i.unsqueeze(-1).expand(-1, -1, paths.shape[-1]))


def crude_route(occupancy_map, robot, start, goal):
    """The planner's coarse-grid route for queries ``(B, 2)``: waypoints ``(B, K', 2)``. The query is
    not validated here: the ``plan()`` call that follows does that (a start or goal in the map's
    dtype and on its device, as ``plan()`` would convert them)."""
    like = occupancy_map.bounds()
    robot = default_robot(2).to(like.dtype) if robot is None else robot
    query = Query(start.to(like), goal.to(like), robot, 0.45, time.perf_counter())
    return offset_waypoints(occupancy_map, query, "search")[0]


def planned_targets(occupancy_map, start, goal, num_waypoints: int, seed: int, batch: int = 64):
    """Plan the training queries; keep the safe ones: ``(routes, targets)`` (the routes resampled, the
    paths' nearest points to them: :func:`nearest_points`) and the seconds."""
    keep_r, keep_w = [], []
    t0 = time.perf_counter()
    for k in range(0, len(start), batch):
        s, g = start[k:k + batch], goal[k:k + batch]
        r = torchsgfp.plan(occupancy_map, s, g, seed=seed)
        ok = r.success.to(start.device)
        routes = resample(crude_route(occupancy_map, None, s, g)[ok], num_waypoints)
        keep_r.append(routes)
        keep_w.append(nearest_points(routes, resample(r.waypoints[ok], DENSE)))
        print(f"  planned training queries {k + len(ok)}/{len(start)}: {int(ok.sum())} safe")
    return torch.cat(keep_r), torch.cat(keep_w), time.perf_counter() - t0


def sweep_targets(folder: str, occupancy_map, num_waypoints: int, planner: str = "ours"):
    """The safe paths of a sweep's output (``torchsgfp.sweep.PlanDataset``) as training targets:
    ``(routes, targets)`` as :func:`planned_targets`, and 0 seconds of planning here (the sweep did it)."""
    from torchsgfp.sweep import PlanDataset
    data = PlanDataset(folder, planner=planner, success_only=True, dtype=occupancy_map.weight.dtype)
    if len(data) == 0:
        raise SystemExit(f"{folder}: no safe '{planner}' paths to train on")
    items = [data[i] for i in range(len(data))]
    start, goal = torch.stack([x["start"] for x in items]), torch.stack([x["goal"] for x in items])
    paths = torch.stack([x["waypoints"] for x in items])
    print(f"  {len(items)} safe paths from the sweep in {folder}")
    routes = resample(crude_route(occupancy_map, None, start, goal), num_waypoints)
    return routes, nearest_points(routes, resample(paths, DENSE)), 0.0


def train(net: Proposer, routes, target, steps: int, lr: float, generator) -> list[float]:
    """Adam on the mean squared waypoint error (m^2), mini-batches of 128; the loss every 100 steps.
    The network's inputs (neighbours, clearance patches) are computed once: the routes do not change."""
    inputs = net.inputs(routes)
    opt = torch.optim.Adam(net.parameters(), lr=lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, steps)
    losses = []
    for step in range(steps):
        pick = torch.randint(len(routes), (128,), generator=generator)
        loss = (net(routes[pick], tuple(x[pick] for x in inputs)) - target[pick]).square().sum(-1).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        sched.step()
        if step % 100 == 0 or step == steps - 1:
            losses.append(float(loss.detach()))
    return losses


def learned_plan(net, occupancy_map, robot, start, goal, seed: int):
    """The learned pipeline for one query: ``(PlanResult, samples, proposal (1, K, 2), fell_back)``."""
    route = crude_route(occupancy_map, robot, start, goal)
    with torch.no_grad():
        proposal = net(resample(route, net.num_waypoints))
    warm = torchsgfp.plan(occupancy_map, start, goal, robot, seed=seed, offset=proposal, lr=WARM_LR,
                          max_iterations=WARM_ITERATIONS, check_every=WARM_CHECK_EVERY, step_smoothing=0.0,
                          check_offset=True)
    if bool(warm.success[0]):
        return warm, int(warm.samples[0]), proposal, False
    r = torchsgfp.plan(occupancy_map, start, goal, robot, seed=seed)  # the default's own call
    return r, int(warm.samples[0] + r.samples[0]), proposal, True


def timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0


def figures(occupancy_map, rows, heldout_s, heldout_g, proposals, finals, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, bx) = plt.subplots(1, 2, figsize=(13, 6))
    draw_map(occupancy_map, ax, occupancy_map.bounds().cpu().double())
    for b in range(min(6, len(proposals))):
        p, f = proposals[b].cpu(), finals[b].cpu()
        line, = ax.plot(p[:, 0], p[:, 1], "--", lw=1)
        ax.plot(f[:, 0], f[:, 1], "-", lw=1.5, color=line.get_color())
        ax.plot(*heldout_s[b].cpu(), "o", color=line.get_color())
        ax.plot(*heldout_g[b].cpu(), "*", color=line.get_color(), ms=10)
    ax.set_title("held-out queries: proposal (dashed), planned path (solid)")
    d = [r["default"]["samples"] for r in rows]
    l_ = [r["learned"]["samples"] for r in rows]
    top = max(d + l_) * 1.05
    bx.scatter(d, l_, s=14, c=["tab:red" if r["learned"]["fell_back"] else "tab:blue" for r in rows])
    bx.plot([0, top], [0, top], "k:", lw=1)
    bx.plot([0, top], [0, top / 2], "k--", lw=0.8)
    bx.set_xlabel("samples, default offset")
    bx.set_ylabel("samples, learned proposal (red: fell back)")
    bx.set_title("time samples per held-out query (dashed: 0.5x)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def summary(rows, key: str) -> dict:
    part = [r[key] for r in rows]
    return {"success_rate": sum(p["success"] for p in part) / len(part),
            "median_samples": statistics.median(p["samples"] for p in part),
            "median_time_s": statistics.median(p["time_s"] for p in part)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", help="output folder (default runs/learn_warm_start/)")
    parser.add_argument("--train", type=int, default=512, help="training queries (default 512)")
    parser.add_argument("--heldout", type=int, default=64, help="held-out queries (default 64)")
    parser.add_argument("--min-distance", type=float, default=3.0, help="least start-goal distance, m (default 3)")
    parser.add_argument("--waypoints", type=int, default=48, help="waypoints of a proposal (default 48)")
    parser.add_argument("--steps", type=int, default=3000, help="training steps (default 3000)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the queries, the network and the planner")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    parser.add_argument("--train-from", metavar="SWEEP_DIR",
                        help="train on a sweep's safe paths (experiments/sweeps/warm_start_intel.yaml) "
                             "instead of planning --train queries here")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    out = common.output_dir(args.out, "learn_warm_start")
    t_all = time.perf_counter()
    gen = torch.Generator().manual_seed(args.seed)
    m, robot = common.intel_setup()
    poses = log_poses(m, robot)
    train_pairs, held_pairs = draw_pairs(poses, args.train, args.heldout, args.min_distance, gen)
    if args.train_from:
        r_tr, w_tr, t_plan = sweep_targets(args.train_from, m, args.waypoints)
    else:
        r_tr, w_tr, t_plan = planned_targets(m, poses[train_pairs[:, 0]], poses[train_pairs[:, 1]],
                                             args.waypoints, args.seed)
    grid = route_grid(m, Query(poses[:1], poses[1:2], robot, 0.45, 0.0))  # the planner's own (cached)
    net = Proposer(grid, args.waypoints, m.bounds().dtype)
    t0 = time.perf_counter()
    losses = train(net, r_tr, w_tr, args.steps, 1e-3, gen)
    t_train = time.perf_counter() - t0
    print(f"trained on {len(r_tr)} paths in {t_train:.1f} s: loss {losses[0]:.2f} -> {losses[-1]:.3f} m^2")

    s_ho, g_ho = poses[held_pairs[:, 0]], poses[held_pairs[:, 1]]
    torchsgfp.plan(m, s_ho[0], g_ho[0], robot, seed=args.seed)  # warm caches (the coarse grid) for both
    rows, proposals, finals = [], [], []
    for b in range(len(s_ho)):
        s, g = s_ho[b:b + 1], g_ho[b:b + 1]
        default, t_d = timed(lambda: torchsgfp.plan(m, s, g, robot, seed=args.seed))
        (learned, samples, proposal, fell_back), t_l = timed(lambda: learned_plan(net, m, robot, s, g, args.seed))
        proposals.append(proposal[0])
        finals.append(learned.waypoints[0])
        rows.append({"start": s[0].tolist(), "goal": g[0].tolist(),
                     "default": {"success": bool(default.success[0]), "samples": int(default.samples[0]),
                                 "time_s": t_d, "reason": default.reason[0]},
                     "learned": {"success": bool(learned.success[0]), "samples": samples,
                                 "time_s": t_l, "fell_back": fell_back, "reason": learned.reason[0]}})
        r = rows[-1]
        print(f"held-out {b}: default {r['default']['samples']} samples {t_d:.3f} s {r['default']['success']}; "
              f"learned {r['learned']['samples']} samples {t_l:.3f} s {r['learned']['success']}"
              + (" (fell back)" if fell_back else ""))
    result = {"heldout_queries": len(rows), "default": summary(rows, "default"), "learned": summary(rows, "learned"),
              "fell_back": sum(r["learned"]["fell_back"] for r in rows),
              "training": {"queries": args.train, "safe_paths_used": len(r_tr), "planning_s": t_plan,
                           "training_s": t_train, "loss_m2": losses},
              "warm_lr": repr(WARM_LR), "warm_iterations": WARM_ITERATIONS, "warm_check_every": WARM_CHECK_EVERY, "total_s": time.perf_counter() - t_all,
              "timing_note": "one query per call, default and learned interleaved, on the shared 2-core CPU",
              "run": common.run_info(args), "rows": rows}
    for key in ("samples", "time_s"):
        d, l_ = result["default"][f"median_{key}"], result["learned"][f"median_{key}"]
        result[f"ratio_median_{key}"] = l_ / d if d else math.nan
    common.write_json(os.path.join(out, "result.json"), result)
    figures(m, rows, s_ho, g_ho, proposals, finals, os.path.join(out, "learn_warm_start.png"))
    print({k: result[k] for k in ("heldout_queries", "default", "learned", "fell_back", "total_s")})
    print(f"wrote {out}/result.json and learn_warm_start.png")


if __name__ == "__main__":
    main()
