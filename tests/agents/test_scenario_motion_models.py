"""A noisy world with lasting slips or slow moves is refused at load: the MOMDP robot's model
knows only independent slips (its guarantee would describe another world)."""

from __future__ import annotations

import pytest

from tlswarm.agents.scenario import parse_scenario
from tlswarm.core.scenario import ScenarioError

BASE = """
[run]
name = "m"
max_ticks = 20
[world]
map = \"\"\"
#####
#a..#
#####
\"\"\"
known = "all"
[labels]
a = "a"
[[robot]]
start = [1, 3]
task = "F a"
"""


@pytest.mark.parametrize("motion", ["slip_ticks = 4", "speed_noise = 0.2"])
def test_noise_with_unmodelled_motion_is_refused_at_the_motion_key(motion: str) -> None:
    text = BASE + f"[sensing]\nfalse_negative = 0.1\n[motion]\n{motion}\n"
    with pytest.raises(ScenarioError) as info:
        parse_scenario(text, source="m.toml")
    message = str(info.value)
    key = motion.split()[0]
    line = text.splitlines().index(motion) + 1
    assert message.startswith(f"m.toml:{line}: [motion] {key}: ")
    assert "[sensing] false_negative" in message and "expected" in message


@pytest.mark.parametrize(
    "extra",
    [
        "[motion]\nslip_ticks = 4\nspeed_noise = 0.2\n",  # no noise: the single-robot mind
        "[sensing]\nfalse_negative = 0.1\n[motion]\nslip = 0.1\n",  # iid slips: modelled
    ],
)
def test_what_the_models_describe_still_loads(extra: str) -> None:
    assert parse_scenario(BASE + extra, source="m.toml").robots
