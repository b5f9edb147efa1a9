"""`tlswarm info` as a real command: text and JSON summaries, cut logs, bad files exit 2."""

from __future__ import annotations

import dataclasses
import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.logs.test_reader import _plain_mcap
from tests.logs.test_recorder import meta, tick_messages
from tlswarm.logs.recorder import write_log
from tlswarm.wire import keys
from tlswarm.wire.messages import Event, Status

RUN = "info1"


def tlswarm(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "tlswarm.coordinator", *args],
        capture_output=True,
        text=True,
        timeout=60,
    )


@pytest.fixture(scope="module")
def run_log(tmp_path_factory):
    items = [(keys.meta_key(RUN), meta(RUN), 10)]
    for k in range(5):
        items += [(key, msg, 20 + int("/robot/1/" in key)) for key, msg in tick_messages(RUN, k)]
    final = {0: "satisfied", 1: "unsatisfiable"}
    for i, outcome in final.items():
        items.append(
            (
                keys.status_key(RUN, i),
                Status(
                    tick=5,
                    robot=i,
                    dfa_state=3,
                    verdict="good" if i == 0 else "bad",
                    outcome=outcome,
                    mode="idle",
                ),
                20 + i,
            )
        )
    items.append((keys.event_key(RUN), Event(tick=5, kind="end", detail="all decided"), 10))
    return write_log(tmp_path_factory.mktemp("info") / "run.mcap", RUN, items, flush_ticks=1)


def test_text_summary(run_log):
    done = tlswarm("info", str(run_log))
    assert done.returncode == 0, done.stderr
    out = done.stdout
    assert "ticks     5   messages" in out  # README "Ticks": the end tick
    assert "outcome   unsatisfied  (run ended at tick 5)" in out
    assert re.search(rf"^{keys.obs_key(RUN, 1)}\s+tlswarm\.Obs\s+5$", out, re.MULTILINE)
    lines = {line.split()[0]: line.split() for line in out.splitlines() if line.strip()}
    assert lines["0"][1:3] == ["satisfied", "5"]  # decided at tick 5
    assert lines["1"][1:3] == ["unsatisfiable", "5"]
    assert done.stderr == ""


def test_json_summary(run_log):
    done = tlswarm("info", str(run_log), "--json")
    assert done.returncode == 0, done.stderr
    facts = json.loads(done.stdout)
    assert facts["ticks"] == 5 and facts["complete"] is True and facts["warning"] is None
    assert facts["outcome"] == "unsatisfied"
    counts = {c["topic"]: c["count"] for c in facts["channels"]}
    assert counts[keys.clock_key(RUN)] == 5
    assert counts[keys.status_key(RUN, 0)] == 6
    assert sum(counts.values()) == facts["messages"]
    assert {c["topic"]: c["pids"] for c in facts["channels"]}[keys.cmd_key(RUN, 1)] == [21]
    assert [r["outcome"] for r in facts["robots"]] == ["satisfied", "unsatisfiable"]


def test_cut_log_is_read_with_a_warning(run_log, tmp_path):
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(run_log.read_bytes()[: len(run_log.read_bytes()) // 3])
    done = tlswarm("info", str(cut), "--json")
    assert done.returncode == 0, done.stderr
    facts = json.loads(done.stdout)
    assert facts["complete"] is False and 0 < facts["ticks"] < 6
    assert "warning: " in done.stderr and "log cut short" in done.stderr
    assert "survived" in done.stderr


@pytest.mark.parametrize("kind", ["random", "truncated", "foreign", "version", "missing"])
def test_bad_files_exit_2_without_traceback(kind, run_log, tmp_path):
    path = tmp_path / f"{kind}.mcap"
    expected = {
        "random": "not an MCAP file",
        "truncated": "truncated MCAP file, nothing readable",
        "foreign": "without tlswarm metadata",
        "version": "log format version '7' is not supported",
        "missing": "cannot open",
    }[kind]
    if kind == "random":
        path.write_bytes(np.random.default_rng(1).bytes(1000))
    elif kind == "truncated":
        path.write_bytes(run_log.read_bytes()[:13])
    elif kind == "foreign":
        _plain_mcap(path)
    elif kind == "version":
        _plain_mcap(path, {"format_version": "7"})
    done = tlswarm("info", str(path))
    assert done.returncode == 2
    assert "Traceback" not in done.stderr
    assert done.stderr.startswith("tlswarm info: ") and expected in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1
    assert done.stdout == ""


def _both_ways(log, monkeypatch):
    """``describe`` with its read of statuses from their bytes, and with every one decoded."""
    from tlswarm.coordinator.commands import info

    fast = info.describe(log)
    with monkeypatch.context() as m:
        m.setattr(info, "_statuses_at_once", lambda *_: False)
        slow = info.describe(log)
    return fast, slow


def test_statuses_read_from_their_bytes_say_what_decoding_says(run_log, tmp_path, monkeypatch):
    from tlswarm.coordinator.commands import info
    from tlswarm.logs.reader import open_log

    golden = Path(__file__).resolve().parents[1] / "data" / "golden.mcap"
    for path in (run_log, golden):
        fast, slow = _both_ways(open_log(path), monkeypatch)
        assert fast == slow
    # A robot that runs again after deciding (no robot does, but a log may say so), and one
    # whose last status is written with spaces (not the codec's bytes): the same facts.
    items = [(keys.meta_key(RUN), meta(RUN), 10)]
    outcomes = ["running", "satisfied", "running", "running", "failed"]
    for k, outcome in enumerate(outcomes):
        for i in (0, 1):
            status = Status(
                tick=k, robot=i, dfa_state=k, verdict="inconclusive", outcome=outcome, mode="idle"
            )
            items.append((keys.status_key(RUN, i), status, 20))
    path = write_log(tmp_path / "odd.mcap", RUN, items, flush_ticks=1)
    log = open_log(path)
    fast, slow = _both_ways(log, monkeypatch)
    assert fast == slow
    assert fast["robots"][0]["ticks"] == 4 and fast["robots"][0]["outcome"] == "failed"
    spaced = [row for row in log.rows if row[1] == keys.status_key(RUN, 1)][-1]
    text = json.dumps(json.loads(spaced[4]), indent=1).encode()
    assert not info._OUTCOME.search(text)
    edited = dataclasses.replace(
        log,
        rows=tuple((*row[:4], text) if row is spaced else row for row in log.rows),
    )
    fast, slow = _both_ways(edited, monkeypatch)
    assert fast == slow and fast["robots"][1]["dfa_state"] == 4


def test_reading_only_statuses_and_events_reports_the_whole_file(run_log, tmp_path):
    # `info` keeps only the status and event messages in memory; its counts, ticks and
    # message total must still be those of the file (here: described from a full read).
    from tlswarm.coordinator.commands import info
    from tlswarm.logs.reader import open_log

    golden = Path(__file__).resolve().parents[1] / "data" / "golden.mcap"
    cut = tmp_path / "cut.mcap"
    data = golden.read_bytes()
    cut.write_bytes(data[: len(data) * 2 // 3])
    for path in (run_log, golden, cut):
        full = json.loads(json.dumps(info.describe(open_log(path, warn=False))))
        done = tlswarm("info", str(path), "--json")
        assert done.returncode == 0, done.stderr
        assert json.loads(done.stdout) == full
        some = open_log(path, warn=False, topics=info._described)
        assert len(some.rows) < some.message_count == full["messages"]
