"""End-to-end `tlswarm run`: real processes, real Zenoh on loopback, real MCAP, real pymunk."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from functools import partial
from pathlib import Path

import psutil
import pytest

from tests import cli
from tests.coordinator.robot_procs import robot_pids
from tlswarm.logs.reader import open_log

DATA = Path(__file__).resolve().parents[1] / "data"
ROOT = Path(__file__).resolve().parents[2]


tlswarm = partial(cli.tlswarm, timeout=180)


def start(*args: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "tlswarm.coordinator", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
    )


def wait_for_ticks(log_dir: Path, minimum_bytes: int = 20000, timeout: float = 60) -> None:
    """Wait until the recorder has flushed something (the run is under way)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        logs = list(log_dir.glob("*.mcap"))
        if logs and logs[0].stat().st_size > minimum_bytes:
            return
        time.sleep(0.2)
    raise AssertionError("the run did not get under way")


def test_three_robots_end_to_end(tmp_path: Path) -> None:
    result = tlswarm("run", str(DATA / "three.toml"), "--out", str(tmp_path), "--json")
    assert result.returncode == 0, result.stderr
    assert "Traceback" not in result.stderr
    summary = json.loads(result.stdout)
    assert summary["outcome"] == "satisfied"
    assert [r["outcome"] for r in summary["robots"]] == ["satisfied"] * 3
    log = open_log(summary["log"])
    assert log.complete
    channels = {t.rsplit("/", 1)[-1] if "/robot/" in t else t.split("/")[-1] for t in log.channels}
    assert {"meta", "clock", "event", "obs", "cmd", "share", "status"} <= channels
    for i in range(3):
        for channel in ("obs", "cmd", "share", "status"):
            assert log.topics(channel, robot=i), f"robot {i} has no {channel} channel"
    # Every robot's messages came from one process of its own, distinct from the others'.
    pids_of = {}
    for i in range(3):
        pids = {p for t in log.topics(robot=i) if not t.endswith("/obs") for p in log.pids[t]}
        assert len(pids) == 1, (i, pids)
        pids_of[i] = pids.pop()
    assert len(set(pids_of.values())) == 3
    assert os.getpid() not in pids_of.values()


def test_info_on_the_log(tmp_path: Path) -> None:
    run = tlswarm("run", str(DATA / "three.toml"), "--out", str(tmp_path), "--json")
    log = json.loads(run.stdout)["log"]
    info = tlswarm("info", log, "--json")
    assert info.returncode == 0, info.stderr
    data = json.loads(info.stdout)
    assert data["ticks"] >= 1


def test_kill_9_robot_mid_run(tmp_path: Path) -> None:
    coordinator = start(
        "run", str(DATA / "long.toml"), "--out", str(tmp_path), "--json", "--max-ticks", "600"
    )
    try:
        robots = robot_pids(coordinator.pid, 3)
        wait_for_ticks(tmp_path)
        os.kill(robots[2], signal.SIGKILL)
        out, err = coordinator.communicate(timeout=180)
    finally:
        if coordinator.poll() is None:
            coordinator.kill()
            coordinator.wait()
    assert coordinator.returncode == 1, err  # robot 1 never gets through: not all satisfied
    assert "Traceback" not in err
    summary = json.loads(out)
    outcomes = {r["id"]: r["outcome"] for r in summary["robots"]}
    assert outcomes[2] == "failed"
    assert outcomes[0] == "satisfied"
    log = open_log(summary["log"])
    events = [m.message for m in log.messages(log.topics("event"))]
    assert any(e.kind == "robot_failed" and e.robot == 2 for e in events)
    assert any(e.kind == "end" for e in events)


def test_sigint_stops_every_child_within_5_s(tmp_path: Path) -> None:
    coordinator = start("run", str(DATA / "long.toml"), "--out", str(tmp_path))
    try:
        robot_pids(coordinator.pid, 3)
        wait_for_ticks(tmp_path)
        children = psutil.Process(coordinator.pid).children(recursive=True)
        assert children
        coordinator.send_signal(signal.SIGINT)
        t0 = time.monotonic()
        _, err = coordinator.communicate(timeout=30)
        _gone, alive = psutil.wait_procs(children, timeout=max(0.1, 5 - (time.monotonic() - t0)))
        assert not alive, f"children still alive 5 s after SIGINT: {alive}"
    finally:
        if coordinator.poll() is None:
            coordinator.kill()
            coordinator.wait()
    assert "Traceback" not in err
    log = open_log(next(tmp_path.glob("*.mcap")))
    assert log.ticks > 0


@pytest.mark.parametrize(
    ("edit", "expected"),
    [
        (("seed = 5", "seed = 5\nspeed = 1"), "[run] speed: unknown key"),
        (("seed = 5", 'seed = "five"'), "[run] seed: expected int"),
        (("start = [3, 1]", "start = [0, 0]"), "is a wall"),
        (('task = "F alpha"', 'task = "F alpha &"'), "bad formula"),
    ],
)
def test_bad_scenarios_exit_2(tmp_path: Path, edit: tuple[str, str], expected: str) -> None:
    text = (DATA / "three.toml").read_text().replace(*edit)
    path = tmp_path / "bad.toml"
    path.write_text(text)
    result = tlswarm("run", str(path), "--out", str(tmp_path))
    assert result.returncode == 2
    assert expected in result.stderr
    assert "Traceback" not in result.stderr
    assert not list(tmp_path.glob("*.mcap"))  # nothing started


def test_port_in_use_is_a_clear_error(tmp_path: Path) -> None:
    import socket

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        sock.listen()
        port = sock.getsockname()[1]
        result = tlswarm(
            "run", str(DATA / "three.toml"), "--out", str(tmp_path), "--port", str(port), timeout=60
        )
    assert result.returncode == 3
    assert "already in use" in result.stderr
    assert "Traceback" not in result.stderr


def test_sim_death_ends_the_run_with_exit_3(tmp_path: Path) -> None:
    coordinator = start("run", str(DATA / "long.toml"), "--out", str(tmp_path))
    try:
        robot_pids(coordinator.pid, 3)
        wait_for_ticks(tmp_path)
        sims = [
            c
            for c in psutil.Process(coordinator.pid).children(recursive=True)
            if "tlswarm.sim" in c.cmdline() and "-m" in c.cmdline()
        ]
        assert len(sims) == 1
        sims[0].kill()
        _, err = coordinator.communicate(timeout=60)
    finally:
        if coordinator.poll() is None:
            coordinator.kill()
            coordinator.wait()
    assert coordinator.returncode == 3
    assert "the sim process died" in err
    assert "Traceback" not in err
    log = open_log(next(tmp_path.glob("*.mcap")))
    assert log.ticks > 0
