"""Zenoh key expressions of a run (``tlswarm/<run>/...``): builders, a parser, and key -> type."""

from __future__ import annotations

import dataclasses
import re

from tlswarm.wire.messages import Clock, Cmd, Control, Event, Meta, Obs, Share, Status, WireError

ROOT = "tlswarm"
ROBOT_CHANNELS: dict[str, type] = {"obs": Obs, "cmd": Cmd, "share": Share, "status": Status}
RUN_CHANNELS: dict[str, type] = {"meta": Meta, "clock": Clock, "event": Event, "control": Control}
ROLES = ("sim", "recorder", "robot", "coordinator")

# One key chunk: no '/', and none of the characters Zenoh reserves for patterns.
_CHUNK = re.compile(r"^[A-Za-z0-9_.\-]+$")


def check_run_id(run_id: str) -> str:
    """A run id that is one safe key chunk (letters, digits, ``_ . -``)."""
    if not isinstance(run_id, str) or not _CHUNK.match(run_id):
        raise WireError(
            f"run id {run_id!r}: expected letters, digits, '_', '.' or '-' (one key chunk)"
        )
    return run_id


def _check_index(i: int, what: str) -> int:
    if isinstance(i, bool) or not isinstance(i, int) or i < 0:
        raise WireError(f"{what} {i!r}: expected a non-negative integer")
    return i


def run_prefix(run_id: str) -> str:
    """``tlswarm/<run>``."""
    return f"{ROOT}/{check_run_id(run_id)}"


def run_wildcard(run_id: str) -> str:
    """``tlswarm/<run>/**``: everything of the run (what the recorder subscribes to)."""
    return f"{run_prefix(run_id)}/**"


def meta_key(run_id: str) -> str:
    return f"{run_prefix(run_id)}/meta"


def clock_key(run_id: str) -> str:
    return f"{run_prefix(run_id)}/clock"


def event_key(run_id: str) -> str:
    return f"{run_prefix(run_id)}/event"


def control_key(run_id: str) -> str:
    return f"{run_prefix(run_id)}/control"


def robot_key(run_id: str, robot: int, channel: str) -> str:
    """``tlswarm/<run>/robot/<i>/<channel>`` for channel in obs, cmd, share, status."""
    if channel not in ROBOT_CHANNELS:
        raise WireError(f"robot channel {channel!r}: expected one of {', '.join(ROBOT_CHANNELS)}")
    return f"{run_prefix(run_id)}/robot/{_check_index(robot, 'robot id')}/{channel}"


def obs_key(run_id: str, robot: int) -> str:
    return robot_key(run_id, robot, "obs")


def cmd_key(run_id: str, robot: int) -> str:
    return robot_key(run_id, robot, "cmd")


def share_key(run_id: str, robot: int) -> str:
    return robot_key(run_id, robot, "share")


def status_key(run_id: str, robot: int) -> str:
    return robot_key(run_id, robot, "status")


def robot_wildcard(run_id: str, channel: str) -> str:
    """``tlswarm/<run>/robot/*/<channel>``: one channel of every robot."""
    if channel not in ROBOT_CHANNELS:
        raise WireError(f"robot channel {channel!r}: expected one of {', '.join(ROBOT_CHANNELS)}")
    return f"{run_prefix(run_id)}/robot/*/{channel}"


def alive_key(run_id: str, role: str, index: int = 0) -> str:
    """``tlswarm/<run>/alive/<role>/<i>``: a liveliness token (``i`` = 0 for singletons)."""
    if role not in ROLES:
        raise WireError(f"liveliness role {role!r}: expected one of {', '.join(ROLES)}")
    return f"{run_prefix(run_id)}/alive/{role}/{_check_index(index, 'process index')}"


def alive_wildcard(run_id: str) -> str:
    """``tlswarm/<run>/alive/**``: every liveliness token of the run."""
    return f"{run_prefix(run_id)}/alive/**"


@dataclasses.dataclass(frozen=True, kw_only=True, slots=True)
class Key:
    """A parsed key: the run, the channel name, and the robot or the liveliness role/index."""

    run_id: str
    channel: str  # meta, clock, event, control, obs, cmd, share, status, or alive
    robot: int | None = None
    role: str | None = None
    index: int | None = None

    @property
    def message_type(self) -> type | None:
        """The message class carried on this key (None for liveliness keys)."""
        if self.channel in RUN_CHANNELS:
            return RUN_CHANNELS[self.channel]
        return ROBOT_CHANNELS.get(self.channel)


def _int_chunk(text: str, key: str, what: str) -> int:
    if not text.isdigit() or (len(text) > 1 and text[0] == "0"):
        raise WireError(f"key {key!r}: {what} {text!r} is not a non-negative integer")
    return int(text)


def parse_key(key: str) -> Key:
    """Split a concrete key of a run into its parts; WireError for anything else."""
    parts = str(key).split("/")
    if len(parts) < 3 or parts[0] != ROOT or not _CHUNK.match(parts[1]):
        raise WireError(f"key {key!r}: expected 'tlswarm/<run>/...'")
    run_id, rest = parts[1], parts[2:]
    if len(rest) == 1 and rest[0] in RUN_CHANNELS:
        return Key(run_id=run_id, channel=rest[0])
    if len(rest) == 3 and rest[0] == "robot" and rest[2] in ROBOT_CHANNELS:
        return Key(run_id=run_id, channel=rest[2], robot=_int_chunk(rest[1], str(key), "robot id"))
    if len(rest) == 3 and rest[0] == "alive" and rest[1] in ROLES:
        return Key(
            run_id=run_id,
            channel="alive",
            role=rest[1],
            index=_int_chunk(rest[2], str(key), "process index"),
        )
    raise WireError(
        f"key {key!r}: expected meta, clock, event, control, robot/<i>/(obs|cmd|share|status) "
        "or alive/<role>/<i> under tlswarm/<run>/"
    )


def channel_type(key: str) -> type:
    """The message class of a data key (WireError for liveliness or unknown keys)."""
    parsed = parse_key(key)
    cls = parsed.message_type
    if cls is None:
        raise WireError(f"key {key!r} is a liveliness token, not a message channel")
    return cls
