"""World generator: connectivity, counts, determinism per seed, bad arguments, `tlswarm world`."""

from __future__ import annotations

import json
import subprocess
import sys
from collections import deque
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tlswarm.coordinator.worldgen import (
    MIN_ROOM,
    WorldError,
    assign_letters,
    generate,
    parse_requests,
    parse_size,
)
from tlswarm.core.grid import Grid

ROOT = Path(__file__).resolve().parents[2]


def free_cells(text: str) -> set[tuple[int, int]]:
    return {
        (r, c) for r, line in enumerate(text.splitlines()) for c, ch in enumerate(line) if ch != "#"
    }


def reachable(cells: set[tuple[int, int]]) -> set[tuple[int, int]]:
    """Oracle: plain BFS over 4-neighbours (independent of the generator's scipy labelling)."""
    start = min(cells)
    seen, todo = {start}, deque([start])
    while todo:
        r, c = todo.popleft()
        for nxt in ((r - 1, c), (r + 1, c), (r, c - 1), (r, c + 1)):
            if nxt in cells and nxt not in seen:
                seen.add(nxt)
                todo.append(nxt)
    return seen


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    rows=st.integers(5, 45),
    cols=st.integers(5, 45),
    rooms=st.integers(1, 12),
    counts=st.lists(st.integers(0, 3), min_size=0, max_size=4),
    seed=st.integers(0, 2**32 - 1),
)
def test_every_free_cell_connected_and_counts_exact(rows, cols, rooms, counts, seed) -> None:
    requests = [(f"t{i}", n) for i, n in enumerate(counts)]
    try:
        world = generate(
            rows=rows, cols=cols, rooms=rooms, requests=requests, rng=np.random.default_rng(seed)
        )
    except WorldError as error:
        # Only these two refusals are allowed, and only when the arguments really cannot fit.
        assert "do not fit" in str(error)
        return
    lines = world.text.splitlines()
    assert len(lines) == rows and all(len(line) == cols for line in lines)
    assert set(lines[0]) == set(lines[-1]) == {"#"}
    assert all(line[0] == line[-1] == "#" for line in lines)
    cells = free_cells(world.text)
    assert reachable(cells) == cells
    assert len(world.rooms) == rooms
    # Rooms: disjoint, free, at least MIN_ROOM x MIN_ROOM.
    seen: set[tuple[int, int]] = set()
    for room in world.rooms:
        assert room.bottom - room.top + 1 >= MIN_ROOM and room.right - room.left + 1 >= MIN_ROOM
        room_cells = set(room.cells())
        assert not room_cells & seen and room_cells <= cells
        seen |= room_cells
    # Every request type appears in exactly COUNT cells, all inside rooms.
    grid = Grid.parse(world.text, world.labels)
    for name, count in requests:
        labelled = [(r, c) for r, c in cells if name in grid.labels_at((r, c))]
        assert len(labelled) == count
        assert set(labelled) <= seen
        assert sorted(labelled) == sorted(world.requests[name])


def test_same_seed_same_world_and_seeds_differ() -> None:
    def make(seed: int) -> str:
        return generate(
            rows=30, cols=40, rooms=8, requests={"a": 2, "b": 1}, rng=np.random.default_rng(seed)
        ).text

    assert make(7) == make(7)
    assert len({make(s) for s in range(6)}) == 6


def test_big_worlds_have_corridors_and_doors() -> None:
    world = generate(rows=60, cols=80, rooms=20, rng=np.random.default_rng(1))
    assert world.corridors and len(world.doors) >= len(world.rooms) - 1
    for cell in world.corridors:
        assert world.text.splitlines()[cell[0]][cell[1]] == "."


def test_auto_rooms_and_start_cells() -> None:
    world = generate(rows=20, cols=30, rooms=None, requests={"x": 3}, rng=np.random.default_rng(0))
    assert len(world.rooms) == (18 * 28) // 80
    starts = world.start_cells(10, np.random.default_rng(2))
    assert len(set(starts)) == 10
    text = world.text.splitlines()
    assert all(text[r][c] == "." and (r, c) not in world.doors for r, c in starts)
    with pytest.raises(WorldError, match="do not fit"):
        world.start_cells(10_000, np.random.default_rng(2))


def test_letters_for_request_types() -> None:
    assert assign_letters(["sample", "base", "bob", "b"]) == {
        "s": "sample",
        "b": "base",
        "o": "bob",
        "B": "b",
    }
    with pytest.raises(WorldError, match="at most 52"):
        assign_letters([f"t{i}" for i in range(53)])


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda: parse_size("30"), "expected ROWSxCOLS"),
        (lambda: parse_size("3x40"), "rows must be between 5 and 1000"),
        (lambda: parse_size("30x4000"), "columns must be between"),
        (lambda: parse_requests("a=1,a=2"), "given twice"),
        (lambda: parse_requests("a=-1"), "bad item 'a=-1'"),
        (lambda: parse_requests("9x=1"), "bad item"),
        (lambda: generate(rows=9, cols=9, rooms=0, rng=np.random.default_rng()), "positive"),
        (lambda: generate(rows=9, cols=9, rooms=5, rng=np.random.default_rng()), "do not fit"),
        (
            lambda: generate(
                rows=7, cols=7, rooms=1, requests={"a": 26}, rng=np.random.default_rng()
            ),
            "do not fit",
        ),
    ],
)
def test_bad_arguments(call, message) -> None:
    with pytest.raises(WorldError, match=message):
        call()


def tlswarm(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "tlswarm.coordinator", "world", *args],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=ROOT,
    )


def test_cli_writes_map_and_scenario_fragment(tmp_path: Path) -> None:
    out = tmp_path / "m.txt"
    args = ["--size", "20x30", "--rooms", "5", "--requests", "sample=2,base=1", "--seed", "4"]
    result = tlswarm(*args, "-o", str(out), "--json")
    assert result.returncode == 0, result.stderr
    info = json.loads(result.stdout)
    assert info["rooms"] == 5 and info["labels"] == {"s": "sample", "b": "base"}
    text = out.read_text()
    grid = Grid.parse(text, info["labels"])
    assert grid.shape == (20, 30)
    assert sum("sample" in grid.labels_at(c) for c in free_cells(text)) == 2
    expected = generate(
        rows=20, cols=30, rooms=5, requests={"sample": 2, "base": 1}, rng=np.random.default_rng(4)
    )
    assert text.strip() == expected.text
    import tomllib

    from tlswarm.coordinator.cli import main

    toml_out = tmp_path / "w.toml"
    assert main(["world", *args, "-o", str(toml_out)]) == 0

    data = tomllib.loads(toml_out.read_text())
    assert data["labels"] == {"s": "sample", "b": "base"}
    assert data["world"]["map"].strip() == expected.text


@pytest.mark.parametrize(
    "args",
    [
        ["--size", "20by30"],
        ["--size", "8x8", "--rooms", "7"],
        ["--size", "20x30", "--requests", "a=x"],
        ["--size", "20x30", "--seed", "-1"],
        ["--size", "20x30", "-o", "/nonexistent-dir/m.txt"],
    ],
)
def test_cli_bad_arguments_one_message_exit_2(args, capsys) -> None:
    # In-process (the subprocess path is covered above): the same main() the console script runs.
    from tlswarm.coordinator.cli import main

    assert main(["world", *args]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("tlswarm world: ")
