"""bench_core's smooth section for another checkout of the library, on this checkout's maps and pairs.

    git archive 9a395bb | tar -x -C /tmp/lib-9a395bb
    OMP_NUM_THREADS=1 python -m experiments.smooth_baseline /tmp/lib-9a395bb

Run in its own checkout, an older library trains its own maps (its map cache version), so its figures
and this checkout's compare two maps as much as two planners. Here the pairs (``bench_core.batch_queries``)
and the maps (this checkout's map cache files) are this checkout's; a child process that imports the
other checkout's ``torchsgfp`` (``PYTHONPATH``) reads those map files and plans the pairs and the default
query with its defaults; its paths are then measured here as ``bench_core.bench_smooth`` measures
this checkout's (:mod:`torchsgfp.smoothness`, ``bench_core.clearance_field``). The other checkout
must read this checkout's map ``.pt`` files (true back to 9a395bb).
"""
from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile

import torch


def child(folder: str) -> None:
    """In the other library: plan every ``pairs-<log>.pt`` of ``folder`` on its map, with defaults."""
    import torchsgfp
    for name in sorted(os.listdir(folder)):
        if not name.startswith("pairs-"):
            continue
        job = torch.load(os.path.join(folder, name))
        m = torchsgfp.load_map(job["map"])
        runs = {"batch": torchsgfp.plan(m, job["start"], job["goal"], seed=0)}
        if job["default_query"] is not None:
            runs["default_query"] = torchsgfp.plan(m, *job["default_query"], seed=0)
        torch.save({k: {"waypoints": list(r.waypoints), "success": r.success} for k, r in runs.items()},
                   os.path.join(folder, name.replace("pairs-", "plans-")))
        print(f"{torchsgfp.__file__}: planned {name}", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("library", help="a folder holding the other checkout's torchsgfp package")
    parser.add_argument("--logs", nargs="+", default=["intel", "aces", "freiburg"])
    parser.add_argument("--batch", type=int, default=64)
    args = parser.parse_args()
    import torchsgfp
    from experiments.bench_core import GOAL, START, batch_queries, clearance_field
    from experiments.bench_maps import LOGS
    from torchsgfp.smoothness import sign_changes_per_10m, turning_ratio

    with tempfile.TemporaryDirectory() as folder:
        maps = {}
        for log in args.logs:
            path = LOGS[log](None)
            maps[log] = m = torchsgfp.load_map(path) if log != "intel" else torchsgfp.load_map()
            start, goal = batch_queries(m, args.batch, 0, path)
            torch.save({"map": m.cache_file, "start": start, "goal": goal,
                        "default_query": (torch.tensor(START), torch.tensor(GOAL)) if log == "intel" else None},
                       os.path.join(folder, f"pairs-{log}.pt"))
        env = {**os.environ, "PYTHONPATH": os.path.abspath(args.library)}
        subprocess.run([sys.executable, os.path.abspath(__file__), "--child", folder], env=env, check=True,
                       cwd=folder)
        for log in args.logs:
            distance = clearance_field(maps[log])
            plans = torch.load(os.path.join(folder, f"plans-{log}.pt"))
            for name, r in plans.items():
                safe = [w for w, ok in zip(r["waypoints"], r["success"].tolist()) if ok]
                ratio = [turning_ratio(w) for w in safe]
                changes = [sign_changes_per_10m(w) for w in safe]
                clear = [float(distance(w).min()) - 0.2 for w in safe]
                print(f"{args.library}, {log}, {name}: {len(safe)}/{len(r['success'])} safe, ratio median "
                      f"{statistics.median(ratio):.2f} ({sum(x <= 1.3 for x in ratio) / len(ratio):.0%} <= 1.3), "
                      f"sign changes median {statistics.median(changes):.1f} "
                      f"({sum(x <= 2 for x in changes) / len(changes):.0%} <= 2), clearance median "
                      f"{statistics.median(clear):.3f} m, mean {statistics.mean(clear):.3f} m", flush=True)


if __name__ == "__main__":
    if sys.argv[1:2] == ["--child"]:
        child(sys.argv[2])
    else:
        main()
