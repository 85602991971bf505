"""Arms side by side: ours against OMPL's RRT-Connect and RRT* on exact primitive scenes.

    python -m experiments.bench_arms [--pairs 100] [--robots panda iiwa ur5 mobile] [--time-limit 2.0]
                                     [--offset via|line] [--seed 0] [--out runs/bench_arms]

Tasks (:data:`TASKS`): the Panda (``robots/panda.yaml``), the KUKA iiwa (``robots/kuka_iiwa.yaml``)
and the UR5 (``robots/ur5.yaml``, on a 3.2 cm mounting plate) on ``scenes/tabletop.json`` plus the
floor it stands on (:func:`tabletop_scene`); the mobile manipulator ``robots/mobile_ur5.yaml`` (a
box base on a planar joint carrying the UR5: 9 degrees of freedom) on a room with a doorway, a table
and a shelf (:func:`floor_scene`). The primitives are the ground truth for every planner, with the
same body spheres for every planner.

Queries (:func:`draw_pairs`): ``--pairs`` start/goal pairs per robot, drawn uniformly in the joint
limits (a mobile base's x, y and yaw in its task's ``base_box``) from a ``torch.Generator(--seed)``,
keeping configurations that are *valid* -- every body sphere clear of every primitive by exact
sphere-to-primitive distance (:class:`ExactScene`; the spheres fixed to an arm's base are checked
once, and clear the floor by 1 cm), no self-collision
(``torchsgfp.robots.self_collision.penetration``) -- with every body point inside the scene's
bounds. Consecutive valid draws form a pair, which is dropped when no path can join it
(:func:`blocking_values`: a joint would have to cross a value at which the robot meets the scene
whatever its other joints; the UR5's shoulder lift at pi/2 or -3pi/2, the upper arm pointing into
the floor, 5 of the first 100 mobile pairs). Draws are sequential, so the first ``n`` pairs of a run
are the first ``n`` of any larger run.

Planners:

* ``ours``: :func:`torchsgfp.plan` with no options, what a user gets: the arm's preset
  (``PlanOptions.for_robot``: ``via_offset``'s via configurations, the search counting in the time,
  ``p_safe`` :data:`torchsgfp.P_SAFE`), on the map ``torchsgfp.load_map`` gives for the scene's file
  (:func:`ours_map`: the exact cost map of the scene and the floor it stands on, float32, reach
  ``SCENE_EPSILON``, its distance culled far from obstacles by a voxel lower bound,
  :class:`~torchsgfp.worlds.CulledDistance`, over the file's bounds, outside which the verdict reads
  unknown): its occupancy is 0.5 on obstacle surfaces and
  ``P_SAFE`` 0.45 about 7 mm outside them, which the footprint certificate proves for the whole swept
  spheres. ``--offset line``: from the straight line in joint space instead.
* ``rrtconnect``: OMPL RRT-Connect, then OMPL's path simplification, within ``--time-limit``
  seconds each (OMPL tests the limit between simplification passes, so a slow pass can overrun it;
  the time reported is the whole wall time).
* ``rrtstar``: OMPL RRT* with path length as objective, run for ``--time-limit`` seconds.

OMPL's state validity checker is :meth:`ExactScene.valid`; its motion validator checks an edge at
configurations no body point moves more than 1 cm between (``torchsgfp.check.densify``), in one
batched call. OMPL's state space is the joint-limit box (a mobile base's: its ``base_box``).

Every path is measured the same way (:func:`measure`), after linear interpolation so that no body
point moves more than 5 mm: the exact minimum clearance (least sphere-surface distance to the
primitives over the spheres that move, metres, negative inside), self-collision-free, inside the
joint limits, the joint-space length (rad; metres for a base's x, y), and the smoothness
(:func:`smoothness`). A query is a ``success`` only when the planner reports success *and* the
measured path is clear (clearance > 0), self-collision-free and inside the limits; ``claimed``
counts the planner's own verdicts.

Writes ``result.json`` (per robot and planner: the summary and every query; rewritten after every
pair, with ``pairs_done``) under ``--out`` and prints a table. Times are wall-clock seconds on this
machine (``--threads`` torch threads), and the process's CPU seconds (``cpu_s``), which other jobs on
a shared machine inflate far less than the wall clock.
"""
from __future__ import annotations

import argparse
import math
import os
import statistics
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import torch

from experiments import common  # noqa: E402

import torchsgfp  # noqa: E402
from torchsgfp.maps import OccupancyMap, load_map  # noqa: E402
from torchsgfp.maps.costmap import SCENE_EPSILON  # noqa: E402
from torchsgfp.records import options_record  # noqa: E402
from torchsgfp.baselines.rrtstar import import_ompl, seed_ompl, simple_setup  # noqa: E402
from torchsgfp.check import densify, path_length  # noqa: E402
from torchsgfp.path import resample_by_arc_length  # noqa: E402
from torchsgfp.errors import TorchSGFPError  # noqa: E402
from torchsgfp.robots import Robot, load_robot  # noqa: E402
from torchsgfp.robots.self_collision import penetration  # noqa: E402
from torchsgfp.worlds import Box, Cylinder, Scene, SceneFile, load_scene  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SCENE_FILE = ROOT / "scenes" / "tabletop.json"
PLANNERS = ("ours", "rrtconnect", "rrtstar")
EDGE_STEP = 0.01  # m, largest body-point move between configurations OMPL's motion validator checks
MEASURE_STEP = 0.005  # m, the same for the measurements of every path
SMOOTHNESS_POINTS = 101  # configurations of the arc-length resampling of smoothness()
DRAW_BATCH = 512  # configurations drawn at once by draw_pairs
BLOCK_GRID = 72  # blocking_values: grid intervals over each joint's range
BLOCK_SAMPLES = 64  # ... and random configurations per grid value


def floor(size: float = 4.0) -> Box:
    """The floor: a 10 cm slab whose top is the plane z = 0, ``size`` metres square about the origin."""
    return Box((0.0, 0.0, -0.05), (size, size, 0.1))


def tabletop_scene() -> Scene:
    """``scenes/tabletop.json`` and the floor the arm and the table stand on."""
    scene = load_scene(SCENE_FILE).scene
    return Scene([*scene.primitives, floor()], [list(scene.lower), list(scene.upper)])


def floor_scene() -> Scene:
    """A 5 x 5 m room for the mobile manipulator: a wall across it with a 1.2 m doorway, a table
    (top 0.75 m high on four legs) and a shelf, on the floor."""
    wall = [Box((0.0, -1.6, 0.6), (0.1, 1.8, 1.2)), Box((0.0, 1.6, 0.6), (0.1, 1.8, 1.2))]
    table = [Box((1.4, 1.0, 0.73), (1.0, 0.7, 0.04))] + [
        Cylinder((1.4 + dx, 1.0 + dy, 0.355), 0.03, 0.71) for dx in (-0.45, 0.45) for dy in (-0.3, 0.3)]
    shelf = [Box((-1.6, -1.9, z), (1.0, 0.4, 0.03)) for z in (0.4, 0.9)] + [
        Box((-1.6 + dx, -1.9, 0.6), (0.03, 0.4, 1.2)) for dx in (-0.5, 0.5)]
    return Scene([floor(6.0), *wall, *table, *shelf], [[-2.5, -2.5, 0.0], [2.5, 2.5, 1.6]])


@dataclass(frozen=True)
class Task:
    """One robot on one scene; ``base_box``: the sampling box ``(2, D)`` of the degrees of freedom
    without joint limits (a planar base's x, y, yaw), ``None`` where every joint has limits."""

    robot: Path
    scene: Callable[[], Scene]
    base_box: tuple[tuple[float, ...], tuple[float, ...]] | None = None
    scene_file: Path | None = None  # the scene's file, when it has one (ours plans on load_map of it)


TASKS = {
    "panda": Task(ROOT / "robots" / "panda.yaml", tabletop_scene, scene_file=SCENE_FILE),
    "iiwa": Task(ROOT / "robots" / "kuka_iiwa.yaml", tabletop_scene, scene_file=SCENE_FILE),
    "ur5": Task(ROOT / "robots" / "ur5.yaml", tabletop_scene, scene_file=SCENE_FILE),
    "mobile": Task(ROOT / "robots" / "mobile_ur5.yaml", floor_scene,
                   ((-2.2, -2.2, -math.pi), (2.2, 2.2, math.pi))),
}


def ours_map(task: Task) -> OccupancyMap:
    """Ours' map: ``torchsgfp.load_map`` of the task's scene file (the tabletop), or what it would
    give for the task's scene saved as one (the mobile room: :meth:`SceneFile.exact_map`)."""
    return load_map(str(task.scene_file)) if task.scene_file else SceneFile(task.scene()).exact_map()


def sampling_box(robot: Robot, task: Task) -> torch.Tensor:
    """``(2, D)`` float64: the joint limits, with the task's ``base_box`` for the unbounded degrees of
    freedom (in order)."""
    lo, hi = robot.joint_limits.double().clone()
    free = ~(lo.isfinite() & hi.isfinite())
    if bool(free.any()):
        box = torch.tensor(task.base_box, dtype=torch.float64)
        lo[free], hi[free] = box[0], box[1]
    return torch.stack([lo, hi])


class ExactScene:
    """Exact collision checks of a sphere robot against a scene of primitives.

    Args:
        scene: the primitives (3D).
        robot: a URDF robot with body spheres; its dtype is the checks' dtype.
    """

    def __init__(self, scene: Scene, robot: Robot):
        self.scene, self.robot = scene, robot
        self.checks = 0  # configurations checked through state() and motion()
        # spheres that move: those fixed to an arm's base never do, and their clearance is the same for every path
        self.moving = torch.tensor([robot.link_bodies[s.link] >= 0 for s in robot.spheres])

    def clearance(self, q: torch.Tensor) -> torch.Tensor:
        """``q (..., D)`` -> ``(...)`` m: least distance from a moving body sphere's surface to a primitive."""
        centres = self.robot.sphere_centres(q)[..., self.moving, :]
        return sphere_clearance(self.scene, centres, self.robot.radii.to(q)[self.moving])

    def base_clearance(self) -> float:
        """The least clearance of the spheres fixed to the base (m; inf when none are): the same at every
        configuration, so checked once, when the task is set up."""
        if bool(self.moving.all()):
            return math.inf
        q = self.robot.joint_limits.double().clamp(-1.0, 1.0).mean(0).to(self.robot.dtype)  # any configuration
        centres = self.robot.sphere_centres(q)[~self.moving]
        return float(sphere_clearance(self.scene, centres, self.robot.radii[~self.moving]))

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
    q = resample_by_arc_length(waypoints.double()[None], points)[0]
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
def blocking_values(exact: ExactScene, box: torch.Tensor, grid: int = BLOCK_GRID, samples: int = BLOCK_SAMPLES,
                    seed: int = 0) -> list[list[float]]:
    """Per degree of freedom, the values (of a grid of ``grid + 1`` over its range in ``box (2, D)``)
    at which the robot collides whatever its other joints: a sphere lies inside a primitive by the same
    depth at ``samples`` random configurations with that joint at that value (its position relative
    to the scene depends on that joint alone, e.g. the UR5's upper arm pointing straight down into
    the floor: the joints above it turn about vertical axes or slide horizontally). No path can take
    the joint across such a value. Each primitive is tested on its own. Returns ``D`` lists of values."""
    robot = exact.robot
    gen = torch.Generator().manual_seed(seed)
    radii = robot.radii[exact.moving]
    out: list[list[float]] = []
    for j in range(robot.dof):
        values = torch.linspace(float(box[0, j]), float(box[1, j]), grid + 1, dtype=torch.float64)
        q = box[0] + (box[1] - box[0]) * torch.rand(len(values), samples, robot.dof, generator=gen, dtype=torch.float64)
        q[..., j] = values[:, None]
        centres = robot.sphere_centres(q.to(robot.dtype))[..., exact.moving, :]
        blocked = torch.zeros(len(values), dtype=torch.bool)
        for primitive in exact.scene.primitives:  # one primitive at a time: others may add depth here and there
            depth = primitive.signed_distance(centres) - radii  # (values, samples, S)
            fixed = (depth.amax(1) - depth.amin(1)).abs() < 1e-9  # (values, S): the same at every sample
            blocked |= (fixed & (depth.amax(1) < 0)).any(-1)
        out.append(values[blocked].tolist())
    return out


def feasible(blocking: list[list[float]], start: torch.Tensor, goal: torch.Tensor) -> bool:
    """No degree of freedom has to cross one of its ``blocking`` values between ``start`` and ``goal`` (D,)."""
    return not any(min(a, b) <= v <= max(a, b) for a, b, values in zip(start.tolist(), goal.tolist(), blocking)
                   for v in values)


@torch.no_grad()
def draw_pairs(exact: ExactScene, count: int, seed: int, bounds: torch.Tensor,
               box: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """``count`` valid start/goal pairs (module notes) drawn uniformly in ``box (2, D)`` (default the
    joint limits) whose body points lie in ``bounds (2, 3)`` m, and that no planner is bound to fail
    (:func:`feasible` for :func:`blocking_values`) -> ``starts, goals (count, D)`` in the robot's dtype."""
    robot = exact.robot
    gen = torch.Generator().manual_seed(seed)
    lower, upper = bounds.to(robot.dtype)
    box = robot.joint_limits.double() if box is None else box
    blocking = blocking_values(exact, box, seed=seed)
    found: list[torch.Tensor] = []
    pairs: list[tuple[torch.Tensor, torch.Tensor]] = []
    while len(pairs) < count:
        q = (box[0] + (box[1] - box[0]) * torch.rand(DRAW_BATCH, robot.dof, generator=gen, dtype=torch.float64))
        q = q.to(robot.dtype)
        body = robot(q)  # (n, U, 3)
        in_bounds = ((body >= lower) & (body <= upper)).all(-1).all(-1)
        found.extend(q[exact.valid(q) & in_bounds])
        while len(found) >= 2 and len(pairs) < count:
            start, goal, found = found[0], found[1], found[2:]
            if feasible(blocking, start, goal):
                pairs.append((start, goal))
    return torch.stack([a for a, _ in pairs]), torch.stack([b for _, b in pairs])


def plan_ours(occupancy_map, robot: Robot, start: torch.Tensor, goal: torch.Tensor, offset: str, seed: int):
    """Ours on the scene's cost map -> ``(claimed, waypoints (K, D) or None, reason)``."""
    like = occupancy_map.bounds()
    start, goal = start.to(like), goal.to(like)
    try:  # the robot's preset (PlanOptions.for_robot): the via route, then the arm's settings
        result = torchsgfp.plan(occupancy_map, start, goal, robot, seed=seed, **({"offset": "line"} if offset == "line" else {}))
    except TorchSGFPError as err:  # a start or goal the map deems unsafe: a failure, with its reason
        return False, None, str(err)
    return bool(result.success[0]), result.waypoints[0], result.reason[0]


def plan_ompl(exact: ExactScene, planner: str, start: torch.Tensor, goal: torch.Tensor, time_limit: float,
              seed: int, box: torch.Tensor | None = None):
    """OMPL RRT-Connect (with simplification) or RRT* in the state box ``box (2, D)`` (default the
    joint limits) -> ``(claimed, waypoints (K, D) or None, reason)``."""
    ob, og, ou = import_ompl()
    ou.setLogLevel(ou.LOG_WARN)  # OMPL logs every start and simplification at INFO
    D = start.shape[0]
    lo, hi = (exact.robot.joint_limits if box is None else box).double().tolist()
    setup, si, validator = simple_setup(ob, og, exact, start, goal, lo, hi)  # validator: kept alive here
    setup.setPlanner(og.RRTConnect(si) if planner == "rrtconnect" else og.RRTstar(si))
    seed_ompl(ou, seed + 1)  # OMPL seeds must be > 0
    status = setup.solve(ob.timedPlannerTerminationCondition(time_limit))
    if not setup.haveExactSolutionPath():
        return False, None, f"OMPL {planner}: no exact solution in {time_limit} s ({status.asString()})"
    if planner == "rrtconnect":
        setup.simplifySolution(ob.timedPlannerTerminationCondition(time_limit))
    states = setup.getSolutionPath().getStates()
    waypoints = torch.tensor([[st[i] for i in range(D)] for st in states], dtype=exact.robot.dtype)
    return True, waypoints, ""


def run_query(planner: str, exact: ExactScene, occupancy_map, map_robot: Robot, start, goal, args, seed: int,
              box: torch.Tensor) -> dict:
    """Plan one query with ``planner`` (OMPL in the state box ``box (2, D)``), time it and measure its path."""
    t0, c0 = time.perf_counter(), time.process_time()
    if planner == "ours":
        claimed, waypoints, reason = plan_ours(occupancy_map, map_robot, start, goal, args.offset, seed)
    else:
        claimed, waypoints, reason = plan_ompl(exact, planner, start, goal, args.time_limit, seed, box)
    row = {"time_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0, "claimed": claimed,
           "reason": reason}
    if waypoints is not None:
        row.update(measure(exact, waypoints))
    row["success"] = bool(claimed and waypoints is not None and row["clearance_m"] > 0
                          and row["self_collision_free"] and row["inside_limits"])
    return row


def summarise(rows: list[dict]) -> dict:
    """Success rate, median wall and CPU time (all queries), and over the successes: median time, length,
    smoothness, least and median clearance; self-collision-free rate over the paths returned."""
    ok = [r for r in rows if r["success"]]
    paths = [r for r in rows if "clearance_m" in r]

    def median(key, among):
        return statistics.median(r[key] for r in among) if among else math.nan

    return {"queries": len(rows), "success_rate": len(ok) / len(rows),
            "claimed_rate": sum(r["claimed"] for r in rows) / len(rows),
            "median_time_s": median("time_s", rows), "median_success_time_s": median("time_s", ok),
            "median_cpu_s": median("cpu_s", rows),
            "median_length_rad": median("length_rad", ok),
            "min_clearance_m": min((r["clearance_m"] for r in ok), default=math.nan),
            "median_clearance_m": median("clearance_m", ok), "median_smoothness": median("smoothness", ok),
            "self_collision_free_rate": (sum(r["self_collision_free"] for r in paths) / len(paths)
                                         if paths else math.nan)}


def table(summary: dict) -> str:
    """The printed table: one line per robot and planner."""
    head = (f"{'robot':6} {'planner':11} {'success':>8} {'claimed':>8} {'t_med s':>8} {'t_ok s':>8} {'cpu s':>8} "
            f"{'len rad':>8} "
            f"{'clr_min m':>9} {'clr_med m':>9} {'smooth':>9} {'self-free':>9}")
    lines = [head]
    for robot, planners in summary.items():
        for name, s in planners.items():
            lines.append(f"{robot:6} {name:11} {s['success_rate']:8.0%} {s['claimed_rate']:8.0%} "
                         f"{s['median_time_s']:8.3f} {s['median_success_time_s']:8.3f} {s['median_cpu_s']:8.3f} "
                         f"{s['median_length_rad']:8.2f} {s['min_clearance_m']:9.3f} "
                         f"{s['median_clearance_m']:9.3f} {s['median_smoothness']:9.1f} "
                         f"{s['self_collision_free_rate']:9.0%}")
    return "\n".join(lines)


def arguments() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pairs", type=int, default=100, help="start/goal pairs per robot (default 100)")
    parser.add_argument("--robots", nargs="+", choices=tuple(TASKS), default=list(TASKS))
    parser.add_argument("--planners", nargs="+", choices=PLANNERS, default=list(PLANNERS))
    parser.add_argument("--time-limit", type=float, default=2.0, help="OMPL seconds per query (default 2.0)")
    parser.add_argument("--offset", choices=("via", "line"), default="via", help="ours' offset (default via)")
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
    summary, queries = {}, {}
    for name in args.robots:
        task = TASKS[name]
        scene = task.scene()
        occupancy_map = ours_map(task)
        exact = ExactScene(scene, load_robot(task.robot).to(torch.float64))
        if not exact.base_clearance() > 0:
            raise SystemExit(f"{name}: the spheres fixed to the base touch the scene")
        map_robot = load_robot(task.robot).to(torch.float32)
        box = sampling_box(exact.robot, task)
        starts, goals = draw_pairs(exact, args.pairs, args.seed, scene.bounds(), box)
        queries[name] = {p: [] for p in args.planners}
        for k, (start, goal) in enumerate(zip(starts, goals)):
            for planner in args.planners:
                row = run_query(planner, exact, occupancy_map, map_robot, start, goal, args, args.seed + k, box)
                queries[name][planner].append({"start": start.tolist(), "goal": goal.tolist(), **row})
                print(f"{name} pair {k} {planner}: success {row['success']} in {row['time_s']:.3f} s", flush=True)
            summary[name] = {p: summarise(rows) for p, rows in queries[name].items()}
            common.write_json(os.path.join(out, "result.json"), {  # after every pair: a long run keeps its part
                "robots": {n: str(TASKS[n].robot.relative_to(ROOT)) for n in args.robots}, "pairs": args.pairs,
                "scenes": {n: TASKS[n].scene.__name__ for n in args.robots},
                "pairs_done": {n: len(next(iter(r.values()))) for n, r in queries.items()},
                "time_limit_s": args.time_limit, "offset": args.offset, "epsilon_m": SCENE_EPSILON,
                "ours_options": options_record(torchsgfp.PlanOptions.for_robot(map_robot).as_dict()),
                "edge_step_m": EDGE_STEP, "measure_step_m": MEASURE_STEP, "smoothness_points": SMOOTHNESS_POINTS,
                "summary": summary, "queries": queries, "run": common.run_info(args)})
    print(table(summary))
    print(f"wrote {out}/result.json")


if __name__ == "__main__":
    main()
