"""U<=t on small CTMCs without numpy: the uniformisation path's arithmetic on lists (start-up).

`tlswarm csl` on a small model spends most of its time importing numpy (0.11-0.2 s of CPU,
against Storm's whole process of 0.13 s). Where every undecided state has one action (a
CTMC there: converted CTMCs, many eliminated Markov automata) the numpy path
(``unif._no_choice``) is one uniformisation over [0, t]: this module runs the same operations
in the same order on Python lists - the same Poisson weights (``choices._poisson_table``), the
same generator rows (``unif_bounds._generator_rows``), the same products (scipy's csr_matvec
adds row entries in column order after the goal rate, as here) - so values and bounds agree
with the numpy path to rounding (the weighted sum of terms is a BLAS product there, a running
sum here: tests/agents/ctmdp/test_lite.py checks 1e-12). Anything else - a choice, a long
time bound, a malformed model, a formula this path does not cover - returns None and the
caller takes the numpy path, which also gives every error message: this path never raises on
bad input, it declines.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tlswarm.agents.ctmdp.limits import (
    BYTES_PER_TRANSITION,
    MAX_RATE,
    MAX_STATES,
    MAX_TRANSITIONS,
    MAX_UNIF_STEPS,
    MIN_EPSILON,
    MIN_RATE,
)
from tlswarm.agents.ctmdp.poisson import POISSON_DIRECT, poisson_direct
from tlswarm.agents.ctmdp.policy import SCHEDULER, Policy, answer_json
from tlswarm.agents.logic.csl import (
    CslAnd,
    CSLError,
    CslOr,
    CslUntil,
    FalseF,
    Globally,
    Label,
    Not,
    Prob,
    ProbQuery,
    TrueF,
    parse_csl,
)

# Models this path takes at most (larger ones amortise numpy's import anyway).
LITE_STATES = 2_000
LITE_TRANSITIONS = 4_000
# Stored entries of the undecided rows times Poisson terms: ~70 ns each in pure Python, so
# the path stays below numpy's import time (~0.1 s) on the models it takes.
LITE_WORK = 400_000

# The numpy path's constants (unif.NO_CHOICE_TAIL, bounded.TINY_STEPS), repeated here so
# that this module imports no numpy; test_lite.py checks that they agree.
NO_CHOICE_TAIL = 1e-3
TINY_STEPS = 1e-3

_KEYS = {"states", "initial", "labels", "transitions", "description"}
_ENTRY = {"from", "action", "to", "rate"}


@dataclass(frozen=True, kw_only=True, eq=False)
class LiteModel:
    """A validated MODEL.json as lists: pairs sorted by (state, action name) as in
    ``model.CTMDP``, each pair's rate entries sorted by destination (scipy's CSR order)."""

    n_states: int
    initial: int
    labels: dict[str, frozenset[int]]
    actions: tuple[str, ...]
    pair_state: tuple[int, ...]
    pair_action: tuple[int, ...]
    rows: tuple[tuple[tuple[int, float], ...], ...]
    ptr: tuple[int, ...]  # pairs of state s: ptr[s]:ptr[s + 1]
    exit_rates: tuple[float, ...]


def _state(v: object, n: int) -> int | None:
    if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v < n:
        return None
    return v


def _rate(v: object) -> float | None:
    if isinstance(v, bool) or not isinstance(v, int | float):
        return None
    try:
        r = float(v)
    except OverflowError:
        return None
    if not (math.isfinite(r) and MIN_RATE <= r <= MAX_RATE):
        return None
    return r


def read_model(
    data: object, *, max_states: int = MAX_STATES, max_transitions: int = MAX_TRANSITIONS
) -> LiteModel | None:
    """The model of a parsed MODEL.json when it is valid (every check of
    ``CTMDP.from_json``) and small; None otherwise (the full reader then reports)."""
    if not isinstance(data, dict) or not set(data) <= _KEYS:
        return None
    n, trans = data.get("states"), data.get("transitions")
    if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= min(max_states, LITE_STATES):
        return None
    if not isinstance(trans, list) or len(trans) > min(max_transitions, LITE_TRANSITIONS):
        return None
    initial = _state(data.get("initial", 0), n)
    labels_in = data.get("labels", {})
    if initial is None or not isinstance(labels_in, dict):
        return None
    labels: dict[str, frozenset[int]] = {}
    for name, states in labels_in.items():
        if not name or '"' in name or not isinstance(states, list):
            return None
        members = [_state(s, n) for s in states]
        if any(s is None for s in members):
            return None
        labels[name] = frozenset(s for s in members if s is not None)
    entries: dict[tuple[int, str], dict[int, float]] = {}
    for tr in trans:
        if not isinstance(tr, dict) or set(tr) != _ENTRY:
            return None
        src, dst, action, rate = (
            _state(tr["from"], n),
            _state(tr["to"], n),
            tr["action"],
            _rate(tr["rate"]),
        )
        if src is None or dst is None or rate is None or not isinstance(action, str) or not action:
            return None
        row = entries.setdefault((src, action), {})
        if dst in row:
            return None  # a repeated (from, action, to): the full reader's message
        row[dst] = rate
    actions = tuple(sorted({a for _, a in entries}))
    index = {a: j for j, a in enumerate(actions)}
    order = sorted(entries, key=lambda sa: (sa[0], index[sa[1]]))
    ptr = [0] * (n + 1)
    for s, _ in order:
        ptr[s + 1] += 1
    if any(ptr[s + 1] == 0 for s in range(n)):
        return None  # a blocking state
    for s in range(n):
        ptr[s + 1] += ptr[s]
    rows = tuple(tuple(sorted(entries[sa].items())) for sa in order)
    exits = []
    for r in rows:
        e = 0.0  # in CSR order from zero, as numpy's bincount sums them
        for _, v in r:
            e += v
        exits.append(e)
    return LiteModel(
        n_states=n,
        initial=initial,
        labels=labels,
        actions=actions,
        pair_state=tuple(s for s, _ in order),
        pair_action=tuple(index[a] for _, a in order),
        rows=rows,
        ptr=tuple(ptr),
        exit_rates=tuple(exits),
    )


def poisson_table(lam: float, delta: float) -> tuple[list[float], float]:
    """``choices._poisson_table`` on lists: Poisson(lam) of 0..R and the tail P(N > R)."""
    if lam <= 0.0:
        return [1.0], 0.0
    if lam < POISSON_DIRECT:
        return poisson_direct(lam, delta)
    # the log-ratio form of choices._poisson_table, term by term (see there)
    top = int(lam + 40.0 * math.sqrt(lam) + 200.0)
    lo = max(1, int(lam - 40.0 * math.sqrt(lam)))
    mode = int(lam)
    log_lam = math.log(lam)
    rel = [-math.inf] * (top + 1)
    acc = 0.0
    for k in range(mode + 1, top + 1):
        acc += log_lam - math.log(k)
        rel[k] = acc
    rel[mode] = 0.0
    acc = 0.0
    for k in range(mode, lo - 1, -1):  # rel[k - 1] = rel[k] - step[k]
        acc -= log_lam - math.log(k)
        rel[k - 1] = acc
    w = [math.exp(v) for v in rel]
    total = math.fsum(w)
    w = [v / total for v in w]
    far = [0.0] * (top + 1)
    acc = 0.0
    for k in range(top, -1, -1):
        acc += w[k]
        far[k] = acc
    r = next((k - 1 for k in range(2, top + 1) if far[k] <= delta), top - 1)
    return w[: r + 1], far[r + 1]


# ---- formulas ---------------------------------------------------------------------------


def _sat(model: LiteModel, f: object) -> list[bool] | None:
    """The truth set of a propositional state formula; None for an operator or an unknown
    label (the numpy path evaluates the first and reports the second)."""
    n = model.n_states
    if isinstance(f, TrueF):
        return [True] * n
    if isinstance(f, FalseF):
        return [False] * n
    if isinstance(f, Label):
        if f.name not in model.labels:
            return None
        members = model.labels[f.name]
        return [s in members for s in range(n)]
    if isinstance(f, Not):
        inner = _sat(model, f.operand)
        return None if inner is None else [not v for v in inner]
    if isinstance(f, CslAnd | CslOr):
        a, b = _sat(model, f.left), _sat(model, f.right)
        if a is None or b is None:
            return None
        if isinstance(f, CslAnd):
            return [x and y for x, y in zip(a, b, strict=True)]
        return [x or y for x, y in zip(a, b, strict=True)]
    return None


@dataclass(frozen=True, kw_only=True, eq=False)
class LiteResult:
    """``synthesis.SynthesisResult`` with list values: the same fields, output and JSON."""

    formula: str
    values: list[float] | list[bool]
    initial: int
    policy: Policy | None
    nested: tuple[Policy, ...] = field(default=())
    epsilon: float
    method: str
    error_bound: float
    scheduler: str = SCHEDULER

    @property
    def value(self) -> float | bool:
        return self.values[self.initial]

    def to_json(self) -> dict[str, Any]:
        return answer_json(self, list(self.values))


@dataclass(frozen=True)
class _Until:
    values: list[float]
    error_bound: float
    actions: tuple[str | None, ...]


def _until(
    model: LiteModel,
    safe: list[bool],
    goal: list[bool],
    t: float,
    *,
    epsilon: float,
    maximise: bool,
    focus: int | None,
    max_steps: float,
) -> _Until | None:
    """``unif.until_uniformised`` where no undecided state has a choice (``_no_choice``
    and ``_result``), or None where that is not the case or the work is too large."""
    if not (0.0 < t < math.inf):
        return None
    und = [s for s in range(model.n_states) if safe[s] and not goal[s]]
    ptr = model.ptr
    if not und or any(ptr[s + 1] - ptr[s] != 1 for s in und):
        return None
    q = max(model.exit_rates[ptr[s]] for s in und)
    qt = q * t
    if not qt <= max_steps or qt <= TINY_STEPS * epsilon:
        return None  # the limit's message, or the t = 0 answer: the numpy path's
    local = {s: i for i, s in enumerate(und)}
    rows = [model.rows[ptr[s]] for s in und]
    stored = sum(len(r) + 1 for r in rows)
    if stored * qt > LITE_WORK:
        return None  # at least q t terms: declined before the weights are computed
    weights, tail = poisson_table(qt, NO_CHOICE_TAIL * epsilon)
    if stored * (len(weights) - 1) > LITE_WORK:
        return None
    # unif_bounds._generator_rows: entries into undecided states and the diagonal -E merged
    # with a self-loop (rate + (-E)), each divided by q, the diagonal plus 1; goal rates / q
    jump: list[tuple[tuple[int, float], ...]] = []
    jump_goal: list[float] = []
    for i, (s, row) in enumerate(zip(und, rows, strict=True)):
        exit_ = model.exit_rates[ptr[s]]
        into_goal = 0.0
        out: list[tuple[int, float]] = []
        placed = False
        for c, r in row:
            if goal[c]:
                into_goal += r
            j = local.get(c)
            if j is None:
                continue
            if j == i:
                out.append((i, (r + -exit_) / q + 1.0))
                placed = True
                continue
            if j > i and not placed:
                out.append((i, -exit_ / q + 1.0))
                placed = True
            out.append((j, r / q))
        if not placed:
            out.append((i, -exit_ / q + 1.0))
        jump.append(tuple(out))
        jump_goal.append(into_goal / q)
    # unif_bounds._poisson_vector from x = 0: u_n = jump_goal + P u_{n-1}, acc += w_n u_n
    nu = len(und)
    u = [0.0] * nu
    acc = [weights[0] * 0.0] * nu
    for w in weights[1:]:
        nxt = []
        for g, entries in zip(jump_goal, jump, strict=True):
            v = g
            for c, p in entries:
                v += p * u[c]
            nxt.append(v)
        u = nxt
        acc = [a + w * v for a, v in zip(acc, u, strict=True)]
    if not maximise:
        acc = [a + tail for a in acc]  # the policy's value bounds the min from above
    sign = 1.0 if maximise else -1.0
    values = [1.0 if g else 0.0 for g in goal]
    for s, x in zip(und, acc, strict=True):
        other = min(max(x + sign * tail, 0.0), 1.0)
        lower, upper = (x, other) if maximise else (other, x)
        values[s] = 0.5 * (lower + upper)
    gap = tail if focus is None or focus in local else 0.0  # a decided focus: exact
    names: list[str | None] = [None] * model.n_states
    for s in und:
        names[s] = model.actions[model.pair_action[ptr[s]]]
    return _Until(values=values, error_bound=0.5 * gap, actions=tuple(names))


def _path(
    model: LiteModel,
    p: object,
    maximise: bool,
    *,
    epsilon: float,
    focus: int | None,
    max_steps: float,
) -> tuple[_Until, float] | None:
    """(values, error bound) of U<=t or G<=t with propositional operands, or None."""
    if isinstance(p, Globally):
        # P_opt[G<=t f] = 1 - P_opt'[true U<=t !f], the optimiser flipped (as synthesis.py)
        inner = _path(
            model,
            CslUntil(p.bound, TrueF(), Not(p.operand)),
            not maximise,
            epsilon=epsilon,
            focus=focus,
            max_steps=max_steps,
        )
        if inner is None:
            return None
        done, t = inner
        flipped = _Until(
            values=[1.0 - v for v in done.values],
            error_bound=done.error_bound,
            actions=done.actions,
        )
        return flipped, t
    if not isinstance(p, CslUntil):
        return None
    safe, goal = _sat(model, p.left), _sat(model, p.right)
    if safe is None or goal is None:
        return None
    res = _until(
        model,
        safe,
        goal,
        p.bound,
        epsilon=epsilon,
        maximise=maximise,
        focus=focus,
        max_steps=max_steps,
    )
    return None if res is None else (res, float(p.bound))


def _compare(values: list[float], op: str, p: float) -> list[bool]:
    if op == ">=":
        return [v >= p for v in values]
    if op == ">":
        return [v > p for v in values]
    if op == "<=":
        return [v <= p for v in values]
    return [v < p for v in values]


def synthesize_lite(
    model: LiteModel,
    text: str,
    *,
    epsilon: float = 1e-6,
    max_steps: float = MAX_UNIF_STEPS,
) -> LiteResult | None:
    """``synthesis.synthesize(model, text, method='unif')`` for a query or a top-level P~p
    of U<=t / F<=t / G<=t over propositions where no undecided state has a choice; None for
    everything else (the numpy path then answers, or reports the error)."""
    if isinstance(epsilon, bool) or not (MIN_EPSILON <= epsilon < 1):
        return None
    try:
        tree = parse_csl(text)
    except CSLError:
        return None
    if isinstance(tree, ProbQuery):
        maximise, path, focus = tree.maximise, tree.path, model.initial
    elif isinstance(tree, Prob):
        maximise, path, focus = tree.comparison in (">", ">="), tree.path, None
    else:
        return None
    done = _path(model, path, maximise, epsilon=epsilon, focus=focus, max_steps=max_steps)
    if done is None:
        return None
    res, t = done
    policy = Policy(
        formula=str(tree),
        kind="piecewise",
        breakpoints=(0.0, t),
        actions=(res.actions,),
        reset=False,
    )
    values: list[float] | list[bool] = res.values
    if isinstance(tree, Prob):
        values = _compare(res.values, tree.comparison, tree.threshold)
    return LiteResult(
        formula=str(tree),
        values=values,
        initial=model.initial,
        policy=policy,
        epsilon=float(epsilon),
        method="unif",
        error_bound=max(0.0, res.error_bound),
    )


def lite_results(
    path: str,
    data: object,
    texts: list[str],
    *,
    epsilon: float,
    max_states: int = MAX_STATES,
    max_transitions: int = MAX_TRANSITIONS,
    max_steps: float = MAX_UNIF_STEPS,
) -> list[LiteResult] | None:
    """Every formula's answer on the parsed MODEL.json ``data`` of ``path`` by this path, or
    None when the model or any of the formulas is not for it."""
    try:
        if Path(path).stat().st_size > max_transitions * BYTES_PER_TRANSITION:
            return None  # the file-size limit's message is the full reader's
    except OSError:
        return None
    model = read_model(data, max_states=max_states, max_transitions=max_transitions)
    if model is None:
        return None
    out = []
    for text in texts:
        res = synthesize_lite(model, text, epsilon=epsilon, max_steps=max_steps)
        if res is None:
            return None
        out.append(res)
    return out
