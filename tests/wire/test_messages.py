"""Message types: validation on construction, strict from_dict, JSON Schemas that agree."""

from __future__ import annotations

import dataclasses

import jsonschema
import pytest
from hypothesis import given, settings

from tests.wire.strategies import messages
from tlswarm.core.errors import TlswarmError
from tlswarm.wire.codec import decode_json, encode
from tlswarm.wire.messages import (
    MESSAGE_TYPES,
    Cmd,
    Event,
    Obs,
    Reading,
    Status,
    WireError,
    from_dict,
    json_schema,
    schema_name,
    to_dict,
    type_for_schema,
)


def _obs_dict(**changes):
    data = {
        "tick": 3,
        "robot": 1,
        "pose": [0.5, 1.5, 0.0],
        "cell": [1, 2],
        "readings": [{"cell": [1, 2], "free": True, "labels": ["a"]}],
        "neighbours": [0],
        "doors": [{"cell": [2, 2], "open": False}],
        "served": [],
        "failed": [],
        "robots": [{"robot": 0, "cell": [1, 3], "contact": False}],
        "final": False,
    }
    data.update(changes)
    return data


def test_registry_names_every_type_of_the_architecture():
    assert set(MESSAGE_TYPES) == {
        "Meta",
        "Clock",
        "Obs",
        "Cmd",
        "Share",
        "Status",
        "Event",
        "Control",
    }
    for name, cls in MESSAGE_TYPES.items():
        assert schema_name(cls) == f"tlswarm.{name}"
        assert type_for_schema(f"tlswarm.{name}") is cls
        assert "tick" in {f.name for f in dataclasses.fields(cls)}
    with pytest.raises(WireError, match="unknown schema name"):
        type_for_schema("foo.Obs")


def test_fields_match_architecture():
    # ARCHITECTURE.md "Wire": the field lists, in order (Meta gains control_period).
    expected = {
        "Meta": "tick run_id name seed scenario robots versions wall_started control_period",
        "Clock": "tick time final",
        "Obs": "tick robot pose cell readings neighbours doors served failed robots final",
        "Cmd": "tick robot action serve done",
        "Share": "tick robot cells served proposals intent priority yields meet stuck wants",
        "Status": (
            "tick robot dfa_state verdict outcome mode plan frontier reason wall_planning_ms "
            "probability"
        ),
        "Event": "tick kind robot detail",
        "Control": "tick action reason",
    }
    for name, fields in expected.items():
        assert [f.name for f in dataclasses.fields(MESSAGE_TYPES[name])] == fields.split()


def test_construction_normalises_lists_and_ints():
    obs = from_dict(Obs, _obs_dict(pose=[0, 1, 2]))
    assert obs.pose == (0.0, 1.0, 2.0) and all(type(x) is float for x in obs.pose)
    assert obs.cell == (1, 2)
    assert obs.readings == (Reading(cell=(1, 2), free=True, labels=("a",)),)
    built = Obs(tick=3, robot=1, pose=[0, 1, 2], cell=[1, 2], readings=obs.readings)
    assert built.pose == obs.pose and isinstance(built.readings, tuple)
    with pytest.raises(dataclasses.FrozenInstanceError):
        obs.tick = 4  # type: ignore[misc]


def test_keyword_only():
    with pytest.raises(TypeError):
        Event(1, "end")  # type: ignore[misc]


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"tick": "3"}, "Obs field tick: expected an integer, got str '3'"),
        ({"tick": True}, "Obs field tick: expected an integer, got boolean True"),
        ({"pose": [0.0, 1.0]}, "Obs field pose: expected a list of 3 items, got a list of 2"),
        ({"pose": [0.0, float("nan"), 1.0]}, "Obs field pose[1]: expected a finite number"),
        ({"cell": None}, "Obs field cell: expected a list of 2 items, got null"),
        (
            {"readings": [{"cell": [1, 2], "free": "yes", "labels": []}]},
            "Obs field readings[0].free: expected true or false",
        ),
        ({"readings": [{"cell": [1, 2], "free": True}]}, "lacks field 'labels'"),
        ({"neighbours": 3}, "Obs field neighbours: expected a list, got int 3"),
        ({"extra": 1}, "Obs has unknown field 'extra'"),
    ],
)
def test_from_dict_names_type_and_field(changes, message):
    with pytest.raises(WireError) as info:
        from_dict(Obs, _obs_dict(**changes))
    assert message in str(info.value)
    assert isinstance(info.value, TlswarmError)
    assert "\n" not in str(info.value)


def test_missing_field_and_not_an_object():
    data = _obs_dict()
    del data["cell"]
    with pytest.raises(WireError, match="Obs lacks field 'cell'"):
        from_dict(Obs, data)
    with pytest.raises(WireError, match="Obs: expected a JSON object, got a list"):
        from_dict(Obs, [1, 2])


def test_literals_are_enforced():
    with pytest.raises(WireError, match="Cmd field action: expected 'stay' or 'N'"):
        Cmd(tick=0, robot=0, action="up")
    with pytest.raises(WireError, match="Status field verdict"):
        Status(tick=0, robot=0, dfa_state=0, verdict="maybe", outcome="running", mode="idle")


def test_optional_fields():
    assert Event(tick=1, kind="end").robot is None
    st = Status(
        tick=0,
        robot=0,
        dfa_state=1,
        verdict="good",
        outcome="satisfied",
        mode="plan",
        frontier=[2, 3],
    )
    assert st.frontier == (2, 3)
    with pytest.raises(WireError, match="Status field frontier"):
        Status(
            tick=0,
            robot=0,
            dfa_state=1,
            verdict="good",
            outcome="satisfied",
            mode="plan",
            frontier=[2],
        )


@pytest.mark.parametrize("cls", list(MESSAGE_TYPES.values()), ids=list(MESSAGE_TYPES))
def test_schemas_are_valid_draft_2020_12(cls):
    schema = json_schema(cls)
    jsonschema.Draft202012Validator.check_schema(schema)
    assert schema["$schema"] == "https://json-schema.org/draft/2020-12/schema"
    assert schema["title"] == f"tlswarm.{cls.__name__}"
    assert set(schema["required"]) == {f.name for f in dataclasses.fields(cls)}


@settings(max_examples=150, deadline=None)
@given(messages)
def test_every_encoded_message_validates_against_its_schema(msg):
    validator = jsonschema.Draft202012Validator(json_schema(type(msg)))
    validator.validate(decode_json(encode(msg)))


def test_schema_and_from_dict_reject_the_same_mutations():
    good = _obs_dict()
    validator = jsonschema.Draft202012Validator(json_schema(Obs))
    validator.validate(good)
    mutations = [
        _obs_dict(tick="3"),
        _obs_dict(pose=[1.0]),
        _obs_dict(cell=[1, 2, 3]),
        _obs_dict(extra=0),
        _obs_dict(readings=[{"cell": [1, 2], "free": 1, "labels": []}]),
        _obs_dict(doors=[{"cell": [1, 2]}]),
        {k: v for k, v in good.items() if k != "robot"},
    ]
    for bad in mutations:
        assert not validator.is_valid(bad), bad
        with pytest.raises(WireError):
            from_dict(Obs, bad)


def test_to_dict_is_plain_json():
    obs = from_dict(Obs, _obs_dict())
    assert to_dict(obs) == _obs_dict()
