"""Per-robot replay of damaged logs: a wrong-typed or corrupt input is one line and exit 2."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests.logs.test_replay import DATA, one_line_error, tlswarm
from tlswarm.logs.reader import RunLog, open_log
from tlswarm.logs.recorder import write_log
from tlswarm.logs.replay import ReplayError
from tlswarm.logs.robot_replay import replay_robot

GOLDEN = DATA / "golden.mcap"  # a real two-robot run, 8 ticks


def _copy(path: Path, edit=lambda topic, tick, data: data) -> RunLog:
    """The golden log written again from its raw payloads, ``edit`` applied to each."""
    log = open_log(GOLDEN)
    samples = [(r.topic, edit(r.topic, r.tick, r.data), None) for r in log.records]
    write_log(path, log.run_id, samples)
    return open_log(path)


def _at(channel: str, tick: int, change):
    """An edit that applies ``change`` to the JSON of ``channel``'s message of ``tick``."""

    def edit(topic: str, t: int, data: bytes) -> bytes:
        if topic.endswith(channel) and t == tick:
            value = json.loads(data)
            change(value)
            return json.dumps(value, sort_keys=True, separators=(",", ":")).encode()
        return data

    return edit


def _set(*path, value):
    def change(data):
        for key in path[:-1]:
            data = data[key]
        data[path[-1]] = value

    return change


def test_an_unedited_copy_replays_identically(tmp_path):
    # The copy itself is sound, so the failures below come from the edits alone.
    log = _copy(tmp_path / "copy.mcap")
    for robot in log.robots:
        assert replay_robot(log, robot).identical


@pytest.mark.parametrize(
    ("change", "what"),
    [
        # A reading's free flag as 1: a planner would take it for true; the decode must not.
        (_set("readings", 1, "free", value=1), "Obs field readings[1].free: expected true or"),
        (_set("pose", value="x"), "Obs field pose: expected a list of 3 items, got str"),
        (_set("cell", 0, value=1.5), "Obs field cell[0]: expected an integer, got float 1.5"),
        (_set("neighbours", value=None), "Obs field neighbours: expected a list, got null"),
        (_set("extra", value=0), "Obs has unknown field 'extra'"),
    ],
)
def test_a_wrong_typed_obs_is_a_damaged_log(tmp_path, change, what):
    log = _copy(tmp_path / "bad.mcap", _at("robot/0/obs", 2, change))
    with pytest.raises(ReplayError, match="robot 0's obs of tick 2 does not fit its type"):
        replay_robot(log, 0)
    result = tlswarm("replay", str(log.path), "--robot", "0")
    one_line_error(result, "replay", what)
    assert "robot 0's obs of tick 2" in result.stderr


def test_a_wrong_typed_heard_share_is_a_damaged_log(tmp_path):
    # Robot 1's share of tick 1 is robot 0's inbox at tick 2.
    log = _copy(tmp_path / "bad.mcap", _at("robot/1/share", 1, _set("robot", value="1")))
    result = tlswarm("replay", str(log.path), "--robot", "0")
    one_line_error(result, "replay", "robot 1's share of tick 1 does not fit its type")
    assert "Share field robot: expected an integer" in result.stderr
