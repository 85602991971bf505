"""Independent safety judge over every shipped map: plan ``N`` random queries per map with ``plan()``'s
defaults and judge each success (``tests/judge.py``; maps, robots and judges in ``tests/judge_maps.py``).

    OMP_NUM_THREADS=1 python -m experiments.judge_sweep [--n 12] [--arm-n 4] [--seed 0] [--maps NAME ...]
        [--out DIR]

Per map: queries, successes, judge violations (successes the judge calls unsafe), the worst
penetration depth among them (m) and where, the largest trained-map occupancy (CARMEN logs), the
deepest real-mesh self-contact (arms), the distinct failure reasons and the wall time. Target: 0
violations on every map. Writes
``<out>/result.json`` (default ``../runs/judge_sweep``).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "tests"))  # the independent judge lives with the tests

from experiments.common import write_json  # noqa: E402
from judge_maps import CASES, sweep  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=12, help="random queries per map of a mobile base")
    parser.add_argument("--arm-n", type=int, default=4, help="random queries per arm scene")
    parser.add_argument("--seed", type=int, default=0, help="seed of sample_queries' generator")
    parser.add_argument("--maps", nargs="*", default=None, help=f"subset of {[c.name for c in CASES]}")
    parser.add_argument("--out", default=os.path.join(HERE, "..", "runs", "judge_sweep"))
    args = parser.parse_args()
    names = {c.name for c in CASES}
    unknown = set(args.maps or []) - names
    if unknown:
        parser.error(f"unknown maps {sorted(unknown)}; choose from {sorted(names)}")
    results = {}
    for case in CASES:
        if args.maps and case.name not in args.maps:
            continue
        t = time.perf_counter()
        n = args.arm_n if case.arm else args.n
        results[case.name] = {**sweep(case, n, args.seed), "time_s": round(time.perf_counter() - t, 1)}
        print(case.name, json.dumps(results[case.name]), flush=True)
    os.makedirs(args.out, exist_ok=True)
    write_json(os.path.join(args.out, "result.json"), {"n": args.n, "arm_n": args.arm_n, "seed": args.seed,
                                                       "maps": results})


if __name__ == "__main__":
    main()
