"""The attractor on random game graphs: a naive fixpoint as oracle, and its properties."""

from __future__ import annotations

import random

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.agents.synth.formulas import random_case
from tlswarm.agents.synth import game
from tlswarm.agents.synth import mealy as mealy_module
from tlswarm.agents.synth import small as small_module
from tlswarm.agents.synth.counter import extract as counter_extract
from tlswarm.agents.synth.free import free_arena
from tlswarm.agents.synth.game import Arena, solve
from tlswarm.agents.synth.mealy import extract
from tlswarm.agents.synth.spec import Spec, mentioned
from tlswarm.agents.synth.synthesis import solve_spec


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


def plain_arena(spec: Spec) -> Arena:
    """The free game straight from the DFA's 2**k columns: one edge per output letter, in
    output-letter order, no merging and no local tables (the oracle of the letter classes)."""
    delta = spec.dfa.delta.tolist()
    n_q, n_in, n_out = spec.dfa.num_states, spec.num_inputs, spec.num_outputs
    ins, outs = spec.in_letter.tolist(), spec.out_letter.tolist()
    target = [
        delta[q][ins[i] | outs[o]] for q in range(n_q) for i in range(n_in) for o in range(n_out)
    ]
    choice = np.tile(np.arange(n_out, dtype=np.int64), n_q * n_in)
    goal = np.zeros(n_q, dtype=bool)
    goal[list(spec.dfa.accepting)] = True
    return Arena(
        n_in=n_in,
        indptr=np.arange(n_q * n_in + 1, dtype=np.int64) * n_out,
        target=np.array(target, dtype=np.int64),
        choice=choice,
        emitted=choice.copy(),
        goal=goal,
        cell=np.zeros(n_q, dtype=np.int64),
        dfa=np.arange(n_q, dtype=np.int64),
        initial=spec.dfa.initial,
    )


def check_classes_against_plain(spec: Spec) -> None:
    """The letter-class arena has, per robot node, exactly the distinct successors of the
    plain one in increasing order, each with its least output letter; it solves to the same
    ranks, the same Mealy machine (raw and minimal) and the same counter-strategy."""
    merged_arena, plain = free_arena(spec), plain_arena(spec)
    n_out = spec.num_outputs
    for r in range(plain.n_robot):
        least: dict[int, int] = {}
        for o, t in enumerate(plain.target[plain.row(r)].tolist()):
            least.setdefault(t, o)
        row = merged_arena.row(r)
        assert merged_arena.target[row].tolist() == sorted(least)
        assert merged_arena.choice[row].tolist() == [least[t] for t in sorted(least)]
    merged, base = solve(merged_arena), solve(plain)
    assert merged.rank_env.tolist() == base.rank_env.tolist()
    assert merged.rank_robot.tolist() == base.rank_robot.tolist()
    if merged.realizable:
        a = extract(merged, spec.inputs, spec.outputs)
        b = extract(base, spec.inputs, spec.outputs)
        assert a.next.tolist() == b.next.tolist() and a.output.tolist() == b.output.tolist()
        am, bm = a.minimize(), b.minimize()
        assert am.next.tolist() == bm.next.tolist() and am.output.tolist() == bm.output.tolist()
    else:
        c = counter_extract(merged, spec.inputs, spec.outputs)
        d = counter_extract(base, spec.inputs, spec.outputs)
        assert c.next.shape == (c.num_states, n_out)
        for x, y in ((c, d), (c.minimize(), d.minimize())):
            assert x.letter.tolist() == y.letter.tolist()
            assert x.next.tolist() == y.next.tolist() and x.read.tolist() == y.read.tolist()


def test_letter_classes_give_the_plain_game_on_random_formulas() -> None:
    rng = random.Random(99)
    for _ in range(150):
        text, inputs = random_case(rng)
        check_classes_against_plain(Spec.of(text, inputs))


# Conjunct shapes over three literals each: products of them give DFAs past the small-table
# path whose states read part of the alphabet (the case the local tables are for).
SHAPES = (
    "F ({0} | {1})",
    "F ({0} & X {1})",
    "{0} U {1}",
    "F ({0} & F {1})",
    "F {0} | ({1} U {2})",
    "X X {0} | F ({1} & {2})",
    "({0} -> X F {1})",
    "F (({0} & {1}) | (!{0} & !{1}))",
)


@settings(max_examples=80, deadline=None)
@given(st.randoms(use_true_random=False), st.integers(1, 4), st.data())
def test_letter_classes_give_the_plain_game(rnd: random.Random, parts: int, data) -> None:
    """Hypothesis over conjunctions of ``parts`` shapes on disjoint propositions (up to twelve),
    literals negated at random, a random partition; plus one random formula on four."""
    pool = list("abcdefghijkl")
    rnd.shuffle(pool)
    conjuncts = []
    for j in range(parts):
        lits = [("!" if rnd.random() < 0.25 else "") + p for p in pool[3 * j : 3 * j + 3]]
        conjuncts.append(f"({rnd.choice(SHAPES).format(*lits)})")
    if data.draw(st.booleans()):
        conjuncts.append(f"({random_case(rnd, ('w', 'x', 'y', 'z'))[0]})")
    text = " & ".join(conjuncts)
    inputs = [p for p in mentioned(text) if rnd.random() < 0.5]
    check_classes_against_plain(Spec.of(text, inputs))


def test_letter_classes_on_grown_families() -> None:
    """Conjunctions, responses and sequences past the small-table path (states read only part
    of the alphabet): the same game as the plain one."""
    cases = [
        (" & ".join(f"F (i{j} | o{j})" for j in range(1, 5)), [f"i{j}" for j in range(1, 5)]),
        (" & ".join(f"(i{j} -> X F o{j})" for j in range(1, 5)), [f"i{j}" for j in range(1, 5)]),
        (
            "F (o1 & F (i2 & F (o3 & F (i4 & F (o5 & F (i6 & F (o7 & F (i8 & F o9))))))))",
            ["i2", "i4", "i6", "i8"],
        ),
        (
            "F (" + " & F (".join(f"((i & o{j}) | (!i & !o{j}))" for j in range(1, 9)) + ")" * 8,
            ["i"],
        ),
        ("(a U (b & X c)) & F (d | X e) & F (i1 & X o2) & F (g & X h)", ["a", "i1", "e", "h"]),
    ]
    for text, inputs in cases:
        spec = Spec.of(text, inputs)
        # past the small-table path: some state reads part of the alphabet only
        assert sum(r.size for r in spec.tables.rows) < spec.dfa.delta.size
        check_classes_against_plain(spec)


def _numpy_only(fn):  # type: ignore[no-untyped-def]
    """Run ``fn`` with the plain-Python small paths switched off (numpy paths throughout)."""
    saved = game.SMALL_GAME, mealy_module.SMALL_TABLE, small_module.SMALL_PIPELINE
    game.SMALL_GAME, mealy_module.SMALL_TABLE, small_module.SMALL_PIPELINE = -1, -1, -1
    try:
        return fn()
    finally:
        game.SMALL_GAME, mealy_module.SMALL_TABLE, small_module.SMALL_PIPELINE = saved


@settings(max_examples=300, deadline=None)
@given(arenas())
def test_small_python_paths_equal_the_numpy_paths(case) -> None:
    """The plain-Python attractor and answer choice (small games) give the numpy results."""
    arena, _ = case
    small, big = solve(arena), _numpy_only(lambda: solve(arena))
    assert small.rank_env.tolist() == big.rank_env.tolist()
    assert small.rank_robot.tolist() == big.rank_robot.tolist()
    inside = np.flatnonzero(small.rank_robot >= 0)
    if inside.size:
        picked = small.robot_choice(inside)
        assert picked.tolist() == _numpy_only(lambda: big.robot_choice(inside)).tolist()


def test_small_python_paths_give_the_same_machines() -> None:
    rng = random.Random(5)
    for _ in range(120):
        text, inputs = random_case(rng)
        a = solve_spec(Spec.of(text, inputs))
        b = _numpy_only(lambda: solve_spec(Spec.of(text, inputs)))  # noqa: B023
        for name in ("indptr", "target", "choice", "emitted"):
            assert getattr(a.arena, name).tolist() == getattr(b.arena, name).tolist()
        x, y = (a.mealy, b.mealy) if a.realizable else (a.counter, b.counter)
        assert x is not None and y is not None
        assert x.next.tolist() == y.next.tolist()
        assert x.num_states == y.num_states
