"""Deterministic JSON codec for wire messages: same message, same bytes, on every run."""

from __future__ import annotations

import dataclasses
import json
from typing import Any, TypeVar

from wire.messages import MESSAGE_TYPES, WireError, from_dict, to_dict

T = TypeVar("T")

WALL_PREFIX = "wall_"
"""Fields whose name starts with this carry wall-clock values (the only ones replay ignores)."""

WALL_FIELDS: dict[str, tuple[str, ...]] = {}
"""Per message type name, its wall-clock fields."""


def _wall_fields() -> None:
    for name, cls in MESSAGE_TYPES.items():
        WALL_FIELDS[name] = tuple(
            f.name for f in dataclasses.fields(cls) if f.name.startswith(WALL_PREFIX)
        )


_wall_fields()


def is_wall_field(name: str) -> bool:
    """True for a wall-clock field (``wall_*``), at any nesting depth."""
    return name.startswith(WALL_PREFIX)


def dumps(data: Any) -> bytes:
    """The canonical JSON bytes of plain data: sorted keys, no spaces, no NaN, UTF-8."""
    try:
        # Exactly ARCHITECTURE.md's call (ASCII output with \u escapes is also valid UTF-8).
        text = json.dumps(data, sort_keys=True, separators=(",", ":"), allow_nan=False)
    except ValueError as error:
        raise WireError(f"cannot encode: {error}") from None
    return text.encode("utf-8")


def encode(msg: Any) -> bytes:
    """The wire bytes of a message (Python float repr, which round-trips exactly)."""
    return dumps(to_dict(msg))


def decode_json(data: bytes | bytearray | memoryview | str, what: str = "message") -> Any:
    """Parse wire bytes as JSON, with a WireError (not a traceback) for bad bytes."""
    try:
        if isinstance(data, str):
            return json.loads(data)
        return json.loads(bytes(data).decode("utf-8"))
    except UnicodeDecodeError as error:
        raise WireError(
            f"{what}: payload is not UTF-8 ({error.reason} at byte {error.start})"
        ) from None
    except json.JSONDecodeError as error:
        raise WireError(
            f"{what}: payload is not JSON ({error.msg} at line {error.lineno} col {error.colno})"
        ) from None


def decode(cls: type[T], data: bytes | bytearray | memoryview | str) -> T:
    """The ``cls`` message in ``data``; WireError names the type and field on a bad shape."""
    return from_dict(cls, decode_json(data, cls.__name__))


def strip_wall(data: Any) -> Any:
    """A copy of decoded message data without its wall-clock fields (for replay comparison)."""
    if isinstance(data, dict):
        return {k: strip_wall(v) for k, v in data.items() if not is_wall_field(k)}
    if isinstance(data, list):
        return [strip_wall(v) for v in data]
    return data
