"""The robot's pure step function: (state, obs, inbox) -> (state, cmd, share, status)."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from agents.logic.dfa import DFA
from agents.logic.monitor import Monitor
from agents.logic.translate import to_dfa
from agents.planning.explore import Knowledge, decide
from agents.planning.grid import MOVES, Cell, Grid
from wire.messages import Cmd, Obs, Share, Status

_ACTION_OF: dict[Cell, str] = {offset: move for move, offset in MOVES.items()}


@dataclass(frozen=True, eq=False)
class Mind:
    """What a robot is given at launch and never changes: its id, task automaton and monitor."""

    robot: int
    task: str
    dfa: DFA
    monitor: Monitor

    @staticmethod
    def for_task(robot: int, task: str) -> Mind:
        dfa = to_dfa(task)
        return Mind(robot=robot, task=task, dfa=dfa, monitor=Monitor.of(dfa))


@dataclass(frozen=True, eq=False)
class RobotState:
    """What a robot has learnt so far. ``dfa_state`` is None before the first observation."""

    knowledge: Knowledge
    cell: Cell | None = None
    dfa_state: int | None = None
    outcome: str = "running"
    reason: str = ""
    decided_tick: int | None = None


def initial_state(shape: tuple[int, int], belief: Grid | None, known: np.ndarray) -> RobotState:
    """Knowledge before sensing: the believed map on the ``known`` cells (nothing for "start")."""
    if belief is None or not known.any():
        return RobotState(knowledge=Knowledge.blank(shape))
    return RobotState(knowledge=Knowledge.from_grid(belief, known))


def step(
    mind: Mind, state: RobotState, obs: Obs, inbox: tuple[Share, ...]
) -> tuple[RobotState, Cmd, Share, Status]:
    """One tick of a robot. Pure: the same inputs give the same outputs, on any machine.

    The robot's word is the sequence of labels of the cells it *enters* (its start cell
    first): staying in a cell, blocked or not, adds no letter, as in the transition system.
    """
    knowledge = state.knowledge
    # Heard knowledge first, in robot-id order, then own readings: what a robot senses itself
    # this tick overrides what it was told (its own sensor is the freshest source).
    for share in sorted(inbox, key=lambda s: s.robot):
        knowledge = knowledge.update(share.cells)
    knowledge = knowledge.update(obs.readings)
    cell = (int(obs.cell[0]), int(obs.cell[1]))

    q = state.dfa_state
    if q is None or cell != state.cell:
        labels = knowledge.labels[cell] if knowledge.known[cell] else frozenset()
        q = mind.dfa.step(mind.dfa.initial if q is None else q, mind.dfa.letter(labels))
    state = replace(state, knowledge=knowledge, cell=cell, dfa_state=q)

    verdict = str(mind.monitor.verdict[q])
    plan: list[Cell] = [cell]
    frontier: Cell | None = None
    mode = "idle"
    if state.outcome == "running":
        if verdict == "good":
            state = replace(
                state, outcome="satisfied", reason="task satisfied", decided_tick=obs.tick
            )
        elif verdict == "bad":
            state = replace(
                state,
                outcome="unsatisfiable",
                reason="the word so far is a bad prefix",
                decided_tick=obs.tick,
            )
        else:
            decision = decide(knowledge, mind.dfa, mind.monitor, cell, q)
            if decision.mode in ("plan", "frontier"):
                mode = decision.mode
                plan = [tuple(c) for c in decision.path]
                frontier = decision.frontier
            elif decision.mode == "unsatisfiable":
                state = replace(
                    state,
                    outcome="unsatisfiable",
                    reason=decision.reason or "unsatisfiable in this world",
                    decided_tick=obs.tick,
                )
            elif decision.mode == "satisfied":  # pragma: no cover - verdict good handled above
                state = replace(state, outcome="satisfied", decided_tick=obs.tick)

    action = "stay"
    if state.outcome == "running" and len(plan) > 1:
        nxt = plan[1]
        action = _ACTION_OF.get((nxt[0] - cell[0], nxt[1] - cell[1]), "stay")
    done = state.outcome != "running"
    cmd = Cmd(tick=obs.tick, robot=mind.robot, action=action, done=done)
    share = Share(tick=obs.tick, robot=mind.robot, cells=tuple(obs.readings))
    status = Status(
        tick=obs.tick,
        robot=mind.robot,
        dfa_state=q,
        verdict=verdict,
        outcome=state.outcome,
        mode=mode,
        plan=tuple(plan),
        frontier=frontier,
        reason=state.reason,
    )
    return state, cmd, share, status
