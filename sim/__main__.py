"""`python -m tlswarm.sim`: the simulator process of one run (spawned by `tlswarm run`)."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from tlswarm.core.errors import TlswarmError
from tlswarm.core.exits import exit_code
from tlswarm.sim.process import START_TIMEOUT_S, SimConfig, main


def parse_args(argv: Sequence[str] | None = None) -> SimConfig:
    p = argparse.ArgumentParser(prog="python -m tlswarm.sim", description=__doc__)
    p.add_argument("--router", required=True, help="router endpoint, tcp/127.0.0.1:PORT")
    p.add_argument("--run-id", required=True, help="the run's key chunk (tlswarm/<run-id>/...)")
    p.add_argument("--scenario", required=True, type=Path, help="scenario TOML file")
    p.add_argument("--seed", type=int, help="override [run] seed")
    p.add_argument("--max-ticks", type=int, help="override [run] max_ticks")
    p.add_argument(
        "--deadline", type=float, help="seconds to wait for each tick's Cmds (default [run])"
    )
    p.add_argument(
        "--first-deadline", type=float, help="the same for tick 0 (default 3 x --deadline)"
    )
    p.add_argument(
        "--start-timeout",
        type=float,
        default=START_TIMEOUT_S,
        help="seconds to wait for the coordinator's Control 'start'",
    )
    p.add_argument("--parent", type=int, help="end when this process (the coordinator) is gone")
    a = p.parse_args(argv)
    return SimConfig(
        router=a.router,
        run_id=a.run_id,
        scenario=a.scenario,
        seed=a.seed,
        max_ticks=a.max_ticks,
        deadline=a.deadline,
        first_deadline=a.first_deadline,
        start_timeout=a.start_timeout,
        parent=a.parent,
    )


def cli(argv: Sequence[str] | None = None) -> int:
    try:
        return main(parse_args(argv))
    except TlswarmError as error:
        print(f"tlswarm sim: {error}", file=sys.stderr)
        return exit_code(error)
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    raise SystemExit(cli())
