"""Reactive synthesis through the real processes (issue 18 parts 3-4): the MCAP log of an
adversary run is the counter-strategy's play, a realizable run's log satisfies the task, both
replay identically; a bad [synth] table is one located message, exit 2, before any process."""

from __future__ import annotations

import itertools
import re
from pathlib import Path

import pytest

from tests.cli import tlswarm
from tests.logs.test_replay import run_scenario
from tests.sim.test_synth_runtime import walk_counter
from tlswarm.agents.scenario import LogicSemantics, parse_scenario
from tlswarm.agents.synth.runtime import check, play_for
from tlswarm.core import scenario as structure
from tlswarm.core.scenario import ScenarioError
from tlswarm.wire.messages import InputObs, Obs

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
ADVERSARY = EXAMPLES / "synth_adversary.toml"
REALIZABLE = EXAMPLES / "synth.toml"


def _robot_obs(log) -> list[Obs]:
    return [item.message for item in log.messages() if item.topic.endswith("/robot/0/obs")]


def test_the_adversary_log_is_a_play_of_the_counter_strategy(tmp_path: Path) -> None:
    log = run_scenario(ADVERSARY, tmp_path / "adv.mcap")
    scenario = parse_scenario(log.scenario)
    obs = _robot_obs(log)
    assert all(type(o) is InputObs for o in obs)
    assert [o.tick for o in obs] == list(range(scenario.max_ticks + 1))  # the final Obs too
    walk_counter(scenario, obs)
    # The robot never won: its last status is still running, never satisfied.
    statuses = [i.message for i in log.messages() if i.topic.endswith("/robot/0/status")]
    assert {s.outcome for s in statuses} == {"running"}
    result = tlswarm("replay", str(tmp_path / "adv.mcap"), timeout=120)
    assert result.returncode == 0, result.stdout + result.stderr


def test_a_realizable_run_s_log_satisfies_the_task(tmp_path: Path) -> None:
    log = run_scenario(REALIZABLE, tmp_path / "ok.mcap", "--seed", "3")
    scenario = parse_scenario(log.scenario)
    play = play_for(scenario)
    spec, dfa = play.spec, play.spec.dfa
    obs = _robot_obs(log)
    q = dfa.initial
    for here, nxt in itertools.pairwise(obs):
        labels = scenario.grid.labels_at(nxt.cell)
        letter = (
            spec.in_letter[spec.input_of(here.inputs)] | spec.out_letter[spec.output_of(labels)]
        )
        q = int(dfa.delta[q, letter])
    assert q in dfa.accepting
    result = tlswarm("replay", "--robot", "0", str(tmp_path / "ok.mcap"), timeout=120)
    assert result.returncode == 0, result.stdout + result.stderr


BASE = ADVERSARY.read_text()


def _edit(pattern: str, new: str, text: str = BASE) -> str:
    out, n = re.subn(pattern, new, text, count=1, flags=re.M)
    assert n == 1, pattern
    return out


BAD = {
    "not a proposition": (
        _edit(r'^inputs = \["r"\]$', 'inputs = ["r", "z"]'),
        "[synth] inputs: input 'z' is not a proposition of the robot's task",
    ),
    "both": (
        _edit(r"^adversary = true$", 'adversary = true\noutputs = ["a", "r"]'),
        "[synth] outputs: proposition 'r' is both an input and an output",
    ),
    "map label": (
        _edit(r'^b = "b"$', 'b = "r"', _edit(r"\(b & !r\)", "(r & !r)")),
        "[labels] b: map label 'r' is an input of the task",
    ),
    "no source": (
        _edit(r"^adversary = true$", ""),
        "[synth] inputs: input 'r' has no source",
    ),
    "unknown door": (
        _edit(r"^adversary = true$", '[synth.source]\nr = { door = "nope" }'),
        "[synth.source] r: no door 'nope'",
    ),
    "two robots": (
        BASE + '\n[[robot]]\nstart = [2, 1]\ntask = "F a"\n',
        "a [synth] scenario has 2 robots",
    ),
    "map unknown": (
        _edit(r'^known = "all"$', 'known = "start"'),
        "[world] known: a [synth] robot's strategy is synthesised on the map",
    ),
}


@pytest.mark.parametrize("name", sorted(BAD))
def test_bad_synth_tables_are_one_located_message_exit_2(tmp_path: Path, name: str) -> None:
    text, what = BAD[name]
    path = tmp_path / "bad.toml"
    path.write_text(text)
    for args in (("run", "--check", str(path)), ("run", str(path), "--log", str(tmp_path / "x"))):
        result = tlswarm(*args, timeout=60)
        assert result.returncode == 2, (name, result.stderr)
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1 and "Traceback" not in result.stderr, lines
        assert f"{path}:" in lines[0] and what in lines[0], lines[0]
    assert not (tmp_path / "x").exists()


UNREALIZABLE = _edit(r"^adversary = true$", "[synth.source]\nr = { appear = 0.5, disappear = 0.5 }")
REALIZABLE_ADVERSARY = _edit(r"^task = .*$", 'task = "F (a & r) | F (a & !r)"')


class _SynthLogic(LogicSemantics):
    """The logic semantics with the [synth] game check (what agents/scenario.py is asked to
    add: docs/synth.md)."""

    def check_synth(self, task, synth, grid, start, doors):  # type: ignore[no-untyped-def]
        check(task, synth, grid, start, doors)


@pytest.mark.parametrize(
    ("text", "what"),
    [
        (UNREALIZABLE, "is unrealizable with inputs ['r']: the environment has a counter-strategy"),
        (
            REALIZABLE_ADVERSARY,
            "adversary = true, but the task 'F (a & r) | F (a & !r)' is realizable",
        ),
    ],
)
def test_the_game_is_decided_at_load(tmp_path: Path, text: str, what: str) -> None:
    with pytest.raises(ScenarioError) as info:
        structure.parse_scenario(text, _SynthLogic(), source="s.toml")
    assert str(info.value).startswith("s.toml:"), str(info.value)
    assert "[synth]" in str(info.value) and what in str(info.value)
    path = tmp_path / "u.toml"
    path.write_text(text)
    result = tlswarm("run", "--check", str(path), timeout=60)
    assert result.returncode == 2 and what in result.stderr, result.stderr


def test_tlswarm_run_refuses_an_unrealizable_task_before_any_process(tmp_path: Path) -> None:
    path = tmp_path / "u.toml"
    path.write_text(UNREALIZABLE)
    result = tlswarm("run", str(path), "--log", str(tmp_path / "u.mcap"), timeout=60)
    assert result.returncode == 2 and "unrealizable" in result.stderr, result.stderr
    assert not (tmp_path / "u.mcap").exists()
