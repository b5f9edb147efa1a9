"""A run that jams ends "jammed" (issue 14 part 5): in the harness and as a real `tlswarm run`.

Two robots in a one-cell corridor closed at both ends, each one's goal behind the other: the
traffic rule cannot let them swap (it says so in their Status). They push each other back and
forth, so no configuration is new for long; the run must end at the tick the definition of
docs/sim.md "Jams" gives, computed here from a run with the check off.
"""

from __future__ import annotations

import json
import subprocess
import sys
from functools import partial
from pathlib import Path
from subprocess import PIPE

import pytest

from tests import cli
from tlswarm.agents.minds.traffic import NOTE_PREFIX
from tlswarm.agents.scenario import load_scenario
from tlswarm.coordinator.harness import Trace, run
from tlswarm.coordinator.summary import summarise
from tlswarm.coordinator.sweep_metrics import point_metrics
from tlswarm.logs.reader import open_log

JAM_TICKS = 20
DEAD_END = """\
[run]
name = "deadend"
seed = 0
max_ticks = 400
control_period = 0.5
jam_ticks = {jam_ticks}

[world]
map = \"\"\"
#######
#a...b#
#######
\"\"\"
known = "all"

[labels]
a = "alpha"
b = "beta"

[sensing]
range = 2

[[robot]]
start = [1, 2]
task = "F beta"

[[robot]]
start = [1, 4]
task = "F alpha"
"""

tlswarm = partial(cli.tlswarm, timeout=180)


def scenario_file(directory: Path, jam_ticks: object) -> Path:
    path = directory / "deadend.toml"
    path.write_text(DEAD_END.format(jam_ticks=jam_ticks))
    return path


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    on = scenario_file(tmp_path_factory.mktemp("on"), JAM_TICKS)
    off = scenario_file(tmp_path_factory.mktemp("off"), 0)
    return {"on": on, "off": off}


@pytest.fixture(scope="module")
def jammed(files: dict[str, Path]) -> Trace:
    return run(load_scenario(files["on"]))


def expected_jam(trace: Trace, window: int) -> tuple[int, int] | None:
    """(tick, ticks without progress) of the first jam by docs/sim.md "Jams", from a run with
    the check off: tick t progresses iff a request was served at it, the done set changed, or
    its cells are not among those of ticks t-window .. t-1 (no doors here); a jam at k needs
    a stall (no progress) of at least ``window`` ticks ending at k and either no change in its
    last ``window`` ticks or two robots in one or neighbouring cells at one of its ticks."""
    cells = [tuple(o.cell for o in obs) for obs in trace.obs]
    done = [frozenset(c.robot for c in cmds if c.done) for cmds in trace.cmds]
    served = {s.tick for s in trace.served}

    def still(t: int) -> bool:
        changed = done[t - 1] != (done[t - 2] if t >= 2 else frozenset())
        return t not in served and not changed and cells[t] in cells[max(0, t - window) : t]

    def near(at: tuple[tuple[int, int], ...]) -> bool:
        return any(abs(a[0] - b[0]) + abs(a[1] - b[1]) <= 1 for a in at for b in at if a < b)

    for k in range(1, len(cells)):
        start = k + 1
        while start > 1 and still(start - 1):
            start -= 1
        if k + 1 - start < window:
            continue
        standing = all(cells[t] == cells[t - 1] for t in range(k - window + 1, k + 1))
        if standing or any(near(cells[t]) for t in range(start, k + 1)):
            return k, k + 1 - start
    return None


def test_the_harness_ends_a_dead_end_swap_jammed(files: dict[str, Path], jammed: Trace) -> None:
    free = run(load_scenario(files["off"]), max_ticks=jammed.ticks + 10)
    assert free.jam is None and free.ticks == jammed.ticks + 10  # off: it would go on
    expected = expected_jam(free, JAM_TICKS)
    assert expected is not None
    tick, stall = expected
    assert jammed.ticks == tick
    assert jammed.jam is not None and (jammed.jam.tick, jammed.jam.ticks) == (tick, stall)
    at_jam = {o.robot: o.cell for o in free.obs[tick]}
    assert jammed.jam.robots == ((0, at_jam[0]), (1, at_jam[1]))
    assert all(cell[0] == 1 and 1 <= cell[1] <= 5 for _, cell in jammed.jam.robots)
    assert jammed.outcome == "jammed"
    assert jammed.outcomes == {0: "running", 1: "running"}  # the robots' own, as reported
    # Identical up to the jam: the check only ends the run.
    assert jammed.cmds == free.cmds[: jammed.ticks]
    # The robots were in each other's way: the traffic rule made them give way (its wording
    # is the rule's own, agents/minds/traffic.py).
    reasons = [s.reason for statuses in jammed.statuses for s in statuses]
    assert any(r.startswith(f"{NOTE_PREFIX}giving way to robot") for r in reasons)


def test_tlswarm_run_reports_the_jam_and_exits_1(
    files: dict[str, Path], jammed: Trace, tmp_path: Path
) -> None:
    done = tlswarm("run", str(files["on"]), "--out", str(tmp_path), "--quiet")
    assert done.returncode == 1, done.stderr
    assert "Traceback" not in done.stderr
    jam = jammed.jam
    assert jam is not None
    line = f"jammed at tick {jam.tick}: {jam.detail()}"
    assert line in done.stdout.splitlines()
    assert f"outcome: jammed after {jam.tick} ticks" in done.stdout
    assert f"({'jammed: ' + jam.detail()})" in done.stdout
    (log_path,) = tmp_path.glob("*.mcap")
    summary = summarise(open_log(log_path))
    assert summary.outcome == "jammed" and summary.jam == jam
    assert [r.outcome for r in summary.robots] == ["undecided", "undecided"]
    assert summary.to_json()["jam"] == {
        "tick": jam.tick,
        "ticks": jam.ticks,
        "robots": [{"id": i, "cell": list(c)} for i, c in jam.robots],
    }
    # A sweep point counts it as its own outcome (sweep_metrics: the jammed metric, jam column).
    metrics = point_metrics(open_log(log_path))
    assert (metrics["outcome"], metrics["jammed"], metrics["satisfied"]) == ("jammed", 1.0, 0.0)
    assert metrics["jam"] == jam.detail()
    info = tlswarm("info", str(log_path))
    assert info.returncode == 0, info.stderr
    assert f"outcome   jammed  (run ended at tick {jam.tick})" in info.stdout
    assert f"jammed    at tick {jam.tick}: {jam.detail()}" in info.stdout
    facts = json.loads(tlswarm("info", str(log_path), "--json").stdout)
    assert facts["outcome"] == "jammed"
    assert facts["end"] == {"tick": jam.tick, "detail": f"jammed: {jam.detail()}"}
    assert facts["jam"]["robots"] == [{"id": i, "cell": list(c)} for i, c in jam.robots]


BAD = {
    "-1": "expected an integer >= 0 (0 turns the jam check off), got -1",
    '"x"': "expected int, got str",
}


def test_a_bad_jam_ticks_is_one_clear_line(tmp_path: Path) -> None:
    # Both at once (two processes): each is only the CLI's start-up and the scenario check.
    runs = {}
    for n, value in enumerate(BAD):
        (tmp_path / str(n)).mkdir()
        path = scenario_file(tmp_path / str(n), value)
        command = [sys.executable, "-m", "tlswarm.coordinator", "run", str(path)]
        command += ["--out", str(tmp_path / str(n) / "runs")]
        runs[value] = (
            path,
            subprocess.Popen(command, cwd=cli.ROOT, text=True, stdout=PIPE, stderr=PIPE),
        )
    try:
        for value, (path, proc) in runs.items():
            _, err = proc.communicate(timeout=120)
            assert proc.returncode == 2, err
            lines = err.strip().splitlines()
            assert len(lines) == 1, err
            assert lines[0] == f"tlswarm run: {path}:6: [run] jam_ticks: {BAD[value]}"
            assert not list((path.parent / "runs").glob("*.mcap"))
    finally:
        for _, proc in runs.values():  # only ours, by their handles, if an assertion came first
            if proc.poll() is None:
                proc.kill()
                proc.wait()
