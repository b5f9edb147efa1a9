"""The explicit-letter fast path (agents.logic.lean) against the symbolic translator.

Both must give the same automaton (same numbering, same tables, same local tables) and the
same verdict on ``max_states``; the symbolic path is forced by turning the fast path off.
"""

from __future__ import annotations

import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.agents.logic.strategies import formulas
from tlswarm.agents.logic import translate
from tlswarm.agents.logic.dfa import DFA, AutomatonError
from tlswarm.agents.logic.syntax import (
    And,
    Eventually,
    Formula,
    Next,
    NotProp,
    Or,
    Prop,
    Until,
    conj,
    disj,
    propositions,
)
from tlswarm.agents.logic.translate import LocalTables, TranslationError, to_dfa_tables


def _both(
    f: Formula | str, monkeypatch: pytest.MonkeyPatch, **limits: int
) -> tuple[tuple[DFA, LocalTables] | str, tuple[DFA, LocalTables] | str]:
    """(fast path's result, symbolic path's result); a TranslationError as its message."""
    out: list[tuple[DFA, LocalTables] | str] = []
    for lean in (translate._LEAN_PROPOSITIONS, -1):
        with monkeypatch.context() as m:
            m.setattr(translate, "_LEAN_PROPOSITIONS", lean)
            try:
                out.append(to_dfa_tables(f, **limits))
            except TranslationError as e:
                out.append(str(e))
    return out[0], out[1]


def _same(a: tuple[DFA, LocalTables] | str, b: tuple[DFA, LocalTables] | str) -> None:
    if isinstance(a, str) or isinstance(b, str):
        assert a == b
        return
    assert a[0] == b[0]
    assert a[1].supports == b[1].supports
    assert len(a[1].rows) == len(b[1].rows)
    assert all(np.array_equal(x, y) for x, y in zip(a[1].rows, b[1].rows, strict=True))


def _x_chain(p: str, n: int) -> str:
    text = p
    for _ in range(n - 1):
        text = f"{p} & X ({text})"
    return f"F ({text})"


def _sequence(n: int, names: tuple[str, ...]) -> Formula:
    """``F (a & F (b & F (a & ...)))``, ``n`` deep, built without the parser's depth limit."""
    f: Formula = Eventually(arg=Prop(name=names[(n - 1) % len(names)]))
    for i in range(n - 2, -1, -1):
        f = Eventually(arg=conj(Prop(name=names[i % len(names)]), f))
    return f


@settings(max_examples=300, deadline=None)
@given(formulas(max_leaves=10))
def test_random_formulas_same_automaton(f: Formula) -> None:
    with pytest.MonkeyPatch.context() as m:
        _same(*_both(f, m))


@settings(max_examples=100, deadline=None)
@given(formulas(max_leaves=10), st.integers(1, 12))
def test_random_formulas_same_state_limit(f: Formula, max_states: int) -> None:
    with pytest.MonkeyPatch.context() as m:
        _same(*_both(f, m, max_states=max_states))


@settings(max_examples=200, deadline=None)
@given(formulas(("a", "b"), max_leaves=6), formulas(("c", "d"), max_leaves=6), st.data())
def test_conjunctions_of_independent_parts(f: Formula, g: Formula, data: st.DataObject) -> None:
    # Parts over disjoint propositions are explored as a product of their residuals: the
    # same automaton and the same state count against max_states as one translation.
    h = conj(f, g, Eventually(arg=Prop(name="e")))
    max_states = data.draw(st.integers(1, 40))
    with pytest.MonkeyPatch.context() as m:
        _same(*_both(h, m))
        _same(*_both(h, m, max_states=max_states))


@settings(max_examples=60, deadline=None)
@given(
    st.lists(formulas(("a", "b", "c", "d", "e", "f"), max_leaves=3), min_size=4, max_size=7),
    st.lists(st.sampled_from(("a", "b", "c", "d", "e", "f")), max_size=6),
)
def test_medium_automata_same_local_tables(fs: list[Formula], names: list[str]) -> None:
    # Conjunctions of eventualities over 6 propositions: many pass the small-automaton
    # budget, where the fast path also computes the symbolic tables' supports (or gives up
    # when a block's states read different ones).
    f = conj(*[Eventually(arg=g) for g in fs], *[Eventually(arg=Prop(name=p)) for p in names])
    with pytest.MonkeyPatch.context() as m:
        _same(*_both(f, m))


@settings(max_examples=25, deadline=None)
@given(st.lists(formulas(("a", "b"), max_leaves=4), min_size=3, max_size=3))
def test_symbolic_product_of_independent_parts(fs: list[Formula]) -> None:
    # Past 6 propositions the symbolic translator explores a conjunction of independent
    # parts as a product of the parts' residual automata: the same tables as without it.
    names = [("a", "b"), ("c", "d"), ("g", "h")]
    # Each part reads both its propositions, and F m one more, so f reads 7: past the fast
    # path.
    ab = Eventually(arg=conj(Prop(name="a"), Next(arg=Eventually(arg=Prop(name="b")))))
    parts = [disj(conj(g, ab), Next(arg=ab)) for g in fs]
    f = conj(
        *[
            _renamed(g, dict(zip(("a", "b"), pair, strict=True)))
            for g, pair in zip(parts, names, strict=True)
        ],
        Eventually(arg=Prop(name="m")),
    )
    assert len(propositions(f)) == 7
    out = []
    for product in (True, False):
        with pytest.MonkeyPatch.context() as m:
            if not product:
                m.setattr(translate, "independent_parts", lambda f: None)
            try:
                out.append(to_dfa_tables(f))
            except TranslationError as e:
                out.append(str(e))
    _same(out[0], out[1])


def _renamed(f: Formula, names: dict[str, str]) -> Formula:
    """``f`` with its propositions renamed (the smart constructors keep it normalised)."""
    if isinstance(f, Prop):
        return Prop(name=names[f.name])
    if isinstance(f, NotProp):
        return NotProp(name=names[f.name])
    if isinstance(f, And):
        return conj(*[_renamed(a, names) for a in f.args])
    if isinstance(f, Or):
        return disj(*[_renamed(a, names) for a in f.args])
    if isinstance(f, Next):
        return Next(arg=_renamed(f.arg, names))
    if isinstance(f, Eventually):
        return Eventually(arg=_renamed(f.arg, names))
    if isinstance(f, Until):
        return Until(left=_renamed(f.left, names), right=_renamed(f.right, names))
    return f  # a constant


@pytest.mark.parametrize(
    "text",
    [
        "F p1 & F p2 & F p3 & F p4 & F p5",
        "F p1 & F p2 & F p3 & F p4 & F p5 & F p6",  # 4096 cells: past the small budget
        "(i1 -> X F o1) & (i2 -> X F o2) & (i3 -> X F o3) & (i4 -> X F o4)",  # 8 props
        "((((p1 U p2) U p3) U p4) U p5) U p6",  # genltl --u-left=6: 2112 cells
        "((p1 U p2) U p3) U p4",
        f"{_x_chain('p', 7)} & {_x_chain('q', 7)}",  # genltl --ccj-beta=7
        "F (p & X p & X X p) & F (q & X q & X X q)",  # --ccj-beta-prime=3
        "(b & X a | X b) & X X a | X X b -> X X c",  # an eil-gsi-like implication
        str(_sequence(40, ("a", "b"))),
        "true",
        "false",
        "a",
        "X !a",
    ],
)
def test_families_same_automaton(text: str, monkeypatch: pytest.MonkeyPatch) -> None:
    _same(*_both(text, monkeypatch))


def test_past_the_small_budget_the_symbolic_tables(monkeypatch: pytest.MonkeyPatch) -> None:
    # 5 propositions, 71 residual states: 2272 cells, past the small-automaton budget, so
    # the local tables are the symbolic translator's (supports narrower than all
    # propositions), which the fast path computes too.
    lean, symbolic = _both(_sequence(70, ("a", "b", "c", "d", "e")), monkeypatch)
    _same(lean, symbolic)
    assert not isinstance(lean, str)
    assert lean[0].num_states == 71
    assert any(s != 31 for s in lean[1].supports)


def _depth() -> int:
    frame, depth = sys._getframe(), 0
    while frame is not None:
        frame, depth = frame.f_back, depth + 1  # type: ignore[assignment]
    return depth


def test_deep_x_chain_beyond_recursion(monkeypatch: pytest.MonkeyPatch) -> None:
    # X^250 p & X^250 (p | q) | X X F (p & X p): the implication rules walk X chains 250
    # deep; with the recursion limit lowered below that, the fast path must ask the
    # translator's explicit-stack version instead of failing.
    p = Prop(name="p")
    f: Formula = p
    for _ in range(250):
        f = Next(arg=f)
    h: Formula = disj(p, Prop(name="q"))
    for _ in range(250):
        h = Next(arg=h)
    # X^250 p implies X^250 (p | q): asking it walks both chains
    g = disj(conj(f, h), Next(arg=Next(arg=Eventually(arg=conj(p, Next(arg=p))))))
    hash(g)  # hashes are cached on the nodes (computing one recurses)
    limit = sys.getrecursionlimit()
    sys.setrecursionlimit(_depth() + 120)
    try:
        lean, symbolic = _both(g, monkeypatch)
    finally:
        sys.setrecursionlimit(limit)
    _same(lean, symbolic)
    assert not isinstance(lean, str) and lean[0].num_states > 250


def test_trusted_refuses_a_wrong_shape() -> None:
    with pytest.raises(AutomatonError):
        DFA.trusted(
            propositions=("a",),
            delta=np.zeros((2, 4), dtype=np.int32),
            accepting=frozenset(),
            rejecting=frozenset(),
        )
