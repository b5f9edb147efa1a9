"""A team task with noise is refused with its reason (issue 16 part 4: never silently wrong)."""

from __future__ import annotations

from pathlib import Path

import pytest

from tlswarm.agents.scenario import parse_scenario
from tlswarm.core.scenario import ScenarioError

TEAM4 = (Path(__file__).resolve().parents[2] / "examples" / "team4.toml").read_text()


def test_the_team_example_without_noise_loads() -> None:
    assert parse_scenario(TEAM4).team_task is not None


@pytest.mark.parametrize(
    ("old", "new", "named"),
    [
        ("[sensing]\n", "[sensing]\nfalse_positive = 0.1\n", "[sensing] false_positive"),
        ("[task]\n", "[motion]\nslip = 0.1\n\n[task]\n", "[motion] slip"),
    ],
)
def test_noise_in_a_team_names_the_task_line_and_the_noise(old: str, new: str, named: str) -> None:
    text = TEAM4.replace(old, new, 1)
    with pytest.raises(ScenarioError) as info:
        parse_scenario(text, source="t.toml")
    message = str(info.value)
    formula_line = next(
        i for i, line in enumerate(text.splitlines(), 1) if line.startswith("formula")
    )
    assert message.startswith(f"t.toml:{formula_line}: [task] formula: a team task with {named}")
    assert "expected no noise, or one robot" in message
