"""The formula parse memo (agents.logic.translate.parse_memo) used by scenario checks and to_dfa."""

from __future__ import annotations

import pytest

from tlswarm.agents.logic import translate
from tlswarm.agents.logic.parser import FormulaError, parse
from tlswarm.agents.logic.translate import parse_memo, to_dfa
from tlswarm.agents.scenario import parse_scenario
from tlswarm.core.scenario import ScenarioError

SCENARIO = """
[world]
map = '''
#####
#a.b#
#####
'''
[labels]
a = "alpha"
b = "beta"
[[robot]]
start = [1, 1]
task = "{task}"
[[robot]]
start = [1, 3]
task = "{task}"
"""


def test_the_memo_gives_the_parse_and_the_same_automaton() -> None:
    text = "F (alpha & F (beta & F alpha))"
    translate._PARSED.clear()
    first = parse_memo(text)
    assert first == parse(text) and parse_memo(text) is first
    assert to_dfa(text) == to_dfa(parse(text))


def test_bad_formulas_are_not_remembered_and_fail_every_time() -> None:
    for _ in range(2):
        with pytest.raises(FormulaError):
            parse_memo("F (alpha &")
        with pytest.raises(ScenarioError, match="bad formula"):
            parse_scenario(SCENARIO.format(task="F (alpha &"))
    assert "F (alpha &" not in translate._PARSED


def test_a_shared_task_is_parsed_once_per_text(monkeypatch) -> None:
    calls = []

    def counting(text):
        calls.append(text)
        return parse(text)

    translate._PARSED.clear()
    monkeypatch.setattr(translate, "parse", counting)
    scenario = parse_scenario(SCENARIO.format(task="F (alpha & F beta)"))
    assert [r.task for r in scenario.robots] == ["F (alpha & F beta)"] * 2
    to_dfa(scenario.robots[0].task)
    assert calls == ["F (alpha & F beta)"]


def test_the_memo_is_bounded(monkeypatch) -> None:
    monkeypatch.setattr(translate, "_PARSED_LIMIT", 4)
    translate._PARSED.clear()
    for k in range(10):
        assert parse_memo(f"F p{k}") == parse(f"F p{k}")
        assert len(translate._PARSED) <= 4
