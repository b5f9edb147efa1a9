"""Reactive synthesis in the world (issue 18 part 3): the robot's Mealy strategy against door,
schedule and adversary inputs, minds and real pymunk stepped in lockstep (the harness).

Oracles are independent of the mind: the DFA is run here on the word the world shows (the
inputs of Obs(k) with the labels of the cell of Obs(k+1)), the adversary's letters are walked
on the counter-strategy beside the trace, door inputs are compared with Obs.doors, schedules
with the seeded draws."""

from __future__ import annotations

import itertools
import re
from pathlib import Path

import numpy as np
import pytest

from tlswarm.agents.scenario import parse_scenario
from tlswarm.agents.synth.game import MOVE_NAMES
from tlswarm.agents.synth.runtime import move_code, play_for
from tlswarm.coordinator import harness
from tlswarm.core.grid import MOVES
from tlswarm.sim.inputs import schedule_draws

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
REALIZABLE = (EXAMPLES / "synth.toml").read_text()
ADVERSARY = (EXAMPLES / "synth_adversary.toml").read_text()

DOOR = """
[run]
seed = {seed}
max_ticks = 80

[world]
map = \"\"\"
#########
#g..a..h#
#.##.##.#
#.......#
#########
\"\"\"
known = "all"

[labels]
g = "g"
a = "a"
h = "h"

[doors.d]
cells = [[2, 4]]
open_rate = 8.0
close_rate = 8.0
open = {open}

[[robot]]
start = [3, 4]
task = "F (a & ((open & F g) | (!open & F h)))"

[synth]
inputs = ["open"]

[synth.source]
open = {{ door = "d" }}
"""


def _word(trace, spec):
    """(input letter, output letter) of every step the trace completed: Obs(k)'s inputs with
    the labels of Obs(k+1)'s cell (the cell entered by Cmd(k))."""
    out = []
    for k in range(len(trace.cmds)):
        if k + 1 >= len(trace.obs) or not trace.obs[k + 1]:
            break
        here, nxt = trace.obs[k][0], trace.obs[k + 1][0]
        out.append((spec.input_of(here.inputs), nxt.cell))
    return out


def _accepts_at(scenario, trace):
    """The step at which the DFA, run here on the world's word, accepts (None: never)."""
    play = play_for(scenario)
    spec, dfa = play.spec, play.spec.dfa
    q = dfa.initial
    for k, (i, cell) in enumerate(_word(trace, spec)):
        labels = scenario.grid.labels_at(cell)
        q = int(dfa.delta[q, spec.in_letter[i] | spec.out_letter[spec.output_of(labels)]])
        if q in dfa.accepting:
            return k
    return None


def _with(text: str, **changes: str) -> str:
    for key, value in changes.items():
        text = re.sub(rf"^{key} = .*$", f"{key} = {value}", text, count=1, flags=re.M)
    return text


@pytest.mark.parametrize("seed", range(8))
@pytest.mark.parametrize(
    "rates",
    [
        "0.3, disappear = 0.3",
        "0.0, disappear = 0.0",
        "1.0, disappear = 1.0",
        "0.9, disappear = 0.05",
    ],
)
def test_the_realizable_task_is_satisfied_against_every_schedule(seed, rates):
    text = _with(REALIZABLE, seed=str(seed))
    text = re.sub(r"appear = [0-9.]+, disappear = [0-9.]+", f"appear = {rates}", text)
    scenario = parse_scenario(text)
    trace = harness.run(scenario)
    assert trace.outcomes == {0: "satisfied"}
    play = play_for(scenario)
    k = _accepts_at(scenario, trace)
    assert k is not None and k < play.result.mealy.steps  # within the strategy's bound
    # The inputs are the seeded schedule's, tick by tick.
    drawn = schedule_draws(scenario.synth, scenario.seed, len(trace.obs))["r"]
    seen = np.array([("r" in obs[0].inputs) for obs in trace.obs if obs])
    assert np.array_equal(seen, drawn[: seen.size])
    # Every command is the Mealy machine's answer to the inputs seen.
    m = 0
    for obs, cmds in zip(trace.obs, trace.cmds, strict=False):
        if not cmds:
            break
        m, _, move = play.result.mealy.step(m, play.spec.input_of(obs[0].inputs))
        assert cmds[0].action == MOVE_NAMES[move]


def test_the_schedule_changes_the_robot_s_answer():
    # Both branches happen over a few seeds: the strategy reacts to the input it reads.
    ends = set()
    for seed in range(12):
        trace = harness.run(parse_scenario(_with(REALIZABLE, seed=str(seed))))
        ends.add(trace.obs[-1][0].cell if trace.obs[-1] else None)
    assert {(1, 1), (1, 7)} <= ends


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("open_", ["true", "false"])
def test_door_inputs_are_the_door_and_the_robot_never_walks_into_it_closed(seed, open_):
    scenario = parse_scenario(DOOR.format(seed=seed, open=open_))
    trace = harness.run(scenario)
    assert trace.outcomes == {0: "satisfied"}
    assert _accepts_at(scenario, trace) is not None
    door = (2, 4)
    for obs, cmds in zip(trace.obs, trace.cmds, strict=False):
        o = obs[0]
        assert ("open" in o.inputs) == o.doors[0].open
        if cmds and cmds[0].action in MOVES and not o.doors[0].open:
            dr, dc = MOVES[cmds[0].action]
            assert (o.cell[0] + dr, o.cell[1] + dc) != door


def test_the_adversary_plays_the_counter_strategy_and_the_robot_never_wins():
    scenario = parse_scenario(_with(ADVERSARY, max_ticks="60"))
    play = play_for(scenario)
    counter, tc = play.result.counter, play.result.tc
    assert counter is not None and tc is not None
    trace = harness.run(scenario)
    assert trace.outcomes == {0: "running"} and trace.ticks == 60
    assert _accepts_at(scenario, trace) is None
    walk_counter(scenario, [o[0] for o in trace.obs if o])


def walk_counter(scenario, obs) -> None:
    """The Obs sequence is a play of the counter-strategy and a run of Tc: each tick's inputs
    are the Moore state's letter; the robot's move (its cell change) leads to the next state
    along an edge of Tc whose read output is the labels of the cell entered."""
    play = play_for(scenario)
    counter, tc, spec = play.result.counter, play.result.tc, play.spec
    m = 0
    for here, nxt in itertools.pairwise(obs):
        assert spec.input_of(here.inputs) == int(counter.letter[m]) == int(tc.label[m])
        code = move_code(here.cell, nxt.cell)
        assert code >= 0
        edges = range(int(tc.indptr[m]), int(tc.indptr[m + 1]))
        (k,) = [k for k in edges if int(tc.answer[k]) == code]
        assert int(tc.read[k]) == spec.output_of(scenario.grid.labels_at(nxt.cell))
        assert int(counter.next[m, code]) == int(tc.to[k])
        m = int(tc.to[k])
    assert spec.input_of(obs[-1].inputs) == int(counter.letter[m])
