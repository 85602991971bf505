"""A sweep's output folder: one Parquet shard per finished task, one JSON record per failed task.

Layout of ``OUT``::

    spec.json                  the parsed spec of the latest run and its task ids
    shards/<task id>.parquet   the rows of one finished task (written to a temporary name, then renamed)
    failures/<task id>.json    a task that failed: its error, attempts and what it planned

A shard appears whole or not at all (``os.replace`` is atomic on one filesystem), so a restart
trusts every ``*.parquet`` it finds and plans only the tasks that have none.
"""
from __future__ import annotations

import glob
import json
import os
import uuid

import pyarrow as pa
import pyarrow.parquet as pq

from ..errors import InvalidInputError

SCHEMA = pa.schema([
    ("task_id", pa.string()),
    ("query", pa.int64()),  # index of the query in its (map, robot) query list
    ("map", pa.string()),
    ("robot", pa.string()),
    ("planner", pa.string()),  # the spec's planner name
    ("planner_function", pa.string()),
    ("options", pa.string()),  # planner options as JSON
    ("seed", pa.int64()),
    ("p_safe", pa.float64()),
    ("start", pa.list_(pa.float64())),  # (D,) metres / radians
    ("goal", pa.list_(pa.float64())),
    ("success", pa.bool_()),
    ("status", pa.string()),  # the PlanStatus name: "SUCCESS", "CUT_OFF", "INVALID_START", ...
    ("reason", pa.string()),  # "" on success
    ("max_occupancy", pa.float64()),
    ("length", pa.float64()),  # configuration-space length (metres for a mobile base)
    ("samples", pa.int64()),
    ("iterations", pa.int64()),
    ("time_s", pa.float64()),  # wall time of the planner call that planned the batch
    ("batch_size", pa.int64()),  # queries planned by that call
    ("waypoints", pa.list_(pa.list_(pa.float64()))),  # (K, D) evenly spaced along the path; null if not planned
    ("code_version", pa.string()),
    ("worker", pa.string()),  # host:pid of the worker process that planned the row
])


def _write_atomic(path: str, write) -> None:
    tmp = os.path.join(os.path.dirname(path), f".{os.path.basename(path)}.{uuid.uuid4().hex}.tmp")
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def write_json_atomic(path: str, data: dict) -> None:
    """Write ``data`` as JSON to ``path`` through a temporary file and a rename."""
    def write(tmp):
        with open(tmp, "w", encoding="utf-8") as fh:
            json.dump(data, fh, indent=1, default=str)
            fh.write("\n")

    _write_atomic(path, write)


class SweepStore:
    """The output folder ``root`` of a sweep (module docstring)."""

    def __init__(self, root: str):
        self.root = os.path.abspath(os.fspath(root))
        self.shards = os.path.join(self.root, "shards")
        self.failures = os.path.join(self.root, "failures")

    def prepare(self, description: dict) -> None:
        """Create the folders, drop temporary files a killed run left, and write ``spec.json``."""
        try:
            for folder in (self.shards, self.failures):
                os.makedirs(folder, exist_ok=True)
        except OSError as exc:
            raise InvalidInputError(f"--out {self.root}: {exc.strerror}") from None
        for tmp in glob.glob(os.path.join(self.shards, ".*.tmp")) + glob.glob(os.path.join(self.failures, ".*.tmp")):
            os.remove(tmp)
        write_json_atomic(os.path.join(self.root, "spec.json"), description)

    def finished(self) -> set[str]:
        """Ids of the tasks that have a shard."""
        return {os.path.basename(p)[:-len(".parquet")] for p in glob.glob(os.path.join(self.shards, "*.parquet"))}

    def failed(self) -> dict[str, dict]:
        """Failure records by task id."""
        out = {}
        for p in glob.glob(os.path.join(self.failures, "*.json")):
            with open(p, encoding="utf-8") as fh:
                out[os.path.basename(p)[:-len(".json")]] = json.load(fh)
        return out

    def write_shard(self, task_id: str, rows: list[dict]) -> None:
        """Write the rows of a finished task (dicts keyed by :data:`SCHEMA`'s names) and drop its failure record."""
        table = pa.Table.from_pylist(rows, schema=SCHEMA)
        _write_atomic(os.path.join(self.shards, f"{task_id}.parquet"), lambda tmp: pq.write_table(table, tmp))
        failure = os.path.join(self.failures, f"{task_id}.json")
        if os.path.exists(failure):
            os.remove(failure)

    def write_failure(self, task_id: str, record: dict) -> None:
        """Record why task ``task_id`` failed."""
        write_json_atomic(os.path.join(self.failures, f"{task_id}.json"), record)

    def read(self) -> pa.Table:
        """Every row of every shard, in task-id order (an empty table with :data:`SCHEMA` when none).

        Raises:
            InvalidInputError: ``root`` has no ``shards`` folder (not a sweep's output).
        """
        if not os.path.isdir(self.shards):
            raise InvalidInputError(f"{self.root}: not a sweep output folder (no shards/)")
        paths = sorted(glob.glob(os.path.join(self.shards, "*.parquet")))
        if not paths:
            return SCHEMA.empty_table()
        return pa.concat_tables([pq.read_table(p, schema=SCHEMA) for p in paths])


__all__ = ["SCHEMA", "SweepStore", "write_json_atomic"]
