"""Spot as an oracle: on thousands of random formulas our DFA, verdicts and distances equal
those computed from Spot's deterministic terminal automaton (`spot.translate(...,
'deterministic', 'complete', 'sbacc')`)."""

from __future__ import annotations

import importlib
import os
import random
import re
from collections import deque

import numpy as np
import pytest

from tlswarm.agents.logic.dfa import DFA
from tlswarm.agents.logic.monitor import BAD, GOOD, INCONCLUSIVE, Monitor
from tlswarm.agents.logic.syntax import (
    FALSE,
    TRUE,
    Eventually,
    Formula,
    Next,
    NotProp,
    Prop,
    Until,
    conj,
    disj,
)
from tlswarm.agents.logic.translate import to_dfa

if os.environ.get("CI") == "true":
    # CI must have Spot: a missing import fails here. Spot first: its wheel makes its BDD
    # module ``buddy`` importable once spot is loaded.
    spot = importlib.import_module("spot")
    buddy = importlib.import_module("buddy")
else:
    spot = pytest.importorskip("spot")
    buddy = pytest.importorskip("buddy")

PROPS = ("a", "b", "c", "d", "e")
_KEYWORDS = {"X", "F", "U", "true", "false"}


def spot_syntax(text: str) -> str:
    """Our printer's output in Spot syntax: the same operators and precedence (checked below);
    proposition names are quoted so that e.g. ``Xa`` stays a name in Spot."""
    return re.sub(
        r"[A-Za-z_][A-Za-z0-9_]*",
        lambda m: m.group() if m.group() in _KEYWORDS else f'"{m.group()}"',
        text,
    )


def random_formula(rng: random.Random, props: tuple[str, ...], depth: int) -> Formula:
    if depth == 0 or rng.random() < 0.2:
        r = rng.random()
        if r < 0.04:
            return TRUE
        if r < 0.08:
            return FALSE
        p = rng.choice(props)
        return Prop(name=p) if r < 0.7 else NotProp(name=p)
    op = rng.choice(("&", "|", "X", "F", "U", "U"))
    sub = lambda: random_formula(rng, props, depth - 1)  # noqa: E731
    if op == "&":
        return conj(sub(), sub())
    if op == "|":
        return disj(sub(), sub())
    if op == "X":
        return Next(arg=sub())
    if op == "F":
        return Eventually(arg=sub())
    return Until(left=sub(), right=sub())


class SpotAutomaton:
    """Spot's automaton as an explicit table over our letters, with semantic good/bad states."""

    def __init__(self, text: str, props: tuple[str, ...]) -> None:
        aut = spot.translate(spot_syntax(text), "deterministic", "complete", "sbacc")
        assert aut.is_deterministic() and aut.prop_complete().is_true()
        n = aut.num_states()
        width = 1 << len(props)
        variables = [aut.register_ap(p) for p in props]
        cubes = []
        for x in range(width):
            cube = buddy.bddtrue
            for i, v in enumerate(variables):
                cube &= buddy.bdd_ithvar(v) if x >> i & 1 else buddy.bdd_nithvar(v)
            cubes.append(cube)
        delta = np.full((n, width), -1, dtype=np.int64)
        for s in range(n):
            for edge in aut.out(s):
                for x in range(width):
                    if (edge.cond & cubes[x]) != buddy.bddfalse:
                        assert delta[s, x] == -1, "Spot's automaton is not deterministic"
                        delta[s, x] = edge.dst
        assert (delta >= 0).all()
        acc = aut.acc()
        if acc.is_t():
            accepting = set(range(n))
        elif acc.is_f():
            accepting = set()
        else:
            accepting = {s for s in range(n) if aut.state_is_accepting(s)}
        self.delta = delta
        self.initial = aut.get_init_state_number()
        succ = [set(delta[s].tolist()) for s in range(n)]
        # Büchi with state acceptance. Good: every run from s is accepting, i.e. no reachable
        # cycle through non-accepting states only. Bad: no accepting run, i.e. no reachable
        # cycle through an accepting state.
        rejecting_cycle = _on_cycle(succ, set(range(n)) - accepting)
        accepting_cycle = {s for s in accepting if s in _reach_back(succ, {s}, set(range(n)))}
        self.good = {s for s in range(n) if not (_reach(succ, s) & rejecting_cycle)}
        self.bad = {s for s in range(n) if not (_reach(succ, s) & accepting_cycle)}
        self.to_good = [_bfs(succ, s, self.good) for s in range(n)]
        self.to_bad = [_bfs(succ, s, self.bad) for s in range(n)]

    def verdict(self, s: int) -> str:
        return GOOD if s in self.good else BAD if s in self.bad else INCONCLUSIVE


def _reach(succ: list[set[int]], s: int) -> set[int]:
    seen = {s}
    stack = [s]
    while stack:
        for r in succ[stack.pop()]:
            if r not in seen:
                seen.add(r)
                stack.append(r)
    return seen


def _reach_back(succ: list[set[int]], start: set[int], allowed: set[int]) -> set[int]:
    """States in ``allowed`` reachable from ``start`` in one or more steps inside ``allowed``."""
    seen: set[int] = set()
    stack = list(start)
    while stack:
        for r in succ[stack.pop()]:
            if r in allowed and r not in seen:
                seen.add(r)
                stack.append(r)
    return seen


def _on_cycle(succ: list[set[int]], allowed: set[int]) -> set[int]:
    return {s for s in allowed if s in _reach_back(succ, {s}, allowed)}


def _bfs(succ: list[set[int]], s: int, targets: set[int]) -> int | None:
    dist = {s: 0}
    queue = deque([s])
    while queue:
        q = queue.popleft()
        if q in targets:
            return dist[q]
        for r in succ[q]:
            if r not in dist:
                dist[r] = dist[q] + 1
                queue.append(r)
    return None


def test_spot_reads_our_printer_like_our_parser() -> None:
    for text, structural in [
        ("a U b & c", '("a" U "b") & "c"'),
        ("F a U b | X c", '((F "a") U "b") | (X "c")'),
        ("a U b U c", '"a" U ("b" U "c")'),
        ("!a U X !b", '(!"a") U (X (!"b"))'),
        ("Xa & F b", '"Xa" & (F "b")'),
    ]:
        assert spot.formula(spot_syntax(text)) == spot.formula(structural)


def test_known_automaton() -> None:
    ours = to_dfa("F a & F b")
    theirs = SpotAutomaton("F a & F b", ours.propositions)
    assert len(theirs.good) == 1 and not theirs.bad
    assert (
        DFA(
            propositions=ours.propositions,
            delta=theirs.delta,
            initial=theirs.initial,
            accepting=theirs.good,
        ).minimize()
        == ours
    )


def _check(f: Formula, rng: random.Random) -> None:
    text = str(f)
    ours = to_dfa(f)
    props = ours.propositions
    theirs = SpotAutomaton(text, props)
    # Same language of good prefixes: Spot's automaton with its good states accepting,
    # minimised, is our (canonically numbered, minimal) DFA.
    spot_dfa = DFA(
        propositions=props, delta=theirs.delta, initial=theirs.initial, accepting=theirs.good
    ).minimize()
    assert spot_dfa == ours, text
    assert ours.num_states == spot_dfa.num_states
    # Verdicts and distances along random words, computed on Spot's own states.
    monitor = Monitor.of(ours)
    for _ in range(4):
        q, s = ours.initial, theirs.initial
        for _ in range(rng.randint(0, 8) + 1):
            assert monitor.verdict[q] == theirs.verdict(s), text
            assert monitor.to_good[q] == theirs.to_good[s], text
            assert monitor.to_bad[q] == theirs.to_bad[s], text
            x = rng.randrange(ours.num_letters)
            q, s = ours.step(q, x), int(theirs.delta[s, x])


@pytest.mark.parametrize("seed", range(6))
def test_random_formulas_against_spot(seed: int) -> None:
    rng = random.Random(1000 + seed)
    for _ in range(500):
        props = PROPS[: rng.randint(1, 5)]
        _check(random_formula(rng, props, rng.randint(1, 5)), rng)
