"""Any mind in traffic: its wanted move goes through the traffic rule before it reaches the sim.

``Steered(inner)`` is a mind (``minds.base``) around another: the inner mind plans as if it
were alone; this wrapper turns its wanted move into the move the traffic rule allows
(``minds.traffic``), announces the robot's next cells and priority in its Share, and notes in
its Status why it waits or gives way. ``select.mind_for`` wraps every mind it builds, so the
single, team, noisy and DICE robots all move through the same rule.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Generic, TypeVar

import numpy as np

from tlswarm.agents.minds.base import Mind, MindKind, StepResult
from tlswarm.agents.minds.common import cell_of
from tlswarm.agents.minds.traffic import (
    INTENT_CELLS,
    REFUGE_DEPTH,
    Announced,
    Want,
    decide,
    others_of,
    priority_of,
    route,
)
from tlswarm.core.grid import MOVES, Cell
from tlswarm.wire.messages import Cmd, Obs, Share, Status

S = TypeVar("S")

SIDE_TICKS = 8
"""Ticks a robot that gives way into a side cell keeps at it (unless pushed again): going back
into the way at once, or when the robot it made room for went out of sight, locked corridors
and doorways into loops."""


@dataclass(frozen=True, eq=False)
class Steering:
    """What the wrapper remembers between ticks: its announcement, and when the robot last
    made progress (its priority is the ticks since)."""

    announced: Announced = field(default_factory=Announced)
    since: int = 0
    cell: Cell | None = None
    dfa_state: int | None = None
    goal: Cell | None = None
    # The side cell it gives way into, for whom, ticks left, and whether that robot was seen
    # from there: it goes on to the cell and waits until that robot has passed (seen, then
    # gone) or the time is up, even when the robot is out of sight.
    side: Cell | None = None
    side_for: int | None = None
    side_ttl: int = 0
    side_seen: bool = False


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
    free = _free_test(obs, free_map)
    side = _side(st, obs, cell, free) if cmd.action != "serve" else None
    if side is not None:
        path = side[0]
    want = Want(path=path, priority=priority, meet=meet, hold=cmd.action == "serve")
    decision = decide(
        robot=cmd.robot,
        cell=cell,
        want=want,
        others=others_of(obs.robots, {s.robot: s for s in inbox}, frozenset(obs.failed)),
        announced=st.announced,
        free=free,
    )
    # A new side cell to give way into starts its wait; an old one goes on (or is over).
    side_cell, side_for, side_ttl, side_seen = None, None, 0, False
    if decision.side is not None:
        side_cell, side_for, side_ttl = decision.side, decision.yields, SIDE_TICKS
    elif side is not None:
        side_cell, side_for, side_ttl, side_seen = st.side, st.side_for, side[1], side[2]
    steering = Steering(
        announced=Announced(
            intent=decision.intent,
            priority=decision.priority,
            yields=decision.yields,
            meet=decision.meet,
        ),
        since=since,
        side=side_cell,
        side_for=side_for,
        side_ttl=side_ttl,
        side_seen=side_seen,
        cell=cell,
        dfa_state=status.dfa_state,
        goal=(int(plan[-1][0]), int(plan[-1][1])) if len(plan) > 1 else st.goal,
    )
    if cmd.action != "serve" and decision.action != cmd.action:
        cmd = cmd.trusted_with(action=decision.action)
    share = share.trusted_with(
        intent=decision.intent,
        priority=decision.priority,
        yields=decision.yields,
        meet=decision.meet,
        stuck=decision.stuck,
        wants=decision.wants,
    )
    if decision.note and running:
        reason = f"{status.reason}; {decision.note}" if status.reason else decision.note
        status = status.trusted_with(reason=reason)
    return steering, cmd, share, status


def _side(
    st: Steering, obs: Obs, cell: Cell, free: Callable[[Cell], bool]
) -> tuple[tuple[Cell, ...], int, bool] | None:
    """While giving way into a side cell: (the path to it, or to stay there; ticks left;
    whether the robot it gives way to was seen from it); None when that is over."""
    if st.side is None or st.side_ttl <= 0:
        return None
    near = any(s.robot == st.side_for for s in obs.robots)
    if cell == st.side:
        if st.side_seen and not near:
            return None  # it came by and is gone
        return (cell,), st.side_ttl - 1, st.side_seen or near
    path = route(free, cell, st.side, REFUGE_DEPTH + 2)
    return (path, st.side_ttl - 1, st.side_seen) if path else None


def _wanted(cell: Cell, cmd: Cmd, status: Status) -> tuple[Cell, ...]:
    """The inner mind's wanted path from ``cell``: its move, then its plan beyond that."""
    offset = MOVES.get(cmd.action)
    if offset is None:
        return (cell,)
    nxt = (cell[0] + offset[0], cell[1] + offset[1])
    plan = status.plan
    if len(plan) > 2 and tuple(plan[0]) == cell and tuple(plan[1]) == nxt:
        return (cell, nxt, *((int(c[0]), int(c[1])) for c in plan[2 : INTENT_CELLS + 1]))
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
