"""Exact finite-horizon value of a grid MOMDP by expectimax over the belief tree (test oracle).

Written from the problem's primitives (free mask, labels, DFA, placements, slip, sensor rates,
a visibility function) without the model or solver of ``momdp``/``momdp_solve``, so that it
checks both. Exponential in the horizon; memoised on (cell, DFA state, steps, belief).
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Mapping, Sequence
from functools import cache

from tlswarm.agents.logic.dfa import DFA
from tlswarm.core.grid import MOVES, Cell

Placement = Mapping[Cell, frozenset[str]]


def belief_tree_value(
    *,
    free: Sequence[Sequence[bool]],
    labels: Mapping[Cell, frozenset[str]],
    dfa: DFA,
    placements: Sequence[tuple[Placement, float]],
    slip: float,
    false_positive: float,
    false_negative: float,
    visible: Callable[[Cell], Sequence[Cell]],
    start: Cell,
    horizon: int,
    confusion: Mapping[str, Mapping[str, float]] | None = None,
) -> float:
    """Max over policies of P(the word of true labels reaches an accepting state within
    ``horizon`` moves), the start cell's reading (tick 0) included in what the robot knows.

    ``labels`` are the certain labels; placement ``h`` adds its labels on its cells. Uncertain
    propositions are those any placement puts somewhere; they are read at every visible cell
    that some placement may hold them on, own cell exactly, others with the given rates.
    ``confusion`` ({true class: {observed class: p}}, "none" for a cell without a class)
    replaces the rates: each visible candidate cell reports one class.
    """
    rows, cols = len(free), len(free[0])
    nh = len(placements)
    uncertain = sorted({p for pl, _ in placements for names in pl.values() for p in names})
    cand = sorted({c for pl, _ in placements for c in pl})

    def label(h: int, cell: Cell) -> frozenset[str]:
        return frozenset(labels.get(cell, frozenset())) | placements[h][0].get(cell, frozenset())

    def letter(h: int, cell: Cell) -> int:
        return dfa.letter(label(h, cell))

    def class_probs(cell: Cell, h: int) -> dict[tuple[str, ...], float]:
        """Distribution of the class read at each visible candidate cell under h."""
        assert confusion is not None
        seen = [v for v in visible(cell) if v in cand]
        out: dict[tuple[str, ...], float] = {}
        for obs in itertools.product(sorted(confusion), repeat=len(seen)):
            pr = 1.0
            for v, o in zip(seen, obs, strict=True):
                here = [p for p in placements[h][0].get(v, frozenset()) if p in confusion]
                true = here[0] if here else "none"
                pr *= float(true == o) if v == cell else confusion[true].get(o, 0.0)
            if pr > 0:
                out[obs] = pr
        return out

    def obs_probs(cell: Cell, h: int) -> dict:
        """Distribution of the reading bits (visible candidate, uncertain label) under h."""
        if confusion is not None:
            return class_probs(cell, h)
        pairs = [(v, p) for v in visible(cell) if v in cand for p in uncertain]
        out: dict[tuple[bool, ...], float] = {}
        for bits in itertools.product((False, True), repeat=len(pairs)):
            pr = 1.0
            for (v, p), bit in zip(pairs, bits, strict=True):
                has = p in placements[h][0].get(v, frozenset())
                fp, fn = (0.0, 0.0) if v == cell else (false_positive, false_negative)
                pr *= (1 - fn if bit else fn) if has else (fp if bit else 1 - fp)
            if pr > 0:
                out[bits] = pr
        return out

    def split(cell: Cell, q_of: dict[int, int], w: dict[int, float]):
        """Branches (q, weights) after arriving at ``cell`` and reading: one per observation."""
        branches: dict[tuple[int, tuple], dict[int, float]] = {}
        for h, p in w.items():
            for o, po in obs_probs(cell, h).items():
                key = (q_of[h], o)
                branches.setdefault(key, {})
                branches[key][h] = branches[key].get(h, 0.0) + p * po
        return [(q, ws) for (q, _), ws in sorted(branches.items())]

    def free_at(cell: Cell) -> bool:
        return 0 <= cell[0] < rows and 0 <= cell[1] < cols and bool(free[cell[0]][cell[1]])

    @cache
    def value(cell: Cell, q: int, k: int, belief: tuple[float, ...]) -> float:
        """Value of a normalised belief (one entry per placement)."""
        if q in dfa.accepting:
            return 1.0
        if k == 0 or q in dfa.rejecting:
            return 0.0
        best = 0.0
        for move in ("N", "S", "E", "W"):
            dr, dc = MOVES[move]
            target = (cell[0] + dr, cell[1] + dc)
            total = 0.0
            if not free_at(target) or slip >= 1.0:
                total = _after_stay(cell, q, k, belief)  # stays: no letter, reads again
            else:
                if slip > 0:
                    total += slip * _after_stay(cell, q, k, belief)
                w = {h: belief[h] * (1 - slip) for h in range(nh) if belief[h] > 0}
                q_of = {h: dfa.step(q, letter(h, target)) for h in w}
                for q2, ws in split(target, q_of, w):
                    total += _weighted(target, q2, k - 1, ws)
            best = max(best, total)
        return best

    def _weighted(cell: Cell, q: int, k: int, ws: dict[int, float]) -> float:
        mass = sum(ws.values())
        if mass <= 0:
            return 0.0
        b = tuple(round(ws.get(h, 0.0) / mass, 13) for h in range(nh))
        return mass * value(cell, q, k, b)

    def _after_stay(cell: Cell, q: int, k: int, belief: tuple[float, ...]) -> float:
        """Value of staying put for one tick (blocked or slipped): a new reading, k - 1 to go."""
        w = {h: belief[h] for h in range(nh) if belief[h] > 0}
        return sum(_weighted(cell, q2, k - 1, ws) for q2, ws in split(cell, dict.fromkeys(w, q), w))

    prior = {h: p for h, (_, p) in enumerate(placements) if p > 0}
    q0 = {h: dfa.step(dfa.initial, letter(h, start)) for h in prior}
    return sum(_weighted(start, q, horizon, ws) for q, ws in split(start, q0, prior))
