"""scLTL formulas in negation normal form: frozen, hashable values with a canonical printer."""

from __future__ import annotations

import re
from collections.abc import Iterable
from dataclasses import dataclass
from itertools import pairwise

__all__ = [
    "FALSE",
    "TRUE",
    "And",
    "Const",
    "Eventually",
    "Formula",
    "Next",
    "NotProp",
    "Or",
    "Prop",
    "Until",
    "conj",
    "disj",
    "propositions",
]

# Binding strength used by the printer (and documented with the parser): higher binds tighter.
_PREC_OR = 1
_PREC_AND = 2
_PREC_UNTIL = 3
_PREC_UNARY = 4


class Formula:
    """Base of every scLTL formula node. Nodes are immutable and compare structurally.

    ``str(f)`` is the canonical text: ``parse(str(f)) == f`` for every normalised formula.
    """

    __slots__ = ()

    precedence: int = _PREC_UNARY
    _fields: tuple[str, ...] = ()

    def __str__(self) -> str:  # pragma: no cover - every subclass overrides
        raise NotImplementedError

    def _cached_hash(self) -> int:
        # Residual search hashes the same nested formulas again and again; the generated
        # dataclass hash would walk the whole tree every time.
        h = self.__dict__.get("_hash")
        if h is None:
            h = hash((type(self).__name__, *(getattr(self, f) for f in self._fields)))
            self.__dict__["_hash"] = h
        return h

    def _hash1(self) -> int:
        # ``_cached_hash`` (the same value) of a node with one field, named in _fields[0].
        d = self.__dict__
        h = d.get("_hash")
        if h is None:
            h = d["_hash"] = hash((type(self).__name__, d[self._fields[0]]))
        return h

    def __getstate__(self) -> dict[str, object]:
        # Cached text and hash stay behind: string hashes differ between processes.
        return {k: v for k, v in self.__dict__.items() if not k.startswith("_")}

    def __and__(self, other: Formula) -> Formula:
        return conj(self, other)

    def __or__(self, other: Formula) -> Formula:
        return disj(self, other)


def _wrap(f: Formula, min_prec: int) -> str:
    """The text of ``f``, in parentheses when it binds looser than ``min_prec``."""
    text = str(f)
    return f"({text})" if f.precedence < min_prec else text


def _children(f: Formula) -> tuple[Formula, ...]:
    if isinstance(f, And | Or):
        return f.args
    if isinstance(f, Next | Eventually):
        return (f.arg,)
    if isinstance(f, Until):
        return (f.left, f.right)
    return ()


def _text_of(f: Formula) -> str:
    """The canonical text of a composite node, cached on it.

    The nodes of this module print by recursion a little way down (:func:`_render_fast`);
    deeper, and for other node types, children are printed first from an explicit stack, so
    a formula nested a few hundred deep (the parser allows ``parser.MAX_NESTING``) prints
    without deep recursion.
    """
    text: str | None = f.__dict__.get("_text")
    if text is not None:
        return text
    if type(f) in _RENDER:
        return _render_fast(f, 0)
    return _text_of_stack(f)


def _text_of_stack(f: Formula) -> str:
    stack = [f]
    while stack:
        g = stack[-1]
        if "_text" in g.__dict__:
            stack.pop()
            continue
        pending = [c for c in _children(g) if _children(c) and "_text" not in c.__dict__]
        if pending:
            stack.extend(pending)
            continue
        g.__dict__["_text"] = g._render()  # type: ignore[attr-defined]
        stack.pop()
    done: str = f.__dict__["_text"]
    return done


_FAST_DEPTH = 50  # levels printed by recursion before the explicit stack takes over


def _piece(a: Formula, min_prec: int, depth: int) -> str:
    """``_wrap(a, min_prec)`` for the children of :func:`_render_fast`."""
    t = type(a)
    if t is Prop:
        return a.name  # type: ignore[attr-defined, no-any-return]
    if t is NotProp:
        return "!" + a.name  # type: ignore[attr-defined, no-any-return]
    text = a.__dict__.get("_text")
    if text is None:
        text = _render_fast(a, depth + 1) if t in _RENDER and depth < _FAST_DEPTH else str(a)
    return f"({text})" if a.precedence < min_prec else text


def _render_fast(f: Formula, depth: int) -> str:
    """``f._render()`` (``f`` of a type in ``_RENDER``, not yet printed), cached on ``f``."""
    t = type(f)
    if t is And:
        text = " & ".join([_piece(a, _PREC_AND, depth) for a in f.args])  # type: ignore[attr-defined]
    elif t is Or:
        text = " | ".join([_piece(a, _PREC_OR, depth) for a in f.args])  # type: ignore[attr-defined]
    elif t is Until:
        left = _piece(f.left, _PREC_UNARY, depth)  # type: ignore[attr-defined]
        text = f"{left} U {_piece(f.right, _PREC_UNTIL, depth)}"  # type: ignore[attr-defined]
    else:  # Next, Eventually
        text = _RENDER[t] + _piece(f.arg, _PREC_UNARY, depth)  # type: ignore[attr-defined]
    f.__dict__["_text"] = text
    return text


@dataclass(frozen=True)
class Const(Formula):
    """``true`` or ``false``."""

    _fields = ("value",)
    __hash__ = Formula._cached_hash

    value: bool

    def __str__(self) -> str:
        return "true" if self.value else "false"


TRUE = Const(True)
FALSE = Const(False)


def _check_name(name: str) -> None:
    if not isinstance(name, str) or not NAME_PATTERN.fullmatch(name) or name in RESERVED:
        raise ValueError(f"not a proposition name: {name!r}")


@dataclass(frozen=True)
class Prop(Formula):
    """An atomic proposition ``a``: holds at a position whose letter contains ``a``."""

    _fields = ("name",)
    __hash__ = Formula._hash1

    name: str

    def __post_init__(self) -> None:
        _check_name(self.name)

    def __str__(self) -> str:
        return self.name


@dataclass(frozen=True)
class NotProp(Formula):
    """A negated proposition ``!a`` (the only negation in negation normal form)."""

    _fields = ("name",)
    __hash__ = Formula._hash1

    name: str

    def __post_init__(self) -> None:
        _check_name(self.name)

    def __str__(self) -> str:
        return f"!{self.name}"


def _sort_key(f: Formula) -> tuple[int, str, int]:
    # Literals sort by name, positive first, so `a & !b` prints in proposition order.
    t = type(f)
    if t is Prop:
        return (1, f.name, False)  # type: ignore[attr-defined]
    if t is NotProp:
        return (1, f.name, True)  # type: ignore[attr-defined]
    if isinstance(f, Prop | NotProp):
        return (1, f.name, isinstance(f, NotProp))
    text = f.__dict__.get("_text")
    if text is None:
        text = _render_fast(f, 0) if t in _RENDER else str(f)
    return (_KIND_ORDER[t], text, 0)


class _NAry(Formula):
    """Shared checks of ``And`` / ``Or``: at least two operands, flattened, sorted, distinct."""

    __slots__ = ()

    args: tuple[Formula, ...]

    def _validate(self) -> None:
        args = self.args
        if not isinstance(args, tuple) or len(args) < 2:
            raise ValueError(f"{type(self).__name__} needs a tuple of at least two operands")
        for a in args:
            if not isinstance(a, Formula) or isinstance(a, type(self) | Const):
                raise ValueError(f"{type(self).__name__} operand {a!r} is not normalised")
        keys = [_sort_key(a) for a in args]
        if any(k1 >= k2 for k1, k2 in pairwise(keys)):
            raise ValueError(f"{type(self).__name__} operands must be sorted and distinct")


@dataclass(frozen=True)
class And(_NAry):
    """Conjunction of two or more operands (use :func:`conj` to build one)."""

    _fields = ("args",)
    __hash__ = Formula._hash1

    args: tuple[Formula, ...]
    precedence = _PREC_AND

    def __post_init__(self) -> None:
        self._validate()

    def __str__(self) -> str:
        return _text_of(self)

    def _render(self) -> str:
        return " & ".join(_wrap(a, _PREC_AND) for a in self.args)


@dataclass(frozen=True)
class Or(_NAry):
    """Disjunction of two or more operands (use :func:`disj` to build one)."""

    _fields = ("args",)
    __hash__ = Formula._hash1

    args: tuple[Formula, ...]
    precedence = _PREC_OR

    def __post_init__(self) -> None:
        self._validate()

    def __str__(self) -> str:
        return _text_of(self)

    def _render(self) -> str:
        return " | ".join(_wrap(a, _PREC_OR) for a in self.args)


@dataclass(frozen=True)
class Next(Formula):
    """``X f``: the word has a next position and ``f`` holds there."""

    _fields = ("arg",)
    __hash__ = Formula._hash1

    arg: Formula

    def __str__(self) -> str:
        return _text_of(self)

    def _render(self) -> str:
        return f"X {_wrap(self.arg, _PREC_UNARY)}"


@dataclass(frozen=True)
class Eventually(Formula):
    """``F f``: ``f`` holds at some position from here on."""

    _fields = ("arg",)
    __hash__ = Formula._hash1

    arg: Formula

    def __str__(self) -> str:
        return _text_of(self)

    def _render(self) -> str:
        return f"F {_wrap(self.arg, _PREC_UNARY)}"


@dataclass(frozen=True)
class Until(Formula):
    """``f U g``: ``g`` holds at some position and ``f`` at every position before it."""

    _fields = ("left", "right")
    __hash__ = Formula._cached_hash

    left: Formula
    right: Formula
    precedence = _PREC_UNTIL

    def __str__(self) -> str:
        return _text_of(self)

    def _render(self) -> str:
        # U is right-associative: a U b U c is a U (b U c), so only the left needs parentheses.
        return f"{_wrap(self.left, _PREC_UNARY)} U {_wrap(self.right, _PREC_UNTIL)}"


#: The printed prefix of the unary nodes; with And, Or and Until: what _render_fast prints.
_RENDER: dict[type, str] = {Next: "X ", Eventually: "F ", And: "", Or: "", Until: ""}

_KIND_ORDER: dict[type, int] = {
    Const: 0,
    Prop: 1,
    NotProp: 1,
    Next: 2,
    Eventually: 3,
    Until: 4,
    And: 5,
    Or: 6,
}

#: Proposition names: ASCII identifiers other than the operator and constant keywords.
NAME_PATTERN = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
#: ``M`` and ``xor`` are operators in Spot's syntax, which the parser also reads.
RESERVED = frozenset({"X", "F", "G", "U", "R", "W", "M", "xor", "true", "false"})


def _nary(
    kind: type[And] | type[Or], unit: Const, zero: Const, operands: Iterable[Formula]
) -> Formula:
    """Flatten, drop units, absorb zeros, deduplicate and sort the operands of ``kind``.

    Operands of this module's exact node types (the parser's, the translator's) take a
    quick path with the same result; anything else (constants, subclasses, non-formulas)
    takes :func:`_nary_general`.
    """
    operands = tuple(operands)
    allowed = _ALLOWED[kind]
    if len(operands) == 2:  # the parser's binary operators, most of the translator's calls
        a, b = operands
        if type(a) in allowed and type(b) in allowed:
            ka, kb = _sort_key(a), _sort_key(b)
            if ka != kb:  # distinct keys: distinct formulas, the set below would keep both
                if kb < ka:
                    a, b, ka, kb = b, a, kb, ka
                if kb[2] and ka[0] == 1 and ka[1] == kb[1]:
                    return zero  # ``a`` beside ``!a``
                node = _new(kind)
                node.__dict__["args"] = (a, b)
                return node
    flat: set[Formula] = set()
    for f in operands:
        t = type(f)
        if t is kind:
            flat.update(f.args)  # type: ignore[attr-defined]
        elif t in allowed:
            flat.add(f)
        else:
            return _nary_general(kind, unit, zero, operands)
    if len(flat) < 2:
        return next(iter(flat)) if flat else unit
    items = list(flat)
    if not all(map(allowed.__contains__, map(type, items))):
        return _nary_general(kind, unit, zero, operands)
    keys = list(map(_sort_key, items))
    order = sorted(range(len(items)), key=keys.__getitem__)
    prev = keys[order[0]]
    for i in order[1:]:
        key = keys[i]
        if key <= prev:  # not distinct: the general path raises the constructor's error
            return _nary_general(kind, unit, zero, operands)
        if key[2] and prev[0] == 1 and prev[1] == key[1]:
            # ``a`` beside ``!a`` decides the whole connective (they sort side by side).
            return zero
        prev = key
    # What ``_validate`` checks holds (normalised operands, sorted and distinct keys), so
    # the node is built without it.
    node = _new(kind)
    node.__dict__["args"] = tuple([items[i] for i in order])
    return node


def _nary_general(
    kind: type[And] | type[Or], unit: Const, zero: Const, operands: Iterable[Formula]
) -> Formula:
    """:func:`_nary` for any operands, with every check."""
    flat: set[Formula] = set()
    for f in operands:
        if not isinstance(f, Formula):
            raise TypeError(f"not a formula: {f!r}")
        if f == zero:
            return zero
        if f == unit:
            continue
        if isinstance(f, kind):
            flat.update(f.args)
        else:
            flat.add(f)
    # ``a`` beside ``!a`` decides the whole connective; catching it keeps residuals small.
    names = {f.name for f in flat if isinstance(f, Prop)}
    if any(isinstance(f, NotProp) and f.name in names for f in flat):
        return zero
    if not flat:
        return unit
    if len(flat) == 1:
        return next(iter(flat))
    return kind(args=tuple(sorted(flat, key=_sort_key)))


_new = object.__new__
#: Node types other than And / Or that are normalised whatever their fields hold.
_PLAIN = frozenset({Prop, NotProp, Next, Eventually, Until})
#: The exact operand types of an And / Or that need no check (normalised by construction).
_ALLOWED: dict[type, frozenset[type]] = {And: _PLAIN | {Or}, Or: _PLAIN | {And}}


def unchecked_literal(name: str, negated: bool) -> Formula:
    """``Prop(name=name)`` or ``NotProp(name=name)`` for a name the caller has checked
    (the parser's tokens): the same value without the name check."""
    f = _new(NotProp if negated else Prop)
    f.__dict__["name"] = name
    return f


def unchecked_unary(kind: type[Next] | type[Eventually], arg: Formula) -> Formula:
    """``kind(arg=arg)`` without the dataclass constructor (nothing to check)."""
    f = _new(kind)
    f.__dict__["arg"] = arg
    return f


def unchecked_until(left: Formula, right: Formula) -> Formula:
    """``Until(left=left, right=right)`` without the dataclass constructor."""
    f = _new(Until)
    f.__dict__.update(left=left, right=right)
    return f


def conj(*operands: Formula) -> Formula:
    """The normalised conjunction: flattened, sorted, ``true`` dropped, ``false`` absorbing."""
    return _nary(And, TRUE, FALSE, operands)


def disj(*operands: Formula) -> Formula:
    """The normalised disjunction: flattened, sorted, ``false`` dropped, ``true`` absorbing."""
    return _nary(Or, FALSE, TRUE, operands)


def propositions(f: Formula) -> tuple[str, ...]:
    """The proposition names occurring in ``f``, sorted."""
    names: set[str] = set()
    stack = [f]
    while stack:
        g = stack.pop()
        if isinstance(g, Prop | NotProp):
            names.add(g.name)
        elif isinstance(g, And | Or):
            stack.extend(g.args)
        elif isinstance(g, Next | Eventually):
            stack.append(g.arg)
        elif isinstance(g, Until):
            stack.extend((g.left, g.right))
    return tuple(sorted(names))
