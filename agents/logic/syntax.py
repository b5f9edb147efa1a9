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

    Children are printed first from an explicit stack, so a formula nested a few hundred
    deep (the parser allows ``parser.MAX_NESTING``) prints without deep recursion.
    """
    text: str | None = f.__dict__.get("_text")
    if text is not None:
        return text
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
    __hash__ = Formula._cached_hash

    name: str

    def __post_init__(self) -> None:
        _check_name(self.name)

    def __str__(self) -> str:
        return self.name


@dataclass(frozen=True)
class NotProp(Formula):
    """A negated proposition ``!a`` (the only negation in negation normal form)."""

    _fields = ("name",)
    __hash__ = Formula._cached_hash

    name: str

    def __post_init__(self) -> None:
        _check_name(self.name)

    def __str__(self) -> str:
        return f"!{self.name}"


def _sort_key(f: Formula) -> tuple[int, str, int]:
    # Literals sort by name, positive first, so `a & !b` prints in proposition order.
    if isinstance(f, Prop | NotProp):
        return (1, f.name, isinstance(f, NotProp))
    return (_KIND_ORDER[type(f)], str(f), 0)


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
    __hash__ = Formula._cached_hash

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
    __hash__ = Formula._cached_hash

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
    __hash__ = Formula._cached_hash

    arg: Formula

    def __str__(self) -> str:
        return _text_of(self)

    def _render(self) -> str:
        return f"X {_wrap(self.arg, _PREC_UNARY)}"


@dataclass(frozen=True)
class Eventually(Formula):
    """``F f``: ``f`` holds at some position from here on."""

    _fields = ("arg",)
    __hash__ = Formula._cached_hash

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
    """Flatten, drop units, absorb zeros, deduplicate and sort the operands of ``kind``."""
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
