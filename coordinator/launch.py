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
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType, TracebackType
from typing import Any

import zenoh

from tlswarm.agents.scenario import load_scenario
from tlswarm.coordinator.forked import ForkedRobot, ForkServer, server_command, server_env
from tlswarm.coordinator.teams import check_team
from tlswarm.core.errors import RuntimeFailure, TlswarmError
from tlswarm.core.scenario import Scenario
from tlswarm.core.signals import routed_signals
from tlswarm.wire import keys
from tlswarm.wire.codec import decode_fast, dumps
from tlswarm.wire.messages import Clock, Control, Event, Meta
from tlswarm.wire.session import (
    Publisher,
    Router,
    check_endpoint,
    declare_publisher,
    open_router,
    watch_liveliness,
)

# Seconds to wait for every process's liveliness token: Python start-up (numpy, scipy, zenoh)
# of N processes on 2 cores is the dominant cost.
TOKEN_BASE_S = 30.0
TOKEN_PER_PROCESS_S = 1.5
STOP_GRACE_S = 3.0
CHECK_S = 0.1
"""How often the coordinator's loop looks at its children, the events and the progress line."""
# `tlswarm host` asks this key (a queryable of the coordinator) for the run to join.
JOIN_KEY = "tlswarm/join"
# The run's folder for its children's stderr files, under tempfile.gettempdir().
WORKDIR_PREFIX = "tlswarm-"
_PACKAGES = ("tlswarm", "eclipse-zenoh", "mcap", "numpy", "scipy", "networkx", "pymunk")

Progress = Callable[[int, int, float], None]
"""``on_progress(tick, failed robots, elapsed s)``, called every CHECK_S, and at every Clock
when the callable has a true ``every_tick`` attribute (a benchmark's sampler)."""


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
    # Robot processes this host starts at most (README "Limits"; `run --max-robots`).
    max_robots: int = 128


@dataclass
class Child:
    role: str
    index: int
    proc: subprocess.Popen[bytes] | ForkedRobot
    stderr_path: Path
    # A forked robot that never got to open its own stderr file: its fork server's says why.
    fallback_stderr: Path | None = None

    @property
    def name(self) -> str:
        return self.role if self.role != "robot" else f"robot {self.index}"

    def stderr_tail(self, lines: int = 5) -> str:
        for path in (self.stderr_path, self.fallback_stderr):
            if path is None:
                continue
            try:
                text = path.read_text(errors="replace").strip().splitlines()
            except OSError:
                continue
            if text:
                return " | ".join(text[-lines:])
        return ""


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
    """Owns the children of one run: spawns them, watches them, and always reaps them.

    As a context manager it stops every child it spawned (by its Popen, so by our own PIDs)
    on the way out of the block, however the block ends.
    """

    def __init__(self, endpoint: str, run_id: str, workdir: Path) -> None:
        self.endpoint = endpoint
        self.run_id = run_id
        self.workdir = workdir
        self.children: list[Child] = []
        self.servers: list[ForkServer] = []

    def __enter__(self) -> Supervisor:
        return self

    def __exit__(
        self,
        _type: type[BaseException] | None,
        _value: BaseException | None,
        _tb: TracebackType | None,
    ) -> None:
        self.stop_all()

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

    def spawn_robots(self, robots: Sequence[int], *args: str) -> list[Child]:
        """Robots forked by one fork server (agents/forkserver.py): the imports and warm-up
        are paid once, not once per robot (64 robots: from ~40 s to tick 0 to a few)."""
        if not robots:
            return []
        server_err = self.workdir / "forkserver.stderr"
        cmd = server_command(self.endpoint, self.run_id, robots, self.workdir, args)
        server = ForkServer.start(cmd, robots, server_err, server_env())
        self.servers.append(server)
        children = [
            Child(
                role="robot",
                index=i,
                proc=ForkedRobot(server, i),
                stderr_path=self.workdir / f"robot-{i}.stderr",
                fallback_stderr=server_err,
            )
            for i in robots
        ]
        self.children.extend(children)
        return children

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
            if order == ("robot",):
                for server in self.servers:
                    server.close()  # its robots are gone: it exits, and is reaped here


class _Watch:
    """What the run's loop waits on: a stop asked by a signal, and the bus's ticks and events.

    The callbacks run on Zenoh's threads (or in the signal handler): they only record and wake.
    """

    def __init__(self) -> None:
        self.stop: list[str] = []
        self.wake = threading.Event()
        self.events: queue.Queue[Event] = queue.Queue()
        self.last_tick = 0
        self.every_tick = False

    def on_signal(self, signum: int, _frame: FrameType | None) -> None:
        self.stop.append(signal.Signals(signum).name)
        self.wake.set()

    def on_event(self, sample: zenoh.Sample) -> None:
        self.events.put(decode_fast(Event, sample.payload.to_bytes()))
        self.wake.set()

    def on_clock(self, sample: zenoh.Sample) -> None:
        self.last_tick = decode_fast(Clock, sample.payload.to_bytes()).tick
        # The loop wakes on a Clock only for an ``on_progress`` that asks for every tick (a
        # benchmark's sampler); otherwise it looks every CHECK_S, which a progress line and
        # the children's health need, instead of paying a wake-up per tick.
        if self.every_tick:
            self.wake.set()


@dataclass(frozen=True, kw_only=True)
class _Bus:
    """The coordinator's side of one run's bus (every part closed by the run's ExitStack)."""

    session: zenoh.Session
    endpoint: str
    meta: Publisher
    control: Publisher


def run(config: RunConfig, on_progress: Progress | None = None) -> RunResult:
    """Run one scenario to its end; raises TlswarmError for bad input or a failed run.

    Every resource of the run (signal handlers, the temporary folder, the router, its
    subscribers and publishers, the child processes) is held by one ExitStack, so an error
    at any step, or a run called in-process, leaves none of them behind.
    """
    scenario, log_path = _prepare(config)
    run_id = config.run_id or f"{scenario.name}-{uuid.uuid4().hex[:8]}"
    result = RunResult(scenario=scenario, log=log_path, run_id=run_id)
    watch = _Watch()
    watch.every_tick = bool(getattr(on_progress, "every_tick", False))
    started = time.monotonic()
    try:
        with contextlib.ExitStack() as stack:
            workdir = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix=WORKDIR_PREFIX)))
            stack.enter_context(routed_signals(watch.on_signal))
            bus = _open_bus(stack, config, run_id, watch)
            sup = stack.enter_context(Supervisor(bus.endpoint, run_id, workdir))
            _start_processes(stack, bus, sup, config, scenario, log_path, watch)
            _supervise(sup, bus, watch, result, on_progress, started)
            # An orderly end: the sim and robots leave on the end event, the recorder closes
            # the log after draining. Give them a moment before stop_all's signals.
            sup.wait_all([c for c in sup.children if c.role != "recorder"], STOP_GRACE_S)
            sup.wait_all(sup.of_role("recorder"), 2 * STOP_GRACE_S)
            result.ticks = result.ticks or watch.last_tick
    finally:
        result.wall_s = time.monotonic() - started
    return result


SEED_LIMIT = 2**63
"""Seeds are 0 <= seed < 2^63 (numpy's SeedSequence takes any non-negative integer; the
scenario TOML holds signed 64-bit integers)."""
PORT_RANGE = (1, 65535)


def check_options(config: RunConfig) -> None:
    """The command line's values, checked before the scenario is read (exit 2, one line)."""
    if config.seed is not None and not 0 <= config.seed < SEED_LIMIT:
        raise TlswarmError(
            f"{config.seed} is out of range", where="--seed", expected="an integer 0 <= N < 2^63"
        )
    if config.max_ticks is not None and config.max_ticks < 1:
        raise TlswarmError(
            f"{config.max_ticks} is out of range", where="--max-ticks", expected="an integer >= 1"
        )
    if config.port is not None and not PORT_RANGE[0] <= config.port <= PORT_RANGE[1]:
        raise TlswarmError(
            f"{config.port} is out of range", where="--port", expected="a TCP port 1..65535"
        )
    if isinstance(config.max_robots, bool) or config.max_robots < 1:
        raise TlswarmError(
            f"{config.max_robots}", where="--max-robots", expected="a positive integer"
        )
    if not config.join_timeout > 0:
        raise TlswarmError(
            f"{config.join_timeout:g}", where="--join-timeout", expected="a positive number"
        )
    if config.log_path is not None:
        log = Path(config.log_path)
        if log.is_dir():
            raise TlswarmError(
                f"{log} is a directory", where="--log", expected="a file path (use --out DIR)"
            )
        _check_folder(log.parent, "--log")
    else:
        _check_folder(Path(config.out_dir), "--out")


def _check_folder(folder: Path, option: str) -> None:
    """A folder the log can go in: it is one, or can be made (its nearest existing ancestor
    is a writable folder). Nothing is created here."""
    probe = folder
    while not probe.exists():
        if probe.parent == probe:
            break
        probe = probe.parent
    if probe.exists() and not probe.is_dir():
        what = "is a file" if probe == folder else f"is under {probe}, which is a file"
        raise TlswarmError(f"{folder} {what}", where=option, expected="a folder for the log")
    if probe.exists() and not os.access(probe, os.W_OK | os.X_OK):
        raise TlswarmError(f"{probe} is not writable", where=option, expected="a writable folder")


def _prepare(config: RunConfig, *, create: bool = True) -> tuple[Scenario, Path]:
    """The run's scenario and log path, every check that needs no process done first."""
    check_options(config)
    scenario = load_scenario(config.scenario).with_overrides(
        seed=config.seed, max_ticks=config.max_ticks
    )
    if not scenario.robots:
        raise TlswarmError(
            "the scenario has no robots",
            where=f"{config.scenario}: [[robot]]",
            expected="at least one [[robot]] table",
        )
    local = sum(1 for r in scenario.robots if r.id not in config.remote_robots)
    if local > config.max_robots:
        # Each robot is a process with its own planner and bus session: checked before the
        # team task (whose analysis grows with the team) and before any process starts.
        raise TlswarmError(
            f"{local} robots to start on this host, more than {config.max_robots}",
            where=f"{config.scenario}: [[robot]]",
            expected=f"at most {config.max_robots} (raise it with --max-robots, or run some "
            "with --remote on other hosts)",
        )
    check_team(scenario)  # a team task the robots cannot split is refused before any process
    for robot in sorted(config.remote_robots):
        if not 0 <= robot < len(scenario.robots):
            raise TlswarmError(
                f"--remote {robot}: the scenario has robots 0..{len(scenario.robots) - 1}"
            )
    if config.listen is not None:
        check_endpoint(config.listen)
    log_path = (
        Path(config.log_path) if config.log_path else default_log_path(scenario, config.out_dir)
    )
    if not create:
        return scenario, log_path
    try:
        log_path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        option = "--log" if config.log_path else "--out"
        raise TlswarmError(
            f"{option}: cannot create the log's folder {log_path.parent} ({error.strerror})"
        ) from None
    return scenario, log_path


def check_run(config: RunConfig) -> dict[str, Any]:
    """``tlswarm run --check``: every check a run makes, with no process started.

    The launch checks (options, scenario, team task, log path), then what the children check
    at start-up, in this process: the simulator's world (``World.from_scenario``) and every
    local robot's mind (``mind_for``, which translates its task). Returns what was checked.
    """
    from tlswarm.agents.minds.select import mind_for
    from tlswarm.sim.world import World

    scenario, log_path = _prepare(config, create=False)
    distribution = check_team(scenario)  # computed once, as the fork server shares it
    World.from_scenario(scenario)
    kinds = {}
    for spec in scenario.robots:
        if spec.id in config.remote_robots:
            continue
        try:
            kinds[spec.id] = mind_for(scenario, spec.id, distribution=distribution).kind
        except TlswarmError as error:
            raise TlswarmError(f"robot {spec.id}: {error}", where=scenario.source) from None
    return {
        "scenario": config.scenario,
        "name": scenario.name,
        "seed": scenario.seed,
        "max_ticks": scenario.max_ticks,
        "rows": scenario.grid.rows,
        "cols": scenario.grid.cols,
        "log": str(log_path),
        "robots": [
            {"id": r.id, "mind": kinds.get(r.id, "remote"), "start": list(r.start)}
            for r in scenario.robots
        ],
    }


def _open_bus(stack: contextlib.ExitStack, config: RunConfig, run_id: str, watch: _Watch) -> _Bus:
    """The run's router with the coordinator's subscribers and publishers, held by ``stack``."""
    router: Router
    if config.listen is not None:
        host, port = check_endpoint(config.listen)
        router = stack.enter_context(open_router(port, host=host))
    else:
        router = stack.enter_context(open_router(config.port))
    session = router.session
    stack.enter_context(session.declare_subscriber(keys.event_key(run_id), watch.on_event))
    stack.enter_context(session.declare_subscriber(keys.clock_key(run_id), watch.on_clock))
    meta = declare_publisher(session, keys.meta_key(run_id))
    stack.callback(meta.undeclare)
    control = declare_publisher(session, keys.control_key(run_id))
    stack.callback(control.undeclare)
    return _Bus(session=session, endpoint=router.endpoint, meta=meta, control=control)


def _start_processes(
    stack: contextlib.ExitStack,
    bus: _Bus,
    sup: Supervisor,
    config: RunConfig,
    scenario: Scenario,
    log_path: Path,
    watch: _Watch,
) -> None:
    """Recorder, Meta, sim and robots (and the join offer for remote robots), then "start"."""
    run_id, session = sup.run_id, bus.session
    scen_args = ["--scenario", str(Path(config.scenario).resolve())]
    scen_args += ["--seed", str(scenario.seed), "--max-ticks", str(scenario.max_ticks)]
    recorder = sup.spawn("recorder", 0, "tlswarm.logs.recorder", "--out", str(log_path))
    _wait_tokens(session, run_id, [recorder], watch.stop)
    bus.meta.put(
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
    sup.spawn_robots(
        [r.id for r in scenario.robots if r.id not in config.remote_robots], *scen_args
    )
    _wait_tokens(session, run_id, sup.children, watch.stop)
    if config.remote_robots:
        # Answered for the rest of the run: the stack undeclares it when the run ends.
        stack.enter_context(_offer_join(session, run_id, scenario, config.remote_robots))
        remote = [keys.alive_key(run_id, "robot", i) for i in sorted(config.remote_robots)]
        _wait_tokens(
            session, run_id, sup.children, watch.stop, extra=remote, timeout=config.join_timeout
        )
    bus.control.put(Control(tick=0, action="start", reason=""))


def _supervise(
    sup: Supervisor,
    bus: _Bus,
    watch: _Watch,
    result: RunResult,
    on_progress: Progress | None,
    started: float,
) -> None:
    """Watch the run until its end Event, a stop signal or the sim's exit; a dead sim or
    recorder raises RuntimeFailure, a dead robot is recorded in ``result``."""
    reported: set[int] = set()
    checked = 0.0
    while True:
        watch.wake.wait(CHECK_S)
        watch.wake.clear()
        if on_progress is not None:
            on_progress(watch.last_tick, len(reported), time.monotonic() - started)
        if _take_events(watch, result):
            return
        if watch.stop:
            result.interrupted = True
            bus.control.put(Control(tick=watch.last_tick, action="stop", reason=watch.stop[0]))
            return
        now = time.monotonic()
        if now - checked < CHECK_S:
            continue  # woken for a tick: polling every child each tick costs N syscalls
        checked = now
        if _check_children(sup, watch, result, reported):
            return


def _take_events(watch: _Watch, result: RunResult) -> bool:
    """Record the events that arrived (failed robots, the end); True once the run has ended."""
    ended = False
    while not watch.events.empty():
        event = watch.events.get()
        if event.kind == "robot_failed" and event.robot is not None:
            result.failed_robots[event.robot] = event.detail
        elif event.kind == "end":
            result.ended = event.detail
            result.ticks = event.tick
            ended = True
    return ended


def _check_children(sup: Supervisor, watch: _Watch, result: RunResult, reported: set[int]) -> bool:
    """Look at the children that exited: a robot is recorded once, a sim that left in order
    ends the run (True), any other exit raises RuntimeFailure."""
    for child in sup.children:
        code = child.proc.poll()
        if code is None:
            continue
        if child.role == "robot":
            if child.index not in reported:
                reported.add(child.index)
                result.failed_robots.setdefault(child.index, f"process exited with code {code}")
            continue
        if child.role == "sim" and code == 0:
            # The sim left in order (it publishes its end Event just before exiting; that
            # event may still be on its way here): the run is over.
            end = _await_end(watch.events, timeout=2.0)
            result.ended = end.detail if end else "the simulator ended the run"
            result.ticks = end.tick if end else watch.last_tick
            return True
        tail = child.stderr_tail()
        raise RuntimeFailure(
            f"the {child.name} process died (exit code {code}) at tick {watch.last_tick}"
            + (f": {tail}" if tail else "")
        )
    return False


def _await_end(events: queue.Queue[Event], timeout: float) -> Event | None:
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


def _offer_join(
    session: zenoh.Session, run_id: str, scenario: Scenario, remote: frozenset[int]
) -> zenoh.Queryable[None]:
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

    def on_query(query: zenoh.Query) -> None:
        query.reply(query.key_expr, offer)

    return session.declare_queryable(JOIN_KEY, on_query)


def _wait_tokens(
    session: zenoh.Session,
    run_id: str,
    children: list[Child],
    stop: list[str],
    *,
    extra: Sequence[str] = (),
    timeout: float | None = None,
) -> None:
    """Wait for the liveliness tokens of ``children`` and of the ``extra`` keys (robots on
    other hosts), failing fast when one of the children exits or a stop is asked."""
    expected: dict[str, Child | None] = {
        keys.alive_key(run_id, c.role, c.index): c for c in children
    }
    expected.update({key: None for key in extra})
    alive: set[str] = set()
    lock = threading.Lock()

    def on_change(key: str, is_alive: bool) -> None:
        with lock:
            (alive.add if is_alive else alive.discard)(key)

    if timeout is None:
        timeout = TOKEN_BASE_S + TOKEN_PER_PROCESS_S * len(children)
    deadline = time.monotonic() + timeout
    with watch_liveliness(session, keys.alive_wildcard(run_id), on_change):
        while True:
            with lock:
                missing = [k for k in expected if k not in alive]
            if not missing:
                return
            if stop:
                raise RuntimeFailure(f"interrupted ({stop[0]}) while starting the processes")
            _check_started(children)
            if time.monotonic() > deadline:
                raise RuntimeFailure(
                    f"no liveliness token in time from: {_names(expected, missing)}"
                )
            time.sleep(0.05)


def _check_started(children: list[Child]) -> None:
    """RuntimeFailure if one of ``children`` has already exited."""
    for child in children:
        code = child.proc.poll()
        if code is not None:
            tail = child.stderr_tail()
            raise RuntimeFailure(
                f"the {child.name} process exited with code {code} during start-up"
                + (f": {tail}" if tail else "")
            )


def _names(expected: dict[str, Child | None], missing: list[str]) -> str:
    """The processes whose tokens are missing, by name (remote robots by their key)."""
    names = []
    for key in missing:
        child = expected[key]
        if child is not None:
            names.append(child.name)
        else:
            role, index = key.rsplit("/", 2)[-2:]
            names.append(f"remote {role} {index} (no `tlswarm host` joined)")
    return ", ".join(names)
