"""Observed space cell by cell: the test judge's raycast (``tests/judge.py``, numpy) against the
library's observed-space grid (:func:`torchsgfp.maps.observed_space`) on each log of ``data/carmen``.

    OMP_NUM_THREADS=1 python -m experiments.observed_agreement [--cell 0.05] [--out DIR]

Per log: beams, no-returns, the sensor's max range and the farthest return (m), the offset of the
two grids' lattices (cells; 0 when both sit on the lattice anchored at the world origin), observed
cells and the cells observed by one of the two only (target 0). Writes ``<out>/result.json``
(default ``../runs/observed_agreement``).
"""
from __future__ import annotations

import argparse
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "tests"))  # the independent judge lives with the tests

import numpy as np  # noqa: E402
import torch  # noqa: E402

import judge  # noqa: E402
import torchsgfp  # noqa: E402
from experiments.common import write_json  # noqa: E402
from torchsgfp.maps.observed import observed_space  # noqa: E402

LOGS = ("intel.gfs.log.gz", "aces-corrected.log.gz", "freiburg-079-corrected.log.gz")


def compare(path: str, cell: float) -> dict:
    """One log's figures (module doc)."""
    scans = torchsgfp.read_carmen(path)
    seen, lower = judge.observed_cells(scans, cell)
    grid = observed_space(scans, cell, dtype=torch.float64)
    offset = (grid.origin.numpy() - lower) / cell
    out = {"beams": len(scans.range), "no_returns": int((~scans.hit).sum()), "max_range_m": scans.max_range,
           "farthest_return_m": scans.usable_range, "lattice_offset_cells": offset.round(4).tolist(),
           "judge_observed": int(seen.sum())}
    if not np.allclose(offset, offset.round(), atol=1e-6):
        return {**out, "judge_only": None, "map_only": None}
    k = offset.round().astype(np.int64)
    mine = np.zeros_like(seen)
    h, w = grid.grid.shape
    mine[k[1]:k[1] + h, k[0]:k[0] + w] = grid.grid.numpy() == 0
    return {**out, "judge_only": int((seen & ~mine).sum()), "map_only": int((mine & ~seen).sum())}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cell", type=float, default=0.05, help="observed-space cell side, metres")
    parser.add_argument("--out", default=os.path.join(HERE, "..", "runs", "observed_agreement"))
    args = parser.parse_args()
    results = {}
    for name in LOGS:
        results[name] = compare(os.path.join(HERE, "..", "data", "carmen", name), args.cell)
        print(name, results[name], flush=True)
    os.makedirs(args.out, exist_ok=True)
    write_json(os.path.join(args.out, "result.json"), {"cell_m": args.cell, "logs": results})


if __name__ == "__main__":
    main()
