"""The uniformisation method's operators and error bounds: policy choice, evolution, losses."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import cast

import numpy as np

from tlswarm.agents.ctmdp.choices import Choices, poisson_weights, row_argmax, row_opt
from tlswarm.agents.ctmdp.model import Floats, Ints, Mask
from tlswarm.agents.ctmdp.sparse import Csr, Index, csr_matvec

# Order of the Taylor bound on the policy's loss within one interval.
TAYLOR_ORDER = 3


class Generator:
    """Q_a z for all undecided pairs, and the rows of one choice per undecided state.

    Every vector here lives on the undecided states only (entry i is state ``ch.und[i]``):
    decided states never change (goal 1, failed 0), so a value's products add a constant
    per pair - the rate into the goal - and error bounds, zero there, add nothing. That keeps
    the hot loops free of scatter and gather. ``gen`` holds the rows R(s, a, .) - E(s, a) [s = .]
    and ``jump`` the uniformised rows P_a = I + Q_a / q, each product one kernel call.
    """

    def __init__(self, ch: Choices, goal: Mask) -> None:
        self.ch = ch
        self.q = float(ch.exit.max())
        m = ch.pairs.size
        row = np.empty(m, dtype=np.int64)
        valid = ch.table < m
        row[ch.table[valid]] = np.nonzero(valid)[0]
        self.row = row  # undecided-state index of each local pair
        self.gen, self.jump, self.into_goal = _generator_rows(ch, row, goal, self.q)
        self.jump_goal = self.into_goal / self.q
        self._last: tuple[Ints, PolicyRows] | None = None

    def values(self, x: Floats) -> Floats:
        """Q_a x per pair for a value x (goal states at 1)."""
        return self.gen @ x + self.into_goal

    def apply(self, b: Floats) -> Floats:
        """Q_a b per pair for a vector that is zero on decided states (derivatives, bounds)."""
        return self.gen @ b

    def greedy(self, qw: Floats, sign: float) -> Ints:
        """The first best pair per undecided state for ``sign * qw`` (no tie-breaking)."""
        ch = self.ch
        if ch.wide:
            return ch.first_max(sign * qw)[1]
        arg = row_argmax(ch.grid(sign * qw, -np.inf))[1]
        best: Ints = ch.table[np.arange(ch.und.size), arg]
        return best

    def select(self, best: Ints) -> PolicyRows:
        """The rows of one pair per undecided state (the last choice is remembered: policies
        repeat over most consecutive intervals)."""
        if self._last is not None and np.array_equal(self._last[0], best):
            return self._last[1]
        pol = PolicyRows(jump=self.jump.rows(best), jump_goal=self.jump_goal[best])
        self._last = (best.copy(), pol)
        return pol


def _generator_rows(ch: Choices, row: Ints, goal: Mask, q: float) -> tuple[Csr, Csr, Floats]:
    """The pairs' generator rows R(s, a, .) - E(s, a) [s = .] and uniformised rows
    I + Q_a / q on the undecided states, and their rates into the goal, from the CSR arrays
    directly (scipy's sparse arithmetic took ~0.7 ms of a 1.3 ms query on small models)."""
    r = ch.rates
    m, nu = ch.pairs.size, ch.und.size
    pos = np.full(r.shape[1], -1, dtype=np.int64)
    pos[ch.und] = np.arange(nu)
    prow = np.repeat(np.arange(m), np.diff(r.indptr))
    col = pos[r.indices]
    keep = col >= 0
    into_goal: Floats = np.bincount(
        prow[goal[r.indices]], weights=r.data[goal[r.indices]], minlength=m
    ).astype(np.float64)
    rr = np.concatenate([prow[keep], np.arange(m)])
    cc = np.concatenate([col[keep], row])
    vv = np.concatenate([r.data[keep].astype(np.float64), -ch.exit])
    order = np.lexsort((cc, rr))
    rr, cc, vv = rr[order], cc[order], vv[order]
    first = np.flatnonzero(np.r_[True, (rr[1:] != rr[:-1]) | (cc[1:] != cc[:-1])])
    vv = np.add.reduceat(vv, first)  # a self-loop meets the diagonal: one entry
    rr, cc = rr[first], cc[first]
    itype = np.int32 if cc.size < 2**31 - 1 and max(m, nu) < 2**31 - 1 else np.int64
    indptr = np.zeros(m + 1, dtype=itype)
    np.cumsum(np.bincount(rr, minlength=m), out=indptr[1:])
    indices = cast(Index, cc.astype(itype))
    starts = cast(Index, indptr)
    gen = Csr(parts=(starts, indices, cast(Floats, vv)), shape=(m, nu))
    jump = Csr(parts=(starts, indices, cast(Floats, vv / q + (cc == row[rr]))), shape=(m, nu))
    return gen, jump, into_goal


@dataclass(frozen=True, eq=False)
class PolicyRows:
    """One pair per undecided state: its uniformised jump rows and their rates into the goal."""

    jump: Csr
    jump_goal: Floats

    def step(self, u: Floats, value: bool) -> Floats:
        """P_pi u: one uniformised jump under the policy (u one vector or columns)."""
        out = self.jump @ u
        if value:
            out += self.jump_goal if u.ndim == 1 else self.jump_goal[:, None]
        return out


def choose(gen: Generator, qw: Floats, sign: float) -> tuple[Ints, PolicyRows, int]:
    """The next interval's policy: greedy on the derivative qw = Q_a w, ties broken by the second
    derivative (Miller's lexicographic rule). Returns (local pairs, policy rows, products)."""
    ch = gen.ch
    if ch.wide:
        return _choose_wide(gen, qw, sign)
    states = np.arange(ch.und.size)
    grid = ch.grid(sign * qw, -np.inf)
    top, arg = row_argmax(grid)
    best = ch.table[states, arg]
    near = grid >= (top - 1e-12 * (1.0 + np.abs(top)))[:, None]
    tie = near[:, 0].astype(np.int64)
    for j in range(1, grid.shape[1]):
        tie += near[:, j]
    if tie.max(initial=0) <= 1:
        return best, gen.select(best), 0
    z = qw[best]  # Q_pi w
    second = np.where(near, ch.grid(sign * gen.apply(z), -np.inf), -np.inf)
    best = ch.table[states, row_argmax(second)[1]]
    return best, gen.select(best), 1


def _choose_wide(gen: Generator, qw: Floats, sign: float) -> tuple[Ints, PolicyRows, int]:
    """``choose`` on the pairs directly (states with many actions): the same first maximum
    and the same tie rule, by reduceat over each state's contiguous pairs."""
    ch = gen.ch
    g = sign * qw
    top, best = ch.first_max(g)
    near = g >= (top - 1e-12 * (1.0 + np.abs(top)))[ch.row]
    if int(np.add.reduceat(near.astype(np.int64), ch.starts).max(initial=0)) <= 1:
        return best, gen.select(best), 0
    z = qw[best]  # Q_pi w
    second = np.where(near, sign * gen.apply(z), -np.inf)
    best = ch.first_max(second)[1]
    return best, gen.select(best), 1


def loss_rates(
    gen: Generator,
    spread: Spread,
    qw: Floats,
    best: Ints,
    h: float,
    sign: float,
    delta: float,
) -> tuple[Floats, Floats, PairBound, int]:
    """gamma(s) >= max_a sign (Q_a - Q_pi) x(u)(s) for all u in [0, h], x(u) = e^{Q_pi u} w.

    Also returns the per-pair bound at h (``at_h``) that gamma is the per-state maximum of,
    and the bound itself as a function of time (for locating switches).

    Per pair, g(u) = sign (Q_a - Q_pi) x(u) has Taylor coefficients c_k = sign (Q_a - Q_pi)
    Q_pi^k w and a remainder through y = Q_pi^{K+1} w: |e^{Q_pi u} y| <= ``reach``(|y|) per
    state (local: where x is flat, y and the remainder vanish), and |(Q_a z)(s)| <=
    2 E_a N(|z|)(s); the bound
    c_0 + sum_k c_k^+ u^k / k! + rem u^{K+1} is non-decreasing in u, so its value at h bounds
    g on the whole interval. gamma is zero wherever no other action can overtake the policy's
    within the interval, which is most states most of the time. (Q_pi z is the policy's rows
    of Q_a z, so each order costs one product over all pairs; ``qw`` = Q_a w is given.)
    """
    ch = gen.ch
    row = gen.row
    coeffs = np.empty((TAYLOR_ORDER + 1, ch.pairs.size))
    q_all = qw
    z = qw[best]  # Q_pi^{k+1} w after order k
    for k in range(TAYLOR_ORDER + 1):
        if k > 0:
            q_all = gen.apply(z)
            z = q_all[best]
        coeffs[k] = sign * (q_all - z[row])
    k1 = TAYLOR_ORDER + 1
    # |e^{Q_pi u} y| nearby, its global part small against delta / h once multiplied out
    scale = 4.0 * gen.q * h**k1 / math.factorial(k1)
    local = spread(reach(spread, np.abs(z), h, gen.q, delta / (h * scale)))[row]
    rem = 2.0 * (ch.exit + ch.exit[best][row]) * (local / math.factorial(k1))
    plus = np.maximum(coeffs[1:], 0.0)
    bound = PairBound(base=coeffs[0], plus=plus, rem=rem)
    at_h = bound.at(h)
    at_h[best] = 0.0  # g = 0 exactly for the policy's own action
    return np.maximum(ch.opt_max(at_h), 0.0), at_h, bound, TAYLOR_ORDER


def _powers(u: Floats, k1: int) -> Floats:
    """u^k / k! for k = 1 .. k1 - 1, one row per entry of u."""
    k = np.arange(1, k1)
    powers: Floats = u[:, None] ** k / np.array([math.factorial(int(j)) for j in k])
    return powers


@dataclass(frozen=True, eq=False)
class PairBound:
    """The non-decreasing per-pair bound c_0 + sum_k c_k^+ u^k / k! + rem u^{K+1} on g(u)."""

    base: Floats
    plus: Floats
    rem: Floats

    def values(self, u: Floats, pairs: Ints | slice = slice(None)) -> Floats:
        """The bound at each time in u (rows) for the given pairs (columns)."""
        k1 = self.plus.shape[0] + 1
        out: Floats = (
            self.base[pairs]
            + _powers(u, k1) @ self.plus[:, pairs]
            + (u**k1)[:, None] * self.rem[pairs]
        )
        return out

    def at(self, u: float) -> Floats:
        at_u: Floats = self.values(np.array([u]))[0]
        return at_u

    def crossing(self, pairs: Ints, h: float, points: int = 64) -> Floats:
        """Per pair, the largest grid time in [0, h] where the bound is still <= 0 (until
        then the pair gains nothing over the policy); 0 where it is positive at once."""
        grid = h * np.arange(1, points + 1) / points
        vals = self.values(grid, pairs)  # points x pairs, rows increase
        last = (vals <= 0.0).sum(axis=0)  # non-decreasing bound: the first `last` are <= 0
        return np.where(last > 0, grid[np.maximum(last - 1, 0)], 0.0)


class Spread:
    """N(m)(s) = max of m over s and its undecided successors under any action.

    (Q_a m)(s) <= q N(m)(s) for m >= 0 that is zero on decided states, which is what
    ``reach`` needs.
    """

    def __init__(self, gen: Generator) -> None:
        ch = gen.ch
        nu = ch.und.size
        r = ch.rates
        pos = np.full(r.shape[1], nu, dtype=np.int64)
        pos[ch.und] = np.arange(nu)
        col = pos[r.indices]
        keep = col < nu
        prow = np.repeat(np.arange(r.shape[0]), np.diff(r.indptr))
        # the successor pattern plus the diagonal, distinct (row, col) in sorted order
        src = np.concatenate([gen.row[prow[keep]], np.arange(nu)])
        dst = np.concatenate([col[keep], np.arange(nu)])
        key = np.sort(src * nu + dst)  # distinct by hand: np.unique imports numpy.ma
        key = key[np.r_[True, key[1:] != key[:-1]]]
        rows_of, cols = key // nu, key % nu
        # A padded (undecided x max degree) table of successors; pads point at an extra
        # zero entry (m >= 0), so N is a gather and a few column maxima.
        count = np.bincount(rows_of, minlength=nu)
        width = int(count.max()) if count.size else 1
        table = np.full((nu, width), nu, dtype=np.int64)
        start = np.concatenate([[0], np.cumsum(count)[:-1]])
        slot = np.arange(key.size) - start[rows_of]
        table[rows_of, slot] = cols
        self.table = table
        self._buf = np.zeros(nu + 1)
        # Wide tables (one state with many successors: stream-10's, the eliminated Markov
        # automata's) take one gather and one reduceat over the distinct successors instead
        # of a pass per column; every row has its diagonal, so no segment is empty.
        self.wide = width > SPREAD_COLUMNS
        self.cols = cols
        self.starts = start

    def __call__(self, m: Floats) -> Floats:
        if self.wide:
            out: Floats = np.maximum.reduceat(m[self.cols], self.starts)
            return out
        buf = self._buf
        buf[:-1] = m
        return row_opt(buf[self.table], np.maximum)


# Successor tables wider than this use reduceat in ``Spread`` (the max is exact either way).
SPREAD_COLUMNS = 4


def local_loss(gen: Generator, gamma: Floats, h: float, tol: float) -> tuple[Floats, int]:
    """b(h) for b' = g + max_a Q_a b, b(0) = 0, g <= gamma on [0, h] (a supersolution).

    c(u) = sum_{k<=K} u^{k+1}/(k+1)! m_k + u^{K+2}/(K+2)! M with m_0 = gamma,
    m_{k+1} = max_a Q_a m_k and the scalar M >= max(m_{K+1}, 0) satisfies
    c' >= g + max_a Q_a c (the max of a sum is at most the sum of maxima; Q_a 1 <= 0
    closes the series), so b <= c. Each order moves the loss one jump, weighted by the
    actual rates and reduced by the rate of leaving; the series goes on until the global
    rest M is below ``tol``, so the loss stays where it arises. Returns (b(h), products).
    """
    top = float(gamma.max()) if gamma.size else 0.0
    if top <= 0.0:
        return np.zeros_like(gamma), 0
    ch = gen.ch
    m = gamma
    out = h * gamma
    coef = h  # h^{k+1} / (k+1)! for the order k of m
    for k in range(1, _MAX_ORDER + 1):
        m = ch.opt_max(gen.apply(m))
        coef *= h / (k + 1)
        rest = coef * max(float(m.max()), 0.0)
        if rest <= tol or k == _MAX_ORDER:
            out += rest
            break
        out += coef * m
    return np.maximum(out, 0.0), k


# Orders of the loss series and hops of ``reach`` at most; q h <= 4 keeps the rest tiny.
_MAX_ORDER = 24


def reach(spread: Spread, b: Floats, h: float, q: float, tol: float) -> Floats:
    """d >= b1(u) for all u in [0, h], b1' = max_a Q_a b1, b1(0) = b >= 0.

    d(u) = sum_n Poisson(q u; n) N^n(b) solves d' >= q (N(d) - d) >= max_a Q_a d (the max of a
    sum is at most the sum of maxima), so it is a supersolution; it grows with u and n. The
    first n terms are bounded by N^n(b) (N^j grows with j), the rest by their mass times
    ||b||, with n the first count where that global rest is <= ``tol``.
    """
    top = float(b.max()) if b.size else 0.0
    weights, tail = poisson_weights(q * h, 1e-12)
    rest = np.cumsum(weights[::-1])[::-1] + tail  # rest[n] = mass of terms n.. plus tail
    m, n = b, 0
    while n + 1 < rest.size and rest[n + 1] * top > tol and n < _MAX_ORDER:
        m = spread(m)
        n += 1
    return m + (rest[n + 1] if n + 1 < rest.size else tail) * top


def poisson_sum(v: Floats, jump: Callable[[Floats], Floats], weights: Floats) -> Floats:
    """sum_n weights[n] u_n with u_0 = v and u_n = jump(u_{n-1}) (one uniformised jump of
    whichever scheduler)."""
    u = v
    acc: Floats = weights[0] * u
    for n in range(1, weights.size):
        u = jump(u)
        acc += weights[n] * u
    return acc


def evolve(
    pol: PolicyRows, q: float, w: Floats, h: float, delta: float, *, value: bool
) -> tuple[Floats, float, int]:
    """e^{Q_pi h} w by uniformisation; returns (vector without tail, tail mass, products).
    ``value``: w is a value (goal states at 1), else zero on decided states."""
    weights, tail = poisson_weights(q * h, delta)
    if w.ndim == 1 and csr_matvec is not None:
        return _poisson_vector(pol, w, weights, value), tail, weights.size - 1
    out = poisson_sum(w, lambda u: pol.step(u, value), weights)
    return out, tail, weights.size - 1


# Rows of one block of terms in ``_poisson_vector``.
BLOCK = 64


def _poisson_vector(pol: PolicyRows, w: Floats, weights: Floats, value: bool) -> Floats:
    """``poisson_sum`` of one vector under the policy's jump, in place: four kernel calls a
    term (start from the goal rates, add P_pi u, scale, accumulate) and no allocation; the
    long CTMC sums (q t in the thousands) spend their time here."""
    jump = pol.jump
    rows, cols = jump.shape
    indptr, indices, data = jump.indptr, jump.indices, jump.data
    base = pol.jump_goal if value else np.zeros(rows)
    acc: Floats = weights[0] * np.asarray(w, dtype=np.float64)
    # Terms in blocks: row 0 holds the last term of the previous block, rows 1.. the new
    # ones; one weighted sum (a BLAS product) per block instead of two calls a term.
    size = min(BLOCK, weights.size)
    block = np.empty((size, rows))
    block[0] = w
    start, k = 1, 0  # the term index in row 1; the last row filled
    for _ in range(1, weights.size):
        if k == size - 1:
            acc += weights[start : start + k] @ block[1:]
            block[0] = block[k]
            start, k = start + k, 0
        out = block[k + 1]
        np.copyto(out, base)
        csr_matvec(rows, cols, indptr, indices, data, block[k], out)  # out += P_pi u
        k += 1
    if k > 0:
        acc += weights[start : start + k] @ block[1 : k + 1]
    return acc


def propagate(
    gen: Generator, pol: PolicyRows, b: Floats, h: float, delta: float, extra: Ints
) -> tuple[Floats, int]:
    """An upper bound at h on b' = max_{a allowed} Q_a b (b >= 0, zero on decided states).

    The allowed actions are the policy's and the local pairs ``extra``: those that may be
    optimal somewhere in the interval; the others cannot steer the error (see ``carry``).
    So each jump is the policy's rows plus a maximum over the few extra rows, not a product
    over every pair.

    Uniformised, with the action chosen afresh at every jump knowing how many jumps remain
    in the interval: such a prophet does at least as well as any scheduler that sees time,
    so sum_n Poisson(n) (max_a P_a)^n b bounds the optimum; the tail adds its mass times
    ||b||, so a tail of delta / ||b|| adds at most delta (b is small: few terms).
    """
    top = float(b.max())
    weights, tail = poisson_weights(gen.q * h, min(1e-3, delta / top) if top > 0 else 1e-3)
    if extra.size:
        rows, owner = gen.jump.rows(extra), gen.row[extra]

        def jump(u: Floats) -> Floats:
            out = pol.jump @ u
            np.maximum.at(out, owner, rows @ u)
            return out
    else:

        def jump(u: Floats) -> Floats:
            return pol.jump @ u

    acc = poisson_sum(b, jump, weights)
    return acc + tail * top, weights.size - 1


def carry(
    gen: Generator,
    spread: Spread,
    bound: Floats,
    local: Floats,
    at_h: Floats,
    best: Ints,
    h: float,
    delta: float,
    pol: PolicyRows,
) -> tuple[Floats, int]:
    """The old bound carried over the interval, steered only by actions that may be optimal.

    An action a can be optimal at s during the interval only if (Q_a - Q_pi) v* >= 0 there;
    with v* = x +- e that needs at_h(a) + (E_a + E_pi) max_{s and successors} e >= 0, and
    e <= ebar on [0, h] (``reach``). Everywhere else the error propagates under the policy's
    own action, so the bound follows the controlled process instead of an adversary's.
    """
    if not bound.any():
        return np.zeros_like(bound), 0
    ch = gen.ch
    ebar = reach(spread, bound, h, gen.q, 1e-3 * float(bound.max())) + local
    slack = (ch.exit + ch.exit[best][gen.row]) * spread(ebar)[gen.row]
    extra = at_h + slack >= 0.0  # besides the policy's own
    extra[best] = False
    return propagate(gen, pol, bound, h, delta, np.flatnonzero(extra))


def prophet(
    gen: Generator, v: Floats, h: float, delta: float, maximise: bool
) -> tuple[Floats, int]:
    """A bound on the optimum at h from the bound v at 0 (upper for max, lower for min).

    The action is chosen afresh at every uniformisation jump knowing how many jumps remain
    in the interval (see ``propagate``); values lie in [0, 1], so the Poisson tail adds at
    most its mass for max and is dropped for min.
    """
    ch = gen.ch
    weights, tail = poisson_weights(gen.q * h, delta)
    acc = poisson_sum(v, lambda u: ch.opt(gen.jump @ u + gen.jump_goal), weights)
    return acc + (tail if maximise else 0.0), weights.size - 1
