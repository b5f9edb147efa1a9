"""Team robots in process (agents/minds/team.py + the pymunk world): protocol, gating, failures."""

from __future__ import annotations

from pathlib import Path

import pytest

from tlswarm.agents.logic.traces import DistributedAlphabet
from tlswarm.agents.logic.translate import to_dfa
from tlswarm.agents.minds.select import mind_for
from tlswarm.agents.minds.single import SingleMind
from tlswarm.agents.minds.team import TeamMind, team_distribution
from tlswarm.agents.scenario import load_scenario, parse_scenario
from tlswarm.coordinator.harness import Trace, run
from tlswarm.wire.codec import encode

ROOT = Path(__file__).resolve().parents[3]

TINY = '''
[run]
name = "tiny"
seed = 1
max_ticks = 300

[world]
map = """
###########
#a.......j#
#.........#
#b........#
###########
"""
known = "start"

[labels]
a = "alpha"
b = "beta"
j = "joint"

[sensing]
range = 2

[task]
formula = "F (alpha & F joint) & F (beta & F joint)"

[[robot]]
start = [2, 1]
services = ["alpha", "joint"]
comm_range = {range0}

[[robot]]
start = [2, 8]
services = ["beta", "joint"]
comm_range = {range1}
'''


def tiny(range0: float = 3, range1: float = 3, **extra) -> object:
    return parse_scenario(TINY.format(range0=range0, range1=range1), source="tiny.toml")


@pytest.fixture(scope="module")
def tiny_run() -> Trace:
    return run(tiny())


@pytest.fixture(scope="module")
def team4_run() -> tuple[object, Trace]:
    scenario = load_scenario(ROOT / "examples" / "team4.toml")
    return scenario, run(scenario)


def team_record(share) -> dict:
    (record,) = [p for p in share.proposals if p["kind"] == "team"]
    return record


def accepted_by_global_task(formula: str, word) -> bool:
    """Independent oracle: the DFA of good prefixes over 2^AP read on singleton letters."""
    return to_dfa(formula).accepts([(e,) for e in word])


def test_tiny_team_satisfies_the_global_task(tiny_run: Trace) -> None:
    assert tiny_run.outcomes == {0: "satisfied", 1: "satisfied"}
    word = tiny_run.word()
    assert accepted_by_global_task("F (alpha & F joint) & F (beta & F joint)", word)
    assert word.count("joint") >= 1
    assert tiny_run.ticks < 300


def test_team4_example_satisfies_the_global_task_and_each_local_word(team4_run) -> None:
    scenario, trace = team4_run
    assert set(trace.outcomes.values()) == {"satisfied"}
    word = trace.word()
    assert accepted_by_global_task(scenario.team_task, word)
    distribution = team_distribution(scenario)
    alphabet = DistributedAlphabet(
        agents={f"r{i}": scenario.robots[i].services for i in scenario.team()}
    )
    final = {s.robot: s for s in trace.shares[-1]}
    for i in scenario.team():
        local = alphabet.project_word(word, f"r{i}")
        assert distribution.local[f"r{i}"].accepts(local)
        assert final[i].served == local  # the robot's own word is its projection


def test_joint_service_happens_only_with_every_owner_present(team4_run) -> None:
    scenario, trace = team4_run
    owners = scenario.owners()
    joint = [s for s in trace.served if len(owners[s.event]) > 1]
    assert joint, "team4 has joint requests"
    for s in trace.served:
        assert s.robots == owners[s.event]
        k = s.tick - 1  # the tick whose commands served it
        cells = {o.robot: o.cell for o in trace.obs[k]}
        cmds = {c.robot: c for c in trace.cmds[k]}
        for i in s.robots:
            assert cells[i] == s.cell
            assert cmds[i].action == "serve" and s.event in cmds[i].serve
    # The converse: a tick where some but not all owners asked for a joint event served nothing.
    for k, cmds in enumerate(trace.cmds):
        for event, team in owners.items():
            asking = {c.robot for c in cmds if c.action == "serve" and event in c.serve}
            if asking and asking != set(team):
                assert not any(s.tick == k + 1 and s.event == event for s in trace.served)


def test_handshake_propose_accept_agree_between_robots_in_range(tiny_run: Trace) -> None:
    shares = [{s.robot: s for s in tick} for tick in tiny_run.shares]
    k = next(
        t
        for t, by in enumerate(shares)
        if any(p["kind"] == "propose" and p["phase"] == "proposed" for p in by[0].proposals)
    )
    (proposal,) = [p for p in shares[k][0].proposals if p["kind"] == "propose"]
    assert proposal["members"] == [0, 1] and proposal["event"] == "joint"
    accepts = [p for p in shares[k + 1][1].proposals if p["kind"] == "accept"]
    assert [a["id"] for a in accepts] == [proposal["id"]]
    confirmed = [p for p in shares[k + 2][0].proposals if p["kind"] == "propose"]
    assert confirmed[0]["phase"] == "agreed"
    for t in (k, k + 1, k + 2, k + 3):  # everyone stood in range through the handshake
        near = {o.robot: o.neighbours for o in tiny_run.obs[t]}
        assert 1 in near[0] and 0 in near[1]
    # Then both went to the agreed cell and served there.
    served = [s for s in tiny_run.served if s.event == "joint" and s.tick > k]
    assert served and served[0].cell == tuple(proposal["cell"])


def check_range_gating(trace: Trace) -> None:
    """What the log shows: every share a robot used came from a listed neighbour, and every
    cell it tells was sensed by itself or told by a robot it heard."""
    learnt: dict[int, set] = {}
    for k, tick_obs in enumerate(trace.obs):
        if k >= len(trace.shares):
            break
        previous = {s.robot: s for s in trace.shares[k - 1]} if k else {}
        for o, share in zip(tick_obs, trace.shares[k], strict=True):
            assert o.robot == share.robot
            heard = team_record(share)["heard"]
            assert set(heard) <= set(o.neighbours), (k, o.robot, heard, o.neighbours)
            mine = learnt.setdefault(o.robot, set())
            mine.update(tuple(r.cell) for r in o.readings)
            for j in heard:
                mine.update(tuple(r.cell) for r in previous[j].cells)
            told = {tuple(r.cell) for r in share.cells}
            assert told <= mine, (k, o.robot, sorted(told - mine)[:3])


def test_range_gating_in_the_trace(team4_run, tiny_run: Trace) -> None:
    check_range_gating(team4_run[1])
    check_range_gating(tiny_run)


def test_robots_never_in_range_learn_nothing_from_each_other() -> None:
    # Range 0 and start cells far apart: the robots meet only if they share a cell.
    text = TINY.format(range0=0, range1=0).replace(
        "F (alpha & F joint) & F (beta & F joint)", "F alpha & F beta"
    )
    text = text.replace('["alpha", "joint"]', '["alpha"]').replace(
        '["beta", "joint"]', '["beta", "joint"]'
    )
    scenario = parse_scenario(text, source="apart.toml")
    trace = run(scenario, max_ticks=60)
    check_range_gating(trace)
    for k, tick_obs in enumerate(trace.obs[: len(trace.shares)]):
        for o, share in zip(tick_obs, trace.shares[k], strict=True):
            if not o.neighbours:
                assert team_record(share)["heard"] == []


def test_a_partner_failure_makes_the_dependent_robot_unsatisfiable_with_the_reason() -> None:
    trace = run(tiny(), fail={3: [1]})
    assert trace.outcomes[1] == "failed"
    assert trace.outcomes[0] == "unsatisfiable"
    assert "robot 1 failed" in trace.reasons[0] and "joint" in trace.reasons[0]
    assert trace.cmds[-1][0].done  # the run ended because every live robot was done
    assert trace.ticks < 40


def test_a_request_type_missing_from_the_world_is_unsatisfiable_after_exploring() -> None:
    text = TINY.format(range0=3, range1=3).replace('j = "joint"', 'j = "joint"\nc = "camera"')
    text = text.replace(
        "F (alpha & F joint) & F (beta & F joint)", "F alpha & F camera & F beta"
    ).replace('["alpha", "joint"]', '["alpha", "camera", "joint"]')
    trace = run(parse_scenario(text, source="nocamera.toml"))
    assert trace.outcomes[0] == "unsatisfiable"
    assert "camera" in trace.reasons[0]
    assert trace.outcomes[1] == "satisfied"
    assert trace.ticks < 300


def test_runs_are_deterministic() -> None:
    a, b = run(tiny()), run(tiny())
    for name in ("obs", "cmds", "shares", "statuses"):
        left = [encode(m) for tick in getattr(a, name) for m in tick]
        right = [encode(m) for tick in getattr(b, name) for m in tick]
        assert left == right, name


def test_mind_for_picks_the_team_mind_only_without_an_own_task() -> None:
    text = TINY.format(range0=3, range1=3).replace(
        'services = ["beta", "joint"]', 'services = ["beta", "joint"]\ntask = "F beta"'
    )
    text = text.replace('["alpha", "joint"]', '["alpha", "joint", "beta"]')
    scenario = parse_scenario(text, source="mixed.toml")
    assert scenario.team() == (0,)
    assert isinstance(mind_for(scenario, 0).inner, TeamMind)
    assert isinstance(mind_for(scenario, 1).inner, SingleMind)
    assert [mind_for(scenario, i).kind for i in (0, 1)] == ["team", "single"]


def test_local_dfa_distances_avoid_excluded_events() -> None:
    m = TeamMind.build(tiny(), 0)
    q0 = m.dfa.initial
    assert m.dist(0, frozenset())[q0] == 2  # alpha then joint
    assert m.dist(0, frozenset({"joint"}))[q0] == float("inf")


def test_team16_example_satisfies_the_global_task() -> None:
    scenario = load_scenario(ROOT / "examples" / "team16.toml")
    trace = run(scenario)
    assert set(trace.outcomes.values()) == {"satisfied"}
    assert accepted_by_global_task(scenario.team_task, trace.word())
    assert all(s.robots == scenario.owners()[s.event] for s in trace.served)
    check_range_gating(trace)
