"""The DICE layout and robot: regions of cells, crossing times, CTMDP states, policy, outcomes."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from tlswarm.agents.ctmdp import dice
from tlswarm.agents.ctmdp.dice_layout import LAYOUT, SPEC_3_1, check_world, scenario_toml
from tlswarm.agents.minds import dice as dr
from tlswarm.agents.scenario import load_scenario, parse_scenario
from tlswarm.coordinator.harness import run
from tlswarm.core.scenario import ScenarioError
from tlswarm.wire.messages import Door, Obs

ROOT = Path(__file__).resolve().parents[3]
EXAMPLE = ROOT / "examples" / "dice" / "dice.toml"


@pytest.fixture(scope="module")
def scenario():
    return load_scenario(EXAMPLE)


@pytest.fixture(scope="module")
def mind(scenario):
    return dr.DiceMind.build(scenario, 0)


def test_the_example_is_the_generated_scenario():
    text = scenario_toml(doors=dice.REDUCED_DOORS, formula=SPEC_3_1, seed=4, max_ticks=40)
    assert EXAMPLE.read_text(encoding="utf-8") == text


def test_the_layout_is_the_dice_graph():
    cells = LAYOUT.cells
    assert set(cells) == set(dice.REGIONS)
    assert len(dice.CORRIDORS) == 17 and len(dice.INTERSECTIONS) == 10
    edges = set()
    for (r, c), a in LAYOUT.region_of.items():
        for n in ((r + 1, c), (r, c + 1)):
            b = LAYOUT.region_of.get(n)
            if b is not None and b != a:
                edges.add(frozenset((a, b)))
    graph = {frozenset((c, i)) for c, ends in dice.CORRIDORS.items() for i in ends}
    assert edges == graph
    for name, ends in dice.CORRIDORS.items():
        assert len(cells[name]) == (6 if len(ends) == 2 else 3)
    for i in dice.INTERSECTIONS:
        assert len(cells[i]) == 1 + len(dice.neighbours(i))
    # the map text is these cells
    free = {
        (r, c)
        for r, line in enumerate(LAYOUT.text.splitlines())
        for c, ch in enumerate(line)
        if ch != "#"
    }
    assert free == set(LAYOUT.region_of)


def test_crossing_times_match_the_rates_ratio():
    # intersection: 3 moves whatever the way out (a U-turn too); corridor: 6; room: 5 (in, back)
    for i in dice.INTERSECTIONS:
        for x in dice.neighbours(i):
            # entering from x: the arm cell next to x's last cell
            for y in dice.neighbours(i):
                arm = next(a for a in LAYOUT.cells[i][1:] if _adjacent(a, LAYOUT.cells[x]))
                assert drive_moves(arm, i, y) == 3, (i, x, y)
    for c, ends in dice.CORRIDORS.items():
        first = LAYOUT.cells[c][0]
        if len(ends) == 2:
            assert drive_moves(first, c, ends[1]) == 6
        else:
            assert drive_moves(first, c, ends[0]) == 5


def drive_moves(cell, region, target) -> int:
    """Moves of go_target from ``cell`` (just entered ``region``) until ``target`` is entered."""
    return len(dr.drive(LAYOUT, cell, region, False, target)) - 1


def _adjacent(cell, others) -> bool:
    return any(abs(cell[0] - o[0]) + abs(cell[1] - o[1]) == 1 for o in others)


def test_ctmdp_state_of_cell_and_doors(mind):
    assert mind.doors == dice.REDUCED_DOORS
    start = (14, 2)
    all_open = dr.ctmdp_state(mind, start, ())  # a door not seen counts as open
    assert all_open == mind.model.initial
    d5 = Door(cell=LAYOUT.door_cells("d5")[0], open=False)
    s = dr.ctmdp_state(mind, LAYOUT.cells["C2"][3], (d5,))
    got = dice.decode(s, mind.doors)
    assert got.region == "C2" and got.open_doors == frozenset({"d1", "d7", "d8"})


def test_choose_follows_the_piecewise_policy(mind):
    policy = mind.plan.policy
    assert policy.kind == "piecewise" and len(policy.actions) > 1
    rng = np.random.default_rng(0)
    for s in rng.integers(0, mind.model.n_states, 50):
        for remaining in (0.01, 1.0, 2.5, 3.0):
            want = policy.action(int(s), remaining) or mind.plan.fallback[s]
            assert dr.choose(mind, int(s), remaining) == want


def obs_at(cell, tick=0, doors=()):
    return Obs(tick=tick, robot=0, pose=(0.0, 0.0, 0.0), cell=cell, doors=doors)


def test_outcomes(mind):
    state = dr.DiceState()
    goal = LAYOUT.cells["C15"][0]
    s, cmd, _, status = dr.step(mind, state, obs_at(goal, 5), ())
    assert s.outcome == "satisfied" and cmd.done and status.verdict == "good"
    unsafe = LAYOUT.cells["C3"][2]  # C3 is U
    s, cmd, _, status = dr.step(mind, state, obs_at(unsafe, 5), ())
    assert s.outcome == "unsatisfiable" and cmd.done and "outside the safe set" in status.reason
    late = 27  # 27 ticks of 20/3 s = 3 min, the bound
    s, cmd, _, _ = dr.step(mind, state, obs_at((14, 2), late - 1), ())
    assert s.outcome == "running" and not cmd.done
    s, cmd, _, status = dr.step(mind, state, obs_at((14, 2), late), ())
    assert s.outcome == "unsatisfiable" and "bound" in status.reason
    assert math.isclose(status.probability, mind.start_value, abs_tol=1e-6)


def test_a_run_moves_only_along_the_policys_choices():
    # Independent of the mind's code path: from the log of offline runs, every change of
    # region is to an adjacent region, is the target the policy chose on the tick before, and
    # never enters a corridor whose door the robot saw closed.
    scenario = load_scenario(EXAMPLE)
    mind = dr.DiceMind.build(scenario, 0)
    outcomes = set()
    for seed in range(8):
        trace = run(scenario.with_overrides(seed=seed))
        outcomes.add(trace.outcomes[0])
        for k in range(len(trace.obs) - 1):
            if not trace.obs[k + 1]:
                break
            o, nxt = trace.obs[k][0], trace.obs[k + 1][0]
            a, b = LAYOUT.region_of[o.cell], LAYOUT.region_of[nxt.cell]
            if a == b:
                continue
            assert b in dice.neighbours(a)
            s = dr.ctmdp_state(mind, o.cell, o.doors)
            remaining = mind.plan.bound - o.tick * mind.minutes_per_tick
            assert dr.choose(mind, s, remaining) == f"go_{b}"
            closed = {d.cell for d in o.doors if not d.open}
            door = next((n for n, (c, _, _) in dice.DOORS.items() if c == b), None)
            if door is not None and door in mind.doors:
                assert LAYOUT.door_cells(door)[0] not in closed
        final = trace.statuses[-1][0]
        region = LAYOUT.region_of[trace.obs[-1][0].cell] if trace.obs[-1] else None
        if trace.outcomes[0] == "satisfied":
            assert region in ("C14", "C15")
    assert outcomes == {"satisfied", "unsatisfiable"}, outcomes
    assert final.outcome in ("satisfied", "unsatisfiable")


def test_scenarios_that_are_not_the_dice_world_are_refused():
    good = scenario_toml(doors=("d1",), formula=SPEC_3_1, seed=0, max_ticks=5)
    parse_scenario(good)
    with pytest.raises(ScenarioError, match=r"\[dice\].*rates"):
        parse_scenario(good.replace("open_rate = 0.6", "open_rate = 0.7"))
    with pytest.raises(ScenarioError, match=r"\[dice\].*guards corridor C2"):
        parse_scenario(good.replace("cells = [[5, 13], ", "cells = ["))
    with pytest.raises(ScenarioError, match=r"\[dice\].*not the DICE layout"):
        parse_scenario(good.replace("##.#####", "##..####", 1))
    with pytest.raises(ScenarioError, match=r"\[dice\] formula.*bad CSL"):
        parse_scenario(good.replace("U<=3", "U<="))
    assert check_world(LAYOUT.region_of, {"d9": ((0, 0),)}).startswith("door 'd9'")


def test_a_long_run_spec_keeps_running(scenario):
    text = scenario_toml(
        doors=dice.REDUCED_DOORS, formula='Smax=? [ "S" | ("R" & "E") ]', seed=1, max_ticks=30
    )
    s = parse_scenario(text)
    mind = dr.DiceMind.build(s, 0)
    assert mind.plan.target is not None and math.isinf(mind.plan.bound)
    trace = run(s)
    assert trace.ticks == 30 and trace.outcomes[0] == "running"
    assert all(not c.done for row in trace.cmds for c in row)
