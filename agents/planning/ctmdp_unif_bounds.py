"""The uniformisation method's operators and error bounds: policy choice, evolution, losses."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from agents.planning.ctmdp_choices import Choices, poisson_weights, row_opt

# Models with at most this many (pairs x states) entries use dense products.
DENSE_LIMIT = 200_000


# Order of the Taylor bound on the policy's loss within one interval.
TAYLOR_ORDER = 3


class Generator:
    """Q_a z for all undecided pairs, and Q_pi z for one choice per undecided state.

    One matrix holds the generator rows R(s, a, .) - E(s, a) [s = .] of every pair, so each
    product is a single matrix-vector multiply. Small models keep it dense: scipy's sparse
    product costs ~15 us of dispatch, more than the arithmetic below DENSE_LIMIT entries.
    """

    def __init__(self, ch: Choices, n_states: int):
        self.ch = ch
        self.q = float(ch.exit.max())
        m = ch.pairs.size
        diag = sp.csr_matrix((-ch.exit, (np.arange(m), ch.src)), shape=(m, n_states))
        gen = sp.csr_matrix(ch.rates + diag)
        scaled = sp.csr_matrix(gen / self.q)  # the uniformised jump part, P_a - I
        if m * n_states <= DENSE_LIMIT:
            self.gen, self.scaled = gen.toarray(), scaled.toarray()
        else:
            self.gen, self.scaled = gen, scaled
        row = np.empty(m, dtype=np.int64)
        valid = ch.table < m
        row[ch.table[valid]] = np.nonzero(valid)[0]
        self.row = row  # undecided-state index of each local pair

    def all_pairs(self, z: np.ndarray) -> np.ndarray:
        return self.gen @ z

    def select(self, best: np.ndarray):
        return self.gen[best]


def choose(gen: Generator, qw: np.ndarray, w: np.ndarray, sign: float):
    """The next interval's policy: greedy on the derivative Q_a w, ties broken by the second
    derivative (Miller's lexicographic rule). Returns (local pairs, selected rows, products)."""
    ch = gen.ch
    score = sign * qw
    grid = ch.grid(score, -np.inf)
    top = row_opt(grid, np.maximum)
    best = ch.table[np.arange(ch.und.size), grid.argmax(axis=1)]
    tie = score >= top[gen.row] - 1e-12 * (1.0 + np.abs(top[gen.row]))
    if np.bincount(gen.row, weights=tie, minlength=ch.und.size).max() <= 1:
        return best, gen.select(best), 0
    z = np.zeros_like(w)
    z[ch.und] = gen.select(best) @ w  # Q_pi w, zero where nothing moves
    second = ch.grid(np.where(tie, sign * gen.all_pairs(z), -np.inf), -np.inf)
    best = ch.table[np.arange(ch.und.size), second.argmax(axis=1)]
    return best, gen.select(best), 2


def loss_rates(
    gen: Generator,
    spread: Spread,
    qw: np.ndarray,
    w: np.ndarray,
    best: np.ndarray,
    sel,
    h: float,
    sign: float,
) -> tuple[np.ndarray, np.ndarray, PairBound, int]:
    """gamma(s) >= max_a sign (Q_a - Q_pi) x(u)(s) for all u in [0, h], x(u) = e^{Q_pi u} w.

    Also returns the per-pair bound at h (``at_h``) that gamma is the per-state maximum of,
    and the bound itself as a function of time (for locating switches).

    Per pair, g(u) = sign (Q_a - Q_pi) x(u) has Taylor coefficients c_k = sign (Q_a - Q_pi)
    Q_pi^k w and a remainder through y = Q_pi^{K+1} w: |e^{Q_pi u} y| <= ``reach``(|y|) per
    state (local: where x is flat, y and the remainder vanish), and |(Q_a z)(s)| <=
    2 E_a N(|z|)(s); the bound
    c_0 + sum_k c_k^+ u^k / k! + rem u^{K+1} is non-decreasing in u, so its value at h bounds
    g on the whole interval. gamma is zero wherever no other action can overtake the policy's
    within the interval, which is most states most of the time.
    """
    ch = gen.ch
    und = ch.und
    z = w
    coeffs = np.empty((TAYLOR_ORDER + 1, ch.pairs.size))
    q_all = qw
    for k in range(TAYLOR_ORDER + 1):
        qz = np.zeros_like(z)
        qz[und] = sel @ z
        if k > 0:
            q_all = gen.all_pairs(z)
        coeffs[k] = sign * (q_all - qz[ch.src])
        z = qz
    k1 = TAYLOR_ORDER + 1
    local = spread(_near(spread, np.abs(z), h, gen.q))[ch.src]  # bounds |e^{Q_pi u} y| nearby
    rem = 2.0 * (ch.exit + ch.exit[best][gen.row]) * (local / math.factorial(k1))
    plus = np.maximum(coeffs[1:], 0.0)
    bound = PairBound(base=coeffs[0], plus=plus, rem=rem)
    at_h = bound.at(h)
    at_h[best] = 0.0  # g = 0 exactly for the policy's own action
    return np.maximum(ch.opt_max(at_h), 0.0), at_h, bound, 2 * k1 - 1


@dataclass(frozen=True, eq=False)
class PairBound:
    """The non-decreasing per-pair bound c_0 + sum_k c_k^+ u^k / k! + rem u^{K+1} on g(u)."""

    base: np.ndarray
    plus: np.ndarray
    rem: np.ndarray

    def at(self, u: float, pairs: np.ndarray | slice = slice(None)) -> np.ndarray:
        k1 = self.plus.shape[0] + 1
        powers = np.array([u**k / math.factorial(k) for k in range(1, k1)])
        return self.base[pairs] + powers @ self.plus[:, pairs] + self.rem[pairs] * u**k1

    def crossing(self, pairs: np.ndarray, h: float, points: int = 64) -> np.ndarray:
        """Per pair, the largest grid time in [0, h] where the bound is still <= 0 (until
        then the pair gains nothing over the policy); 0 where it is positive at once."""
        grid = h * np.arange(1, points + 1) / points
        vals = np.array([self.at(u, pairs) for u in grid])  # points x pairs, rows increase
        ok = vals <= 0.0
        last = ok.sum(axis=0)  # non-decreasing bound: the first `last` points are <= 0
        return np.where(last > 0, grid[np.maximum(last - 1, 0)], 0.0)


class Spread:
    """N(m)(s) = max of m over s and its successors under any action (undecided rows only).

    (Q_a m)(s) <= q N(m)(s) for m >= 0, which is what the local loss bound needs.
    """

    def __init__(self, gen: Generator, n_states: int):
        ch = gen.ch
        rows = gen.row
        cols = ch.rates.tocoo()
        adj = sp.csr_matrix(
            (np.ones(cols.nnz), (rows[cols.row], cols.col)), shape=(ch.und.size, n_states)
        )
        adj = adj + sp.csr_matrix(
            (np.ones(ch.und.size), (np.arange(ch.und.size), ch.und)), shape=adj.shape
        )
        adj = sp.csr_matrix(adj)
        adj.sum_duplicates()
        # A padded (undecided x max degree) table of successors; pads point at an extra
        # zero entry (m >= 0), so N is a gather and a few column maxima.
        count = np.diff(adj.indptr)
        width = int(count.max()) if count.size else 1
        table = np.full((ch.und.size, width), n_states, dtype=np.int64)
        rows_of = np.repeat(np.arange(ch.und.size), count)
        slot = np.arange(adj.indices.size) - adj.indptr[:-1][rows_of]
        table[rows_of, slot] = adj.indices
        self.table = table
        self.und = ch.und
        self.n = n_states

    def __call__(self, m: np.ndarray) -> np.ndarray:
        out = np.zeros(self.n)
        out[self.und] = row_opt(np.append(m, 0.0)[self.table], np.maximum)
        return out


def local_loss(spread: Spread, gamma: np.ndarray, h: float, q: float) -> np.ndarray:
    """b(h) for b' = g + max_a Q_a b, b(0) = 0, g <= gamma on [0, h] (a supersolution).

    c(u) = sum_k u^{k+1}/(k+1)! m_k with m_0 = gamma, m_{k+1} = q N(m_k) satisfies
    c' = gamma + sum_k u^{k+1}/(k+1)! m_{k+1} >= g + max_a Q_a c; the series is cut after
    TAYLOR_ORDER terms with the rest bounded by q^{K+1} ||gamma|| (Q_a 1 <= 0 closes it).
    The loss therefore stays where it arises, spreading one neighbourhood per order.
    """
    m = np.zeros(spread.n)
    m[spread.und] = gamma
    top = float(gamma.max()) if gamma.size else 0.0
    out = np.zeros(spread.n)
    if top <= 0.0:
        return out
    for k in range(TAYLOR_ORDER + 1):
        out += h ** (k + 1) / math.factorial(k + 1) * m
        if k < TAYLOR_ORDER:
            m = q * spread(m)
    k2 = TAYLOR_ORDER + 2
    out[spread.und] += h**k2 / math.factorial(k2) * q ** (k2 - 1) * top
    return out


def _near(spread: Spread, b: np.ndarray, h: float, q: float, hops: int = 3) -> np.ndarray:
    """A cheaper ``reach``: the first ``hops`` Poisson terms by N^hops(b) (N^n grows with n),
    the rest by their mass times ||b|| - enough for a remainder term."""
    m = b
    for _ in range(hops):
        m = spread(m)
    weights, tail = poisson_weights(q * h, 1e-12)
    rest = float(weights[hops + 1 :].sum()) + tail if weights.size > hops + 1 else tail
    return m + rest * float(b.max())


def poisson_sum(und: np.ndarray, v: np.ndarray, jump, weights: np.ndarray) -> np.ndarray:
    """sum_n weights[n] u_n[und] with u_0 = v and u_n[und] = jump(u_{n-1}) (one uniformised
    jump of whichever scheduler), the other entries of u kept fixed."""
    u = v.copy()
    acc = weights[0] * u[und]
    for n in range(1, weights.size):
        u[und] = jump(u)
        acc += weights[n] * u[und]
    return acc


def evolve(gen: Generator, sel, w: np.ndarray, h: float, delta: float):
    """e^{Q_pi h} w by uniformisation; returns (vector without tail, tail mass, products)."""
    und = gen.ch.und
    scaled = sel / gen.q
    weights, tail = poisson_weights(gen.q * h, delta)
    out = w.copy()
    out[und] = poisson_sum(und, w, lambda u: u[und] + scaled @ u, weights)
    return out, tail, weights.size - 1


def reach(spread: Spread, b: np.ndarray, h: float, q: float) -> np.ndarray:
    """d >= b1(u) for all u in [0, h], b1' = max_a Q_a b1, b1(0) = b >= 0.

    d(u) = sum_n Poisson(q u; n) N^n(b) solves d' >= q (N(d) - d) >= max_a Q_a d (the max of a
    sum is at most the sum of maxima), so it is a supersolution; it grows with u and n.
    """
    weights, tail = poisson_weights(q * h, 1e-12)
    m = b.copy()
    acc = weights[0] * m
    for n in range(1, weights.size):
        m = spread(m)
        acc += weights[n] * m
    return acc + tail * float(b.max())


def propagate(
    gen: Generator, b: np.ndarray, h: float, delta: float, allowed: np.ndarray
) -> tuple[np.ndarray, int]:
    """An upper bound at h on b' = max_{a allowed} Q_a b (b >= 0, zero on decided states).

    ``allowed`` masks the pairs that may be optimal somewhere in the interval; the others
    cannot steer the error (see ``_sweep``).

    Uniformised, with the action chosen afresh at every jump knowing how many jumps remain
    in the interval: such a prophet does at least as well as any scheduler that sees time,
    so sum_n Poisson(n) (max_a P_a)^n b bounds the optimum; the tail adds ||b||.
    """
    ch = gen.ch
    weights, tail = poisson_weights(gen.q * h, delta)
    scaled = gen.scaled
    block = np.where(allowed, 0.0, -np.inf)
    out = np.zeros_like(b)
    acc = poisson_sum(ch.und, b, lambda u: ch.opt_max(u[ch.src] + scaled @ u + block), weights)
    out[ch.und] = acc + tail * float(b.max())
    return out, weights.size - 1


def carry(
    gen: Generator,
    spread: Spread,
    bound: np.ndarray,
    local: np.ndarray,
    at_h: np.ndarray,
    best: np.ndarray,
    h: float,
    delta: float,
    sel,
) -> tuple[np.ndarray, int]:
    """The old bound carried over the interval, steered only by actions that may be optimal.

    An action a can be optimal at s during the interval only if (Q_a - Q_pi) v* >= 0 there;
    with v* = x +- e that needs at_h(a) + (E_a + E_pi) max_{s and successors} e >= 0, and
    e <= ebar on [0, h]. Everywhere else the error propagates under the policy's own action,
    so the bound follows the controlled process instead of an adversary's.
    """
    if not bound.any():
        return np.zeros_like(bound), 0
    ch = gen.ch
    ebar = reach(spread, bound, h, gen.q) + local
    slack = (ch.exit + ch.exit[best][gen.row]) * spread(ebar)[ch.src]
    allowed = at_h + slack >= 0.0
    allowed[best] = True
    if np.count_nonzero(allowed) == ch.und.size:
        # only the policy's actions may be optimal: the error moves with the policy
        out, tail, n = evolve(gen, sel, bound, h, delta)
        out[ch.und] += tail * float(bound.max())
        return out, n
    return propagate(gen, bound, h, delta, allowed)


def prophet(gen: Generator, v: np.ndarray, h: float, delta: float, maximise: bool):
    """A bound on the optimum at h from the bound v at 0 (upper for max, lower for min).

    The action is chosen afresh at every uniformisation jump knowing how many jumps remain
    in the interval (see ``propagate``); values lie in [0, 1], so the Poisson tail adds at
    most its mass for max and is dropped for min.
    """
    ch = gen.ch
    weights, tail = poisson_weights(gen.q * h, delta)
    scaled = gen.scaled
    out = v.copy()
    acc = poisson_sum(ch.und, v, lambda u: ch.opt(u[ch.src] + scaled @ u), weights)
    out[ch.und] = acc + (tail if maximise else 0.0)
    return out, weights.size - 1
