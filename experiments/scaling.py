"""Scaling: time per update and total time against the number of samples seen, ours vs the GP planner.

    OMP_NUM_THREADS=1 python -m experiments.scaling [--max-samples 20000] [--out runs/scaling]

* Ours: the loop of :func:`torchsgfp.plan` run by hand on the Intel query (:mod:`common`) from the
  straight line -- a :class:`~torchsgfp.KernelPath` with the default time features and
  :class:`~torchsgfp.StochasticFunctionalGradient` with ``plan()``'s default schedule, 20 time
  samples per step -- and every ``step`` timed. The time at ``N`` samples seen is the median of
  the ``2 * window + 1`` steps around the step that has seen ``N``. A step includes drawing the path
  and its acceleration, the map's occupancy and gradient at every body point, the weight update
  and the boundary fix. Its cost does not depend on ``N`` by construction; this measures it.
* The GP planner: :func:`torchsgfp.baselines.time_gp_update` at ``N`` observations (conditioning
  on 20 more and evaluating the path and its acceleration at the next 20 times; *no* map query, so
  the ratio below is a lower bound), with the planner's default ``"append"`` solver (block Cholesky
  extension, O(N^2)) and, up to ``--refactor-max``, the ``"refactor"`` solver (O(N^3)).

Slopes are least-squares fits of ``log t = slope * log N + c`` over every measured ``N``, and
again over ``N >= --large`` only (``slope_large_n``: past the fixed per-call overheads that
flatten the small-``N`` end). Total time
to ``N`` samples: ours, the cumulative sum of the measured steps; the GP planner, the sum over
its ``N / 20`` updates of the per-update time interpolated log-log between the measured points
(``estimated``), checked against a real incremental run up to ``--gp-loop-max`` (``measured``).

Writes ``scaling.json`` (raw timings, slopes, the ratio at the largest ``N``) and ``scaling.png``.
"""
from __future__ import annotations

import argparse
import os
import time

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402

from experiments import common  # noqa: E402
import torchsgfp  # noqa: E402
from torchsgfp.baselines import time_gp_update  # noqa: E402
from torchsgfp.baselines.kernels import BridgedRBF  # noqa: E402
from torchsgfp.baselines.gp import IncrementalGP  # noqa: E402

DTYPES = {"float32": torch.float32, "float64": torch.float64}


def plan_defaults() -> torchsgfp.PlanOptions:
    """The options of :func:`torchsgfp.plan` for the disc (features, schedule, samples per iteration ...)."""
    return torchsgfp.PlanOptions()


def ours_step_times(occupancy_map, robot, num_steps: int, seed: int, dtype: torch.dtype) -> np.ndarray:
    """Wall time (s) of each of ``num_steps`` optimiser steps of ``plan()``'s loop on the Intel query
    (call it once untimed first: torch's first calls allocate and dispatch slowly)."""
    d = plan_defaults()
    gen = torch.Generator().manual_seed(seed)
    start = torch.tensor([common.START], dtype=dtype)
    goal = torch.tensor([common.GOAL], dtype=dtype)
    features = torchsgfp.time_features(d.features, d.num_features, d.lengthscale, gen, dtype)
    path = torchsgfp.KernelPath(start, goal, features)
    opt = torchsgfp.StochasticFunctionalGradient(path.parameters(), lr=d.lr, p_safe=common.P_SAFE,
                                                 projections=[path.fix_boundary])
    robot = robot.to(dtype=dtype)
    times = np.empty(num_steps)
    for k in range(num_steps):
        t = torch.rand(1, d.samples_per_iteration, generator=gen, dtype=dtype)

        def closure():
            s = torchsgfp.surrogate_cost(path, occupancy_map, robot, t, d.smoothness)
            return s.cost, s.occupancy

        t0 = time.perf_counter()
        opt.step(closure)
        times[k] = time.perf_counter() - t0
    return times


def window_median(times: np.ndarray, k: int, window: int) -> float:
    """Median of ``times[k - window : k + window + 1]`` (clipped to the array)."""
    return float(np.median(times[max(0, k - window): k + window + 1]))


def fit_slope(n: np.ndarray, t: np.ndarray) -> tuple[float, float]:
    """Least squares on log-log: ``(slope, intercept)`` of ``log t = slope log n + intercept``."""
    slope, intercept = np.polyfit(np.log(n), np.log(t), 1)
    return float(slope), float(intercept)


def estimated_total(n_measured: np.ndarray, t_measured: np.ndarray, n_query: np.ndarray, batch: int) -> np.ndarray:
    """Sum of per-update times over the updates at ``batch, 2 batch, ..., N`` for each ``N`` in
    ``n_query``, the per-update time interpolated linearly in log-log between the measured points
    (constant beyond them)."""
    updates = np.arange(batch, int(n_query.max()) + 1, batch, dtype=float)
    per = np.exp(np.interp(np.log(updates), np.log(n_measured), np.log(t_measured)))
    total = np.cumsum(per)
    return np.array([total[int(n // batch) - 1] for n in n_query])


def gp_measured_total(n_max: int, batch: int, lengthscale: float, noise: float, dtype: torch.dtype,
                      seed: int) -> tuple[np.ndarray, np.ndarray]:
    """A real incremental GP run: ``n_max / batch`` updates (condition on ``batch`` observations,
    evaluate the path and acceleration at ``batch`` times). Returns ``(N after each update,
    cumulative seconds)``."""
    gen = torch.Generator().manual_seed(seed)
    gp = IncrementalGP(BridgedRBF(lengthscale), noise, 2, dtype, torch.device("cpu"))
    n, total, elapsed = [], [], 0.0
    for _ in range(n_max // batch):
        t_new, y_new = torch.rand(batch, generator=gen, dtype=dtype), torch.randn(batch, 2, generator=gen, dtype=dtype)
        t_next = torch.rand(batch, generator=gen, dtype=dtype)
        t0 = time.perf_counter()
        gp.add(t_new, y_new)
        gp.residual(t_next), gp.residual_d2(t_next)
        elapsed += time.perf_counter() - t0
        n.append(gp.n)
        total.append(elapsed)
    return np.array(n), np.array(total)


def sample_counts(max_samples: int) -> list[int]:
    """100, 200, 500, 1000, 2000, 5000, ... up to and including ``max_samples``."""
    counts, decade = [], 100
    while decade <= max_samples:
        counts += [c for c in (decade, 2 * decade, 5 * decade) if c <= max_samples]
        decade *= 10
    return sorted(set(counts + [max_samples]))


def plot(res: dict, path: str) -> None:
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.3))
    styles = {"ours": ("tab:green", "o"), "gp_append": ("tab:red", "s"), "gp_refactor": ("tab:orange", "^")}
    for key, (colour, marker) in styles.items():
        r = res["per_update"].get(key)
        if not r:
            continue
        n, t = np.asarray(r["samples"]), np.asarray(r["seconds"])
        slope, icpt = r["slope"], r["intercept"]
        large = "" if r.get("slope_large_n") is None else f" (large N: {r['slope_large_n']:.2f})"
        ax1.loglog(n, t * 1e3, marker, color=colour, ms=5, label=f"{r['label']}: slope {slope:.2f}{large}")
        ax1.loglog(n, np.exp(icpt) * n ** slope * 1e3, "-", color=colour, lw=1, alpha=0.7)
    ax1.set_xlabel("samples seen N")
    ax1.set_ylabel("time per update [ms]")
    ratio = res["ratio_at_max"]
    ax1.set_title(f"per update: GP / ours = {ratio['gp_append_over_ours']:.0f}x at N = {ratio['samples']}",
                  fontsize=9)
    ax1.legend(fontsize=7)
    tot = res["total"]
    ax2.loglog(tot["ours"]["samples"], tot["ours"]["seconds"], "-", color="tab:green", label="ours (measured)")
    ax2.loglog(tot["gp_estimated"]["samples"], tot["gp_estimated"]["seconds"], "--", color="tab:red",
               label="GP planner (sum of measured per-update times)")
    ax2.loglog(tot["gp_measured"]["samples"], tot["gp_measured"]["seconds"], "-", color="tab:red", alpha=0.6,
               label="GP planner (measured run)")
    ax2.set_xlabel("samples seen N")
    ax2.set_ylabel("total update time [s]")
    ax2.set_title("total time to N samples", fontsize=9)
    ax2.legend(fontsize=7)
    for ax in (ax1, ax2):
        ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=150)
    plt.close(fig)


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--max-samples", type=int, default=20000, help="largest N (default 20000)")
    parser.add_argument("--refactor-max", type=int, default=5000,
                        help="largest N timed with the O(N^3) refactor solver (default 5000)")
    parser.add_argument("--gp-loop-max", type=int, default=4000,
                        help="N of the real incremental GP run that checks the total-time estimate (default 4000)")
    parser.add_argument("--repeats", type=int, default=7, help="GP updates timed per N, median (default 7)")
    parser.add_argument("--window", type=int, default=10, help="ours: median over 2 window + 1 steps (default 10)")
    parser.add_argument("--large", type=int, default=1000,
                        help="also fit the slope over N >= this only, past fixed overheads (default 1000)")
    parser.add_argument("--dtype", choices=tuple(DTYPES), default="float32",
                        help="both planners' dtype (default float32, what they use on the Intel map)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads (default 1)")
    parser.add_argument("--out", help="output folder (default runs/scaling/)")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    dtype = DTYPES[args.dtype]
    out = common.output_dir(args.out, "scaling")
    occupancy_map, robot = common.intel_setup()
    batch = plan_defaults().samples_per_iteration
    counts = sample_counts(args.max_samples)
    gp_opts = {"lengthscale": common.GP_OPTIONS["lengthscale"], "noise": common.GP_OPTIONS["noise"]}

    steps = args.max_samples // batch + args.window + 1
    ours_step_times(occupancy_map, robot, 20, args.seed + 1, dtype)  # warm-up, untimed
    t0 = time.perf_counter()
    ours = ours_step_times(occupancy_map, robot, steps, args.seed, dtype)
    print(f"ours: {steps} steps in {time.perf_counter() - t0:.1f} s, median {np.median(ours) * 1e3:.2f} ms")
    ours_at = [window_median(ours, n // batch, args.window) for n in counts]

    per_update = {"ours": {"label": "ours (KernelPath step)", "samples": counts, "seconds": ours_at}}
    for solver, limit in (("append", args.max_samples), ("refactor", args.refactor_max)):
        ns, ts = [n for n in counts if n <= limit], []
        for n in ns:
            t0 = time.perf_counter()
            ts.append(time_gp_update(n, batch, solver=solver, repeats=args.repeats, dtype=dtype, seed=args.seed,
                                     **gp_opts))
            print(f"GP {solver:>8} N = {n:>6}: {ts[-1] * 1e3:9.2f} ms per update  "
                  f"({time.perf_counter() - t0:.1f} s to measure)", flush=True)
        per_update[f"gp_{solver}"] = {"label": f"GP planner ({solver})", "samples": ns, "seconds": ts}
    for r in per_update.values():
        n, t = np.asarray(r["samples"], float), np.asarray(r["seconds"])
        r["slope"], r["intercept"] = fit_slope(n, t)
        big = n >= args.large
        r["slope_large_n"] = fit_slope(n[big], t[big])[0] if big.sum() >= 2 else None

    n_arr = np.asarray(counts, float)
    cumulative = np.cumsum(ours)
    loop_n, loop_t = gp_measured_total(args.gp_loop_max, batch, dtype=dtype, seed=args.seed, **gp_opts)
    total = {
        "ours": {"samples": counts, "seconds": [float(cumulative[n // batch - 1]) for n in counts]},
        "gp_estimated": {"samples": counts, "seconds": estimated_total(
            n_arr, np.asarray(per_update["gp_append"]["seconds"]), n_arr, batch).tolist()},
        "gp_measured": {"samples": loop_n.tolist(), "seconds": loop_t.tolist()},
    }
    n_max = counts[-1]
    ratio = {"samples": n_max, "gp_append_over_ours": per_update["gp_append"]["seconds"][-1] / ours_at[-1],
             "total_gp_estimated_over_ours": total["gp_estimated"]["seconds"][-1] / total["ours"]["seconds"][-1],
             "target": "ours at least 20x faster per update"}
    res = {
        "experiment": "scaling: time per update and total time against samples seen",
        "query": common.query_info(robot),
        "ours": {"features": plan_defaults().features, "num_features": plan_defaults().num_features,
                 "lengthscale": plan_defaults().lengthscale, "samples_per_step": batch,
                 "step_includes": "path + acceleration at 20 times, map occupancy and gradient at every body "
                                  "point, weight update, boundary fix",
                 "every_step_s": ours.tolist(), "window": args.window},
        "gp": {**gp_opts, "samples_per_update": batch, "repeats": args.repeats,
               "update_includes": "conditioning on 20 observations + path and acceleration at 20 times "
                                  "(no map query)"},
        "dtype": args.dtype,
        "per_update": per_update,
        "total": total,
        "ratio_at_max": ratio,
        "run": common.run_info(args),
    }
    common.write_json(os.path.join(out, "scaling.json"), res)
    plot(res, os.path.join(out, "scaling.png"))
    for key, r in per_update.items():
        large = "n/a" if r["slope_large_n"] is None else f"{r['slope_large_n']:.2f}"
        print(f"{r['label']:>26}: slope {r['slope']:.2f} (N >= {args.large}: {large}), "
              f"{r['seconds'][-1] * 1e3:.2f} ms at N = {r['samples'][-1]}")
    print(f"GP (append) / ours per update at N = {n_max}: {ratio['gp_append_over_ours']:.1f}x; "
          f"total time: {ratio['total_gp_estimated_over_ours']:.1f}x")
    print(f"wrote {out}/scaling.json, scaling.png")
    return res


if __name__ == "__main__":
    main()
