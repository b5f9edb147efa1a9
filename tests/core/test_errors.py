"""Errors carry what, where and expected; the command lines map their kinds to exit codes."""

from __future__ import annotations

from tlswarm.core.errors import Declined, RuntimeFailure, TlswarmError
from tlswarm.core.exits import exit_code
from tlswarm.core.scenario import ScenarioError
from tlswarm.logs.replay import NotReplayable
from tlswarm.wire.session import BusFailure


def test_the_message_is_built_from_the_data() -> None:
    error = TlswarmError("unknown key 'bogus'", where="a.toml:3: [run]", expected="one of [seed]")
    assert str(error) == "a.toml:3: [run]: unknown key 'bogus'; expected one of [seed]"
    assert (error.what, error.where, error.expected) == (
        "unknown key 'bogus'",
        "a.toml:3: [run]",
        "one of [seed]",
    )
    assert str(TlswarmError("just this")) == "just this"


def test_exit_codes_by_kind() -> None:
    assert exit_code(ScenarioError("x")) == 2
    assert exit_code(TlswarmError("x")) == 2
    assert exit_code(RuntimeFailure("x")) == 3
    assert exit_code(BusFailure("x")) == 3
    assert exit_code(Declined("x")) == 1
    assert exit_code(NotReplayable("x")) == 1


def test_no_error_carries_an_exit_code() -> None:
    assert not any(hasattr(e("x"), "exit_code") for e in (TlswarmError, RuntimeFailure, Declined))
