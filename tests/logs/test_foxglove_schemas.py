"""Foxglove compatibility: json channels with jsonschema schemas, and every message validates."""

from __future__ import annotations

import json
from pathlib import Path

import jsonschema
import pytest
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader

from tests.logs.test_golden import GOLDEN_MCAP
from tests.logs.test_replay import ROOT, run_scenario


def _channels_and_messages(path: Path):
    """Straight from the MCAP records, as Foxglove reads them (no tlswarm reader involved)."""
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    messages: list[Message] = []
    with open(path, "rb") as f:
        for record in StreamReader(f).records:
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                channels[record.id] = record
            elif isinstance(record, Message):
                messages.append(record)
    return schemas, channels, messages


@pytest.fixture(scope="module")
def example_log(tmp_path_factory) -> Path:
    # The team example has every message type in use: shares with proposals, served events.
    path = tmp_path_factory.mktemp("fox") / "team4.mcap"
    run_scenario(ROOT / "examples" / "team4.toml", path, "--max-ticks", "20")
    return path


def _check(path: Path) -> int:
    schemas, channels, messages = _channels_and_messages(path)
    assert channels and messages
    validators = {}
    for channel in channels.values():
        assert channel.message_encoding == "json", channel.topic
        schema = schemas[channel.schema_id]
        assert schema.encoding == "jsonschema", channel.topic
        assert schema.name.startswith("tlswarm."), schema.name
        body = json.loads(schema.data)
        jsonschema.Draft202012Validator.check_schema(body)
        assert body["type"] == "object" and "$ref" not in json.dumps(body)
        validators[channel.id] = jsonschema.Draft202012Validator(body)
    for message in messages:
        validator = validators[message.channel_id]
        errors = list(validator.iter_errors(json.loads(message.data)))
        assert not errors, (channels[message.channel_id].topic, message.sequence, errors[0])
    return len(messages)


def test_every_message_of_an_example_log_validates(example_log):
    assert _check(example_log) > 100


def test_every_message_of_the_golden_log_validates():
    assert _check(GOLDEN_MCAP) > 50


def test_the_schemas_reject_a_wrong_message(example_log):
    # The check can fail: the same schemas refuse a payload of the wrong shape.
    schemas, channels, messages = _channels_and_messages(example_log)
    by_name = {
        schemas[c.schema_id].name: json.loads(schemas[c.schema_id].data) for c in channels.values()
    }
    obs_channel = next(c for c in channels.values() if c.topic.endswith("/obs"))
    obs = json.loads(next(m for m in messages if m.channel_id == obs_channel.id).data)
    validator = jsonschema.Draft202012Validator(by_name["tlswarm.Obs"])
    assert validator.is_valid(obs)
    for bad in (
        {**obs, "tick": "3"},
        {**obs, "cell": [1]},
        {k: v for k, v in obs.items() if k != "pose"},
        {**obs, "extra": 1},
        {**obs, "readings": [{"cell": [0, 0], "free": "yes", "labels": []}]},
    ):
        assert not validator.is_valid(bad), bad
    cmd = jsonschema.Draft202012Validator(by_name["tlswarm.Cmd"])
    assert not cmd.is_valid({"tick": 0, "robot": 0, "action": "jump", "serve": [], "done": False})
