"""The noisy mind takes its horizon from the scenario's ``[task] horizon`` (issue 16)."""

from __future__ import annotations

import pytest

from tests.agents.minds.test_noisy import FALLBACK
from tlswarm.agents.minds import noisy
from tlswarm.agents.scenario import parse_scenario


@pytest.mark.parametrize(
    ("line", "moves"), [("", 49), ('horizon = "unbounded"', None), ("horizon = 12", 12)]
)
def test_the_scenarios_horizon_is_the_minds(line: str, moves: int | None) -> None:
    text = FALLBACK.replace("[task]\n", f"[task]\n{line}\n", 1) if line else FALLBACK
    mind = noisy.NoisyMind.build(parse_scenario(text), 0, max_beliefs=50)
    assert mind.horizon == moves  # "run": max_ticks 50 -> 49 moves


def test_an_explicit_horizon_overrides_the_scenarios() -> None:
    text = FALLBACK.replace("[task]\n", '[task]\nhorizon = "unbounded"\n', 1)
    assert noisy.NoisyMind.build(parse_scenario(text), 0, horizon=7, max_beliefs=50).horizon == 7
