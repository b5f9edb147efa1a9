"""Shared fixtures: no test may leave a tlswarm process behind."""

from __future__ import annotations

import contextlib
import os
import time

import psutil
import pytest

_PATTERNS = (
    "tlswarm.agents.robot",
    "tlswarm.agents.forkserver",  # the fork server and the robots it forked (same cmdline)
    "tlswarm.logs.recorder",
    "-m tlswarm.sim",
    "tlswarm.coordinator run",
    "tlswarm run",
)


def _ours() -> set[int]:
    """Live descendants of this pytest process that are tlswarm processes."""
    found = set()
    for child in psutil.Process(os.getpid()).children(recursive=True):
        try:
            line = " ".join(child.cmdline())
        except psutil.Error:
            continue
        if any(p in line for p in _PATTERNS) and child.status() != psutil.STATUS_ZOMBIE:
            found.add(child.pid)
    return found


@pytest.fixture(autouse=True)
def no_leftover_processes():
    yield
    deadline = time.monotonic() + 5
    left = _ours()
    while left and time.monotonic() < deadline:
        time.sleep(0.1)
        left = _ours()
    for pid in left:  # end only what this test run started, then fail loudly
        with contextlib.suppress(psutil.Error):
            psutil.Process(pid).kill()
    assert not left, f"test left tlswarm processes behind: {sorted(left)}"
