"""Spot as the oracle of realizability, and every synthesised machine model-checked.

The correspondence used: Spot's ``ltl_to_game`` + ``solve_game`` decide LTL realizability on
infinite words with the environment choosing the inputs of each step first and the controller
answering in the same step (a Mealy controller), which is our turn order. For a co-safe formula
every satisfying infinite word has a good prefix, so a controller whose every play satisfies
the formula is one whose every play reaches the accepting sink of the DFA of good prefixes —
the reachability game we solve. Hence the two answers must be equal on every formula.
"""

from __future__ import annotations

import importlib
import os
import random

import pytest

from tests.agents.synth.check import check_counter, check_mealy
from tests.agents.synth.formulas import random_case, spot_syntax
from tlswarm.agents.synth.synthesis import synthesize

if os.environ.get("CI") == "true":
    spot = importlib.import_module("spot")  # CI must have Spot: a missing import fails here
else:
    spot = pytest.importorskip("spot")

# Default run: a few hundred formulas; TLSWARM_SYNTH_ORACLE=N runs N (thousands in a soak).
PROPS5 = ("a", "b", "c", "d", "e")
COUNT = int(os.environ.get("TLSWARM_SYNTH_ORACLE", "1000"))


def spot_realizable(text: str, outputs: list[str]) -> bool:
    game = spot.ltl_to_game(spot.formula(spot_syntax(text)), outputs, spot.synthesis_info())
    return bool(spot.solve_game(game))


def test_realizability_equals_spot_and_every_machine_checks() -> None:
    rng = random.Random(18)
    seen = {True: 0, False: 0}
    for n in range(COUNT):
        # every third formula over five propositions and one level deeper
        text, inputs = random_case(rng, PROPS5, 5) if n % 3 == 2 else random_case(rng)
        result = synthesize(text, inputs)
        spec = result.spec
        expected = spot_realizable(text, list(spec.outputs))
        assert result.realizable == expected, (text, inputs)
        seen[result.realizable] += 1
        if result.mealy is not None:
            check_mealy(result.mealy, spec.dfa)
        else:
            assert result.counter is not None and result.tc is not None
            check_counter(result.counter, result.tc, spec.dfa)
    # Both answers occur often enough for the comparison to mean something.
    assert min(seen.values()) >= COUNT // 10, seen


@pytest.mark.parametrize(
    ("text", "inputs", "realizable"),
    [
        ("F b", [], True),
        ("(a & b) | (!a & !b)", ["a"], True),  # Mealy: the answer sees this step's input
        ("X ((a & b) | (!a & !b))", ["a"], True),
        ("F (a & b)", ["a"], False),  # the environment never sets a
        ("(a & X b) | (!a & X !b)", ["a"], True),
        ("X a | b", ["a"], True),  # b now
        ("X a & b", ["a"], False),
        ("a U b", ["a"], True),  # b now
        ("b U a", ["a"], False),  # never a, b forever is not a good prefix
        ("F a | F b", ["a"], True),
    ],
)
def test_hand_cases_agree_with_spot(text: str, inputs: list[str], realizable: bool) -> None:
    result = synthesize(text, inputs)
    assert result.realizable is realizable
    assert spot_realizable(text, list(result.spec.outputs)) is realizable
