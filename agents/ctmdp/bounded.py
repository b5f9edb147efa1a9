"""Time-bounded CTMDP objectives: X<=t (eq. 3.1) and U<=t by discretisation or uniformisation."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from tlswarm.agents.ctmdp.choices import (
    BoundedResult,
    Choices,
    compress,
    decisions_of,
    poisson_weights,
    split_masks,
)
from tlswarm.agents.ctmdp.limits import MAX_UNIF_STEPS, check_steps
from tlswarm.agents.ctmdp.model import CTMDP, CTMDPError, Floats, Ints, Mask
from tlswarm.agents.ctmdp.unif import until_uniformised

__all__ = [
    "BoundedResult",
    "discretisation_steps",
    "next_bounded",
    "poisson_weights",
    "until_bounded",
    "until_discretised",
    "until_uniformised",
]

# The seed's discretisation needs (E t)^2 / (2 epsilon) steps; beyond this it is refused
# with a message rather than left running for hours.
DEFAULT_MAX_STEPS = 20_000_000
# A time bound whose E*t is below this share of epsilon is answered as t = 0 (error E*t).
TINY_STEPS = 1e-3


def next_bounded(model: CTMDP, target: Mask, t: float, *, maximise: bool) -> tuple[Floats, Ints]:
    """P_opt[X<=t target] per state by eq. 3.1 and the stationary optimal pair per state.

    The jump happens within t with probability 1 - exp(-E(s, a) t) and lands in the target
    with P(s, a, target); the action is chosen on entering s (as in the seed).
    """
    hit = model.probabilities @ np.asarray(target, dtype=np.float64)
    if math.isfinite(t):
        hit = -np.expm1(-model.exit_rates * t) * hit
    choices = Choices(model, np.ones(model.n_states, dtype=bool), maximise)
    q = hit[choices.pairs]
    best = choices.argopt(q)
    return q[best], choices.pairs[best]


def discretisation_steps(model: CTMDP, t: float, epsilon: float) -> int:
    """k with (E t)^2 / (2 k) <= epsilon, E the largest exit rate (seed §3.3.1)."""
    return max(1, math.ceil((model.max_exit_rate * t) ** 2 / (2.0 * epsilon)))


def until_discretised(
    model: CTMDP,
    safe: Mask,
    goal: Mask,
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
    goal, undecided = split_masks(model, safe, goal)
    k = discretisation_steps(model, t, epsilon)
    if k > max_steps:
        raise CTMDPError(
            f"method 'discretise' needs k = {k:.3g} steps for epsilon {epsilon:g} at t = {t:g} "
            f"(largest exit rate {model.max_exit_rate:g}; cap {max_steps:.3g}); use method "
            "'unif' or a larger epsilon"
        )
    p = goal.astype(np.float64)
    ch = Choices(model, undecided, maximise)
    breaks: list[float] = [0.0]
    decisions: list[Ints] = []
    if ch.und.size and t > 0:
        step = t / k
        jump = -np.expm1(-e_state[ch.src] * step)  # P(at least one jump in T), per pair
        import scipy.sparse as sp  # the seed's method only: time-bounded 'unif' needs none

        probs = sp.csr_matrix(sp.diags(jump / ch.exit) @ ch.rates.to_scipy())
        stay = 1.0 - jump
        current: Ints | None = None
        for i in range(1, k + 1):
            q = probs @ p + stay * p[ch.src]
            best = ch.argopt(q)
            p[ch.und] = q[best]
            if current is None or not np.array_equal(best, current):
                if current is not None:
                    breaks.append((i - 1) * step)
                    decisions.append(decisions_of(model, ch, current))
                current = best
        breaks.append(t)
        assert current is not None  # k >= 1 steps ran
        decisions.append(decisions_of(model, ch, current))
    bp, dec = compress(breaks, decisions, model.n_states)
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


def until_bounded(
    model: CTMDP,
    safe: Mask,
    goal: Mask,
    t: float,
    *,
    epsilon: float,
    maximise: bool,
    method: str = "unif",
    focus: int | None = None,
    max_steps: float = MAX_UNIF_STEPS,
    where: str = "U<=t",
) -> BoundedResult:
    """Dispatch U<=t to 'unif' (default, fast, any CTMDP) or 'discretise' (the seed's).

    ``focus``: the state whose value must be within epsilon (None: every state). The seed's
    discretisation bounds every state at once and ignores it. ``max_steps``: the limit on
    'unif''s E*t (``where`` names the operator in its message), checked before any step.
    """
    if not (epsilon > 0 and math.isfinite(epsilon)):
        raise CTMDPError(f"epsilon must be a positive number, got {epsilon!r}")
    if not t >= 0:
        raise CTMDPError(f"time bound must be non-negative, got {t!r}")
    if method == "unif":
        qt = _check_steps(model, safe, goal, t, max_steps=max_steps, where=where)
        if 0.0 < qt <= TINY_STEPS * epsilon:
            # No jump within t but with probability <= 1 - e^{-qt} <= qt: the value of t = 0
            # (goal 1, else 0) is within qt, and the bounds' Taylor terms (h^4) would
            # underflow for bounds like 1e-320.
            return _no_time(model, safe, goal, qt, maximise=maximise, focus=focus)
        return until_uniformised(
            model, safe, goal, t, epsilon=epsilon, maximise=maximise, focus=focus
        )
    if method == "discretise":
        return until_discretised(model, safe, goal, t, epsilon=epsilon, maximise=maximise)
    raise CTMDPError(f"unknown method {method!r} for U<=t; expected 'unif' or 'discretise'")


def _no_time(
    model: CTMDP, safe: Mask, goal: Mask, qt: float, *, maximise: bool, focus: int | None
) -> BoundedResult:
    """U<=t for q t <= TINY_STEPS * epsilon: the t = 0 answer, within qt."""
    res = until_uniformised(model, safe, goal, 0.0, epsilon=1.0, maximise=maximise, focus=focus)
    und = np.asarray(safe, bool) & ~np.asarray(goal, bool)
    # reaching the goal needs a jump, max and min alike: the optimum is in [0, qt] there
    upper = res.values.copy()
    upper[und] = np.minimum(upper[und] + qt, 1.0)
    return dataclasses.replace(res, lower=res.values.copy(), upper=upper, error_bound=qt)


def _check_steps(
    model: CTMDP, safe: Mask, goal: Mask, t: float, *, max_steps: float, where: str
) -> float:
    """E*t of the states still undecided (safe, not goal) against the limit (limits.py);
    returns E*t (0 where nothing is undecided)."""
    if t <= 0:
        return 0.0
    pairs = np.flatnonzero((np.asarray(safe, bool) & ~np.asarray(goal, bool))[model.pair_state])
    if pairs.size == 0:
        return 0.0
    k = int(pairs[np.argmax(model.exit_rates[pairs])])
    q = float(model.exit_rates[k])
    detail = f"exit rate {q:g} of state {int(model.pair_state[k])}, action {model.pair_name(k)!r}"
    check_steps(q, t, where=where, detail=detail, max_steps=max_steps)
    return q * t
