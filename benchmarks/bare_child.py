"""Child processes of the bare lockstep: router, sim, robot and recorder, with no planning.

Run by ``benchmarks.bare_lockstep`` (``python -m benchmarks.bare_child ROLE ...``), never by
hand. Every role uses ``tlswarm.wire.session`` (loopback TCP, no scouting, BLOCK reliable
publishers tagged with the pid attachment) and the run's real key shapes, and hands samples
from Zenoh's callback threads to its main thread through a ``queue.Queue``, as the real
processes do. Payloads are opaque bytes of realistic sizes; the tick is a fixed-width JSON
number at a fixed offset (``{"tick":      12,...``), so nobody decodes JSON.
"""

from __future__ import annotations

import argparse
import json
import queue
import sys
import threading
import time
from collections.abc import Sequence

import zenoh

from tlswarm.wire import keys
from tlswarm.wire.lifeline import watch_parent
from tlswarm.wire.session import (
    close_session,
    declare_publisher,
    declare_token,
    open_client,
    open_router,
    wait_for_tokens,
)

TICK_AT = slice(8, 16)  # b'{"tick":' is 8 bytes; the tick is '%8d' after it
END = b'{"tick":%8d,"kind":"end","robot":null,"detail":"bare lockstep done"}'
START_TIMEOUT_S = 120.0  # N robots starting on 2 busy cores
CMD_TIMEOUT_S = 30.0


def payload(tick: int, robot: int, size: int) -> bytes:
    """A JSON object of exactly ``size`` bytes (at least 40) carrying ``tick`` and ``robot``."""
    head = b'{"tick":%8d,"robot":%d,"pad":"' % (tick, robot)
    return head + b"x" * max(0, size - len(head) - 2) + b'"}'


def tick_of(data: bytes) -> int:
    return int(data[TICK_AT])


def _tell(line: str) -> None:
    sys.stdout.write(line + "\n")
    sys.stdout.flush()


def _wait_go() -> None:
    """Block until the benchmark (our parent, on stdin) says go: it samples CPU meanwhile."""
    if sys.stdin.readline().strip() != "go":
        raise SystemExit(3)


def router(port: int, run_id: str) -> int:
    """The coordinator's stand-in: the router, plus a clock subscriber that reads each tick."""
    with open_router(port) as rt:
        last = [0]
        sub = rt.session.declare_subscriber(
            keys.clock_key(run_id), lambda s: last.__setitem__(0, json.loads(s.payload.to_bytes()))
        )
        token = declare_token(rt.session, keys.alive_key(run_id, "coordinator", 0))
        _tell(f"ready {rt.endpoint}")
        sys.stdin.readline()  # EOF or any line: the benchmark is done with us
        token.undeclare()
        sub.undeclare()
    return 0


def sim(endpoint: str, run_id: str, robots: int, warmup: int, ticks: int, obs_bytes: int) -> int:
    """Clock + one obs per robot per tick, then every robot's cmd; paced by the benchmark."""
    session = open_client(endpoint)
    try:
        cmds: queue.Queue[bytes] = queue.Queue()
        sub = session.declare_subscriber(
            keys.robot_wildcard(run_id, "cmd"), lambda s: cmds.put(s.payload.to_bytes())
        )
        clock = declare_publisher(session, keys.clock_key(run_id))
        event = declare_publisher(session, keys.event_key(run_id))
        obs = [declare_publisher(session, keys.obs_key(run_id, i)) for i in range(robots)]
        expected = [keys.alive_key(run_id, "robot", i) for i in range(robots)]
        expected.append(keys.alive_key(run_id, "recorder", 0))
        wait_for_tokens(session, keys.alive_wildcard(run_id), expected, timeout_s=START_TIMEOUT_S)
        _wait_matched(obs)
        # The obs bodies differ only in the tick digits: build them once per robot.
        bodies = [bytearray(payload(0, i, obs_bytes)) for i in range(robots)]
        tick = 0

        def one_tick() -> None:
            nonlocal tick
            stamp = b"%8d" % tick
            clock.put_bytes(b'{"final":false,"tick":%d,"time":%r}' % (tick, tick * 0.5))
            for i, body in enumerate(bodies):
                body[TICK_AT] = stamp
                obs[i].put_bytes(bytes(body))
            got = 0
            while got < robots:
                data = cmds.get(timeout=CMD_TIMEOUT_S)
                if tick_of(data) == tick:
                    got += 1
            tick += 1

        wall0 = time.time()
        for _ in range(warmup):
            one_tick()
        _tell(f"warm {wall0!r}")
        _wait_go()
        started = time.perf_counter()
        for _ in range(ticks):
            one_tick()
        elapsed = time.perf_counter() - started
        _tell(f"done {elapsed!r}")
        _wait_go()
        event.put_bytes(END % tick)
        time.sleep(0.2)  # let the end reach everyone before our links close
        sub.undeclare()
        for pub in (clock, event, *obs):
            pub.undeclare()
    finally:
        close_session(session)
    return 0


def _wait_matched(pubs: Sequence[object], timeout: float = 5.0) -> None:
    """Until each obs key is routed to its robot (the first obs must not be filtered out)."""
    deadline = time.monotonic() + timeout
    for pub in pubs:
        zpub = getattr(pub, "_publisher", None)  # wire.session.Publisher's handle, as sim does
        status = getattr(zpub, "matching_status", None)
        while status is not None and not status.matching and time.monotonic() < deadline:
            time.sleep(0.002)
            status = zpub.matching_status  # type: ignore[union-attr]


def robot(
    endpoint: str,
    run_id: str,
    index: int,
    sizes: tuple[int, int, int],
    parent: int,
) -> int:
    """Answer every obs with share, status and cmd puts; leave on the end event."""
    session = open_client(endpoint)
    inbox: queue.Queue[tuple[str, bytes]] = queue.Queue()
    watch_parent(parent, lambda: inbox.put(("orphan", b"")))
    try:
        subs = [
            session.declare_subscriber(
                keys.robot_key(run_id, index, "obs"),
                lambda s: inbox.put(("obs", s.payload.to_bytes())),
            ),
            session.declare_subscriber(
                keys.clock_key(run_id), lambda s: inbox.put(("clock", s.payload.to_bytes()))
            ),
            session.declare_subscriber(
                keys.event_key(run_id), lambda s: inbox.put(("event", s.payload.to_bytes()))
            ),
        ]
        pubs = [
            declare_publisher(session, keys.robot_key(run_id, index, channel))
            for channel in ("share", "status", "cmd")
        ]
        bodies = [bytearray(payload(0, index, size)) for size in sizes]
        token = declare_token(session, keys.alive_key(run_id, "robot", index))
        while True:
            kind, data = inbox.get()
            if kind == "obs":
                stamp = data[TICK_AT]
                for pub, body in zip(pubs, bodies, strict=True):
                    body[TICK_AT] = stamp
                    pub.put_bytes(bytes(body))
            elif kind != "clock":
                break  # the end event, or the benchmark is gone
        for sub in subs:  # subscriptions first, as the real robot leaves
            sub.undeclare()
        token.undeclare()
        for pub in pubs:
            pub.undeclare()
    finally:
        close_session(session)
    return 0


def recorder(endpoint: str, run_id: str, parent: int) -> int:
    """Subscribed to the whole run; counts messages and bytes, prints them as JSON at the end."""
    session = open_client(endpoint)
    samples: queue.Queue[zenoh.Sample] = queue.Queue()
    gone = threading.Event()
    watch_parent(parent, gone.set)
    try:
        sub = session.declare_subscriber(keys.run_wildcard(run_id), samples.put)
        token = declare_token(session, keys.alive_key(run_id, "recorder", 0))
        end_key = keys.event_key(run_id)
        counts: dict[str, int] = {}
        nbytes = 0
        drain_until: float | None = None
        while not gone.is_set():
            try:
                sample = samples.get(timeout=0.1)
            except queue.Empty:
                if drain_until is not None and time.monotonic() > drain_until:
                    break
                continue
            data = sample.payload.to_bytes()
            key = str(sample.key_expr)
            channel = key.rsplit("/", 1)[-1]
            counts[channel] = counts.get(channel, 0) + 1
            nbytes += len(data)
            if key == end_key:
                drain_until = time.monotonic() + 0.3
        sub.undeclare()
        token.undeclare()
        _tell(json.dumps({"messages": counts, "bytes": nbytes}))
    finally:
        close_session(session)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.bare_child")
    p.add_argument("role", choices=("router", "sim", "robot", "recorder"))
    p.add_argument("--run-id", required=True)
    p.add_argument("--port", type=int, default=0)
    p.add_argument("--router", default="")
    p.add_argument("--parent", type=int, default=0)
    p.add_argument("--robots", type=int, default=1)
    p.add_argument("--robot", type=int, default=0)
    p.add_argument("--warmup", type=int, default=10)
    p.add_argument("--ticks", type=int, default=300)
    p.add_argument("--obs-bytes", type=int, default=1100)
    p.add_argument("--sizes", default="200,650,60", help="share,status,cmd bytes")
    a = p.parse_args(argv)
    if a.role == "router":
        return router(a.port, a.run_id)
    if a.role == "sim":
        return sim(a.router, a.run_id, a.robots, a.warmup, a.ticks, a.obs_bytes)
    if a.role == "robot":
        share, status, cmd = (int(x) for x in a.sizes.split(","))
        return robot(a.router, a.run_id, a.robot, (share, status, cmd), a.parent)
    return recorder(a.router, a.run_id, a.parent)


if __name__ == "__main__":
    sys.exit(main())
