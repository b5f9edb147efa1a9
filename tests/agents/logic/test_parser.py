"""Parser: precedence, associativity, negation pushing, canonical printing, column-exact errors."""

from __future__ import annotations

import pytest
from hypothesis import given, settings

from tests.agents.logic.strategies import formulas
from tlswarm.agents.logic.parser import FormulaError, parse
from tlswarm.agents.logic.syntax import (
    FALSE,
    TRUE,
    And,
    Eventually,
    Next,
    NotProp,
    Or,
    Prop,
    Until,
    conj,
    disj,
    propositions,
)
from tlswarm.core.errors import TlswarmError

a, b, c, d = (Prop(name=n) for n in "abcd")
na, nb, nc = (NotProp(name=n) for n in "abc")


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("true", TRUE),
        ("false", FALSE),
        ("a", a),
        ("!a", na),
        ("(a)", a),
        ("((a))", a),
        # unary binds tighter than U, U tighter than &, & tighter than |, | tighter than ->
        ("F a U b", Until(left=Eventually(arg=a), right=b)),
        ("X a U b", Until(left=Next(arg=a), right=b)),
        ("!a U b", Until(left=na, right=b)),
        ("a & b U c", conj(a, Until(left=b, right=c))),
        ("a U b & c", conj(Until(left=a, right=b), c)),
        ("a | b & c", disj(a, conj(b, c))),
        ("a & b | c", disj(conj(a, b), c)),
        ("X a & b", conj(Next(arg=a), b)),
        ("F a | b", disj(Eventually(arg=a), b)),
        ("a -> b | c", disj(na, b, c)),
        ("a | b -> c", conj(na, nb) | c),
        # associativity
        ("a U b U c", Until(left=a, right=Until(left=b, right=c))),
        ("(a U b) U c", Until(left=Until(left=a, right=b), right=c)),
        ("a -> b -> c", disj(na, nb, c)),  # a -> (b -> c)
        ("(a -> b) -> c", disj(conj(a, nb), c)),
        ("a & b & c", And(args=(a, b, c))),
        ("a | (b | c)", Or(args=(a, b, c))),
        # negations pushed to the propositions
        ("!!a", a),
        ("!true", FALSE),
        ("!false", TRUE),
        ("!(a & b)", disj(na, nb)),
        ("!(a | !b)", conj(na, b)),
        ("!X a", Next(arg=na)),
        ("!(X (a & X b))", Next(arg=disj(na, Next(arg=nb)))),
        ("!(a -> b)", conj(a, nb)),
        ("!(a -> F b)", None),  # error: !(F b)
        ("a -> X (b | c)", disj(na, Next(arg=disj(b, c)))),
        # normalisation: sorted, deduplicated, constants absorbed, p & !p decided
        ("b & a & b", conj(a, b)),
        ("a & true", a),
        ("a | true", TRUE),
        ("a & false", FALSE),
        ("a & !a", FALSE),
        ("a | !a", TRUE),
        # names
        ("Xa", Prop(name="Xa")),
        ("F_1 & _x", conj(Prop(name="F_1"), Prop(name="_x"))),
        ("Fa U Ub", Until(left=Prop(name="Fa"), right=Prop(name="Ub"))),
        ("F\ta\n& b", conj(Eventually(arg=a), b)),
    ],
)
def test_parse(text: str, expected) -> None:
    if expected is None:
        with pytest.raises(FormulaError):
            parse(text)
    else:
        assert parse(text) == expected


def test_printer_examples() -> None:
    assert str(parse("F a U b")) == "F a U b"
    assert str(parse("F (a U b)")) == "F (a U b)"
    assert str(parse("(a U b) U c")) == "(a U b) U c"
    assert str(parse("a U (b U c)")) == "a U b U c"
    assert str(parse("(a | b) & c")) == "c & (a | b)"
    assert str(parse("!(a -> b)")) == "a & !b"
    assert str(parse("X (a & b)")) == "X (a & b)"
    assert str(parse("X !a")) == "X !a"


@settings(max_examples=300, deadline=None)
@given(formulas())
def test_print_parse_roundtrip(f) -> None:
    text = str(f)
    assert parse(text) == f
    assert str(parse(text)) == text
    assert set(propositions(f)) <= set("abcde")


@pytest.mark.parametrize(
    ("text", "column", "words"),
    [
        ("", 1, "empty formula"),
        ("   ", 1, "empty formula"),
        ("a & ", 5, "expected a formula after '&'"),
        ("F a & F b &", 12, "expected a formula after '&'"),
        ("(a & b", 1, "unbalanced parentheses"),
        ("F (a & (b | c)", 3, "unbalanced parentheses"),
        ("a & b)", 6, "unbalanced parentheses"),
        ("a # b", 3, "unknown token '#'"),
        ("a - b", 3, "unknown token '-'"),
        ("a ∧ b", 3, "unknown token"),
        ("G a", 1, "'G'"),
        ("F a & G b", 7, "'G'"),
        ("a R b", 3, "'R'"),
        ("a W b", 3, "'W'"),
        ("!(F a)", 2, "'(F a)' is not co-safe under the negation at column 1"),
        ("!F a", 2, "'F a' is not co-safe"),
        ("b & !(a U b)", 6, "'(a U b)' is not co-safe under the negation at column 5"),
        ("F a -> b", 1, "'F a' is not co-safe on the left of '->' at column 5"),
        ("!(a & X F b)", 9, "'F b' is not co-safe"),
        ("!!(!F a)", 5, "'F a' is not co-safe under the negation at column 4"),
        ("a b", 3, "unexpected 'b' after a complete formula"),
        ("()", 2, "expected a formula inside '()'"),
        ("X", 2, "expected a formula after 'X'"),
        ("& a", 1, "expected a formula, found '&'"),
        ("a & U b", 5, "expected a formula after '&', found 'U'"),
        ("(a b)", 4, "expected ')'"),
        ("a -> ", 6, "expected a formula after '->'"),
    ],
)
def test_errors(text: str, column: int, words: str) -> None:
    with pytest.raises(FormulaError) as caught:
        parse(text)
    error = caught.value
    assert isinstance(error, TlswarmError)
    assert error.column == column
    assert error.text == text
    message = str(error)
    first, shown, caret = message.split("\n")
    assert first.startswith(f"column {column}: ")
    assert words in first
    # The caret sits under the offending column of the echoed formula.
    assert caret.index("^") - 2 == column - 1
    assert shown[2:] == text.replace("\t", " ")


def test_negation_through_implication_is_co_safe_where_allowed() -> None:
    # !(f -> g) = f & !g: the left side keeps its polarity, so F is fine there.
    assert parse("!(F a -> b)") == conj(Eventually(arg=a), nb)
    # nested implications flip polarity twice
    assert parse("(F a -> b) -> c") == disj(conj(Eventually(arg=a), nb), c)


def test_parse_rejects_non_strings() -> None:
    with pytest.raises(TypeError):
        parse(3)  # type: ignore[arg-type]


def test_deep_nesting_is_an_error_not_a_crash() -> None:
    with pytest.raises(FormulaError):
        parse("(" * 5000 + "a" + ")" * 5000)
    assert parse("X " * 50 + "a") == _nexts(50)


def _nexts(n: int):
    f = a
    for _ in range(n):
        f = Next(arg=f)
    return f


def test_values_are_validated() -> None:
    with pytest.raises(ValueError):
        Prop(name="G")
    with pytest.raises(ValueError):
        Prop(name="1a")
    with pytest.raises(ValueError):
        And(args=(b, a))  # unsorted
    with pytest.raises(ValueError):
        Or(args=(a,))
    with pytest.raises(ValueError):
        And(args=(a, TRUE))
    assert hash(parse("F a & b")) == hash(parse("b & F a"))
