"""`tlswarm view RUN.mcap -o RUN.rrd`: write a rerun recording of a run log (offline)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from tlswarm.coordinator.commands._args import add_log_limit, log_limit


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "view",
        help="write a rerun recording (.rrd) of a run log",
        description=(
            "Turn a tlswarm MCAP log (also one cut short by a crash, with a warning) into a "
            "rerun recording, offline: the map, what each robot knows over time, robots and "
            "trajectories, plans and frontiers, DFA states, sensing readings and an event log, "
            "on the 'tick' timeline. Open it with `rerun RUN.rrd`. Needs tlswarm[viz]."
        ),
    )
    p.add_argument("log", metavar="RUN.mcap", help="a log written by tlswarm run")
    p.add_argument("-o", "--out", metavar="RUN.rrd", help="output file (default: RUN.rrd)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    add_log_limit(p)
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from tlswarm.logs.reader import open_log
    from tlswarm.logs.rerun_export import export_rerun

    log = open_log(args.log, warn=False, max_bytes=log_limit(args))
    if log.warning:
        print(f"tlswarm view: warning: {log.warning}", file=sys.stderr)
    out = Path(args.out) if args.out else Path(args.log).with_suffix(".rrd")
    stats = export_rerun(log, out)
    if args.json:
        data = {
            "rrd": str(stats.path),
            "ticks": stats.ticks,
            "messages": stats.messages,
            "entities": sorted(stats.entities),
            "bytes": stats.bytes,
            "complete": log.complete,
        }
        print(json.dumps(data, sort_keys=True))
    else:
        print(stats.describe())
    return 0
