"""The per-robot replay's byte comparison: equal exactly when wire.codec.encode agrees."""

from __future__ import annotations

import dataclasses

from hypothesis import given, settings
from hypothesis import strategies as st

from tests.wire.strategies import cells, messages
from tlswarm.logs.robot_replay import _same_bytes
from tlswarm.wire.codec import WALL_FIELDS, encode, strip_wall
from tlswarm.wire.messages import Status, to_dict

plans = st.lists(cells, min_size=0, max_size=40).map(tuple)
statuses = st.builds(
    Status,
    tick=st.integers(0, 10**6),
    robot=st.integers(0, 64),
    dfa_state=st.integers(0, 100),
    verdict=st.sampled_from(["good", "bad", "inconclusive"]),
    outcome=st.sampled_from(["running", "satisfied", "unsatisfiable", "failed"]),
    mode=st.sampled_from(["plan", "frontier", "idle"]),
    plan=plans,
    frontier=st.none() | cells,
    reason=st.text(max_size=20),
    wall_planning_ms=st.floats(0, 1e6),
)


@given(st.one_of(messages, statuses))
@settings(max_examples=300, deadline=None)
def test_a_message_matches_its_own_bytes(msg) -> None:
    assert _same_bytes(msg, encode(msg))


@given(statuses, st.floats(0, 1e6))
@settings(max_examples=200, deadline=None)
def test_wall_fields_are_taken_from_the_log(status, wall) -> None:
    assert WALL_FIELDS["Status"] == ("wall_planning_ms",)
    logged = encode(dataclasses.replace(status, wall_planning_ms=wall))
    assert _same_bytes(status, logged)


@given(st.one_of(messages, statuses), st.one_of(messages, statuses))
@settings(max_examples=300, deadline=None)
def test_different_messages_differ(a, b) -> None:
    same = type(a) is type(b) and strip_wall(to_dict(a)) == strip_wall(to_dict(b))
    assert _same_bytes(a, encode(b)) == same or (same and encode(a) != encode(b))


@given(statuses, st.data())
@settings(max_examples=200, deadline=None)
def test_one_changed_plan_cell_is_seen(status, data) -> None:
    if not status.plan:
        return
    i = data.draw(st.integers(0, len(status.plan) - 1))
    r, c = status.plan[i]
    plan = (*status.plan[:i], (r, c + 1), *status.plan[i + 1 :])
    assert not _same_bytes(dataclasses.replace(status, plan=plan), encode(status))
