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
    # The decision being followed: the remaining path from the current cell, its mode and
    # target frontier. Reused while nothing new is learnt (see ``step``).
    plan: tuple[Cell, ...] = ()
    mode: str = "idle"
    frontier: Cell | None = None


# Status messages carry at most this many cells of the current plan: the full path can be
# hundreds of cells, re-sent every tick by every robot.
STATUS_PLAN_CELLS = 64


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
    state_before = state
    knowledge = state.knowledge
    learnt = False
    # Heard knowledge first, in robot-id order, then own readings: what a robot senses itself
    # this tick overrides what it was told (its own sensor is the freshest source).
    for readings in [*(s.cells for s in sorted(inbox, key=lambda s: s.robot)), obs.readings]:
        if _news(knowledge, readings):
            knowledge = knowledge.update(readings)
            learnt = True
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
        elif not learnt and (kept := _follow(state, cell)) is not None:
            # Nothing new since the last decision and the robot is on its path: the rest of a
            # shortest path is a shortest path, so deciding again would only cost time.
            plan, mode, frontier = list(kept), state.mode, state.frontier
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

    state = replace(state, plan=tuple(plan), mode=mode, frontier=frontier)
    action = "stay"
    if state.outcome == "running" and len(plan) > 1:
        nxt = plan[1]
        action = _ACTION_OF.get((nxt[0] - cell[0], nxt[1] - cell[1]), "stay")
    done = state.outcome != "running"
    cmd = Cmd(tick=obs.tick, robot=mind.robot, action=action, done=done)
    # Tell neighbours only what the own sensor revealed that was not known before this tick:
    # re-sending a known map every tick costs every neighbour a decode, for nothing.
    told = tuple(r for r in obs.readings if _news(state_before.knowledge, (r,)))
    share = Share(tick=obs.tick, robot=mind.robot, cells=told)
    status = Status(
        tick=obs.tick,
        robot=mind.robot,
        dfa_state=q,
        verdict=verdict,
        outcome=state.outcome,
        mode=mode,
        plan=tuple(plan[:STATUS_PLAN_CELLS]),
        frontier=frontier,
        reason=state.reason,
    )
    return state, cmd, share, status


def _news(knowledge: Knowledge, readings) -> bool:
    """Whether any reading tells something the knowledge does not already hold."""
    known, free, labels = knowledge.known, knowledge.free, knowledge.labels
    for r in readings:
        c = (int(r.cell[0]), int(r.cell[1]))
        if not known[c] or free[c] != r.free or (r.free and labels[c] != frozenset(r.labels)):
            return True
    return False


def _follow(state: RobotState, cell: Cell) -> tuple[Cell, ...] | None:
    """The current plan seen from ``cell``: advanced one step, kept (blocked, slipped), or None.

    A frontier plan that has arrived is not kept: the robot must decide where to go next.
    """
    plan = state.plan
    if state.mode not in ("plan", "frontier") or not plan:
        return None
    if len(plan) > 1 and cell == plan[1]:
        plan = plan[1:]
    elif cell != plan[0]:
        return None
    if len(plan) == 1:
        return None
    return plan
