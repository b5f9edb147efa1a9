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
        g = self.grid(q)
        return g.max(axis=1) if self.maximise else g.min(axis=1)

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


# Order of the Taylor bound on the policy's loss within one interval, and the number of
# sample points of its Riemann sum.
TAYLOR_ORDER = 3
SAMPLES = 8


class _Generator:
    """Q_a z for all undecided pairs, and Q_pi z for one choice per undecided state.

    One sparse matrix holds the generator rows R(s, a, .) - E(s, a) [s = .] of every pair, so
    each product is a single sparse matrix-vector multiply.
    """

    def __init__(self, ch: _Choices, n_states: int):
        self.ch = ch
        self.q = float(ch.exit.max())
        m = ch.pairs.size
        diag = sp.csr_matrix((-ch.exit, (np.arange(m), ch.src)), shape=(m, n_states))
        self.gen = sp.csr_matrix(ch.rates + diag)
        row = np.empty(m, dtype=np.int64)
        valid = ch.table < m
        row[ch.table[valid]] = np.nonzero(valid)[0]
        self.row = row  # undecided-state index of each local pair

    def all_pairs(self, z: np.ndarray) -> np.ndarray:
        return self.gen @ z

    def select(self, best: np.ndarray) -> sp.csr_matrix:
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


def _loss_bound(
    gen: _Generator, qw: np.ndarray, w: np.ndarray, best: np.ndarray, sel, h: float, sign: float
) -> tuple[float, int]:
    """b with b' >= max_{s, a} sign (Q_a - Q_pi) x(s) on [0, h], x(s) = e^{Q_pi s} w.

    Then x + sign b (on undecided states) is a super- (max) or sub- (min) solution of
    Miller's equation dv/ds = opt_a Q_a v, so it bounds the optimum by the comparison
    principle (the optimal value solves it; Q_a 1 <= 0 on undecided rows). Per pair,
    g(s) = sign (Q_a - Q_pi) x(s) has Taylor coefficients c_k = sign (Q_a - Q_pi) Q_pi^k w
    and a remainder bounded through ||e^{Q_pi s} y|| <= ||y||. The bound
    g(s) <= c_0 + sum_k c_k^+ s^k / k! + rem s^{K+1} is non-decreasing in s, so a
    right-endpoint Riemann sum over SAMPLES points bounds the integral of its maximum.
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
    plus[:, best] = 0.0  # g = 0 exactly for the policy's own action
    base = coeffs[0].copy()
    base[best] = 0.0
    rem[best] = 0.0
    at_h = base + np.array([h**k / math.factorial(k) for k in range(1, k1)]) @ plus + rem * h**k1
    cand = np.flatnonzero(at_h > 0.0)  # the bound is non-decreasing: others never count
    if cand.size == 0:
        return 0.0, 2 * TAYLOR_ORDER + 1
    svals = h * np.arange(1, SAMPLES + 1) / SAMPLES
    powers = np.array([[s**k / math.factorial(k) for k in range(1, k1)] for s in svals])
    poly = base[cand][None, :] + powers @ plus[:, cand]
    poly += svals[:, None] ** k1 * rem[cand][None, :]
    total = float(np.maximum(poly.max(axis=1), 0.0).sum())
    return total * h / SAMPLES, 2 * TAYLOR_ORDER + 1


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


def until_uniformised(
    model: CTMDP,
    safe: np.ndarray,
    goal: np.ndarray,
    t: float,
    *,
    epsilon: float,
    maximise: bool,
) -> BoundedResult:
    """P_opt[safe U<=t goal] with a proven error bound, by uniformisation over adaptive intervals.

    Backwards over remaining time. On each interval the policy pi is fixed (the derivative
    greedy, ties broken lexicographically - Miller's optimal switching rule, as in Buchholz
    and Schulz 2011); its exact value over the interval comes from uniformisation with
    Poisson weights (about q h + O(sqrt(q h)) products). That value is achieved by the
    returned policy, so it bounds the optimum from one side; a Taylor bound on how much any
    other action could gain along the way (the comparison principle for Miller's equation)
    bounds it from the other. The bounds' gap adds up over intervals; an interval is accepted
    while the gap stays within epsilon * elapsed / t, and shortened otherwise. Where the
    optimal policy does not switch the gain is exactly zero and intervals grow, so the work
    is close to q t products. Works for any CTMDP: policies may switch at any time (late),
    Miller's semantics, equal to the seed's late policies on locally uniform models.
    """
    goal, undecided = _masks(model, safe, goal)
    ch = _Choices(model, undecided, maximise)
    sign = 1.0 if maximise else -1.0
    w = goal.astype(np.float64)
    breaks: list[float] = [0.0]
    decisions: list[np.ndarray] = []
    steps = 0
    gap = 0.0
    if ch.und.size and t > 0:
        gen = _Generator(ch, model.n_states)
        q = gen.q
        tau = 0.0
        h = min(t, 1.0 / q)
        h_min = t * 1e-9
        qw = gen.all_pairs(w)
        best, sel, n = _choose(gen, qw, w, sign)
        steps += 1 + n
        while tau < t * (1 - 1e-12):
            h = min(h, t - tau)
            budget = epsilon * (tau + h) / t - gap
            loss, n = _loss_bound(gen, qw, w, best, sel, h, sign)
            steps += n
            delta = 1e-3 * epsilon * h / t
            if loss + delta <= budget or h <= h_min:
                nxt, tail, n = _evolve(gen, sel, w, h, delta)
                steps += n
                if not maximise:
                    nxt[ch.und] += tail  # the policy's value is an upper bound for min
                tau += h
                gap += loss + tail
                w = nxt
                breaks.append(tau)
                decisions.append(_global(model, ch, best))
                h = 2.0 * h if loss <= 0.25 * budget else h
                qw = gen.all_pairs(w)
                best, sel, n = _choose(gen, qw, w, sign)
                steps += 1 + n
            else:
                # the loss grows at least quadratically in h near a switch
                ratio = budget / loss if loss > 0 else 0.25
                h *= min(0.5, max(0.1, 0.9 * math.sqrt(max(ratio, 0.0))))
    achieved = w
    other = np.clip(achieved + sign * gap * undecided, 0.0, 1.0)
    lower, upper = (achieved, other) if maximise else (other, achieved)
    bp, dec = _compress(breaks, decisions, model.n_states)
    return BoundedResult(
        values=0.5 * (lower + upper),
        lower=lower,
        upper=upper,
        breakpoints=bp,
        decisions=dec,
        error_bound=0.5 * gap,
        steps=steps,
        method="unif",
    )


def until_bounded(
    model: CTMDP,
    safe: np.ndarray,
    goal: np.ndarray,
    t: float,
    *,
    epsilon: float,
    maximise: bool,
    method: str = "unif",
) -> BoundedResult:
    """Dispatch U<=t to 'unif' (default, fast, any CTMDP) or 'discretise' (the seed's)."""
    if not (epsilon > 0 and math.isfinite(epsilon)):
        raise CTMDPError(f"epsilon must be a positive number, got {epsilon!r}")
    if not t >= 0:
        raise CTMDPError(f"time bound must be non-negative, got {t!r}")
    if method == "unif":
        return until_uniformised(model, safe, goal, t, epsilon=epsilon, maximise=maximise)
    if method == "discretise":
        return until_discretised(model, safe, goal, t, epsilon=epsilon, maximise=maximise)
    raise CTMDPError(f"unknown method {method!r} for U<=t; expected 'unif' or 'discretise'")
