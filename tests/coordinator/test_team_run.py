"""Team runs end to end: real processes, Zenoh on loopback, MCAP logs, the pymunk world."""

from __future__ import annotations

import json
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

ROOT = Path(__file__).resolve().parents[2]
TEAM4 = ROOT / "examples" / "team4.toml"


tlswarm = partial(cli.tlswarm, timeout=180)


def scenario(tmp_path: Path, formula: str, services: tuple[list, list], extra: str = "") -> Path:
    text = f'''[run]
name = "pair"
max_ticks = 200

[world]
map = """
#######
#a...b#
#######
"""

[labels]
a = "alpha"
b = "beta"
{extra}
[task]
formula = "{formula}"

[[robot]]
start = [1, 2]
services = {json.dumps(services[0])}

[[robot]]
start = [1, 4]
services = {json.dumps(services[1])}
'''
    path = tmp_path / "pair.toml"
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def team4_log(tmp_path_factory) -> tuple[dict, Path]:
    out = tmp_path_factory.mktemp("team4")
    started = time.monotonic()
    result = tlswarm("run", str(TEAM4), "--out", str(out), "--json", "--quiet")
    wall = time.monotonic() - started
    assert result.returncode == 0, result.stderr
    assert "Traceback" not in result.stderr
    assert wall < 60, f"team4 took {wall:.1f} s"
    summary = json.loads(result.stdout)
    return summary, Path(summary["log"])


def test_team4_runs_to_satisfaction_and_check_says_good(team4_log) -> None:
    summary, log = team4_log
    assert summary["outcome"] == "satisfied"
    assert [r["outcome"] for r in summary["robots"]] == ["satisfied"] * 4
    checked = tlswarm("check", str(log), "--json")
    assert checked.returncode == 0, checked.stderr
    result = json.loads(checked.stdout)
    assert result["verdict"] == "good"
    assert result["order_independent"] is True
    events = [row["event"] for row in result["trace"]]
    assert {"lift", "weld", "survey"} <= set(events)


def test_team4_log_shows_range_gating(team4_log) -> None:
    _, path = team4_log
    log = open_log(path)
    neighbours: dict[tuple[int, int], set[int]] = {}
    heard: dict[tuple[int, int], list[int]] = {}
    for item in log.messages(decode="dict"):
        data = item.message
        if item.topic.endswith("/obs"):
            neighbours[(data["tick"], data["robot"])] = set(data["neighbours"])
        elif item.topic.endswith("/share"):
            (team,) = [p for p in data["proposals"] if p["kind"] == "team"]
            heard[(data["tick"], data["robot"])] = team["heard"]
    assert heard
    assert any(h for h in heard.values()), "robots did hear each other"
    for key, used in heard.items():
        assert set(used) <= neighbours[key], (key, used, neighbours[key])


def test_team4_replays_identically(team4_log) -> None:
    _, log = team4_log
    result = tlswarm("replay", str(log), timeout=240)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "identical" in result.stdout


@pytest.mark.parametrize(
    ("formula", "services", "expected"),
    [
        ("F (alpha & F beta)", (["alpha"], ["beta"]), ["not trace-closed", '"alpha beta"']),
        ("F alpha | F beta", (["alpha"], ["beta"]), ["not a product language", "empty word"]),
        ("F (alpha & beta)", (["alpha", "beta"], ["beta"]), ["no sequence of single"]),
    ],
)
def test_a_task_the_team_cannot_split_is_refused_before_anything_starts(
    tmp_path: Path, formula, services, expected
) -> None:
    path = scenario(tmp_path, formula, services)
    out = tmp_path / "runs"
    started = time.monotonic()
    result = tlswarm("run", str(path), "--out", str(out))
    assert result.returncode == 2, result.stderr
    assert "Traceback" not in result.stderr
    assert result.stderr.count("\n") == 1
    assert "[task] formula" in result.stderr and "pair.toml:" in result.stderr
    for text in expected:
        assert text in result.stderr
    assert not out.exists() or not any(out.iterdir()), "no log: nothing was started"
    assert time.monotonic() - started < 30


@pytest.mark.parametrize(
    ("services", "extra", "expected"),
    [
        ((["alpha"], ["alpha"]), "", "'beta' is served by no team robot"),
        ((["alpha", "gamma"], ["beta"]), "", "unknown proposition 'gamma'"),
        ((["alpha"], ["beta"]), 'c = "camera"\n', "'camera' is served by no team robot"),
    ],
)
def test_bad_team_services_are_refused_with_the_line(
    tmp_path: Path, services, extra, expected
) -> None:
    path = scenario(tmp_path, "F alpha & F beta", services, extra)
    result = tlswarm("run", str(path), "--out", str(tmp_path / "runs"))
    assert result.returncode == 2
    assert expected in result.stderr
    assert "pair.toml:" in result.stderr and "Traceback" not in result.stderr


def test_killing_a_partner_ends_the_run_with_the_reason(tmp_path: Path) -> None:
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "tlswarm.coordinator",
            "run",
            str(TEAM4),
            "--out",
            str(tmp_path),
            "--json",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
    )
    try:
        pids = robot_pids(proc.pid, 4)
        children = [p.pid for p in psutil.Process(proc.pid).children(recursive=True)]
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:  # the run is under way once the log grows
            logs = list(tmp_path.glob("*.mcap"))
            if logs and logs[0].stat().st_size > 20000:
                break
            time.sleep(0.2)
        psutil.Process(pids[3]).send_signal(signal.SIGKILL)  # robot 3 is robot 2's weld partner
        stdout, stderr = proc.communicate(timeout=150)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 1, stderr
    assert "Traceback" not in stderr
    summary = json.loads(stdout)
    robots = {r["id"]: r for r in summary["robots"]}
    assert robots[3]["outcome"] == "failed"
    assert robots[2]["outcome"] == "unsatisfiable"
    assert "robot 3 failed" in robots[2]["reason"] and "weld" in robots[2]["reason"]
    # Not asserted: that the run ends before max_ticks. The kill lands at a wall-clock moment,
    # so at a tick that varies from run to run, and for some ticks the two robots left livelock
    # beside the failed body until max_ticks (issue 14's known leftover, docs/traffic.md); the
    # run is bounded by max_ticks either way.
    assert summary["ticks"] <= 600
    assert not [pid for pid in children if psutil.pid_exists(pid) and _alive(pid)]


def _alive(pid: int) -> bool:
    try:
        return psutil.Process(pid).status() != psutil.STATUS_ZOMBIE
    except psutil.Error:
        return False
