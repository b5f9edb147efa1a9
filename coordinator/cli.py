"""The `tlswarm` command line: finds every subcommand module and maps errors to exit codes."""

from __future__ import annotations

import argparse
import importlib
import os
import pkgutil
import sys
from collections.abc import Sequence

import tlswarm.coordinator.commands as _commands
from tlswarm.core.errors import TlswarmError
from tlswarm.core.exits import exit_code


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The parser; with ``only``, just that subcommand's module is imported (fast start-up)."""
    parser = argparse.ArgumentParser(
        prog="tlswarm",
        description="A distributed multi-robot runtime for temporal-logic missions.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    # Each module in coordinator/commands registers its own subcommand, so adding a command
    # never means editing this file.
    names = sorted(m.name for m in pkgutil.iter_modules(_commands.__path__))
    names = [n for n in names if not n.startswith("_")]
    if only in names:
        # A command's module is named after it: importing only that one keeps `tlswarm dfa`
        # from paying for zenoh, mcap and scipy start-up.
        names = [only]
    for name in names:
        module = importlib.import_module(f"tlswarm.coordinator.commands.{name}")
        register = getattr(module, "register", None)
        if register is not None:
            register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    first = next((a for a in argv if not a.startswith("-")), None)
    parser = build_parser(first)
    args = parser.parse_args(argv)
    try:
        code = args.handler(args)
    except TlswarmError as error:
        print(f"tlswarm {args.command}: {error}", file=sys.stderr)
        return exit_code(error)
    except KeyboardInterrupt:
        print(f"tlswarm {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # The reader of our output went away (`tlswarm info RUN | head`): not an error of ours.
        # Point stdout at /dev/null so the interpreter's final flush does not raise again.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
    return int(code or 0)


if __name__ == "__main__":
    sys.exit(main())
