"""The recorder's tick check (msgspec, issue 15): what it keeps and what it skips."""

from __future__ import annotations

import json

import pytest

from tests.logs.test_recorder import meta
from tlswarm.logs.reader import open_log
from tlswarm.logs.recorder import write_log
from tlswarm.wire import keys
from tlswarm.wire.codec import encode
from tlswarm.wire.messages import Clock

RUN = "rt1"

BAD = [
    b"not json",
    b'{"final":false,"tick":NaN,"time":0.0}',  # json.loads takes NaN; no wire message has one
    b'{"final":false,"time":0.0}',  # no tick
    b'{"final":false,"tick":1.0,"time":0.0}',  # a float tick
    b'{"final":false,"tick":true,"time":0.0}',  # a bool is no tick
    b'{"final":false,"tick":-3,"time":0.0}',  # negative
    b'{"final":false,"tick":1,"time":0.0} x',  # trailing bytes
    b'[{"tick":1}]',  # not an object
    b"\xff\xfe{",  # not UTF-8
]


@pytest.mark.parametrize("payload", BAD)
def test_a_payload_without_an_integer_tick_is_skipped_and_counted(tmp_path, payload):
    good = Clock(tick=0, time=0.0)
    items = [(keys.meta_key(RUN), meta(RUN), 1), (keys.clock_key(RUN), payload, 1)]
    items.append((keys.clock_key(RUN), good, 1))
    log = open_log(write_log(tmp_path / "skip.mcap", RUN, items))
    assert json.loads(log.metadata["skipped"]) == {keys.clock_key(RUN): 1}
    assert [r.data for r in log.records if r.topic == keys.clock_key(RUN)] == [encode(good)]


def test_the_tick_of_the_top_level_object_is_used_not_a_nested_one(tmp_path):
    payload = b'{"final":false,"nested":{"tick":99},"tick":4,"time":2.0}'
    items = [(keys.meta_key(RUN), meta(RUN), 1), (keys.clock_key(RUN), payload, 1)]
    log = open_log(write_log(tmp_path / "nested.mcap", RUN, items), warn=False)
    (record,) = [r for r in log.records if r.topic == keys.clock_key(RUN)]
    assert record.tick == 4 and record.data == payload
