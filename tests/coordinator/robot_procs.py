"""Finding a run's robot processes (forked ones by name, spawned ones by command line)."""

from __future__ import annotations

import time

import psutil

from tlswarm.coordinator.forked import robot_index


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
