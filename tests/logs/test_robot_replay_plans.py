"""The byte comparison with remembered plan texts: the same answers as without, exact types."""

from __future__ import annotations

import dataclasses

from hypothesis import given, settings
from hypothesis import strategies as st

from tests.logs.test_robot_replay_compare import statuses
from tests.wire.strategies import messages
from tlswarm.logs.robot_replay import _ENCODER, _encode, _same_bytes
from tlswarm.wire.codec import encode
from tlswarm.wire.messages import Status

_PLANS: dict[bytes, str] = {}  # shared by the examples, so later ones meet remembered plans


@given(st.one_of(messages, statuses), st.one_of(messages, statuses))
@settings(max_examples=300, deadline=None)
def test_remembered_plans_give_the_same_answers(a, b) -> None:
    for value, logged in ((a, encode(a)), (a, encode(b)), (b, encode(a))):
        assert _same_bytes(value, logged, _PLANS) == _same_bytes(value, logged)


@given(statuses)
@settings(max_examples=200, deadline=None)
def test_the_c_encoder_made_once_writes_the_encoder_s_text(status) -> None:
    data = {name: getattr(status, name) for name in ("plan", "frontier", "reason", "tick")}
    assert _encode(data) == _ENCODER.encode(data)


def test_floats_or_bools_equal_to_a_remembered_plan_are_not_the_same_bytes() -> None:
    plans: dict[bytes, str] = {}
    plan = tuple((1, c) for c in range(12))
    status = Status(
        tick=3,
        robot=0,
        dfa_state=1,
        verdict="inconclusive",
        outcome="running",
        mode="plan",
        plan=plan,
        wall_planning_ms=0.5,
    )
    logged = encode(status)
    assert _same_bytes(status, logged, plans) and plans  # remembered
    for cell in ((1.0, 0), (True, 0), (1, False)):
        # Equal as tuples (and as dict keys), written differently.
        other = (cell, *plan[1:])
        assert other == plan
        changed = object.__new__(type(status))
        for f in dataclasses.fields(status):
            object.__setattr__(changed, f.name, getattr(status, f.name))
        object.__setattr__(changed, "plan", other)  # a planner bug the trusted path would allow
        assert not _same_bytes(changed, logged, plans)
        assert not _same_bytes(changed, logged)
    assert _same_bytes(status, logged, plans)


def test_a_logged_wall_field_that_is_not_a_number_is_not_the_same_bytes() -> None:
    status = Status(tick=3, robot=0, dfa_state=1, verdict="good", outcome="running", mode="plan")
    logged = encode(status).replace(b'"wall_planning_ms":0.0', b'"wall_planning_ms":1-2')
    assert logged != encode(status)
    assert not _same_bytes(status, logged) and not _same_bytes(status, logged, {})
