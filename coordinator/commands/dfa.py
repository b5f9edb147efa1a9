"""`tlswarm dfa FORMULA`: the minimal DFA of good prefixes, as text, JSON or Graphviz dot."""

from __future__ import annotations

import argparse
import json
from typing import TYPE_CHECKING

from tlswarm.coordinator.commands._args import (
    add_dfa_limits,
    add_formula,
    dfa_limits,
    print_json,
    read_formula,
)

if TYPE_CHECKING:  # the translator is imported when the command runs (fast --help)
    from tlswarm.agents.logic.dfa import DFA


def dfa_json(dfa: DFA) -> dict[str, object]:
    """The public JSON shape of ``tlswarm dfa --json`` (docs/logic.md)."""
    from tlswarm.agents.logic.guards import labelled_edges

    return {
        "propositions": list(dfa.propositions),
        "states": dfa.num_states,
        "initial": dfa.initial,
        "accepting": sorted(dfa.accepting),
        "rejecting": sorted(dfa.rejecting),
        "transitions": [{"from": q, "to": r, "guard": g} for q, r, g in labelled_edges(dfa)],
    }


def _role(dfa: DFA, q: int) -> str:
    if q in dfa.accepting:
        return "accepting (good)"
    if q in dfa.rejecting:
        return "rejecting (bad)"
    return ""


def dfa_text(formula: str, dfa: DFA) -> str:
    from tlswarm.agents.logic.guards import labelled_edges

    lines = [
        f"formula: {formula}",
        f"propositions: {', '.join(dfa.propositions) or '(none)'}",
        f"states: {dfa.num_states}, initial {dfa.initial}, "
        f"accepting {sorted(dfa.accepting) or 'none'}, rejecting {sorted(dfa.rejecting) or 'none'}",
        "transitions:",
    ]
    edges = labelled_edges(dfa)
    width = len(str(dfa.num_states - 1))
    for q, r, g in edges:
        lines.append(f"  {q:>{width}} -> {r:<{width}}  {g}")
    roles = [(q, _role(dfa, q)) for q in range(dfa.num_states) if _role(dfa, q)]
    if roles:
        lines.append("states marked: " + "; ".join(f"{q} {role}" for q, role in roles))
    return "\n".join(lines)


def dfa_dot(formula: str, dfa: DFA) -> str:
    from tlswarm.agents.logic.guards import labelled_edges

    lines = [
        "digraph dfa {",
        "  rankdir=LR;",
        f"  label={json.dumps(formula)};",
        '  start [shape=point, label=""];',
    ]
    for q in range(dfa.num_states):
        if q in dfa.accepting:
            attrs = 'shape=doublecircle, color="darkgreen"'
        elif q in dfa.rejecting:
            attrs = 'shape=circle, style=dashed, color="red"'
        else:
            attrs = "shape=circle"
        lines.append(f'  q{q} [label="{q}", {attrs}];')
    lines.append(f"  start -> q{dfa.initial};")
    for q, r, g in labelled_edges(dfa):
        lines.append(f"  q{q} -> q{r} [label={json.dumps(g)}];")
    lines.append("}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    from tlswarm.agents.logic.translate import build_dfa

    formula = read_formula(args.formula)
    dfa = build_dfa(formula, **dfa_limits(args))
    if args.json:
        print_json(dfa_json(dfa))
    elif args.dot:
        print(dfa_dot(formula, dfa))
    else:
        print(dfa_text(formula, dfa))
    return 0


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "dfa",
        help="the minimal DFA of good prefixes of an scLTL formula",
        description="Print the complete minimal DFA over 2^AP accepting exactly the good "
        "prefixes of FORMULA (every infinite extension satisfies it).",
    )
    add_formula(p, "F (a & F b)")
    out = p.add_mutually_exclusive_group()
    out.add_argument("--json", action="store_true", help="one JSON object on stdout")
    out.add_argument("--dot", action="store_true", help="Graphviz dot on stdout")
    add_dfa_limits(p)
    p.set_defaults(handler=run)
