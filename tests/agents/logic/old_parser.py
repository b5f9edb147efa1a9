"""The parser before the fast tokenizer, a test fixture (the reference of test_parser_equivalence).

A verbatim copy of agents/logic/parser.py and of syntax._nary at that commit (with its own
``conj``/``disj`` building through the validating constructors), so the new parser can be
compared with it on random texts. Not used by the package.

Original module docstring:

Parser of scLTL text (our syntax and Spot's where it means the same) into NNF formulas.

Grammar (loosest binding first; see docs/logic.md)::

    formula  := implies
    implies  := or ( ('->' | '<->') implies )?     right-associative
    or       := xor ( ('|' | '||') xor )*          left-associative
    xor      := and ( 'xor' and )*                 left-associative
    and      := until ( ('&' | '&&') until )*      left-associative
    until    := unary ( ('U' | 'M') until )?       right-associative
    unary    := ( '!' | 'X' | 'F' | '<>' ) unary | atom
    atom     := 'true' | 'false' | '1' | '0' | NAME | '"' NAME '"' | '(' formula ')'

``!``, ``->``, ``<->`` and ``xor`` are pushed into the formula (``!(f & g)`` = ``!f | !g``,
``!X f`` = ``X !f``, ``f -> g`` = ``!f | g``, ``f <-> g`` = ``(f & g) | (!f & !g)``), and
``f M g`` is ``g U (f & g)``; a negation that reaches ``F``, ``U`` or ``M`` has no co-safe
normal form and is an error, as is ``G`` (``[]``), ``R`` or ``W`` anywhere. Operators nest
at most :data:`MAX_NESTING` deep (checked while parsing, so deep input is an error, never a
``RecursionError``). Messages quote a window of the text around the column, not all of it.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

from tlswarm.agents.logic.syntax import (
    _KIND_ORDER,
    FALSE,
    NAME_PATTERN,
    RESERVED,
    TRUE,
    And,
    Const,
    Eventually,
    Formula,
    Next,
    NotProp,
    Or,
    Prop,
    Until,
)
from tlswarm.core.errors import TlswarmError

__all__ = ["MAX_EQUIVALENCE_NESTING", "MAX_NESTING", "FormulaError", "parse"]


def _sort_key(f: Formula) -> tuple[int, str, int]:
    # Literals sort by name, positive first, so `a & !b` prints in proposition order.
    if isinstance(f, Prop | NotProp):
        return (1, f.name, isinstance(f, NotProp))
    return (_KIND_ORDER[type(f)], str(f), 0)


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
    return _nary(And, TRUE, FALSE, operands)


def disj(*operands: Formula) -> Formula:
    return _nary(Or, FALSE, TRUE, operands)


#: Deepest nesting of operators and parentheses accepted (``!!!...a``, ``((...))``,
#: ``a U (b U ...)``); ``&`` and ``|`` chains are flat and do not count. Formulas, their
#: printing and the translation recurse about this deep, well inside Python's limit.
MAX_NESTING = 300
#: Characters of formula text read at most (README "Limits"): a task is a line, not data, and
#: this bounds the parser's time (~1 s) before any translation starts.
MAX_FORMULA_CHARS = 100_000
#: Characters of the formula quoted around the column in a message.
WINDOW = 60


def _window(text: str, column: int) -> tuple[str, int]:
    """(the part of ``text`` shown around ``column``, the caret's 0-based offset in it)."""
    shown = text.replace("\t", " ").replace("\n", " ").replace("\r", " ")
    if len(shown) <= WINDOW + 20:
        return shown, column - 1
    start = max(0, min(column - 1 - WINDOW // 2, len(shown) - WINDOW))
    end = min(len(shown), start + WINDOW)
    prefix = "..." if start > 0 else ""
    suffix = "..." if end < len(shown) else ""
    return prefix + shown[start:end] + suffix, len(prefix) + column - 1 - start


def _clip(text: str, limit: int = 40) -> str:
    """A piece of the input short enough to quote in a one-line reason."""
    return text if len(text) <= limit else text[: limit - 3] + "..."


class FormulaError(TlswarmError):
    """A formula that cannot be read: ``column`` (1-based) says where, ``text`` is the input."""

    def __init__(self, reason: str, *, column: int, text: str) -> None:
        self.reason = reason
        self.column = column
        self.text = text
        shown, caret = _window(text, column)
        super().__init__(f"column {column}: {reason}\n  {shown}\n  {' ' * caret}^")


@dataclass(frozen=True)
class _Token:
    kind: str  # "name", "const", an operator ("(", ")", "!", "&", "|", "->", "X", ...), "end"
    text: str
    start: int  # 0-based offset in the input
    end: int


@dataclass(frozen=True)
class _Node:
    """A parse-tree node before negations are pushed inward; spans give error columns."""

    op: str  # "const", "name", "!", "X", "F", "&", "|", "xor", "U", "M", "->", "<->"
    start: int
    end: int
    args: tuple[_Node, ...] = ()
    value: str = ""  # the name, or "true"/"false"
    op_start: int = 0  # offset of the operator token (for binary and prefix operators)


# Spot's spellings with the same meaning, and ours; longest first.
_OPERATORS = (
    ("<->", "<->"),
    ("->", "->"),
    ("<>", "F"),
    ("[]", "G"),
    ("&&", "&"),
    ("||", "|"),
    ("(", "("),
    (")", ")"),
    ("!", "!"),
    ("&", "&"),
    ("|", "|"),
)
_WORDS = {"xor": "xor", "M": "M", "1": "const", "0": "const"}
_UNSUPPORTED = {
    "G": "'G' (always) is not co-safe, so scLTL has no 'G'",
    "R": "'R' (release) is not co-safe, so scLTL has no 'R'",
    "W": "'W' (weak until) is not co-safe, so scLTL has no 'W'",
}
# Binary operators: (binding strength, right-associative); higher binds tighter.
_BINARY = {
    "->": (1, True),
    "<->": (1, True),
    "|": (2, False),
    "xor": (3, False),
    "&": (4, False),
    "U": (5, True),
    "M": (5, True),
}
_PREFIX = ("!", "X", "F")
_EXPECTED = (
    "expected a proposition, 'true', 'false', '!', 'X', 'F', 'U', 'M', '&', '|', 'xor', "
    "'->', '<->' or a parenthesis"
)


def _tokenize(text: str) -> list[_Token]:
    tokens: list[_Token] = []
    i, n = 0, len(text)
    while i < n:
        c = text[i]
        if c.isspace():
            i += 1
            continue
        m = NAME_PATTERN.match(text, i)
        if m or c in "01":
            word = m.group() if m else c
            if word in ("true", "false"):
                kind = "const"
            elif word in _WORDS:
                kind = _WORDS[word]
            elif word in RESERVED:
                kind = word
            else:
                kind = "name"
            value = {"1": "true", "0": "false"}.get(word, word)
            tokens.append(_Token(kind, value, i, i + len(word)))
            i += len(word)
            continue
        if c == '"':
            close = text.find('"', i + 1)
            if close < 0:
                raise FormulaError("this '\"' is never closed", column=i + 1, text=text)
            name = text[i + 1 : close]
            if not NAME_PATTERN.fullmatch(name) or name in RESERVED or name in _WORDS:
                raise FormulaError(
                    f"quoted proposition {_clip(name)!r} is not a tlswarm name "
                    "(expected letters, digits and '_', not starting with a digit, and not "
                    "an operator word)",
                    column=i + 1,
                    text=text,
                )
            tokens.append(_Token("name", name, i, close + 1))
            i = close + 1
            continue
        for spelling, kind in _OPERATORS:
            if text.startswith(spelling, i):
                tokens.append(_Token(kind, spelling, i, i + len(spelling)))
                i += len(spelling)
                break
        else:
            raise FormulaError(f"unknown token {c!r} ({_EXPECTED})", column=i + 1, text=text)
    tokens.append(_Token("end", "", n, n))
    return tokens


def _flat(args: list[_Node], op: str, op_start: int) -> _Node:
    """The n-ary node of a chain ``a op b op c ...`` (value "flat": it may not grow later)."""
    return _Node(op, args[0].start, args[-1].end, tuple(args), "flat", op_start)


class _Parser:
    """Precedence climbing over the token list; builds ``_Node`` trees.

    Recursion happens only where the input nests (prefix operators, parentheses, the right
    operand of a right-associative operator), and :data:`MAX_NESTING` bounds it.
    """

    def __init__(self, text: str) -> None:
        self.text = text
        self.tokens = _tokenize(text)
        self.pos = 0
        self.depth = 0

    def error(self, reason: str, offset: int) -> FormulaError:
        return FormulaError(reason, column=offset + 1, text=self.text)

    @property
    def tok(self) -> _Token:
        return self.tokens[self.pos]

    def advance(self) -> _Token:
        tok = self.tokens[self.pos]
        self.pos += 1
        return tok

    def enter(self, tok: _Token) -> None:
        self.depth += 1
        if self.depth > MAX_NESTING:
            raise self.error(
                f"formula nested more than {MAX_NESTING} levels deep (operators and "
                "parentheses inside one another)",
                tok.start,
            )

    def parse(self) -> _Node:
        if self.tok.kind == "end":
            raise self.error("empty formula (expected a formula such as 'F a')", 0)
        node = self.expression(0)
        tok = self.tok
        if tok.kind == ")":
            raise self.error("unbalanced parentheses: ')' has no matching '('", tok.start)
        if tok.kind != "end":
            raise self.error(
                f"unexpected {_clip(tok.text)!r} after a complete formula (expected an "
                "operator '&', '|', 'U', '->' or the end)",
                tok.start,
            )
        return node

    def expression(self, min_strength: int) -> _Node:
        left = self.unary()
        # The operands of an n-ary & or | chain being read: one flat node for the whole
        # chain, built once at its end (extending a tuple per operand was quadratic).
        chain: list[_Node] = []
        chain_op, chain_at = "", 0
        while True:
            tok = self.tok
            if tok.kind in ("R", "W"):
                raise self.error(_UNSUPPORTED[tok.kind], tok.start)
            spec = _BINARY.get(tok.kind)
            if spec is None or spec[0] < min_strength:
                return _flat(chain, chain_op, chain_at) if chain else left
            strength, right_assoc = spec
            self.advance()
            if right_assoc:
                self.enter(tok)
                right = self.expression(strength)
                self.depth -= 1
            else:
                right = self.expression(strength + 1)
            if chain and tok.kind == chain_op:
                chain.append(right)
                continue
            if chain:
                left, chain = _flat(chain, chain_op, chain_at), []
            if tok.kind in ("&", "|"):
                chain, chain_op, chain_at = [left, right], tok.kind, tok.start
            else:
                left = _Node(tok.kind, left.start, right.end, (left, right), "", tok.start)

    def unary(self) -> _Node:
        tok = self.tok
        if tok.kind in _PREFIX:
            self.advance()
            self.enter(tok)
            if self.tok.kind == "end":
                raise self.error(f"expected a formula after {tok.text!r}", self.tok.start)
            arg = self.unary()
            self.depth -= 1
            return _Node(tok.kind, tok.start, arg.end, (arg,), op_start=tok.start)
        if tok.kind == "G":
            raise self.error(_UNSUPPORTED["G"], tok.start)
        return self.atom()

    def atom(self) -> _Node:
        tok = self.tok
        if tok.kind in ("name", "const"):
            self.advance()
            return _Node(tok.kind, tok.start, tok.end, value=tok.text)
        if tok.kind == "(":
            self.advance()
            self.enter(tok)
            if self.tok.kind == ")":
                raise self.error("expected a formula inside '()'", self.tok.start)
            inner = self.expression(0)
            if self.tok.kind != ")":
                if self.tok.kind == "end":
                    raise self.error("unbalanced parentheses: this '(' is never closed", tok.start)
                raise self.error(
                    f"expected ')' to close the '(' at column {tok.start + 1}, "
                    f"found {_clip(self.tok.text)!r}",
                    self.tok.start,
                )
            close = self.advance()
            self.depth -= 1
            # Keep the parentheses in the span so messages quote what the user wrote; a
            # parenthesised chain is closed (a & (b & c) is not extended in place).
            return (
                _Node(inner.op, tok.start, close.end, inner.args, "", inner.op_start)
                if (inner.op in ("&", "|"))
                else _Node(inner.op, tok.start, close.end, inner.args, inner.value, inner.op_start)
            )
        raise self.missing_operand(tok)

    def missing_operand(self, tok: _Token) -> FormulaError:
        prev = self.tokens[self.pos - 1] if self.pos > 0 else None
        after = f" after {prev.text!r}" if prev is not None else ""
        if tok.kind == "end":
            return self.error(f"expected a formula{after}", tok.start)
        if tok.kind in ("R", "W"):
            return self.error(_UNSUPPORTED[tok.kind], tok.start)
        return self.error(f"expected a formula{after}, found {_clip(tok.text)!r}", tok.start)


def _nnf(node: _Node, negation: _Node | None, text: str) -> Formula:
    """The negation normal form of ``node``; ``negation`` is the enclosing active negation."""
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
    if op in ("<->", "xor"):
        left, right = node.args
        # f <-> g = (f & g) | (!f & !g); f xor g = !(f <-> g) = (f & !g) | (!f & g).
        same = (op == "<->") != negated
        f, g = _nnf(left, None, text), _nnf(right, None, text)
        nf, ng = _nnf(left, node, text), _nnf(right, node, text)
        return disj(conj(f, g), conj(nf, ng)) if same else disj(conj(f, ng), conj(nf, g))
    if negated:
        assert negation is not None
        sub = _clip(text[node.start : node.end].strip())
        if negation.op == "->":
            where = f"on the left of '->' at column {negation.op_start + 1} (f -> g means !f | g)"
        elif negation.op in ("<->", "xor"):
            where = (
                f"beside {negation.op!r} at column {negation.op_start + 1} (both sides are "
                "also read negated)"
            )
        else:
            where = f"under the negation at column {negation.op_start + 1}"
        raise FormulaError(
            f"{sub!r} is not co-safe {where}: !(F f), !(f U g) and !(f M g) have no co-safe "
            "negation normal form",
            column=node.start + 1,
            text=text,
        )
    if op == "F":
        return Eventually(arg=_nnf(node.args[0], None, text))
    if op == "U":
        return Until(left=_nnf(node.args[0], None, text), right=_nnf(node.args[1], None, text))
    if op == "M":  # f M g = g U (f & g)
        f, g = _nnf(node.args[0], None, text), _nnf(node.args[1], None, text)
        return Until(left=g, right=conj(f, g))
    raise AssertionError(f"unknown node {op}")  # pragma: no cover


def parse(text: str) -> Formula:
    """Read an scLTL formula; raise :class:`FormulaError` (column + caret) on bad input."""
    if not isinstance(text, str):
        raise TypeError(f"parse() needs a str, got {type(text).__name__}")
    if len(text) > MAX_FORMULA_CHARS:
        raise FormulaError(
            f"the formula has {len(text)} characters, more than {MAX_FORMULA_CHARS} "
            "(expected a formula, not data)",
            column=MAX_FORMULA_CHARS + 1,
            text=text,
        )
    try:
        tree = _Parser(text).parse()
        _check_equivalences(tree, text)
        return _nnf(tree, None, text)
    except RecursionError:
        # A backstop: MAX_NESTING keeps every formula we know of well inside the limit.
        raise FormulaError(
            f"formula nested too deeply (at most {MAX_NESTING} levels)", column=1, text=text
        ) from None


#: ``f <-> g`` and ``f xor g`` write each side twice in negation normal form; this many of
#: them inside one another already make a formula 2**12 times its text.
MAX_EQUIVALENCE_NESTING = 12


def _check_equivalences(tree: _Node, text: str) -> None:
    """Refuse more than MAX_EQUIVALENCE_NESTING ``<->``/``xor`` inside one another."""
    stack = [(tree, 0)]
    while stack:
        node, count = stack.pop()
        if node.op in ("<->", "xor"):
            count += 1
            if count > MAX_EQUIVALENCE_NESTING:
                raise FormulaError(
                    f"more than {MAX_EQUIVALENCE_NESTING} '<->'/'xor' inside one another "
                    "(each doubles the formula in negation normal form)",
                    column=node.op_start + 1,
                    text=text,
                )
        stack.extend((a, count) for a in node.args)
