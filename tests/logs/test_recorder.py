"""The recorder as a real process on a real router: complete logs, SIGKILL, SIGTERM, stop."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import jsonschema
import pytest
from mcap.reader import make_reader

from tlswarm.logs.reader import CutLogWarning, open_log
from tlswarm.logs.recorder import RecorderConfig, RecorderError
from tlswarm.logs.recorder import main as recorder_main
from tlswarm.wire import keys
from tlswarm.wire.messages import Clock, Cmd, Control, Event, Meta, Obs, Share, Status
from tlswarm.wire.session import (
    BusFailure,
    close_session,
    declare_publisher,
    free_port,
    open_client,
    open_router,
    wait_for_tokens,
)

PERIOD = 0.25


def meta(run_id: str, robots=(0, 1)) -> Meta:
    return Meta(
        run_id=run_id,
        name="demo",
        seed=11,
        scenario='[run]\nname = "demo"\n',
        robots=tuple(robots),
        versions={"tlswarm": "test"},
        wall_started=time.time(),
        control_period=PERIOD,
    )


def tick_messages(run_id: str, k: int, robots=(0, 1)):
    """What one lockstep tick puts on the bus: (key, message) pairs."""
    yield keys.clock_key(run_id), Clock(tick=k, time=k * PERIOD)
    for i in robots:
        yield (
            keys.obs_key(run_id, i),
            Obs(
                tick=k, robot=i, pose=(i + 0.5, k * 0.1, 0.0), cell=(1, i + 1), neighbours=(1 - i,)
            ),
        )
    for i in robots:
        yield keys.share_key(run_id, i), Share(tick=k, robot=i, served=("a",) if k % 3 else ())
        yield (
            keys.status_key(run_id, i),
            Status(
                tick=k,
                robot=i,
                dfa_state=k % 2,
                verdict="inconclusive",
                outcome="running",
                mode="frontier",
                plan=((1, 1), (1, 2)),
                frontier=(2, 2),
                wall_planning_ms=0.25,
            ),
        )
        yield keys.cmd_key(run_id, i), Cmd(tick=k, robot=i, action="E")


class Bus:
    """A router, a publishing client, and recorder processes; everything closed at the end."""

    def __init__(self) -> None:
        self.router = open_router()
        self.client = open_client(self.router.endpoint)
        self.children: list[subprocess.Popen] = []
        self._pubs = {}

    def start_recorder(self, run_id: str, out: Path, *extra: str) -> subprocess.Popen:
        child = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "tlswarm.logs.recorder",
                "--router",
                self.router.endpoint,
                "--run-id",
                run_id,
                "--out",
                str(out),
                *extra,
            ],
            stderr=subprocess.PIPE,
            text=True,
        )
        self.children.append(child)
        wait_for_tokens(
            self.client,
            keys.alive_wildcard(run_id),
            [keys.alive_key(run_id, "recorder")],
            timeout_s=20.0,
        )
        return child

    def put(self, key: str, msg) -> None:
        if key not in self._pubs:
            self._pubs[key] = declare_publisher(self.client, key)
        self._pubs[key].put(msg)

    def close(self) -> None:
        for child in self.children:
            if child.poll() is None:
                os.kill(child.pid, signal.SIGKILL)
            child.wait(timeout=10)
            if child.stderr:
                child.stderr.close()
        close_session(self.client)
        self.router.close()


@pytest.fixture
def bus():
    b = Bus()
    yield b
    b.close()


def _validate_with_plain_mcap(path: Path) -> int:
    """An independent reading: mcap's own SeekingReader, each message against its stored schema."""
    n = 0
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics.message_count > 0
        validators = {}
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            assert channel.message_encoding == "json"
            assert schema.encoding == "jsonschema"
            if schema.id not in validators:
                doc = json.loads(schema.data)
                jsonschema.Draft202012Validator.check_schema(doc)
                assert doc["title"] == schema.name
                # Foxglove: a top-level object schema, and no external references.
                assert doc["type"] == "object" and b"$ref" not in schema.data
                validators[schema.id] = jsonschema.Draft202012Validator(doc)
            validators[schema.id].validate(json.loads(message.data))
            n += 1
    return n


def test_records_a_run_and_finishes_on_end_event(bus, tmp_path):
    run_id = "rec1"
    out = tmp_path / "run.mcap"
    recorder = bus.start_recorder(run_id, out)
    # Robot 1's channels come from another process, so the log must show two senders.
    script = textwrap.dedent(
        f"""
        import sys, time
        from tests.logs.test_recorder import tick_messages
        from tlswarm.wire.session import (
            open_client, declare_publisher, close_session, wait_for_tokens,
        )
        s = open_client({bus.router.endpoint!r})
        pubs = {{}}
        for k in range(10):
            for key, msg in tick_messages({run_id!r}, k, robots=(1,)):
                if "/robot/" not in key or key.endswith("/obs"):
                    continue  # the sim (the test process) sends clock and obs
                pubs.setdefault(key, declare_publisher(s, key)).put(msg)
        time.sleep(0.3)
        close_session(s)
        """
    )
    bus.put(keys.meta_key(run_id), meta(run_id))
    other = subprocess.Popen([sys.executable, "-c", script])
    bus.children.append(other)
    for k in range(10):
        for key, msg in tick_messages(run_id, k):
            if "/robot/1/" not in key or key.endswith("/obs"):
                bus.put(key, msg)
    assert other.wait(timeout=30) == 0
    bus.put(keys.event_key(run_id), Event(tick=9, kind="end", detail="all done"))
    assert recorder.wait(timeout=20) == 0, recorder.stderr.read()

    log = open_log(out)
    assert log.complete and log.warning is None
    assert log.run_id == run_id and log.seed == 11
    assert log.scenario == '[run]\nname = "demo"\n'
    assert log.metadata["end_reason"] == "end event"
    assert json.loads(log.metadata["versions"]) == {"tlswarm": "test"}
    assert "mcap" in json.loads(log.metadata["recorder_versions"])
    assert log.robots == (0, 1) and log.ticks == 9  # the end event's tick
    counts = {topic: info.count for topic, info in log.channels.items()}
    expected = {keys.meta_key(run_id): 1, keys.clock_key(run_id): 10, keys.event_key(run_id): 1}
    for i in (0, 1):
        for channel in ("obs", "share", "status", "cmd"):
            expected[keys.robot_key(run_id, i, channel)] = 10
    assert counts == expected
    # Process ids: the test process sent robot 0 and every obs, the child sent robot 1.
    assert log.pids[keys.obs_key(run_id, 1)] == (os.getpid(),)
    assert log.pids[keys.cmd_key(run_id, 0)] == (os.getpid(),)
    for channel in ("share", "status", "cmd"):
        assert log.pids[keys.robot_key(run_id, 1, channel)] == (other.pid,)
    # Order (tick, topic, sequence); sequences count per channel; payloads are what was sent.
    got = [(m.tick, m.topic, m.sequence) for m in log.messages()]
    assert got == sorted(got)
    by_topic = {}
    for m in log.messages():
        by_topic.setdefault(m.topic, []).append(m)
    for topic, items in by_topic.items():
        assert [m.sequence for m in items] == list(range(len(items))), topic
    sent = {(key, msg.tick): msg for k in range(10) for key, msg in tick_messages(run_id, k)}
    for m in log.messages():
        if (m.topic, m.tick) in sent:
            assert m.message == sent[(m.topic, m.tick)]
    assert _validate_with_plain_mcap(out) == len(log.records)


def test_log_time_is_simulated_time(bus, tmp_path):
    run_id = "rec2"
    out = tmp_path / "t.mcap"
    recorder = bus.start_recorder(run_id, out)
    bus.put(keys.meta_key(run_id), meta(run_id, robots=(0,)))
    for k in range(4):
        bus.put(keys.clock_key(run_id), Clock(tick=k, time=k * PERIOD))
    bus.put(keys.control_key(run_id), Control(tick=3, action="stop", reason="SIGINT"))
    assert recorder.wait(timeout=20) == 0
    with open(out, "rb") as f:
        times = [
            (json.loads(m.data)["tick"], m.log_time, m.publish_time)
            for _, c, m in make_reader(f).iter_messages()
            if c.topic.endswith("/clock")
        ]
    assert [(t, lt) for t, lt, _ in times] == [(k, round(k * PERIOD * 1e9)) for k in range(4)]
    assert all(abs(pt / 1e9 - time.time()) < 120 for _, _, pt in times)  # wall clock ns
    assert open_log(out).metadata["end_reason"] == "stop control"


def test_sigkill_leaves_a_log_readable_up_to_the_last_flush(bus, tmp_path):
    run_id = "rec3"
    out = tmp_path / "killed.mcap"
    recorder = bus.start_recorder(run_id, out, "--flush-ticks", "5", "--flush-seconds", "0.3")
    bus.put(keys.meta_key(run_id), meta(run_id))
    for k in range(12):
        for key, msg in tick_messages(run_id, k):
            bus.put(key, msg)
    time.sleep(1.5)  # > flush_seconds: everything so far is in flushed chunks
    for k in range(12, 14):  # these may or may not survive
        for key, msg in tick_messages(run_id, k):
            bus.put(key, msg)
    os.kill(recorder.pid, signal.SIGKILL)
    assert recorder.wait(timeout=10) == -signal.SIGKILL
    with pytest.warns(CutLogWarning, match=r"log cut short .* ticks 0-1[1-3] survived"):
        log = open_log(out)
    assert not log.complete
    assert log.ticks >= 12
    assert log.seed == 11 and log.scenario.startswith("[run]")
    survived = {(m.topic, m.tick): m.message for m in log.messages() if m.tick < 12}
    sent = {(key, msg.tick): msg for k in range(12) for key, msg in tick_messages(run_id, k)}
    assert survived.keys() >= sent.keys()
    assert all(survived[k] == v for k, v in sent.items())


def test_sigterm_finishes_the_file(bus, tmp_path):
    run_id = "rec4"
    out = tmp_path / "term.mcap"
    recorder = bus.start_recorder(run_id, out)
    bus.put(keys.meta_key(run_id), meta(run_id))
    for key, msg in tick_messages(run_id, 0):
        bus.put(key, msg)
    time.sleep(0.3)
    os.kill(recorder.pid, signal.SIGTERM)
    assert recorder.wait(timeout=10) == 0
    log = open_log(out)
    assert log.complete and log.metadata["end_reason"] == "SIGTERM"
    assert log.ticks == 0 and len(log.records) == 1 + len(list(tick_messages(run_id, 0)))


def test_unreachable_router_is_exit_3_without_traceback(tmp_path):
    import socket

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "tlswarm.logs.recorder",
            "--router",
            f"tcp/127.0.0.1:{port}",
            "--run-id",
            "x",
            "--out",
            str(tmp_path / "x.mcap"),
            "--connect-timeout",
            "0.5",
        ],
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert done.returncode == 3
    assert "Traceback" not in done.stderr
    assert done.stderr.strip().startswith("tlswarm recorder: cannot reach the Zenoh router")


# ---- main() in-process: every way out restores the handlers, the log is finished -------------


def _handlers() -> dict[int, object]:
    return {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}


def test_main_in_process_on_an_unreachable_router_finishes_the_log(tmp_path):
    before = _handlers()
    out = tmp_path / "x.mcap"
    config = RecorderConfig(
        router=f"tcp/127.0.0.1:{free_port()}", run_id="x", out=out, connect_timeout_s=0.5
    )
    with pytest.raises(BusFailure, match="cannot reach"):
        recorder_main(config)
    assert _handlers() == before
    log = open_log(out, warn=False)
    assert log.complete
    assert log.metadata["state"] == "complete"
    assert log.metadata["end_reason"] == "recorder error"


def test_main_in_process_on_an_out_path_it_cannot_write(tmp_path):
    before = _handlers()
    folder = tmp_path / "a-folder.mcap"
    folder.mkdir()
    config = RecorderConfig(router="tcp/127.0.0.1:7447", run_id="x", out=folder)
    with pytest.raises(RecorderError, match="cannot write the log"):
        recorder_main(config)
    assert _handlers() == before
