"""Generated swarm worlds: determinism, satisfiable tasks, free distinct starts, one-cell doors,
exact lower bounds (hand-checked map and an independent BFS oracle), `tlswarm world --robots`."""

from __future__ import annotations

import json
import tomllib
from collections import deque
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tlswarm.agents.scenario import parse_scenario
from tlswarm.coordinator.harness import run
from tlswarm.coordinator.swarmgen import (
    SwarmError,
    generate_swarm,
    lower_bounds,
    one_cell_doors,
    size_for,
    swarm_scenario,
)
from tlswarm.coordinator.worldgen import generate

Cell = tuple[int, int]

# A one-cell door at (3, 4) between two rooms; bounds worked out by hand (see each robot).
HAND_MAP = """\
#########
#a..#..b#
#...#...#
#.......#
#########"""
HAND_ROBOTS = [
    # (3,1) east along row 3 to (3,7), 6 moves, north to b at (1,7), 2 moves: 8.
    ((3, 1), "F b", 8),
    # (2,6) to the door (3,4): 3; door to a (1,1): 5; a to the door: 5; door to b (1,7): 5.
    ((2, 6), "F (a & F b)", 18),
    # a first: (2,2) to a 2, a to b 10 = 12; b first: 3 + 5 + 10 = 18; the better is 12.
    ((2, 2), "F a & F b", 12),
]


def hand_scenario(robots: list[tuple[Cell, str, int]]) -> str:
    body = "".join(
        f'\n[[robot]]\nstart = [{r}, {c}]\ntask = "{task}"\ncomm_range = 6\n'
        for (r, c), task, _ in robots
    )
    return (
        f'[run]\nname = "hand"\nseed = 1\nmax_ticks = 200\n\n[world]\nmap = """\n{HAND_MAP}\n"""\n'
        f'known = "all"\n\n[sensing]\nrange = 2\n{body}'
    )


def test_lower_bounds_exact_on_a_hand_checked_map() -> None:
    bounds = lower_bounds(hand_scenario(HAND_ROBOTS))
    assert bounds == {i: b for i, (_, _, b) in enumerate(HAND_ROBOTS)}


@pytest.mark.parametrize("robot", range(len(HAND_ROBOTS)))
def test_a_lone_robot_is_satisfied_at_its_lower_bound(robot: int) -> None:
    # The bound is attained: alone, in the real (in-process) pymunk world, one move a tick.
    scenario = parse_scenario(hand_scenario([HAND_ROBOTS[robot]]))
    trace = run(scenario)
    assert trace.outcomes == {0: "satisfied"}
    first = next(s.tick for tick in trace.statuses for s in tick if s.outcome == "satisfied")
    assert first == HAND_ROBOTS[robot][2]


def bfs(free: set[Cell], source: Cell) -> dict[Cell, int]:
    """Oracle: plain BFS over 4-neighbours (independent of the product planner)."""
    dist, todo = {source: 0}, deque([source])
    while todo:
        r, c = todo.popleft()
        for nxt in ((r - 1, c), (r + 1, c), (r, c - 1), (r, c + 1)):
            if nxt in free and nxt not in dist:
                dist[nxt] = dist[(r, c)] + 1
                todo.append(nxt)
    return dist


def oracle_bound(text: str, start: Cell, task: str) -> int:
    """Shortest satisfying path for the generator's three task shapes, by BFS distances: reach
    one type; a then b; both in the better order (request cells hold one type each)."""
    rows = text.splitlines()
    free = {(r, c) for r, line in enumerate(rows) for c, ch in enumerate(line) if ch != "#"}
    cells: dict[str, list[Cell]] = {}
    for r, c in free:
        if rows[r][c] != ".":
            cells.setdefault(rows[r][c], []).append((r, c))
    d0 = bfs(free, start)

    def then(x: Cell, kind: str) -> int:
        dx = bfs(free, x)
        return min(dx[y] for y in cells[kind])

    words = task.replace("(", " ").replace(")", " ").split()
    kinds = [w for w in words if w not in ("F", "&")]
    if len(kinds) == 1:
        return min(d0[x] for x in cells[kinds[0]])
    a, b = kinds
    if task.startswith("F ("):
        return min(d0[x] + then(x, b) for x in cells[a])
    return min(min(d0[x] + then(x, b) for x in cells[a]), min(d0[y] + then(y, a) for y in cells[b]))


def door_is_one_cell(text: str, cell: Cell) -> bool:
    rows = text.splitlines()
    r, c = cell

    def free(rr: int, cc: int) -> bool:
        return rows[rr][cc] != "#"

    ns, we = (free(r - 1, c), free(r + 1, c)), (free(r, c - 1), free(r, c + 1))
    return free(r, c) and {ns, we} == {(True, True), (False, False)}


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    robots=st.integers(1, 24),
    seed=st.integers(0, 2**31 - 1),
    known=st.sampled_from(["all", "start"]),
    types=st.integers(1, 5),
)
def test_generated_swarms_are_valid_and_bounds_match_the_oracle(robots, seed, known, types):
    rows, cols = size_for(robots)
    swarm = generate_swarm(rows=rows, cols=cols, robots=robots, seed=seed, known=known, types=types)
    scenario = parse_scenario(swarm.text)
    assert scenario.known_mode == known
    assert scenario.max_ticks == 20 * (rows + cols)
    assert scenario.sensing.range == 2
    assert len(scenario.robots) == robots
    text = swarm.world.text
    lines = text.splitlines()
    starts = [spec.start for spec in scenario.robots]
    assert len(set(starts)) == robots
    doors = set(swarm.world.doors)
    for r, c in starts:
        assert lines[r][c] == "." and (r, c) not in doors  # free, unlabelled, not in a doorway
    assert all(spec.comm_range >= 2 for spec in scenario.robots)
    # Every task is satisfiable on the full map, with the bound an independent BFS computes.
    bounds = lower_bounds(scenario)
    for spec in scenario.robots:
        assert bounds[spec.id] == oracle_bound(text, spec.start, spec.task)
    assert tuple(bounds.values()) == swarm.bounds
    # One-cell doors: the generator's doors include some, and they are what they claim.
    narrow = one_cell_doors(swarm.world)
    assert narrow and set(narrow) <= doors
    assert all(door_is_one_cell(text, cell) for cell in narrow)
    assert [c for c in swarm.world.doors if door_is_one_cell(text, c)] == narrow


def test_deterministic_in_the_seed_and_seeds_differ() -> None:
    def make(seed: int) -> str:
        return swarm_scenario(rows=19, cols=24, robots=8, seed=seed)

    assert make(3) == make(3)
    assert len({make(s) for s in range(5)}) == 5
    # The map is the one `tlswarm world` draws for the same seed (the building draws first),
    # and the prior-map mode changes nothing else.
    world = generate(
        rows=19,
        cols=24,
        rooms=4,
        requests=[(t, 2) for t in "abcd"],
        rng=np.random.default_rng(3),
    )
    assert f'map = """\n{world.text}\n"""' in make(3)
    start = swarm_scenario(rows=19, cols=24, robots=8, seed=3, known="start")
    assert start.replace("known=start", "known=all").replace(
        'known = "start"', 'known = "all"'
    ) == make(3)


def test_sizes_keep_density_moderate() -> None:
    for robots in (1, 2, 4, 8, 16, 32, 64):
        rows, cols = size_for(robots)
        free = generate_swarm(rows=rows, cols=cols, robots=robots, seed=0).world.text.count(".")
        assert free >= 25 * robots  # ~40 free cells a robot (labelled cells are not '.')


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"robots": 0}, "robots: expected a positive integer"),
        ({"known": "some"}, "known: expected one of"),
        ({"comm_range": 1.5}, "comm_range: expected at least 2"),
        ({"comm_range": float("nan")}, "comm_range: expected at least 2"),
        ({"types": 9}, "types: expected 1 to 8"),
        ({"robots": 500}, "do not fit"),
        ({"seed": -1}, "seed: expected a non-negative"),
    ],
)
def test_bad_arguments(kwargs, message) -> None:
    args = {"rows": 12, "cols": 14, "robots": 2, "seed": 0} | kwargs
    with pytest.raises(SwarmError, match=message):
        swarm_scenario(**args)


def test_lower_bounds_refuse_a_team_task() -> None:
    text = hand_scenario(HAND_ROBOTS[:1]).replace('task = "F b"\n', "")
    text = text.replace("[sensing]", '[task]\nformula = "F a"\n\n[sensing]')
    with pytest.raises(SwarmError, match="no task of its own"):
        lower_bounds(text)


def test_cli_writes_a_whole_scenario(tmp_path: Path, capsys) -> None:
    from tlswarm.coordinator.cli import main

    out = tmp_path / "swarm.toml"
    assert main(["world", "--robots", "6", "--seed", "5", "--known", "start", "-o", str(out)]) == 0
    rows, cols = size_for(6)
    assert out.read_text() == swarm_scenario(rows=rows, cols=cols, robots=6, seed=5, known="start")
    capsys.readouterr()
    assert main(["world", "--robots", "6", "--seed", "5", "--size", "16x20", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert (info["rows"], info["cols"]) == (16, 20)
    bounds = lower_bounds(info["text"])
    assert [r["lower_bound"] for r in info["robots"]] == list(bounds.values())
    assert info["makespan_lower_bound"] == max(bounds.values())
    assert tomllib.loads(info["text"])["run"]["seed"] == 5


@pytest.mark.parametrize(
    "args",
    [
        ["--robots", "3", "--comm-range", "1"],
        ["--robots", "3", "--requests", "a=1"],
        ["--robots", "3", "--known", "none"],
        [],
    ],
)
def test_cli_bad_arguments_one_message_exit_2(args, capsys) -> None:
    from tlswarm.coordinator.cli import main

    try:
        code = main(["world", *args])
    except SystemExit as exit:  # argparse's own refusal (a bad choice) exits 2 itself
        code = exit.code
    assert code == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert err.strip().splitlines()[-1].startswith("tlswarm world: ")
