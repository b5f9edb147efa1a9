"""Distributed alphabets, trace-closure, projections and product languages against brute force."""

from __future__ import annotations

import itertools
from collections import deque

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tlswarm.agents.logic.dfa import DFA, AutomatonError
from tlswarm.agents.logic.traces import (
    DistributedAlphabet,
    EventDFA,
    TaskDistributionError,
    analyse,
    check_product_language,
    check_trace_closed,
    distribute,
    event_dfa,
    project,
    synchronous_product_accepts,
)
from tlswarm.core.errors import TlswarmError

# -- independent oracles (plain Python over lists; nothing from traces.py) ----------------------


def member(L: EventDFA, word) -> bool:
    """w ∈ L by walking the table by hand."""
    table = L.delta.tolist()
    q = L.initial
    for e in word:
        q = table[q][L.events.index(e)]
    return q in L.accepting


def words(events, max_len):
    for n in range(max_len + 1):
        yield from itertools.product(events, repeat=n)


def proj(word, sigma):
    return tuple(e for e in word if e in sigma)


def signature(word, alphabet):
    """Trace-equivalence class key: all projections (Def. 2.19)."""
    return tuple(proj(word, sigma) for sigma in alphabet.agents.values())


def in_projection(L: EventDFA, sigma, x) -> bool:
    """x ∈ P_i(L): search over (state, letters of x read) where events outside Σ_i are free."""
    table = L.delta.tolist()
    start = (L.initial, 0)
    seen = {start}
    queue = deque([start])
    while queue:
        q, k = queue.popleft()
        if k == len(x) and q in L.accepting:
            return True
        for j, e in enumerate(L.events):
            if e not in sigma:
                nxt = (table[q][j], k)
            elif k < len(x) and e == x[k]:
                nxt = (table[q][j], k + 1)
            else:
                continue
            if nxt not in seen:
                seen.add(nxt)
                queue.append(nxt)
    return False


def in_product(L: EventDFA, alphabet, word) -> bool:
    return all(in_projection(L, s, proj(word, s)) for s in alphabet.agents.values())


def brute_trace_closed(L: EventDFA, alphabet, max_len) -> bool:
    classes: dict = {}
    for w in words(L.events, max_len):
        classes.setdefault(signature(w, alphabet), set()).add(member(L, w))
    return all(len(v) == 1 for v in classes.values())


# -- strategies --------------------------------------------------------------------------------


@st.composite
def instances(draw, max_states=4, max_events=3, max_agents=3):
    """A random complete EventDFA and a random distribution of its events."""
    k = draw(st.integers(1, max_events))
    events = ["a", "b", "c"][:k]
    n = draw(st.integers(1, max_states))
    delta = draw(
        st.lists(st.lists(st.integers(0, n - 1), min_size=k, max_size=k), min_size=n, max_size=n)
    )
    initial = draw(st.integers(0, n - 1))
    accepting = draw(st.sets(st.integers(0, n - 1)))
    m = draw(st.integers(1, max_agents))
    owners = [draw(st.sets(st.integers(0, m - 1), min_size=1)) for _ in events]
    agents = {f"r{i}": [e for e, o in zip(events, owners, strict=True) if i in o] for i in range(m)}
    alphabet = DistributedAlphabet(agents={a: s for a, s in agents.items() if s})
    L = EventDFA(events=events, delta=delta, initial=initial, accepting=accepting)
    return L, alphabet


# -- properties --------------------------------------------------------------------------------


@settings(max_examples=150, deadline=None)
@given(instances())
def test_trace_closed_matches_enumeration(case):
    L, alphabet = case
    result = check_trace_closed(L, alphabet)
    # Exact bound: a violation u·a·b·w vs u·b·a·w exists iff one exists with |u| <= n-1 (access
    # word in the minimal DFA, at most n states) and |w| <= n-2 (Moore: distinct states of an
    # m-state minimal DFA differ on a word of length <= m-2), so of total length <= 2n-1.
    n = L.num_states
    assert result.trace_closed == brute_trace_closed(L, alphabet, max(2 * n - 1, 2))
    cex = result.counterexample
    assert (cex is None) == result.trace_closed
    if cex is not None:
        a, b = cex.pair
        assert alphabet.independent(a, b)
        assert {cex.accepted, cex.rejected} == {
            (*cex.prefix, a, b, *cex.suffix),
            (*cex.prefix, b, a, *cex.suffix),
        }
        assert signature(cex.accepted, alphabet) == signature(cex.rejected, alphabet)
        assert member(L, cex.accepted)
        assert not member(L, cex.rejected)


@settings(max_examples=150, deadline=None)
@given(instances(), st.data())
def test_projection_language_matches_search(case, data):
    L, alphabet = case
    name = data.draw(st.sampled_from(sorted(alphabet.agents)))
    sigma = alphabet.agents[name]
    P = project(L, sigma)
    assert P.events == tuple(sorted(sigma))
    for x in words(P.events, 5):
        assert member(P, x) == in_projection(L, sigma, x), x
    # Minimal: every state is reachable and any two states are told apart by some word.
    table = P.delta.tolist()
    reach, queue = {P.initial}, deque([P.initial])
    while queue:
        q = queue.popleft()
        for r in table[q]:
            if r not in reach:
                reach.add(r)
                queue.append(r)
    assert reach == set(range(P.num_states))
    for p, r in itertools.combinations(range(P.num_states), 2):
        seen, queue, split = {(p, r)}, deque([(p, r)]), False
        while queue and not split:
            x, y = queue.popleft()
            split = (x in P.accepting) != (y in P.accepting)
            for j in range(len(P.events)):
                nxt = (table[x][j], table[y][j])
                if nxt not in seen:
                    seen.add(nxt)
                    queue.append(nxt)
        assert split, (p, r)


@settings(max_examples=40, deadline=None)
@given(instances(max_states=3))
def test_projection_search_oracle_matches_raw_enumeration(case):
    """Cross-check the search oracle itself: P_i(L) from enumerating L's words directly.

    A witness w ∈ L of x = x1..xk is v0 x1 v1 .. xk vk with each v_j over Σ∖Σ_i; cutting a cycle
    out of v_j keeps its end state, so some witness has |v_j| <= n-1 and |w| <= k + (k+1)(n-1).
    """
    L, alphabet = case
    n, k = L.num_states, 2
    bound = k + (k + 1) * (n - 1)
    for sigma in alphabet.agents.values():
        found = {
            proj(w, sigma)
            for w in words(L.events, bound)
            if len(proj(w, sigma)) <= k and member(L, w)
        }
        for x in words(sorted(sigma), k):
            assert (x in found) == in_projection(L, sigma, x)


@settings(max_examples=150, deadline=None)
@given(instances())
def test_product_language_matches_enumeration(case):
    L, alphabet = case
    result = check_product_language(L, alphabet)
    max_len = 5
    mismatches = [w for w in words(L.events, max_len) if member(L, w) != in_product(L, alphabet, w)]
    # L ⊆ ‖ P_i(L) always: a mismatch is always a word of the product outside L.
    assert all(not member(L, w) for w in mismatches)
    if result.product_language:
        assert result.counterexample is None
        assert not mismatches
    else:
        w = result.counterexample
        assert w is not None
        assert not member(L, w)
        assert in_product(L, alphabet, w)
        assert synchronous_product_accepts(result.local, alphabet, w)
        # Shortest: no shorter word tells L from the product.
        shorter = [v for v in mismatches if len(v) < len(w)]
        assert not shorter
        if mismatches:
            assert len(w) == len(mismatches[0])
    for name, sigma in alphabet.agents.items():
        assert result.local[name] == project(L, sigma)
    # A product language is always trace-closed (projections cannot tell ab from ba).
    if result.product_language:
        assert check_trace_closed(L, alphabet).trace_closed


@settings(max_examples=100, deadline=None)
@given(instances(), st.randoms(use_true_random=False))
def test_minimize_is_canonical(case, rnd):
    L, _ = case
    M = L.minimize()
    for w in words(L.events, 6):
        assert member(M, w) == member(L, w)
    # Renaming the states gives the very same minimal automaton.
    perm = list(range(L.num_states))
    rnd.shuffle(perm)
    inv = np.argsort(perm)
    renamed = EventDFA(
        events=L.events,
        delta=np.array(perm)[L.delta[inv]],
        initial=perm[L.initial],
        accepting=[perm[q] for q in L.accepting],
    )
    assert renamed.minimize() == M
    assert M.minimize() == M
    assert hash(renamed.minimize()) == hash(M)


# -- tiny named fixtures --------------------------------------------------------------------------

AB = DistributedAlphabet(agents={"r1": ["a"], "r2": ["b"]})
# Σ1 = {a, c}, Σ2 = {b, c}: a and b are independent, c is shared.
SHARED = DistributedAlphabet(agents={"r1": ["a", "c"], "r2": ["b", "c"]})

# F a & F b over {a, b}: words with an a and a b. States: bit 0 = a seen, bit 1 = b seen.
BOTH = EventDFA(events=["a", "b"], delta=[[1, 2], [1, 3], [3, 2], [3, 3]], initial=0, accepting=[3])
# F (a & F b): some a followed later by some b.
SEQ = EventDFA(events=["a", "b"], delta=[[1, 0], [1, 2], [2, 2]], initial=0, accepting=[2])
# F a | F b over {a, b}: every non-empty word.
EITHER = EventDFA(events=["a", "b"], delta=[[1, 1], [1, 1]], initial=0, accepting=[1])
# F (a & F (c & F b)): the subsequence a c b (events a, b, c).
ACB = EventDFA(
    events=["a", "b", "c"],
    delta=[[1, 0, 0], [1, 1, 2], [2, 3, 2], [3, 3, 3]],
    initial=0,
    accepting=[3],
)
# F (a & F c) & F (b & F c): some c after an a and some c after a b (maybe different c's).
# States: (seen a-then-c? , pending a?) x same for b, encoded by hand below.


def _c_after_both() -> EventDFA:
    # State = (ga, pa, gb, pb): ga/gb = "an a (b) was followed by a c", pa/pb = "an a (b) seen".
    states = [(ga, pa, gb, pb) for ga in (0, 1) for pa in (0, 1) for gb in (0, 1) for pb in (0, 1)]
    index = {s: i for i, s in enumerate(states)}
    delta = []
    for ga, pa, gb, pb in states:
        on_a = (ga, 1, gb, pb)
        on_b = (ga, pa, gb, 1)
        on_c = (ga or pa, pa, gb or pb, pb)
        delta.append([index[on_a], index[on_b], index[on_c]])
    accepting = [index[s] for s in states if s[0] and s[2]]
    return EventDFA(events=["a", "b", "c"], delta=delta, initial=0, accepting=accepting)


C_AFTER_BOTH = _c_after_both()


def test_alphabet_basics():
    assert SHARED.events == ("a", "b", "c")
    assert SHARED.owners("c") == {"r1", "r2"}
    assert SHARED.owners("a") == {"r1"}
    assert SHARED.independent("a", "b")
    assert not SHARED.independent("a", "c")
    assert not SHARED.independent("a", "a")
    assert SHARED.independent_pairs() == (("a", "b"),)
    assert SHARED.project_word(["a", "b", "c", "a"], "r2") == ("b", "c")
    assert DistributedAlphabet(agents={"x": {"a"}}) == DistributedAlphabet(agents={"x": ["a"]})


@pytest.mark.parametrize(
    ("agents", "fragment"),
    [
        ({}, "at least one agent"),
        ({"r1": []}, "empty"),
        ({"r1": "ab"}, "the string"),
        ({"1r": ["a"]}, "agent '1r'"),
        ({"r1": ["a-b"]}, "'a-b'"),
    ],
)
def test_alphabet_validation(agents, fragment):
    with pytest.raises(TaskDistributionError, match=fragment):
        DistributedAlphabet(agents=agents)
    with pytest.raises(TaskDistributionError):
        AB.owners("z")


def test_event_dfa_validation():
    with pytest.raises(AutomatonError, match="sorted"):
        EventDFA(events=["b", "a"], delta=[[0, 0]], initial=0, accepting=[])
    with pytest.raises(AutomatonError, match="shape"):
        EventDFA(events=["a"], delta=[[0, 0]], initial=0, accepting=[])
    with pytest.raises(AutomatonError, match="outside"):
        EventDFA(events=["a"], delta=[[1]], initial=0, accepting=[])
    with pytest.raises(TaskDistributionError, match="'z'"):
        BOTH.accepts(["z"])
    assert isinstance(TaskDistributionError("x"), TlswarmError)


def test_both_is_trace_closed_and_product():
    assert check_trace_closed(BOTH, AB).trace_closed
    result = check_product_language(BOTH, AB)
    assert result.product_language
    # Each robot's local task: serve its event once (a+ and b+).
    for name, e in (("r1", "a"), ("r2", "b")):
        local = result.local[name]
        assert local == EventDFA(events=[e], delta=[[1], [1]], initial=0, accepting=[1])
        assert local.rejecting == frozenset()


def test_sequence_is_not_trace_closed():
    result = check_trace_closed(SEQ, AB)
    assert not result.trace_closed
    cex = result.counterexample
    assert (cex.accepted, cex.rejected, cex.pair) == (("a", "b"), ("b", "a"), ("a", "b"))
    assert '"a b"' in cex.describe() and '"b a"' in cex.describe()
    # With one robot owning both events, a and b are dependent and the order is its business.
    one = DistributedAlphabet(agents={"r": ["a", "b"]})
    assert check_trace_closed(SEQ, one).trace_closed
    assert check_product_language(SEQ, one).product_language


def test_either_is_trace_closed_but_not_product():
    assert check_trace_closed(EITHER, AB).trace_closed
    result = check_product_language(EITHER, AB)
    # Each robot alone may leave the task to the other: the empty team word fools both.
    assert not result.product_language
    assert result.counterexample == ()
    assert "empty word" in result.describe()


def test_shared_event_sequence_is_trace_closed_not_product():
    assert check_trace_closed(ACB, SHARED).trace_closed
    result = check_product_language(ACB, SHARED)
    assert not result.product_language
    w = result.counterexample
    assert not member(ACB, w) and in_product(ACB, SHARED, w)
    # r1 must see a then c; r2 must see c then b.
    r1, r2 = result.local["r1"], result.local["r2"]
    assert r1.accepts(["a", "c"]) and not r1.accepts(["c", "a"])
    assert r2.accepts(["c", "b"]) and not r2.accepts(["b", "c"])


def test_shared_event_product():
    assert check_trace_closed(C_AFTER_BOTH, SHARED).trace_closed
    assert check_product_language(C_AFTER_BOTH, SHARED).product_language


def test_project_validation():
    with pytest.raises(TaskDistributionError, match="empty"):
        project(BOTH, [])
    with pytest.raises(TaskDistributionError, match="'z'"):
        project(BOTH, ["z"])
    with pytest.raises(TaskDistributionError, match="differ"):
        check_trace_closed(BOTH, SHARED)


# -- from DFAs over 2^AP (hand-built; the formula translator has its own tests) -----------------


def conj_eventually(props) -> DFA:
    """F p1 & ... & F pk over 2^AP: state = bitmask of the propositions seen so far."""
    k = len(props)
    full = (1 << k) - 1
    delta = [[q | letter for letter in range(1 << k)] for q in range(1 << k)]
    return DFA(propositions=props, delta=delta, initial=0, accepting=[full])


def seq_ab() -> DFA:
    """F (a & F b) over 2^{a,b} (bit 0 = a, bit 1 = b): {a,b} at once is good immediately."""
    delta = [
        [0, 1, 0, 2],  # waiting for a
        [1, 1, 2, 2],  # a seen, waiting for b
        [2, 2, 2, 2],  # good
    ]
    return DFA(propositions=["a", "b"], delta=delta, initial=0, accepting=[2])


def test_event_dfa_restricts_to_singletons():
    ev = event_dfa(seq_ab(), ["b", "a", "c"])
    assert ev.events == ("a", "b", "c")
    # c is not a proposition of the task: it reads the empty letter (a self-loop here).
    assert ev.delta.tolist() == [[1, 0, 0], [1, 2, 1], [2, 2, 2]]
    assert ev.accepts(["c", "a", "c", "b"]) and not ev.accepts(["b", "a"])


def test_distribute_product_task():
    d = distribute(conj_eventually(["a", "b", "c"]), {"r1": ["a"], "r2": ["b", "c"]})
    assert d.trace_closed and d.product_language and d.satisfiable
    assert d.events == ("a", "b", "c")
    assert d.local["r1"].num_states == 2
    # r2 must do both b and c, in any order: 4 states (none, b, c, both).
    assert d.local["r2"].num_states == 4
    assert d.local["r2"].accepts(["c", "b"]) and not d.local["r2"].accepts(["c", "c"])


def test_distribute_refuses_with_counterexample():
    with pytest.raises(TaskDistributionError, match=r'not trace-closed.*"a b".*"b a"'):
        distribute(seq_ab(), {"r1": ["a"], "r2": ["b"]})
    # F a | F b over 2^{a,b}.
    either = DFA(propositions=["a", "b"], delta=[[0, 1, 1, 1], [1] * 4], initial=0, accepting=[1])
    with pytest.raises(TaskDistributionError, match=r"not a product language.*empty word"):
        distribute(either, {"r1": ["a"], "r2": ["b"]})
    # analyse reports the same without refusing.
    d = analyse(either, {"r1": ["a"], "r2": ["b"]})
    assert d.trace_closed and not d.product_language


def test_distribute_validates_ownership():
    with pytest.raises(TaskDistributionError, match=r"'z'.*not a proposition"):
        distribute(conj_eventually(["a", "b"]), {"r1": ["a", "z"], "r2": ["b"]})
    with pytest.raises(TaskDistributionError, match="'b' is in no agent's alphabet"):
        distribute(conj_eventually(["a", "b"]), {"r1": ["a"]})
    # An extra known proposition (a request type outside the formula) must be owned too...
    with pytest.raises(TaskDistributionError, match="'z' is in no agent"):
        distribute(conj_eventually(["a", "b"]), {"r1": ["a"], "r2": ["b"]}, propositions=["z"])
    # ... and may then be served: it does not change the task.
    d = distribute(conj_eventually(["a", "b"]), {"r1": ["a", "z"], "r2": ["b"]}, propositions=["z"])
    assert d.local["r1"].accepts(["z", "a"]) and not d.local["r1"].accepts(["z"])


def test_unsatisfiable_over_single_events():
    # F (a & b): a and b never hold in the same team step, so no event word is good.
    delta = [[0, 0, 0, 1], [1, 1, 1, 1]]
    d = analyse(DFA(propositions=["a", "b"], delta=delta, initial=0, accepting=[1]), AB)
    assert not d.satisfiable
    assert d.trace_closed and d.product_language


def test_projection_follows_long_epsilon_paths():
    # Over {a, c}: the words with at least two c's followed by an a ("c c a" as a subsequence
    # with every c before the a). Projected onto {a}: "a" needs two unseen c's first.
    L = EventDFA(
        events=["a", "c"], delta=[[0, 1], [1, 2], [3, 2], [3, 3]], initial=0, accepting=[3]
    )
    P = project(L, ["a"])
    assert P.accepts(["a"]) and not P.accepts([])
    Q = project(L, ["c"])
    assert Q.accepts(["c", "c"]) and not Q.accepts(["c"])
    assert Q.accepts(["c", "c", "c"])


# -- from formulas (the translator's DFA of good prefixes, restricted to single events) ---------


def test_formula_fixtures_match_hand_built_languages():
    from tlswarm.agents.logic.translate import to_dfa

    assert analyse("F a & F b", AB).language == BOTH.minimize()
    assert analyse("F (a & F b)", AB).language == SEQ.minimize()
    assert analyse("F a | F b", AB).language == EITHER.minimize()
    assert analyse("F (a & F (c & F b))", SHARED).language == ACB.minimize()
    assert analyse("F (a & F c) & F (b & F c)", SHARED).language == C_AFTER_BOTH.minimize()
    # A request type outside the formula reads the empty letter.
    ev = event_dfa(to_dfa("F a"), ["a", "z"])
    assert ev.accepts(["z", "a"]) and not ev.accepts(["z", "z"])


def test_formula_distribution_verdicts():
    d = distribute("F a & F b", AB)
    assert [d.local[n].num_states for n in ("r1", "r2")] == [2, 2]
    with pytest.raises(TaskDistributionError, match="not trace-closed"):
        distribute("F (a & F b)", AB)
    with pytest.raises(TaskDistributionError, match="not a product language"):
        distribute("F a | F b", AB)
    with pytest.raises(TaskDistributionError, match="not a product language"):
        distribute("F (a & F (c & F b))", SHARED)
    shared = distribute("F (a & F c) & F (b & F c)", SHARED)
    # r1's part: an a, then later a c (served jointly with r2).
    assert shared.local["r1"].accepts(["a", "c"]) and not shared.local["r1"].accepts(["c", "a"])
    # One robot owning everything: any formula is trivially distributable.
    one = distribute("F (a & F (c & F b))", {"r": ["a", "b", "c"]})
    assert one.local["r"] == ACB.minimize()


def test_formula_errors_propagate():
    from tlswarm.agents.logic.parser import FormulaError

    with pytest.raises(FormulaError):
        analyse("F (a", AB)
    with pytest.raises(TaskDistributionError, match="'c' is in no agent"):
        analyse("F a & F b & F c", AB)


def formulas(depth: int):
    atoms = st.sampled_from(["a", "b", "c", "!a", "!b", "true"])
    if depth == 0:
        return atoms
    sub = formulas(depth - 1)
    return st.one_of(
        atoms,
        st.builds("F ({})".format, sub),
        st.builds("X ({})".format, sub),
        st.builds("({}) & ({})".format, sub, sub),
        st.builds("({}) | ({})".format, sub, sub),
        st.builds("({}) U ({})".format, sub, sub),
    )


ALPHABETS = [
    {"r1": ["a"], "r2": ["b"], "r3": ["c"]},
    {"r1": ["a", "c"], "r2": ["b", "c"]},
    {"r1": ["a", "b"], "r2": ["b", "c"]},
    {"r1": ["a"], "r2": ["b", "c"], "r3": ["a", "c"]},
]


@settings(max_examples=60, deadline=None)
@given(formulas(3), st.sampled_from(ALPHABETS))
def test_formula_language_and_verdicts_by_enumeration(text, agents):
    from tlswarm.agents.logic.translate import to_dfa

    dfa = to_dfa(text, propositions=["a", "b", "c"])
    d = analyse(dfa, agents)
    L = d.language
    # The event language is the DFA over 2^AP read on singleton letters.
    for w in words(("a", "b", "c"), 4):
        assert member(L, w) == dfa.accepts([{e} for e in w])
    bound = max(2 * L.num_states - 1, 2)  # exact (see the random-DFA test) when small enough
    if bound <= 7:
        assert d.trace_closed == brute_trace_closed(L, d.alphabet, bound)
    elif d.trace_closed:
        assert brute_trace_closed(L, d.alphabet, 7)
    for w in words(("a", "b", "c"), 4):
        assert in_product(L, d.alphabet, w) == synchronous_product_accepts(d.local, d.alphabet, w)
        if d.product_language:
            assert member(L, w) == in_product(L, d.alphabet, w)
    # Good prefixes stay good: L and every P_i(L) are closed under extension.
    for local in (L, *d.local.values()):
        for q in local.accepting:
            assert all(int(r) in local.accepting for r in local.delta[q])
