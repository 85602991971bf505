"""The sweep driver: tasks to Ray actors, results to shards, restarts that finish only what is left.

:func:`run_sweep` starts a local Ray instance (or joins a cluster at ``address``), creates one
:class:`~torchsgfp.sweep.worker.SweepWorker` actor per worker and keeps one task in flight on
each. A free worker takes a task on a map it already holds, else a map no other worker holds,
else the map with the most tasks left: each worker loads a map once and keeps it. The driver
writes every finished task's shard itself, so the output needs no shared filesystem. A worker
that dies is replaced and its task is queued again (``max_attempts`` in all); a task that raises
is recorded in ``failures/`` and the sweep goes on.
"""
from __future__ import annotations

import os
import socket
import sys
import time
from collections import defaultdict, deque
from dataclasses import dataclass, field

from ..errors import InvalidInputError
from .spec import SweepSpec, Task, expand_tasks, load_spec
from .store import SweepStore, write_json_atomic
from .worker import SweepWorker


@dataclass
class SweepReport:
    """What a call of :func:`run_sweep` did."""

    tasks: int  # tasks in the spec
    skipped: int  # already finished (or failed, without retry_failed) before this run
    finished: int  # tasks finished by this run
    failed: list[str] = field(default_factory=list)  # ids of the tasks that failed in this run
    rows: int = 0  # rows written by this run
    retried: int = 0  # tasks sent again because their worker died
    workers: int = 0
    wall_s: float = 0.0  # from the first task sent to the last shard written (Ray start-up excluded)
    startup_s: float = 0.0  # Ray start-up or connection, and actor creation

    def as_dict(self) -> dict:
        return dict(self.__dict__)


def _describe(spec: SweepSpec, tasks: list[Task]) -> dict:
    return {"name": spec.name, "maps": [m.describe() for m in spec.maps], "robots": [r.describe() for r in spec.robots],
            "queries": spec.queries.describe(), "planners": [p.describe() for p in spec.planners],
            "seeds": list(spec.seeds), "batch": spec.batch, "p_safe": spec.p_safe, "waypoints": spec.waypoints,
            "tasks": [t.id for t in tasks]}


class _Queue:
    """Tasks waiting, grouped by map, handed out to keep each worker on the maps it holds."""

    def __init__(self, tasks: list[Task]):
        self.by_map: dict[str, deque] = defaultdict(deque)
        for t in tasks:
            self.by_map[t.map.key].append(t)

    def __len__(self) -> int:
        return sum(len(q) for q in self.by_map.values())

    def push(self, task: Task) -> None:
        self.by_map[task.map.key].appendleft(task)

    def pop(self, held: set[str], held_elsewhere: set[str]) -> Task:
        left = {k: q for k, q in self.by_map.items() if q}
        mine = [k for k in left if k in held]
        fresh = [k for k in left if k not in held_elsewhere]
        key = (mine or fresh or [max(left, key=lambda k: len(left[k]))])[0]
        return left[key].popleft()


def _reachable(address: str, timeout: float = 5.0) -> None:
    """Raise :class:`InvalidInputError` unless ``HOST:PORT`` accepts a TCP connection (Ray's own
    client retries an unreachable cluster for minutes). Other forms (``auto``, ``ray://...``) pass."""
    host, sep, port = address.rpartition(":")
    if not sep or not port.isdigit() or "/" in address:
        return
    try:
        socket.create_connection((host, int(port)), timeout=timeout).close()
    except OSError as exc:
        raise InvalidInputError(f"--address {address}: no Ray cluster answers there ({exc.strerror or exc})") from None


def _start_ray(address: str | None, workers: int | None):
    import ray

    if ray.is_initialized():
        return ray, False
    if address is None:  # a local instance of our own, even if another one runs on this machine
        ray.init(address="local", num_cpus=max(workers or 0, os.cpu_count() or 1), include_dashboard=False,
                 log_to_driver=False, logging_level="WARNING")
    else:
        _reachable(address)
        try:
            ray.init(address=address, log_to_driver=False, logging_level="WARNING")
        except (ConnectionError, ValueError) as exc:
            raise InvalidInputError(f"--address {address}: cannot join the Ray cluster ({exc})") from None
    return ray, True


def run_sweep(spec: SweepSpec | str, out: str, *, address: str | None = None, workers: int | None = None,
              retry_failed: bool = False, max_attempts: int = 3, progress: bool = False) -> SweepReport:
    """Plan every task of ``spec`` (a :class:`SweepSpec` or a YAML path) that ``out`` has no shard of.

    Args:
        out: the output folder (:mod:`torchsgfp.sweep.store`); created.
        address: a Ray cluster to join (``ray start --head`` prints it; ``"auto"`` finds a local one).
            None: start a local Ray instance for this call and stop it afterwards. An already
            initialised Ray (``ray.init`` by the caller) is used as it is and left running.
        workers: actors to create (default: the cluster's CPUs divided by the spec's ``worker.num_cpus``).
        retry_failed: plan the tasks recorded in ``failures/`` again (default: leave them recorded).
        max_attempts: tries of a task whose worker died before a failure is recorded.
        progress: a progress bar on stderr.

    Returns:
        :class:`SweepReport`, also written to ``out/last_run.json`` when tasks ran. A library call has
        no side effects beyond ``out``.

    Raises:
        InvalidInputError: a malformed spec, ``workers`` < 1, or an unreachable ``address``.
    """
    spec = load_spec(spec) if isinstance(spec, (str, os.PathLike)) else spec
    if workers is not None and not (isinstance(workers, int) and workers >= 1):
        raise InvalidInputError(f"workers must be an integer >= 1, got {workers!r}")
    if not (isinstance(max_attempts, int) and max_attempts >= 1):
        raise InvalidInputError(f"max_attempts must be an integer >= 1, got {max_attempts!r}")
    tasks = expand_tasks(spec)
    store = SweepStore(out)
    store.prepare(_describe(spec, tasks))
    done = store.finished() | (set() if retry_failed else set(store.failed()))
    todo = [t for t in tasks if t.id not in done]
    report = SweepReport(tasks=len(tasks), skipped=len(tasks) - len(todo), finished=0)
    if not todo:
        return report
    t0 = time.perf_counter()
    ray, started = _start_ray(address, workers)
    try:
        n = workers or max(1, int(ray.cluster_resources().get("CPU", 1) // max(spec.num_cpus, 1e-9)))
        n = min(n, len(todo))
        Actor = ray.remote(num_cpus=spec.num_cpus, num_gpus=spec.num_gpus, max_restarts=0)(SweepWorker)
        report.workers = n
        report.startup_s = time.perf_counter() - t0
        _drive(ray, lambda: Actor.remote(spec.threads), n, _Queue(todo), store, report, max_attempts, progress)
    finally:
        if started:
            ray.shutdown()
    write_json_atomic(os.path.join(store.root, "last_run.json"), report.as_dict())
    return report


def _drive(ray, new_actor, n: int, queue: _Queue, store: SweepStore, report: SweepReport, max_attempts: int,
           progress: bool) -> None:
    """Keep one task in flight on each of ``n`` actors until ``queue`` is empty and every task is back."""
    from tqdm import tqdm

    t0 = time.perf_counter()
    actors = [new_actor() for _ in range(n)]
    held: list[set[str]] = [set() for _ in range(n)]
    attempts: dict[str, int] = defaultdict(int)
    inflight: dict = {}  # object ref -> (actor index, task)
    bar = tqdm(total=len(queue), disable=not progress, file=sys.stderr, unit="task")

    def send(i: int) -> None:
        task = queue.pop(held[i], set().union(*(h for j, h in enumerate(held) if j != i)))
        held[i].add(task.map.key)
        attempts[task.id] += 1
        inflight[actors[i].run.remote(task)] = (i, task)

    for i in range(n):
        if len(queue):
            send(i)
    while inflight:
        ready, _ = ray.wait(list(inflight), num_returns=1)
        i, task = inflight.pop(ready[0])
        try:
            out = ray.get(ready[0])
        except ray.exceptions.RayActorError as exc:  # the worker process died: replace it, try again
            actors[i], held[i] = new_actor(), set()
            out = {"error": {"type": type(exc).__name__, "message": f"worker died {attempts[task.id]} times: {exc}"}}
            if attempts[task.id] < max_attempts:
                queue.push(task)
                report.retried += 1
                out = None
        except ray.exceptions.RayError as exc:
            out = {"error": {"type": type(exc).__name__, "message": str(exc)}}
        if out is not None and "error" in out:
            store.write_failure(task.id, {"task_id": task.id, **out["error"], "attempts": attempts[task.id],
                                          "map": task.map.key, "robot": task.robot.key, "planner": task.planner.name,
                                          "seed": task.seed, "queries": [task.first, task.first + task.count]})
            report.failed.append(task.id)
        elif out is not None:
            store.write_shard(task.id, out["rows"])
            report.finished += 1
            report.rows += len(out["rows"])
        bar.update(out is not None)
        if len(queue):
            send(i)
    bar.close()
    report.wall_s = time.perf_counter() - t0


__all__ = ["run_sweep", "SweepReport"]
