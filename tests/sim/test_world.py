"""The pymunk world: moves, walls, collisions, slip, failures, wall segments and determinism."""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tlswarm.core.grid import MOVES, Grid
from tlswarm.sim import checks
from tlswarm.sim.world import Physics, RobotSetup, World, make_noise, wall_segments
from tlswarm.wire.codec import encode
from tlswarm.wire.messages import Obs, Reading

ROOT = Path(__file__).resolve().parents[2]

OPEN = "\n".join(["#########"] + ["#.......#"] * 5 + ["#########"])
RADIUS = Physics().radius


def make_world(starts, text=OPEN, **kw) -> World:
    robots = tuple(RobotSetup(id=i, start=s, comm_range=3.0) for i, s in enumerate(starts))
    return World(grid=Grid.parse(text), cell_size=1.0, control_period=0.1, robots=robots, **kw)


def run(world: World, plan, seed: int = 0):
    """Step ``plan`` (a list of {robot: action}); the list of states after each tick."""
    noise = make_noise(seed, [r.id for r in world.robots])
    state, _ = world.reset(noise)
    states = [state]
    for actions in plan:
        state, _ = world.step(state, actions, noise)
        states.append(state)
    return states


def min_gap(state) -> float:
    """Smallest centre distance minus the two radii over every pair (negative = overlap)."""
    poses = [r.pose for r in state.robots]
    return min(
        math.dist(poses[i][:2], poses[j][:2]) - 2 * RADIUS
        for i in range(len(poses))
        for j in range(i + 1, len(poses))
    )


@pytest.mark.parametrize("move", list(MOVES))
def test_a_move_arrives_at_the_neighbour_centre_in_one_period(move):
    world = make_world([(3, 4)])
    dr, dc = MOVES[move]
    (_, after) = run(world, [{0: move}])
    robot = after.robot(0)
    assert robot.cell == (3 + dr, 4 + dc)
    x, y, _ = robot.pose
    assert (x, y) == pytest.approx(world.centre(robot.cell), abs=1e-6)
    assert after.time == pytest.approx(0.1)


def test_a_tour_of_moves_ends_where_the_grid_says():
    world = make_world([(1, 1)])
    tour = ["E"] * 6 + ["S"] * 4 + ["W"] * 6 + ["N"] * 4
    states = run(world, [{0: m} for m in tour])
    cell = (1, 1)
    for move, state in zip(tour, states[1:], strict=True):
        cell = (cell[0] + MOVES[move][0], cell[1] + MOVES[move][1])
        assert state.robot(0).cell == cell
    assert states[-1].robot(0).cell == (1, 1)


@pytest.mark.parametrize("move", list(MOVES))
def test_moving_into_a_wall_keeps_the_robot_in_its_cell(move):
    text = "#####\n#...#\n#.#.#\n#...#\n#####"
    world = make_world([(1, 1)] if move in "NW" else [(3, 3)], text=text)
    start = world.robots[0].start
    states = run(world, [{0: move}] * 3 + [{0: "stay"}] * 2)
    for state in states[1:4]:
        robot = state.robot(0)
        assert robot.cell == start
        x, y, _ = robot.pose
        # Stopped by the wall: the body touches it but its centre is still inside the cell.
        cx, cy = world.centre(start)
        assert abs(x - cx) <= 0.5 - RADIUS + 0.02 and abs(y - cy) <= 0.5 - RADIUS + 0.02
    # Staying brings it back to the centre.
    x, y, _ = states[-1].robot(0).pose
    assert (x, y) == pytest.approx(world.centre(start), abs=1e-6)


def test_interior_wall_block_stops_a_robot_from_each_side():
    text = "#######\n#.....#\n#..#..#\n#.....#\n#######"
    for start, move in [((2, 2), "E"), ((2, 4), "W"), ((1, 3), "S"), ((3, 3), "N")]:
        world = make_world([start], text=text)
        states = run(world, [{0: move}] * 4)
        assert all(s.robot(0).cell == start for s in states)


def test_swapping_robots_collide_and_stay_in_their_cells():
    world = make_world([(3, 3), (3, 4)])
    states = run(world, [{0: "E", 1: "W"}] * 3)
    for state in states[1:]:
        assert [r.cell for r in state.robots] == [(3, 3), (3, 4)]
        assert min_gap(state) >= -0.01


def test_two_robots_entering_one_cell_collide_and_do_not_overlap():
    world = make_world([(3, 2), (3, 4)])
    states = run(world, [{0: "E", 1: "W"}, {0: "stay", 1: "stay"}])
    after = states[1]
    # Both bodies reach the contested cell's edge of contact; they never interpenetrate.
    assert min_gap(after) >= -0.01
    for state in states[1:]:
        assert min_gap(state) >= -0.01
        xs = [r.pose[0] for r in state.robots]
        assert xs[0] < xs[1]  # they did not pass through each other


def test_a_crowd_converging_on_one_cell_does_not_overlap():
    world = make_world([(3, 3), (3, 5), (2, 4), (4, 4)])
    plan = [{0: "E", 1: "W", 2: "S", 3: "N"}] * 3 + [{i: "stay" for i in range(4)}] * 2
    for state in run(world, plan)[1:]:
        assert min_gap(state) >= -0.02
        for r in state.robots:
            assert world.grid.is_free(r.cell)


def test_slip_rate_is_the_configured_probability():
    slip, n = 0.3, 1500
    world = make_world([(3, 1)], slip=slip)
    noise = make_noise(11, [0])
    state, _ = world.reset(noise)
    slipped = 0
    for _ in range(n):
        before = state.robot(0).cell
        action = "E" if before[1] == 1 else "W"
        state, _ = world.step(state, {0: action}, noise)
        slipped += state.robot(0).cell == before
    # Binomial(n, slip): mean 450, sd ~17.7; 5 sd bounds fail with probability < 1e-6.
    sd = math.sqrt(n * slip * (1 - slip))
    assert abs(slipped - n * slip) <= 5 * sd


def test_no_slip_means_every_free_move_succeeds():
    world = make_world([(3, 1)], slip=0.0)
    states = run(world, [{0: "E"}, {0: "W"}] * 50)
    assert [s.robot(0).cell for s in states[1:]] == [(3, 2), (3, 1)] * 50


def test_a_failed_robot_holds_still_and_leaves_the_obs():
    world = make_world([(3, 3), (3, 4)])
    noise = make_noise(0, [0, 1])
    state, _ = world.reset(noise)
    state, obs = world.step(state, {0: "stay"}, noise, fail=[1])
    frozen = state.robot(1).pose
    assert state.failed == (1,) and [o.robot for o in obs] == [0]
    assert obs[0].failed == (1,) and obs[0].neighbours == ()
    for _ in range(4):  # robot 0 keeps ramming the failed body: it does not budge
        state, obs = world.step(state, {0: "E"}, noise)
        assert state.robot(1).pose == frozen
        assert state.robot(0).cell == (3, 3)
        assert obs[0].failed == (1,)


def test_step_checks_actions_and_state():
    world = make_world([(3, 3)])
    noise = make_noise(0, [0])
    state, _ = world.reset(noise)
    with pytest.raises(ValueError, match="action"):
        world.step(state, {0: "jump"}, noise)
    with pytest.raises(ValueError, match="action"):
        world.step(state, {}, noise)
    world.step(state, {0: "stay"}, noise)
    with pytest.raises(RuntimeError, match="tick 0"):
        world.step(state, {0: "stay"}, noise)  # a stale state: the space has moved on


def test_bad_world_parameters_are_refused():
    with pytest.raises(ValueError, match="not a free cell"):
        make_world([(0, 0)])
    with pytest.raises(ValueError, match="distinct"):
        World(
            grid=Grid.parse(OPEN),
            cell_size=1.0,
            control_period=0.1,
            robots=(RobotSetup(id=1, start=(1, 1)), RobotSetup(id=1, start=(1, 2))),
        )
    with pytest.raises(ValueError, match="tunnelling"):
        Physics(substeps=2, max_speed=1.5)


def test_serve_reports_the_labels_of_the_cell_only():
    world = make_world([(1, 1)], text="#####\n#ab.#\n#####")
    noise = make_noise(0, [0])
    state, _ = world.reset(noise)
    state, obs = world.step(state, {0: "serve"}, noise, serve={0: ["b", "a"]})
    assert obs[0].served == ("a",)
    state, obs = world.step(state, {0: "stay"}, noise, serve={0: ["a"]})
    assert obs[0].served == ()


def test_cell_size_scales_the_world():
    text = "#####\n#...#\n#####"
    world = World(
        grid=Grid.parse(text),
        cell_size=2.5,
        control_period=0.2,
        robots=(RobotSetup(id=0, start=(1, 1)),),
    )
    states = run(world, [{0: "E"}, {0: "E"}, {0: "E"}])
    assert [s.robot(0).cell for s in states] == [(1, 1), (1, 2), (1, 3), (1, 3)]
    assert states[2].robot(0).pose[:2] == pytest.approx((3.5 * 2.5, 1.5 * 2.5), abs=1e-6)


# ------------------------------------------------------------------ wall segments


def unit_edges(grid: Grid) -> set:
    """Brute-force oracle: every unit lattice edge between a free cell and a wall/outside."""
    rows, cols = grid.shape
    edges = set()
    for r in range(rows):
        for c in range(cols):
            if not grid.free[r, c]:
                continue
            if not grid.is_free((r - 1, c)):
                edges.add(((r, c), (r, c + 1)))
            if not grid.is_free((r + 1, c)):
                edges.add(((r + 1, c), (r + 1, c + 1)))
            if not grid.is_free((r, c - 1)):
                edges.add(((r, c), (r + 1, c)))
            if not grid.is_free((r, c + 1)):
                edges.add(((r, c + 1), (r + 1, c + 1)))
    return edges


def split(segment):
    (r0, c0), (r1, c1) = segment
    if r0 == r1:
        return {((r0, c), (r0, c + 1)) for c in range(c0, c1)}
    return {((r, c0), (r + 1, c0)) for r in range(r0, r1)}


grids = st.integers(2, 7).flatmap(
    lambda rows: st.integers(2, 7).flatmap(
        lambda cols: st.lists(
            st.lists(st.sampled_from("#.."), min_size=cols, max_size=cols),
            min_size=rows,
            max_size=rows,
        )
    )
)


@settings(max_examples=150, deadline=None)
@given(grids)
def test_wall_segments_cover_exactly_the_free_wall_edges_and_are_maximal(rows):
    text = "\n".join("".join(row) for row in rows)
    if "." not in text:
        text = "." + text[1:]
    grid = Grid.parse(text)
    segments = wall_segments(grid)
    pieces = [split(s) for s in segments]
    union = set().union(*pieces)
    assert union == unit_edges(grid)
    assert sum(len(p) for p in pieces) == len(union)  # no edge twice
    ends = {}
    for a, b in segments:
        horizontal = a[0] == b[0]
        for point in (a, b):
            ends.setdefault((horizontal, point), 0)
            ends[(horizontal, point)] += 1
    # Maximal: no two collinear segments meet end to end.
    assert all(count == 1 for count in ends.values())
    assert wall_segments(grid) == segments  # fixed order


# ------------------------------------------------------------------ obs records and determinism


def test_fast_obs_records_equal_validated_ones():
    world = checks.demo_world()
    noise = make_noise(3, [r.id for r in world.robots])
    state, obs = world.reset(noise)
    rng = np.random.default_rng(0)
    seen = list(obs)
    for _ in range(30):
        acts = {i: str(rng.choice(["N", "S", "E", "W", "stay"])) for i in state.live}
        state, obs = world.step(state, acts, noise)
        seen.extend(obs)
    for o in seen:
        fields = {f.name: getattr(o, f.name) for f in dataclasses.fields(Obs)}
        checked = Obs(**fields)
        assert checked == o and encode(checked) == encode(o)
        for reading in o.readings:
            assert Reading(cell=reading.cell, free=reading.free, labels=reading.labels) == reading


def test_two_fresh_worlds_give_identical_obs_bytes():
    first = list(checks.run_obs(checks.demo_world(), 5, 150, 9, fail_at={2: 60}))
    second = list(checks.run_obs(checks.demo_world(), 5, 150, 9, fail_at={2: 60}))
    assert checks.first_divergence(first, second) is None
    other = list(checks.run_obs(checks.demo_world(), 6, 150, 9, fail_at={2: 60}))
    assert checks.first_divergence(first, other) is not None  # the seed matters


def test_separate_processes_give_the_same_digest():
    local = checks.digest(4, 120, 2)
    outs = [
        subprocess.run(
            [
                sys.executable,
                "-m",
                "tlswarm.sim.checks",
                "--seed",
                "4",
                "--ticks",
                "120",
                "--action-seed",
                "2",
            ],
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=60,
            check=True,
        ).stdout.strip()
        for _ in range(2)
    ]
    assert outs == [local, local]


def test_noise_streams_do_not_depend_on_the_number_of_robots():
    a = make_noise(7, [0, 1, 2])
    b = make_noise(7, [2])
    assert a[2].motion.random() == b[2].motion.random()
    assert a[2].sensing.random() == b[2].sensing.random()
    c = make_noise(7, [0])
    assert c[0].motion.random() != c[0].sensing.random()
    root = np.random.SeedSequence(7)
    leaf = root.spawn(1)[0].spawn(3)[2].spawn(2)[1]  # the documented spawn tree
    assert (
        np.random.Generator(np.random.PCG64(leaf)).random()
        == make_noise(7, [2])[2].sensing.random()
    )
