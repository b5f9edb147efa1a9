"""wire.codec.decode_fast against the strict decode: same values, same errors, on any input."""

from __future__ import annotations

import json
from typing import Any

from hypothesis import given, settings
from hypothesis import strategies as st

from tests.wire.strategies import json_values, messages
from tlswarm.logs.reader import open_log
from tlswarm.wire.codec import decode, decode_fast, encode
from tlswarm.wire.messages import MESSAGE_TYPES, Obs, WireError, to_dict, type_for_schema

GOLDEN = "tests/data/golden.mcap"


def outcome(fn, cls: type, payload: Any) -> tuple:
    """What a decode gives: the value and its bytes, or the error text."""
    try:
        value = fn(cls, payload)
    except WireError as error:
        return ("error", str(error))
    return ("ok", value, encode(value), type(value))


@given(messages)
@settings(max_examples=300, deadline=None)
def test_the_codec_output_decodes_to_the_same_message(msg) -> None:
    data = encode(msg)
    fast = decode_fast(type(msg), data)
    assert fast == msg and encode(fast) == data
    assert outcome(decode_fast, type(msg), data) == outcome(decode, type(msg), data)


def _paths(data: Any, path: tuple = ()) -> list[tuple]:
    out = [path]
    if isinstance(data, dict):
        for k, v in data.items():
            out += _paths(v, (*path, k))
    elif isinstance(data, list):
        for i, v in enumerate(data):
            out += _paths(v, (*path, i))
    return out


def _replace(data: Any, path: tuple, value: Any) -> Any:
    if not path:
        return value
    head, rest = path[0], path[1:]
    if isinstance(data, dict):
        return {**data, head: _replace(data[head], rest, value)}
    copy = list(data)
    copy[head] = _replace(copy[head], rest, value)
    return copy


@st.composite
def damaged(draw) -> tuple[type, bytes]:
    """A message's JSON with one value anywhere replaced, a key dropped or added, or the bytes
    cut, re-encoded canonically or loosely."""
    msg = draw(messages)
    data = to_dict(msg)
    paths = _paths(data)
    path = draw(st.sampled_from(paths))
    kind = draw(st.sampled_from(["replace", "drop", "add", "cut", "int-for-float"]))
    if kind == "replace":
        data = _replace(data, path, draw(json_values))
    elif kind == "drop" and path:
        parent = _replace(data, (), data)
        for step in path[:-1]:
            parent = parent[step]
        if isinstance(parent, dict):
            del parent[path[-1]]
    elif kind == "add":
        data = {**data, draw(st.text(max_size=5)): draw(json_values)}
    elif kind == "int-for-float":
        data = json.loads(json.dumps(data).replace(".0,", ",").replace(".0]", "]"))
    text = json.dumps(data, sort_keys=draw(st.booleans()), separators=(",", ":"))
    raw = text.encode()
    if kind == "cut":
        raw = raw[: draw(st.integers(0, max(0, len(raw) - 1)))]
    return type(msg), raw


@given(damaged())
@settings(max_examples=600, deadline=None)
def test_damaged_payloads_give_the_strict_decode_s_value_or_error(case) -> None:
    cls, raw = case
    assert outcome(decode_fast, cls, raw) == outcome(decode, cls, raw)


def test_bytes_that_are_not_utf8_or_json_are_the_strict_error() -> None:
    for raw in (b"\xff\xfe{", "{}".encode("utf-16"), b"[1, 2", b"", b"null", b'{"tick": 1}'):
        fast, strict = outcome(decode_fast, Obs, raw), outcome(decode, Obs, raw)
        assert fast == strict and fast[0] == "error", raw


def test_every_golden_payload_decodes_as_strictly() -> None:
    log = open_log(GOLDEN)
    for record in log.records:
        cls = type_for_schema(log.channels[record.topic].schema)
        assert cls in MESSAGE_TYPES.values()
        fast = decode_fast(cls, record.data)
        assert fast == decode(cls, record.data) and encode(fast) == record.data
