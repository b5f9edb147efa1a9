"""CSL parser: the grammar of Def. 2.6 plus queries, derived operators, and caret errors."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tlswarm.agents.logic.csl import (
    CslAnd,
    CSLError,
    CslNext,
    CslOr,
    CslUntil,
    FalseF,
    Globally,
    Label,
    Not,
    Prob,
    ProbQuery,
    Steady,
    SteadyQuery,
    TrueF,
    parse_csl,
    subformulas,
)
from tlswarm.core.errors import TlswarmError
from tlswarm.core.exits import exit_code

a, b, c = Label("a"), Label("b"), Label("c")


def test_queries_and_path_operators():
    assert parse_csl("Pmax=? [a U<=3 b]") == ProbQuery(True, CslUntil(3.0, a, b))
    assert parse_csl("Pmin=? [F<=2.5 b]") == ProbQuery(False, CslUntil(2.5, TrueF(), b))
    assert parse_csl("Pmax=? [G<=1 !a]") == ProbQuery(True, Globally(1.0, Not(a)))
    assert parse_csl("Pmax=? [X<=4 !(a & b)]") == ProbQuery(True, CslNext(4.0, Not(CslAnd(a, b))))
    assert parse_csl("Pmax=? [a U b]") == ProbQuery(True, CslUntil(math.inf, a, b))
    assert parse_csl("Pmax=? [F<=inf b]") == ProbQuery(True, CslUntil(math.inf, TrueF(), b))
    assert parse_csl("Smax=? [a | b]") == SteadyQuery(True, CslOr(a, b))
    assert parse_csl("Smin=? [true]") == SteadyQuery(False, TrueF())


def test_state_formulas_precedence_and_nesting():
    assert parse_csl("a | b & !c") == CslOr(a, CslAnd(b, Not(c)))
    assert parse_csl("a -> b -> c") == CslOr(Not(a), CslOr(Not(b), c))
    assert parse_csl("!!a & false") == CslAnd(Not(Not(a)), FalseF())
    nested = parse_csl("P>=0.7 [(a | b) U<=3 (c & S>0.5 [P<0.2 [X a]])]")
    inner = Steady(">", 0.5, Prob("<", 0.2, CslNext(math.inf, a)))
    assert nested == Prob(">=", 0.7, CslUntil(3.0, CslOr(a, b), CslAnd(c, inner)))
    # children come before parents: the checker's bottom-up order
    order = subformulas(nested)
    assert order.index(inner) < order.index(nested) and order[-1] == nested


def test_quoted_labels_allow_operator_names():
    f = parse_csl('Pmax=? [("S" | "R") U<=3 "DA"]')
    assert f == ProbQuery(True, CslUntil(3.0, CslOr(Label("S"), Label("R")), Label("DA")))
    assert parse_csl('"U" & "my label"') == CslAnd(Label("U"), Label("my label"))


@pytest.mark.parametrize(
    ("text", "column", "fragment"),
    [
        ("Pmax=? [F<=3 a", 15, "expected ']'"),
        ("P>=1.5 [F a]", 4, "not in [0, 1]"),
        ("a & (b | c", 11, "expected ')'"),
        ("a & U", 5, "operator here"),
        ("P>=0.5 [Pmax=? [F a]]", 9, "gives a number"),
        ("Pmax=? [a & b]", 14, "expected a path formula"),
        ("Pmax=? [F>=3 a]", 10, "upper bound"),
        ("a $ b", 3, "unexpected character"),
        ("Pmax [F a]", 6, "'=?'"),
        ("a b", 3, "after a complete formula"),
        ('"abc', 1, "unterminated"),
        ("Pmax=? [a U<=3 b U<=2 c]", 18, "expected ']'"),
    ],
)
def test_errors_point_at_the_column(text, column, fragment):
    with pytest.raises(CSLError) as info:
        parse_csl(text)
    err = info.value
    assert isinstance(err, TlswarmError) and exit_code(err) == 2
    assert fragment in str(err)
    assert err.column == column - 1
    lines = str(err).splitlines()
    assert lines[0].endswith(f"at column {column}")
    # the caret sits under the offending character
    assert lines[2].index("^") - 2 == column - 1 and lines[1][2:] == text


def test_empty_formula():
    with pytest.raises(CSLError, match="empty"):
        parse_csl("   ")


_labels = st.sampled_from([Label("a"), Label("b"), Label("S"), TrueF(), FalseF()])
_bound = st.one_of(st.just(math.inf), st.sampled_from([0.0, 0.5, 2.0, 10.0]))
_prob = st.sampled_from([0.0, 0.25, 0.5, 1.0])
_cmp = st.sampled_from(["<", "<=", ">", ">="])


def _extend(children):
    path = st.one_of(
        st.builds(CslNext, _bound, children),
        st.builds(CslUntil, _bound, children, children),
        st.builds(Globally, _bound, children),
    )
    return st.one_of(
        st.builds(Not, children),
        st.builds(CslAnd, children, children),
        st.builds(CslOr, children, children),
        st.builds(Prob, _cmp, _prob, path),
        st.builds(Steady, _cmp, _prob, children),
    )


_state = st.recursive(_labels, _extend, max_leaves=8)


@settings(max_examples=150, deadline=None)
@given(_state)
def test_printing_then_parsing_gives_the_same_tree(f):
    text = str(f)
    assert parse_csl(text) == f
    assert parse_csl(str(ProbQuery(True, CslUntil(1.0, f, f)))) == ProbQuery(
        True, CslUntil(1.0, f, f)
    )
