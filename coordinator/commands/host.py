"""`tlswarm host --connect tcp/ADDR:PORT --robots 8-15`: run some of a run's robots here."""

from __future__ import annotations

import argparse


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "host", help="run robots of a multi-host run on this host (joins `tlswarm run --listen`)"
    )
    p.add_argument("--connect", required=True, help="the run's router, tcp/ADDR:PORT")
    p.add_argument("--robots", required=True, help="robot ids to run here, e.g. 8-15 or 1,3")
    p.add_argument("--join-timeout", type=float, default=60.0, help="seconds to find the run")
    p.set_defaults(handler=handle)


def handle(args: argparse.Namespace) -> int:
    from tlswarm.coordinator.host import HostConfig, main, parse_ranges

    config = HostConfig(
        connect=args.connect, robots=parse_ranges(args.robots), join_timeout=args.join_timeout
    )
    return main(config)
