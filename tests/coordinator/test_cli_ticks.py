"""One run, one tick count: `run --json`, `info`, `replay` and `replay --robot` agree (README)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def tlswarm_cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "tlswarm", *args],
        capture_output=True,
        text=True,
        timeout=240,
        cwd=ROOT,
    )


@pytest.mark.parametrize(("scenario", "max_ticks"), [("explore.toml", 40), ("swarm.toml", 25)])
def test_every_command_reports_the_same_ticks(
    tmp_path: Path, scenario: str, max_ticks: int
) -> None:
    log = tmp_path / "run.mcap"
    ran = tlswarm_cli(
        "run",
        str(ROOT / "examples" / scenario),
        "--log",
        str(log),
        "--quiet",
        "--json",
        "--max-ticks",
        str(max_ticks),
    )
    assert ran.returncode in (0, 1), ran.stderr
    summary = json.loads(ran.stdout)
    # Cut at max_ticks: the sim stepped ticks 0..K-1 and ended the run at tick K = max_ticks.
    assert summary["ticks"] == max_ticks

    info = json.loads(tlswarm_cli("info", str(log), "--json").stdout)
    assert info["ticks"] == max_ticks and info["end"]["tick"] == max_ticks
    for robot in info["robots"]:
        # still running at the end: it ran every tick
        assert robot["outcome"] != "running" or robot["ticks"] == max_ticks

    whole = tlswarm_cli("replay", str(log), "--json")
    assert whole.returncode == 0, whole.stdout + whole.stderr
    assert json.loads(whole.stdout)["ticks"] == max_ticks
    text = tlswarm_cli("replay", str(log))
    assert f", {max_ticks} ticks" in text.stdout

    one = tlswarm_cli("replay", str(log), "--robot", "0", "--json")
    assert one.returncode == 0, one.stdout + one.stderr
    data = json.loads(one.stdout)
    assert data["ticks"] == max_ticks and "steps" not in data
    assert f"{max_ticks} ticks" in tlswarm_cli("replay", str(log), "--robot", "0").stdout
