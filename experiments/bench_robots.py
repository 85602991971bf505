"""Timing of robot kinematics for a batch of Panda configurations, and of the Panda tabletop plan.

1. Kinematics: torchsgfp's URDFRobot (sphere centres, body points, Jacobians, each with and without
   the backward pass of a scalar occupancy-like cost) against pytorch-kinematics used directly on
   the same spheres (robots/panda.yaml); medians of ``--repeats`` runs.
2. Planning: the task of ``experiments/panda_tabletop.py`` (``robot_tasks.panda_tabletop``: the
   Panda reaching over the box in the Hilbert map of ``scenes/tabletop.json``, options
   the arm preset, ``PlanOptions.for_robot``) for ``--plan-seeds`` seeds, from the straight line and from ``via_offset``
   (whose search is timed with the plan), after one warm-up plan. Wall time of the whole call, the
   map already trained; success must hold for every seed.

Prints a table and writes it all as JSON.

    python -m experiments.bench_robots [--batch 10000] [--repeats 9] [--plan-seeds 10] [--threads 1]
        [--out runs/bench_robots.json]
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import pytorch_kinematics as pk
import torch

from torchsgfp.arm_offset import via_offset
from torchsgfp.robots.loader import load_robot

from experiments import common  # noqa: E402
from experiments import robot_tasks  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def occupancy_like(points: torch.Tensor) -> torch.Tensor:
    """A smooth scalar of points ``(..., 3)``: a soft ball of 0.3 m in front of the robot."""
    centre = points.new_tensor([0.4, 0.0, 0.5])
    return torch.sigmoid(20 * (0.3 - (points - centre).norm(dim=-1))).sum()


def median_ms(fn, repeats: int) -> float:
    fn()
    fn()  # warm-up: allocator, thread pool
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return 1e3 * statistics.median(times)


def bench_plan(seeds: int) -> dict:
    """The Panda tabletop plan for seeds ``0 .. seeds - 1``, from the line and from ``via_offset``."""
    task = robot_tasks.panda_tabletop()
    robot_tasks.run(task, 0, "line")  # warm-up: first-call costs of torch and the map
    offsets = {"line": lambda seed: "line",
               "via": lambda seed: (lambda: via_offset(task.occupancy_map, task.robot, task.start, task.goal,
                                                       seed=seed)[0])}
    out = {"task": "robot_tasks.panda_tabletop", "start": task.start.tolist(), "goal": task.goal.tolist(),
           "options": {k: repr(v) for k, v in task.options.items()}, "dtype": str(task.start.dtype)}
    for name, make in offsets.items():
        rows = []
        for seed in range(seeds):
            result, wall = robot_tasks.run(task, seed, make(seed))
            rows.append({"seed": seed, "success": bool(result.success[0]), "wall_s": wall,
                         "max_occupancy": float(result.max_occupancy[0]), "iterations": int(result.iterations[0]),
                         "samples": int(result.samples[0]),
                         "clearance_m": robot_tasks.sphere_clearance(task.scene, task.robot, result.waypoints[0])})
        out[name] = {"success_rate": sum(r["success"] for r in rows) / len(rows),
                     "median_wall_s": statistics.median(r["wall_s"] for r in rows),
                     "max_wall_s": max(r["wall_s"] for r in rows),
                     "min_clearance_m": min(r["clearance_m"] for r in rows), "runs": rows}
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, default=10_000)
    parser.add_argument("--repeats", type=int, default=9)
    parser.add_argument("--dtype", choices=["float32", "float64"], default="float32")
    parser.add_argument("--plan-seeds", type=int, default=10, help="seeds of the tabletop plan (default 10)")
    parser.add_argument("--threads", type=int, default=1,
                        help="torch intra-op threads (default 1: timings on a shared machine)")
    parser.add_argument("--out", type=Path, default=Path("runs/bench_robots.json"))
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    dtype = getattr(torch, args.dtype)

    robot = load_robot(ROOT / "robots" / "panda.yaml").to(dtype)
    lo, hi = robot.joint_limits
    q = lo + (hi - lo) * torch.rand(
        args.batch, robot.dof, generator=torch.Generator().manual_seed(0), dtype=dtype
    )

    # pytorch-kinematics directly: the same spheres placed on its frame transforms
    urdf = (ROOT / "robots" / "franka_panda" / "panda.urdf").read_text()
    chain = pk.build_chain_from_urdf(urdf).to(dtype=dtype)
    serial = pk.build_serial_chain_from_urdf(urdf, "panda_hand").to(dtype=dtype)
    full_q = torch.cat([q, q.new_full((args.batch, 2), 0.04)], dim=1)  # + the two finger joints
    frame = torch.tensor([chain.frame_to_idx[s.link] for s in robot.spheres])
    local = torch.tensor([s.centre for s in robot.spheres], dtype=dtype)

    def pk_centres(th: torch.Tensor) -> torch.Tensor:
        poses = chain.forward_kinematics_tensor(th)[frame]  # (S, B, 4, 4)
        return (poses[..., :3, :3] @ local[:, None, :, None]).squeeze(-1) + poses[..., :3, 3]

    def with_grad(fk, x):
        def run():
            qq = x.clone().requires_grad_()
            occupancy_like(fk(qq)).backward()

        return run

    def no_grad(fn, x):
        def run():
            with torch.no_grad():
                fn(x)

        return run

    cases = {
        "torchsgfp sphere centres": no_grad(robot.sphere_centres, q),
        "torchsgfp sphere centres + backward": with_grad(robot.sphere_centres, q),
        "torchsgfp body points (centre + 6 surface)": no_grad(robot, q),
        "torchsgfp body points + backward": with_grad(robot, q),
        "torchsgfp sphere_jacobian (S, 3, 7)": no_grad(robot.sphere_jacobian, q),
        "pytorch-kinematics FK, all frames": no_grad(chain.forward_kinematics_tensor, full_q),
        "pytorch-kinematics jacobian() of panda_hand": no_grad(serial.jacobian, q),
        "pytorch-kinematics sphere centres + backward": with_grad(pk_centres, full_q),
    }
    results = {name: median_ms(fn, args.repeats) for name, fn in cases.items()}

    with torch.no_grad():
        gap = (robot.sphere_centres(q) - pk_centres(full_q).transpose(0, 1)).abs().max().item()
    width = max(map(len, results))
    print(
        f"batch {args.batch}, {robot.num_spheres} spheres, {robot.num_body_points} body points, "
        f"{args.dtype}, {torch.get_num_threads()} threads; median of {args.repeats} runs"
    )
    for name, ms in results.items():
        print(f"  {name:<{width}}  {ms:8.2f} ms")
    print(f"  largest difference torchsgfp vs pytorch-kinematics centres: {gap:.2e} m")

    planning = bench_plan(args.plan_seeds) if args.plan_seeds > 0 else None
    if planning:
        print(f"Panda tabletop plan ({planning['dtype']}), {args.plan_seeds} seeds, wall time with the map built:")
        for name in ("line", "via"):
            p = planning[name]
            print(f"  offset {name:<4}: success {p['success_rate']:.0%}, median {p['median_wall_s']:.2f} s, "
                  f"max {p['max_wall_s']:.2f} s, least sphere clearance {p['min_clearance_m']:.3f} m")

    args.out.parent.mkdir(parents=True, exist_ok=True)
    common.write_json(str(args.out), {
        "batch": args.batch, "spheres": robot.num_spheres, "body_points": robot.num_body_points,
        "dtype": args.dtype, "repeats": args.repeats, "threads": torch.get_num_threads(),
        "median_ms": results, "max_centre_difference_m": gap, "panda_tabletop_plan": planning,
    })
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
