"""Reading logs: tick order, decoding, every cut of a file, and each kind of bad input."""

from __future__ import annotations

import json
import os
import warnings
from pathlib import Path

import numpy as np
import pytest
from mcap.writer import Writer

from tests.logs.test_recorder import meta, tick_messages
from tlswarm.logs.reader import CutLogWarning, LogError, open_log
from tlswarm.logs.recorder import write_log
from tlswarm.wire import keys
from tlswarm.wire.messages import Clock, Event, Obs, Status

RUN = "rd1"


def _samples(ticks: int, *, shuffle: np.random.Generator | None = None):
    items = [(keys.meta_key(RUN), meta(RUN), 100)]
    for k in range(ticks):
        items += [
            (key, msg, 200 if "/robot/1/" in key else 100) for key, msg in tick_messages(RUN, k)
        ]
    items.append((keys.event_key(RUN), Event(tick=ticks - 1, kind="end"), 100))
    if shuffle is not None:
        # Messages of neighbouring ticks may arrive interleaved; the reader sorts them.
        body = items[1:]
        order = shuffle.permutation(len(body))
        items = [items[0], *[body[i] for i in order]]
    return items


@pytest.fixture(scope="module")
def full_log(tmp_path_factory) -> Path:
    return write_log(tmp_path_factory.mktemp("logs") / "full.mcap", RUN, _samples(8), flush_ticks=2)


def test_complete_log_in_tick_order(tmp_path):
    path = write_log(tmp_path / "a.mcap", RUN, _samples(6, shuffle=np.random.default_rng(3)))
    log = open_log(path)
    assert log.complete and log.warning is None
    keys_in_order = [(m.tick, m.topic, m.sequence) for m in log.messages()]
    assert keys_in_order == sorted(keys_in_order)
    assert log.ticks == 5 and log.last_tick == 5  # README "Ticks": the last tick, K
    assert log.robots == (0, 1)
    assert log.pids[keys.cmd_key(RUN, 1)] == (200,)
    assert log.pids[keys.cmd_key(RUN, 0)] == (100,)
    clocks = [m.message for m in log.messages(keys.clock_key(RUN))]
    assert clocks == [Clock(tick=k, time=k * 0.25) for k in range(6)]
    statuses = list(log.messages(log.topics("status", robot=1), decode="dict"))
    assert all(isinstance(m.message, dict) and m.message["robot"] == 1 for m in statuses)
    assert len(statuses) == 6
    obs = next(iter(log.messages(keys.obs_key(RUN, 0))))
    assert isinstance(obs.message, Obs) and obs.message.neighbours == (1,)
    assert log.meta["control_period"] == 0.25
    assert list(log.messages([])) == []
    assert log.topics("event") == [keys.event_key(RUN)]


def test_every_cut_of_a_log_reads_a_prefix_or_fails_cleanly(full_log):
    whole = open_log(full_log)
    data = full_log.read_bytes()
    reference = {(r.topic, r.sequence): r.data for r in whole.records}
    cut_dir = full_log.parent / "cuts"
    cut_dir.mkdir(exist_ok=True)
    readable = 0
    step = max(1, len(data) // 150)
    for n in range(0, len(data), step):
        path = cut_dir / f"cut{n}.mcap"
        path.write_bytes(data[:n])
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("error", CutLogWarning)
                try:
                    log = open_log(path)
                    assert n == len(data)
                    continue
                except CutLogWarning:
                    pass
            log = open_log(path, warn=False)
        except LogError as error:
            assert "\n" not in str(error)
            assert "truncated" in str(error) or "not an MCAP file" in str(error), str(error)
            continue
        readable += 1
        assert not log.complete and "log cut short" in log.warning
        for r in log.records:
            assert reference[(r.topic, r.sequence)] == r.data
        # Flushes every 2 ticks: what survives is whole ticks except possibly the last 3.
        if log.records:
            last = log.records[-1].tick
            got = {(r.topic, r.sequence) for r in log.records if r.tick < last - 2}
            want = {(r.topic, r.sequence) for r in whole.records if r.tick < last - 2}
            assert got == want
        path.unlink()
    assert readable > 10


def test_cut_warning_says_how_many_ticks_survived(full_log, tmp_path):
    data = full_log.read_bytes()
    path = tmp_path / "cut.mcap"
    path.write_bytes(data[: int(len(data) * 0.4)])
    with pytest.warns(CutLogWarning, match=r"ticks 0-\d survived"):
        log = open_log(path)
    assert 0 < log.ticks < 8


def test_random_bytes_are_not_an_mcap_file(tmp_path):
    path = tmp_path / "noise.mcap"
    path.write_bytes(np.random.default_rng(7).bytes(4096))
    with pytest.raises(LogError, match=r"noise\.mcap: not an MCAP file"):
        open_log(path)
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    with pytest.raises(LogError, match="not an MCAP file"):
        open_log(empty)


@pytest.mark.parametrize("n", [3, 8, 12, 20])
def test_truncated_header(full_log, tmp_path, n):
    path = tmp_path / "head.mcap"
    path.write_bytes(full_log.read_bytes()[:n])
    with pytest.raises(LogError, match="truncated MCAP file, nothing readable"):
        open_log(path)


def _plain_mcap(path: Path, metadata: dict[str, str] | None = None) -> Path:
    with open(path, "wb") as f:
        writer = Writer(f)
        writer.start(profile="", library="some-other-tool")
        schema = writer.register_schema(name="Foo", encoding="jsonschema", data=b"{}")
        channel = writer.register_channel(topic="/foo", message_encoding="json", schema_id=schema)
        writer.add_message(channel_id=channel, log_time=0, publish_time=0, data=b"{}")
        if metadata is not None:
            writer.add_metadata("tlswarm", metadata)
        writer.finish()
    return path


def test_mcap_from_another_tool(tmp_path):
    path = _plain_mcap(tmp_path / "other.mcap")
    with pytest.raises(LogError, match=r"without tlswarm metadata .*some-other-tool"):
        open_log(path)


def test_incompatible_format_version(tmp_path):
    path = _plain_mcap(tmp_path / "future.mcap", {"format_version": "2", "run_id": "x"})
    with pytest.raises(LogError, match="log format version '2' is not supported"):
        open_log(path)


def test_missing_file_and_directory(tmp_path):
    with pytest.raises(LogError, match="cannot open"):
        open_log(tmp_path / "nope.mcap")
    with pytest.raises(LogError, match="cannot open"):
        open_log(tmp_path)


def test_log_written_before_meta_still_records_everything(tmp_path):
    # No Meta at all: the recorder falls back to the default period and says so.
    items = [
        (
            keys.status_key(RUN, 0),
            Status(tick=k, robot=0, dfa_state=0, verdict="good", outcome="satisfied", mode="idle"),
            os.getpid(),
        )
        for k in range(3)
    ]
    log = open_log(write_log(tmp_path / "nometa.mcap", RUN, items))
    assert log.metadata["warning"] == "no Meta message was received"
    assert [m.tick for m in log.messages()] == [0, 1, 2]
    assert log.meta is None


def test_skipped_payloads_are_counted(tmp_path):
    items = [
        (keys.meta_key(RUN), meta(RUN), 1),
        (keys.clock_key(RUN), b"not json", 1),
        (keys.clock_key(RUN), Clock(tick=0, time=0.0), 1),
    ]
    log = open_log(write_log(tmp_path / "skip.mcap", RUN, items))
    assert json.loads(log.metadata["skipped"]) == {keys.clock_key(RUN): 1}
    assert [m.topic for m in log.messages()] == [keys.clock_key(RUN), keys.meta_key(RUN)]
