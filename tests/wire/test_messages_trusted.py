"""Trusted message construction vs the checked one: equal, same bytes; decoding stays strict."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.wire.strategies import doors, messages, readings
from tlswarm.agents.minds.single import SingleMind
from tlswarm.agents.scenario import load_scenario
from tlswarm.coordinator.harness import run
from tlswarm.wire.codec import decode, decode_fast, encode
from tlswarm.wire.messages import Cmd, Share, Status, WireError, to_dict

ROOT = Path(__file__).resolve().parents[2]
records = st.one_of(messages, readings, doors)


def fields_of(msg) -> dict:
    return {f.name: getattr(msg, f.name) for f in dataclasses.fields(msg)}


def hash_of(msg):
    try:
        return hash(msg)
    except TypeError:  # a dict field (Meta.versions, Share.proposals): unhashable either way
        return "unhashable"


def checked_again(msg):
    """The same values through the checked constructor."""
    return type(msg)(**fields_of(msg))


@given(records)
@settings(max_examples=300, deadline=None)
def test_trusted_equals_the_checked_constructor(msg) -> None:
    # ``msg`` was built by the checked constructor, so its fields are valid and normal.
    trusted = type(msg).trusted(**fields_of(msg))
    assert type(trusted) is type(msg)
    assert trusted == msg and msg == trusted
    assert hash_of(trusted) == hash_of(msg)
    assert to_dict(trusted) == to_dict(msg)
    assert fields_of(trusted) == fields_of(msg)


@given(messages)
@settings(max_examples=300, deadline=None)
def test_trusted_encodes_to_the_same_bytes_and_decodes_back(msg) -> None:
    trusted = type(msg).trusted(**fields_of(msg))
    data = encode(trusted)
    assert data == encode(msg)
    assert decode(type(msg), data) == msg
    assert decode_fast(type(msg), data) == msg


@given(records, st.data())
@settings(max_examples=200, deadline=None)
def test_omitted_fields_take_the_dataclass_defaults(msg, data) -> None:
    optional = [
        f.name
        for f in dataclasses.fields(msg)
        if f.default is not dataclasses.MISSING or f.default_factory is not dataclasses.MISSING
    ]
    dropped = data.draw(st.sets(st.sampled_from(optional)) if optional else st.just(set()))
    given_fields = {k: v for k, v in fields_of(msg).items() if k not in dropped}
    checked = type(msg)(**given_fields)
    trusted = type(msg).trusted(**given_fields)
    assert trusted == checked
    assert encode(trusted) == encode(checked)


def test_missing_and_unknown_fields_are_type_errors_naming_the_type() -> None:
    with pytest.raises(TypeError, match=r"Cmd\.trusted\(\) missing .*'robot'"):
        Cmd.trusted(tick=1, action="N")
    with pytest.raises(TypeError, match=r"Cmd\.trusted\(\) got an unexpected keyword .*'bogus'"):
        Cmd.trusted(tick=1, robot=0, action="N", bogus=1)
    with pytest.raises(TypeError):
        Cmd.trusted(1, 0, "N")  # keyword-only, as the checked constructor


def test_decoding_stays_strict_for_what_the_trusted_path_lets_through() -> None:
    # The trusted path checks nothing (it is for our own, already valid values) ...
    bad = Cmd.trusted(tick=3, robot=0, action="fly")
    data = encode(bad)
    # ... but anything coming back from the wire or a log is checked, by both decoders.
    for fn in (decode, decode_fast):
        with pytest.raises(WireError, match="action"):
            fn(Cmd, data)
    with pytest.raises(WireError, match="action"):
        checked_again(bad)


@pytest.mark.parametrize(
    ("scenario", "ticks"),
    [(ROOT / "tests" / "data" / "three.toml", None), (ROOT / "examples" / "explore.toml", 150)],
)
def test_the_planner_messages_equal_the_checked_constructor(scenario, ticks) -> None:
    # The single-robot mind builds its Cmd, Share and Status with the trusted path: on real
    # runs (three robots sharing, and exploration of an unknown building with frontier plans)
    # each must be exactly what the checked constructor makes of the same values.
    scenario = load_scenario(scenario)
    minds = {r.id: SingleMind.build(scenario, r.id) for r in scenario.robots}
    trace = run(scenario, ticks, minds=minds)
    seen = [m for row in (*trace.cmds, *trace.shares, *trace.statuses) for m in row]
    kinds = {type(m) for m in seen}
    assert kinds == {Cmd, Share, Status}
    assert any(m.plan[1:] for m in seen if type(m) is Status)  # some real plans
    assert any(m.cells for m in seen if type(m) is Share)  # some real news
    for msg in seen:
        again = checked_again(msg)
        assert again == msg
        assert encode(again) == encode(msg)
        for value in fields_of(msg).values():
            # Normal already: nothing the checked constructor would have converted.
            assert type(value) in (int, float, str, bool, tuple, type(None))
