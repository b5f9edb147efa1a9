"""explore.decide on bitsets against the product planner's FIFO search: the same decisions."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.agents.planning.test_product import random_text
from tlswarm.agents.logic.monitor import Monitor
from tlswarm.agents.logic.translate import to_dfa
from tlswarm.agents.planning import explore
from tlswarm.agents.planning.explore import Knowledge, _decide_bits, _decide_product, decide

# Label sets a cell may hold: none, one or two of the tasks' propositions, and a name no task
# uses (letter 0, like an empty set).
_SETS = [
    frozenset(),
    frozenset("a"),
    frozenset("b"),
    frozenset("c"),
    frozenset("ab"),
    frozenset("bc"),
    frozenset({"zz"}),
]


def random_knowledge(rng: np.random.Generator, rows: int, cols: int) -> Knowledge:
    free = rng.random((rows, cols)) > 0.25
    known = rng.random((rows, cols)) < rng.uniform(0.3, 1.0)
    labels = np.empty((rows, cols), dtype=object)
    weights = [0.7, 0.06, 0.06, 0.06, 0.05, 0.04, 0.03]
    for r in range(rows):
        for c in range(cols):
            labels[r, c] = _SETS[int(rng.choice(len(_SETS), p=weights))]
    return Knowledge(known=known, free=free, labels=labels)


@settings(max_examples=150, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    rows=st.integers(1, 9),
    cols=st.integers(1, 9),
    positive=st.booleans(),
)
def test_bitsets_decide_as_the_product_search(
    seed: int, rows: int, cols: int, positive: bool
) -> None:
    rng = np.random.default_rng(seed)
    knowledge = random_knowledge(rng, rows, cols)
    dfa = to_dfa(random_text(rng, "abc", 3, positive))
    monitor = Monitor.of(dfa)
    cells = [tuple(int(x) for x in rc) for rc in np.argwhere(knowledge.free)]
    if not cells:
        return
    for k in rng.choice(len(cells), size=min(4, len(cells)), replace=False):
        here = cells[int(k)]
        for q in range(dfa.num_states):
            if q in dfa.accepting or q in dfa.rejecting:
                continue
            expected = _decide_product(knowledge, dfa, monitor, here, q)
            assert _decide_bits(knowledge, dfa, monitor, here, q) == expected


def test_ties_follow_the_fifo_order_on_an_open_map() -> None:
    # An open 7x7 room: many shortest paths to every cell, so tie-breaking decides the path.
    knowledge = Knowledge(known=np.ones((7, 7), bool), free=np.ones((7, 7), bool))
    labels = np.full((7, 7), frozenset(), dtype=object)
    labels[0, 0] = labels[6, 6] = labels[0, 6] = labels[6, 0] = frozenset("a")
    knowledge = Knowledge(known=knowledge.known, free=knowledge.free, labels=labels)
    dfa = to_dfa("F a")
    monitor = Monitor.of(dfa)
    for here in [(3, 3), (2, 4), (5, 1)]:
        q = dfa.step(dfa.initial, 0)
        got = _decide_bits(knowledge, dfa, monitor, here, q)
        assert got == _decide_product(knowledge, dfa, monitor, here, q)
        assert got.mode == "plan"
    # From the centre all four corners are 6 moves away; FIFO expands N first, then W: (0, 0).
    assert decide(knowledge, dfa, monitor, (3, 3), q).path[-1] == (0, 0)


def test_large_maps_take_the_product_search(monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(7)
    knowledge = random_knowledge(rng, 12, 12)
    dfa = to_dfa("F (a & F b)")
    monitor = Monitor.of(dfa)
    here = next(
        (int(r), int(c)) for r, c in np.argwhere(knowledge.free) if not knowledge.labels[r, c]
    )
    q = dfa.step(dfa.initial, 0)
    calls: list[str] = []
    real_bits, real_product = explore._decide_bits, explore._decide_product

    def bits(*args: object) -> explore.Decision:
        calls.append("bits")
        return real_bits(*args)  # type: ignore[arg-type]

    def product(*args: object) -> explore.Decision:
        calls.append("product")
        return real_product(*args)  # type: ignore[arg-type]

    monkeypatch.setattr(explore, "_decide_bits", bits)
    monkeypatch.setattr(explore, "_decide_product", product)
    small = decide(knowledge, dfa, monitor, here, q)
    monkeypatch.setattr(explore, "BITSET_CELLS", 100)
    large = decide(knowledge, dfa, monitor, here, q)
    assert calls == ["bits", "product"]
    assert small == large


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), rows=st.integers(1, 6), cols=st.integers(1, 6))
def test_update_gives_the_value_the_constructor_would(seed: int, rows: int, cols: int) -> None:
    # update takes its arrays without the constructor's checks: they must be what the
    # constructor makes of them, and read-only copies.
    rng = np.random.default_rng(seed)
    knowledge = random_knowledge(rng, rows, cols)
    for _ in range(3):
        readings = [
            (
                (int(rng.integers(rows)), int(rng.integers(cols))),
                bool(rng.random() < 0.7),
                sorted(_SETS[int(rng.integers(len(_SETS)))]),
            )
            for _ in range(int(rng.integers(0, 6)))
        ]
        updated = knowledge.update(readings)
        rebuilt = Knowledge(known=updated.known, free=updated.free, labels=updated.labels)
        assert updated.labelled == rebuilt.labelled  # kept up to date, not recomputed
        for name in ("known", "free", "labels"):
            got, want = getattr(updated, name), getattr(rebuilt, name)
            assert got.shape == want.shape and (got == want).all(), name
            assert not got.flags.writeable
            if name == "labels" and got is knowledge.labels:
                # No reading changed a cell's labels: the read-only array is shared.
                assert all(
                    knowledge.labels[cell] == (frozenset(names) if is_free else frozenset())
                    for cell, is_free, names in readings
                )
                continue
            assert not np.shares_memory(got, getattr(knowledge, name))
        last = {cell: (is_free, names) for cell, is_free, names in readings}  # the latest wins
        for cell, (is_free, names) in last.items():
            assert updated.known[cell] and updated.free[cell] == is_free
            assert updated.labels[cell] == (frozenset(names) if is_free else frozenset())
        knowledge = updated


@pytest.mark.parametrize("task", ["F c", "F (a & F c)", "(!a U c) | F (b & c)", "F a & F c"])
def test_a_goal_the_map_cannot_give_stops_the_search_at_the_nearest_frontier(
    task: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    # No cell holds c: no good state is reachable, so the search may stop at the first
    # frontier cell it meets with the DFA state unchanged; the decision must not change.
    dfa = to_dfa(task)
    monitor = Monitor.of(dfa)
    levels = {"stop": 0, "full": 0}
    for seed in range(40):
        rng = np.random.default_rng(seed)
        knowledge = random_knowledge(rng, 8, 9)
        labels = np.where(
            np.vectorize(lambda s: "c" in s, otypes=[bool])(knowledge.labels),
            frozenset("a"),
            knowledge.labels,
        )
        knowledge = Knowledge(known=knowledge.known, free=knowledge.free, labels=labels)
        cells = [tuple(int(x) for x in rc) for rc in np.argwhere(knowledge.free)]
        for here in cells[:: max(1, len(cells) // 5)]:
            q = dfa.step(dfa.initial, dfa.letter(knowledge.labels[here]))
            if q in dfa.accepting or q in dfa.rejecting:
                continue
            expected = _decide_product(knowledge, dfa, monitor, here, q)
            start = here[0] * (knowledge.shape[1] + 1) + here[1]
            for way in ("stop", "full"):
                with monkeypatch.context() as m:
                    if way == "full":  # as if a good state could be reached: no early stop
                        m.setattr(explore, "_may_accept", lambda *_: True)
                    assert _decide_bits(knowledge, dfa, monitor, here, q) == expected
                    levels[way] += len(explore._Layers.search(knowledge, dfa, start, q).levels)
    assert levels["stop"] < levels["full"] / 2  # the early stop was taken, and pays
