"""Seeded actuator variability in the pymunk world: lasting slips, speed noise, [motion] keys."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tlswarm.agents.scenario import LOGIC, parse_scenario
from tlswarm.core.grid import Grid
from tlswarm.core.scenario import ScenarioError
from tlswarm.core.scenario import parse_scenario as core_parse
from tlswarm.sim.world import RobotSetup, World, make_noise

OPEN = "\n".join(["#########"] + ["#.......#"] * 3 + ["#########"])
SCENARIO = """\
[run]
name = "m"
seed = 3
[world]
map = \"\"\"
#####
#..a#
#####
\"\"\"
[labels]
a = "goal"
[motion]
{motion}
[[robot]]
start = [1, 1]
task = "F goal"
"""


def make_world(**kw) -> World:
    return World(
        grid=Grid.parse(OPEN),
        cell_size=1.0,
        control_period=0.1,
        robots=(RobotSetup(id=0, start=(2, 1)),),
        **kw,
    )


def shuttle(world: World, n: int, seed: int) -> list[bool]:
    """Drive E/W along a row for ``n`` ticks; whether each tick's move was lost."""
    noise = make_noise(seed, [0])
    state, _ = world.reset(noise)
    lost = []
    for _ in range(n):
        before = state.robot(0).cell
        state, _ = world.step(state, {0: "E" if before[1] < 4 else "W"}, noise)
        lost.append(state.robot(0).cell == before)
        assert state.robot(0).slipping == lost[-1] or world.speed_noise > 0
    return lost


def test_defaults_draw_as_before():
    """slip_ticks 1 and speed_noise 0 give the original iid slips, tick for tick."""
    a = shuttle(make_world(slip=0.3), 400, seed=5)
    b = shuttle(make_world(slip=0.3, slip_ticks=1.0, speed_noise=0.0), 400, seed=5)
    assert a == b
    # the original rule, replayed on the motion stream: one uniform per tick < slip
    rng = make_noise(5, [0])[0].motion
    assert a == [bool(rng.random() < 0.3) for _ in range(400)]


def test_a_slip_lasts_slip_ticks_on_average():
    """Once lost, a move is lost again with probability 1 - (1 - p) / L: runs of lost
    ticks are geometric with mean L / (1 - p)."""
    p, length, n = 0.05, 8.0, 6000
    lost = shuttle(make_world(slip=p, slip_ticks=length), n, seed=2)
    runs, k = [], 0
    for x in lost:
        if x:
            k += 1
        elif k:
            runs.append(k)
            k = 0
    mean = length / (1 - p)
    # geometric runs: sd of the mean of m runs ~ mean / sqrt(m); 5 sd
    assert abs(np.mean(runs) - mean) < 5 * mean / math.sqrt(len(runs))
    # onsets: one per tick not lost with probability p
    free = n - sum(lost)
    assert abs(len(runs) - p * free) < 5 * math.sqrt(p * free)


def test_speed_noise_slows_moves_and_is_seeded():
    fast = shuttle(make_world(), 300, seed=1)
    slow = shuttle(make_world(speed_noise=0.8), 300, seed=1)
    again = shuttle(make_world(speed_noise=0.8), 300, seed=1)
    assert not any(fast)
    assert slow == again
    # a factor below 1/2 leaves the centre in its cell: P(1 + 0.8 z < 0.5) = P(z < -0.625)
    share = np.mean(slow)
    assert 0.1 < share < 0.45


@pytest.mark.parametrize(
    ("line", "key"),
    [
        ("slip_ticks = 0.5", "slip_ticks"),
        ("slip_ticks = true", "slip_ticks"),
        ("speed_noise = -1", "speed_noise"),
        ("speed_noise = 11", "speed_noise"),
        ("speed = 1", "speed"),
    ],
)
def test_bad_motion_keys_are_located(line, key):
    with pytest.raises(ScenarioError) as info:
        parse_scenario(SCENARIO.format(motion=line), "m.toml")
    message = str(info.value)
    assert "m.toml:" in message and "[motion]" in message and key in message


def test_motion_keys_load():
    # The world's side only: agents.scenario would refuse lasting slips beside the slip (the
    # noisy robot's model knows only iid slips), which is no concern of the world's.
    text = SCENARIO.format(motion="slip = 0.1\nslip_ticks = 4\nspeed_noise = 0.3")
    s = core_parse(text, LOGIC)
    assert (s.motion.slip, s.motion.slip_ticks, s.motion.speed_noise) == (0.1, 4.0, 0.3)
    world = World.from_scenario(s)
    assert (world.slip, world.slip_ticks, world.speed_noise) == (0.1, 4.0, 0.3)
