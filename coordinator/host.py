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
from types import FrameType
from typing import Any

import zenoh

from tlswarm.coordinator.launch import JOIN_KEY, STOP_GRACE_S, Supervisor
from tlswarm.core.errors import RuntimeFailure, TlswarmError
from tlswarm.core.signals import routed_signals
from tlswarm.wire import keys
from tlswarm.wire.codec import decode
from tlswarm.wire.messages import Control, Event
from tlswarm.wire.session import (
    LOOPBACK,
    BusFailure,
    Router,
    check_endpoint,
    free_port,
    router_config,
    watch_liveliness,
)

# The host's folder for its robots' stderr files and the run's scenario.
HOST_WORKDIR_PREFIX = "tlswarm-host-"


# Robot ids are indices of a scenario's [[robot]] tables, which the file size bounds far below.
_MAX_ROBOT_ID = 1_000_000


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
        if b >= _MAX_ROBOT_ID:  # checked before the set is built: 0-10**12 is not a team
            raise TlswarmError(
                f"{what} {text!r}: robot id {b}", expected=f"ids below {_MAX_ROBOT_ID}"
            )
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


def ask_join(session: zenoh.Session, timeout: float) -> dict[str, Any]:
    """The run's join offer (run id, scenario, seed), retried until the coordinator answers."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for reply in session.get(JOIN_KEY, timeout=2.0):
            if reply.ok is not None:
                offer = json.loads(bytes(reply.ok.payload.to_bytes()))
                if not isinstance(offer, dict):
                    raise RuntimeFailure(f"the run's join offer is not a JSON object: {offer!r}")
                return offer
        time.sleep(0.5)
    raise RuntimeFailure(
        f"no run answered on the router within {timeout:g} s "
        "(is `tlswarm run --listen ... --remote ...` running, and reachable from here?)"
    )


def main(config: HostConfig) -> int:
    """Join the run behind ``config.connect`` with ``config.robots``; wait for its end.

    Every resource (signal handlers, the local router, its subscribers, the temporary folder,
    the robot processes) is held by one ExitStack and released on every way out.
    """
    wake = _HostWatch()
    with contextlib.ExitStack() as stack:
        workdir = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix=HOST_WORKDIR_PREFIX)))
        stack.enter_context(routed_signals(wake.on_signal))
        router = stack.enter_context(open_host_router(config.connect))
        offer = ask_join(router.session, config.join_timeout)
        missing = sorted(config.robots - set(offer["robots"]))
        if missing:
            raise TlswarmError(
                f"--robots: robots {missing} are not remote in this run; "
                f"the coordinator expects {offer['robots']} from other hosts"
            )
        run_id = offer["run_id"]
        _listen(stack, router.session, run_id, wake)
        sup = stack.enter_context(Supervisor(router.endpoint, run_id, workdir))
        _spawn_robots(sup, workdir, offer, config.robots)
        print(
            f"tlswarm host: robots {sorted(config.robots)} joined run {run_id}",
            file=sys.stderr,
        )
        while wake.ended.empty() and not wake.stop:
            wake.wake.wait(0.2)
            wake.wake.clear()
            if all(c.proc.poll() is not None for c in sup.children):
                break  # every robot left (the run ended, or they lost the router)
        sup.wait_all(sup.children, STOP_GRACE_S)
    return 0


class _HostWatch:
    """What the host waits on: a signal, the run's end or stop, the run's sim gone.

    The callbacks run on Zenoh's threads (or in the signal handler): they only record and wake.
    """

    def __init__(self) -> None:
        self.stop: list[str] = []
        self.wake = threading.Event()
        self.ended: queue.Queue[str] = queue.Queue()
        self.sim_seen = threading.Event()

    def _end(self, why: str) -> None:
        self.ended.put(why)
        self.wake.set()

    def on_signal(self, signum: int, _frame: FrameType | None) -> None:
        self.stop.append(signal.Signals(signum).name)
        self.wake.set()

    def on_event(self, sample: zenoh.Sample) -> None:
        if decode(Event, sample.payload.to_bytes()).kind == "end":
            self._end("end")

    def on_control(self, sample: zenoh.Sample) -> None:
        if decode(Control, sample.payload.to_bytes()).action == "stop":
            self._end("stop")

    def on_sim(self, _key: str, alive: bool) -> None:
        # The run's sim gone (the run ended, or a partition cut us off): nothing to wait for.
        if alive:
            self.sim_seen.set()
        elif self.sim_seen.is_set():
            self._end("sim gone")


def _listen(
    stack: contextlib.ExitStack, session: zenoh.Session, run_id: str, wake: _HostWatch
) -> None:
    """The run's sim token, events and controls, watched until ``stack`` closes."""
    stack.enter_context(watch_liveliness(session, keys.alive_key(run_id, "sim", 0), wake.on_sim))
    stack.enter_context(session.declare_subscriber(keys.event_key(run_id), wake.on_event))
    stack.enter_context(session.declare_subscriber(keys.control_key(run_id), wake.on_control))


def _spawn_robots(
    sup: Supervisor, workdir: Path, offer: dict[str, Any], robots: frozenset[int]
) -> None:
    """One robot process per id, on the offer's scenario (written into ``workdir``)."""
    scenario = workdir / "scenario.toml"
    scenario.write_text(offer["scenario"])
    args = ["--scenario", str(scenario), "--seed", str(offer["seed"])]
    args += ["--max-ticks", str(offer["max_ticks"])]
    for robot in sorted(robots):
        sup.spawn("robot", robot, "tlswarm.agents.robot", *args, "--robot", str(robot))
