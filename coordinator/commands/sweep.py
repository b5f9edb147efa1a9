"""`tlswarm sweep SWEEP.toml`: a grid of real runs, a tidy table of log metrics, and plots."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "sweep",
        help="run a grid of scenarios (robots, world size, noise, task size) x seeds; tabulate",
        description=(
            "Run every point of a sweep (a base scenario and a grid of parameters, see "
            "docs/sweeps.md) as a real `tlswarm run` with its own MCAP log, a few at a time. "
            "Metrics come from the logs. Writes OUT/results.csv, OUT/results.json and "
            "OUT/plots/*.png; OUT/journal.jsonl lets an interrupted sweep resume."
        ),
    )
    p.add_argument("sweep", metavar="SWEEP.toml", help="sweep file")
    p.add_argument("--out", help="output directory (default: sweeps/<name>)")
    p.add_argument("--jobs", type=int, help="concurrent runs (default: [sweep] jobs or cores/2)")
    p.add_argument("--retry-failed", action="store_true", help="run failed points again")
    p.add_argument("--no-plots", action="store_true", help="tables only, no PNG plots")
    p.add_argument("--dry-run", action="store_true", help="list the points; run nothing")
    p.add_argument("--json", action="store_true", help="print the result as JSON on stdout")
    p.set_defaults(handler=handle)


def handle(args: argparse.Namespace) -> int:
    from tlswarm.coordinator.sweep import SweepOptions, default_jobs, run_sweep
    from tlswarm.coordinator.sweep_spec import SweepError, load_sweep

    spec = load_sweep(args.sweep)
    jobs = args.jobs if args.jobs is not None else spec.jobs or default_jobs()
    if jobs < 1:
        raise SweepError(f"--jobs: expected a positive integer, got {jobs}")
    out = Path(args.out) if args.out else Path("sweeps") / spec.name
    if args.dry_run:
        points = [
            {"key": p.key, "index": p.index, "seed": p.seed, "params": p.params}
            for p in spec.points
        ]
        if args.json:
            # One object, as every --json output (README): the points under "points".
            print(json.dumps({"sweep": spec.name, "points": points}, default=str, sort_keys=True))
        else:
            for p in spec.points:
                print(f"{p.key}  {p.label(spec.swept)} seed={p.seed}")
        return 0
    result = run_sweep(
        spec,
        SweepOptions(
            out_dir=out, jobs=jobs, retry_failed=args.retry_failed, plots=not args.no_plots
        ),
    )
    if args.json:
        print(
            json.dumps(
                {
                    "out": str(result.out_dir),
                    "total": result.total,
                    "ran": result.ran,
                    "skipped": result.skipped,
                    "failed": result.failed,
                    "interrupted": result.interrupted,
                    "csv": str(result.csv),
                    "json": str(result.json),
                    "plots": [str(p) for p in result.plots],
                },
                sort_keys=True,
            )
        )
    else:
        print(
            f"{len(result.rows)} of {result.total} runs recorded ({result.ran} now, "
            f"{result.skipped} from the journal), {result.failed} failed\n"
            f"table: {result.csv}\n       {result.json}\n"
            f"plots: {len(result.plots)} in {result.out_dir / 'plots'}"
        )
    if result.interrupted:
        print(
            f"tlswarm sweep: interrupted; {len(result.rows)} of {result.total} runs recorded, "
            "run the same command again to resume",
            file=sys.stderr,
        )
        return 130
    if result.failed:
        print(
            f"tlswarm sweep: {result.failed} of {result.total} runs failed (see the error "
            f"column of {result.csv})",
            file=sys.stderr,
        )
        return 3
    return 0
