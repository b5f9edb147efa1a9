"""scLTL to the minimal complete DFA of good prefixes, by symbolic formula progression.

Method (docs/logic.md, after Bacchus & Kabanza 1998):

1. A state is a *residual*: what is left to satisfy after the prefix read so far, kept in a
   canonical form -- a disjunction of conjunctions (DNF) over *atoms* (literals and temporal
   sub-formulas), with absorbed and contradictory terms removed. Atom sets are finite, so the
   residuals are too.
2. Successors are computed over letter classes, not letters: every atom is expanded into its
   "now / next" form (``F f = f | X F f``, ``f U g = g | (f & X(f U g))``), and the state is
   split on one proposition at a time (Shannon cofactors), only while some literal still
   mentions a proposition. Each leaf of that decision tree is a cube of letters with one
   successor residual; propositions that do not matter never multiply the work.
3. Progression reaches ``true`` exactly on informative prefixes. A prefix is *good* (every
   infinite extension satisfies the formula) when its residual is valid; for a co-safe residual
   that holds iff every infinite path from its state reaches ``true``. That set is the least
   fixpoint ``Good = {true} ∪ {q : every successor of q is in Good}``.
4. Good states become the accepting set and the DFA is minimised (Moore refinement in
   ``DFA.minimize``); all good states collapse into one accepting sink, and the states that cannot
   reach it are the rejecting (bad) ones.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from agents.errors import TlswarmError
from agents.logic.dfa import DFA
from agents.logic.parser import parse
from agents.logic.syntax import (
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
from agents.logic.syntax import propositions as formula_propositions

__all__ = ["MAX_PROPOSITIONS", "MAX_STATES", "TranslationError", "build_dfa", "to_dfa"]

#: The letter table has 2**k columns; beyond this the table itself would not fit in memory.
MAX_PROPOSITIONS = 16
#: Residual states explored before giving up (the DFA may be exponential in the formula).
MAX_STATES = 50_000

_TRUE = -2  # cofactor results that are not expansion ids
_FALSE = -1

Term = frozenset[int]  # a conjunction of atom ids
Dnf = frozenset[Term]  # a disjunction of terms; frozenset() is false, {frozenset()} is true
_DNF_TRUE: Dnf = frozenset({frozenset()})
_DNF_FALSE: Dnf = frozenset()


class TranslationError(TlswarmError):
    """A formula whose automaton is too large to build (too many propositions or states)."""


class _Translator:
    """One translation: interning tables for atoms and expansions, then the residual search."""

    def __init__(self, props: tuple[str, ...]) -> None:
        self.props = props
        self.bit = {p: 1 << i for i, p in enumerate(props)}
        # Atoms: non-Boolean formulas (literals, X, F, U) by id.
        self.atom_id: dict[Formula, int] = {}
        self.atoms: list[Formula] = []
        self.atom_pos: list[int] = []  # literal bit when the atom is a proposition
        self.atom_neg: list[int] = []  # literal bit when the atom is a negated proposition
        self.atom_exp: list[int | None] = []  # expansion id (or _TRUE/_FALSE), lazily
        # Payloads of X obligations: formulas, with their DNF over atom ids.
        self.payload_id: dict[Formula, int] = {}
        self.payload_dnf: list[Dnf] = []
        # Expansions: frozensets of (pos_bits, neg_bits, frozenset of payload ids).
        self.exp_id: dict[frozenset, int] = {}
        self.exps: list[frozenset] = []
        self.exp_lits: list[int] = []
        self.cofactor_cache: dict[tuple[int, int, bool], int] = {}
        self.exp_dnf_cache: dict[int, Dnf] = {}
        self.leaf_cache: dict[frozenset, Dnf] = {}
        self.dnf_cache: dict[Formula, Dnf] = {}

    # -- atoms and DNF over atoms -------------------------------------------------------
    def atom(self, f: Formula) -> int:
        i = self.atom_id.get(f)
        if i is None:
            i = len(self.atoms)
            self.atom_id[f] = i
            self.atoms.append(f)
            self.atom_pos.append(self.bit[f.name] if isinstance(f, Prop) else 0)
            self.atom_neg.append(self.bit[f.name] if isinstance(f, NotProp) else 0)
            self.atom_exp.append(None)
        return i

    def dnf(self, f: Formula) -> Dnf:
        """The canonical DNF of ``f`` over atom ids."""
        cached = self.dnf_cache.get(f)
        if cached is not None:
            return cached
        if isinstance(f, Const):
            result = _DNF_TRUE if f.value else _DNF_FALSE
        elif isinstance(f, Or):
            result = self.absorb(t for a in f.args for t in self.dnf(a))
        elif isinstance(f, And):
            result = _DNF_TRUE
            for a in f.args:
                result = self.product(result, self.dnf(a))
        else:
            result = frozenset({frozenset({self.atom(f)})})
        self.dnf_cache[f] = result
        return result

    def consistent(self, term: Term) -> bool:
        pos = neg = 0
        for a in term:
            pos |= self.atom_pos[a]
            neg |= self.atom_neg[a]
        return not pos & neg

    def absorb(self, terms) -> Dnf:
        """Drop contradictory terms and terms that contain another term (t | (t & u) = t)."""
        unique = sorted({t for t in terms if self.consistent(t)}, key=len)
        if unique and not unique[0]:
            return _DNF_TRUE
        kept: list[Term] = []
        for t in unique:
            if not any(k <= t for k in kept):
                kept.append(t)
        return frozenset(kept)

    def product(self, d1: Dnf, d2: Dnf) -> Dnf:
        if d1 == _DNF_TRUE:
            return d2
        if d2 == _DNF_TRUE:
            return d1
        return self.absorb(t1 | t2 for t1 in d1 for t2 in d2)

    # -- expansions: the "now" literals and "next" obligations of an atom ----------------
    def payload(self, f: Formula) -> int:
        i = self.payload_id.get(f)
        if i is None:
            i = len(self.payload_dnf)
            self.payload_id[f] = i
            self.payload_dnf.append(self.dnf(f))
        return i

    def expand(self, f: Formula) -> set[tuple[int, int, frozenset[int]]]:
        """``f`` as a set of (positive literals, negative literals, X obligations) terms."""
        if isinstance(f, Const):
            return {(0, 0, frozenset())} if f.value else set()
        if isinstance(f, Prop):
            return {(self.bit[f.name], 0, frozenset())}
        if isinstance(f, NotProp):
            return {(0, self.bit[f.name], frozenset())}
        if isinstance(f, Or):
            return set().union(*(self.expand(a) for a in f.args))
        if isinstance(f, And):
            result = {(0, 0, frozenset())}
            for a in f.args:
                result = _cross(result, self.expand(a))
            return result
        if isinstance(f, Next):
            return {(0, 0, frozenset({self.payload(f.arg)}))}
        if isinstance(f, Eventually):
            return self.expand(f.arg) | {(0, 0, frozenset({self.payload(f)}))}
        if isinstance(f, Until):
            stay = _cross(self.expand(f.left), {(0, 0, frozenset({self.payload(f)}))})
            return self.expand(f.right) | stay
        raise TypeError(f"not an scLTL formula: {f!r}")  # pragma: no cover

    def intern_exp(self, triples) -> int:
        exp = frozenset(triples)
        if not exp:
            return _FALSE
        if (0, 0, frozenset()) in exp:
            return _TRUE
        i = self.exp_id.get(exp)
        if i is None:
            i = len(self.exps)
            self.exp_id[exp] = i
            self.exps.append(exp)
            lits = 0
            for p, n, _ in exp:
                lits |= p | n
            self.exp_lits.append(lits)
        return i

    def atom_expansion(self, a: int) -> int:
        e = self.atom_exp[a]
        if e is None:
            e = self.intern_exp(self.expand(self.atoms[a]))
            self.atom_exp[a] = e
        return e

    def cofactor(self, e: int, bit: int, value: bool) -> int:
        """Expansion ``e`` with the proposition ``bit`` fixed to ``value``."""
        key = (e, bit, value)
        r = self.cofactor_cache.get(key)
        if r is None:
            if value:
                triples = ((p & ~bit, n, x) for p, n, x in self.exps[e] if not n & bit)
            else:
                triples = ((p, n & ~bit, x) for p, n, x in self.exps[e] if not p & bit)
            r = self.intern_exp(triples)
            self.cofactor_cache[key] = r
        return r

    def exp_dnf(self, e: int) -> Dnf:
        """The residual of a literal-free expansion: OR over terms of AND of their payloads."""
        d = self.exp_dnf_cache.get(e)
        if d is None:
            parts = []
            for _, _, obligations in self.exps[e]:
                conj = _DNF_TRUE
                for pid in obligations:
                    conj = self.product(conj, self.payload_dnf[pid])
                parts.append(conj)
            d = self.absorb(t for part in parts for t in part)
            self.exp_dnf_cache[e] = d
        return d

    # -- one state's transitions -------------------------------------------------------
    def node_of(self, state: Dnf) -> frozenset[frozenset[int]] | Dnf:
        """The state as OR of ANDs of expansion ids (or the DNF constant it reduces to)."""
        terms = set()
        for term in state:
            exps = set()
            for a in term:
                e = self.atom_expansion(a)
                if e == _FALSE:
                    break
                if e != _TRUE:
                    exps.add(e)
            else:
                if not exps:
                    return _DNF_TRUE
                terms.add(frozenset(exps))
        return frozenset(terms) if terms else _DNF_FALSE

    def leaf(self, node: frozenset[frozenset[int]]) -> Dnf:
        d = self.leaf_cache.get(node)
        if d is None:
            parts = []
            for term in node:
                conj = _DNF_TRUE
                for e in term:
                    conj = self.product(conj, self.exp_dnf(e))
                    if not conj:
                        break
                parts.append(conj)
            d = self.absorb(t for part in parts for t in part)
            self.leaf_cache[node] = d
        return d

    def transitions(self, state: Dnf) -> list[tuple[int, int, Dnf]]:
        """Cubes ``(mask, value, successor)`` partitioning the letters read in ``state``."""
        out: list[tuple[int, int, Dnf]] = []
        start = self.node_of(state) if state not in (_DNF_TRUE, _DNF_FALSE) else state
        stack: list[tuple[frozenset, int, int]] = [(start, 0, 0)]
        while stack:
            node, mask, value = stack.pop()
            if node == _DNF_TRUE or not node:
                out.append((mask, value, node if node else _DNF_FALSE))
                continue
            lits = 0
            for term in node:
                for e in term:
                    lits |= self.exp_lits[e]
            if not lits:
                out.append((mask, value, self.leaf(node)))
                continue
            bit = lits & -lits  # split on the lowest proposition that still matters
            for val in (True, False):
                stack.append((self._split(node, bit, val), mask | bit, value | (bit if val else 0)))
        return out

    def _split(self, node: frozenset[frozenset[int]], bit: int, val: bool) -> frozenset:
        terms = set()
        for term in node:
            exps = set()
            for e in term:
                if self.exp_lits[e] & bit:
                    e = self.cofactor(e, bit, val)
                    if e == _FALSE:
                        break
                    if e == _TRUE:
                        continue
                exps.add(e)
            else:
                if not exps:
                    return _DNF_TRUE
                terms.add(frozenset(exps))
        return frozenset(terms) if terms else _DNF_FALSE


def _cross(a: set, b: set) -> set:
    """Conjunction of two expansion term sets, dropping terms that need ``p`` and ``!p``."""
    out = set()
    for p1, n1, x1 in a:
        for p2, n2, x2 in b:
            p, n = p1 | p2, n1 | n2
            if not p & n:
                out.add((p, n, x1 | x2))
    return out


def _good_states(successors: list[set[int]], true_state: int | None) -> set[int]:
    """Least fixpoint of Good = {true} ∪ {q : all successors in Good} (backward counting)."""
    if true_state is None:
        return set()
    preds: list[list[int]] = [[] for _ in successors]
    pending = [len(s) for s in successors]
    for q, succ in enumerate(successors):
        for r in succ:
            preds[r].append(q)
    good = {true_state}
    queue = [true_state]
    while queue:
        r = queue.pop()
        for q in preds[r]:
            if q in good:
                continue
            pending[q] -= 1
            if pending[q] == 0:
                good.add(q)
                queue.append(q)
    return good


def to_dfa(
    formula: Formula | str,
    propositions: Sequence[str] | None = None,
    *,
    max_states: int = MAX_STATES,
) -> DFA:
    """The minimal complete DFA over 2^AP accepting exactly the good prefixes of ``formula``.

    AP is the sorted union of the formula's propositions and ``propositions``; letters are
    bitmasks over AP (see :class:`~agents.logic.dfa.DFA`). The one accepting state is the
    good sink; ``DFA.rejecting`` holds the bad states (no good prefix reachable).
    """
    f = parse(formula) if isinstance(formula, str) else formula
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
    letters = np.arange(1 << len(props), dtype=np.int64)
    initial = tr.dnf(f)
    index: dict[Dnf, int] = {initial: 0}
    order: list[Dnf] = [initial]
    rows: list[np.ndarray] = []
    successors: list[set[int]] = []
    for state in order:  # ``order`` grows while we walk it: breadth-first exploration
        row = np.empty(letters.size, dtype=np.int32)
        succ_ids: set[int] = set()
        for mask, value, succ in tr.transitions(state):
            j = index.get(succ)
            if j is None:
                j = len(order)
                if j >= max_states:
                    raise TranslationError(
                        f"the automaton of {str(f)!r} has more than {max_states} states"
                    )
                index[succ] = j
                order.append(succ)
            succ_ids.add(j)
            if mask == 0:
                row[:] = j
            else:
                row[(letters & mask) == value] = j
        rows.append(row)
        successors.append(succ_ids)
    good = _good_states(successors, index.get(_DNF_TRUE))
    dfa = DFA(propositions=props, delta=np.stack(rows), initial=0, accepting=good)
    return dfa.minimize()


def build_dfa(text: str) -> DFA:
    """``to_dfa(parse(text))``: the DFA of good prefixes of a formula given as text."""
    return to_dfa(parse(text))
