"""``torchsgfp sweep SPEC.yaml --out DIR``: the command line's entry into :func:`run_sweep`."""
from __future__ import annotations

from .driver import run_sweep


def sweep_command(args) -> int:
    """Run the sweep the parsed ``args`` name; print a summary. Exit code 0, or 1 when a task failed."""
    report = run_sweep(args.spec, args.out, address=args.address, workers=args.workers,
                       retry_failed=args.retry_failed, progress=not args.quiet)
    if not args.quiet:
        print(f"{report.tasks} tasks: {report.skipped} already done, {report.finished} finished now "
              f"({report.rows} rows, {report.workers} workers, {report.wall_s:.1f} s), {len(report.failed)} failed"
              + (f" (see {args.out}/failures/)" if report.failed else "") + f"\n  wrote {args.out}/shards/")
    return 1 if report.failed else 0
