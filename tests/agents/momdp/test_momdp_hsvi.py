"""HSVI bounds: exact on small models (belief-tree oracle), sound on any budget, honest policy."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.agents.momdp.belief_tree import belief_tree_value
from tests.agents.momdp.momdp_cases import AVOID, CORRIDOR, TWO, walk_policy
from tlswarm.agents.momdp.hsvi import Hsvi, solve_hsvi
from tlswarm.agents.momdp.model import MomdpError
from tlswarm.agents.momdp.solve import mdp_value, rollout

EXACT = [(CORRIDOR, (3, 4, 5)), (TWO, (2, 3, 4, 5)), (AVOID, (1, 2))]
_ORACLE: dict[tuple[str, int], float] = {}


def exact(case, horizon: int) -> float:
    key = (case.name, horizon)
    if key not in _ORACLE:
        _ORACLE[key] = belief_tree_value(horizon=horizon, **case.oracle_args())
    return _ORACLE[key]


@pytest.mark.parametrize(("case", "horizons"), EXACT, ids=[c.name for c, _ in EXACT])
def test_converged_bounds_equal_the_belief_tree(case, horizons) -> None:
    model = case.model()
    for h in horizons:
        sol, roots = solve_hsvi(model, horizon=h, epsilon=1e-9)
        b = sol.bounds(roots)
        assert abs(b.lower - exact(case, h)) < 1e-6 and abs(b.upper - exact(case, h)) < 1e-6


@settings(max_examples=12, deadline=None)
@given(
    case=st.sampled_from([CORRIDOR, TWO]),
    horizon=st.integers(3, 5),
    backups=st.integers(0, 40),
)
def test_every_budget_brackets_the_value(case, horizon: int, backups: int) -> None:
    model = case.model()
    sol = Hsvi(model, horizon=horizon)
    roots = model.start_beliefs()
    sol.improve(roots, epsilon=1e-9, max_backups=backups)
    b = sol.bounds(roots)
    assert b.lower - 1e-9 <= exact(case, horizon) <= b.upper + 1e-9


def test_the_upper_bound_starts_at_the_fully_observable_mdp() -> None:
    model = TWO.model()
    sol = Hsvi(model, horizon=6)
    want = sum(w * float(b @ mdp_value(model, 6)[i]) for i, w, b in model.start_beliefs())
    assert sol.bounds(model.start_beliefs()).upper == pytest.approx(min(1.0, want), abs=1e-12)


def test_bounds_are_monotone_in_the_steps_to_go() -> None:
    # V_k <= V_k+1 (acceptance is absorbing): the lower bound may only grow with k.
    model = CORRIDOR.model()
    sol, roots = solve_hsvi(model, horizon=8, epsilon=1e-6)
    lows = [sol.bounds(roots, k).lower for k in range(9)]
    assert all(a <= b + 1e-12 for a, b in itertools.pairwise(lows))
    for k in range(9):
        assert lows[k] <= exact_or_inf(k) + 1e-9


def exact_or_inf(k: int) -> float:
    return exact(CORRIDOR, k) if k <= 5 else 1.0


def test_the_policy_keeps_its_guarantee_at_every_step() -> None:
    # The lookahead of the chosen action is at least the lower bound at the current belief:
    # the expected next guarantee never drops (what lets the robot report conditional values).
    model = TWO.model()
    sol, roots = solve_hsvi(model, horizon=6, epsilon=1e-3, max_trials=30)
    rng = np.random.default_rng(7)
    for _ in range(20):
        walk_policy(sol, model, roots, 6, rng, tolerance=1e-12)


@pytest.mark.parametrize(("case", "horizon"), [(CORRIDOR, 7), (TWO, 6)], ids=["corridor", "two"])
def test_satisfaction_rate_lies_in_the_99_percent_interval(case, horizon: int) -> None:
    model = case.model()
    sol, roots = solve_hsvi(model, horizon=horizon, epsilon=1e-9)
    b = sol.bounds(roots)
    assert b.gap < 1e-6
    rng = np.random.default_rng(2016)
    n = 600
    hits = 0
    for _ in range(n):
        h = int(rng.choice(model.hidden.size, p=model.hidden.prior))
        hits += rollout(sol, h, rng, horizon=horizon)  # type: ignore[arg-type]
    p = b.lower
    half = 2.576 * np.sqrt(p * (1 - p) / n) + 0.5 / n
    assert abs(hits / n - p) <= half, (hits / n, p, half)


def test_a_copy_is_improved_without_touching_the_original() -> None:
    model = CORRIDOR.model()
    sol = Hsvi(model, horizon=5)
    roots = model.start_beliefs()
    before = sol.bounds(roots)
    other = sol.copy().improve(roots, epsilon=1e-9)
    assert sol.bounds(roots) == before and sol.backups == 0
    assert other.bounds(roots).gap < before.gap


def test_unbounded_bounds_bracket_the_finite_ones() -> None:
    model = TWO.model()
    unb = Hsvi(model, horizon=None).improve(model.start_beliefs(), max_trials=50)
    b = unb.bounds(model.start_beliefs())
    assert 0.0 <= b.lower <= b.upper <= 1.0
    assert exact(TWO, 5) <= b.upper + 1e-9  # eventually >= within 5 moves


def test_a_negative_horizon_is_refused() -> None:
    with pytest.raises(MomdpError, match="horizon"):
        Hsvi(CORRIDOR.model(), horizon=-1)
