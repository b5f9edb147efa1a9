"""The traffic rule: who moves into which cell when robots meet (decentralised, one tick ahead).

Every robot runs this rule on what it senses (``Obs.robots``: the bodies within two cells) and
on its neighbours' announcements of the previous tick (``Share.intent``, ``priority``, ``meet``,
``stuck``). It is a PIBT-like rule (Okumura et al., priority inheritance) cut to what one round
of messages per tick allows; docs/traffic.md has the argument. In short, at tick k robot i:

* **moves now** into the next cell of its path when no other body holds it and no other body is
  next to it (nobody else can contest the cell this tick); otherwise
* **moves as announced**: it enters the cell it announced at k-1 when that announcement still
  holds (it stands where it said it would), the cell is empty, and every robot next to the cell
  that announced the same cell has a lower (priority, -id); nobody enters, as announced, a cell
  next to a robot it did not hear (that robot may have heard it). Every contender evaluates the
  same announcements, so at most one wins: no two robots are commanded into one cell, nobody
  enters a held cell, so no swaps;
* **gives way** when a robot of higher announced priority means to enter its cell: it goes on
  along its own way if that leads away from the pusher, else towards the nearest empty side
  cell off the pusher's path (breadth first on its map, through cells of robots that will give
  way in turn: they inherit the pusher's priority, as in PIBT), else back down the corridor,
  flagged ``stuck`` (the pusher then backs off itself if it has a side cell); with no cell at
  all both stand and say so (a one-cell dead end holding two robots that must swap cannot be
  solved by anyone);
* priorities are the ticks since the robot last made progress (with the robot id in the low
  digits, ``priority_of``), so a robot that waits long enough outranks the others; a decided
  robot, or one that does not mean to move, has priority -1 and only gives way.

Pure: the same inputs give the same decision on every machine.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import NamedTuple

from tlswarm.agents.minds.common import action_towards
from tlswarm.core.grid import MOVES, Cell
from tlswarm.wire.messages import Action, Seen, Share

INTENT_CELLS = 8
"""Cells an announcement carries: the cell the robot expects to hold, then seven of its path
(what a robot giving way needs to tell a side cell from the rest of a corridor)."""

DONE_PRIORITY = -1
"""The priority of a decided robot: below every running one (a running robot's is >= 0)."""

ID_SLOTS = 4096
"""A priority is ``waited * ID_SLOTS + (ID_SLOTS - 1 - id % ID_SLOTS)``: the robot id breaks
ties inside the number, so a priority inherited down a chain of robots giving way keeps the
rank of the robot it came from (PIBT's priorities are unique for the same reason)."""


def priority_of(robot: int, waited: int | None) -> int:
    """The priority of ``robot`` after ``waited`` ticks without progress (None: it does not
    mean to move, or is decided: below every robot that does)."""
    if waited is None:
        return DONE_PRIORITY
    return waited * ID_SLOTS + (ID_SLOTS - 1 - robot % ID_SLOTS)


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
    wants: tuple[Cell, ...] = ()  # the way a stuck robot wants to go
    failed: bool = False

    def rank(self) -> tuple[int, int]:
        return (self.priority, -self.robot)

    def way(self) -> tuple[Cell, ...]:
        """The cells it means to enter and, when stuck, the cells it wants to get to."""
        return self.path + self.wants if self.wants else self.path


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
    wants: tuple[Cell, ...]
    note: str  # starts with NOTE_PREFIX
    side: Cell | None = None  # the side cell it heads for, giving way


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
                wants=tuple((int(c[0]), int(c[1])) for c in share.wants),
            )
        )
    return tuple(out)


class _View(NamedTuple):
    """What one robot's decision reads (a NamedTuple, not a frozen dataclass: made every tick,
    and a tenth of the class creation at import)."""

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
                # Unheard (no share this tick): it may have heard this robot and think it
                # wins; only a cell nobody unheard can contest is safe.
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
    wanted = path
    top: Other | None = None
    side: Cell | None = None
    if pushers:
        top = max(pushers, key=Other.rank)
        yields = top.robot
        # Inherited: a robot giving way may make the robot in its way give way in turn.
        # top's priority was announced last tick: one tick of waiting later it is this much
        # more (a decided one's stays), on the same clock as this robot's own.
        priority = max(priority, top.priority + ID_SLOTS if top.priority >= 0 else top.priority)
        if cell not in top.way():
            note = f"traffic: waiting for robot {top.robot} to pass"
            path = (cell,)
        else:
            path, stuck, note, side = _give_way(view, top, path)
    desired = path[1] if len(path) > 1 else cell
    moved: Cell | None = None
    if desired != cell:
        # Partners' meet cells as announced last tick, on both sides: both robots of a pair
        # must evaluate the same predicate (this tick's meet of one is unknown to the other).
        if not view.shareable(desired, announced.meet):
            if not note:
                who = min(o.robot for o in view.holder(desired))
                note = f"traffic: waiting, robot {who} holds {list(desired)}"
        elif view.alone_at(desired):
            moved = desired
        else:
            said = announced.intent
            if (
                len(said) > 1
                and said[0] == cell
                and said[1] == desired
                and view.wins(desired, announced.meet)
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
        wants=wanted[:INTENT_CELLS] if stuck else (),
        note=note,
        side=side,
    )


def _give_way(
    view: _View, top: Other, path: tuple[Cell, ...]
) -> tuple[tuple[Cell, ...], bool, str, Cell | None]:
    """The path out of ``top``'s way, whether the robot is stuck (no side cell), why, and the
    side cell it heads for."""
    cell = view.cell
    strength = max(view.announced.priority, top.priority)
    step, side, retreat = _way_out(view, top, path[1] if len(path) > 1 else None, strength)
    if step is not None:
        return (cell, step), False, f"traffic: giving way to robot {top.robot}", side
    # Backing off before a robot that gave way to this one with no side cell: only into a
    # side cell, else both stand (a dead end that no rule can solve: say so).
    if retreat is not None and not (top.stuck and top.yields == view.robot):
        # Back down the way, stuck: the pusher backs off itself if it has a side cell.
        why = f"traffic: giving way to robot {top.robot}, backing down (no side cell)"
        return (cell, retreat), True, why, None
    why = f"traffic: giving way to robot {top.robot}, no cell to back into (a dead end)"
    return (cell,), True, why, None


def _pushers(view: _View, path: tuple[Cell, ...]) -> list[Other]:
    """The robots this one gives way to (none gives way to it, unless stuck):

    * one that outranks it and means to enter its cell soon;
    * one that gave way to it with no side cell (stuck) and needs to come through: this
      robot backs off instead;
    * the one it gave way to last tick, while this robot is still in its way (a decided
      give-way holds; waiting in a side cell for it to pass is ``steered``'s).
    """
    mine = view.rank()
    cell = view.cell
    ahead = path[1:]
    out = []
    for o in view.others:
        if not o.known or o.failed or (o.yields == view.robot and not o.stuck):
            continue
        if o.meet == cell and view.announced.meet == cell:
            continue  # partners meeting here
        in_way = cell in o.way() or o.cell in ahead
        if o.stuck and o.yields == view.robot and in_way:
            out.append(o)
        elif _follows(o, cell, ahead):
            continue  # it comes after this robot the same way: this one leads, not gives way
        elif cell in o.path and o.rank() > mine:
            out.append(o)
        elif o.robot == view.announced.yields and cell in o.way():
            out.append(o)  # a decided give-way holds while this robot is still in its way
    return out


def _follows(o: Other, cell: Cell, ahead: tuple[Cell, ...]) -> bool:
    """Whether ``o`` means to go through ``cell`` and then where this robot goes next."""
    if not ahead or cell not in o.path or ahead[0] == o.cell:
        return False
    at = o.path.index(cell)
    return o.path[at + 1 : at + 2] == ahead[:1]


REFUGE_DEPTH = 10
"""How far (moves) a robot giving way looks for a side cell off the path of the robot it
gives way to."""


def route(free: Callable[[Cell], bool], start: Cell, goal: Cell, limit: int) -> tuple[Cell, ...]:
    """A shortest path from ``start`` to ``goal`` through free cells (breadth first, N, S, W,
    E), both included; () when there is none within ``limit`` moves."""
    parent: dict[Cell, Cell | None] = {start: None}
    layer = [start]
    for _ in range(limit):
        nxt_layer = []
        for c in layer:
            for dr, dc in _OFFSETS:
                n = (c[0] + dr, c[1] + dc)
                if n in parent or not free(n):
                    continue
                parent[n] = c
                if n == goal:
                    out = [n]
                    while (p := parent[out[-1]]) is not None:
                        out.append(p)
                    return tuple(reversed(out))
                nxt_layer.append(n)
        layer = nxt_layer
    return (start,) if start == goal else ()


def _way_out(
    view: _View, top: Other, own: Cell | None, strength: int
) -> tuple[Cell | None, Cell | None, Cell | None]:
    """How to get out of ``top``'s way: (the first move towards the nearest side cell, that
    side cell, the best move back down the way); each may be None.

    A side cell is free of bodies and off ``top``'s announced path, found breadth first
    through free cells not held by a body that cannot give way (failed, or unheard). The own
    next cell counts as the way out when it leads away from ``top`` (a robot pushed from
    behind just goes on). The move back: empty first, off ``top``'s path, far from it, few
    bodies around, then N, S, W, E; a cell held by a robot that can give way in turn is
    allowed (the inherited priority outranks it, as in PIBT).
    """
    cell = view.cell
    way = top.way()

    def passable(c: Cell) -> bool:
        # Through a held cell only when its holder will give way to this robot's (inherited)
        # priority: a chain that comes back to a robot at least as strong would wait on it.
        if c == top.cell or not view.free(c):
            return False
        return not any(o.failed or not o.known or o.priority >= strength for o in view.holder(c))

    def dist(c: Cell) -> int:
        return abs(c[0] - top.cell[0]) + abs(c[1] - top.cell[1])

    if (
        own is not None
        and adjacent(own, cell)
        and passable(own)
        and not view.holder(own)
        and dist(own) > dist(cell)
    ):
        return own, None, None
    first: dict[Cell, Cell] = {}
    layer = [cell]
    seen = {cell}
    for _ in range(REFUGE_DEPTH):
        nxt_layer = []
        for c in layer:
            for dr, dc in _OFFSETS:
                n = (c[0] + dr, c[1] + dc)
                if n in seen or not passable(n):
                    continue
                seen.add(n)
                first[n] = n if c == cell else first[c]
                if n not in way and not view.holder(n):
                    return first[n], n, None
                nxt_layer.append(n)
        layer = nxt_layer
        if not layer:
            break
    options = []
    for order, (dr, dc) in enumerate(_OFFSETS):
        n = (cell[0] + dr, cell[1] + dc)
        if not passable(n):
            continue
        crowd = sum(1 for o in view.others if adjacent(o.cell, n))
        options.append((bool(view.holder(n)), n in way, -dist(n), crowd, order, n))
    return None, None, (min(options)[-1] if options else None)
