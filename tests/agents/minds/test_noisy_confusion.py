"""The chapter-5 robot under a [sensing] confusion table (issue 16 part 3): the simulator draws
and the mind's Bayes update use the same likelihoods, checked against the table itself."""

from __future__ import annotations

import math

import numpy as np

from tlswarm.agents.minds.noisy import NoisyMind
from tlswarm.agents.minds.select import kind_for, noisy
from tlswarm.agents.momdp.model import Hidden, likelihood
from tlswarm.agents.scenario import parse_scenario
from tlswarm.sim.sensing import SensingSpec, Sensor
from tlswarm.sim.world import World, make_noise
from tlswarm.wire.messages import Reading

ROWS = {
    "exit": {"exit": 0.7, "void": 0.1, "none": 0.2},
    "void": {"exit": 0.05, "void": 0.8, "none": 0.15},
    "base": {"base": 1.0},
    "none": {"exit": 0.12, "void": 0.08, "none": 0.8},
}
SCENARIO = '''[run]
name = "confusion"
seed = 9
max_ticks = 60
[world]
map = """
#########
#b..#...#
#.#.v.#.#
#x......#
#########
"""
known = "all"
[labels]
b = "base"
x = "exit"
v = "void"
[sensing]
range = 2
[sensing.confusion]
exit = { exit = 0.7, void = 0.1, none = 0.2 }
void = { exit = 0.05, void = 0.8, none = 0.15 }
base = { base = 1.0 }
none = { exit = 0.12, void = 0.08, none = 0.8 }
[motion]
slip = 0.1
[task]
formula = "!void U (exit & (!void U base))"
[uncertain.exit]
candidates = [[1, 7], [3, 1], [3, 7]]
prior = [0.5, 0.3, 0.2]
[[robot]]
start = [1, 1]
'''


def _table_bayes(prior, candidates, at, readings_per_tick):
    """The belief over exit's candidates from the table's rows alone (not the model's code)."""
    post = np.array(prior, dtype=float)
    for readings in readings_per_tick:
        for h, place in enumerate(candidates):
            for r in readings:
                if tuple(r.cell) not in candidates or not r.free:
                    continue
                true = "exit" if tuple(r.cell) == place else "none"
                seen = next((x for x in r.labels if x in ROWS), "none")
                exact = tuple(r.cell) == at[0]
                post[h] *= float(true == seen) if exact else ROWS[true].get(seen, 0.0)
        post = post / post.sum()
        at = at[1:]
    return post


def test_the_scenario_gives_the_mind_and_the_sim_the_same_table() -> None:
    scenario = parse_scenario(SCENARIO, source="confusion.toml")
    confusion = scenario.sensing.confusion
    assert confusion is not None and confusion.classes == ("base", "exit", "void", "none")
    for t, row in ROWS.items():
        for o in confusion.classes:
            assert confusion.p(t, o) == row.get(o, 0.0)
    assert noisy(scenario) and kind_for(scenario, 0) == "noisy"
    mind = NoisyMind.build(scenario, 0, max_beliefs=50)
    assert mind.sensor.confusion is confusion and not mind.exact
    assert SensingSpec.of(scenario.sensing).confusion is confusion


def test_sim_frequencies_equal_the_minds_likelihoods() -> None:
    """From (1, 5), the candidate (1, 7) (the exit is truly at (3, 1)) reads each class with the
    frequency the mind's likelihood gives it under the true placement: within the 99.99%
    binomial interval over 8000 seeded draws."""
    scenario = parse_scenario(SCENARIO, source="confusion.toml")
    sensor = Sensor(scenario.grid, SensingSpec.of(scenario.sensing), scenario.propositions())
    mind = NoisyMind.build(scenario, 0, max_beliefs=50)
    hidden: Hidden = mind.hidden
    truth = next(h for h in range(hidden.size) if hidden.holds[h, hidden.cells.index((3, 1)), 0])
    at, cand = (1, 5), (1, 7)
    assert cand in sensor.visible(at)
    rng = np.random.default_rng(77)
    n = 8000
    counts: dict[tuple[str, ...], int] = {}
    for _ in range(n):
        r = next(x for x in sensor.read(at, rng) if tuple(x.cell) == cand)
        counts[r.labels] = counts.get(r.labels, 0) + 1
    for labels in [(), ("exit",), ("void",)]:
        p = likelihood(hidden, mind.sensor, at, [Reading(cell=cand, free=True, labels=labels)])
        k = counts.get(labels, 0)
        half = 3.9 * math.sqrt(p[truth] * (1 - p[truth]) / n)
        assert abs(k / n - p[truth]) <= half + 1e-9, (labels, k / n, p[truth])
    assert set(counts) <= {(), ("exit",), ("void",)}  # base is never reported there


def test_the_minds_belief_is_bayes_from_the_table_along_a_run() -> None:
    """Lockstep in the pymunk world with the scenario's own sensor (SensingSpec.of): after each
    tick the mind's belief equals Bayes' rule over every reading so far, computed from ROWS."""
    scenario = parse_scenario(SCENARIO, source="confusion.toml")
    world = World.from_scenario(scenario)
    world.sensor = Sensor(world.grid, SensingSpec.of(scenario.sensing), world.propositions)
    noise = make_noise(scenario.seed, [0])
    wstate, obs = world.reset(noise)
    mind = NoisyMind.build(scenario, 0, max_beliefs=300)
    state = mind.initial()
    cands = ((1, 7), (3, 1), (3, 7))
    seen, cells = [], []
    moved = False
    for _ in range(12):
        seen.append(obs[0].readings)
        cells.append(tuple(obs[0].cell))
        state, cmd, _, status = mind.step(state, obs[0], ())
        want = _table_bayes((0.5, 0.3, 0.2), cands, cells, seen)
        order = [
            next(
                h
                for h in range(mind.hidden.size)
                if mind.hidden.holds[h, mind.hidden.cells.index(c), 0]
            )
            for c in cands
        ]
        assert np.allclose(state.belief[order], want, atol=1e-12), (state.belief, want)
        assert status.probability is not None
        moved |= tuple(obs[0].cell) != (1, 1)
        if cmd.done:
            break
        wstate, obs = world.step(wstate, {0: cmd.action}, noise)
    assert moved  # the readings came from more than one cell
