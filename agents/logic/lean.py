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
    conj,
)
from tlswarm.agents.logic.syntax import propositions as formula_propositions

__all__ = ["NodeImplication", "compile_formula", "explore", "independent_parts", "lean_rows"]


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


# Node kinds of a compiled formula.
_TRUE, _FALSE, _PROP, _NOT, _NEXT, _EV, _UNTIL, _AND, _OR = range(9)
_CONSTANT = 1 << 40  # in _Nodes.reads: a constant below (propositions are at most 24 bits)
_KINDS: dict[type, int] = {
    Const: _TRUE,  # or _FALSE, by its value
    Prop: _PROP,
    NotProp: _NOT,
    Next: _NEXT,
    Eventually: _EV,
    Until: _UNTIL,
    And: _AND,
    Or: _OR,
}


class _Nodes:
    """A formula compiled to hash-consed integer nodes: equal sub-formulas get one id, so
    equality is ``==`` on ints and no formula is hashed again (their ``__hash__`` is Python
    code, and the implication rules ask thousands of pairs)."""

    def __init__(self, f: Formula, bit: dict[str, int]) -> None:
        self.kind: list[int] = []
        self.left: list[int] = []  # the argument of X and F; the left side of U
        self.right: list[int] = []  # the right side of U
        self.args: list[tuple[int, ...]] = []  # the operands of & and |
        self.bit: list[int] = []  # the proposition's bit of a literal
        self.formulas: list[Formula] = []  # one formula per node (for the fallback)
        # The literal bits a node reads below it, and _CONSTANT if a constant is below it.
        self.reads: list[int] = []
        self.keys: dict[tuple[int, str, tuple[int, ...]], int] = {}
        self.node_of: dict[int, int] = {}  # id(formula) -> node; formulas outlive the call
        self._bit = bit
        try:
            self.root = self._visit(f)
        except RecursionError:  # nested too deep for recursion: the explicit stack
            self.root = self._walk(f)

    def _visit(self, g: Formula) -> int:
        """The node of ``g``, its children first (by recursion: one visit per formula)."""
        node = self.node_of.get(id(g))
        if node is not None:
            return node
        kind = _KINDS.get(type(g), -1)
        ids: tuple[int, ...]
        if kind >= _AND:
            ids = tuple([self._visit(c) for c in g.args])  # type: ignore[attr-defined]
        elif kind == _UNTIL:
            ids = (self._visit(g.left), self._visit(g.right))  # type: ignore[attr-defined]
        elif kind >= _NEXT:
            ids = (self._visit(g.arg),)  # type: ignore[attr-defined]
        else:
            ids = ()
        return self._add(g, kind, ids)

    def _add(self, g: Formula, kind: int, ids: tuple[int, ...]) -> int:
        """Intern the node of ``g`` (of ``kind``, children ``ids``) and remember ``g``'s."""
        if kind == _TRUE:
            kind = _TRUE if g.value else _FALSE  # type: ignore[attr-defined]
        elif kind < 0:  # pragma: no cover - every scLTL node is one of the kinds
            raise TypeError(f"not an scLTL formula: {g!r}")
        name = g.name if kind in (_PROP, _NOT) else ""  # type: ignore[attr-defined]
        key = (kind, name, ids)
        node = self.keys.get(key)
        if node is None:
            node = self.keys[key] = len(self.kind)
            self.kind.append(kind)
            self.left.append(ids[0] if kind in (_NEXT, _EV, _UNTIL) else -1)
            self.right.append(ids[1] if kind == _UNTIL else -1)
            self.args.append(ids if kind >= _AND else ())
            self.bit.append(self._bit[name] if name else 0)
            self.formulas.append(g)
            reads = self._bit[name] if name else _CONSTANT if kind <= _FALSE else 0
            for c in ids:
                reads |= self.reads[c]
            self.reads.append(reads)
        self.node_of[id(g)] = node
        return node

    def _walk(self, f: Formula) -> int:
        """:meth:`_visit` in post-order on an explicit stack (a task may nest hundreds deep)."""
        done = self.node_of
        stack = [f]
        while stack:
            g = stack[-1]
            if id(g) in done:
                stack.pop()
                continue
            kind = _KINDS.get(type(g), -1)
            children: tuple[Formula, ...]
            if kind >= _AND:
                children = g.args  # type: ignore[attr-defined]
            elif kind == _UNTIL:
                children = (g.left, g.right)  # type: ignore[attr-defined]
            elif kind >= _NEXT:
                children = (g.arg,)  # type: ignore[attr-defined]
            else:
                children = ()
            pending = [c for c in children if id(c) not in done]
            if pending:
                stack.extend(pending)
                continue
            stack.pop()
            self._add(g, kind, tuple([done[id(c)] for c in children]))
        return done[id(f)]


class NodeImplication:
    """``translate._implies`` on the nodes of one compiled formula, memoised per pair.

    Recursion over int nodes (equal sub-formulas are one node, so equality is ``==`` and
    nothing is hashed); a pair nested too deep for recursion is asked of the translator's
    explicit-stack version. Also answers for formula objects of the compiled tree
    (:meth:`formulas`), which is how the symbolic translator uses it.
    """

    def __init__(self, nodes: _Nodes, fallback: Implies) -> None:
        self.nodes = nodes
        self.fallback = fallback
        self.fallback_memo: dict[tuple[Formula, Formula], bool] = {}
        self.memo: dict[int, bool] = {}  # keyed by x << _SHIFT | y

    def formulas(self, x: Formula, y: Formula) -> bool:
        # By identity: every object of the compiled tree is alive, so its id is its own.
        node_of = self.nodes.node_of
        i, j = node_of.get(id(x)), node_of.get(id(y))
        if i is None or j is None:  # pragma: no cover - the translator's atoms are in the tree
            return self.fallback(x, y, self.fallback_memo)
        return self(i, j)

    def __call__(self, x: int, y: int) -> bool:
        try:
            return self.rec(x, y)
        except RecursionError:
            f = self.nodes.formulas
            return self.fallback(f[x], f[y], self.fallback_memo)

    def rec(self, x: int, y: int) -> bool:
        key = x << _SHIFT | y
        r = self.memo.get(key)
        if r is None:
            r = self.memo[key] = self.rules(x, y)
        return r

    def rules(self, x: int, y: int) -> bool:
        """The rules of ``translate._implies_rules``, in the same order, on nodes."""
        imp = self.rec
        nodes = self.nodes
        rx, ry = nodes.reads[x], nodes.reads[y]
        if not (rx & ry or (rx | ry) & _CONSTANT):
            # No common proposition and no constant: every rule below ends in a constant or
            # in two equal formulas, so none can apply (F p1 against F p2, say).
            return False
        kx, ky = nodes.kind[x], nodes.kind[y]
        if kx == _FALSE:
            return True
        if ky in (_TRUE, _FALSE):
            return ky == _TRUE
        if kx == _TRUE:
            return False
        if x == y:  # hash-consed: equal formulas are one node
            return True
        if kx == _OR:
            return all(imp(a, y) for a in nodes.args[x])
        if ky == _AND:
            return all(imp(x, b) for b in nodes.args[y])
        if kx == _AND and any(imp(a, y) for a in nodes.args[x]):
            return True
        if ky == _OR:
            return any(imp(x, b) for b in nodes.args[y])
        left, right = nodes.left, nodes.right
        if ky == _EV:  # x ⊨ g gives x ⊨ F g; F and U both imply F of their goal
            if imp(x, left[y]):
                return True
            if kx == _EV:  # F f ⊨ F g when f ⊨ g or f ⊨ F g
                return imp(left[x], left[y]) or imp(left[x], y)
            if kx == _UNTIL:
                return imp(right[x], left[y]) or imp(right[x], y)
            return False
        if ky == _UNTIL:  # U is monotone in both arguments
            if imp(x, right[y]):
                return True
            if kx == _UNTIL:
                return imp(left[x], left[y]) and imp(right[x], right[y])
            return False
        if ky == _NEXT:
            return kx == _NEXT and imp(left[x], left[y])
        return False


class _Lean:
    """One small translation: atoms, residuals and their operations, all per call."""

    def __init__(self, nodes: _Nodes, letters: int, implies: Implies) -> None:
        self.nodes = nodes
        self.letters = letters
        self.implies = NodeImplication(nodes, implies)
        size = len(nodes.kind)
        self.atom_of: list[int] = [-1] * size  # node -> atom id
        self.atoms: list[int] = []  # atom id -> node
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
        self.formula_cache: list[int] = [-1] * size  # node -> residual
        self.expansions: list[frozenset[Cube] | None] = [None] * size
        self.term_rows: dict[int, list[int]] = {}
        # What the symbolic translator's tables read: an atom's support is the literals of
        # its expansion, a term's the union of its atoms' (as long as no conjunction of its
        # atoms is false on every letter: ``false_term`` records that one was).
        self.atom_support: list[int] = []
        self.term_support: dict[int, int] = {}
        self.false_term = False
        self.false_any = False  # some term, even of one atom, is false on every letter

    # -- residuals ---------------------------------------------------------------------
    def intern(self, d: frozenset[int]) -> int:
        i = self.dnf_id.get(d)
        if i is None:
            i = len(self.dnfs)
            self.dnf_id[d] = i
            self.dnfs.append(d)
        return i

    def atom(self, node: int) -> int:
        i = self.atom_of[node]
        if i < 0:
            i = self.atom_of[node] = len(self.atoms)
            self.atoms.append(node)
            kind = self.nodes.kind[node]
            pos = self.nodes.bit[node] if kind == _PROP else 0
            neg = self.nodes.bit[node] if kind == _NOT else 0
            self.atom_pos.append(pos)
            self.atom_neg.append(neg)
            if pos or neg:
                self.literals |= 1 << i
            self.implied_by.append(1 << i)
            self.checked.append(1 << i)
            self.atom_rows.append(None)
            self.atom_support.append(0)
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
                if self.implies(atoms[low.bit_length() - 1], target):
                    found |= low
            self.implied_by[b] = found
            self.checked[b] |= among
        return self.implied_by[b] & among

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
        checked, implied_by = self.checked, self.implied_by
        while rest:
            low = rest & -rest
            rest ^= low
            b = low.bit_length() - 1
            if t & ~checked[b]:  # some pairs not asked yet
                if not self.implying(b, t):
                    return False
            elif not implied_by[b] & t:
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
                # a term covers every term it contains (the test without a call)
                tu = not u & ~t or covers(t, u)
                ut = not t & ~u or covers(u, t)
                if tu and ut:
                    return None
                if tu:
                    by[t] = u
                elif ut:
                    by[u] = t
        if any(k in by for k in by.values()):
            return None
        return self.intern(frozenset((da | db) - by.keys()))

    def formula(self, node: int) -> int:
        """The interned residual (canonical DNF) of a formula's node."""
        r = self.formula_cache[node]
        if r < 0:
            kind = self.nodes.kind[node]
            if kind in (_TRUE, _FALSE):
                r = TRUE_ID if kind == _TRUE else FALSE_ID
            elif kind in (_AND, _OR):
                op = self.disj if kind == _OR else self.conj
                first, *rest = self.nodes.args[node]
                r = self.formula(first)
                for a in rest:
                    r = op(r, self.formula(a))
            else:
                r = self.intern(frozenset({1 << self.atom(node)}))
            self.formula_cache[node] = r
        return r

    # -- expansions and letter rows ------------------------------------------------------
    def expand(self, node: int) -> frozenset[Cube]:
        """A node as a set of (positive literal bits, negative literal bits, next residual)."""
        r = self.expansions[node]
        if r is None:
            r = self.expansions[node] = frozenset(self._expand(node))
        return r

    def _expand(self, node: int) -> set[Cube] | frozenset[Cube]:
        nodes = self.nodes
        kind = nodes.kind[node]
        if kind in (_TRUE, _FALSE):
            return {(0, 0, TRUE_ID)} if kind == _TRUE else set()
        if kind == _PROP:
            return {(nodes.bit[node], 0, TRUE_ID)}
        if kind == _NOT:
            return {(0, nodes.bit[node], TRUE_ID)}
        if kind == _OR:
            return set[Cube]().union(*(self.expand(a) for a in nodes.args[node]))
        if kind == _AND:
            result: set[Cube] | frozenset[Cube] = {(0, 0, TRUE_ID)}
            for a in nodes.args[node]:
                result = self.cross(result, self.expand(a))
            return result
        if kind == _NEXT:
            return {(0, 0, self.formula(nodes.left[node]))}
        if kind == _EV:  # F f = f | X F f
            return self.expand(nodes.left[node]) | {(0, 0, self.formula(node))}
        # f U g = g | (f & X(f U g))
        stay = self.cross(self.expand(nodes.left[node]), {(0, 0, self.formula(node))})
        return self.expand(nodes.right[node]) | stay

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
            support = 0
            for p, n, x in sorted(self.expand(self.atoms[a])):
                merged[(p, n)] = self.disj(merged.get((p, n), FALSE_ID), x)
                support |= p | n
            self.atom_support[a] = support
            row = [FALSE_ID] * self.letters
            disj = self.disj
            for (p, n), x in sorted(merged.items()):
                for letter in range(self.letters):
                    if letter & p == p and not letter & n:
                        y = row[letter]
                        # disj(false, x) is x: decided here, not in a call per letter
                        row[letter] = x if y == FALSE_ID else disj(y, x)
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
                row = self.conj_rows(first, self.term_row(term ^ low))
                if FALSE_ID == min(row) == max(row):
                    self.false_term = True
            self.term_rows[term] = row
        return row

    def support(self, state: int) -> int:
        """The propositions the symbolic translator's table of ``state`` reads."""
        if state in (TRUE_ID, FALSE_ID):
            return 0
        out = 0
        for term in self.dnfs[state]:
            s = self.term_support.get(term)
            if s is None:
                s = 0
                for a in _bits(term):
                    self.atom_row(a)  # computes the atom's support
                    s |= self.atom_support[a]
                self.term_support[term] = s
            out |= s
        return out

    # The two row operations decide constants, equal ids and cached pairs inline: per
    # letter a call of conj/disj cost more than the lookup itself.
    def conj_rows(self, ra: list[int], rb: list[int]) -> list[int]:
        cache, conj = self.and_cache, self.conj
        out = []
        for x, y in zip(ra, rb, strict=True):
            if x > y:
                x, y = y, x
            if x in (y, TRUE_ID):
                out.append(y)
            elif x == FALSE_ID:
                out.append(FALSE_ID)
            else:
                r = cache.get(x << _SHIFT | y)
                out.append(conj(x, y) if r is None else r)
        return out

    def disj_rows(self, ra: list[int], rb: list[int]) -> list[int]:
        cache, disj = self.or_cache, self.disj
        out = []
        for x, y in zip(ra, rb, strict=True):
            if x > y:
                x, y = y, x
            if x in (y, FALSE_ID):
                out.append(y)
            elif x == TRUE_ID:
                out.append(TRUE_ID)
            else:
                r = cache.get(x << _SHIFT | y)
                out.append(disj(x, y) if r is None else r)
        return out

    def successors(self, state: int) -> list[int]:
        """The residual after each letter: the disjunction of the terms' rows."""
        if state in (TRUE_ID, FALSE_ID):
            return [state] * self.letters
        terms = sorted(self.dnfs[state])
        row = self.term_row(terms[0])
        if FALSE_ID == min(row) == max(row):
            self.false_any = True
        for t in terms[1:]:
            other = self.term_row(t)
            if FALSE_ID == min(other) == max(other):
                self.false_any = True
            row = self.disj_rows(row, other)
        return row


def independent_parts(f: Formula) -> list[tuple[tuple[str, ...], Formula]] | None:
    """A conjunction's arguments grouped by shared propositions, when there are at least
    two groups: ``[(the group's propositions, the conjunction of its arguments), ...]``."""
    if not isinstance(f, And):
        return None
    groups: list[tuple[set[str], list[Formula]]] = []
    for arg in f.args:
        names = set(formula_propositions(arg))
        if not names:
            return None
        touching = [g for g in groups if g[0] & names]
        for g in touching:
            groups.remove(g)
            names |= g[0]
        groups.append((names, [a for g in touching for a in g[1]] + [arg]))
    if len(groups) < 2:
        return None
    return [
        (tuple(sorted(names)), args[0] if len(args) == 1 else conj(*args)) for names, args in groups
    ]


def explore(
    part: Formula, names: tuple[str, ...], *, max_states: int, implies: Implies
) -> tuple[list[list[int]], int, int, list[int]] | None:
    """One part of a product for the symbolic translator: (its residual states' rows over
    its own letters, the state of true, of false, each state's symbolic support), or
    ``None`` (a constant inside, too many states, or supports that depend on fold order)."""
    nodes = _Nodes(part, {p: 1 << i for i, p in enumerate(names)})
    if nodes.reads[nodes.root] & _CONSTANT:
        return None

    def too_many() -> NoReturn:
        raise _TooBig

    supports: list[int] = []
    letters = 1 << len(names)
    try:
        found = _explore(
            nodes,
            letters,
            max_states=max_states,
            max_cells=max_states * letters,
            implies=implies,
            too_many=too_many,
            supports=supports,
            supports_past=-1,
            strict=True,
        )
    except _TooBig:
        return None
    return None if found is None else (*found, supports)


class _TooBig(Exception):
    """A conjunct's own automaton is larger than the product may be: translate directly."""


def compile_formula(f: Formula, props: tuple[str, ...]) -> _Nodes:
    """``f`` as hash-consed integer nodes, literals as bits over ``props``."""
    return _Nodes(f, {p: 1 << i for i, p in enumerate(props)})


def _explore(
    nodes: _Nodes,
    letters: int,
    *,
    max_states: int,
    max_cells: int,
    implies: Implies,
    too_many: Callable[[], NoReturn],
    supports: list[int] | None = None,
    supports_past: int = 0,
    strict: bool = False,
) -> tuple[list[list[int]], int, int] | None:
    """Breadth-first exploration of the residuals: (each state's successor per letter, the
    state of ``true``, the state of ``false``; -1 when unreachable), ``None`` past
    ``max_cells`` cells, and ``too_many()`` past ``max_states`` states. With ``supports``
    and more than ``supports_past`` cells, each state's symbolic support is appended to it,
    and ``None`` is also the answer when a term's conjunction is false on every letter (its
    symbolic support depends on the order the translator folds its atoms in); ``strict``:
    also when a term of one atom is (in a product it meets others' atoms)."""
    tr = _Lean(nodes, letters, implies)
    initial = tr.formula(nodes.root)
    state_of = {initial: 0}
    order = [initial]
    full: list[list[int]] = []
    for residual in order:  # grows while walked
        out = []
        for r in tr.successors(residual):
            s = state_of.get(r)
            if s is None:
                s = state_of[r] = len(order)
                order.append(r)
                if s >= max_states:
                    too_many()
                if (s + 1) * letters > max_cells:
                    return None
            out.append(s)
        full.append(out)
    if supports is not None and len(order) * letters > supports_past:
        supports.extend(tr.support(r) for r in order)
        if tr.false_term or (strict and tr.false_any):
            return None
    return full, state_of.get(TRUE_ID, -1), state_of.get(FALSE_ID, -1)


def _flat(args: list[Formula]) -> bool:
    """Whether a part is one literal or ``F`` of one: its residuals are single atoms, and
    translating the whole conjunction directly costs less than a part's own exploration."""
    if len(args) != 1:
        return False
    f = args[0]
    if isinstance(f, Eventually):
        f = f.arg
    return isinstance(f, Prop | NotProp)


def _independent_parts(f: Formula) -> list[tuple[tuple[str, ...], Formula]] | None:
    """A conjunction's arguments grouped by shared propositions, when there are at least
    two groups and not all are flat: ``[(the group's propositions, the conjunction of its
    arguments), ...]``."""
    if not isinstance(f, And) or all(_flat([a]) for a in f.args):
        return None
    parts = independent_parts(f)
    if parts is None or all(_flat([part]) for _, part in parts):
        return None
    return parts


def _product_rows(
    parts: list[tuple[tuple[str, ...], Formula]],
    props: tuple[str, ...],
    *,
    max_states: int,
    budget: int,
    implies: Implies,
    too_many: Callable[[], NoReturn],
) -> tuple[list[list[int]], int] | None:
    """The residual states of a conjunction of parts over disjoint propositions, as tuples
    of the parts' residual states (:func:`lean_rows`).

    Parts over disjoint propositions and without constants share no atom and no
    implication (every rule of the implication test needs a common literal or a
    constant), so the translator's residual of the conjunction is the product of the
    parts' residuals, and ``false`` as soon as one part is false: the same states, counted
    the same way against ``max_states`` and ``budget``, found without re-canonicalising
    products. Raises :class:`_TooBig` when a part alone has more states than the budget
    allows the whole.
    """
    letters = 1 << len(props)
    cap = budget // letters + 2
    position = {p: i for i, p in enumerate(props)}
    grown: list[list[list[int]]] = []  # per part: per state, its successor per full letter
    trues: list[int] = []
    starts_false = False

    def part_too_big() -> NoReturn:
        raise _TooBig

    for names, part in parts:
        nodes = _Nodes(part, {p: 1 << i for i, p in enumerate(names)})
        if _TRUE in nodes.kind or _FALSE in nodes.kind:
            raise _TooBig  # a constant inside: implications may cross parts
        found = _explore(
            nodes,
            1 << len(names),
            max_states=cap,
            max_cells=1 << 62,
            implies=implies,
            too_many=part_too_big,
        )
        assert found is not None  # no cell bound
        rows, true_state, false_state = found
        starts_false = starts_false or false_state == 0
        bits = [position[p] for p in names]
        local = [
            sum(1 << j for j, b in enumerate(bits) if letter >> b & 1) for letter in range(letters)
        ]
        grown.append(
            [[-1 if x == false_state else x for x in map(row.__getitem__, local)] for row in rows]
        )
        trues.append(true_state)
    dead = (-1,)
    initial = dead if starts_false else tuple(0 for _ in parts)
    state_of = {initial: 0}
    order = [initial]
    full: list[list[int]] = []
    for state in order:  # grows while walked
        out = []
        if state == dead:
            out = [state_of[dead]] * letters
        else:
            for succ in zip(*[g[q] for g, q in zip(grown, state, strict=True)], strict=True):
                key = dead if -1 in succ else succ
                s = state_of.get(key)
                if s is None:
                    s = state_of[key] = len(order)
                    order.append(key)
                    if s >= max_states:
                        too_many()
                    if (s + 1) * letters > budget:
                        return None
                out.append(s)
        full.append(out)
    return full, state_of.get(tuple(trues), -1)


def lean_rows(
    f: Formula,
    props: tuple[str, ...],
    *,
    max_states: int,
    budget: int,
    medium: int,
    implies: Implies,
    too_many: Callable[[], NoReturn],
) -> tuple[list[list[int]], int, list[int] | None] | None:
    """The residual states of ``f`` explored with explicit letters: (each state's successor
    per letter, states numbered in discovery order from the initial one 0; the state of
    ``true``, -1 if unreachable; ``None`` or, past ``budget`` cells (states x 2**k), each
    state's symbolic support, which the symbolic translator's local tables read).

    ``None`` when more than ``medium`` cells would be needed (a conjunction of independent
    parts: more than ``budget``), or when the symbolic supports cannot be told (see
    :func:`_explore`). ``too_many()`` raises the translator's error when more than
    ``max_states`` residual states are found.
    """
    parts = _independent_parts(f)
    if parts is not None:
        try:
            found = _product_rows(
                parts,
                props,
                max_states=max_states,
                budget=budget,
                implies=implies,
                too_many=too_many,
            )
            return None if found is None else (found[0], found[1], None)
        except _TooBig:
            pass  # translate the conjunction as one formula
    letters = 1 << len(props)
    supports: list[int] = []
    explored = _explore(
        _Nodes(f, {p: 1 << i for i, p in enumerate(props)}),
        letters,
        max_states=max_states,
        max_cells=max(budget, medium),
        implies=implies,
        too_many=too_many,
        supports=supports,
        supports_past=budget,
    )
    if explored is None:
        return None
    full = explored[0]
    return full, explored[1], None if len(full) * letters <= budget else supports
