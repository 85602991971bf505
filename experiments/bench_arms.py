"""Arms side by side: ours against OMPL's RRT-Connect and RRT* on the exact tabletop scene.

    python experiments/bench_arms.py [--pairs 100] [--robots panda iiwa] [--time-limit 2.0]
                                     [--offset line|via] [--seed 0] [--out runs/bench_arms]

The scene is ``scenes/tabletop.json``: its primitives are the ground truth for every planner, and
its Hilbert map (:func:`torchsgfp.load_map`, trained on the file's simulated depth cameras) is what
ours plans in. Robots: the Panda (``robots/panda.yaml``) and the KUKA iiwa
(``robots/kuka_iiwa.yaml``), the same body spheres for every planner.

Queries (:func:`draw_pairs`): ``--pairs`` start/goal pairs per robot, drawn uniformly in the joint
limits from a ``torch.Generator(--seed)``, keeping configurations that are *valid* -- every body
sphere clear of every primitive by exact sphere-to-primitive distance (:class:`ExactScene`), no
self-collision (``torchsgfp.robots.self_collision.penetration``) -- and whose body points lie in
the workspace: the scene's bounds cut to those of its Hilbert map, which ends where the cameras'
data do (so that ours can take every query). Draws are
sequential, so the first ``n`` pairs of a run are the first ``n`` of any larger run.

Planners:

* ``ours``: :func:`torchsgfp.plan` with ``ARM_OPTIONS`` on the Hilbert map, from the straight line
  in joint space (``--offset line``) or from ``via_offset``'s via configurations (``--offset via``,
  whose search counts in the time).
* ``rrtconnect``: OMPL RRT-Connect, then OMPL's path simplification, within ``--time-limit``
  seconds each (OMPL tests the limit between simplification passes, so a slow pass can overrun it;
  the time reported is the whole wall time).
* ``rrtstar``: OMPL RRT* with path length as objective, run for ``--time-limit`` seconds.

OMPL's state validity checker is :meth:`ExactScene.valid`; its motion validator checks an edge at
configurations no body point moves more than 1 cm between (``torchsgfp.check.densify``), in one
batched call.

Every path is measured the same way (:func:`measure`), after linear interpolation so that no body
point moves more than 5 mm: the exact minimum clearance (least sphere-surface distance to the
primitives, metres, negative inside), self-collision-free, inside the joint limits, the joint-space
length (rad), and the smoothness (:func:`smoothness`). A query is a ``success`` only when the planner
reports success *and* the measured path is clear (clearance > 0), self-collision-free and inside the
limits; ``claimed`` counts the planner's own verdicts.

Writes ``result.json`` (per robot and planner: the summary and every query; rewritten after every
pair, with ``pairs_done``) under ``--out`` and prints a table. Times are wall-clock seconds on this
machine (``--threads`` torch threads).
"""
from __future__ import annotations

import argparse
import math
import os
import statistics
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import common  # noqa: E402

import torchsgfp  # noqa: E402
from torchsgfp.arm_offset import ARM_OPTIONS, resample, via_offset  # noqa: E402
from torchsgfp.baselines.rrtstar import _quiet_seed, import_ompl, simple_setup  # noqa: E402
from torchsgfp.check import densify, path_length  # noqa: E402
from torchsgfp.errors import TorchSGFPError  # noqa: E402
from torchsgfp.robots import Robot, load_robot  # noqa: E402
from torchsgfp.robots.self_collision import penetration, random_configurations  # noqa: E402
from torchsgfp.worlds import Scene, load_scene  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SCENE_FILE = ROOT / "scenes" / "tabletop.json"
ROBOTS = {"panda": ROOT / "robots" / "panda.yaml", "iiwa": ROOT / "robots" / "kuka_iiwa.yaml"}
PLANNERS = ("ours", "rrtconnect", "rrtstar")
EDGE_STEP = 0.01  # m, largest body-point move between configurations OMPL's motion validator checks
MEASURE_STEP = 0.005  # m, the same for the measurements of every path
SMOOTHNESS_POINTS = 101  # configurations of the arc-length resampling of smoothness()
DRAW_BATCH = 512  # configurations drawn at once by draw_pairs


class ExactScene:
    """Exact collision checks of a sphere robot against a scene of primitives.

    Args:
        scene: the primitives (3D).
        robot: a URDF robot with body spheres; its dtype is the checks' dtype.
    """

    def __init__(self, scene: Scene, robot: Robot):
        self.scene, self.robot = scene, robot
        self.checks = 0  # configurations checked through state() and motion()

    def clearance(self, q: torch.Tensor) -> torch.Tensor:
        """``q (..., D)`` -> ``(...)`` m: least distance from a body sphere's surface to a primitive."""
        return sphere_clearance(self.scene, self.robot.sphere_centres(q), self.robot.radii.to(q))

    @torch.no_grad()
    def valid(self, q: torch.Tensor) -> torch.Tensor:
        """``q (..., D)`` -> bool ``(...)``: clear of the scene, free of self-collision, in the limits."""
        lo, hi = self.robot.joint_limits.to(q)
        inside = ((q >= lo) & (q <= hi)).all(-1)
        return inside & (self.clearance(q) > 0) & (penetration(self.robot, q) <= 0)

    def state(self, s, dof: int) -> bool:
        """OMPL's state validity question for state ``s`` of ``dof`` joints."""
        self.checks += 1
        q = torch.tensor([s[i] for i in range(dof)], dtype=self.robot.dtype)
        return bool(self.valid(q))

    def motion(self, s1, s2, dof: int) -> bool:
        """OMPL's motion validity question: the edge ``s1 -> s2`` checked every :data:`EDGE_STEP`."""
        ends = torch.tensor([[[s1[i] for i in range(dof)], [s2[i] for i in range(dof)]]], dtype=self.robot.dtype)
        q = densify(ends, self.robot, EDGE_STEP)[0, 1:]  # s1 is already valid
        self.checks += q.shape[0]
        return bool(self.valid(q).all())


def sphere_clearance(scene: Scene, centres: torch.Tensor, radii: torch.Tensor) -> torch.Tensor:
    """Spheres ``centres (..., S, 3)``, ``radii (S,)`` m -> ``(...)`` m: the least signed distance
    from a sphere's surface to the scene's primitives (exact; negative: that deep inside)."""
    return (scene.signed_distance(centres) - radii).amin(-1)


def smoothness(waypoints: torch.Tensor, points: int = SMOOTHNESS_POINTS) -> float:
    """Integral of the squared joint acceleration along a path, by arc length.

    The polyline ``waypoints (K, D)`` is resampled to ``points`` configurations evenly spaced in
    joint-space arc length, parametrised by ``s`` in [0, 1] (the fraction of the length ``L``), and
    ``int_0^1 |d^2 q / ds^2|^2 ds`` is taken by second differences (rad^2; 0 for a straight line,
    ``L^4 / rho^2`` for an arc of radius ``rho``). Kinks of a polyline count at this resolution.
    """
    q = resample(waypoints.double(), points)
    h = 1.0 / (points - 1)
    acc = (q[2:] - 2 * q[1:-1] + q[:-2]) / h ** 2
    return float((acc ** 2).sum() * h)


@torch.no_grad()
def measure(exact: ExactScene, waypoints: torch.Tensor) -> dict:
    """The measurements of the module notes for one path ``waypoints (K, D)``."""
    robot = exact.robot
    dense = densify(waypoints.detach().to(robot.dtype).unsqueeze(0), robot, MEASURE_STEP)[0]
    lo, hi = robot.joint_limits.to(dense)
    return {"clearance_m": float(exact.clearance(dense).min()),
            "self_collision_free": bool((penetration(robot, dense) <= 0).all()),
            "inside_limits": bool(((dense >= lo) & (dense <= hi)).all()),
            "length_rad": float(path_length(waypoints.double().unsqueeze(0))[0]),
            "smoothness": smoothness(waypoints)}


@torch.no_grad()
def draw_pairs(exact: ExactScene, count: int, seed: int, bounds: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``count`` valid start/goal pairs (module notes) whose body points lie in ``bounds (2, 3)`` m
    -> ``starts, goals (count, D)`` in the robot's dtype."""
    robot = exact.robot
    gen = torch.Generator().manual_seed(seed)
    lower, upper = bounds.to(robot.dtype)
    found: list[torch.Tensor] = []
    while len(found) < 2 * count:
        q = random_configurations(robot, DRAW_BATCH, gen).to(robot.dtype)
        body = robot(q)  # (n, U, 3)
        in_bounds = ((body >= lower) & (body <= upper)).all(-1).all(-1)
        found.extend(q[exact.valid(q) & in_bounds])
    q = torch.stack(found[: 2 * count])
    return q[0::2], q[1::2]


def plan_ours(occupancy_map, robot: Robot, start: torch.Tensor, goal: torch.Tensor, offset: str, seed: int):
    """Ours on the Hilbert map -> ``(claimed, waypoints (K, D) or None, reason)``."""
    like = occupancy_map.bounds()
    start, goal = start.to(like), goal.to(like)
    try:
        waypoints = "line" if offset == "line" else via_offset(occupancy_map, robot, start, goal, seed=seed)[0]
        result = torchsgfp.plan(occupancy_map, start, goal, robot, seed=seed, offset=waypoints, **ARM_OPTIONS)
    except TorchSGFPError as err:  # a start or goal the map deems unsafe: a failure, with its reason
        return False, None, str(err)
    return bool(result.success[0]), result.waypoints[0], result.reason[0]


def plan_ompl(exact: ExactScene, planner: str, start: torch.Tensor, goal: torch.Tensor, time_limit: float,
              seed: int):
    """OMPL RRT-Connect (with simplification) or RRT* -> ``(claimed, waypoints (K, D) or None, reason)``."""
    ob, og, ou = import_ompl()
    ou.setLogLevel(ou.LOG_WARN)  # OMPL logs every start and simplification at INFO
    D = start.shape[0]
    lo, hi = exact.robot.joint_limits.double().tolist()
    setup, si, validator = simple_setup(ob, og, exact, start, goal, lo, hi)  # validator: kept alive here
    setup.setPlanner(og.RRTConnect(si) if planner == "rrtconnect" else og.RRTstar(si))
    _quiet_seed(ou, seed + 1)  # OMPL seeds must be > 0
    status = setup.solve(ob.timedPlannerTerminationCondition(time_limit))
    if not setup.haveExactSolutionPath():
        return False, None, f"OMPL {planner}: no exact solution in {time_limit} s ({status.asString()})"
    if planner == "rrtconnect":
        setup.simplifySolution(ob.timedPlannerTerminationCondition(time_limit))
    states = setup.getSolutionPath().getStates()
    waypoints = torch.tensor([[st[i] for i in range(D)] for st in states], dtype=exact.robot.dtype)
    return True, waypoints, ""


def run_query(planner: str, exact: ExactScene, occupancy_map, map_robot: Robot, start, goal, args, seed: int) -> dict:
    """Plan one query with ``planner``, time it and measure its path."""
    t0 = time.perf_counter()
    if planner == "ours":
        claimed, waypoints, reason = plan_ours(occupancy_map, map_robot, start, goal, args.offset, seed)
    else:
        claimed, waypoints, reason = plan_ompl(exact, planner, start, goal, args.time_limit, seed)
    row = {"time_s": time.perf_counter() - t0, "claimed": claimed, "reason": reason}
    if waypoints is not None:
        row.update(measure(exact, waypoints))
    row["success"] = bool(claimed and waypoints is not None and row["clearance_m"] > 0
                          and row["self_collision_free"] and row["inside_limits"])
    return row


def summarise(rows: list[dict]) -> dict:
    """Success rate, median time (all queries), and over the successes: median time, length,
    smoothness, least and median clearance; self-collision-free rate over the paths returned."""
    ok = [r for r in rows if r["success"]]
    paths = [r for r in rows if "clearance_m" in r]

    def median(key, among):
        return statistics.median(r[key] for r in among) if among else math.nan

    return {"queries": len(rows), "success_rate": len(ok) / len(rows),
            "claimed_rate": sum(r["claimed"] for r in rows) / len(rows),
            "median_time_s": median("time_s", rows), "median_success_time_s": median("time_s", ok),
            "median_length_rad": median("length_rad", ok),
            "min_clearance_m": min((r["clearance_m"] for r in ok), default=math.nan),
            "median_clearance_m": median("clearance_m", ok), "median_smoothness": median("smoothness", ok),
            "self_collision_free_rate": (sum(r["self_collision_free"] for r in paths) / len(paths)
                                         if paths else math.nan)}


def table(summary: dict) -> str:
    """The printed table: one line per robot and planner."""
    head = (f"{'robot':6} {'planner':11} {'success':>8} {'claimed':>8} {'t_med s':>8} {'t_ok s':>8} {'len rad':>8} "
            f"{'clr_min m':>9} {'clr_med m':>9} {'smooth':>9} {'self-free':>9}")
    lines = [head]
    for robot, planners in summary.items():
        for name, s in planners.items():
            lines.append(f"{robot:6} {name:11} {s['success_rate']:8.0%} {s['claimed_rate']:8.0%} "
                         f"{s['median_time_s']:8.3f} {s['median_success_time_s']:8.3f} {s['median_length_rad']:8.2f} {s['min_clearance_m']:9.3f} "
                         f"{s['median_clearance_m']:9.3f} {s['median_smoothness']:9.1f} "
                         f"{s['self_collision_free_rate']:9.0%}")
    return "\n".join(lines)


def arguments() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pairs", type=int, default=100, help="start/goal pairs per robot (default 100)")
    parser.add_argument("--robots", nargs="+", choices=tuple(ROBOTS), default=list(ROBOTS))
    parser.add_argument("--planners", nargs="+", choices=PLANNERS, default=list(PLANNERS))
    parser.add_argument("--time-limit", type=float, default=2.0, help="OMPL seconds per query (default 2.0)")
    parser.add_argument("--offset", choices=("line", "via"), default="line", help="ours' offset (default line)")
    parser.add_argument("--seed", type=int, default=0, help="seeds the pairs and every planner (default 0)")
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads (default 1)")
    parser.add_argument("--out", help="output folder (default runs/bench_arms/)")
    args = parser.parse_args()
    if args.pairs < 1 or not (math.isfinite(args.time_limit) and args.time_limit > 0):
        parser.error("--pairs must be >= 1 and --time-limit > 0")
    return args


def main() -> None:
    args = arguments()
    torch.set_num_threads(args.threads)
    out = common.output_dir(args.out, "bench_arms")
    scene = load_scene(SCENE_FILE).scene
    occupancy_map = torchsgfp.load_map(str(SCENE_FILE))
    like = scene.bounds()
    workspace = torch.stack([torch.maximum(like[0], occupancy_map.bounds()[0].to(like)),
                             torch.minimum(like[1], occupancy_map.bounds()[1].to(like))])
    summary, queries = {}, {}
    for name in args.robots:
        exact = ExactScene(scene, load_robot(ROBOTS[name]).to(torch.float64))
        map_robot = load_robot(ROBOTS[name]).to(occupancy_map.bounds().dtype)
        starts, goals = draw_pairs(exact, args.pairs, args.seed, workspace)
        queries[name] = {p: [] for p in args.planners}
        for k, (start, goal) in enumerate(zip(starts, goals)):
            for planner in args.planners:
                row = run_query(planner, exact, occupancy_map, map_robot, start, goal, args, args.seed + k)
                queries[name][planner].append({"start": start.tolist(), "goal": goal.tolist(), **row})
                print(f"{name} pair {k} {planner}: success {row['success']} in {row['time_s']:.3f} s", flush=True)
            summary[name] = {p: summarise(rows) for p, rows in queries[name].items()}
            common.write_json(os.path.join(out, "result.json"), {  # after every pair: a long run keeps its part
                "scene": str(SCENE_FILE.relative_to(ROOT)),
                "robots": {n: str(ROBOTS[n].relative_to(ROOT)) for n in args.robots}, "pairs": args.pairs,
                "pairs_done": {n: len(next(iter(r.values()))) for n, r in queries.items()},
                "workspace_m": workspace.tolist(), "time_limit_s": args.time_limit, "offset": args.offset,
                "edge_step_m": EDGE_STEP, "measure_step_m": MEASURE_STEP, "smoothness_points": SMOOTHNESS_POINTS,
                "summary": summary, "queries": queries, "run": common.run_info(args)})
    print(table(summary))
    print(f"wrote {out}/result.json")


if __name__ == "__main__":
    main()
