"""Real Zenoh on loopback: router + clients, BLOCK publishers, pid attachments, liveliness."""

from __future__ import annotations

import socket
import subprocess
import sys
import textwrap
import time

import pytest
import zenoh

from tlswarm.core.errors import RuntimeFailure
from tlswarm.wire import keys
from tlswarm.wire.codec import decode
from tlswarm.wire.messages import Clock
from tlswarm.wire.session import (
    EndpointError,
    Inbox,
    check_endpoint,
    close_session,
    declare_publisher,
    declare_token,
    open_client,
    open_router,
    recv_until,
    sender_pid,
    subscribe_fifo,
    wait_for_tokens,
    watch_liveliness,
)


@pytest.fixture
def router():
    r = open_router()
    yield r
    r.close()


@pytest.fixture
def clients(router):
    sessions = [open_client(router.endpoint), open_client(router.endpoint)]
    yield sessions
    for s in sessions:
        close_session(s)


_sync_counter = iter(range(10**6))


def _sync(subscriber_session, publisher_session, timeout=5.0):
    # The subscriber side declares a liveliness token after its subscription: declarations
    # reach the router in order, so once the token is seen the subscription is routed too
    # (Publisher.matching_status is not reliable for that in client mode).
    key = keys.alive_key("sync", "robot", next(_sync_counter))
    token = declare_token(subscriber_session, key)
    wait_for_tokens(publisher_session, key, [key], timeout_s=timeout)
    return token


def test_router_listens_on_loopback_only(router):
    host, port = check_endpoint(router.endpoint)
    assert host == "127.0.0.1" and port == router.port
    config = router.session.info
    assert config.zid() is not None


def test_two_clients_pub_sub_in_order_with_block(clients):
    a, b = clients
    key = keys.clock_key("t1")
    inbox = Inbox(b, key)
    _sync(b, a)
    pub = declare_publisher(a, key)
    assert pub._publisher.congestion_control == zenoh.CongestionControl.BLOCK
    n = 2000  # a burst: BLOCK + reliable means none is dropped, FIFO order is kept
    for k in range(n):
        pub.put(Clock(tick=k, time=k * 0.1))
    got = []
    while len(got) < n:
        sample = inbox.get(timeout=5.0)
        assert sample is not None, f"only {len(got)} of {n} samples arrived"
        got.append(decode(Clock, sample.payload.to_bytes()).tick)
        assert sender_pid(sample) is not None
    assert got == list(range(n))
    assert inbox.get(timeout=0.05) is None
    pub.undeclare()
    inbox.undeclare()


def test_fifo_subscriber_and_deadline(clients):
    a, b = clients
    sub = subscribe_fifo(b, "tlswarm/t2/**")
    _sync(b, a)
    start = time.monotonic()
    assert recv_until(sub, time.monotonic() + 0.2) is None
    assert 0.19 <= time.monotonic() - start < 2.0
    declare_publisher(a, "tlswarm/t2/event").put_bytes(b'{"x":1}')
    sample = recv_until(sub, time.monotonic() + 5.0)
    assert sample is not None and sample.payload.to_bytes() == b'{"x":1}'
    assert str(sample.key_expr) == "tlswarm/t2/event"
    sub.undeclare()


def test_attachment_names_the_sending_process(router, clients):
    _, b = clients
    key = keys.obs_key("t3", 0)
    inbox = Inbox(b, key)
    token = declare_token(b, keys.alive_key("t3", "recorder"))
    script = textwrap.dedent(
        f"""
        import time
        from tlswarm.wire.session import open_client, declare_publisher, close_session
        from tlswarm.wire.messages import Clock
        from tlswarm.wire.session import wait_for_tokens
        s = open_client({router.endpoint!r})
        ready = {keys.alive_key("t3", "recorder")!r}
        wait_for_tokens(s, ready, [ready], timeout_s=10)
        declare_publisher(s, {key!r}).put(Clock(tick=5, time=0.5))
        time.sleep(0.2)
        close_session(s)
        """
    )
    child = subprocess.Popen([sys.executable, "-c", script])
    try:
        sample = inbox.get(timeout=15.0)
        assert child.wait(timeout=15) == 0
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
    assert sample is not None
    assert sender_pid(sample) == child.pid
    token.undeclare()
    inbox.undeclare()


def test_port_in_use_is_a_clear_error_not_a_hang(router):
    start = time.monotonic()
    with pytest.raises(RuntimeFailure, match=r"tcp/127\.0\.0\.1:\d+: the port is already in use"):
        open_router(router.port)
    # A port held by something that is not Zenoh at all.
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        sock.listen()
        port = sock.getsockname()[1]
        with pytest.raises(RuntimeFailure, match="already in use"):
            open_router(port)
    assert time.monotonic() - start < 5.0


def test_unreachable_router_times_out_clearly():
    with socket.socket() as sock:  # a port that nothing listens on
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    start = time.monotonic()
    with pytest.raises(
        RuntimeFailure, match=f"cannot reach the Zenoh router at tcp/127.0.0.1:{port}"
    ):
        open_client(f"tcp/127.0.0.1:{port}", timeout_s=0.5)
    assert time.monotonic() - start < 5.0


@pytest.mark.parametrize("endpoint", ["127.0.0.1:7447", "udp/127.0.0.1:1", "tcp/127.0.0.1:0"])
def test_bad_endpoint(endpoint):
    with pytest.raises(EndpointError, match="expected 'tcp/HOST:PORT'"):
        open_client(endpoint)


def test_liveliness_join_and_leave(router, clients):
    a, _ = clients
    watcher = open_client(router.endpoint)
    changes = []
    sub = watch_liveliness(
        watcher, keys.alive_wildcard("t4"), lambda k, alive: changes.append((k, alive))
    )
    key = keys.alive_key("t4", "robot", 2)
    token = declare_token(a, key)
    wait_for_tokens(watcher, keys.alive_wildcard("t4"), [key], timeout_s=5.0)
    with pytest.raises(
        RuntimeFailure, match=r"no liveliness token after 0\.3 s from: tlswarm/t4/alive/sim/0"
    ):
        wait_for_tokens(
            watcher, keys.alive_wildcard("t4"), [keys.alive_key("t4", "sim")], timeout_s=0.3
        )
    token.undeclare()
    deadline = time.monotonic() + 5.0
    while (key, False) not in changes and time.monotonic() < deadline:
        time.sleep(0.01)
    assert (key, True) in changes and (key, False) in changes
    sub.undeclare()
    close_session(watcher)
