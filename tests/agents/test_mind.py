"""The robot's pure step against the real pymunk world in one process (no bus)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from agents.mind import Mind, initial_state, step
from agents.offline import run_offline
from wire.codec import encode
from wire.messages import Obs, Reading
from wire.scenario import load_scenario, parse_scenario

DATA = Path(__file__).resolve().parents[1] / "data"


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
    mind = Mind.for_task(0, "X b")
    state = initial_state(scenario.grid.shape, scenario.belief, scenario.known)
    obs = Obs(
        tick=0,
        robot=0,
        pose=(1.5, 1.5, 0.0),
        cell=(1, 3),
        readings=(Reading(cell=(1, 3), free=True, labels=("b",)),),
    )
    state, cmd, _, status = step(mind, state, obs, ())
    q_after_start = status.dfa_state
    state, cmd, _, status = step(
        mind, state, Obs(tick=1, robot=0, pose=(1.5, 1.5, 0.0), cell=(1, 3)), ()
    )
    assert status.dfa_state == q_after_start  # no new letter while standing still
    assert np.all(state.knowledge.known[1, 3])
