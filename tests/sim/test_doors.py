"""Doors: exact exponential switching, seeding, one-way walls in pymunk, and Obs.doors."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from tlswarm.core.grid import Grid
from tlswarm.sim.doors import DoorChain, DoorSpec, door_edges, overlaps
from tlswarm.sim.process import ObsEncoder
from tlswarm.sim.world import RobotSetup, World, make_noise
from tlswarm.wire.codec import decode, encode
from tlswarm.wire.messages import Door, Obs

# A corridor (row 2, columns 3..5) between two rooms; the door guards the corridor's cells.
MAP = "\n".join(
    [
        "#########",
        "#..###..#",
        "#.......#",
        "#..###..#",
        "#########",
    ]
)
CORRIDOR = ((2, 3), (2, 4), (2, 5))
NEVER = 1e-9  # a rate per minute that never fires within a test


def world(start, *, open_, open_rate=NEVER, close_rate=NEVER, seed=0, period=0.1) -> World:
    door = DoorSpec(
        name="d", cells=CORRIDOR, open_rate=open_rate, close_rate=close_rate, open=open_
    )
    return World(
        grid=Grid.parse(MAP),
        cell_size=1.0,
        control_period=period,
        robots=(RobotSetup(id=0, start=start),),
        doors=(door,),
        seed=seed,
    )


def drive(w: World, actions: list[str], seed: int = 0):
    noise = make_noise(seed, [0])
    state, obs = w.reset(noise)
    states, all_obs = [state], [obs]
    for a in actions:
        state, obs = w.step(state, {0: a}, noise)
        states.append(state)
        all_obs.append(obs)
    return states, all_obs


# ---- the chain --------------------------------------------------------------------------


@pytest.mark.parametrize(("to_open", "to_close"), [(0.6, 0.3), (0.3, 0.6), (0.5, 0.5)])
def test_long_run_open_fraction_and_exponential_holding_times(to_open, to_close):
    spec = DoorSpec(name="d", cells=((0, 0),), open_rate=to_open, close_rate=to_close)
    chain = DoorChain([spec], seed=11)
    horizon = 20_000.0  # minutes: ~ 8000 switches
    chain.advance(horizon)
    times = np.array([0.0] + [t for t, _, _ in chain.switches] + [horizon])
    opened = [True] + [now for _, _, now in chain.switches]  # state on each interval
    spans = np.diff(times)
    frac = float(spans[np.array(opened)].sum() / horizon)
    p = to_open / (to_open + to_close)
    # Asymptotic variance of the open-time average of a two-state chain: 2 p (1-p) / (q T),
    # q = sum of rates; 5 standard deviations (the seed is fixed, so this cannot flake).
    sd = math.sqrt(2 * p * (1 - p) / ((to_open + to_close) * horizon))
    assert abs(frac - p) < 5 * sd
    # Holding times (the last interval is cut by the horizon): exponential with the rates.
    held = spans[1:-1]
    state = np.array(opened[1:-1])
    assert stats.kstest(held[state], "expon", args=(0, 1 / to_close)).pvalue > 1e-3
    assert stats.kstest(held[~state], "expon", args=(0, 1 / to_open)).pvalue > 1e-3
    # ... and not per-tick Bernoulli: the switch times are not on any grid
    assert len({round(t * 10) / 10 for t in times[1:20]}) == 19
    assert not np.allclose(times[1:20] * 10, np.round(times[1:20] * 10))


def test_the_chain_is_seeded_and_doors_do_not_share_streams():
    a = DoorSpec(name="a", cells=((0, 0),), open_rate=1.0, close_rate=2.0)
    b = DoorSpec(name="b", cells=((0, 1),), open_rate=1.0, close_rate=2.0)
    one, same, other = DoorChain([a], 5), DoorChain([a], 5), DoorChain([a], 6)
    for c in (one, same, other):
        c.advance(50.0)
    assert one.switches == same.switches
    assert one.switches != other.switches
    both = DoorChain([a, b], 5)
    both.advance(50.0)
    assert [s for s in both.switches if s[1] == "a"] == one.switches  # a second door: a unchanged
    with pytest.raises(ValueError):
        one.advance(10.0)  # time never goes back


def test_a_door_starts_as_given_and_holds_between_switches():
    spec = DoorSpec(name="d", cells=((0, 0),), open_rate=0.5, close_rate=0.5, open=False)
    chain = DoorChain([spec], 1)
    assert chain.advance(0.0) == (False,)
    first = chain._next[0]
    assert chain.advance(first * 0.999) == (False,)
    assert chain.advance(first) == (True,)


def test_bad_door_specs_are_refused():
    with pytest.raises(ValueError):
        DoorSpec(name="d", cells=(), open_rate=1.0, close_rate=1.0)
    with pytest.raises(ValueError):
        DoorSpec(name="d", cells=((0, 0),), open_rate=0.0, close_rate=1.0)
    with pytest.raises(ValueError):
        World(
            grid=Grid.parse(MAP),
            cell_size=1.0,
            control_period=0.1,
            robots=(RobotSetup(id=0, start=(2, 1)),),
            doors=(DoorSpec(name="d", cells=((0, 0),), open_rate=1.0, close_rate=1.0),),
        )


# ---- geometry ---------------------------------------------------------------------------


def test_door_edges_are_the_corridor_mouths():
    edges = door_edges(Grid.parse(MAP), CORRIDOR)
    # west mouth between (2,2) and (2,3): lattice column 3, rows 2..3; east mouth column 6
    assert edges == [((2, 3), (3, 3)), ((2, 6), (3, 6))]


def test_overlap_margin():
    assert overlaps([(2, 3)], 3.5, 2.5, 0.3)  # centred inside
    assert not overlaps([(2, 3)], 2.5, 2.5, 0.3)  # centred next to it
    assert not overlaps([(2, 3)], 3.0 - 0.29, 2.5, 0.3)  # stopped at the wall: touches only
    assert overlaps([(2, 3)], 3.0 - 0.2, 2.5, 0.3)  # a body a tenth of a cell in


# ---- pymunk: closed doors stop entering, never leaving -----------------------------------


def test_a_closed_door_blocks_a_robot_and_an_open_one_does_not():
    closed, _ = drive(world((2, 2), open_=False), ["E"] * 4)
    assert [s.robot(0).cell for s in closed] == [(2, 2)] * 5
    x = closed[-1].robot(0).pose[0]
    assert 2.6 < x < 2.71  # pressed against the door's wall at column 3, not through it
    opened, _ = drive(world((2, 2), open_=True), ["E"] * 4)
    assert [s.robot(0).cell for s in opened] == [(2, 2), (2, 3), (2, 4), (2, 5), (2, 6)]


def test_a_robot_inside_a_closed_door_can_move_and_leave_by_either_end():
    east, _ = drive(world((2, 4), open_=False), ["E", "E", "E"])
    assert [s.robot(0).cell for s in east] == [(2, 4), (2, 5), (2, 6), (2, 7)]
    west, _ = drive(world((2, 4), open_=False), ["W", "W", "E", "E"])
    # out at (2, 2), then the closed door stops it going back in
    assert [s.robot(0).cell for s in west] == [(2, 4), (2, 3), (2, 2), (2, 2), (2, 2)]


def test_the_walls_follow_the_chain_tick_by_tick():
    # Fast switching (rates per minute, 6 s periods): a robot bouncing in and out of the door
    # enters exactly on the ticks whose Obs showed the door open.
    w = world((2, 2), open_=True, open_rate=4.0, close_rate=4.0, seed=3, period=6.0)
    noise = make_noise(3, [0])
    state, obs = w.reset(noise)
    seen = {True: 0, False: 0}
    for _ in range(120):
        here = state.robot(0).cell
        door_open = obs[0].doors[0].open
        action = "E" if here == (2, 2) else "W"
        state, obs = w.step(state, {0: action}, noise)
        if here == (2, 2):
            seen[door_open] += 1
            assert state.robot(0).cell == ((2, 3) if door_open else (2, 2))
        else:
            assert state.robot(0).cell == (2, 2)  # leaving always works
    assert seen[True] > 10 and seen[False] > 10
    switches = [s for s in w._chain.switches]
    assert len(switches) > 20


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_obs_reports_every_door_and_encodes_like_the_codec(seed):
    w = world((2, 1), open_=True, open_rate=3.0, close_rate=3.0, seed=seed, period=5.0)
    noise = make_noise(seed, [0])
    state, obs = w.reset(noise)
    encoder = ObsEncoder()
    for _ in range(10):
        o = obs[0]
        assert o.doors == (Door(cell=CORRIDOR[0], open=state.doors[0]),)
        assert encoder.encode(o) == encode(o)
        assert decode(Obs, encode(o)) == o
        state, obs = w.step(state, {0: "E"}, noise)


def test_a_world_without_doors_reports_none_and_keeps_its_shapes():
    w = World(
        grid=Grid.parse(MAP),
        cell_size=1.0,
        control_period=0.1,
        robots=(RobotSetup(id=0, start=(2, 1)),),
    )
    noise = make_noise(0, [0])
    state, obs = w.reset(noise)
    shapes = len(w.space.shapes)
    state, obs = w.step(state, {0: "E"}, noise)
    assert state.doors == () and obs[0].doors == ()
    assert len(w.space.shapes) == shapes
    assert all(s.collision_type == 0 for s in w.space.shapes)


def test_the_exemption_is_per_robot():
    # One robot leaves the closed door by its west mouth while another is stopped at its east
    # mouth in the same periods: the door lets through only the body that was inside.
    door = DoorSpec(name="d", cells=CORRIDOR, open_rate=NEVER, close_rate=NEVER, open=False)
    w = World(
        grid=Grid.parse(MAP),
        cell_size=1.0,
        control_period=0.1,
        robots=(RobotSetup(id=0, start=(2, 4)), RobotSetup(id=1, start=(2, 6))),
        doors=(door,),
    )
    noise = make_noise(0, [0, 1])
    state, _ = w.reset(noise)
    cells = []
    for _ in range(3):
        state, _ = w.step(state, {0: "W", 1: "W"}, noise)
        cells.append((state.robot(0).cell, state.robot(1).cell))
    assert cells == [((2, 3), (2, 6)), ((2, 2), (2, 6)), ((2, 1), (2, 6))]
