"""Reference semantics of scLTL, written from the definitions and sharing no code with the DFA.

* :func:`informative` -- strong (informative) semantics on a finite word: a proposition needs
  a position, ``X f`` needs a next position, ``f U g`` / ``F g`` need the witness for ``g``
  inside the word (position ``len(word)`` counts only for formulas true there, like ``true``).
  An informative prefix is a good prefix (every infinite extension satisfies the formula).
* :func:`holds_lasso` -- the exact LTL semantics on an ultimately periodic infinite word
  ``prefix · loop^ω`` (least fixpoints for ``U`` and ``F`` around the loop).
"""

from __future__ import annotations

from collections.abc import Sequence

from tlswarm.agents.logic.syntax import (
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

Word = Sequence[frozenset[str]]


def informative(f: Formula, word: Word) -> bool:
    """Does the finite ``word`` witness ``f`` (strong semantics, from position 0)?"""
    n = len(word)
    memo: dict[tuple[int, int], bool] = {}

    def at(g: Formula, i: int) -> bool:
        key = (id(g), i)
        if key in memo:
            return memo[key]
        if isinstance(g, Const):
            r = g.value
        elif isinstance(g, Prop):
            r = i < n and g.name in word[i]
        elif isinstance(g, NotProp):
            r = i < n and g.name not in word[i]
        elif isinstance(g, And):
            r = all(at(a, i) for a in g.args)
        elif isinstance(g, Or):
            r = any(at(a, i) for a in g.args)
        elif isinstance(g, Next):
            r = i < n and at(g.arg, i + 1)
        elif isinstance(g, Eventually):
            r = any(at(g.arg, j) for j in range(i, n + 1))
        elif isinstance(g, Until):
            r = False
            for j in range(i, n + 1):
                if at(g.right, j):
                    r = True
                    break
                if j == n or not at(g.left, j):
                    break
        else:  # pragma: no cover
            raise TypeError(g)
        memo[key] = r
        return r

    return at(f, 0)


def holds_lasso(f: Formula, prefix: Word, loop: Word) -> bool:
    """Does the infinite word ``prefix · loop · loop · ...`` satisfy ``f``? (``loop`` non-empty)"""
    if not loop:
        raise ValueError("the loop of a lasso must be non-empty")
    word = list(prefix) + list(loop)
    n, start = len(word), len(prefix)

    def succ(i: int) -> int:
        return i + 1 if i + 1 < n else start

    memo: dict[int, list[bool]] = {}

    def table(g: Formula) -> list[bool]:
        key = id(g)
        if key in memo:
            return memo[key]
        if isinstance(g, Const):
            t = [g.value] * n
        elif isinstance(g, Prop):
            t = [g.name in word[i] for i in range(n)]
        elif isinstance(g, NotProp):
            t = [g.name not in word[i] for i in range(n)]
        elif isinstance(g, And):
            parts = [table(a) for a in g.args]
            t = [all(p[i] for p in parts) for i in range(n)]
        elif isinstance(g, Or):
            parts = [table(a) for a in g.args]
            t = [any(p[i] for p in parts) for i in range(n)]
        elif isinstance(g, Next):
            a = table(g.arg)
            t = [a[succ(i)] for i in range(n)]
        else:
            if isinstance(g, Eventually):
                left, right = [True] * n, table(g.arg)
            elif isinstance(g, Until):
                left, right = table(g.left), table(g.right)
            else:  # pragma: no cover
                raise TypeError(g)
            # Least fixpoint of t = right | (left & t∘succ): iterate from all-false.
            t = [False] * n
            changed = True
            while changed:
                changed = False
                for i in reversed(range(n)):
                    v = right[i] or (left[i] and t[succ(i)])
                    if v != t[i]:
                        t[i] = v
                        changed = True
        memo[key] = t
        return t

    return table(f)[0]
