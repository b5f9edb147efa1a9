"""The byte comparison with remembered plan texts: the same answers as without, exact types."""

from __future__ import annotations

import dataclasses
from typing import Any

from hypothesis import given, settings
from hypothesis import strategies as st

from tests.logs.test_robot_replay_compare import statuses
from tests.wire.strategies import messages
from tlswarm.logs.robot_replay import _ENCODER, _encode, _same_bytes
from tlswarm.wire.codec import encode
from tlswarm.wire.messages import Status

_PLANS: dict[bytes, Any] = {}  # shared by the examples, so later ones meet remembered plans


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
    plans: dict[bytes, Any] = {}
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


def _with_plan(status: Status, plan: tuple) -> Status:
    changed = object.__new__(type(status))
    for f in dataclasses.fields(status):
        object.__setattr__(changed, f.name, getattr(status, f.name))
    object.__setattr__(changed, "plan", plan)  # unchecked, as a planner bug could make it
    return changed


def test_a_plan_walked_cell_by_cell_gives_the_answers_without_memo() -> None:
    # The last plan less its first cell (its text less the first cell's) is the common case;
    # a tail equal to it but for a cell's type, or another tail, must not take that way.
    plans: dict[bytes, Any] = {}
    plan = tuple((r, 3) for r in range(20))
    base = Status(
        tick=0,
        robot=0,
        dfa_state=0,
        verdict="inconclusive",
        outcome="running",
        mode="frontier",
        plan=plan,
        wall_planning_ms=0.25,
    )
    for k in range(12):
        status = dataclasses.replace(base, tick=k, plan=plan[k:])
        logged = encode(status)
        assert _same_bytes(status, logged, plans) and _same_bytes(status, logged)
        again = _with_plan(status, plan[k:])  # the same plan object again (a robot waiting)
        assert _same_bytes(again, logged, plans)
        floats = _with_plan(status, ((float(k + 1), 3.0), *plan[k + 2 :]))
        tail = encode(dataclasses.replace(base, tick=k, plan=plan[k + 1 :]))
        assert not _same_bytes(floats, tail, plans) and not _same_bytes(floats, tail)
        shifted = _with_plan(status, tuple((r, 4) for r in range(k + 1, 20)))
        assert not _same_bytes(shifted, tail, plans) and not _same_bytes(shifted, tail)
        assert _same_bytes(status, logged, plans)  # the memo still answers for the real plan
