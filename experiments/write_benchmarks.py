"""Write ``docs/benchmarks.md`` from the JSON results the benchmark scripts wrote.

    python -m experiments.write_benchmarks [--runs docs/results] [--out docs/benchmarks.md]

Every benchmark script writes its result under ``runs/`` (``common.output_dir``; ``bench_core.py``
and ``bench_robots.py`` where ``--out`` says, as the commands below give it); a result is published
by copying its folder into ``docs/results/``, which is committed. This script reads those files and
nothing else: each section gives the command that produces it, and each table is headed by the
command, machine, torch version, ``git describe`` and date the result records
(``common.measured_on``). A benchmark with no result is listed with the command that makes one.

Tables are laid out from the JSON itself: a list of records or a mapping of records becomes one
table, other figures a two-column table; per-query lists, paths and long lists are left out (they
stay in the JSON).
"""
from __future__ import annotations

import argparse
import json
import os
from dataclasses import dataclass

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SKIP = {"run", "measured", "markdown", "definitions", "arguments", "waypoints", "path", "queries", "records",
        "runs", "values", "history", "curve", "samples_drawn", "trace"}
MAX_ROWS = 40  # lists longer than this are left out (per-query data)
MAX_DEPTH = 3


@dataclass(frozen=True)
class Benchmark:
    """One section of the page: its title, the result file (relative to the runs folder) and the
    command that writes it."""

    title: str
    result: str
    command: str


BENCHMARKS = (
    Benchmark("Table I and Fig. 3: the Intel Research Lab query", "table1_intel/table1.json",
              "OMP_NUM_THREADS=1 python -m experiments.table1_intel --reps 5"),
    Benchmark("Fig. 4: convergence on the Intel query", "fig4_convergence/fig4_convergence.json",
              "OMP_NUM_THREADS=1 python -m experiments.fig4_convergence --reps 5"),
    Benchmark("Scaling: time per update against samples seen", "scaling/scaling.json",
              "OMP_NUM_THREADS=1 python -m experiments.scaling"),
    Benchmark("Fig. 1: cost map against occupancy map", "fig1_cost_vs_occupancy/fig1_cost_vs_occupancy.json",
              "OMP_NUM_THREADS=1 python -m experiments.fig1_cost_vs_occupancy"),
    Benchmark("Fig. 2: iterations from the straight line", "fig2_iterations/fig2_iterations.json",
              "OMP_NUM_THREADS=1 python -m experiments.fig2_iterations"),
    Benchmark("Core: Hilbert map and planner", "bench_core/result.json",
              "OMP_NUM_THREADS=1 python -m experiments.bench_core --out runs/bench_core/result.json"),
    Benchmark("Maps: training and route grids per log", "bench_maps/result.json",
              "OMP_NUM_THREADS=1 python -m experiments.bench_maps"),
    Benchmark("Batches", "bench_gpu/bench_gpu.json",
              "OMP_NUM_THREADS=1 python -m experiments.bench_gpu --batches 1 64 256 1024 --singles 32"),
    Benchmark("Footprint certificate", "bench_certify/result.json",
              "OMP_NUM_THREADS=1 python -m experiments.bench_certify --reps 3"),
    Benchmark("MovingAI grids", "bench_movingai/result.json",
              "OMP_NUM_THREADS=1 python -m experiments.bench_movingai"),
    Benchmark("Arms against OMPL", "bench_arms/result.json",
              "OMP_NUM_THREADS=1 python -m experiments.bench_arms --pairs 100"),
    Benchmark("Robots: kinematics", "bench_robots/result.json",
              "OMP_NUM_THREADS=1 python -m experiments.bench_robots --out runs/bench_robots/result.json"),
    Benchmark("Fitted spheres", "fit_spheres/result.json",
              "OMP_NUM_THREADS=1 python -m experiments.fit_spheres"),
    Benchmark("Planning layer", "bench_layer/result.json",
              "OMP_NUM_THREADS=1 python -m experiments.bench_layer"),
    Benchmark("Planning layer: gradients against finite differences", "layer_gradient_study/result.json",
              "OMP_NUM_THREADS=1 python -m experiments.layer_gradient_study"),
    Benchmark("Learned warm starts", "learn_warm_start/result.json",
              "OMP_NUM_THREADS=1 python -m experiments.learn_warm_start --seed 0"),
    Benchmark("Warm starts learned through the layer, on an unseen map", "learn_through_layer/result.json",
              "OMP_NUM_THREADS=1 python -m experiments.learn_through_layer --seed 0"),
    Benchmark("Learning a map through the layer", "learn_map/result.json",
              "OMP_NUM_THREADS=1 python -m experiments.learn_map"),
    Benchmark("Online maps", "bench_online/result.json",
              "OMP_NUM_THREADS=1 python -m experiments.bench_online"),
    Benchmark("Warm replanning", "bench_online_replan/result.json",
              "OMP_NUM_THREADS=1 python -m experiments.bench_online --replan 20"),
    Benchmark("Exploration", "explore/result.json",
              "OMP_NUM_THREADS=1 python -m experiments.explore --worlds intel aces --pairs 20"),
    Benchmark("Sweeps on Ray: 2 workers against 1", "bench_sweep/bench_sweep.json",
              "OMP_NUM_THREADS=1 python -m experiments.bench_sweep --repeats 2"),
    Benchmark("Safety judged independently, every shipped map", "judge_sweep/result.json",
              "OMP_NUM_THREADS=1 python -m experiments.judge_sweep"),
    Benchmark("Observed space: the maps' against the judge's, cell by cell", "observed_agreement/result.json",
              "OMP_NUM_THREADS=1 python -m experiments.observed_agreement"),
    Benchmark("Self-contact against pybullet's meshes", "bench_self_collision/result.json",
              "OMP_NUM_THREADS=1 python -m experiments.bench_self_collision"),
    Benchmark("Start-up: import and CLI", "bench_startup/result.json",
              "python -m experiments.bench_startup --reps 5"),
    Benchmark("Route grids from the disk cache", "bench_route_cache/result.json",
              "OMP_NUM_THREADS=1 python -m experiments.bench_route_cache"),
)


def result_path(bench: Benchmark, runs: str) -> str:
    return os.path.join(runs, bench.result)


def is_scalar(value) -> bool:
    return value is None or isinstance(value, (bool, int, float)) or (isinstance(value, str) and len(value) <= 80)


def cell(value) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.4g}" if abs(value) < 1e5 else f"{value:,.0f}"
    if isinstance(value, int):
        return f"{value:,}" if abs(value) >= 10_000 else str(value)
    return str(value).replace("|", "\\|")


def is_record(value) -> bool:
    """A JSON object with figures of its own: a table row."""
    return isinstance(value, dict) and any(k not in SKIP and is_scalar(v) for k, v in value.items())


def flat(record: dict) -> dict:
    """A record's figures, with those of its records one level down as ``child key`` columns
    (``{"length": {"mean": 1, "std": 0}}`` -> ``length mean``, ``length std``)."""
    out = {}
    for key, value in record.items():
        if key in SKIP:
            continue
        if is_scalar(value):
            out[key] = value
        elif isinstance(value, dict):
            out.update({f"{key} {k}": v for k, v in value.items() if k not in SKIP and is_scalar(v)})
    return out


def records_table(labels: list[str] | None, records: list[dict], label: str) -> list[str]:
    """A Markdown table: one row per record, one column per figure (in first-seen order)."""
    rows = [flat(r) for r in records]
    columns = []
    for r in rows:
        columns += [k for k in r if k not in columns]
    head = ([label] if labels else []) + columns
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for name, r in zip(labels or [None] * len(rows), rows):
        lines.append("| " + " | ".join(([cell(name)] if labels else []) + [cell(r.get(c)) for c in columns]) + " |")
    return lines + [""]


def render(node: dict, prefix: str = "", depth: int = 0) -> list[str]:
    """Markdown for a JSON object: its own figures as one table, its records as one table when they
    are of one kind (else a table each), each list or mapping of records as a table, and other
    objects as sections of their own."""
    lines = []
    scalars = {k: v for k, v in node.items() if k not in SKIP and is_scalar(v)}
    if scalars:
        lines += ["| figure | value |", "| --- | --- |"] + [f"| {k} | {cell(v)} |" for k, v in scalars.items()] + [""]
    children = {k: v for k, v in node.items() if k not in SKIP and not is_scalar(v)}
    records = {k: v for k, v in children.items() if is_record(v)}
    if len({tuple(flat(r)) for r in records.values()}) == 1 and len(records) > 1:  # records of one kind
        lines += records_table(list(records), list(records.values()), "")
    else:
        for key, record in records.items():
            lines += [f"#### {prefix}{key}", "", "| figure | value |", "| --- | --- |"]
            lines += [f"| {k} | {cell(v)} |" for k, v in flat(record).items()] + [""]
    for key, value in children.items():
        title = f"{prefix}{key}"
        if isinstance(value, list) and value and len(value) <= MAX_ROWS and all(is_record(v) for v in value):
            lines += [f"#### {title}", ""] + records_table(None, value, "")
        elif isinstance(value, dict) and not is_record(value) and depth < MAX_DEPTH:
            inner = {k: v for k, v in value.items() if k not in SKIP}
            if inner and len(inner) <= MAX_ROWS and all(is_record(v) for v in inner.values()):
                lines += [f"#### {title}", ""] + records_table(list(inner), list(inner.values()), key)
            elif inner and all(isinstance(v, dict) and v and all(is_record(x) for x in v.values())
                               for v in inner.values()):  # two levels of records: robot -> planner
                pairs = [(f"{outer} / {name}", r) for outer, group in inner.items() for name, r in group.items()]
                lines += [f"#### {title}", ""] + records_table([p[0] for p in pairs], [p[1] for p in pairs], key)
            else:
                body = render(value, f"{title}: ", depth + 1)
                if body:
                    lines += [f"#### {title}", ""] + body
    return lines


def provenance(data: dict) -> list[str]:
    """The lines that head a result: command, machine, torch, git describe, date."""
    m = data.get("measured")
    if m is None:  # written before results recorded where they were measured
        run = data.get("run", {})
        git = run.get("git") or {}
        m = {"command": run.get("command") or data.get("command"), "torch": run.get("torch") or data.get("torch"),
             "git_describe": git.get("commit"), "threads": run.get("threads") or data.get("threads")}
    fields = [("command", f"`{m.get('command')}`" if m.get("command") else None), ("machine", m.get("machine")),
              ("torch", m.get("torch")), ("torch threads", m.get("threads")),
              ("load average (1, 5, 15 min) when written", m.get("load_average")), ("git describe", m.get("git_describe")),
              ("date", m.get("date_utc"))]
    return [f"- {name}: {value if value is not None else 'not recorded'}" for name, value in fields]


def section(bench: Benchmark, runs: str) -> list[str]:
    path = result_path(bench, runs)
    lines = [f"## {bench.title}", "", f"Written by `{bench.command}` to `{os.path.relpath(path, ROOT)}`.", ""]
    if not os.path.isfile(path):
        return lines + ["Not measured in the results this page was written from.", ""]
    with open(path, encoding="utf-8") as fh:
        data = json.load(fh)
    lines += ["This result was measured with:", ""] + provenance(data) + [""]
    if isinstance(data.get("markdown"), str):  # the script's own table
        lines += [data["markdown"].strip(), ""]
    body = render(data)
    return lines + body


def page(runs: str) -> str:
    lines = ["# Benchmarks", "",
             "Generated by `python -m experiments.write_benchmarks` from the results the benchmark scripts",
             "write under `runs/`; do not edit by hand. Each section names the command that produces it and",
             "each result the machine, torch version, `git describe` and date it was measured with. Times",
             "are from the machine named; a shared machine's times are pessimistic. The full records (every",
             "query, every path) stay in the JSON files.", ""]
    measured = [b for b in BENCHMARKS if os.path.isfile(result_path(b, runs))]
    lines += [f"Results found: {len(measured)} of {len(BENCHMARKS)} benchmarks.", ""]
    lines += ["| benchmark | measured |", "| --- | --- |"]
    lines += [f"| [{b.title}](#{anchor(b.title)}) | {'yes' if b in measured else 'no'} |" for b in BENCHMARKS]
    lines.append("")
    for bench in BENCHMARKS:
        lines += section(bench, runs)
    while lines and lines[-1] == "":
        lines.pop()
    return "\n".join(lines) + "\n"


def anchor(title: str) -> str:
    """GitHub's heading anchor: lower case, punctuation dropped, spaces as hyphens."""
    kept = "".join(c for c in title.lower() if c.isalnum() or c in " -_")
    return kept.replace(" ", "-")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", default=os.path.join(ROOT, "docs", "results"),
                        help="results folder (default docs/results/: the committed results, copied from runs/)")
    parser.add_argument("--out", default=os.path.join(ROOT, "docs", "benchmarks.md"))
    args = parser.parse_args()
    text = page(os.path.abspath(args.runs))
    with open(args.out, "w", encoding="utf-8") as fh:
        fh.write(text)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
