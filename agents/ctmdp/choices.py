"""Shared parts of the time-bounded CTMDP solvers: results, per-state choices, Poisson weights."""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from tlswarm.agents.ctmdp.model import CTMDP, Floats, Ints, Mask, padded_pairs
from tlswarm.agents.ctmdp.poisson import POISSON_DIRECT, poisson_direct


@dataclass(frozen=True, kw_only=True, eq=False)
class BoundedResult:
    """Values of a time-bounded objective and a policy piecewise constant in remaining time.

    ``values[s]`` is the optimal probability from s; ``lower``/``upper`` bracket it.
    ``decisions[k, s]`` is the pair (index into the model's pairs) to use in state s while the
    remaining time lies in ``(breakpoints[k], breakpoints[k+1]]``; -1 where no choice matters
    (goal and failed states). ``steps`` counts matrix-vector products (the work done).
    """

    values: Floats
    lower: Floats
    upper: Floats
    breakpoints: Floats
    decisions: Ints
    error_bound: float
    steps: int
    method: str


# Tables wider than this many actions use reduceat over the pairs instead of column loops.
WIDE = 8


def row_opt(g: Floats, op: np.ufunc) -> Floats:
    """Row-wise max/min of a (states x actions) table, column by column: numpy's reduction
    along a short axis is ~30x slower than a few elementwise passes, and it is the inner loop
    of every uniformisation step."""
    out = g[:, 0].copy()
    for j in range(1, g.shape[1]):
        op(out, g[:, j], out=out)
    return out


def row_argmax(g: Floats) -> tuple[Floats, Ints]:
    """Row-wise (max, first index of the max) of a (states x actions) table, column by
    column like ``row_opt`` (numpy's argmax along the short axis is ~2x slower)."""
    top = g[:, 0].copy()
    idx = np.zeros(g.shape[0], dtype=np.int64)
    for j in range(1, g.shape[1]):
        col = g[:, j]
        idx += (col > top) * (j - idx)  # arithmetic: a masked store is ~4x slower
        np.maximum(top, col, out=top)
    return top, idx


class Choices:
    """The undecided states' pairs as a sparse operator plus vectorised per-state max/min."""

    def __init__(self, model: CTMDP, undecided: Mask, maximise: bool) -> None:
        self.und = np.flatnonzero(undecided)
        self.maximise = maximise
        table = padded_pairs(model, self.und)  # global pair indices, -1 padding
        pairs = table[table >= 0]
        self.pairs = np.sort(pairs)
        local = np.full(model.n_pairs, -1, dtype=np.int64)
        local[self.pairs] = np.arange(self.pairs.size)
        self.table = np.where(table >= 0, local[np.maximum(table, 0)], self.pairs.size)
        # the undecided pairs' rows by scipy's row kernel (its fancy indexing costs ~0.1 ms)
        self.rates = model.csr.rows(self.pairs)
        self.exit = model.exit_rates[self.pairs]
        self.src = model.pair_state[self.pairs]
        w = self.table.shape[1]
        # Contiguous equal-width groups (grids: every cell has the same actions) make the
        # per-state optimum a reshape instead of a gather.
        self.dense = bool(
            np.all(self.table < self.pairs.size)
            and np.array_equal(self.table.ravel(), np.arange(self.und.size * w))
        )
        self.fill = -np.inf if maximise else np.inf
        # Many actions in some state (eliminated Markov automata: jobs-5-2 has 36): the
        # column loops of row_opt would take one pass per column; one reduceat over the
        # pairs, contiguous per state, takes one.
        self.wide = w > WIDE
        self.row = np.repeat(np.arange(self.und.size), np.diff(model.pair_ptr)[self.und])
        self.starts = np.flatnonzero(np.r_[True, self.row[1:] != self.row[:-1]])
        self.local = np.arange(self.pairs.size)
        self._pad = np.empty(self.pairs.size + 1)

    def grid(self, q: Floats, fill: float | None = None) -> Floats:
        """q per (undecided state, action); missing actions padded with ``fill`` (default:
        the objective's worst value)."""
        if self.dense:
            return q.reshape(self.und.size, -1)
        # the padded copy in a kept buffer (np.append allocated one per call); the gather
        # below copies, so the buffer is free again at once
        buf = self._pad
        buf[:-1] = q
        buf[-1] = self.fill if fill is None else fill
        out: Floats = buf[self.table]
        return out

    def opt(self, q: Floats) -> Floats:
        op = np.maximum if self.maximise else np.minimum
        if self.wide:
            out: Floats = op.reduceat(q, self.starts)
            return out
        return row_opt(self.grid(q), op)

    def opt_max(self, q: Floats) -> Floats:
        """Per-state maximum whatever the objective (error bounds propagate adversarially)."""
        if self.wide:
            out: Floats = np.maximum.reduceat(q, self.starts)
            return out
        return row_opt(self.grid(q, -np.inf), np.maximum)

    def first_max(self, q: Floats) -> tuple[Floats, Ints]:
        """Per undecided state: the maximum of q over its pairs and the first local pair
        attaining it (``wide`` tables: one reduceat each instead of a loop over columns)."""
        top: Floats = np.maximum.reduceat(q, self.starts)
        cand = np.where(q >= top[self.row], self.local, self.pairs.size)
        best: Ints = np.minimum.reduceat(cand, self.starts)
        return top, best

    def argopt(self, q: Floats) -> Ints:
        """Local pair index of the best action per undecided state (first on ties)."""
        g = self.grid(q)
        k = g.argmax(axis=1) if self.maximise else g.argmin(axis=1)
        best: Ints = self.table[np.arange(self.und.size), k]
        return best


def split_masks(model: CTMDP, safe: Mask, goal: Mask) -> tuple[Mask, Mask]:
    goal = np.asarray(goal, dtype=bool)
    undecided = np.asarray(safe, dtype=bool) & ~goal
    return goal, undecided


def compress(breaks: list[float], decisions: list[Ints], n_states: int) -> tuple[Floats, Ints]:
    """Merge consecutive intervals with identical decisions."""
    if not decisions:
        return np.array(breaks, dtype=np.float64), np.full((0, n_states), -1, dtype=np.int64)
    out_b = [breaks[0]]
    out_d = [decisions[0]]
    for b, d in zip(breaks[1:-1], decisions[1:], strict=True):
        if not np.array_equal(d, out_d[-1]):
            out_b.append(b)
            out_d.append(d)
    out_b.append(breaks[-1])
    return np.array(out_b, dtype=np.float64), np.array(out_d, dtype=np.int64)


def decisions_of(model: CTMDP, ch: Choices, local_best: Ints) -> Ints:
    d = np.full(model.n_states, -1, dtype=np.int64)
    d[ch.und] = ch.pairs[local_best]
    return d


def poisson_weights(lam: float, delta: float) -> tuple[Floats, float]:
    """Poisson(lam) probabilities of 0..R and the tail P(N > R) <= delta (read-only array).

    Remembered: one interval of the uniformisation method asks for the same weights for
    the policy's evolution, the prophet and the carried bound.
    """
    return _poisson_weights(float(lam), float(delta))


@lru_cache(maxsize=64)
def _poisson_weights(lam: float, delta: float) -> tuple[Floats, float]:
    w, tail = _poisson_table(lam, delta)
    w.flags.writeable = False
    return w, tail


def _poisson_table(lam: float, delta: float) -> tuple[Floats, float]:
    """Poisson(lam) probabilities of 0..R and the tail P(N > R) <= delta.

    lam < 400: the product recurrence w_n = w_{n-1} lam / n from e^{-lam} in plain floats
    (for the short intervals of the uniformisation loop ~5x cheaper than a dozen array
    calls), until the terms are below 1e-40 past the mode, with the tail summed from the far
    terms (no cancellation). Larger lam: the log-gamma form exp(n ln lam - lam - ln n!),
    stable in double precision where Fox-Glynn's scaling would otherwise be needed.
    """
    if lam <= 0.0:
        return np.ones(1), 0.0
    if lam < POISSON_DIRECT:
        terms, tail = poisson_direct(lam, delta)
        return np.array(terms), tail
    # Larger lam: over lo..top = lam -+ 40 sqrt(lam) (+ 200; the mass outside is below
    # e^-800), ln w_k relative to the mode m = floor(lam) as sums of the log ratios
    # ln w_k - ln w_{k-1} = ln lam - ln k outwards from the mode (small numbers: no
    # cancellation of k ln lam against ln k!), normalised to the mass 1; tails summed from
    # the far end. No scipy: scipy.special's gammaln cost ~0.25 s of CPU start-up (its
    # import pulls in scipy's array-API layer), scipy.stats ~1 s.
    top = int(lam + 40.0 * math.sqrt(lam) + 200.0)
    lo = max(1, int(lam - 40.0 * math.sqrt(lam)))
    mode = int(lam)
    step = math.log(lam) - np.log(np.arange(lo, top + 1, dtype=np.float64))  # k = lo..top
    rel = np.zeros(top + 1)
    up = step[mode + 1 - lo :]  # k = mode+1..top
    rel[mode + 1 :] = np.cumsum(up)
    down = step[: mode + 1 - lo]  # k = lo..mode: rel[k-1] = rel[k] - step[k]
    rel[lo - 1 : mode] = -np.cumsum(down[::-1])[::-1]
    rel[: lo - 1] = -np.inf  # below the window
    w: Floats = np.exp(rel)
    w /= math.fsum(w.tolist())
    far: Floats = np.cumsum(w[::-1])[::-1]  # far[k] = P(k <= N <= top), small terms first
    ok = np.flatnonzero(far[2:] <= delta)  # far[r + 1] <= delta
    r = int(ok[0]) + 1 if ok.size else top - 1
    return w[: r + 1].copy(), float(far[r + 1])
