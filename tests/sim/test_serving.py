"""Serving requests in the world: joint events need every owner at one cell in one tick."""

from __future__ import annotations

import itertools

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tlswarm.core.grid import Grid
from tlswarm.sim.world import RobotSetup, World, make_noise

# j = a joint request (owners 0 and 1), s = a solo request of robot 2, two j cells.
MAP = """
#######
#j...j#
#.s...#
#.....#
#######
"""
OWNERS = {"joint": (0, 1), "solo": (2,)}
LABELS = {"j": "joint", "s": "solo"}


def make_world(starts, owners=OWNERS) -> World:
    robots = tuple(RobotSetup(id=i, start=s, comm_range=3.0) for i, s in enumerate(starts))
    grid = Grid.parse(MAP, LABELS)
    return World(grid=grid, cell_size=1.0, control_period=0.1, robots=robots, owners=owners)


def serve_once(world: World, actions, serve, fail=()):
    noise = make_noise(0, [r.id for r in world.robots])
    state, _ = world.reset(noise)
    return world.step(state, actions, noise, serve=serve, fail=fail)


def test_a_joint_event_needs_every_owner_at_the_same_cell_serving_in_the_same_tick() -> None:
    world = make_world([(1, 1), (1, 1), (2, 2)])
    state, obs = serve_once(
        world, {0: "serve", 1: "serve", 2: "stay"}, {0: ("joint",), 1: ("joint",)}
    )
    assert [(s.event, s.cell, s.robots) for s in state.services] == [("joint", (1, 1), (0, 1))]
    served = {o.robot: o.served for o in obs}
    assert served == {0: ("joint",), 1: ("joint",), 2: ()}


def test_one_owner_alone_serves_nothing() -> None:
    world = make_world([(1, 1), (3, 3), (2, 2)])
    state, obs = serve_once(world, {0: "serve", 1: "stay", 2: "stay"}, {0: ("joint",)})
    assert state.services == ()
    assert all(o.served == () for o in obs)


def test_owners_at_two_different_request_cells_serve_nothing() -> None:
    world = make_world([(1, 1), (1, 5), (2, 2)])
    state, _ = serve_once(
        world, {0: "serve", 1: "serve", 2: "stay"}, {0: ("joint",), 1: ("joint",)}
    )
    assert state.services == ()


def test_a_non_owner_cannot_stand_in_for_an_owner() -> None:
    world = make_world([(1, 1), (3, 3), (1, 1)])
    state, _ = serve_once(
        world, {0: "serve", 1: "stay", 2: "serve"}, {0: ("joint",), 2: ("joint",)}
    )
    assert state.services == ()


def test_a_failed_owner_blocks_the_joint_event() -> None:
    world = make_world([(1, 1), (1, 1), (2, 2)])
    state, obs = serve_once(
        world, {0: "serve", 2: "stay"}, {0: ("joint",), 1: ("joint",)}, fail=[1]
    )
    assert state.services == ()
    assert [o.robot for o in obs] == [0, 2]


def test_a_solo_event_is_served_alone_only_at_a_cell_that_holds_it() -> None:
    world = make_world([(1, 1), (3, 3), (2, 2)])
    state, obs = serve_once(world, {0: "stay", 1: "stay", 2: "serve"}, {2: ("solo",)})
    assert [(s.event, s.robots) for s in state.services] == [("solo", (2,))]
    assert {o.robot: o.served for o in obs}[2] == ("solo",)
    elsewhere = make_world([(1, 1), (3, 3), (3, 2)])
    state, _ = serve_once(elsewhere, {0: "stay", 1: "stay", 2: "serve"}, {2: ("solo",)})
    assert state.services == ()


def test_serve_without_the_serve_action_does_nothing() -> None:
    world = make_world([(1, 1), (1, 1), (2, 2)])
    state, _ = serve_once(world, {0: "stay", 1: "serve", 2: "stay"}, {0: ("joint",), 1: ("joint",)})
    assert state.services == ()


def test_without_owners_every_robot_serves_what_it_asks_for() -> None:
    world = make_world([(1, 1), (1, 5), (2, 2)], owners=None)
    state, _ = serve_once(
        world, {0: "serve", 1: "serve", 2: "stay"}, {0: ("joint",), 1: ("joint",)}
    )
    assert [(s.cell, s.robots) for s in state.services] == [((1, 1), (0,)), ((1, 5), (1,))]


CELLS = [(1, 1), (1, 5), (2, 2), (3, 3)]


@settings(max_examples=40, deadline=None)
@given(
    st.lists(st.sampled_from(CELLS), min_size=3, max_size=3),
    st.lists(st.booleans(), min_size=3, max_size=3),
    st.lists(st.sampled_from(["joint", "solo"]), min_size=3, max_size=3),
)
def test_served_exactly_when_the_rule_says_so(starts, serving, asks) -> None:
    """Oracle: an event is served iff every owner asks for it with "serve" from one cell that
    holds it; the robots listed are exactly the owners."""
    grid = Grid.parse(MAP, LABELS)
    world = make_world(starts)
    actions = {i: "serve" if serving[i] else "stay" for i in range(3)}
    serve = {i: (asks[i],) for i in range(3)}
    state, obs = serve_once(world, actions, serve)
    expected = set()
    for event, owners in OWNERS.items():
        cells = {starts[i] for i in owners if serving[i] and asks[i] == event}
        if len(cells) == 1 and all(serving[i] and asks[i] == event for i in owners):
            (cell,) = cells
            if event in grid.labels_at(cell):
                expected.add((event, cell, owners))
    assert {(s.event, s.cell, s.robots) for s in state.services} == expected
    for o in obs:
        mine = sorted(e for e, _, owners in expected if o.robot in owners)
        assert list(o.served) == mine


@pytest.mark.parametrize("order", list(itertools.permutations(range(3))))
def test_services_are_listed_by_lowest_robot_id(order) -> None:
    world = make_world([(1, 1), (1, 1), (2, 2)])
    actions = {i: "serve" for i in order}
    state, _ = serve_once(world, actions, {0: ("joint",), 1: ("joint",), 2: ("solo",)})
    assert [s.robots[0] for s in state.services] == [0, 2]
