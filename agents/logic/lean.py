"""The translation's fast path for small automata: explicit letters, plain ints, no numpy.

:func:`~agents.logic.translate.to_dfa_tables` finishes an automaton of at most
``_SMALL_CELLS`` explicit cells (states x 2**k letters) in plain Python anyway; this module
also *explores* such automata in plain Python, because at 2 to 100 states numpy's per-call
overhead and the symbolic tables cost more than the work itself (issue 19 part 3). The method
is the translator's (formula progression over a canonical DNF of atoms, the same implication
rules, the same absorption), with cheaper data: a term is an ``int`` bitmask over atom ids, a
residual a frozenset of such ints, each state's successor a list over all 2**k letters, and
the implications between atoms are kept as bitmasks, asked lazily pair by pair.

The result is the same minimal DFA, numbered the same way (the minimal automaton of a
language, numbered breadth-first, is unique). When the automaton turns out larger than the
small-path budget, :func:`lean_rows` gives up early (``None``) and the caller runs the
symbolic translator, whose local tables it then returns. Everything is per call: no cache
outlives one translation.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import NoReturn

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

__all__ = ["lean_rows"]


TRUE_ID = 0  # interned ids of the two constant residuals, as in the symbolic translator
FALSE_ID = 1
_SHIFT = 32  # pair keys of the operation caches: (smaller id << _SHIFT) | larger id
Cube = tuple[int, int, int]  # (positive literal bits, negative literal bits, next residual)
#: The translator's implication test between formulas, with its memo (translate._implies).
Implies = Callable[[Formula, Formula, dict[tuple[Formula, Formula], bool]], bool]


def _bits(mask: int) -> list[int]:
    """The positions of the set bits of ``mask``, increasing."""
    out = []
    while mask:
        low = mask & -mask
        out.append(low.bit_length() - 1)
        mask ^= low
    return out


class _Lean:
    """One small translation: atoms, residuals and their operations, all per call."""

    def __init__(self, props: tuple[str, ...], implies: Implies) -> None:
        self.bit = {p: 1 << i for i, p in enumerate(props)}
        self.letters = 1 << len(props)
        self.implies_formulas = implies  # translate._implies (sound, syntactic)
        self.implies_memo: dict[tuple[Formula, Formula], bool] = {}
        self.implies_ids: dict[tuple[int, int], bool] = {}  # by id() of the two formulas
        self.atom_id: dict[Formula, int] = {}
        self.atoms: list[Formula] = []
        self.atom_pos: list[int] = []  # literal bit when the atom is a proposition
        self.atom_neg: list[int] = []  # literal bit when the atom is a negated proposition
        self.literals = 0  # bitmask of the atoms that are literals
        # implied_by[b]: atoms known to imply atom b (b itself included), among checked[b].
        self.implied_by: list[int] = []
        self.checked: list[int] = []
        self.atom_rows: list[list[int] | None] = []
        self.dnf_id: dict[frozenset[int], int] = {}
        self.dnfs: list[frozenset[int]] = []
        self.intern(frozenset({0}))  # TRUE_ID: the one empty term
        self.intern(frozenset())  # FALSE_ID: no term
        self.and_cache: dict[int, int] = {}
        self.or_cache: dict[int, int] = {}
        self.consistent_cache: dict[int, bool] = {}
        self.reduced: dict[int, int] = {}
        self.formula_cache: dict[Formula, int] = {}
        self.expansions: dict[Formula, frozenset[Cube]] = {}
        self.term_rows: dict[int, list[int]] = {}

    # -- residuals ---------------------------------------------------------------------
    def intern(self, d: frozenset[int]) -> int:
        i = self.dnf_id.get(d)
        if i is None:
            i = len(self.dnfs)
            self.dnf_id[d] = i
            self.dnfs.append(d)
        return i

    def atom(self, f: Formula) -> int:
        i = self.atom_id.get(f)
        if i is None:
            i = len(self.atoms)
            self.atom_id[f] = i
            self.atoms.append(f)
            pos = self.bit[f.name] if isinstance(f, Prop) else 0
            neg = self.bit[f.name] if isinstance(f, NotProp) else 0
            self.atom_pos.append(pos)
            self.atom_neg.append(neg)
            if pos or neg:
                self.literals |= 1 << i
            self.implied_by.append(1 << i)
            self.checked.append(1 << i)
            self.atom_rows.append(None)
        return i

    def implying(self, b: int, among: int) -> int:
        """The atoms of the mask ``among`` that imply atom ``b`` (asked once per pair)."""
        need = among & ~self.checked[b]
        if need:
            found = self.implied_by[b]
            target = self.atoms[b]
            atoms = self.atoms
            while need:
                low = need & -need
                need ^= low
                if self.implies_top(atoms[low.bit_length() - 1], target):
                    found |= low
            self.implied_by[b] = found
            self.checked[b] |= among
        return self.implied_by[b] & among

    def implies_top(self, x: Formula, y: Formula) -> bool:
        """``translate._implies(x, y)``, by recursion over formulas known by identity (the
        atoms' sub-formulas live as long as the translation); a formula nested too deep for
        recursion is asked of the translator's explicit-stack version instead."""
        try:
            return self.implies_rec(x, y)
        except RecursionError:
            return self.implies_formulas(x, y, self.implies_memo)

    def implies_rec(self, x: Formula, y: Formula) -> bool:
        key = (id(x), id(y))
        r = self.implies_ids.get(key)
        if r is None:
            r = self.implies_ids[key] = self.rules(x, y)
        return r

    def rules(self, x: Formula, y: Formula) -> bool:
        """The rules of ``translate._implies_rules``, in the same order."""
        imp = self.implies_rec
        if isinstance(x, Const) and not x.value:
            return True
        if isinstance(y, Const):
            return y.value
        if isinstance(x, Const):
            return False
        if x is y or (hash(x) == hash(y) and x == y):
            return True
        if isinstance(x, Or):
            return all(imp(a, y) for a in x.args)
        if isinstance(y, And):
            return all(imp(x, b) for b in y.args)
        if isinstance(x, And) and any(imp(a, y) for a in x.args):
            return True
        if isinstance(y, Or):
            return any(imp(x, b) for b in y.args)
        if isinstance(y, Eventually):
            if imp(x, y.arg):
                return True
            if isinstance(x, Eventually):
                return imp(x.arg, y.arg) or imp(x.arg, y)
            if isinstance(x, Until):
                return imp(x.right, y.arg) or imp(x.right, y)
            return False
        if isinstance(y, Until):
            if imp(x, y.right):
                return True
            if isinstance(x, Until):
                return imp(x.left, y.left) and imp(x.right, y.right)
            return False
        if isinstance(y, Next):
            return isinstance(x, Next) and imp(x.arg, y.arg)
        return False

    def consistent(self, term: int) -> bool:
        lits = term & self.literals
        if not lits & (lits - 1):  # at most one literal
            return True
        r = self.consistent_cache.get(term)
        if r is None:
            pos = neg = 0
            for a in _bits(lits):
                pos |= self.atom_pos[a]
                neg |= self.atom_neg[a]
            r = self.consistent_cache[term] = not pos & neg
        return r

    def covers(self, t: int, k: int) -> bool:
        """Whether term ``t`` implies term ``k``: every atom of ``k`` follows from one of ``t``."""
        rest = k & ~t
        while rest:
            low = rest & -rest
            rest ^= low
            if not self.implying(low.bit_length() - 1, t):
                return False
        return True

    def reduce_term(self, term: int) -> int:
        """Drop atoms implied by another atom of the term; of equivalent atoms keep the first."""
        if not term & (term - 1):
            return term
        r = self.reduced.get(term)
        if r is None:
            r = term
            for a in _bits(term):
                own = 1 << a
                by = self.implying(a, term & ~own)
                if not by:
                    continue
                if by & (own - 1):  # an earlier atom implies it
                    r &= ~own
                    continue
                for o in _bits(by):  # later atoms only: dropped unless all are equivalent
                    if not self.implying(o, own):
                        r &= ~own
                        break
            self.reduced[term] = r
        return r

    def absorb(self, terms: Iterable[int]) -> int:
        """Intern the DNF of ``terms`` minus contradictory and absorbed terms."""
        reduce_term, consistent = self.reduce_term, self.consistent
        unique = sorted(
            {reduce_term(t) for t in terms if consistent(t)}, key=lambda t: (t.bit_count(), t)
        )
        if unique and not unique[0]:
            return TRUE_ID
        if len(unique) < 2:
            return self.intern(frozenset(unique))
        covers = self.covers
        kept: list[int] = []
        for t in unique:
            if not any(covers(t, k) for k in kept):
                kept.append(t)
        # What remains implies only earlier terms: keep the weakest term of every chain.
        return self.intern(
            frozenset(t for t in kept if not any(o != t and covers(t, o) for o in kept))
        )

    def conj(self, i: int, j: int) -> int:
        if i in (TRUE_ID, j) or j == FALSE_ID:
            return j
        if j == TRUE_ID or i == FALSE_ID:
            return i
        key = (i << _SHIFT | j) if i < j else (j << _SHIFT | i)
        r = self.and_cache.get(key)
        if r is None:
            di, dj = self.dnfs[i], self.dnfs[j]
            if len(di) == 1 == len(dj):
                (t1,), (t2,) = di, dj
                t = t1 | t2
                r = self.intern(frozenset({self.reduce_term(t)})) if self.consistent(t) else 1
            else:
                r = self.absorb([t1 | t2 for t1 in di for t2 in dj])
            self.and_cache[key] = r
        return r

    def disj(self, i: int, j: int) -> int:
        if i in (FALSE_ID, j) or j == TRUE_ID:
            return j
        if j == FALSE_ID or i == TRUE_ID:
            return i
        key = (i << _SHIFT | j) if i < j else (j << _SHIFT | i)
        r = self.or_cache.get(key)
        if r is None:
            da, db = self.dnfs[i], self.dnfs[j]
            r = self.join_dnfs(da, db)
            if r is None:
                r = self.absorb(da | db)
            self.or_cache[key] = r
        return r

    def join_dnfs(self, da: frozenset[int], db: frozenset[int]) -> int | None:
        """The disjunction of two absorbed residuals, absorbing across the two sides only
        (``None``: two terms cover each other, or a chain of covers; use :meth:`absorb`)."""
        covers = self.covers
        by: dict[int, int] = {}  # dropped term -> a term that covers it
        for t in da - db:
            for u in db - da:
                tu, ut = covers(t, u), covers(u, t)
                if tu and ut:
                    return None
                if tu:
                    by[t] = u
                elif ut:
                    by[u] = t
        if any(k in by for k in by.values()):
            return None
        return self.intern(frozenset((da | db) - by.keys()))

    def formula(self, f: Formula) -> int:
        """The interned residual (canonical DNF) of a formula."""
        r = self.formula_cache.get(f)
        if r is None:
            if isinstance(f, Const):
                r = TRUE_ID if f.value else FALSE_ID
            elif isinstance(f, Or | And):
                op = self.disj if isinstance(f, Or) else self.conj
                r = self.formula(f.args[0])
                for a in f.args[1:]:
                    r = op(r, self.formula(a))
            else:
                r = self.intern(frozenset({1 << self.atom(f)}))
            self.formula_cache[f] = r
        return r

    # -- expansions and letter rows ------------------------------------------------------
    def expand(self, f: Formula) -> frozenset[Cube]:
        """``f`` as a set of (positive literal bits, negative literal bits, next residual)."""
        r = self.expansions.get(f)
        if r is None:
            r = self.expansions[f] = frozenset(self._expand(f))
        return r

    def _expand(self, f: Formula) -> set[Cube] | frozenset[Cube]:
        if isinstance(f, Const):
            return {(0, 0, TRUE_ID)} if f.value else set()
        if isinstance(f, Prop):
            return {(self.bit[f.name], 0, TRUE_ID)}
        if isinstance(f, NotProp):
            return {(0, self.bit[f.name], TRUE_ID)}
        if isinstance(f, Or):
            return set[Cube]().union(*(self.expand(a) for a in f.args))
        if isinstance(f, And):
            result: set[Cube] | frozenset[Cube] = {(0, 0, TRUE_ID)}
            for a in f.args:
                result = self.cross(result, self.expand(a))
            return result
        if isinstance(f, Next):
            return {(0, 0, self.formula(f.arg))}
        if isinstance(f, Eventually):  # F f = f | X F f
            return self.expand(f.arg) | {(0, 0, self.formula(f))}
        if isinstance(f, Until):  # f U g = g | (f & X(f U g))
            stay = self.cross(self.expand(f.left), {(0, 0, self.formula(f))})
            return self.expand(f.right) | stay
        raise TypeError(f"not an scLTL formula: {f!r}")  # pragma: no cover

    def cross(self, a: Iterable[Cube], b: Iterable[Cube]) -> set[Cube]:
        """Conjunction of two expansions, dropping cubes that need both ``p`` and ``!p``."""
        out = set()
        bs = list(b)
        for p1, n1, x1 in a:
            for p2, n2, x2 in bs:
                p, n = p1 | p2, n1 | n2
                if not p & n:
                    x = self.conj(x1, x2)
                    if x != FALSE_ID:
                        out.add((p, n, x))
        return out

    def atom_row(self, a: int) -> list[int]:
        """The atom's residual after each letter."""
        row = self.atom_rows[a]
        if row is None:
            merged: dict[tuple[int, int], int] = {}
            for p, n, x in sorted(self.expand(self.atoms[a])):
                merged[(p, n)] = self.disj(merged.get((p, n), FALSE_ID), x)
            row = [FALSE_ID] * self.letters
            disj = self.disj
            for (p, n), x in sorted(merged.items()):
                for letter in range(self.letters):
                    if letter & p == p and not letter & n:
                        row[letter] = disj(row[letter], x)
            self.atom_rows[a] = row
        return row

    def term_row(self, term: int) -> list[int]:
        """The conjunction's residual after each letter, folded from its suffixes (cached):
        the suffix left by peeling the smallest atom is often another state's term."""
        row = self.term_rows.get(term)
        if row is None:
            low = term & -term
            first = self.atom_row(low.bit_length() - 1)
            if term == low:
                row = first
            else:
                conj = self.conj
                row = [conj(x, y) for x, y in zip(first, self.term_row(term ^ low), strict=True)]
            self.term_rows[term] = row
        return row

    def successors(self, state: int) -> list[int]:
        """The residual after each letter: the disjunction of the terms' rows."""
        if state in (TRUE_ID, FALSE_ID):
            return [state] * self.letters
        terms = sorted(self.dnfs[state])
        row = self.term_row(terms[0])
        disj = self.disj
        for t in terms[1:]:
            row = [disj(x, y) for x, y in zip(row, self.term_row(t), strict=True)]
        return row


def lean_rows(
    f: Formula,
    props: tuple[str, ...],
    *,
    max_states: int,
    budget: int,
    implies: Implies,
    too_many: Callable[[], NoReturn],
) -> tuple[list[list[int]], int] | None:
    """The residual states of ``f`` explored with explicit letters: each state's successor
    per letter (states numbered in discovery order, the initial one 0) and the state of
    ``true`` (-1 if unreachable); ``None`` as soon as more than ``budget`` cells
    (states x 2**k) would be needed. ``too_many()`` raises the translator's error when more
    than ``max_states`` residual states are found.
    """
    tr = _Lean(props, implies)
    letters = tr.letters
    initial = tr.formula(f)
    state_of = {initial: 0}
    order = [initial]
    full: list[list[int]] = []
    for residual in order:  # grows while walked: breadth-first exploration
        out = []
        for r in tr.successors(residual):
            s = state_of.get(r)
            if s is None:
                s = state_of[r] = len(order)
                order.append(r)
                if s >= max_states:
                    too_many()
                if (s + 1) * letters > budget:
                    return None
            out.append(s)
        full.append(out)
    return full, state_of.get(TRUE_ID, -1)
