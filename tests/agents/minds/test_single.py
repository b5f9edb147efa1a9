"""The robot's pure step against the real pymunk world in one process (no bus)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tlswarm.agents.minds.single import SingleMind
from tlswarm.agents.planning.explore import Knowledge
from tlswarm.agents.scenario import load_scenario, parse_scenario
from tlswarm.coordinator.harness import run as run_offline
from tlswarm.wire.codec import encode
from tlswarm.wire.messages import Obs, Reading

DATA = Path(__file__).resolve().parents[2] / "data"


def test_three_robots_satisfy_their_tasks() -> None:
    trace = run_offline(load_scenario(DATA / "three.toml"))
    assert trace.outcomes == {0: "satisfied", 1: "satisfied", 2: "satisfied"}
    # Every status of a satisfied robot is consistent: verdict good from then on.
    for statuses in trace.statuses:
        for s in statuses:
            if s.outcome == "satisfied":
                assert s.verdict == "good"


def test_offline_runs_are_byte_identical() -> None:
    scenario = load_scenario(DATA / "three.toml")
    a, b = run_offline(scenario), run_offline(scenario)
    for field in ("obs", "cmds", "statuses"):
        left = [encode(m) for tick in getattr(a, field) for m in tick]
        right = [encode(m) for tick in getattr(b, field) for m in tick]
        assert left == right


TRAP = '''[run]
name = "trap"
[world]
map = """
#######
#a.b..#
#######
"""
known = "all"
[[robot]]
start = [1, 5]
task = "!b U a"
'''


def test_unsatisfiable_in_this_world() -> None:
    # The only way to `a` passes `b`, which `!b U a` forbids: the robot must say so and stay.
    trace = run_offline(parse_scenario(TRAP))
    assert trace.outcomes == {0: "unsatisfiable"}
    assert trace.ticks == 1
    assert trace.cmds[-1][0].action == "stay" and trace.cmds[-1][0].done


def test_word_reads_entered_cells_only() -> None:
    # Staying in a labelled cell does not repeat its letter: `X a` at a start cell that is not
    # `a` needs a move into an `a` cell, never a stay.
    scenario = parse_scenario(
        TRAP.replace('task = "!b U a"', 'task = "a"').replace("start = [1, 5]", "start = [1, 1]")
    )
    mind = SingleMind.build(scenario, 0, task="X b")
    state = mind.initial()
    obs = Obs(
        tick=0,
        robot=0,
        pose=(1.5, 1.5, 0.0),
        cell=(1, 3),
        readings=(Reading(cell=(1, 3), free=True, labels=("b",)),),
    )
    state, _, _, status = mind.step(state, obs, ())
    q_after_start = status.dfa_state
    state, _cmd, _, status = mind.step(
        state, Obs(tick=1, robot=0, pose=(1.5, 1.5, 0.0), cell=(1, 3)), ()
    )
    assert status.dfa_state == q_after_start  # no new letter while standing still
    assert np.all(state.knowledge.known[1, 3])


# -- soundness and completeness of the robot's whole step (plan reuse included) -------------

TASKS_INSERTION_CLOSED = ["F a", "F a & F b", "F (a & F b)", "F a | F (b & F c)"]
TASKS_ANY = ["!b U a", "X X a", "(!a U b) | F c", "F a & !c U b"]


def _random_grid(rng: np.random.Generator):
    from tlswarm.core.grid import Grid

    rows, cols = int(rng.integers(4, 9)), int(rng.integers(4, 11))
    cells = rng.choice(list(".......#abc"), size=(rows, cols))
    cells[0, :] = cells[-1, :] = "#"
    cells[:, 0] = cells[:, -1] = "#"
    free = [(r, c) for r in range(rows) for c in range(cols) if cells[r, c] != "#"]
    if not free:
        return None, None
    start = free[int(rng.integers(len(free)))]
    return Grid.parse("\n".join("".join(row) for row in cells)), start


def _explore_discretely(grid, start, task: str, ticks: int = 400):
    """The mind against a discrete world: moves always succeed into free cells."""
    from tlswarm.core.grid import MOVES
    from tlswarm.sim.sensing import SensingSpec, Sensor

    sensor = Sensor(grid, SensingSpec(range=2))
    mind = SingleMind.for_task(0, task, Knowledge.blank(grid.shape))
    state = mind.initial()
    cell = start
    for tick in range(ticks):
        obs = Obs(tick=tick, robot=0, pose=(0.0, 0.0, 0.0), cell=cell, readings=sensor.exact(cell))
        state, cmd, _, status = mind.step(state, obs, ())
        if cmd.done:
            return status.outcome
        if cmd.action in MOVES:
            dr, dc = MOVES[cmd.action]
            nxt = (cell[0] + dr, cell[1] + dc)
            assert grid.is_free(nxt), "the robot planned into a wall it knew"
            cell = nxt
    return "undecided"


def _full_knowledge_satisfiable(grid, start, task: str) -> bool:
    from tlswarm.agents.logic.translate import to_dfa
    from tlswarm.agents.planning.product import plan
    from tlswarm.agents.planning.transition_system import TransitionSystem

    ts = TransitionSystem.from_grid(grid)
    return plan(ts, to_dfa(task), start).satisfiable


def test_sound_and_complete_on_random_maps() -> None:
    rng = np.random.default_rng(2026)
    checked = 0
    while checked < 40:
        grid, start = _random_grid(rng)
        if grid is None:
            continue
        checked += 1
        for task in TASKS_INSERTION_CLOSED:
            outcome = _explore_discretely(grid, start, task)
            expected = (
                "satisfied" if _full_knowledge_satisfiable(grid, start, task) else ("unsatisfiable")
            )
            assert outcome == expected, (grid.to_text(), start, task, outcome)
        for task in TASKS_ANY:
            outcome = _explore_discretely(grid, start, task)
            if outcome == "satisfied":  # sound: a satisfying path really exists
                assert _full_knowledge_satisfiable(grid, start, task)
            assert outcome != "undecided", (grid.to_text(), start, task)
