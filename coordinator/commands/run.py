"""`tlswarm run SCENARIO.toml`: launch a swarm, show progress, print the summary."""

from __future__ import annotations

import argparse
import sys
import time


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser("run", help="run a scenario: one process per robot, an MCAP log")
    p.add_argument("scenario", help="scenario TOML file")
    p.add_argument("--out", default="runs", help="directory for the log (default: runs/)")
    p.add_argument("--log", help="exact log path (overrides --out)")
    p.add_argument("--seed", type=int, help="override [run] seed")
    p.add_argument("--max-ticks", type=int, help="override [run] max_ticks")
    p.add_argument("--port", type=int, help="router port on 127.0.0.1 (default: a free one)")
    p.add_argument(
        "--listen",
        help="router endpoint tcp/ADDR:PORT for a multi-host run (default: loopback only)",
    )
    p.add_argument(
        "--remote",
        help="robot ids that join from other hosts with `tlswarm host`, e.g. 8-15",
    )
    p.add_argument(
        "--join-timeout", type=float, default=120.0, help="seconds to wait for remote robots"
    )
    p.add_argument(
        "--max-robots",
        type=int,
        default=128,
        metavar="N",
        help="refuse a run that would start more robot processes on this host (default 128)",
    )
    p.add_argument("--json", action="store_true", help="print the summary as JSON on stdout")
    p.add_argument("--quiet", action="store_true", help="no live progress line")
    p.add_argument(
        "--check",
        action="store_true",
        help="validate everything a run would (scenario, team task, every robot's mind, the "
        "world, the log path, the options) and start no process; exit 0 or 2",
    )
    p.set_defaults(handler=handle)


class _Progress:
    """One self-overwriting status line on a terminal; silent when stderr is not a tty."""

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled and sys.stderr.isatty()
        self.last = 0.0

    def __call__(self, tick: int, failed: int, elapsed: float) -> None:
        now = time.monotonic()
        if not self.enabled or now - self.last < 0.2:
            return
        self.last = now
        rate = tick / elapsed if elapsed > 0 else 0.0
        sys.stderr.write(f"\rtick {tick:>6}  {rate:7.1f} ticks/s  robots failed: {failed}   ")
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write("\r" + " " * 60 + "\r")


def handle(args: argparse.Namespace) -> int:
    # Imported here: every `tlswarm` command pays only for what it uses (zenoh, mcap).
    from tlswarm.coordinator.host import parse_ranges
    from tlswarm.coordinator.launch import RunConfig, check_run, run
    from tlswarm.coordinator.summary import format_table, summarise
    from tlswarm.logs.reader import open_log

    config = RunConfig(
        scenario=args.scenario,
        out_dir=args.out,
        seed=args.seed,
        max_ticks=args.max_ticks,
        port=args.port,
        log_path=args.log,
        listen=args.listen,
        remote_robots=parse_ranges(args.remote, "--remote") if args.remote else frozenset(),
        join_timeout=args.join_timeout,
        max_robots=args.max_robots,
    )
    if args.check:
        report = check_run(config)
        if args.json:
            from tlswarm.coordinator.commands._args import print_json

            print_json(report)
        else:
            print(
                f"{args.scenario}: ok: {len(report['robots'])} robots, "
                f"{report['rows']}x{report['cols']} map, seed {report['seed']}, max_ticks "
                f"{report['max_ticks']}, log {report['log']} (nothing started)"
            )
        return 0
    progress = _Progress(not args.quiet)
    try:
        result = run(config, on_progress=progress)
    finally:
        progress.close()
    summary = summarise(open_log(result.log, warn=False))
    if args.json:
        from tlswarm.coordinator.commands._args import print_json

        print_json(summary.to_json())
    else:
        print(format_table(summary))
        print(f"{result.ticks} ticks in {result.wall_s:.1f} s ({result.ended or 'ended'})")
    if result.interrupted:
        print(f"tlswarm run: interrupted; log kept at {result.log}", file=sys.stderr)
    # satisfied -> 0; unsatisfied, jammed (no robot made progress: sim/jam.py) or a failed
    # robot -> 1 (a well-formed run whose answer is "no"); bad input and run failures raise.
    return 0 if summary.outcome == "satisfied" else 1
