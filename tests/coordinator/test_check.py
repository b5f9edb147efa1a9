"""`tlswarm check`: merged served requests, the global verdict, same-tick reorderings."""

from __future__ import annotations

import itertools
import json
import math
from functools import partial
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tests import cli
from tlswarm.agents.logic.translate import to_dfa
from tlswarm.coordinator.commands.check import (
    ServedRecord,
    check_records,
    orderings,
    reorderings,
)

ROOT = Path(__file__).resolve().parents[2]

PAIR = '''[run]
name = "pair"
max_ticks = 200

[world]
map = """
#########
#a.....b#
#.......#
#########
"""

[labels]
a = "alpha"
b = "beta"

[task]
formula = "F alpha & F beta"

[[robot]]
start = [2, 2]
services = ["alpha"]

[[robot]]
start = [2, 6]
services = ["beta"]
'''


tlswarm = partial(cli.tlswarm, timeout=120)


@pytest.fixture(scope="module")
def pair_log(tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("pair")
    (tmp / "pair.toml").write_text(PAIR)
    result = tlswarm("run", str(tmp / "pair.toml"), "--out", str(tmp), "--json", "--quiet")
    assert result.returncode == 0, result.stderr
    return Path(json.loads(result.stdout)["log"])


def rec(tick: int, event: str, robot: int) -> ServedRecord:
    return ServedRecord(tick=tick, event=event, cell=(1, 1), robots=(robot,))


def test_check_a_real_team_log(pair_log: Path) -> None:
    result = tlswarm("check", str(pair_log), "--json")
    assert result.returncode == 0, result.stderr
    data = json.loads(result.stdout)
    assert data["formula"] == "F alpha & F beta"
    assert data["verdict"] == "good"
    assert sorted(row["event"] for row in data["trace"]) == ["alpha", "beta"]
    assert [row["verdict"] for row in data["trace"]][-1] == "good"
    # Both robots reach their requests in the same number of moves: one tick, two events.
    ticks = [row["tick"] for row in data["trace"]]
    assert ticks == sorted(ticks)
    text = tlswarm("check", str(pair_log))
    assert text.returncode == 0 and "verdict: good" in text.stdout


def test_check_against_another_formula(pair_log: Path) -> None:
    either = tlswarm("check", str(pair_log), "F (alpha & F beta) | F (beta & F alpha)", "--json")
    assert either.returncode == 0 and json.loads(either.stdout)["verdict"] == "good"
    never = tlswarm("check", str(pair_log), "F gamma", "--json")
    assert never.returncode == 1
    assert json.loads(never.stdout)["verdict"] == "inconclusive"
    bad = tlswarm("check", str(pair_log), "F (alpha &")
    assert bad.returncode == 2 and "Traceback" not in bad.stderr


def test_check_bad_input(tmp_path: Path) -> None:
    not_a_log = tmp_path / "x.mcap"
    not_a_log.write_text("hello")
    result = tlswarm("check", str(not_a_log))
    assert result.returncode == 2
    assert "Traceback" not in result.stderr and result.stderr.startswith("tlswarm check:")


def test_same_tick_events_of_independent_robots_give_one_verdict() -> None:
    records = [rec(3, "beta", 1), rec(3, "alpha", 0), rec(5, "gamma", 2)]
    result = check_records(
        sorted(records, key=lambda r: (r.tick, r.robots)), "F (alpha & F gamma) & F beta"
    )
    assert result["orderings"] == 2
    assert result["order_independent"] is True
    assert result["verdict"] == "good"


def test_a_task_that_is_not_trace_closed_shows_a_different_verdict() -> None:
    # alpha and beta served in one tick by different robots; F (alpha & F beta) orders them.
    records = [rec(3, "alpha", 0), rec(3, "beta", 1)]
    result = check_records(records, "F (alpha & X beta)")
    assert result["orderings"] == 2
    assert result["order_independent"] is False


def test_reorderings_keep_the_tick_order() -> None:
    records = [rec(1, "a", 0), rec(1, "b", 1), rec(2, "c", 0), rec(2, "d", 1), rec(2, "e", 2)]
    words = set(reorderings(records))
    assert len(words) == orderings(records) == 2 * 6
    for w in words:
        assert set(w[:2]) == {"a", "b"} and set(w[2:]) == {"c", "d", "e"}


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 4), st.sampled_from("abc")), max_size=7))
def test_verdict_is_order_independent_for_a_trace_closed_task(items) -> None:
    """F a & F b & F c over Σ1={a}, Σ2={b}, Σ3={c} is trace-closed: any same-tick order of
    events of different robots gives one verdict; the oracle is the DFA run itself."""
    owner = {"a": 0, "b": 1, "c": 2}
    seen: set[tuple[int, str]] = set()
    records = []
    for tick, event in items:
        if (tick, event) not in seen:  # a robot serves one request per tick
            seen.add((tick, event))
            records.append(rec(tick, event, owner[event]))
    records.sort(key=lambda r: (r.tick, r.robots))
    formula = "F a & F b & F c"
    result = check_records(records, formula)
    assert result["order_independent"] is True
    assert result["orderings"] == math.prod(
        math.factorial(len(list(g))) for _, g in itertools.groupby(records, key=lambda r: r.tick)
    )
    oracle = to_dfa(formula).accepts([(r.event,) for r in records])
    assert (result["verdict"] == "good") == oracle
