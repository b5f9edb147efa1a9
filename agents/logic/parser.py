"""Parser of scLTL text into negation-normal-form formulas, with column-exact errors.

Grammar (loosest binding first; see docs/logic.md)::

    formula  := implies
    implies  := or ( '->' implies )?          right-associative
    or       := and ( '|' and )*               left-associative
    and      := until ( '&' until )*           left-associative
    until    := unary ( 'U' until )?           right-associative
    unary    := ( '!' | 'X' | 'F' ) unary | atom
    atom     := 'true' | 'false' | NAME | '(' formula ')'

``!`` and ``->`` are pushed into the formula (``!(f & g)`` = ``!f | !g``, ``!X f`` = ``X !f``,
``f -> g`` = ``!f | g``); a negation that reaches ``F`` or ``U`` has no co-safe normal form
and is an error, as is ``G``, ``R`` or ``W`` anywhere.
"""

from __future__ import annotations

from dataclasses import dataclass

from tlswarm.agents.logic.syntax import (
    FALSE,
    NAME_PATTERN,
    RESERVED,
    TRUE,
    Eventually,
    Formula,
    Next,
    NotProp,
    Prop,
    Until,
    conj,
    disj,
)
from tlswarm.core.errors import TlswarmError

__all__ = ["FormulaError", "parse"]


class FormulaError(TlswarmError):
    """A formula that cannot be read: ``column`` (1-based) says where, ``text`` is the input."""

    def __init__(self, reason: str, *, column: int, text: str) -> None:
        self.reason = reason
        self.column = column
        self.text = text
        shown = text.replace("\t", " ").replace("\n", " ")
        super().__init__(f"column {column}: {reason}\n  {shown}\n  {' ' * (column - 1)}^")


@dataclass(frozen=True)
class _Token:
    kind: str  # "name", "const", an operator text ("(", ")", "!", "&", "|", "->", "X", ...), "end"
    text: str
    start: int  # 0-based offset in the input


@dataclass(frozen=True)
class _Node:
    """A parse-tree node before negations are pushed inward; spans give error columns."""

    op: str  # "const", "name", "!", "X", "F", "&", "|", "U", "->"
    start: int
    end: int
    args: tuple[_Node, ...] = ()
    value: str = ""  # the name, or "true"/"false"
    op_start: int = 0  # offset of the operator token (for binary and prefix operators)


_OPERATORS = ("->", "(", ")", "!", "&", "|")
_UNSUPPORTED = {
    "G": "'G' (always) is not co-safe, so scLTL has no 'G'",
    "R": "'R' (release) is not co-safe, so scLTL has no 'R'",
    "W": "'W' (weak until) is not co-safe, so scLTL has no 'W'",
}


def _tokenize(text: str) -> list[_Token]:
    tokens: list[_Token] = []
    i, n = 0, len(text)
    while i < n:
        c = text[i]
        if c.isspace():
            i += 1
            continue
        m = NAME_PATTERN.match(text, i)
        if m:
            word = m.group()
            if word in ("true", "false"):
                kind = "const"
            elif word in RESERVED:
                kind = word
            else:
                kind = "name"
            tokens.append(_Token(kind, word, i))
            i = m.end()
            continue
        for op in _OPERATORS:
            if text.startswith(op, i):
                tokens.append(_Token(op, op, i))
                i += len(op)
                break
        else:
            raise FormulaError(
                f"unknown token {c!r} (expected a proposition, 'true', 'false', '!', 'X', 'F', "
                f"'U', '&', '|', '->' or a parenthesis)",
                column=i + 1,
                text=text,
            )
    tokens.append(_Token("end", "", n))
    return tokens


class _Parser:
    """Recursive descent over the token list; builds ``_Node`` trees."""

    def __init__(self, text: str) -> None:
        self.text = text
        self.tokens = _tokenize(text)
        self.pos = 0

    def error(self, reason: str, offset: int) -> FormulaError:
        return FormulaError(reason, column=offset + 1, text=self.text)

    @property
    def tok(self) -> _Token:
        return self.tokens[self.pos]

    def advance(self) -> _Token:
        tok = self.tokens[self.pos]
        self.pos += 1
        return tok

    def parse(self) -> _Node:
        if self.tok.kind == "end":
            raise self.error("empty formula (expected a formula such as 'F a')", 0)
        node = self.implies()
        tok = self.tok
        if tok.kind == ")":
            raise self.error("unbalanced parentheses: ')' has no matching '('", tok.start)
        if tok.kind != "end":
            raise self.error(
                f"unexpected {tok.text!r} after a complete formula (expected an operator "
                "'&', '|', 'U', '->' or the end)",
                tok.start,
            )
        return node

    def binary(self, op: str, left: _Node, op_tok: _Token, right: _Node) -> _Node:
        return _Node(op, left.start, right.end, (left, right), op_start=op_tok.start)

    def implies(self) -> _Node:
        left = self.disjunction()
        if self.tok.kind == "->":
            op_tok = self.advance()
            right = self.implies()
            return self.binary("->", left, op_tok, right)
        return left

    def disjunction(self) -> _Node:
        node = self.conjunction()
        while self.tok.kind == "|":
            op_tok = self.advance()
            node = self.binary("|", node, op_tok, self.conjunction())
        return node

    def conjunction(self) -> _Node:
        node = self.until()
        while self.tok.kind == "&":
            op_tok = self.advance()
            node = self.binary("&", node, op_tok, self.until())
        return node

    def until(self) -> _Node:
        left = self.unary()
        if self.tok.kind == "U":
            op_tok = self.advance()
            return self.binary("U", left, op_tok, self.until())
        if self.tok.kind in ("R", "W"):
            raise self.error(_UNSUPPORTED[self.tok.kind], self.tok.start)
        return left

    def unary(self) -> _Node:
        tok = self.tok
        if tok.kind in ("!", "X", "F"):
            self.advance()
            arg = self.unary()
            return _Node(tok.kind, tok.start, arg.end, (arg,), op_start=tok.start)
        if tok.kind == "G":
            raise self.error(_UNSUPPORTED["G"], tok.start)
        return self.atom()

    def atom(self) -> _Node:
        tok = self.tok
        if tok.kind == "name":
            self.advance()
            return _Node("name", tok.start, tok.start + len(tok.text), value=tok.text)
        if tok.kind == "const":
            self.advance()
            return _Node("const", tok.start, tok.start + len(tok.text), value=tok.text)
        if tok.kind == "(":
            self.advance()
            if self.tok.kind == ")":
                raise self.error("expected a formula inside '()'", self.tok.start)
            inner = self.implies()
            if self.tok.kind != ")":
                if self.tok.kind == "end":
                    raise self.error("unbalanced parentheses: this '(' is never closed", tok.start)
                raise self.error(
                    f"expected ')' to close the '(' at column {tok.start + 1}, "
                    f"found {self.tok.text!r}",
                    self.tok.start,
                )
            close = self.advance()
            # Keep the parentheses in the span so messages quote what the user wrote.
            return _Node(
                inner.op,
                tok.start,
                close.start + 1,
                inner.args,
                inner.value,
                inner.op_start,
            )
        raise self.missing_operand(tok)

    def missing_operand(self, tok: _Token) -> FormulaError:
        prev = self.tokens[self.pos - 1] if self.pos > 0 else None
        after = f" after {prev.text!r}" if prev is not None else ""
        if tok.kind == "end":
            return self.error(f"expected a formula{after}", tok.start)
        if tok.kind in ("R", "W"):
            return self.error(_UNSUPPORTED[tok.kind], tok.start)
        return self.error(f"expected a formula{after}, found {tok.text!r}", tok.start)


def _nnf(node: _Node, negation: _Node | None, text: str) -> Formula:
    """The negation normal form of ``node``; ``negation`` is the enclosing active ``!``/``->``."""
    op = node.op
    negated = negation is not None
    if op == "const":
        return TRUE if (node.value == "true") != negated else FALSE
    if op == "name":
        return NotProp(name=node.value) if negated else Prop(name=node.value)
    if op == "!":
        return _nnf(node.args[0], None if negated else node, text)
    if op == "X":
        # X is self-dual on infinite words: !X f = X !f.
        return Next(arg=_nnf(node.args[0], negation, text))
    if op in ("&", "|"):
        parts = [_nnf(a, negation, text) for a in node.args]
        return conj(*parts) if (op == "&") != negated else disj(*parts)
    if op == "->":
        left, right = node.args
        if negated:  # !(f -> g) = f & !g
            return conj(_nnf(left, None, text), _nnf(right, negation, text))
        return disj(_nnf(left, node, text), _nnf(right, None, text))
    if negated:
        assert negation is not None
        sub = text[node.start : node.end].strip()
        if negation.op == "->":
            where = f"on the left of '->' at column {negation.op_start + 1} (f -> g means !f | g)"
        else:
            where = f"under the negation at column {negation.op_start + 1}"
        raise FormulaError(
            f"{sub!r} is not co-safe {where}: !(F f) and !(f U g) have no co-safe "
            "negation normal form",
            column=node.start + 1,
            text=text,
        )
    if op == "F":
        return Eventually(arg=_nnf(node.args[0], None, text))
    if op == "U":
        return Until(left=_nnf(node.args[0], None, text), right=_nnf(node.args[1], None, text))
    raise AssertionError(f"unknown node {op}")  # pragma: no cover


def parse(text: str) -> Formula:
    """Read an scLTL formula; raise :class:`FormulaError` (column + caret) on bad input."""
    if not isinstance(text, str):
        raise TypeError(f"parse() needs a str, got {type(text).__name__}")
    try:
        return _nnf(_Parser(text).parse(), None, text)
    except RecursionError:
        raise FormulaError("formula nested too deeply", column=1, text=text) from None
