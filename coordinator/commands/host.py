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
    p.add_argument(
        "--max-robots",
        type=int,
        default=128,
        metavar="N",
        help="refuse to start more robot processes on this host (default 128)",
    )
    p.set_defaults(handler=handle)


def handle(args: argparse.Namespace) -> int:
    from tlswarm.coordinator.host import HostConfig, main, parse_ranges
    from tlswarm.core.errors import TlswarmError

    robots = parse_ranges(args.robots)
    if len(robots) > args.max_robots:
        raise TlswarmError(
            f"{len(robots)} robots to start on this host, more than {args.max_robots}",
            where="--robots",
            expected=f"at most {args.max_robots} (raise it with --max-robots)",
        )
    config = HostConfig(connect=args.connect, robots=robots, join_timeout=args.join_timeout)
    return main(config)
