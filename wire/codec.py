"""Deterministic JSON codec for wire messages: same message, same bytes, on every run."""

from __future__ import annotations

import dataclasses
import json
import re
import sys
import threading
import types
import typing
from collections.abc import Callable
from typing import Any, NamedTuple, TypeVar

from tlswarm.wire.messages import MESSAGE_TYPES, WireError, from_dict, to_dict
from tlswarm.wire.messages import _plain as _plain_any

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
    """The wire bytes of a message (Python float repr, which round-trips exactly).

    ``dumps(to_dict(msg))``, with ``to_dict`` generated per message type from its annotations
    (a Status's generic walk took ~3x its json.dumps; tests/wire check the two give the same
    bytes on any message)."""
    cls = type(msg)
    plain = _PLAIN.get(cls)
    if plain is None:
        plain = _PLAIN[cls] = _plain_builder(cls)
    return dumps(plain(msg))


_PLAIN: dict[type, Callable[[Any], dict[str, Any]]] = {}


def _plain_builder(cls: type) -> Callable[[Any], dict[str, Any]]:
    """A generated ``to_dict`` for records of ``cls`` (``to_dict`` itself for any other type)."""
    if not (isinstance(cls, type) and dataclasses.is_dataclass(cls)):
        return to_dict
    env: dict[str, Any] = {"_list": list}
    counter = [0]

    def value(tp: Any, v: str) -> str:
        """An expression for the plain value of ``v`` (of annotation ``tp``)."""
        if tp in (int, float, str, bool):
            return v
        if isinstance(tp, type) and dataclasses.is_dataclass(tp):
            counter[0] += 1
            name = f"_rec{counter[0]}"
            nested = _PLAIN.get(tp)
            if nested is None:
                nested = _PLAIN[tp] = _plain_builder(tp)
            env[name] = nested
            return f"{name}({v})"
        origin, args = typing.get_origin(tp), typing.get_args(tp)
        if origin is typing.Literal:
            return v
        if origin in (typing.Union, types.UnionType) and type(None) in args and len(args) == 2:
            (inner,) = [a for a in args if a is not type(None)]
            return f"(None if {v} is None else {value(inner, v)})"
        if origin is tuple and args and all(a in (int, float, str, bool) for a in args):
            return f"_list({v})"  # a fixed-length tuple of scalars (a cell, a pose)
        if origin is tuple and len(args) == 2 and args[1] is Ellipsis:
            counter[0] += 1
            x = f"x{counter[0]}"
            return f"[{value(args[0], x)} for {x} in {v}]"
        return f"_to_dict_any({v})"  # anything else (free-form dicts, Any): the generic walk

    env["_to_dict_any"] = _plain_any
    hints = typing.get_type_hints(cls)
    items = [f"{f.name!r}: {value(hints[f.name], 'o.' + f.name)}" for f in dataclasses.fields(cls)]
    source = "def plain(o):\n    return {" + ", ".join(items) + "}"
    exec(source, env)  # generated from the annotations, as the fast decoders are
    built: Callable[[Any], dict[str, Any]] = env["plain"]
    return built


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
    except ValueError:  # json's int conversion refuses very long digit strings
        raise WireError(
            f"{what}: payload has an integer of more than {sys.get_int_max_str_digits()} digits"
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


_Builder = Callable[[Any], Any]
"""A generated check: decoded JSON in, the record (or normalised value) out, or ``_Slow``."""

DecodeMemo = dict[type, tuple[dict[bytes, Any], dict[bytes, Any], dict[bytes, Any]]]
"""decode_fast's memo: per message type, whole payloads, spliced lists and their items seen
before."""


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
        # Builders are generated on first use, and a robot decodes on several threads (its
        # main loop and the subscription callbacks): one generation at a time, or a second
        # thread finds a name in ``done`` whose function is not defined yet (KeyError), or
        # two share a counter value.
        self.lock = threading.RLock()

    def name(self, prefix: str) -> str:
        with self.lock:
            self.counter += 1
            return f"{prefix}{self.counter}"

    def record(self, cls: type) -> str:
        """The name of the generated builder of ``cls`` (generating it once)."""
        with self.lock:
            return self._record(cls)

    def _record(self, cls: type) -> str:
        fn = self.done.get(cls)
        if fn is not None:
            return fn
        fn = f"_fast_{cls.__name__}"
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
        self.done[cls] = fn  # only once defined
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
            if typing.get_origin(item) is tuple and typing.get_args(item) == (int, int):
                # Cells (a Share's intent and wants, a Status's plan): [[r, c], ...].
                return [
                    f"if type({v}) is not _list: raise _Slow",
                    f"for x in {v}:",
                    "    if type(x) is not _list or len(x) != 2 or type(x[0]) is not _int"
                    " or type(x[1]) is not _int: raise _Slow",
                    f"{v} = _tuple([(x[0], x[1]) for x in {v}])",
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

    def items(self, tp: Any) -> _Builder:
        """A generated function that checks and normalises one value of type ``tp``."""
        with self.lock:
            return self._items(tp)

    def _items(self, tp: Any) -> _Builder:
        fn = self.name("_fast_value")
        lines = [f"def {fn}(v):", *("    " + x for x in self.check(tp, "v")), "    return v"]
        exec("\n".join(lines), self.env)  # generated from the annotation, as in record()
        check: _Builder = self.env[fn]
        return check


_FAST = _FastCompiler()
_FAST_BUILDERS: dict[type, _Builder] = {}


# --- a memo for the payloads of one log --------------------------------------------------------
# In a log, most of a message recurs: a robot's obs at the same place differs from the last one
# there only in its tick, and its readings list recurs even where the pose does not. With a
# memo, decode_fast looks up the bytes with the tick's number cut out (the whole message, seen
# before with another tick), then, for Obs and Share, the bytes of the long list alone.
# Why the cuts are safe. In JSON, `"name":` can only end a key (a quote inside a string is
# escaped). A memo entry is stored only for a payload the exact builder took, which rejects any
# key that is not a field (at any depth), so there `"tick":` occurs once, at the message's own
# tick; a payload equal to it but for a canonical int token at that place is the same message
# with that tick. For a list: where `"name":[` occurs exactly once and the rest (with `[]`
# in the list's place) parses into exactly the message's shape, it is the message's own field;
# a list text that parses on its own is the whole value starting at that `[` (brackets match);
# and putting one JSON value for another at a value position gives the same tree. Any doubt
# (a key twice, no marker, bad JSON, a wrong type) takes the path without the memo.

_TICK = b'"tick":'
_INT = re.compile(rb"-?(?:0|[1-9][0-9]*)")
_SPLICED = {"Obs": "readings", "Share": "cells"}
MEMO_LIMIT = 4096
"""Entries of each kind a memo holds before it starts over (bounds its memory)."""


class _Memoised(NamedTuple):  # not a dataclass: a tenth of the class creation at import
    retick: Callable[[Any, int], Any]  # (record, tick) -> a copy of the record with that tick
    field: str | None  # the spliced list field, if any
    key: bytes = b""  # b'"readings":['
    end: bytes = b""  # b'],"robot":' (the next field in sorted order follows the list)
    items: _Builder | None = None  # the generated check of the list's value
    # Items one at a time (see _pieces): the builder of one item, and the text that opens an
    # item (its first key in sorted order) -- for items without nested objects only.
    item: _Builder | None = None
    head: bytes = b""  # b'{"cell":'


def _memoised(cls: type) -> _Memoised | None:
    if MESSAGE_TYPES.get(cls.__name__) is not cls:
        return None
    hints = typing.get_type_hints(cls)
    if hints.get("tick") is not int:
        return None
    names = [f.name for f in dataclasses.fields(cls)]
    fn = _FAST.name("_retick")
    env_cls = _FAST.name("_cls")
    _FAST.env[env_cls] = cls
    lines = [f"def {fn}(t, tick):", f"    o = _new({env_cls})"]
    for name in names:
        value = "tick" if name == "tick" else f"t.{name}"
        lines.append(f"    _set(o, {name!r}, {value})")
    lines.append("    return o")
    exec("\n".join(lines), _FAST.env)  # generated from the fields, as in _FastCompiler
    retick: Callable[[Any, int], Any] = _FAST.env[fn]
    field = _SPLICED.get(cls.__name__)
    ordered = sorted(names)
    if field is None or ordered.index(field) + 1 == len(ordered):
        return _Memoised(retick=retick, field=None)  # a last field has no marker after it
    item, head = None, b""
    args = typing.get_args(hints[field])
    kind = args[0] if len(args) == 2 and args[1] is Ellipsis else None
    if isinstance(kind, type) and dataclasses.is_dataclass(kind):
        kind_hints = typing.get_type_hints(kind)
        if all(_flat(kind_hints[f.name]) for f in dataclasses.fields(kind)):
            item = _FAST.env[_FAST.record(kind)]
            head = ('{"' + min(f.name for f in dataclasses.fields(kind)) + '":').encode()
    return _Memoised(
        retick=retick,
        field=field,
        key=f'"{field}":['.encode(),
        end=f'],"{ordered[ordered.index(field) + 1]}":'.encode(),
        items=_FAST.items(hints[field]),
        item=item,
        head=head,
    )


def _flat(tp: Any) -> bool:
    """Whether values of ``tp`` are written without a JSON object inside (no `}`)."""
    if tp in (int, bool, str, float, type(None)):
        return True
    origin = typing.get_origin(tp)
    if origin is typing.Literal:
        return all(isinstance(a, str | int | bool) for a in typing.get_args(tp))
    if origin in (tuple, typing.Union, types.UnionType):
        return all(a is Ellipsis or _flat(a) for a in typing.get_args(tp))
    return False


def _pieces(how: _Memoised, text: bytes, memo: dict[bytes, Any]) -> tuple[Any, ...] | None:
    """A list of records decoded item by item, each item's text looked up in ``memo`` (a cell
    seen at the last tick is seen again at this one); None where the plain path must decide.

    Why the cut is exact. The items have no objects inside (``_flat``), so outside strings a
    `}` only closes an item, and in a string a quote is escaped: so in ``text`` the bytes
    `},` + ``head`` occur exactly where an item that opens with its first key follows another.
    So, with the list's first ``head`` and its closing `}]` cut off, the parts between those
    bytes are the items less their ``head`` and closing `}`, in order; if every item rebuilt
    from its part parses on its own into an item the exact builder takes, the list is those
    items (the text is `[`, the items joined by commas, `]`); any other text (items in another
    key order, spaces, other values) fails an item and is left alone. ``memo`` is keyed by the
    parts, and holds parts only (one ``head``: they all rebuild the same way).
    """
    head, build = how.head, how.item
    if build is None or not text.startswith(b"[" + head) or not text.endswith(b"}]"):
        return None
    parts = text[1 + len(head) : -2].split(b"}," + head)
    try:
        # Most items were seen at the last tick: one C-level pass when they all were.
        return tuple([memo[part] for part in parts])
    except KeyError:
        pass
    out = []
    for part in parts:
        value = memo.get(part)
        if value is None:
            try:
                value = build(json.loads((head + part + b"}").decode("utf-8")))
            except (ValueError, _Slow, KeyError, TypeError):
                return None
            _remember(memo, part, value)
        out.append(value)
    return tuple(out)


_MEMOISED: dict[type, _Memoised | None] = {}


def _remember(cache: dict[bytes, Any], key: bytes, value: Any) -> None:
    if len(cache) >= MEMO_LIMIT:
        cache.clear()
    cache[key] = value


def _spliced(
    build: _Builder,
    how: _Memoised,
    field: str,
    check: _Builder,
    data: bytes,
    items_memo: dict[bytes, Any],
    pieces_memo: dict[bytes, Any],
) -> Any:
    """The message with its list ``field`` (checked by ``check``) from the memo, or None where
    the plain path must decide."""
    start = data.find(how.key)
    if start < 0:
        return None
    lo = start + len(how.key) - 1  # the list's `[`
    if data[lo + 1 : lo + 2] == b"]":
        return None  # an empty list: nothing to save
    end = data.find(how.end, lo)
    if end < 0 or data.find(how.key, end) >= 0:
        return None  # no marker, or the key twice (a duplicate key: json keeps the last)
    hi = end + 1  # just past the list's `]`
    text = data[lo:hi]
    items = items_memo.get(text)
    if items is None:
        # The whole list was not seen before; most of its items were.
        items = _pieces(how, text, pieces_memo)
        if items is None:
            try:
                items = check(json.loads(text.decode("utf-8")))
            except (ValueError, _Slow, KeyError, TypeError):
                return None
        _remember(items_memo, text, items)
    try:
        out = build(json.loads((data[:lo] + b"[]" + data[hi:]).decode("utf-8")))
    except (ValueError, _Slow, KeyError, TypeError):
        return None
    if getattr(out, field) != ():
        return None
    _set_field(out, field, items)  # a frozen record, still being built here
    return out


_set_field = object.__setattr__


def _decode_memo(cls: type, build: _Builder, data: bytes, memo: DecodeMemo) -> Any:
    """The message via the memo (and recorded in it), or None for the plain path."""
    try:
        how = _MEMOISED[cls]
    except KeyError:
        with _FAST.lock:  # generated code in the shared namespace: one thread at a time
            how = _MEMOISED[cls] = _memoised(cls)
    if how is None:
        return None
    at = data.find(_TICK)
    if at < 0 or data.find(_TICK, at + len(_TICK)) >= 0:
        return None
    number = _INT.match(data, at + len(_TICK))
    if number is None or number.end() - number.start() > 18:
        return None  # not an int token, or a long one (int() limits digits, as json does)
    key = data[: number.start()] + data[number.end() :]
    caches = memo.get(cls)
    if caches is None:
        caches = memo[cls] = ({}, {}, {})
    whole, items, pieces = caches
    seen = whole.get(key)
    if seen is not None:
        return how.retick(seen, int(number.group()))
    out = None
    if how.field is not None and how.items is not None:
        out = _spliced(build, how, how.field, how.items, data, items, pieces)
    if out is None:
        try:
            out = build(json.loads(data.decode("utf-8")))
        except (ValueError, _Slow, KeyError, TypeError):
            return None
    _remember(whole, key, out)
    return out


def compile_fast(*classes: type) -> None:
    """Generate ``decode_fast``'s builders for ``classes`` now (a fork server does it once for
    all its robots, instead of every robot on its first message)."""
    with _FAST.lock:
        for cls in classes:
            if cls not in _FAST_BUILDERS:
                _FAST_BUILDERS[cls] = _FAST.env[_FAST.record(cls)]


def decode_fast(
    cls: type[T], data: bytes | bytearray | memoryview | str, memo: DecodeMemo | None = None
) -> T:
    """``decode(cls, data)``, faster on the codec's own output (logs, the bus).

    Payloads in exactly the shape :func:`encode` writes are built with exact-type checks only;
    anything else (wrong types, ints for floats, missing or extra fields, bad JSON) goes through
    the strict :func:`decode`, so the result and every error message are the same as its.
    ``memo``: an empty dict the caller keeps across the payloads of one log (say): a payload
    seen before but for its tick, and an Obs's readings or a Share's cells seen before, are
    then not decoded again (records are immutable, so sharing their parts is safe). Values
    and errors are the same with or without it.
    """
    build = _FAST_BUILDERS.get(cls)
    if build is None:
        with _FAST.lock:
            build = _FAST_BUILDERS[cls] = _FAST.env[_FAST.record(cls)]
    # The generated builders are untyped; the one for ``cls`` returns a ``cls`` (so: T).
    if memo is not None and type(data) is bytes:
        out: T | None = _decode_memo(cls, build, data, memo)
        if out is not None:
            return out
    try:
        # UTF-8 first, as decode_json does: json.loads alone would also take UTF-16 bytes.
        parsed = json.loads(data if isinstance(data, str) else bytes(data).decode("utf-8"))
    except ValueError:  # bad UTF-8 or bad JSON (UnicodeDecodeError is a ValueError)
        return decode(cls, data)  # the strict decode words the error
    try:
        built: T = build(parsed)
        return built
    except (_Slow, KeyError, TypeError):
        return from_dict(cls, parsed)
