"""Nested CSL tasks as phases: the outer goal, then the inner policy, its clock reset (ch. 3)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from tlswarm.agents.ctmdp.choices import poisson_weights
from tlswarm.agents.ctmdp.dice import policy_table, until_runs
from tlswarm.agents.ctmdp.model import CTMDP, CTMDPError, Floats, Ints, Mask
from tlswarm.agents.ctmdp.synthesis import Policy, operator_values, state_set, synthesize
from tlswarm.agents.logic.csl import (
    CslAnd,
    CslUntil,
    Formula,
    Prob,
    ProbQuery,
    StateFormula,
    Steady,
    SteadyQuery,
    parse_csl,
)

# The Poisson tail dropped per policy piece in the exact evaluation (times the largest reward).
EVAL_TAIL = 1e-12


@dataclass(frozen=True, kw_only=True, eq=False)
class Phase:
    """One phase of a (nested) task: a policy and the sets it is judged on.

    Until phases (``safe U<=bound goal``): ``safe`` and ``goal`` are the truth sets of the
    operands, the clock starts (is reset) when the phase is entered. A long-run phase (``S``)
    has ``target`` and bound inf; it never ends. ``values``: the checker's value per state.
    """

    formula: str
    policy: Policy
    values: Floats
    bound: float
    safe: Mask | None = None
    goal: Mask | None = None
    target: Mask | None = None

    @property
    def until(self) -> bool:
        return self.goal is not None


def _conjuncts(f: StateFormula) -> list[StateFormula]:
    if isinstance(f, CslAnd):
        return _conjuncts(f.left) + _conjuncts(f.right)
    return [f]


def next_operator(goal: StateFormula) -> Prob | Steady | None:
    """The operator executed after a phase whose goal is ``goal``: the one maximising P or S
    operator among its conjuncts (``"DB" & P>=0.5 [...]``). None where there is none, more
    than one (which to run next is not determined), or it minimises (an avoidance bound is
    a condition on entry, not a task to drive to)."""
    ops = [c for c in _conjuncts(goal) if isinstance(c, Prob | Steady)]
    if len(ops) != 1 or ops[0].comparison not in (">", ">="):
        return None
    op = ops[0]
    if isinstance(op, Prob) and not (
        isinstance(op.path, CslUntil) and math.isfinite(op.path.bound)
    ):
        return None  # X, G and unbounded U inside: only their truth on entry counts
    return op


def plan_phases(
    model: CTMDP, formula: str | Formula, *, epsilon: float = 1e-6, method: str = "unif"
) -> tuple[Phase, ...]:
    """The phases a robot executes for a Pmax/Pmin ``U<=t`` or an Smax/Smin query.

    The first phase is the query's own operator (its policy as ``synthesize`` returns it);
    each further phase is the operator nested in the previous phase's goal (``next_operator``),
    with its values and policy at every state (the robot may enter anywhere in the goal set).
    """
    tree = parse_csl(formula) if isinstance(formula, str) else formula
    res = synthesize(model, tree, epsilon=epsilon, method=method)
    if res.policy is None or not isinstance(tree, ProbQuery | SteadyQuery):
        raise CTMDPError(f"formula {str(tree)!r}: expected a Pmax/Pmin or Smax/Smin query")
    values = np.asarray(res.values, dtype=np.float64)
    nxt: Prob | Steady | None = None
    if isinstance(tree, SteadyQuery):
        target = state_set(model, tree.operand, epsilon=epsilon, method=method)
        phases = [
            Phase(
                formula=str(tree), policy=res.policy, values=values, bound=math.inf, target=target
            )
        ]
    else:
        p = tree.path
        if not isinstance(p, CslUntil) or not math.isfinite(p.bound):
            raise CTMDPError(f"formula {str(tree)!r}: expected a time-bounded until")
        phases = [_until_phase(model, str(tree), res.policy, values, p, epsilon, method)]
        nxt = next_operator(p.right)
    while nxt is not None:
        vals, policy = operator_values(model, nxt, epsilon=epsilon, method=method)
        if isinstance(nxt, Steady):
            target = state_set(model, nxt.operand, epsilon=epsilon, method=method)
            phases.append(
                Phase(formula=str(nxt), policy=policy, values=vals, bound=math.inf, target=target)
            )
            break
        assert isinstance(nxt.path, CslUntil)  # next_operator admits only bounded untils
        phases.append(_until_phase(model, str(nxt), policy, vals, nxt.path, epsilon, method))
        nxt = next_operator(nxt.path.right)
    return tuple(phases)


def _until_phase(
    model: CTMDP,
    text: str,
    policy: Policy,
    values: Floats,
    p: CslUntil,
    epsilon: float,
    method: str,
) -> Phase:
    return Phase(
        formula=text,
        policy=policy,
        values=values,
        bound=float(p.bound),
        safe=state_set(model, p.left, epsilon=epsilon, method=method),
        goal=state_set(model, p.right, epsilon=epsilon, method=method),
    )


def policy_value(
    model: CTMDP, policy: Policy, safe: Mask, goal: Mask, bound: float, reward: Floats
) -> Floats:
    """The exact value per state of executing ``policy`` for ``safe U<=bound goal`` when
    entering goal state s pays ``reward[s]`` (1 for a single phase): piece by piece of the
    policy, goal and unsafe states absorbing, by uniformisation (error <= EVAL_TAIL *
    max reward per piece). States the policy leaves open use their first pair, as the robot
    and the simulator do."""
    table = policy_table(model, policy)
    stop = goal | ~safe
    x = np.where(goal, reward, 0.0)
    b = list(policy.breakpoints) if policy.kind == "piecewise" else [0.0, bound]
    b[-1] = max(b[-1], bound)  # the last piece holds beyond the solver's horizon
    rates = model.rates.tocsr()
    keep = (~stop).astype(np.float64)
    for k in range(len(table)):
        lo, hi = b[k], min(b[k + 1], bound)
        if hi <= lo:
            break
        pairs = table[k]
        exit_ = np.where(stop, 0.0, model.exit_rates[pairs])
        q = float(exit_.max(initial=0.0))
        if q <= 0.0:
            continue
        jump = (rates[pairs].multiply(keep[:, None]) / q).tocsr()
        stay = 1.0 - exit_ / q
        w, _ = poisson_weights(q * (hi - lo), EVAL_TAIL)
        y = x
        acc = w[0] * x
        for wk in w[1:]:
            y = jump @ y + stay * y
            acc += wk * y
        x = acc
    return x


def chain_value(model: CTMDP, phases: tuple[Phase, ...]) -> Floats:
    """Per state: the probability that executing the phases in turn completes every until
    phase (a long-run phase ends the chain), each phase's clock reset on entering it: the
    value the Monte-Carlo check of the whole nested policy estimates."""
    reward = np.ones(model.n_states)
    for ph in reversed([p for p in phases if p.until]):
        assert ph.safe is not None and ph.goal is not None
        reward = policy_value(model, ph.policy, ph.safe, ph.goal, ph.bound, reward)
    return reward


def simulate_phases(
    model: CTMDP,
    phases: tuple[Phase, ...],
    *,
    runs: int,
    rng: np.random.Generator,
    start: int | None = None,
) -> tuple[Mask, Ints]:
    """Monte-Carlo runs of the whole nested policy: (completed every until phase, the number
    of phases completed per run). Each phase starts where the previous one entered its goal,
    with its own clock from zero (the reset event) and its own policy."""
    state = np.full(runs, model.initial if start is None else start, dtype=np.int64)
    alive = np.ones(runs, dtype=bool)
    completed = np.zeros(runs, dtype=np.int64)
    for ph in phases:
        if not ph.until:
            break
        assert ph.safe is not None and ph.goal is not None
        idx = np.flatnonzero(alive)
        if idx.size == 0:
            break
        ok, end = until_runs(
            model, ph.policy, ph.safe, ph.goal, ph.bound, starts=state[idx], rng=rng
        )
        state[idx] = end
        alive[idx[~ok]] = False
        completed[idx[ok]] += 1
    return alive, completed
