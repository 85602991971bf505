"""Planning at scale: sweeps of maps x robots x queries x planners x seeds on Ray, into Parquet.

    from torchsgfp.sweep import run_sweep, PlanDataset
    report = run_sweep("experiments/sweeps/table1_intel.yaml", "runs/sweep_table1")
    data = PlanDataset("runs/sweep_table1", planner="ours_offset")

Needs the ``sweep`` extra (``pip install 'torchsgfp[sweep]'``: Ray and pyarrow). The core package
never imports this one.

* :mod:`.spec` -- the YAML spec and its tasks, with ids that depend only on what a task plans;
* :mod:`.queries` -- free start/goal pairs drawn in a map;
* :mod:`.worker` -- a worker (Ray actor) that plans a task into rows and keeps its maps;
* :mod:`.store` -- the output folder: a Parquet shard per task, written atomically, failure records;
* :mod:`.driver` -- :func:`run_sweep`: local Ray or a cluster, restarts that skip finished tasks;
* :mod:`.dataset` -- :class:`PlanDataset`, a ``torch.utils.data.Dataset`` over a sweep's output.
"""
from .dataset import PlanDataset, read_sweep
from .driver import SweepReport, run_sweep
from .spec import SweepSpec, Task, expand_tasks, load_spec, parse_spec
from .store import SCHEMA, SweepStore
from .worker import SweepWorker

__all__ = ["run_sweep", "SweepReport", "PlanDataset", "read_sweep", "load_spec", "parse_spec", "expand_tasks",
           "SweepSpec", "Task", "SweepStore", "SCHEMA", "SweepWorker"]
