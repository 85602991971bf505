"""How far the planning layer's gradients hold: each backward mode against central finite differences.

    OMP_NUM_THREADS=1 python -m experiments.layer_gradient_study [--queries 32] [--samples 4] [--sigma 0.05]

On ``--queries`` held-out random queries per map (``torchsgfp.sample_queries`` with ``--seed``, at
least ``--min-distance`` m apart) of three maps: Intel (``load_map()``, the map the layer was
developed on), the ACES3 log (``data/carmen``, a CARMEN log the layer was not developed on) and
the Willow Garage ROS map (``data/ros_maps``, an occupancy grid), all float64. For each backward mode
(``PlanningLayer(backward=...)``: ``implicit``, and ``smoothed`` with ``--samples`` K and
``--sigma``) the gradient ``g`` of ``length`` with respect to the goal ``(2,)`` is compared with
central differences ``fd`` of the same mode's forward (the smoothed forward with its own
perturbation samples: common random numbers) at steps 1e-3, 1e-2 and 1e-1 m along both axes:
cosine similarity ``g . fd / |g| |fd|`` and relative error ``|g - fd| / |fd|`` per query, their
medians and the share of queries within 10 % (relative error at most 0.1). ``smoothed vs plain fd``:
the smoothed gradient against the plain (implicit-mode) layer's differences, i.e. how well it
predicts the change of the unsmoothed output. ``--modes held`` adds ``implicit, route held``: the
implicit mode with each query's coarse-grid route (the offset the layer uses without a warm start)
held as a warm start whose ends follow the start and goal, which takes out the route's own jumps
(its interior moves a grid cell when an end crosses one). Figures are over the queries whose rows are ``valid``
in that mode. ``smoothed_relative_std``: the median over queries of ``sqrt(sum grad_variance) / |g|``.
Writes ``result.json`` (``runs/layer_gradient_study/`` by default). ``--combine A/result.json
B/result.json ...`` writes one result from runs on different maps with the same settings (e.g. one
process a map), measuring nothing.
"""
from __future__ import annotations

import argparse
import copy
import json
import os
import statistics
import time

import torch

from experiments import common  # noqa: E402

import torchsgfp  # noqa: E402
from torchsgfp.layer import PlanningLayer  # noqa: E402
from torchsgfp.problem import offset_waypoints, prepare_query  # noqa: E402

MAPS = {"intel": None, "aces": common.data_file("carmen", "aces-corrected.log.gz"),
        "willow": common.data_file("ros_maps", "willow-2010-02-18-0.10.yaml")}
STEPS = (1e-3, 1e-2, 1e-1)
AGREE = 0.1  # relative error counted as agreement
HELD = "implicit, route held"


def warm_start(start: torch.Tensor, goal: torch.Tensor, interior: torch.Tensor | None) -> torch.Tensor | None:
    """The warm start of the held route: its ``interior (B, R, D)`` between ``start`` and ``goal`` (or none)."""
    return None if interior is None else torch.cat([start[:, None], interior, goal[:, None]], 1)


def goal_gradient(layer: PlanningLayer, start: torch.Tensor, goal: torch.Tensor, interior: torch.Tensor | None = None):
    """``d length / d goal (B, 2)``, the forward's result, and its seconds."""
    g = goal.clone().requires_grad_(True)
    t0 = time.perf_counter()
    out = layer(start, g, warm_start(start, g, interior))
    (grad,) = torch.autograd.grad(out.length.sum(), g)
    return grad, out, time.perf_counter() - t0


def differences(layer: PlanningLayer, start: torch.Tensor, goal: torch.Tensor, chunk: int,
                interior: torch.Tensor | None = None) -> torch.Tensor:
    """Central differences of ``length`` in the goal: ``(S, B, 2)`` for the steps of :data:`STEPS`,
    every perturbed query of every step in batches of ``chunk`` rows (rows are independent)."""
    B, D = goal.shape
    eye = torch.eye(D, dtype=goal.dtype)
    moves = torch.stack([sign * h * eye for h in STEPS for sign in (1, -1)])  # (2S, D, D): step, sign, axis
    goals = (goal[None, None] + moves[:, :, None]).reshape(-1, D)  # (2S D B, D)
    starts = start.repeat(len(moves) * D, 1)
    rows = torch.arange(len(goals)).split(chunk)
    inner = None if interior is None else interior.repeat(len(moves) * D, 1, 1)
    with torch.no_grad():
        lengths = torch.cat([layer(starts[r], goals[r], warm_start(starts[r], goals[r], None if inner is None else inner[r])).length
                             for r in rows])
    lengths = lengths.view(len(STEPS), 2, D, B)
    return ((lengths[:, 0] - lengths[:, 1]) / (2 * torch.tensor(STEPS, dtype=goal.dtype).view(-1, 1, 1))).transpose(1, 2)


def agreement(grad: torch.Tensor, fd: torch.Tensor, valid: torch.Tensor) -> dict:
    """Cosine and relative error of ``grad (B, 2)`` against ``fd (B, 2)`` on the ``valid`` rows."""
    g, f = grad[valid], fd[valid]
    cos = (g * f).sum(-1) / (g.norm(dim=-1) * f.norm(dim=-1)).clamp(min=1e-300)
    rel = (g - f).norm(dim=-1) / f.norm(dim=-1).clamp(min=1e-300)
    n = int(valid.sum())
    return {"valid_queries": n, "median_cosine": statistics.median(cos.tolist()) if n else None,
            "median_relative_error": statistics.median(rel.tolist()) if n else None,
            "share_within_10pct": float((rel <= AGREE).double().mean()) if n else None,
            "cosine": cos.tolist(), "relative_error": rel.tolist()}


def study_map(name: str, args) -> tuple[list[dict], dict]:
    path = MAPS[name]
    m = copy.deepcopy(torchsgfp.load_map() if path is None else torchsgfp.load_map(path)).double()
    start, goal = torchsgfp.sample_queries(m, args.queries, generator=torch.Generator().manual_seed(args.seed),
                                           min_distance=args.min_distance)
    layers = {"implicit": PlanningLayer(m, seed=args.seed, invalid_rows="keep"),
              "smoothed": PlanningLayer(m, seed=args.seed, invalid_rows="keep", backward="smoothed",
                                        smoothing_samples=args.samples, smoothing_sigma=args.sigma)}
    runs = [(mode, mode, None) for mode in ("implicit", "smoothed") if mode in args.modes]
    if "held" in args.modes:  # the base query's coarse-grid route, held: a warm start whose ends follow start and goal
        route = offset_waypoints(m, prepare_query(m, start, goal, None, layers["implicit"].p_safe), "auto")[0]
        runs += [] if route is None else [(HELD, "implicit", route[:, 1:-1])]
    extra, fds, grads, valids = {}, {}, {}, {}
    for label, mode, inner in runs:
        layer = layers[mode]
        t0 = time.perf_counter()
        grads[label], out, t_grad = goal_gradient(layer, start, goal, inner)
        valids[label] = out.valid & torch.isfinite(grads[label]).all(-1)
        chunk = max(1, args.chunk // (args.samples if mode == "smoothed" else 1))
        fds[label] = differences(layer, start, goal, chunk, inner)
        extra[label] = {"valid": int(out.valid.sum()), "success": int(out.success.sum()), "gradient_s": t_grad,
                        "total_s": time.perf_counter() - t0}
        if mode == "smoothed":
            var = out.grad_variance["goal"].sum(-1).sqrt() / grads[label].norm(dim=-1)
            ok = valids[label] & torch.isfinite(var)
            extra[label]["median_relative_std"] = statistics.median(var[ok].tolist()) if bool(ok.any()) else None
        print(f"{name} {label}: {extra[label]}", flush=True)
    rows = []
    pairs = [(label, label, label) for label, _, _ in runs]
    pairs += [("smoothed", "implicit", "smoothed vs plain fd")] if {"implicit", "smoothed"} <= set(grads) else []
    for mode, against, label in pairs:
        valid = valids[mode] & valids[against]
        for h, fd in zip(STEPS, fds[against]):
            row = {"map": name, "mode": label, "step_m": h, **agreement(grads[mode], fd, valid)}
            rows.append(row)
            print(f"{name} {label} step {h:g}: cos {row['median_cosine']}, rel {row['median_relative_error']}, "
                  f"within 10% {row['share_within_10pct']} of {row['valid_queries']}", flush=True)
    extra["values"] = {k: v.tolist() for k, v in grads.items()}
    extra["queries"] = {"start": start.tolist(), "goal": goal.tolist()}
    return rows, extra


SETTINGS = ("queries_per_map", "smoothing_samples", "smoothing_sigma_m", "steps_m", "agreement_threshold", "dtype")


def combine(paths: list[str]) -> dict:
    """One result from the results of runs on different maps (each part's provenance under ``runs``)."""
    parts = []
    for path in paths:
        with open(path, encoding="utf-8") as fh:
            parts.append(json.load(fh))
    first = parts[0]
    for path, part in zip(paths, parts):
        if any(part[k] != first[k] for k in SETTINGS):
            raise SystemExit(f"{path}: settings differ from {paths[0]}'s ({', '.join(SETTINGS)})")
    per_map = {}
    for path, part in zip(paths, parts):
        for name, modes in part["per_map"].items():
            mine = per_map.setdefault(name, {"values": {}})
            clash = set(mine) & set(modes) - {"values", "queries"}
            if clash or mine.get("queries", modes["queries"]) != modes["queries"]:
                raise SystemExit(f"{path}: {name} {sorted(clash) or 'queries'} also in another part")
            mine.update({k: v for k, v in modes.items() if k != "values"})
            mine["values"].update(modes["values"])
    return {**{k: first[k] for k in SETTINGS}, "total_s": sum(p["total_s"] for p in parts),
            "timing_note": first["timing_note"] + "; the maps ran as parallel processes",
            "agreement": [row for p in parts for row in p["agreement"]],
            "per_map": per_map,
            "runs": [p["measured"] for p in parts]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", help="output folder (default runs/layer_gradient_study/)")
    parser.add_argument("--maps", nargs="+", default=list(MAPS), choices=list(MAPS))
    parser.add_argument("--queries", type=int, default=32)
    parser.add_argument("--samples", type=int, default=4, help="K of the smoothed mode (even)")
    parser.add_argument("--sigma", type=float, default=0.05, help="sigma of the smoothed mode, metres")
    parser.add_argument("--seed", type=int, default=2026, help="queries and the layer (held out: not a seed of the tests)")
    parser.add_argument("--min-distance", type=float, default=2.0, help="least start-goal distance, metres")
    parser.add_argument("--chunk", type=int, default=128, help="rows per layer call")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--modes", nargs="+", default=["implicit", "smoothed"], choices=["implicit", "smoothed", "held"],
                        help="held: the implicit mode with each query's route held as a warm start (ends tied to start and goal)")
    parser.add_argument("--combine", nargs="+", metavar="RESULT", help="result.json files of runs on other maps")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    out = common.output_dir(args.out, "layer_gradient_study")
    if args.combine:
        common.write_json(os.path.join(out, "result.json"), combine(args.combine))
        print(f"wrote {out}/result.json")
        return
    t0 = time.perf_counter()
    rows, per_map = [], {}
    for name in args.maps:
        r, per_map[name] = study_map(name, args)
        rows += r
    result = {"queries_per_map": args.queries, "smoothing_samples": args.samples, "smoothing_sigma_m": args.sigma,
              "steps_m": list(STEPS), "agreement_threshold": AGREE, "dtype": "float64", "total_s": time.perf_counter() - t0,
              "timing_note": "shared 2-core CPU, other jobs running: times are pessimistic",
              "agreement": rows, "per_map": per_map, "run": common.run_info(args)}
    common.write_json(os.path.join(out, "result.json"), result)
    print(f"wrote {out}/result.json")


if __name__ == "__main__":
    main()
