"""Which process of a run a child is: by name for forked robots, by command line for the rest."""

from __future__ import annotations

import psutil

ROLE_OF = {  # a child's role by the module in its command line
    "tlswarm.agents.forkserver": "robots",  # the fork server: robots' start-up, counted with them
    "tlswarm.agents.robot": "robots",  # a robot spawned on its own (`tlswarm host`)
    "tlswarm.sim": "sim",
    "tlswarm.logs.recorder": "recorder",
}


def role_of(child: psutil.Process) -> tuple[str | None, int | None]:
    """(role, robot index or None) of one process; (None, None) for anything else.

    A robot forked by the fork server keeps the server's command line and is named
    ``robot-N`` (agents/forkserver.py); a spawned robot has ``--robot N`` in its command line.
    The server itself has the role "robots" and no index.
    """
    name = child.name()
    if name.startswith("robot-") and name[6:].isdigit():
        return "robots", int(name[6:])
    line = child.cmdline()
    role = next((r for m, r in ROLE_OF.items() if m in line), None)
    if "tlswarm.agents.robot" in line and "--robot" in line:
        return role, int(line[line.index("--robot") + 1])
    return role, None
