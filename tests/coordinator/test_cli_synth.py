"""`tlswarm synth` end to end: real subprocesses, the JSON contract re-checked against the DFA,
Graphviz output, exit codes and the one-line messages for bad input."""

from __future__ import annotations

import json
import subprocess
import sys
from collections import deque
from pathlib import Path

import pytest

from tlswarm.agents.logic.translate import to_dfa
from tlswarm.core.grid import MOVES, Grid

ROOT = Path(__file__).resolve().parents[2]

MAP = """\
######
#..g.#
#.##.#
#h...#
######
"""


def synth(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "tlswarm.coordinator", "synth", *args],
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


def holds(guard: str, props: list[str], true: set[str]) -> bool:
    """Whether a printed guard (a propositional formula) holds in a letter."""
    dfa = to_dfa(guard, props)
    return dfa.step(dfa.initial, dfa.letter(true)) in dfa.accepting


def test_realizable_json_contract_and_every_run_accepts() -> None:
    formula = "F (r & X g) | F (!r & g)"
    done = synth(formula, "--inputs", "r", "--json")
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout)
    assert set(out) == {"formula", "inputs", "outputs", "realizable", "steps", "mealy"}
    assert out["inputs"] == ["r"] and out["outputs"] == ["g"] and out["realizable"] is True
    m = out["mealy"]
    assert set(m) == {"states", "initial", "transitions"} and m["initial"] == 0
    table = {}
    for t in m["transitions"]:
        assert set(t) == {"from", "guard", "inputs", "output", "to"}
        for letter in t["inputs"]:
            assert holds(t["guard"], ["r"], set(letter))
            table[(t["from"], frozenset(letter))] = (frozenset(t["output"]), t["to"])
    assert len(table) == 2 * m["states"]  # complete and deterministic
    # Every input sequence of length `steps` is accepted by the task's DFA.
    dfa = to_dfa(formula)
    queue = deque([(0, dfa.initial, 0)])
    while queue:
        s, q, k = queue.popleft()
        if q in dfa.accepting:
            continue
        assert k < out["steps"]
        for letter in (frozenset(), frozenset({"r"})):
            o, t = table[(s, letter)]
            queue.append((t, dfa.step(q, dfa.letter(letter | o)), k + 1))


def test_unrealizable_json_and_the_counter_strategy_defeats_every_answer() -> None:
    # The robot must predict the environment: g now iff r next.
    formula = "((g & X r) | (!g & X !r)) & F h"
    done = synth(formula, "--inputs", "r", "--json")
    assert done.returncode == 1, done.stderr
    out = json.loads(done.stdout)
    assert set(out) == {"formula", "inputs", "outputs", "realizable", "counter_strategy", "tc"}
    c, tc = out["counter_strategy"], out["tc"]
    assert out["realizable"] is False and c["initial"] == 0 and tc["initial"] == 0
    letter_of = {st["state"]: frozenset(st["input"]) for st in c["outputs"]}
    assert tc["labels"] == [sorted(letter_of[s]) for s in range(c["states"])]
    assert sorted({(t["from"], t["to"]) for t in c["transitions"]}) == sorted(
        tuple(e) for e in tc["edges"]
    )
    dfa = to_dfa(formula)
    outs = out["outputs"]
    answers = [
        frozenset(p for j, p in enumerate(outs) if o >> j & 1) for o in range(1 << len(outs))
    ]
    seen = {(0, dfa.initial)}
    queue = deque(seen)
    while queue:
        s, q = queue.popleft()
        for o in answers:
            nexts = [
                t["to"] for t in c["transitions"] if t["from"] == s and holds(t["guard"], outs, o)
            ]
            assert len(nexts) == 1  # one answer, one successor
            q2 = dfa.step(q, dfa.letter(letter_of[s] | o))
            assert q2 not in dfa.accepting
            if (nexts[0], q2) not in seen:
                seen.add((nexts[0], q2))
                queue.append((nexts[0], q2))


def test_map_moves_stay_on_free_cells(map_file: Path) -> None:
    # The environment's r says which of g and h the robot must visit next.
    done = synth(
        "(r -> F g) & (!r -> F h)",
        "--inputs",
        "r",
        "--map",
        str(map_file),
        "--start",
        "1,1",
        "--json",
    )
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout)
    assert out["start"] == [1, 1] and out["outputs"] == ["g", "h"]
    grid = Grid.parse(MAP)
    offsets = {"stay": (0, 0), **MOVES}
    trans = out["mealy"]["transitions"]
    table = {(t["from"], frozenset(i)): t for t in trans for i in t["inputs"]}
    queue, seen = deque([(0, (1, 1))]), {(0, (1, 1))}
    while queue:
        s, cell = queue.popleft()
        for letter in (frozenset(), frozenset({"r"})):
            t = table[(s, letter)]
            dr, dc = offsets[t["move"]]
            nxt = (cell[0] + dr, cell[1] + dc)
            assert grid.is_free(nxt), (cell, t["move"])
            assert set(t["output"]) == set(grid.labels[nxt])
            if (t["to"], nxt) not in seen:
                seen.add((t["to"], nxt))
                queue.append((t["to"], nxt))


def test_dot_and_text(map_file: Path) -> None:
    done = synth("F (r & g)", "--inputs", "r", "--map", str(map_file), "--start", "1,1", "--dot")
    assert done.returncode == 1
    assert done.stdout.startswith("digraph synth {") and done.stdout.rstrip().endswith("}")
    assert "start -> m0;" in done.stdout and " -> m" in done.stdout
    done = synth("F g", "--inputs", "")
    assert done.returncode == 0 and "realizable: the robot wins within 1 step;" in done.stdout


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["F (a & b)", "--inputs", "c"], "--inputs: input 'c' is not a proposition of the formula"),
        (["F (a & b)", "--inputs", "a", "--outputs", "a,b"], "'a' is both an input and an output"),
        (["F (a & b)", "--inputs", "a", "--outputs", "c"], "output 'c' is not a proposition"),
        (
            ["F (r & g)", "--inputs", "g", "--map", "MAP", "--start", "1,1"],
            "map label 'g' is an input",
        ),
        (["F (r & g)", "--inputs", "r", "--map", "MAP", "--start", "9,9"], "outside the 5x6 map"),
        (["F (r & g)", "--inputs", "r", "--map", "MAP", "--start", "2,2"], "is a wall"),
        (["F (r & g)", "--inputs", "r", "--map", "MAP"], "--map and --start go together"),
        (["F (r &", "--inputs", "r"], "column 7: expected a formula after '&'"),
        (["G r", "--inputs", "r"], "not co-safe"),
    ],
)
def test_bad_input_exits_2_with_one_message(map_file: Path, args: list[str], message: str) -> None:
    done = synth(*[str(map_file) if a == "MAP" else a for a in args])
    assert done.returncode == 2
    assert done.stdout == ""
    assert done.stderr.startswith("tlswarm synth: ") and message in done.stderr
    assert "Traceback" not in done.stderr
