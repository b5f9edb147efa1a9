"""A child process's lifeline: it ends itself when the coordinator that spawned it is gone."""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable


def watch_parent(parent: int | None, on_orphan: Callable[[], None], period: float = 0.5) -> None:
    """Call ``on_orphan`` once if the parent process ``parent`` disappears.

    Children are spawned with subprocess (never fork + preexec, which is unsafe once Zenoh
    threads exist), so PR_SET_PDEATHSIG is not available; polling getppid() is the portable
    way to guarantee that a SIGKILLed coordinator leaves no orphans behind. ``parent=None``
    disables the watch (a process started by hand).
    """
    if parent is None:
        return

    def watch() -> None:
        while True:
            if os.getppid() != parent:
                on_orphan()
                return
            time.sleep(period)

    threading.Thread(target=watch, name="lifeline", daemon=True).start()
