"""U<=t by uniformisation over adaptive intervals, with a proven per-state error bound."""

from __future__ import annotations

import math
from collections.abc import Callable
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
from tlswarm.agents.ctmdp.model import CTMDP, Floats, Ints, Mask
from tlswarm.agents.ctmdp.unif_bounds import (
    Generator,
    PairBound,
    PolicyRows,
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
# Without choices the tail is the only error: taken well inside epsilon (a few more terms).
NO_CHOICE_TAIL = 1e-3

# The guide and its occupation measure only steer the step control: a loose Poisson tail.
GUIDE_TAIL = 1e-6
# The guide steps by single uniformised jumps, x <- P_pi x, one product per 1/q of time
# (not e^{Q_pi / q} x, ~10 products): it only steers the weighted pass, whose bound is
# computed exactly and checked. On ftwc-4 (q t = 2015) the solve went from 1.47 to 0.90 s
# CPU, the other literature models within noise (benchmarks/results/bench_ctmdp_lit.md).
# Only where q t exceeds JUMP_GUIDE_QT: on the grids and DICE (q t = 25-360) its cruder
# switch times made the weighted pass miss and run again (2x the products at eps 1e-6),
# and there the exact guide's ~10 q t products are cheap anyway.
JUMP_GUIDE = True
JUMP_GUIDE_QT = 1000.0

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

    x: Floats
    bound: Floats
    breaks: list[float]
    best: list[Ints]
    steps: int
    predicted: float = 0.0
    jumps: bool = False  # a guide whose intervals are single uniformised jumps (_rough)


def _sweep(
    gen: Generator,
    t: float,
    *,
    epsilon: float,
    maximise: bool,
    weight: Callable[[float], Floats] | None = None,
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
    afterwards. Each interval is proposed, possibly cut at a switch, then bounded and
    accepted or shrunk by ``_Stepper``.
    """
    run = _Stepper(gen, t, epsilon=epsilon, maximise=maximise)
    while run.tau < t * (1 - 1e-12):
        iv = run.propose(weight)
        if weight is None:
            run.all_states(iv)
        else:
            if run.skip > 0:
                run.cut_at_switch(iv, weight)
            run.weighted(iv)
    return run.out


@dataclass(eq=False)
class _Interval:
    """One proposed interval: its length h, Poisson tail share and budget, the policy chosen
    at its start (from ``qw`` = Q_a x), the losses other actions could cause within it, and
    the occupation measure at its end (weighted mode)."""

    h: float
    delta: float
    budget: float
    qw: Floats
    best: Ints
    pol: PolicyRows
    gamma: Floats
    at_h: Floats
    pb: PairBound
    mu: Floats | None


class _Stepper:
    """One sweep's state between intervals: the value and bound so far (in ``out``), the
    remaining time covered, the next step length and the prophet's idle count."""

    def __init__(self, gen: Generator, t: float, *, epsilon: float, maximise: bool) -> None:
        self.gen, self.t, self.epsilon, self.maximise = gen, t, epsilon, maximise
        self.spread = Spread(gen)
        self.sign = 1.0 if maximise else -1.0
        x = np.zeros(gen.ch.und.size)  # on the undecided states (see Generator)
        self.out = _Sweep(x=x, bound=np.zeros_like(x), breaks=[0.0], best=[], steps=0)
        self.tau, self.prev = 0.0, 0.0
        self.skip, self.idle = 0, 0
        self.h = min(t, 1.0 / gen.q)
        self.h_min = t * 1e-9

    def propose(self, weight: Callable[[float], Floats] | None) -> _Interval:
        """The next interval at the current step length: the derivative greedy and its losses."""
        gen, t, out = self.gen, self.t, self.out
        h = min(self.h, t - self.tau)
        qw = gen.values(out.x)
        best, pol, n = choose(gen, qw, self.sign)
        delta = TAIL_SHARE * self.epsilon * h / t
        gamma, at_h, pb, n2 = loss_rates(gen, self.spread, qw, best, h, self.sign, delta)
        out.steps += 1 + n + n2
        budget = self.epsilon * (self.tau + h) / t
        mu = weight(self.tau + h) if weight is not None else None
        return _Interval(
            h=h,
            delta=delta,
            budget=budget,
            qw=qw,
            best=best,
            pol=pol,
            gamma=gamma,
            at_h=at_h,
            pb=pb,
            mu=mu,
        )

    def cut_at_switch(self, iv: _Interval, weight: Callable[[float], Floats]) -> None:
        """Switch location: where another action overtakes the policy inside the interval (in
        a state that matters), end the interval just before it, or switch at once if it
        overtakes immediately; then that pair's loss is zero instead of shrinking h until the
        loss of a late switch fits the budget. (Only in the weighted mode while the prophet's
        bound is idle: at loose epsilon it covers such switches with long intervals, and
        cutting would only shorten them.)"""
        gen, t = self.gen, self.t
        for _ in range(2):
            assert iv.mu is not None  # the weighted mode always has the occupation measure
            hot = _hot_pairs(gen, iv.at_h, iv.gamma, iv.mu, iv.h, iv.budget - self.out.predicted)
            if hot.size == 0:
                break
            cross = iv.pb.crossing(hot, iv.h)
            now = hot[cross < 0.05 * iv.h]
            if now.size:
                # overtaking at once: the overtaking action is the better one to start with
                iv.best = iv.best.copy()
                iv.best[gen.row[now]] = now
                iv.pol = gen.select(iv.best)
            else:
                iv.h = float(cross.min())
                iv.delta = TAIL_SHARE * self.epsilon * iv.h / t
            iv.gamma, iv.at_h, iv.pb, n2 = loss_rates(
                gen, self.spread, iv.qw, iv.best, iv.h, self.sign, iv.delta
            )
            self.out.steps += n2
            iv.budget = self.epsilon * (self.tau + iv.h) / t
            iv.mu = weight(self.tau + iv.h)

    def all_states(self, iv: _Interval) -> None:
        """Bound the interval (B intersected with the prophet's bound) and accept it while
        max_s e(s) fits the budget, else shrink it."""
        gen, out, sign = self.gen, self.out, self.sign
        local, n = local_loss(gen, iv.gamma, iv.h, iv.delta)
        out.steps += n
        edge = out.x + sign * out.bound  # the current bound on the optimum
        proph, n = prophet(gen, edge, iv.h, iv.delta, self.maximise)
        out.steps += n
        nxt, tail, n = evolve(iv.pol, gen.q, out.x, iv.h, iv.delta, value=True)
        out.steps += n
        if not self.maximise:
            nxt += tail  # the policy's value is an upper bound for min
        carried, n = carry(
            gen, self.spread, out.bound, local, iv.at_h, iv.best, iv.h, iv.delta, iv.pol
        )
        out.steps += n
        combined = _tighten(local + carried, tail, proph, nxt, sign)
        worst = float(combined.max()) + iv.delta
        inc = worst - self.prev
        if worst <= iv.budget or iv.h <= self.h_min:
            self.accept(iv, nxt, combined, worst, inc)
        else:
            self.shrink(iv, self.prev, inc)

    def weighted(self, iv: _Interval) -> None:
        """Predict the focus state's bound from the occupation-weighted increments and accept
        the interval while the prediction fits the budget (B is carried only then), else
        shrink it. The prophet's chain costs as much as the rest; it is skipped for a while
        after it has not been the tighter bound several times running."""
        gen, out, sign = self.gen, self.out, self.sign
        assert iv.mu is not None  # the weighted mode always has the occupation measure
        local, n = local_loss(gen, iv.gamma, iv.h, iv.delta)
        out.steps += n
        edge = out.x + sign * out.bound  # the current bound on the optimum
        proph: Floats | None = None
        if self.skip == 0:
            proph, n = prophet(gen, edge, iv.h, iv.delta, self.maximise)
            out.steps += n
        else:
            self.skip -= 1
        inc = float(iv.mu @ local)
        if proph is not None:
            # the policy's evolution of x and of the bound (two in-place kernel sums: the
            # two-column product through poisson_sum cost more than both)
            nxt, tail, n = evolve(iv.pol, gen.q, out.x, iv.h, iv.delta, value=True)
            mine, _, n2 = evolve(iv.pol, gen.q, edge, iv.h, iv.delta, value=True)
            out.steps += n2
            inc_p = float(iv.mu @ (sign * (proph - mine)))
            self.idle = self.idle + 1 if inc_p >= PROPHET_USEFUL * inc else 0
            if self.idle >= 4:
                self.skip, self.idle = PROPHET_SKIP, 0
            inc = min(inc, inc_p)
        else:
            nxt, tail, n = evolve(iv.pol, gen.q, out.x, iv.h, iv.delta, value=True)
        out.steps += n
        inc += iv.delta
        worst = out.predicted + inc
        if not self.maximise:
            nxt += tail  # the policy's value is an upper bound for min
        if worst <= iv.budget or iv.h <= self.h_min:
            # only an accepted interval pays for carrying B
            carried, n = carry(
                gen, self.spread, out.bound, local, iv.at_h, iv.best, iv.h, iv.delta, iv.pol
            )
            out.steps += n
            combined = _tighten(local + carried, tail, proph, nxt, sign)
            out.predicted = worst
            self.accept(iv, nxt, combined, worst, inc)
        else:
            self.shrink(iv, out.predicted, inc)

    def accept(
        self, iv: _Interval, nxt: Floats, combined: Floats, worst: float, inc: float
    ) -> None:
        out = self.out
        out.x, out.bound = nxt, combined
        self.tau += iv.h
        out.breaks.append(self.tau)
        out.best.append(iv.best)
        # this interval used under a quarter of its slice: try one twice as long
        self.h = iv.h * 2.0 if inc <= 0.25 * self.epsilon * iv.h / self.t else iv.h
        self.prev = worst

    def shrink(self, iv: _Interval, spent: float, inc: float) -> None:
        # the loss grows at least quadratically in h near a switch
        room = iv.budget - spent
        ratio = room / inc if inc > 0 and room > 0 else 0.0
        self.h = iv.h * min(0.5, max(0.1, 0.9 * math.sqrt(ratio)))


def _tighten(
    new_b: Floats,
    tail: float,
    proph: Floats | None,
    nxt: Floats,
    sign: float,
) -> Floats:
    """The new bound: B (carried plus local loss) plus the Poisson tail on undecided states
    (decided ones stay exact), intersected with the prophet's bound where it ran."""
    new_b += tail
    if proph is None:
        return new_b
    return np.minimum(new_b, np.maximum(sign * (proph - nxt), 0.0))


def _hot_pairs(
    gen: Generator,
    at_h: Floats,
    gamma: Floats,
    mu: Floats,
    h: float,
    room: float,
) -> Ints:
    """Local pairs whose possible gain, weighted by the occupation mu, would take a
    noticeable share of the room left."""
    if not gamma.any():
        return np.zeros(0, dtype=np.int64)
    cand = np.flatnonzero(at_h > 0.0)
    share = mu[gen.row[cand]] * at_h[cand] * h
    return cand[share > 0.25 * max(room, 0.0)]


def _occupation(
    gen: Generator, breaks: list[float], best: list[Ints], start: int, *, jumps: bool = False
) -> tuple[list[Floats], int]:
    """The distribution of the process from undecided state ``start`` (its index) under a
    piecewise policy, on the undecided states, at each breakpoint of remaining time (forward
    in time: from remaining t down to 0). Mass that reaches a decided state stays there."""
    mu = np.zeros(gen.ch.und.size)
    mu[start] = 1.0
    out = [mu] * len(breaks)
    steps = 0
    for k in range(len(best) - 1, -1, -1):
        lam = gen.q * (breaks[k + 1] - breaks[k])
        if jumps:
            # P_pi^T mu through the all-pairs rows: mu placed on the policy's pairs
            on_pairs = np.zeros(gen.row.size)
            on_pairs[best[k]] = mu
            mu = gen.jump.rmatvec(on_pairs)
            steps += 1
        else:
            w, _ = poisson_weights(lam, GUIDE_TAIL)
            mu = poisson_sum(mu, gen.select(best[k]).jump.rmatvec, w)
            steps += w.size - 1
        out[k] = mu
    return out, steps


def _lookup(breaks: list[float], table: list[Floats]) -> Callable[[float], Floats]:
    b = np.asarray(breaks)

    def weight(tau: float) -> Floats:
        return table[min(int(np.searchsorted(b, tau - 1e-12 * b[-1])), len(table) - 1)]

    return weight


def until_uniformised(
    model: CTMDP,
    safe: Mask,
    goal: Mask,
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
    nu = ch.und.size
    res = _Sweep(x=np.zeros(nu), bound=np.zeros(nu), breaks=[0.0], best=[], steps=0)
    spot = int(np.searchsorted(ch.und, focus)) if focus is not None and undecided[focus] else None
    if nu and t > 0 and ch.pairs.size == nu:
        res = _no_choice(Generator(ch, goal), t, epsilon=epsilon, maximise=maximise)
    elif nu and t > 0:
        gen = Generator(ch, goal)
        run = None if spot is None else _focused(gen, t, spot, epsilon=epsilon, maximise=maximise)
        res = run if run is not None else _sweep(gen, t, epsilon=epsilon, maximise=maximise)
    return _result(model, ch, goal, res, focus=focus, spot=spot, maximise=maximise)


def _no_choice(gen: Generator, t: float, *, epsilon: float, maximise: bool) -> _Sweep:
    """No undecided state has a choice (a CTMC there: converted CTMCs, many eliminated
    Markov automata): one uniformisation over [0, t] is the value, its dropped Poisson tail
    the whole error, so no interval, loss or carried bound is needed."""
    x0 = np.zeros(gen.ch.und.size)
    best, pol, n = choose(gen, gen.values(x0), 1.0 if maximise else -1.0)
    x, tail, n2 = evolve(pol, gen.q, x0, t, NO_CHOICE_TAIL * epsilon, value=True)
    if not maximise:
        x += tail  # as in the sweep: the bound on the (only) value from above for min
    return _Sweep(x=x, bound=np.full_like(x, tail), breaks=[0.0, t], best=[best], steps=1 + n + n2)


def _focused(
    gen: Generator, t: float, spot: int, *, epsilon: float, maximise: bool
) -> _Sweep | None:
    """The focus mode's passes (see ``until_uniformised``): a sweep whose bound at the
    undecided state ``spot`` is within epsilon, or None after three misses. Its ``steps``
    count the guide and every pass."""
    steps = 0
    guide = _rough(gen, t, 1.0 if maximise else -1.0)
    steps += guide.steps
    scale = FOCUS_SCALE
    for _ in range(3):
        table, n = _occupation(gen, guide.breaks, guide.best, spot, jumps=guide.jumps)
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
            return run
        # the run's own policy guides the next pass, whose prediction is then close
        # (within ~10% on the benchmark models); the budget is cut by the miss
        ratio = float(run.bound[spot]) / (epsilon * scale)
        guide, scale = run, max(0.05, min(0.8, 0.9 / ratio)) * scale
    return None


def _result(
    model: CTMDP,
    ch: Choices,
    goal: Mask,
    res: _Sweep,
    *,
    focus: int | None,
    spot: int | None,
    maximise: bool,
) -> BoundedResult:
    """The sweep's value and bound on all states, the bracket and the compressed policy."""
    sign = 1.0 if maximise else -1.0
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
    jumps = JUMP_GUIDE and gen.q * t > JUMP_GUIDE_QT
    for i in range(k):
        qw = gen.values(x)
        if jumps:
            # One jump of the derivative greedy, P_pi x = x + (Q_pi x) / q: the product
            # that chose the policy also moves x (no rows selected, no tie-breaking: a guide)
            best = gen.greedy(qw, sign)
            x = x + qw[best] / gen.q
            n, n2 = 0, 0
        else:
            best, pol, n = choose(gen, qw, sign)
            x, _, n2 = evolve(pol, gen.q, x, h, GUIDE_TAIL, value=True)
        out.steps += 1 + n + n2
        out.breaks.append((i + 1) * h)
        out.best.append(best)
    out.x = x
    out.jumps = jumps
    return out
