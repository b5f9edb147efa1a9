"""Independent safety properties of the traffic rule (minds.traffic through minds.steered).

Every robot decides from its own local view, built as the robot gets it: the bodies within two
cells (``Obs.robots``) and the Shares of the previous tick in its inbox. The oracle here is
written from the rule's stated guarantee, not from its helpers: among robots that sense and
hear each other no two are commanded into one cell, nobody is commanded into a held cell (so
no swaps), every move is into a free 4-neighbour, and a robot that wants to stay and is not
pushed stays. Announcements are drawn both as the wrapper makes them and stale or arbitrary
(a robot's actual cell may differ from the one it announced: slip).
"""

from __future__ import annotations

import inspect
import itertools
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import pytest
from hypothesis import Phase, given, seed, settings
from hypothesis import strategies as st

from tlswarm.agents.minds.steered import Steering, steer
from tlswarm.agents.minds.traffic import Announced, Decision, Want, decide, others_of
from tlswarm.wire.messages import Cmd, Obs, Reading, Seen, Share, Status

Cell = tuple[int, int]

# The oracle's own geometry (deliberately not core.grid.MOVES or minds.common).
_STEP: dict[str, Cell] = {"N": (-1, 0), "S": (1, 0), "W": (0, -1), "E": (0, 1), "stay": (0, 0)}
_ACTION_OF = {v: k for k, v in _STEP.items() if k != "stay"}
NO_SHRINK = (Phase.explicit, Phase.reuse, Phase.generate)
SENSE_D2 = 4  # Obs.robots: bodies whose cells are within Euclidean distance 2 (squared <= 4)


def _d2(a: Cell, b: Cell) -> int:
    return (a[0] - b[0]) ** 2 + (a[1] - b[1]) ** 2


def _nbrs(c: Cell) -> list[Cell]:
    return [(c[0] + dr, c[1] + dc) for dr, dc in ((-1, 0), (1, 0), (0, -1), (0, 1))]


def _grid(*rows: str) -> frozenset[Cell]:
    """The free cells of a picture ('.' free, '#' wall; outside the picture is wall)."""
    return frozenset(
        (r, c) for r, line in enumerate(rows) for c, ch in enumerate(line) if ch == "."
    )


# -- one tick: the configuration and every robot's local view --------------------------------


@dataclass(frozen=True, kw_only=True)
class Bot:
    """One robot at tick k: where it is, what its mind wants, what it announced at k-1."""

    robot: int
    cell: Cell
    path: tuple[Cell, ...]  # wanted path, path[0] == cell; length 1: stay
    priority: int = 0
    hold: bool = False
    intent: tuple[Cell, ...] = ()  # its Share(k-1).intent == its own Announced.intent
    ann_priority: int = -1
    yields: int | None = None
    stuck: bool = False
    meet: Cell | None = None  # announced at k-1
    want_meet: Cell | None = None  # this tick's Want.meet
    wants: tuple[Cell, ...] = ()  # Share.wants where the wire has it: a stuck robot's way
    failed: bool = False


@dataclass(frozen=True, kw_only=True)
class Tick:
    free: frozenset[Cell]
    bots: tuple[Bot, ...]
    deaf: frozenset[frozenset[int]] = field(default_factory=frozenset)  # pairs without shares


# The traffic fields are being extended (``wants``): send what this Share type carries.
_HAS_WANTS = "wants" in Share.__dataclass_fields__


def _share(b: Bot) -> Share:
    extra = {"wants": b.wants} if _HAS_WANTS else {}
    return Share(
        tick=6,
        robot=b.robot,
        intent=b.intent,
        priority=b.ann_priority,
        yields=b.yields,
        meet=b.meet,
        stuck=b.stuck,
        **extra,
    )


def decisions(t: Tick) -> dict[int, Decision]:
    """Every running robot's decision from its own view (failed robots do not decide)."""
    failed = frozenset(b.robot for b in t.bots if b.failed)
    out = {}
    for b in t.bots:
        if b.failed:
            continue
        near = sorted(
            (o for o in t.bots if o.robot != b.robot and _d2(o.cell, b.cell) <= SENSE_D2),
            key=lambda o: o.robot,
        )
        seen = tuple(Seen(robot=o.robot, cell=o.cell) for o in near)
        shares = {o.robot: _share(o) for o in near if frozenset((o.robot, b.robot)) not in t.deaf}
        out[b.robot] = decide(
            robot=b.robot,
            cell=b.cell,
            want=Want(path=b.path, priority=b.priority, meet=b.want_meet, hold=b.hold),
            others=others_of(seen, shares, failed),
            announced=Announced(
                intent=b.intent, priority=b.ann_priority, yields=b.yields, meet=b.meet
            ),
            free=t.free.__contains__,
        )
    return out


def target(cell: Cell, action: str) -> Cell:
    dr, dc = _STEP[action]
    return (cell[0] + dr, cell[1] + dc)


def violations(t: Tick, got: Mapping[int, str], *, wants: bool = True) -> list[str]:
    """What the stated guarantee forbids, checked from positions and actions alone
    (``got``: every deciding robot's action). ``wants``: the Bots' paths are the rule's
    Want, so staying and progress are checked too (not when a wrapper may change them)."""
    bad: list[str] = []
    by = {b.robot: b for b in t.bots}
    for i, a in got.items():
        if a not in _STEP:
            bad.append(f"robot {i}: action {a!r} is not a move")
    to = {b.robot: target(b.cell, got.get(b.robot, "stay")) for b in t.bots}
    moving = [i for i in to if to[i] != by[i].cell]
    for i in moving:
        if to[i] not in t.free:
            bad.append(f"robot {i}: moves from {by[i].cell} into non-free {to[i]}")
    for i, j in itertools.combinations(sorted(to), 2):
        a, b = by[i], by[j]

        def partners(cell: Cell, a: Bot = a, b: Bot = b) -> bool:
            # The exception, to the letter: both announced (at k-1) that they meet there.
            return a.meet == b.meet == cell

        if to[i] == to[j] and (i in moving or j in moving) and not partners(to[i]):
            bad.append(f"robots {i}, {j}: both end in {to[i]}")
        if i in moving and to[i] == b.cell and not partners(b.cell):
            bad.append(f"robot {i}: moves into {b.cell} held by robot {j}")
        if j in moving and to[j] == a.cell and not partners(a.cell):
            bad.append(f"robot {j}: moves into {a.cell} held by robot {i}")
        if i in moving and j in moving and to[i] == b.cell and to[j] == a.cell:
            bad.append(f"robots {i}, {j}: swap {a.cell} <-> {b.cell}")
    for b in t.bots:
        if b.robot not in got or not wants:
            continue
        near = [o for o in t.bots if o.robot != b.robot and _d2(o.cell, b.cell) <= SENSE_D2]
        heard = [o for o in near if frozenset((o.robot, b.robot)) not in t.deaf and not o.failed]
        # Pushed (a superset of what the rule may count): someone heard names my cell ahead.
        pushed = any(b.cell in o.intent[1:] + o.wants for o in heard)
        if b.hold and to[b.robot] != b.cell:
            bad.append(f"robot {b.robot}: holds (serves) but moves to {to[b.robot]}")
        if len(b.path) == 1 and not pushed and to[b.robot] != b.cell:
            bad.append(f"robot {b.robot}: wants to stay, is not pushed, moves to {to[b.robot]}")
        # Progress: nobody within two cells, or nobody at or next to the next cell and nobody
        # pushing: the robot takes its next cell (the rule's "moves now").
        if len(b.path) > 1 and not b.hold:
            nxt = b.path[1]
            clear = all(o.cell != nxt and _d2(o.cell, nxt) != 1 for o in near)
            # Bonds from last tick: it gave way to a robot near, or one near gave way to it
            # with nowhere to go (then it backs off instead: the rule's stated choice).
            sticky = any(o.robot == b.yields or (o.stuck and o.yields == b.robot) for o in heard)
            if (not near or (clear and not pushed and not sticky)) and to[b.robot] != nxt:
                bad.append(f"robot {b.robot}: free to take {nxt} but goes to {to[b.robot]}")
    return bad


def describe(t: Tick, got: Mapping[int, Decision]) -> str:
    """The configuration and every decision, for a failure message."""
    lines = [f"free={sorted(t.free)} deaf={sorted(sorted(p) for p in t.deaf)}"]
    for b in t.bots:
        d = got.get(b.robot)
        lines.append(f"  {b}\n    -> {d}")
    return "\n".join(lines)


def check(t: Tick) -> None:
    got = decisions(t)
    bad = violations(t, {i: d.action for i, d in got.items()})
    assert not bad, "\n".join(bad) + "\n" + describe(t, got)


# -- strategies ------------------------------------------------------------------------------


def _walk(free: frozenset[Cell], start: Cell, turns: Sequence[int]) -> tuple[Cell, ...]:
    """A path of adjacent free cells from ``start``: each turn picks a direction (N, S, W, E),
    the next free one when that one is a wall; it ends where no neighbour is free."""
    out = [start]
    for turn in turns:
        options = [n for n in _nbrs(out[-1]) if n in free]
        if not options:
            break
        out.append(options[turn % len(options)])
    return tuple(out)


def _encoded(robot: int, waited: int) -> int:
    """The wrapper's priority form (traffic.ID_SLOTS = 4096: ticks waited, then the id)."""
    return waited * 4096 + 4095 - robot % 4096


def _bits(mask: int, n: int) -> list[bool]:
    return [bool(mask >> k & 1) for k in range(n)]


# Strategies built once (hypothesis validates every new strategy object: building them inside
# the draws cost most of the run time); the draws index into the tick's own lists.
_INDEX = st.integers(0, 255)
_TURNS = st.lists(st.integers(0, 3), max_size=3)
_MASK = st.integers(0, 2**25 - 1)
_SMALL = st.integers(0, 6)
_ANYWHERE = st.lists(st.tuples(st.integers(-1, 5), st.integers(-1, 5)), min_size=1, max_size=4)


def _pick(draw: st.DrawFn, options: Sequence[object]) -> object:
    return options[draw(_INDEX) % len(options)]


def _priority(draw: st.DrawFn, robot: int, ids: Sequence[int]) -> int:
    """Decided (-1), any small number (safety may not depend on the form), the wrapper's
    form, or one inherited from another robot."""
    kind = draw(_INDEX) % 4
    if kind == 0:
        return -1
    if kind == 1:
        return draw(_SMALL)
    origin = robot if kind == 2 else int(_pick(draw, ids))  # type: ignore[call-overload]
    return _encoded(origin, draw(_SMALL))


def _intent(draw: st.DrawFn, free: frozenset[Cell], path: tuple[Cell, ...]) -> tuple[Cell, ...]:
    """A previous announcement: the path wanted now (the wrapper's steady state: it waited
    last tick with this path), another path from the robot's cell (as the wrapper makes
    them), after a slip (first cell a neighbour or anywhere), empty, or arbitrary cells."""
    cell = path[0]
    kind = ("path", "path", "held", "held", "slipped", "elsewhere", "empty", "arbitrary")[
        draw(_INDEX) % 8
    ]
    if kind == "path":
        return path
    if kind == "held":
        return _walk(free, cell, draw(_TURNS))
    if kind == "slipped":
        options = [n for n in _nbrs(cell) if n in free] or [cell]
        return _walk(free, _pick(draw, options), draw(_TURNS))  # type: ignore[arg-type]
    if kind == "elsewhere":
        return _walk(free, _pick(draw, sorted(free)), draw(_TURNS))  # type: ignore[arg-type]
    if kind == "empty":
        return ()
    return tuple(draw(_ANYWHERE))


@st.composite
def ticks(
    draw: st.DrawFn,
    *,
    deaf: bool = False,
    failed: bool = False,
    meet: bool = False,
    meet_changes: bool = False,
) -> Tick:
    """One tick: a grid of at most 5x5, 2..8 robots on distinct free cells (ids 0..12, any
    order), each with a wanted path of 1..4 cells and a previous announcement. ``meet``:
    team robots meeting in cells near them, the same cell last tick and now, or (also
    ``meet_changes``) a meeting cell that may have changed since the announcement."""
    rows = 2 + draw(_INDEX) % 4
    cols = 2 + draw(_INDEX) % 4
    all_cells = [(r, c) for r in range(rows) for c in range(cols)]
    full = 2 ** len(all_cells) - 1
    # No walls, about one cell in four, or about one in eight (masks and-ed together).
    walls = 0
    for _ in range((0, 2, 3)[draw(_INDEX) % 3]):
        walls = (walls if walls else full) & draw(_MASK)
    wall = _bits(walls, len(all_cells))
    free = frozenset(c for c, w in zip(all_cells, wall, strict=True) if not w)
    if len(free) < 2:
        free = frozenset(all_cells)
    n = 2 + draw(_INDEX) % (min(8, len(free)) - 1)
    spare = sorted(free)
    cells = [spare.pop(draw(_INDEX) % len(spare)) for _ in range(n)]
    numbers = list(range(13))
    ids = [numbers.pop(draw(_INDEX) % len(numbers)) for _ in range(n)]
    # Flags from masks: a robot is stuck in 1 of 4, failed in 1 of 4, holds in 1 of 4 stays.
    stuck = _bits(draw(_INDEX) & draw(_INDEX), n)
    down = _bits(draw(_INDEX) & draw(_INDEX), n)
    holds = _bits(draw(_INDEX) & draw(_INDEX), n)
    bots = []
    for k, (robot, cell) in enumerate(zip(ids, cells, strict=True)):
        path = _walk(free, cell, draw(_TURNS))
        m_cell: Cell | None = None
        m_said: Cell | None = None
        if meet:
            # Meeting cells near where the robots are, so that partners do contest them.
            spots = [None, cell, path[-1], path[-1], path[min(1, len(path) - 1)], *_nbrs(cell)]
            m_cell = _pick(draw, spots)  # type: ignore[assignment]
            m_said = m_cell
            if meet_changes:
                m_said = _pick(draw, [m_cell, m_cell, None, *spots])  # type: ignore[assignment]
        bots.append(
            Bot(
                robot=robot,
                cell=cell,
                path=path,
                priority=_priority(draw, robot, ids),
                hold=len(path) == 1 and holds[k],
                intent=_intent(draw, free, path),
                ann_priority=_priority(draw, robot, ids),
                yields=_pick(draw, [None, None, *ids, 13]),  # type: ignore[arg-type]
                stuck=stuck[k],
                meet=m_said,
                want_meet=m_cell,
                wants=_walk(free, path[-1], draw(_TURNS))[1:] if stuck[k] else (),
                failed=failed and down[k],
            )
        )
    pairs = [frozenset(p) for p in itertools.combinations(ids, 2)]
    lost: frozenset[frozenset[int]] = frozenset()
    if deaf:
        mask = _bits(draw(st.integers(0, 2**28 - 1)), len(pairs))
        lost = frozenset(p for p, off in zip(pairs, mask, strict=True) if off)
    return Tick(free=free, bots=tuple(bots), deaf=lost)


# -- tiny named fixtures ---------------------------------------------------------------------

CORRIDOR_POCKET = _grid(
    ".......",
    "###.###",
)
"""A one-cell corridor with a side pocket under its middle."""

LOOP = _grid(
    ".....",
    ".###.",
    ".....",
)
"""A corridor whose two ends are joined by a loop around a block."""

DEAD_END = _grid("....")
"""A one-cell dead end: two robots in it cannot swap."""

TWO_ROOMS = _grid(
    "...#...",
    ".......",
    "...#...",
)
"""Two 3x3 rooms joined by one door cell (1, 3)."""


# -- one-tick properties ---------------------------------------------------------------------


@seed(1401)
@settings(max_examples=600, deadline=None, database=None)
@given(ticks())
def test_one_tick_everyone_heard(t: Tick) -> None:
    """Every sensed robot's share is known (radio range >= 2): the full guarantee."""
    check(t)


@seed(1402)
@settings(max_examples=400, deadline=None, database=None)
@given(ticks(deaf=True))
def test_one_tick_some_pairs_deaf(t: Tick) -> None:
    """Some pairs lack each other's share (symmetrically): still safe."""
    check(t)


@seed(1403)
@settings(max_examples=300, deadline=None, database=None)
@given(ticks(deaf=True, failed=True))
def test_one_tick_failed_bodies(t: Tick) -> None:
    """Failed robots are obstacles: nobody enters their cells, they never move."""
    check(t)


@seed(1406)
@settings(max_examples=300, deadline=None, database=None)
@given(ticks(deaf=True, meet=True))
def test_one_tick_meeting_partners(t: Tick) -> None:
    """Team partners may share a cell that both announced (their meeting cell unchanged
    since last tick); any other sharing is a collision."""
    check(t)


@seed(1407)
@settings(max_examples=300, deadline=None, database=None, phases=NO_SHRINK)
@given(ticks(deaf=True, meet=True, meet_changes=True))
def test_one_tick_meeting_cell_changed(t: Tick) -> None:
    """The same with a meeting cell that changed since the announcement (a team robot's
    plan shrinks to two cells when it arrives: its meet goes from None to the cell). This
    search found the bug below (fixed: both sides now use the meets announced last tick)."""
    check(t)


MEET_ASYMMETRY = (  # the bug the regressions below keep fixed
    "the partner exception compared this robot's meet of THIS tick (want.meet) with the "
    "other's meet announced LAST tick (Other.meet), in _View.shareable and _View.wins; the "
    "other robot evaluates the mirror image, so the two evaluate different predicates: a "
    "robot that starts meaning to meet at c enters c although its partner has just stopped "
    "meaning to (and outranks it, or is leaving c)"
)


def test_meet_both_enter_one_empty_cell() -> None:
    """Robot 1 announced meet (0, 1) last tick, now goes through it; robot 0 means to meet
    there now (announced no meet). Robot 1 outranks: both are commanded into (0, 1)."""
    c = (0, 1)
    t = Tick(
        free=_grid("..."),
        bots=(
            Bot(robot=0, cell=(0, 0), path=((0, 0), c), priority=1, intent=((0, 0), c),
                ann_priority=1, meet=None, want_meet=c),
            Bot(robot=1, cell=(0, 2), path=((0, 2), c, (0, 0)), priority=5,
                intent=((0, 2), c), ann_priority=5, meet=c, want_meet=None),
        ),
    )  # fmt: skip
    check(t)


def test_meet_enters_a_cell_its_holder_leaves() -> None:
    """Robot 2 stands at (1, 0) and announced meet there, and no longer means to; robot 1
    means to meet there now (announced no meet) and asks for the cell: robot 2 gives way and
    robot 1 is commanded into (1, 0) while robot 2 still holds it (a follow move, contact)."""
    c = (1, 0)
    t = Tick(
        free=_grid(".", ".", "."),
        bots=(
            Bot(robot=1, cell=(0, 0), path=((0, 0), c), intent=((0, 0), c), meet=None,
                want_meet=c),
            Bot(robot=2, cell=c, path=(c,), intent=(c,), meet=c, want_meet=None),
        ),
    )  # fmt: skip
    check(t)


def test_oracle_sees_a_collision() -> None:
    """The oracle is not vacuous: two robots commanded into one cell are reported."""
    t = Tick(
        free=DEAD_END,
        bots=(
            Bot(robot=0, cell=(0, 0), path=((0, 0), (0, 1))),
            Bot(robot=1, cell=(0, 2), path=((0, 2), (0, 1))),
        ),
    )
    assert not violations(t, {i: d.action for i, d in decisions(t).items()})
    assert any("both end in (0, 1)" in v for v in violations(t, {0: "E", 1: "W"}))
    side = Tick(free=DEAD_END, bots=(Bot(robot=0, cell=(0, 1), path=((0, 1),)), t.bots[1]))
    assert any("swap" in v for v in violations(side, {0: "E", 1: "W"}))
    assert any("held by robot 1" in v for v in violations(side, {0: "E", 1: "stay"}))
    assert any("is not pushed" in v for v in violations(side, {0: "W", 1: "stay"}))


def test_head_on_contest_has_one_winner() -> None:
    """Two robots announced the same empty cell: the higher (priority, -id) enters it."""
    t = Tick(
        free=DEAD_END,
        bots=(
            Bot(robot=3, cell=(0, 0), path=((0, 0), (0, 1)), priority=2,
                intent=((0, 0), (0, 1)), ann_priority=2),
            Bot(robot=5, cell=(0, 2), path=((0, 2), (0, 1)), priority=2,
                intent=((0, 2), (0, 1)), ann_priority=2),
        ),
    )  # fmt: skip
    got = decisions(t)
    assert (got[3].action, got[5].action) == ("E", "stay")
    assert not violations(t, {i: d.action for i, d in got.items()})


# -- several ticks through the wrapper -------------------------------------------------------


def _bfs(free: frozenset[Cell], start: Cell, goal: Cell) -> tuple[Cell, ...]:
    """A shortest path (N, S, W, E tie order) ignoring other robots, as a lone mind plans."""
    prev: dict[Cell, Cell | None] = {start: None}
    queue = deque([start])
    while queue:
        c = queue.popleft()
        if c == goal:
            break
        for n in _nbrs(c):
            if n in free and n not in prev:
                prev[n] = c
                queue.append(n)
    if goal not in prev:
        return (start,)
    out = [goal]
    while out[-1] != start:
        step = prev[out[-1]]
        assert step is not None
        out.append(step)
    return tuple(reversed(out))


@dataclass
class Runner:
    """Lockstep robots through ``steer`` with a lone-planning inner mind: Obs and inbox as the
    sim and the bus make them; a commanded move succeeds unless ``slip`` says otherwise."""

    free: frozenset[Cell]
    cells: dict[int, Cell]
    goals: dict[int, Cell]
    radio_d2: float = float("inf")
    knows_map: bool = True  # else the rule sees only this tick's readings (the 4 neighbours)
    tick: int = 0
    steering: dict[int, Steering] = field(default_factory=dict)
    shares: dict[int, Share] = field(default_factory=dict)
    done: dict[int, int] = field(default_factory=dict)  # robot -> tick it reached its goal
    stuck_seen: set[int] = field(default_factory=set)

    def _map(self) -> dict[str, np.ndarray]:
        """The robot's free-cell map (it knows the building), where ``steer`` takes one."""
        if not self.knows_map or "free_map" not in inspect.signature(steer).parameters:
            return {}
        rows = 1 + max(r for r, _ in self.free)
        cols = 1 + max(c for _, c in self.free)
        grid = np.zeros((rows, cols), dtype=bool)
        for c in self.free:
            grid[c] = True
        return {"free_map": grid}

    def step(self, slip: Callable[[int], bool] = lambda _: False) -> list[str]:
        k = self.tick
        cells = dict(self.cells)
        commands: dict[int, str] = {}
        new_shares: dict[int, Share] = {}
        bots = []
        for i in sorted(cells):
            c = cells[i]
            if c == self.goals[i] and i not in self.done:
                self.done[i] = k
            satisfied = i in self.done
            plan = (c,) if satisfied else _bfs(self.free, c, self.goals[i])
            action = _ACTION_OF[(plan[1][0] - c[0], plan[1][1] - c[1])] if len(plan) > 1 else "stay"
            near = [j for j in sorted(cells) if j != i and _d2(cells[j], c) <= SENSE_D2]
            obs = Obs(
                tick=k,
                robot=i,
                pose=(c[1] + 0.5, c[0] + 0.5, 0.0),
                cell=c,
                readings=tuple(
                    Reading(cell=x, free=x in self.free)
                    for x in sorted({c, *_nbrs(c)})
                    if x[0] >= 0 and x[1] >= 0
                ),
                robots=tuple(Seen(robot=j, cell=cells[j]) for j in near),
            )
            inbox = tuple(
                s for j, s in sorted(self.shares.items())
                if j != i and _d2(cells[j], c) <= self.radio_d2
            )  # fmt: skip
            cmd = Cmd(tick=k, robot=i, action=action, done=satisfied)
            status = Status(
                tick=k,
                robot=i,
                dfa_state=1 if satisfied else 0,
                verdict="good" if satisfied else "inconclusive",
                outcome="satisfied" if satisfied else "running",
                mode="plan",
                plan=plan,
            )
            before = self.steering.get(i, Steering())
            after, out_cmd, out_share, _ = steer(
                before, obs, inbox, cmd, Share(tick=k, robot=i), status, **self._map()
            )
            self.steering[i] = after
            new_shares[i] = out_share
            commands[i] = out_cmd.action
            if out_share.stuck:
                self.stuck_seen.add(i)
            # The oracle's view of this tick, rebuilt from the messages the robot had.
            prev = self.shares.get(i)
            bots.append(
                Bot(
                    robot=i,
                    cell=c,
                    path=plan[:2] if action != "stay" else (c,),
                    priority=0,
                    intent=() if prev is None else prev.intent,
                    yields=None if prev is None else prev.yields,
                    wants=tuple(getattr(prev, "wants", ())),
                )
            )
        deaf = frozenset(
            frozenset(p)
            for p in itertools.combinations(cells, 2)
            if _d2(cells[p[0]], cells[p[1]]) > self.radio_d2
        )
        bad = [
            f"tick {k}: {v}"
            for v in violations(
                Tick(free=self.free, bots=tuple(bots), deaf=deaf), commands, wants=False
            )
        ]
        for i, a in commands.items():
            if a != "stay" and not slip(i):
                self.cells[i] = target(cells[i], a)
        if len(set(self.cells.values())) != len(self.cells):
            bad.append(f"tick {k}: two robots in one cell: {self.cells}")
        self.shares = new_shares
        self.tick += 1
        return bad


@st.composite
def runs(draw: st.DrawFn) -> tuple[frozenset[Cell], dict[int, Cell], dict[int, Cell], int]:
    rows = draw(st.integers(2, 4))
    cols = draw(st.integers(3, 5))
    all_cells = [(r, c) for r in range(rows) for c in range(cols)]
    wall = draw(st.lists(st.integers(0, 4).map(lambda x: x == 0), min_size=len(all_cells),
                         max_size=len(all_cells)))  # fmt: skip
    free = frozenset(c for c, w in zip(all_cells, wall, strict=True) if not w)
    if len(free) < 3:
        free = frozenset(all_cells)
    n = draw(st.integers(2, min(5, len(free) - 1)))
    starts = draw(st.permutations(sorted(free)))[:n]
    goals = [draw(st.sampled_from(sorted(free))) for _ in range(n)]
    return (
        free,
        dict(enumerate(starts)),
        dict(enumerate(goals)),
        draw(st.integers(0, 2**31 - 1)),
    )


@seed(1404)
@settings(max_examples=60, deadline=None, database=None)
@given(runs())
def test_several_ticks_never_collide(case: tuple) -> None:
    """A few lockstep ticks, moves applied exactly: never two robots in one cell, no swap."""
    free, starts, goals, _ = case
    r = Runner(free=free, cells=dict(starts), goals=goals)
    for _ in range(12):
        bad = r.step()
        assert not bad, f"{bad}\nstarts={starts} goals={goals} free={sorted(free)}"


@seed(1405)
@settings(max_examples=60, deadline=None, database=None)
@given(runs())
def test_several_ticks_with_slips_never_collide(case: tuple) -> None:
    """Commanded moves sometimes fail (the body slips and stays): announcements go stale, the
    rule must stay safe."""
    free, starts, goals, s = case
    rng = np.random.default_rng(s)
    r = Runner(free=free, cells=dict(starts), goals=goals)
    for _ in range(12):
        bad = r.step(slip=lambda _: bool(rng.random() < 0.3))
        assert not bad, f"{bad}\nstarts={starts} goals={goals} free={sorted(free)}"


# -- liveness smoke tests (not proofs) -------------------------------------------------------


def _run_until_done(r: Runner, bound: int) -> None:
    for _ in range(bound):
        bad = r.step()
        assert not bad, bad
        if len(r.done) == len(r.cells):
            return
    pytest.fail(f"after {bound} ticks: cells {r.cells}, goals {r.goals}, done {r.done}")


def test_head_on_in_a_corridor_with_a_pocket() -> None:
    r = Runner(free=CORRIDOR_POCKET, cells={0: (0, 0), 1: (0, 6)}, goals={0: (0, 6), 1: (0, 0)})
    _run_until_done(r, 40)


def test_head_on_in_a_corridor_with_a_pocket_ids_swapped() -> None:
    r = Runner(free=CORRIDOR_POCKET, cells={1: (0, 0), 0: (0, 6)}, goals={1: (0, 6), 0: (0, 0)})
    _run_until_done(r, 40)


def test_waiting_on_a_decided_robot_is_not_a_fixed_point() -> None:
    """Regression (a deadlock found here, fixed in c656a50): robot 1 gave way to robot 0
    earlier; robot 0 has since reached its goal on robot 1's path and stands (priority -1).
    Nothing may stay as it is: either someone moves, or robot 1 tells robot 0 that it needs
    the cell, or it stops giving way (a decided give-way used to hold for ever here)."""
    t = Tick(
        free=_grid("...", "..."),
        bots=(
            Bot(robot=0, cell=(0, 1), path=((0, 1),), priority=-1,
                intent=((0, 1),), ann_priority=-1),
            Bot(robot=1, cell=(0, 0), path=((0, 0), (0, 1), (0, 2)), priority=3,
                intent=((0, 0),), ann_priority=3, yields=0),
        ),
    )  # fmt: skip
    got = decisions(t)
    assert not violations(t, {i: d.action for i, d in got.items()})
    moved = any(d.action != "stay" for d in got.values())
    asks = (0, 1) in got[1].intent[1:] + tuple(getattr(got[1], "wants", ()))
    assert moved or asks or got[1].yields != 0


def test_head_on_in_a_corridor_with_a_pocket_readings_only() -> None:
    """Without a map (only this tick's readings, the 4 neighbours: a DICE robot) the side
    cell is found as the robots come to it."""
    r = Runner(
        free=CORRIDOR_POCKET,
        cells={0: (0, 0), 1: (0, 6)},
        goals={0: (0, 6), 1: (0, 0)},
        knows_map=False,
    )
    _run_until_done(r, 40)


def test_waiting_on_a_decided_robot_ends_through_steer() -> None:
    """The same state through the wrapper: robot 1 reaches its goal past robot 0."""
    r = Runner(free=_grid("...", "..."), cells={0: (0, 1), 1: (0, 0)}, goals={0: (0, 1), 1: (0, 2)})
    waited = _encoded(1, 3)
    r.done[0] = 0
    r.tick = 4
    r.steering[0] = Steering(
        announced=Announced(intent=((0, 1),), priority=-1), since=0, cell=(0, 1), dfa_state=1
    )
    r.steering[1] = Steering(
        announced=Announced(intent=((0, 0),), priority=waited, yields=0),
        since=0,
        cell=(0, 0),
        dfa_state=0,
        goal=(0, 2),
    )
    r.shares = {
        0: Share(tick=3, robot=0, intent=((0, 1),), priority=-1),
        1: Share(tick=3, robot=1, intent=((0, 0),), priority=waited, yields=0),
    }
    _run_until_done(r, 20)


def test_head_on_with_a_loop_around() -> None:
    r = Runner(free=LOOP, cells={0: (0, 0), 1: (0, 4)}, goals={0: (0, 4), 1: (0, 0)})
    _run_until_done(r, 40)


def test_two_robots_cross_a_door_each_way() -> None:
    r = Runner(
        free=TWO_ROOMS,
        cells={0: (1, 1), 1: (1, 5), 2: (0, 1), 3: (2, 5)},
        goals={0: (1, 5), 1: (1, 1), 2: (2, 5), 3: (0, 1)},
    )
    _run_until_done(r, 60)


def test_a_cycle_of_robots_giving_way_resolves() -> None:
    """Six robots on an open 2x4 grid (found by a random search and shrunk by hypothesis)."""
    r = Runner(
        free=_grid("....", "...."),
        cells={0: (0, 0), 1: (0, 1), 2: (0, 2), 3: (0, 3), 4: (1, 0), 5: (1, 1)},
        goals={0: (0, 0), 1: (0, 1), 2: (0, 2), 3: (1, 0), 4: (0, 3), 5: (1, 1)},
    )
    _run_until_done(r, 80)


def test_dead_end_swap_is_reported_stuck_and_never_collides() -> None:
    """Two robots that must swap in a one-cell dead end: impossible; the rule must say so
    (a stuck flag) and never command them through each other."""
    r = Runner(free=DEAD_END, cells={0: (0, 0), 1: (0, 1)}, goals={0: (0, 3), 1: (0, 0)})
    for _ in range(30):
        assert not r.step()
    assert r.stuck_seen
