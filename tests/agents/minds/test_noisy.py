"""The chapter-5 robot step: chapter 4 without noise, the example in the pymunk world, fallback."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tlswarm.agents.minds import noisy
from tlswarm.agents.minds.single import SingleMind
from tlswarm.agents.momdp.model import Momdp
from tlswarm.agents.momdp.solve import solve
from tlswarm.agents.scenario import load_scenario, parse_scenario
from tlswarm.coordinator.harness import run_lone
from tlswarm.core.errors import TlswarmError
from tlswarm.sim.world import World, make_noise
from tlswarm.wire.codec import encode
from tlswarm.wire.messages import Obs, Reading

ROOT = Path(__file__).resolve().parents[3]

EXPLORE = '''[run]
name = "exact"
seed = 3
max_ticks = 200
[world]
map = """
###########
#a...#....#
#.##.#.##.#
#....#....#
#.##......#
#b...#...c#
###########
"""
known = "start"
[sensing]
range = 2
[[robot]]
start = [1, 1]
task = "F (c & F (a & F b))"
'''


def _lockstep(scenario, mind, ticks):
    world = World.from_scenario(scenario)
    rng = make_noise(scenario.seed, [0])
    wstate, obs = world.reset(rng)
    out = []
    state = mind.initial()
    for _ in range(ticks):
        state, cmd, share, status = mind.step(state, obs[0], ())
        out.append((encode(cmd), encode(share), encode(status)))
        if cmd.done:
            break
        wstate, obs = world.step(wstate, {0: cmd.action}, rng)
    return out


def test_without_noise_it_is_the_chapter4_robot() -> None:
    scenario = parse_scenario(EXPLORE)
    ch4 = _lockstep(scenario, SingleMind.build(scenario, 0), 200)
    mind = noisy.NoisyMind.build(scenario, 0)
    assert mind.exact
    ch5 = _lockstep(scenario, mind, 200)
    assert ch5 == ch4
    assert b'"outcome":"satisfied"' in ch4[-1][2]


def test_noisy_example_in_the_pymunk_world_is_deterministic_and_grounded() -> None:
    scenario = load_scenario(ROOT / "examples" / "noisy.toml")
    a = run_lone(scenario, seed=1, horizon=12, max_beliefs=400)
    b = run_lone(scenario, seed=1, horizon=12, max_beliefs=400)
    assert [encode(c) for c in a.cmds] == [encode(c) for c in b.cmds]
    assert a.true_placement is not None and a.probability is not None
    # The guarantee reported at the start is the solver's lower bound from the tick-0 belief.
    mind = noisy.NoisyMind.build(scenario, 0, horizon=12, max_beliefs=400)
    state = mind.initial()
    world = World.from_scenario(scenario.with_overrides(seed=1))
    _, obs = world.reset(make_noise(1, [0]))
    state, *_ = mind.step(state, obs[0], ())
    assert state.probability == a.probability
    assert 0.0 < a.probability <= state.bounds.upper <= 1.0
    assert all(s.mode in ("plan", "idle") for s in a.statuses)  # known map: no frontier


FALLBACK = '''[run]
name = "fallback"
max_ticks = 50
[world]
map = """
#########
#b......#
#.#####.#
#...x...#
#########
"""
known = """
#########
#b..????#
#.#####?#
#...????#
#########
"""
[labels]
b = "base"
x = "exit"
v = "void"
[sensing]
range = 1
false_positive = 0.1
false_negative = 0.1
[task]
formula = "!void U exit"
threshold = 0.9
[uncertain.void]
candidates = [[1, 3], [3, 3]]
prior = [0.7, 0.3]
[uncertain.exit]
candidates = [[3, 4], [1, 6]]
prior = [0.5, 0.5]
[[robot]]
start = [1, 1]
'''


def test_below_threshold_it_heads_for_the_frontier_that_keeps_the_best_probability() -> None:
    scenario = parse_scenario(FALLBACK)
    mind = noisy.NoisyMind.build(scenario, 0, horizon=8)
    state = mind.initial()
    obs = Obs(
        tick=0,
        robot=0,
        pose=(1.5, 1.5, 0.0),
        cell=(1, 1),
        readings=(
            Reading(cell=(1, 1), free=True, labels=("base",)),
            Reading(cell=(1, 2), free=True),
            Reading(cell=(2, 1), free=True),
            Reading(cell=(0, 1), free=False),
            Reading(cell=(1, 0), free=False),
        ),
    )
    state, cmd, _, status = mind.step(state, obs, ())
    assert state.bounds.lower < 0.9
    assert status.mode == "frontier" and cmd.action in ("E", "S")
    # Brute force: over every known frontier cell, P(no bad prefix on the nominal path).
    model = Momdp(
        free=state.knowledge.free,
        labels=state.knowledge.labels,
        dfa=mind.dfa,
        hidden=mind.hidden,
        sensor=mind.sensor,
        slip=mind.slip,
        start=(1, 1),
        start_state=state.dfa_state,
    )
    paths = noisy._paths(state.knowledge, (1, 1))
    keeps = {}
    for f in state.knowledge.frontier_cells():
        word = [state.knowledge.labels[c] for c in paths[f][1:]]
        keep = 0.0
        for h in range(mind.hidden.size):
            q = state.dfa_state
            for c, names in zip(paths[f][1:], word, strict=True):
                extra = {
                    mind.hidden.props[p]
                    for k, cc in enumerate(mind.hidden.cells)
                    for p in range(len(mind.hidden.props))
                    if cc == c and mind.hidden.holds[h, k, p]
                }
                q = mind.dfa.step(q, mind.dfa.letter(set(names) | extra))
            keep += state.belief[h] * (q not in mind.dfa.rejecting)
        keeps[f] = keep
    best = max(keeps.values())
    assert keeps[tuple(status.frontier)] == best
    assert model.num_states > 0 and solve(model, horizon=8).bounds().lower < 0.9


def test_belief_is_bayes_on_the_readings() -> None:
    scenario = parse_scenario(FALLBACK)
    mind = noisy.NoisyMind.build(scenario, 0, horizon=4)
    state = mind.initial()
    obs = Obs(
        tick=0,
        robot=0,
        pose=(1.5, 1.5, 0.0),
        cell=(1, 1),
        readings=(
            Reading(cell=(1, 1), free=True, labels=("base",)),
            Reading(cell=(1, 2), free=True),
        ),
    )
    state, *_ = mind.step(state, obs, ())
    # (1, 3) is out of range 1: nothing said about it, so the belief is the prior.
    assert np.allclose(state.belief, mind.hidden.prior)


def test_the_guarantee_covers_the_runs_remaining_moves_and_says_so() -> None:
    scenario = load_scenario(ROOT / "examples" / "noisy.toml")
    mind = noisy.NoisyMind.build(scenario, 0, max_beliefs=300)
    assert mind.horizon == scenario.max_ticks - 1 == mind.run_moves
    run = run_lone(scenario, seed=2, max_beliefs=300)
    first = run.statuses[0]
    assert f"before the run ends ({scenario.max_ticks - 1} moves left" in first.reason
    assert first.probability == run.probability
    lows = []
    for s in run.statuses:
        if s.outcome == "running":
            k = scenario.max_ticks - 1 - s.tick
            assert f"({k} moves left" in s.reason  # the steps to go shrink with the run
            lows.append(float(s.reason.split("P in [")[1].split(",")[0]))
    assert lows[0] == pytest.approx(run.probability, abs=5e-5)
    if run.outcome == "satisfied":
        assert "guaranteed at the start: P >= " in run.statuses[-1].reason


def test_an_unbounded_or_shorter_horizon_is_named() -> None:
    scenario = load_scenario(ROOT / "examples" / "noisy.toml")
    world = World.from_scenario(scenario.with_overrides(seed=1))
    _, obs = world.reset(make_noise(1, [0]))
    for horizon, words in (("unbounded", "eventually (no horizon)"), (6, "within 6 moves")):
        mind = noisy.NoisyMind.build(scenario, 0, horizon=horizon, max_beliefs=200)
        _, _, _, status = mind.step(mind.initial(), obs[0], ())
        assert words in status.reason


def test_a_bad_horizon_is_one_clear_message() -> None:
    scenario = load_scenario(ROOT / "examples" / "noisy.toml")
    for bad in (-1, "forever", 2.5, True):
        with pytest.raises(TlswarmError, match="horizon") as info:
            noisy.NoisyMind.build(scenario, 0, horizon=bad)  # type: ignore[arg-type]
        assert "expected" in str(info.value)
