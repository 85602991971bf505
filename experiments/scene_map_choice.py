"""Which map ``load_map`` of a scene should give: the scene's exact cost map, or the Hilbert map
trained on its simulated scans with the exact geometry as its verdict.

    python -m experiments.scene_map_choice [--pairs 20] [--seed 0] [--maps exact hilbert_verdict]
                                           [--out runs/scene_map_choice]

On ``scenes/tabletop.json`` with ``robots/panda.yaml``: ``--pairs`` start/goal pairs from
``torchsgfp.sample_queries`` (``torch.Generator(--seed)``) on the exact map, each planned with
``torchsgfp.plan``'s defaults (no options beyond the query) on

* ``exact``: ``SceneFile.exact_map()`` (the scene's primitives and floor, CHOMP occupancy),
* ``hilbert_verdict``: ``VerdictMap(hilbert, exact, combine="verdict")``, the planner following the
  Hilbert map of the file's scans (``torchsgfp.maps.scene_hilbert_map``).

A success counts when the planner reports one and every body sphere of the path densified so that
no body point moves over 5 mm clears the floor-grounded scene by exact sphere-to-primitive distance
(``violations`` counts reported successes that do not). Writes ``result.json`` (per map: successes,
violations, median wall seconds a query, and every query) under ``--out``. Wall times on a shared
machine.
"""
from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import torch

import torchsgfp
from torchsgfp.check import densify
from torchsgfp.maps import VerdictMap
from torchsgfp.maps.datasets import scene_hilbert_map
from torchsgfp.robots import load_robot
from torchsgfp.worlds import load_scene

ROOT = Path(__file__).resolve().parents[1]
SCENE = ROOT / "scenes" / "tabletop.json"
MEASURE_STEP = 0.005  # m
MAPS = ("exact", "hilbert_verdict")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pairs", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--maps", nargs="+", default=list(MAPS), choices=MAPS)
    ap.add_argument("--out", default=str(ROOT / "runs" / "scene_map_choice"))
    args = ap.parse_args()
    scene_file = load_scene(SCENE)
    exact = scene_file.exact_map()
    grounded = scene_file.grounded()
    maps = {"exact": lambda: exact, "hilbert_verdict": lambda: VerdictMap(scene_hilbert_map(str(SCENE)), exact, "verdict")}
    robot = load_robot(str(ROOT / "robots" / "panda.yaml"))
    starts, goals = torchsgfp.sample_queries(exact, args.pairs, robot, generator=torch.Generator().manual_seed(args.seed))
    out = {"pairs": args.pairs, "seed": args.seed, "maps": {}}
    for name in args.maps:
        m, rows = maps[name](), []
        for a, b in zip(starts, goals):
            t0 = time.perf_counter()
            try:
                result = torchsgfp.plan(m, a, b, robot)
                claimed, reason, path = bool(result.success[0]), result.reason[0], result.waypoints[0]
            except torchsgfp.TorchSGFPError as exc:
                claimed, reason, path = False, str(exc), None
            wall = time.perf_counter() - t0
            clear = None
            if path is not None:
                with torch.no_grad():
                    dense = densify(path.detach().unsqueeze(0).to(robot.dtype), robot, MEASURE_STEP)[0]
                    centres = robot.sphere_centres(dense)
                    clear = float((grounded.signed_distance(centres.double()) - robot.radii.double()).min())
            rows.append({"claimed": claimed, "reason": reason, "wall_s": wall, "clearance_m": clear,
                         "success": claimed and clear is not None and clear > 0})
            print(name, rows[-1])
        out["maps"][name] = {"successes": sum(r["success"] for r in rows),
                             "violations": sum(r["claimed"] and not r["success"] for r in rows),
                             "median_wall_s": statistics.median(r["wall_s"] for r in rows), "queries": rows}
        print(name, {k: v for k, v in out["maps"][name].items() if k != "queries"})
    Path(args.out).mkdir(parents=True, exist_ok=True)
    (Path(args.out) / "result.json").write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
