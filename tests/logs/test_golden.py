"""Golden log: tests/data/golden.mcap and its JSON dump; a wire or log format change is a diff.

Refresh deliberately (after a wanted change to the wire format, the log layout, the sim or the
planner), then review and commit the diff of golden.json:

    .venv/bin/python -m tests.logs.test_golden --refresh
"""

from __future__ import annotations

import argparse
import difflib
import json
import sys
import tempfile
from pathlib import Path
from typing import Any

from mcap.records import Channel, Schema
from mcap.stream_reader import StreamReader

from tlswarm.logs.reader import RunLog, open_log
from tlswarm.logs.replay import final_tick
from tlswarm.wire.codec import decode, encode, is_wall_field
from tlswarm.wire.messages import type_for_schema

DATA = Path(__file__).resolve().parents[1] / "data"
GOLDEN_MCAP = DATA / "golden.mcap"
GOLDEN_JSON = DATA / "golden.json"

# Two robots on a tiny, partially known map: a few ticks, sensing, a share between robots in
# range, both tasks satisfied. Only used by --refresh; the test reads it back from golden.mcap.
SCENARIO = """\
# The golden log's scenario (tests/logs/test_golden.py): two robots, a few ticks.
[run]
name = "golden"
seed = 3
max_ticks = 40
control_period = 0.5

[world]
map = \"\"\"
#######
#a....#
#....b#
#######
\"\"\"
known = "start"

[labels]
a = "alpha"
b = "beta"

[sensing]
range = 1

[[robot]]
start = [1, 2]
task = "F beta"
comm_range = 3

[[robot]]
start = [2, 4]
task = "F alpha"
comm_range = 3
"""

# Metadata that depends on the machine or the moment, not on the format or the run.
_VOLATILE_METADATA = {"run_id", "recorder_pid", "recorder_versions", "versions", "meta", "pids"}


def _normalise(value: Any, run_id: str) -> Any:
    if isinstance(value, dict):
        return {
            k: "<wall>" if is_wall_field(k) else _normalise(v, run_id) for k, v in value.items()
        }
    if isinstance(value, list):
        return [_normalise(v, run_id) for v in value]
    if isinstance(value, str) and run_id:
        return value.replace(run_id, "<run>")
    return value


def dump(log: RunLog) -> dict[str, Any]:
    """Everything format-relevant in a log, as JSON data independent of machine and moment.

    Left out: wall-clock fields, the run id, package versions and process ids; and, as in
    replay, a robot's answer to the final obs (whether it sends one is a race in the robot
    process, see docs/replay.md).
    """
    run_id = log.run_id
    final = final_tick(log)
    answers = {"cmd", "share", "status"}
    messages = []
    counts: dict[str, int] = {}
    for item in log.messages(decode="dict"):
        channel = item.topic.rsplit("/", 1)[-1]
        if item.tick == final and "/robot/" in item.topic and channel in answers:
            continue
        payload = _normalise(item.message, run_id)
        if isinstance(payload, dict) and "versions" in payload:
            payload["versions"] = "<versions>"
        topic = item.topic.replace(run_id, "<run>")
        counts[topic] = counts.get(topic, 0) + 1
        messages.append(
            {"tick": item.tick, "topic": topic, "sequence": item.sequence, "payload": payload}
        )
    schemas: dict[int, Schema] = {}
    channels = []
    with open(log.path, "rb") as f:
        for record in StreamReader(f).records:
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                schema = schemas[record.schema_id]
                topic = record.topic.replace(run_id, "<run>")
                channels.append(
                    {
                        "topic": topic,
                        "message_encoding": record.message_encoding,
                        "metadata": dict(record.metadata),
                        "schema_name": schema.name,
                        "schema_encoding": schema.encoding,
                        "schema": json.loads(schema.data),
                        "count": counts.get(topic, 0),
                    }
                )
    channels.sort(key=lambda c: c["topic"])
    metadata = {
        k: _normalise(v, run_id)
        for k, v in sorted(log.metadata.items())
        if k not in _VOLATILE_METADATA
    }
    # The recorder counts every message it wrote; the dump leaves the final answers out.
    metadata.pop("messages", None)
    return {"metadata": metadata, "channels": channels, "messages": messages}


def dumps(data: dict[str, Any]) -> str:
    return json.dumps(data, indent=1, sort_keys=True) + "\n"


def _diff(expected: str, got: str) -> str:
    lines = difflib.unified_diff(
        expected.splitlines(), got.splitlines(), "golden.json", "now", lineterm="", n=2
    )
    return "\n".join(list(lines)[:80])


def test_the_golden_log_gives_the_golden_dump():
    expected = GOLDEN_JSON.read_text()
    got = dumps(dump(open_log(GOLDEN_MCAP)))
    assert got == expected, "the golden log reads differently now:\n" + _diff(expected, got)


def test_every_golden_message_decodes_and_reencodes_to_the_same_bytes():
    # Decoding into today's wire types is strict (exactly the fields of the type), and the
    # codec must write the very bytes the processes wrote then.
    log = open_log(GOLDEN_MCAP)
    types = {topic: type_for_schema(info.schema) for topic, info in log.channels.items()}
    for record in log.records:
        assert encode(decode(types[record.topic], record.data)) == record.data, record.topic


def test_a_fresh_run_gives_the_golden_dump(tmp_path):
    # The same scenario and seed through today's processes: any change to the wire format,
    # the log layout, the sim or the planner shows up here as a diff.
    from tests.logs.test_replay import run_scenario

    golden = open_log(GOLDEN_MCAP)
    scenario = tmp_path / "golden.toml"
    scenario.write_text(golden.scenario)
    fresh = run_scenario(scenario, tmp_path / "fresh.mcap", "--seed", str(golden.seed))
    expected = GOLDEN_JSON.read_text()
    got = dumps(dump(fresh))
    assert got == expected, "a fresh run differs from the golden dump:\n" + _diff(expected, got)


def refresh() -> None:
    """Run the golden scenario through the real processes; write golden.mcap and golden.json."""
    from tests.logs.test_replay import run_scenario

    with tempfile.TemporaryDirectory() as tmp:
        scenario = Path(tmp) / "golden.toml"
        scenario.write_text(SCENARIO)
        log = run_scenario(scenario, GOLDEN_MCAP)
    GOLDEN_JSON.write_text(dumps(dump(log)))
    print(f"wrote {GOLDEN_MCAP} ({GOLDEN_MCAP.stat().st_size} bytes, {log.ticks} ticks)")
    print(f"wrote {GOLDEN_JSON} ({GOLDEN_JSON.stat().st_size} bytes); review its diff")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(prog="python -m tests.logs.test_golden")
    parser.add_argument("--refresh", action="store_true", help="rewrite the golden files")
    if parser.parse_args().refresh:
        refresh()
    else:
        parser.print_help()
        sys.exit(2)
