"""Per-robot replay on real logs: identical, made to fail on purpose, and on a crash-cut log."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import psutil
import pytest

from tests.logs.test_replay import DATA, ROOT, one_line_error, rewrite, shared_three, tlswarm
from tlswarm.agents.minds.base import Mind
from tlswarm.logs.reader import RunLog, open_log
from tlswarm.logs.robot_replay import REFERENCE, TRANSPOSED, Planner, _t_state, replay_robot
from tlswarm.wire import keys
from tlswarm.wire.messages import Event


@dataclass(frozen=True)
class Deaf:
    """A mind that hears nothing: the inner mind stepped with an empty inbox."""

    kind: ClassVar[str] = "single"
    transposable: ClassVar[bool] = False
    inner: Mind[Any]

    @property
    def robot(self) -> int:
        return self.inner.robot

    def initial(self) -> Any:
        return self.inner.initial()

    def step(self, state, obs, inbox):
        return self.inner.step(state, obs, ())


@pytest.fixture(scope="module")
def three(tmp_path_factory) -> RunLog:
    return shared_three(tmp_path_factory)


def test_every_robot_replays_identically(three):
    for robot in three.robots:
        result = replay_robot(three, robot)
        assert result.identical, result.describe()
        answered = [m for m in three.messages(three.topics("cmd", robot))]
        assert result.steps == len(answered) and result.messages == 3 * len(answered)
        assert result.describe() == (
            f"robot {robot}: identical ({3 * len(answered)} messages, {len(answered)} ticks)"
        )


def test_the_command_line(three):
    result = tlswarm("replay", str(three.path), "--robot", "1", "--json")
    assert result.returncode == 0, result.stderr
    data = json.loads(result.stdout)
    assert data["identical"] is True and data["robot"] == 1 and data["planner"] == REFERENCE.name


def test_another_tie_break_is_detected(three):
    # Same rules, other tie-breaking: (col, row) for frontier cells and W, E, N, S in the search.
    results = [replay_robot(three, robot, planner=TRANSPOSED) for robot in three.robots]
    diverged = [r for r in results if not r.identical]
    assert diverged, [r.describe() for r in results]
    for r in diverged:
        d = r.divergence
        # The share carries the plan's next cells (the traffic rule's intent) since issue 14.
        assert d.channel in (f"robot/{r.robot}/{c}" for c in ("status", "cmd", "share"))
        assert d.field in ("plan", "frontier", "action", "intent") or d.field.startswith(
            ("plan[", "frontier[", "intent[")
        )
        assert r.describe().startswith(f"robot {r.robot}: tick {d.tick}, channel {d.channel}")


def test_transposing_twice_gives_the_same_knowledge(three):
    from tlswarm.agents.minds.single import SingleMind
    from tlswarm.agents.scenario import parse_scenario

    scenario = parse_scenario(three.scenario)
    state = SingleMind.build(scenario, 0).initial()
    back = _t_state(_t_state(state))
    for name in ("known", "free", "labels"):
        assert (getattr(back.knowledge, name) == getattr(state.knowledge, name)).all()


def test_a_changed_task_is_detected(three):
    # Robot 1's task is F (beta & F alpha); with F alpha it heads elsewhere from the start.
    result = replay_robot(three, 1, task="F alpha")
    assert not result.identical
    assert result.divergence.channel in ("robot/1/status", "robot/1/cmd", "robot/1/share")
    assert replay_robot(three, 1, task="F (beta & F alpha)").identical


def test_the_inbox_is_what_the_robot_heard(three):
    # Without its neighbours' shares a robot that heard any knows less, and plans otherwise.
    deaf = Planner(name="deaf", wrap=lambda mind: Deaf(inner=mind))
    heard = {
        m.message.robot
        for m in three.messages(three.topics("obs"))
        if m.tick > 0 and any(j != m.message.robot for j in m.message.neighbours)
    }
    assert heard, "the scenario should bring robots into range of each other"
    results = {robot: replay_robot(three, robot, planner=deaf) for robot in heard}
    assert any(not r.identical for r in results.values()), [r.describe() for r in results.values()]


def test_a_robot_that_stopped_answering_replays_up_to_its_last_answer(three, tmp_path):
    cut = 6
    own = set(three.topics(robot=2)) - set(three.topics("obs", robot=2))

    def edit(item):
        return None if item.topic in own and item.tick > cut else item.message

    failed = rewrite(
        three,
        tmp_path / "failed.mcap",
        edit,
        extra=[(keys.event_key(three.run_id), Event(tick=cut + 1, kind="robot_failed", robot=2))],
    )
    result = replay_robot(failed, 2)
    assert result.identical, result.describe()
    assert result.steps == cut + 1


def test_a_task_less_robot_id_is_a_clear_error(three):
    result = tlswarm("replay", str(three.path), "--robot", "-1")
    one_line_error(result, "replay", "no robot -1 in this log")


# --- a log cut by a crash: the recorder SIGKILLed mid-run ---------------------------------------


def _recorder_pid(coordinator: subprocess.Popen, timeout: float = 60) -> int:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for child in psutil.Process(coordinator.pid).children(recursive=True):
            try:
                if "tlswarm.logs.recorder" in child.cmdline():
                    return child.pid
            except psutil.Error:
                continue
        time.sleep(0.1)
    raise AssertionError("no recorder process")


@pytest.fixture(scope="module")
def cut_log(tmp_path_factory) -> Path:
    """A long run whose recorder is killed with SIGKILL once some ticks are on disk."""
    path = tmp_path_factory.mktemp("cut") / "cut.mcap"
    command = ["run", str(DATA / "long.toml"), "--log", str(path), "--quiet", "--max-ticks", "400"]
    coordinator = subprocess.Popen(
        [sys.executable, "-m", "tlswarm.coordinator", *command],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
    )
    try:
        recorder = _recorder_pid(coordinator)
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and (not path.exists() or path.stat().st_size < 15000):
            time.sleep(0.05)
        assert path.exists() and path.stat().st_size >= 15000, "the run did not get under way"
        os.kill(recorder, signal.SIGKILL)
        _, err = coordinator.communicate(timeout=120)
    finally:
        if coordinator.poll() is None:
            coordinator.kill()
            coordinator.wait()
    assert coordinator.returncode == 3, err  # the recorder died: a runtime failure
    assert "recorder" in err and "Traceback" not in err
    return path


def test_cut_log_info_warns_how_many_ticks_survived(cut_log):
    log = open_log(cut_log, warn=False)
    assert not log.complete and log.ticks >= 2
    result = tlswarm("info", str(cut_log), "--json")
    assert result.returncode == 0, result.stderr
    assert f"ticks 0-{log.last_tick} survived" in result.stderr
    assert json.loads(result.stdout)["complete"] is False


def test_cut_log_replays_each_robot_up_to_the_cut(cut_log):
    log = open_log(cut_log, warn=False)
    for robot in log.robots:
        result = replay_robot(log, robot)
        assert result.identical, result.describe()
        assert result.steps >= log.last_tick - 1 and "cut short" in result.note
    result = tlswarm("replay", str(cut_log), "--robot", "0")
    assert result.returncode == 0, result.stderr
    assert "log cut short" in result.stderr and f"ticks 0-{log.last_tick} survived" in result.stderr
    assert result.stdout.startswith("robot 0: identical (")


def test_cut_log_whole_replay_compares_up_to_the_cut(cut_log):
    log = open_log(cut_log, warn=False)
    result = tlswarm("replay", str(cut_log))
    assert result.returncode == 0, (result.stdout, result.stderr)
    assert result.stdout.startswith("identical (")
    assert f"up to the cut: ticks 0-{log.last_tick - 1} of a log cut short" in result.stdout


def test_cut_log_view_writes_a_recording(cut_log, tmp_path):
    pytest.importorskip("rerun")
    out = tmp_path / "cut.rrd"
    result = tlswarm("view", str(cut_log), "-o", str(out))
    assert result.returncode == 0, result.stderr
    assert "log cut short" in result.stderr
    assert out.stat().st_size > 10_000
