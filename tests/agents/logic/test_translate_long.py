"""Long sequencing tasks (``F (a & F (b & ...))``): exact automata, deep nesting, linear cost."""

from __future__ import annotations

import time

import numpy as np
import pytest

from tlswarm.agents.logic.dfa import DFA
from tlswarm.agents.logic.translate import to_dfa

PROPS = ("alpha", "beta")


def _steps(k: int) -> list[str]:
    """The visits of the task below, outermost first (the replay benchmark's task family)."""
    inner = ["beta"]
    for i in range(k - 1):
        inner.insert(0, "alpha" if i % 2 == 0 else "beta")
    return inner


def _task(k: int) -> str:
    text = "F beta"
    for i in range(k - 1):
        text = f"F ({'alpha' if i % 2 == 0 else 'beta'} & {text})"
    return text


def _oracle(steps: list[str]) -> DFA:
    """Subsequence matching by hand: state j = steps matched; a letter matches as many of the
    next steps as it holds (F includes the present, so one position can serve several)."""
    k = len(steps)
    delta = np.zeros((k + 1, 4), dtype=np.int64)
    for j in range(k + 1):
        for letter in range(4):
            held = {p for i, p in enumerate(PROPS) if letter >> i & 1}
            q = j
            while q < k and steps[q] in held:
                q += 1
            delta[j, letter] = q
    return DFA(propositions=PROPS, delta=delta, initial=0, accepting=[k]).minimize()


@pytest.mark.parametrize("k", [1, 2, 7, 60, 130])
def test_sequence_equals_the_matching_automaton(k: int) -> None:
    dfa = to_dfa(_task(k), PROPS)  # k = 1 mentions only beta
    assert dfa == _oracle(_steps(k))
    assert dfa.num_states == k + 1


def test_deep_nesting_is_not_a_recursion_error() -> None:
    # 130 nested F's: implication checks between atoms run chains of sub-questions this deep.
    dfa = to_dfa(_task(130))
    word = [{p} for p in _steps(130)]
    assert dfa.accepts(word)
    assert not dfa.accepts(word[:-1])


def test_long_task_cost_grows_about_linearly() -> None:
    # Before: every new atom was checked against every earlier one and each atom's table was
    # folded once per cube, about 3.4 s for 120 steps; now well under a second.
    start = time.process_time()
    to_dfa(_task(120))
    elapsed = time.process_time() - start
    assert elapsed < 1.5, f"a 120-step sequencing task took {elapsed:.2f} s of CPU"
