"""Benchmark of the core: the Hilbert map on Intel, and planning the default query.

    python -m experiments.bench_core [--out runs/bench_core.json]

1. Hilbert map under the protocol of the original Hilbert-map work: 10% of the scans held out in
   blocks of 40 consecutive scans; ROC AUC on their hit (occupied) and free points; training
   time; point queries per second (no autograd; batches of 1M points, 50k for dense features).
2. The default query (-2.0, -0.5) -> (12.0, -8.0) with the map already built: max occupancy,
   length, samples and wall time over 5 seeds (after one warm-up call that fills the coarse-grid
   cache; the cold call is reported separately).
   Then every log of ``bench_maps.py`` (Intel, ACES, Freiburg 079 and the simulated 300 x 300 m
   campus), each in its own process: held-out AUC, training time, peak memory, feature storage.
3. A batch of 64 random queries (robot poses from the log, so each lies in free space) in one call.
4. ``compile``: the map query eager and under ``torch.compile``; the default query and that batch with
   ``plan(compile=True)`` (the per-iteration step compiled too), and how many graphs compiled after the warm-up.
5. ``fail_fast``: a query whose goal lies in a pocket no route reaches, and how fast it fails.
6. ``smooth``: how much the plans wiggle (``torchsgfp.smoothness``) and how far they keep from walls,
   with the default options and with the paper's plain step, on 64 random pairs of each of
   ``--smooth-logs`` (default Intel, ACES, Freiburg 079; ``willow``: the Willow Garage ROS map),
   drawn with ``--smooth-seed`` (default 0).

``--sections`` runs some of them (default all).
"""
from __future__ import annotations

import argparse
import os
import statistics
import time

import torch

import torchsgfp
from experiments.bench_maps import LOGS, bench_logs
from experiments.common import data_file, write_json
from torchsgfp.maps import HilbertMap, intel_log, read_carmen, training_points
from torchsgfp.maps.evaluation import roc_auc, scan_block_split

START, GOAL = (-2.0, -0.5), (12.0, -8.0)


def bench_map(variants: dict[str, dict], seed: int = 0) -> dict:
    gen = torch.Generator().manual_seed(seed)
    scans = read_carmen(intel_log())
    train, test = scan_block_split(scans, 0.1, 40, gen)
    points, labels = training_points(train, generator=gen)
    test_points, test_labels = training_points(test, generator=gen)
    out = {"train_points": len(points), "test_points": len(test_points)}
    for name, options in variants.items():
        t0 = time.perf_counter()
        m = HilbertMap(**options).fit(points, labels, generator=torch.Generator().manual_seed(seed))
        fit_s = time.perf_counter() - t0
        with torch.no_grad():
            auc = roc_auc(m(test_points.float()), test_labels)
            n = 1_000_000 if m.config["features"] == "sparse" else 50_000  # dense features are slow
            query = torch.rand(n, 2, generator=gen) * (m.bounds()[1] - m.bounds()[0]) + m.bounds()[0]
            m(query)  # warm-up
            runs = []
            for _ in range(5):
                t0 = time.perf_counter()
                m(query)
                runs.append(time.perf_counter() - t0)
        out[name] = {"options": options, "auc": auc, "fit_s": fit_s, "query_points": n,
                     "queries_per_s": n / statistics.median(runs)}
        print(f"map {name:>10}: AUC {auc:.4f}, fit {fit_s:.2f} s, {out[name]['queries_per_s'] / 1e6:.2f} M queries/s")
    return out


def bench_plan(occupancy_map, seeds: int = 5) -> dict:
    t0 = time.perf_counter()
    torchsgfp.plan(occupancy_map, START, GOAL, seed=100)
    cold = time.perf_counter() - t0
    rows = []
    for seed in range(seeds):
        r = torchsgfp.plan(occupancy_map, START, GOAL, seed=seed)
        rows.append(r.summary(0))
        print(f"plan seed {seed}: success {rows[-1]['success']}, max occupancy {rows[-1]['max_occupancy']:.3f}, "
              f"length {rows[-1]['length']:.2f} m, {rows[-1]['samples']} samples, {rows[-1]['time_s'] * 1000:.0f} ms")
    keys = ("max_occupancy", "length", "samples", "time_s")
    stats = {k: {"mean": statistics.mean(r[k] for r in rows), "median": statistics.median(r[k] for r in rows),
                 "max": max(r[k] for r in rows)} for k in keys}
    return {"cold_first_call_s": cold, "all_success": all(r["success"] for r in rows), "per_seed": rows, **stats}


def batch_queries(occupancy_map, batch: int, seed: int = 0, log: str | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """``batch`` random pairs of distinct robot poses of the log (default Intel; each pose in free
    space), ``(batch, 2)`` each."""
    gen = torch.Generator().manual_seed(seed)
    scans = read_carmen(log or intel_log())
    poses = scans.origin[torch.unique_consecutive(scans.scan, return_counts=True)[1].cumsum(0) - 1].float()
    robot = torchsgfp.DiscRobot(0.2)
    with torch.no_grad():
        safe = occupancy_map(robot(poses)).amax(-1) <= 0.3
    poses = poses[safe]
    pick = torch.randperm(len(poses), generator=gen)[: 2 * batch]
    return poses[pick[:batch]], poses[pick[batch:]]


def bench_batch(occupancy_map, batch: int = 64, seed: int = 0) -> dict:
    start, goal = batch_queries(occupancy_map, batch, seed)
    t0 = time.perf_counter()
    r = torchsgfp.plan(occupancy_map, start, goal, seed=seed)
    wall = time.perf_counter() - t0
    print(f"batch of {batch}: {wall:.2f} s, {int(r.success.sum())}/{batch} safe, "
          f"median length {r.length.median():.1f} m")
    return {"batch": batch, "time_s": wall, "successes": int(r.success.sum()),
            "median_length": float(r.length.median()), "iterations_max": int(r.iterations.max()),
            "failure_reasons": sorted({x for x in r.reason if x})}


CUT_OFF = ((-4.69, -0.57), (15.52, -1.97))  # a goal in a 4.4 m^2 pocket that no route reaches (coarse grid)


def bench_compile(occupancy_map, points: int = 200_000, batch: int = 64, seed: int = 0, repeats: int = 5) -> dict:
    """The map query eager and under ``torch.compile`` (``torchsgfp.maps.compiled``); the default query
    (median of ``repeats`` calls, seeds 0, 1, ...) and a batch of random queries, each planned with
    ``plan(compile=False)`` and ``plan(compile=True)`` (the per-iteration step and the map query
    compiled). Compiling happens in warm-up calls, timed apart."""
    from torch._dynamo.utils import counters

    from torchsgfp.maps import compiled
    fast = compiled(occupancy_map)
    x = torch.rand(points, 2, generator=torch.Generator().manual_seed(seed)) * 30 - 15
    t0 = time.perf_counter()
    fast.occupancy(x)  # compiles
    compile_s = time.perf_counter() - t0
    rates = {}
    for name, m in (("eager", occupancy_map), ("compiled", fast)):
        with torch.no_grad():
            m.occupancy(x)
            t0 = time.perf_counter()
            for _ in range(3):
                m.occupancy(x)
        rates[name] = 3 * points / (time.perf_counter() - t0)
    start, goal = batch_queries(occupancy_map, batch, seed)
    t0 = time.perf_counter()
    torchsgfp.plan(occupancy_map, START, GOAL, compile=True)  # compiles the step (and the grad-mode map graph)
    torchsgfp.plan(occupancy_map, start, goal, seed=seed + 1, compile=True)  # batches: a graph per feature scale
    step_compile_s = time.perf_counter() - t0
    graphs = counters["stats"]["unique_graphs"]
    single, plans = {}, {}
    for flag in (False, True):
        name = "compiled" if flag else "eager"
        times = []
        for k in range(repeats):
            t0 = time.perf_counter()
            torchsgfp.plan(occupancy_map, START, GOAL, seed=k, compile=flag)
            times.append(time.perf_counter() - t0)
        single[name] = statistics.median(times)
        t0 = time.perf_counter()
        r = torchsgfp.plan(occupancy_map, start, goal, seed=seed, compile=flag)
        plans[name] = {"time_s": time.perf_counter() - t0, "successes": int(r.success.sum()), "batch": batch}
    out = {"compile_s": compile_s, "step_compile_s": step_compile_s, "queries_per_s": rates,
           "query_speedup": rates["compiled"] / rates["eager"], "default_query_s": single,
           "default_query_speedup": single["eager"] / single["compiled"], "plan": plans,
           "plan_speedup": plans["eager"]["time_s"] / plans["compiled"]["time_s"],
           "graphs_compiled_after_warm_up": counters["stats"]["unique_graphs"] - graphs}
    print(f"compile: {compile_s:.1f} s (map), {step_compile_s:.1f} s (step); map query x{out['query_speedup']:.2f} "
          f"({rates['eager'] / 1e6:.2f} -> {rates['compiled'] / 1e6:.2f} M/s); default query x{out['default_query_speedup']:.2f} "
          f"({single['eager'] * 1e3:.0f} -> {single['compiled'] * 1e3:.0f} ms); batch of {batch} x{out['plan_speedup']:.2f}; "
          f"{out['graphs_compiled_after_warm_up']} graphs compiled after the warm-up")
    return out


def bench_fail_fast(occupancy_map) -> dict:
    """A query whose goal no route reaches: how long until it fails, and the reason."""
    torchsgfp.plan(occupancy_map, *CUT_OFF)  # warm: the coarse grid is cached per map
    t0 = time.perf_counter()
    r = torchsgfp.plan(occupancy_map, *CUT_OFF)
    out = {"query": CUT_OFF, "time_s": time.perf_counter() - t0, "success": bool(r.success[0]),
           "iterations": int(r.iterations[0]), "reason": r.reason[0]}
    print(f"cut-off query: fails in {out['time_s']:.3f} s after {out['iterations']} iterations: {out['reason']}")
    return out


def clearance_field(occupancy_map, cell: float = 0.02):
    """``q (..., 2) -> (...)``: metres from each position to the nearest map point reading above 0.5
    (a Euclidean distance transform of the map rasterised at ``cell``; off the raster, 0)."""
    import numpy as np
    from scipy.ndimage import distance_transform_edt

    b = occupancy_map.bounds().double()
    counts = [int(np.ceil(float(b[1, i] - b[0, i]) / cell)) for i in range(2)]
    occupied = occupancy_map.raster(b[0], cell, counts).cpu().numpy() > 0.5  # (H, W)
    distance = torch.from_numpy(distance_transform_edt(~occupied) * cell)

    def at(q: torch.Tensor) -> torch.Tensor:
        i = torch.floor((q.double() - b[0]) / cell).long()
        inside = (i >= 0).all(-1) & (i[..., 0] < counts[0]) & (i[..., 1] < counts[1])
        i = torch.where(inside.unsqueeze(-1), i, 0)
        return torch.where(inside, distance[i[..., 1], i[..., 0]], 0.0)
    return at


ROS_MAPS = {"willow": data_file("ros_maps", "willow-2010-02-18-0.10.yaml")}  # no log: sample_queries


def bench_smooth(occupancy_map, batch: int = 64, seed: int = 0, logs=("intel",)) -> dict:
    """Wiggle (``torchsgfp.smoothness``) and clearance of the default query's plan (Intel) and of a
    batch of random queries' safe plans on each of ``logs`` (names of ``bench_maps.LOGS``, their maps
    trained or read from the cache with the default options, or of :data:`ROS_MAPS`), with the
    default options and with the paper's plain step (``step_smoothing=0``). A log's queries are
    pairs of its robot poses (:func:`batch_queries`); a ROS map's are :func:`torchsgfp.sample_queries`
    (0.1 m clearance, at least 5 m apart). Clearance: the least distance from the robot's disc
    (0.2 m) to a map point above 0.5, along each safe path (:func:`clearance_field`)."""
    from torchsgfp.smoothness import sign_changes_per_10m, turning_ratio
    out = {}
    for log in logs:
        if log in ROS_MAPS:
            m = torchsgfp.load_map(ROS_MAPS[log])
            start, goal = torchsgfp.sample_queries(m, batch, generator=torch.Generator().manual_seed(seed),
                                                   clearance=0.1, min_distance=5.0)
        else:
            path = LOGS[log](None)
            m = occupancy_map if log == "intel" else torchsgfp.load_map(path)
            start, goal = batch_queries(m, batch, seed, path)
        distance = clearance_field(m)
        for name, options in (("default", {}), ("plain step (step_smoothing=0)", {"step_smoothing": 0.0})):
            row = out.setdefault(log, {})[name] = {}
            if log == "intel":
                one = torchsgfp.plan(m, START, GOAL, seed=seed, **options)
                row["default_query"] = {"turning_ratio": turning_ratio(one.waypoints[0]),
                                        "sign_changes_per_10m": sign_changes_per_10m(one.waypoints[0]),
                                        "success": bool(one.success[0]), "length": float(one.length[0]),
                                        "clearance_m": float(distance(one.waypoints[0]).min()) - 0.2}
            t0 = time.perf_counter()
            r = torchsgfp.plan(m, start, goal, seed=seed, **options)
            wall = time.perf_counter() - t0
            safe = [w for w, ok in zip(r.waypoints, r.success.tolist()) if ok]
            ratio = [turning_ratio(w) for w in safe]
            changes = [sign_changes_per_10m(w) for w in safe]
            clear = [float(distance(w).min()) - 0.2 for w in safe]
            row["batch"] = b = {
                "queries": batch, "successes": len(safe), "time_s": wall,
                "cut_off": int((r.status == torchsgfp.PlanStatus.CUT_OFF).sum()),
                "turning_ratio": {"median": statistics.median(ratio), "max": max(ratio),
                                  "share_at_most_1.3": sum(x <= 1.3 for x in ratio) / len(ratio)},
                "sign_changes_per_10m": {"median": statistics.median(changes), "max": max(changes),
                                         "share_at_most_2": sum(x <= 2 for x in changes) / len(changes)},
                "clearance_m": {"median": statistics.median(clear), "mean": statistics.mean(clear), "min": min(clear)},
                "median_max_occupancy": float(r.max_occupancy[r.success].median()),
                "mean_length": statistics.mean(float(x) for x in r.length[r.success])}
            one_line = (f"default query ratio {row['default_query']['turning_ratio']:.2f}, "
                        f"{row['default_query']['sign_changes_per_10m']:.1f} sign changes/10 m; ") if "default_query" in row else ""
            print(f"smoothness, {log}, {name}: {one_line}{len(safe)}/{batch} safe ({b['cut_off']} cut off) in {wall:.1f} s, "
                  f"ratio median {b['turning_ratio']['median']:.2f} ({b['turning_ratio']['share_at_most_1.3']:.0%} <= 1.3), "
                  f"sign changes median {b['sign_changes_per_10m']['median']:.1f} ({b['sign_changes_per_10m']['share_at_most_2']:.0%} <= 2), "
                  f"clearance median {b['clearance_m']['median']:.3f} m, mean {b['clearance_m']['mean']:.3f} m, least {b['clearance_m']['min']:.3f} m", flush=True)
    return out


SECTIONS = ("map", "logs", "plan", "batch", "compile", "fail_fast", "smooth")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", default="runs/bench_core.json")
    parser.add_argument("--logs", nargs="*", default=list(LOGS), choices=list(LOGS),
                        help="logs for the per-log map benchmark (bench_maps.py)")
    parser.add_argument("--sections", nargs="+", default=list(SECTIONS), choices=SECTIONS)
    parser.add_argument("--smooth-logs", nargs="+", default=["intel", "aces", "freiburg"],
                        choices=[k for k in LOGS if k != "campus"] + list(ROS_MAPS),
                        help="logs (or the Willow Garage ROS map) of the smooth section")
    parser.add_argument("--smooth-seed", type=int, default=0,
                        help="seed of the smooth section's random pairs and of its plans (default 0)")
    args = parser.parse_args()
    variants = {
        "sparse": {},  # the default map
        "nystroem": {"features": "nystroem", "num_features": 1000, "lengthscale": 0.3},
        "fourier": {"features": "fourier", "num_features": 2000, "lengthscale": 0.3},
    }
    result = {"torch": torch.__version__, "threads": torch.get_num_threads(), "sections": args.sections}
    if "map" in args.sections:
        result["map"] = bench_map(variants)
    if "logs" in args.sections:
        result["logs"] = bench_logs(args.logs)  # held-out AUC, fit time and peak memory of every log, campus too
    occupancy_map = torchsgfp.load_map()
    for name, fn in (("plan", bench_plan), ("batch", bench_batch), ("compile", bench_compile),
                     ("fail_fast", bench_fail_fast)):
        if name in args.sections:
            result[name] = fn(occupancy_map)
    if "smooth" in args.sections:
        result["smooth"] = bench_smooth(occupancy_map, seed=args.smooth_seed, logs=args.smooth_logs)
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    write_json(args.out, result)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
