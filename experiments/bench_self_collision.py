"""The shipped arms' self-collision and floor verdicts against pybullet with the real meshes.

    python -m experiments.bench_self_collision [--robots panda iiwa ur5] [--uniform 1000]
                                               [--near 1000] [--floor-near 200] [--seed 0]
                                               [--out runs/bench_self_collision]

For each shipped arm (:data:`ARMS`: ``robots/panda.yaml``, ``robots/kuka_iiwa.yaml``,
``robots/ur5.yaml``) the robot the project loads and the same URDF in pybullet (:class:`Judge`:
``p.loadURDF`` at the description's base pose, the description's fixed joints held, the collision
meshes as pybullet reads them: the convex hull of each mesh, or of each V-HACD part of a concave
one, :func:`collision_only`) are put at the same configurations:

* ``uniform``: ``--uniform`` configurations uniform in the joint limits
  (:func:`torchsgfp.robots.self_collision.random_configurations`, seeded);
* ``near``: ``--near`` configurations near self-contact: between a pybullet-free and a
  pybullet-colliding uniform configuration, the segment is bisected to a point whose pybullet
  signed distance is a target drawn uniformly in [-:data:`NEAR_MM`, +:data:`NEAR_MM`] mm (to
  :data:`BISECT_TOL_MM`);
* ``floor_near``: ``--floor-near`` configurations bisected the same way on the moving links'
  distance to the floor (the plane z = 0 the arm's base stands on).

The pybullet verdict (:meth:`Judge.self_distance`) is the least signed distance
(``p.getClosestPoints``, negative: penetration depth) over every pair of links with collision
geometry that are not adjacent (:func:`torchsgfp.robots.self_collision.adjacent_links`: links of
one rigid body, or of two bodies one moving joint joins, the URDF's parent-child rule through fixed
joints), the pairs of the description's ``self_collision_ignore`` included. A pair whose meshes
already penetrate at the reference configuration (the middle of the joint limits,
:func:`torchsgfp.robots.self_collision.reference_configuration`: parts touching there touch by
design) is judged on its penetration beyond that one: its signed distance less its (negative)
distance there (``reference_contacts_mm``; none for the shipped arms). The project's verdict is
``robot.self_collision(q) > 0``.
Floor: pybullet's least distance from a moving link to the plane, against the lowest point of the
project's moving spheres (centre z - radius).

Per arm and set: ``missed``, configurations the project calls free where pybullet finds a
penetration deeper than :data:`MISS_MM` (target 0), with the pairs involved; ``false_alarm``,
configurations the project calls colliding where pybullet finds every pair clear by more than
1 mm and by more than 1 cm (the fitted spheres stick out of the meshes by up to their 1 cm
tolerance, so alarms closer than that are by design). Writes ``result.json`` under ``--out``
and prints a table; times are wall-clock seconds on a shared machine.
"""
from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time
import xml.etree.ElementTree as ET
from itertools import combinations
from pathlib import Path

import pybullet as pb
import torch
import trimesh

from experiments import common  # noqa: E402

from torchsgfp.robots import load_robot  # noqa: E402
from torchsgfp.robots.description import read_yaml  # noqa: E402
from torchsgfp.robots.self_collision import adjacent_links, random_configurations, reference_configuration  # noqa: E402
from torchsgfp.robots.urdf_model import resolve_mesh  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
ARMS = {"panda": ROOT / "robots" / "panda.yaml", "iiwa": ROOT / "robots" / "kuka_iiwa.yaml",
        "ur5": ROOT / "robots" / "ur5.yaml"}
MISS_MM = 1.0  # a penetration deeper than this that the project calls free is a miss
ALARM_MM = (1.0, 10.0)  # pybullet clearances beyond which a project collision is a false alarm
NEAR_MM = 5.0  # near-contact targets: signed distances uniform in +-this
BISECT_TOL_MM = 0.05  # bisection stops within this of its target
REACH_M = 0.05  # getClosestPoints' search distance: larger gaps read as this
CONVEX_RATIO = 0.95  # a mesh whose volume is under this fraction of its convex hull's is decomposed
VHACD = {"resolution": 200000, "concavity": 0.0001, "depth": 20, "maxNumVerticesPerCH": 64,
         "minVolumePerCH": 0.00001}  # pybullet.vhacd's options for that


class Judge:
    """One arm in pybullet (DIRECT), posed like the project's ``robot``, read from ``yaml``.

    ``self_distance(q (D,))``: least signed distance (m) over the judged link pairs (beyond their
    penetration at the reference, ``reference``), and those pairs closer than :data:`MISS_MM`; ``floor_distance(q)``: least
    distance of a moving link to z = 0.
    """

    def __init__(self, yaml: Path, robot):
        desc = read_yaml(yaml)
        self.client = pb.connect(pb.DIRECT)
        rpy = desc.get("base_rpy", (0, 0, 0))
        self._folder = tempfile.mkdtemp()
        self._urdf = collision_only(yaml.parent / desc["urdf"], self._folder)
        self.body = pb.loadURDF(self._urdf, desc.get("base_xyz", (0, 0, 0)), pb.getQuaternionFromEuler(rpy),
                                useFixedBase=True, physicsClientId=self.client)
        joints = {}
        self.link_index = {pb.getBodyInfo(self.body, physicsClientId=self.client)[0].decode(): -1}
        for i in range(pb.getNumJoints(self.body, physicsClientId=self.client)):
            info = pb.getJointInfo(self.body, i, physicsClientId=self.client)
            joints[info[1].decode()] = i
            self.link_index[info[12].decode()] = i
        self.dofs = [joints[n] for n in robot.joint_names]
        for name, value in (desc.get("fixed_joints") or {}).items():
            held = [name] + [j.name for j in robot.model.joints if j.mimic is not None and j.mimic[0] == name]
            for n in held:
                pb.resetJointState(self.body, joints[n], value, physicsClientId=self.client)
        solid = [link for link, shapes in robot.model.links.items() if shapes and link in robot.link_bodies]
        skip = adjacent_links(robot)
        self.pairs = [(a, b) for a, b in combinations(solid, 2) if frozenset((a, b)) not in skip]
        self.reference = {}  # pair -> its (negative) signed distance at the reference, where its meshes penetrate
        self.pose(reference_configuration(robot))
        for pair in self.pairs:
            d = self._distance(*pair)
            if d < 0:
                self.reference[pair] = d
        self.moving = [link for link in solid if robot.link_bodies[link] >= 0]
        plane = pb.createCollisionShape(pb.GEOM_PLANE, physicsClientId=self.client)
        self.floor = pb.createMultiBody(0, plane, physicsClientId=self.client)

    def pose(self, q) -> None:
        for i, v in zip(self.dofs, q):
            pb.resetJointState(self.body, i, float(v), physicsClientId=self.client)

    def _distance(self, a: str, b: str) -> float:
        pts = pb.getClosestPoints(self.body, self.body, REACH_M, self.link_index[a], self.link_index[b],
                                  physicsClientId=self.client)
        return min((p[8] for p in pts), default=REACH_M)

    def self_distance(self, q) -> tuple[float, list[str]]:
        self.pose(q)
        best, close = REACH_M, []
        for a, b in self.pairs:
            d = self._distance(a, b) - self.reference.get((a, b), 0.0)
            best = min(best, d)
            if d < -MISS_MM / 1000:
                close.append(f"{a}-{b}")
        return best, close

    def floor_distance(self, q) -> float:
        self.pose(q)
        best = REACH_M
        for link in self.moving:
            pts = pb.getClosestPoints(self.body, self.floor, REACH_M, self.link_index[link], -1,
                                      physicsClientId=self.client)
            best = min([best] + [p[8] for p in pts])
        return best

    def close(self) -> None:
        pb.disconnect(self.client)
        shutil.rmtree(self._folder)


def collision_only(urdf: Path, folder: str) -> str:
    """A copy of ``urdf`` in ``folder`` without visual elements (the shipped robots have no visual
    meshes) and with every collision mesh named by its absolute path, as the project resolves it.
    pybullet takes a mesh's convex hull; a closed (watertight) mesh that is not convex (its volume
    under :data:`CONVEX_RATIO` of its hull's: the UR5's, its upper arm and forearm 69% and 64%) is
    replaced by its V-HACD decomposition into convex parts (``pybullet.vhacd``, :data:`VHACD`), so
    the judge sees the mesh, not its hull (the parts still stick out of it by up to 1.5 cm). An open
    mesh (the Panda's and the iiwa's) has no inside to decompose: pybullet's hull it is."""
    tree = ET.parse(urdf)
    for link in tree.getroot().iter("link"):
        for visual in link.findall("visual"):
            link.remove(visual)
    for k, mesh in enumerate(tree.getroot().iter("mesh")):
        path = resolve_mesh(mesh.get("filename"), urdf).resolve()
        shape = trimesh.load(path, force="mesh")
        if shape.is_watertight and shape.volume < CONVEX_RATIO * shape.convex_hull.volume:
            source, parts = os.path.join(folder, f"{k}.obj"), os.path.join(folder, f"{k}_parts.obj")
            shape.export(source)
            pb.vhacd(source, parts, os.path.join(folder, "vhacd.log"), **VHACD)
            path = parts
        mesh.set("filename", str(path))
    path = os.path.join(folder, "collision.urdf")
    tree.write(path)
    return path


def near_contact(distance, free: torch.Tensor, hit: torch.Tensor, count: int, generator: torch.Generator
                 ) -> torch.Tensor:
    """``count`` configurations ``(count, D)`` at signed ``distance`` targets in +-:data:`NEAR_MM` mm,
    by bisection between rows of ``free`` and ``hit`` (paired at random)."""
    out = []
    while len(out) < count:
        a = free[int(torch.randint(len(free), (1,), generator=generator))]
        b = hit[int(torch.randint(len(hit), (1,), generator=generator))]
        da, db = distance(a), distance(b)
        lo, hi = max(db, -NEAR_MM / 1000), min(da, NEAR_MM / 1000)
        if not lo < hi:
            continue
        target = lo + (hi - lo) * float(torch.rand(1, generator=generator, dtype=torch.float64))
        for _ in range(40):  # d(a) > target > d(b): keep it so
            mid = 0.5 * (a + b)
            dm = distance(mid)
            if abs(dm - target) <= BISECT_TOL_MM / 1000:
                break
            a, b = (mid, b) if dm > target else (a, mid)
        out.append(mid)
    return torch.stack(out)


def judge_set(judge: Judge, robot, q: torch.Tensor) -> dict:
    """The verdicts of both sides on configurations ``q (N, D)`` float64."""
    with torch.no_grad():
        ours = robot.self_collision(q).tolist()
        moving = torch.tensor([robot.link_bodies[s.link] >= 0 for s in robot.spheres])
        centres = robot.sphere_centres(q)[:, moving]
        lowest = (centres[..., 2] - robot.radii[moving]).amin(-1).tolist()
    missed, pairs, alarms, floor_missed, floor_alarm, deepest = 0, {}, [0] * len(ALARM_MM), 0, 0, 0.0
    colliding, below = 0, 0
    for qi, depth, low in zip(q, ours, lowest):
        d, close = judge.self_distance(qi)
        f = judge.floor_distance(qi)
        colliding += d < -MISS_MM / 1000
        below += f < -MISS_MM / 1000
        if depth <= 0 and d < -MISS_MM / 1000:
            missed += 1
            deepest = max(deepest, -d)
            for p in close:
                pairs[p] = pairs.get(p, 0) + 1
        for k, margin in enumerate(ALARM_MM):
            alarms[k] += depth > 0 and d > margin / 1000
        floor_missed += low >= 0 and f < -MISS_MM / 1000
        floor_alarm += low < 0 and f > MISS_MM / 1000
    n = len(ours)
    said = sum(d > 0 for d in ours)
    return {"configurations": n, "pybullet_colliding": colliding, "project_colliding": said,
            "missed": missed, "missed_deepest_mm": 1000 * deepest, "missed_pairs": pairs,
            **{f"false_alarm_{m:g}mm": a for m, a in zip(ALARM_MM, alarms)},
            **{f"false_alarm_rate_{m:g}mm": a / max(1, said) for m, a in zip(ALARM_MM, alarms)},
            "pybullet_below_floor": below, "project_below_floor": sum(low < 0 for low in lowest),
            "floor_missed": floor_missed, "floor_false_alarm": floor_alarm}


def run_arm(name: str, uniform: int, near: int, floor_near: int, seed: int) -> dict:
    """Every set of one arm: ``{set: judge_set(...)}`` plus the times."""
    robot = load_robot(ARMS[name]).double()
    judge = Judge(ARMS[name], robot)
    g = torch.Generator().manual_seed(seed)
    start = time.perf_counter()
    out = {"spheres": robot.num_spheres, "judged_pairs": [f"{a}-{b}" for a, b in judge.pairs],
           "ignored_pairs": ["-".join(p) for p in robot.self_collision_ignore],
           "reference_contacts_mm": {f"{a}-{b}": 1000 * d for (a, b), d in judge.reference.items()}}
    try:
        q = random_configurations(robot, uniform, g)
        out["uniform"] = judge_set(judge, robot, q)
        pool = random_configurations(robot, max(200, uniform), g)
        selfd = torch.tensor([judge.self_distance(x)[0] for x in pool])
        out["near"] = judge_set(judge, robot, near_contact(lambda x: judge.self_distance(x)[0],
                                                           pool[selfd > 0], pool[selfd < 0], near, g))
        floord = torch.tensor([judge.floor_distance(x) for x in pool])
        if floor_near and bool((floord < 0).any()):
            out["floor_near"] = judge_set(judge, robot, near_contact(judge.floor_distance, pool[floord > 0],
                                                                     pool[floord < 0], floor_near, g))
    finally:
        judge.close()
    out["seconds"] = time.perf_counter() - start
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", nargs="+", choices=tuple(ARMS), default=list(ARMS))
    parser.add_argument("--uniform", type=int, default=1000, help="uniform configurations per arm (default 1000)")
    parser.add_argument("--near", type=int, default=1000, help="near-self-contact configurations per arm (default 1000)")
    parser.add_argument("--floor-near", type=int, default=200, help="near-floor-contact configurations per arm (default 200)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--out")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    out = common.output_dir(args.out, "bench_self_collision")
    result = {**common.run_info(args), "miss_mm": MISS_MM, "near_mm": NEAR_MM, "arms": {}}
    print(f"{'arm':6} {'set':10} {'n':>5} {'pb hit':>6} {'ours hit':>8} {'missed':>6} {'alarm>1mm':>9} "
          f"{'alarm>1cm':>9} {'pb floor':>8} {'ours floor':>10} {'floor miss':>10}")
    for name in args.robots:
        arm = run_arm(name, args.uniform, args.near, args.floor_near, args.seed)
        result["arms"][name] = arm
        for key in ("uniform", "near", "floor_near"):
            if key in arm:
                r = arm[key]
                print(f"{name:6} {key:10} {r['configurations']:5d} {r['pybullet_colliding']:6d} "
                      f"{r['project_colliding']:8d} {r['missed']:6d} {r['false_alarm_rate_1mm']:9.3f} "
                      f"{r['false_alarm_rate_10mm']:9.3f} {r['pybullet_below_floor']:8d} {r['project_below_floor']:10d} "
                      f"{r['floor_missed']:10d}")
        common.write_json(os.path.join(out, "result.json"), result)
    print(f"wrote {os.path.join(out, 'result.json')}")


if __name__ == "__main__":
    main()
