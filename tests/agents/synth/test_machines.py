"""Minimisation of Mealy and Moore machines: equivalent to the raw machine, and minimal
(no two states distinguishable by naive table filling), on random synthesis problems."""

from __future__ import annotations

import random
from collections import deque
from itertools import combinations

import numpy as np

from tests.agents.synth.formulas import random_case
from tests.agents.synth.test_map import random_grid
from tlswarm.agents.planning.transition_system import TransitionSystem
from tlswarm.agents.synth.counter import Moore
from tlswarm.agents.synth.mealy import Mealy
from tlswarm.agents.synth.synthesis import synthesize


def mealy_view(m: Mealy) -> tuple[np.ndarray, np.ndarray]:
    """(next, shown): what a state shows per letter (output and move)."""
    move = np.zeros_like(m.output) if m.move is None else m.move
    return m.next, m.output * 8 + move


def moore_view(c: Moore) -> tuple[np.ndarray, np.ndarray]:
    shown = np.where(c.next >= 0, c.read * 2 + 1, 0) + c.letter[:, None] * 100_000
    return c.next, shown


def equivalent(a: tuple[np.ndarray, np.ndarray], b: tuple[np.ndarray, np.ndarray]) -> bool:
    """Both machines from state 0 show the same thing after every sequence of letters."""
    (na, sa), (nb, sb) = a, b
    seen = {(0, 0)}
    queue = deque(seen)
    while queue:
        x, y = queue.popleft()
        if not np.array_equal(sa[x], sb[y]):
            return False
        for k in range(na.shape[1]):
            if (na[x, k] < 0) != (nb[y, k] < 0):
                return False
            if na[x, k] >= 0 and (int(na[x, k]), int(nb[y, k])) not in seen:
                seen.add((int(na[x, k]), int(nb[y, k])))
                queue.append((int(na[x, k]), int(nb[y, k])))
    return True


def minimal(view: tuple[np.ndarray, np.ndarray]) -> bool:
    """Table filling: every pair of states is distinguished by some letter sequence."""
    nxt, shown = view
    n = nxt.shape[0]
    diff = {(i, j) for i, j in combinations(range(n), 2) if not np.array_equal(shown[i], shown[j])}
    changed = True
    while changed:
        changed = False
        for i, j in combinations(range(n), 2):
            if (i, j) in diff:
                continue
            for k in range(nxt.shape[1]):
                x, y = sorted((int(nxt[i, k]), int(nxt[j, k])))
                if x != y and (x, y) in diff:
                    diff.add((i, j))
                    changed = True
                    break
    return len(diff) == n * (n - 1) // 2


def test_minimised_machines_are_equivalent_and_minimal() -> None:
    rng = random.Random(7)
    for n in range(160):
        ts = start = None
        text, inputs = random_case(rng)
        if n % 2:
            grid, start = random_grid(rng)
            ts = TransitionSystem.from_grid(grid)
            inputs = [p for p in inputs if p not in ("b", "c")]  # map labels are outputs
        raw = synthesize(text, inputs, ts=ts, start=start, minimal=False)
        small = synthesize(text, inputs, ts=ts, start=start)
        if raw.mealy is not None:
            assert small.mealy is not None
            assert small.mealy.num_states <= raw.mealy.num_states
            assert equivalent(mealy_view(raw.mealy), mealy_view(small.mealy)), text
            assert minimal(mealy_view(small.mealy)), text
        else:
            assert raw.counter is not None and small.counter is not None
            assert equivalent(moore_view(raw.counter), moore_view(small.counter)), text
            assert minimal(moore_view(small.counter)), text


def test_minimisation_merges_what_the_game_keeps_apart() -> None:
    # Accepting is one DFA state but the raw strategy may pass through several game nodes
    # that answer alike; the minimal machine for "F b" with no inputs has two states.
    result = synthesize("F (b | X b | X X b)", [])
    assert result.mealy is not None and result.mealy.num_states == 2
