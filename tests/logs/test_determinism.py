"""Every example scenario, run twice through the real processes, gives identical logs; and the
logged run equals the same minds stepped in one process against the world (an independent path).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from tests.logs.test_replay import ROOT, one_line_error
from tlswarm.agents.scenario import load_scenario
from tlswarm.coordinator.determinism import check_determinism
from tlswarm.coordinator.harness import run as run_team_offline
from tlswarm.logs.reader import open_log
from tlswarm.wire.codec import strip_wall
from tlswarm.wire.messages import to_dict

EXAMPLES_DIR = ROOT / "examples"
EXAMPLES = sorted(EXAMPLES_DIR.glob("*.toml"))
# The examples run for hundreds of ticks (explore ~400, swarm up to 1500). Each is run for
# at most 60 ticks, and for fewer when it has many robots (a budget of 480 robot-ticks: 30 for
# team16): two runs each through the processes plus the in-process run stay near a minute on
# two cores, and still cover exploration, sharing between robots in range and finished tasks.
MAX_TICKS = 60
ROBOT_TICKS = 480


def ticks_for(example: Path) -> int:
    return max(20, min(MAX_TICKS, ROBOT_TICKS // len(load_scenario(example).robots)))


def test_there_are_single_and_multi_robot_examples():
    sizes = {len(load_scenario(p).robots) for p in EXAMPLES}
    assert 1 in sizes and max(sizes) > 1


@pytest.mark.parametrize("example", EXAMPLES, ids=lambda p: p.stem)
def test_every_example_runs_identically_twice(example, tmp_path):
    report = check_determinism(example, max_ticks=ticks_for(example), keep=tmp_path)
    assert report.problem is None, report.problem
    assert report.identical, report.describe()
    first = open_log(tmp_path / "first.mcap")
    assert report.comparison.messages >= len(first.records) - 3 * len(first.robots)
    assert report.comparison.ticks == first.ticks
    # Independent of the bus: the same minds against the same world, in this process.
    _same_as_offline(example, first)


def _same_as_offline(example: Path, log) -> None:
    scenario = load_scenario(example).with_overrides(max_ticks=ticks_for(example))
    trace = run_team_offline(scenario)
    channels = (
        ("obs", trace.obs),
        ("cmd", trace.cmds),
        ("share", trace.shares),
        ("status", trace.statuses),
    )
    for channel, per_tick in channels:
        logged: dict[tuple[int, int], dict] = {}
        for item in log.messages(log.topics(channel), decode="dict"):
            logged[(item.tick, item.message["robot"])] = strip_wall(item.message)
        for tick, messages in enumerate(per_tick):
            for msg in messages:
                got = logged.get((tick, msg.robot))
                assert got == strip_wall(to_dict(msg)), (channel, tick, msg.robot)


def test_the_module_command_line(tmp_path):
    args = [str(EXAMPLES_DIR / "explore.toml"), "--max-ticks", "10", "--json"]
    result = subprocess.run(
        [sys.executable, "-m", "tlswarm.coordinator.determinism", *args],
        capture_output=True,
        text=True,
        timeout=240,
        cwd=ROOT,
    )
    assert result.returncode == 0, (result.stdout, result.stderr)
    data = json.loads(result.stdout)
    assert data["identical"] is True and data["max_ticks"] == 10
    # README "Ticks": cut at max_ticks 10, the run is K = 10 ticks
    assert data["comparison"]["ticks"] == 10 and data["problem"] is None


def test_bad_scenario_is_one_line_and_exit_2(tmp_path):
    result = subprocess.run(
        [sys.executable, "-m", "tlswarm.coordinator.determinism", str(tmp_path / "nope.toml")],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=ROOT,
    )
    assert result.returncode == 2 and "Traceback" not in result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("determinism: ") and "nope.toml" in lines[0]


def test_one_line_error_helper_rejects_tracebacks():
    bad = subprocess.CompletedProcess(args=[], returncode=2, stdout="", stderr="Traceback ...\n")
    with pytest.raises(AssertionError):
        one_line_error(bad, "replay", "x")
