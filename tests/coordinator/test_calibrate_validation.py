"""Calibrated DICE end to end: Spec 3.1's computed value on the calibrated model against the
success rate of the same policy in the pymunk world (small: the benchmark has the table)."""

from __future__ import annotations

import math

from benchmarks.bench_dice_calibrated import CONTROL_PERIOD, scenario_text
from tlswarm.agents.ctmdp import dice
from tlswarm.agents.minds import dice as dice_robot
from tlswarm.agents.scenario import parse_scenario
from tlswarm.coordinator import harness
from tlswarm.sim import calibrate as cal


def test_calibrated_value_matches_the_pymunk_world_and_the_hand_set_one_does_not():
    spec = dice.load_specs("examples/dice/specs.csl")[0]
    ticks = math.ceil(3.0 / (float(CONTROL_PERIOD) / 60.0)) + 2
    scenario = parse_scenario(scenario_text(spec, ticks), "dice_calibrated.toml")
    c = cal.calibrate(scenario, primitives=1500, door_minutes=400.0, seed=5)
    model = cal.calibrated_dice(c, dice.REDUCED_DOORS)
    plan = cal.plan_for(model, spec)
    mind = cal.calibrated_mind(scenario, model, plan)
    computed = float(plan.values[model.initial])
    runs = 200
    wins = sum(
        harness.run(scenario.with_overrides(seed=777 + i), minds={0: mind}).outcomes[0]
        == "satisfied"
        for i in range(runs)
    )
    rate = wins / runs
    sd = math.sqrt(rate * (1 - rate) / runs)
    # the 0.05, widened by the Monte-Carlo error of 200 runs (3 sd, ~0.09 in all)
    assert abs(rate - computed) <= 0.05 + 3 * sd, (rate, computed)
    # the hand-set model's value is far from this world: the check can tell them apart
    _, hand = dice_robot.synthesise(dice.REDUCED_DOORS, spec, 1e-4)
    assert abs(rate - float(hand.values[model.initial])) > 0.05 + 3 * sd + 0.1
