"""Parser of scLTL text (our syntax and Spot's where it means the same) into NNF formulas.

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

import re
from typing import Any

from tlswarm.agents.logic.limits import MAX_FORMULA_CHARS
from tlswarm.agents.logic.syntax import (
    FALSE,
    NAME_PATTERN,
    RESERVED,
    TRUE,
    Eventually,
    Formula,
    Next,
    conj,
    disj,
    unchecked_literal,
    unchecked_unary,
    unchecked_until,
)
from tlswarm.core.errors import TlswarmError

__all__ = ["MAX_EQUIVALENCE_NESTING", "MAX_FORMULA_CHARS", "MAX_NESTING", "FormulaError", "parse"]

#: Deepest nesting of operators and parentheses accepted (``!!!...a``, ``((...))``,
#: ``a U (b U ...)``); ``&`` and ``|`` chains are flat and do not count. Formulas, their
#: printing and the translation recurse about this deep, well inside Python's limit.
MAX_NESTING = 300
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


# Parse-tree nodes are plain tuples (built by the thousand; a dataclass costs more than the
# work): (op, start, end, args, value, op_start), before negations are pushed inward.
#   op: "const", "name", "!", "X", "F", "&", "|", "xor", "U", "M", "->", "<->"
#   start, end: 0-based span in the text (error columns); args: child nodes;
#   value: the name, or "true"/"false"; op_start: offset of the operator token.
_Node = tuple[str, int, int, tuple[Any, ...], str, int]
# Tokens are tuples too: (kind, text, start, end); kind is "name", "const", an operator
# ("(", ")", "!", "&", "|", "->", "X", ...) or "end".
_Token = tuple[str, str, int, int]

# Spot's spellings with the same meaning, and ours.
_OPERATORS = {
    "<->": "<->",
    "->": "->",
    "<>": "F",
    "[]": "G",
    "&&": "&",
    "||": "|",
    "(": "(",
    ")": ")",
    "!": "!",
    "&": "&",
    "|": "|",
}
_WORDS = {"xor": "xor", "M": "M", "1": "const", "0": "const"}
# The kind of every word token that is not a proposition name.
_WORD_KIND = {
    "true": "const",
    "false": "const",
    **_WORDS,
    **{w: w for w in RESERVED if w not in ("true", "false", *_WORDS)},
}
_CONST_TEXT = {"1": "true", "0": "false"}
# One pattern for every token with the whitespace before it, tried left to right at each
# offset (longest operators first): a word (a name, a keyword, or the digit 1 or 0), a
# quoted name, an operator, or any other character but whitespace (an error). ``\s`` is
# ``str.isspace``. Only whitespace at the very end is in no match.
_TOKEN = re.compile(
    r'(\s*)(?:([A-Za-z_][A-Za-z0-9_]*|[01])|("[^"]*")|(<->|->|<>|\[\]|&&|\|\||[()!&|])|(\S))'
)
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
    """The tokens of ``text`` and a last ``end`` token; the first bad one raises."""
    tokens: list[_Token] = []
    append = tokens.append
    word_kind = _WORD_KIND.get
    const_text = _CONST_TEXT.get
    pos = 0
    # The matches tile the text but for trailing whitespace, so each token starts where the
    # previous match ended plus the whitespace before it.
    for space, word, quoted, op, other in _TOKEN.findall(text):
        pos += len(space)
        if word:
            end = pos + len(word)
            append((word_kind(word, "name"), const_text(word, word), pos, end))
            pos = end
        elif op:
            end = pos + len(op)
            append((_OPERATORS[op], op, pos, end))
            pos = end
        elif quoted:
            name = quoted[1:-1]
            if not NAME_PATTERN.fullmatch(name) or name in RESERVED or name in _WORDS:
                raise FormulaError(
                    f"quoted proposition {_clip(name)!r} is not a tlswarm name "
                    "(expected letters, digits and '_', not starting with a digit, and not "
                    "an operator word)",
                    column=pos + 1,
                    text=text,
                )
            end = pos + len(quoted)
            append(("name", name, pos, end))
            pos = end
        elif other == '"':
            raise FormulaError("this '\"' is never closed", column=pos + 1, text=text)
        else:
            raise FormulaError(f"unknown token {other!r} ({_EXPECTED})", column=pos + 1, text=text)
    n = len(text)
    if pos != n and not text[pos:].isspace():  # pragma: no cover - the pattern tiles the text
        raise AssertionError(f"tokenizer stopped at offset {pos}")
    append(("end", "", n, n))
    return tokens


def _flat(args: list[_Node], op: str, op_start: int) -> _Node:
    """The n-ary node of a chain ``a op b op c ...`` (value "flat": it may not grow later)."""
    return (op, args[0][1], args[-1][2], tuple(args), "flat", op_start)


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

    def enter(self, tok: _Token) -> None:
        self.depth += 1
        if self.depth > MAX_NESTING:
            raise self.error(
                f"formula nested more than {MAX_NESTING} levels deep (operators and "
                "parentheses inside one another)",
                tok[2],
            )

    def parse(self) -> _Node:
        if self.tokens[self.pos][0] == "end":
            raise self.error("empty formula (expected a formula such as 'F a')", 0)
        node = self.expression(0)
        kind, text, start, _ = self.tokens[self.pos]
        if kind == ")":
            raise self.error("unbalanced parentheses: ')' has no matching '('", start)
        if kind != "end":
            raise self.error(
                f"unexpected {_clip(text)!r} after a complete formula (expected an "
                "operator '&', '|', 'U', '->' or the end)",
                start,
            )
        return node

    def expression(self, min_strength: int) -> _Node:
        left = self.unary()
        # The operands of an n-ary & or | chain being read: one flat node for the whole
        # chain, built once at its end (extending a tuple per operand was quadratic).
        chain: list[_Node] = []
        chain_op, chain_at = "", 0
        tokens = self.tokens
        while True:
            tok = tokens[self.pos]
            kind = tok[0]
            if kind == "R" or kind == "W":
                raise self.error(_UNSUPPORTED[kind], tok[2])
            spec = _BINARY.get(kind)
            if spec is None or spec[0] < min_strength:
                return _flat(chain, chain_op, chain_at) if chain else left
            strength, right_assoc = spec
            self.pos += 1
            if right_assoc:
                self.enter(tok)
                right = self.expression(strength)
                self.depth -= 1
            else:
                right = self.expression(strength + 1)
            if chain and kind == chain_op:
                chain.append(right)
                continue
            if chain:
                left, chain = _flat(chain, chain_op, chain_at), []
            if kind == "&" or kind == "|":
                chain, chain_op, chain_at = [left, right], kind, tok[2]
            else:
                left = (kind, left[1], right[2], (left, right), "", tok[2])

    def unary(self) -> _Node:
        tok = self.tokens[self.pos]
        kind = tok[0]
        if kind in _PREFIX:
            self.pos += 1
            self.enter(tok)
            following = self.tokens[self.pos]
            if following[0] == "end":
                raise self.error(f"expected a formula after {tok[1]!r}", following[2])
            arg = self.unary()
            self.depth -= 1
            return (kind, tok[2], arg[2], (arg,), "", tok[2])
        if kind == "G":
            raise self.error(_UNSUPPORTED["G"], tok[2])
        return self.atom()

    def atom(self) -> _Node:
        tok = self.tokens[self.pos]
        kind = tok[0]
        if kind == "name" or kind == "const":
            self.pos += 1
            return (kind, tok[2], tok[3], (), tok[1], 0)
        if kind == "(":
            self.pos += 1
            self.enter(tok)
            if self.tokens[self.pos][0] == ")":
                raise self.error("expected a formula inside '()'", self.tokens[self.pos][2])
            inner = self.expression(0)
            close = self.tokens[self.pos]
            if close[0] != ")":
                if close[0] == "end":
                    raise self.error("unbalanced parentheses: this '(' is never closed", tok[2])
                raise self.error(
                    f"expected ')' to close the '(' at column {tok[2] + 1}, "
                    f"found {_clip(close[1])!r}",
                    close[2],
                )
            self.pos += 1
            self.depth -= 1
            # Keep the parentheses in the span so messages quote what the user wrote; a
            # parenthesised chain is closed (a & (b & c) is not extended in place).
            op = inner[0]
            value = "" if op == "&" or op == "|" else inner[4]
            return (op, tok[2], close[3], inner[3], value, inner[5])
        raise self.missing_operand(tok)

    def missing_operand(self, tok: _Token) -> FormulaError:
        prev = self.tokens[self.pos - 1] if self.pos > 0 else None
        after = f" after {prev[1]!r}" if prev is not None else ""
        kind = tok[0]
        if kind == "end":
            return self.error(f"expected a formula{after}", tok[2])
        if kind in ("R", "W"):
            return self.error(_UNSUPPORTED[kind], tok[2])
        return self.error(f"expected a formula{after}, found {_clip(tok[1])!r}", tok[2])


def _nnf(node: _Node, negation: _Node | None, text: str) -> Formula:
    """The negation normal form of ``node``; ``negation`` is the enclosing active negation."""
    op = node[0]
    if op == "name":
        return unchecked_literal(node[4], negation is not None)
    negated = negation is not None
    if op == "&" or op == "|":
        parts = [_nnf(a, negation, text) for a in node[3]]
        return conj(*parts) if (op == "&") != negated else disj(*parts)
    if op == "const":
        return TRUE if (node[4] == "true") != negated else FALSE
    if op == "!":
        return _nnf(node[3][0], None if negated else node, text)
    if op == "X":
        # X is self-dual on infinite words: !X f = X !f.
        return unchecked_unary(Next, _nnf(node[3][0], negation, text))
    if op == "->":
        left, right = node[3]
        if negated:  # !(f -> g) = f & !g
            return conj(_nnf(left, None, text), _nnf(right, negation, text))
        return disj(_nnf(left, node, text), _nnf(right, None, text))
    if op == "<->" or op == "xor":
        left, right = node[3]
        # f <-> g = (f & g) | (!f & !g); f xor g = !(f <-> g) = (f & !g) | (!f & g).
        same = (op == "<->") != negated
        f, g = _nnf(left, None, text), _nnf(right, None, text)
        nf, ng = _nnf(left, node, text), _nnf(right, node, text)
        return disj(conj(f, g), conj(nf, ng)) if same else disj(conj(f, ng), conj(nf, g))
    if negation is not None:
        sub = _clip(text[node[1] : node[2]].strip())
        nop, at = negation[0], negation[5] + 1
        if nop == "->":
            where = f"on the left of '->' at column {at} (f -> g means !f | g)"
        elif nop in ("<->", "xor"):
            where = f"beside {nop!r} at column {at} (both sides are also read negated)"
        else:
            where = f"under the negation at column {at}"
        raise FormulaError(
            f"{sub!r} is not co-safe {where}: !(F f), !(f U g) and !(f M g) have no co-safe "
            "negation normal form",
            column=node[1] + 1,
            text=text,
        )
    if op == "F":
        return unchecked_unary(Eventually, _nnf(node[3][0], None, text))
    if op == "U":
        left, right = node[3]
        return unchecked_until(_nnf(left, None, text), _nnf(right, None, text))
    if op == "M":  # f M g = g U (f & g)
        f, g = _nnf(node[3][0], None, text), _nnf(node[3][1], None, text)
        return unchecked_until(g, conj(f, g))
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
        parser = _Parser(text)
        tree = parser.parse()
        if "<->" in text or "xor" in text:  # else there is no such operator to count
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
        if node[0] in ("<->", "xor"):
            count += 1
            if count > MAX_EQUIVALENCE_NESTING:
                raise FormulaError(
                    f"more than {MAX_EQUIVALENCE_NESTING} '<->'/'xor' inside one another "
                    "(each doubles the formula in negation normal form)",
                    column=node[5] + 1,
                    text=text,
                )
        stack.extend((a, count) for a in node[3])
