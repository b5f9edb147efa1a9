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
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np
import pytest
from hypothesis import given, seed, settings
from hypothesis import strategies as st

from tlswarm.agents.minds.steered import Steering, steer
from tlswarm.agents.minds.traffic import Announced, Decision, Want, decide, others_of
from tlswarm.wire.messages import Cmd, Obs, Reading, Seen, Share, Status

Cell = tuple[int, int]

# The oracle's own geometry (deliberately not core.grid.MOVES or minds.common).
_STEP: dict[str, Cell] = {"N": (-1, 0), "S": (1, 0), "W": (0, -1), "E": (0, 1), "stay": (0, 0)}
_ACTION_OF = {v: k for k, v in _STEP.items() if k != "stay"}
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


def violations(t: Tick, got: Mapping[int, str]) -> list[str]:
    """What the stated guarantee forbids, checked from positions and actions alone
    (``got``: every deciding robot's action)."""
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
        partners = a.want_meet == b.want_meet == a.meet == b.meet == to[i]
        if to[i] == to[j] and (i in moving or j in moving) and not partners:
            bad.append(f"robots {i}, {j}: both end in {to[i]}")
        if i in moving and to[i] == b.cell and not partners:
            bad.append(f"robot {i}: moves into {b.cell} held by robot {j}")
        if j in moving and to[j] == a.cell and not partners:
            bad.append(f"robot {j}: moves into {a.cell} held by robot {i}")
        if i in moving and j in moving and to[i] == b.cell and to[j] == a.cell:
            bad.append(f"robots {i}, {j}: swap {a.cell} <-> {b.cell}")
    for b in t.bots:
        if b.robot not in got:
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
            sticky = b.yields is not None and any(o.robot == b.yields for o in near)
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


@st.composite
def walks(draw: st.DrawFn, free: frozenset[Cell], start: Cell, most: int) -> tuple[Cell, ...]:
    """A path of adjacent free cells from ``start`` (``start`` first, up to ``most`` cells)."""
    out = [start]
    for _ in range(draw(st.integers(0, most - 1))):
        options = [n for n in _nbrs(out[-1]) if n in free]
        if not options:
            break
        out.append(draw(st.sampled_from(options)))
    return tuple(out)


@st.composite
def intents(
    draw: st.DrawFn, free: frozenset[Cell], cell: Cell, rows: int, cols: int
) -> tuple[Cell, ...]:
    """A previous announcement: as the wrapper makes it (first cell = the robot's cell), after a
    slip (first cell a neighbour or anywhere), empty, or arbitrary cells."""
    kind = draw(st.sampled_from(["held", "held", "slipped", "elsewhere", "empty", "arbitrary"]))
    if kind == "held":
        return draw(walks(free, cell, 4))
    if kind == "slipped":
        options = [n for n in _nbrs(cell) if n in free] or [cell]
        return draw(walks(free, draw(st.sampled_from(options)), 4))
    if kind == "elsewhere":
        return draw(walks(free, draw(st.sampled_from(sorted(free))), 4))
    if kind == "empty":
        return ()
    anywhere = st.tuples(st.integers(-1, rows), st.integers(-1, cols))
    return tuple(draw(st.lists(anywhere, min_size=1, max_size=4)))


@st.composite
def ticks(draw: st.DrawFn, *, deaf: bool = False, failed: bool = False, meet: bool = False) -> Tick:
    rows = draw(st.integers(2, 5))
    cols = draw(st.integers(2, 5))
    density = draw(st.sampled_from([0.0, 0.15, 0.3]))
    all_cells = [(r, c) for r in range(rows) for c in range(cols)]
    wall_flags = draw(
        st.lists(
            st.floats(0, 1).map(lambda x: x < density),
            min_size=len(all_cells),
            max_size=len(all_cells),
        )
    )
    free = frozenset(c for c, w in zip(all_cells, wall_flags, strict=True) if not w)
    if len(free) < 2:
        free = frozenset(all_cells)
    n = draw(st.integers(2, min(8, len(free))))
    cells = draw(st.permutations(sorted(free)))[:n]
    ids = sorted(draw(st.sets(st.integers(0, 12), min_size=n, max_size=n)))
    ids = draw(st.permutations(ids))
    bots = []
    for robot, cell in zip(ids, cells, strict=True):
        path = draw(walks(free, cell, 4))
        hold = len(path) == 1 and draw(st.integers(0, 5)) == 0
        intent = draw(intents(free, cell, rows, cols))
        m_cell = draw(st.sampled_from([None, *sorted(free)])) if meet else None
        bots.append(
            Bot(
                robot=robot,
                cell=cell,
                path=path,
                priority=draw(st.integers(-1, 6)),
                hold=hold,
                intent=intent,
                ann_priority=draw(st.integers(-1, 6)),
                yields=draw(st.sampled_from([None, None, *ids, 13])),
                stuck=draw(st.integers(0, 3)) == 0,
                meet=m_cell if meet and draw(st.booleans()) else None,
                want_meet=m_cell,
                failed=failed and draw(st.integers(0, 3)) == 0,
            )
        )
    pairs = [frozenset(p) for p in itertools.combinations(ids, 2)]
    lost = frozenset(p for p in pairs if draw(st.integers(0, 2)) == 0) if deaf else frozenset()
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
@settings(max_examples=400, deadline=None, database=None)
@given(ticks())
def test_one_tick_everyone_heard(t: Tick) -> None:
    """Every sensed robot's share is known (radio range >= 2): the full guarantee."""
    check(t)


@seed(1402)
@settings(max_examples=250, deadline=None, database=None)
@given(ticks(deaf=True))
def test_one_tick_some_pairs_deaf(t: Tick) -> None:
    """Some pairs lack each other's share (symmetrically): still safe."""
    check(t)


@seed(1403)
@settings(max_examples=200, deadline=None, database=None)
@given(ticks(deaf=True, failed=True))
def test_one_tick_failed_bodies(t: Tick) -> None:
    """Failed robots are obstacles: nobody enters their cells, they never move."""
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
            for v in violations(Tick(free=self.free, bots=tuple(bots), deaf=deaf), commands)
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


STICKY_WAIT = (
    "a robot that gave way to another keeps giving way (the sticky clause of _pushers: "
    "yields == o and o.cell on its path) while that robot stands on its path at its goal "
    "(decided, priority -1); it waits with intent (cell,) only, so the standing robot is "
    "never pushed: deadlock"
)


@pytest.mark.xfail(strict=True, reason=STICKY_WAIT)
def test_waiting_on_a_decided_robot_is_not_a_fixed_point() -> None:
    """Robot 1 gave way to robot 0 earlier; robot 0 has since reached its goal on robot 1's
    path and stands (priority -1). Nothing may stay as it is: either someone moves, or
    robot 1 tells robot 0 that it needs the cell, or it stops giving way."""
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


@pytest.mark.xfail(
    strict=True,
    reason="without a map (only this tick's readings: the 4 neighbours, as a DICE robot has) "
    "robot 0 gives way into the pocket, no longer senses robot 1 (3 cells away) and comes "
    "back; both end stuck, each giving way to the other, and both stand ('a dead end') "
    "although robot 0 has the whole corridor and the pocket behind it",
)
def test_head_on_in_a_corridor_with_a_pocket_readings_only() -> None:
    r = Runner(
        free=CORRIDOR_POCKET,
        cells={0: (0, 0), 1: (0, 6)},
        goals={0: (0, 6), 1: (0, 0)},
        knows_map=False,
    )
    _run_until_done(r, 40)


@pytest.mark.xfail(strict=True, reason=STICKY_WAIT)
def test_head_on_with_a_loop_around() -> None:
    r = Runner(free=LOOP, cells={0: (0, 0), 1: (0, 4)}, goals={0: (0, 4), 1: (0, 0)})
    _run_until_done(r, 40)


@pytest.mark.xfail(strict=True, reason=STICKY_WAIT)
def test_two_robots_cross_a_door_each_way() -> None:
    r = Runner(
        free=TWO_ROOMS,
        cells={0: (1, 1), 1: (1, 5), 2: (0, 1), 3: (2, 5)},
        goals={0: (1, 5), 1: (1, 1), 2: (2, 5), 3: (0, 1)},
    )
    _run_until_done(r, 60)


def test_dead_end_swap_is_reported_stuck_and_never_collides() -> None:
    """Two robots that must swap in a one-cell dead end: impossible; the rule must say so
    (a stuck flag) and never command them through each other."""
    r = Runner(free=DEAD_END, cells={0: (0, 0), 1: (0, 1)}, goals={0: (0, 3), 1: (0, 0)})
    for _ in range(30):
        assert not r.step()
    assert r.stuck_seen
