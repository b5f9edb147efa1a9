"""`tlswarm monitor FORMULA --trace FILE`: the LTL3 verdict and distances after each prefix."""

from __future__ import annotations

import argparse
import json
import sys

from tlswarm.coordinator.commands._args import (
    add_dfa_limits,
    add_formula,
    dfa_limits,
    positive_int,
    print_json,
    read_formula,
)
from tlswarm.core.errors import TlswarmError

# A trace is read whole into memory and every step printed: bounded (README "Limits").
MAX_TRACE_BYTES = 64 << 20
MAX_TRACE_STEPS = 100_000


class TraceError(TlswarmError):
    """A trace file that is missing, not JSON, or not an array of arrays of names."""


def read_trace(path: str, max_steps: int = MAX_TRACE_STEPS) -> list[list[str]]:
    """The steps of a trace file (``-`` = stdin): each step the names true at that step."""
    where = "trace from stdin" if path == "-" else f"trace {path}"
    try:
        if path == "-":
            text = sys.stdin.read(MAX_TRACE_BYTES + 1)
        else:
            with open(path, encoding="utf-8") as handle:
                text = handle.read(MAX_TRACE_BYTES + 1)
    except OSError as error:
        raise TraceError(f"{where}: cannot read it ({error.strerror or error})") from None
    except UnicodeDecodeError:
        raise TraceError(f"{where}: not UTF-8 text") from None
    if len(text) > MAX_TRACE_BYTES:
        raise TraceError(
            f"{where}: more than {MAX_TRACE_BYTES >> 20} MB",
            expected=f"a trace of at most {MAX_TRACE_BYTES >> 20} MB",
        )
    try:
        data = json.loads(text)
    except RecursionError:
        raise TraceError(
            f"{where}: arrays nested too deeply", expected='an array of steps such as [["a"], []]'
        ) from None
    except json.JSONDecodeError as error:
        raise TraceError(
            f"{where}: not JSON (line {error.lineno}, column {error.colno}: {error.msg}); "
            'expected an array of steps such as [["a"], [], ["a", "b"]]'
        ) from None
    if not isinstance(data, list):
        raise TraceError(
            f"{where}: expected a JSON array of steps, got {type(data).__name__} "
            '(e.g. [["a"], [], ["a", "b"]])'
        )
    if len(data) > max_steps:
        raise TraceError(
            f"{where}: {len(data)} steps",
            expected=f"at most {max_steps} (raise it with --max-steps)",
        )
    for k, step in enumerate(data):
        if not isinstance(step, list) or not all(isinstance(name, str) for name in step):
            raise TraceError(
                f"{where}: step {k} (0-based) must be an array of proposition names, "
                f"got {json.dumps(step)}"
            )
    return data


def _cell(value: int | None) -> str:
    return "-" if value is None else str(value)


def run(args: argparse.Namespace) -> int:
    from tlswarm.agents.logic.monitor import Monitor
    from tlswarm.agents.logic.translate import build_dfa

    formula = read_formula(args.formula)
    if args.formula == "@-" and args.trace == "-":
        raise TraceError("FORMULA @- and --trace -: both from stdin; give one of them as a file")
    # formula errors first: they are about the command line
    dfa = build_dfa(formula, **dfa_limits(args))
    trace = read_trace(args.trace, args.max_steps)
    steps = Monitor.of(dfa).trace(trace)
    verdict = steps[-1].verdict
    # The verdict after the whole trace decides the exit status, as for `tlswarm check`:
    # good 0, bad 1 (a verdict, not an error); inconclusive 0 (nothing is violated yet).
    code = 1 if verdict == "bad" else 0
    if args.json:
        print_json({"formula": formula, "verdict": verdict, "trace": [s.as_json() for s in steps]})
        return code
    print(f"formula: {formula}")
    print(f"{'step':>4}  {'verdict':<12}  {'to_good':>7}  {'to_bad':>6}  letter")
    for s in steps:
        letter = "" if s.step == 0 else "{" + ", ".join(sorted(set(trace[s.step - 1]))) + "}"
        print(
            f"{s.step:>4}  {s.verdict:<12}  {_cell(s.to_good):>7}  {_cell(s.to_bad):>6}  {letter}"
        )
    print(f"verdict: {verdict}")
    return code


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "monitor",
        help="LTL3 verdicts of a trace against an scLTL formula",
        description="Run the LTL3 monitor of FORMULA over a trace and print, for every prefix "
        "length k = 0..n, the verdict (good / bad / inconclusive) and the fewest letters to a "
        "good and to a bad prefix. Exit 1 when the whole trace is bad, 0 when it is good or "
        "inconclusive, 2 for bad input.",
    )
    add_formula(p, "F (a & F b)")
    p.add_argument(
        "--trace",
        required=True,
        metavar="FILE",
        help="JSON array of steps, each an array of the names true then (FILE or - for stdin)",
    )
    p.add_argument(
        "--max-steps",
        type=positive_int,
        default=MAX_TRACE_STEPS,
        metavar="N",
        help=f"longest trace read (default {MAX_TRACE_STEPS})",
    )
    add_dfa_limits(p)
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    p.set_defaults(handler=run)
