"""MECs, long-run averages and unbounded until: closed forms and brute force over policies."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from tlswarm.agents.ctmdp.bounded import until_bounded
from tlswarm.agents.ctmdp.longrun import (
    long_run_average,
    maximal_end_components,
    until_unbounded,
)
from tlswarm.agents.ctmdp.model import CTMDP


def _model(n, transitions, labels, initial=0):
    return CTMDP.from_transitions(
        n_states=n, initial=initial, labels=labels, transitions=transitions
    )


def test_mecs_of_a_hand_model():
    # 0 <-> 1 (a cycle under action c), 1 -leave-> 2, 2 absorbing; 3 -> 0 or 2 (transient)
    m = _model(
        4,
        [
            (0, "c", 1, 1.0),
            (1, "c", 0, 1.0),
            (1, "leave", 2, 1.0),
            (2, "s", 2, 1.0),
            (3, "x", 0, 1.0),
            (3, "x", 2, 1.0),
        ],
        {},
    )
    mec, inside = maximal_end_components(m)
    assert mec[3] == -1 and mec[0] == mec[1] != mec[2] >= 0
    names = {(int(m.pair_state[k]), m.pair_name(k)) for k in np.flatnonzero(inside)}
    assert names == {(0, "c"), (1, "c"), (2, "s")}


def test_two_state_chain_closed_form():
    lam, mu = 2.0, 3.0
    m = _model(2, [(0, "go", 1, lam), (1, "back", 0, mu)], {"a": [0]})
    for maximise in (True, False):
        r = long_run_average(m, m.label("a"), maximise=maximise)
        assert r.values == pytest.approx([mu / (lam + mu)] * 2)


def test_choice_of_rates_and_of_end_component():
    # state 0 may leave a quickly (rate 4) or slowly (rate 1); from 1 back at rate 2.
    # fraction in a: 2/(2+4) = 1/3 or 2/(2+1) = 2/3. State 2 can enter that MEC or sit in b.
    m = _model(
        4,
        [
            (0, "quick", 1, 4.0),
            (0, "slow", 1, 1.0),
            (1, "back", 0, 2.0),
            (2, "join", 0, 1.0),
            (2, "away", 3, 1.0),
            (3, "s", 3, 1.0),
        ],
        {"a": [0, 3]},
        initial=2,
    )
    hi = long_run_average(m, m.label("a"), maximise=True)
    assert hi.values == pytest.approx([2 / 3, 2 / 3, 1.0, 1.0])
    assert [m.pair_name(k) for k in hi.choice[[0, 2]]] == ["slow", "away"]
    lo = long_run_average(m, m.label("a"), maximise=False)
    assert lo.values == pytest.approx([1 / 3, 1 / 3, 1 / 3, 1.0])
    assert [m.pair_name(k) for k in lo.choice[[0, 2]]] == ["quick", "join"]


def _random_model(rng, n):
    trans = []
    for s in range(n):
        for a in range(int(rng.integers(1, 3))):
            k = int(rng.integers(1, 3))
            dst = rng.choice(n, size=k, replace=False)
            trans += [(s, f"a{a}", int(d), float(rng.uniform(0.5, 3.0))) for d in dst]
    labels = {
        "goal": rng.choice(n, size=1).tolist(),
        "safe": [s for s in range(n) if rng.random() < 0.8],
        "a": [s for s in range(n) if rng.random() < 0.5],
    }
    return _model(n, trans, labels)


def _policy_generators(m):
    """All deterministic stationary policies as dense CTMC generators."""
    ptr = m.pair_ptr
    rates = m.rates.toarray()
    for pick in itertools.product(*[range(ptr[s], ptr[s + 1]) for s in range(m.n_states)]):
        q = rates[list(pick)].copy()
        q[np.arange(m.n_states), np.arange(m.n_states)] -= m.exit_rates[list(pick)]
        yield q


def _time_average(q):
    """Cesàro limit of e^{Qt}: uniformise, make aperiodic, square until converged."""
    rate = np.max(-np.diag(q)) * 1.01 + 1e-9
    p = np.eye(len(q)) + q / rate
    p = 0.5 * (np.eye(len(q)) + p)
    for _ in range(60):
        p = p @ p
        p /= p.sum(axis=1, keepdims=True)  # keep rows stochastic against round-off growth
    return p


@pytest.mark.parametrize("seed", range(8))
def test_random_models_against_brute_force(seed):
    rng = np.random.default_rng(100 + seed)
    m = _random_model(rng, 5)
    frac = [_time_average(q) @ m.label("a").astype(float) for q in _policy_generators(m)]
    for maximise, opt in ((True, np.max), (False, np.min)):
        r = long_run_average(m, m.label("a"), maximise=maximise)
        assert r.values == pytest.approx(opt(frac, axis=0), abs=1e-7)
        # the returned stationary policy achieves the value
        pick = r.choice
        q = m.rates.toarray()[pick]
        q[np.arange(m.n_states), np.arange(m.n_states)] -= m.exit_rates[pick]
        achieved = _time_average(q) @ m.label("a").astype(float)
        assert achieved == pytest.approx(r.values, abs=1e-7)


def _reach_brute(m, safe, goal):
    """Reachability per deterministic policy, by iterating its jump chain to convergence."""
    undecided = safe & ~goal
    ptr = m.pair_ptr
    probs = m.probabilities.toarray()
    out = []
    for pick in itertools.product(*[range(ptr[s], ptr[s + 1]) for s in range(m.n_states)]):
        p = probs[list(pick)]
        v = goal.astype(float)
        for _ in range(3000):
            v = np.where(undecided, p @ v, goal.astype(float))
        out.append(v)
    return np.array(out)


@pytest.mark.parametrize("seed", range(6))
def test_unbounded_until_against_brute_force_and_long_time_bound(seed):
    rng = np.random.default_rng(200 + seed)
    m = _random_model(rng, 5)
    safe, goal = m.label("safe"), m.label("goal")
    brute = _reach_brute(m, safe, goal)
    for maximise, opt in ((True, np.max), (False, np.min)):
        r = until_unbounded(m, safe, goal, maximise=maximise)
        assert r.values == pytest.approx(opt(brute, axis=0), abs=1e-6)
        # the returned policy achieves it
        pick = [list(range(m.pair_ptr[s], m.pair_ptr[s + 1])) for s in range(m.n_states)]
        index = 0
        for s in range(m.n_states):
            k = r.choice[s] if r.choice[s] >= 0 else m.pair_ptr[s]
            index = index * len(pick[s]) + pick[s].index(k)
        assert brute[index] == pytest.approx(r.values, abs=1e-6)
        # a long time bound converges to the unbounded value
        long = until_bounded(m, safe, goal, 200.0, epsilon=1e-6, maximise=maximise)
        assert long.values == pytest.approx(r.values, abs=1e-4)
