"""`tlswarm dfa` and `tlswarm monitor` as real subprocesses: JSON contracts and bad input."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from tests.agents.logic.reference import informative
from tlswarm.agents.logic.parser import parse


def tlswarm(*args: str, stdin: str | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "tlswarm.coordinator", *args],
        input=stdin,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )


def test_dfa_json_contract() -> None:
    done = tlswarm("dfa", "F (a & F b) & !c U b", "--json")
    assert done.returncode == 0, done.stderr
    data = json.loads(done.stdout)
    assert set(data) == {
        "propositions",
        "states",
        "initial",
        "accepting",
        "rejecting",
        "transitions",
    }
    assert data["propositions"] == ["a", "b", "c"]
    n = data["states"]
    assert data["initial"] == 0
    assert all(0 <= q < n for q in data["accepting"] + data["rejecting"])
    assert len(data["accepting"]) == 1 and len(data["rejecting"]) == 1
    pairs = [(t["from"], t["to"]) for t in data["transitions"]]
    assert len(pairs) == len(set(pairs)), "one transition per (from, to) pair"
    assert pairs == sorted(pairs)
    for t in data["transitions"]:
        assert set(t) == {"from", "to", "guard"}
    # The guards of each state partition the letters (complete and deterministic).
    props = data["propositions"]
    for q in range(n):
        for x in range(2 ** len(props)):
            letter = frozenset(p for i, p in enumerate(props) if x >> i & 1)
            hits = [
                t["to"]
                for t in data["transitions"]
                if t["from"] == q and informative(parse(t["guard"]), [letter])
            ]
            assert len(hits) == 1, (q, letter)


def test_dfa_json_values() -> None:
    data = json.loads(tlswarm("dfa", "a U b", "--json").stdout)
    assert data == {
        "propositions": ["a", "b"],
        "states": 3,
        "initial": 0,
        "accepting": [2],
        "rejecting": [1],
        "transitions": [
            {"from": 0, "to": 0, "guard": "a & !b"},
            {"from": 0, "to": 1, "guard": "!a & !b"},
            {"from": 0, "to": 2, "guard": "b"},
            {"from": 1, "to": 1, "guard": "true"},
            {"from": 2, "to": 2, "guard": "true"},
        ],
    }


def test_dfa_text_and_dot() -> None:
    text = tlswarm("dfa", "F a")
    assert text.returncode == 0
    assert "states: 2" in text.stdout and "0 -> 1  a" in text.stdout
    dot = tlswarm("dfa", "F a", "--dot")
    assert dot.returncode == 0
    assert dot.stdout.startswith("digraph dfa {") and dot.stdout.rstrip().endswith("}")
    assert 'q0 -> q1 [label="a"];' in dot.stdout
    assert "doublecircle" in dot.stdout
    both = tlswarm("dfa", "F a", "--dot", "--json")
    assert both.returncode == 2


@pytest.mark.parametrize(
    ("formula", "column"),
    [("F a & G b", 7), ("(a & b", 1), ("a & ", 5), ("!(F a)", 2), ("a # b", 3), ("", 1)],
)
def test_dfa_bad_formula(formula: str, column: int) -> None:
    done = tlswarm("dfa", formula, "--json")
    assert done.returncode == 2
    assert done.stdout == ""
    assert "Traceback" not in done.stderr
    first, _shown, caret = done.stderr.rstrip("\n").split("\n")
    assert first.startswith(f"tlswarm dfa: column {column}: ")
    assert caret.index("^") - 2 == column - 1


def test_monitor_json_from_file(tmp_path: Path) -> None:
    trace = tmp_path / "trace.json"
    trace.write_text(json.dumps([["a"], ["c", "unknown"], [], ["b"]]))
    done = tlswarm("monitor", "F (a & F b)", "--trace", str(trace), "--json")
    assert done.returncode == 0, done.stderr
    data = json.loads(done.stdout)
    assert data["formula"] == "F (a & F b)" and data["verdict"] == "good"
    assert data["trace"] == [
        {"step": 0, "verdict": "inconclusive", "to_good": 1, "to_bad": None},
        {"step": 1, "verdict": "inconclusive", "to_good": 1, "to_bad": None},
        {"step": 2, "verdict": "inconclusive", "to_good": 1, "to_bad": None},
        {"step": 3, "verdict": "inconclusive", "to_good": 1, "to_bad": None},
        {"step": 4, "verdict": "good", "to_good": 0, "to_bad": None},
    ]


def test_monitor_stdin_and_text() -> None:
    done = tlswarm("monitor", "a U b", "--trace", "-", "--json", stdin='[["a"], []]')
    assert done.returncode == 1, done.stderr  # README: a trace ending "bad" is a verdict, exit 1
    steps = json.loads(done.stdout)["trace"]
    assert [s["verdict"] for s in steps] == ["inconclusive", "inconclusive", "bad"]
    assert [s["to_bad"] for s in steps] == [1, 1, 0]
    assert steps[2]["to_good"] is None
    text = tlswarm("monitor", "a U b", "--trace", "-", stdin="[]")
    assert text.returncode == 0
    assert "inconclusive" in text.stdout


@pytest.mark.parametrize(
    ("content", "words"),
    [
        ("not json", "not JSON"),
        ('{"a": 1}', "expected a JSON array of steps"),
        ('[["a"], "b"]', "step 1 (0-based) must be an array of proposition names"),
        ("[[1]]", "step 0 (0-based) must be an array"),
    ],
)
def test_monitor_bad_trace(tmp_path: Path, content: str, words: str) -> None:
    trace = tmp_path / "bad.json"
    trace.write_text(content)
    done = tlswarm("monitor", "F a", "--trace", str(trace), "--json")
    assert done.returncode == 2
    assert done.stdout == ""
    assert "Traceback" not in done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("tlswarm monitor: trace ")
    assert words in lines[0]


def test_monitor_missing_file_and_bad_formula(tmp_path: Path) -> None:
    done = tlswarm("monitor", "F a", "--trace", str(tmp_path / "nope.json"))
    assert done.returncode == 2
    assert "cannot read" in done.stderr and "Traceback" not in done.stderr
    done = tlswarm("monitor", "G a", "--trace", "-", stdin="[]")
    assert done.returncode == 2
    assert "column 1" in done.stderr and "^" in done.stderr and "Traceback" not in done.stderr
