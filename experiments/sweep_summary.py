"""Summarise a sweep's output per planner: the figures of the paper's Table I (mean ± std over rows).

    python -m experiments.sweep_summary runs/sweep_table1_intel [--json FILE]

Reads every shard under the sweep's output folder (``torchsgfp.sweep.read_sweep``) and prints, per
planner label (in the spec's order), max occupancy, length, samples and wall time (mean ± sample std over its rows,
failed plans included) and the count of safe paths. Writes the same as JSON (default
``<sweep>/summary.json``).
"""
from __future__ import annotations

import argparse
import json
import os

from experiments import common
from torchsgfp.sweep import read_sweep

METRICS = (("max_occupancy", "Max. occupancy", "{:.2f} ± {:.2f}"), ("length", "Path length", "{:.2f} ± {:.2f}"),
           ("samples", "Samples", "{:.0f} ± {:.0f}"), ("time_s", "Wall time [s]", "{:.2f} ± {:.2f}"))


def summarise(table, order: list[str]) -> dict:
    """``planner -> metric -> {mean, std, values}``, plus ``success_rate`` and ``rows``; planners in
    ``order`` first (the spec's), then any others."""
    groups: dict[str, list[dict]] = {name: [] for name in order}
    for row in table.select(["planner", "success"] + [m for m, _, _ in METRICS]).to_pylist():
        groups.setdefault(row["planner"], []).append(row)
    groups = {name: rows for name, rows in groups.items() if rows}
    return {name: {**common.summarise(rows, [m for m, _, _ in METRICS]), "rows": len(rows)}
            for name, rows in groups.items()}


def markdown(summary: dict) -> str:
    names = list(summary)
    lines = ["| | " + " | ".join(names) + " |", "|---" * (len(names) + 1) + "|"]
    for metric, label, fmt in METRICS:
        lines.append(f"| {label} | " + " | ".join(fmt.format(summary[n][metric]["mean"], summary[n][metric]["std"])
                                                  for n in names) + " |")
    lines.append("| Safe paths | " + " | ".join(f"{round(summary[n]['success_rate'] * summary[n]['rows'])}/"
                                              f"{summary[n]['rows']}" for n in names) + " |")
    return "\n".join(lines)


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("sweep", help="a sweep's output folder (torchsgfp sweep ... --out DIR)")
    parser.add_argument("--json", help="where to write the summary (default <sweep>/summary.json)")
    args = parser.parse_args(argv)
    table = read_sweep(args.sweep)
    if table.num_rows == 0:
        parser.error(f"{args.sweep}: no rows yet")
    order = []
    if os.path.isfile(os.path.join(args.sweep, "spec.json")):
        with open(os.path.join(args.sweep, "spec.json"), encoding="utf-8") as fh:
            order = [p["planner"] for p in json.load(fh)["planners"]]
    summary = summarise(table, order)
    text = markdown(summary)
    print(text)
    common.write_json(args.json or os.path.join(args.sweep, "summary.json"),
                      {"sweep": os.path.abspath(args.sweep), "planners": summary, "markdown": text})
    return summary


if __name__ == "__main__":
    main()
