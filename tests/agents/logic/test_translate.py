"""DFA of good prefixes: hand-checked automata, reference-semantics properties, minimality."""

from __future__ import annotations

import random
import time
from collections import deque

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.agents.logic.reference import holds_lasso, informative
from tests.agents.logic.strategies import PROPS, formulas, words
from tlswarm.agents.logic.dfa import DFA
from tlswarm.agents.logic.guards import cubes, guard, labelled_edges
from tlswarm.agents.logic.parser import parse
from tlswarm.agents.logic.syntax import Formula, propositions
from tlswarm.agents.logic.translate import MAX_PROPOSITIONS, TranslationError, build_dfa, to_dfa


def word_of(dfa: DFA, letters: list[int]) -> list[frozenset[str]]:
    return [dfa.letter_props(x) for x in letters]


# -- hand-checked automata ---------------------------------------------------------------
def test_until() -> None:
    dfa = build_dfa("a U b")
    assert dfa.propositions == ("a", "b")
    # letters: 0 = {}, 1 = {a}, 2 = {b}, 3 = {a, b}; state 0 waits, 1 is bad, 2 is good.
    assert dfa.delta.tolist() == [[1, 0, 2, 2], [1, 1, 1, 1], [2, 2, 2, 2]]
    assert dfa.accepting == {2}
    assert dfa.rejecting == {1}


def test_next() -> None:
    dfa = build_dfa("X a")
    assert dfa.num_states == 4
    assert not dfa.accepts([])
    assert not dfa.accepts([{"a"}])
    assert dfa.accepts([set(), {"a"}])
    assert dfa.run([set(), set()])[-1] in dfa.rejecting


def test_constants() -> None:
    assert build_dfa("true").delta.tolist() == [[0]]
    assert build_dfa("true").accepting == {0}
    assert build_dfa("false").accepting == frozenset()
    assert build_dfa("false").rejecting == {0}


@pytest.mark.parametrize(
    "text", ["X a | X !a", "(a U b) | (a U !b)", "F a | F !a", "X (a | !a)", "F (X b | !b)"]
)
def test_good_prefixes_are_semantic_not_only_informative(text: str) -> None:
    # Each of these is valid: the empty word is a good prefix, although it is not informative.
    f = parse(text)
    assert not informative(f, [])
    dfa = to_dfa(f)
    assert dfa.num_states == 1 and dfa.accepting == {0}


def test_semantic_goodness_after_a_letter() -> None:
    # After reading {a}, the residual is X b | X !b ... = valid, so the prefix {a} is good.
    dfa = build_dfa("a & (X b | X !b) | X X c")
    assert dfa.accepts([{"a"}])
    assert not informative(parse("a & (X b | X !b) | X X c"), [frozenset({"a"})])


def _conj_f(k: int) -> str:
    return " & ".join(f"F p{i}" for i in range(1, k + 1))


def _sequence(k: int) -> str:
    inner = f"F p{k}"
    for i in range(k - 1, 0, -1):
        inner = f"F (p{i} & {inner})"
    return inner


def _until_chain(k: int) -> str:
    inner = f"p{k}"
    for i in range(k - 1, 0, -1):
        inner = f"p{i} U ({inner})"
    return inner


@pytest.mark.parametrize("k", range(1, 8))
def test_family_sizes(k: int) -> None:
    assert build_dfa(_conj_f(k)).num_states == 2**k
    assert build_dfa(_sequence(k)).num_states == k + 1
    # p1 U (p2 U ... pk): one waiting state per suffix, the good sink and the bad sink.
    assert build_dfa(_until_chain(k)).num_states == (3 if k == 1 else k + 1)


def test_256_states_under_a_second() -> None:
    start = time.process_time()
    dfa = build_dfa(_conj_f(8))
    elapsed = time.process_time() - start
    assert dfa.num_states == 256
    assert elapsed < 1.0, f"F p1 & ... & F p8 took {elapsed:.2f} s of CPU"


def test_ten_propositions_hundreds_of_states() -> None:
    text = " & ".join(f"F (p{i} & X q{i})" for i in range(1, 6))
    dfa = build_dfa(text)
    assert len(dfa.propositions) == 10
    assert dfa.num_states == 3**5  # per conjunct: waiting, just saw p_i, done
    assert dfa.accepts([{f"p{i}"} | {f"q{i - 1}"} for i in range(1, 7)])


def test_extra_propositions_are_irrelevant() -> None:
    dfa = to_dfa("a U b", ["z", "a"])
    assert dfa.propositions == ("a", "b", "z")
    z = 1 << 2
    for x in range(z):
        assert np.array_equal(dfa.delta[:, x], dfa.delta[:, x | z])
    assert dfa.num_states == build_dfa("a U b").num_states


def test_limits() -> None:
    many = " & ".join(f"F p{i}" for i in range(MAX_PROPOSITIONS + 1))
    with pytest.raises(TranslationError, match="propositions"):
        build_dfa(many)
    with pytest.raises(TranslationError, match="more than 10 states"):
        to_dfa(_conj_f(5), max_states=10)


# -- properties against the reference semantics -------------------------------------------
def _access_words(dfa: DFA) -> dict[int, list[int]]:
    """A shortest word (as letters) reaching each state."""
    words_: dict[int, list[int]] = {dfa.initial: []}
    queue = deque([dfa.initial])
    while queue:
        q = queue.popleft()
        for x in range(dfa.num_letters):
            r = dfa.step(q, x)
            if r not in words_:
                words_[r] = [*words_[q], x]
                queue.append(r)
    return words_


def _path_to(dfa: DFA, q: int, targets: set[int]) -> list[int] | None:
    seen = {q: []}
    queue = deque([q])
    while queue:
        s = queue.popleft()
        if s in targets:
            return seen[s]
        for x in range(dfa.num_letters):
            r = dfa.step(s, x)
            if r not in seen:
                seen[r] = [*seen[s], x]
                queue.append(r)
    return None


def _lasso_avoiding(dfa: DFA, q: int, avoid: set[int]) -> tuple[list[int], list[int]] | None:
    """Letters x, y with q -x-> s -y-> s, never touching ``avoid`` (an infinite bad path)."""
    paths = {q: []}
    queue = deque([q])
    while queue:
        s = queue.popleft()
        for x in range(dfa.num_letters):
            r = dfa.step(s, x)
            if r in avoid:
                continue
            if r not in paths:
                paths[r] = [*paths[s], x]
                queue.append(r)
    for s, to_s in paths.items():
        # a cycle s -> ... -> s inside the non-avoided region
        back = {}
        queue = deque()
        for x in range(dfa.num_letters):
            r = dfa.step(s, x)
            if r == s:
                return to_s, [x]
            if r not in avoid and r not in back:
                back[r] = [x]
                queue.append(r)
        while queue:
            t = queue.popleft()
            for x in range(dfa.num_letters):
                r = dfa.step(t, x)
                if r == s:
                    return to_s, [*back[t], x]
                if r not in avoid and r not in back:
                    back[r] = [*back[t], x]
                    queue.append(r)
    return None


@settings(max_examples=250, deadline=None)
@given(formulas(), words(max_size=7))
def test_informative_prefixes_are_accepted(f: Formula, word) -> None:
    dfa = to_dfa(f, PROPS)
    states = dfa.run(word)
    for k in range(len(word) + 1):
        if informative(f, word[:k]):
            assert states[k] in dfa.accepting, (str(f), word[:k])
        if states[k] in dfa.rejecting:
            # from a bad state no extension is informative
            assert not informative(f, word)


@settings(max_examples=200, deadline=None)
@given(formulas(max_leaves=10))
def test_classification_matches_infinite_words(f: Formula) -> None:
    """Every state's verdict is witnessed by infinite words judged by the lasso semantics."""
    dfa = to_dfa(f)
    good = set(dfa.accepting)
    for q, u in _access_words(dfa).items():
        prefix = word_of(dfa, u)
        if q in good:
            assert holds_lasso(f, prefix, [frozenset()]), (str(f), prefix)
        if q not in dfa.rejecting:
            v = _path_to(dfa, q, good)
            assert v is not None
            assert holds_lasso(f, prefix + word_of(dfa, v), [frozenset()]), (str(f), prefix)
        else:
            assert _path_to(dfa, q, good) is None
        if q not in good:
            # some infinite extension never reaches a good prefix, and it violates f
            lasso = _lasso_avoiding(dfa, q, good)
            assert lasso is not None, (str(f), q)
            x, y = lasso
            assert not holds_lasso(f, prefix + word_of(dfa, x), word_of(dfa, y)), (str(f), q)


@settings(max_examples=150, deadline=None)
@given(formulas(), st.randoms(use_true_random=False))
def test_random_lassos_agree_with_verdicts(f: Formula, rnd: random.Random) -> None:
    dfa = to_dfa(f)
    props = dfa.propositions
    for _ in range(20):
        prefix = [
            frozenset(p for p in props if rnd.random() < 0.5) for _ in range(rnd.randint(0, 5))
        ]
        loop = [frozenset(p for p in props if rnd.random() < 0.5) for _ in range(rnd.randint(1, 3))]
        q = dfa.run(prefix)[-1]
        if q in dfa.accepting:
            assert holds_lasso(f, prefix, loop)
        elif q in dfa.rejecting:
            assert not holds_lasso(f, prefix, loop)
        # A satisfying lasso has a good prefix: its run reaches the accepting sink.
        if holds_lasso(f, prefix, loop):
            unrolled = prefix + loop * (dfa.num_states + 1)
            assert dfa.run(unrolled)[-1] in dfa.accepting


def _distinguishable(dfa: DFA) -> np.ndarray:
    """Table-filling (Myhill-Nerode) marking: an implementation independent of Moore's."""
    n = dfa.num_states
    acc = np.array([q in dfa.accepting for q in range(n)])
    marked = acc[:, None] != acc[None, :]
    changed = True
    while changed:
        changed = False
        for p in range(n):
            for q in range(p + 1, n):
                if marked[p, q]:
                    continue
                if any(marked[dfa.step(p, x), dfa.step(q, x)] for x in range(dfa.num_letters)):
                    marked[p, q] = marked[q, p] = True
                    changed = True
    return marked


@settings(max_examples=200, deadline=None)
@given(formulas())
def test_complete_minimal_canonical(f: Formula) -> None:
    dfa = to_dfa(f)
    n = dfa.num_states
    assert dfa.propositions == propositions(f)
    assert dfa.delta.shape == (n, 2 ** len(dfa.propositions))
    assert dfa.delta.min() >= 0 and dfa.delta.max() < n
    assert dfa.reachable().all()
    marked = _distinguishable(dfa)
    assert all(marked[p, q] for p in range(n) for q in range(p + 1, n))
    assert len(dfa.accepting) <= 1  # every good state merged into one sink
    for q in dfa.accepting:
        assert (dfa.delta[q] == q).all()
    assert len(dfa.rejecting) <= 1
    assert to_dfa(f) == dfa.minimize()  # the same BFS numbering as DFA.minimize
    assert to_dfa(str(f)) == dfa


@settings(max_examples=100, deadline=None)
@given(formulas(), words(max_size=6), words(max_size=6))
def test_accepted_words_stay_accepted(f: Formula, u, v) -> None:
    dfa = to_dfa(f, PROPS)
    if dfa.accepts(u):
        assert dfa.accepts(u + v)
    if dfa.run(u)[-1] in dfa.rejecting:
        assert not dfa.accepts(u + v)


# -- guards ------------------------------------------------------------------------------
@settings(max_examples=200, deadline=None)
@given(
    st.integers(0, 5).flatmap(lambda k: st.tuples(st.just(k), st.sets(st.integers(0, 2**k - 1))))
)
def test_guard_denotes_exactly_its_letters(case) -> None:
    k, letters = case
    props = PROPS[:k]
    text = guard(letters, props)
    g = parse(text)
    for x in range(2**k):
        letter = frozenset(p for i, p in enumerate(props) if x >> i & 1)
        assert informative(g, [letter]) == (x in letters), (text, x)


def test_guard_shapes() -> None:
    props = ("a", "b", "c")
    assert guard(range(8), props) == "true"
    assert guard([], props) == "false"
    assert guard([1, 3, 5, 7], props) == "a"
    assert guard([0, 2, 4, 6], props) == "!a"
    assert guard([1], props) == "a & !b & !c"
    assert guard([1, 3, 5, 7, 2, 6], props) == "a | b"
    assert guard([3, 7, 4], props) == "(a & b) | (!a & !b & c)"


def test_guards_beyond_quine_mccluskey() -> None:
    rng = random.Random(5)
    k = 11
    letters = {x for x in range(2**k) if rng.random() < 0.3}
    found = cubes(letters, k)
    covered = {x for x in range(2**k) if any(x & c == v for c, v in found)}
    assert covered == letters
    assert cubes({x for x in range(2**k) if x & 0b101 == 0b001}, k) == [(0b101, 0b001)]


def test_labelled_edges_partition_letters() -> None:
    dfa = build_dfa("F (a & X b) & (!c U a)")
    edges = labelled_edges(dfa)
    assert len({(q, r) for q, r, _ in edges}) == len(edges)
    for q in range(dfa.num_states):
        for x in range(dfa.num_letters):
            letter = dfa.letter_props(x)
            hits = [r for p, r, g in edges if p == q and informative(parse(g), [letter])]
            assert hits == [dfa.step(q, x)]
