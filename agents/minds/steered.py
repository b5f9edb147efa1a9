"""Any mind in traffic: its wanted move goes through the traffic rule before it reaches the sim.

``Steered(inner)`` is a mind (``minds.base``) around another: the inner mind plans as if it
were alone; this wrapper turns its wanted move into the move the traffic rule allows
(``minds.traffic``), announces the robot's next cells and priority in its Share, and notes in
its Status why it waits or gives way. ``select.mind_for`` wraps every mind it builds, so the
single, team, noisy and DICE robots all move through the same rule.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, fields
from typing import Any, Generic, TypeVar

import numpy as np

from tlswarm.agents.minds.base import Mind, MindKind, StepResult
from tlswarm.agents.minds.common import cell_of
from tlswarm.agents.minds.traffic import (
    Announced,
    Want,
    decide,
    others_of,
    priority_of,
)
from tlswarm.core.grid import MOVES, Cell
from tlswarm.wire.messages import Cmd, Obs, Share, Status

S = TypeVar("S")

ASIDE_TICKS = 3
"""Ticks a robot that gave way into a side cell waits there (unless pushed again): the robot it
made room for needs that long to pass; going back at once locked doorways into loops."""


@dataclass(frozen=True, eq=False)
class Steering:
    """What the wrapper remembers between ticks: its announcement, and when the robot last
    made progress (its priority is the ticks since)."""

    announced: Announced = field(default_factory=Announced)
    since: int = 0
    cell: Cell | None = None
    dfa_state: int | None = None
    goal: Cell | None = None
    aside: int = 0  # ticks left to wait in the side cell it gave way into


@dataclass(frozen=True, eq=False)
class SteeredState(Generic[S]):
    """The inner mind's state and the wrapper's."""

    inner: S
    steering: Steering


@dataclass(frozen=True, eq=False)
class Steered(Generic[S]):
    """``inner`` moving through the traffic rule. ``team``: partners may share a meeting cell
    (the last cell of a team robot's path is where it means to meet)."""

    inner: Mind[S]
    team: bool = False
    # The free-cell map (row-major bool array, True = known free) of an inner state; by
    # default its ``knowledge.free`` (the single, team and noisy minds), else None and the
    # rule only knows this tick's readings.
    free_of: Callable[[Any], np.ndarray | None] | None = None

    @property
    def kind(self) -> MindKind:
        return self.inner.kind

    @property
    def transposable(self) -> bool:
        return self.inner.transposable

    @property
    def robot(self) -> int:
        return self.inner.robot

    def initial(self) -> SteeredState[S]:
        return SteeredState(inner=self.inner.initial(), steering=Steering())

    def step(
        self, state: SteeredState[S], obs: Obs, inbox: tuple[Share, ...]
    ) -> StepResult[SteeredState[S]]:
        inner, cmd, share, status = self.inner.step(state.inner, obs, inbox)
        free_map = (self.free_of or _knowledge_free)(inner)
        steering, cmd, share, status = steer(
            state.steering, obs, inbox, cmd, share, status, team=self.team, free_map=free_map
        )
        return SteeredState(inner=inner, steering=steering), cmd, share, status


def steer(
    st: Steering,
    obs: Obs,
    inbox: tuple[Share, ...],
    cmd: Cmd,
    share: Share,
    status: Status,
    *,
    team: bool = False,
    free_map: np.ndarray | None = None,
) -> tuple[Steering, Cmd, Share, Status]:
    """The inner mind's messages after the traffic rule (pure)."""
    cell = cell_of(obs)
    tick = obs.tick
    path = _wanted(cell, cmd, status)
    running = status.outcome == "running"
    since = st.since
    if (
        st.cell is None
        or status.dfa_state != st.dfa_state
        or (cell != st.cell and cell == st.goal)
        or not running
    ):
        since = tick
    # A robot that does not mean to move (decided, waiting at its goal, at a rally cell) has
    # the lowest priority: it gives way to any robot that wants its cell, and comes back.
    moving = len(path) > 1 or cmd.action == "serve"
    priority = priority_of(cmd.robot, tick - since if running and moving else None)
    plan = status.plan
    # A team robot arriving at (or waiting at) the end of its plan means to meet there.
    meet = (int(plan[-1][0]), int(plan[-1][1])) if team and 0 < len(plan) <= 2 else None
    if st.aside > 0 and cmd.action != "serve":
        path = (cell,)  # let the robot it gave way to pass before going back into its way
    want = Want(path=path, priority=priority, meet=meet, hold=cmd.action == "serve")
    free = _free_test(obs, free_map)
    decision = decide(
        robot=cmd.robot,
        cell=cell,
        want=want,
        others=others_of(obs.robots, {s.robot: s for s in inbox}, frozenset(obs.failed)),
        announced=st.announced,
        free=free,
    )
    steering = Steering(
        announced=Announced(
            intent=decision.intent,
            priority=decision.priority,
            yields=decision.yields,
            meet=decision.meet,
        ),
        since=since,
        aside=ASIDE_TICKS if decision.aside else max(0, st.aside - 1),
        cell=cell,
        dfa_state=status.dfa_state,
        goal=(int(plan[-1][0]), int(plan[-1][1])) if len(plan) > 1 else st.goal,
    )
    if cmd.action != "serve" and decision.action != cmd.action:
        cmd = _with(cmd, action=decision.action)
    share = _with(
        share,
        intent=decision.intent,
        priority=decision.priority,
        yields=decision.yields,
        meet=decision.meet,
        stuck=decision.stuck,
        wants=decision.wants,
    )
    if decision.note and running:
        reason = f"{status.reason}; {decision.note}" if status.reason else decision.note
        status = _with(status, reason=reason)
    return steering, cmd, share, status


def _wanted(cell: Cell, cmd: Cmd, status: Status) -> tuple[Cell, ...]:
    """The inner mind's wanted path from ``cell``: its move, then its plan beyond that."""
    offset = MOVES.get(cmd.action)
    if offset is None:
        return (cell,)
    nxt = (cell[0] + offset[0], cell[1] + offset[1])
    plan = status.plan
    if len(plan) > 2 and tuple(plan[0]) == cell and tuple(plan[1]) == nxt:
        return (cell, nxt, *((int(c[0]), int(c[1])) for c in plan[2:5]))
    return (cell, nxt)


def _knowledge_free(state: Any) -> np.ndarray | None:
    knowledge = getattr(state, "knowledge", None)
    free = getattr(knowledge, "free", None)
    return free if isinstance(free, np.ndarray) else None


def _free_test(obs: Obs, free_map: np.ndarray | None) -> Callable[[Cell], bool]:
    """Whether a cell is free: by the robot's map when it has one, else by this tick's
    readings (which hold the robot's neighbours)."""
    if free_map is None:
        return frozenset(
            (int(r.cell[0]), int(r.cell[1])) for r in obs.readings if r.free
        ).__contains__
    rows, cols = free_map.shape
    item = free_map.item

    def free(cell: Cell) -> bool:
        r, c = cell
        return 0 <= r < rows and 0 <= c < cols and bool(item(r, c))

    return free


def _with(msg: Any, **changes: Any) -> Any:
    """A copy of a message with ``changes``, built unchecked (every value is of its shape)."""
    values = {f.name: getattr(msg, f.name) for f in fields(msg)}
    values.update(changes)
    return type(msg).trusted(**values)
