"""Whole-swarm replay: log comparison (exact on edited real logs), the CLI, refusals, bad input."""

from __future__ import annotations

import dataclasses
import json
import re
import subprocess
from functools import partial
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.writer import Writer

from tests import cli
from tlswarm.logs.reader import RunLog, open_log
from tlswarm.logs.recorder import write_log
from tlswarm.logs.replay import NOTHING, compare_logs, field_difference, not_replayable, replay_plan
from tlswarm.wire import keys
from tlswarm.wire.messages import Control, Event

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT / "tests" / "data"


tlswarm = partial(cli.tlswarm, timeout=240)


def run_scenario(scenario: Path, log: Path, *extra: str) -> RunLog:
    result = tlswarm("run", str(scenario), "--log", str(log), "--quiet", *extra)
    assert result.returncode in (0, 1), result.stderr
    return open_log(log)


def rewrite(log: RunLog, path: Path, edit=None, extra=()) -> RunLog:
    """A copy of ``log`` written again, message by message, with ``edit(item) -> msg | None``
    (None drops it) applied and ``extra`` (key, msg) samples appended."""
    samples = []
    for item in log.messages():
        msg = item.message if edit is None else edit(item)
        if msg is not None:
            samples.append((item.topic, msg, None))
    samples += [(key, msg, None) for key, msg in extra]
    write_log(path, log.run_id, samples)
    return open_log(path)


def one_line_error(result: subprocess.CompletedProcess, command: str, what: str) -> None:
    assert result.returncode == 2, (result.stdout, result.stderr)
    assert "Traceback" not in result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, lines
    assert lines[0].startswith(f"tlswarm {command}: ")
    assert what in lines[0], lines[0]


def shared_three(tmp_path_factory) -> RunLog:
    """A real three-robot run (processes, Zenoh, MCAP), made once per pytest session and shared
    by the replay test modules (it lives in the session's base temporary directory)."""
    path = tmp_path_factory.getbasetemp() / "shared-three" / "three.mcap"
    if not path.exists():
        path.parent.mkdir(exist_ok=True)
        run_scenario(DATA / "three.toml", path)
    return open_log(path)


@pytest.fixture(scope="module")
def three(tmp_path_factory) -> RunLog:
    return shared_three(tmp_path_factory)


# --- comparing logs ----------------------------------------------------------------------------


def test_a_log_equals_its_own_rewrite(three, tmp_path):
    copy = rewrite(three, tmp_path / "copy.mcap")
    result = compare_logs(three, copy)
    assert result.identical, result.describe()
    assert result.messages == len(three.records)
    assert result.ticks == three.ticks
    assert result.describe() == f"identical ({len(three.records)} messages, {three.ticks} ticks)"


def _edit_at(topic: str, tick: int, **changes):
    def edit(item):
        if item.topic == topic and item.tick == tick:
            return dataclasses.replace(item.message, **changes)
        return item.message

    return edit


def test_a_changed_command_is_the_divergence(three, tmp_path):
    topic = keys.cmd_key(three.run_id, 1)
    logged = next(m.message for m in three.messages(topic) if m.tick == 3)
    other = "N" if logged.action != "N" else "S"
    edited = rewrite(three, tmp_path / "cmd.mcap", _edit_at(topic, 3, action=other))
    result = compare_logs(three, edited)
    d = result.divergence
    assert d is not None and (d.tick, d.channel, d.field) == (3, "robot/1/cmd", "action")
    assert (d.logged, d.replayed) == (logged.action, other)
    assert result.describe() == (
        f'tick 3, channel robot/1/cmd, field action: logged "{logged.action}", replayed "{other}"'
    )


def test_nested_fields_are_named_with_their_path(three, tmp_path):
    topic = keys.obs_key(three.run_id, 2)
    obs = next(m.message for m in three.messages(topic) if m.tick == 4)
    readings = list(obs.readings)
    readings[2] = dataclasses.replace(readings[2], free=not readings[2].free)
    edited = rewrite(three, tmp_path / "obs.mcap", _edit_at(topic, 4, readings=tuple(readings)))
    d = compare_logs(three, edited).divergence
    assert (d.tick, d.channel, d.field) == (4, "robot/2/obs", "readings[2].free")
    assert d.logged is obs.readings[2].free and d.replayed is (not obs.readings[2].free)


def test_wall_clock_fields_are_the_only_ones_ignored(three, tmp_path):
    status = keys.status_key(three.run_id, 0)
    edited = rewrite(three, tmp_path / "wall.mcap", _edit_at(status, 2, wall_planning_ms=999.0))
    assert compare_logs(three, edited).identical
    clock = keys.clock_key(three.run_id)
    edited = rewrite(three, tmp_path / "time.mcap", _edit_at(clock, 2, time=123.0))
    d = compare_logs(three, edited).divergence
    assert (d.tick, d.channel, d.field) == (2, "clock", "time")


def test_the_earliest_divergence_wins_across_channels(three, tmp_path):
    obs, cmd = keys.obs_key(three.run_id, 0), keys.cmd_key(three.run_id, 2)

    def edit(item):
        if item.topic == obs and item.tick == 6:
            return dataclasses.replace(item.message, neighbours=(1, 2))
        if item.topic == cmd and item.tick == 5:
            return dataclasses.replace(item.message, done=not item.message.done)
        return item.message

    d = compare_logs(three, rewrite(three, tmp_path / "two.mcap", edit)).divergence
    assert (d.tick, d.channel, d.field) == (5, "robot/2/cmd", "done")


def test_a_missing_message_is_a_divergence(three, tmp_path):
    topic = keys.share_key(three.run_id, 1)

    def drop(item):
        return None if item.topic == topic and item.tick == 7 else item.message

    d = compare_logs(three, rewrite(three, tmp_path / "drop.mcap", drop)).divergence
    # Dropping share 7 shifts the channel: the 8th share of one log meets the 9th of the other.
    assert d.channel == "robot/1/share" and d.tick == 7
    d = compare_logs(rewrite(three, tmp_path / "drop2.mcap", drop), three).divergence
    assert d.channel == "robot/1/share" and d.tick == 7


def test_a_message_only_one_log_has_at_the_end(three, tmp_path):
    clock = keys.clock_key(three.run_id)
    last = three.last_tick

    def drop_last_clock(item):
        return None if item.topic == clock and item.tick == last else item.message

    d = compare_logs(three, rewrite(three, tmp_path / "end.mcap", drop_last_clock)).divergence
    assert (d.tick, d.channel, d.field) == (last, "clock", "(message)")
    assert d.replayed is NOTHING and d.logged["final"] is True
    assert "replayed nothing" in d.describe()


def test_an_answer_to_the_final_obs_in_one_log_only_is_not_compared(three, tmp_path):
    # The sim does not wait for answers to Obs(K) after Clock(K, final); whether a robot sends
    # one is a race in the robot process (see docs/replay.md).
    last = three.last_tick
    answers = {keys.robot_key(three.run_id, 0, c) for c in ("cmd", "share", "status")}
    present = [m for m in three.messages(sorted(answers)) if m.tick == last]
    extra = []
    if not present:  # add robot 0's answer to the final obs to one log
        status = next(m.message for m in three.messages(keys.status_key(three.run_id, 0)))
        extra = [(keys.status_key(three.run_id, 0), dataclasses.replace(status, tick=last))]
        other = rewrite(three, tmp_path / "final.mcap", extra=extra)
    else:
        other = rewrite(
            three,
            tmp_path / "final.mcap",
            lambda item: None if item.topic in answers and item.tick == last else item.message,
        )
    result = compare_logs(three, other)
    assert result.identical, result.describe()
    assert "robot 0: answer to the final obs in one log only" in result.note


json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-3, 3) | st.floats(-2, 2) | st.text("ab", max_size=2),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text("xyz", max_size=2), inner),
    max_leaves=12,
)


@settings(max_examples=300, deadline=None)
@given(json_values, json_values)
def test_field_difference_finds_a_difference_exactly_when_values_differ(a, b):
    # Types count: JSON true is not 1 and 1 is not 1.0 (the codec keeps them apart).
    def same(x, y):
        if isinstance(x, dict) and isinstance(y, dict):
            return x.keys() == y.keys() and all(same(x[k], y[k]) for k in x)
        if isinstance(x, list) and isinstance(y, list):
            return len(x) == len(y) and all(same(p, q) for p, q in zip(x, y, strict=True))
        return type(x) is type(y) and x == y

    found = field_difference(a, b)
    assert (found is None) == same(a, b)
    assert field_difference(a, a) is None


# --- the re-simulation plan --------------------------------------------------------------------


def test_replay_plan_reads_seed_and_max_ticks_from_the_log(three, tmp_path):
    plan = replay_plan(three)
    assert plan.run_id == three.run_id and plan.seed == 5 and plan.name == "three"
    assert plan.scenario_text == (DATA / "three.toml").read_text()
    end = next(m.message for m in three.messages(three.topics("event")) if m.message.kind == "end")
    assert plan.max_ticks == (300 if end.detail.startswith("max_ticks") else end.tick)
    assert plan.last_tick is None


def test_robot_failure_and_stop_are_not_replayable(three, tmp_path):
    failed = rewrite(
        three,
        tmp_path / "failed.mcap",
        extra=[(keys.event_key(three.run_id), Event(tick=3, kind="robot_failed", robot=2,
                                                     detail="liveliness token lost"))],
    )  # fmt: skip
    why = not_replayable(failed)
    assert why is not None and why.startswith("robot 2 failed at tick 3 (liveliness token lost)")
    result = tlswarm("replay", str(failed.path))
    assert result.returncode == 1 and "Traceback" not in result.stderr
    assert result.stdout.startswith("not replayable: robot 2 failed at tick 3")
    stopped = rewrite(
        three,
        tmp_path / "stopped.mcap",
        extra=[(keys.control_key(three.run_id), Control(tick=4, action="stop", reason="SIGINT"))],
    )
    result = tlswarm("replay", str(stopped.path))
    assert result.returncode == 1
    assert result.stdout.startswith("not replayable: the run was stopped at tick 4 (SIGINT)")
    assert not_replayable(three) is None


# --- the command, end to end ---------------------------------------------------------------


def test_replay_of_a_real_run_is_identical(three, tmp_path):
    kept = tmp_path / "again.mcap"
    result = tlswarm("replay", str(three.path), "--keep", str(kept))
    assert result.returncode == 0, (result.stdout, result.stderr)
    match = re.match(r"identical \((\d+) messages, (\d+) ticks", result.stdout)
    assert match, result.stdout
    # Every message is compared but answers to the final obs that only one run sent (a race
    # in the robot process, at most 3 per robot; see docs/replay.md).
    compared = int(match.group(1))
    assert len(three.records) - 3 * len(three.robots) <= compared <= len(three.records)
    assert int(match.group(2)) == three.ticks
    again = open_log(kept)
    assert again.run_id == three.run_id  # same keys, so channels line up one to one
    assert set(again.channels) == set(three.channels)


def test_replay_reports_a_tampered_log(three, tmp_path):
    # The log says robot 2 went elsewhere at tick 2; the re-simulation cannot agree.
    topic = keys.cmd_key(three.run_id, 2)
    logged = next(m.message for m in three.messages(topic) if m.tick == 2)
    other = "W" if logged.action != "W" else "E"
    edited = rewrite(three, tmp_path / "tampered.mcap", _edit_at(topic, 2, action=other))
    result = tlswarm("replay", str(edited.path), "--json")
    assert result.returncode == 1, (result.stdout, result.stderr)
    data = json.loads(result.stdout)
    assert data["identical"] is False
    d = data["divergence"]
    assert (d["tick"], d["channel"], d["field"]) == (2, "robot/2/cmd", "action")
    assert (d["logged"], d["replayed"]) == (other, logged.action)


# --- bad input ---------------------------------------------------------------------------------


def _other_tool_mcap(path: Path, metadata: dict[str, str] | None = None) -> Path:
    with open(path, "wb") as f:
        writer = Writer(f)
        writer.start(profile="", library="some-other-tool")
        schema = writer.register_schema(name="Foo", encoding="jsonschema", data=b"{}")
        channel = writer.register_channel(topic="/foo", message_encoding="json", schema_id=schema)
        writer.add_message(channel_id=channel, log_time=0, publish_time=0, data=b"{}")
        if metadata is not None:
            writer.add_metadata("tlswarm", metadata)
        writer.finish()
    return path


def bad_inputs(tmp_path: Path, good: Path) -> dict[str, tuple[Path, str]]:
    """Each kind of bad input: name -> (file, what the one-line message must say)."""
    noise = tmp_path / "noise.mcap"
    noise.write_bytes(np.random.default_rng(1).bytes(2048))
    head = tmp_path / "head.mcap"
    head.write_bytes(good.read_bytes()[:12])
    return {
        "not mcap": (noise, "not an MCAP file"),
        "truncated": (head, "truncated MCAP file, nothing readable"),
        "other tool": (_other_tool_mcap(tmp_path / "o.mcap"), "without tlswarm metadata"),
        "version": (
            _other_tool_mcap(tmp_path / "v.mcap", {"format_version": "9", "run_id": "x"}),
            "log format version '9' is not supported",
        ),
        "missing": (tmp_path / "nope.mcap", "cannot open"),
    }


@pytest.mark.parametrize("kind", ["not mcap", "truncated", "other tool", "version", "missing"])
def test_bad_input_is_one_line_and_exit_2(three, tmp_path, kind):
    path, what = bad_inputs(tmp_path, three.path)[kind]
    one_line_error(tlswarm("replay", str(path)), "replay", what)


def test_unknown_robot_is_one_line_and_exit_2(three):
    result = tlswarm("replay", str(three.path), "--robot", "7")
    one_line_error(result, "replay", "no robot 7 in this log (robots: 0, 1, 2)")
