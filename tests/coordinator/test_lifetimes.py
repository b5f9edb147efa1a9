"""Lifetimes of an in-process `run`: whatever way it ends, the SIGINT/SIGTERM handlers are the
ones from before, its temporary folder is gone, its router is closed and no child is left."""

from __future__ import annotations

import json
import os
import signal
import socket
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import psutil
import pytest
import zenoh

from tlswarm.coordinator.host import HostConfig
from tlswarm.coordinator.host import main as host_main
from tlswarm.coordinator.launch import JOIN_KEY, WORKDIR_PREFIX, RunConfig, run
from tlswarm.core.errors import RuntimeFailure, TlswarmError
from tlswarm.wire import keys
from tlswarm.wire.messages import Event
from tlswarm.wire.session import BusFailure, Router, declare_publisher, free_port, open_router

DATA = Path(__file__).resolve().parents[1] / "data"
SIGNALS = (signal.SIGINT, signal.SIGTERM)


def _children() -> dict[int, str]:
    found = {}
    for proc in psutil.Process().children(recursive=True):
        try:
            found[proc.pid] = " ".join(proc.cmdline())
        except psutil.Error:
            continue  # gone meanwhile
    return found


def _ours(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.startswith(WORKDIR_PREFIX))


@pytest.fixture
def tmp_root(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[Path]:
    """A private tempfile.gettempdir() (the shared box's /tmp has other sessions' folders);
    after the test: the handlers, temporary folders and children are as they were before."""
    root = tmp_path / "tmp"
    root.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(root))
    assert tempfile.gettempdir() == str(root)
    handlers = {s: signal.getsignal(s) for s in SIGNALS}
    children = _children()
    yield root
    assert {s: signal.getsignal(s) for s in SIGNALS} == handlers, "signal handlers not restored"
    assert _ours(root) == [], "a temporary folder of the run is left"
    left = {pid: cmd for pid, cmd in _children().items() if pid not in children}
    for pid in left:  # clean up before failing, only what this test started
        psutil.Process(pid).kill()
    assert not left, f"child processes left: {left}"


def _config(tmp_path: Path, **kwargs: object) -> RunConfig:
    base: dict[str, object] = {
        "scenario": str(DATA / "three.toml"),
        "out_dir": str(tmp_path / "runs"),
        "progress": False,
    }
    base.update(kwargs)
    return RunConfig(**base)  # type: ignore[arg-type]


def _port_is_free(port: int) -> bool:
    """Nothing listens on 127.0.0.1:port (a connection is refused). Binding would not tell:
    the router's closed connections may sit in TIME_WAIT on the port for a minute."""
    with socket.socket() as sock:
        try:
            sock.connect(("127.0.0.1", port))
        except ConnectionRefusedError:
            return True
    return False


def test_bad_scenario_starts_nothing(tmp_root: Path, tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text((DATA / "three.toml").read_text().replace("seed = 5", "seed = 5\nspeed = 1"))
    with pytest.raises(TlswarmError, match=r"\[run\] speed: unknown key"):
        run(_config(tmp_path, scenario=str(bad)))
    assert not (tmp_path / "runs").exists()


def test_port_in_use(tmp_root: Path, tmp_path: Path) -> None:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        sock.listen()
        port = sock.getsockname()[1]
        with pytest.raises(BusFailure, match="already in use"):
            run(_config(tmp_path, port=port))


def test_out_folder_that_cannot_exist(tmp_root: Path, tmp_path: Path) -> None:
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    # Refused at the front door, before any process (issue 19 part 1).
    with pytest.raises(
        TlswarmError, match=r"--out: .*a-file/runs is under .*a-file, which is a file"
    ):
        run(_config(tmp_path, out_dir=str(blocker / "runs")))
    with pytest.raises(TlswarmError, match=r"--log: .*a-file/x is under .*a-file, which is a file"):
        run(_config(tmp_path, log_path=str(blocker / "x" / "run.mcap")))


def test_remote_robot_out_of_range(tmp_root: Path, tmp_path: Path) -> None:
    with pytest.raises(TlswarmError, match=r"--remote 7: the scenario has robots 0\.\.2"):
        run(_config(tmp_path, remote_robots=frozenset({7})))


def test_recorder_that_cannot_start(tmp_root: Path, tmp_path: Path) -> None:
    # A log path the launch's checks pass (its folder exists) but no process can create, even
    # as root: the recorder (a real child) exits with code 2 at start-up, after the router is
    # open and the children's folder is made. (A folder as --log is refused at the front door.)
    port = free_port()
    with pytest.raises(RuntimeFailure, match="the recorder process exited with code 2"):
        run(_config(tmp_path, log_path="/proc/tlswarm-lifetimes-test.mcap", port=port))
    assert _port_is_free(port), "the router still listens"


def test_sigint_during_start_up(tmp_root: Path, tmp_path: Path) -> None:
    """A Ctrl-C while the processes start: the run's handler takes it (no KeyboardInterrupt),
    the run stops with a clear error and every child is reaped."""
    before = set(_children())

    def interrupt() -> None:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            if any(
                "tlswarm.logs.recorder" in cmd
                for pid, cmd in _children().items()
                if pid not in before
            ):
                os.kill(os.getpid(), signal.SIGINT)
                return
            time.sleep(0.02)

    thread = threading.Thread(target=interrupt, daemon=True)
    thread.start()
    with pytest.raises(RuntimeFailure, match=r"interrupted \(SIGINT\) while starting"):
        run(_config(tmp_path))
    thread.join(timeout=5)


def test_sim_death_mid_run(tmp_root: Path, tmp_path: Path) -> None:
    """The sim killed once ticks flow: RuntimeFailure, and still nothing is left behind."""
    before = set(_children())
    killed: list[int] = []

    def on_progress(tick: int, _failed: int, _elapsed: float) -> None:
        if tick < 2 or killed:
            return
        for pid, cmd in _children().items():
            if pid not in before and "-m tlswarm.sim " in cmd:
                psutil.Process(pid).kill()
                killed.append(pid)

    port = free_port()
    with pytest.raises(RuntimeFailure, match="the sim process died"):
        run(_config(tmp_path, port=port, max_ticks=300), on_progress=on_progress)
    assert len(killed) == 1
    assert _port_is_free(port), "the router still listens"


def test_orderly_end(tmp_root: Path, tmp_path: Path) -> None:
    result = run(_config(tmp_path))
    assert result.ended == "every live robot is done"
    assert result.ticks > 0 and not result.interrupted and not result.failed_robots
    assert result.log.is_file()


# ---- `tlswarm host` -------------------------------------------------------------------------


def _offering(router: Router, offer: dict[str, object]) -> zenoh.Queryable[None]:
    """A stand-in for the coordinator's join queryable on a real router."""

    def on_query(query: zenoh.Query) -> None:
        query.reply(query.key_expr, json.dumps(offer).encode())

    return router.session.declare_queryable(JOIN_KEY, on_query)


def _offer(robots: list[int]) -> dict[str, object]:
    scenario = (DATA / "three.toml").read_text()
    return {"run_id": "life-1", "scenario": scenario, "seed": 5, "max_ticks": 50, "robots": robots}


def test_host_without_a_run(tmp_root: Path) -> None:
    with open_router() as router, pytest.raises(RuntimeFailure, match="no run answered"):
        host_main(HostConfig(connect=router.endpoint, robots=frozenset({0}), join_timeout=1.0))


def test_host_asked_for_robots_the_run_does_not_offer(tmp_root: Path) -> None:
    expected = r"--robots: robots \[0, 1\] are not remote"
    with (
        open_router() as router,
        _offering(router, _offer([2])),
        pytest.raises(TlswarmError, match=expected),
    ):
        host_main(HostConfig(connect=router.endpoint, robots=frozenset({0, 1})))


def test_host_ends_its_robots_on_the_runs_end(tmp_root: Path) -> None:
    """The host spawns its robot, then the run's end Event arrives: the robot is reaped."""
    before = set(_children())
    done = threading.Event()
    with open_router() as router, _offering(router, _offer([1])):
        events = declare_publisher(router.session, keys.event_key("life-1"))

        def end_when_the_robot_runs() -> None:
            while not done.wait(0.2):
                if any(
                    "tlswarm.agents.robot" in c for p, c in _children().items() if p not in before
                ):
                    events.put(Event(tick=0, kind="end", robot=None, detail="test"))

        thread = threading.Thread(target=end_when_the_robot_runs, daemon=True)
        thread.start()
        try:
            assert host_main(HostConfig(connect=router.endpoint, robots=frozenset({1}))) == 0
        finally:
            done.set()
            thread.join(timeout=5)
            events.undeclare()
