"""X<=t under the scheduler class of U<=t: the action may switch with the remaining time (exact)."""

from __future__ import annotations

import math

import numpy as np

from tlswarm.agents.ctmdp.choices import BoundedResult
from tlswarm.agents.ctmdp.model import CTMDP, UNIFORM_RTOL, Floats, Ints, Mask
from tlswarm.agents.ctmdp.policy import SCHEDULER

__all__ = ["SCHEDULER", "next_switching"]


def next_switching(model: CTMDP, target: Mask, t: float, *, maximise: bool) -> BoundedResult:
    """P_opt[X<=t target] per state when the action in effect may change with the remaining time.

    This is the scheduler class of `U<=t` (the action that counts is the one in effect when
    the first jump fires), so `X<=t f` and `F<=t f` agree wherever they describe one event.
    Per state the value solves the scalar Miller equation v' = opt_a (r_a - E_a v), v(0) = 0,
    with r_a = R(s, a, target): each action's right-hand side is a line in v, so the optimum
    follows the lines' upper (lower) envelope, switching where two lines cross; between
    switches v(r) = c_a + (v - c_a) e^{-E_a r} exactly (c_a = P(s, a, target)). On a locally
    uniform state the lines are parallel, nothing switches and the value is eq. 3.1's
    (1 - e^{-E t}) max_a P(s, a, target), the seed's stationary policy.
    """
    t = float(t)
    hit = model.probabilities @ np.asarray(target, dtype=np.float64)  # c_a per pair
    exit_ = model.exit_rates
    ptr = model.pair_ptr
    sign = 1.0 if maximise else -1.0
    n = model.n_states
    values = np.zeros(n)
    # The stationary first choice (at remaining time 0+) per state; switches listed apart.
    first = np.empty(n, dtype=np.int64)
    switches: list[tuple[float, int, int]] = []  # (remaining time, state, new pair)
    if math.isinf(t):
        # X f without bound: the first jump happens surely, v = opt_a P(s, a, f).
        for s in range(n):
            lo, hi = int(ptr[s]), int(ptr[s + 1])
            k = lo + int(np.argmax(sign * hit[lo:hi]))
            values[s], first[s] = hit[k], k
        return _result(values, first, switches, t, n)
    grow = -np.expm1(-exit_ * t)  # 1 - e^{-E t} per pair
    for s in range(n):
        lo, hi = int(ptr[s]), int(ptr[s + 1])
        e = exit_[lo:hi]
        if hi - lo == 1 or e.max() - e.min() <= UNIFORM_RTOL * e.max():
            # parallel lines: eq. 3.1 (first best on ties, as the seed's argmax)
            q = grow[lo:hi] * hit[lo:hi]
            k = lo + int(np.argmax(sign * q))
            values[s], first[s] = q[k - lo], k
            continue
        values[s], first[s] = _envelope(s, lo, e, hit[lo:hi], t, sign, switches)
    return _result(values, first, switches, t, n)


def _envelope(
    s: int,
    lo: int,
    e: Floats,
    c: Floats,
    t: float,
    sign: float,
    switches: list[tuple[float, int, int]],
) -> tuple[float, int]:
    """Follow the optimal line of one state from v = 0 to remaining time t (exact events)."""
    rate = e * c  # r_a: the rate into the target
    v, r = 0.0, 0.0
    a = _best(rate, e, v, sign)
    start = lo + a
    while True:
        # The next crossing where another line overtakes a as v moves towards c[a]: for max
        # (v rising, f_a > 0) only lines with smaller E gain on a; for min, larger E.
        slope = rate[a] - e[a] * v
        if slope <= 0.0:
            break  # v stays where it is (no action moves it towards the target)
        cross = math.inf
        nxt = -1
        for b in range(e.size):
            if b == a or sign * (e[b] - e[a]) >= 0.0:
                continue
            vx = (rate[b] - rate[a]) / (e[b] - e[a])
            if v < vx < c[a] and vx < cross:
                cross, nxt = vx, b
        dt = math.inf if nxt < 0 else math.log((c[a] - v) / (c[a] - cross)) / e[a]
        if r + dt >= t:
            v = v - (c[a] - v) * math.expm1(-e[a] * (t - r))
            break
        r += dt
        v = cross
        a = _best(rate, e, v, sign)
        switches.append((r, s, lo + a))
    return v, start


def _best(rate: Floats, e: Floats, v: float, sign: float) -> int:
    """argopt_a f_a(v) = r_a - E_a v; ties (crossings) go to the action whose line is better
    just after (for max the smaller E, for min the larger: Miller's second-derivative rule)."""
    f = sign * (rate - e * v)
    top = f.max()
    # at a crossing the two lines agree up to rounding of r_a - E_a v
    tol = 1e-9 * max(float(np.max(np.abs(rate))), float(np.max(e)) * abs(v), 1e-300)
    tied = np.flatnonzero(f >= top - tol)
    return int(tied[np.argmax(-sign * e[tied])]) if tied.size > 1 else int(tied[0])


def _result(
    values: Floats, first: Ints, switches: list[tuple[float, int, int]], t: float, n: int
) -> BoundedResult:
    """Piecewise-constant decisions in remaining time: a breakpoint at every switch of any
    state (one interval, a stationary policy, when nothing switches)."""
    switches.sort()
    times = sorted({r for r, _, _ in switches})
    end = t if math.isfinite(t) else math.inf
    breaks = np.array([0.0, *times, end], dtype=np.float64)
    rows = np.empty((len(times) + 1, n), dtype=np.int64)
    current = first.copy()
    rows[0] = current
    at = {r: k for k, r in enumerate(times, start=1)}
    for k in range(1, len(times) + 1):
        rows[k] = rows[k - 1]
    for r, s, pair in switches:  # sorted by time: later rows take the new pair
        rows[at[r] :, s] = pair
    return BoundedResult(
        values=values,
        lower=values.copy(),
        upper=values.copy(),
        breakpoints=breaks,
        decisions=rows,
        error_bound=0.0,
        steps=0,
        method="exact",
    )
