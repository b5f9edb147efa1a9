"""Games on small maps against exhaustive minimax, and the machines checked on the map."""

from __future__ import annotations

import random
from functools import cache

import numpy as np

from tests.agents.synth.check import check_counter, check_mealy, legal_moves
from tests.agents.synth.formulas import random_formula
from tlswarm.agents.logic.translate import to_dfa
from tlswarm.agents.planning.transition_system import TransitionSystem
from tlswarm.agents.synth.spec import mentioned
from tlswarm.agents.synth.synthesis import synthesize
from tlswarm.core.grid import Grid


def random_grid(rng: random.Random) -> tuple[Grid, tuple[int, int]]:
    rows, cols = rng.randint(1, 3), rng.randint(2, 4)
    while True:
        text = []
        for _ in range(rows):
            line = ""
            for _ in range(cols):
                r = rng.random()
                line += "#" if r < 0.2 else "b" if r < 0.4 else "c" if r < 0.55 else "."
            text.append(line)
        grid = Grid.parse("\n".join(text))
        free = [tuple(int(x) for x in rc) for rc in np.argwhere(grid.free)]
        if free:
            return grid, rng.choice(free)


def minimax(text: str, inputs: list[str], grid: Grid, start: tuple[int, int]) -> int:
    """The fewest steps in which the robot forces acceptance (exhaustive search), or -1."""
    dfa = to_dfa(text, mentioned(text))
    n_in = 1 << len(inputs)

    @cache
    def win(cell: tuple[int, int], q: int, k: int) -> bool:
        if q in dfa.accepting:
            return True
        if k == 0:
            return False
        for i in range(n_in):
            env = {p for j, p in enumerate(inputs) if i >> j & 1}
            if not any(
                win(t, dfa.step(q, dfa.letter(env | set(grid.labels[t]))), k - 1)
                for t in legal_moves(grid, cell).values()
            ):
                return False
        return True

    bound = int(grid.free.sum()) * dfa.num_states
    for k in range(bound + 1):
        if win(start, dfa.initial, k):
            return k
    return -1


def test_small_worlds_agree_with_minimax_and_machines_check() -> None:
    rng = random.Random(1818)
    outcomes = {True: 0, False: 0}
    for _ in range(250):
        grid, start = random_grid(rng)
        text = str(random_formula(rng, ("a", "b", "c"), rng.randint(1, 3)))
        inputs = ["a"] if "a" in mentioned(text) else []
        ts = TransitionSystem.from_grid(grid)
        result = synthesize(text, inputs, ts=ts, start=start)
        expected = minimax(text, inputs, grid, start)
        assert result.realizable == (expected >= 0), (text, grid.to_text(), start)
        outcomes[result.realizable] += 1
        dfa = result.spec.dfa
        if result.mealy is not None:
            assert result.mealy.steps == expected
            check_mealy(result.mealy, dfa, grid, start)  # includes: never a move into a wall
        else:
            assert result.counter is not None and result.tc is not None
            check_counter(result.counter, result.tc, dfa, grid, start)
    assert min(outcomes.values()) >= 25, outcomes


def test_door_examples() -> None:
    # Corridor: the robot must stand on g while the environment's a (a door opening) holds.
    grid = Grid.parse("#...g#")
    ts = TransitionSystem.from_grid(grid)
    result = synthesize("F (g & a)", ["a"], ts=ts, start=(0, 1))
    assert not result.realizable  # the environment may never set a
    result = synthesize("F (a -> X g) | F (g & a)", ["a"], ts=ts, start=(0, 1))
    assert result.mealy is not None
    check_mealy(result.mealy, result.spec.dfa, grid, (0, 1))
