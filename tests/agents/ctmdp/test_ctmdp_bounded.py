"""X<=t and U<=t: closed forms, Miller's equation (ODE) oracle, exact policy evaluation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import expm
from scipy.stats import gamma, poisson

from tlswarm.agents.ctmdp.bounded import (
    discretisation_steps,
    next_bounded,
    poisson_weights,
    until_bounded,
)
from tlswarm.agents.ctmdp.model import CTMDP, CTMDPError

METHODS = ("unif", "discretise")


def _model(n, transitions, labels, initial=0):
    return CTMDP.from_transitions(
        n_states=n, initial=initial, labels=labels, transitions=transitions
    )


def _all(m):
    return np.ones(m.n_states, dtype=bool)


@pytest.mark.parametrize("method", METHODS)
def test_single_exponential_race(method):
    lam, t = 1.7, 1.3
    m = _model(2, [(0, "go", 1, lam), (1, "stay", 1, 1.0)], {"goal": [1]})
    for maximise in (True, False):
        r = until_bounded(
            m, _all(m), m.label("goal"), t, epsilon=1e-4, maximise=maximise, method=method
        )
        assert r.values[0] == pytest.approx(1 - math.exp(-lam * t), abs=1e-4)
        assert r.lower[0] <= 1 - math.exp(-lam * t) + 1e-12 <= r.upper[0] + 2e-12
        assert r.values[1] == 1.0


@pytest.mark.parametrize("method", METHODS)
def test_erlang_chain(method):
    # k exponential phases in a row: P(F<=t end) is the Erlang(k, lam) distribution function
    k, lam, t = 4, 2.0, 1.5
    trans = [(i, "go", i + 1, lam) for i in range(k)] + [(k, "stay", k, lam)]
    m = _model(k + 1, trans, {"end": [k]})
    r = until_bounded(m, _all(m), m.label("end"), t, epsilon=1e-4, maximise=True, method=method)
    exact = gamma.cdf(t, k, scale=1 / lam)
    assert r.values[0] == pytest.approx(exact, abs=1e-4)
    assert r.error_bound <= 1e-4


def _switch_model(uniform: bool):
    """risky: rate 3, half to goal, half to fail; safe: to goal at rate 1.

    Miller's equation: risky is better while v < 1/4, so with remaining time r the optimum
    is v = (1 - e^{-3r}) / 2 up to r1 = ln 2 / 3, then v = 1 - (3/4) e^{-(r - r1)}.
    """
    trans = [(0, "risky", 1, 1.5), (0, "risky", 2, 1.5), (0, "safe", 1, 1.0)]
    if uniform:
        trans.append((0, "safe", 0, 2.0))  # self-loop: same exit rate 3, same dynamics
    trans += [(1, "stay", 1, 1.0), (2, "stay", 2, 1.0)]
    return _model(3, trans, {"goal": [1], "fail": [2]})


def _switch_value(r):
    r1 = math.log(2) / 3
    return 0.5 * (1 - math.exp(-3 * r)) if r <= r1 else 1 - 0.75 * math.exp(-(r - r1))


@pytest.mark.parametrize(
    ("method", "uniform"), [("unif", False), ("unif", True), ("discretise", True)]
)
def test_time_dependent_switch(method, uniform):
    m = _switch_model(uniform)
    eps = 1e-4 if method == "unif" else 1e-3
    for t in (0.1, 0.5, 2.0):
        r = until_bounded(m, _all(m), m.label("goal"), t, epsilon=eps, maximise=True, method=method)
        assert r.values[0] == pytest.approx(_switch_value(t), abs=eps)
    # the policy: risky when little time remains, safe before; switch near ln 2 / 3
    names = [m.pair_name(k) for k in r.decisions[:, 0]]
    assert names[0] == "risky" and names[-1] == "safe"
    switch = r.breakpoints[1 + names.index("safe") - 1]
    assert switch == pytest.approx(math.log(2) / 3, abs=0.02)


def test_discretise_refuses_non_uniform_and_huge_step_counts():
    m = _switch_model(uniform=False)
    with pytest.raises(CTMDPError, match="state 0 is not locally uniform"):
        until_bounded(
            m, _all(m), m.label("goal"), 1.0, epsilon=1e-3, maximise=True, method="discretise"
        )
    big = _switch_model(uniform=True)
    assert discretisation_steps(big, 100.0, 1e-9) > 10**9
    with pytest.raises(CTMDPError, match="needs k = "):
        until_bounded(
            big,
            _all(big),
            big.label("goal"),
            100.0,
            epsilon=1e-9,
            maximise=True,
            method="discretise",
        )
    with pytest.raises(CTMDPError, match="unknown method"):
        until_bounded(
            big, _all(big), big.label("goal"), 1.0, epsilon=1e-3, maximise=True, method="x"
        )


def _random_model(rng, n, uniform=True):
    trans = []
    for s in range(n):
        e = rng.uniform(0.5, 4.0)
        for a in range(int(rng.integers(1, 4))):
            k = int(rng.integers(1, min(n, 4) + 1))
            dst = rng.choice(n, size=k, replace=False)
            w = rng.dirichlet(np.ones(k))
            scale = e if uniform else rng.uniform(0.5, 4.0)
            trans += [(s, f"a{a}", int(d), float(scale * p)) for d, p in zip(dst, w, strict=True)]
    goal = rng.choice(n, size=2, replace=False).tolist()
    safe = [s for s in range(n) if rng.random() < 0.8]
    return _model(n, trans, {"goal": goal, "safe": safe})


def _generators(m, undecided):
    """Dense generator per pair restricted to undecided rows (decided states do not move)."""
    q = m.rates.toarray()
    q[np.arange(m.n_pairs), m.pair_state] -= m.exit_rates
    q[~undecided[m.pair_state]] = 0.0
    return q


def _miller(m, safe, goal, t, maximise):
    """Independent oracle: integrate dv/dr = opt_a Q_a v with a high-order ODE solver."""
    undecided = safe & ~goal
    q = _generators(m, undecided)
    ptr = m.pair_ptr

    def rhs(_, v):
        d = q @ v
        red = np.maximum.reduceat if maximise else np.minimum.reduceat
        return red(d, ptr[:-1])

    sol = solve_ivp(rhs, (0, t), goal.astype(float), method="DOP853", rtol=1e-11, atol=1e-13)
    return sol.y[:, -1]


def _evaluate(m, safe, goal, result):
    """Exact value of the returned piecewise-constant policy, by matrix exponentials."""
    undecided = safe & ~goal
    v = goal.astype(float)
    q = _generators(m, undecided)
    for k in range(len(result.breakpoints) - 1):
        h = result.breakpoints[k + 1] - result.breakpoints[k]
        qp = np.zeros((m.n_states, m.n_states))
        rows = np.flatnonzero(undecided)
        qp[rows] = q[result.decisions[k][rows]]
        v = expm(qp * h) @ v
    return v


@pytest.mark.parametrize("seed", range(6))
def test_random_models_against_miller_equation_and_policy_value(seed):
    rng = np.random.default_rng(seed)
    uniform = seed % 2 == 0
    m = _random_model(rng, 6, uniform=uniform)
    safe, goal = m.label("safe"), m.label("goal")
    t = float(rng.uniform(0.5, 3.0))
    for maximise in (True, False):
        exact = _miller(m, safe, goal, t, maximise)
        methods = METHODS if uniform else ("unif",)
        for method in methods:
            eps = 1e-5 if method == "unif" else 1e-3
            r = until_bounded(m, safe, goal, t, epsilon=eps, maximise=maximise, method=method)
            assert np.max(np.abs(r.values - exact)) <= eps
            if method == "unif":
                assert r.error_bound <= eps / 2
                assert np.all(r.lower <= exact + 1e-9) and np.all(exact <= r.upper + 1e-9)
            # the policy really achieves (almost) the optimum
            achieved = _evaluate(m, safe, goal, r)
            gap = (exact - achieved) if maximise else (achieved - exact)
            assert np.all(gap >= -1e-8) and np.max(gap) <= (eps if method == "unif" else 2 * eps)


def test_both_methods_agree_at_tight_epsilon():
    rng = np.random.default_rng(11)
    m = _random_model(rng, 8)
    safe, goal = m.label("safe"), m.label("goal")
    a = until_bounded(m, safe, goal, 1.0, epsilon=1e-4, maximise=True, method="unif")
    b = until_bounded(m, safe, goal, 1.0, epsilon=1e-4, maximise=True, method="discretise")
    assert np.max(np.abs(a.values - b.values)) <= 1e-4
    assert a.steps * 10 < b.steps  # the point of the faster method


def test_zero_time_and_trivial_goal():
    m = _switch_model(uniform=True)
    for method in METHODS:
        r = until_bounded(
            m, _all(m), m.label("goal"), 0.0, epsilon=1e-3, maximise=True, method=method
        )
        assert r.values.tolist() == [0.0, 1.0, 0.0]


def test_next_bounded_eq_3_1_and_example_3_3_vector():
    # Example 3.3: exit rates 1/4, 1/4, 1/2, 1/3 and t = 4 give 1 - e^{-E t} = .6321, .6321,
    # .8647 for the three states satisfying !(a & b) (the fourth, s3, satisfies a & b).
    rates = [0.25, 0.25, 0.5, 1 / 3]
    trans = [(s, "only", s, r) for s, r in enumerate(rates)]
    m = _model(4, trans, {"a": [3], "b": [3]})
    target = ~(m.label("a") & m.label("b"))
    values, _ = next_bounded(m, target, 4.0, maximise=True)
    assert np.round(values, 4).tolist() == [0.6321, 0.6321, 0.8647, 0.0]
    # with a choice: the best action maximises (1 - e^{-E t}) P(s, a, target)
    m2 = _model(
        3,
        [(0, "x", 1, 1.0), (0, "x", 2, 3.0), (0, "y", 1, 0.5), (1, "s", 1, 1), (2, "s", 2, 1)],
        {"t": [1]},
    )
    v, choice = next_bounded(m2, m2.label("t"), 2.0, maximise=True)
    assert v[0] == pytest.approx(max(0.25 * (1 - math.exp(-8)), 1 - math.exp(-1)))
    assert m2.pair_name(choice[0]) == "y"
    v, choice = next_bounded(m2, m2.label("t"), 2.0, maximise=False)
    assert m2.pair_name(choice[0]) == "x"


@pytest.mark.parametrize("lam", [0.01, 3.0, 250.0, 5000.0])
def test_poisson_weights_are_accurate_with_a_bounded_tail(lam):
    w, tail = poisson_weights(lam, 1e-12)
    n = np.arange(w.size)
    assert np.allclose(w, poisson.pmf(n, lam), rtol=1e-9, atol=1e-300)
    assert tail <= 1e-12 and abs(1.0 - w.sum() - tail) < 1e-10  # float summation


@pytest.mark.parametrize("seed", range(12))
def test_focus_bounds_the_focus_state_and_brackets_every_state(seed):
    """focus=s: epsilon holds at s (value and the policy's achieved value there); every
    state's [lower, upper] still contains the optimum (the bound is valid, only looser)."""
    rng = np.random.default_rng(100 + seed)
    m = _random_model(rng, 7, uniform=seed % 3 != 0)
    safe, goal = m.label("safe"), m.label("goal")
    t = float(rng.uniform(0.5, 4.0))
    focus = int(rng.integers(0, m.n_states))
    for maximise in (True, False):
        exact = _miller(m, safe, goal, t, maximise)
        eps = 1e-5
        r = until_bounded(m, safe, goal, t, epsilon=eps, maximise=maximise, focus=focus)
        assert r.error_bound <= eps / 2
        assert abs(r.values[focus] - exact[focus]) <= eps
        assert np.all(r.lower <= exact + 1e-9) and np.all(exact <= r.upper + 1e-9)
        achieved = _evaluate(m, safe, goal, r)
        gap = (exact - achieved) if maximise else (achieved - exact)
        assert np.all(gap >= -1e-8) and gap[focus] <= eps


def test_focus_is_cheaper_where_far_states_switch():
    """Two independent parts: the focus state's part never switches, the other part does
    (a race whose best action changes with remaining time). With focus the far part's
    losses do not count, so fewer intervals are needed for the same epsilon."""
    # part A (states 0-1): 0 -> goal 1 at rate 1, a single action
    # part B (states 2-5): 2 chooses 'fast' (to 3 = goal at rate 3, else to 4 = dead at 2)
    # or 'slow' (to 3 at rate 1); the best choice switches with the remaining time.
    trans = [(0, "go", 1, 1.0), (2, "fast", 3, 3.0), (2, "fast", 4, 2.0), (2, "slow", 3, 1.0)]
    trans += [(2, "slow", 5, 0.2), (5, "back", 2, 5.0)]
    trans += [(s, "stay", s, 1.0) for s in (1, 3, 4)]  # absorbing
    m = _model(6, trans, {"goal": [1, 3], "safe": [0, 1, 2, 3, 5]})
    safe, goal = m.label("safe"), m.label("goal")
    every = until_bounded(m, safe, goal, 5.0, epsilon=1e-7, maximise=True)
    focused = until_bounded(m, safe, goal, 5.0, epsilon=1e-7, maximise=True, focus=0)
    assert focused.values[0] == pytest.approx(1 - math.exp(-5.0), abs=1e-7)
    assert focused.steps < every.steps


def test_row_argmax_is_numpys_first_maximum():
    """The column-by-column argmax used in every policy choice, with ties and padding."""
    from tlswarm.agents.ctmdp.choices import row_argmax

    rng = np.random.default_rng(7)
    for _ in range(100):
        g = rng.integers(0, 3, size=(40, int(rng.integers(1, 6)))).astype(float)
        g[rng.random(g.shape) < 0.2] = -np.inf
        top, idx = row_argmax(g)
        assert np.array_equal(idx, g.argmax(axis=1)) and np.array_equal(top, g.max(axis=1))
