"""`tlswarm view`: a rerun recording read back with rerun itself, checked against the log."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from tests.logs.test_golden import GOLDEN_MCAP
from tests.logs.test_replay import bad_inputs, one_line_error, tlswarm
from tlswarm.agents.scenario import parse_scenario
from tlswarm.logs.reader import RunLog, open_log
from tlswarm.logs.rerun_export import FREE, UNKNOWN, WALL, ViewError, export_rerun

rr = pytest.importorskip("rerun")


def _read(path: Path) -> dict[str, list]:
    """Entity path -> list of (timelines, record batch) chunks, read back by rerun 0.41."""
    reader = rr.chunk.RrdReader(path)
    assert [s.application_id for s in reader.recordings()] == ["tlswarm"]
    assert reader.blueprints(), "a default blueprint is saved with the recording"
    out: dict[str, list] = {}
    for chunk in reader.stream():
        out.setdefault(chunk.entity_path, []).append(chunk.to_record_batch())
    return out


def _series(batches, column: str) -> dict[int, object]:
    """tick -> the column's value, over every chunk of one entity."""
    got = {}
    for batch in batches:
        data = batch.to_pydict()
        for tick, value in zip(data["tick"], data[column], strict=True):
            got[tick] = value
    return got


@pytest.fixture(scope="module")
def golden() -> RunLog:
    return open_log(GOLDEN_MCAP)


@pytest.fixture(scope="module")
def recording(golden, tmp_path_factory) -> dict[str, list]:
    out = tmp_path_factory.mktemp("rrd") / "golden.rrd"
    stats = export_rerun(golden, out)
    assert stats.bytes == out.stat().st_size > 5_000
    assert stats.ticks == golden.ticks
    return _read(out)


def test_entities_for_map_robots_plans_knowledge_and_events(golden, recording):
    expected = {"/world", "/world/map", "/world/known/team", "/events"}
    for i in golden.robots:
        expected |= {
            f"/world/robots/{i}",
            f"/world/robots/{i}/plan",
            f"/world/robots/{i}/frontier",
            f"/world/robots/{i}/readings",
            f"/world/known/{i}",
            f"/world/trails/{i}",
            f"/robots/{i}/dfa_state",
            f"/robots/{i}/task",
        }
    assert expected <= set(recording), sorted(expected - set(recording))
    for path in ("/world/robots/0", "/robots/0/dfa_state", "/events"):
        names = recording[path][0].schema.names
        assert "tick" in names and "sim_time" in names
        assert "log_time" not in names  # only simulated time: exports are reproducible


def test_dfa_states_and_positions_follow_the_log(golden, recording):
    for i in golden.robots:
        logged = {
            m.tick: float(m.message.dfa_state) for m in golden.messages(golden.topics("status", i))
        }
        got = _series(recording[f"/robots/{i}/dfa_state"], "Scalars:scalars")
        assert {t: v[0] for t, v in got.items()} == logged
        poses = {
            m.tick: [m.message.pose[0], m.message.pose[1]]
            for m in golden.messages(golden.topics("obs", i))
        }
        drawn = _series(recording[f"/world/robots/{i}"], "Points2D:positions")
        assert {t: [pytest.approx(x) for x in v[0]] for t, v in drawn.items()} == poses


def test_the_event_log_says_who_satisfied_what_and_how_it_ended(golden, recording):
    lines = []
    for batch in recording["/events"]:
        lines += [t[0] for t in batch.to_pydict()["TextLog:text"]]
    assert any(line.startswith("run ended at tick") for line in lines), lines
    for i in golden.robots:
        assert any(line.startswith(f"robot {i} satisfied at tick") for line in lines), lines


def test_known_cells_grow_and_agree_with_the_true_map(golden, recording):
    scenario = parse_scenario(golden.scenario)
    truth = np.where(scenario.grid.free, FREE, WALL)
    for i in golden.robots:
        images = []
        for batch in recording[f"/world/known/{i}"]:
            data = batch.to_pydict()
            column = next(c for c in data if c.startswith("SegmentationImage:buffer"))
            fmt = next(c for c in data if c.startswith("SegmentationImage:format"))
            for buf, form in zip(data[column], data[fmt], strict=True):
                f = form[0]
                images.append(np.array(buf[0], dtype=np.uint8).reshape(f["height"], f["width"]))
        assert images
        known_counts = [int((img != UNKNOWN).sum()) for img in images]
        assert known_counts == sorted(known_counts) and known_counts[-1] > known_counts[0] > 0
        last = images[-1]
        seen = last != UNKNOWN
        # Labelled cells draw as their label's class; plain free and wall cells must match.
        plain = seen & (last <= WALL)
        assert (last[plain] == truth[plain]).all()


def test_the_command_line_writes_the_file(tmp_path):
    out = tmp_path / "g.rrd"
    result = tlswarm("view", str(GOLDEN_MCAP), "-o", str(out))
    assert result.returncode == 0, result.stderr
    # README "Ticks": the golden run ended at tick 7
    assert result.stdout.startswith(f"wrote {out} (7 ticks, ") and out.stat().st_size > 5_000


def test_without_rerun_the_message_names_the_extra(golden, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "rerun", None)  # `import rerun` now raises ImportError
    with pytest.raises(ViewError, match=r"install it with: pip install 'tlswarm\[viz\]'"):
        export_rerun(golden, tmp_path / "x.rrd")


@pytest.mark.parametrize("kind", ["not mcap", "truncated", "other tool", "version", "missing"])
def test_bad_input_is_one_line_and_exit_2(tmp_path, kind):
    path, what = bad_inputs(tmp_path, GOLDEN_MCAP)[kind]
    one_line_error(tlswarm("view", str(path), "-o", str(tmp_path / "x.rrd")), "view", what)


def test_an_unwritable_output_is_one_line_and_exit_2(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    result = tlswarm("view", str(GOLDEN_MCAP), "-o", str(blocker / "x.rrd"))
    one_line_error(result, "view", "cannot write")
