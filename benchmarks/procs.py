"""Which process of a run a child is: robots via coordinator.forked, the rest by command line."""

from __future__ import annotations

import psutil

from tlswarm.coordinator.forked import robot_index

ROLE_OF = {  # a child's role by the module in its command line
    "tlswarm.agents.forkserver": "robots",  # the fork server: robots' start-up, counted with them
    "tlswarm.agents.robot": "robots",
    "tlswarm.sim": "sim",
    "tlswarm.logs.recorder": "recorder",
}


def role_of(child: psutil.Process) -> tuple[str | None, int | None]:
    """(role, robot index or None) of one process; (None, None) for anything else. The fork
    server has the role "robots" and no index; its robots keep its command line."""
    index = robot_index(child)
    if index is not None:
        return "robots", index
    try:
        line = child.cmdline()
    except psutil.Error:
        return None, None
    return next((r for m, r in ROLE_OF.items() if m in line), None), None
