"""Cost of the differentiable planning layer per query: time, polish steps and backward memory.

    python -m experiments.bench_layer [--out runs/bench_layer] [--batches 1 32 256] [--dtype float64]

Random Intel queries (pairs of the log's robot poses, as in ``learn_warm_start.py``) in batches of each size: the forward
(``torchsgfp.plan`` plus the Newton polish) and the backward of ``length.sum()`` to start, goal and
the map's weights, beside ``torchsgfp.plan`` alone on the same batch in the same run (``plan_s``; the
issue's target: forward plus backward at most 1.5 times it per query), in wall seconds and in this
process's CPU seconds (``*_cpu``; one thread, so the steadier figure on a shared machine). "Saved for backward" sums the tensors autograd saved during the forward that are still
alive after it (``torch.autograd.graph.saved_tensors_hooks``; the polish's own graphs are freed); the implicit backward keeps ``W*``, its
inputs and the polish's last Hessians (per feature scale) and ``H_c``, so it does not grow with the number
of iterations. "Backward working set" bounds the Hessian the backward solves, ``(M D)^2`` numbers per
query at the batch's largest ``M``. Writes ``result.json``.
"""
from __future__ import annotations

import argparse
import copy
import gc
import os
import time
import weakref

import torch

from experiments import common  # noqa: E402
from experiments.learn_warm_start import draw_pairs, log_poses  # noqa: E402

import torchsgfp  # noqa: E402


class Clock:
    """Wall and CPU (this process) seconds of a block: on a shared machine the CPU time is the steadier one."""

    def __enter__(self):
        self.wall, self.cpu = time.perf_counter(), time.process_time()
        return self

    def __exit__(self, *exc):
        self.wall, self.cpu = time.perf_counter() - self.wall, time.process_time() - self.cpu


def measure(layer, m, start, goal) -> dict:
    with Clock() as t_plan:
        torchsgfp.plan(m, start, goal, seed=layer.seed)  # plan() with its defaults (the layer's options are those)
    saved = []

    def pack(t):
        saved.append((weakref.ref(t), t.numel() * t.element_size()))
        return t

    s, g = start.clone().requires_grad_(True), goal.clone().requires_grad_(True)
    with Clock() as t_fwd, torch.autograd.graph.saved_tensors_hooks(pack, lambda t: t):
        out = layer(s, g)
    gc.collect()  # the polish's own graphs are gone: what is left is kept for the backward
    kept = sum({id(r()): n for r, n in saved if r() is not None}.values())
    with Clock() as t_bwd:
        out.length.sum().backward()
    B, M, D = out.weight.shape
    weights = list(m.parameters())
    finite = bool(torch.isfinite(g.grad).all() and all(torch.isfinite(w.grad).all() for w in weights))
    for w in weights:
        w.grad = None
    row = {"batch": B}
    for clock in ("wall", "cpu"):
        plan_s, fwd_s, bwd_s = (getattr(t, clock) for t in (t_plan, t_fwd, t_bwd))
        tag = "" if clock == "wall" else "_cpu"
        row.update({f"plan_s{tag}": plan_s, f"forward_s{tag}": fwd_s, f"backward_s{tag}": bwd_s,
                    f"plan_s_per_query{tag}": plan_s / B, f"forward_s_per_query{tag}": fwd_s / B,
                    f"backward_s_per_query{tag}": bwd_s / B, f"layer_over_plan{tag}": (fwd_s + bwd_s) / plan_s})
    return row | {
            "polish_steps_mean": float(out.polish_steps.double().mean()),
            "valid": int(out.valid.sum()), "saved_for_backward_bytes": kept,
            "map_weight_bytes": sum(w.numel() * w.element_size() for w in weights),
            "backward_hessian_bytes_per_query": (M * D) ** 2 * out.weight.element_size(),
            "polish_steps_max": int(out.polish_steps.max()), "converged": int(out.converged.sum()),
            "success": int(out.success.sum()), "planner_success": int(out.planned.success.sum()),
            "gradients_finite": finite}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", help="output folder (default runs/bench_layer/)")
    parser.add_argument("--batches", type=int, nargs="+", default=[1, 32, 256])
    parser.add_argument("--dtype", choices=("float32", "float64"), default="float64")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    out = common.output_dir(args.out, "bench_layer")
    m = copy.deepcopy(torchsgfp.load_map()).to(getattr(torch, args.dtype))
    for w in m.parameters():  # the map's weights (an ObservedMap's Hilbert map): the backward reaches them
        w.requires_grad_(True)
    layer = torchsgfp.PlanningLayer(m, seed=args.seed)
    poses = log_poses(m, torchsgfp.DiscRobot(0.2).to(getattr(torch, args.dtype)))
    pairs, _ = draw_pairs(poses, max(args.batches), 0, 3.0, torch.Generator().manual_seed(args.seed))
    start, goal = poses[pairs[:, 0]], poses[pairs[:, 1]]
    warm = start[:1].clone().requires_grad_(True)
    layer(warm, goal[:1]).length.sum().backward()  # warm caches (the coarse grid) and autograd's first backward
    rows = []
    for B in args.batches:
        rows.append(measure(layer, m, start[:B], goal[:B]))
        print(rows[-1])
    per_query = [(r["saved_for_backward_bytes"] - r["map_weight_bytes"]) / r["batch"] for r in rows]
    result = {"rows": rows, "saved_for_backward_bytes_per_query_excluding_map": per_query,
              "timing_note": "shared 2-core CPU, other jobs running: wall times are pessimistic; *_cpu are this "
                             "process's CPU seconds (one thread), the steadier figure there",
              "run": common.run_info(args)}
    common.write_json(os.path.join(out, "result.json"), result)
    print(f"wrote {out}/result.json")


if __name__ == "__main__":
    main()
