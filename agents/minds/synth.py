"""The reactive-synthesis mind (issue 18): a robot executing its task's Mealy strategy on the
map, answering the environment's inputs it reads from its Obs each tick."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, cast

from tlswarm.agents.minds.base import MindKind, StepResult
from tlswarm.agents.minds.common import (
    REASON_OF,
    capped,
    cell_of,
    exact_robot_id,
    outcome_of,
    verdict_in,
)
from tlswarm.agents.synth.game import MOVE_NAMES
from tlswarm.agents.synth.runtime import Play, moved, play_for
from tlswarm.core.grid import Cell
from tlswarm.core.scenario import Scenario
from tlswarm.wire.messages import Action, Cmd, Mode, Obs, Outcome, Share, Status

UNREALIZABLE = "unrealizable: the environment has a counter-strategy; moving as if it helped"
OFF_MACHINE = "a move did not complete; playing the winning region's positional strategy"
LOST = "knocked out of the winning region; moving as if the environment helped"


@dataclass(frozen=True, eq=False)
class SynthState:
    """What the robot carries between ticks.

    ``machine``: the Mealy state (-1 once the robot is off the machine's path: a move that did
    not complete, or an unrealizable task). ``dfa_state`` is None before the first Obs.
    ``letter``: the input letter answered last tick and ``expect`` the cell its move leads to;
    the step's DFA letter is that input with the labels of the cell the next Obs shows.
    """

    machine: int = 0
    dfa_state: int | None = None
    letter: int | None = None
    expect: Cell | None = None
    outcome: Outcome = "running"
    reason: str = ""


@dataclass(frozen=True, eq=False)
class SynthMind:
    """A robot with its task's solved game (``agents.synth.runtime.Play``).

    Turn order is the game's (docs/synth.md): at tick k the sim has fixed the inputs i_k
    (``Obs.inputs``); the robot answers with the Mealy move; the letter read is i_k with the
    labels of the cell entered (staying re-reads the cell). Acceptance decides the task
    (satisfied, done); a bad prefix too (unsatisfiable, done).
    """

    kind: ClassVar[MindKind] = "synth"
    transposable: ClassVar[bool] = False

    robot: int
    task: str
    play: Play

    def __post_init__(self) -> None:
        object.__setattr__(self, "robot", exact_robot_id(self.robot))

    @classmethod
    def build(cls, scenario: Scenario, robot: int) -> SynthMind:
        task = scenario.task_of(robot)
        assert task is not None  # the scenario's [synth] check made sure
        return cls(robot=robot, task=task, play=play_for(scenario))

    def initial(self) -> SynthState:
        realizable = self.play.result.realizable
        return SynthState(
            machine=0 if realizable else -1, reason="" if realizable else UNREALIZABLE
        )

    def step(self, state: SynthState, obs: Obs, inbox: tuple[Share, ...]) -> StepResult[SynthState]:
        return step(self, state, obs)


def step(mind: SynthMind, state: SynthState, obs: Obs) -> StepResult[SynthState]:
    """One tick (pure): finish last tick's step with the cell entered, then answer this tick's
    inputs."""
    play = mind.play
    spec = play.spec
    dfa = spec.dfa
    cell = cell_of(obs)
    letter = spec.input_of(getattr(obs, "inputs", ()))
    q = dfa.initial if state.dfa_state is None else state.dfa_state
    machine, reason = state.machine, state.reason
    if state.letter is not None:
        out = spec.output_of(play.ts.labels(play.state(cell)))
        q = int(dfa.delta[q, int(spec.in_letter[state.letter] | spec.out_letter[out])])
        if cell != state.expect and machine >= 0:
            machine, reason = -1, OFF_MACHINE
    verdict = verdict_in(q, dfa.accepting, dfa.rejecting)
    outcome = state.outcome
    if outcome == "running" and (decided := outcome_of(verdict)) is not None:
        outcome, reason = decided, REASON_OF[verdict]
    code = 0
    mode: Mode = "idle"
    if outcome == "running":
        mode = "plan"
        if machine >= 0:
            mealy = play.result.mealy
            assert mealy is not None
            machine, _, move = mealy.step(machine, letter)
            code = int(move or 0)
        else:
            won = play.positional(cell, q, letter) if play.result.realizable else None
            if won is None:
                code = play.hopeful(cell, q, letter)
                if play.result.realizable:
                    reason = LOST
            else:
                code = won
    nxt = moved(cell, code)
    new = SynthState(
        machine=machine,
        dfa_state=q,
        letter=letter,
        expect=nxt,
        outcome=outcome,
        reason=reason,
    )
    tick, robot = obs.tick, mind.robot
    action = cast(Action, MOVE_NAMES[code])
    cmd = Cmd.trusted(tick=tick, robot=robot, action=action, done=outcome != "running")
    share = Share.trusted(tick=tick, robot=robot)
    status = Status.trusted(
        tick=tick,
        robot=robot,
        dfa_state=q,
        verdict=verdict,
        outcome=outcome,
        mode=mode,
        plan=capped((cell, nxt) if nxt != cell else (cell,)),
        frontier=None,
        reason=reason,
    )
    return new, cmd, share, status
