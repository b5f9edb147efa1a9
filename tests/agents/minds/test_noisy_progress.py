"""The chapter-5 robot makes progress when long horizons round its values to 1 (pymunk world)."""

from __future__ import annotations

import itertools

from benchmarks.bench_momdp_validate import cases, model_of, with_truth
from tlswarm.agents.scenario import parse_scenario
from tlswarm.coordinator.harness import run_lone


def test_a_saturated_guarantee_does_not_make_the_robot_wait() -> None:
    # gen103 (14x14, 9 placements, max_ticks 200) with the exit next to where the plan looks
    # first: every action's lower bound rounds to 1 there, and the robot used to wait in place
    # (a blocked move) until the sim declared a jam after 100 ticks; ties now go to the best
    # value with fewer steps to go.
    text = cases()["gen103"]
    scenario = parse_scenario(text, source="gen103.toml")
    mind, _ = model_of(scenario)
    out = run_lone(with_truth(scenario, text, mind, 2).with_overrides(seed=0))
    assert out.outcome == "satisfied", out.statuses[-1].reason
    assert out.ticks < 60
    waits = sum(1 for a, b in itertools.pairwise(out.statuses) if a.plan[:1] == b.plan[:1])
    assert waits < 10
