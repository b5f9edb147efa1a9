"""The iterated long-run path (value iteration / interval iteration with proven bounds) against
the all-LP path, closed forms and the exact gain of the returned policy."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as sla

from tlswarm.agents.ctmdp import longrun_iter as ctmdp_longrun_iter
from tlswarm.agents.ctmdp.dice import DOOR_NAMES, build_dice
from tlswarm.agents.ctmdp.longrun import (
    LP_MAX_PAIRS,
    long_run_average,
    maximal_end_components,
)
from tlswarm.agents.ctmdp.model import CTMDP


def _model(n, transitions, labels, initial=0):
    return CTMDP.from_transitions(
        n_states=n, initial=initial, labels=labels, transitions=transitions
    )


def _clustered_model(rng, n):
    """Random CTMDP with several MECs and transient states between them: jumps mostly stay in
    a cluster of 4 or go forward, so end components form per cluster and some states leave."""
    trans = []
    for s in range(n):
        for a in range(int(rng.integers(1, 4))):
            k = int(rng.integers(1, 4))
            lo = (s // 4) * 4
            pool = np.arange(lo, min(n, lo + 4 + (4 if rng.random() < 0.3 else 0)))
            dst = rng.choice(pool, size=min(k, pool.size), replace=False)
            trans += [(s, f"a{a}", int(d), float(rng.uniform(0.2, 4.0))) for d in dst]
    labels = {"a": [s for s in range(n) if rng.random() < 0.5]}
    return _model(n, trans, labels)


def _exact_fraction(m, choice, target):
    """Long-run fraction of time in target of the stationary policy, from every state:
    stationary distribution of each bottom SCC (dense solve), then absorption probabilities."""
    n = m.n_states
    q = m.rates.toarray()[choice]
    q[np.arange(n), np.arange(n)] -= m.exit_rates[choice]
    graph = sp.csr_matrix(q > 0)
    n_comp, comp = sp.csgraph.connected_components(graph, directed=True, connection="strong")
    value = np.zeros(n)
    bottom = np.zeros(n, dtype=bool)
    for c in range(n_comp):
        members = np.flatnonzero(comp == c)
        leaves = np.any(q[np.ix_(members, np.flatnonzero(comp != c))] > 0)
        if leaves:
            continue
        sub = q[np.ix_(members, members)]
        a = np.vstack([sub.T, np.ones(members.size)])
        b = np.zeros(members.size + 1)
        b[-1] = 1.0
        pi = np.linalg.lstsq(a, b, rcond=None)[0]
        value[members] = pi @ target[members]
        bottom[members] = True
    tr = np.flatnonzero(~bottom)
    if tr.size:  # value of transient states: jump-chain absorption into bottom values
        p = m.probabilities.toarray()[choice]  # jump chain, self-loops included
        lhs = np.eye(tr.size) - p[np.ix_(tr, tr)]
        value[tr] = np.linalg.solve(lhs, p[np.ix_(tr, np.flatnonzero(bottom))] @ value[bottom])
    return value


@pytest.mark.parametrize("seed", range(12))
def test_iterated_path_equals_the_lp_path_on_random_models(seed):
    rng = np.random.default_rng(700 + seed)
    m = _clustered_model(rng, 24)
    target = m.label("a")
    for maximise in (True, False):
        old = long_run_average(m, target, maximise=maximise, method="lp")
        fast = long_run_average(m, target, maximise=maximise, method="iterate")
        auto = long_run_average(m, target, maximise=maximise)
        assert fast.error_bound <= 1e-10
        assert fast.values == pytest.approx(old.values, abs=1e-8)
        assert auto.values == pytest.approx(old.values, abs=1e-8)
        for r in (old, fast, auto):  # every returned stationary policy achieves the value
            assert np.all(r.choice >= 0)
            assert _exact_fraction(m, r.choice, target) == pytest.approx(r.values, abs=1e-8)


def test_random_models_exercise_several_mecs_and_leaving_states():
    # guards the test above against degenerate models (one MEC, nothing to decide)
    seen_multi = seen_transient = 0
    for seed in range(12):
        m = _clustered_model(np.random.default_rng(700 + seed), 24)
        mec, _ = maximal_end_components(m)
        seen_multi += int(mec.max()) >= 2
        seen_transient += bool(np.any(mec < 0))
    assert seen_multi >= 6 and seen_transient >= 6


@pytest.mark.parametrize("method", ["lp", "iterate"])
def test_birth_death_chain_closed_form(method):
    # up at lam or (action "slow") lam / 2, down at mu: pi_i ~ rho^i; the target is the top
    # half, so max picks "fast" everywhere and min "slow"
    n, lam, mu = 12, 2.0, 3.0
    trans = []
    for s in range(n):
        if s + 1 < n:
            trans += [(s, "fast", s + 1, lam), (s, "slow", s + 1, lam / 2)]
        if s > 0:
            trans += [(s, "fast", s - 1, mu), (s, "slow", s - 1, mu)]
    m = _model(n, trans, {"top": list(range(n // 2, n))})

    def top_fraction(rho):
        w = rho ** np.arange(n)
        return w[n // 2 :].sum() / w.sum()

    hi = long_run_average(m, m.label("top"), maximise=True, method=method)
    lo = long_run_average(m, m.label("top"), maximise=False, method=method)
    assert hi.values == pytest.approx([top_fraction(lam / mu)] * n, abs=1e-9)
    assert lo.values == pytest.approx([top_fraction(lam / 2 / mu)] * n, abs=1e-9)
    assert {m.pair_name(k) for k in hi.choice[: n - 1]} == {"fast"}
    assert {m.pair_name(k) for k in lo.choice[: n - 1]} == {"slow"}


@pytest.mark.parametrize("method", ["lp", "iterate"])
def test_stopping_between_mecs_closed_form(method):
    # test_ctmdp_longrun's hand model with both paths: MEC {0, 1} worth 2/3 (slow) or 1/3
    # (quick), absorbing 3 worth 1; state 2 chooses between them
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
    hi = long_run_average(m, m.label("a"), maximise=True, method=method)
    assert hi.values == pytest.approx([2 / 3, 2 / 3, 1.0, 1.0], abs=1e-9)
    assert [m.pair_name(k) for k in hi.choice[[0, 2]]] == ["slow", "away"]
    lo = long_run_average(m, m.label("a"), maximise=False, method=method)
    assert lo.values == pytest.approx([1 / 3, 1 / 3, 1 / 3, 1.0], abs=1e-9)
    assert [m.pair_name(k) for k in lo.choice[[0, 2]]] == ["quick", "join"]


def test_dice_five_doors_iterated_gain_is_the_exact_gain_of_its_policy():
    # 864 states, one MEC of 1760 pairs: the default path iterates; the LP still finishes here
    m = build_dice(doors=DOOR_NAMES[:5])
    target = m.label("S") | (m.label("R") & m.label("E"))
    assert m.n_pairs > LP_MAX_PAIRS
    fast = long_run_average(m, target, maximise=True)
    assert 0 < fast.error_bound <= 1e-10
    old = long_run_average(m, target, maximise=True, method="lp")
    assert fast.values == pytest.approx(old.values, abs=1e-8)
    # the returned policy's own gain, by a sparse solve of its balance equations
    pick = fast.choice
    q = (m.rates[pick] - sp.diags(m.exit_rates[pick])).tocsr()
    a = q.T.tolil()
    a[0, :] = 1.0
    b = np.zeros(m.n_states)
    b[0] = 1.0
    pi = sla.spsolve(a.tocsc(), b)
    assert pi @ target == pytest.approx(fast.values[m.initial], abs=2 * fast.error_bound + 1e-12)


@pytest.mark.parametrize("seed", range(6))
def test_policy_checks_inside_the_iteration_keep_values(seed, monkeypatch):
    # check the greedy policy's closed classes from the first steps on: the exact class
    # gains, the steering into the class and the restart from the policy's bias must not
    # change the values, and the returned policy must still achieve them
    monkeypatch.setattr(ctmdp_longrun_iter, "CLASS_FIRST_CHECK", 1)
    m = _clustered_model(np.random.default_rng(700 + seed), 24)
    target = m.label("a")
    for maximise in (True, False):
        old = long_run_average(m, target, maximise=maximise, method="lp")
        fast = long_run_average(m, target, maximise=maximise, method="iterate")
        assert fast.values == pytest.approx(old.values, abs=1e-8)
        assert _exact_fraction(m, fast.choice, target) == pytest.approx(fast.values, abs=1e-8)


def _slippery_grid(side, rng):
    """Moves N/E/S/W succeed with 0.8 and slip to each other direction with 0.2 / 3; walls
    bounce back; exit rates U[2, 6]; 10% of the cells are labelled bad."""
    n = side * side
    moves = {"N": (-1, 0), "E": (0, 1), "S": (1, 0), "W": (0, -1)}
    e = rng.uniform(2.0, 6.0, n)
    trans = []
    for s in range(n):
        r, c = divmod(s, side)
        for a in moves:
            for b, (dr, dc) in moves.items():
                dst = min(max(r + dr, 0), side - 1) * side + min(max(c + dc, 0), side - 1)
                trans.append((s, a, dst, float(e[s] * (0.8 if a == b else 0.2 / 3))))
    merged: dict = {}
    for s, a, d, rate in trans:  # walls make several slips land on the same cell
        merged[(s, a, d)] = merged.get((s, a, d), 0.0) + rate
    bad = [s for s in range(n) if rng.random() < 0.1]
    return _model(n, [(s, a, d, x) for (s, a, d), x in merged.items()], {"bad": bad})


def test_slippery_grid_near_ties_converge_through_policy_checks():
    # Smax of the good cells: the best places differ by ~1e-10, so plain value iteration
    # needs ~40k steps; the checks of the greedy policy finish it
    m = _slippery_grid(20, np.random.default_rng(5))
    good = ~m.label("bad")
    fast = long_run_average(m, good, maximise=True)
    old = long_run_average(m, good, maximise=True, method="lp")
    assert fast.values == pytest.approx(old.values, abs=1e-8)
    assert _exact_fraction(m, fast.choice, good) == pytest.approx(fast.values, abs=1e-8)
