"""U<=t by uniformisation over adaptive intervals, with a proven per-state error bound."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from tlswarm.agents.ctmdp.choices import (
    BoundedResult,
    Choices,
    compress,
    decisions_of,
    poisson_weights,
    split_masks,
)
from tlswarm.agents.ctmdp.model import CTMDP
from tlswarm.agents.ctmdp.unif_bounds import (
    Generator,
    Spread,
    carry,
    choose,
    evolve,
    local_loss,
    loss_rates,
    poisson_sum,
    prophet,
)

# The focus mode's first budget, as a share of epsilon: its prediction of the focus state's
# bound came within 0.8-1.1x of the computed bound on the benchmark models.
FOCUS_SCALE = 0.8
# The guide and its occupation measure only steer the step control: a loose Poisson tail.
GUIDE_TAIL = 1e-6

# Each interval's Poisson tails (and the loss series' global rests) may take this share of
# its slice of epsilon.
TAIL_SHARE = 1e-2
# In the weighted mode the prophet counts as useful only where it bounds the increment at
# under PROPHET_USEFUL of B's; after 4 useless runs it is skipped for PROPHET_SKIP intervals
# (at tight epsilon it rarely helps, and it costs a product over all pairs per jump).
PROPHET_USEFUL = 0.1
PROPHET_SKIP = 64


@dataclass(eq=False)
class _Sweep:
    """One backward pass: the policy's value x, the per-state bound B and the decisions."""

    x: np.ndarray
    bound: np.ndarray
    breaks: list[float]
    best: list[np.ndarray]
    steps: int
    predicted: float = 0.0


def _sweep(
    gen: Generator,
    t: float,
    *,
    epsilon: float,
    maximise: bool,
    weight=None,
) -> _Sweep:
    """Backwards over remaining time with step control; ``weight(tau)`` (or None) see below.

    Two bounds on the distance e of the policy's value x to the optimum are kept and
    intersected after every interval: B (``local_loss`` + ``carry``: exactly zero where no
    action can overtake the policy, tight at small epsilon) and the prophet's bound
    (``prophet``, which needs no Taylor bound and allows long intervals at loose epsilon).
    Without ``weight`` an interval is accepted while max_s e(s) <= epsilon * elapsed / t.
    With it, while the interval's increments weighted by the occupation measure weight(tau)
    of the focus state (how likely the controlled process is in each state at remaining
    time tau) add up to at most that budget - a prediction of e(focus), checked exactly
    afterwards.
    """
    spread = Spread(gen)
    sign = 1.0 if maximise else -1.0
    q = gen.q
    x = np.zeros(gen.ch.und.size)  # on the undecided states (see Generator)
    bound = np.zeros_like(x)
    out = _Sweep(x=x, bound=bound, breaks=[0.0], best=[], steps=0)
    tau, prev = 0.0, 0.0
    skip, idle = 0, 0
    h = min(t, 1.0 / q)
    h_min = t * 1e-9
    while tau < t * (1 - 1e-12):
        h = min(h, t - tau)
        qw = gen.values(x)
        best, pol, n = choose(gen, qw, sign)
        delta = TAIL_SHARE * epsilon * h / t
        gamma, at_h, pb, n2 = loss_rates(gen, spread, qw, best, h, sign, delta)
        out.steps += 1 + n + n2
        budget = epsilon * (tau + h) / t
        mu = weight(tau + h) if weight is not None else None
        # Switch location: where another action overtakes the policy inside the interval
        # (in a state that matters), end the interval just before it, or switch at once if
        # it overtakes immediately; then that pair's loss is zero instead of shrinking h
        # until the loss of a late switch fits the budget.
        # (only in the weighted mode while the prophet's bound is idle: at loose epsilon it
        # covers such switches with long intervals, and cutting would only shorten them)
        for _ in range(2 if skip > 0 else 0):
            hot = _hot_pairs(gen, at_h, gamma, mu, h, budget - out.predicted)
            if hot.size == 0:
                break
            cross = pb.crossing(hot, h)
            now = hot[cross < 0.05 * h]
            if now.size:
                # overtaking at once: the overtaking action is the better one to start with
                best = best.copy()
                best[gen.row[now]] = now
                pol = gen.select(best)
            else:
                h = float(cross.min())
                delta = TAIL_SHARE * epsilon * h / t
            gamma, at_h, pb, n2 = loss_rates(gen, spread, qw, best, h, sign, delta)
            out.steps += n2
            budget = epsilon * (tau + h) / t
            mu = weight(tau + h)
        local, n = local_loss(gen, gamma, h, delta)
        out.steps += n
        edge = x + sign * bound  # the current bound on the optimum
        # The prophet's chain costs as much as the rest; in the weighted mode it is skipped
        # for a while after it has not been the tighter bound several times running.
        use_p = weight is None or skip == 0
        if use_p:
            proph, n = prophet(gen, edge, h, delta, maximise)
            out.steps += n
        else:
            skip -= 1
        if weight is None:
            nxt, tail, n = evolve(pol, q, x, h, delta, value=True)
            out.steps += n
        else:
            inc = float(mu @ local)
            if use_p:
                # the policy's evolution of x and of the bound together (one matrix product)
                both, tail, n = evolve(pol, q, np.column_stack((x, edge)), h, delta, value=True)
                nxt, mine = both[:, 0].copy(), both[:, 1]
                inc_p = float(mu @ (sign * (proph - mine)))
                idle = idle + 1 if inc_p >= PROPHET_USEFUL * inc else 0
                if idle >= 4:
                    skip, idle = PROPHET_SKIP, 0
                inc = min(inc, inc_p)
            else:
                nxt, tail, n = evolve(pol, q, x, h, delta, value=True)
            out.steps += n
            inc += delta
            worst = out.predicted + inc
        if not maximise:
            nxt += tail  # the policy's value is an upper bound for min

        if weight is None:
            carried, n = carry(gen, spread, bound, local, at_h, best, h, delta, pol)
            out.steps += n
            combined = _tighten(local + carried, tail, proph, nxt, sign)
            worst = float(combined.max()) + delta
            inc = worst - prev
        if worst <= budget or h <= h_min:
            if weight is not None:
                # in the weighted mode only an accepted interval pays for carrying B
                carried, n = carry(gen, spread, bound, local, at_h, best, h, delta, pol)
                out.steps += n
                combined = _tighten(local + carried, tail, proph if use_p else None, nxt, sign)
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


def _tighten(
    new_b: np.ndarray,
    tail: float,
    proph: np.ndarray | None,
    nxt: np.ndarray,
    sign: float,
) -> np.ndarray:
    """The new bound: B (carried plus local loss) plus the Poisson tail on undecided states
    (decided ones stay exact), intersected with the prophet's bound where it ran."""
    new_b += tail
    if proph is None:
        return new_b
    return np.minimum(new_b, np.maximum(sign * (proph - nxt), 0.0))


def _hot_pairs(
    gen: Generator,
    at_h: np.ndarray,
    gamma: np.ndarray,
    mu: np.ndarray,
    h: float,
    room: float,
) -> np.ndarray:
    """Local pairs whose possible gain, weighted by the occupation mu, would take a
    noticeable share of the room left."""
    if not gamma.any():
        return np.zeros(0, dtype=np.int64)
    cand = np.flatnonzero(at_h > 0.0)
    share = mu[gen.row[cand]] * at_h[cand] * h
    return cand[share > 0.25 * max(room, 0.0)]


def _occupation(
    gen: Generator, breaks: list[float], best: list[np.ndarray], start: int
) -> tuple[list[np.ndarray], int]:
    """The distribution of the process from undecided state ``start`` (its index) under a
    piecewise policy, on the undecided states, at each breakpoint of remaining time (forward
    in time: from remaining t down to 0). Mass that reaches a decided state stays there."""
    mu = np.zeros(gen.ch.und.size)
    mu[start] = 1.0
    out = [mu] * len(breaks)
    steps = 0
    for k in range(len(best) - 1, -1, -1):
        w, _ = poisson_weights(gen.q * (breaks[k + 1] - breaks[k]), GUIDE_TAIL)
        mu = poisson_sum(mu, gen.select(best[k]).jump.rmatvec, w)
        out[k] = mu
        steps += w.size - 1
    return out, steps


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
    propagation (``propagate``) plus the local loss of the interval (``local_loss``), which
    is exactly zero where no other action can overtake pi.

    ``focus=None``: intervals are accepted while B <= epsilon * elapsed / t at every undecided
    state. ``focus=s``: only B(s) <= epsilon is required (the value a query reports). Losses
    far from where the process from s goes then barely matter, so a guide pass with fixed
    steps (q h = 1, no bounds) gives a policy, its occupation measure from s weights the
    losses of the bounded pass (budget FOCUS_SCALE * epsilon), and B(s) - computed exactly
    as above, not predicted - is checked at the end; if it exceeds epsilon the pass is
    repeated, guided by its own policy, with the budget cut by the miss, and as a last
    resort the all-states pass is run. Other states keep their own (looser)
    brackets in lower/upper. Works for any CTMDP: policies may switch at any time (late),
    Miller's semantics, equal to the seed's late policies on locally uniform models.
    """
    goal, undecided = split_masks(model, safe, goal)
    ch = Choices(model, undecided, maximise)
    sign = 1.0 if maximise else -1.0
    nu = ch.und.size
    res = _Sweep(x=np.zeros(nu), bound=np.zeros(nu), breaks=[0.0], best=[], steps=0)
    spot = int(np.searchsorted(ch.und, focus)) if focus is not None and undecided[focus] else None
    if nu and t > 0:
        gen = Generator(ch, goal)
        done = False
        if spot is not None:
            steps = 0
            guide = _rough(gen, t, sign)
            steps += guide.steps
            scale = FOCUS_SCALE
            for _ in range(3):
                table, n = _occupation(gen, guide.breaks, guide.best, spot)
                steps += n
                run = _sweep(
                    gen,
                    t,
                    epsilon=epsilon * scale,
                    maximise=maximise,
                    weight=_lookup(guide.breaks, table),
                )
                steps += run.steps
                if run.bound[spot] <= epsilon:
                    run.steps = steps
                    res, done = run, True
                    break
                # the run's own policy guides the next pass, whose prediction is then close
                # (within ~10% on the benchmark models); the budget is cut by the miss
                ratio = float(run.bound[spot]) / (epsilon * scale)
                guide, scale = run, max(0.05, min(0.8, 0.9 / ratio)) * scale
        if not done:
            res = _sweep(gen, t, epsilon=epsilon, maximise=maximise)
    x = goal.astype(np.float64)
    x[ch.und] = res.x
    bound = np.zeros(model.n_states)
    bound[ch.und] = res.bound
    if spot is not None:
        gap = float(res.bound[spot])
    elif focus is not None:
        gap = 0.0  # a decided focus state's value is exact
    else:
        gap = float(res.bound.max(initial=0.0))
    other = np.clip(x + sign * bound, 0.0, 1.0)
    lower, upper = (x, other) if maximise else (other, x)
    decisions = [decisions_of(model, ch, b) for b in res.best]
    bp, dec = compress(res.breaks, decisions, model.n_states)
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


def _rough(gen: Generator, t: float, sign: float) -> _Sweep:
    """A guide policy: the derivative greedy on fixed steps of q h = 1, no bounds (cheap).

    Coarser steps (q h = 4) misplace the switches enough that the weighted prediction of
    the focus state's bound was 3-7x short at epsilon 1e-6, failing the check."""
    k = max(1, math.ceil(gen.q * t))
    h = t / k
    x = np.zeros(gen.ch.und.size)
    out = _Sweep(x=x, bound=np.zeros_like(x), breaks=[0.0], best=[], steps=0)
    for i in range(k):
        best, pol, n = choose(gen, gen.values(x), sign)
        x, _, n2 = evolve(pol, gen.q, x, h, GUIDE_TAIL, value=True)
        out.steps += 1 + n + n2
        out.breaks.append((i + 1) * h)
        out.best.append(best)
    out.x = x
    return out
