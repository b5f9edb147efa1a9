"""The attractor on random game graphs: a naive fixpoint as oracle, and its properties."""

from __future__ import annotations

import random

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.agents.synth.formulas import random_case
from tlswarm.agents.synth import game
from tlswarm.agents.synth.game import Arena, free_arena, solve
from tlswarm.agents.synth.mealy import extract
from tlswarm.agents.synth.spec import Spec


@st.composite
def arenas(draw: st.DrawFn) -> tuple[Arena, list[list[list[int]]]]:
    n_env = draw(st.integers(1, 9))
    n_in = draw(st.integers(1, 3))
    rows = [
        [draw(st.lists(st.integers(0, n_env - 1), min_size=1, max_size=3)) for _ in range(n_in)]
        for _ in range(n_env)
    ]
    goal = np.array(draw(st.lists(st.booleans(), min_size=n_env, max_size=n_env)))
    return make(rows, goal, draw(st.integers(0, n_env - 1))), rows


def make(rows: list[list[list[int]]], goal: np.ndarray, initial: int = 0) -> Arena:
    flat = [t for node in rows for r in node for t in r]
    lens = [len(r) for node in rows for r in node]
    indptr = np.concatenate([[0], np.cumsum(lens)]).astype(np.int64)
    choice = np.concatenate([np.arange(n) for n in lens]).astype(np.int64)
    return Arena(
        n_in=len(rows[0]),
        indptr=indptr,
        target=np.array(flat, dtype=np.int64),
        choice=choice,
        emitted=choice.copy(),
        goal=goal.astype(bool),
        cell=np.zeros(len(rows), dtype=np.int64),
        dfa=np.arange(len(rows), dtype=np.int64),
        initial=initial,
    )


def naive_ranks(rows: list[list[list[int]]], goal: np.ndarray) -> list[int]:
    """Round-by-round fixpoint: a node joins in the round where every letter has an answer
    into the previous rounds' set."""
    rank = [0 if g else -1 for g in goal]
    k = 0
    while True:
        won = {e for e, r in enumerate(rank) if r >= 0}
        new = [
            e
            for e, node in enumerate(rows)
            if rank[e] < 0 and all(any(t in won for t in r) for r in node)
        ]
        if not new:
            return rank
        k += 1
        for e in new:
            rank[e] = k


@settings(max_examples=300, deadline=None)
@given(arenas())
def test_ranks_equal_the_naive_fixpoint(case: tuple[Arena, list[list[list[int]]]]) -> None:
    arena, rows = case
    assert solve(arena).rank_env.tolist() == naive_ranks(rows, arena.goal)


@settings(max_examples=200, deadline=None)
@given(arenas(), st.data())
def test_attractor_is_monotone_in_the_goal(case, data) -> None:
    arena, rows = case
    extra = np.array(data.draw(st.lists(st.booleans(), min_size=arena.n_env, max_size=arena.n_env)))
    bigger = make(rows, arena.goal | extra)
    small, big = solve(arena).winning, solve(bigger).winning
    assert np.all(big[small])


@settings(max_examples=300, deadline=None)
@given(arenas())
def test_strategies_stay_in_their_regions(case) -> None:
    arena, rows = case
    sol = solve(arena)
    rank = sol.rank_env
    n_in = arena.n_in
    inside = np.flatnonzero(rank > 0)
    if inside.size:
        nodes = (inside[:, None] * n_in + np.arange(n_in)[None, :]).reshape(-1)
        edges = sol.robot_choice(nodes)
        # The robot's answer stays in the attractor and strictly lowers the rank.
        assert np.all(rank[arena.target[edges]] >= 0)
        assert np.all(rank[arena.target[edges]] < np.repeat(rank[inside], n_in))
    outside = np.flatnonzero(rank < 0)
    if outside.size:
        letters = sol.environment_choice(outside)
        for e, i in zip(outside.tolist(), letters.tolist(), strict=True):
            # Every answer to the trap letter leaves the robot outside the attractor.
            assert all(rank[t] < 0 for t in rows[e][i])


def test_merged_answers_give_the_same_game_and_strategy(monkeypatch: pytest.MonkeyPatch) -> None:
    """The free arena with answers merged per successor solves to the same ranks and the same
    strategy (least output letter) as the arena with one edge per output letter."""
    rng = random.Random(99)
    for _ in range(150):
        text, inputs = random_case(rng)
        spec = Spec.of(text, inputs)
        merged = solve(free_arena(spec))
        monkeypatch.setattr(game, "DEDUP_CELLS", -1)
        plain = solve(free_arena(spec))
        monkeypatch.undo()
        assert plain.arena.num_edges == plain.arena.n_robot * spec.num_outputs
        assert merged.rank_env.tolist() == plain.rank_env.tolist()
        assert merged.rank_robot.tolist() == plain.rank_robot.tolist()
        if merged.realizable:
            a = extract(merged, spec.inputs, spec.outputs)
            b = extract(plain, spec.inputs, spec.outputs)
            assert a.next.tolist() == b.next.tolist() and a.output.tolist() == b.output.tolist()
