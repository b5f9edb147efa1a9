"""`tlswarm project`: is a team task trace-closed and a product language, and each local DFA."""

from __future__ import annotations

import argparse
import re
from typing import TYPE_CHECKING, Any

from tlswarm.coordinator.commands._args import add_formula, print_json, read_formula

if TYPE_CHECKING:  # the trace analysis is imported when the command runs (fast --help)
    from tlswarm.agents.logic.traces import DistributedAlphabet, Distribution, EventDFA

_SPEC = re.compile(r"\s*([^=\s]*)\s*=(.*)\Z")


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "project",
        help="check a team task against the robots' alphabets and print each local DFA",
        description=(
            "Check whether the language of FORMULA over single events is trace-closed and a "
            "product language for the given distributed alphabet, and print the minimal DFA of "
            "each projection. Exit 0 when it is trace-closed, 1 when it is not (the robots "
            "cannot split it), 2 for bad input."
        ),
    )
    add_formula(p, "F a & F b")
    p.add_argument(
        "--alphabet",
        action="append",
        required=True,
        metavar="NAME=EVENT[,EVENT...]",
        help="one agent's alphabet Σ_i (repeat for each agent)",
    )
    p.add_argument(
        "--propositions",
        metavar="P[,P...]",
        default=None,
        help="further known propositions (request types) that the formula does not mention",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(handler=run)


def parse_alphabets(specs: list[str]) -> DistributedAlphabet:
    """``["r1=a,b", "r2=b,c"]`` -> the distributed alphabet (TaskDistributionError if malformed)."""
    from tlswarm.agents.logic.traces import DistributedAlphabet, TaskDistributionError

    agents: dict[str, list[str]] = {}
    for spec in specs:
        match = _SPEC.match(spec)
        expected = "expected NAME=EVENT[,EVENT...], e.g. --alphabet r1=a,b"
        if match is None or not match.group(1):
            raise TaskDistributionError(f"--alphabet {spec!r}: {expected}")
        name = match.group(1)
        events = [e.strip() for e in match.group(2).split(",")]
        if any(not e for e in events):
            raise TaskDistributionError(f"--alphabet {spec!r}: an empty event name; {expected}")
        if name in agents:
            raise TaskDistributionError(f"--alphabet {spec!r}: agent {name!r} is given twice")
        agents[name] = events
    return DistributedAlphabet(agents=agents)


def _names(text: str | None) -> list[str] | None:
    from tlswarm.agents.logic.traces import TaskDistributionError

    if text is None:
        return None
    names = [p.strip() for p in text.split(",")]
    if any(not p for p in names):
        raise TaskDistributionError(
            f"--propositions {text!r}: expected P[,P...] with no empty names"
        )
    return names


def local_json(dfa: EventDFA) -> dict[str, Any]:
    return {
        "events": list(dfa.events),
        "states": dfa.num_states,
        "initial": dfa.initial,
        "accepting": sorted(dfa.accepting),
        "transitions": [
            {"from": q, "to": int(dfa.delta[q, j]), "event": e}
            for q in range(dfa.num_states)
            for j, e in enumerate(dfa.events)
        ],
    }


def result_json(d: Distribution) -> dict[str, Any]:
    cex = d.trace.counterexample
    return {
        "events": list(d.events),
        "trace_closed": d.trace_closed,
        "trace_counterexample": None if cex is None else cex.as_json(),
        "product_language": d.product_language,
        "product_counterexample": (
            None if d.product.counterexample is None else list(d.product.counterexample)
        ),
        "local": {name: local_json(d.local[name]) for name in d.alphabet.agents},
    }


def result_text(d: Distribution) -> str:
    a = d.alphabet
    pairs = ", ".join(f"({x}, {y})" for x, y in a.independent_pairs()) or "none"
    lines = [
        f"events: {', '.join(d.events)}",
        f"alphabets: {a.describe()}",
        f"independent pairs: {pairs}",
    ]
    if not d.satisfiable:
        lines.append("note: no word of single events satisfies the task")
    cex = d.trace.counterexample
    lines.append("trace-closed: yes" if cex is None else f"trace-closed: no: {cex.describe()}")
    lines.append(
        "product language: yes"
        if d.product_language
        else f"product language: no: {d.product.describe()}"
    )
    for name in a.agents:
        local = d.local[name]
        lines.append(
            f"local DFA of {name} over {{{', '.join(local.events)}}}: {local.num_states} "
            f"state{'s' if local.num_states != 1 else ''}, initial {local.initial}, "
            f"accepting {{{', '.join(map(str, sorted(local.accepting)))}}}"
        )
        for q in range(local.num_states):
            moves = ", ".join(
                f"{e} -> {int(local.delta[q, j])}" for j, e in enumerate(local.events)
            )
            lines.append(f"  {q}: {moves}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    from tlswarm.agents.logic.traces import analyse

    alphabet = parse_alphabets(args.alphabet)
    result = analyse(read_formula(args.formula), alphabet, propositions=_names(args.propositions))
    if args.json:
        print_json(result_json(result))
    else:
        print(result_text(result))
    # Not trace-closed: the team cannot split the task (README: 1, a well-formed "no").
    return 0 if result.trace_closed else 1
