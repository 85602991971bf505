"""Closed-loop exploration in two real buildings: the robot knows only what it has scanned.

For each world (the Intel Research Lab and the ACES3 building, from their CARMEN logs):

1. The ground truth: a 5 cm log-odds grid ray-cast from every scan of the log
   (:class:`~torchsgfp.maps.raycast.LogOddsGrid`; no Hilbert map involved). Solid = occupied or
   never observed. The simulated laser casts 180 exact rays over 180 degrees in it, up to 20 m,
   with Gaussian range noise at the log's own level (measured against the grid,
   :func:`~torchsgfp.maps.raycast.range_noise`).
2. Random start/goal pairs: robot poses of the log at least 0.45 m from any solid cell (and
   whose disc reads at most 0.3 on the full map), 5 to 20 m apart, that the planner joins on the
   batch Hilbert map of the whole log (the full-map plan, whose length is the reference).
3. Each pair is driven twice (:func:`torchsgfp.exploration.explore`), routes planned on the
   online Bayesian map's mean with unobserved space optimistic: driving where the mean is safe,
   and driving only where its upper quantile ``mean + k sigma`` is (a chance constraint on what
   is executed). The 0.2 m disc drives at 1 m/s, scanning and replanning every 0.1 s of
   simulated time; where its own spot comes to read unsafe it backs up the way it came.

Collisions and near-misses (footprint closer than 5 cm) are judged on the ground truth, overall and
where the robot's surroundings were partly observed when it drove there
(:func:`~torchsgfp.exploration.partly_observed`). ``paired`` compares the two modes on the pairs
both reached: the quantile's driven length and simulated time over the mean's.

    python -m experiments.explore [--out DIR] [--pairs 20] [--first 0] [--worlds intel aces] [--k 1.645]

``--pairs N`` draws the same first N pairs whatever N (``--pairs 10`` and ``--pairs 20 --first 10``
split a run of 20 over two processes; ``--merge DIR [DIR ...]`` then joins their ``result.json``
files into one table under ``--out``).

Writes ``DIR/result.json`` and ``DIR/explore.gif`` (one run on Intel, upper-quantile planning);
default ``runs/explore``.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import time

import torch

import torchsgfp
from experiments.common import data_file, git_state, output_dir, write_json
from torchsgfp.exploration import SimulatedLaser, explore
from torchsgfp.maps import carmen_map, intel_log, read_carmen
from torchsgfp.maps.raycast import LogOddsGrid, range_noise

WORLDS = {"intel": intel_log, "aces": lambda: data_file("carmen", "aces-corrected.log.gz"),
          "freiburg079": lambda: data_file("carmen", "freiburg-079-corrected.log.gz")}
RADIUS, SPEED, PERIOD, MAX_RANGE = 0.2, 1.0, 0.1, 20.0
CLEARANCE = 0.45  # m from solid cells, for a pose to be a start or goal


def building_box(world: LogOddsGrid) -> torch.Tensor:
    """``(2, 2)`` box of the occupied cells, metres: the region every episode may plan in (a crop
    of 6 m around the start-goal box cut off Intel corridors that the full-map plan takes)."""
    occ = torch.nonzero(world.occupied).double()
    return torch.stack([world.lower + occ.amin(0) * world.cell, world.lower + (occ.amax(0) + 1) * world.cell])


def pick_pairs(scans, walls, full_map, count: int, seed: int) -> list[dict]:
    """``count`` start/goal pairs of log poses that the full-map plan joins; see the module doc."""
    gen = torch.Generator().manual_seed(seed)
    first = torch.unique_consecutive(scans.scan, return_counts=True)[1].cumsum(0) - 1
    poses = torch.unique(scans.origin[first].float(), dim=0)
    with torch.no_grad():  # clear of the true walls, and free on the full map too
        free = full_map(torchsgfp.DiscRobot(RADIUS)(poses)).amax(-1) <= 0.3
    poses = poses[(walls(poses) >= CLEARANCE) & free]
    pairs, tries = [], 0
    while len(pairs) < count and tries < 50 * count:
        tries += 1
        i, j = torch.randint(len(poses), (2,), generator=gen).tolist()
        start, goal = poses[i], poses[j]
        if not 5.0 <= float((start - goal).norm()) <= 20.0:
            continue
        r = torchsgfp.plan(full_map, start, goal, seed=seed + tries)
        if bool(r.success[0]):
            pairs.append({"start": start, "goal": goal, "full_map_length": float(r.length[0])})
    return pairs


def setup(name: str, count: int, seed: int):
    """One world of :data:`WORLDS`: ``(log path, ground truth, its wall distances, the simulated
    laser, the building's box, count start/goal pairs, seconds the ground truth took)``."""
    log = WORLDS[name]()
    scans = read_carmen(log)
    t0 = time.perf_counter()
    world = LogOddsGrid.from_scans(scans)
    truth_s = time.perf_counter() - t0
    walls = world.wall_distance()
    noise = range_noise(scans.select(torch.arange(0, scans.num_scans, 10)), world, MAX_RANGE)
    laser = SimulatedLaser(world, max_range=MAX_RANGE, noise=noise)
    print(f"{name}: ground truth {tuple(world.log_odds.shape)} cells in {truth_s:.0f} s, laser noise "
          f"{noise * 100:.1f} cm", flush=True)
    pairs = pick_pairs(scans, walls, carmen_map(log), count, seed)
    print(f"{name}: {len(pairs)} start/goal pairs", flush=True)
    return log, world, walls, laser, building_box(world), pairs, truth_s


def drive(world, walls, laser, box, pair: dict, k: float | None, seed: int, frame_every: int = 0):
    """One episode of ``pair`` (:func:`torchsgfp.exploration.explore`), driving where the mean
    (``k`` None) or the ``k``-sigma quantile is safe; the time limit is 30 s plus three times the
    full-map plan's driving time."""
    limit = 30.0 + 3 * pair["full_map_length"] / SPEED
    return explore(world, walls, laser, pair["start"], pair["goal"], box, quantile=k, radius=RADIUS,
                   speed=SPEED, period=PERIOD, time_limit=limit, seed=seed, frame_every=frame_every)


def stats_ms(seconds: list[float]) -> dict:
    s = sorted(seconds)
    return {"median": 1e3 * statistics.median(s), "p95": 1e3 * s[int(0.95 * (len(s) - 1))],
            "mean": 1e3 * statistics.mean(s), "count": len(s)} if s else {}


def summarise(runs: list[dict]) -> dict:
    latency = [x for r in runs for x in r["latency"]]
    cpu = [x for r in runs for x in r["latency_cpu"]]
    reached = [r for r in runs if r["reached"]]
    kinds = {k: sum(r["replans"][k] for r in runs) for k in runs[0]["replans"]} if runs else {}
    return {
        "episodes": len(runs), "reach_rate": len(reached) / max(1, len(runs)),
        "collisions": sum(r["collisions"] for r in runs),
        "episodes_with_collision": sum(r["collisions"] > 0 for r in runs),
        "near_misses": sum(r["near_misses"] for r in runs),
        "episodes_with_near_miss": sum(r["near_misses"] > 0 for r in runs),
        "partly_observed_configurations": sum(r["partly_observed"] for r in runs),
        "driven_configurations": sum(r["configurations"] for r in runs),
        "partly_observed_near_misses": sum(r["partly_near_misses"] for r in runs),
        "episodes_with_partly_observed_near_miss": sum(r["partly_near_misses"] > 0 for r in runs),
        "partly_observed_min_clearance_m": min((math.inf if r["partly_min_clearance"] is None else r["partly_min_clearance"]
                                                for r in runs), default=math.inf),  # None: inf read back by --merge
        "failures": {r["pair"]: r["reason"] for r in runs if not r["reached"]},
        "min_clearance_m": min((r["min_clearance"] for r in runs), default=math.nan),
        "median_min_clearance_m": statistics.median(r["min_clearance"] for r in runs) if runs else math.nan,
        "driven_over_full_map_length": {
            "median": statistics.median(r["driven"] / r["full_map_length"] for r in reached) if reached else math.nan,
            "mean": statistics.mean(r["driven"] / r["full_map_length"] for r in reached) if reached else math.nan},
        "driven_m_mean": statistics.mean(r["driven"] for r in reached) if reached else math.nan,
        "sim_time_s_mean": statistics.mean(r["sim_time_s"] for r in reached) if reached else math.nan,
        "wall_time_s_mean": statistics.mean(r["wall_s"] for r in runs) if runs else math.nan,
        "replans": kinds, "retreat_steps": sum(r["retreat_steps"] for r in runs),
        "replan_latency_ms": stats_ms(latency), "replan_cpu_ms": stats_ms(cpu),
        "replans_per_s": len(latency) / sum(latency) if latency else math.nan,
        "replans_per_cpu_s": len(cpu) / sum(cpu) if cpu else math.nan,
        "cpu_s_mean": statistics.mean(r["cpu_s"] for r in runs) if runs else math.nan,
    }


def paired(mean_runs: list[dict], quantile_runs: list[dict]) -> dict:
    """The quantile mode against the mean on the pairs both reached: medians of the ratios of
    driven length and of simulated time (quantile / mean)."""
    both = [(a, b) for a, b in zip(mean_runs, quantile_runs) if a["reached"] and b["reached"]]
    if not both:
        return {"pairs": 0}
    return {"pairs": len(both),
            "driven_ratio_median": statistics.median(b["driven"] / a["driven"] for a, b in both),
            "sim_time_ratio_median": statistics.median(b["sim_time_s"] / a["sim_time_s"] for a, b in both),
            "cpu_ratio_median": statistics.median(b["cpu_s"] / a["cpu_s"] for a, b in both)}


def world_summary(runs: dict[str, list[dict]]) -> dict:
    """Per mode, :func:`summarise` of its runs; the :func:`paired` comparison; and the runs."""
    return {**{m: summarise(rs) for m, rs in runs.items()}, "paired": paired(runs["mean"], runs["upper_quantile"]),
            "runs": runs}


def merge(dirs: list[str], out: str) -> None:
    """Join the ``result.json`` of runs split over processes (``--first``) into ``out/result.json``:
    each world's runs in pair order, summarised again; every part's settings and commit kept."""
    parts = []
    for d in dirs:
        with open(os.path.join(d, "result.json")) as f:
            parts.append(json.load(f))
    merged = {"merged_from": [{"dir": d, "git": p["git"], "load_average_1min": p.get("load_average_1min"),
                               "total_wall_s": p.get("total_wall_s"),
                               "worlds": {w: v["pairs_done"] for w, v in p["worlds"].items()}}
                              for d, p in zip(dirs, parts)],
              **{k: parts[0][k] for k in ("torch", "threads", "pairs_per_world", "k", "robot_radius_m", "speed_m_s",
                                          "period_s", "laser_max_range_m")}, "worlds": {}}
    for name in dict.fromkeys(w for p in parts for w in p["worlds"]):
        worlds = [p["worlds"][name] for p in parts if name in p["worlds"]]
        runs = {m: sorted((r for w in worlds for r in w["runs"][m]), key=lambda r: r["pair"]) for m in worlds[0]["runs"]}
        for m, rs in runs.items():
            seen = [r["pair"] for r in rs]
            if len(set(seen)) != len(seen):
                raise SystemExit(f"error: --merge: {name} pairs {sorted(seen)} of mode {m} are driven twice")
        first = worlds[0]
        merged["worlds"][name] = {k: first[k] for k in ("log", "truth_cells", "truth_build_s", "laser_noise_m", "pairs")}
        merged["worlds"][name].update(pairs_done=len(runs["mean"]), **world_summary(runs))
    write_json(os.path.join(out, "result.json"), merged)
    print(table(merged))
    print(f"wrote {out}/result.json")


def table(result: dict) -> str:
    """The README's table of ``result`` (a result.json): a row per world and mode, Markdown."""
    head = ("world, pairs", "drive where safe on", "reached", "collisions", "episodes with a near-miss (< 5 cm)",
            "partly observed configurations / driven", "near-misses there",
            "clearance: least / median of each episode's least [m]", "least clearance where partly observed [m]",
            "driven / full-map plan (median)", "simulated time per episode reached, mean [s]",
            "replan latency median / p95 [ms] (CPU)", "replans per s (per CPU s)",
            "kept / warm / fresh / partial / held / refused / unreachable", "periods backing up",
            "time per episode [s] (CPU)")
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for name, w in result["worlds"].items():
        for mode in ("mean", "upper_quantile"):
            x = w[mode]
            lat, cpu = x["replan_latency_ms"], x["replan_cpu_ms"]
            lines.append("| " + " | ".join(str(v) for v in (
                f"{name} ({w['pairs_done']})", mode.replace("_", " "), f"{round(x['reach_rate'] * x['episodes'])}/{x['episodes']}",
                x["collisions"], x["episodes_with_near_miss"],
                f"{x['partly_observed_configurations']} / {x['driven_configurations']}", x["partly_observed_near_misses"],
                f"{x['min_clearance_m']:.3f} / {x['median_min_clearance_m']:.3f}", f"{x['partly_observed_min_clearance_m']:.3f}",
                f"{x['driven_over_full_map_length']['median']:.2f}", f"{x['sim_time_s_mean']:.1f}",
                f"{lat['median']:.0f} / {lat['p95']:.0f} ({cpu['median']:.0f} / {cpu['p95']:.0f})",
                f"{x['replans_per_s']:.1f} ({x['replans_per_cpu_s']:.1f})", " / ".join(str(v) for v in x["replans"].values()),
                x["retreat_steps"], f"{x['wall_time_s_mean']:.0f} ({x['cpu_s_mean']:.0f})")) + " |")
    return "\n".join(lines)


def animate(world: LogOddsGrid, episode, region: torch.Tensor, goal: torch.Tensor, path: str) -> None:
    """A GIF of ``episode``'s snapshots over the ground truth (matplotlib's PillowWriter)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.animation import PillowWriter

    ij = ((region - world.lower) / world.cell).long()
    walls = world.solid()[ij[0, 0]:ij[1, 0], ij[0, 1]:ij[1, 1]].T.float().numpy()
    extent = [float(region[0, 0]), float(region[1, 0]), float(region[0, 1]), float(region[1, 1])]
    fig, ax = plt.subplots(figsize=(6, 6 * (extent[3] - extent[2]) / max(1e-6, extent[1] - extent[0]) + 0.5))
    writer = PillowWriter(fps=8)
    with writer.saving(fig, path, dpi=70):
        for frame in episode.frames:
            ax.clear()
            ax.imshow(walls, origin="lower", extent=extent, cmap="Greys", vmin=0, vmax=1.5)
            if frame["path"] is not None:
                ax.plot(frame["path"][:, 0], frame["path"][:, 1], "-", color="tab:blue", lw=1, label="plan")
            ax.plot(frame["trajectory"][:, 0], frame["trajectory"][:, 1], "-", color="tab:red", lw=1.5, label="driven")
            ax.add_patch(plt.Circle(frame["pose"].tolist(), RADIUS, color="tab:red", fill=False))
            ax.plot(*goal.tolist(), "g*", ms=10)
            ax.set_xlim(extent[:2]), ax.set_ylim(extent[2:]), ax.set_aspect("equal")
            ax.set_title(f"t = {frame['time']:.1f} s")
            writer.grab_frame()
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", default=None)
    parser.add_argument("--pairs", type=int, default=20, help="start/goal pairs per world")
    parser.add_argument("--first", type=int, default=0, help="drive the pairs from this one on (the same pairs: "
                        "to split a run over processes)")
    parser.add_argument("--worlds", nargs="+", default=["intel", "aces"], choices=sorted(WORLDS))
    parser.add_argument("--k", type=float, default=1.645, help="sigmas of the upper quantile (1.645: 95 %%)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--no-gif", action="store_true")
    parser.add_argument("--merge", nargs="+", metavar="DIR", help="join the result.json of these runs into --out; "
                        "drive nothing")
    args = parser.parse_args()
    out = output_dir(args.out, "explore")
    if args.merge:
        return merge(args.merge, out)
    t_start = time.perf_counter()
    result = {"torch": torch.__version__, "threads": torch.get_num_threads(), "git": git_state(), "pairs_per_world": args.pairs,
              "k": args.k, "robot_radius_m": RADIUS, "speed_m_s": SPEED, "period_s": PERIOD,
              "laser_max_range_m": MAX_RANGE, "worlds": {}}
    for name in args.worlds:
        log, world, walls, laser, box, pairs, truth_s = setup(name, args.pairs, args.seed)
        noise = laser.noise
        modes = {"mean": None, "upper_quantile": args.k}
        runs = {m: [] for m in modes}
        for p, pair in enumerate(pairs):
            if p < args.first:
                continue
            for mode, k in modes.items():
                gif = not args.no_gif and name == args.worlds[0] and p == 0 and k is not None
                t0, c0 = time.perf_counter(), time.process_time()
                ep = drive(world, walls, laser, box, pair, k, args.seed + p, frame_every=5 if gif else 0)
                wall, cpu = time.perf_counter() - t0, time.process_time() - c0
                if gif:
                    animate(world, ep, box, pair["goal"],
                            os.path.join(out, "explore.gif"))
                runs[mode].append({"pair": p, "start": pair["start"].tolist(), "goal": pair["goal"].tolist(),
                                   "full_map_length": pair["full_map_length"], "reached": ep.reached,
                                   "reason": ep.reason, "driven": ep.driven, "sim_time_s": ep.steps * PERIOD,
                                   "wall_s": wall, "cpu_s": cpu,
                                   "collisions": ep.collisions, "near_misses": ep.near_misses,
                                   "min_clearance": ep.min_clearance, "configurations": len(ep.trajectory),
                                   "partly_observed": int(ep.partly_observed.sum()),
                                   "partly_near_misses": ep.partly_near_misses,
                                   "partly_min_clearance": ep.partly_min_clearance, "stuck_steps": ep.stuck_steps,
                                   "retreat_steps": ep.retreat_steps,
                                   "replans": ep.replans, "latency": ep.latency, "latency_cpu": ep.latency_cpu})
                print(f"{name} pair {p} {mode}: reached {ep.reached}{'' if ep.reached else ' (' + ep.reason[:200] + ')'}, "
                      f"{ep.driven:.1f} m driven (full-map plan {pair['full_map_length']:.1f} m), {ep.collisions} "
                      f"collisions, {ep.near_misses} near-misses ({ep.partly_near_misses} partly observed), min "
                      f"clearance {ep.min_clearance:.3f} m, {ep.replans}, {wall:.0f} s ({cpu:.0f} s CPU)", flush=True)
            # after every pair: result.json always holds every finished pair
            result["worlds"][name] = {"log": os.path.basename(log), "truth_cells": list(world.log_odds.shape),
                                      "truth_build_s": truth_s, "laser_noise_m": noise, "pairs": len(pairs),
                                      "pairs_done": p + 1 - args.first, "first_pair": args.first,
                                      **world_summary(runs)}
            result["total_wall_s"] = time.perf_counter() - t_start
            result["load_average_1min"] = os.getloadavg()[0]
            write_json(os.path.join(out, "result.json"), result)
    print(f"wrote {out}/result.json in {result['total_wall_s']:.0f} s")


if __name__ == "__main__":
    main()
