"""JamWatch (sim/jam.py): exact jam ticks on hand-made runs, against a brute-force oracle."""

from __future__ import annotations

from collections.abc import Sequence

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tlswarm.core.grid import Cell
from tlswarm.sim.jam import Jam, JamWatch, parse_detail
from tlswarm.sim.world import RobotState, Service, WorldState


def state(
    tick: int,
    cells: Sequence[Cell],
    *,
    failed: Sequence[int] = (),
    served: bool = False,
    doors: tuple[bool, ...] = (),
) -> WorldState:
    robots = tuple(
        RobotState(id=i, cell=c, pose=(c[1] + 0.5, c[0] + 0.5, 0.0), failed=i in failed)
        for i, c in enumerate(cells)
    )
    services = (Service(event="a", cell=cells[0], robots=(0,)),) if served else ()
    return WorldState(tick=tick, time=tick * 0.5, robots=robots, services=services, doors=doors)


def feed(watch: JamWatch, states: Sequence[WorldState], done=None) -> list[Jam | None]:
    """Observe the states in turn (every robot commanding, not done unless ``done`` says)."""
    out = []
    for k, s in enumerate(states):
        flags = (done or {}).get(k, {r.id: False for r in s.robots if not r.failed})
        watch, jam = watch.observe(s, flags)
        out.append(jam)
    return out


A, B = ((1, 1), (1, 3)), ((1, 2), (1, 3))


def test_standing_still_jams_after_exactly_jam_ticks() -> None:
    start = state(0, A)
    jams = feed(JamWatch.start(3, start), [state(k, A) for k in range(1, 6)])
    assert jams[:2] == [None, None]
    assert jams[2] == Jam(tick=3, ticks=3, robots=((0, (1, 1)), (1, (1, 3))))
    assert jams[2].detail() == (
        "no robot made progress for 3 ticks: robot 0 at [1, 1], robot 1 at [1, 3]"
    )


def test_zero_turns_it_off() -> None:
    start = state(0, A)
    assert feed(JamWatch.start(0, start), [state(k, A) for k in range(1, 200)]) == [None] * 199


def test_a_move_restarts_the_count() -> None:
    start = state(0, A)
    # ticks 1, 2 still; 3 moves to a new configuration; then still from 4 on: jam at 3 + 3.
    states = [state(1, A), state(2, A), state(3, B), *(state(k, B) for k in range(4, 8))]
    jams = feed(JamWatch.start(3, start), states)
    assert [j.tick if j else None for j in jams] == [None, None, None, None, None, 6, 7]


def test_back_and_forth_is_no_progress_but_no_jam() -> None:
    # A B A B ...: from tick 2 on every configuration was seen 2 ticks ago (no progress), but
    # the robots move: only standing still is a jam (shuttles in neighbouring lanes repeat too).
    start = state(0, A)
    states = [state(k, B if k % 2 else A) for k in range(1, 8)]
    watch, jams = JamWatch.start(3, start), []
    for s in states:
        watch, jam = watch.observe(s, {0: False, 1: False})
        jams.append(jam)
    assert jams == [None] * 7 and watch.still == 6
    # ... and once they stop (tick 8), the stall that began at tick 2 is a jam when they have
    # stood still for three ticks (9, 10, 11).
    more = [state(k, A) for k in range(8, 12)]
    tail = feed(watch, more)
    assert [j.tick if j else None for j in tail] == [None, None, None, 11]
    assert tail[3] == Jam(tick=11, ticks=10, robots=((0, (1, 1)), (1, (1, 3))))


def test_a_cycle_longer_than_the_window_is_not_a_jam() -> None:
    # Robot 0 goes round four cells of row 1; robot 1 stands below (1, 3): they meet there.
    cycle = [((1, c), (2, 3)) for c in (1, 2, 3, 4)]
    start = state(0, cycle[0])
    states = [state(k, cycle[k % 4]) for k in range(1, 40)]
    assert feed(JamWatch.start(3, start), states) == [None] * 39
    # ... nor one of period 4 that the window holds: the robot moves.
    assert feed(JamWatch.start(4, start), states) == [None] * 39


def test_robots_shuttling_on_their_own_are_not_jammed() -> None:
    # The same period-4 cycle with robot 1 far away: things repeat, but nobody is in anyone's
    # way (a task that goes back and forth between two places does this).
    cycle = [((1, c), (5, 3)) for c in (1, 2, 3, 4)]
    states = [state(k, cycle[k % 4]) for k in range(1, 60)]
    assert feed(JamWatch.start(4, state(0, cycle[0])), states) == [None] * 59


def test_standing_still_after_shuttling_is_a_jam() -> None:
    # The shuttle above for 20 ticks (no jam), then robot 0 stops at (1, 1) for good: the
    # stall goes on, and once the robots have stood still for 4 ticks it is a jam.
    cycle = [((1, c), (5, 3)) for c in (1, 2, 3, 4)]
    states = [state(k, cycle[k % 4]) for k in range(1, 21)]
    states += [state(k, cycle[0]) for k in range(21, 30)]
    jams = feed(JamWatch.start(4, state(0, cycle[0])), states)
    # tick 20 is cycle[0], as are 21.. (still 1 at tick 21): the fourth still tick is 24
    assert next(j for j in jams if j) == Jam(tick=24, ticks=21, robots=((0, (1, 1)), (1, (5, 3))))


def test_services_done_changes_and_doors_are_progress() -> None:
    start = state(0, A, doors=(True,))
    still = [state(k, A, doors=(True,)) for k in range(1, 3)]
    served = feed(JamWatch.start(3, start), [*still, state(3, A, served=True, doors=(True,))])
    assert served == [None] * 3  # without the service, tick 3 would have jammed
    done = {2: {0: True, 1: False}}  # robot 0 says done at tick 3 (index 2)
    states = [state(k, A, doors=(True,)) for k in range(1, 7)]
    jams = feed(JamWatch.start(3, start), states, done={**done, 3: done[2], 4: done[2], 5: done[2]})
    assert [j.tick if j else None for j in jams] == [None, None, None, None, None, 6]
    assert jams[5].robots == ((1, (1, 3)),)  # the done robot is not reported
    door = feed(JamWatch.start(3, start), [*still, state(3, A, doors=(False,))])
    assert door == [None] * 3


def test_no_jam_without_a_robot_that_is_not_done() -> None:
    start = state(0, A)
    all_done = {k: {0: True, 1: True} for k in range(10)}
    assert (
        feed(JamWatch.start(2, start), [state(k, A) for k in range(1, 11)], all_done) == [None] * 10
    )
    # Robots that sent no Cmd (the harness's robots without a mind) are not waiting either.
    silent = {k: {} for k in range(10)}
    assert (
        feed(JamWatch.start(2, start), [state(k, A) for k in range(1, 11)], silent) == [None] * 10
    )


def test_a_failed_robot_is_neither_cell_nor_culprit() -> None:
    start = state(0, A)
    states = [state(1, A), state(2, A, failed=(1,)), *(state(k, A, failed=(1,)) for k in (3, 4))]
    flags = {1: {0: False}, 2: {0: False}, 3: {0: False}}
    jams = feed(JamWatch.start(2, start), states, flags)
    # tick 2: a robot fewer is a new configuration (progress); still at 3 and 4.
    assert [j.tick if j else None for j in jams] == [None, None, None, 4]
    assert jams[3].robots == ((0, (1, 1)),)


def test_negative_jam_ticks_is_refused() -> None:
    with pytest.raises(ValueError, match="jam_ticks"):
        JamWatch(jam_ticks=-1)


def oracle(
    configs: Sequence[tuple[Cell, ...]],
    served: Sequence[bool],
    done: Sequence[frozenset[int]],
    window: int,
) -> tuple[int, int] | None:
    """(tick, ticks without progress) of the first jam by the definition, recomputed from the
    whole sequence at every tick (not incrementally): tick t >= 1 progresses iff served, the
    done set changed, or configs[t] is not among the previous ``window`` configurations. At
    tick k the stall is the run of ticks without progress ending at k; a jam needs it to be at
    least ``window`` long, some robot not done, and no change in its last ``window`` ticks."""
    if window == 0:
        return None

    def still(t: int) -> bool:
        seen = configs[max(0, t - window) : t]
        return not served[t] and done[t] == done[t - 1] and configs[t] in seen

    for k in range(1, len(configs)):
        start = k + 1
        while start > 1 and still(start - 1):
            start -= 1
        stall = range(start, k + 1)
        if len(stall) < window or len(done[k]) == len(configs[k]):
            continue
        standing = all(configs[t] == configs[t - 1] for t in range(k - window + 1, k + 1))
        if standing:
            return k, len(stall)
    return None


cells = st.sampled_from([(1, 1), (1, 2), (1, 3), (2, 1), (5, 5)])
configs_of = st.tuples(cells, cells)


@st.composite
def runs(draw):
    """A few configurations, then a run that picks among them (so that they repeat), with
    services and done flags now and then."""
    palette = draw(st.lists(configs_of, min_size=1, max_size=4))
    n = draw(st.integers(1, 40))
    picks = draw(st.lists(st.integers(0, len(palette) - 1), min_size=n, max_size=n))
    served = draw(st.lists(st.integers(0, 9).map(lambda v: v == 0), min_size=n, max_size=n))
    # The done bits (1 robot 0, 2 robot 1) change now and then, as robots finish.
    switches = draw(st.lists(st.integers(0, 3), min_size=n, max_size=n))
    values = draw(st.lists(st.integers(0, 3), min_size=n, max_size=n))
    done, bits = [], 0
    for switch, value in zip(switches, values, strict=True):
        bits = value if switch == 0 else bits
        done.append(bits)
    return [(*palette[p], s, d) for p, s, d in zip(picks, served, done, strict=True)]


@settings(max_examples=250, deadline=None)
@given(st.integers(0, 6), runs())
def test_matches_the_brute_force_oracle(window: int, steps) -> None:
    configs = [((1, 1), (1, 3))] + [(a, b) for a, b, _, _ in steps]
    served = [False] + [s for _, _, s, _ in steps]
    # done bits: 0 none, 1 robot 0, 2 robot 1, 3 both
    done = [frozenset()] + [frozenset(i for i in (0, 1) if d >> i & 1) for *_, d in steps]
    watch = JamWatch.start(window, state(0, configs[0]))
    first = None
    for t in range(1, len(configs)):
        s = state(t, configs[t], served=served[t])
        watch, jam = watch.observe(s, {i: i in done[t] for i in (0, 1)})
        if jam is not None:
            first = (jam.tick, jam.ticks)
            assert jam.robots == tuple((i, configs[t][i]) for i in (0, 1) if i not in done[t])
            break
    assert first == oracle(configs, served, done, window)


moves = st.lists(st.sampled_from([(0, 1), (1, 0)]), min_size=1, max_size=60)


@settings(max_examples=200, deadline=None)
@given(st.integers(1, 30), moves, st.integers(0, 2))
def test_never_fires_while_a_robot_moves_on_or_walks_back(window: int, path, walker: int) -> None:
    """One robot walks a self-avoiding path (east or south steps) and back along it, one cell
    per tick, while two others stand still: its j-th step back repeats the configuration of 2j
    ticks before, never ``window`` ticks in a row."""
    cells_of = [(10, 10), (0, 40), (40, 0)]
    trail = [cells_of[walker]]
    for dr, dc in path:
        trail.append((trail[-1][0] + dr, trail[-1][1] + dc))
    route = trail + trail[-2::-1]
    watch = JamWatch.start(window, state(0, cells_of))
    for t, cell in enumerate(route[1:], start=1):
        now = list(cells_of)
        now[walker] = cell
        watch, jam = watch.observe(state(t, now), {0: False, 1: False, 2: False})
        assert jam is None, f"tick {t}"


@given(
    st.integers(0, 10_000),
    st.integers(1, 1000),
    st.lists(st.tuples(st.integers(0, 99), st.integers(0, 60), st.integers(0, 60)), max_size=5),
)
def test_the_detail_reads_back(tick: int, ticks: int, robots) -> None:
    jam = Jam(tick=tick, ticks=ticks, robots=tuple((i, (r, c)) for i, r, c in robots))
    assert parse_detail(jam.detail(), tick) == jam
    assert parse_detail(f"jammed: {jam.detail()}", tick) == jam
    assert parse_detail("max_ticks 10 reached", tick) is None
