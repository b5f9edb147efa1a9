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

    scipy evaluates the pmf through log-gamma, stable for any lam (no Fox-Glynn scaling
    needed in double precision); R is the smallest count whose survival function is <= delta.
    """
    if lam <= 0.0:
        return np.ones(1), 0.0
    guess = poisson.isf(delta, lam)
    r = int(guess) if math.isfinite(guess) else int(lam)
    if poisson.sf(r, lam) > delta or not math.isfinite(guess):
        # isf can be off by a few or fail for tiny delta: scan a window of candidates.
        span = np.arange(max(r - 1, 0), int(lam + 12.0 * math.sqrt(lam) + 60.0))
        ok = np.flatnonzero(poisson.sf(span, lam) <= delta)
        r = int(span[ok[0]]) if ok.size else int(span[-1])
    r = max(r, 1)
    return poisson.pmf(np.arange(r + 1), lam), float(poisson.sf(r, lam))


@dataclass
class _Uniformised:
    """The uniformised operator (rate q) on the undecided states' pairs."""

    ch: _Choices
    scaled: sp.csr_matrix  # R / q per local pair
    stay: np.ndarray  # 1 - E(s, a) / q per local pair

    def apply(self, v: np.ndarray) -> np.ndarray:
        return self.scaled @ v + self.stay * v[self.ch.src]


def _interval(
    uni: _Uniformised,
    w_pol: np.ndarray,
    w_opt: np.ndarray,
    lam: float,
    delta: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """One interval of remaining time of length h = lam / q.

    Returns (policy value, optimistic bound, chosen local pairs, matrix-vector products).
    The optimistic bound lets the scheduler know how many uniformised jumps N will happen in
    the interval: it is the Poisson mixture of the n-step optimal values, at least the value
    of any (late, time-dependent) policy. The policy value is exact for the interval's fixed
    choice: the pair maximising the first jump followed by the optimistic continuation.
    """
    ch = uni.ch
    und = ch.und
    weights, tail = poisson_weights(lam, delta)
    big = ch.maximise
    v = w_opt.copy()
    acc_opt = weights[0] * v[und]
    acc_q = np.zeros(ch.pairs.size)
    for n in range(1, weights.size):
        q = uni.apply(v)
        acc_q += weights[n] * q
        v[und] = ch.opt(q)
        acc_opt += weights[n] * v[und]
    optimistic = w_opt.copy()
    optimistic[und] = acc_opt + (tail if big else 0.0)

    best = ch.argopt(acc_q)
    scaled = uni.scaled[best]
    stay = uni.stay[best]
    u = w_pol.copy()
    acc_pol = weights[0] * u[und]
    for n in range(1, weights.size):
        u[und] = scaled @ u + stay * u[und]
        acc_pol += weights[n] * u[und]
    achieved = w_pol.copy()
    achieved[und] = acc_pol + (0.0 if big else tail)
    return achieved, optimistic, best, 2 * (weights.size - 1)


def until_uniformised(
    model: CTMDP,
    safe: np.ndarray,
    goal: np.ndarray,
    t: float,
    *,
    epsilon: float,
    maximise: bool,
) -> BoundedResult:
    """P_opt[safe U<=t goal] with a proven bound, by uniformisation over adaptive intervals.

    Backwards over remaining time, each interval carries two vectors: the exact value of a
    piecewise-constant policy (a lower bound for max, upper for min) and the value of a
    scheduler that knows the number of uniformised jumps ahead (an upper bound for max, lower
    for min; Unif+ idea, Butkova et al. 2015). Both maps are monotone and non-expansive, so
    the gap accumulates additively; an interval is accepted when the gap stays within
    epsilon * (elapsed / t), otherwise it is shortened. When the optimal policy does not
    switch, one interval suffices: about q t + O(sqrt(q t)) products per vector, q the largest
    exit rate. Works for any CTMDP (late schedulers, Miller's equation); no local uniformity.
    """
    goal, undecided = _masks(model, safe, goal)
    ch = _Choices(model, undecided, maximise)
    w_pol = goal.astype(np.float64)
    w_opt = w_pol.copy()
    breaks: list[float] = [0.0]
    decisions: list[np.ndarray] = []
    steps = 0
    gap = 0.0
    if ch.und.size and t > 0:
        q = float(ch.exit.max())
        uni = _Uniformised(ch, sp.csr_matrix(ch.rates / q), 1.0 - ch.exit / q)
        tau = 0.0
        h = t
        h_min = t * 1e-9
        while tau < t * (1 - 1e-12):
            h = min(h, t - tau)
            budget = epsilon * (tau + h) / t
            delta = 1e-3 * epsilon * h / t
            a, b, best, n = _interval(uni, w_pol, w_opt, q * h, delta)
            steps += n
            new_gap = float(np.max(np.abs(b - a)))
            local = max(new_gap - gap, 0.0)
            if new_gap <= budget or h <= h_min:
                tau += h
                w_pol, w_opt, gap = a, b, new_gap
                breaks.append(tau)
                decisions.append(_global(model, ch, best))
                # Next length: the local gap grows about quadratically in h; aim under budget.
                slack = epsilon * tau / t - gap
                if local <= 0.0:
                    h *= 2.0
                else:
                    c = local / (h * h)
                    rate = epsilon / t
                    target = rate / c + math.sqrt(max(slack, 0.0) / c)
                    h = min(2.0 * h, max(0.25 * h, 0.8 * target))
            else:
                allowed = max(budget - gap, 0.0)
                shrink = 0.9 * math.sqrt(allowed / local) if local > 0 else 0.5
                h *= min(0.5, max(0.1, shrink))
    lower, upper = (w_pol, w_opt) if maximise else (w_opt, w_pol)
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
