"""Zenoh sessions on loopback: router and client factories, BLOCK publishers, liveliness helpers."""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import queue
import re
import socket
import time
from collections.abc import Callable, Iterable
from typing import Any

import zenoh
import zenoh.ext

from tlswarm.core.errors import RuntimeFailure, TlswarmError
from tlswarm.wire.codec import encode

LOOPBACK = "127.0.0.1"
DEFAULT_CONNECT_TIMEOUT_S = 5.0
LEASE_MS = 3000
PID_ATTACHMENT_PREFIX = b"pid="
"""Every tlswarm publisher attaches ``pid=<sender's process id>`` to its samples: the recorder
learns which process sent each channel without a pid in the deterministic payload."""

_ENDPOINT = re.compile(r"^tcp/(?P<host>[A-Za-z0-9.\-]+|\[[0-9A-Fa-f:]+\]):(?P<port>\d{1,5})$")


class EndpointError(TlswarmError):
    """A Zenoh endpoint that is not ``tcp/HOST:PORT``."""


class BusFailure(RuntimeFailure):
    """The bus could not be set up: a port in use, a router that does not answer, a lost token."""


def check_endpoint(endpoint: str) -> tuple[str, int]:
    """``(host, port)`` of an explicit ``tcp/HOST:PORT`` endpoint, else EndpointError."""
    match = _ENDPOINT.match(str(endpoint))
    if not match or not 0 < int(match["port"]) < 65536:
        raise EndpointError(
            f"endpoint {endpoint!r}: expected 'tcp/HOST:PORT', e.g. 'tcp/127.0.0.1:7447'"
        )
    return match["host"], int(match["port"])


def _base_config(mode: str) -> zenoh.Config:
    config = zenoh.Config()
    config.insert_json5("mode", json.dumps(mode))
    # Nothing is discovered: every link is an explicit endpoint (DESIGN.md §2).
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("scouting/gossip/enabled", "false")
    config.insert_json5("listen/endpoints", "[]")
    config.insert_json5("connect/endpoints", "[]")
    # A link that hears nothing for LEASE_MS is closed (default 10 s). Lockstep publishers use
    # BLOCK, so a queue towards a dead link (a partition) stalls the router that feeds it
    # until the link closes; 3 s keeps that stall under the sim's answer deadline.
    config.insert_json5("transport/link/tx/lease", str(LEASE_MS))
    return config


def router_config(port: int, *, host: str = LOOPBACK) -> zenoh.Config:
    """Router mode listening only on ``tcp/<host>:<port>`` (loopback unless the user asks)."""
    endpoint = f"tcp/{host}:{port}"
    check_endpoint(endpoint)
    config = _base_config("router")
    config.insert_json5("listen/endpoints", json.dumps([endpoint]))
    return config


def client_config(
    endpoint: str, *, timeout_s: float = DEFAULT_CONNECT_TIMEOUT_S, timestamping: bool = False
) -> zenoh.Config:
    """Client mode connected to one router; ``open`` fails after ``timeout_s`` if none answers.

    ``timestamping``: stamp every sample sent (zenoh-ext's cached publishers need it).
    """
    check_endpoint(endpoint)
    config = _base_config("client")
    if timestamping:
        config.insert_json5("timestamping/enabled", "true")
    config.insert_json5("connect/endpoints", json.dumps([endpoint]))
    ms = max(1, int(timeout_s * 1000))
    config.insert_json5("connect/timeout_ms", json.dumps({"router": ms, "peer": ms, "client": ms}))
    config.insert_json5("connect/exit_on_failure", "true")
    return config


def free_port(host: str = LOOPBACK) -> int:
    """A TCP port that was free a moment ago (the caller retries if someone takes it first)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind((host, 0))
        port: int = sock.getsockname()[1]  # (host, port) for AF_INET
        return port


@dataclasses.dataclass(frozen=True, kw_only=True)
class Router:
    """An open router session and the endpoint clients connect to."""

    session: zenoh.Session
    endpoint: str
    port: int

    def close(self) -> None:
        close_session(self.session)

    def __enter__(self) -> Router:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()


def open_router(port: int | None = None, *, host: str = LOOPBACK) -> Router:
    """The embedded router on ``tcp/<host>:<port>``; ``None`` picks a free port.

    A given port that is taken raises BusFailure at once (Zenoh refuses the bind; no hang).
    """
    attempts = 5 if port is None else 1
    last = ""
    for _ in range(attempts):
        chosen = free_port(host) if port is None else port
        try:
            session = zenoh.open(router_config(chosen, host=host))
        except zenoh.ZError as error:
            last = str(error)
            if "in use" in last.lower() and port is None:
                continue  # raced with another process for the free port: pick another
            break
        return Router(session=session, endpoint=f"tcp/{host}:{chosen}", port=chosen)
    if "in use" in last.lower():
        where = f"tcp/{host}:{port}" if port is not None else f"tcp/{host} (free ports)"
        raise BusFailure(f"cannot open the Zenoh router on {where}: the port is already in use")
    raise BusFailure(f"cannot open the Zenoh router on tcp/{host}:{port}: {_first_line(last)}")


def open_client(
    endpoint: str, *, timeout_s: float = DEFAULT_CONNECT_TIMEOUT_S, timestamping: bool = False
) -> zenoh.Session:
    """A client session connected to the router at ``endpoint`` (BusFailure if unreachable)."""
    config = client_config(endpoint, timeout_s=timeout_s, timestamping=timestamping)
    try:
        return zenoh.open(config)
    except zenoh.ZError as error:
        raise BusFailure(
            f"cannot reach the Zenoh router at {endpoint} within {timeout_s:g} s "
            f"({_first_line(str(error))})"
        ) from None


def close_session(session: zenoh.Session) -> None:
    """Close a session once; closing twice or after the router went away is harmless."""
    try:
        if not session.is_closed():
            session.close()  # type: ignore[no-untyped-call]  # zenoh's stub: no annotations
    except zenoh.ZError:
        pass


def _first_line(text: str) -> str:
    # Zenoh errors end with ' at /path/to/file.rs:NN.'; keep the human part.
    line = text.strip().splitlines()[0] if text.strip() else "unknown error"
    return re.sub(r"\s+at /\S+\.rs:\d+\.?", "", line).strip()


# --------------------------------------------------------------------------------------------
# Publishing


def pid_attachment(pid: int | None = None) -> bytes:
    return PID_ATTACHMENT_PREFIX + str(os.getpid() if pid is None else pid).encode("ascii")


def sender_pid(sample: zenoh.Sample) -> int | None:
    """The sender's process id from a sample's attachment (None if it carries none)."""
    attachment = sample.attachment
    if attachment is None:
        return None
    raw = attachment.to_bytes()
    if not raw.startswith(PID_ATTACHMENT_PREFIX):
        return None
    digits = raw[len(PID_ATTACHMENT_PREFIX) :]
    return int(digits) if digits.isdigit() else None


class Publisher:
    """A reliable, blocking publisher on one key that tags every sample with this process id.

    ``CongestionControl.BLOCK``: lockstep traffic is never dropped under load, the sender waits.
    """

    __slots__ = ("_attachment", "_publisher", "key")

    def __init__(self, publisher: zenoh.Publisher | zenoh.ext.AdvancedPublisher, key: str) -> None:
        self._publisher = publisher
        self._attachment = pid_attachment()
        self.key = key

    def put(self, msg: Any) -> bytes:
        """Encode and send a message; returns the bytes sent."""
        data = encode(msg)
        self._publisher.put(data, attachment=self._attachment)
        return data

    def put_bytes(self, data: bytes) -> None:
        """Send bytes that are already encoded."""
        self._publisher.put(data, attachment=self._attachment)

    def undeclare(self) -> None:
        with contextlib.suppress(zenoh.ZError):
            self._publisher.undeclare()  # type: ignore[no-untyped-call]  # zenoh's stub: none


def declare_publisher(session: zenoh.Session, key: str, *, express: bool = True) -> Publisher:
    """A BLOCK, reliable JSON publisher on ``key`` (``express``: send at once, no batching)."""
    publisher = session.declare_publisher(
        key,
        encoding=zenoh.Encoding.APPLICATION_JSON,
        congestion_control=zenoh.CongestionControl.BLOCK,
        reliability=zenoh.Reliability.RELIABLE,
        express=express,
    )
    return Publisher(publisher, key)


def declare_cached_publisher(
    session: zenoh.Session, key: str, *, keep: int, express: bool = True
) -> Publisher:
    """Like ``declare_publisher``, and its last ``keep`` samples stay in a cache that zenoh
    itself serves to a late subscriber's history query (``subscribe_with_history``), without
    this process's Python: an answer waits on no GIL. The session needs ``timestamping``.
    """
    publisher = zenoh.ext.declare_advanced_publisher(
        session,
        key,
        encoding=zenoh.Encoding.APPLICATION_JSON,
        congestion_control=zenoh.CongestionControl.BLOCK,
        reliability=zenoh.Reliability.RELIABLE,
        express=express,
        cache=zenoh.ext.CacheConfig(max_samples=keep),
    )
    return Publisher(publisher, key)


# --------------------------------------------------------------------------------------------
# Subscribing


def subscribe_with_history(
    session: zenoh.Session, key: str, callback: Callable[[zenoh.Sample], Any], *, keep: int
) -> zenoh.ext.AdvancedSubscriber[None]:
    """A callback subscriber that first receives the last ``keep`` samples cached by the
    ``declare_cached_publisher`` publishers on ``key``, then the live ones."""
    return zenoh.ext.declare_advanced_subscriber(
        session, key, callback, history=zenoh.ext.HistoryConfig(max_samples=keep)
    )


class Inbox:
    """A subscriber whose samples queue up in Python, read with a deadline.

    Zenoh's FIFO ``recv()`` cannot time out; a callback into a ``queue.Queue`` gives a
    blocking ``get(timeout)`` that wakes as soon as a sample arrives.
    """

    def __init__(self, session: zenoh.Session, key: str) -> None:
        self.key = key
        self._queue: queue.Queue[zenoh.Sample] = queue.Queue()
        self._subscriber = session.declare_subscriber(key, self._queue.put)

    def get(self, timeout: float | None = None) -> zenoh.Sample | None:
        """The next sample, or None when ``timeout`` seconds pass first (None: wait forever)."""
        try:
            return self._queue.get(timeout=timeout)
        except queue.Empty:
            return None

    def get_nowait(self) -> zenoh.Sample | None:
        try:
            return self._queue.get_nowait()
        except queue.Empty:
            return None

    def undeclare(self) -> None:
        with contextlib.suppress(zenoh.ZError):
            self._subscriber.undeclare()  # type: ignore[no-untyped-call]  # zenoh's stub: none


FifoSubscriber = zenoh.Subscriber[zenoh.handlers.Handler[zenoh.Sample]]
"""A subscriber whose samples wait in a channel (``recv``, ``try_recv``)."""


def subscribe_fifo(session: zenoh.Session, key: str, capacity: int = 4096) -> FifoSubscriber:
    """A FIFO-channel subscriber (fastest; ``recv()`` blocks forever, ``try_recv()`` polls)."""
    return session.declare_subscriber(key, zenoh.handlers.FifoChannel(capacity))


def recv_until(subscriber: FifoSubscriber, deadline: float) -> zenoh.Sample | None:
    """Poll a FIFO subscriber until ``time.monotonic()`` passes ``deadline`` (None then)."""
    pause = 2e-5
    while True:
        sample = subscriber.try_recv()
        if sample is not None:
            return sample
        if time.monotonic() >= deadline:
            return None
        time.sleep(pause)
        pause = min(pause * 2, 1e-3)


# --------------------------------------------------------------------------------------------
# Liveliness


def declare_token(session: zenoh.Session, key: str) -> zenoh.LivelinessToken:
    """Announce this process on ``key`` (``wire.keys.alive_key``) until the session closes."""
    return session.liveliness().declare_token(key)


def watch_liveliness(
    session: zenoh.Session, pattern: str, on_change: Callable[[str, bool], Any]
) -> zenoh.Subscriber[None]:
    """Call ``on_change(key, alive)`` for tokens present now and every later join or leave.

    This (a subscriber with history) is the reliable way to learn which tokens exist: a
    liveliness ``get`` sent right after a client session opens can return nothing at all.
    """

    def callback(sample: zenoh.Sample) -> None:
        on_change(str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT)

    return session.liveliness().declare_subscriber(pattern, callback, history=True)


def wait_for_tokens(
    session: zenoh.Session, pattern: str, expected: Iterable[str], *, timeout_s: float
) -> None:
    """Block until every key in ``expected`` has a live token, else BusFailure naming the rest."""
    wanted = set(expected)
    changes: queue.Queue[tuple[str, bool]] = queue.Queue()
    subscriber = watch_liveliness(session, pattern, lambda key, alive: changes.put((key, alive)))
    try:
        alive: set[str] = set()
        deadline = time.monotonic() + timeout_s
        while not wanted <= alive:
            left = deadline - time.monotonic()
            if left <= 0:
                missing = ", ".join(sorted(wanted - alive))
                raise BusFailure(
                    f"no liveliness token after {timeout_s:g} s from: {missing} "
                    "(the process did not start or cannot reach the router)"
                )
            try:
                key, is_alive = changes.get(timeout=left)
            except queue.Empty:
                continue
            if is_alive:
                alive.add(key)
            else:
                alive.discard(key)
    finally:
        subscriber.undeclare()  # type: ignore[no-untyped-call]  # zenoh's stub: none
