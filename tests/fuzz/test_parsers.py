"""Hypothesis on the readers in process: any text is parsed or refused with a TlswarmError.

The subprocess suite (test_commands.py) runs a few inputs per command; these properties run
hundreds per reader cheaply, on the same alphabets (strategies below), derandomized for CI.
"""

from __future__ import annotations

import os
import random

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.fuzz.generators import (
    CSL_TOKENS,
    FORMULA_TOKENS,
    SCENARIOS,
    UNICODE,
    csl,
    formula,
    scenario_bytes,
)
from tlswarm.core.errors import TlswarmError

EXAMPLES = int(os.environ.get("TLSWARM_FUZZ_EXAMPLES", 0)) * 10 or 150
FUZZ = settings(
    max_examples=EXAMPLES,
    derandomize=True,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
)

# Formula text: token soup over the formula alphabet (operators of both syntaxes, names,
# quotes, whitespace, unicode), random trees, and the seeded generator's families.
formula_text = st.one_of(
    st.lists(st.sampled_from(FORMULA_TOKENS + UNICODE), max_size=40).map("".join),
    st.text(max_size=60),
    st.integers(0, 2**32).map(lambda seed: formula(random.Random(seed))),
)
csl_text = st.one_of(
    st.lists(st.sampled_from(CSL_TOKENS + UNICODE), max_size=30).map("".join),
    st.text(max_size=60),
    st.integers(0, 2**32).map(lambda seed: csl(random.Random(seed))),
)


@FUZZ
@given(formula_text)
def test_any_formula_text_translates_or_is_refused(text: str) -> None:
    from tlswarm.agents.logic.translate import build_dfa

    try:
        dfa = build_dfa(text, max_states=2_000, max_propositions=10)
    except TlswarmError as error:
        assert str(error).splitlines()[0], "an error has a first line"
    else:
        assert dfa.num_states >= 1 and 0 <= dfa.initial < dfa.num_states


@FUZZ
@given(csl_text)
def test_any_csl_text_parses_or_is_refused(text: str) -> None:
    from tlswarm.agents.logic.csl import parse_csl

    try:
        parse_csl(text)
    except TlswarmError as error:
        first = str(error).splitlines()[0]
        assert first and len(first) < 1_000  # no formula pasted whole into the message


@settings(FUZZ, max_examples=max(EXAMPLES // 3, 20))
@given(st.integers(0, 2**32))
def test_any_mutated_scenario_loads_or_is_refused(seed: int) -> None:
    from tlswarm.agents.scenario import parse_scenario

    data = scenario_bytes(random.Random(seed))
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        return  # load_scenario refuses it before parsing (tests/fuzz/test_commands.py)
    if len(data) > 4 << 20:
        return  # refused by size before it is read
    try:
        parse_scenario(text, source="fuzz.toml")
    except TlswarmError as error:
        assert str(error).splitlines()[0]


def test_the_examples_still_load() -> None:
    """The mutations start from these: they must be valid themselves."""
    from tlswarm.agents.scenario import load_scenario

    for path in SCENARIOS:
        load_scenario(path)
