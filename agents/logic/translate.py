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
"""

from __future__ import annotations

from collections.abc import Callable, Generator, Iterable, Sequence
from collections.abc import Set as AbstractSet

import numpy as np
import numpy.typing as npt

from tlswarm.agents.logic.dfa import DFA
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

__all__ = ["MAX_PROPOSITIONS", "MAX_STATES", "TranslationError", "build_dfa", "to_dfa"]

#: The letter table has 2**k columns; beyond this the table itself would not fit in memory.
MAX_PROPOSITIONS = 16
#: Residual states explored before giving up (the DFA may be exponential in the formula).
MAX_STATES = 50_000
#: Letter-table cells (states x 2^k) we are willing to allocate for the result (int32 each).
MAX_CELLS = 1 << 25

Term = frozenset[int]  # a conjunction of atom ids
Dnf = frozenset[Term]  # a disjunction of terms; frozenset() is false, {frozenset()} is true
_DNF_TRUE: Dnf = frozenset({frozenset()})
_DNF_FALSE: Dnf = frozenset()
TRUE_ID = 0  # interned ids of the two constant residuals
FALSE_ID = 1
_SHIFT = 32
Int64s = npt.NDArray[np.int64]  # residual ids, letters and indices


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
        if isinstance(x, Eventually):
            return (yield (x.arg, y.arg))
        if isinstance(x, Until):
            return (yield (x.right, y.arg))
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


def _compress(letters: Int64s, mask: int) -> Int64s:
    """For each letter, its index among the valuations of the bits in ``mask`` (see _spread)."""
    index = np.zeros(letters.shape, dtype=np.int64)
    j = 0
    for i in range(mask.bit_length()):
        if mask >> i & 1:
            index |= ((letters >> i) & 1) << j
            j += 1
    return index


class _Translator:
    """One translation: interned atoms and residuals, cached successor tables and operations."""

    def __init__(self, props: tuple[str, ...]) -> None:
        self.bit = {p: 1 << i for i, p in enumerate(props)}
        # Atoms: non-Boolean formulas (literals, X, F, U) by id.
        self.atom_id: dict[Formula, int] = {}
        self.atoms: list[Formula] = []
        self.atom_pos: list[int] = []  # literal bit when the atom is a proposition
        self.atom_neg: list[int] = []  # literal bit when the atom is a negated proposition
        self.atom_table: list[tuple[int, Int64s] | None] = []  # (support, successor ids)
        # Residuals: canonical DNFs over atom ids, interned.
        self.dnf_id: dict[Dnf, int] = {}
        self.dnfs: list[Dnf] = []
        # Interned here, not inside the assert: under ``python -O`` the assert is not run, and
        # true and false then had no ids of their own (every team task was refused).
        true_id, false_id = self.intern(_DNF_TRUE), self.intern(_DNF_FALSE)
        assert (true_id, false_id) == (TRUE_ID, FALSE_ID)
        self.formula_cache: dict[Formula, int] = {}
        self.and_cache: dict[tuple[int, int], int] = {}
        self.or_cache: dict[tuple[int, int], int] = {}
        self.compress_cache: dict[tuple[int, int], Int64s] = {}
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
            r = _implies(self.atoms[a], self.atoms[b], self.formula_implies)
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
        key = (i, j) if i < j else (j, i)
        r = self.and_cache.get(key)
        if r is None:
            r = self.absorb(t1 | t2 for t1 in self.dnfs[i] for t2 in self.dnfs[j])
            self.and_cache[key] = r
        return r

    def disj(self, i: int, j: int) -> int:
        if i in (FALSE_ID, j) or j == TRUE_ID:
            return j
        if j == FALSE_ID or i == TRUE_ID:
            return i
        key = (i, j) if i < j else (j, i)
        r = self.or_cache.get(key)
        if r is None:
            r = self.absorb(self.dnfs[i] | self.dnfs[j])
            self.or_cache[key] = r
        return r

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

    def atom_successors(self, a: int) -> tuple[int, Int64s]:
        """(support, table): the atom's residual for each valuation of its support."""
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
            letters = _spread(support)
            table = np.full(letters.size, FALSE_ID, dtype=np.int64)
            for (p, n), x in sorted(merged.items()):
                hit = ((letters & p) == p) & ((letters & n) == 0)
                table = self.fold(self.disj, table, np.where(hit, x, FALSE_ID))
            entry = (support, table)
            self.atom_table[a] = entry
        return entry

    def fold(self, op: Callable[[int, int], int], left: Int64s, right: Int64s) -> Int64s:
        """Element-wise ``op`` of two residual tables, calling ``op`` once per distinct pair."""
        codes = (left << _SHIFT) | right
        uniq, inverse = np.unique(codes, return_inverse=True)
        mask = (1 << _SHIFT) - 1
        values = np.fromiter(
            (op(int(c) >> _SHIFT, int(c) & mask) for c in uniq), dtype=np.int64, count=uniq.size
        )
        out: Int64s = values[inverse.ravel()]
        return out

    def index(self, outer: int, inner: int) -> Int64s:
        """Map valuations of ``outer`` bits to valuations of its sub-mask ``inner``."""
        key = (outer, inner)
        m = self.compress_cache.get(key)
        if m is None:
            # Work on local indices: bit j of a local index is the j-th set bit of ``outer``.
            local = np.arange(1 << outer.bit_count(), dtype=np.int64)
            outer_bits = [i for i in range(outer.bit_length()) if outer >> i & 1]
            m = np.zeros_like(local)
            j = 0
            for pos, i in enumerate(outer_bits):
                if inner >> i & 1:
                    m |= ((local >> pos) & 1) << j
                    j += 1
            self.compress_cache[key] = m
        return m

    def successors(self, state: int) -> tuple[int, Int64s]:
        """(support, table): the successor residual of ``state`` per valuation of its support."""
        if state in (TRUE_ID, FALSE_ID):
            return 0, np.array([state], dtype=np.int64)
        dnf = self.dnfs[state]
        support = 0
        for term in dnf:
            for a in term:
                support |= self.atom_successors(a)[0]
        size = 1 << support.bit_count()
        result = np.full(size, FALSE_ID, dtype=np.int64)
        for term in sorted(dnf, key=sorted):
            row = np.full(size, TRUE_ID, dtype=np.int64)
            for a in sorted(term):
                sub, table = self.atom_successors(a)
                row = self.fold(self.conj, row, table[self.index(support, sub)])
                if not (row != FALSE_ID).any():
                    break
            result = self.fold(self.disj, result, row)
        return support, result


def _good_states(successors: list[Int64s], true_state: int | None) -> npt.NDArray[np.bool_]:
    """Least fixpoint of Good = {true} ∪ {q : all successors in Good} (backward counting)."""
    good = np.zeros(len(successors), dtype=bool)
    if true_state is None:
        return good
    preds: list[list[int]] = [[] for _ in successors]
    pending = [int(s.size) for s in successors]
    for q, succ in enumerate(successors):
        for r in succ.tolist():
            preds[r].append(q)
    good[true_state] = True
    queue = [true_state]
    while queue:
        r = queue.pop()
        for q in preds[r]:
            if good[q]:
                continue
            pending[q] -= 1
            if pending[q] == 0:
                good[q] = True
                queue.append(q)
    return good


def _minimise(
    delta: npt.NDArray[np.int32], accepting: npt.NDArray[np.bool_]
) -> tuple[Int64s, list[int]]:
    """Moore refinement from initial state 0, renumbered breadth-first like ``DFA.minimize``.

    Rows of successor blocks are compared as bytes in a dict, which is much faster than
    sorting them when there are 2**k columns; the BFS numbering (successors in letter order)
    is the same as ``DFA.minimize``'s, so the result equals ``DFA(...).minimize()``.
    """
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
    rep = np.zeros(count, dtype=np.int64)
    rep[block] = np.arange(block.size)
    quotient = block[delta[rep]]
    start = int(block[0])
    position = {start: 0}
    order = [start]
    for b in order:
        succ, first = np.unique(quotient[b], return_index=True)
        for c in succ[np.argsort(first, kind="stable")].tolist():
            if c not in position:
                position[c] = len(order)
                order.append(c)
    inverse = np.empty(count, dtype=np.int64)
    inverse[np.array(order)] = np.arange(count)
    new_delta = inverse[quotient[np.array(order)]]
    accepting_blocks = sorted({int(inverse[block[q]]) for q in np.flatnonzero(accepting)})
    return new_delta, accepting_blocks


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


def to_dfa(
    formula: Formula | str,
    propositions: Sequence[str] | None = None,
    *,
    max_states: int = MAX_STATES,
) -> DFA:
    """The minimal complete DFA over 2^AP accepting exactly the good prefixes of ``formula``.

    AP is the sorted union of the formula's propositions and ``propositions``; letters are
    bitmasks over AP (see :class:`~agents.logic.dfa.DFA`). The one accepting state (if any) is
    the good sink; ``DFA.rejecting`` holds the bad states (no good prefix reachable). States
    are numbered breadth-first from the initial state 0, so ``to_dfa(f) == to_dfa(f).minimize()``.
    """
    f = parse_memo(formula) if isinstance(formula, str) else formula
    if not isinstance(f, Formula):
        raise TypeError(f"to_dfa() needs a formula or its text, got {type(formula).__name__}")
    extra = tuple(propositions or ())
    props = tuple(sorted(set(formula_propositions(f)) | set(extra)))
    if len(props) > MAX_PROPOSITIONS:
        raise TranslationError(
            f"formula has {len(props)} propositions; at most {MAX_PROPOSITIONS} are supported "
            f"(the letter table has 2**k columns)"
        )
    tr = _Translator(props)
    initial = tr.formula(f)
    number: dict[int, int] = {initial: 0}  # residual id -> state number
    order: list[int] = [initial]
    local: list[tuple[int, Int64s]] = []
    distinct: list[Int64s] = []
    for residual in order:  # ``order`` grows while we walk it: breadth-first exploration
        support, table = tr.successors(residual)
        succ, inverse = np.unique(table, return_inverse=True)
        ids = []
        for r in succ.tolist():
            j = number.get(r)
            if j is None:
                j = len(order)
                if j >= max_states:
                    raise TranslationError(
                        f"the automaton of {str(f)!r} has more than {max_states} states"
                    )
                number[r] = j
                order.append(r)
            ids.append(j)
        ids_arr = np.array(ids, dtype=np.int64)
        local.append((support, ids_arr[inverse.ravel()]))
        distinct.append(ids_arr)
    n, width = len(order), 1 << len(props)
    if n * width > MAX_CELLS:
        raise TranslationError(
            f"the automaton of {str(f)!r} has {n} states x {width} letters, too large a table"
        )
    letters = np.arange(width, dtype=np.int64)
    full_index: dict[int, Int64s] = {}
    delta = np.empty((n, width), dtype=np.int32)
    for q, (support, row) in enumerate(local):
        if support not in full_index:
            full_index[support] = _compress(letters, support)
        delta[q] = row[full_index[support]]
    good = _good_states(distinct, number.get(TRUE_ID))
    new_delta, accepting = _minimise(delta, good)
    return DFA(propositions=props, delta=new_delta, initial=0, accepting=accepting)


def build_dfa(text: str) -> DFA:
    """``to_dfa(parse(text))``: the DFA of good prefixes of a formula given as text."""
    return to_dfa(parse(text))
