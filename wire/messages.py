"""Wire message types: frozen dataclasses whose annotations give their JSON Schemas."""

from __future__ import annotations

import copy
import dataclasses
import types
import typing
from collections.abc import Callable, Mapping
from typing import Any, ClassVar, Literal, Self, TypeVar, Union, cast

from tlswarm.core.errors import TlswarmError

Cell = tuple[int, int]
"""A grid cell ``(row, col)``; a ``[row, col]`` list on the wire."""

Pose = tuple[float, float, float]
"""A body pose ``(x, y, theta)`` in metres and radians."""

JSONObject = dict[str, Any]
"""A free-form JSON object (rendezvous proposals): validated as JSON, not by shape."""

SCHEMA_PREFIX = "tlswarm."
JSON_SCHEMA_DIALECT = "https://json-schema.org/draft/2020-12/schema"

Action = Literal["stay", "N", "S", "E", "W", "serve"]
Verdict = Literal["good", "bad", "inconclusive"]
Outcome = Literal["running", "satisfied", "unsatisfiable", "failed"]
Mode = Literal["plan", "frontier", "idle"]
ControlAction = Literal["start", "stop"]  # "start": ours, the go after all tokens


class WireError(TlswarmError):
    """A message that does not have the shape of its type (names the type and the field)."""


class _Validated:
    """Mixin: every constructor call normalises and checks the fields against the annotations.

    Normalising (lists to tuples, ints to floats where a float is declared) means a message
    built in Python and the same message decoded from the wire are equal and encode to the
    same bytes.
    """

    __slots__ = ()
    schema_name: ClassVar[str]
    # Every subclass is a dataclass; declared so that type checkers know (dataclasses.fields).
    __dataclass_fields__: ClassVar[dict[str, dataclasses.Field[Any]]]

    def __post_init__(self) -> None:
        _check_fields(self)

    @classmethod
    def trusted(cls, **fields: Any) -> Self:
        """The message built from values already of their wire shape, without checking them.

        For our own code only, where every value comes from validated state (a decoded Obs,
        the planner's cells): the result equals the checked constructor's and encodes to the
        same bytes *when the values are already normal* (tuples, not lists; floats where a
        float is declared; exact ints and strs). Nothing is checked or normalised, so anything
        from outside (the wire, a log, a user) must go through the constructor or the codec.
        A missing required field or an unknown one is a TypeError, as for the constructor.
        """
        # The generated builder returns an instance of exactly ``cls`` (see _trusted_builder).
        return cast(Self, _TRUSTED[cls](**fields))

    def trusted_with(self, **changes: Any) -> Self:
        """A copy with ``changes``, built as ``trusted`` builds (unchecked; for our own values):
        ``dataclasses.replace`` would run every field's check again (~17 us for a Status)."""
        cls = type(self)
        names = _FIELD_NAMES.get(cls)
        if names is None:  # dataclasses.fields costs ~10 us a call: once per type
            names = _FIELD_NAMES[cls] = tuple(f.name for f in dataclasses.fields(self))
        values = {name: getattr(self, name) for name in names}
        values.update(changes)
        return cls.trusted(**values)


_FIELD_NAMES: dict[type, tuple[str, ...]] = {}


@dataclasses.dataclass(frozen=True, kw_only=True, slots=True)
class Reading(_Validated):
    """One sensed cell: free or wall, and the labels the sensor reported there."""

    cell: Cell
    free: bool
    labels: tuple[str, ...] = ()


@dataclasses.dataclass(frozen=True, kw_only=True, slots=True)
class Door(_Validated):
    """A door seen this tick and whether it is open."""

    cell: Cell
    open: bool


@dataclasses.dataclass(frozen=True, kw_only=True, slots=True)
class Seen(_Validated):
    """Another robot's body within two cells of this one (exact: a proximity ring, not the
    radio); ``contact``: the two bodies touch after this tick's period."""

    robot: int
    cell: Cell
    contact: bool = False


@dataclasses.dataclass(frozen=True, kw_only=True, slots=True)
class Meta(_Validated):
    """Coordinator -> all: what this run is (also written as the MCAP metadata record)."""

    tick: int = 0
    run_id: str
    name: str
    seed: int
    scenario: str
    robots: tuple[int, ...]
    versions: dict[str, str]
    wall_started: float
    # Added to ARCHITECTURE.md's list: simulated seconds per tick, so that a log's
    # log_time (simulated ns) is tick * control_period without parsing the scenario.
    control_period: float


@dataclasses.dataclass(frozen=True, kw_only=True, slots=True)
class Clock(_Validated):
    """Sim -> all: the tick and simulated time; ``final`` on the last tick of the run."""

    tick: int
    time: float
    final: bool = False


@dataclasses.dataclass(frozen=True, kw_only=True, slots=True)
class Obs(_Validated):
    """Sim -> robot i: what robot i senses at this tick."""

    tick: int
    robot: int
    pose: Pose
    cell: Cell
    readings: tuple[Reading, ...] = ()
    neighbours: tuple[int, ...] = ()
    doors: tuple[Door, ...] = ()
    served: tuple[str, ...] = ()
    failed: tuple[int, ...] = ()
    # Bodies within two cells (failed ones included: they are obstacles), in robot-id order:
    # what the traffic rule (agents/minds/traffic.py) needs to know who could contest a cell.
    robots: tuple[Seen, ...] = ()
    # The last observation of the run (the state after the last commands): logged for the
    # record, never answered, so every log of a run holds the same messages.
    final: bool = False


@dataclasses.dataclass(frozen=True, kw_only=True, slots=True)
class InputObs(Obs):
    """An Obs that also carries the environment's input propositions true at this tick.

    Only a run with [synth] inputs (issue 18, docs/synth.md) sends it, on the robot's obs key
    as an Obs with one more field, ``inputs``; every other run's Obs keeps its bytes. Decoding
    an Obs payload that has the field gives an InputObs (``from_dict``), so a robot, a log
    reader and a replay read the inputs wherever an Obs is read.
    """

    # The input letter i_k of the game: the inputs true this tick, sorted. The robot answers
    # it in Cmd(k); the letter of step k is these inputs with the labels of the cell entered.
    inputs: tuple[str, ...] = ()


@dataclasses.dataclass(frozen=True, kw_only=True, slots=True)
class Cmd(_Validated):
    """Robot i -> sim: the motion primitive (or service action) for this tick."""

    tick: int
    robot: int
    action: Action
    serve: tuple[str, ...] = ()
    done: bool = False


@dataclasses.dataclass(frozen=True, kw_only=True, slots=True)
class Share(_Validated):
    """Robot i -> neighbours: map knowledge, served requests and proposals after this tick."""

    tick: int
    robot: int
    cells: tuple[Reading, ...] = ()
    served: tuple[str, ...] = ()
    proposals: tuple[JSONObject, ...] = ()
    # The traffic rule's announcement for the next tick (agents/minds/traffic.py): the cell
    # the robot expects to hold then, the cells it then means to enter, its priority, the
    # robot it gives way to, the cell it means to share with partners (joint service),
    # whether it gives way with no side cell to go to, and then the way it wants to go.
    intent: tuple[Cell, ...] = ()
    priority: int = 0
    yields: int | None = None
    meet: Cell | None = None
    stuck: bool = False
    wants: tuple[Cell, ...] = ()


@dataclasses.dataclass(frozen=True, kw_only=True, slots=True)
class Status(_Validated):
    """Robot i -> recorder: DFA state, verdict, plan, chosen frontier, planning time."""

    tick: int
    robot: int
    dfa_state: int
    verdict: Verdict
    outcome: Outcome
    mode: Mode
    plan: tuple[Cell, ...] = ()
    frontier: Cell | None = None
    reason: str = ""
    wall_planning_ms: float = 0.0
    # The planner's guaranteed probability of satisfaction computed at the start (chapter 5
    # MOMDP lower bound); None where the task is planned without noise.
    probability: float | None = None


@dataclasses.dataclass(frozen=True, kw_only=True, slots=True)
class Event(_Validated):
    """Sim -> all: something that happened (robot failed, task satisfied, run end)."""

    tick: int
    kind: str
    robot: int | None = None
    detail: str = ""


@dataclasses.dataclass(frozen=True, kw_only=True, slots=True)
class Control(_Validated):
    """Coordinator -> all: ``start`` once every process is up, ``stop`` on SIGINT/SIGTERM."""

    tick: int
    action: ControlAction
    reason: str = ""


Message = Meta | Clock | Obs | Cmd | Share | Status | Event | Control

MESSAGE_TYPES: dict[str, type[_Validated]] = {
    cls.__name__: cls for cls in (Meta, Clock, Obs, Cmd, Share, Status, Event, Control)
}
"""Top-level message types by class name (the schema name is ``tlswarm.<name>``)."""

_RECORD_TYPES: tuple[type[_Validated], ...] = (
    Reading,
    Door,
    Seen,
    *MESSAGE_TYPES.values(),
    InputObs,
)
for _cls in _RECORD_TYPES:
    _cls.schema_name = SCHEMA_PREFIX + _cls.__name__
InputObs.schema_name = Obs.schema_name  # an Obs on the wire and in logs

_EXTENDED: dict[type, type] = {Obs: InputObs}
"""A message type and its extension with more fields: a payload with exactly the extension's
fields decodes as the extension (added fields never change the base type's bytes)."""


def schema_name(cls: type) -> str:
    """``tlswarm.<Class>``: the name shared by the Zenoh payload type and the MCAP schema."""
    return SCHEMA_PREFIX + cls.__name__


def type_for_schema(name: str) -> type[_Validated]:
    """The message class for a schema name such as ``tlswarm.Obs``."""
    if not name.startswith(SCHEMA_PREFIX) or name[len(SCHEMA_PREFIX) :] not in MESSAGE_TYPES:
        raise WireError(
            f"unknown schema name {name!r}: expected one of "
            + ", ".join(schema_name(c) for c in MESSAGE_TYPES.values())
        )
    return MESSAGE_TYPES[name[len(SCHEMA_PREFIX) :]]


# --------------------------------------------------------------------------------------------
# Converters: compiled once per annotation; each checks a value and returns it normalised.
# The success path builds no strings (this runs for every message on the bus); a failure
# raises _Bad, and each enclosing container adds its part of the field path on the way out.

Converter = Callable[[Any], Any]
_R = TypeVar("_R")  # a record type


class _Bad(Exception):
    def __init__(self, expected: str, value: Any) -> None:
        super().__init__(expected)
        self.expected = expected
        self.value = value
        self.where: list[str] = []
        self.text: str | None = None  # a complete message (unknown/missing field)


def _type_label(value: Any) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return f"boolean {value!r}"
    if isinstance(value, list | tuple):
        return f"a list of {len(value)} items"
    if isinstance(value, int | float | str):
        text = repr(value)
        return f"{type(value).__name__} {text if len(text) <= 40 else text[:37] + '...'}"
    return type(value).__name__


def _where(parts: list[str]) -> str:
    return "".join(parts).lstrip(".")


def _error(owner: str, bad: _Bad) -> WireError:
    where = _where(bad.where)
    if bad.text is not None:
        return WireError(f"{owner}{'.' + where if where else ''} {bad.text}")
    return WireError(
        f"{owner} field {where or '?'}: expected {bad.expected}, got {_type_label(bad.value)}"
    )


def _conv_int(value: Any) -> int:
    if type(value) is int:
        return value
    if isinstance(value, int) and not isinstance(value, bool):
        return int(value)
    raise _Bad("an integer", value)


def _conv_float(value: Any) -> float:
    if type(value) is float:
        if value - value == 0.0:  # finite: inf - inf and nan - nan are nan
            return value
        raise _Bad("a finite number", value)
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise _Bad("a number", value)
    return _conv_float(float(value))


def _conv_bool(value: Any) -> bool:
    if value is True or value is False:
        return value
    raise _Bad("true or false", value)


def _conv_str(value: Any) -> str:
    if type(value) is str or isinstance(value, str):
        return value
    raise _Bad("a string", value)


def _conv_json(value: Any) -> Any:
    """Any JSON value, copied into plain lists and dicts with finite floats."""
    if value is None or isinstance(value, bool | str):
        return value
    if isinstance(value, int):
        return int(value)
    if isinstance(value, float):
        return _conv_float(value)
    if isinstance(value, list | tuple):
        return [_at(_conv_json, v, i) for i, v in enumerate(value)]
    if isinstance(value, Mapping):
        out = {}
        for k, v in value.items():
            if not isinstance(k, str):
                raise _Bad("an object with string keys", k)
            out[k] = _in(_conv_json, v, k)
        return out
    raise _Bad("a JSON value", value)


def _at(conv: Converter, value: Any, index: int) -> Any:
    try:
        return conv(value)
    except _Bad as bad:
        bad.where.insert(0, f"[{index}]")
        raise


def _in(conv: Converter, value: Any, name: str) -> Any:
    try:
        return conv(value)
    except _Bad as bad:
        bad.where.insert(0, f".{name}")
        raise


def _compile(tp: Any) -> Converter:
    simple = {int: _conv_int, float: _conv_float, bool: _conv_bool, str: _conv_str}
    if tp in simple:
        return simple[tp]
    if tp is Any:
        return _conv_json
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        return _record_converter(tp)
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin is Literal:
        allowed = frozenset(args)
        label = " or ".join(repr(a) for a in args)

        def conv_literal(value: Any) -> Any:
            if type(value) is str and value in allowed:
                return value
            raise _Bad(label, value)

        return conv_literal
    if origin in (Union, types.UnionType):
        inner = [a for a in args if a is not type(None)]
        if len(inner) != 1 or len(args) != 2:
            raise TypeError(f"only Optional unions are supported, not {tp}")
        conv_inner = _compile(inner[0])

        def conv_optional(value: Any) -> Any:
            return None if value is None else conv_inner(value)

        return conv_optional
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return _seq_converter(_compile(args[0]))
        return _fixed_converter(tuple(_compile(a) for a in args))
    if origin is dict:
        if args[0] is not str:
            raise TypeError(f"dict keys must be str, not {tp}")
        conv_value = _compile(args[1])

        def conv_dict(value: Any) -> dict[str, Any]:
            if not isinstance(value, Mapping):
                raise _Bad("an object", value)
            out: dict[str, Any] = {}
            for k, v in value.items():
                if not isinstance(k, str):
                    raise _Bad("an object with string keys", k)
                out[k] = _in(conv_value, v, k)
            return out

        return conv_dict
    raise TypeError(f"no wire converter for annotation {tp!r}")


def _seq_converter(conv_item: Converter) -> Converter:
    def conv_seq(value: Any) -> tuple[Any, ...]:
        if type(value) is not list and type(value) is not tuple:
            raise _Bad("a list", value)
        try:
            return tuple(map(conv_item, value))
        except _Bad:
            # Slow path, failures only: find the index for the message.
            for i, v in enumerate(value):
                _at(conv_item, v, i)
            raise

    return conv_seq


def _fixed_converter(convs: tuple[Converter, ...]) -> Converter:
    n = len(convs)
    label = f"a list of {n} items"
    if n == 2 and convs[0] is _conv_int and convs[1] is _conv_int:
        # Cells: the most common shape on the wire.
        def conv_cell(value: Any) -> tuple[Any, ...]:
            if (type(value) is tuple or type(value) is list) and len(value) == 2:
                a, b = value
                if type(a) is int and type(b) is int:
                    return value if type(value) is tuple else (a, b)
                return (_at(_conv_int, a, 0), _at(_conv_int, b, 1))
            raise _Bad(label, value)

        return conv_cell

    def conv_fixed(value: Any) -> tuple[Any, ...]:
        if (type(value) is not list and type(value) is not tuple) or len(value) != n:
            raise _Bad(label, value)
        return tuple(_at(c, v, i) for i, (c, v) in enumerate(zip(convs, value, strict=True)))

    return conv_fixed


_HINTS: dict[type, dict[str, Any]] = {}
_CONVERTERS: dict[type, tuple[tuple[str, Converter], ...]] = {}


def _hints(cls: type) -> dict[str, Any]:
    if cls not in _HINTS:
        hints = typing.get_type_hints(cls, globalns=globals())
        _HINTS[cls] = {f.name: hints[f.name] for f in dataclasses.fields(cls)}
    return _HINTS[cls]


def _converters(cls: type) -> tuple[tuple[str, Converter], ...]:
    convs = _CONVERTERS.get(cls)
    if convs is None:
        convs = tuple((name, _compile(tp)) for name, tp in _hints(cls).items())
        _CONVERTERS[cls] = convs
    return convs


def _normalise(record: Any) -> None:
    """Check and normalise every field of a record built in Python (raises _Bad)."""
    setter = object.__setattr__
    for field, conv in _converters(type(record)):
        value = getattr(record, field)
        normal = _in(conv, value, field)
        if normal is not value:
            setter(record, field, normal)


def _check_fields(record: Any) -> None:
    try:
        _normalise(record)
    except _Bad as bad:
        raise _error(type(record).__name__, bad) from None


def _record_converter(cls: type) -> Converter:
    def conv_record(value: Any) -> Any:
        if type(value) is cls:
            return value  # already checked when it was built
        if isinstance(value, Mapping):
            return _build(cls, value)
        raise _Bad(f"a {cls.__name__} object", value)

    return conv_record


def _build(cls: type[_R], data: Mapping[str, Any]) -> _R:
    """A record from a mapping with exactly its fields (the codec always writes them all)."""
    convs = _converters(cls)
    wider = _EXTENDED.get(cls)
    if wider is not None and len(data) > len(convs):
        more = _converters(wider)
        if len(data) == len(more) and all(name in data for name, _ in more):
            cls, convs = cast("type[_R]", wider), more
    if len(data) != len(convs) or any(name not in data for name, _ in convs):
        names = [name for name, _ in convs]
        unknown = sorted(k for k in data if k not in names)
        bad = _Bad("", data)
        if unknown:
            bad.text = (
                f"has unknown field {unknown[0]!r}: expected fields of {cls.__name__} "
                f"({', '.join(names)})"
            )
        else:
            bad.text = f"lacks field {next(n for n in names if n not in data)!r}"
        raise bad
    # Fields are converted here, so the dataclass __init__ (and its check) is skipped.
    record: _R = object.__new__(cls)
    setter = object.__setattr__
    for name, conv in convs:
        setter(record, name, _in(conv, data[name], name))
    return record


def from_dict(cls: type[_R], data: Any) -> _R:
    """Build a ``cls`` message from a decoded JSON object, checking every field's shape."""
    if not isinstance(data, Mapping):
        raise WireError(f"{cls.__name__}: expected a JSON object, got {_type_label(data)}")
    try:
        return _build(cls, data)
    except _Bad as bad:
        raise _error(cls.__name__, bad) from None


def to_dict(msg: Any) -> dict[str, Any]:
    """The message as plain JSON values: tuples become lists, nested records become objects."""
    return {name: _plain(getattr(msg, name)) for name, _ in _converters(type(msg))}


def _plain(value: Any) -> Any:
    kind = type(value)
    if kind is tuple or kind is list:
        return [_plain(v) for v in value]
    if kind is int or kind is float or kind is str or kind is bool or value is None:
        return value
    if isinstance(value, _Validated):
        return to_dict(value)
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    return value


# --------------------------------------------------------------------------------------------
# JSON Schemas, from the same annotations.


def _schema_of(tp: Any) -> dict[str, Any]:
    if tp is bool:
        return {"type": "boolean"}
    if tp is int:
        return {"type": "integer"}
    if tp is float:
        return {"type": "number"}
    if tp is str:
        return {"type": "string"}
    if tp is Any:
        return {}
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        return _record_schema(tp)
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin is Literal:
        return {"type": "string", "enum": list(args)}
    if origin in (Union, types.UnionType):
        (inner,) = [a for a in args if a is not type(None)]
        return {"anyOf": [_schema_of(inner), {"type": "null"}]}
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return {"type": "array", "items": _schema_of(args[0])}
        if len(set(args)) == 1:
            # Homogeneous fixed length (cells, poses): plain items + length bounds, which
            # every JSON Schema consumer (Foxglove included) understands.
            return {
                "type": "array",
                "items": _schema_of(args[0]),
                "minItems": len(args),
                "maxItems": len(args),
            }
        return {
            "type": "array",
            "prefixItems": [_schema_of(a) for a in args],
            "items": False,
            "minItems": len(args),
        }
    if origin is dict:
        return {"type": "object", "additionalProperties": _schema_of(args[1])}
    raise TypeError(f"no JSON Schema for annotation {tp!r}")


def _record_schema(cls: type) -> dict[str, Any]:
    hints = _hints(cls)
    props = {}
    for name, tp in hints.items():
        prop = _schema_of(tp)
        if name.startswith("wall_"):
            prop = {**prop, "description": "wall-clock value: excluded from replay comparison"}
        props[name] = prop
    return {
        "title": schema_name(cls),
        "description": (cls.__doc__ or "").strip().splitlines()[0],
        "type": "object",
        "properties": props,
        # On the wire every field is always present (the codec writes them all).
        "required": list(hints),
        "additionalProperties": False,
    }


_SCHEMAS: dict[type, dict[str, Any]] = {}


def _schema(cls: type) -> dict[str, Any]:
    """The cached schema of a message type (shared: callers get copies)."""
    schema = _SCHEMAS.get(cls)
    if schema is None:
        schema = _SCHEMAS[cls] = {"$schema": JSON_SCHEMA_DIALECT, **_record_schema(cls)}
    return schema


def json_schema(cls: type) -> dict[str, Any]:
    """The draft 2020-12 JSON Schema of a message type (a fresh copy each call)."""
    return copy.deepcopy(_schema(cls))


# --------------------------------------------------------------------------------------------
# Trusted builders: one generated function per record type, keyword-only with the dataclass's
# own defaults, so Python itself refuses a missing or unknown field; they set the slots
# directly (as ``_build`` does after converting), skipping ``__post_init__``.

_TRUSTED: dict[type, Callable[..., Any]] = {}


def _trusted_builder(cls: type) -> Callable[..., Any]:
    env: dict[str, Any] = {"_new": object.__new__, "_set": object.__setattr__, "_cls": cls}
    params, body = [], []
    for f in dataclasses.fields(cls):
        if f.default_factory is not dataclasses.MISSING:
            raise TypeError(f"{cls.__name__}.{f.name}: default factories are not supported")
        if f.default is dataclasses.MISSING:
            params.append(f.name)
        else:
            env[f"_d_{f.name}"] = f.default
            params.append(f"{f.name}=_d_{f.name}")
        body.append(f"    _set(r, {f.name!r}, {f.name})")
    head = f"def trusted(*, {', '.join(params)}):"
    exec("\n".join([head, "    r = _new(_cls)", *body, "    return r"]), env)  # from the fields
    fn: Callable[..., Any] = env["trusted"]
    fn.__qualname__ = f"{cls.__name__}.trusted"  # errors name the message type
    return fn


# Compile every converter now so that an annotation the wire cannot carry fails at import.
for _cls in _RECORD_TYPES:
    _converters(_cls)
    _schema(_cls)  # built, not copied: a copy at import is start-up for nothing
    _TRUSTED[_cls] = _trusted_builder(_cls)
