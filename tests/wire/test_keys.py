"""Key expressions: builders and the parser agree; every channel maps to its message type."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from tlswarm.wire import keys
from tlswarm.wire.messages import Clock, Cmd, Control, Event, Meta, Obs, Share, Status, WireError

run_ids = st.text(alphabet="abcXYZ019_.-", min_size=1, max_size=10)


def test_literal_keys():
    assert keys.meta_key("r1") == "tlswarm/r1/meta"
    assert keys.clock_key("r1") == "tlswarm/r1/clock"
    assert keys.event_key("r1") == "tlswarm/r1/event"
    assert keys.control_key("r1") == "tlswarm/r1/control"
    assert keys.obs_key("r1", 3) == "tlswarm/r1/robot/3/obs"
    assert keys.cmd_key("r1", 0) == "tlswarm/r1/robot/0/cmd"
    assert keys.share_key("r1", 12) == "tlswarm/r1/robot/12/share"
    assert keys.status_key("r1", 2) == "tlswarm/r1/robot/2/status"
    assert keys.alive_key("r1", "recorder") == "tlswarm/r1/alive/recorder/0"
    assert keys.run_wildcard("r1") == "tlswarm/r1/**"
    assert keys.robot_wildcard("r1", "share") == "tlswarm/r1/robot/*/share"


@given(run_ids, st.integers(0, 10**5))
def test_parse_inverts_builders(run_id, i):
    expected = {
        keys.meta_key(run_id): Meta,
        keys.clock_key(run_id): Clock,
        keys.event_key(run_id): Event,
        keys.control_key(run_id): Control,
        keys.obs_key(run_id, i): Obs,
        keys.cmd_key(run_id, i): Cmd,
        keys.share_key(run_id, i): Share,
        keys.status_key(run_id, i): Status,
    }
    for key, cls in expected.items():
        parsed = keys.parse_key(key)
        assert parsed.run_id == run_id
        assert keys.channel_type(key) is cls
        if "/robot/" in key:
            assert parsed.robot == i
    alive = keys.parse_key(keys.alive_key(run_id, "robot", i))
    assert (alive.channel, alive.role, alive.index) == ("alive", "robot", i)


@pytest.mark.parametrize(
    "key",
    [
        "tlswarm/r1",
        "other/r1/meta",
        "tlswarm/r1/robot/x/obs",
        "tlswarm/r1/robot/01/obs",
        "tlswarm/r1/robot/1/odom",
        "tlswarm/r1/alive/ghost/0",
        "tlswarm/r*/meta",
    ],
)
def test_bad_keys(key):
    with pytest.raises(WireError, match="key"):
        keys.parse_key(key)


def test_bad_builder_arguments():
    with pytest.raises(WireError, match="run id"):
        keys.meta_key("a/b")
    with pytest.raises(WireError, match="robot id"):
        keys.obs_key("r", -1)
    with pytest.raises(WireError, match="liveliness role"):
        keys.alive_key("r", "ghost")
    with pytest.raises(WireError, match="liveliness token"):
        keys.channel_type("tlswarm/r/alive/sim/0")
