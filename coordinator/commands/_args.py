"""What every command shares: formula arguments (text, @FILE, @- for stdin) and the JSON layout."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from tlswarm.core.errors import TlswarmError

FORMULA_HELP = "@FILE reads it from FILE, @- from stdin"
# A formula file bigger than this is refused before it is read (a formula is a line, not data).
MAX_FORMULA_BYTES = 1 << 20


class ArgumentError(TlswarmError):
    """A command-line value that cannot be used (exit 2)."""


def add_formula(p: argparse.ArgumentParser, example: str, *, optional: bool = False) -> None:
    """The positional FORMULA of dfa, monitor, plan, project, synth, check and csl."""
    p.add_argument(
        "formula",
        metavar="FORMULA",
        nargs="?" if optional else None,
        help=f"the formula, e.g. {example!r} (quote it); {FORMULA_HELP}",
    )


def read_formula(text: str, what: str = "FORMULA") -> str:
    """The formula itself: ``text``, or the contents of ``@FILE`` (``@-``: stdin), stripped.

    '@' starts no formula of either syntax (scLTL, CSL), so the convention is unambiguous.
    In a file, lines starting with '#' are comments and the other lines are joined by spaces.
    """
    if not text.startswith("@"):
        return text
    source = text[1:]
    where = f"{what} {text}"
    if not source:
        raise ArgumentError("'@' names no file", where=where, expected="@FILE or @- (stdin)")
    try:
        if source == "-":
            raw = sys.stdin.read(MAX_FORMULA_BYTES + 1)
        else:
            with open(source, encoding="utf-8") as handle:
                raw = handle.read(MAX_FORMULA_BYTES + 1)
    except OSError as error:
        raise ArgumentError(f"cannot read it ({error.strerror or error})", where=where) from None
    except UnicodeDecodeError:
        raise ArgumentError("not UTF-8 text", where=where) from None
    if len(raw) > MAX_FORMULA_BYTES:
        raise ArgumentError(
            f"more than {MAX_FORMULA_BYTES} characters", where=where, expected="a formula"
        )
    lines = [line.strip() for line in raw.splitlines()]
    formula = " ".join(line for line in lines if line and not line.startswith("#"))
    if not formula:
        raise ArgumentError("no formula in it (empty or only comments)", where=where)
    return formula


# The translator's defaults (agents/logic/translate.py MAX_STATES, MAX_PROPOSITIONS,
# HARD_MAX_PROPOSITIONS), repeated so `--help` imports no translator; dfa_limits checks them.
DEFAULT_MAX_STATES = 50_000
DEFAULT_MAX_PROPOSITIONS = 16
HARD_MAX_PROPOSITIONS = 24


def positive_int(text: str) -> int:
    """argparse type: an integer >= 1 (argparse turns the ValueError into one line, exit 2)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {value}")
    return value


def add_dfa_limits(p: argparse.ArgumentParser) -> None:
    """``--max-states`` and ``--max-propositions``: the translation's limits (README "Limits")."""
    p.add_argument(
        "--max-states",
        type=positive_int,
        default=DEFAULT_MAX_STATES,
        metavar="N",
        help=f"refuse a formula whose automaton explores more states (default "
        f"{DEFAULT_MAX_STATES})",
    )
    p.add_argument(
        "--max-propositions",
        type=positive_int,
        default=DEFAULT_MAX_PROPOSITIONS,
        metavar="N",
        help=f"refuse a formula with more propositions (default {DEFAULT_MAX_PROPOSITIONS}, at "
        f"most {HARD_MAX_PROPOSITIONS})",
    )


def dfa_limits(args: argparse.Namespace) -> dict[str, int]:
    """The keywords of ``to_dfa``/``build_dfa`` from the command line (checked first)."""
    from tlswarm.agents.logic import translate

    assert (translate.MAX_STATES, translate.MAX_PROPOSITIONS, translate.HARD_MAX_PROPOSITIONS) == (
        DEFAULT_MAX_STATES,
        DEFAULT_MAX_PROPOSITIONS,
        HARD_MAX_PROPOSITIONS,
    ), "_args.py's translation defaults are out of date"
    if args.max_propositions > HARD_MAX_PROPOSITIONS:
        raise ArgumentError(
            f"{args.max_propositions} is more than {HARD_MAX_PROPOSITIONS}",
            where="--max-propositions",
            expected=f"at most {HARD_MAX_PROPOSITIONS} (the letter table has 2^k columns)",
        )
    return {"max_states": args.max_states, "max_propositions": args.max_propositions}


DEFAULT_MAX_LOG_MB = 512  # logs/reader.py MAX_LOG_BYTES


def add_log_limit(p: argparse.ArgumentParser) -> None:
    """``--max-log-mb``: the largest log read into memory (README "Limits")."""
    p.add_argument(
        "--max-log-mb",
        type=positive_int,
        default=DEFAULT_MAX_LOG_MB,
        metavar="MB",
        help=f"refuse a larger log (it is read into memory; default {DEFAULT_MAX_LOG_MB})",
    )


def log_limit(args: argparse.Namespace) -> int:
    """``open_log``'s ``max_bytes`` from ``--max-log-mb``."""
    return int(args.max_log_mb) << 20


def print_json(value: dict[str, Any]) -> None:
    """The one `--json` layout: one JSON object on one line of stdout, keys sorted, no NaN."""
    print(json.dumps(value, sort_keys=True, allow_nan=False))
