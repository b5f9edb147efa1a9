"""Nested tasks as phases: exact chain value in closed form, Monte-Carlo of the whole policy."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tlswarm.agents.ctmdp import dice
from tlswarm.agents.ctmdp import phases as ph
from tlswarm.agents.ctmdp.dice_layout import NESTED_SPEC
from tlswarm.agents.ctmdp.model import CTMDP, CTMDPError

LAM, MU, NU, T1, T2 = 2.0, 1.0, 3.0, 1.0, 1.5


def tiny() -> CTMDP:
    """0 -x-> 1 (A) at LAM or 0 -z-> 2 (B, absorbing) at NU; 1 -back-> 0 at MU.

    Phase 1 (reach A) must take x in state 0; phase 2 (from A, reach B) must take z there:
    a robot that kept the outer policy would never complete the task."""
    return CTMDP.from_transitions(
        n_states=3,
        initial=0,
        labels={"A": [1], "B": [2]},
        transitions=[(0, "x", 1, LAM), (0, "z", 2, NU), (1, "back", 0, MU), (2, "stay", 2, 1.0)],
    )


FORMULA = f'Pmax=? [ true U<={T1} ("A" & P>=0.1 [ true U<={T2} "B" ]) ]'


def closed_form() -> float:
    first = 1.0 - math.exp(-LAM * T1)  # Exp(LAM) <= T1
    # from A: Exp(MU) + Exp(NU) <= T2 (hypoexponential CDF)
    second = 1.0 - (NU * math.exp(-MU * T2) - MU * math.exp(-NU * T2)) / (NU - MU)
    return first * second


def test_phases_of_a_nested_formula_switch_policy():
    phases = ph.plan_phases(tiny(), FORMULA, epsilon=1e-9)
    assert len(phases) == 2
    one, two = phases
    assert one.bound == T1 and two.bound == T2
    assert one.goal.tolist() == [False, True, False]  # A where the inner operator holds
    assert two.goal.tolist() == [False, False, True]
    assert one.policy.action(0, T1) == "x" and two.policy.action(0, T2) == "z"
    assert two.policy.reset and not one.policy.reset
    assert two.values[1] == pytest.approx(closed_form() / (1 - math.exp(-LAM * T1)), abs=1e-8)


def test_chain_value_is_the_closed_form():
    m = tiny()
    phases = ph.plan_phases(m, FORMULA, epsilon=1e-9)
    assert ph.chain_value(m, phases)[0] == pytest.approx(closed_form(), abs=1e-10)
    # one phase alone is the outer value, 1 - e^{-LAM T1}
    assert ph.chain_value(m, phases[:1])[0] == pytest.approx(1 - math.exp(-LAM * T1), abs=1e-10)


def test_monte_carlo_of_the_whole_nested_policy_agrees():
    m = tiny()
    phases = ph.plan_phases(m, FORMULA, epsilon=1e-9)
    runs = 20_000
    ok, completed = ph.simulate_phases(m, phases, runs=runs, rng=np.random.default_rng(7))
    p = closed_form()
    half = 4 * math.sqrt(p * (1 - p) / runs)  # binomial, 4 sigma
    assert abs(ok.mean() - p) < half
    assert np.array_equal(ok, completed == 2)
    assert abs((completed >= 1).mean() - (1 - math.exp(-LAM * T1))) < 4 * math.sqrt(0.25 / runs)
    # keeping the outer policy in the second phase: x in 0 forever, B never reached
    stuck = (phases[0], ph.Phase(**{**vars(phases[1]), "policy": phases[0].policy}))
    ok2, _ = ph.simulate_phases(m, stuck, runs=2000, rng=np.random.default_rng(8))
    assert ok2.mean() == 0.0


def test_dice_nested_spec_monte_carlo_within_its_binomial_interval():
    m = dice.build_dice(dice.REDUCED_DOORS)
    phases = ph.plan_phases(m, NESTED_SPEC, epsilon=1e-4)
    assert [p.until for p in phases] == [True, True]
    value = float(ph.chain_value(m, phases)[m.initial])
    assert 0.1 < value < phases[0].values[m.initial]
    runs = 4000
    ok, _ = ph.simulate_phases(m, phases, runs=runs, rng=np.random.default_rng(3))
    assert abs(ok.mean() - value) < 3.5 * math.sqrt(value * (1 - value) / runs)


def test_a_long_run_inner_operator_is_the_last_phase():
    m = dice.build_dice(dice.REDUCED_DOORS)
    spec = 'Pmax=? [ ("S" | "R") U<=3 ("DB" & S>=0.5 [ P>=0.7 [ !"U" U<=2 "DA" ] ]) ]'
    phases = ph.plan_phases(m, spec, epsilon=1e-4)
    assert [p.until for p in phases] == [True, False]
    assert phases[1].target is not None and phases[1].policy.kind == "stationary"
    # the chain's probability is the outer one: the long-run phase never ends
    assert ph.chain_value(m, phases)[m.initial] == pytest.approx(
        phases[0].values[m.initial], abs=1e-4
    )


@pytest.mark.parametrize(
    "inner",
    ['P<=0.5 [ true U<=1 "B" ]', 'P>=0.1 [ X "B" ]', '"B" | P>=0.1 [ true U<=1 "B" ]'],
)
def test_inner_operators_that_are_not_tasks_end_the_chain(inner):
    phases = ph.plan_phases(tiny(), f'Pmax=? [ true U<=1 ("A" & ({inner})) ]')
    assert len(phases) == 1


def test_a_query_is_needed():
    with pytest.raises(CTMDPError, match="query"):
        ph.plan_phases(tiny(), 'P>=0.1 [ true U<=1 "A" ]')
