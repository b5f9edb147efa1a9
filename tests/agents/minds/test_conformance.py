"""Every mind against the one interface (agents/minds/base.py): purity, determinism, the plan
cap, the outcome rules. Real scenarios, real pymunk runs for the inputs, real codec bytes."""

from __future__ import annotations

import ast
import builtins
import dataclasses
import hashlib
import io
import itertools
import json
import os
import random
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from tests.agents.minds.test_noisy import FALLBACK
from tests.agents.minds.test_team import TINY
from tlswarm.agents.minds.base import Mind
from tlswarm.agents.minds.common import STATUS_PLAN_CELLS
from tlswarm.agents.minds.select import MINDS, kind_for, mind_for
from tlswarm.agents.minds.steered import Steered
from tlswarm.agents.scenario import load_scenario, parse_scenario
from tlswarm.coordinator.harness import run
from tlswarm.core.scenario import Scenario
from tlswarm.wire.codec import encode
from tlswarm.wire.messages import InputObs, Obs, Reading, Share

ROOT = Path(__file__).resolve().parents[3]
MINDS_DIR = ROOT / "agents" / "minds"

# -- the scenarios -------------------------------------------------------------------------------

TEAM = TINY.format(range0=3, range1=3)
FALLBACK_MAP = """
#########
#b......#
#.#####.#
#...x...#
#########
"""[1:]
FALLBACK_KNOWN = """
#########
#b..????#
#.#####?#
#...????#
#########
"""[1:]
assert FALLBACK_MAP in FALLBACK and FALLBACK_KNOWN in FALLBACK

# A corridor 80 cells long: the way to its far end is longer than a Status may carry.
_WALL = "#" * 82
_CORRIDOR = "#a" + "." * 78 + "b#"
LONG = f'''
[run]
name = "long"
max_ticks = 4
[world]
map = """
{_WALL}
{_CORRIDOR}
{_WALL}
"""
known = "all"
[labels]
a = "alpha"
b = "beta"
{{extra}}
[[robot]]
start = [1, 80]
{{robot}}
'''
LONG_SINGLE = LONG.format(extra="", robot='task = "F alpha"')
LONG_TEAM = LONG.format(extra='[task]\nformula = "F alpha"', robot='services = ["alpha", "beta"]')
# The chapter-5 robot of test_noisy's FALLBACK below its threshold heads for the frontier; in
# this corridor the frontier is 66 moves away.
LONG_NOISY = (
    FALLBACK.replace("max_ticks = 50", "max_ticks = 5")
    .replace(FALLBACK_MAP, f"{_WALL}\n#b{'.' * 75}xv#\n{_WALL}\n")
    .replace(FALLBACK_KNOWN, f"{_WALL}\n#b{'.' * 66}{'?' * 11}#\n{_WALL}\n")
    .replace("[[1, 3], [3, 3]]", "[[1, 3], [1, 5]]")
    .replace("[[3, 4], [1, 6]]", "[[1, 77], [1, 78]]")
)


@dataclass(frozen=True)
class Case:
    """One mind kind: a small scenario to run it in, how long, and a scenario whose plan is
    longer than a Status may carry (None where the mind cannot make one)."""

    kind: str
    scenario: Callable[[], Scenario]
    ticks: int
    long: str | None


CASES = [
    Case("single", lambda: load_scenario(ROOT / "tests" / "data" / "three.toml"), 25, LONG_SINGLE),
    Case("team", lambda: parse_scenario(TEAM, source="team.toml"), 40, LONG_TEAM),
    Case("noisy", lambda: parse_scenario(FALLBACK, source="noisy.toml"), 8, LONG_NOISY),
    # DICE routes cross one region of the fixed layout (at most 13 cells): no long plan; the
    # cap is still checked on its runs and by test_every_status_goes_through_the_cap.
    Case("dice", lambda: load_scenario(ROOT / "examples" / "dice" / "dice.toml"), 20, None),
    # The synthesised strategy's map is small and known: no long plan either.
    Case("synth", lambda: load_scenario(ROOT / "examples" / "synth.toml"), 20, None),
]
IDS = [c.kind for c in CASES]

Inputs = list[tuple[Obs, tuple[Share, ...]]]


def recorded_inputs(scenario: Scenario, ticks: int) -> dict[int, Inputs]:
    """Each robot's (obs, inbox) of a harness run in the pymunk world, tick by tick: the inbox
    of tick k is the share of tick k-1 of every robot its obs lists as a neighbour."""
    trace = run(scenario, ticks)
    out: dict[int, Inputs] = {}
    for k, tick_obs in enumerate(trace.obs[: len(trace.cmds)]):
        before = {s.robot: s for s in trace.shares[k - 1]} if k else {}
        for o in tick_obs:
            inbox = tuple(before[j] for j in o.neighbours if j in before) if k else ()
            out.setdefault(o.robot, []).append((o, inbox))
    return out


def outputs(mind: Mind[Any], inputs: Inputs) -> list[bytes]:
    """The encoded cmd, share and status of every step of a fresh run of ``mind``."""
    state, out = mind.initial(), []
    for obs, inbox in inputs:
        state, cmd, share, status = mind.step(state, obs, inbox)
        out += [encode(cmd), encode(share), encode(status)]
    return out


@pytest.fixture(scope="module", params=CASES, ids=IDS)
def case(request) -> tuple[Case, Scenario, dict[int, Inputs]]:
    c: Case = request.param
    scenario = c.scenario()
    assert {kind_for(scenario, r.id) for r in scenario.robots} == {c.kind}
    return c, scenario, recorded_inputs(scenario, c.ticks)


# -- the interface -------------------------------------------------------------------------------


def test_every_mind_kind_has_a_case_and_a_class() -> None:
    assert set(MINDS) == set(IDS) == {"single", "team", "noisy", "dice", "synth"}
    for kind, cls in MINDS.items():
        assert cls.kind == kind  # type: ignore[attr-defined]


def test_the_mind_has_the_interface(case) -> None:
    c, scenario, _ = case
    for r in scenario.robots:
        mind = mind_for(scenario, r.id)
        assert mind.kind == c.kind and mind.robot == r.id
        assert isinstance(mind, Steered)  # every mind moves through the traffic rule
        assert type(mind.inner).build(scenario, r.id).kind == c.kind  # type: ignore[attr-defined]
        assert isinstance(mind.transposable, bool)
        with pytest.raises(AttributeError):  # frozen: a mind never changes
            mind.robot = 99  # type: ignore[misc]


# -- purity --------------------------------------------------------------------------------------


class Impure(AssertionError):
    """A mind's step did I/O, read the wall clock or used a global random source."""


def _refuse(name: str) -> Callable[..., Any]:
    def refused(*args: Any, **kwargs: Any) -> Any:
        raise Impure(f"step called {name}")

    return refused


@contextmanager
def pure() -> Iterator[None]:
    """Files, sockets, subprocesses, the wall clock and the global random sources refuse to
    work. ``time.perf_counter`` (a duration counter; momdp.solve times itself with it for
    its statistics) answers a frozen value instead: no output may depend on it, which
    test_determinism_under_a_frozen_counter checks."""
    mp = pytest.MonkeyPatch()
    for owner, names in [
        (builtins, ["open", "input"]),
        (io, ["open", "open_code"]),
        (os, ["open", "system", "popen", "urandom", "getrandom", "listdir", "scandir"]),
        (socket, ["socket", "create_connection", "getaddrinfo"]),
        (subprocess, ["Popen", "run"]),
        (time, ["time", "time_ns", "monotonic", "monotonic_ns", "sleep", "localtime"]),
        (random, ["random", "randint", "randrange", "choice", "shuffle", "uniform", "seed"]),
        (random, ["getrandbits", "sample", "gauss"]),
        (np.random, ["seed", "rand", "randn", "random", "randint", "choice", "shuffle"]),
        (np.random, ["uniform", "normal", "permutation", "random_sample"]),
    ]:
        for name in names:
            if hasattr(owner, name):
                mp.setattr(owner, name, _refuse(f"{owner.__name__}.{name}"))
    real_rng = np.random.default_rng

    def seeded_rng(seed: Any = None) -> np.random.Generator:
        if seed is None:  # entropy from the OS: not reproducible
            raise Impure("step called numpy.random.default_rng() without a seed")
        return real_rng(seed)

    mp.setattr(np.random, "default_rng", seeded_rng)
    mp.setattr(time, "perf_counter", lambda: 12345.0)
    try:
        yield
    finally:
        mp.undo()


def test_steps_are_pure(case) -> None:
    _, scenario, inputs = case
    for robot, seq in inputs.items():
        mind = mind_for(scenario, robot)
        outputs(mind, seq)  # first: imports and memos a process pays once, outside the check
        global_np, global_py = np.random.get_state(), random.getstate()
        fresh = mind_for(scenario, robot)
        with pure():
            outputs(fresh, seq)
        after = np.random.get_state()
        assert after[0] == global_np[0] and np.array_equal(after[1], global_np[1])
        assert after[2:] == global_np[2:]
        assert random.getstate() == global_py


def test_the_purity_check_can_fail() -> None:
    with pure(), pytest.raises(Impure, match=r"time\.monotonic"):
        time.monotonic()
    with pure(), pytest.raises(Impure, match="open"):
        open(__file__)  # noqa: SIM115
    with pure(), pytest.raises(Impure, match="default_rng"):
        np.random.default_rng()
    with pure(), pytest.raises(Impure):
        np.random.rand()


# -- determinism ---------------------------------------------------------------------------------


def test_same_inputs_give_the_same_bytes(case) -> None:
    _, scenario, inputs = case
    for robot, seq in inputs.items():
        mind = mind_for(scenario, robot)
        first = outputs(mind, seq)
        assert outputs(mind, seq) == first  # the same mind again: no state kept inside it
        assert outputs(mind_for(scenario, robot), seq) == first  # a fresh build
        with pure():
            assert outputs(mind_for(scenario, robot), seq) == first


_DIGEST = """
import hashlib, json, sys
from tests.agents.minds.test_conformance import CASES, outputs, recorded_inputs
from tlswarm.agents.minds.select import mind_for
out = {}
for c in CASES:
    scenario = c.scenario()
    for robot, seq in recorded_inputs(scenario, c.ticks).items():
        data = b"".join(outputs(mind_for(scenario, robot), seq))
        out[f"{c.kind}/{robot}"] = hashlib.sha256(data).hexdigest()
print(json.dumps(out))
"""


def test_the_bytes_do_not_depend_on_the_process() -> None:
    # Two processes with other string hashes (set and dict orders of strings differ): a mind
    # whose output follows a set's iteration order would differ between them.
    digests = []
    for seed in ("1", "2"):
        env = {**os.environ, "PYTHONHASHSEED": seed}
        done = subprocess.run(
            [sys.executable, "-c", _DIGEST],
            capture_output=True,
            text=True,
            cwd=ROOT,
            env=env,
            timeout=240,
            check=False,
        )
        assert done.returncode == 0, done.stderr
        digests.append(json.loads(done.stdout.strip().splitlines()[-1]))
    assert digests[0] == digests[1]
    here = {}
    for c in CASES:
        scenario = c.scenario()
        for robot, seq in recorded_inputs(scenario, c.ticks).items():
            data = b"".join(outputs(mind_for(scenario, robot), seq))
            here[f"{c.kind}/{robot}"] = hashlib.sha256(data).hexdigest()
    assert here == digests[0]


# -- the plan cap --------------------------------------------------------------------------------


def test_no_status_carries_more_than_the_cap(case) -> None:
    _, scenario, inputs = case
    for robot, seq in inputs.items():
        mind = mind_for(scenario, robot)
        state = mind.initial()
        for obs, inbox in seq:
            state, *_, status = mind.step(state, obs, inbox)
            assert len(status.plan) <= STATUS_PLAN_CELLS


LONG_CASES = [c for c in CASES if c.long]


@pytest.mark.parametrize("case", LONG_CASES, ids=[c.kind for c in LONG_CASES])
def test_a_longer_plan_is_cut_to_the_cap(case: Case) -> None:
    scenario = parse_scenario(case.long, source=f"long-{case.kind}.toml")
    assert kind_for(scenario, 0) == case.kind
    trace = run(scenario, 2)
    plans = [s.plan for tick in trace.statuses for s in tick]
    # The plan is a path from the robot's cell: cut, it is the path's first 64 cells.
    assert max(len(p) for p in plans) == STATUS_PLAN_CELLS
    cut = next(p for p in plans if len(p) == STATUS_PLAN_CELLS)
    assert cut[0] == tuple(trace.obs[0][0].cell)
    assert all(abs(a[0] - b[0]) + abs(a[1] - b[1]) == 1 for a, b in itertools.pairwise(cut))


def _status_calls(tree: ast.AST) -> Iterator[ast.Call]:
    for node in ast.walk(tree):
        if isinstance(node, ast.Call):
            f = node.func
            name = f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", "")
            owner = f.value.id if isinstance(f, ast.Attribute) and hasattr(f.value, "id") else ""
            if name == "Status" or (owner == "Status" and name == "trusted"):
                yield node


def test_every_status_goes_through_the_cap() -> None:
    # Structural: every Status a mind module builds takes its plan from common.capped.
    found = 0
    for path in sorted(MINDS_DIR.glob("*.py")):
        for call in _status_calls(ast.parse(path.read_text(encoding="utf-8"))):
            found += 1
            plan = next((k.value for k in call.keywords if k.arg == "plan"), None)
            assert isinstance(plan, ast.Call), f"{path.name}:{call.lineno}: plan not capped"
            f = plan.func
            name = f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", "")
            assert name == "capped", f"{path.name}:{call.lineno}: plan not capped"
    assert found >= 5  # single, team, noisy, dice, synth


# -- the outcome rules ---------------------------------------------------------------------------


def test_decisions_follow_the_verdict_in_runs(case) -> None:
    _, scenario, inputs = case
    for robot, seq in inputs.items():
        mind = mind_for(scenario, robot)
        state, decided = mind.initial(), None
        for obs, inbox in seq:
            state, cmd, _, status = mind.step(state, obs, inbox)
            if decided is not None:  # decided for good
                assert status.outcome == decided
                continue
            if status.outcome == "running":
                assert status.verdict == "inconclusive" and not cmd.done
                continue
            decided = status.outcome
            if status.verdict == "good":
                assert decided == "satisfied"
            if status.verdict == "bad":
                assert decided == "unsatisfiable"


OUTCOME = '''
[run]
name = "outcome"
[world]
map = """
#####
#ab.#
#####
"""
known = "all"
[labels]
a = "alpha"
b = "beta"
{sensing}
{task}
[[robot]]
start = [1, {col}]
{robot}
'''


def _outcome_case(kind: str, verdict: str) -> tuple[Scenario, Obs]:
    """A scenario and a first observation that decide robot 0 at once with ``verdict``."""
    if kind == "dice":
        from tlswarm.agents.ctmdp.dice_layout import LAYOUT

        scenario = load_scenario(ROOT / "examples" / "dice" / "dice.toml")
        # C15 is the goal; C3 lies outside the safe set (docs/dice.md).
        cell = LAYOUT.cells["C15"][0] if verdict == "good" else LAYOUT.cells["C3"][2]
        return scenario, Obs(tick=5, robot=0, pose=(0.0, 0.0, 0.0), cell=cell)
    formula = "F alpha" if verdict == "good" else "!beta U alpha"
    col = 1 if verdict == "good" else 2
    label = "alpha" if col == 1 else "beta"
    if kind == "synth":
        # The input r must be the task's: good at once on alpha whatever r is; bad at once on
        # beta, which no strategy escapes (unrealizable: the world plays the adversary).
        formula = "F alpha | F r" if verdict == "good" else "!beta U (alpha & r)"
        synth = (
            '[synth]\ninputs = ["r"]\n[synth.source]\nr = { appear = 0.5, disappear = 0.5 }'
            if verdict == "good"
            else '[synth]\ninputs = ["r"]\nadversary = true'
        )
        text = OUTCOME.format(sensing="", task="", col=col, robot=f'task = "{formula}"\n{synth}')
        scenario = parse_scenario(text, source="outcome-synth.toml")
        here = Reading(cell=(1, col), free=True, labels=(label,))
        return scenario, InputObs(
            tick=0, robot=0, pose=(0.0, 0.0, 0.0), cell=(1, col), readings=(here,), inputs=()
        )
    if kind == "team":
        text = OUTCOME.format(
            sensing="",
            task=f'[task]\nformula = "{formula}"',
            col=col,
            robot='services = ["alpha", "beta"]',
        )
    else:
        noise = "[sensing]\nfalse_positive = 0.1" if kind == "noisy" else ""
        text = OUTCOME.format(sensing=noise, task="", col=col, robot=f'task = "{formula}"')
    scenario = parse_scenario(text, source=f"outcome-{kind}.toml")
    here = Reading(cell=(1, col), free=True, labels=(label,))
    served = (label,) if kind == "team" else ()
    obs = Obs(tick=0, robot=0, pose=(0.0, 0.0, 0.0), cell=(1, col), readings=(here,), served=served)
    return scenario, obs


@pytest.mark.parametrize("verdict", ["good", "bad"])
@pytest.mark.parametrize("kind", IDS)
def test_a_verdict_decides_the_outcome_and_the_robot_is_done(kind: str, verdict: str) -> None:
    scenario, obs = _outcome_case(kind, verdict)
    mind = mind_for(scenario, 0)
    assert mind.kind == kind
    state = mind.initial()
    if kind == "synth":
        # A synthesised strategy reads a tick's letter (its inputs and the cell entered) from
        # the next Obs (docs/synth.md), so it is decided one observation later.
        state, cmd, _, status = mind.step(state, obs, ())
        assert status.outcome == "running" and not cmd.done
        obs = dataclasses.replace(obs, tick=obs.tick + 1)
    state, cmd, _, status = mind.step(state, obs, ())
    assert status.verdict == verdict
    assert status.outcome == ("satisfied" if verdict == "good" else "unsatisfiable")
    assert cmd.done and cmd.action == "stay"
    # and it stays decided
    later = Obs(tick=obs.tick + 1, robot=0, pose=obs.pose, cell=obs.cell, readings=obs.readings)
    _, cmd, _, again = mind.step(state, later, ())
    assert again.outcome == status.outcome and cmd.done
