"""``[task] horizon`` (issue 16): "run" by default, "unbounded" or moves; anything else located."""

from __future__ import annotations

import pytest

from tests.core.test_scenario import GOOD
from tlswarm.agents.scenario import parse_scenario
from tlswarm.core.scenario import ScenarioError


def _with_task(line: str) -> str:
    return GOOD + f"\n[task]\n{line}\n"


def test_the_default_is_the_run() -> None:
    assert parse_scenario(GOOD).horizon == "run"


@pytest.mark.parametrize(
    ("line", "value"),
    [('horizon = "run"', "run"), ('horizon = "unbounded"', "unbounded"), ("horizon = 0", 0)],
)
def test_accepted_values(line: str, value: object) -> None:
    assert parse_scenario(_with_task(line)).horizon == value
    assert parse_scenario(_with_task("horizon = 40")).horizon == 40


@pytest.mark.parametrize("bad", ["horizon = -1", 'horizon = "forever"', "horizon = true"])
def test_bad_values_name_line_key_and_what_was_expected(bad: str) -> None:
    text = _with_task(bad)
    with pytest.raises(ScenarioError) as info:
        parse_scenario(text, source="h.toml")
    message = str(info.value)
    line = text.splitlines().index(bad) + 1
    assert message.startswith(f"h.toml:{line}: [task] horizon:"), message
    assert "expected" in message
