"""The single-robot mind (chapter 4): its own task's DFA, frontier exploration, plan reuse."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, cast

from tlswarm.agents.logic.dfa import DFA
from tlswarm.agents.logic.monitor import Monitor
from tlswarm.agents.logic.translate import to_dfa
from tlswarm.agents.minds.base import MindKind, StepResult
from tlswarm.agents.minds.common import (
    REASON_OF,
    action_towards,
    capped,
    cell_of,
    exact_robot_id,
    merge,
    outcome_of,
    start_knowledge,
)
from tlswarm.agents.planning.explore import Knowledge, decide
from tlswarm.core.errors import TlswarmError
from tlswarm.core.grid import Cell
from tlswarm.core.scenario import Scenario
from tlswarm.wire.messages import Action, Cmd, Mode, Obs, Outcome, Share, Status, Verdict

_DFAS: dict[str, DFA] = {}
_DFAS_LIMIT = 256
"""Task text -> its DFA (immutable), for a process that builds many minds: the robots' fork
server translates each task once before it forks (agents/forkserver.py), the harness too. A
robot process holds one task, so the memo stays one entry there."""


@dataclass(frozen=True, eq=False)
class RobotState:
    """What a robot has learnt so far. ``dfa_state`` is None before the first observation."""

    knowledge: Knowledge
    cell: Cell | None = None
    dfa_state: int | None = None
    outcome: Outcome = "running"
    reason: str = ""
    decided_tick: int | None = None
    # The decision being followed: the remaining path from the current cell, its mode and
    # target frontier. Reused while nothing new is learnt (see ``step``).
    plan: tuple[Cell, ...] = ()
    mode: Mode = "idle"
    frontier: Cell | None = None


@dataclass(frozen=True, eq=False)
class SingleMind:
    """What a robot is given at launch and never changes: its id, task automaton and monitor,
    and the map it knows before sensing."""

    kind: ClassVar[MindKind] = "single"
    transposable: ClassVar[bool] = True

    robot: int
    task: str
    dfa: DFA
    monitor: Monitor
    start: Knowledge

    def __post_init__(self) -> None:
        # The robot's messages are built unchecked from this id (see ``step``): an exact int.
        object.__setattr__(self, "robot", exact_robot_id(self.robot))

    @staticmethod
    def for_task(robot: int, task: str, start: Knowledge) -> SingleMind:
        """The mind of ``task`` (an scLTL formula) starting from the map ``start``."""
        dfa = _DFAS.get(task)
        if dfa is None:
            if len(_DFAS) >= _DFAS_LIMIT:
                _DFAS.clear()  # a bound for processes that try many tasks (tests, sweeps)
            dfa = _DFAS[task] = to_dfa(task)
        return SingleMind(robot=robot, task=task, dfa=dfa, monitor=Monitor.of(dfa), start=start)

    @classmethod
    def build(cls, scenario: Scenario, robot: int, *, task: str | None = None) -> SingleMind:
        """Robot ``robot``'s mind; ``task`` replaces the scenario's task formula for it."""
        task = scenario.task_of(robot) if task is None else task
        if task is None:
            raise TlswarmError(f"robot {robot} has no task", where=scenario.source)
        return cls.for_task(robot, task, start_knowledge(scenario))

    def initial(self) -> RobotState:
        return RobotState(knowledge=self.start)

    def step(self, state: RobotState, obs: Obs, inbox: tuple[Share, ...]) -> StepResult[RobotState]:
        return step(self, state, obs, inbox)


def step(
    mind: SingleMind, state: RobotState, obs: Obs, inbox: tuple[Share, ...]
) -> StepResult[RobotState]:
    """One tick of a robot. Pure: the same inputs give the same outputs, on any machine.

    The robot's word is the sequence of labels of the cells it *enters* (its start cell
    first): staying in a cell, blocked or not, adds no letter, as in the transition system.
    The robot tells its neighbours only what its own sensor revealed that was not known before
    this tick: re-sending a known map every tick costs every neighbour a decode, for nothing.
    """
    merged = merge(state.knowledge, inbox, obs.readings)
    knowledge = merged.knowledge
    cell = cell_of(obs)
    q = state.dfa_state
    if q is None or cell != state.cell:
        labels = knowledge.labels[cell] if knowledge.known[cell] else frozenset()
        q = mind.dfa.step(mind.dfa.initial if q is None else q, mind.dfa.letter(labels))
    verdict = cast(Verdict, str(mind.monitor.verdict[q]))
    state = _decide(mind, state, knowledge, cell, q, verdict, obs.tick, merged.learnt)
    outcome, plan = state.outcome, state.plan
    action: Action = "stay"
    if outcome == "running" and len(plan) > 1:
        action = action_towards(cell, plan[1])
    # The messages are built with the trusted constructor: every value is of its wire shape
    # already (obs and shares were checked when decoded or built, cells and the DFA state are
    # exact ints, the strings come from fixed sets), and checking a 64-cell plan every tick
    # was a third of the step. tests/wire/test_messages_trusted.py checks these against the
    # checked constructor on real runs.
    tick, robot = obs.tick, mind.robot
    cmd = Cmd.trusted(tick=tick, robot=robot, action=action, done=outcome != "running")
    share = Share.trusted(tick=tick, robot=robot, cells=merged.told)
    status = Status.trusted(
        tick=tick,
        robot=robot,
        dfa_state=q,
        verdict=verdict,
        outcome=outcome,
        mode=state.mode,
        plan=capped(plan),
        frontier=state.frontier,
        reason=state.reason,
    )
    return state, cmd, share, status


def _decide(
    mind: SingleMind,
    state: RobotState,
    knowledge: Knowledge,
    cell: Cell,
    q: int,
    verdict: Verdict,
    tick: int,
    learnt: bool,
) -> RobotState:
    """The state after this tick's decision: an outcome the verdict decides, the plan kept,
    or a new decision (plan, frontier, or unsatisfiable in this world)."""
    outcome, reason, decided_tick = state.outcome, state.reason, state.decided_tick
    plan: tuple[Cell, ...] = (cell,)
    frontier: Cell | None = None
    mode: Mode = "idle"
    if outcome == "running":
        if (decided := outcome_of(verdict)) is not None:
            outcome, reason, decided_tick = decided, REASON_OF[verdict], tick
        elif not learnt and (kept := _follow(state, cell)) is not None:
            # Nothing new since the last decision and the robot is on its path: the rest of a
            # shortest path is a shortest path, so deciding again would only cost time.
            plan, mode, frontier = kept, state.mode, state.frontier
        else:
            decision = decide(knowledge, mind.dfa, mind.monitor, cell, q)
            if decision.mode in ("plan", "frontier"):
                mode = decision.mode
                # Exact int pairs once per decision: the messages are built unchecked.
                plan = tuple((int(c[0]), int(c[1])) for c in decision.path)
                f = decision.frontier
                frontier = None if f is None else (int(f[0]), int(f[1]))
            elif decision.mode == "unsatisfiable":
                outcome = "unsatisfiable"
                reason = decision.reason or "unsatisfiable in this world"
                decided_tick = tick
            elif decision.mode == "satisfied":  # pragma: no cover - verdict good handled above
                outcome, decided_tick = "satisfied", tick
    return RobotState(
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
