"""A real log to damage: one short `tlswarm run` of a tiny team scenario (served requests too)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from tests.fuzz.runner import REPO

SCENARIO = """
[run]
name = "fuzzbase"
seed = 4
max_ticks = 12

[world]
map = '''
#######
#a...b#
#.....#
#######
'''
known = "all"

[labels]
a = "alpha"
b = "beta"

[sensing]
range = 2

[[robot]]
start = [1, 2]
task = "F alpha"

[[robot]]
start = [2, 4]
task = "F beta"
comm_range = 4
"""


def make_log(folder: Path) -> bytes:
    """Run the scenario once (real processes) and return the bytes of its MCAP log."""
    scenario = folder / "fuzzbase.toml"
    scenario.write_text(SCENARIO, encoding="utf-8")
    log = folder / "fuzzbase.mcap"
    proc = subprocess.run(
        [sys.executable, "-m", "tlswarm", "run", str(scenario), "--log", str(log), "--quiet"],
        cwd=REPO,
        capture_output=True,
        timeout=120,
    )
    if proc.returncode not in (0, 1) or not log.exists():
        raise RuntimeError(f"the base run failed ({proc.returncode}): {proc.stderr[-500:]!r}")
    return log.read_bytes()


def golden() -> bytes:
    return (REPO / "tests" / "data" / "golden.mcap").read_bytes()
