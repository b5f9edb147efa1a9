"""Deterministic JSON codec for wire messages: same message, same bytes, on every run."""

from __future__ import annotations

import dataclasses
import json
import types
import typing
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


# --- a fast decode for logs: exact canonical shapes only, the strict decode for the rest ------


class _Slow(Exception):
    """The fast path met something other than the codec's own output: decode strictly."""


def _finite(value: float) -> bool:
    return value - value == 0.0  # inf - inf and nan - nan are nan


class _FastCompiler:
    """Generates, per message type, a function that accepts exactly the JSON shapes
    :func:`encode` writes (exact types, every field present, finite floats) and raises
    ``_Slow`` on anything else. Generated source, because the per-field closures of the strict
    converters cost most of a decode; the strict path still gives every error message."""

    def __init__(self) -> None:
        self.env: dict[str, Any] = {
            "_Slow": _Slow,
            "_finite": _finite,
            "_new": object.__new__,
            "_set": object.__setattr__,
            "_dict": dict,
            "_list": list,
            "_int": int,
            "_float": float,
            "_str": str,
            "_tuple": tuple,
        }
        self.done: dict[type, str] = {}
        self.counter = 0

    def name(self, prefix: str) -> str:
        self.counter += 1
        return f"{prefix}{self.counter}"

    def record(self, cls: type) -> str:
        """The name of the generated builder of ``cls`` (generating it once)."""
        fn = self.done.get(cls)
        if fn is not None:
            return fn
        fn = self.done[cls] = f"_fast_{cls.__name__}"
        hints = typing.get_type_hints(cls)
        fields = [f.name for f in dataclasses.fields(cls)]
        self.env[f"_cls_{cls.__name__}"] = cls
        lines = [
            f"def {fn}(d):",
            f"    if type(d) is not _dict or len(d) != {len(fields)}:",
            "        raise _Slow",
            f"    o = _new(_cls_{cls.__name__})",
        ]
        for i, name in enumerate(fields):
            v = f"v{i}"
            lines.append(f"    {v} = d[{name!r}]")
            lines += ["    " + line for line in self.check(hints[name], v)]
            lines.append(f"    _set(o, {name!r}, {v})")
        lines.append("    return o")
        exec("\n".join(lines), self.env)  # the source is generated from the annotations
        return fn

    def check(self, tp: Any, v: str) -> list[str]:
        """Lines that check ``v`` against ``tp`` and rebind it to the normalised value."""
        if tp is int:
            return [f"if type({v}) is not _int: raise _Slow"]
        if tp is bool:
            return [f"if {v} is not True and {v} is not False: raise _Slow"]
        if tp is str:
            return [f"if type({v}) is not _str: raise _Slow"]
        if tp is float:
            return [f"if type({v}) is not _float or not _finite({v}): raise _Slow"]
        if isinstance(tp, type) and dataclasses.is_dataclass(tp):
            return [f"{v} = {self.record(tp)}({v})"]
        origin, args = typing.get_origin(tp), typing.get_args(tp)
        if origin is typing.Literal:
            allowed = self.name("_allowed")
            self.env[allowed] = frozenset(args)
            return [f"if type({v}) is not _str or {v} not in {allowed}: raise _Slow"]
        if origin in (typing.Union, types.UnionType):
            (inner,) = [a for a in args if a is not type(None)]
            return [f"if {v} is not None:", *("    " + x for x in self.check(inner, v))]
        if origin is tuple and len(args) == 2 and args[1] is Ellipsis:
            item = args[0]
            if item in (int, str):
                kind = "_int" if item is int else "_str"
                return [
                    f"if type({v}) is not _list: raise _Slow",
                    f"for x in {v}:",
                    f"    if type(x) is not {kind}: raise _Slow",
                    f"{v} = _tuple({v})",
                ]
            if isinstance(item, type) and dataclasses.is_dataclass(item):
                build = self.record(item)
                return [
                    f"if type({v}) is not _list: raise _Slow",
                    f"{v} = _tuple([{build}(x) for x in {v}])",
                ]
            # Free-form items (proposals): only the empty list is taken on the fast path.
            return [f"if type({v}) is not _list or {v}: raise _Slow", f"{v} = ()"]
        if origin is tuple and args and all(a is args[0] for a in args):
            n = len(args)
            if args[0] is int:
                test = " or ".join(f"type({v}[{i}]) is not _int" for i in range(n))
            elif args[0] is float:
                test = " or ".join(
                    f"type({v}[{i}]) is not _float or not _finite({v}[{i}])" for i in range(n)
                )
            else:
                return ["raise _Slow"]
            return [
                f"if type({v}) is not _list or len({v}) != {n} or {test}: raise _Slow",
                f"{v} = _tuple({v})",
            ]
        return ["raise _Slow"]  # anything else (free-form dicts): the strict decode


_FAST = _FastCompiler()
_FAST_BUILDERS: dict[type, Any] = {}


def decode_fast(cls: type[T], data: bytes | bytearray | memoryview | str) -> T:
    """``decode(cls, data)``, faster on the codec's own output (logs, the bus).

    Payloads in exactly the shape :func:`encode` writes are built with exact-type checks only;
    anything else (wrong types, ints for floats, missing or extra fields, bad JSON) goes through
    the strict :func:`decode`, so the result and every error message are the same as its.
    """
    build = _FAST_BUILDERS.get(cls)
    if build is None:
        build = _FAST_BUILDERS[cls] = _FAST.env[_FAST.record(cls)]
    try:
        # UTF-8 first, as decode_json does: json.loads alone would also take UTF-16 bytes.
        parsed = json.loads(data if isinstance(data, str) else bytes(data).decode("utf-8"))
    except ValueError:  # bad UTF-8 or bad JSON (UnicodeDecodeError is a ValueError)
        return decode(cls, data)  # the strict decode words the error
    try:
        return build(parsed)
    except (_Slow, KeyError, TypeError):
        return from_dict(cls, parsed)
