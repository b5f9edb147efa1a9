"""The complete plan that seeds HSVI: exact values, below the optimum, an honest policy."""

from __future__ import annotations

import functools
import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from benchmarks.bench_momdp_validate import model_of
from benchmarks.momdp_worlds import world
from tests.agents.momdp.belief_tree import belief_tree_value
from tests.agents.momdp.momdp_cases import AVOID, CORRIDOR, TWO, walk_policy
from tlswarm.agents.momdp import plans
from tlswarm.agents.momdp.hsvi import Hsvi, seeded
from tlswarm.agents.momdp.solve import rollout
from tlswarm.agents.scenario import parse_scenario

CASES = [(CORRIDOR, 5), (TWO, 5), (AVOID, 2)]


@functools.cache
def exact(name: str, horizon: int) -> float:
    case = {c.name: c for c, _ in CASES}[name]
    return belief_tree_value(horizon=horizon, **case.oracle_args())


def _mask(w) -> int:
    return sum(1 << int(h) for h in np.flatnonzero(np.asarray(w) > 0))


def recursive_value(model, plan, node: int, h: int, k: int, memo: dict) -> float:
    """P(acceptance within k | h) following the plan's actions and its memory rule, by plain
    recursion over (node, k) (independent of the sparse powers in build_plan)."""
    i = int(plan.xv[node])
    if model.accepting[i]:
        return 1.0
    if model.rejecting[i] or k == 0:
        return 0.0
    key = (node, h, k)
    if key not in memo:
        s = plan.support[node]
        total = 0.0
        for j, w in model.succ[i][int(plan.action[node])]:
            if w[h] <= 0:
                continue
            m = _mask(w)
            nxt = [
                n
                for n in plan.nodes_of[j]
                if plan.support[n] == (s & m or m) and plan.rule[n] == plan.rule[node]
            ]
            assert len(nxt) == 1
            total += float(w[h]) * recursive_value(model, plan, nxt[0], h, k - 1, memo)
        memo[key] = total
    return memo[key]


@pytest.mark.parametrize("rules", [plans.RULES, plans.MAX_RULES])
@pytest.mark.parametrize(("case", "horizon"), CASES, ids=[c.name for c, _ in CASES])
def test_plan_values_are_the_plans_own_probabilities(case, horizon: int, rules: int) -> None:
    model = case.model()
    plan = plans.build_plan(model, model.start_beliefs(), horizon, rules=rules)
    assert set(plan.rule.tolist()) == set(range(rules))
    memo: dict = {}
    for k in range(plan.last + 1):
        for n in range(len(plan.xv)):
            for h in range(model.hidden.size):
                want = recursive_value(model, plan, n, h, k, memo)
                assert plan.values[k, n, h] == pytest.approx(want, abs=1e-12)


@pytest.mark.parametrize(("case", "horizon"), CASES, ids=[c.name for c, _ in CASES])
def test_the_seeded_bounds_bracket_the_belief_tree(case, horizon: int) -> None:
    model = case.model()
    roots = model.start_beliefs()
    for k in range(1, horizon + 1):
        sol = seeded(model, roots, horizon=k)
        b = sol.bounds(roots)  # the plan alone
        assert b.lower <= exact(case.name, k) + 1e-9 <= b.upper + 2e-9
        sol.improve(roots, epsilon=1e-9)
        b = sol.bounds(roots)
        assert (
            abs(b.lower - exact(case.name, k)) < 1e-6 and abs(b.upper - exact(case.name, k)) < 1e-6
        )


@settings(max_examples=12, deadline=None)
@given(case=st.sampled_from([CORRIDOR, TWO]), horizon=st.integers(2, 5), backups=st.integers(0, 30))
def test_every_budget_of_a_seeded_solver_brackets_the_value(case, horizon, backups) -> None:
    model = case.model()
    roots = model.start_beliefs()
    sol = seeded(model, roots, horizon=horizon).improve(roots, epsilon=1e-9, max_backups=backups)
    b = sol.bounds(roots)
    assert b.lower - 1e-9 <= exact(case.name, horizon) <= b.upper + 1e-9


@pytest.mark.parametrize("cap", [None, 40])
def test_the_policy_keeps_a_seeded_guarantee_at_every_step(cap, monkeypatch) -> None:
    # A 14x14 generated world with two regions (the plan matters: HSVI alone starts at 0);
    # with ``cap`` the plan keeps fewer stages than the horizon (its last stage serves the rest).
    w = world(7, rows=14, cols=14, regions=2, max_ticks=120)
    _, model = model_of(parse_scenario(w.text))
    if cap is not None:
        monkeypatch.setattr(plans, "PLAN_FLOATS", cap * 400)
    roots = model.start_beliefs()
    sol = seeded(model, roots, horizon=119)
    assert cap is None or sol.plan.last < 119
    sol.improve(roots, epsilon=0.01, max_backups=300)
    rng = np.random.default_rng(11)
    for _ in range(12):
        walk_policy(sol, model, roots, 119, rng, tolerance=1e-9)


def test_seeded_rollouts_achieve_the_reported_bound() -> None:
    w = world(7, rows=14, cols=14, regions=2, max_ticks=120)
    _, model = model_of(parse_scenario(w.text))
    roots = model.start_beliefs()
    sol = seeded(model, roots, horizon=119).improve(roots, epsilon=0.01, max_backups=300)
    lower = sol.bounds(roots).lower
    assert lower > 0.5  # the plan is worth something here
    rng = np.random.default_rng(2026)
    n = 200
    hits = sum(
        rollout(sol, int(rng.choice(model.hidden.size, p=model.hidden.prior)), rng, horizon=119)
        for _ in range(n)
    )
    half = 2.576 * np.sqrt(max(lower * (1 - lower), 1e-3) / n) + 0.5 / n
    assert hits / n >= lower - half, (hits / n, lower)


def test_both_bench_worlds_close_the_gap_from_the_plan() -> None:
    # Issue 16 part 2: 20x20, three regions of three candidates, max_ticks 500.
    for seed in (1, 2):
        w = world(seed, rows=20, cols=20, regions=3, max_ticks=500)
        mind, model = model_of(parse_scenario(w.text))
        roots = model.start_beliefs()
        sol = seeded(model, roots, horizon=mind.horizon)
        sol.improve(roots, epsilon=0.01, max_backups=2000)
        b = sol.bounds(roots)
        assert b.upper - b.lower <= 0.02, (seed, b)


def test_fast_distances_equal_the_baseline() -> None:
    from tlswarm.agents.momdp.solve import _distances

    models = [c.model() for c, _ in CASES]
    models.append(model_of(parse_scenario(world(3, rows=14, cols=14, regions=3).text))[1])
    for model in models:
        assert np.array_equal(plans.distances(model), _distances(model))


def test_the_robots_first_solve_joins_plain_trials_and_stays_honest() -> None:
    # Issue 16's three corridors: each has a hazard candidate, so the seeded plans must cross
    # one blind (0.7); plain HSVI trials find the plans that read before crossing, and their
    # vectors join the seeded solver's.
    from benchmarks.bench_momdp_validate import ISSUE16
    from tlswarm.agents.momdp.hsvi import solve_start

    mind, model = model_of(parse_scenario(ISSUE16, source="issue16.toml"))
    roots = model.start_beliefs()
    assert seeded(model, roots, horizon=mind.horizon).bounds(roots).lower < 0.75
    sol = solve_start(model, roots, horizon=mind.horizon, epsilon=0.01, max_backups=4000)
    assert sol.bounds(roots).lower > 0.98
    rng = np.random.default_rng(3)
    for _ in range(2):
        walk_policy(sol, model, roots, mind.horizon, rng, tolerance=1e-9)


@pytest.mark.parametrize("polish", [True, False])
@pytest.mark.parametrize(("case", "horizon"), [(TWO, 5)])
def test_the_first_solves_anytime_bounds_bracket_the_value_and_only_tighten(
    case, horizon, polish, monkeypatch
) -> None:
    # solve_start reports the union of the plain and the seeded solver while the plain trials
    # run (Joined), then the joined solver's: every report holds, and none loosens. (TWO's
    # plans are within POLISH_GAP: without polishing, the plain phase runs at once.)
    from tlswarm.agents.momdp import hsvi
    from tlswarm.agents.momdp.hsvi import Joined, solve_start

    if not polish:
        monkeypatch.setattr(hsvi, "POLISH_GAP", -1.0)
    model = case.model()
    roots = model.start_beliefs()
    seen: list[tuple[float, float]] = []

    def mark(s) -> None:
        b = s.bounds(roots)
        seen.append((b.lower, b.upper))

    sol = solve_start(model, roots, horizon=horizon, epsilon=1e-9, max_backups=200, on_trial=mark)
    want = exact(case.name, horizon)
    assert len(seen) >= 2 if polish else len(seen) > 2
    for (lo, up), (lo2, up2) in itertools.pairwise(seen):
        assert lo2 >= lo - 1e-12 and up2 <= up + 1e-12
    assert all(lo - 1e-9 <= want <= up + 1e-9 for lo, up in seen)
    b = sol.bounds(roots)
    assert (b.lower, b.upper) == pytest.approx(seen[-1], abs=1e-12)
    # Joined takes the better bound of each solver per root.
    plain = Hsvi(model, horizon=horizon).improve(roots, epsilon=1e-9, max_backups=20)
    fresh = seeded(model, roots, horizon=horizon)
    both = Joined(plain, fresh).bounds(roots)
    assert both.lower == pytest.approx(
        sum(w * max(plain.lower(i, p), fresh.lower(i, p)) for i, w, p in roots)
    )
    assert both.upper <= min(plain.bounds(roots).upper, fresh.bounds(roots).upper) + 1e-12


def test_improve_stops_when_told() -> None:
    model = TWO.model()
    roots = model.start_beliefs()
    sol = Hsvi(model, horizon=5).improve(roots, epsilon=1e-9, stop=lambda: True)
    assert sol.trials == 1


@pytest.mark.parametrize(("case", "horizon"), CASES, ids=[c.name for c, _ in CASES])
def test_three_seeded_plans_bracket_the_belief_tree_and_converge(case, horizon: int) -> None:
    model = case.model()
    roots = model.start_beliefs()
    sol = seeded(model, roots, horizon=horizon, rules=plans.MAX_RULES)
    b = sol.bounds(roots)
    assert b.lower <= exact(case.name, horizon) + 1e-9 <= b.upper + 2e-9
    b = sol.improve(roots, epsilon=1e-9).bounds(roots)
    assert abs(b.lower - exact(case.name, horizon)) < 1e-6
    assert abs(b.upper - exact(case.name, horizon)) < 1e-6


def test_the_first_solve_adds_the_third_plan_only_where_it_raises_the_bound() -> None:
    # gen5 at max_ticks 100 (20x20, 27 placements): the two plans give 0.906, the third (most
    # probable per move) 0.9996; gen103 (the two plans close the gap) keeps the two plans, so
    # its solver and policy are the ones validated in the pymunk world.
    from benchmarks.bench_momdp_validate import cases
    from tlswarm.agents.momdp.hsvi import solve_start

    mind, model = model_of(
        parse_scenario(world(5, rows=20, cols=20, regions=3, max_ticks=100).text)
    )
    roots = model.start_beliefs()
    sol = solve_start(model, roots, horizon=mind.horizon, epsilon=0.01, max_backups=0)
    assert sol.plan is not None and int(sol.plan.rule.max()) == plans.MAX_RULES - 1
    assert sol.bounds(roots).lower > 0.99 > seeded(model, roots, horizon=99).bounds(roots).lower
    rng = np.random.default_rng(5)
    for _ in range(3):
        walk_policy(sol, model, roots, mind.horizon, rng, tolerance=1e-9)
    mind, model = model_of(parse_scenario(cases()["gen103"]))
    roots = model.start_beliefs()
    sol = solve_start(model, roots, horizon=mind.horizon, epsilon=0.01, max_backups=0)
    assert sol.plan is not None and int(sol.plan.rule.max()) == plans.RULES - 1


def test_polishing_that_falls_short_hands_over_to_plain_trials_and_stays_honest() -> None:
    # gen4 at max_ticks 100: the plans are within POLISH_GAP (0.935 against 1.0) but their own
    # trials do not close it in 100 backups; the plain phase and the join follow. Every report
    # only tightens, the last is the solver's, and the lookahead keeps the bound.
    from tlswarm.agents.momdp.hsvi import POLISH_GAP, solve_start

    _, model = model_of(parse_scenario(world(4, rows=20, cols=20, regions=3, max_ticks=100).text))
    roots = model.start_beliefs()
    assert 0.01 < seeded(model, roots, horizon=99).bounds(roots).gap <= POLISH_GAP
    seen: list[tuple[float, float]] = []

    def mark(s) -> None:
        b = s.bounds(roots)
        seen.append((b.lower, b.upper))

    sol = solve_start(model, roots, horizon=99, epsilon=0.01, max_backups=200, on_trial=mark)
    assert sol.backups > 100 and len(seen) > 3
    for (lo, up), (lo2, up2) in itertools.pairwise(seen):
        assert lo2 >= lo - 1e-12 and up2 <= up + 1e-12
    b = sol.bounds(roots)
    assert (b.lower, b.upper) == pytest.approx(seen[-1], abs=1e-12)
    rng = np.random.default_rng(4)
    for _ in range(2):
        walk_policy(sol, model, roots, 99, rng, tolerance=1e-9)
