"""Robots getting past each other (issue 14): hand-made corridors and doorways, real pymunk.

Each scenario in tests/data/traffic/ is one of the situations a swarm meets in a building with
one-cell corridors: head-on with a side pocket, head-on with a loop around, robots crossing one
doorway from both rooms, a line of robots passing another in a corridor with pockets. Every
robot's task is satisfied by the robot alone in well under the bound used here; the runs go
through the in-process lockstep (the same minds, world and message order as the processes), and
one runs as real processes through `tlswarm run` and is replayed.
"""

from __future__ import annotations

import json
from functools import partial
from pathlib import Path

import pytest

from tests import cli
from tlswarm.agents.scenario import load_scenario, parse_scenario
from tlswarm.coordinator.harness import Trace, run
from tlswarm.coordinator.swarmgen import size_for, swarm_scenario

TRAFFIC = Path(__file__).resolve().parents[1] / "data" / "traffic"

tlswarm = partial(cli.tlswarm, timeout=180)

# scenario -> ticks within which every robot must be satisfied (about three times what the
# rule takes today; each robot alone needs at most 19 moves).
BOUNDS = {
    "headon": 60,  # two robots head-on in a one-cell corridor with one side pocket
    "loop": 50,  # the same with no pocket but a loop around
    "door4": 60,  # four robots crossing one doorway, two from each room
    "door8": 110,  # eight robots crossing one doorway, four from each room
    "lines": 160,  # three robots passing three in a corridor with pockets
}


def _moves_into_contact(trace: Trace) -> list[tuple[int, int, int]]:
    """(tick, robot, other) where both bodies were commanded to move at the tick and touch
    after it."""
    bad = []
    for k, cmds in enumerate(trace.cmds[: len(trace.obs) - 1]):
        moving = {c.robot for c in cmds if c.action in ("N", "S", "E", "W")}
        for o in trace.obs[k + 1]:
            bad += [
                (k, o.robot, s.robot)
                for s in o.robots
                if s.contact and {o.robot, s.robot} <= moving
            ]
    return bad


@pytest.mark.parametrize("name", sorted(BOUNDS))
def test_every_robot_gets_through(name: str) -> None:
    scenario = load_scenario(TRAFFIC / f"{name}.toml")
    trace = run(scenario, max_ticks=BOUNDS[name])
    assert set(trace.outcomes.values()) == {"satisfied"}, (trace.ticks, trace.reasons)
    assert _moves_into_contact(trace) == []


def test_robots_in_each_others_way_say_so_in_their_status() -> None:
    trace = run(load_scenario(TRAFFIC / "headon.toml"), max_ticks=BOUNDS["headon"])
    reasons = {s.reason for tick in trace.statuses for s in tick}
    assert any(r.startswith("traffic: giving way to robot ") for r in reasons)
    # The announcements the rule acts on are in the shares: the next cells and a priority.
    shares = [s for tick in trace.shares for s in tick]
    assert all(s.intent and s.intent[0] is not None for s in shares)
    assert any(s.yields is not None for s in shares)


def test_a_real_run_through_a_doorway_is_satisfied_and_replays_identically(tmp_path: Path) -> None:
    scenario = TRAFFIC / "door4.toml"
    done = tlswarm("run", str(scenario), "--out", str(tmp_path))
    assert done.returncode == 0, done.stderr
    (log,) = tmp_path.glob("*.mcap")
    info = tlswarm("info", str(log), "--json")
    assert info.returncode == 0, info.stderr
    summary = json.loads(info.stdout)
    assert {r["outcome"] for r in summary["robots"]} == {"satisfied"}
    replay = tlswarm("replay", str(log))
    assert replay.returncode == 0, replay.stdout + replay.stderr
    robot = tlswarm("replay", str(log), "--robot", "2")
    assert robot.returncode == 0, robot.stdout + robot.stderr


# Generated buildings (coordinator/swarmgen.py: rooms joined by one-cell doors, each robot its
# own random satisfiable task, ~40 free cells per robot). Seeds drawn once at random from
# 1..1000 and fixed; the benchmark (benchmarks/bench_swarm.py) runs many more.
GENERATED = (
    [
        (8, s)
        for s in (
            75,
            110,
            253,
            262,
            278,
            299,
            311,
            461,
            478,
            540,
            631,
            668,
            675,
            701,
            720,
            752,
            753,
            774,
            894,
            963,
        )
    ]
    + [(16, s) for s in (122, 229, 270, 324, 404, 407, 797, 892, 924, 931)]
    + [(32, s) for s in (267, 367, 370, 824, 828)]
)


@pytest.mark.parametrize(("robots", "seed"), GENERATED, ids=[f"{n}-{s}" for n, s in GENERATED])
def test_generated_buildings_are_crossed_without_jams_or_contact(robots: int, seed: int) -> None:
    rows, cols = size_for(robots)
    scenario = parse_scenario(swarm_scenario(rows=rows, cols=cols, robots=robots, seed=seed))
    trace = run(scenario)
    assert trace.jam is None, trace.jam
    assert set(trace.outcomes.values()) == {"satisfied"}, trace.reasons
    assert _moves_into_contact(trace) == []
