"""A Zenoh echo process for the ping-pong floor: republishes every ping as a pong."""

from __future__ import annotations

import sys
import threading

from tlswarm.wire.lifeline import watch_parent
from tlswarm.wire.session import close_session, declare_publisher, open_client


def main(router: str, prefix: str, parent: int) -> int:
    session = open_client(router)
    done = threading.Event()
    watch_parent(parent, done.set)
    pong = declare_publisher(session, f"{prefix}/pong")

    def on_ping(sample) -> None:
        data = bytes(sample.payload.to_bytes())
        if data == b"quit":
            done.set()
        pong.put_bytes(data)

    sub = session.declare_subscriber(f"{prefix}/ping", on_ping)
    token = session.liveliness().declare_token(f"{prefix}/alive")
    done.wait()
    token.undeclare()
    sub.undeclare()
    close_session(session)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1], sys.argv[2], int(sys.argv[3])))
