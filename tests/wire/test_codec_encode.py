"""wire.codec.encode (generated per type) writes exactly dumps(to_dict(msg)) for any message."""

from __future__ import annotations

from hypothesis import given, settings

from tests.wire.strategies import messages
from tlswarm.logs.reader import open_log
from tlswarm.wire.codec import decode, dumps, encode
from tlswarm.wire.messages import to_dict, type_for_schema


@given(messages)
@settings(max_examples=500, deadline=None)
def test_the_generated_encoder_writes_the_generic_walks_bytes(msg) -> None:
    assert encode(msg) == dumps(to_dict(msg))


def test_every_golden_payload_is_written_back_byte_for_byte() -> None:
    log = open_log("tests/data/golden.mcap")
    for record in log.records:
        cls = type_for_schema(log.channels[record.topic].schema)
        assert encode(decode(cls, record.data)) == record.data, record.topic
