"""`tlswarm plan` end to end: a real subprocess, the JSON contract, drawing and exit codes."""

from __future__ import annotations

import itertools
import json
import subprocess
import sys
from pathlib import Path

import pytest

from tests.agents.planning.test_product import oracle_bfs
from tlswarm.agents.logic.translate import to_dfa
from tlswarm.core.grid import Grid

ROOT = Path(__file__).resolve().parents[2]

MAP = """\
#########
#a..#..b#
#.#...#.#
#########
"""


def tlswarm(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "tlswarm.coordinator", "plan", *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )


@pytest.fixture
def map_file(tmp_path: Path) -> Path:
    path = tmp_path / "map.txt"
    path.write_text(MAP)
    return path


def test_json_contract_and_path_validity(map_file: Path) -> None:
    done = tlswarm("--map", str(map_file), "--start", "2,3", "F (a & F b)", "--json")
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout)
    assert set(out) == {"satisfiable", "cost", "path"}
    assert out["satisfiable"] is True
    grid = Grid.parse(MAP)
    want = oracle_bfs(grid, to_dfa("F (a & F b)"), (2, 3))
    assert out["cost"] == len(want) - 1 == 11
    path = [tuple(c) for c in out["path"]]
    assert path[0] == (2, 3)
    assert all(grid.is_free(c) for c in path)
    assert all(abs(a[0] - b[0]) + abs(a[1] - b[1]) == 1 for a, b in itertools.pairwise(path))
    assert to_dfa("F (a & F b)").accepts([grid.labels_at(c) for c in path])


def test_unsatisfiable_exits_1(map_file: Path) -> None:
    done = tlswarm("--map", str(map_file), "--start", "1,1", "F c", "--json")
    assert done.returncode == 1, done.stderr
    assert json.loads(done.stdout) == {"satisfiable": False, "cost": None, "path": []}
    # !a U b: the start cell reads 'a' first, a bad prefix already.
    done = tlswarm("--map", str(map_file), "--start", "1,1", "!a U b", "--json")
    assert done.returncode == 1 and json.loads(done.stdout)["satisfiable"] is False


def test_human_output_draws_the_path(map_file: Path) -> None:
    done = tlswarm("--map", str(map_file), "--start", "2,3", "F b")
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert lines[0] == "satisfiable: 5 moves"
    assert lines[1] == "path: 2,3 2,4 2,5 1,5 1,6 1,7"
    assert lines[2:] == ["#########", "#a..#**b#", "#.#@**#.#", "#########"]


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--map", "MISSING", "--start", "1,1", "F a"], "cannot read the file"),
        (["--map", "MAP", "--start", "0,0", "F a"], "is a wall"),
        (["--map", "MAP", "--start", "7,1", "F a"], "outside the 4x9 map"),
        (["--map", "MAP", "--start", "one", "F a"], "expected ROW,COL"),
        (["--map", "MAP", "--start", "1,1", "F (a"], "column 3"),
        (["--map", "MAP", "--start", "1,1", "G a"], "not co-safe"),
        (["--map", "BADMAP", "--start", "1,1", "F a"], "unexpected character"),
    ],
)
def test_bad_input_is_one_message_and_exit_2(
    map_file: Path, tmp_path: Path, args: list[str], message: str
) -> None:
    bad = tmp_path / "bad.txt"
    bad.write_text("#.?#\n")
    subst = {"MAP": str(map_file), "BADMAP": str(bad), "MISSING": str(tmp_path / "nope.txt")}
    done = tlswarm(*(subst.get(a, a) for a in args))
    assert done.returncode == 2
    assert done.stdout == ""
    assert done.stderr.startswith("tlswarm plan: ") and message in done.stderr
    assert "Traceback" not in done.stderr
