"""Launch and supervise one run: router, recorder, sim and robot processes, clean shutdown."""

from __future__ import annotations

import contextlib
import datetime as dt
import importlib.metadata
import os
import queue
import signal
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from tlswarm.agents.scenario import load_scenario
from tlswarm.coordinator.teams import check_team
from tlswarm.core.errors import RuntimeFailure, TlswarmError
from tlswarm.core.scenario import Scenario
from tlswarm.wire import keys
from tlswarm.wire.codec import decode, dumps
from tlswarm.wire.messages import Clock, Control, Event, Meta
from tlswarm.wire.session import check_endpoint, declare_publisher, open_router, watch_liveliness

# Seconds to wait for every process's liveliness token: Python start-up (numpy, scipy, zenoh)
# of N processes on 2 cores is the dominant cost.
TOKEN_BASE_S = 30.0
TOKEN_PER_PROCESS_S = 1.5
STOP_GRACE_S = 3.0
# `tlswarm host` asks this key (a queryable of the coordinator) for the run to join.
JOIN_KEY = "tlswarm/join"
_PACKAGES = ("tlswarm", "eclipse-zenoh", "mcap", "numpy", "scipy", "networkx", "pymunk")


@dataclass(frozen=True)
class RunConfig:
    scenario: str
    out_dir: str = "runs"
    seed: int | None = None
    max_ticks: int | None = None
    port: int | None = None
    run_id: str | None = None
    log_path: str | None = None
    progress: bool = True
    # Multi-host: the router's listen endpoint (loopback by default), and the robots that
    # join from other hosts with `tlswarm host` instead of being spawned here.
    listen: str | None = None
    remote_robots: frozenset[int] = frozenset()
    join_timeout: float = 120.0


@dataclass
class Child:
    role: str
    index: int
    proc: subprocess.Popen
    stderr_path: Path

    @property
    def name(self) -> str:
        return self.role if self.role != "robot" else f"robot {self.index}"

    def stderr_tail(self, lines: int = 5) -> str:
        try:
            text = self.stderr_path.read_text(errors="replace").strip().splitlines()
        except OSError:
            return ""
        return " | ".join(text[-lines:])


@dataclass
class RunResult:
    scenario: Scenario
    log: Path
    run_id: str
    ticks: int = 0
    ended: str = ""
    failure: str | None = None
    failed_robots: dict[int, str] = field(default_factory=dict)
    wall_s: float = 0.0
    interrupted: bool = False


def package_versions() -> dict[str, str]:
    out = {"python": sys.version.split()[0]}
    for name in _PACKAGES:
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = "unknown"
    return out


def default_log_path(scenario: Scenario, out_dir: str) -> Path:
    stamp = dt.datetime.now(dt.UTC).strftime("%Y%m%dT%H%M%SZ")
    path = Path(out_dir) / f"{scenario.name}-{scenario.seed}-{stamp}.mcap"
    n = 1
    while path.exists():  # two runs in the same second
        path = Path(out_dir) / f"{scenario.name}-{scenario.seed}-{stamp}-{n}.mcap"
        n += 1
    return path


class Supervisor:
    """Owns the children of one run: spawns them, watches them, and always reaps them."""

    def __init__(self, endpoint: str, run_id: str, workdir: Path) -> None:
        self.endpoint = endpoint
        self.run_id = run_id
        self.workdir = workdir
        self.children: list[Child] = []

    def spawn(self, role: str, index: int, module: str, *args: str) -> Child:
        stderr_path = self.workdir / f"{role}-{index}.stderr"
        cmd = [
            sys.executable,
            "-m",
            module,
            "--router",
            self.endpoint,
            "--run-id",
            self.run_id,
            "--parent",
            str(os.getpid()),
            *args,
        ]
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        with open(stderr_path, "wb") as err:
            # A new session: a Ctrl-C on the terminal reaches only the coordinator, which then
            # stops the children in order (sim first, recorder last) so the log is complete.
            proc = subprocess.Popen(
                cmd,
                stdin=subprocess.DEVNULL,
                stdout=subprocess.DEVNULL,
                stderr=err,
                env=env,
                start_new_session=True,
            )
        child = Child(role=role, index=index, proc=proc, stderr_path=stderr_path)
        self.children.append(child)
        return child

    def of_role(self, role: str) -> list[Child]:
        return [c for c in self.children if c.role == role]

    def wait_all(self, children: list[Child], timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        for child in children:
            left = max(0.0, deadline - time.monotonic())
            try:
                child.proc.wait(timeout=left)
            except subprocess.TimeoutExpired:
                return False
        return True

    def stop_all(self) -> None:
        """SIGTERM, then SIGKILL after a grace period: every child is reaped, none orphaned."""
        for order in (("sim",), ("robot",), ("recorder",)):
            group = [c for c in self.children if c.role in order and c.proc.poll() is None]
            for child in group:
                with contextlib.suppress(ProcessLookupError):
                    child.proc.send_signal(signal.SIGTERM)
            if not self.wait_all(group, STOP_GRACE_S):
                for child in group:
                    if child.proc.poll() is None:
                        with contextlib.suppress(ProcessLookupError):
                            child.proc.kill()
                self.wait_all(group, STOP_GRACE_S)


def run(
    config: RunConfig, on_progress: Callable[[int, int, float], None] | None = None
) -> RunResult:
    """Run one scenario to its end; raises TlswarmError for bad input or a failed run."""
    scenario = load_scenario(config.scenario).with_overrides(
        seed=config.seed, max_ticks=config.max_ticks
    )
    check_team(scenario)  # a team task the robots cannot split is refused before any process
    log_path = (
        Path(config.log_path) if config.log_path else default_log_path(scenario, config.out_dir)
    )
    log_path.parent.mkdir(parents=True, exist_ok=True)
    run_id = config.run_id or f"{scenario.name}-{uuid.uuid4().hex[:8]}"
    result = RunResult(scenario=scenario, log=log_path, run_id=run_id)

    stop_reason: list[str] = []
    wake = threading.Event()

    def on_signal(signum: int, _frame: object) -> None:
        stop_reason.append(signal.Signals(signum).name)
        wake.set()

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    started = time.monotonic()
    workdir = Path(tempfile.mkdtemp(prefix="tlswarm-"))
    for robot in sorted(config.remote_robots):
        if not 0 <= robot < len(scenario.robots):
            raise TlswarmError(
                f"--remote {robot}: the scenario has robots 0..{len(scenario.robots) - 1}"
            )
    if config.listen is not None:
        host, port = check_endpoint(config.listen)
        router = open_router(port, host=host)
    else:
        router = open_router(config.port)
    sup = Supervisor(router.endpoint, run_id, workdir)
    events: queue.Queue = queue.Queue()
    last_tick = [0]
    subs = []
    joins: list = []
    try:
        session = router.session
        subs.append(
            session.declare_subscriber(
                keys.event_key(run_id), lambda s: events.put(decode(Event, s.payload.to_bytes()))
            )
        )

        def on_clock(sample) -> None:
            last_tick[0] = decode(Clock, sample.payload.to_bytes()).tick
            wake.set()

        subs.append(session.declare_subscriber(keys.clock_key(run_id), on_clock))
        pub_meta = declare_publisher(session, keys.meta_key(run_id))
        pub_control = declare_publisher(session, keys.control_key(run_id))
        scen_args = ["--scenario", str(Path(config.scenario).resolve())]
        scen_args += ["--seed", str(scenario.seed), "--max-ticks", str(scenario.max_ticks)]

        recorder = sup.spawn("recorder", 0, "tlswarm.logs.recorder", "--out", str(log_path))
        _wait_tokens(session, run_id, sup, [recorder], stop_reason)
        pub_meta.put(
            Meta(
                run_id=run_id,
                name=scenario.name,
                seed=scenario.seed,
                scenario=scenario.text,
                robots=tuple(r.id for r in scenario.robots),
                versions=package_versions(),
                wall_started=time.time(),
                control_period=scenario.control_period,
            )
        )
        sup.spawn("sim", 0, "tlswarm.sim", *scen_args)
        for spec in scenario.robots:
            if spec.id not in config.remote_robots:
                sup.spawn(
                    "robot", spec.id, "tlswarm.agents.robot", *scen_args, "--robot", str(spec.id)
                )
        _wait_tokens(session, run_id, sup, sup.children, stop_reason)
        if config.remote_robots:
            joins.append(_offer_join(session, run_id, scenario, config.remote_robots))
            remote = [keys.alive_key(run_id, "robot", i) for i in sorted(config.remote_robots)]
            _wait_tokens(
                session,
                run_id,
                sup,
                sup.children,
                stop_reason,
                extra=remote,
                timeout=config.join_timeout,
            )
        pub_control.put(Control(tick=0, action="start", reason=""))

        reported: set[int] = set()
        while True:
            wake.wait(0.1)
            wake.clear()
            if on_progress is not None:
                on_progress(last_tick[0], len(reported), time.monotonic() - started)
            ended = False
            while not events.empty():
                event = events.get()
                if event.kind == "robot_failed" and event.robot is not None:
                    result.failed_robots[event.robot] = event.detail
                elif event.kind == "end":
                    result.ended = event.detail
                    result.ticks = event.tick
                    ended = True
            if ended:
                break
            if stop_reason:
                result.interrupted = True
                pub_control.put(Control(tick=last_tick[0], action="stop", reason=stop_reason[0]))
                break
            for child in sup.children:
                code = child.proc.poll()
                if code is None:
                    continue
                if child.role == "robot":
                    if child.index not in reported:
                        reported.add(child.index)
                        result.failed_robots.setdefault(
                            child.index, f"process exited with code {code}"
                        )
                    continue
                if child.role == "sim" and code == 0:
                    # The sim left in order (it publishes its end Event just before exiting;
                    # that event may still be on its way here): the run is over.
                    end = _await_end(events, timeout=2.0)
                    result.ended = end.detail if end else "the simulator ended the run"
                    result.ticks = end.tick if end else last_tick[0]
                    ended = True
                    break
                tail = child.stderr_tail()
                raise RuntimeFailure(
                    f"the {child.name} process died (exit code {code}) at tick {last_tick[0]}"
                    + (f": {tail}" if tail else "")
                )
            if ended:
                break
        # An orderly end: the sim and robots leave on the end event, the recorder closes the
        # log after draining. Give them a moment before stop_all's signals.
        sup.wait_all([c for c in sup.children if c.role != "recorder"], STOP_GRACE_S)
        sup.wait_all(sup.of_role("recorder"), 2 * STOP_GRACE_S)
        result.ticks = result.ticks or last_tick[0]
        return result
    finally:
        for sub in [*subs, *joins]:
            with contextlib.suppress(Exception):
                sub.undeclare()
        sup.stop_all()
        router.close()
        for s, handler in previous.items():
            signal.signal(s, handler)
        result.wall_s = time.monotonic() - started
        if not any(c.proc.returncode not in (0, None) for c in sup.children if c.role != "robot"):
            for path in workdir.iterdir():
                path.unlink()
            workdir.rmdir()


def _await_end(events: queue.Queue, timeout: float) -> Event | None:
    """The run's end Event if it arrives within ``timeout`` seconds."""
    deadline = time.monotonic() + timeout
    while (left := deadline - time.monotonic()) > 0:
        try:
            event = events.get(timeout=left)
        except queue.Empty:
            return None
        if event.kind == "end":
            return event
    return None


def _offer_join(session, run_id: str, scenario: Scenario, remote: frozenset[int]):
    """Answer `tlswarm host` on JOIN_KEY with what its robots need to join this run."""
    offer = dumps(
        {
            "run_id": run_id,
            "scenario": scenario.text,
            "seed": scenario.seed,
            "max_ticks": scenario.max_ticks,
            "robots": sorted(remote),
        }
    )

    def on_query(query) -> None:
        query.reply(query.key_expr, offer)

    return session.declare_queryable(JOIN_KEY, on_query)


def _wait_tokens(
    session,
    run_id: str,
    sup: Supervisor,
    children: list[Child],
    stop,
    *,
    extra: list[str] = (),
    timeout: float | None = None,
) -> None:
    """Wait for the liveliness tokens of ``children`` and of the ``extra`` keys (robots on
    other hosts), failing fast when one of the children exits."""
    expected: dict[str, Child | None] = {
        keys.alive_key(run_id, c.role, c.index): c for c in children
    }
    expected.update({key: None for key in extra})
    alive: set[str] = set()
    lock = threading.Lock()

    def on_change(key: str, is_alive: bool) -> None:
        with lock:
            (alive.add if is_alive else alive.discard)(key)

    watcher = watch_liveliness(session, keys.alive_wildcard(run_id), on_change)
    if timeout is None:
        timeout = TOKEN_BASE_S + TOKEN_PER_PROCESS_S * len(children)
    deadline = time.monotonic() + timeout
    try:
        while True:
            with lock:
                missing = [k for k in expected if k not in alive]
            if not missing:
                return
            if stop:
                raise RuntimeFailure(f"interrupted ({stop[0]}) while starting the processes")
            for child in children:
                code = child.proc.poll()
                if code is not None:
                    tail = child.stderr_tail()
                    raise RuntimeFailure(
                        f"the {child.name} process exited with code {code} during start-up"
                        + (f": {tail}" if tail else "")
                    )
            if time.monotonic() > deadline:
                names = ", ".join(
                    expected[k].name
                    if expected[k]
                    else f"remote {k.rsplit('/', 2)[-2]} "
                    f"{k.rsplit('/', 1)[-1]} (no `tlswarm host` joined)"
                    for k in missing
                )
                raise RuntimeFailure(f"no liveliness token in time from: {names}")
            time.sleep(0.05)
    finally:
        watcher.undeclare()
