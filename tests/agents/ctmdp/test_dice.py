"""DICE: map and CTMDP counts, and computed values against seeded Monte-Carlo runs."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from tlswarm.agents.ctmdp import dice
from tlswarm.agents.ctmdp.model import CTMDP, CTMDPError
from tlswarm.agents.ctmdp.synthesis import Policy, synthesize
from tlswarm.agents.logic.csl import ProbQuery, parse_csl

SPECS = dice.load_specs("examples/dice/specs.csl")


@pytest.fixture(scope="module")
def full() -> CTMDP:
    return dice.build_dice()


@pytest.fixture(scope="module")
def reduced() -> CTMDP:
    return dice.build_dice(dice.REDUCED_DOORS)


def test_map_counts_and_labels() -> None:
    assert len(dice.CORRIDORS) == 17
    assert len(dice.INTERSECTIONS) == 10
    assert len(dice.DOORS) == 8
    assert {dice.DOORS[d][0] for d in dice.DOORS} <= set(dice.CORRIDORS)
    for region in dice.REGIONS:
        labels = dice.REGION_LABELS[region]
        assert sum(x in labels for x in ("S", "R", "U")) == 1, region
    used = {x for labels in dice.REGION_LABELS.values() for x in labels}
    assert used == set(dice.LABELS)
    # every corridor end is an intersection, and adjacency is symmetric
    for r in dice.REGIONS:
        for x in dice.neighbours(r):
            assert r in dice.neighbours(x)


def test_ctmdp_size_labels_and_validates(full: CTMDP) -> None:
    assert full.n_states == 27 * 256
    again = CTMDP.from_json(full.to_json())  # round trip through the MODEL.json validator
    assert again.n_states == full.n_states and again.n_pairs == full.n_pairs
    assert dice.decode(full.initial) == dice.DiceState(
        region="I6", open_doors=frozenset(dice.DOORS)
    )
    for name in dice.LABELS:
        regions = {dice.decode(s).region for s in np.flatnonzero(full.label(name))}
        assert regions == {r for r in dice.REGIONS if name in dice.REGION_LABELS[r]}


def test_exit_rates(full: CTMDP) -> None:
    # exit rate of (s, go_x) = own success rate + failures to other open neighbours + door flips
    for s in (full.initial, dice.state_index("C2", 0), dice.state_index("I3", 0b01010101)):
        st = dice.decode(s)
        flips = sum(
            dice.DOORS[d][2] if d in st.open_doors else dice.DOORS[d][1] for d in dice.DOORS
        )
        shut = {dice.DOORS[d][0] for d in dice.DOORS if d not in st.open_doors}
        reach = [x for x in dice.neighbours(st.region) if x not in shut]
        kind = "corridor" if st.region in dice.CORRIDORS else "intersection"
        mu = dice.SUCCESS_RATE[kind]
        want = flips + (mu * (1 + dice.FAILURE_FRACTION * (len(reach) - 1)) if reach else 0.0)
        lo, hi = full.pair_ptr[s], full.pair_ptr[s + 1]
        assert hi - lo == max(len(reach), 1)
        np.testing.assert_allclose(full.exit_rates[lo:hi], want, rtol=1e-12)


def test_bad_doors_rejected() -> None:
    with pytest.raises(CTMDPError, match="expected distinct names"):
        dice.build_dice(("d1", "d9"))


def _rate_of(model: CTMDP, s: int, action: str, dst: int) -> float:
    """R(s, action, dst) of a model (0 where absent)."""
    for k in range(int(model.pair_ptr[s]), int(model.pair_ptr[s + 1])):
        if model.pair_name(k) == action:
            lo, hi = model.csr.indptr[k], model.csr.indptr[k + 1]
            cols, vals = model.csr.indices[lo:hi].tolist(), model.csr.data[lo:hi].tolist()
            row = dict(zip(cols, vals, strict=True))
            return float(row.get(dst, 0.0))
    raise KeyError(action)


def test_given_rates_replace_the_hand_set_ones() -> None:
    doors = dice.REDUCED_DOORS
    hand = dice.build_dice(doors)
    same = dice.build_dice(doors, rates=dice.DiceRates.hand_set())
    assert np.array_equal(hand.csr.data, same.csr.data)
    assert np.array_equal(hand.csr.indices, same.csr.indices)
    rates = dice.DiceRates(
        success={"intersection": 2.0, "corridor": 1.0, "room": 0.5},
        slip={"intersection": 0.0, "corridor": 0.25, "room": 0.0},
        doors={d: (0.1 * (i + 1), 0.2) for i, d in enumerate(doors)},
    )
    mine = dice.build_dice(doors, rates=rates)
    assert mine.n_states == hand.n_states and mine.initial == hand.initial
    all_open = (1 << len(doors)) - 1
    i6 = dice.state_index("I6", all_open, len(doors))
    assert _rate_of(mine, i6, "go_C5", dice.state_index("C5", all_open, len(doors))) == 2.0
    # intersections slip at rate 0 here: no transition to another neighbour at all
    assert _rate_of(mine, i6, "go_C5", dice.state_index("C9", all_open, len(doors))) == 0.0
    assert _rate_of(hand, i6, "go_C5", dice.state_index("C9", all_open, len(doors))) > 0.0
    # a corridor slips to its other end; each closed door opens at its own rate
    c5 = dice.state_index("C5", 0, len(doors))
    assert _rate_of(mine, c5, "go_I6", dice.state_index("I7", 0, len(doors))) == 0.25
    assert _rate_of(mine, c5, "go_I6", c5 ^ 0b1) == 0.1
    assert _rate_of(mine, c5, "go_I6", c5 ^ 0b10) == 0.2
    # the room C14 (a dead end) moves at the room rate
    c14 = dice.state_index("C14", all_open, len(doors))
    assert _rate_of(mine, c14, "go_I3", dice.state_index("I3", all_open, len(doors))) == 0.5


def test_bad_rates_are_refused() -> None:
    hand = dice.DiceRates.hand_set()
    with pytest.raises(CTMDPError, match="success rate of a room"):
        dice.DiceRates(success={"corridor": 1.0, "intersection": 1.0}, slip=hand.slip, doors={})
    with pytest.raises(CTMDPError, match="non-negative"):
        dice.DiceRates(success=hand.success, slip=hand.slip | {"room": -1.0}, doors={})
    with pytest.raises(CTMDPError, match="closing rate of door 'd1'"):
        dice.DiceRates(success=hand.success, slip=hand.slip, doors={"d1": (1.0, math.inf)})
    with pytest.raises(CTMDPError, match="no opening and closing rates"):
        dice.build_dice(
            ("d1",), rates=dice.DiceRates(success=hand.success, slip=hand.slip, doors={})
        )
    stuck = dice.DiceRates(
        success=hand.success | {"room": 0.0}, slip=hand.slip, doors={"d1": (0.0, 0.0)}
    )
    with pytest.raises(dice.NoWayOut, match="region C14"):
        dice.build_dice(("d1",), rates=stuck)


def test_specs_parse() -> None:
    assert len(SPECS) == 4
    for text in SPECS:
        parse_csl(text)


def _mc(model: CTMDP, text: str, runs: int, seed: int) -> tuple[float, np.ndarray]:
    result = synthesize(model, text, epsilon=1e-4)
    tree = parse_csl(text)
    rng = np.random.default_rng(seed)
    if isinstance(tree, ProbQuery):
        path = tree.path
        safe = synthesize(model, str(path.left)).values
        goal = synthesize(model, str(path.right)).values
        samples = dice.simulate_until(
            model, result.policy, safe, goal, path.bound, runs=runs, rng=rng
        )
    else:
        target = synthesize(model, str(tree.operand)).values
        samples = dice.simulate_fraction(
            model, result.policy, target, burn_in=20.0, horizon=20.0, runs=runs, rng=rng
        )
    return float(result.value), samples.astype(float)


@pytest.mark.parametrize("index", range(4))
def test_value_inside_monte_carlo_interval(reduced: CTMDP, index: int) -> None:
    value, samples = _mc(reduced, SPECS[index], runs=2000, seed=index)
    mean, lo, hi = dice.mean_interval(samples)
    assert lo - 1e-4 <= value <= hi + 1e-4, (SPECS[index], value, mean, lo, hi)


def test_until_on_full_model(full: CTMDP) -> None:
    value, samples = _mc(full, SPECS[0], runs=2000, seed=7)
    mean, lo, hi = dice.mean_interval(samples)
    assert lo <= value <= hi, (value, mean, lo, hi)


def test_monte_carlo_detects_a_wrong_policy(reduced: CTMDP) -> None:
    # the simulator is not tied to the checker: the minimising policy must score clearly lower
    text = SPECS[0]
    best = synthesize(reduced, text, epsilon=1e-4)
    worst = synthesize(reduced, text.replace("Pmax", "Pmin"), epsilon=1e-4)
    assert worst.value < best.value - 0.1
    tree = parse_csl(text)
    safe = synthesize(reduced, str(tree.path.left)).values
    goal = synthesize(reduced, str(tree.path.right)).values
    rng = np.random.default_rng(3)
    runs = dice.simulate_until(
        reduced, worst.policy, safe, goal, tree.path.bound, runs=2000, rng=rng
    )
    _, lo, hi = dice.mean_interval(runs.astype(float))
    assert lo - 1e-4 <= worst.value <= hi + 1e-4
    assert hi < best.value


def test_committed_example_is_the_reduced_model(reduced: CTMDP) -> None:
    data = json.loads(Path("examples/dice/dice.json").read_text(encoding="utf-8"))
    data.pop("description")
    assert data == reduced.to_json()


def test_simulator_switching_policy_matches_closed_form() -> None:
    # race.json: "safe" (goal at rate 1) while more than r* = ln 2 / 3 remains, then "risky"
    # (goal or fail at 1.5 each); closed form (1 - e^-(t-r*)) + e^-(t-r*) * (1 - e^-3r*) / 2.
    model = CTMDP.load("examples/ctmdp/race.json")
    r_star, t = math.log(2) / 3, 1.0
    policy = Policy(
        formula="hand-made",
        kind="piecewise",
        breakpoints=(0.0, r_star, t),
        actions=(("risky", None, None), ("safe", None, None)),
    )
    safe = np.array([True, False, False])
    goal = np.array([False, True, False])
    runs = dice.simulate_until(
        model, policy, safe, goal, t, runs=40000, rng=np.random.default_rng(11)
    )
    tail = math.exp(-(t - r_star))
    want = (1 - tail) + tail * (1 - math.exp(-3 * r_star)) / 2
    mean, lo, hi = dice.mean_interval(runs.astype(float))
    assert abs(mean - want) < 2 * (hi - lo), (mean, want)
    # never switching gives 1 - e^-1, which the same sample size tells apart
    assert abs(mean - (1 - math.exp(-1))) > 2 * (hi - lo)


def test_simulator_fraction_matches_two_state_chain() -> None:
    model = CTMDP.from_transitions(
        n_states=2, initial=1, labels={"a": [0]}, transitions=[(0, "go", 1, 1.0), (1, "go", 0, 3.0)]
    )
    policy = Policy(formula="go", kind="stationary", breakpoints=(), actions=(("go", "go"),))
    target = np.array([True, False])
    f = dice.simulate_fraction(
        model, policy, target, burn_in=5.0, horizon=50.0, runs=4000, rng=np.random.default_rng(5)
    )
    mean, lo, hi = dice.mean_interval(f)
    assert lo - 1e-3 <= 0.75 <= hi + 1e-3, (mean, lo, hi)
