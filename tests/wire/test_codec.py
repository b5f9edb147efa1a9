"""Codec: canonical bytes (checked against ARCHITECTURE.md's json.dumps call), exact round trips."""

from __future__ import annotations

import dataclasses
import json

import pytest
from hypothesis import given, settings

from tests.wire.strategies import messages
from tlswarm.wire.codec import WALL_FIELDS, decode, encode, strip_wall
from tlswarm.wire.messages import MESSAGE_TYPES, Clock, Meta, Obs, Status, WireError


def _oracle(msg) -> bytes:
    # ARCHITECTURE.md's rule, literally: json.dumps(asdict(msg), ...) in UTF-8.
    return json.dumps(
        dataclasses.asdict(msg), sort_keys=True, separators=(",", ":"), allow_nan=False
    ).encode("utf-8")


@settings(max_examples=200, deadline=None)
@given(messages)
def test_encode_matches_the_architecture_rule_and_round_trips(msg):
    data = encode(msg)
    assert data == _oracle(msg)
    back = decode(type(msg), data)
    assert back == msg
    assert encode(back) == data


def test_canonical_form_by_hand():
    msg = Clock(tick=7, time=0.7000000000000001, final=False)
    assert encode(msg) == b'{"final":false,"tick":7,"time":0.7000000000000001}'
    assert decode(Clock, b'{"final":true,"tick":2,"time":0.2}') == Clock(
        tick=2, time=0.2, final=True
    )


def test_non_finite_floats_are_refused():
    with pytest.raises(WireError, match="Clock field time: expected a finite number"):
        Clock(tick=0, time=float("inf"))


def test_bad_bytes():
    with pytest.raises(WireError, match="Clock: payload is not JSON"):
        decode(Clock, b"{tick")
    with pytest.raises(WireError, match="Clock: payload is not UTF-8"):
        decode(Clock, b"\xff\xfe")
    with pytest.raises(WireError, match="Clock lacks field 'time'"):
        decode(Clock, b'{"tick":1,"final":false}')


def test_wall_fields_are_exactly_the_wall_prefixed_ones():
    assert WALL_FIELDS["Meta"] == ("wall_started",)
    assert WALL_FIELDS["Status"] == ("wall_planning_ms",)
    assert all(WALL_FIELDS[name] == () for name in MESSAGE_TYPES if name not in {"Meta", "Status"})
    status = Status(
        tick=1,
        robot=0,
        dfa_state=2,
        verdict="inconclusive",
        outcome="running",
        mode="frontier",
        wall_planning_ms=3.5,
    )
    stripped = strip_wall(json.loads(encode(status)))
    assert "wall_planning_ms" not in stripped
    assert set(stripped) == {f.name for f in dataclasses.fields(Status)} - {"wall_planning_ms"}
    meta = Meta(
        run_id="r",
        name="n",
        seed=1,
        scenario="",
        robots=(0,),
        versions={},
        wall_started=1.0,
        control_period=0.5,
    )
    assert "wall_started" not in strip_wall(json.loads(encode(meta)))
    obs = Obs(tick=0, robot=0, pose=(0.0, 0.0, 0.0), cell=(0, 0))
    assert strip_wall(json.loads(encode(obs))) == json.loads(encode(obs))
