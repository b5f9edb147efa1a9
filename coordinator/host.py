"""`tlswarm host`: robots of a run on another host, behind a local router joined to the run's."""

from __future__ import annotations

import contextlib
import json
import queue
import signal
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import zenoh

from tlswarm.coordinator.launch import JOIN_KEY, STOP_GRACE_S, Supervisor
from tlswarm.core.errors import RuntimeFailure, TlswarmError
from tlswarm.wire import keys
from tlswarm.wire.codec import decode
from tlswarm.wire.messages import Control, Event
from tlswarm.wire.session import (
    LOOPBACK,
    BusFailure,
    Router,
    check_endpoint,
    close_session,
    free_port,
    router_config,
    watch_liveliness,
)


def parse_ranges(text: str, what: str = "--robots") -> frozenset[int]:
    """``"8-15,20"`` -> {8, ..., 15, 20}; a clear error for anything else."""
    out: set[int] = set()
    for part in text.split(","):
        part = part.strip()
        lo, _, hi = part.partition("-")
        if not lo.isdigit() or (hi and not hi.isdigit()):
            raise TlswarmError(f"{what} {text!r}: expected robot ids like 8-15 or 0,3,5")
        a, b = int(lo), int(hi or lo)
        if b < a:
            raise TlswarmError(f"{what} {text!r}: range {part} runs backwards")
        out.update(range(a, b + 1))
    return frozenset(out)


@dataclass(frozen=True)
class HostConfig:
    connect: str  # the run's router, tcp/ADDR:PORT
    robots: frozenset[int]
    join_timeout: float = 60.0


def open_host_router(connect: str) -> Router:
    """A router on a free loopback port that also connects to the run's router."""
    check_endpoint(connect)
    port = free_port()
    config = router_config(port)
    config.insert_json5("connect/endpoints", json.dumps([connect]))
    try:
        session = zenoh.open(config)
    except zenoh.ZError as error:
        raise BusFailure(f"cannot open the host router: {str(error).splitlines()[0]}") from None
    return Router(session=session, endpoint=f"tcp/{LOOPBACK}:{port}", port=port)


def ask_join(session: zenoh.Session, timeout: float) -> dict:
    """The run's join offer (run id, scenario, seed), retried until the coordinator answers."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for reply in session.get(JOIN_KEY, timeout=2.0):
            if reply.ok is not None:
                return json.loads(bytes(reply.ok.payload.to_bytes()))
        time.sleep(0.5)
    raise RuntimeFailure(
        f"no run answered on the router within {timeout:g} s "
        "(is `tlswarm run --listen ... --remote ...` running, and reachable from here?)"
    )


def main(config: HostConfig) -> int:
    stop: list[str] = []
    wake = threading.Event()

    def on_signal(signum: int, _frame: object) -> None:
        stop.append(signal.Signals(signum).name)
        wake.set()

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    router = open_host_router(config.connect)
    workdir = Path(tempfile.mkdtemp(prefix="tlswarm-host-"))
    sup: Supervisor | None = None
    subs = []
    try:
        offer = ask_join(router.session, config.join_timeout)
        missing = sorted(config.robots - set(offer["robots"]))
        if missing:
            raise TlswarmError(
                f"--robots: robots {missing} are not remote in this run; "
                f"the coordinator expects {offer['robots']} from other hosts"
            )
        run_id = offer["run_id"]
        scenario = workdir / "scenario.toml"
        scenario.write_text(offer["scenario"])
        ended: queue.Queue = queue.Queue()

        def on_event(sample) -> None:
            if decode(Event, sample.payload.to_bytes()).kind == "end":
                ended.put("end")
                wake.set()

        def on_control(sample) -> None:
            if decode(Control, sample.payload.to_bytes()).action == "stop":
                ended.put("stop")
                wake.set()

        sim_seen = threading.Event()

        def on_sim(_key: str, alive: bool) -> None:
            # The run's sim gone (the run ended, or a partition cut us off): nothing to wait for.
            if alive:
                sim_seen.set()
            elif sim_seen.is_set():
                ended.put("sim gone")
                wake.set()

        subs.append(watch_liveliness(router.session, keys.alive_key(run_id, "sim", 0), on_sim))
        subs.append(router.session.declare_subscriber(keys.event_key(run_id), on_event))
        subs.append(router.session.declare_subscriber(keys.control_key(run_id), on_control))
        sup = Supervisor(router.endpoint, run_id, workdir)
        args = ["--scenario", str(scenario), "--seed", str(offer["seed"])]
        args += ["--max-ticks", str(offer["max_ticks"])]
        for robot in sorted(config.robots):
            sup.spawn("robot", robot, "tlswarm.agents.robot", *args, "--robot", str(robot))
        print(
            f"tlswarm host: robots {sorted(config.robots)} joined run {run_id}",
            file=sys.stderr,
        )
        while ended.empty() and not stop:
            wake.wait(0.2)
            wake.clear()
            if all(c.proc.poll() is not None for c in sup.children):
                break  # every robot left (the run ended, or they lost the router)
        sup.wait_all(sup.children, STOP_GRACE_S)
        return 0
    finally:
        for sub in subs:
            with contextlib.suppress(Exception):
                sub.undeclare()
        if sup is not None:
            sup.stop_all()
        close_session(router.session)
        for s, handler in previous.items():
            signal.signal(s, handler)
        for path in workdir.iterdir():
            path.unlink()
        workdir.rmdir()
