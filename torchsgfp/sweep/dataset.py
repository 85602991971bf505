"""A sweep's output as a ``torch.utils.data.Dataset`` of planned paths."""
from __future__ import annotations

import json

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import torch
from torch.utils.data import Dataset

from ..errors import InvalidInputError
from .store import SweepStore


def read_sweep(out: str) -> pa.Table:
    """Every row a sweep wrote under ``out`` (schema :data:`~torchsgfp.sweep.store.SCHEMA`)."""
    return SweepStore(out).read()


def _stack(column: pa.ChunkedArray, shape: tuple[int, ...], dtype: torch.dtype) -> torch.Tensor:
    flat = column.combine_chunks()
    while pa.types.is_list(flat.type):
        flat = flat.flatten()
    values = np.array(flat.to_numpy(zero_copy_only=False), dtype=np.float64)  # a writable copy
    return torch.from_numpy(values.reshape(shape)).to(dtype)


class PlanDataset(Dataset):
    """The planned queries of a sweep: one item per row that has a path.

    Rows of queries that were refused (start or goal not free; ``waypoints`` null) are left out.
    Every selected row must have the same configuration size ``D`` (select one robot when a sweep
    mixes them).

    Args:
        out: a sweep's output folder.
        planner, map, robot: keep only rows with this planner / map / robot label.
        status: keep only rows of this :class:`~torchsgfp.result.PlanStatus` name (e.g. ``"STUCK"``).
        success_only: keep only safe paths.
        dtype: floating dtype of the tensors.

    An item is a dict: ``start (D,)``, ``goal (D,)``, ``waypoints (K, D)`` (metres / radians, evenly
    spaced along the path), ``success`` (bool), ``max_occupancy``, ``length``, ``time_s`` (0-d
    tensors), ``samples``, ``seed`` (ints), ``map``, ``robot``, ``planner``, ``status`` (labels) and ``options``
    (a dict). The whole filtered table is :attr:`table`.

    Raises:
        InvalidInputError: ``out`` is not a sweep's output, or the rows mix configuration sizes.
    """

    def __init__(self, out: str, *, planner: str | None = None, map: str | None = None, robot: str | None = None,
                 status: str | None = None, success_only: bool = False, dtype: torch.dtype = torch.float32):
        table = read_sweep(out)
        keep = pc.is_valid(table["waypoints"])
        for name, value in (("planner", planner), ("map", map), ("robot", robot), ("status", status)):
            if value is not None:
                keep = pc.and_(keep, pc.equal(table[name], value))
        if success_only:
            keep = pc.and_(keep, table["success"])
        self.table = table.filter(keep)
        sizes = set(pc.list_value_length(self.table["start"]).to_pylist())
        if len(sizes) > 1:
            raise InvalidInputError(f"{out}: rows have configurations of sizes {sorted(sizes)}; select one robot")
        n, d = len(self.table), sizes.pop() if sizes else 0
        k = len(self.table["waypoints"][0]) if n else 0
        self.start = _stack(self.table["start"], (n, d), dtype)
        self.goal = _stack(self.table["goal"], (n, d), dtype)
        self.waypoints = _stack(self.table["waypoints"], (n, k, d), dtype)
        self.metrics = {name: torch.tensor(self.table[name].to_numpy(), dtype=dtype)
                        for name in ("max_occupancy", "length", "time_s")}
        self.columns = {name: self.table[name].to_pylist()
                        for name in ("success", "samples", "seed", "map", "robot", "planner", "status", "options")}

    def __len__(self) -> int:
        return len(self.table)

    def __getitem__(self, i: int) -> dict:
        if not -len(self) <= i < len(self):
            raise IndexError(f"index {i} out of range for {len(self)} plans")
        c = self.columns
        return {"start": self.start[i], "goal": self.goal[i], "waypoints": self.waypoints[i],
                "success": torch.tensor(c["success"][i]), **{k: v[i] for k, v in self.metrics.items()},
                "samples": c["samples"][i], "seed": c["seed"][i], "map": c["map"][i], "robot": c["robot"][i],
                "planner": c["planner"][i], "status": c["status"][i], "options": json.loads(c["options"][i])}


__all__ = ["PlanDataset", "read_sweep"]
