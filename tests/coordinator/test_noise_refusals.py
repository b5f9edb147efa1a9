"""Launch refusals of issue 16: a team task with noise (part 4) and a confusion table the
simulator does not draw from yet, each one located message and exit 2 before any process."""

from __future__ import annotations

import pytest

from tests.agents.minds.test_noisy_confusion import SCENARIO as CONFUSION
from tests.agents.minds.test_team import TINY
from tests.cli import tlswarm
from tlswarm.agents.minds.select import kind_for, mind_for, refuse_noisy_team
from tlswarm.agents.scenario import parse_scenario
from tlswarm.coordinator.teams import check_team
from tlswarm.core.scenario import ScenarioError
from tlswarm.sim.world import World

TEAM = TINY.format(range0=3, range1=3)
NOISE = {
    "slip": ("[motion]\nslip = 0.2\n", "[motion] slip", "slip = 0.2"),
    "fp": (
        "[sensing]\nrange = 2\nfalse_positive = 0.1\n",
        "[sensing] false_positive",
        "false_positive = 0.1",
    ),
    "uncertain": (
        "[uncertain.joint]\ncandidates = [[1, 9], [3, 9]]\nprior = [0.5, 0.5]\n",
        "[uncertain.joint]",
        "[uncertain.joint]",
    ),
}


def _team_with(noise: str) -> str:
    return TEAM.replace("[sensing]\nrange = 2\n", "") + noise


def _line(text: str, start: str) -> int:
    return next(i for i, ln in enumerate(text.splitlines(), 1) if ln.startswith(start))


@pytest.mark.parametrize("name", sorted(NOISE))
def test_team_robots_with_noise_are_refused_where_the_noise_is(name: str) -> None:
    noise, key, start = NOISE[name]
    text = _team_with(noise)
    scenario = parse_scenario(text, source="t.toml")  # loading still works (the sim needs it)
    assert kind_for(scenario, 0) == "team"
    for refuse in (refuse_noisy_team, check_team, lambda s: mind_for(s, 0)):
        with pytest.raises(ScenarioError) as info:
            refuse(scenario)
        message = str(info.value)
        assert message.startswith(f"t.toml:{_line(text, start)}: {key}: robots [0, 1]"), message
        assert "silently wrong" in message and "expected" in message


def test_without_noise_or_alone_the_team_is_not_refused() -> None:
    scenario = parse_scenario(TEAM, source="t.toml")
    refuse_noisy_team(scenario)
    assert check_team(scenario) is not None
    one = TEAM.split("[[robot]]")[0] + "[[robot]]\nstart = [2, 1]\n"
    one = one.replace("[sensing]\nrange = 2\n", "[sensing]\nrange = 2\nfalse_negative = 0.1\n")
    alone = parse_scenario(one, source="one.toml")
    assert kind_for(alone, 0) == "noisy"  # one robot with noise is the chapter-5 robot
    refuse_noisy_team(alone)


def test_tlswarm_run_refuses_a_noisy_team_with_exit_2(tmp_path) -> None:
    noise, key, start = NOISE["slip"]
    text = _team_with(noise)
    path = tmp_path / "team.toml"
    path.write_text(text)
    got = tlswarm("run", str(path), "--out", str(tmp_path / "runs"), timeout=60)
    assert got.returncode == 2, got.stderr
    lines = got.stderr.strip().splitlines()
    assert len(lines) == 1 and f"{path}:{_line(text, start)}: {key}: " in lines[0], got.stderr


def test_a_confusion_table_reaches_the_simulators_sensor(tmp_path) -> None:
    """The sim draws from the scenario's table (not from range and the two rates only), and a
    run with one starts and ends with a verdict."""
    scenario = parse_scenario(CONFUSION, source="c.toml")
    assert World.from_scenario(scenario).sensing.confusion == scenario.sensing.confusion
    path = tmp_path / "c.toml"
    path.write_text(CONFUSION)
    got = tlswarm("run", str(path), "--out", str(tmp_path / "runs"), timeout=120)
    assert got.returncode in (0, 1), got.stderr
    assert list((tmp_path / "runs").rglob("*.mcap")), got.stdout
