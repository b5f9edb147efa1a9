"""The fast parser against the parser it replaced (tests/agents/logic/old_parser.py): on random
texts, well-formed or not, the same formula (equal, same canonical order and text) or the same
error message and column."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st

from tests.agents.logic import old_parser
from tests.agents.logic.strategies import formulas
from tlswarm.agents.logic import parser
from tlswarm.agents.logic.syntax import And, Formula, Or

# Pieces of text a user (or a fuzzer) writes: every operator spelling, names, keywords,
# quotes, digits, stray characters and odd whitespace.
_PIECES = [
    "a",
    "b",
    "c",
    "p1",
    "_x",
    "xor",
    "M",
    "U",
    "X",
    "F",
    "G",
    "R",
    "W",
    "true",
    "false",
    "1",
    "0",
    "2",
    "!",
    "&",
    "&&",
    "|",
    "||",
    "->",
    "<->",
    "<>",
    "[]",
    "(",
    ")",
    '"a"',
    '"G"',
    '"1x"',
    '"',
    " ",
    "\t",
    "\n",
    "\u00a0",
    "%",
    "<",
    "-",
    "é",
]


def _same(text: str) -> None:
    try:
        expected: Formula | tuple[str, int] = old_parser.parse(text)
    except old_parser.FormulaError as e:
        expected = (str(e), e.column)
    try:
        got: Formula | tuple[str, int] = parser.parse(text)
    except parser.FormulaError as e:
        got = (str(e), e.column)
    assert got == expected
    if isinstance(got, Formula):
        assert type(got) is type(expected)
        assert str(got) == str(expected)
        _same_tree(got, expected)


def _same_tree(f: Formula, g: Formula) -> None:
    """Equal node by node with the same operand order (``==`` on tuples checks order too)."""
    assert type(f) is type(g) and f == g and hash(f) == hash(g)
    if isinstance(f, And | Or):
        assert isinstance(g, And | Or)
        for a, b in zip(f.args, g.args, strict=True):
            _same_tree(a, b)
    for field in ("arg", "left", "right"):
        if hasattr(f, field):
            _same_tree(getattr(f, field), getattr(g, field))


@settings(max_examples=600, deadline=None)
@given(st.lists(st.sampled_from(_PIECES), max_size=25).map(" ".join))
def test_random_token_texts(text: str) -> None:
    _same(text)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.sampled_from(_PIECES), max_size=25).map("".join))
def test_random_glued_texts(text: str) -> None:
    _same(text)


@settings(max_examples=300, deadline=None)
@given(st.text(alphabet='ab01!&|()-<>"UXFMGx or\t', max_size=40))
def test_random_characters(text: str) -> None:
    _same(text)


@settings(max_examples=300, deadline=None)
@given(formulas(max_leaves=10))
def test_printed_formulas(f: Formula) -> None:
    _same(str(f))
    assert parser.parse(str(f)) == f


def test_corner_cases() -> None:
    cases = [
        "",
        " ",
        "a",
        "!a",
        "!!a",
        "a & !a",
        "a | !a",
        "a & true",
        "a | true",
        "a & false",
        "false | a",
        "!(a & b)",
        "!(F a)",
        "!(a U b)",
        "F a -> b",
        "a <-> F b",
        "a xor b",
        "a M b",
        "a M !b",
        "(a & b) & (c & a)",
        "a & (b | c) & (c | b)",
        "X X X a",
        '"a" & "b"',
        '"xor"',
        '"a',
        "a & G b",
        "a R b",
        "a W b",
        "a )",
        "( a",
        "()",
        "a b",
        "1 & 0",
        "10",
        "F",
        "a &",
        "(" * 301 + "a" + ")" * 301,
        "!" * 301 + "a",
        "a U " * 302 + "a",
        " <-> ".join(["(a"] * 14) + ")" * 13,
        "x" * 100_001,
        "a & " * 20_000 + "b",
        "é",
    ]
    for text in cases:
        _same(text)
