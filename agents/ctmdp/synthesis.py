"""CSL control synthesis on CTMDPs: nested formulas bottom-up, values and policies (seed §3.3)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from tlswarm.agents.ctmdp.bounded import until_bounded
from tlswarm.agents.ctmdp.limits import MAX_UNIF_STEPS, check_epsilon
from tlswarm.agents.ctmdp.model import CTMDP, CTMDPError, Floats, Ints, Mask
from tlswarm.agents.ctmdp.next_late import next_switching
from tlswarm.agents.ctmdp.policy import SCHEDULER, Policy, answer_json
from tlswarm.agents.logic.csl import (
    CslAnd,
    CSLError,
    CslNext,
    CslOr,
    CslUntil,
    FalseF,
    Formula,
    Globally,
    Label,
    Not,
    PathFormula,
    Prob,
    ProbQuery,
    Steady,
    SteadyQuery,
    TrueF,
    parse_csl,
)

METHODS = ("unif", "discretise")

__all__ = ["METHODS", "Policy", "SynthesisResult", "operator_values", "state_set", "synthesize"]


@dataclass(frozen=True, kw_only=True, eq=False)
class SynthesisResult:
    """The answer to one CSL formula: values per state, the policy and the error bound."""

    formula: str
    values: Floats | Mask  # truth values for a state formula
    initial: int
    policy: Policy | None
    nested: tuple[Policy, ...] = field(default=())
    epsilon: float
    method: str
    error_bound: float
    scheduler: str = SCHEDULER

    @property
    def value(self) -> float | bool:
        v = self.values[self.initial]
        return bool(v) if self.values.dtype == bool else float(v)

    def to_json(self) -> dict[str, Any]:
        return answer_json(self, self.values.tolist())


def _named(model: CTMDP, pairs: Ints) -> npt.NDArray[np.object_]:
    """Action names of pair indices (None for -1): one object-array lookup, since
    per-element calls took half of a DICE run (hundreds of intervals x 6912 states)."""
    table = np.array([*(model.actions[a] for a in model.pair_action), None], dtype=object)
    return table[np.asarray(pairs, dtype=np.int64)]  # index -1 is the trailing None


def _pair_names(model: CTMDP, pairs: Ints) -> tuple[str | None, ...]:
    """The action names of one pair per state."""
    return tuple(_named(model, pairs).tolist())


def _pair_name_rows(model: CTMDP, pairs: Ints) -> tuple[tuple[str | None, ...], ...]:
    """The action names of a (intervals x states) table of pairs, row by row."""
    return tuple(tuple(row) for row in _named(model, pairs).tolist())


def _stationary(model: CTMDP, formula: str, choice: Ints, reset: bool) -> Policy:
    names = _pair_names(model, choice)
    return Policy(formula=formula, kind="stationary", breakpoints=(), actions=(names,), reset=reset)


class _Checker:
    def __init__(
        self,
        model: CTMDP,
        *,
        epsilon: float,
        method: str,
        text: str,
        max_steps: float = MAX_UNIF_STEPS,
    ) -> None:
        self.model = model
        self.epsilon = epsilon
        self.method = method
        self.text = text
        self.max_steps = max_steps
        self.policies: list[Policy] = []
        self.error = 0.0

    # ---- state formulas, bottom-up --------------------------------------------------------

    def sat(self, f: object) -> Mask:
        n = self.model.n_states
        if isinstance(f, TrueF):
            return np.ones(n, dtype=bool)
        if isinstance(f, FalseF):
            return np.zeros(n, dtype=bool)
        if isinstance(f, Label):
            if f.name not in self.model.labels:
                known = ", ".join(sorted(self.model.labels)) or "none"
                raise CSLError(
                    f"unknown label {f.name!r} (the model has: {known})", self.text, f.pos
                )
            return self.model.labels[f.name].copy()
        if isinstance(f, Not):
            return ~self.sat(f.operand)
        if isinstance(f, CslAnd):
            return self.sat(f.left) & self.sat(f.right)
        if isinstance(f, CslOr):
            return self.sat(f.left) | self.sat(f.right)
        if isinstance(f, Prob | Steady):
            # Control synthesis (seed §3.3.1): the controller picks the policy, so >= and >
            # use the maximum, <= and < the minimum.
            maximise = f.comparison in (">", ">=")
            if isinstance(f, Prob):
                values, policy = self.path(f.path, maximise, str(f), reset=True)
            else:
                values, policy = self.steady(f.operand, maximise, str(f), reset=True)
            self.policies.append(policy)
            return _compare(values, f.comparison, f.threshold)
        raise TypeError(f"not a state formula: {f!r}")

    # ---- operators ----------------------------------------------------------------------

    def path(
        self, p: PathFormula, maximise: bool, text: str, *, reset: bool, focus: int | None = None
    ) -> tuple[Floats, Policy]:
        m = self.model
        if isinstance(p, CslNext):
            # The scheduler class of U<=t (docs/ctmdp.md "One scheduler class"): on states
            # that are not locally uniform the optimal action may switch with the time left.
            nx = next_switching(m, self.sat(p.operand), p.bound, maximise=maximise)
            if len(nx.decisions) == 1:
                return nx.values, _stationary(m, text, nx.decisions[0], reset)
            return nx.values, Policy(
                formula=text,
                kind="piecewise",
                breakpoints=tuple(float(b) for b in nx.breakpoints),
                actions=_pair_name_rows(m, nx.decisions),
                reset=reset,
            )
        if isinstance(p, Globally):
            # P_opt[G<=t f] = 1 - P_opt'[true U<=t !f], the optimiser flipped
            values, policy = self.path(
                CslUntil(p.bound, TrueF(), Not(p.operand)),
                not maximise,
                text,
                reset=reset,
                focus=focus,
            )
            return 1.0 - values, policy
        if isinstance(p, CslUntil):
            safe, goal = self.sat(p.left), self.sat(p.right)
            if math.isinf(p.bound):
                # Imported here: the long-run solvers pull in scipy's csgraph, linalg and
                # optimize (~0.3 s of start-up that time-bounded queries do not need).
                from tlswarm.agents.ctmdp.longrun import until_unbounded

                res = until_unbounded(m, safe, goal, maximise=maximise)
                return res.values, _stationary(m, text, res.choice, reset)
            r = until_bounded(
                m,
                safe,
                goal,
                p.bound,
                epsilon=self.epsilon,
                maximise=maximise,
                method=self.method,
                focus=focus,
                max_steps=self.max_steps,
                where=_quoted(self.text),
            )
            self.error = max(self.error, r.error_bound)
            names = _pair_name_rows(m, r.decisions) if len(r.decisions) else ()
            if not names:  # nothing to decide (t = 0 or no undecided state)
                return r.values, _stationary(m, text, np.full(m.n_states, -1), reset)
            policy = Policy(
                formula=text,
                kind="piecewise",
                breakpoints=tuple(float(b) for b in r.breakpoints),
                actions=names,
                reset=reset,
            )
            return r.values, policy
        raise TypeError(f"not a path formula: {p!r}")

    def steady(self, f: object, maximise: bool, text: str, *, reset: bool) -> tuple[Floats, Policy]:
        from tlswarm.agents.ctmdp.longrun import long_run_average

        res = long_run_average(self.model, self.sat(f), maximise=maximise)
        self.error = max(self.error, res.error_bound)  # proven where MECs were iterated
        return res.values, _stationary(self.model, text, res.choice, reset)


def _quoted(text: str) -> str:
    """The formula for a message's ``where``: a long one is cut (messages stay one line)."""
    return f"formula {text if len(text) <= 80 else text[:77] + '...'!r}"


def _compare(values: Floats, op: str, p: float) -> Mask:
    if op == ">=":
        return values >= p
    if op == ">":
        return values > p
    if op == "<=":
        return values <= p
    return values < p


def synthesize(
    model: CTMDP,
    formula: str | Formula,
    *,
    epsilon: float = 1e-6,
    method: str = "unif",
    max_steps: float = MAX_UNIF_STEPS,
) -> SynthesisResult:
    """Evaluate a CSL formula (text or tree) on the model: values, policy and error bound.

    Queries (Pmax=?, Pmin=?, Smax=?, Smin=?) give probabilities / fractions; state formulas
    give truth values, with the policy of the outermost operator and those of nested ones.
    ``epsilon`` in [1e-12, 1); ``max_steps``: the limit on each U<=t's uniformisation steps
    E*t (docs/ctmdp.md "Limits"), checked before the work.
    """
    epsilon = check_epsilon(epsilon)
    if method not in METHODS:
        raise CTMDPError(f"unknown method {method!r}; expected one of {', '.join(METHODS)}")
    text = formula if isinstance(formula, str) else str(formula)
    tree = parse_csl(formula) if isinstance(formula, str) else formula
    c = _Checker(model, epsilon=epsilon, method=method, text=text, max_steps=max_steps)
    values: Floats | Mask
    if isinstance(tree, ProbQuery):
        # A query reports the initial state's value: epsilon is guaranteed there (the other
        # states' values are within their own brackets); a nested operator's truth set needs
        # epsilon everywhere, so nested calls keep focus=None.
        values, policy = c.path(
            tree.path, tree.maximise, str(tree), reset=False, focus=model.initial
        )
    elif isinstance(tree, SteadyQuery):
        values, policy = c.steady(tree.operand, tree.maximise, str(tree), reset=False)
    else:
        values = c.sat(tree)
        policy = None
        if isinstance(tree, Prob | Steady) and c.policies:
            policy = c.policies.pop()  # the outermost operator is evaluated last
            policy = Policy(
                formula=policy.formula,
                kind=policy.kind,
                breakpoints=policy.breakpoints,
                actions=policy.actions,
                reset=False,
            )
    return SynthesisResult(
        formula=str(tree),
        values=values,
        initial=model.initial,
        policy=policy,
        nested=tuple(c.policies),
        epsilon=float(epsilon),
        method=method,
        error_bound=c.error,
    )


def operator_values(
    model: CTMDP, f: Prob | Steady, *, epsilon: float = 1e-6, method: str = "unif"
) -> tuple[Floats, Policy]:
    """A nested operator's values at *every* state and its policy (``reset=True``): what a
    robot executes when the formula around it is satisfied (docs/dice.md "Nested tasks")."""
    c = _Checker(model, epsilon=epsilon, method=method, text=str(f))
    maximise = f.comparison in (">", ">=")
    if isinstance(f, Prob):
        return c.path(f.path, maximise, str(f), reset=True)
    return c.steady(f.operand, maximise, str(f), reset=True)


def state_set(model: CTMDP, f: Formula, *, epsilon: float = 1e-6, method: str = "unif") -> Mask:
    """The truth set of a state formula (its nested operators evaluated bottom-up)."""
    return _Checker(model, epsilon=epsilon, method=method, text=str(f)).sat(f)
