"""Log comparison and replay plans: what differs between two logs, and how to re-run one.

The re-simulation itself runs the real processes and lives above, in
``tlswarm.coordinator.resimulate``.
"""

from __future__ import annotations

import json
import re
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

from tlswarm.agents.scenario import parse_scenario
from tlswarm.core.errors import Declined, TlswarmError
from tlswarm.logs.reader import RunLog
from tlswarm.wire.codec import decode_json, is_wall_field, strip_wall

# How many characters of a value a divergence line shows (a whole Obs is kilobytes).
SHOW_CHARS = 120
_MAX_TICKS_RE = re.compile(r"^max_ticks (\d+) reached$")


class ReplayError(TlswarmError):
    """A log that cannot be replayed as asked (bad metadata, unknown robot): exit 2."""


class NotReplayable(Declined):
    """The run cannot be re-simulated identically (a robot failed, it was interrupted): exit 1."""


@dataclass(frozen=True, kw_only=True)
class Divergence:
    """The first place two logs differ: a tick, a channel (key below the run), a field path."""

    tick: int
    channel: str
    field: str
    logged: Any
    replayed: Any

    def describe(self) -> str:
        return (
            f"tick {self.tick}, channel {self.channel}, field {self.field}: "
            f"logged {_show(self.logged)}, replayed {_show(self.replayed)}"
        )

    def to_json(self) -> dict[str, Any]:
        """JSON data; a missing message (``NOTHING``) is null."""
        return {
            "tick": self.tick,
            "channel": self.channel,
            "field": self.field,
            "logged": None if self.logged is NOTHING else self.logged,
            "replayed": None if self.replayed is NOTHING else self.replayed,
        }


@dataclass(frozen=True, kw_only=True)
class Comparison:
    """The outcome of comparing a logged run with a replayed one."""

    messages: int  # messages compared
    ticks: int  # ticks covered by the logged run (compared part)
    divergence: Divergence | None
    note: str = ""  # e.g. "up to the cut" for a log cut short

    @property
    def identical(self) -> bool:
        return self.divergence is None

    def describe(self) -> str:
        if self.divergence is not None:
            return self.divergence.describe()
        suffix = f", {self.note}" if self.note else ""
        return f"identical ({self.messages} messages, {self.ticks} ticks{suffix})"

    def to_json(self) -> dict[str, Any]:
        d = self.divergence
        return {
            "identical": self.identical,
            "messages": self.messages,
            "ticks": self.ticks,
            "note": self.note,
            "divergence": None if d is None else d.to_json(),
        }


def _show(value: Any) -> str:
    if value is NOTHING:
        return "nothing"
    text = json.dumps(value, sort_keys=True, separators=(",", ":"))
    return text if len(text) <= SHOW_CHARS else text[: SHOW_CHARS - 3] + "..."


class _Nothing:
    def __repr__(self) -> str:
        return "nothing"


NOTHING: Any = _Nothing()
"""Stands for a message one log has and the other lacks."""


def channel_of(log: RunLog, topic: str) -> str:
    """A topic without its ``tlswarm/<run_id>/`` prefix, so runs with other ids line up."""
    prefix = f"tlswarm/{log.run_id}/"
    return topic[len(prefix) :] if topic.startswith(prefix) else topic


@dataclass(frozen=True, slots=True)
class _Item:
    tick: int
    sequence: int
    data: bytes


def _by_channel(log: RunLog, last_tick: int | None) -> dict[str, list[_Item]]:
    out: dict[str, list[_Item]] = {}
    for record in log.records:  # already in (tick, topic, sequence) order
        if last_tick is not None and record.tick > last_tick:
            continue
        channel = channel_of(log, record.topic)
        out.setdefault(channel, []).append(_Item(record.tick, record.sequence, record.data))
    return out


def field_difference(a: Any, b: Any, path: str = "") -> tuple[str, Any, Any] | None:
    """The first differing field path of two JSON values (wall fields already removed)."""
    if isinstance(a, dict) and isinstance(b, dict):
        for key in sorted(set(a) | set(b)):
            sub = f"{path}.{key}" if path else key
            if key not in a or key not in b:
                return sub, a.get(key, NOTHING), b.get(key, NOTHING)
            found = field_difference(a[key], b[key], sub)
            if found is not None:
                return found
        return None
    if isinstance(a, list) and isinstance(b, list):
        for i, (x, y) in enumerate(zip(a, b, strict=False)):
            found = field_difference(x, y, f"{path}[{i}]")
            if found is not None:
                return found
        if len(a) != len(b):
            # Equal up to the shorter one: name the first element only one side has.
            n = min(len(a), len(b))
            x = a[n] if len(a) > n else NOTHING
            y = b[n] if len(b) > n else NOTHING
            return f"{path}[{n}]", x, y
        return None
    # bool is an int in Python: compare types too, so true never equals 1.
    if type(a) is not type(b) or a != b:
        return path or "(message)", a, b
    return None


def _loads_without_wall(data: bytes, what: str) -> Any:
    """Parsed payload with its top-level ``wall_*`` fields dropped (the only ones that exist)."""
    value = decode_json(data, what)
    if isinstance(value, dict):
        for key in [k for k in value if is_wall_field(k)]:
            del value[key]
    return value


def payload_difference(channel: str, tick: int, logged: bytes, replayed: Any) -> Divergence | None:
    """The first field where two payloads differ, wall fields aside; ``replayed`` may be bytes
    or already-parsed JSON data."""
    a = _loads_without_wall(logged, f"logged {channel} tick {tick}")
    if isinstance(replayed, (bytes, bytearray, memoryview)):
        b = _loads_without_wall(bytes(replayed), f"replayed {channel} tick {tick}")
    else:
        b = {k: v for k, v in replayed.items() if not is_wall_field(k)}
    if a == b:  # C-level comparison: the common case costs no Python walk
        return None
    found = field_difference(strip_wall(a), strip_wall(b))
    if found is None:
        return None
    path, x, y = found
    return Divergence(tick=tick, channel=channel, field=path, logged=x, replayed=y)


def _compare_channel(channel: str, logged: list[_Item], replayed: list[_Item]) -> Divergence | None:
    """The first Divergence of one channel's two message sequences, or None."""
    for item, other in zip(logged, replayed, strict=False):
        if item.data == other.data and item.tick == other.tick:
            continue  # byte-identical (the common case): no decoding
        found = payload_difference(channel, min(item.tick, other.tick), item.data, other.data)
        if found is None and item.tick != other.tick:
            found = Divergence(
                tick=min(item.tick, other.tick),
                channel=channel,
                field="(log tick)",
                logged=item.tick,
                replayed=other.tick,
            )
        if found is not None:
            return found
    if len(logged) != len(replayed):
        n = min(len(logged), len(replayed))
        extra = logged[n] if len(logged) > n else replayed[n]
        data = strip_wall(decode_json(extra.data, channel))
        x, y = (data, NOTHING) if len(logged) > n else (NOTHING, data)
        return Divergence(tick=extra.tick, channel=channel, field="(message)", logged=x, replayed=y)
    return None


_ANSWERS = re.compile(r"^robot/\d+/(cmd|share|status)$")


def final_tick(log: RunLog) -> int | None:
    """The tick of the run's ``Clock(final=True)``, or None (a log cut short)."""
    for item in log.messages(log.topics("clock"), decode="dict"):
        if item.message.get("final") is True:
            return item.tick
    return None


def _drop_final_answers(
    a: dict[str, list[_Item]], b: dict[str, list[_Item]], final: int | None
) -> list[str]:
    """Leave out a robot's answer to the final Obs where only one log has it.

    The sim publishes Clock(K, final) and then Obs(K) and waits for no Cmd(K): a robot that
    reads Obs(K) before the final clock answers it, one that reads the clock first leaves.
    Which comes first is thread timing in the robot process, not part of the lockstep, so the
    *presence* of those answers is not compared (their content is, where both logs have them).
    """
    if final is None:
        return []
    dropped = []
    for channel in sorted(set(a) | set(b)):
        if not _ANSWERS.match(channel):
            continue
        x, y = a.get(channel, []), b.get(channel, [])
        has_x = bool(x) and x[-1].tick == final
        has_y = bool(y) and y[-1].tick == final
        if has_x != has_y:
            (x if has_x else y).pop()
            dropped.append(channel)
    return dropped


def compare_logs(
    logged: RunLog, replayed: RunLog, *, last_tick: int | None = None, note: str = ""
) -> Comparison:
    """Compare every message payload, channel by channel in (tick, sequence) order.

    Only ``wall_*`` fields are ignored (and, see ``_drop_final_answers``, whether a robot
    answered the final Obs after the run had ended). The first divergence is the one at the
    smallest tick (ties: channel name order). With ``last_tick``, ticks after it are left out
    of both logs.
    """
    a = _by_channel(logged, last_tick)
    b = _by_channel(replayed, last_tick)
    final = final_tick(logged)
    dropped = _drop_final_answers(a, b, final) if final == final_tick(replayed) else []
    first: Divergence | None = None
    for channel in sorted(set(a) | set(b)):
        found = _compare_channel(channel, a.get(channel, []), b.get(channel, []))
        if found is None:
            continue
        if first is None or (found.tick, found.channel) < (first.tick, first.channel):
            first = found
    messages = sum(len(items) for items in a.values())
    # The run's ticks K (README "Ticks"): the last tick compared, where the sim ended the run.
    ticks = max((items[-1].tick for items in a.values() if items), default=0)
    if dropped:
        robots = ", ".join(sorted({c.split("/")[1] for c in dropped}, key=int))
        extra = f"robot {robots}: answer to the final obs in one log only, not compared"
        note = f"{note}; {extra}" if note else extra
    return Comparison(messages=messages, ticks=ticks, divergence=first, note=note)


@dataclass(frozen=True, kw_only=True)
class ReplayPlan:
    """What a re-simulation needs, all read from the log."""

    run_id: str
    name: str
    scenario_text: str
    seed: int
    max_ticks: int
    last_tick: int | None  # compare only up to here (a log cut short), else everything


def _events(log: RunLog) -> Iterator[tuple[int, dict[str, Any]]]:
    for item in log.messages(log.topics("event"), decode="dict"):
        yield item.tick, item.message


def not_replayable(log: RunLog) -> str | None:
    """Why this run cannot be re-simulated identically, or None when it can."""
    for tick, event in _events(log):
        if event.get("kind") == "robot_failed":
            return (
                f"robot {event.get('robot')} failed at tick {tick} ({event.get('detail')}): "
                "a failure comes from a killed process or a missed wall-clock deadline, which "
                "a re-simulation does not repeat; use --robot ID to check a robot's planner"
            )
    for item in log.messages(log.topics("control"), decode="dict"):
        if item.message.get("action") == "stop":
            reason = item.message.get("reason") or "no reason given"
            return (
                f"the run was stopped at tick {item.tick} ({reason}): where an interrupt "
                "lands is wall-clock timing, which a re-simulation does not repeat; use "
                "--robot ID to check a robot's planner"
            )
    for tick, event in _events(log):
        if event.get("kind") == "end" and str(event.get("detail", "")).startswith("stopped"):
            return (
                f"the run was stopped at tick {tick} ({event.get('detail')}): a re-simulation "
                "does not repeat an interrupt; use --robot ID to check a robot's planner"
            )
    return None


def replay_plan(log: RunLog) -> ReplayPlan:
    """The scenario text, seed, max_ticks and run id to re-run this log with."""
    meta = log.meta
    text = log.scenario or (meta or {}).get("scenario", "")
    if not text or log.seed is None or not log.run_id:
        raise ReplayError(
            f"{log.path}: the log has no scenario text, seed or run id in its metadata "
            "(the run ended before its Meta message was recorded); nothing to re-simulate"
        )
    name = str((meta or {}).get("name") or log.metadata.get("name") or "run")
    scenario = parse_scenario(text, source=f"{log.path} (scenario)")
    end_tick: int | None = None
    max_ticks: int | None = None
    for tick, event in _events(log):
        if event.get("kind") == "end":
            end_tick = tick
            match = _MAX_TICKS_RE.match(str(event.get("detail", "")))
            if match:
                max_ticks = int(match.group(1))
    last_tick = None
    if end_tick is None:
        # A log cut short (or a run still going): re-run one tick past what survived and
        # compare only the ticks before the last one, which the cut may have left partial.
        last = log.last_tick
        if last is None or last < 1:
            raise ReplayError(
                f"{log.path}: no complete tick survived in the log; nothing to compare"
            )
        last_tick = last - 1
        max_ticks = min(scenario.max_ticks, last + 1)
    elif max_ticks is None:
        # Ended because every robot was done at tick K: the scenario's max_ticks (or the
        # --max-ticks override, which the log does not keep) was larger than K. max_ticks = K
        # ends the same way (the done check comes first) and bounds a diverging replay.
        max_ticks = end_tick
    return ReplayPlan(
        run_id=log.run_id,
        name=name,
        scenario_text=text,
        seed=log.seed,
        max_ticks=max_ticks,
        last_tick=last_tick,
    )
