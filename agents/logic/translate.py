"""scLTL to the minimal complete DFA of good prefixes, by symbolic formula progression.

Method (docs/logic.md, after Bacchus & Kabanza 1998):

1. A state is a *residual*: what is left to satisfy after the prefix read so far, kept in a
   canonical form -- a disjunction of conjunctions (DNF) over *atoms* (literals and temporal
   sub-formulas), with absorbed and contradictory terms removed. Atom sets are finite, so the
   residuals are too.
2. Successors are computed over letter classes, not letters: every atom is expanded into its
   "now / next" form (``F f = f | X F f``, ``f U g = g | (f & X(f U g))``): cubes of literals,
   each with the residual obligation it leaves. An atom's successor table is built once, over
   the valuations of its own *support* (the propositions its "now" part reads), and a state's
   table over the valuations of the union of its atoms' supports, by folding the atoms' tables
   with cached ``and``/``or`` of interned residuals (vectorised with numpy). Propositions that
   do not matter to a residual never multiply the work; the full 2^AP row is a gather at the end.
3. Progression reaches ``true`` exactly on informative prefixes. A prefix is *good* (every
   infinite extension satisfies the formula) when its residual is valid; for a co-safe residual
   that holds iff every infinite path from its state reaches ``true``. That set is the least
   fixpoint ``Good = {true} ∪ {q : every successor of q is in Good}``.
4. Good states become the accepting set and the DFA is minimised (Moore refinement, numbered
   breadth-first exactly as ``DFA.minimize`` numbers it); all good states collapse into one
   accepting sink, and the states that cannot reach it are the rejecting (bad) ones.

Tasks over at most ``_LEAN_PROPOSITIONS`` propositions whose automaton stays within
``_SMALL_CELLS`` explicit cells are explored by :mod:`agents.logic.lean` instead (the same
progression with explicit letters, int bitmask terms, no numpy; conjunctions of parts over
disjoint propositions as products); the result is the same automaton and the same tables.
"""

from __future__ import annotations

from collections.abc import Callable, Generator, Iterable, Sequence
from collections.abc import Set as AbstractSet
from dataclasses import dataclass
from functools import cache
from typing import Any, NoReturn

import numpy as np
import numpy.typing as npt

from tlswarm.agents.logic.dfa import DFA
from tlswarm.agents.logic.lean import (
    NodeImplication,
    compile_formula,
    explore,
    independent_parts,
    lean_rows,
)
from tlswarm.agents.logic.parser import parse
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
from tlswarm.agents.logic.syntax import propositions as formula_propositions
from tlswarm.core.errors import TlswarmError

__all__ = [
    "HARD_MAX_PROPOSITIONS",
    "MAX_CELLS",
    "MAX_PROPOSITIONS",
    "MAX_STATES",
    "LocalTables",
    "TranslationError",
    "build_dfa",
    "to_dfa",
    "to_dfa_tables",
]

#: Default bound on the propositions of one task (``max_propositions`` raises it).
MAX_PROPOSITIONS = 16
#: The DFA's letter table has 2**k columns: past this, one row alone is 64 MB.
HARD_MAX_PROPOSITIONS = 24
#: Default bound on the residual states explored (``max_states`` raises it); the DFA of a
#: formula may be exponential in its size.
MAX_STATES = 50_000
#: Table cells (states x valuations, int32 each) we are willing to allocate: 128 MB.
MAX_CELLS = 1 << 25

Term = frozenset[int]  # a conjunction of atom ids
Dnf = frozenset[Term]  # a disjunction of terms; frozenset() is false, {frozenset()} is true
_DNF_TRUE: Dnf = frozenset({frozenset()})
_DNF_FALSE: Dnf = frozenset()
TRUE_ID = 0  # interned ids of the two constant residuals
FALSE_ID = 1
Int64s = npt.NDArray[np.int64]  # residual ids, letters and indices
_SMALL_FOLD = 64  # tables of at most this many valuations are folded in plain Python
_SHIFT = 32  # pair keys of the operation caches: (smaller id << _SHIFT) | larger id
Int32s = npt.NDArray[np.int32]  # state numbers
#: A successor table, factorised: (support bits, distinct residual ids, index per valuation);
#: the residual after valuation ``j`` of the support bits is ``vals[idx[j]]``.
Table = tuple[int, Int64s, Int64s]


class TranslationError(TlswarmError):
    """A formula whose automaton is too large to build (too many propositions or states)."""


def _implies(x: Formula, y: Formula, memo: dict[tuple[Formula, Formula], bool]) -> bool:
    """A sound syntactic test of x ⊨ y (on infinite words); False means "not shown".

    The rules (:func:`_implies_rules`) ask sub-questions one at a time; they run on an
    explicit stack rather than by recursion, because a long nested task (``F (a & F (b &
    ...))``) asks chains of sub-questions as deep as the formula, beyond Python's recursion
    limit. The order of the questions and the short cuts are those of the rules as written.
    """
    key = (x, y)
    r = memo.get(key)
    if r is not None:
        return r
    memo[key] = False  # guards against re-entry; the rules only ask about sub-formulas
    stack = [(key, _implies_rules(x, y))]
    answer: bool | None = None
    while stack:
        top, rules = stack[-1]
        try:
            # A fresh generator must be started with next(); the others get their answer.
            sub = next(rules) if answer is None else rules.send(answer)
        except StopIteration as done:
            memo[top] = answer = bool(done.value)
            stack.pop()
            continue
        answer = memo.get(sub)
        if answer is None:
            memo[sub] = False
            stack.append((sub, _implies_rules(*sub)))
    return memo[key]


def _implies_rules(x: Formula, y: Formula) -> Generator[tuple[Formula, Formula], bool, bool]:
    """The rules of :func:`_implies` for one pair: yields each sub-question, gets its answer."""
    if isinstance(x, Const) and not x.value:
        return True  # false implies everything
    if isinstance(y, Const):
        return y.value
    if isinstance(x, Const):
        return False  # true implies no non-constant formula (shown syntactically)
    # Hashes are cached on the nodes: unequal hashes settle most pairs without walking the
    # trees, which matters for long nested tasks (equal-looking chains of F's).
    if x is y or (hash(x) == hash(y) and x == y):
        return True
    if isinstance(x, Or):
        for a in x.args:
            if not (yield (a, y)):
                return False
        return True
    if isinstance(y, And):
        for b in y.args:
            if not (yield (x, b)):
                return False
        return True
    if isinstance(x, And):
        for a in x.args:
            if (yield (a, y)):
                return True
    if isinstance(y, Or):
        for b in y.args:
            if (yield (x, b)):
                return True
        return False
    if isinstance(y, Eventually):  # x ⊨ g gives x ⊨ F g; F and U both imply F of their goal
        if (yield (x, y.arg)):
            return True
        # F f ⊨ F g when f ⊨ g, and also when f ⊨ F g (F F g = F g): without the second,
        # F (a & F (b & F c)) did not absorb F (b & F c), and a product of two sequences
        # (genltl's ccj-alpha) grew DNFs of every pair of progress levels.
        if isinstance(x, Eventually):
            return (yield (x.arg, y.arg)) or (yield (x.arg, y))
        if isinstance(x, Until):
            return (yield (x.right, y.arg)) or (yield (x.right, y))
        return False
    if isinstance(y, Until):  # x ⊨ g gives x ⊨ f U g; U is monotone in both arguments
        if (yield (x, y.right)):
            return True
        if isinstance(x, Until):
            return (yield (x.left, y.left)) and (yield (x.right, y.right))
        return False
    if isinstance(y, Next):
        return isinstance(x, Next) and (yield (x.arg, y.arg))
    return False


def _spread(mask: int) -> Int64s:
    """All letters whose set bits lie within ``mask``, in the order of their compressed index."""
    bits = [1 << i for i in range(mask.bit_length()) if mask >> i & 1]
    letters = np.zeros(1, dtype=np.int64)
    for b in bits:  # index j has bit b set iff bit (position of b in mask) of j is set
        letters = np.concatenate([letters, letters | b])
    return letters


class _Translator:
    """One translation: interned atoms and residuals, cached successor tables and operations."""

    def __init__(
        self,
        props: tuple[str, ...],
        implication: Callable[[Formula, Formula], bool] | None = None,
    ) -> None:
        self.bit = {p: 1 << i for i, p in enumerate(props)}
        # The implication test between atoms: lean.NodeImplication.formulas (the same rules
        # on the compiled formula's int nodes), or _implies on the formulas themselves.
        self.implication = implication
        # Atoms: non-Boolean formulas (literals, X, F, U) by id.
        self.atom_id: dict[Formula, int] = {}
        self.atoms: list[Formula] = []
        self.atom_pos: list[int] = []  # literal bit when the atom is a proposition
        self.atom_neg: list[int] = []  # literal bit when the atom is a negated proposition
        self.atom_table: list[Table | None] = []
        # Residuals: canonical DNFs over atom ids, interned.
        self.dnf_id: dict[Dnf, int] = {}
        self.dnfs: list[Dnf] = []
        # Interned here, not inside the assert: under ``python -O`` the assert is not run, and
        # true and false then had no ids of their own (every team task was refused).
        true_id, false_id = self.intern(_DNF_TRUE), self.intern(_DNF_FALSE)
        assert (true_id, false_id) == (TRUE_ID, FALSE_ID)
        self.formula_cache: dict[Formula, int] = {}
        # Keyed by (smaller id << 32) | larger id, so a fold can look up a whole array of pairs
        # with one map(dict.get, ...) and call the operation only on the misses.
        self.and_cache: dict[int, int] = {}
        self.or_cache: dict[int, int] = {}
        self.term_tables: dict[Term, Table] = {}
        self.formula_implies: dict[tuple[Formula, Formula], bool] = {}
        # Implications between atoms, asked for lazily (only pairs that meet in a residual):
        # checking every new atom against every earlier one made long tasks quadratic.
        self.atom_implies: dict[tuple[int, int], bool] = {}
        self.expansions: dict[Formula, frozenset[tuple[int, int, int]]] = {}

    # -- residuals ---------------------------------------------------------------------
    def intern(self, d: Dnf) -> int:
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
            self.atom_pos.append(self.bit[f.name] if isinstance(f, Prop) else 0)
            self.atom_neg.append(self.bit[f.name] if isinstance(f, NotProp) else 0)
            self.atom_table.append(None)
        return i

    def consistent(self, term: Term) -> bool:
        pos = neg = 0
        for a in term:
            pos |= self.atom_pos[a]
            neg |= self.atom_neg[a]
        return not pos & neg

    def implies(self, a: int, b: int) -> bool:
        """Whether atom ``a`` implies atom ``b`` by the rules of :func:`_implies` (cached)."""
        if a == b:
            return True
        key = (a, b)
        r = self.atom_implies.get(key)
        if r is None:
            if self.implication is None:
                r = _implies(self.atoms[a], self.atoms[b], self.formula_implies)
            else:
                r = self.implication(self.atoms[a], self.atoms[b])
            self.atom_implies[key] = r
        return r

    def covers(self, t: Term, k: Term) -> bool:
        """Whether term ``t`` implies term ``k``: every atom of ``k`` follows from one of ``t``."""
        if k <= t:
            return True
        implies = self.implies
        return all(any(implies(a, b) for a in t) for b in k - t)

    def reduce_term(self, term: Term) -> Term:
        """Drop atoms implied by another atom of the conjunction (``g & (f U g)`` = ``g``)."""
        if len(term) < 2:
            return term
        implies = self.implies
        kept: list[int] = []
        for a in sorted(term):
            if not any(implies(k, a) for k in kept):
                kept.append(a)
        # Implications left among ``kept`` run from later to earlier atoms only (an atom
        # implied by an earlier one was skipped), so dropping every atom implied by another
        # one keeps the strongest atom of every chain.
        return frozenset(a for a in kept if not any(o != a and implies(o, a) for o in kept))

    def absorb(self, terms: Iterable[Term]) -> int:
        """Intern the DNF of ``terms`` minus contradictory and absorbed terms.

        A term ``t`` is absorbed when it implies another term ``k`` (``t | k`` = ``k``): when
        ``k`` is a subset of ``t`` (``t | t & u`` = ``t``), and more generally when every atom
        of ``k`` follows from an atom of ``t`` by the implications of :func:`_implies` (e.g.
        ``g | f U g`` = ``f U g``). That keeps residuals of nested untils from multiplying
        into equivalent disjunctions.
        """
        unique = sorted(
            {self.reduce_term(t) for t in terms if self.consistent(t)},
            key=lambda t: (len(t), sorted(t)),
        )
        if unique and not unique[0]:
            return TRUE_ID
        if len(unique) == 1:
            return self.intern(frozenset(unique))
        covers = self.covers
        atoms: set[int] = set().union(*unique)
        if len(atoms) <= len(unique):
            # Many terms over few atoms (a conjunction of disjunctions): first find the atoms
            # any other atom implies (few pairs); a term then covers another only by subset
            # unless everything it lacks is such an atom, so most pairs skip the walk.
            implies = self.implies
            implied = frozenset(b for b in atoms if any(a != b and implies(a, b) for a in atoms))

            def covers(t: Term, k: Term) -> bool:
                if k <= t:
                    return True
                # an atom of k outside t that nothing implies: t cannot imply k
                return (k - t) <= implied and self.covers(t, k)

        kept: list[Term] = []
        for t in unique:
            if not any(covers(t, k) for k in kept):
                kept.append(t)
        # As in reduce_term: what remains implies only earlier terms, so this keeps the
        # weakest term of every chain.
        final = frozenset(t for t in kept if not any(o is not t and covers(t, o) for o in kept))
        return self.intern(final)

    def conj(self, i: int, j: int) -> int:
        if i in (TRUE_ID, j) or j == FALSE_ID:
            return j
        if j == TRUE_ID or i == FALSE_ID:
            return i
        key = (i << _SHIFT | j) if i < j else (j << _SHIFT | i)
        r = self.and_cache.get(key)
        if r is None:
            di, dj = self.dnfs[i], self.dnfs[j]
            r = self.join_terms(di, dj) if len(di) == 1 == len(dj) else None
            if r is None:
                r = self.absorb(t1 | t2 for t1 in di for t2 in dj)
            self.and_cache[key] = r
        return r

    def join_terms(self, di: Dnf, dj: Dnf) -> int | None:
        """The conjunction of two one-term residuals, reduced across the two terms only.

        Each term is already reduced (no atom implied by another of the same term), so only
        pairs across the terms need asking; ``None`` (use :meth:`absorb`) when two atoms imply
        each other, where the general reduction picks which one stays.
        """
        (t1,), (t2,) = di, dj
        implies = self.implies
        drop = set()
        for a in t1 - t2:
            for b in t2 - t1:
                ab, ba = implies(a, b), implies(b, a)
                if ab and ba:
                    return None
                if ab:
                    drop.add(b)
                elif ba:
                    drop.add(a)
        term = (t1 | t2) - drop
        if not self.consistent(term):
            return FALSE_ID
        return self.intern(frozenset({term}))

    def disj(self, i: int, j: int) -> int:
        if i in (FALSE_ID, j) or j == TRUE_ID:
            return j
        if j == FALSE_ID or i == TRUE_ID:
            return i
        key = (i << _SHIFT | j) if i < j else (j << _SHIFT | i)
        r = self.or_cache.get(key)
        if r is None:
            r = self.join_dnfs(self.dnfs[i], self.dnfs[j])
            if r is None:
                r = self.absorb(self.dnfs[i] | self.dnfs[j])
            self.or_cache[key] = r
        return r

    def join_dnfs(self, da: Dnf, db: Dnf) -> int | None:
        """The disjunction of two absorbed residuals, absorbing across the two only.

        Terms within each side already absorb nothing of their side, so only pairs across
        the sides are asked (|a| x |b| instead of (|a| + |b|)^2); ``None`` (use
        :meth:`absorb`) when two terms cover each other.
        """
        covers = self.covers
        by: dict[Term, Term] = {}  # dropped term -> a term that covers it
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
            return None  # a chain of covers across the sides: let absorb pick the survivor
        return self.intern(frozenset((da | db) - by.keys()))

    def combine(self, conjunction: bool, left: Int64s, right: Int64s) -> Int64s:
        """``conj`` (or ``disj``) of two arrays of residual ids, element-wise.

        The constant and equal cases are decided with numpy, cached pairs by one C-level
        dictionary pass; only new pairs run the Python operation.
        """
        lo, hi = np.minimum(left, right), np.maximum(left, right)
        # TRUE_ID = 0 < FALSE_ID = 1 < every other id.
        if conjunction:
            out = np.where(lo == TRUE_ID, hi, np.where(lo == FALSE_ID, FALSE_ID, -1))
        else:
            out = np.where(lo == TRUE_ID, TRUE_ID, np.where(lo == FALSE_ID, hi, -1))
        out[lo == hi] = lo[lo == hi]
        rest = np.flatnonzero(out < 0)
        if rest.size:
            keys = (lo[rest] << _SHIFT | hi[rest]).tolist()
            cache = self.and_cache if conjunction else self.or_cache
            got = list(map(cache.get, keys))
            if None in got:
                op = self.conj if conjunction else self.disj
                mask = (1 << _SHIFT) - 1
                got = [
                    op(key >> _SHIFT, key & mask) if g is None else g
                    for key, g in zip(keys, got, strict=True)
                ]
            out[rest] = got
        return out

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
                r = self.intern(frozenset({frozenset({self.atom(f)})}))
            self.formula_cache[f] = r
        return r

    # -- expansions: "now" literal cubes with the residual each leaves for "next" ----------
    def expand(self, f: Formula) -> frozenset[tuple[int, int, int]]:
        """``f`` as a set of (positive literal bits, negative literal bits, next residual)."""
        # Cached: a nested task expands each sub-formula once, not once per enclosing atom.
        r = self.expansions.get(f)
        if r is None:
            r = self.expansions[f] = frozenset(self._expand(f))
        return r

    def _expand(self, f: Formula) -> AbstractSet[tuple[int, int, int]]:
        if isinstance(f, Const):
            return {(0, 0, TRUE_ID)} if f.value else set()
        if isinstance(f, Prop):
            return {(self.bit[f.name], 0, TRUE_ID)}
        if isinstance(f, NotProp):
            return {(0, self.bit[f.name], TRUE_ID)}
        if isinstance(f, Or):
            return set[tuple[int, int, int]]().union(*(self.expand(a) for a in f.args))
        if isinstance(f, And):
            result: AbstractSet[tuple[int, int, int]] = {(0, 0, TRUE_ID)}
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

    def cross(
        self, a: AbstractSet[tuple[int, int, int]], b: AbstractSet[tuple[int, int, int]]
    ) -> set[tuple[int, int, int]]:
        """Conjunction of two expansions, dropping cubes that need both ``p`` and ``!p``."""
        out = set()
        for p1, n1, x1 in a:
            for p2, n2, x2 in b:
                p, n = p1 | p2, n1 | n2
                if not p & n:
                    x = self.conj(x1, x2)
                    if x != FALSE_ID:
                        out.add((p, n, x))
        return out

    def atom_successors(self, a: int) -> Table:
        """The atom's successor table: its residual for each valuation of its support."""
        entry = self.atom_table[a]
        if entry is None:
            cubes = self.expand(self.atoms[a])
            support = 0
            for p, n, _ in cubes:
                support |= p | n
            # Cubes with the same literals are merged first: a nested task's atom has one cube
            # per depth it can advance to, but only a few distinct literal pairs, and one
            # table fold per cube made long tasks quadratic.
            merged: dict[tuple[int, int], int] = {}
            for p, n, x in sorted(cubes):
                merged[(p, n)] = self.disj(merged.get((p, n), FALSE_ID), x)
            if support.bit_count() <= _SMALL_SUPPORT:
                entry = self.small_atom_table(support, merged)
            else:
                letters = _spread(support)
                cells = np.full(letters.size, FALSE_ID, dtype=np.int64)
                for (p, n), x in sorted(merged.items()):
                    hit = ((letters & p) == p) & ((letters & n) == 0)
                    # Where cubes overlap, a letter leaves the disjunction of their residuals.
                    for old in np.unique(cells[hit]).tolist():
                        cells[hit & (cells == old)] = self.disj(old, x)
                vals, idx = np.unique(cells, return_inverse=True)
                entry = (support, vals, idx.ravel())
            self.atom_table[a] = entry
        return entry

    def small_atom_table(self, support: int, merged: dict[tuple[int, int], int]) -> Table:
        """:meth:`atom_successors`' table for a small support, in plain Python: the same
        operations in the same order (residual ids are numbered in the order they are
        made, and the state numbering follows them)."""
        letters = _spread_list(support)
        cells = [FALSE_ID] * len(letters)
        for (p, n), x in sorted(merged.items()):
            hit = [j for j, letter in enumerate(letters) if letter & p == p and not letter & n]
            for old in sorted({cells[j] for j in hit}):
                new = self.disj(old, x)
                for j in hit:  # as the masked assignment: cells already moved count too
                    if cells[j] == old:
                        cells[j] = new
        vals = sorted(set(cells))
        where = {v: i for i, v in enumerate(vals)}
        return (
            support,
            np.array(vals, dtype=np.int64),
            np.array([where[c] for c in cells], dtype=np.int64),
        )

    def fold(self, conjunction: bool, a: Table, b: Table) -> Table:
        """Element-wise ``conj`` (or ``disj``) of two tables over the union of their supports.

        Tables are kept factorised (distinct residuals + an index per valuation), so a fold
        is integer arithmetic on the indices and one operation per pair of residuals that
        meet at some valuation; no sort of the whole table.
        """
        sa, va, ia = a
        sb, vb, ib = b
        s = sa | sb
        if 1 << s.bit_count() <= _SMALL_FOLD:
            return self.fold_small(conjunction, s, a, b)
        ia = _expand(ia, sa, s)
        ib = _expand(ib, sb, s)
        nb = vb.size
        code = ia * nb + ib
        dense = va.size * nb <= 4 * code.size
        if dense:  # pair codes are small: find the pairs present by counting
            seen = np.flatnonzero(np.bincount(code, minlength=va.size * nb))
        else:
            seen, inverse = np.unique(code, return_inverse=True)
        results = self.combine(conjunction, va[seen // nb], vb[seen % nb])
        vals, inv = np.unique(results, return_inverse=True)
        inv = inv.ravel()
        if dense:
            remap = np.zeros(va.size * nb, dtype=np.int64)
            remap[seen] = inv
            return s, vals, remap[code]
        return s, vals, inv[inverse.ravel()]

    def fold_small(self, conjunction: bool, s: int, a: Table, b: Table) -> Table:
        """:meth:`fold` for a few valuations, in plain Python (numpy calls cost more here).
        Pairs are combined in valuation order, as before: residual ids are numbered in the
        order they are made."""
        op = self.conj if conjunction else self.disj
        sa, va, ia = a
        sb, vb, ib = b
        ial, ibl, val, vbl = ia.tolist(), ib.tolist(), va.tolist(), vb.tolist()
        nb = len(vbl)
        seen: dict[int, int] = {}
        out = []
        for ja, jb in zip(_index_map(sa, s), _index_map(sb, s), strict=True):
            x, y = ial[ja], ibl[jb]
            key = x * nb + y
            r = seen.get(key)
            if r is None:
                r = seen[key] = op(val[x], vbl[y])
            out.append(r)
        vals = sorted(set(out))
        where = {v: i for i, v in enumerate(vals)}
        return s, np.array(vals, dtype=np.int64), np.array([where[r] for r in out], dtype=np.int64)

    def term_table(self, term: Term) -> Table:
        """The table of a conjunction of atoms, folded from its suffixes (cached).

        Peeling the smallest atom leaves a suffix that is often itself a state's term (for
        ``F p1 & ... & F pn`` every suffix is), so each state costs one fold, not one per atom.
        """
        cached = self.term_tables.get(term)
        if cached is not None:
            return cached
        chain: list[Term] = []
        cur = term
        while cur not in self.term_tables:
            if len(cur) == 1:
                (only,) = cur
                self.term_tables[cur] = self.atom_successors(only)
                break
            chain.append(cur)
            cur = cur - {min(cur)}
        table = self.term_tables[cur]
        for t in reversed(chain):
            if table[1].size == 1 and int(table[1][0]) == FALSE_ID:
                pass  # false stays false: no need to read the remaining atoms
            else:
                table = self.fold(True, self.atom_successors(min(t)), table)
            self.term_tables[t] = table
        return table

    def successors(self, state: int) -> Table:
        """The successor table of ``state``: the disjunction of its terms' tables."""
        if state in (TRUE_ID, FALSE_ID):
            return 0, np.array([state], dtype=np.int64), np.zeros(1, dtype=np.int64)
        result: Table | None = None
        for term in sorted(self.dnfs[state], key=sorted):
            table = self.term_table(term)
            result = table if result is None else self.fold(False, result, table)
        assert result is not None  # a residual other than true and false has a term
        return result


def _expand(idx: npt.NDArray[Any], inner: int, outer: int) -> npt.NDArray[Any]:
    """A table over the ``inner`` bits as a table over the ``outer`` bits (a superset).

    Local index ``j`` over a mask lists the mask's bits in increasing order (bit ``t`` of
    ``j`` is the ``t``-th set bit), i.e. C order of a 2 x ... x 2 array whose first axis is
    the highest bit; the inner table is that array with the outer-only axes of length one.
    """
    if inner == outer:
        return idx
    shape, full = _shape(inner, outer)
    return np.broadcast_to(idx.reshape(shape), full).reshape(-1)


def _edges(successors: list[Int32s]) -> tuple[Int64s, Int64s]:
    """(source, target) of every distinct edge, as two arrays."""
    sizes = np.fromiter((x.size for x in successors), dtype=np.int64, count=len(successors))
    source = np.repeat(np.arange(len(successors), dtype=np.int64), sizes)
    return source, np.concatenate(successors).astype(np.int64)


def _by_target(source: Int64s, target: Int64s, n: int) -> tuple[Int64s, Int64s]:
    """Predecessor lists in CSR form: the sources of the edges into ``r`` are
    ``preds[start[r]:start[r + 1]]``."""
    order = np.argsort(target, kind="stable")
    start = np.concatenate([[0], np.cumsum(np.bincount(target, minlength=n))])
    return source[order], start


def _predecessors_of(frontier: Int64s, preds: Int64s, start: Int64s) -> Int64s:
    """The concatenated predecessor lists of the states in ``frontier`` (with repeats)."""
    lo, hi = start[frontier], start[frontier + 1]
    sizes = hi - lo
    if not sizes.sum():
        return np.zeros(0, dtype=np.int64)
    offsets = np.repeat(lo - np.concatenate([[0], np.cumsum(sizes)[:-1]]), sizes)
    found: Int64s = preds[np.arange(int(sizes.sum())) + offsets]
    return found


def _good_states(successors: list[Int32s], true_state: int | None) -> npt.NDArray[np.bool_]:
    """Least fixpoint of Good = {true} ∪ {q : all successors in Good} (backward counting).

    Counting layer by layer with numpy: a state becomes good once all its distinct
    successors are; each edge is looked at once.
    """
    n = len(successors)
    good = np.zeros(n, dtype=bool)
    if true_state is None:
        return good
    source, target = _edges(successors)
    preds, start = _by_target(source, target, n)
    pending = np.bincount(source, minlength=n)
    good[true_state] = True
    frontier = np.array([true_state], dtype=np.int64)
    while frontier.size:
        into = _predecessors_of(frontier, preds, start)
        into = into[~good[into]]
        pending -= np.bincount(into, minlength=n)
        frontier = np.unique(into[pending[into] == 0])
        good[frontier] = True
    return good


def _cannot_reach(source: Int64s, target: Int64s, n: int, targets: Iterable[int]) -> list[int]:
    """States from which none of ``targets`` is reachable (backward search, by layers)."""
    preds, start = _by_target(source, target, n)
    alive = np.zeros(n, dtype=bool)
    frontier = np.array(sorted(targets), dtype=np.int64)
    alive[frontier] = True
    while frontier.size:
        into = _predecessors_of(frontier, preds, start)
        frontier = np.unique(into[~alive[into]])
        alive[frontier] = True
    return np.flatnonzero(~alive).tolist()


def _residues(count: int, prime: int, salt: int) -> Int64s:
    """``count`` fixed pseudo-random residues in 1..prime-1 (splitmix64 of the index).

    Deterministic, and without numpy.random (whose import alone costs 20 ms at start-up).
    """
    with np.errstate(over="ignore"):
        x = np.arange(count, dtype=np.uint64) + np.uint64(salt << 32 | prime & 0xFFFF)
        x = x * np.uint64(0x9E3779B97F4A7C15)
        x ^= x >> np.uint64(30)
        x = x * np.uint64(0xBF58476D1CE4E5B9)
        x ^= x >> np.uint64(27)
        x = x * np.uint64(0x94D049BB133111EB)
        x ^= x >> np.uint64(31)
    return (x % np.uint64(prime - 1)).astype(np.int64) + 1


# Two primes below 2**31: products of two residues fit in int64.
_PRIMES = (2_147_483_647, 2_147_483_629)


@cache
def _index_map(inner: int, outer: int) -> tuple[int, ...]:
    """For each valuation of the ``outer`` bits, the index of its restriction to the
    ``inner`` bits (a subset) in ``inner``'s table: :func:`_expand` as a list of indices."""
    inner_bits = [b for b in range(outer.bit_length()) if inner >> b & 1]
    return tuple(
        sum(1 << t for t, b in enumerate(inner_bits) if letter >> b & 1)
        for letter in _spread_list(outer)
    )


#: Atoms reading at most this many propositions get their tables in plain Python.
_SMALL_SUPPORT = 6


@cache
def _spread_list(mask: int) -> tuple[int, ...]:
    """:func:`_spread` as a tuple of ints."""
    return tuple(_spread(mask).tolist())


@cache
def _spread_cached(mask: int) -> Int64s:
    out = _spread(mask)
    out.setflags(write=False)
    return out


def _weights(supports: list[int], k: int, prime: int) -> Int64s:
    """Cell weights of the local tables for the fingerprint of a letter function.

    A function ``g`` of the full letter gets ``sum_L prod_i w_i(L_i) h(g(L))`` (mod prime),
    with ``w_i(1) = u_i`` and ``w_i(0) = v_i``. Summing over the bits a table does not read
    gives the factor ``u_i + v_i``, so equal functions have equal fingerprints whatever their
    supports (a polynomial identity), while unequal ones collide with probability about
    k / prime (Schwartz-Zippel). The weight of the cell of letter ``L`` (zero off the
    support ``s``) is ``C_s * prod_{i in L} u_i / v_i`` with
    ``C_s = prod_{i in s} v_i * prod_{i not in s} (u_i + v_i)``.
    """
    u = _residues(k, prime, 1).tolist()
    v = _residues(k, prime, 2).tolist()
    letters = np.concatenate([_spread_cached(s) for s in supports])
    sizes = np.fromiter((1 << s.bit_count() for s in supports), dtype=np.int64)
    scale = {}
    for s in set(supports):
        c = 1
        for i in range(k):
            c = c * (v[i] if s >> i & 1 else u[i] + v[i]) % prime
        scale[s] = c
    w = np.repeat(np.array([scale[s] for s in supports], dtype=np.int64), sizes)
    # prod_{i in L} u_i / v_i byte by byte: a table of the 256 products over each byte's
    # bits (built by doubling), one gather per byte instead of one masked pass per bit.
    for low in range(0, k, 8):
        table = np.ones(1, dtype=np.int64)
        for i in range(low, min(low + 8, k)):
            ratio = u[i] * pow(v[i], prime - 2, prime) % prime
            table = np.concatenate([table, table * ratio % prime])
        w = w * table[(letters >> low) & (table.size - 1)] % prime
    return w


def _coarsest_blocks(
    rows: list[Int32s], supports: list[int], good: npt.NDArray[np.bool_], k: int
) -> Int64s | None:
    """Moore refinement on the local tables, states compared by letter-function fingerprints.

    Works on the symbolic tables (one cell per valuation of a state's own support), never on
    rows of 2**k letters. The fingerprints never separate equivalent states; the final
    partition is then checked to be a congruence (every member of a block moves like the
    block's first state), which makes the result exact. ``None`` means the check failed
    (a fingerprint collision, astronomically unlikely): the caller refines exactly instead.
    """
    n = len(rows)
    cells = np.concatenate(rows).astype(np.int64)
    sizes = np.fromiter((r.size for r in rows), dtype=np.int64, count=n)
    offsets = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    weights = [_weights(supports, k, p) for p in _PRIMES]
    hashes = [_residues(max(n, 2), p, 3) for p in _PRIMES]
    block = good.astype(np.int64)
    count = int(np.unique(block).size)
    while True:
        b = block[cells]
        sig = [block]
        for p, w, h in zip(_PRIMES, weights, hashes, strict=True):
            sig.append(np.add.reduceat(w * h[b] % p, offsets) % p)
        # Group equal (block, fingerprint, fingerprint) rows; lexsort, not unique(axis=0),
        # which imports numpy.ma (50 ms) and sorts rows as structured values.
        order = np.lexsort((sig[2], sig[1], sig[0]))
        keys = np.stack([x[order] for x in sig])
        fresh = np.concatenate([[True], (keys[:, 1:] != keys[:, :-1]).any(axis=0)])
        block = np.empty(n, dtype=np.int64)
        block[order] = np.cumsum(fresh) - 1
        new_count = int(block.max()) + 1
        if new_count == count:
            break
        count = new_count
    first = np.full(count, n, dtype=np.int64)
    np.minimum.at(first, block, np.arange(n))
    for q in np.flatnonzero(first[block] != np.arange(n)).tolist():
        r = int(first[block[q]])
        s = supports[q] | supports[r]
        mine = _expand(block[rows[q]], supports[q], s)
        theirs = _expand(block[rows[r]], supports[r], s)
        if not np.array_equal(mine, theirs):
            return None
    return block


def _full_rows(rows: list[Int32s], supports: list[int], k: int) -> npt.NDArray[np.int32]:
    """The explicit table over all 2**k letters (only for the exact fallback)."""
    delta = np.empty((len(rows), 1 << k), dtype=np.int32)
    for q, (row, s) in enumerate(zip(rows, supports, strict=True)):
        _broadcast_row(delta[q], row, s, k)
    return delta


@cache
def _shape(inner: int, outer: int) -> tuple[tuple[int, ...], tuple[int, ...]]:
    """(shape of a table over ``inner`` seen inside ``outer``, shape of ``outer``'s table)."""
    bits = [i for i in range(outer.bit_length()) if outer >> i & 1]
    return tuple(2 if inner >> i & 1 else 1 for i in reversed(bits)), (2,) * len(bits)


def _broadcast_row(target: npt.NDArray[np.int32], row: npt.NDArray[Any], s: int, k: int) -> None:
    """Write a local table over support ``s`` into a row of 2**k letters (a broadcast, no loop).

    Letter ``L`` is the index ``(b_{k-1}, ..., b_0)`` of a k-dimensional 2 x ... x 2 array;
    the local table is the same array with the axes of unread bits of length one.
    """
    if k == 0:
        target[0] = row[0]
        return
    inner, outer = _shape(s, (1 << k) - 1)
    target.reshape(outer)[...] = row.reshape(inner)


def _minimise(delta: npt.NDArray[np.int32], accepting: npt.NDArray[np.bool_]) -> Int64s:
    """Exact Moore refinement on explicit rows (the fallback of :func:`_coarsest_blocks`)."""
    block = accepting.astype(np.int32)
    count = len(set(block.tolist()))
    while True:
        sig = np.ascontiguousarray(np.concatenate([block[:, None], block[delta]], axis=1))
        ids: dict[bytes, int] = {}
        new = np.fromiter(
            (ids.setdefault(row.tobytes(), len(ids)) for row in sig),
            dtype=np.int32,
            count=sig.shape[0],
        )
        block = new
        if len(ids) == count:
            break
        count = len(ids)
    return block.astype(np.int64)


_PARSED: dict[str, Formula] = {}
"""Formula text -> its parse: a scenario's robots often share one task, and the scenario check
and the translation both parse it (a 60-step task takes about 4 ms). Formulas are frozen."""
_PARSED_LIMIT = 256


def parse_memo(text: str) -> Formula:
    """``parser.parse(text)``, remembered by text (errors are raised again, not remembered)."""
    f = _PARSED.get(text)
    if f is None:
        f = parse(text)
        if len(_PARSED) >= _PARSED_LIMIT:
            _PARSED.clear()
        _PARSED[text] = f
    return f


@dataclass(frozen=True, eq=False)
class LocalTables:
    """A DFA's rows as the translation reads them: state ``j`` reads only the propositions of
    ``supports[j]`` (a bitmask over the DFA's propositions) and ``rows[j][c]`` is its successor
    on the ``c``-th valuation of them, valuations in increasing letter order (the valuation
    ``c`` is the letter ``_spread(supports[j])[c]``). Exactly ``DFA.delta`` without the 2**k
    columns: ``delta[j, L] == rows[j][c]`` for the ``c`` with ``spread[c] == L & supports[j]``.
    """

    supports: tuple[int, ...]
    rows: tuple[Int32s, ...]


def to_dfa(
    formula: Formula | str,
    propositions: Sequence[str] | None = None,
    *,
    max_states: int = MAX_STATES,
    max_propositions: int = MAX_PROPOSITIONS,
) -> DFA:
    """The minimal complete DFA of good prefixes of ``formula`` (see :func:`to_dfa_tables`)."""
    return to_dfa_tables(
        formula, propositions, max_states=max_states, max_propositions=max_propositions
    )[0]


def to_dfa_tables(
    formula: Formula | str,
    propositions: Sequence[str] | None = None,
    *,
    max_states: int = MAX_STATES,
    max_propositions: int = MAX_PROPOSITIONS,
) -> tuple[DFA, LocalTables]:
    """The minimal complete DFA over 2^AP accepting exactly the good prefixes of ``formula``.

    AP is the sorted union of the formula's propositions and ``propositions``; letters are
    bitmasks over AP (see :class:`~agents.logic.dfa.DFA`). The one accepting state (if any) is
    the good sink; ``DFA.rejecting`` holds the bad states (no good prefix reachable). States
    are numbered breadth-first from the initial state 0, so ``to_dfa(f) == to_dfa(f).minimize()``.

    Limits (``TranslationError`` when exceeded, docs/logic.md): at most ``max_propositions``
    propositions (checked before any work; the letter table has 2**k columns, so raising it
    past :data:`HARD_MAX_PROPOSITIONS` is refused), at most ``max_states`` residual states
    explored, and at most :data:`MAX_CELLS` table cells.

    Also returns the DFA's :class:`LocalTables` (what each state reads), which games over a
    split alphabet use instead of the 2**k columns.
    """
    f = parse_memo(formula) if isinstance(formula, str) else formula
    if not isinstance(f, Formula):
        raise TypeError(f"to_dfa() needs a formula or its text, got {type(formula).__name__}")
    props = formula_propositions(f)  # sorted
    if propositions:
        props = tuple(sorted(set(props) | set(propositions)))
    _check_limits(f, props, max_states, max_propositions)
    k = len(props)

    def too_many() -> NoReturn:
        raise TranslationError(
            f"the automaton has more than {max_states} states",
            where=f"formula {_short(str(f))!r}",
            expected=f"at most {max_states} states (raise max_states to allow more)",
        )

    if k <= _LEAN_PROPOSITIONS and max_states >= 3:
        plain = _propositional_dfa(f, props)
        if plain is not None:
            return plain
    if k <= _LEAN_PROPOSITIONS:
        lean = lean_rows(
            f,
            props,
            max_states=max_states,
            budget=_SMALL_CELLS,
            medium=_MEDIUM_CELLS,
            implies=_implies,
            too_many=too_many,
        )
        if lean is not None:
            result = _small_dfa(props, *lean)
            if result is not None:
                return result
    parts = independent_parts(f)
    if parts is not None:
        product = _product_tables(parts, props, max_states)
        if product is not None:
            done = _finish(props, *product, f, uniform=True)
            if done is not None:
                return done
    tr = _Translator(props, NodeImplication(compile_formula(f, props), _implies).formulas)
    initial = tr.formula(f)
    state_of = np.full(max(64, len(tr.dnfs)), -1, dtype=np.int64)  # residual id -> state
    state_of[initial] = 0
    order: list[int] = [initial]
    rows: list[Int32s] = []  # per state: successor state per valuation of its support
    supports: list[int] = []
    distinct: list[Int32s] = []
    cells = 0
    for residual in order:  # ``order`` grows while we walk it: breadth-first exploration
        support, vals, idx = tr.successors(residual)
        top = int(vals[-1])  # vals are sorted
        if top >= state_of.size:
            grown = np.full(max(2 * state_of.size, top + 1), -1, dtype=np.int64)
            grown[: state_of.size] = state_of
            state_of = grown
        ids = state_of[vals]
        new = ids < 0
        if new.any():
            fresh = vals[new]
            m = len(order)
            if m + fresh.size > max_states:
                too_many()
            ids[new] = np.arange(m, m + fresh.size)
            state_of[fresh] = ids[new]
            order.extend(fresh.tolist())
        ids_arr = ids.astype(np.int32)
        rows.append(ids_arr[idx])
        supports.append(support)
        distinct.append(ids_arr)
        cells += idx.size
        if cells > MAX_CELLS:
            raise TranslationError(
                f"the automaton's tables need more than {MAX_CELLS} cells",
                where=f"formula {_short(str(f))!r}",
                expected="a task with fewer propositions read at once or fewer states",
            )
    done = _finish(props, rows, supports, distinct, int(state_of[TRUE_ID]), f)
    assert done is not None  # without the uniformity condition there is always an answer
    return done


def _finish(
    props: tuple[str, ...],
    rows: list[Int32s],
    supports: list[int],
    distinct: list[Int32s],
    true_state: int,
    f: Formula,
    *,
    uniform: bool = False,
) -> tuple[DFA, LocalTables] | None:
    """Good states, minimisation and the quotient of explored residual states.

    ``uniform``: the states were not numbered as the symbolic translator numbers them (its
    block representative is the block's first state), so answer only when every block's
    states read one support (``None`` otherwise): then the representative does not matter.
    """
    k = len(props)
    if len(rows) << k <= _SMALL_CELLS:
        everything = (1 << k) - 1
        full = [_expand(row, s, everything).tolist() for row, s in zip(rows, supports, strict=True)]
        return _small_dfa(props, full, true_state)
    good = _good_states(distinct, None if true_state < 0 else true_state)
    block = _coarsest_blocks(rows, supports, good, k)
    if block is None:  # pragma: no cover - a fingerprint collision (probability ~1e-18)
        if uniform:
            return None
        _check_cells(len(rows), k, f)
        block = _minimise(_full_rows(rows, supports, k), good)
    if uniform:
        n = block.size
        first = np.full(int(block.max()) + 1, n, dtype=np.int64)
        np.minimum.at(first, block, np.arange(n))
        support_of = np.array(supports, dtype=np.int64)
        if not np.array_equal(support_of, support_of[first[block]]):
            return None
    return _quotient(props, rows, supports, good, block, f)


def _product_tables(
    parts: list[tuple[tuple[str, ...], Formula]], props: tuple[str, ...], max_states: int
) -> tuple[list[Int32s], list[int], list[Int32s], int] | None:
    """The symbolic translator's residual states of a conjunction of independent parts, as
    products of the parts' residual states (lean.explore): (rows over each state's support,
    supports, distinct successors, the state of true), numbered in discovery order.

    The translator's residual of the conjunction is the product of the parts' (see
    lean._product_rows), false as soon as one part is, and its support the union of the
    parts' supports, so the states, supports and tables are the translator's up to
    numbering. ``None`` when a part cannot be explored so, or past ``max_states`` states or
    :data:`MAX_CELLS` cells (the translator then raises its own error).
    """
    position = {p: i for i, p in enumerate(props)}
    tables = []  # per part: per state (its global support, its row over that support)
    trues: list[int] = []
    falses: list[int] = []
    counts: list[int] = []
    for names, part in parts:
        if len(names) > _LEAN_PROPOSITIONS:
            return None
        found = explore(part, names, max_states=max_states, implies=_implies)
        if found is None:
            return None
        full, true_state, false_state, local_supports = found
        glob = [1 << position[p] for p in names]
        states = []
        for row, local in zip(full, local_supports, strict=True):
            support = sum(b for j, b in enumerate(glob) if local >> j & 1)
            # names and props are both sorted: the part's valuation order is the global one
            states.append(
                (support, np.array([row[x] for x in _spread_list(local)], dtype=np.int64))
            )
        tables.append(states)
        trues.append(true_state)
        falses.append(false_state)
        counts.append(len(full))
    if max(counts) <= 2:
        return None  # every part pending or done: the translator's own folds are as quick
    dead = (-1,)
    initial = tuple(0 for _ in parts)
    if any(x == 0 for x in falses):
        initial = dead
    state_of: dict[tuple[int, ...], int] = {initial: 0}
    order = [initial]
    rows: list[Int32s] = []
    supports: list[int] = []
    distinct: list[Int32s] = []
    cells = 0
    for state in order:  # grows while walked
        if state == dead:
            me = np.array([state_of[dead]], dtype=np.int32)
            rows.append(me)
            supports.append(0)
            distinct.append(me)
            cells += 1
            continue
        support = 0
        for states, q in zip(tables, state, strict=True):
            support |= states[q][0]
        code = np.zeros(1, dtype=np.int64)
        for states, q, n in zip(tables, state, counts, strict=True):
            s, local_row = states[q]
            code = code * n + _expand(local_row, s, support)
        uniq, inverse = np.unique(code, return_inverse=True)
        digits = []  # the parts' states of each distinct successor, decoded at once
        rest = uniq
        for n in reversed(counts):
            digits.append(rest % n)
            rest = rest // n
        digits.reverse()
        stops = np.zeros(uniq.size, dtype=bool)
        for d, false_state in zip(digits, falses, strict=True):
            stops |= d == false_state
        ids = []
        for succ, stop in zip(
            zip(*[d.tolist() for d in digits], strict=True), stops.tolist(), strict=True
        ):
            key = dead if stop else succ
            i = state_of.get(key)
            if i is None:
                i = state_of[key] = len(order)
                order.append(key)
                if len(order) > max_states:
                    return None
            ids.append(i)
        ids_arr = np.array(ids, dtype=np.int32)
        rows.append(ids_arr[inverse.ravel()])
        supports.append(support)
        distinct.append(np.unique(ids_arr))
        cells += code.size
        if cells > MAX_CELLS:
            return None
    return rows, supports, distinct, state_of.get(tuple(trues), -1)


def _quotient(
    props: tuple[str, ...],
    rows: list[Int32s],
    supports: list[int],
    good: npt.NDArray[np.bool_],
    block: Int64s,
    f: Formula,
) -> tuple[DFA, LocalTables]:
    """The DFA of the blocks, numbered breadth-first from the initial state's block.

    Successors are visited in letter order, exactly as ``DFA.minimize`` numbers them: the
    first letter leading to a block is the smallest letter of the first local cell holding
    it (local cells list valuations in increasing letter order), so local rows suffice.
    """
    k = len(props)
    count = int(block.max()) + 1
    n = block.size
    _check_cells(count, k, f)
    rep = np.full(count, n, dtype=np.int64)
    np.minimum.at(rep, block, np.arange(n))
    rep_rows = [rows[q] for q in rep.tolist()]
    sizes = np.fromiter((r.size for r in rep_rows), dtype=np.int64, count=count)
    owner = np.repeat(np.arange(count, dtype=np.int64), sizes)
    codes, first = np.unique(owner * count + block[np.concatenate(rep_rows)], return_index=True)
    # Owners' cells are contiguous and in order, so sorting by first position sorts by owner,
    # then by first occurrence within the owner's row.
    codes = codes[np.argsort(first, kind="stable")]
    succ_owner, succ_block = codes // count, codes % count
    bounds = np.searchsorted(succ_owner, np.arange(count + 1)).tolist()
    succ = succ_block.tolist()
    start = int(block[0])
    position = {start: 0}
    order = [start]
    for b in order:
        for c in succ[bounds[b] : bounds[b + 1]]:
            if c not in position:
                position[c] = len(order)
                order.append(c)
    inverse = np.empty(count, dtype=np.int64)
    inverse[np.array(order)] = np.arange(count)
    relabel = inverse[block].astype(np.int32)
    delta = np.empty((count, 1 << k), dtype=np.int32)
    local_supports: list[int] = []
    local_rows: list[Int32s] = []
    for j, b in enumerate(order):
        q = int(rep[b])
        row = relabel[rows[q]]
        row.setflags(write=False)
        local_supports.append(supports[q])
        local_rows.append(row)
        _broadcast_row(delta[j], row, supports[q], k)
    accepting = sorted({int(inverse[block[q]]) for q in np.flatnonzero(good).tolist()})
    rejecting = _cannot_reach(inverse[succ_owner], inverse[succ_block], count, accepting)
    dfa = DFA(propositions=props, delta=delta, initial=0, accepting=accepting, rejecting=rejecting)
    return dfa, LocalTables(supports=tuple(local_supports), rows=tuple(local_rows))


_new = object.__new__

#: Automata with at most this many explicit cells (states x 2**k) are finished in plain
#: Python: for them numpy's per-call overhead is most of the time.
_SMALL_CELLS = 2048


#: Tasks over at most this many propositions are explored with explicit letters first
#: (:mod:`agents.logic.lean`), as long as they stay within :data:`_MEDIUM_CELLS`.
_LEAN_PROPOSITIONS = 6
#: Explicit cells (states x 2**k) up to which the explicit-letter exploration goes on past
#: :data:`_SMALL_CELLS` (it then computes the symbolic tables' supports too).
_MEDIUM_CELLS = 8192


def _small_dfa(
    props: tuple[str, ...],
    full: list[list[int]],
    true_state: int,
    supports: list[int] | None = None,
) -> tuple[DFA, LocalTables] | None:
    """Good states, exact Moore refinement and BFS numbering on explicit rows, in Python.

    ``full[q][L]`` is the successor of residual state ``q`` (the initial one is 0) on letter
    ``L``. The same result as the table path (:func:`_coarsest_blocks`, :func:`_quotient`).
    Without ``supports`` (an automaton of at most :data:`_SMALL_CELLS` cells) every state's
    local table is its full row. With them (``supports[q]``: what residual ``q``'s symbolic
    table reads) the local tables are the table path's: the block's first state's support
    and row; ``None`` if the states of a block read different supports (the first state in
    the table path's own numbering would then decide).
    """
    k = len(props)
    n = len(full)
    good = [0] * n
    alive = [0] * n  # can reach a good state
    if true_state >= 0:  # least fixpoint by counting, as in _good_states
        preds: list[list[int]] = [[] for _ in range(n)]
        pending = [0] * n  # distinct successors not yet known good
        for q, letters_to in enumerate(full):
            targets = set(letters_to)
            pending[q] = len(targets)
            for r in targets:
                preds[r].append(q)
        good[true_state] = alive[true_state] = 1
        queue = [true_state]
        for r in queue:
            for q in preds[r]:
                if not good[q]:
                    pending[q] -= 1
                    if not pending[q]:
                        good[q] = alive[q] = 1
                        queue.append(q)
        stack = queue.copy()
        for r in stack:
            for q in preds[r]:
                if not alive[q]:
                    alive[q] = 1
                    stack.append(q)
    # States that cannot reach a good one (the bad states) have one language, the empty one:
    # start the refinement from three blocks, which saves rounds and is the same partition.
    labels: dict[int, int] = {}  # good + alive: 2 good, 1 alive, 0 bad; numbered 0, 1, ...
    block = [labels.setdefault(g + a, len(labels)) for g, a in zip(good, alive, strict=True)]
    count = len(labels)
    while count < n:  # a partition into singletons is stable: no round needed
        ids: dict[tuple[int, ...], int] = {}
        get = block.__getitem__
        block = [ids.setdefault((get(q), *map(get, full[q])), len(ids)) for q in range(n)]
        if len(ids) == count:
            break
        count = len(ids)
    rep = [-1] * count  # the first state of each block
    for q in range(n - 1, -1, -1):
        rep[block[q]] = q
    position = {block[0]: 0}
    order = [block[0]]
    for b in order:
        for r in full[rep[b]]:
            c = block[r]
            if c not in position:
                position[c] = len(order)
                order.append(c)
    number = [position[b] for b in block]  # residual state -> DFA state
    table = [[number[r] for r in full[rep[b]]] for b in order]
    delta = np.array(table, dtype=np.int32)
    delta.setflags(write=False)
    # DFA.trusted's object, built in place (delta is int32, 2-D, 2**k wide by construction).
    dfa = _new(DFA)
    dfa.__dict__.update(
        propositions=props,
        delta=delta,
        initial=0,
        accepting=frozenset([number[q] for q in range(n) if good[q]]),
        rejecting=frozenset([number[q] for q in range(n) if not alive[q]]),
    )
    local = _new(LocalTables)
    if supports is None:
        # Small automata: every state "reads" every proposition (its full row is its table).
        local.__dict__.update(supports=((1 << k) - 1,) * count, rows=tuple(delta))
        return dfa, local
    if any(supports[q] != supports[rep[block[q]]] for q in range(n)):
        return None
    rows = []
    for b in order:
        q = rep[b]
        row = np.array(
            [number[full[q][letter]] for letter in _spread_list(supports[q])], dtype=np.int32
        )
        row.setflags(write=False)
        rows.append(row)
    local.__dict__.update(supports=tuple(supports[rep[b]] for b in order), rows=tuple(rows))
    return dfa, local


def _truth_table(f: Formula, bits: dict[str, int], n: int) -> int | None:
    """The letters (of ``n``) on which a formula without temporal operators holds, as a
    bitmask over letters; None for a formula with ``X``, ``F`` or ``U`` in it."""
    if isinstance(f, Prop | NotProp):
        b = bits[f.name]
        table = sum(1 << letter for letter in range(n) if letter & b)
        return table if isinstance(f, Prop) else ((1 << n) - 1) ^ table
    if isinstance(f, Const):
        return (1 << n) - 1 if f.value else 0
    if isinstance(f, And | Or):
        both = isinstance(f, And)
        out = (1 << n) - 1 if both else 0
        for a in f.args:  # a temporal operand at this level: no table built at all
            if not isinstance(a, Prop | NotProp | Const | And | Or):
                return None
        for a in f.args:
            t = _truth_table(a, bits, n)
            if t is None:
                return None
            out = out & t if both else out | t
        return out
    return None


def _propositional_dfa(f: Formula, props: tuple[str, ...]) -> tuple[DFA, LocalTables] | None:
    """The DFA of a formula without temporal operators, straight from its truth table.

    Progression decides such a formula on the first letter (``true`` or ``false``), so the
    minimal DFA is the initial state with the accepting and the rejecting sink (numbered by
    the first letter's successor first, as breadth-first numbering does), or one sink when the
    formula is valid or unsatisfiable: exactly what the progression path gives, without its
    fixed cost (a single proposition ``p`` took longer than Spot's translation of it).
    ``tests/agents/logic/test_propositional.py`` checks it against the general path.
    """
    k = len(props)
    n = 1 << k
    table = _truth_table(f, {name: 1 << i for i, name in enumerate(props)}, n)
    if table is None:
        return None
    everything = (1 << n) - 1
    if table in (0, everything):
        rows = [[0] * n]
        good = frozenset([0]) if table else frozenset()
        bad = frozenset() if table else frozenset([0])
    else:
        first_good = table & 1  # letter 0's successor is numbered 1
        good_state, bad_state = (1, 2) if first_good else (2, 1)
        rows = [
            [good_state if table >> letter & 1 else bad_state for letter in range(n)],
            [1] * n,
            [2] * n,
        ]
        good, bad = frozenset([good_state]), frozenset([bad_state])
    delta = np.array(rows, dtype=np.int32)
    delta.setflags(write=False)
    dfa = _new(DFA)
    dfa.__dict__.update(propositions=props, delta=delta, initial=0, accepting=good, rejecting=bad)
    local = _new(LocalTables)
    # A small automaton's local tables are its full rows (as _small_dfa gives them).
    local.__dict__.update(supports=((1 << k) - 1,) * len(rows), rows=tuple(delta))
    return dfa, local


def _short(text: str, limit: int = 60) -> str:
    """A formula's text cut to ``limit`` characters for a one-line message."""
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _check_limits(
    f: Formula, props: tuple[str, ...], max_states: int, max_propositions: int
) -> None:
    """The limits that can be checked before translating: propositions and the arguments."""
    for name, value in (("max_states", max_states), ("max_propositions", max_propositions)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise TranslationError(
                f"{name} is {value!r}", where="to_dfa", expected="a positive integer"
            )
    if max_propositions > HARD_MAX_PROPOSITIONS:
        raise TranslationError(
            f"max_propositions = {max_propositions} is above the hard limit "
            f"{HARD_MAX_PROPOSITIONS} (the DFA's letter table has 2**k columns)",
            where="to_dfa",
            expected=f"at most {HARD_MAX_PROPOSITIONS}",
        )
    if len(props) > max_propositions:
        raise TranslationError(
            f"the task has {len(props)} propositions ({_short(', '.join(props))})",
            where=f"formula {_short(str(f))!r}",
            expected=f"at most {max_propositions} propositions per task "
            "(raise max_propositions to allow more)",
        )


def _check_cells(states: int, k: int, f: Formula) -> None:
    if states << k > MAX_CELLS:
        raise TranslationError(
            f"the automaton has {states} states x {1 << k} letters, a table of more than "
            f"{MAX_CELLS} cells",
            where=f"formula {_short(str(f))!r}",
            expected="fewer states or fewer propositions",
        )


def build_dfa(
    text: str, *, max_states: int = MAX_STATES, max_propositions: int = MAX_PROPOSITIONS
) -> DFA:
    """``to_dfa(parse(text))``: the DFA of good prefixes of a formula given as text, within
    the limits of :func:`to_dfa`."""
    return to_dfa(parse(text), max_states=max_states, max_propositions=max_propositions)
