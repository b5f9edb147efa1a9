"""LTL3 monitor: verdicts, exact distances (forward search oracle), future aspect, traces."""

from __future__ import annotations

import math
from collections import deque
from itertools import pairwise

import numpy as np
import pytest
from hypothesis import given, settings

from tests.agents.logic.reference import informative
from tests.agents.logic.strategies import PROPS, formulas, words
from tlswarm.agents.logic.dfa import DFA, AutomatonError
from tlswarm.agents.logic.monitor import BAD, GOOD, INCONCLUSIVE, Monitor, Step
from tlswarm.agents.logic.syntax import Formula
from tlswarm.agents.logic.translate import build_dfa, to_dfa


def _forward_distance(dfa: DFA, q: int, targets: set[int]) -> int | None:
    """Fewest letters from q into ``targets`` by forward breadth-first search."""
    seen = {q: 0}
    queue = deque([q])
    while queue:
        s = queue.popleft()
        if s in targets:
            return seen[s]
        for x in range(dfa.num_letters):
            r = dfa.step(s, x)
            if r not in seen:
                seen[r] = seen[s] + 1
                queue.append(r)
    return None


def test_hand_example() -> None:
    m = Monitor.of(build_dfa("F (a & F b)"))
    steps = m.trace([[], ["b"], ["a"], ["c"], ["b"], ["a"]])
    assert [s.step for s in steps] == list(range(7))
    assert [s.verdict for s in steps] == [INCONCLUSIVE] * 5 + [GOOD] * 2
    # {a, b} at once would finish: 1 letter to good from the start; never bad.
    assert [s.to_good for s in steps] == [1, 1, 1, 1, 1, 0, 0]
    assert all(s.to_bad is None for s in steps)
    assert m.future_aspect(steps[0].state) == math.inf


def test_until_distances_and_aspect() -> None:
    m = Monitor.of(build_dfa("a U X b"))
    start = m.initial
    assert m.verdict[start] == INCONCLUSIVE
    assert (m.to_good[start], m.to_bad[start]) == (2, 2)  # {} then {} is bad; {} {b} good
    assert m.future_aspect(start) == 0.0
    q = m.step(start, ["a"])  # residual b | a U X b: {b} is good, {} {} is bad
    assert (m.to_good[q], m.to_bad[q]) == (1, 2)
    good = m.state_after([[], ["b"]])
    bad = m.state_after([[], []])
    assert m.verdict[good] == GOOD and m.future_aspect(good) == math.inf
    assert m.verdict[bad] == BAD and m.future_aspect(bad) == -math.inf
    assert m.verdict_of([["a"], [], ["b"]]) == GOOD


def test_letters_as_bitmasks_and_names() -> None:
    m = Monitor.of(build_dfa("F (a & b)"))
    assert m.trace([3])[-1].verdict == GOOD
    assert m.trace([["a", "b", "ignored"]])[-1].verdict == GOOD
    with pytest.raises(AutomatonError):
        m.trace([4])
    with pytest.raises(AutomatonError):
        m.trace(["ab"])  # a string is not a set of names


def test_step_json_shape() -> None:
    s = Step(step=2, state=5, verdict=BAD, to_good=None, to_bad=0)
    assert s.as_json() == {"step": 2, "verdict": "bad", "to_good": None, "to_bad": 0}


def test_general_dfa_conventions() -> None:
    # Even length over one letter: never good, never bad -> inf - inf is taken as 0.
    dfa = DFA(propositions=[], delta=[[1], [0]], initial=0, accepting=[0])
    m = Monitor.of(dfa)
    assert m.verdict == (INCONCLUSIVE, INCONCLUSIVE)
    assert m.to_good == (None, None) and m.to_bad == (None, None)
    assert m.future_aspect(0) == 0.0
    with pytest.raises(AutomatonError):
        Monitor.of("F a")  # type: ignore[arg-type]


@settings(max_examples=200, deadline=None)
@given(formulas())
def test_distances_are_exact(f: Formula) -> None:
    dfa = to_dfa(f)
    m = Monitor.of(dfa)
    good = {q for q in range(dfa.num_states) if m.verdict[q] == GOOD}
    bad = {q for q in range(dfa.num_states) if m.verdict[q] == BAD}
    assert good == set(dfa.accepting)
    assert bad == set(dfa.rejecting)
    for q in range(dfa.num_states):
        assert m.to_good[q] == _forward_distance(dfa, q, good)
        assert m.to_bad[q] == _forward_distance(dfa, q, bad)
        assert (m.to_good[q] == 0) == (m.verdict[q] == GOOD)
        assert (m.to_bad[q] == 0) == (m.verdict[q] == BAD)
        # For a DFA of good prefixes one of the two is always reachable.
        assert m.to_good[q] is not None or m.to_bad[q] is not None
        fa = m.future_aspect(q)
        assert not math.isnan(fa)
        g = math.inf if m.to_good[q] is None else m.to_good[q]
        b = math.inf if m.to_bad[q] is None else m.to_bad[q]
        assert fa == b - g


@settings(max_examples=200, deadline=None)
@given(formulas(), words(max_size=10))
def test_verdicts_never_change_once_decided(f: Formula, word) -> None:
    m = Monitor.of(to_dfa(f, PROPS))
    steps = m.trace(word)
    assert len(steps) == len(word) + 1
    decided = None
    for s in steps:
        if decided is not None:
            assert s.verdict == decided
        elif s.verdict != INCONCLUSIVE:
            decided = s.verdict
        # an informative prefix is good; a good verdict is never contradicted
        if informative(f, word[: s.step]):
            assert s.verdict == GOOD
    # distances shrink by at most one letter per step
    for s, t in pairwise(steps):
        if s.to_good is not None and t.to_good is not None:
            assert t.to_good >= s.to_good - 1
        if s.to_bad is not None and t.to_bad is not None:
            assert t.to_bad >= s.to_bad - 1


def test_monitor_is_frozen() -> None:
    m = Monitor.of(build_dfa("F a"))
    with pytest.raises(AttributeError):
        m.verdict = ()  # type: ignore[misc]
    assert isinstance(m.to_good, tuple) and isinstance(m.verdict, tuple)
    assert np.asarray(m.dfa.delta).flags.writeable is False
