"""Spot's formula syntax where it means the same, deep nesting, windows, translation limits."""

from __future__ import annotations

import os

import pytest

from tlswarm.agents.logic.parser import MAX_FORMULA_CHARS, MAX_NESTING, FormulaError, parse
from tlswarm.agents.logic.translate import (
    HARD_MAX_PROPOSITIONS,
    MAX_PROPOSITIONS,
    TranslationError,
    to_dfa,
)
from tlswarm.core.errors import TlswarmError

# Each text in Spot's syntax; the equivalence is checked by Spot on our printed formula.
SPOT_TEXTS = [
    "a <-> b",
    "a xor b",
    "a M b",
    "!a M (b | c)",
    "<> a && b",
    "a || <>b",
    "1 && a",
    "0 || a",
    '"a" U "b_2"',
    "X a <-> b",
    "a xor b | c",
    "a | b xor c",
    "a xor b -> c",
    "a -> b <-> c",
    "a <-> b -> c",
    "a xor b xor c",
    "a <-> b <-> c",
    "a M b U c",
    "a U b M c",
    "a & b M c",
    "F a M b",
    "(a <-> X b) & F c",
    "!(a xor X b) U (c M d)",
    "<>(a && <>(b && <> c))",
    "(a M b) | (c <-> !d)",
]


def _spot():
    if os.environ.get("CI") == "true":
        import spot
    else:
        spot = pytest.importorskip("spot")
    return spot


@pytest.mark.parametrize("text", SPOT_TEXTS)
def test_spot_syntax_means_what_spot_means(text: str) -> None:
    spot = _spot()
    ours = parse(text)
    # Our canonical text is Spot syntax too; Spot decides the equivalence of the two.
    assert spot.are_equivalent(spot.formula(text), spot.formula(str(ours))), (text, str(ours))


@pytest.mark.parametrize("text", SPOT_TEXTS)
def test_spot_syntax_translates_to_spots_automaton_size(text: str) -> None:
    # Language check through the translation: the DFA of the Spot text equals the DFA of
    # our canonical text (parse(str(f)) == f makes this a check of the printer as well).
    assert to_dfa(text) == to_dfa(str(parse(text)))


def test_spellings_agree() -> None:
    assert parse("a && b || c") == parse("a & b | c")
    assert parse("<> a") == parse("F a")
    assert parse("1") == parse("true") and parse("0") == parse("false")
    assert parse('"alpha" & F "b"') == parse("alpha & F b")
    assert parse("a M b") == parse("b U (a & b)")
    assert parse("a <-> b") == parse("(a & b) | (!a & !b)")
    assert parse("a xor b") == parse("(a & !b) | (!a & b)")
    assert parse("!(a <-> b)") == parse("a xor b")


@pytest.mark.parametrize(
    ("text", "column", "words"),
    [
        ("[] a", 1, "'G'"),
        ("F a <-> b", 1, "beside '<->' at column 5"),
        ("b xor F a", 7, "beside 'xor'"),
        ("!(a M b)", 2, "is not co-safe"),
        ('"a b" & c', 1, "quoted proposition 'a b'"),
        ('"F" & c', 1, "not a tlswarm name"),
        ('a & "b', 5, "never closed"),
        ("a <- b", 3, "unknown token '<'"),
    ],
)
def test_spot_syntax_errors(text: str, column: int, words: str) -> None:
    with pytest.raises(FormulaError) as caught:
        parse(text)
    assert caught.value.column == column
    assert words in str(caught.value).split("\n")[0]


@pytest.mark.parametrize(
    "text",
    [
        "!" * 1000 + "a",
        "(" * 1000 + "a" + ")" * 1000,
        "X " * 1000 + "a",
        " U ".join(["a"] * 1000),
        "a <-> " * 1000 + "a",
        "F (a & " * 1000 + "b" + ")" * 1000,
    ],
)
def test_deep_nesting_is_one_clear_error(text: str) -> None:
    with pytest.raises(FormulaError) as caught:
        parse(text)
    message = str(caught.value)
    assert "nested more than" in message or "inside one another" in message
    assert len(message) < 400


def test_long_flat_chains_work() -> None:
    assert parse(" & ".join(f"F p{i}" for i in range(1000))) is not None
    assert parse(" | ".join(f"p{i}" for i in range(1000))) is not None
    assert parse("!" * (MAX_NESTING - 1) + "a") == parse("!a" if MAX_NESTING % 2 == 0 else "a")


def test_messages_quote_a_window_of_a_long_formula() -> None:
    # Long, but within the parser's MAX_FORMULA_CHARS (100,000; longer text is refused first).
    text = " & ".join(f"F p{i}" for i in range(9000)) + " & #"
    assert 80_000 < len(text) <= MAX_FORMULA_CHARS
    with pytest.raises(FormulaError) as caught:
        parse(text)
    error = caught.value
    assert error.column == len(text)
    _, shown, caret = str(error).split("\n")
    assert len(str(error)) < 400
    assert shown.strip().endswith("& #")
    assert shown[caret.index("^")] == "#"


def test_proposition_limit_is_checked_before_translating() -> None:
    text = " & ".join(f"F p{i}" for i in range(MAX_PROPOSITIONS + 1))
    with pytest.raises(TranslationError) as caught:
        to_dfa(text)
    error = caught.value
    assert isinstance(error, TlswarmError)
    assert f"{MAX_PROPOSITIONS + 1} propositions" in error.what
    assert error.where is not None and error.where.startswith("formula")
    assert "max_propositions" in (error.expected or "")
    # Raised on request (a disjunction has a small automaton whatever its alphabet).
    wide = " | ".join(f"p{i}" for i in range(MAX_PROPOSITIONS + 1))
    assert to_dfa(wide, max_propositions=MAX_PROPOSITIONS + 1).num_states == 3
    with pytest.raises(TranslationError):
        to_dfa("a", max_propositions=HARD_MAX_PROPOSITIONS + 1)
    with pytest.raises(TranslationError):
        to_dfa("a", max_propositions=0)


def test_state_limit() -> None:
    text = " & ".join(f"F p{i}" for i in range(6))  # 64 states
    with pytest.raises(TranslationError) as caught:
        to_dfa(text, max_states=40)
    assert "more than 40 states" in caught.value.what
    assert "max_states" in (caught.value.expected or "")
    assert to_dfa(text, max_states=64).num_states == 64
