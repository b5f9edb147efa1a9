"""The DICE robot executes every phase of a nested task: outer goal, then the inner policy."""

from __future__ import annotations

import json
import re
from functools import partial
from pathlib import Path

import pytest

from tests import cli
from tlswarm.agents.ctmdp import dice
from tlswarm.agents.ctmdp.dice_layout import LAYOUT, NESTED_SPEC, nested_toml
from tlswarm.agents.minds import dice as dr
from tlswarm.agents.scenario import load_scenario
from tlswarm.coordinator.harness import run
from tlswarm.logs.reader import open_log
from tlswarm.wire.messages import Obs

ROOT = Path(__file__).resolve().parents[3]
EXAMPLE = ROOT / "examples" / "dice" / "dice_nested.toml"
PHASE = re.compile(r"^phase (\d)/2 from tick (\d+): (\w+): (\w+), ([0-9.]+) min left$")


@pytest.fixture(scope="module")
def scenario():
    return load_scenario(EXAMPLE)


@pytest.fixture(scope="module")
def trace(scenario):
    return run(scenario)


def test_the_example_is_the_generated_scenario(scenario):
    assert EXAMPLE.read_text(encoding="utf-8") == nested_toml()
    assert scenario.dice.formula == NESTED_SPEC


def test_the_robot_runs_both_phases_with_the_clock_reset(scenario, trace):
    mind = dr.DiceMind.build(scenario, 0)
    plan = mind.plan
    assert len(plan.phases) == 2
    statuses = [s for per_tick in trace.statuses for s in per_tick]
    running = [PHASE.match(s.reason) for s in statuses[:-1]]
    assert all(running), [s.reason for s in statuses[:-1]]
    phase = [int(m.group(1)) for m in running]
    assert phase[0] == 1 and phase[-1] == 2 and phase == sorted(phase)
    k = phase.index(2)  # the tick the outer goal was entered: the inner clock starts there
    entered = statuses[k]
    assert int(running[k].group(2)) == entered.tick
    assert all(int(m.group(2)) == entered.tick for m in running[k:])
    assert plan.phases[0].goal[entered.dfa_state]  # DB, where the inner operator holds
    assert dice.decode(entered.dfa_state, mind.doors).region == "C15"
    period = mind.minutes_per_tick
    for s, m in zip(statuses[:-1], running, strict=True):
        bound = plan.phases[int(m.group(1)) - 1].bound
        start = 0 if int(m.group(1)) == 1 else entered.tick
        assert float(m.group(5)) == pytest.approx(bound - (s.tick - start) * period, abs=1e-3)
        # the action is the running phase's policy, not the outer one's
        remaining = bound - (s.tick - start) * period
        assert m.group(4) == dr.choose(mind, s.dfa_state, remaining, int(m.group(1)) - 1)
    # each phase reports its own probability of completing the rest of the task
    first, second = statuses[0].probability, entered.probability
    assert first == pytest.approx(plan.chains[0][statuses[0].dfa_state], abs=1e-6)
    assert second == pytest.approx(plan.chains[1][entered.dfa_state], abs=1e-6)
    last = statuses[-1]
    assert last.outcome == "satisfied" and last.reason.startswith("phase 2/2: goal reached")
    assert "E" in dice.REGION_LABELS[dice.decode(last.dfa_state, mind.doors).region]
    cmds = [c for per_tick in trace.cmds for c in per_tick]
    assert not any(c.done for c in cmds[:-1]) and cmds[-1].done


def test_an_inner_phase_judges_its_own_safe_set_and_bound(scenario):
    mind = dr.DiceMind.build(scenario, 0)
    two = mind.plan.phases[1]
    cell = LAYOUT.centre("I8")
    s = dice.state_index("I8", 15, 4)
    assert two.safe[s] and not two.goal[s]
    state = dr.DiceState(phase=1, phase_tick=10, phase_value=0.5)
    # 2 min after the phase began (not after the start): the inner bound has passed
    ticks = round(two.bound / mind.minutes_per_tick)

    def obs(tick, at):
        return Obs(tick=tick, robot=0, pose=(0.0, 0.0, 0.0), cell=at)

    state2, cmd, _, status = dr.step(mind, state, obs(10 + ticks - 1, cell), ())
    assert state2.outcome == "running" and not cmd.done
    state3, cmd, _, status = dr.step(mind, state, obs(10 + ticks, cell), ())
    assert state3.outcome == "unsatisfiable" and cmd.done
    assert status.reason == "phase 2/2: the bound 2 min passed"
    # the unsafe set of the inner phase: U regions (C11 is U)
    u = LAYOUT.cells["C11"][0]
    state4, cmd, _, status = dr.step(mind, state, obs(11, u), ())
    assert state4.outcome == "unsatisfiable" and "outside the safe set" in status.reason


tlswarm = partial(cli.tlswarm, timeout=120)


def test_tlswarm_run_completes_both_phases(tmp_path):
    log_path = tmp_path / "nested.mcap"
    result = tlswarm("run", str(EXAMPLE), "--log", str(log_path), "--json", "--quiet")
    assert result.returncode == 0, result.stderr
    assert "Traceback" not in result.stderr
    summary = json.loads(result.stdout)
    assert summary["outcome"] == "satisfied"
    assert summary["robots"][0]["reason"].startswith("phase 2/2: goal reached")
    log = open_log(log_path)
    reasons = [m.message["reason"] for m in log.messages(log.topics("status"), decode="dict")]
    assert any(r.startswith("phase 1/2") for r in reasons)
    assert any(r.startswith("phase 2/2 from tick") for r in reasons)
