"""The sim process on real loopback Zenoh: lockstep, ends, failures, stop, bad input, reaping."""

from __future__ import annotations

import contextlib
import itertools
import queue
import signal
import subprocess
import sys
import threading
import time
import uuid
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from tlswarm.core.errors import RuntimeFailure
from tlswarm.sim import checks
from tlswarm.sim.process import ObsEncoder, SimConfig
from tlswarm.sim.process import main as sim_main
from tlswarm.sim.world import make_noise
from tlswarm.wire import keys
from tlswarm.wire.codec import decode, dumps, encode
from tlswarm.wire.messages import Clock, Cmd, Event, Obs
from tlswarm.wire.session import (
    BusFailure,
    close_session,
    declare_publisher,
    declare_token,
    free_port,
    open_client,
    open_router,
    wait_for_tokens,
    watch_liveliness,
)

ROOT = Path(__file__).resolve().parents[2]

SCENARIO = """
[run]
name = "mini"
seed = {seed}
max_ticks = {max_ticks}
control_period = 0.1
deadline = {deadline}

[world]
map = \"\"\"
#######
#a....#
#..#.b#
#######
\"\"\"

[labels]
a = "sample"
b = "base"

[task]
formula = "F sample"

[sensing]
range = 2
false_positive = 0.1
false_negative = 0.1

[motion]
slip = 0.2

[[robot]]
start = [1, 1]
comm_range = 3

[[robot]]
start = [2, 4]
comm_range = 3
"""

Policy = Callable[[Obs], Cmd | None]


def shuttle(obs: Obs) -> Cmd:
    """Walk E and W along the top corridor (deterministic from the obs alone)."""
    return Cmd(tick=obs.tick, robot=obs.robot, action="E" if obs.tick % 4 < 2 else "W")


class Robots:
    """The test acting as robot processes: a real client session, tokens, Cmd answers."""

    def __init__(self, endpoint: str, run_id: str, ids: list[int], policy: Policy) -> None:
        self.session = open_client(endpoint)
        self.run_id = run_id
        self.policy = policy
        self.obs: dict[int, list[Obs]] = {i: [] for i in ids}
        self.obs_bytes: list[bytes] = []
        self.clocks: list[Clock] = []
        self.events: list[Event] = []
        self.ended = threading.Event()
        self._work: queue.Queue = queue.Queue()
        self._subs = [
            self.session.declare_subscriber(
                keys.obs_key(run_id, i), lambda s: self._work.put(("obs", s.payload.to_bytes()))
            )
            for i in ids
        ]
        self._subs.append(
            self.session.declare_subscriber(
                keys.clock_key(run_id), lambda s: self._work.put(("clock", s.payload.to_bytes()))
            )
        )
        self._subs.append(
            self.session.declare_subscriber(
                keys.event_key(run_id), lambda s: self._work.put(("event", s.payload.to_bytes()))
            )
        )
        self.cmd = {i: declare_publisher(self.session, keys.cmd_key(run_id, i)) for i in ids}
        self.control = declare_publisher(self.session, keys.control_key(run_id))
        self.tokens = {
            i: declare_token(self.session, keys.alive_key(run_id, "robot", i)) for i in ids
        }
        self._thread = threading.Thread(target=self._answer, daemon=True)
        self._thread.start()

    def _answer(self) -> None:
        # Answers come from this thread, not from Zenoh's callback threads.
        while True:
            kind, data = self._work.get()
            if kind == "quit":
                return
            if kind == "obs":
                self.obs_bytes.append(data)
                obs = decode(Obs, data)
                self.obs[obs.robot].append(obs)
                cmd = self.policy(obs)
                if cmd is not None:
                    self.cmd[obs.robot].put(cmd)
            elif kind == "clock":
                self.clocks.append(decode(Clock, data))
            elif kind == "event":
                event = decode(Event, data)
                self.events.append(event)
                if event.kind == "end":
                    self.ended.set()

    def start(self, sim_timeout: float = 30.0) -> None:
        wait_for_tokens(
            self.session,
            keys.alive_wildcard(self.run_id),
            [keys.alive_key(self.run_id, "sim", 0)],
            timeout_s=sim_timeout,
        )
        # Raw bytes: the coordinator's go signal, whatever wire.messages.Control allows today.
        self.control.put_bytes(dumps({"tick": 0, "action": "start", "reason": ""}))

    def stop(self, reason: str) -> None:
        self.control.put_bytes(dumps({"tick": 0, "action": "stop", "reason": reason}))

    def drop_token(self, robot: int) -> None:
        self.tokens.pop(robot).undeclare()

    def close(self) -> None:
        self._work.put(("quit", b""))
        self._thread.join(timeout=5)
        for sub in self._subs:
            with contextlib.suppress(Exception):
                sub.undeclare()
        close_session(self.session)


@pytest.fixture
def router():
    with open_router() as r:
        yield r


@pytest.fixture
def procs():
    """Every sim process a test starts; killed by PID and reaped at teardown, whatever happens."""
    started: list[subprocess.Popen] = []
    yield started
    for proc in started:
        if proc.poll() is None:
            proc.kill()
        proc.wait(timeout=10)


def spawn_sim(procs, tmp_path, endpoint, run_id, *, seed=3, max_ticks=12, deadline=2.0, extra=()):
    path = tmp_path / f"{run_id}.toml"
    path.write_text(SCENARIO.format(seed=seed, max_ticks=max_ticks, deadline=deadline))
    cmd = [sys.executable, "-m", "tlswarm.sim", "--router", endpoint, "--run-id", run_id]
    cmd += ["--scenario", str(path), *extra]
    proc = subprocess.Popen(
        cmd, cwd=ROOT, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )
    procs.append(proc)
    return proc


def run_once(router, procs, tmp_path, policy, *, ids=(0, 1), timeout=40.0, **kw):
    run_id = f"t-{uuid.uuid4().hex[:8]}"
    robots = Robots(router.endpoint, run_id, list(ids), policy)
    try:
        proc = spawn_sim(procs, tmp_path, router.endpoint, run_id, **kw)
        robots.start()
        assert robots.ended.wait(timeout), "no end event"
        _, err = proc.communicate(timeout=15)
        time.sleep(0.05)  # let the answer thread take the last samples off the queue
        return robots, proc.returncode, err.decode()
    finally:
        robots.close()


def check_clocks(robots: Robots, last: int) -> None:
    assert [c.tick for c in robots.clocks] == list(range(last + 1))
    assert [c.final for c in robots.clocks] == [False] * last + [True]
    assert robots.clocks[-1].time == pytest.approx(last * 0.1)


def test_lockstep_runs_to_max_ticks_and_ends_with_event_end(router, procs, tmp_path):
    robots, code, err = run_once(router, procs, tmp_path, shuttle, max_ticks=12)
    assert code == 0, err
    check_clocks(robots, 12)
    (end,) = [e for e in robots.events if e.kind == "end"]
    assert end.tick == 12 and end.detail == "max_ticks 12 reached"
    assert not [e for e in robots.events if e.kind == "robot_failed"]
    for i in (0, 1):
        got = robots.obs[i]
        assert [o.tick for o in got] == list(range(13))
        assert all(o.neighbours == ((1,) if i == 0 else (0,)) or o.neighbours == () for o in got)
    # Robot 0 moves along row 1 only by E/W steps of one cell (or slips).
    cells = [o.cell for o in robots.obs[0]]
    for a, b in itertools.pairwise(cells):
        assert a[0] == b[0] == 1 and abs(a[1] - b[1]) <= 1


def test_two_runs_with_one_seed_give_identical_obs_bytes(router, procs, tmp_path):
    first, code1, _ = run_once(router, procs, tmp_path, shuttle, max_ticks=10, seed=5)
    second, code2, _ = run_once(router, procs, tmp_path, shuttle, max_ticks=10, seed=5)
    assert code1 == code2 == 0
    assert sorted(first.obs_bytes) == sorted(second.obs_bytes)
    for i in (0, 1):
        assert first.obs[i] == second.obs[i]
    assert len(first.obs_bytes) == 22


def test_the_run_ends_when_every_robot_is_done(router, procs, tmp_path):
    def policy(obs: Obs) -> Cmd:
        return Cmd(tick=obs.tick, robot=obs.robot, action="stay", done=obs.tick >= 3)

    robots, code, err = run_once(router, procs, tmp_path, policy, max_ticks=50)
    assert code == 0, err
    check_clocks(robots, 4)
    assert robots.events[-1].kind == "end"
    assert robots.events[-1].detail == "every live robot is done"


def test_a_robot_that_stops_answering_is_declared_failed_after_the_deadline(
    router, procs, tmp_path
):
    def policy(obs: Obs) -> Cmd | None:
        if obs.robot == 1 and obs.tick >= 3:
            return None
        return shuttle(obs)

    started = time.monotonic()
    robots, code, err = run_once(router, procs, tmp_path, policy, max_ticks=8, deadline=0.5)
    assert code == 0, err
    failed = [e for e in robots.events if e.kind == "robot_failed"]
    assert [(e.tick, e.robot) for e in failed] == [(3, 1)]
    assert "within 0.5 s" in failed[0].detail
    assert [o.tick for o in robots.obs[1]] == [0, 1, 2, 3]  # no obs once failed
    assert [o.failed for o in robots.obs[0]] == [()] * 4 + [(1,)] * 5
    assert all(o.neighbours == () for o in robots.obs[0][4:])
    assert robots.events[-1].detail == "max_ticks 8 reached"
    assert time.monotonic() - started < 30


def test_a_robot_whose_token_vanishes_is_declared_failed_at_once(router, procs, tmp_path):
    holder: dict[str, Robots] = {}

    def policy(obs: Obs) -> Cmd | None:
        if obs.robot == 1 and obs.tick == 2:
            holder["robots"].drop_token(1)
            return None
        if obs.robot == 1 and obs.tick > 2:
            return None
        return shuttle(obs)

    run_id = f"t-{uuid.uuid4().hex[:8]}"
    robots = Robots(router.endpoint, run_id, [0, 1], policy)
    holder["robots"] = robots
    try:
        # A 20 s deadline: only the lost token can explain a quick failure.
        proc = spawn_sim(procs, tmp_path, router.endpoint, run_id, max_ticks=6, deadline=20.0)
        robots.start()
        began = time.monotonic()
        assert robots.ended.wait(30)
        assert time.monotonic() - began < 15
        proc.communicate(timeout=15)
        assert proc.returncode == 0
    finally:
        robots.close()
    failed = [e for e in robots.events if e.kind == "robot_failed"]
    assert [(e.tick, e.robot, e.detail) for e in failed] == [(2, 1, "liveliness token lost")]
    assert robots.obs[0][-1].failed == (1,)


def test_control_stop_ends_the_run(router, procs, tmp_path):
    holder: dict[str, Robots] = {}

    def policy(obs: Obs) -> Cmd | None:
        if obs.tick == 2:
            if obs.robot == 0:
                holder["robots"].stop("test over")
            return None
        return shuttle(obs)

    run_id = f"t-{uuid.uuid4().hex[:8]}"
    robots = Robots(router.endpoint, run_id, [0, 1], policy)
    holder["robots"] = robots
    try:
        proc = spawn_sim(procs, tmp_path, router.endpoint, run_id, max_ticks=50, deadline=20.0)
        robots.start()
        assert robots.ended.wait(15)
        proc.communicate(timeout=15)
        assert proc.returncode == 0
    finally:
        robots.close()
    assert robots.events[-1].detail == "stopped: test over"
    assert not [e for e in robots.events if e.kind == "robot_failed"]
    check_clocks(robots, 3)


def test_sigterm_ends_the_run_in_order(router, procs, tmp_path):
    run_id = f"t-{uuid.uuid4().hex[:8]}"
    robots = Robots(router.endpoint, run_id, [0, 1], lambda obs: None)  # never answers
    try:
        proc = spawn_sim(procs, tmp_path, router.endpoint, run_id, max_ticks=50, deadline=30.0)
        robots.start()
        deadline = time.monotonic() + 15
        while len(robots.obs[0]) < 1 and time.monotonic() < deadline:
            time.sleep(0.02)
        proc.send_signal(signal.SIGTERM)
        assert robots.ended.wait(10)
        proc.communicate(timeout=10)
        assert proc.returncode == 0
    finally:
        robots.close()
    assert robots.events[-1].detail == "stopped: SIGTERM"
    assert robots.clocks[-1].final


def test_bad_scenario_gives_one_message_and_exit_2(procs, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[run]\nname = "x"\nbogus = 1\n[world]\nmap = "#.#"\n')
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "tlswarm.sim",
            "--router",
            "tcp/127.0.0.1:9",
            "--run-id",
            "r",
            "--scenario",
            str(bad),
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("tlswarm sim: ") and "bogus" in lines[0]
    assert "Traceback" not in proc.stderr


def test_no_router_gives_exit_3_and_no_start_gives_exit_3(router, procs, tmp_path):
    path = tmp_path / "ok.toml"
    path.write_text(SCENARIO.format(seed=1, max_ticks=5, deadline=1.0))
    base = [sys.executable, "-m", "tlswarm.sim", "--run-id", "r1", "--scenario", str(path)]
    nobody = subprocess.run(
        [*base, "--router", f"tcp/127.0.0.1:{free_port()}"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert nobody.returncode == 3, nobody.stderr
    assert "Traceback" not in nobody.stderr and "cannot reach" in nobody.stderr
    silent = subprocess.run(
        [*base, "--router", router.endpoint, "--start-timeout", "1"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert silent.returncode == 3, silent.stderr
    assert "no Control 'start'" in silent.stderr and "Traceback" not in silent.stderr


@pytest.mark.parametrize("noise", [0.0, 0.2])
def test_the_fast_obs_encoder_gives_the_codec_bytes(noise):
    world = checks.demo_world(noise=noise)
    streams = make_noise(1, [r.id for r in world.robots])
    state, obs = world.reset(streams)
    encoder, rng, seen = ObsEncoder(), np.random.default_rng(0), list(obs)
    for k in range(150):
        acts = {i: str(rng.choice(["N", "S", "E", "W", "serve"])) for i in state.live}
        fail = [3] if k == 70 else []
        for i in fail:
            acts.pop(i, None)
        state, obs = world.step(state, acts, streams, fail=fail, serve={0: ["a"], 1: ["b"]})
        seen.extend(obs)
    assert any(o.failed for o in seen) and any(o.neighbours for o in seen)
    for o in seen:
        assert encoder.encode(o) == encode(o)
        assert decode(Obs, encoder.encode(o)) == o


# ---- main() in-process: every way out restores the handlers and releases the bus ------------


def _handlers() -> dict[int, object]:
    return {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}


def test_main_in_process_without_a_router_restores_the_handlers(tmp_path):
    path = tmp_path / "ok.toml"
    path.write_text(SCENARIO.format(seed=1, max_ticks=5, deadline=1.0))
    before = _handlers()
    config = SimConfig(router=f"tcp/127.0.0.1:{free_port()}", run_id="r1", scenario=path)
    with pytest.raises(BusFailure, match="cannot reach"):
        sim_main(config)
    assert _handlers() == before


@pytest.mark.parametrize("started", [False, True], ids=["no-start", "lockstep"])
def test_main_in_process_releases_its_token_and_handlers(router, tmp_path, started):
    """No Control 'start' (an error) or a whole lockstep (an orderly end): either way the
    handlers from before are back and the sim's token has left the router."""
    run_id = f"inproc-{uuid.uuid4().hex[:6]}"
    path = tmp_path / "ok.toml"
    path.write_text(SCENARIO.format(seed=1, max_ticks=5, deadline=2.0))
    changes: queue.Queue[bool] = queue.Queue()
    sim_key = keys.alive_key(run_id, "sim", 0)
    watcher = watch_liveliness(router.session, sim_key, lambda _key, alive: changes.put(alive))
    robots = Robots(router.endpoint, run_id, [0, 1], shuttle) if started else None
    starter = threading.Thread(target=robots.start, daemon=True) if robots else None
    before = _handlers()
    config = SimConfig(router=router.endpoint, run_id=run_id, scenario=path, start_timeout=2.0)
    try:
        if starter is not None:
            starter.start()
            assert sim_main(config) == 0
            assert robots is not None and robots.ended.wait(10)
        else:
            with pytest.raises(RuntimeFailure, match="no Control 'start'"):
                sim_main(config)
        assert _handlers() == before
        assert changes.get(timeout=10) is True
        assert changes.get(timeout=10) is False, "the sim's token outlived main()"
    finally:
        watcher.undeclare()
        if starter is not None:
            starter.join(timeout=10)
        if robots is not None:
            robots.close()
