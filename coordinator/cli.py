"""The `tlswarm` command line: finds every subcommand module and maps errors to exit codes."""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys
from collections.abc import Sequence

import coordinator.commands as _commands
from agents.errors import TlswarmError


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="tlswarm",
        description="A distributed multi-robot runtime for temporal-logic missions.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    # Each module in coordinator/commands registers its own subcommand, so adding a command
    # never means editing this file.
    for info in sorted(pkgutil.iter_modules(_commands.__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        module = importlib.import_module(f"coordinator.commands.{info.name}")
        register = getattr(module, "register", None)
        if register is not None:
            register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        code = args.handler(args)
    except TlswarmError as error:
        print(f"tlswarm {args.command}: {error}", file=sys.stderr)
        return error.exit_code
    except KeyboardInterrupt:
        print(f"tlswarm {args.command}: interrupted", file=sys.stderr)
        return 130
    return int(code or 0)


if __name__ == "__main__":
    sys.exit(main())
