"""The traffic rule: who moves into which cell when robots meet (decentralised, one tick ahead).

Every robot runs this rule on what it senses (``Obs.robots``: the bodies within two cells) and
on its neighbours' announcements of the previous tick (``Share.intent``, ``priority``, ``meet``,
``stuck``). It is a PIBT-like rule (Okumura et al., priority inheritance) cut to what one round
of messages per tick allows; docs/traffic.md has the argument. In short, at tick k robot i:

* **moves now** into the next cell of its path when no other body holds it and no other body is
  next to it (nobody else can contest the cell this tick); otherwise
* **moves as announced**: it enters the cell it announced at k-1 when that announcement still
  holds (it stands where it said it would), the cell is empty, and every robot next to the cell
  that announced the same cell has a lower (priority, -id); a robot whose announcement is
  unknown loses to lower ids. Every contender evaluates the same announcements, so exactly one
  wins: no two robots are commanded into one cell, nobody enters a held cell, so no swaps;
* **gives way** when a robot of higher announced priority means to enter its cell: it backs into
  a free neighbouring cell off the pusher's path if there is one, else the free one farthest
  from the pusher (down the corridor), else one held by a robot that can itself give way (and
  inherits the pusher's priority so that robot gives way in turn); with none it is ``stuck``
  and says so (a one-cell dead end holding two robots that must swap cannot be solved by
  anyone);
* priorities are the ticks since the robot last made progress, so a robot that waits long
  enough outranks the others; a decided robot has priority -1 and only gives way.

Pure: the same inputs give the same decision on every machine.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

from tlswarm.agents.minds.common import action_towards
from tlswarm.core.grid import MOVES, Cell
from tlswarm.wire.messages import Action, Seen, Share

INTENT_CELLS = 4
"""Cells an announcement carries: the cell the robot expects to hold, then three of its path."""

DONE_PRIORITY = -1
"""The priority of a decided robot: below every running one (a running robot's is >= 0)."""

NOTE_PREFIX = "traffic: "
"""How every note of the rule starts in a Status reason (benchmarks count them)."""

_OFFSETS = tuple(MOVES.values())  # N, S, W, E: the tie-breaking order


def adjacent(a: Cell, b: Cell) -> bool:
    """Whether two cells share an edge."""
    return abs(a[0] - b[0]) + abs(a[1] - b[1]) == 1


@dataclass(frozen=True, kw_only=True)
class Want:
    """What the mind wants this tick: its path from its cell (``path[0]`` is the cell; the
    next cell is ``path[1]``, none to stay), its base priority, the cell it means to share with
    partners (joint service), and whether it must not be moved (it serves this tick)."""

    path: tuple[Cell, ...]
    priority: int
    meet: Cell | None = None
    hold: bool = False


@dataclass(frozen=True, kw_only=True)
class Other:
    """Another body as robot i sees it this tick: where it is and, when its announcement of
    the previous tick is known and still holds, the cell it requests and its path."""

    robot: int
    cell: Cell
    known: bool
    request: Cell | None = None  # None: stays (or unknown)
    path: tuple[Cell, ...] = ()  # the cells it means to enter, request first
    priority: int = DONE_PRIORITY
    yields: int | None = None
    meet: Cell | None = None
    stuck: bool = False
    failed: bool = False

    def rank(self) -> tuple[int, int]:
        return (self.priority, -self.robot)


@dataclass(frozen=True, kw_only=True)
class Announced:
    """What robot i announced last tick (its own Share's traffic fields)."""

    intent: tuple[Cell, ...] = ()
    priority: int = DONE_PRIORITY
    yields: int | None = None
    meet: Cell | None = None


@dataclass(frozen=True, kw_only=True)
class Decision:
    """The rule's answer: the action now, the announcement for the next tick, and a note
    for the Status (why the robot waits or gives way; "" when it simply follows its path)."""

    action: Action
    intent: tuple[Cell, ...]
    priority: int
    yields: int | None
    meet: Cell | None
    stuck: bool
    note: str  # starts with NOTE_PREFIX
    contested: bool  # a cell this robot wanted was contested or held this tick


def others_of(
    seen: Sequence[Seen], shares: Mapping[int, Share], failed: frozenset[int]
) -> tuple[Other, ...]:
    """The bodies robot i senses with what their announcements say (id order)."""
    out = []
    for s in seen:
        cell = (int(s.cell[0]), int(s.cell[1]))
        if s.robot in failed:
            out.append(Other(robot=s.robot, cell=cell, known=True, failed=True))
            continue
        share = shares.get(s.robot)
        if share is None:
            out.append(Other(robot=s.robot, cell=cell, known=False))
            continue
        intent = share.intent
        holds = bool(intent) and (int(intent[0][0]), int(intent[0][1])) == cell
        path = tuple((int(c[0]), int(c[1])) for c in intent[1:]) if holds else ()
        request = path[0] if path and adjacent(path[0], cell) else None
        meet = share.meet
        out.append(
            Other(
                robot=s.robot,
                cell=cell,
                known=True,
                request=request,
                path=path if request is not None else (),
                priority=int(share.priority),
                yields=None if share.yields is None else int(share.yields),
                meet=None if meet is None else (int(meet[0]), int(meet[1])),
                stuck=bool(share.stuck),
            )
        )
    return tuple(out)


@dataclass(frozen=True, kw_only=True)
class _View:
    robot: int
    cell: Cell
    others: tuple[Other, ...]
    free: Callable[[Cell], bool]
    announced: Announced

    def rank(self) -> tuple[int, int]:
        return (self.announced.priority, -self.robot)

    def holder(self, cell: Cell) -> list[Other]:
        return [o for o in self.others if o.cell == cell]

    def shareable(self, cell: Cell, meet: Cell | None) -> bool:
        """Whether ``cell`` may be entered although bodies hold it: partners meeting there."""
        holders = self.holder(cell)
        if not holders:
            return True
        return meet == cell and all(o.meet == cell and not o.failed for o in holders)

    def alone_at(self, cell: Cell) -> bool:
        """No other body is next to ``cell``: nobody else can enter it this tick."""
        return not any(adjacent(o.cell, cell) for o in self.others)

    def wins(self, cell: Cell, meet: Cell | None) -> bool:
        """Whether this robot's announced request for ``cell`` beats every other contender."""
        mine = self.rank()
        for o in self.others:
            if not adjacent(o.cell, cell) or o.failed:
                continue
            if not o.known:
                if o.robot < self.robot:
                    return False
            elif o.request == cell and not (meet == cell and o.meet == cell) and o.rank() > mine:
                return False
        return True


def decide(
    *,
    robot: int,
    cell: Cell,
    want: Want,
    others: tuple[Other, ...],
    announced: Announced,
    free: Callable[[Cell], bool],
) -> Decision:
    """This tick's move and next tick's announcement for robot ``robot`` at ``cell``."""
    view = _View(robot=robot, cell=cell, others=others, free=free, announced=announced)
    path = want.path if want.path and want.path[0] == cell else (cell,)
    pushers = [] if want.hold else _pushers(view, path)
    stuck = False
    note = ""
    priority = want.priority
    yields: int | None = None
    if pushers:
        sticky = [o for o in pushers if o.robot == announced.yields]
        top = sticky[0] if sticky else max(pushers, key=Other.rank)
        yields = top.robot
        # Inherited: a robot giving way may make the robot in its way give way in turn.
        priority = max(priority, top.priority)
        escape = _escape(view, pushers, path[1] if len(path) > 1 else None)
        if escape is None:
            stuck = True
            note = f"traffic: giving way to robot {top.robot}, no free cell to back into (a dead end)"
            # The wanted path stays announced: the robot it gives way to learns that this one
            # needs to come through, and gives way itself if it can.
        else:
            note = f"traffic: giving way to robot {top.robot}"
            path = (cell, escape)
    desired = path[1] if len(path) > 1 and not stuck else cell
    moved: Cell | None = None
    contested = False
    if desired != cell:
        if not view.shareable(desired, want.meet):
            contested = True
            if not note:
                who = min(o.robot for o in view.holder(desired))
                note = f"traffic: waiting, robot {who} holds {list(desired)}"
        elif view.alone_at(desired):
            moved = desired
        else:
            contested = True
            said = announced.intent
            if (
                len(said) > 1
                and said[0] == cell
                and said[1] == desired
                and view.wins(desired, want.meet)
            ):
                moved = desired
            elif not note:
                note = f"traffic: waiting for {list(desired)}, contested"
    if moved is not None:
        rest = path[2:] if len(path) > 2 else ()
        intent = (moved, *rest)[:INTENT_CELLS]
        action = action_towards(cell, moved)
    else:
        intent = path[:INTENT_CELLS]
        action = "stay"
    return Decision(
        action=action,
        intent=intent,
        priority=priority,
        yields=yields,
        meet=want.meet,
        stuck=stuck,
        note=note,
        contested=contested,
    )


def _pushers(view: _View, path: tuple[Cell, ...]) -> list[Other]:
    """The robots this one gives way to: those that mean to enter its cell soon and do not
    give way to it, when they outrank it, or it gave way to them last tick and they are still
    in its way (a decided give-way holds until they have passed), or they gave way to it with
    nowhere to go (then this one backs off instead)."""
    mine = view.rank()
    cell = view.cell
    out = []
    for o in view.others:
        if not o.known or o.failed or (o.yields == view.robot and not o.stuck):
            continue
        if o.meet == cell and view.announced.meet == cell:
            continue  # partners meeting here
        if o.stuck and o.yields == view.robot:
            if cell in o.path or o.cell in path:
                out.append(o)
        elif cell in o.path and (o.rank() > mine or o.robot == view.announced.yields):
            out.append(o)
        elif o.robot == view.announced.yields and o.cell in path[1:3]:
            out.append(o)  # still in each other's way: keep giving way until it has passed
    return out


def _escape(view: _View, pushers: list[Other], own: Cell | None) -> Cell | None:
    """The cell to back into: the robot's own next cell when it is not a pusher's (a robot
    pushed from behind just goes on), else one free of bodies and off the pushers' paths, then
    free (farthest from the pushers), then held by a robot that can give way; None if none."""
    cell = view.cell
    blocked = {o.cell for o in pushers}
    on_path = {c for o in pushers for c in o.path}
    here = min(abs(cell[0] - o.cell[0]) + abs(cell[1] - o.cell[1]) for o in pushers)
    options = []
    for order, (dr, dc) in enumerate(_OFFSETS):
        nxt = (cell[0] + dr, cell[1] + dc)
        if nxt in blocked or not view.free(nxt):
            continue
        holders = view.holder(nxt)
        if any(o.failed or o.stuck or not o.known for o in holders):
            continue
        near = min(abs(nxt[0] - o.cell[0]) + abs(nxt[1] - o.cell[1]) for o in pushers)
        # The own next cell is a way out only when it leads away from the pushers.
        own_ok = nxt == own and near > here
        # Lower is better: empty first, then off every pusher's path, then far from the
        # pushers, then fewer bodies around it, then N, S, W, E.
        crowd = sum(1 for o in view.others if adjacent(o.cell, nxt))
        options.append((not own_ok, bool(holders), nxt in on_path, -near, crowd, order, nxt))
    if not options:
        return None
    return min(options)[-1]
