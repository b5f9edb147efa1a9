"""`tlswarm sweep`: the file format and its errors, point building, and real sweeps end to end
(tables and plots, a failing point, resume after an interrupt)."""

from __future__ import annotations

import csv
import json
import math
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from tlswarm.agents.scenario import parse_scenario
from tlswarm.coordinator.sweep import JOURNAL, read_journal
from tlswarm.coordinator.sweep_metrics import METRICS
from tlswarm.coordinator.sweep_plots import t_interval
from tlswarm.coordinator.sweep_spec import SweepError, dump_toml, family_formula, parse_sweep
from tlswarm.logs.reader import open_log

ROOT = Path(__file__).resolve().parents[2]

# One or two robots in a corridor: a run takes a few seconds, most of it process start-up.
TINY = """
[run]
name = "tiny"
max_ticks = 30

[world]
map = '''
#########
#a......#
#.......#
#......b#
#########
'''
known = "start"

[labels]
a = "alpha"
b = "beta"

[[robot]]
start = [1, 4]
task = "F alpha & F beta"
"""


def sweep_text(grid: str, seeds: str = "[1, 2]", extra: str = "") -> str:
    return (
        f'[sweep]\nname = "t"\nseeds = {seeds}\n{extra}scenario = """{TINY}"""\n\n[grid]\n{grid}\n'
    )


def tlswarm_sweep(*args: str, timeout: float = 150) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "tlswarm.coordinator", "sweep", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=ROOT,
    )


# ---- the format ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("grid", "extra", "message"),
    [
        ("robotz = [1, 2]", "", r":\d+: \[grid\] robotz: unknown parameter; expected one of"),
        ('robots = [1, "two"]', "", r"\[grid\] robots: expected a positive integer.*got 'two'"),
        ("robots = []", "", "an empty list"),
        ("robots = [1, 1]", "", "listed twice"),
        ("false_positive = [0.1, 1.5]", "", r"probability in \[0, 1\].*got 1.5"),
        ('world = "30by40"', "", "ROWSxCOLS"),
        ("rooms = 3", "", "only meaningful with 'world'"),
        ("task_size = [1, 2]", "", "only meaningful with 'task_family'"),
        ('task_family = "sequence"', "", "needs 'task_size'"),
        ('task_family = "chain"\ntask_size = 2', "", "one of"),
        ("robots = 1", "jobs = 0\n", r"\[sweep\] jobs: expected a positive integer"),
        ("robots = 1", "colour = 1\n", r"\[sweep\] colour: unknown key"),
        ("robots = 100", "", r"point robots=100 seed=1: robots 100: the base map has room"),
        ('task_family = "sequence"\ntask_size = 3', "", "only 2 request types"),
    ],
)
def test_bad_sweep_files_name_line_and_key(grid: str, extra: str, message: str) -> None:
    with pytest.raises(SweepError, match=message):
        parse_sweep(sweep_text(grid, extra=extra), source="s.toml")


def test_error_lines_point_at_the_key() -> None:
    text = sweep_text("robots = [1, 2]\nslip = [0.1, true]")
    line = next(i for i, ln in enumerate(text.splitlines(), 1) if ln.startswith("slip"))
    with pytest.raises(SweepError, match=rf"^s.toml:{line}: \[grid\] slip: "):
        parse_sweep(text, source="s.toml")
    with pytest.raises(SweepError, match=r"s.toml:\d+: \[sweep\] seeds: "):
        parse_sweep(sweep_text("robots = 1", seeds="[1, -2]"), source="s.toml")
    with pytest.raises(SweepError, match="exactly one of 'base'"):
        parse_sweep("[sweep]\nseeds = 2\n[grid]\nrobots = 1\n", source="s.toml")
    with pytest.raises(SweepError, match=r"base scenario: .*\[robot\]"):
        parse_sweep('[sweep]\nscenario = "[world]\\nmap = \\"#.#\\""\n', source="s.toml")


def test_cli_bad_file_one_message_exit_2(tmp_path: Path, capsys) -> None:
    from tlswarm.coordinator.cli import main

    path = tmp_path / "bad.toml"
    path.write_text(sweep_text("robots = [1, 2]\nwarp = 9"))
    assert main(["sweep", str(path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"tlswarm sweep: {path}:")
    assert "warp: unknown parameter" in err[0]
    assert main(["sweep", str(tmp_path / "missing.toml")]) == 2
    good = tmp_path / "good.toml"
    good.write_text(sweep_text("robots = 1"))
    (tmp_path / "a-file").write_text("")
    assert main(["sweep", str(good), "--out", str(tmp_path / "a-file")]) == 2
    assert main(["sweep", str(good), "--jobs", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 3 and all(line.startswith("tlswarm sweep: ") for line in err)
    assert "cannot create" in err[1] and "--jobs" in err[2]


# ---- points ----------------------------------------------------------------------------------


def test_grid_expansion_keys_and_scenarios() -> None:
    spec = parse_sweep(sweep_text("robots = [1, 3]\nsensing_range = [1, 2]\nslip = 0.05"))
    assert spec.swept == ("robots", "sensing_range")
    assert len(spec.points) == 2 * 2 * 2
    assert len({p.key for p in spec.points}) == 8
    again = parse_sweep(sweep_text("robots = [1, 3]\nsensing_range = [1, 2]\nslip = 0.05"))
    assert [p.key for p in again.points] == [p.key for p in spec.points]
    for point in spec.points:
        scenario = parse_scenario(point.scenario)
        assert scenario.seed == point.seed
        assert len(scenario.robots) == point.params["robots"]
        assert scenario.sensing.range == point.params["sensing_range"]
        assert scenario.motion.slip == 0.05
        assert scenario.robots[0].start == (1, 4)  # the base robot keeps its start
        assert len({r.start for r in scenario.robots}) == len(scenario.robots)
    # Paired design: for one seed, the drawn starts do not depend on the other parameters.
    starts = {
        (p.seed, p.params["robots"]): parse_scenario(p.scenario).robots[-1].start
        for p in spec.points
    }
    for p in spec.points:
        assert parse_scenario(p.scenario).robots[-1].start == starts[p.seed, p.params["robots"]]


def test_generated_worlds_and_task_families() -> None:
    grid = 'world = ["15x20"]\nrooms = 3\nrobots = 2\ntask_family = ["sequence", "conjunction"]'
    spec = parse_sweep(sweep_text(grid + "\ntask_size = [1, 3]", seeds="[4]"))
    maps = set()
    for point in spec.points:
        scenario = parse_scenario(point.scenario)
        assert scenario.grid.shape == (15, 20)
        assert set(scenario.propositions()) == {"req1", "req2", "req3"}
        maps.add(tomllib.loads(point.scenario)["world"]["map"])
        k = point.params["task_size"]
        tasks = [r.task for r in scenario.robots]
        if point.params["task_family"] == "sequence" and k == 3:
            assert tasks == ["F (req1 & F (req2 & F req3))", "F (req2 & F (req3 & F req1))"]
        if point.params["task_family"] == "conjunction" and k == 3:
            assert tasks[0] == "F req1 & F req2 & F req3"
    assert len(maps) == 1  # one world per seed, shared by every task


def test_team_scenarios_get_round_robin_services() -> None:
    text = (
        '[sweep]\nseeds = [1]\nbase = "team4.toml"\n[grid]\nrobots = [2, 4]\n'
        'task_family = "conjunction"\ntask_size = 3\n'
    )
    for point in parse_sweep(text, directory=ROOT / "examples").points:
        scenario = parse_scenario(point.scenario)
        assert scenario.team_task == family_formula("conjunction", scenario.propositions()[:3])
        served = {e for r in scenario.robots for e in r.services}
        assert served == set(scenario.propositions())


def test_toml_writer_round_trips_the_examples() -> None:
    for path in sorted((ROOT / "examples").glob("*.toml")):
        data = tomllib.loads(path.read_text())
        assert tomllib.loads(dump_toml(data)) == data, path
    odd = {"a": {"b": {"c": [1.5, math.inf]}, "s": 'q"uote\\'}, "t": [{"x": {"y": 1}}]}
    assert tomllib.loads(dump_toml(odd)) == odd


def test_t_interval_matches_scipy() -> None:
    rng = np.random.default_rng(3)
    for n in (2, 3, 10):
        values = rng.normal(5, 2, size=n)
        mean, half, count = t_interval(values)
        lo, hi = stats.t.interval(0.95, n - 1, loc=values.mean(), scale=stats.sem(values))
        assert count == n and mean == pytest.approx(values.mean())
        assert (mean - half, mean + half) == pytest.approx((lo, hi))
    assert t_interval([4.0]) == (4.0, 0.0, 1)
    assert t_interval([None])[2] == 0


# ---- real sweeps -----------------------------------------------------------------------------


def test_tiny_sweep_end_to_end_tables_and_plots(tmp_path: Path) -> None:
    path = tmp_path / "tiny.toml"
    path.write_text(sweep_text("robots = [1, 2]"))
    out = tmp_path / "out"
    result = tlswarm_sweep(str(path), "--out", str(out), "--jobs", "2", "--json")
    assert result.returncode == 0, result.stderr
    assert "Traceback" not in result.stderr
    assert "ETA" in result.stderr and "[4/4]" in result.stderr
    info = json.loads(result.stdout)
    assert info["total"] == 4 and info["ran"] == 4 and info["failed"] == 0
    with open(out / "results.csv") as f:
        rows = list(csv.DictReader(f))
    assert [(r["robots"], r["seed"]) for r in rows] == [
        ("1", "1"),
        ("1", "2"),
        ("2", "1"),
        ("2", "2"),
    ]
    document = json.loads((out / "results.json").read_text())
    assert len(document["rows"]) == 4 and document["swept"] == ["robots"]
    assert [s["robots"] for s in document["summary"]] == [1, 2]
    for row in document["rows"]:
        assert row["status"] == "ok" and row["outcome"] in ("satisfied", "unsatisfied")
        # Independent reading of the same log: the numbers really come from it.
        log = open_log(row["log"], warn=False)
        assert row["ticks"] == log.last_tick
        assert row["robots"] == len(log.robots)
        satisfied = [
            m.message["robot"]
            for m in log.messages(log.topics("status"), decode="dict")
            if m.message["outcome"] == "satisfied"
        ]
        assert row["robots_satisfied"] == len(set(satisfied))
        assert (row["outcome"] == "satisfied") == (len(set(satisfied)) == row["robots"])
        assert row["messages_per_tick"] == pytest.approx(len(log.records) / log.ticks, abs=1e-3)
        planning = [
            m.message["wall_planning_ms"] for m in log.messages(log.topics("status"), decode="dict")
        ]
        assert row["planning_p99_ms"] == pytest.approx(np.percentile(planning, 99), abs=1e-3)
        clocks = [m.publish_time for m in log.messages(log.topics("clock"), decode="dict")]
        span = (clocks[-1] - clocks[0]) / 1e9
        assert row["ticks_per_s"] == pytest.approx((len(clocks) - 1) / span, rel=1e-3)
        if row["outcome"] == "satisfied":
            assert 0 < row["ticks_to_satisfaction"] <= row["ticks"]
            assert row["wall_to_satisfaction_s"] > 0
        else:
            assert row["ticks_to_satisfaction"] is None
        assert row["rss_peak_mb"] is not None and 10 < row["rss_peak_mb"] < 2000
        sidecar = json.loads(Path(row["log"]).with_suffix(".mem.json").read_text())
        assert len(sidecar["robots"]) == row["robots"]
    assert sum(r["outcome"] == "satisfied" for r in document["rows"]) >= 2
    pngs = sorted(p.name for p in (out / "plots").glob("*.png"))
    assert pngs == sorted(f"{m}-vs-robots.png" for m in METRICS)
    assert all((out / "plots" / p).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in pngs)


def test_a_failing_point_is_recorded_and_the_sweep_goes_on(tmp_path: Path) -> None:
    path = tmp_path / "fail.toml"
    path.write_text(sweep_text("robots = [1, 2]", seeds="[3]"))
    spec = parse_sweep(path.read_text())
    out = tmp_path / "out"
    # A directory where the first point's log must go: its recorder cannot open the file,
    # so that real run fails (exit 3) while the other point runs normally.
    (out / "logs" / f"{spec.points[0].key}.mcap").mkdir(parents=True)
    result = tlswarm_sweep(str(path), "--out", str(out), "--jobs", "2", "--no-plots")
    assert result.returncode == 3, result.stderr
    assert "Traceback" not in result.stderr
    assert "1 of 2 runs failed" in result.stderr
    rows = json.loads((out / "results.json").read_text())["rows"]
    assert [r["status"] for r in rows] == ["failed", "ok"]
    # refused at the front door (issue 19: `run --log DIR` is bad input, exit 2)
    assert rows[0]["exit_code"] == 2 and "is a directory" in rows[0]["error"]
    assert rows[0]["ticks"] is None and rows[1]["outcome"] == "satisfied"
    assert len(read_journal(out / JOURNAL)) == 2


def test_interrupted_sweep_resumes_skipping_completed_points(tmp_path: Path) -> None:
    path = tmp_path / "resume.toml"
    # Two points run side by side: a shuttle task cut at 20 ticks (done in moments) and the same
    # task given 600 ticks, surely still going when the first is journalled and the sweep is
    # interrupted.
    task = "F b"
    for k in range(80):
        task = f"F ({'a' if k % 2 == 0 else 'b'} & {task})"
    text = sweep_text("max_ticks = [20, 600]", seeds="[1]").replace("F alpha & F beta", task)
    text = text.replace('a = "alpha"', 'a = "a"').replace('b = "beta"', 'b = "b"')
    path.write_text(text)
    second = parse_sweep(path.read_text()).points[1].key
    out = tmp_path / "out"
    args = [str(path), "--out", str(out), "--jobs", "2", "--no-plots"]
    proc = subprocess.Popen(
        [sys.executable, "-m", "tlswarm.coordinator", "sweep", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
    )
    journal = out / JOURNAL
    try:
        deadline = time.monotonic() + 90
        log = out / "logs" / f"{second}.mcap"
        while time.monotonic() < deadline and not (log.exists() and journal.exists()):
            time.sleep(0.05)
        assert journal.exists() and log.exists(), "no point finished in time"
        proc.send_signal(signal.SIGINT)  # our own child, by its pid
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, err
    assert "interrupted" in err and "Traceback" not in err
    first = read_journal(journal)
    assert len(first) == 1
    kept = {k: Path(r["log"]).stat().st_mtime_ns for k, r in first.items()}

    result = tlswarm_sweep(*args, "--json")
    assert result.returncode == 0, result.stderr
    info = json.loads(result.stdout)
    assert info["skipped"] == 1 and info["ran"] == 1
    assert f"{len(first)} already done" in result.stderr
    final = read_journal(journal)
    assert len(final) == 2 and all(r["status"] == "ok" for r in final.values())
    for key, mtime in kept.items():  # completed points were not run again
        assert Path(final[key]["log"]).stat().st_mtime_ns == mtime
    rows = json.loads((out / "results.json").read_text())["rows"]
    assert len(rows) == 2 and len({r["key"] for r in rows}) == 2
    assert len(journal.read_text().splitlines()) == 2  # one line per point, none twice
