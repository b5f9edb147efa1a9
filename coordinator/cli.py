"""The `tlswarm` command line: a light table of subcommands, one imported on dispatch."""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence
from typing import NoReturn

from tlswarm.core.errors import TlswarmError
from tlswarm.core.exits import BAD_INPUT, INTERRUPTED, exit_code, report_internal

# Every subcommand with its one-line help. `tlswarm --help` is built from this table alone, and
# `tlswarm CMD ...` imports only tlswarm.coordinator.commands.CMD (whose `register` adds the
# arguments; its implementation is imported when it runs), so no command pays for another's
# zenoh, mcap or scipy start-up. tests/coordinator/test_cli_conventions.py checks that the table
# and the modules of coordinator/commands agree.
COMMANDS: dict[str, str] = {
    "run": "run a scenario: one process per robot, an MCAP log",
    "host": "run robots of a multi-host run on this host (joins `tlswarm run --listen`)",
    "info": "summarise a run log: channels, message counts, ticks, robots, outcome",
    "dfa": "the minimal DFA of good prefixes of an scLTL formula",
    "monitor": "LTL3 verdicts of a trace against an scLTL formula",
    "plan": "shortest path on a text map whose word satisfies an scLTL task",
    "project": "check a team task against the robots' alphabets and print each local DFA",
    "replay": "re-run a logged run (or one robot's planner) and compare with the log",
    "view": "write a rerun recording (.rrd) of a run log",
    "check": "global monitor verdict of a run's served requests (team runs)",
    "csl": "synthesise a policy for a CSL formula on a CTMDP (MODEL.json, .drn, .tra)",
    "synth": "reactive synthesis: a Mealy strategy for the robot, or the environment's "
    "counter-strategy",
    "calibrate": "estimate a DICE scenario's CTMDP rates from pymunk runs (MODEL.json, intervals)",
    "world": "generate a map: rooms, doors, corridors and labelled request cells",
    "sweep": "run a grid of scenarios (robots, world size, noise, task size) x seeds; tabulate",
}


class _Parser(argparse.ArgumentParser):
    """argparse with the project's convention for bad input: one line on stderr, exit 2."""

    def error(self, message: str) -> NoReturn:
        hint = f"see `{self.prog} --help`"
        self.exit(BAD_INPUT, f"{self.prog}: {message}; {hint}\n")


def _version() -> str:
    from tlswarm import __version__

    return f"tlswarm {__version__}"


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The parser: every command by its help line; ``only``'s module adds its arguments."""
    parser = _Parser(
        prog="tlswarm",
        description="A distributed multi-robot runtime for temporal-logic missions. "
        "Exit codes: 0 success, 1 task not satisfied / not satisfiable / verdict no, "
        "2 bad input, 3 runtime failure or internal error.",
    )
    parser.add_argument("--version", action="version", version=_version())
    sub = parser.add_subparsers(
        dest="command", metavar="COMMAND", required=True, parser_class=_Parser
    )
    for name, help_text in COMMANDS.items():
        if name == only:
            module = importlib.import_module(f"tlswarm.coordinator.commands.{name}")
            module.register(sub)
        else:
            # Listed by name and help only; argparse needs the entry for `--help` and for
            # its "invalid choice" message, never its arguments.
            sub.add_parser(name, help=help_text)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    first = next((a for a in argv if not a.startswith("-")), None)
    parser = build_parser(first)
    args = parser.parse_args(argv)
    name = f"tlswarm {args.command}"
    try:
        code = args.handler(args)
    except TlswarmError as error:
        print(f"{name}: {error}", file=sys.stderr)
        return exit_code(error)
    except KeyboardInterrupt:
        print(f"{name}: interrupted", file=sys.stderr)
        return INTERRUPTED
    except BrokenPipeError:
        # The reader of our output went away (`tlswarm info RUN | head`): not an error of ours.
        # Point stdout at /dev/null so the interpreter's final flush does not raise again.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
    except Exception as error:  # a bug of ours: one line and exit 3, never a traceback or 1
        line, code = report_internal(error, command=name)
        print(f"{name}: {line}", file=sys.stderr)
        return code
    return int(code or 0)


if __name__ == "__main__":
    sys.exit(main())
