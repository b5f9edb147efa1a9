"""`tlswarm run` of the DICE scenario: real processes, Zenoh, MCAP, pymunk doors; bad doors."""

from __future__ import annotations

import json
from functools import partial
from pathlib import Path

import pytest

from tests import cli
from tlswarm.agents.scenario import load_scenario, parse_scenario
from tlswarm.coordinator.determinism import check_determinism
from tlswarm.coordinator.harness import run as run_team_offline
from tlswarm.core.scenario import ScenarioError
from tlswarm.logs.reader import open_log
from tlswarm.wire.codec import strip_wall
from tlswarm.wire.messages import to_dict

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "examples" / "dice" / "dice.toml"


tlswarm = partial(cli.tlswarm, timeout=120)


def test_tlswarm_run_executes_the_policy_end_to_end(tmp_path):
    log_path = tmp_path / "dice.mcap"
    result = tlswarm("run", str(EXAMPLE), "--log", str(log_path), "--json", "--quiet")
    assert result.returncode == 0, result.stderr
    assert "Traceback" not in result.stderr
    summary = json.loads(result.stdout)
    assert summary["outcome"] == "satisfied"
    log = open_log(log_path)
    assert log.complete
    obs = list(log.messages(log.topics("obs"), decode="dict"))
    assert obs and all(len(o.message["doors"]) == 4 for o in obs)
    states = {tuple(d["open"] for d in o.message["doors"]) for o in obs}
    assert len(states) > 1  # the doors switched during the run
    # The logged run is the same minds against the same world stepped in one process.
    trace = run_team_offline(load_scenario(EXAMPLE))
    for channel, per_tick in (("obs", trace.obs), ("cmd", trace.cmds), ("status", trace.statuses)):
        logged = {
            (m.tick, m.message["robot"]): strip_wall(m.message)
            for m in log.messages(log.topics(channel), decode="dict")
        }
        for tick, messages in enumerate(per_tick):
            for msg in messages:
                assert logged.get((tick, msg.robot)) == strip_wall(to_dict(msg)), (channel, tick)


def test_a_dice_run_is_deterministic(tmp_path):
    report = check_determinism(EXAMPLE, seed=0, max_ticks=20, keep=tmp_path)
    assert report.problem is None, report.problem
    assert report.identical, report.describe()
    first = open_log(tmp_path / "first.mcap")
    assert report.comparison.ticks == first.ticks


GOOD_DOOR = """
[doors.d1]
cells = [[1, 2], [1, 3]]
open_rate = 0.5
close_rate = 0.25
"""
BASE = """
[world]
map = '''
######
#....#
#....#
######
'''
[[robot]]
start = [2, 1]
task = "F a"
"""


@pytest.mark.parametrize(
    ("door", "what"),
    [
        ("[doors.d1]\ncells = [[1, 2]]\nopen_rate = 0.5\n", "[doors.d1]: missing required key"),
        (GOOD_DOOR + "speed = 2\n", "[doors.d1] speed: unknown key"),
        (GOOD_DOOR.replace("0.25", "-1"), "[doors.d1] close_rate: expected a rate"),
        (GOOD_DOOR.replace("0.5", '"fast"'), "[doors.d1] open_rate: expected int or float"),
        (GOOD_DOOR.replace("[1, 3]", "[0, 3]"), "[doors.d1] cells: [0, 3] is not a free cell"),
        (GOOD_DOOR.replace("[1, 3]", "[2, 3]"), "[doors.d1] cells: expected 4-connected"),
        (GOOD_DOOR.replace("[1, 3]", "[1]"), "[doors.d1] cells: expected [row, column]"),
        (GOOD_DOOR + "open = 1\n", "[doors.d1] open: expected bool"),
        (GOOD_DOOR + GOOD_DOOR.replace("d1", "d2"), "[doors.d2] cells: [1, 2] is already"),
    ],
)
def test_bad_door_sections_exit_2_naming_key_and_line(tmp_path, door, what):
    text = BASE + door
    path = tmp_path / "bad.toml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(ScenarioError) as error:
        parse_scenario(text, source=str(path))
    message = str(error.value)
    assert what in message, message
    # the line named is the key's line, or the table's header where no key is named
    line = text.splitlines()[int(message.split(":")[1]) - 1]
    table, _, key = message.split(": ")[1].partition(" ")
    assert line.startswith(f"{key} =") if key else line.startswith(table), (line, message)
    result = tlswarm("run", str(path), "--out", str(tmp_path))
    assert result.returncode == 2, result.stderr
    assert "Traceback" not in result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and what in lines[0], lines


def test_a_good_door_section_parses():
    s = parse_scenario(BASE + GOOD_DOOR)
    (d,) = s.doors
    assert (d.name, d.cells, d.open_rate, d.close_rate, d.open) == (
        "d1",
        ((1, 2), (1, 3)),
        0.5,
        0.25,
        True,
    )
