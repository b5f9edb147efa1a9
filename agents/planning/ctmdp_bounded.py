"""Time-bounded CTMDP objectives: X<=t (eq. 3.1) and U<=t by discretisation or uniformisation."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.stats import poisson

from agents.planning.ctmdp import CTMDP, CTMDPError, padded_pairs

# The seed's discretisation needs (E t)^2 / (2 epsilon) steps; beyond this it is refused
# with a message rather than left running for hours.
DEFAULT_MAX_STEPS = 20_000_000


@dataclass(frozen=True, kw_only=True, eq=False)
class BoundedResult:
    """Values of a time-bounded objective and a policy piecewise constant in remaining time.

    ``values[s]`` is the optimal probability from s; ``lower``/``upper`` bracket it.
    ``decisions[k, s]`` is the pair (index into the model's pairs) to use in state s while the
    remaining time lies in ``(breakpoints[k], breakpoints[k+1]]``; -1 where no choice matters
    (goal and failed states). ``steps`` counts matrix-vector products (the work done).
    """

    values: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    breakpoints: np.ndarray
    decisions: np.ndarray
    error_bound: float
    steps: int
    method: str


def _rows(g: np.ndarray, op) -> np.ndarray:
    """Row-wise max/min of a (states x actions) table, column by column: numpy's reduction
    along a short axis is ~30x slower than a few elementwise passes, and it is the inner loop
    of every uniformisation step."""
    out = g[:, 0].copy()
    for j in range(1, g.shape[1]):
        op(out, g[:, j], out=out)
    return out


class _Choices:
    """The undecided states' pairs as a sparse operator plus vectorised per-state max/min."""

    def __init__(self, model: CTMDP, undecided: np.ndarray, maximise: bool):
        self.und = np.flatnonzero(undecided)
        self.maximise = maximise
        table = padded_pairs(model, self.und)  # global pair indices, -1 padding
        pairs = table[table >= 0]
        self.pairs = np.sort(pairs)
        local = np.full(model.n_pairs, -1, dtype=np.int64)
        local[self.pairs] = np.arange(self.pairs.size)
        self.table = np.where(table >= 0, local[np.maximum(table, 0)], self.pairs.size)
        self.rates = model.rates[self.pairs]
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

    def grid(self, q: np.ndarray) -> np.ndarray:
        if self.dense:
            return q.reshape(self.und.size, -1)
        return np.append(q, self.fill)[self.table]

    def opt(self, q: np.ndarray) -> np.ndarray:
        return _rows(self.grid(q), np.maximum if self.maximise else np.minimum)

    def opt_max(self, q: np.ndarray) -> np.ndarray:
        """Per-state maximum whatever the objective (error bounds propagate adversarially)."""
        g = q.reshape(self.und.size, -1) if self.dense else np.append(q, -np.inf)[self.table]
        return _rows(g, np.maximum)

    def argopt(self, q: np.ndarray) -> np.ndarray:
        """Local pair index of the best action per undecided state (first on ties)."""
        g = self.grid(q)
        k = g.argmax(axis=1) if self.maximise else g.argmin(axis=1)
        return self.table[np.arange(self.und.size), k]


def _masks(model: CTMDP, safe: np.ndarray, goal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    goal = np.asarray(goal, dtype=bool)
    undecided = np.asarray(safe, dtype=bool) & ~goal
    return goal, undecided


def next_bounded(
    model: CTMDP, target: np.ndarray, t: float, *, maximise: bool
) -> tuple[np.ndarray, np.ndarray]:
    """P_opt[X<=t target] per state by eq. 3.1 and the stationary optimal pair per state.

    The jump happens within t with probability 1 - exp(-E(s, a) t) and lands in the target
    with P(s, a, target); the action is chosen on entering s (as in the seed).
    """
    hit = model.probabilities @ np.asarray(target, dtype=np.float64)
    if math.isfinite(t):
        hit = -np.expm1(-model.exit_rates * t) * hit
    choices = _Choices(model, np.ones(model.n_states, dtype=bool), maximise)
    q = hit[choices.pairs]
    best = choices.argopt(q)
    return q[best], choices.pairs[best]


def _compress(
    breaks: list[float], decisions: list[np.ndarray], n_states: int
) -> tuple[np.ndarray, np.ndarray]:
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


def discretisation_steps(model: CTMDP, t: float, epsilon: float) -> int:
    """k with (E t)^2 / (2 k) <= epsilon, E the largest exit rate (seed §3.3.1)."""
    return max(1, math.ceil((model.max_exit_rate * t) ** 2 / (2.0 * epsilon)))


def until_discretised(
    model: CTMDP,
    safe: np.ndarray,
    goal: np.ndarray,
    t: float,
    *,
    epsilon: float,
    maximise: bool,
    max_steps: int = DEFAULT_MAX_STEPS,
) -> BoundedResult:
    """P_opt[safe U<=t goal] by the seed's discretisation (eq. 3.4-3.5, Neuhäußer-Zhang 2010).

    Needs a locally uniform model. k steps of length T = t/k of the discrete MDP with
    P~(s,a,s') = (1 - e^{-E(s)T}) P(s,a,s') + e^{-E(s)T} [s = s']; error <= (E t)^2 / (2k).
    """
    e_state = model.state_exit_rates(method="discretise")
    goal, undecided = _masks(model, safe, goal)
    k = discretisation_steps(model, t, epsilon)
    if k > max_steps:
        raise CTMDPError(
            f"method 'discretise' needs k = {k:.3g} steps for epsilon {epsilon:g} at t = {t:g} "
            f"(largest exit rate {model.max_exit_rate:g}; cap {max_steps:.3g}); use method "
            "'unif' or a larger epsilon"
        )
    p = goal.astype(np.float64)
    ch = _Choices(model, undecided, maximise)
    breaks: list[float] = [0.0]
    decisions: list[np.ndarray] = []
    if ch.und.size and t > 0:
        step = t / k
        jump = -np.expm1(-e_state[ch.src] * step)  # P(at least one jump in T), per pair
        probs = sp.csr_matrix(sp.diags(jump / ch.exit) @ ch.rates)
        stay = 1.0 - jump
        current = None
        for i in range(1, k + 1):
            q = probs @ p + stay * p[ch.src]
            best = ch.argopt(q)
            p[ch.und] = q[best]
            if current is None or not np.array_equal(best, current):
                if current is not None:
                    breaks.append((i - 1) * step)
                    decisions.append(_global(model, ch, current))
                current = best
        breaks.append(t)
        decisions.append(_global(model, ch, current))
    bp, dec = _compress(breaks, decisions, model.n_states)
    err = (model.max_exit_rate * t) ** 2 / (2.0 * k) if ch.und.size else 0.0
    return BoundedResult(
        values=p,
        lower=np.clip(p - err, 0.0, 1.0),
        upper=np.clip(p + err, 0.0, 1.0),
        breakpoints=bp,
        decisions=dec,
        error_bound=err,
        steps=k if ch.und.size else 0,
        method="discretise",
    )


def _global(model: CTMDP, ch: _Choices, local_best: np.ndarray) -> np.ndarray:
    d = np.full(model.n_states, -1, dtype=np.int64)
    d[ch.und] = ch.pairs[local_best]
    return d


def poisson_weights(lam: float, delta: float) -> tuple[np.ndarray, float]:
    """Poisson(lam) probabilities of 0..R and the tail P(N > R) <= delta.

    Small lam: the product recurrence w_n = w_{n-1} lam / n from e^{-lam}, with the tail
    summed from the far terms (no cancellation). Large lam: scipy's log-gamma pmf, stable in
    double precision where Fox-Glynn's scaling would otherwise be needed.
    """
    if lam <= 0.0:
        return np.ones(1), 0.0
    if lam < 400.0:
        top = int(lam + 20.0 * math.sqrt(lam) + 60.0)
        w = np.empty(top + 1)
        w[0] = math.exp(-lam)
        w[1:] = lam / np.arange(1, top + 1)
        w = np.cumprod(w)
        tail = np.cumsum(w[::-1])[::-1]  # tail[n] = P(N >= n)
        ok = np.flatnonzero(tail[1:] <= delta)
        r = int(ok[0]) if ok.size else top - 1
        r = max(r, 1)
        return w[: r + 1], float(tail[r + 1])
    guess = poisson.isf(delta, lam)
    r = int(guess) if math.isfinite(guess) else int(lam)
    if poisson.sf(r, lam) > delta or not math.isfinite(guess):
        span = np.arange(max(r - 1, 0), int(lam + 12.0 * math.sqrt(lam) + 60.0))
        ok = np.flatnonzero(poisson.sf(span, lam) <= delta)
        r = int(span[ok[0]]) if ok.size else int(span[-1])
    return poisson.pmf(np.arange(r + 1), lam), float(poisson.sf(r, lam))


# Models with at most this many (pairs x states) entries use dense products.
DENSE_LIMIT = 200_000

# Order of the Taylor bound on the policy's loss within one interval.
TAYLOR_ORDER = 3


class _Generator:
    """Q_a z for all undecided pairs, and Q_pi z for one choice per undecided state.

    One matrix holds the generator rows R(s, a, .) - E(s, a) [s = .] of every pair, so each
    product is a single matrix-vector multiply. Small models keep it dense: scipy's sparse
    product costs ~15 us of dispatch, more than the arithmetic below DENSE_LIMIT entries.
    """

    def __init__(self, ch: _Choices, n_states: int):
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


def _choose(gen: _Generator, qw: np.ndarray, w: np.ndarray, sign: float):
    """The next interval's policy: greedy on the derivative Q_a w, ties broken by the second
    derivative (Miller's lexicographic rule). Returns (local pairs, selected rows, products)."""
    ch = gen.ch
    score = sign * qw
    grid = ch.grid(score) if sign > 0 else -ch.grid(qw)  # pads are -inf either way
    top = grid.max(axis=1)
    best = ch.table[np.arange(ch.und.size), grid.argmax(axis=1)]
    tie = score >= top[gen.row] - 1e-12 * (1.0 + np.abs(top[gen.row]))
    if np.bincount(gen.row, weights=tie, minlength=ch.und.size).max() <= 1:
        return best, gen.select(best), 0
    z = w.copy()
    z[ch.und] = gen.select(best) @ w  # Q_pi w, zero where nothing moves
    z[~_und_mask(ch, w.size)] = 0.0
    second = np.where(tie, sign * gen.all_pairs(z), -np.inf)
    g2 = np.append(second, -np.inf)[ch.table] if not ch.dense else second.reshape(-1, grid.shape[1])
    best = ch.table[np.arange(ch.und.size), g2.argmax(axis=1)]
    return best, gen.select(best), 2


def _und_mask(ch: _Choices, n: int) -> np.ndarray:
    m = np.zeros(n, dtype=bool)
    m[ch.und] = True
    return m


def _loss_rates(
    gen: _Generator, qw: np.ndarray, w: np.ndarray, best: np.ndarray, sel, h: float, sign: float
) -> tuple[np.ndarray, np.ndarray, int]:
    """gamma(s) >= max_a sign (Q_a - Q_pi) x(u)(s) for all u in [0, h], x(u) = e^{Q_pi u} w.

    Also returns the per-pair bound (``at_h``) that gamma is the per-state maximum of.

    Per pair, g(u) = sign (Q_a - Q_pi) x(u) has Taylor coefficients c_k = sign (Q_a - Q_pi)
    Q_pi^k w and a remainder bounded through ||e^{Q_pi u} y|| <= ||y||; the bound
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
    m_next = float(np.max(np.abs(z[und]))) if und.size else 0.0  # ||Q_pi^{K+1} w||
    k1 = TAYLOR_ORDER + 1
    rem = 2.0 * (ch.exit + ch.exit[best][gen.row]) * (m_next / math.factorial(k1))
    plus = np.maximum(coeffs[1:], 0.0)
    at_h = coeffs[0] + np.array([h**k / math.factorial(k) for k in range(1, k1)]) @ plus
    at_h += rem * h**k1
    at_h[best] = 0.0  # g = 0 exactly for the policy's own action
    return np.maximum(ch.opt_max(at_h), 0.0), at_h, 2 * k1 - 1


class _Spread:
    """N(m)(s) = max of m over s and its successors under any action (undecided rows only).

    (Q_a m)(s) <= q N(m)(s) for m >= 0, which is what the local loss bound needs.
    """

    def __init__(self, gen: _Generator, n_states: int):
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
        out[self.und] = _rows(np.append(m, 0.0)[self.table], np.maximum)
        return out


def _local_loss(spread: _Spread, gamma: np.ndarray, h: float, q: float) -> np.ndarray:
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


def _evolve(gen: _Generator, sel, w: np.ndarray, h: float, delta: float):
    """e^{Q_pi h} w by uniformisation; returns (vector without tail, tail mass, products)."""
    und = gen.ch.und
    scaled = sel / gen.q
    weights, tail = poisson_weights(gen.q * h, delta)
    u = w.copy()
    acc = weights[0] * u[und]
    for n in range(1, weights.size):
        u[und] += scaled @ u
        acc += weights[n] * u[und]
    out = w.copy()
    out[und] = acc
    return out, tail, weights.size - 1


def _reach(spread: _Spread, b: np.ndarray, h: float, q: float) -> np.ndarray:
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


def _propagate(
    gen: _Generator, b: np.ndarray, h: float, delta: float, allowed: np.ndarray
) -> tuple[np.ndarray, int]:
    """An upper bound at h on b' = max_{a allowed} Q_a b (b >= 0, zero on decided states).

    ``allowed`` masks the pairs that may be optimal somewhere in the interval; the others
    cannot steer the error (see ``_sweep``).

    Uniformised, with the action chosen afresh at every jump knowing how many jumps remain
    in the interval: such a prophet does at least as well as any scheduler that sees time,
    so sum_n Poisson(n) (max_a P_a)^n b bounds the optimum; the tail adds ||b||.
    """
    ch = gen.ch
    und = ch.und
    weights, tail = poisson_weights(gen.q * h, delta)
    u = b.copy()
    acc = weights[0] * u[und]
    scaled = gen.scaled
    block = np.where(allowed, 0.0, -np.inf)
    for n in range(1, weights.size):
        u[und] = ch.opt_max(u[ch.src] + scaled @ u + block)
        acc += weights[n] * u[und]
    out = np.zeros_like(b)
    out[und] = acc + tail * float(b.max())
    return out, weights.size - 1


@dataclass(eq=False)
class _Sweep:
    """One backward pass: the policy's value x, the per-state bound B and the decisions."""

    x: np.ndarray
    bound: np.ndarray
    breaks: list[float]
    best: list[np.ndarray]
    steps: int
    predicted: float = 0.0


def _carry(
    gen: _Generator,
    spread: _Spread,
    bound: np.ndarray,
    local: np.ndarray,
    at_h: np.ndarray,
    best: np.ndarray,
    h: float,
    delta: float,
    out: _Sweep,
) -> np.ndarray:
    """The old bound carried over the interval, steered only by actions that may be optimal.

    An action a can be optimal at s during the interval only if (Q_a - Q_pi) v* >= 0 there;
    with v* = x +- e that needs at_h(a) + (E_a + E_pi) max_{s and successors} e >= 0, and
    e <= ebar on [0, h]. Everywhere else the error propagates under the policy's own action,
    so the bound follows the controlled process instead of an adversary's.
    """
    if not bound.any():
        return np.zeros_like(bound)
    ch = gen.ch
    ebar = _reach(spread, bound, h, gen.q) + local
    slack = (ch.exit + ch.exit[best][gen.row]) * spread(ebar)[ch.src]
    allowed = at_h + slack >= 0.0
    allowed[best] = True
    carried, n = _propagate(gen, bound, h, delta, allowed)
    out.steps += n
    return carried


def _prophet(gen: _Generator, v: np.ndarray, h: float, delta: float, maximise: bool):
    """A bound on the optimum at h from the bound v at 0 (upper for max, lower for min).

    The action is chosen afresh at every uniformisation jump knowing how many jumps remain
    in the interval (see ``_propagate``); values lie in [0, 1], so the Poisson tail adds at
    most its mass for max and is dropped for min.
    """
    ch = gen.ch
    und = ch.und
    weights, tail = poisson_weights(gen.q * h, delta)
    u = v.copy()
    acc = weights[0] * u[und]
    scaled = gen.scaled
    for n in range(1, weights.size):
        u[und] = ch.opt(u[ch.src] + scaled @ u)
        acc += weights[n] * u[und]
    out = v.copy()
    out[und] = acc + (tail if maximise else 0.0)
    return out, weights.size - 1


def _sweep(
    model: CTMDP,
    ch: _Choices,
    gen: _Generator,
    goal: np.ndarray,
    t: float,
    *,
    epsilon: float,
    maximise: bool,
    weight=None,
) -> _Sweep:
    """Backwards over remaining time with step control; ``weight(tau)`` (or None) see below.

    Two bounds on the distance e of the policy's value x to the optimum are kept and
    intersected after every interval: B (``_local_loss`` + ``_carry``: exactly zero where no
    action can overtake the policy, tight at small epsilon) and the prophet's bound
    (``_prophet``, which needs no Taylor bound and allows long intervals at loose epsilon).
    Without ``weight`` an interval is accepted while max_s e(s) <= epsilon * elapsed / t.
    With it, while the interval's increments weighted by the occupation measure weight(tau)
    of the focus state (how likely the controlled process is in each state at remaining
    time tau) add up to at most that budget - a prediction of e(focus), checked exactly
    afterwards.
    """
    spread = _Spread(gen, model.n_states)
    sign = 1.0 if maximise else -1.0
    q = gen.q
    und = ch.und
    x = goal.astype(np.float64)
    bound = np.zeros(model.n_states)
    out = _Sweep(x=x, bound=bound, breaks=[0.0], best=[], steps=0)
    tau, prev = 0.0, 0.0
    skip, idle = 0, 0
    h = min(t, 1.0 / q)
    h_min = t * 1e-9
    while tau < t * (1 - 1e-12):
        h = min(h, t - tau)
        qw = gen.all_pairs(x)
        best, sel, n = _choose(gen, qw, x, sign)
        gamma, at_h, n2 = _loss_rates(gen, qw, x, best, sel, h, sign)
        out.steps += 1 + n + n2
        delta = 1e-3 * epsilon * h / t
        local = _local_loss(spread, gamma, h, q)
        budget = epsilon * (tau + h) / t
        edge = x + sign * bound  # the current bound on the optimum
        # The prophet's chain costs as much as the rest; in the weighted mode it is skipped
        # for a while after it has not been the tighter bound several times running.
        use_p = weight is None or skip == 0
        if use_p:
            proph, n = _prophet(gen, edge, h, delta, maximise)
            out.steps += n
        else:
            skip -= 1
        if weight is None:
            new_b = local + _carry(gen, spread, bound, local, at_h, best, h, delta, out)
            nxt, tail, n = _evolve(gen, sel, x, h, delta)
            out.steps += n
        else:
            mu = weight(tau + h)
            inc = float(mu @ local)
            if use_p:
                # the policy's evolution of x and of the bound together (one matrix product)
                both, tail, n = _evolve(gen, sel, np.column_stack((x, edge)), h, delta)
                nxt, mine = both[:, 0].copy(), both[:, 1]
                inc_p = float(mu @ (sign * (proph - mine)))
                idle = idle + 1 if inc_p >= inc else 0
                if idle >= 4:
                    skip, idle = 16, 0
                inc = min(inc, inc_p)
            else:
                nxt, tail, n = _evolve(gen, sel, x, h, delta)
            out.steps += n
            inc += delta
            worst = out.predicted + inc
        if not maximise:
            nxt[und] += tail  # the policy's value is an upper bound for min
        if weight is None:
            new_b[und] += tail
            combined = np.minimum(new_b, np.maximum(sign * (proph - nxt), 0.0))
            worst = float(combined[und].max()) + delta
            inc = worst - prev
        if worst <= budget or h <= h_min:
            if weight is not None:
                new_b = local + _carry(gen, spread, bound, local, at_h, best, h, delta, out)
                new_b[und] += tail  # decided states stay exact
                combined = new_b
                if use_p:
                    combined = np.minimum(combined, np.maximum(sign * (proph - nxt), 0.0))
                out.predicted = worst
            x, bound = nxt, combined
            tau += h
            out.breaks.append(tau)
            out.best.append(best)
            if inc <= 0.25 * epsilon * h / t:  # this interval used under a quarter of its slice
                h *= 2.0
            prev = worst
        else:
            # the loss grows at least quadratically in h near a switch
            room = budget - (out.predicted if weight is not None else prev)
            ratio = room / inc if inc > 0 and room > 0 else 0.0
            h *= min(0.5, max(0.1, 0.9 * math.sqrt(ratio)))
    out.x, out.bound = x, bound
    return out


def _occupation(
    model: CTMDP, gen: _Generator, breaks: list[float], best: list[np.ndarray], start: int
) -> list[np.ndarray]:
    """The distribution of the process from ``start`` under a piecewise policy, at each
    breakpoint of remaining time (forward in time: from remaining t down to 0)."""
    und = gen.ch.und
    mu = np.zeros(model.n_states)
    mu[start] = 1.0
    out = [mu] * len(breaks)
    for k in range(len(best) - 1, -1, -1):
        w, _ = poisson_weights(gen.q * (breaks[k + 1] - breaks[k]), 1e-12)
        step = sp.csr_matrix(gen.select(best[k]).T / gen.q)
        y = mu.copy()
        acc = w[0] * y
        for j in range(1, w.size):
            y = y + step @ y[und]
            acc += w[j] * y
        mu = acc
        out[k] = mu
    return out


def _lookup(breaks: list[float], table: list[np.ndarray]):
    b = np.asarray(breaks)

    def weight(tau: float) -> np.ndarray:
        return table[min(int(np.searchsorted(b, tau - 1e-12 * b[-1])), len(table) - 1)]

    return weight


def until_uniformised(
    model: CTMDP,
    safe: np.ndarray,
    goal: np.ndarray,
    t: float,
    *,
    epsilon: float,
    maximise: bool,
    focus: int | None = None,
) -> BoundedResult:
    """P_opt[safe U<=t goal] with a proven error bound, by uniformisation over adaptive intervals.

    Backwards over remaining time. On each interval the policy pi is fixed (the derivative
    greedy, ties broken lexicographically - Miller's optimal switching rule, as in Buchholz
    and Schulz 2011) and its value x is evolved exactly by uniformisation (about q h products;
    the Poisson tail is dropped on the safe side). x is achieved by the returned policy. The
    distance to the optimum is bounded *per state* by a vector B: by the comparison principle
    for Miller's equation, e = v* - x (max; x - v* for min) obeys e' <= g + max_a Q_a e with
    g the most any other action could gain over pi, so B carries forward under the adversarial
    propagation (``_propagate``) plus the local loss of the interval (``_local_loss``), which
    is exactly zero where no other action can overtake pi.

    ``focus=None``: intervals are accepted while B <= epsilon * elapsed / t at every undecided
    state. ``focus=s``: only B(s) <= epsilon is required (the value a query reports). Losses
    far from where the process from s goes then barely matter, so a first pass with coarse
    fixed steps gives a policy, its occupation measure from s weights the losses of the
    second pass, and B(s) - computed exactly as above, not predicted - is checked at the end;
    if it exceeds epsilon the pass is repeated with the new occupation and a smaller budget,
    and as a last resort the all-states pass is run. Other states keep their own (looser)
    brackets in lower/upper. Works for any CTMDP: policies may switch at any time (late),
    Miller's semantics, equal to the seed's late policies on locally uniform models.
    """
    goal, undecided = _masks(model, safe, goal)
    ch = _Choices(model, undecided, maximise)
    sign = 1.0 if maximise else -1.0
    if not (ch.und.size and t > 0):
        res = _Sweep(
            x=goal.astype(np.float64),
            bound=np.zeros(model.n_states),
            breaks=[0.0],
            best=[],
            steps=0,
        )
    else:
        gen = _Generator(ch, model.n_states)
        res = None
        if focus is not None and undecided[focus]:
            steps = 0
            guide = _rough(model, ch, gen, goal, t, sign)
            steps += guide.steps
            scale = 0.5
            for _ in range(3):
                table = _occupation(model, gen, guide.breaks, guide.best, focus)
                steps += sum(1 for _ in guide.best) * 4
                run = _sweep(
                    model,
                    ch,
                    gen,
                    goal,
                    t,
                    epsilon=epsilon * scale,
                    maximise=maximise,
                    weight=_lookup(guide.breaks, table),
                )
                steps += run.steps
                if run.bound[focus] <= epsilon:
                    run.steps = steps
                    res = run
                    break
                guide, scale = run, scale * 0.25
        if res is None:
            res = _sweep(model, ch, gen, goal, t, epsilon=epsilon, maximise=maximise)
    x, bound = res.x, res.bound
    if focus is None:
        gap = float(bound[ch.und].max()) if ch.und.size else 0.0
    else:
        gap = float(bound[focus])
    other = np.clip(x + sign * bound, 0.0, 1.0)
    lower, upper = (x, other) if maximise else (other, x)
    decisions = [_global(model, ch, b) for b in res.best]
    bp, dec = _compress(res.breaks, decisions, model.n_states)
    return BoundedResult(
        values=0.5 * (lower + upper),
        lower=lower,
        upper=upper,
        breakpoints=bp,
        decisions=dec,
        error_bound=0.5 * gap,
        steps=res.steps,
        method="unif",
    )


def _rough(model: CTMDP, ch: _Choices, gen: _Generator, goal: np.ndarray, t: float, sign: float):
    """A guide policy: the derivative greedy on fixed steps of q h = 4, no bounds (cheap)."""
    k = max(1, math.ceil(gen.q * t / 4.0))
    h = t / k
    x = goal.astype(np.float64)
    out = _Sweep(x=x, bound=np.zeros(model.n_states), breaks=[0.0], best=[], steps=0)
    for i in range(k):
        best, sel, n = _choose(gen, gen.all_pairs(x), x, sign)
        x, _, n2 = _evolve(gen, sel, x, h, 1e-12)
        out.steps += 1 + n + n2
        out.breaks.append((i + 1) * h)
        out.best.append(best)
    out.x = x
    return out


def until_bounded(
    model: CTMDP,
    safe: np.ndarray,
    goal: np.ndarray,
    t: float,
    *,
    epsilon: float,
    maximise: bool,
    method: str = "unif",
    focus: int | None = None,
) -> BoundedResult:
    """Dispatch U<=t to 'unif' (default, fast, any CTMDP) or 'discretise' (the seed's).

    ``focus``: the state whose value must be within epsilon (None: every state). The seed's
    discretisation bounds every state at once and ignores it.
    """
    if not (epsilon > 0 and math.isfinite(epsilon)):
        raise CTMDPError(f"epsilon must be a positive number, got {epsilon!r}")
    if not t >= 0:
        raise CTMDPError(f"time bound must be non-negative, got {t!r}")
    if method == "unif":
        return until_uniformised(
            model, safe, goal, t, epsilon=epsilon, maximise=maximise, focus=focus
        )
    if method == "discretise":
        return until_discretised(model, safe, goal, t, epsilon=epsilon, maximise=maximise)
    raise CTMDPError(f"unknown method {method!r} for U<=t; expected 'unif' or 'discretise'")
