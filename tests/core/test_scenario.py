"""Scenario parsing: the examples load, and each kind of mistake names its line and key."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from tlswarm.agents.scenario import load_scenario, parse_scenario
from tlswarm.core.scenario import ScenarioError

EXAMPLES = sorted(Path(__file__).resolve().parents[2].joinpath("examples").glob("*.toml"))

GOOD = '''[run]
name = "tiny"
seed = 3

[world]
map = """
#####
#a.b#
#####
"""

[labels]
a = "alpha"
b = "beta"

[[robot]]
start = [1, 2]
task = "F alpha"
'''


@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: p.name)
def test_examples_load(path: Path) -> None:
    scenario = load_scenario(path)
    assert scenario.robots
    for spec in scenario.robots:
        assert scenario.grid.is_free(spec.start)
        assert scenario.task_of(spec.id)


def test_good_scenario_values() -> None:
    s = parse_scenario(GOOD, "tiny.toml")
    assert (s.name, s.seed, s.max_ticks) == ("tiny", 3, 1000)
    assert s.grid.shape == (3, 5)
    assert s.propositions() == ("alpha", "beta")
    assert s.robots[0].start == (1, 2)
    assert s.robots[0].services == ("alpha", "beta")
    assert math.isinf(s.robots[0].comm_range)
    assert not s.known.any() and s.known_mode == "start"
    assert s.with_overrides(seed=9, max_ticks=5).seed == 9


def _bad(text: str) -> str:
    with pytest.raises(ScenarioError) as info:
        parse_scenario(text, "bad.toml")
    message = str(info.value)
    assert "\n" not in message.strip() or "^" in message
    return message


def test_unknown_key_names_line_and_key() -> None:
    message = _bad(GOOD.replace("seed = 3", "seed = 3\nspeed = 2"))
    assert message.startswith("bad.toml:4: [run] speed: unknown key")


def test_wrong_type() -> None:
    message = _bad(GOOD.replace("seed = 3", 'seed = "three"'))
    assert "bad.toml:3: [run] seed: expected int, got str" in message


def test_start_on_wall() -> None:
    message = _bad(GOOD.replace("start = [1, 2]", "start = [0, 0]"))
    assert "bad.toml:17: [robot[0]] start" in message and "wall" in message


def test_start_outside_map() -> None:
    assert "outside" in _bad(GOOD.replace("start = [1, 2]", "start = [7, 1]"))


def test_formula_error_has_key_and_column() -> None:
    message = _bad(GOOD.replace('task = "F alpha"', 'task = "F (alpha &"'))
    assert "bad.toml:18: [robot[0]] task: bad formula" in message
    assert "column" in message


def test_unknown_table() -> None:
    assert "unknown table [wrold]" in _bad(GOOD.replace("[world]", "[wrold]"))


def test_map_letter_without_label() -> None:
    message = _bad(GOOD.replace("#a.b#", "#a.c#"))
    assert "letter 'c'" in message and "line 8" in message


def test_unknown_service() -> None:
    message = _bad(GOOD.replace('task = "F alpha"', 'task = "F alpha"\nservices = ["gamma"]'))
    assert "services" in message and "'gamma'" in message


def test_robot_without_task() -> None:
    assert "no task" in _bad(GOOD.replace('task = "F alpha"\n', ""))


def test_not_toml() -> None:
    assert "not valid TOML" in _bad("[run\nname=1")


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match="no such scenario file"):
        load_scenario(tmp_path / "nope.toml")


def test_known_map_with_unknown_cells() -> None:
    text = GOOD.replace(
        "[labels]",
        'known = """\n#####\n#a??#\n#####\n"""\n\n[labels]',
    )
    s = parse_scenario(text, "k.toml")
    assert s.known_mode == "map"
    assert s.known[1, 1] and not s.known[1, 2]


def test_duplicate_starts() -> None:
    text = GOOD + '\n[[robot]]\nstart = [1, 2]\ntask = "F beta"\n'
    assert "also robot 0's start" in _bad(text)


@pytest.mark.parametrize("prior", ['"half"', "0.5", "true", "[0.5, true]", "[nan, 1.0]", "[0.5]"])
def test_bad_prior_is_one_located_message(prior: str) -> None:
    """A prior that is not one finite probability per candidate is refused, never a crash."""
    text = GOOD + f"\n[uncertain.alpha]\ncandidates = [[1, 1], [1, 3]]\nprior = {prior}\n"
    message = _bad(text)
    assert "[uncertain.alpha] prior: expected one probability per candidate" in message


def test_good_prior() -> None:
    text = GOOD + "\n[uncertain.alpha]\ncandidates = [[1, 1], [1, 3]]\nprior = [0.25, 0.75]\n"
    (region,) = parse_scenario(text, "u.toml").uncertain
    assert region.candidates == ((1, 1), (1, 3)) and region.prior == (0.25, 0.75)
