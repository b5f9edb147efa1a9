"""A robot process imports only what its mind needs: no other mind's modules, no heavy extras.

Each case runs, in a fresh interpreter, what a robot process does before it opens its bus
session (``agents.robot.prepare``: load the scenario, build the mind, one warm-up step) and
reads ``sys.modules`` afterwards. An import put back at module level (say ``select.py``
importing every mind, or ``ctmdp/choices.py`` importing ``scipy.stats``) makes it fail.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

PROBE = """
import json, sys
from tlswarm.agents.robot import RobotConfig, prepare
prepare(RobotConfig(router="tcp/127.0.0.1:1", run_id="probe", scenario=sys.argv[1],
                    robot=int(sys.argv[2])))
print(json.dumps(sorted(sys.modules)))
"""

# Costly to import and needed by no robot of these scenarios (scipy.stats alone is ~1 s of
# CPU and ~40 MB here); the bus layers above agents never belong in a robot process.
HEAVY = (
    "scipy.stats",
    "scipy.optimize",
    "scipy.spatial",
    "scipy.special",
    "scipy.integrate",
    "scipy.interpolate",
    "networkx",
    "spot",
    "stormpy",
    "pymunk",
    "mcap",
    "rerun",
    "tlswarm.sim",
    "tlswarm.logs",
    "tlswarm.coordinator",
)
MINDS = {
    "single": "tlswarm.agents.minds.single",
    "team": "tlswarm.agents.minds.team",
    "noisy": "tlswarm.agents.minds.noisy",
    "dice": "tlswarm.agents.minds.dice",
}
SOLVERS = {"dice": "tlswarm.agents.ctmdp", "noisy": "tlswarm.agents.momdp"}

# (scenario, robot, its mind kind, the other mind modules it may import: the noisy mind is
# built on the single-robot one).
CASES = [
    ("examples/swarm.toml", 0, "single", ()),
    ("examples/team4.toml", 0, "team", ()),
    ("examples/noisy.toml", 0, "noisy", ("single",)),
    ("examples/dice/dice.toml", 0, "dice", ()),
]


def loaded(scenario: str, robot: int) -> set[str]:
    done = subprocess.run(
        [sys.executable, "-c", PROBE, str(ROOT / scenario), str(robot)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    return set(json.loads(done.stdout.strip().splitlines()[-1]))


def under(modules: set[str], package: str) -> list[str]:
    return sorted(m for m in modules if m == package or m.startswith(package + "."))


@pytest.mark.parametrize(("scenario", "robot", "kind", "shared"), CASES, ids=[c[2] for c in CASES])
def test_a_robot_imports_only_its_own_mind(
    scenario: str, robot: int, kind: str, shared: tuple[str, ...]
) -> None:
    modules = loaded(scenario, robot)
    # The probe did build this mind (a probe that imported nothing would pass the rest).
    assert MINDS[kind] in modules
    assert "tlswarm.agents.minds.steered" in modules
    heavy = [m for package in HEAVY for m in under(modules, package)]
    assert heavy == [], f"a {kind} robot imported {heavy[:8]}"
    for other, module in MINDS.items():
        if other != kind and other not in shared:
            assert module not in modules, f"a {kind} robot imported the {other} mind"
    for owner, package in SOLVERS.items():
        if owner != kind:
            found = under(modules, package)
            assert found == [], f"a {kind} robot imported {found[:4]}"


def test_a_single_robot_leaves_the_ctmdp_solvers_out() -> None:
    """The swarm's robots load scenarios through agents.scenario, whose DICE check (the
    CTMDP model, scipy.sparse at its module level) only a [dice] table needs."""
    modules = loaded("examples/swarm.toml", 0)
    assert under(modules, "tlswarm.agents.ctmdp") == []
    assert "tlswarm.agents.scenario" in modules


def test_a_swarm_robot_leaves_scipy_out() -> None:
    """Its searches are small enough for the planner's Python FIFO search: scipy (~11 MB of
    every robot's memory with scipy.sparse) stays unloaded (issue 15's memory target)."""
    modules = loaded("examples/swarm.toml", 0)
    assert under(modules, "scipy") == []
