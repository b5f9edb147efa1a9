"""The truth-table DFA of formulas without temporal operators against the progression path."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.agents.logic.strategies import formulas, literals
from tlswarm.agents.logic import translate
from tlswarm.agents.logic.dfa import DFA
from tlswarm.agents.logic.syntax import Formula, conj, disj
from tlswarm.agents.logic.translate import LocalTables, to_dfa_tables

PROPS = ("a", "b", "c", "d", "e", "f")


def propositional(max_leaves: int = 10) -> st.SearchStrategy[Formula]:
    """Formulas of literals and constants under and/or only (no X, F, U)."""

    def extend(children: st.SearchStrategy[Formula]) -> st.SearchStrategy[Formula]:
        pair = st.tuples(children, children)
        return st.one_of(pair.map(lambda fg: conj(*fg)), pair.map(lambda fg: disj(*fg)))

    return st.recursive(literals(PROPS), extend, max_leaves=max_leaves)


def _general(f: Formula, extra: tuple[str, ...]) -> tuple[DFA, LocalTables]:
    """The progression path's answer (the truth-table path switched off for one call)."""
    fast = translate._propositional_dfa
    translate._propositional_dfa = lambda *_: None  # type: ignore[assignment]
    try:
        return to_dfa_tables(f, extra)
    finally:
        translate._propositional_dfa = fast


def _same(a: tuple[DFA, LocalTables], b: tuple[DFA, LocalTables]) -> None:
    (d1, l1), (d2, l2) = a, b
    assert d1.propositions == d2.propositions
    assert d1.initial == d2.initial
    assert d1.accepting == d2.accepting
    assert d1.rejecting == d2.rejecting
    assert d1.delta.dtype == d2.delta.dtype
    assert np.array_equal(d1.delta, d2.delta)
    assert l1.supports == l2.supports
    assert len(l1.rows) == len(l2.rows)
    for r1, r2 in zip(l1.rows, l2.rows, strict=True):
        assert r1.dtype == r2.dtype
        assert np.array_equal(r1, r2)


@settings(max_examples=300, deadline=None)
@given(f=propositional(), extra=st.sets(st.sampled_from(PROPS), max_size=2))
def test_truth_table_dfa_equals_the_progression_path(f: Formula, extra: set[str]) -> None:
    props = tuple(sorted(extra))
    fast = to_dfa_tables(f, props)
    _same(fast, _general(f, props))


@settings(max_examples=100, deadline=None)
@given(f=formulas(max_leaves=6))
def test_temporal_formulas_are_left_to_progression(f: Formula) -> None:
    temporal = any(op in str(f) for op in ("X", "F", "U"))
    props = translate.formula_propositions(f)
    assert (translate._propositional_dfa(f, props) is None) == temporal


@pytest.mark.parametrize(
    ("text", "states", "accepting", "rejecting"),
    [
        # breadth-first numbering: letter 0 (every proposition false) reaches state 1
        ("p", 3, {2}, {1}),
        ("!p", 3, {1}, {2}),
        ("a | !a", 1, {0}, set()),
        ("a & !a", 1, set(), {0}),
    ],
)
def test_tiny_cases_match_the_progression_path(
    text: str, states: int, accepting: set[int], rejecting: set[int]
) -> None:
    fast = to_dfa_tables(text)
    _same(fast, _general(translate.parse(text), ()))
    assert fast[0].num_states == states
    assert fast[0].accepting == accepting
    assert fast[0].rejecting == rejecting
