"""CSL (seed Def. 2.6-2.7): the formula tree and its parser, with column-and-caret errors."""

from __future__ import annotations

import math
import re
import sys
from dataclasses import dataclass, field

from tlswarm.agents.logic.limits import MAX_FORMULA_CHARS
from tlswarm.core.errors import TlswarmError


class CSLError(TlswarmError):
    """A CSL formula is malformed (or names something the model lacks); shows a caret."""

    def __init__(self, message: str, text: str | None = None, column: int | None = None):
        self.message = message
        self.text = text
        self.column = column
        if text is None or column is None:
            super().__init__(message)
        else:
            # A window around the column, not the whole (possibly huge) formula.
            from tlswarm.agents.logic.parser import _window

            shown, caret = _window(text, column + 1)
            super().__init__(f"{message} at column {column + 1}\n  {shown}\n  {' ' * caret}^")


# ---- formula tree -----------------------------------------------------------------------
# Positions (pos) are columns in the source text, kept out of equality so that the same
# formula written twice compares equal.

COMPARISONS = ("<", "<=", ">", ">=")


@dataclass(frozen=True)
class TrueF:
    def __str__(self) -> str:
        return "true"


@dataclass(frozen=True)
class FalseF:
    def __str__(self) -> str:
        return "false"


def _label_text(name: str) -> str:
    return name if _IDENT.fullmatch(name) and name not in KEYWORDS else f'"{name}"'


@dataclass(frozen=True)
class Label:
    name: str
    pos: int = field(default=0, compare=False)

    def __str__(self) -> str:
        return _label_text(self.name)


@dataclass(frozen=True)
class Not:
    operand: StateFormula

    def __str__(self) -> str:
        return f"!{_wrap(self.operand)}"


@dataclass(frozen=True)
class CslAnd:
    left: StateFormula
    right: StateFormula

    def __str__(self) -> str:
        return f"{_wrap(self.left)} & {_wrap(self.right)}"


@dataclass(frozen=True)
class CslOr:
    left: StateFormula
    right: StateFormula

    def __str__(self) -> str:
        return f"{_wrap(self.left)} | {_wrap(self.right)}"


@dataclass(frozen=True)
class CslNext:
    """X<=bound operand; bound = inf for the unbounded X."""

    bound: float
    operand: StateFormula

    def __str__(self) -> str:
        return f"X{_bound(self.bound)} {_wrap(self.operand)}"


@dataclass(frozen=True)
class CslUntil:
    """left U<=bound right; F<=t f is CslUntil(t, true, f)."""

    bound: float
    left: StateFormula
    right: StateFormula

    def __str__(self) -> str:
        if isinstance(self.left, TrueF):
            return f"F{_bound(self.bound)} {_wrap(self.right)}"
        return f"{_wrap(self.left)} U{_bound(self.bound)} {_wrap(self.right)}"


@dataclass(frozen=True)
class Globally:
    """G<=bound operand, i.e. not (true U<=bound !operand)."""

    bound: float
    operand: StateFormula

    def __str__(self) -> str:
        return f"G{_bound(self.bound)} {_wrap(self.operand)}"


PathFormula = CslNext | CslUntil | Globally


@dataclass(frozen=True)
class Prob:
    """P~p [path]: true where the controller can make the probability of path ~ p."""

    comparison: str
    threshold: float
    path: PathFormula

    def __str__(self) -> str:
        return f"P{self.comparison}{self.threshold:g} [{self.path}]"


@dataclass(frozen=True)
class Steady:
    """S~p [state]: true where the controller can make the long-run fraction ~ p."""

    comparison: str
    threshold: float
    operand: StateFormula

    def __str__(self) -> str:
        return f"S{self.comparison}{self.threshold:g} [{self.operand}]"


StateFormula = TrueF | FalseF | Label | Not | CslAnd | CslOr | Prob | Steady


@dataclass(frozen=True)
class ProbQuery:
    """Pmax=? [path] or Pmin=? [path]: the optimal probability (top level only)."""

    maximise: bool
    path: PathFormula

    def __str__(self) -> str:
        return f"P{'max' if self.maximise else 'min'}=? [{self.path}]"


@dataclass(frozen=True)
class SteadyQuery:
    """Smax=? [state] or Smin=? [state]: the optimal long-run fraction (top level only)."""

    maximise: bool
    operand: StateFormula

    def __str__(self) -> str:
        return f"S{'max' if self.maximise else 'min'}=? [{self.operand}]"


Formula = StateFormula | ProbQuery | SteadyQuery


def _bound(t: float) -> str:
    return "" if math.isinf(t) else f"<={t:g}"


def _wrap(f: object) -> str:
    simple = (TrueF, FalseF, Label, Not, Prob, Steady)
    return str(f) if isinstance(f, simple) else f"({f})"


def is_query(f: Formula) -> bool:
    return isinstance(f, ProbQuery | SteadyQuery)


# ---- lexer ------------------------------------------------------------------------------

KEYWORDS = frozenset({"true", "false", "X", "U", "F", "G", "P", "S", "inf"})
_IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
_NUMBER = re.compile(r"(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?")
_SYMBOLS = ("=?", "<=", ">=", "->", "(", ")", "[", "]", "!", "&", "|", "<", ">")


@dataclass(frozen=True)
class _CslToken:
    kind: str  # 'ident', 'string', 'number', 'sym', 'end'
    text: str
    pos: int


def _tokenize(text: str) -> list[_CslToken]:
    tokens: list[_CslToken] = []
    i = 0
    while i < len(text):
        c = text[i]
        if c.isspace():
            i += 1
            continue
        if c == '"':
            j = text.find('"', i + 1)
            if j < 0:
                raise CSLError("unterminated quoted label", text, i)
            if j == i + 1:
                raise CSLError("empty quoted label", text, i)
            tokens.append(_CslToken("string", text[i + 1 : j], i))
            i = j + 1
            continue
        if m := _NUMBER.match(text, i):
            tokens.append(_CslToken("number", m.group(), i))
            i = m.end()
            continue
        if m := _IDENT.match(text, i):
            tokens.append(_CslToken("ident", m.group(), i))
            i = m.end()
            continue
        for sym in _SYMBOLS:
            if text.startswith(sym, i):
                tokens.append(_CslToken("sym", sym, i))
                i += len(sym)
                break
        else:
            raise CSLError(f"unexpected character {c!r}", text, i)
    tokens.append(_CslToken("end", "", len(text)))
    return tokens


# ---- parser -----------------------------------------------------------------------------


class _CslParser:
    def __init__(self, text: str):
        self.text = text
        self.tokens = _tokenize(text)
        self.i = 0

    @property
    def tok(self) -> _CslToken:
        return self.tokens[self.i]

    def error(self, message: str, tok: _CslToken | None = None) -> CSLError:
        tok = tok or self.tok
        return CSLError(message, self.text, tok.pos)

    def describe(self, tok: _CslToken) -> str:
        return "the end of the formula" if tok.kind == "end" else repr(tok.text)

    def accept(self, text: str) -> bool:
        if self.tok.kind in ("sym", "ident") and self.tok.text == text:
            self.i += 1
            return True
        return False

    def expect(self, text: str, what: str) -> None:
        if not self.accept(text):
            raise self.error(f"expected {what}, found {self.describe(self.tok)}")

    # top level: a query or a state formula
    def parse(self) -> Formula:
        tok = self.tok
        if tok.kind == "ident" and tok.text in ("Pmax", "Pmin", "Smax", "Smin"):
            self.i += 1
            self.expect("=?", f"'=?' after {tok.text}")
            self.expect("[", f"'[' after {tok.text}=?")
            maximise = tok.text.endswith("max")
            if tok.text[0] == "P":
                result: Formula = ProbQuery(maximise, self.path())
            else:
                result = SteadyQuery(maximise, self.state())
            self.expect("]", "']' closing the query")
        else:
            result = self.state()
        if self.tok.kind != "end":
            raise self.error(f"unexpected {self.describe(self.tok)} after a complete formula")
        return result

    def state(self) -> StateFormula:
        left = self.disjunction()
        if self.accept("->"):
            right = self.state()  # right-associative
            return CslOr(Not(left), right)
        return left

    def disjunction(self) -> StateFormula:
        f = self.conjunction()
        while self.accept("|"):
            f = CslOr(f, self.conjunction())
        return f

    def conjunction(self) -> StateFormula:
        f = self.unary()
        while self.accept("&"):
            f = CslAnd(f, self.unary())
        return f

    def unary(self) -> StateFormula:
        if self.accept("!"):
            return Not(self.unary())
        return self.atom()

    def atom(self) -> StateFormula:
        tok = self.tok
        if tok.kind == "string":
            self.i += 1
            return Label(tok.text, tok.pos)
        if tok.kind == "sym" and tok.text == "(":
            self.i += 1
            f = self.state()
            self.expect(")", "')'")
            return f
        if tok.kind == "ident":
            if tok.text == "true":
                self.i += 1
                return TrueF()
            if tok.text == "false":
                self.i += 1
                return FalseF()
            if tok.text in ("P", "S"):
                return self.operator()
            if tok.text in ("Pmax", "Pmin", "Smax", "Smin"):
                raise self.error(
                    f"{tok.text}=? gives a number, not a truth value; it may only stand alone "
                    "at the top - inside a formula use P>=p [...] or S>=p [...]"
                )
            if tok.text in KEYWORDS:
                raise self.error(
                    f"{tok.text!r} is an operator here; write a label of that name in quotes, "
                    f'"{tok.text}"'
                )
            self.i += 1
            return Label(tok.text, tok.pos)
        raise self.error(f"expected a state formula, found {self.describe(tok)}")

    def threshold(self, op: str) -> tuple[str, float]:
        tok = self.tok
        if tok.kind != "sym" or tok.text not in COMPARISONS:
            raise self.error(f"expected a comparison (<, <=, >, >=) or max=?/min=? after {op}")
        self.i += 1
        num = self.tok
        if num.kind != "number":
            raise self.error(f"expected a probability threshold after {op}{tok.text}")
        self.i += 1
        p = float(num.text)
        if not 0.0 <= p <= 1.0:
            raise self.error(f"threshold {num.text} is not in [0, 1]", num)
        return tok.text, p

    def operator(self) -> StateFormula:
        op = self.tok.text
        self.i += 1
        comparison, p = self.threshold(op)
        self.expect("[", f"'[' after {op}{comparison}{p:g}")
        if op == "P":
            f: StateFormula = Prob(comparison, p, self.path())
        else:
            f = Steady(comparison, p, self.state())
        self.expect("]", f"']' closing {op}{comparison}{p:g} [...]")
        return f

    def bound(self) -> float:
        if not self.accept("<="):
            if self.tok.kind == "sym" and self.tok.text in ("<", ">", ">="):
                raise self.error("time bounds are written <=t (an upper bound)")
            return math.inf
        tok = self.tok
        if tok.kind == "ident" and tok.text == "inf":
            self.i += 1
            return math.inf
        if tok.kind != "number":
            raise self.error("expected a time bound (a non-negative number) after '<='")
        self.i += 1
        t = float(tok.text)
        if not math.isfinite(t) or 0 < t < sys.float_info.min:
            # past 1.8e308 the number is inf; below 2.2e-308 it is subnormal and rates times
            # it lose all precision: neither is a time a model can be checked for.
            raise self.error(
                f"time bound {tok.text} is not a usable time (expected 0, 'inf' or a number "
                "from 2.2e-308 to 1.8e308)",
                tok,
            )
        return t

    def path(self) -> PathFormula:
        tok = self.tok
        if tok.kind == "ident" and tok.text in ("X", "F", "G"):
            self.i += 1
            t = self.bound()
            operand = self.state()
            if tok.text == "X":
                return CslNext(t, operand)
            if tok.text == "F":
                return CslUntil(t, TrueF(), operand)
            return Globally(t, operand)
        left = self.state()
        if not (self.tok.kind == "ident" and self.tok.text == "U"):
            raise self.error(
                f"expected a path formula (X f, F f, G f or f U g); found "
                f"{self.describe(self.tok)} after the state formula"
            )
        self.i += 1
        t = self.bound()
        right = self.state()
        return CslUntil(t, left, right)


#: Operators nested inside one another at most (README "Limits"): the checker and the
#: solvers walk the formula recursively, and no specification of the seed nests past ~5.
MAX_CSL_DEPTH = 100


def parse_csl(text: str) -> Formula:
    """Parse a CSL formula: a state formula, or Pmax=?/Pmin=?/Smax=?/Smin=? [...] at the top."""
    if not isinstance(text, str) or not text.strip():
        raise CSLError("empty CSL formula")
    if len(text) > MAX_FORMULA_CHARS:
        raise CSLError(
            f"the formula has {len(text)} characters, more than {MAX_FORMULA_CHARS} "
            "(expected a formula, not data)"
        )
    try:
        f = _CslParser(text).parse()
    except RecursionError:
        raise CSLError(f"formula nested more than {MAX_CSL_DEPTH} levels deep") from None
    if _depth(f) > MAX_CSL_DEPTH:
        raise CSLError(
            f"formula nested more than {MAX_CSL_DEPTH} levels deep (operators inside one "
            "another, chains of & and | included)"
        )
    return f


def _depth(f: object) -> int:
    """The height of the formula tree, without recursion (the tree may be very deep)."""
    deepest, stack = 0, [(f, 1)]
    while stack:
        g, d = stack.pop()
        deepest = max(deepest, d)
        for name in ("operand", "left", "right", "path"):
            child = getattr(g, name, None)
            if child is not None:
                stack.append((child, d + 1))
    return deepest


def subformulas(f: object) -> list[object]:
    """All sub-formulas, children before parents (the bottom-up order of the checker)."""
    out: list[object] = []

    def visit(g: object) -> None:
        for name in ("operand", "left", "right", "path"):
            child = getattr(g, name, None)
            if child is not None:
                visit(child)
        out.append(g)

    visit(f)
    return out
