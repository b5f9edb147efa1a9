"""Short propositional guards for sets of letters: prime implicants and a greedy cover."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from functools import cache

import numpy as np

from tlswarm.agents.logic.dfa import DFA

__all__ = ["cubes", "guard", "labelled_edges"]

Cube = tuple[int, int]  # (care mask, value): the letters x with x & care == value

#: Above this many relevant propositions the prime implicants (up to 3**k of them) are too
#: many to list, and the Minato-Morreale irredundant cover is used instead.
_QM_LIMIT = 8


def _relevant(letters: frozenset[int], k: int) -> int:
    """Bits whose value changes membership for some letter (the others are don't-cares)."""
    mask = 0
    for i in range(k):
        b = 1 << i
        if any((x ^ b) not in letters for x in letters):
            mask |= b
    return mask


def _primes(minterms: set[int], care: int) -> set[Cube]:
    """Quine-McCluskey: merge cubes differing in one cared-for bit until nothing merges."""
    current = {(care, m) for m in minterms}
    primes: set[Cube] = set()
    while current:
        merged: set[Cube] = set()
        following: set[Cube] = set()
        for c, v in current:
            rest = c
            while rest:
                b = rest & -rest
                rest ^= b
                if not v & b and (c, v | b) in current:
                    following.add((c & ~b, v))
                    merged.add((c, v))
                    merged.add((c, v | b))
        primes |= current - merged
        current = following
    return primes


def _cover(minterms: set[int], primes: set[Cube]) -> list[Cube]:
    """Essential primes, then greedily the prime covering most uncovered minterms."""
    covers = {p: {m for m in minterms if m & p[0] == p[1]} for p in primes}
    owners: dict[int, list[Cube]] = {m: [] for m in minterms}
    for p in sorted(primes):
        for m in covers[p]:
            owners[m].append(p)
    chosen: list[Cube] = []
    uncovered = set(minterms)
    for m in sorted(minterms):
        if len(owners[m]) == 1 and owners[m][0] not in chosen:
            chosen.append(owners[m][0])
            uncovered -= covers[owners[m][0]]
    while uncovered:
        best = max(
            primes,
            key=lambda p: (len(covers[p] & uncovered), -p[0].bit_count(), -p[0], -p[1]),
        )
        chosen.append(best)
        uncovered -= covers[best]
    # Drop primes made redundant by later picks.
    for p in list(chosen):
        others = set().union(*(covers[q] for q in chosen if q != p))
        if covers[p] <= others:
            chosen.remove(p)
    return chosen


def _isop(
    lower: int,
    upper: int,
    variables: list[int],
    n: int,
    memo: dict[tuple[int, int, int], tuple[list[Cube], int]],
) -> tuple[list[Cube], int]:
    """Minato-Morreale irredundant sum of products of truth tables (ints of 2**n bits)."""
    key = (lower, upper, len(variables))
    if key in memo:
        return memo[key]
    full = (1 << (1 << n)) - 1
    if lower == 0:
        return [], 0
    if upper == full:
        return [(0, 0)], full
    i = variables[0]
    rest = variables[1:]
    shift = 1 << i
    ones = _var_mask(i, n)
    zeros = full & ~ones

    def cofactor(f: int, value: bool) -> int:
        part = f & (ones if value else zeros)
        return part | (part >> shift if value else part << shift)

    l0, l1 = cofactor(lower, False), cofactor(lower, True)
    u0, u1 = cofactor(upper, False), cofactor(upper, True)
    c0, f0 = _isop(l0 & ~u1 & full, u0, rest, n, memo)
    c1, f1 = _isop(l1 & ~u0 & full, u1, rest, n, memo)
    ld = (l0 & ~f0 & full) | (l1 & ~f1 & full)
    cd, fd = _isop(ld, u0 & u1, rest, n, memo)
    bit = 1 << i
    result = [(c | bit, v) for c, v in c0] + [(c | bit, v | bit) for c, v in c1] + cd
    memo[key] = (result, (f0 & zeros) | (f1 & ones) | fd)
    return memo[key]


@cache
def _var_mask(i: int, n: int) -> int:
    """Truth-table bits of the minterms where variable ``i`` is true: blocks of 2**i ones."""
    width = 1 << i
    block = ((1 << width) - 1) << width
    mask = 0
    for start in range(0, 1 << n, 2 * width):
        mask |= block << start
    return mask


def cubes(letters: Iterable[int], k: int) -> list[Cube]:
    """A small set of cubes whose union is exactly ``letters`` (bitmasks over ``k`` bits)."""
    full = 1 << k
    chosen = frozenset(int(x) for x in letters)
    if any(not 0 <= x < full for x in chosen):
        raise ValueError(f"letters must lie in 0..{full - 1}")
    if not chosen:
        return []
    if len(chosen) == full:
        return [(0, 0)]
    care = _relevant(chosen, k)
    minterms = {x & care for x in chosen}
    variables = [i for i in range(k) if care >> i & 1]
    if len(variables) <= _QM_LIMIT:
        return _cover(minterms, _primes(minterms, care))
    # Truth table over the relevant variables only, renumbered 0..r-1.
    r = len(variables)
    table = 0
    for m in minterms:
        local = sum(1 << j for j, i in enumerate(variables) if m >> i & 1)
        table |= 1 << local
    local_cubes, _ = _isop(table, table, list(range(r)), r, {})
    out = []
    for c, v in local_cubes:
        gc = sum(1 << variables[j] for j in range(r) if c >> j & 1)
        gv = sum(1 << variables[j] for j in range(r) if v >> j & 1)
        out.append((gc, gv))
    return out


def _cube_text(cube: Cube, propositions: Sequence[str]) -> str:
    care, value = cube
    lits = [(p if value >> i & 1 else f"!{p}") for i, p in enumerate(propositions) if care >> i & 1]
    return " & ".join(lits) if lits else "true"


def guard(letters: Iterable[int], propositions: Sequence[str]) -> str:
    """A propositional formula over ``propositions`` true exactly on ``letters``.

    Letters are bitmasks (bit ``i`` = ``propositions[i]`` holds). The text is ``true``,
    ``false``, a conjunction of literals (``a & !b``) or a disjunction of them
    (``(a & !b) | c``), and parses with :func:`agents.logic.parser.parse`.
    """
    found = cubes(letters, len(propositions))
    if not found:
        return "false"
    texts = sorted((_cube_text(c, propositions) for c in found), key=lambda t: (t.count("&"), t))
    if len(texts) == 1:
        return texts[0]
    return " | ".join(f"({t})" if "&" in t else t for t in texts)


def labelled_edges(dfa: DFA) -> list[tuple[int, int, str]]:
    """``(from, to, guard)`` for every pair of states joined by some letter, sorted.

    One edge per (from, to) pair; its guard covers exactly the letters that lead from one to
    the other. ``dfa`` is an :class:`agents.logic.dfa.DFA`.

    Most edges of a task's automaton are taken on a cube of letters (a conjunction of
    literals). Those are recognised with numpy per state (a letter set is a cube iff its size
    is 2 to the number of bits that vary across it), which keeps ``tlswarm dfa`` on
    ``F p1 & ... & F p11`` (177,147 edges) from running Quine-McCluskey once per edge; other
    sets go through :func:`guard`.
    """
    props = dfa.propositions
    k = len(props)
    letters = np.arange(1 << k, dtype=np.int64)
    edges: list[tuple[int, int, str]] = []
    for q in range(dfa.num_states):
        row = dfa.delta[q]
        order = np.argsort(row, kind="stable")
        targets, starts, counts = np.unique(row[order], return_index=True, return_counts=True)
        members = letters[order]
        all_and = np.bitwise_and.reduceat(members, starts)
        all_or = np.bitwise_or.reduceat(members, starts)
        varying = all_or & ~all_and
        for r, lo, n, fixed_one, vary in zip(
            targets.tolist(),
            starts.tolist(),
            counts.tolist(),
            all_and.tolist(),
            varying.tolist(),
            strict=True,
        ):
            if n == 1 << vary.bit_count():
                care = ((1 << k) - 1) & ~vary
                edges.append((q, r, _cube_text((care, fixed_one), props)))
            else:
                edges.append((q, r, guard(members[lo : lo + n].tolist(), props)))
    return edges
