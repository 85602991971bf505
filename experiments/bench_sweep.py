"""Sweep throughput: 2 Ray workers against 1 on this machine (target: at least 1.8x).

    OMP_NUM_THREADS=1 python -m experiments.bench_sweep [--queries 96] [--batch 1] [--max-iterations 100] [--repeats 2]

One spec, run by :func:`torchsgfp.sweep.run_sweep` on a fresh local Ray instance each time, with 1
and then 2 workers (one torch thread each), into fresh output folders: ``--queries`` free start/goal
pairs drawn on the bundled Intel map (0.2 m disc, at least 3 m apart), planned by
:func:`torchsgfp.plan` (``--max-iterations``) in tasks of ``--batch`` queries. The budget bounds
the few queries that never converge (a start cut off from the goal runs every iteration): one
such task would otherwise hold one worker long after the other has finished. Throughput is planned queries per second of
the sweep's execution (``SweepReport.wall_s``: from the first task sent to the last shard written,
actor start-up and each worker's map load included; Ray's own start-up excluded), and again once
every worker has finished its first task (from the shards' completion times). Runs alternate
1, 2, 1, 2, ... ``--repeats`` times; the best of each is compared, and the machine's load average
and the share of idle CPU time are recorded around every run (the machine is shared: a busy
neighbour slows either run, and 2 workers cannot use a second core that others keep busy).

Ray starts its workers at nice 15 (its own daemons stay responsive); on a machine shared with other
jobs they then get a sliver of a core. This script sets ``RAY_worker_niceness=0`` (unless set), the
priority of every other process, so that the comparison is not decided by the neighbours' jobs.

Writes ``bench_sweep.json`` (every run's report and load, the ratio).
"""
from __future__ import annotations

import argparse
import glob
import os
import tempfile

from experiments import common
from torchsgfp.sweep import parse_spec, read_sweep, run_sweep


def cpu_ticks() -> tuple[int, int] | None:
    """``(busy, idle)`` clock ticks of every CPU since boot, from /proc/stat (None off Linux)."""
    try:
        with open("/proc/stat") as fh:
            values = [int(v) for v in fh.readline().split()[1:]]
    except OSError:
        return None
    idle = values[3] + values[4]  # idle + iowait
    return sum(values) - idle, idle


def idle_fraction(before, after) -> float | None:
    """Share of all CPU time that was idle between two :func:`cpu_ticks` readings."""
    if before is None or after is None:
        return None
    busy, idle = after[0] - before[0], after[1] - before[1]
    return idle / max(busy + idle, 1)


def steady_throughput(folder: str) -> dict:
    """Queries per second once every worker has finished its first task (its process start, map
    load and first-call caches behind it), from the shards' completion times and ``worker`` column."""
    table = read_sweep(folder)
    done = {os.path.basename(p)[:-len(".parquet")]: os.stat(p).st_mtime
            for p in glob.glob(os.path.join(folder, "shards", "*.parquet"))}
    tasks = {}  # task id -> (worker, rows)
    for task, worker in zip(table["task_id"].to_pylist(), table["worker"].to_pylist()):
        tasks[task] = (worker, tasks.get(task, (worker, 0))[1] + 1)
    first = {}
    for task, (worker, _) in tasks.items():
        first[worker] = min(first.get(worker, done[task]), done[task])
    if not first:
        return {"workers_seen": 0, "rows": 0, "seconds": None, "queries_per_s": None}
    start, end = max(first.values()), max(done.values())
    rows = sum(n for task, (_, n) in tasks.items() if done[task] > start)
    return {"workers_seen": len(first), "rows": rows, "seconds": end - start,
            "queries_per_s": rows / (end - start) if end > start else None}


def autogroup() -> str | None:
    """This process's scheduling group, ``/proc/self/autogroup`` (Linux with autogroup scheduling).

    With autogroup on, the kernel shares the CPUs between sessions, not processes: a local Ray
    instance and all its workers sit in the driver's session, so while other sessions keep the
    cores busy, 2 workers share the CPU time that 1 worker would get."""
    try:
        with open("/proc/self/autogroup") as fh:
            return fh.read().strip()
    except OSError:
        return None


def bench_spec(queries: int, batch: int, max_iterations: int):
    return parse_spec({"name": "bench", "maps": ["intel"], "robots": [{"disc": 0.2}],
                       "queries": {"sample": {"count": queries, "seed": 0, "min_distance": 3.0}},
                       "planners": [{"planner": "ours", "name": "ours", "options": {"max_iterations": max_iterations}}],
                       "seeds": 1, "batch": batch})


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--queries", type=int, default=96)
    parser.add_argument("--batch", type=int, default=1)
    parser.add_argument("--max-iterations", type=int, default=100,
                        help="plan()'s budget (default 100): bounds the few queries that never converge")
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--out", help="output folder (default runs/bench_sweep/)")
    args = parser.parse_args(argv)
    out = common.output_dir(args.out, "bench_sweep")
    os.environ.setdefault("RAY_worker_niceness", "0")  # read by the local Ray instance each run starts
    spec = bench_spec(args.queries, args.batch, args.max_iterations)
    runs = []
    for r in range(args.repeats):
        for workers in (1, 2):
            with tempfile.TemporaryDirectory() as folder:
                load_before, ticks = os.getloadavg(), cpu_ticks()
                report = run_sweep(spec, folder, workers=workers)
                load_after, idle = os.getloadavg(), idle_fraction(ticks, cpu_ticks())
                steady = steady_throughput(folder)
            run = {"repeat": r, "workers": workers, **report.as_dict(), "queries_per_s": report.rows / report.wall_s,
                   "steady": steady, "loadavg_before": load_before, "loadavg_after": load_after,
                   "cpu_idle_fraction": idle}
            runs.append(run)
            print(f"{workers} worker(s): {report.rows} queries in {report.wall_s:.1f} s = {run['queries_per_s']:.2f} "
                  f"queries/s, {len(report.failed)} tasks failed; after every worker's first task {steady['queries_per_s'] or float('nan'):.2f} queries/s "
                  f"(load average {load_before[0]:.1f} -> {load_after[0]:.1f}, CPU idle "
                  f"{'n/a' if idle is None else f'{idle:.0%}'})", flush=True)
    best = {w: max(r["queries_per_s"] for r in runs if r["workers"] == w) for w in (1, 2)}
    best_steady = {w: max(r["steady"]["queries_per_s"] or 0.0 for r in runs if r["workers"] == w) for w in (1, 2)}
    ratio, ratio_steady = best[2] / best[1], best_steady[2] / max(best_steady[1], 1e-12)
    print(f"2 workers / 1 worker: {ratio:.2f}x end to end, {ratio_steady:.2f}x after the first tasks (target >= 1.8x)")
    data = {"experiment": "sweep throughput, 2 Ray workers vs 1", "spec": {"queries": args.queries, "batch": args.batch,
                                                                     "max_iterations": args.max_iterations},
            "cpus": os.cpu_count(), "ray_worker_niceness": os.environ["RAY_worker_niceness"],
            "autogroup": autogroup(), "runs": runs,
            "best_queries_per_s": best, "ratio": ratio, "best_steady_queries_per_s": best_steady,
            "ratio_steady": ratio_steady, "target": 1.8, "run": common.run_info(args)}
    common.write_json(os.path.join(out, "bench_sweep.json"), data)
    return data


if __name__ == "__main__":
    main()
