"""Finding a run's robot processes: forked ones by their name, spawned ones by command line."""

from __future__ import annotations

import time

import psutil


def robot_index(child: psutil.Process) -> int | None:
    """The robot a process is, or None: ``robot-N`` (forked by the fork server, whose command
    line it keeps) or ``-m tlswarm.agents.robot --robot N`` (spawned, e.g. by `tlswarm host`)."""
    try:
        name = child.name()
        if name.startswith("robot-") and name[6:].isdigit():
            return int(name[6:])
        cmd = child.cmdline()
    except psutil.Error:
        return None
    if "tlswarm.agents.robot" in cmd and "--robot" in cmd:
        return int(cmd[cmd.index("--robot") + 1])
    return None


def robot_pids(parent_pid: int, n: int, timeout: float = 60) -> dict[int, int]:
    """Robot index -> pid among the descendants of ``parent_pid``, once all n are up."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        found = {}
        for child in psutil.Process(parent_pid).children(recursive=True):
            index = robot_index(child)
            if index is not None:
                found[index] = child.pid
        if len(found) == n:
            return found
        time.sleep(0.2)
    raise AssertionError("robot processes did not start")
