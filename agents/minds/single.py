"""The robot's pure step function: (state, obs, inbox) -> (state, cmd, share, status)."""

from __future__ import annotations

import operator
from dataclasses import dataclass

import numpy as np

from tlswarm.agents.logic.dfa import DFA
from tlswarm.agents.logic.monitor import Monitor
from tlswarm.agents.logic.translate import to_dfa
from tlswarm.agents.planning.explore import Knowledge, decide
from tlswarm.core.grid import MOVES, Cell, Grid
from tlswarm.wire.messages import Cmd, Obs, Reading, Share, Status

_ACTION_OF: dict[Cell, str] = {offset: move for move, offset in MOVES.items()}


@dataclass(frozen=True, eq=False)
class Mind:
    """What a robot is given at launch and never changes: its id, task automaton and monitor."""

    robot: int
    task: str
    dfa: DFA
    monitor: Monitor

    def __post_init__(self) -> None:
        # The robot's messages are built unchecked from this id (see ``step``): an exact int.
        if isinstance(self.robot, bool):
            raise TypeError(f"robot id must be an integer, not {self.robot!r}")
        object.__setattr__(self, "robot", int(operator.index(self.robot)))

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
    before = state.knowledge
    knowledge = before
    learnt = False
    # Heard knowledge first, in robot-id order, then own readings: what a robot senses itself
    # this tick overrides what it was told (its own sensor is the freshest source).
    if inbox:
        for heard in sorted(inbox, key=_robot_of):
            if heard.cells and _news(knowledge, heard.cells):
                knowledge = knowledge.update(heard.cells)
                learnt = True
    # Tell neighbours only what the own sensor revealed that was not known before this tick:
    # re-sending a known map every tick costs every neighbour a decode, for nothing.
    told = _new_readings(before, obs.readings)
    # Against the knowledge before this tick the own news are exactly ``told``; only when a
    # share taught something first must they be checked again.
    if told if knowledge is before else _news(knowledge, obs.readings):
        knowledge = knowledge.update(obs.readings)
        learnt = True
    cell = (int(obs.cell[0]), int(obs.cell[1]))

    q = state.dfa_state
    if q is None or cell != state.cell:
        labels = knowledge.labels[cell] if knowledge.known[cell] else frozenset()
        q = mind.dfa.step(mind.dfa.initial if q is None else q, mind.dfa.letter(labels))

    verdict = str(mind.monitor.verdict[q])
    outcome, reason, decided_tick = state.outcome, state.reason, state.decided_tick
    plan: tuple[Cell, ...] = (cell,)
    frontier: Cell | None = None
    mode = "idle"
    if outcome == "running":
        if verdict == "good":
            outcome, reason, decided_tick = "satisfied", "task satisfied", obs.tick
        elif verdict == "bad":
            outcome, reason = "unsatisfiable", "the word so far is a bad prefix"
            decided_tick = obs.tick
        elif not learnt and (kept := _follow(state, cell)) is not None:
            # Nothing new since the last decision and the robot is on its path: the rest of a
            # shortest path is a shortest path, so deciding again would only cost time.
            plan, mode, frontier = kept, state.mode, state.frontier
        else:
            decision = decide(knowledge, mind.dfa, mind.monitor, cell, q)
            if decision.mode in ("plan", "frontier"):
                mode = decision.mode
                # Exact int pairs once per decision: the messages below are built unchecked.
                plan = tuple((int(c[0]), int(c[1])) for c in decision.path)
                f = decision.frontier
                frontier = None if f is None else (int(f[0]), int(f[1]))
            elif decision.mode == "unsatisfiable":
                outcome = "unsatisfiable"
                reason = decision.reason or "unsatisfiable in this world"
                decided_tick = obs.tick
            elif decision.mode == "satisfied":  # pragma: no cover - verdict good handled above
                outcome, decided_tick = "satisfied", obs.tick

    state = RobotState(
        knowledge=knowledge,
        cell=cell,
        dfa_state=q,
        outcome=outcome,
        reason=reason,
        decided_tick=decided_tick,
        plan=plan,
        mode=mode,
        frontier=frontier,
    )
    action = "stay"
    if outcome == "running" and len(plan) > 1:
        nxt = plan[1]
        action = _ACTION_OF.get((nxt[0] - cell[0], nxt[1] - cell[1]), "stay")
    # The messages are built with the trusted constructor: every value is of its wire shape
    # already (obs and shares were checked when decoded or built, cells and the DFA state are
    # exact ints, the strings come from fixed sets), and checking a 64-cell plan every tick
    # was a third of the step. tests/wire/test_messages_trusted.py checks these against the
    # checked constructor on real runs.
    tick, robot = obs.tick, mind.robot
    cmd = Cmd.trusted(tick=tick, robot=robot, action=action, done=outcome != "running")
    share = Share.trusted(tick=tick, robot=robot, cells=told)
    status = Status.trusted(
        tick=tick,
        robot=robot,
        dfa_state=q,
        verdict=verdict,
        outcome=outcome,
        mode=mode,
        plan=plan if len(plan) <= STATUS_PLAN_CELLS else plan[:STATUS_PLAN_CELLS],
        frontier=frontier,
        reason=reason,
    )
    return state, cmd, share, status


def _robot_of(share: Share) -> int:
    return share.robot


def _is_news(known, free, labels, r) -> bool:
    # ndarray.item returns a Python scalar: several times cheaper than indexing, per cell.
    c = r.cell
    return not known(c) or free(c) != r.free or (r.free and labels(c) != frozenset(r.labels))


def _news(knowledge: Knowledge, readings) -> bool:
    """Whether any reading tells something the knowledge does not already hold."""
    known, free, labels = knowledge.known.item, knowledge.free.item, knowledge.labels.item
    return any(_is_news(known, free, labels, r) for r in readings)


def _new_readings(knowledge: Knowledge, readings) -> tuple[Reading, ...]:
    """The readings that tell something the knowledge does not already hold, in order."""
    if not readings:
        return ()
    known, free, labels = knowledge.known.item, knowledge.free.item, knowledge.labels.item
    # _is_news written out: this runs on every reading of every tick.
    new = [
        r
        for r in readings
        if not known(c := r.cell)
        or free(c) != r.free
        or (r.free and labels(c) != frozenset(r.labels))
    ]
    return tuple(new) if new else ()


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
