"""The MOMDP solver: exact on small models (belief-tree oracle), sound bounds, honest policy."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from tests.agents.momdp.belief_tree import belief_tree_value
from tests.agents.momdp.momdp_cases import AVOID, CORRIDOR, TWO
from tlswarm.agents.logic.translate import to_dfa
from tlswarm.agents.momdp.model import Hidden, Momdp, SensorModel
from tlswarm.agents.momdp.solve import mdp_value, rollout, solve
from tlswarm.agents.planning.explore import Knowledge
from tlswarm.agents.planning.product import ProductPlanner
from tlswarm.core.grid import Grid

# (case, horizons) small enough for the exponential oracle.
EXACT = [(CORRIDOR, (3, 4, 5)), (TWO, (2, 3, 4, 5)), (AVOID, (1, 2))]


@pytest.mark.parametrize(("case", "horizons"), EXACT, ids=[c.name for c, _ in EXACT])
def test_values_equal_the_belief_tree(case, horizons) -> None:
    model = case.model()
    for h in horizons:
        sol = solve(model, horizon=h)
        exact = belief_tree_value(horizon=h, **case.oracle_args())
        b = sol.bounds()
        assert sol.complete
        assert abs(b.lower - exact) < 1e-6 and abs(b.upper - exact) < 1e-6, (h, b, exact)


@pytest.mark.parametrize("budget", [5, 20, 60])
def test_truncated_exploration_still_brackets_the_value(budget: int) -> None:
    model = CORRIDOR.model()
    exact = belief_tree_value(horizon=5, **CORRIDOR.oracle_args())
    for tight in (True, False):
        b = solve(model, horizon=5, max_beliefs=budget, upper=tight).bounds()
        assert b.lower - 1e-9 <= exact <= b.upper + 1e-9


def test_upper_bound_is_the_fully_observable_mdp_without_points() -> None:
    model = TWO.model()
    sol = solve(model, horizon=6, upper=False)
    mdp = mdp_value(model, 6)
    roots = model.start_beliefs()
    want = sum(w * float(b @ mdp[i]) for i, w, b in roots)
    assert abs(sol.bounds().upper - min(1.0, want)) < 1e-9
    assert sol.bounds().lower <= want + 1e-9


def test_values_grow_with_the_horizon_and_reach_the_unbounded_bounds() -> None:
    model = TWO.model()
    lows = [solve(model, horizon=h).bounds().lower for h in range(0, 8)]
    assert all(a <= b + 1e-12 for a, b in itertools.pairwise(lows))
    unb = solve(model, horizon=None, max_beliefs=300, max_iter=200).bounds()
    assert unb.lower - 1e-9 <= unb.upper
    assert lows[-1] <= unb.upper + 1e-9


def test_exact_sensing_and_no_slip_is_the_chapter4_shortest_plan() -> None:
    # Nothing uncertain, no noise: P = 1 exactly when a satisfying path of <= H moves exists,
    # and the policy walks a shortest one (the product planner's cost).
    grid = Grid.parse("#######\n#a..#b#\n#.#...#\n#...#.#\n#######")
    dfa = to_dfa("F (a & F b)")
    model = Momdp(
        free=grid.free,
        labels=grid.labels,
        dfa=dfa,
        hidden=Hidden.none(),
        sensor=SensorModel(range=1),
        slip=0.0,
        start=(3, 1),
    )
    planner = ProductPlanner(Knowledge.from_grid(grid).transition_system(), dfa)
    reach = planner.reach((3, 1), dfa.step(dfa.initial, dfa.letter(grid.labels_at((3, 1)))))
    cost = len(reach.path_to(*reach.goal)) - 1
    for h in (cost - 1, cost, cost + 3):
        sol = solve(model, horizon=h)
        assert sol.bounds().lower == pytest.approx(1.0 if h >= cost else 0.0)
    sol = solve(model, horizon=cost + 3)
    i, b, moves = model.start_beliefs()[0][0], np.ones(1), 0
    while not model.accepting[i]:
        a = "NSEW".index(sol.action(i, b, cost + 3 - moves))
        ((i, _),) = model.succ[i][a]
        moves += 1
    assert moves == cost


@pytest.mark.parametrize(("case", "horizon"), [(CORRIDOR, 7), (TWO, 6)], ids=["corridor", "two"])
def test_satisfaction_rate_lies_in_the_99_percent_interval(case, horizon: int) -> None:
    model = case.model()
    sol = solve(model, horizon=horizon)
    p = sol.bounds().lower
    rng = np.random.default_rng(2015)
    n = 600
    hits = 0
    for _ in range(n):
        h = int(rng.choice(model.hidden.size, p=model.hidden.prior))
        hits += rollout(sol, h, rng, horizon=horizon)
    half = 2.576 * np.sqrt(p * (1 - p) / n) + 0.5 / n
    assert abs(hits / n - p) <= half, (hits / n, p, half)
