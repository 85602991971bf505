"""Start-up cost: ``import torchsgfp`` against ``import torch`` alone, and the command line's wall time.

    python -m experiments.bench_startup [--reps 5] [--threads 1] [--out runs/bench_startup]

Every case runs ``--reps`` times in a fresh interpreter (this checkout's torchsgfp on
``PYTHONPATH``), timed from outside: wall clock around the child and its CPU time (user + system,
``RUSAGE_CHILDREN``), so interpreter start-up is included alike in every case. The cases:
``python -c pass``; ``import torch``; ``import torchsgfp`` (and which of the libraries a 2D plan does
not need at import are loaded after it); ``torchsgfp plan --help``; ``torchsgfp plan`` on the
default Intel query with the map and its coarse grid already cached (one untimed run first fills
the cache), with its picture (``plan.png``, the default) and with ``--no-picture``; and the same
``plan()`` call alone, then its picture (:func:`torchsgfp.sketch.sketch_plan`), timed inside their
process. The summary breaks the command down: ``import torch``, ``import torchsgfp`` beyond it, the
command's total, the plan itself (wall: the ``time_s`` the command writes in plan.json; CPU: the
call alone), the picture (the command less ``--no-picture``, and drawn alone), and the command
beyond ``import torch`` and the plan (target: at most 1 s). Each figure is given from every case's
least time over the repetitions (the run least disturbed by other jobs) and from its median; every
run is kept too. On a shared machine the CPU figures are the ones to read (the wall clock waits for
other jobs). Writes ``<out>/result.json``.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time

from experiments.common import output_dir, run_info, write_json

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
HEAVY = ("pytorch_kinematics", "trimesh", "matplotlib", "ray", "pyarrow", "scipy.sparse.csgraph")
TARGET_S = 1.0  # most a cached-map `torchsgfp plan` may spend beyond import torch and the plan itself
PLAN_ALONE = """
import json, os, resource, sys, time
import torchsgfp
from torchsgfp.cli import DEFAULT_GOAL, DEFAULT_START
m, robot = torchsgfp.load_map(), torchsgfp.DiscRobot(0.2)
def clocks():
    r = resource.getrusage(resource.RUSAGE_SELF)
    return time.perf_counter(), r.ru_utime + r.ru_stime
w0, c0 = clocks()
result = torchsgfp.plan(m, list(DEFAULT_START), list(DEFAULT_GOAL), robot, seed=0, p_safe=0.45, offset="auto",
                        max_iterations=500, record_samples=True)
w1, c1 = clocks()
from torchsgfp.sketch import sketch_plan
sketch_plan(result, m, robot).save(os.path.join(sys.argv[1], "alone.png"))
w2, c2 = clocks()
print(json.dumps({"wall_s": w1 - w0, "cpu_s": c1 - c0, "picture_wall_s": w2 - w1, "picture_cpu_s": c2 - c1,
                  "success": bool(result.success[0])}))
"""


def timed(argv: list[str], env: dict) -> tuple[float, float, str]:
    """Run ``argv``; its wall and CPU seconds and its stdout."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    done = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=900)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(argv)} exited {done.returncode}: {done.stderr[-2000:]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu, done.stdout


def stats(values: list[float]) -> dict:
    return {"median": statistics.median(values), "min": min(values), "all": values}


def figures(result: dict, stat: str) -> dict:
    """The breakdown from each case's ``stat`` (``"min"`` or ``"median"``) over the repetitions, seconds:
    ``import torch``; ``import torchsgfp`` beyond it; the command's total; the plan itself (wall: the
    command's own ``time_s`` in plan.json; CPU: the same call timed alone); the picture (the command
    less ``--no-picture``); and the command beyond ``import torch`` and the plan, against the target."""
    time_of = lambda name, clock: result[name][clock][stat]  # noqa: E731
    clocks = ("wall_s", "cpu_s")
    plan_s = {"wall_s": result["cli_plan"]["plan_time_s"][stat], "cpu_s": result["plan_alone"]["plan_call"]["cpu_s"][stat]}
    overhead = {case: {c: time_of(case, c) - time_of("import_torch", c) - plan_s[c] for c in clocks}
                for case in ("cli_plan", "cli_plan_no_picture")}
    return {"import_torch": {c: time_of("import_torch", c) for c in clocks},
            "import_torchsgfp_beyond_torch": {c: time_of("import_torchsgfp", c) - time_of("import_torch", c)
                                              for c in clocks},
            "cli_plan_total": {c: time_of("cli_plan", c) for c in clocks}, "plan_itself": plan_s,
            "picture_alone": {c: result["plan_alone"]["picture_call"][c][stat] for c in clocks},
            "picture_by_difference": {c: time_of("cli_plan", c) - time_of("cli_plan_no_picture", c) for c in clocks},
            "cli_plan_beyond_torch_and_plan": overhead["cli_plan"],
            "cli_plan_no_picture_beyond_torch_and_plan": overhead["cli_plan_no_picture"],
            "target_s": TARGET_S, "target_met_cpu": overhead["cli_plan"]["cpu_s"] <= TARGET_S,
            "target_met_wall": overhead["cli_plan"]["wall_s"] <= TARGET_S}


ROWS = (("import_torch", "`import torch`"), ("import_torchsgfp_beyond_torch", "`import torchsgfp` beyond it"),
        ("cli_plan_total", "`torchsgfp plan` (cached map, with plan.png)"),
        ("plan_itself", "the plan itself (wall: plan.json's `time_s`)"),
        ("picture_alone", "plan.png drawn alone"), ("picture_by_difference", "plan.png (command less `--no-picture`)"),
        ("cli_plan_beyond_torch_and_plan", "**command beyond `import torch` and the plan**"),
        ("cli_plan_no_picture_beyond_torch_and_plan", "the same with `--no-picture`"))


def markdown(summary: dict) -> str:
    """The breakdown as a table: seconds, least and median over the repetitions, CPU then wall."""
    lines = ["| seconds | CPU min | CPU median | wall min | wall median |", "| --- | --- | --- | --- | --- |"]
    for key, label in ROWS:
        lines.append(f"| {label} | " + " | ".join(f"{summary[stat][key][clock]:.2f}" for clock in ("cpu_s", "wall_s")
                                                   for stat in ("min", "median")) + " |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reps", type=int, default=5, help="runs of every case (default 5)")
    parser.add_argument("--threads", type=int, default=1, help="OMP_NUM_THREADS of the children (default 1)")
    parser.add_argument("--out", help="output folder (default runs/bench_startup/)")
    args = parser.parse_args()
    out = output_dir(args.out, "bench_startup")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([ROOT] + ([os.environ["PYTHONPATH"]] if os.environ.get(
        "PYTHONPATH") else [])), "OMP_NUM_THREADS": str(args.threads), "MPLBACKEND": "Agg"}
    py = sys.executable
    with tempfile.TemporaryDirectory() as tmp:
        cli_plan = [py, "-m", "torchsgfp.cli", "plan", "--quiet", "--out-dir", tmp]
        cases = {"python": [py, "-c", "pass"], "import_torch": [py, "-c", "import torch"],
                 "import_torchsgfp": [py, "-c", f"import sys, torchsgfp; print([m for m in {HEAVY!r} if m in sys.modules])"],
                 "cli_plan_help": [py, "-m", "torchsgfp.cli", "plan", "--help"], "cli_plan": cli_plan,
                 "cli_plan_no_picture": cli_plan + ["--no-picture"],
                 "plan_alone": [py, "-c", PLAN_ALONE, tmp]}
        timed(cli_plan, env)  # fills the map and coarse-grid caches
        runs: dict[str, dict[str, list]] = {name: {"wall_s": [], "cpu_s": [], "stdout": []} for name in cases}
        for _ in range(args.reps):  # interleaved, so that a busy spell of the machine hits every case
            for name, argv in cases.items():
                wall, cpu, stdout = timed(argv, env)
                runs[name]["wall_s"].append(wall)
                runs[name]["cpu_s"].append(cpu)
                runs[name]["stdout"].append(stdout)
                if name in ("cli_plan", "cli_plan_no_picture"):  # the plan time the command reports
                    with open(os.path.join(tmp, "plan.json")) as fh:
                        record = json.load(fh)
                    runs[name].setdefault("plan_time_s", []).append(record["time_s"])
                    runs[name].setdefault("success", []).append(record["success"])
    inner = [json.loads(s.splitlines()[-1]) for s in runs["plan_alone"]["stdout"]]
    result = {name: {"wall_s": stats(r["wall_s"]), "cpu_s": stats(r["cpu_s"])} for name, r in runs.items()}
    for name in ("cli_plan", "cli_plan_no_picture"):
        result[name]["plan_time_s"] = stats(runs[name]["plan_time_s"])
    result["plan_alone"]["plan_call"] = {"wall_s": stats([i["wall_s"] for i in inner]),
                                         "cpu_s": stats([i["cpu_s"] for i in inner])}
    result["plan_alone"]["picture_call"] = {"wall_s": stats([i["picture_wall_s"] for i in inner]),
                                            "cpu_s": stats([i["picture_cpu_s"] for i in inner])}
    result["heavy_modules_after_import"] = json.loads(runs["import_torchsgfp"]["stdout"][-1].replace("'", '"'))
    summary = {stat: figures(result, stat) for stat in ("min", "median")}
    summary["plan_success"] = runs["cli_plan"]["success"] + runs["cli_plan_no_picture"]["success"] + [
        i["success"] for i in inner]
    data = {"markdown": markdown(summary), "summary": summary, "cases": result, "reps": args.reps,
            "timing_note": "interleaved runs; on a shared machine read the CPU figures",
            "load_average_1min": os.getloadavg()[0], "run": run_info(args)}
    write_json(os.path.join(out, "result.json"), data)
    print(json.dumps(summary, indent=1))
    print(f"wrote {out}/result.json")


if __name__ == "__main__":
    main()
