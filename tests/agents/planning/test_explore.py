"""The single-robot explorer, simulated tick by tick on random worlds: sound always, complete on
insertion-closed tasks, and the documented counterexample outside that class."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from tests.agents.planning.test_product import random_grid, random_text
from tlswarm.agents.logic.dfa import DFA
from tlswarm.agents.logic.monitor import Monitor
from tlswarm.agents.logic.translate import to_dfa
from tlswarm.agents.planning.explore import Decision, ExploreError, Knowledge, decide
from tlswarm.agents.planning.product import plan, plan_from
from tlswarm.agents.planning.transition_system import TransitionSystem
from tlswarm.core.grid import Grid


def sense(world: Grid, cell, radius: int):
    """Exact readings of every cell within Chebyshev distance ``radius`` (no line of sight)."""
    r0, c0 = cell
    out = []
    for r in range(max(0, r0 - radius), min(world.rows, r0 + radius + 1)):
        for c in range(max(0, c0 - radius), min(world.cols, c0 + radius + 1)):
            out.append(((r, c), world.is_free((r, c)), world.labels_at((r, c))))
    return out


def simulate(world: Grid, dfa: DFA, start, radius: int = 1, max_ticks: int | None = None):
    """Run the explorer discretely; returns (outcome, trail, final DFA state, decisions)."""
    monitor = Monitor.of(dfa)
    knowledge = Knowledge.blank(world.shape).update(sense(world, start, radius))
    cell = start
    q = dfa.step(dfa.initial, dfa.letter(world.labels_at(start)))
    trail = [start]
    decisions: list[Decision] = []
    limit = max_ticks or 4 * len(world.free_cells()) * dfa.num_states + 20
    for _ in range(limit):
        d = decide(knowledge, dfa, monitor, cell, q)
        decisions.append(d)
        assert d.path[0] == cell
        # Every path the explorer proposes runs through known cells, which are true cells.
        assert all(knowledge.known[c] and world.is_free(c) for c in d.path)
        assert all(abs(a[0] - b[0]) + abs(a[1] - b[1]) == 1 for a, b in itertools.pairwise(d.path))
        if d.mode in ("satisfied", "unsatisfiable"):
            return d.mode, trail, q, decisions
        assert len(d.path) >= 2, d  # with radius >= 1 the robot never stands on a frontier
        cell = d.path[1]
        q = dfa.step(q, dfa.letter(world.labels_at(cell)))
        trail.append(cell)
        knowledge = knowledge.update(sense(world, cell, radius))
    return "undecided", trail, q, decisions


def check_sound(world: Grid, dfa: DFA, outcome: str, trail, q: int) -> None:
    if outcome == "satisfied":
        assert dfa.accepts([world.labels_at(c) for c in trail])
    elif outcome == "unsatisfiable":
        # No continuation exists in the true world either, from where the robot stopped.
        assert not plan_from(TransitionSystem.from_grid(world), dfa, trail[-1], q).satisfiable


def insertion_closed_tasks(rng: np.random.Generator, count: int) -> list[DFA]:
    """Fixed tasks plus random ``F (positive)``: good prefixes closed under inserting letters."""
    fixed = [
        "F (a & F (b & F c))",
        "F a & F b & F c",
        "F (a & F b) | F (c & F a)",
        "true U (b & F a)",
        "F ((a | b) & F (c & F d))",
    ]
    texts = fixed + [f"F ({random_text(rng, 'abcd', 3, True)})" for _ in range(count)]
    return [to_dfa(t) for t in texts]


def arbitrary_tasks(rng: np.random.Generator, count: int) -> list[DFA]:
    fixed = ["(!a U c) | (!b U d)", "!a U b", "F (a & X b)", "(!c U a) & F c", "X X c"]
    out = [to_dfa(t) for t in fixed]
    while len(out) < len(fixed) + count:
        dfa = to_dfa(random_text(rng, "abcd", 3, False))
        if dfa.num_states > 1:  # skip tasks that are trivially true or false
            out.append(dfa)
    return out


# -- knowledge -------------------------------------------------------------------------------


def test_knowledge_update_frontier_and_transition_system() -> None:
    world = Grid.parse("#####\n#a..#\n#.#b#\n#####")
    k0 = Knowledge.blank(world.shape)
    k1 = k0.update(sense(world, (1, 1), 1))
    assert not k0.known.any()  # values are immutable: update returns a new one
    assert k1.known[0:3, 0:3].all() and not k1.known[:, 3:].any()
    assert k1.labels[1, 1] == frozenset({"a"})
    assert k1.frontier_cells() == [(1, 2), (2, 1)]  # they border the unknown (1, 3), (3, 1)
    ts = k1.transition_system()
    assert sorted(ts.key(i) for i in range(ts.num_states)) == [(1, 1), (1, 2), (2, 1)]
    full = Knowledge.from_grid(world)
    assert full.frontier_cells() == []
    k2 = k1.update([{"cell": [1, 3], "free": True, "labels": ["z"]}])
    assert k2.labels[1, 3] == frozenset({"z"}) and k2.free[1, 3]
    with pytest.raises(ExploreError, match="off the"):
        k1.update([((9, 9), True, ())])
    with pytest.raises(ExploreError, match="not a known free cell"):
        decide(k1, to_dfa("F b"), Monitor.of(to_dfa("F b")), (1, 3), 0)


def test_modes_on_a_small_world() -> None:
    world = Grid.parse("#######\n#a...b#\n#######")
    dfa = to_dfa("F (a & F b)")
    mon = Monitor.of(dfa)
    full = Knowledge.from_grid(world)
    q0 = dfa.step(dfa.initial, 0)
    d = decide(full, dfa, mon, (1, 3), q0)
    assert d.mode == "plan" and d.cost == 6 and d.path[-1] == (1, 5)
    part = Knowledge.blank(world.shape).update(sense(world, (1, 3), 1))
    d = decide(part, dfa, mon, (1, 3), q0)
    assert d.mode == "frontier" and d.frontier == (1, 2) and d.path == [(1, 3), (1, 2)]
    assert "unchanged" in d.reason
    good = next(iter(dfa.accepting))
    assert decide(part, dfa, mon, (1, 3), good).mode == "satisfied"
    bad_dfa = to_dfa("!a U b")
    bad = next(iter(bad_dfa.rejecting))
    assert decide(part, bad_dfa, Monitor.of(bad_dfa), (1, 3), bad).mode == "unsatisfiable"
    # Known everywhere, no way to a 'c': unsatisfiable in this world.
    c_dfa = to_dfa("F c")
    d = decide(full, c_dfa, Monitor.of(c_dfa), (1, 3), 0)
    assert d.mode == "unsatisfiable" and "unsatisfiable in this world" in d.reason


def test_frontiers_behind_a_bad_prefix_are_dropped() -> None:
    # !a U b: the only frontier lies behind an 'a', so nothing is left to explore.
    world = Grid.parse("######\n#.a..b\n######")
    dfa = to_dfa("!a U b")
    knowledge = Knowledge.blank(world.shape).update(sense(world, (1, 1), 2))
    d = decide(knowledge, dfa, Monitor.of(dfa), (1, 1), dfa.initial)
    assert d.mode == "unsatisfiable"
    assert not plan(TransitionSystem.from_grid(world), dfa, (1, 1)).satisfiable


# -- soundness and completeness on random worlds ---------------------------------------------


def test_complete_and_sound_on_insertion_closed_tasks() -> None:
    rng = np.random.default_rng(42)
    tasks = insertion_closed_tasks(rng, 15)
    outcomes = {"satisfied": 0, "unsatisfiable": 0}
    for trial in range(40):
        world = random_grid(rng, int(rng.integers(5, 11)), int(rng.integers(5, 11)), "abcd")
        cells = world.free_cells()
        if len(cells) < 2:
            continue
        start = cells[int(rng.integers(len(cells)))]
        dfa = tasks[trial % len(tasks)]
        radius = 1 + trial % 2
        outcome, trail, q, _ = simulate(world, dfa, start, radius)
        assert outcome != "undecided", (trial, world.torandom_text())
        check_sound(world, dfa, outcome, trail, q)
        full = plan(TransitionSystem.from_grid(world), dfa, start)
        # Complete: satisfied exactly when a full-knowledge planner can satisfy the task.
        assert (outcome == "satisfied") == full.satisfiable, (trial, world.torandom_text(), start)
        outcomes[outcome] += 1
    assert outcomes["satisfied"] >= 5 and outcomes["unsatisfiable"] >= 5, outcomes


def test_sound_on_arbitrary_tasks() -> None:
    rng = np.random.default_rng(7)
    tasks = arbitrary_tasks(rng, 20)
    decided = 0
    for trial in range(50):
        world = random_grid(rng, int(rng.integers(4, 10)), int(rng.integers(4, 10)), "abcd")
        cells = world.free_cells()
        if len(cells) < 2:
            continue
        start = cells[int(rng.integers(len(cells)))]
        dfa = tasks[trial % len(tasks)]
        outcome, trail, q, _ = simulate(world, dfa, start, 1 + trial % 2)
        check_sound(world, dfa, outcome, trail, q)
        if outcome == "satisfied":
            assert plan(TransitionSystem.from_grid(world), dfa, start).satisfiable
        decided += outcome != "undecided"
    assert decided >= 40


# -- the documented limits -------------------------------------------------------------------

TASK = "(!a U c) | (!b U d)"


def test_counterexample_no_online_explorer_is_complete_for_every_task() -> None:
    # Two worlds that look the same from the start within sensing radius 1 ('a' left, 'b'
    # right); each is satisfiable with full knowledge, but on opposite sides. Both moves off the
    # start change the DFA state irrevocably, so the robot must commit blind and one world loses.
    dfa = to_dfa(TASK)
    worlds = [Grid.parse("#.a.bc#"), Grid.parse("#da.b.#")]
    start = (0, 3)
    firsts = []
    outcomes = []
    for world in worlds:
        assert plan(TransitionSystem.from_grid(world), dfa, start).satisfiable
        outcome, trail, q, decisions = simulate(world, dfa, start, radius=1)
        check_sound(world, dfa, outcome, trail, q)
        firsts.append(decisions[0])
        outcomes.append(outcome)
    assert firsts[0] == firsts[1]  # same knowledge, same decision: a pure function
    assert sorted(outcomes) == ["satisfied", "unsatisfiable"]
    # An insertion-closed task on the same worlds is always found.
    easy = to_dfa("F c | F d")
    assert [simulate(w, easy, start)[0] for w in worlds] == ["satisfied", "satisfied"]


def test_frontiers_that_keep_the_dfa_state_come_first() -> None:
    # Stepping on 'a' (left, as cheap and earlier in cell order) would kill (!a U c) for good;
    # the explorer goes right, where the frontier keeps the DFA state, and finds c.
    world = Grid.parse("#.a...c#")
    dfa = to_dfa(TASK)
    outcome, trail, _, decisions = simulate(world, dfa, (0, 3), radius=1)
    assert decisions[0].frontier == (0, 4)
    assert outcome == "satisfied" and (0, 2) not in trail


def test_decide_is_cheap_on_a_30x30_map() -> None:
    import time

    rng = np.random.default_rng(1)
    world = random_grid(rng, 30, 30, "abcd")
    dfa = to_dfa("F (a & F (b & F (c & F d)))")
    start = world.free_cells()[0]
    knowledge = Knowledge.blank(world.shape).update(sense(world, start, 3))
    mon = Monitor.of(dfa)
    q = dfa.step(dfa.initial, dfa.letter(world.labels_at(start)))
    t0 = time.perf_counter()
    for _ in range(20):
        decide(knowledge, dfa, mon, start, q)
    assert (time.perf_counter() - t0) / 20 < 0.05  # well inside a 5 ms-per-tick budget x10
