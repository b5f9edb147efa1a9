"""The plain-Python small-game pipeline against the numpy path: identical results, field by
field."""

from __future__ import annotations

import random

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.agents.synth.formulas import random_case
from tlswarm.agents.synth import free, game, small
from tlswarm.agents.synth import mealy as mealy_module
from tlswarm.agents.synth.mealy import _distinct
from tlswarm.agents.synth.spec import Spec, spread
from tlswarm.agents.synth.synthesis import Result, small_game, solve_spec


def numpy_only(spec: Spec, minimal: bool) -> Result:
    """``solve_spec`` with every plain-Python path switched off."""
    saved = game.SMALL_GAME, mealy_module.SMALL_TABLE, small.SMALL_PIPELINE
    game.SMALL_GAME, mealy_module.SMALL_TABLE, small.SMALL_PIPELINE = -1, -1, -1
    try:
        return solve_spec(spec, minimal=minimal)
    finally:
        game.SMALL_GAME, mealy_module.SMALL_TABLE, small.SMALL_PIPELINE = saved


ARENA = ("n_env", "n_in", "indptr", "target", "choice", "emitted", "goal", "cell", "dfa")


def same(x: object, y: object, fields: tuple[str, ...]) -> None:
    for name in fields:
        a, b = getattr(x, name), getattr(y, name)
        if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
            assert isinstance(a, np.ndarray) and isinstance(b, np.ndarray), name
            assert a.shape == b.shape and a.tolist() == b.tolist(), name
            assert not a.flags.writeable, name
        else:
            assert a == b, name


def assert_identical(a: Result, b: Result) -> None:
    same(a.arena, b.arena, (*ARENA, "initial", "ts", "answers"))
    assert a.arena.delta is not None and b.arena.delta is not None
    assert a.arena.delta.tolist() == b.arena.delta.tolist()
    same(a.solution, b.solution, ("rank_env", "rank_robot"))
    assert a.realizable == b.realizable
    if a.realizable:
        assert a.counter is None and b.counter is None and a.tc is None and b.tc is None
        same(a.mealy, b.mealy, ("inputs", "outputs", "next", "output", "move", "steps"))
    else:
        assert a.mealy is None and b.mealy is None
        same(a.counter, b.counter, ("inputs", "outputs", "on_map", "letter", "next", "read"))
        same(a.tc, b.tc, ("inputs", "outputs", "on_map", "label", "indptr", "to", "answer", "read"))


@settings(max_examples=400, deadline=None)
@given(st.randoms(use_true_random=False), st.booleans(), st.integers(1, 5))
def test_small_pipeline_equals_the_numpy_path(
    rnd: random.Random, minimal: bool, depth: int
) -> None:
    props = ("a", "b", "c", "d", "e")[: rnd.randint(1, 5)]
    text, inputs = random_case(rnd, props, depth)
    spec = Spec.of(text, inputs)
    if not small_game(spec):
        return
    assert_identical(solve_spec(spec, minimal=minimal), numpy_only(spec, minimal))


def test_small_pipeline_on_the_benchmark_shapes() -> None:
    """Small members of the benchmark families (both outcomes, several answers per letter)."""
    cases = [
        ("F (i1 | o1) & F (i2 | o2)", ["i1", "i2"]),
        ("(i1 -> X F o1) & (i2 -> X F o2)", ["i1", "i2"]),
        ("F (o1 & F (i2 & F (o3 & F i4)))", ["i2", "i4"]),
        ("F (((i & o1) | (!i & !o1)) & F ((i & o2) | (!i & !o2)))", ["i"]),
        ("F (a & X b) | (c U d)", ["b", "c"]),
    ]
    for text, inputs in cases:
        spec = Spec.of(text, inputs)
        assert small_game(spec), text
        for minimal in (True, False):
            assert_identical(solve_spec(spec, minimal=minimal), numpy_only(spec, minimal))


def test_grouped_arena_equals_its_expansion() -> None:
    """A grouped free arena (solved on letter classes) against the same arena with its edges
    expanded per robot node: the same ranks, answer edges and edge fields."""
    cases = [
        (" & ".join(f"(i{j} -> X F o{j})" for j in range(1, 6)), [f"i{j}" for j in range(1, 6)]),
        (" & ".join(f"F (i{j} | o{j})" for j in range(1, 6)), [f"i{j}" for j in range(1, 6)]),
        ("F (o1 & F (i2 & F (o3 & F (i4 & F (o5 & F (i6 & F o7))))))", ["i2", "i4", "i6"]),
    ]
    for text, inputs in cases:
        grouped = free.free_arena(Spec.of(text, inputs))
        assert grouped.groups is not None
        a = game.solve(grouped)
        nodes = np.flatnonzero(a.rank_robot >= 0)
        edges = a.robot_choice(nodes)
        answers = a.answers(nodes)
        fields = grouped.edge_target(edges), grouped.edge_choice(edges)
        assert "target" not in grouped.__dict__  # none of it expanded the edges
        plain = game.Arena(
            n_in=grouped.n_in,
            indptr=grouped.indptr,
            target=grouped.target,
            choice=grouped.choice,
            emitted=grouped.emitted,
            goal=grouped.goal,
            cell=grouped.cell,
            dfa=grouped.dfa,
            initial=grouped.initial,
            answers=grouped.answers,
            delta=grouped.delta,
        )
        b = game.solve(plain)
        same(a, b, ("rank_env", "rank_robot"))
        assert edges.tolist() == b.robot_choice(nodes).tolist()
        for x, y in zip(answers, b.answers(nodes), strict=True):
            assert x.tolist() == y.tolist()
        assert fields[0].tolist() == plain.target[edges].tolist()
        assert fields[1].tolist() == plain.choice[edges].tolist()


@settings(max_examples=200, deadline=None)
@given(st.lists(st.integers(0, 20), unique=True, max_size=10))
def test_spread_by_doubling_equals_the_bitwise_formula(bits: list[int]) -> None:
    values = np.arange(1 << len(bits), dtype=np.int64)
    expected = np.zeros_like(values)
    for j, b in enumerate(bits):
        expected |= ((values >> j) & 1) << b
    got = spread(bits)
    assert got.dtype == np.int64 and got.tolist() == expected.tolist()


@settings(max_examples=150, deadline=None)
@given(st.integers(1, 40), st.integers(1, 160), st.integers(1, 50), st.integers(0, 2**32 - 1))
def test_distinct_successors_by_numpy_equal_the_dict_pass(
    n: int, w: int, m: int, seed: int
) -> None:
    """``mealy._distinct`` (numpy above the small-table size): each row's distinct entries in
    first-appearance order, as ``dict.fromkeys`` gives them."""
    table = np.random.default_rng(seed).integers(-1, m, size=(n, w))
    assert _distinct(table) == [list(dict.fromkeys(row)) for row in table.tolist()]


def test_narrow_cell_keys_give_the_wide_arena(monkeypatch) -> None:  # type: ignore[no-untyped-def]
    """The free arena from uint32 cell keys equals the one from int64 keys."""
    for text, inputs in [
        (" & ".join(f"(i{j} -> X F o{j})" for j in range(1, 6)), [f"i{j}" for j in range(1, 6)]),
        (" & ".join(f"F (i{j} | o{j})" for j in range(1, 6)), [f"i{j}" for j in range(1, 6)]),
    ]:
        spec = Spec.of(text, inputs)
        narrow = free.free_arena(spec)
        with monkeypatch.context() as m:
            m.setattr(free, "key_dtype", lambda bits: np.int64)
            wide = free.free_arena(spec)
        assert narrow.groups is not None and wide.groups is not None
        same(narrow.groups, wide.groups, ("of_row", "ptr", "target", "choice"))
        same(narrow, wide, ("indptr",))
