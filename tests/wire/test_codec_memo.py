"""wire.codec.decode_fast with a memo: the strict decode's values and errors, hits or not."""

from __future__ import annotations

import dataclasses
import json

from hypothesis import given, settings
from hypothesis import strategies as st

from tests.wire.strategies import messages, readings
from tests.wire.test_codec_fast import damaged, outcome
from tlswarm.logs.reader import open_log
from tlswarm.wire import codec
from tlswarm.wire.codec import decode, decode_fast, encode
from tlswarm.wire.messages import MESSAGE_TYPES, Obs, Reading, Share, type_for_schema

GOLDEN = "tests/data/golden.mcap"

# One memo for every example of a test: later examples meet entries of earlier ones, so the
# hits (and the near misses: same bytes but for the tick or the list) are exercised too.
_SHARED: dict = {}


def with_memo(memo: dict):
    def fn(cls, payload):
        return decode_fast(cls, payload, memo)

    return fn


def obs(**changes) -> Obs:
    base = Obs(
        tick=5,
        robot=0,
        pose=(5.5, 1.5, 0.0),
        cell=(1, 5),
        readings=(
            Reading(cell=(0, 4), free=False),
            Reading(cell=(1, 4), free=True, labels=("a",)),
        ),
        neighbours=(1, 2),
    )
    return dataclasses.replace(base, **changes)


@given(messages, st.integers(-(10**20), 10**20))
@settings(max_examples=300, deadline=None)
def test_a_message_and_its_copy_at_another_tick_decode_as_strictly(msg, tick) -> None:
    for m in (msg, dataclasses.replace(msg, tick=tick)):
        data = encode(m)
        assert outcome(with_memo(_SHARED), type(m), data) == outcome(decode, type(m), data)
        again = decode_fast(type(m), data, _SHARED)
        assert again == m and type(again.tick) is int and encode(again) == data


@given(st.lists(readings, max_size=4).map(tuple), st.integers(0, 1000), st.booleans())
@settings(max_examples=200, deadline=None)
def test_obs_and_shares_with_remembered_lists(cells, tick, final) -> None:
    for m in (obs(readings=cells, tick=tick, final=final), Share(tick=tick, robot=3, cells=cells)):
        data = encode(m)
        assert decode_fast(type(m), data, _SHARED) == m == decode(type(m), data)


@given(damaged())
@settings(max_examples=600, deadline=None)
def test_damaged_payloads_give_the_strict_value_or_error_with_a_memo(case) -> None:
    cls, raw = case
    assert outcome(with_memo(_SHARED), cls, raw) == outcome(decode, cls, raw)


def _cases() -> list[tuple[type, bytes]]:
    """Near misses of a remembered Obs: each shares most of its bytes with a memo entry.
    (Keys added at the top level go first: `{"cell":` is the message's own first key.)"""
    good = encode(obs())
    text = good.decode()
    readings_text = text[text.index('"readings":') + len('"readings":') : text.index(',"robot":')]
    wrong_tick = [
        text.replace('"tick":5', f'"tick":{t}') for t in ("5.0", "5e0", "05", "-", '"5"', "true")
    ]
    return [
        (Obs, good),
        *((Obs, t.encode()) for t in wrong_tick),
        # A duplicate key: json keeps the last one, so the list is the empty one.
        (Obs, text.replace('"robot":0', '"robot":0,"readings":[]').encode()),
        (Obs, text.replace('{"cell":', '{"readings":[],"cell":', 1).encode()),
        # A duplicate tick: the last one counts.
        (Obs, text.replace('{"cell":', '{"tick":7,"cell":', 1).encode()),
        # A key that ends like the field's, with an escaped quote inside.
        (Obs, text.replace('{"cell":', '{"x\\"readings":[],"cell":', 1).encode()),
        (Obs, text.replace('{"cell":', '{"x\\"tick":1,"cell":', 1).encode()),
        # The list's bytes with the wrong types, or nested wrong.
        (Obs, text.replace('"free":true', '"free":1').encode()),
        (Obs, text.replace('"labels":["a"]', '"labels":["a"],"robot":1').encode()),
        (Obs, text.replace(readings_text, readings_text[:-1]).encode()),
        (Obs, text.replace(readings_text, "[" + readings_text).encode()),
        (Obs, text.replace(readings_text, readings_text + "]").encode()),
        # Spaces the codec never writes (a valid payload, decoded alike).
        (Obs, text.replace('"tick":5', '"tick": 5').encode()),
        (Obs, text.replace('"readings":[', '"readings": [').encode()),
        (Obs, text.replace('"tick":5', '"tick":' + "9" * 30).encode()),
        # The list alone under another type.
        (Share, encode(Share(tick=5, robot=0, cells=obs().readings))),
        (Share, encode(Share(tick=5, robot=0, cells=obs().readings)).replace(b"[0,4]", b"[0,4.0]")),
    ]


def test_near_misses_of_remembered_payloads_decode_as_strictly() -> None:
    memo: dict = {}
    cases = _cases()
    for cls, raw in cases + cases:  # the second pass meets every entry of the first
        assert outcome(with_memo(memo), cls, raw) == outcome(decode, cls, raw), raw


def test_a_wrong_type_after_a_remembered_payload_is_the_strict_error() -> None:
    memo: dict = {}
    good = encode(obs())
    assert decode_fast(Obs, good, memo) == obs()
    bad = good.replace(b'"free":true', b'"free":1')
    strict = outcome(decode, Obs, bad)
    assert strict[0] == "error" and "readings[1].free" in strict[1]
    assert outcome(with_memo(memo), Obs, bad) == strict
    float_tick = good.replace(b'"tick":5', b'"tick":6.0')
    assert outcome(with_memo(memo), Obs, float_tick) == outcome(decode, Obs, float_tick)
    assert outcome(decode, Obs, float_tick)[0] == "error"


def test_the_memo_is_used_and_bounded(monkeypatch) -> None:
    memo: dict = {}
    first = decode_fast(Obs, encode(obs(tick=1)), memo)
    later = decode_fast(Obs, encode(obs(tick=2, pose=(6.5, 1.5, 0.0))), memo)
    assert later.readings is first.readings  # the list came from the memo
    assert decode_fast(Obs, encode(obs(tick=3)), memo).pose is first.pose  # the whole message
    monkeypatch.setattr(codec, "MEMO_LIMIT", 3)
    for t in range(20):
        decode_fast(Obs, encode(obs(tick=t, cell=(t, t))), memo)
    assert all(len(cache) <= 3 for cache in memo[Obs])


def test_every_golden_payload_decodes_as_strictly_with_a_memo() -> None:
    log = open_log(GOLDEN)
    memo: dict = {}
    for record in log.records + log.records:
        cls = type_for_schema(log.channels[record.topic].schema)
        assert cls in MESSAGE_TYPES.values()
        fast = decode_fast(cls, record.data, memo)
        assert fast == decode(cls, record.data) and encode(fast) == record.data


def test_payloads_that_are_not_json_are_the_strict_error_with_a_memo() -> None:
    memo: dict = {}
    decode_fast(Obs, encode(obs()), memo)
    for raw in (b"\xff\xfe{", "{}".encode("utf-16"), b"", b"null", b'{"tick":5}', b'"tick":5'):
        assert outcome(with_memo(memo), Obs, raw) == outcome(decode, Obs, raw), raw
    cut = encode(obs())[:-1]
    assert outcome(with_memo(memo), Obs, cut) == outcome(decode, Obs, cut)
    assert json.loads(encode(obs()))  # the base case is valid JSON


def test_an_integer_too_long_to_read_is_one_clear_error() -> None:
    raw = encode(obs()).replace(b'"tick":5', b'"tick":' + b"7" * 5000)
    for fn in (decode, decode_fast, with_memo({})):
        result = outcome(fn, Obs, raw)
        assert result[0] == "error" and "more than" in result[1] and "digits" in result[1]
