"""The coordinator's side of the fork server: its Popen, and a Popen-like handle per robot."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import threading
from collections.abc import Sequence
from pathlib import Path

import psutil

SERVER_MODULE = "tlswarm.agents.forkserver"
ROBOT_NAME_PREFIX = "robot-"  # a forked robot's process name (agents/forkserver.py)
LOST = -int(signal.SIGKILL)
"""The exit code given to a robot whose fork server vanished before telling how it ended
(it then ends itself within its lifeline's period, orphaned)."""


class ForkServer:
    """The fork server process of one run and what it tells about its robots."""

    def __init__(self, proc: subprocess.Popen[bytes], robots: Sequence[int]) -> None:
        self.proc = proc
        self.changed = threading.Condition()
        self.pids: dict[int, int] = {}
        self.codes: dict[int, int] = {}
        self.robots = tuple(robots)
        self._reader = threading.Thread(target=self._read, name="forkserver", daemon=True)
        self._reader.start()

    @classmethod
    def start(
        cls, cmd: list[str], robots: Sequence[int], stderr_path: Path, env: dict[str, str]
    ) -> ForkServer:
        with open(stderr_path, "wb") as err:
            proc = subprocess.Popen(
                cmd,
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                stderr=err,
                env=env,
                start_new_session=True,  # a Ctrl-C reaches only the coordinator
            )
        return cls(proc, robots)

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for raw in self.proc.stdout:
            parts = raw.decode("ascii", "replace").split()
            if len(parts) != 3 or not parts[1].isdigit():
                continue
            with self.changed:
                if parts[0] == "forked" and parts[2].isdigit():
                    self.pids[int(parts[1])] = int(parts[2])
                elif parts[0] == "exited":
                    with contextlib.suppress(ValueError):
                        self.codes[int(parts[1])] = int(parts[2])
                self.changed.notify_all()
        # EOF: the server is gone; a robot it did not report is lost with it.
        self.proc.wait()
        with self.changed:
            for index in self.robots:
                self.codes.setdefault(index, LOST)
            self.changed.notify_all()

    def code(self, index: int) -> int | None:
        with self.changed:
            return self.codes.get(index)

    def wait(self, index: int, timeout: float | None) -> int:
        with self.changed:
            if not self.changed.wait_for(lambda: index in self.codes, timeout):
                raise subprocess.TimeoutExpired(f"robot {index}", timeout or 0.0)
            return self.codes[index]

    def signal(self, index: int, signum: int) -> None:
        """Ask the server to signal one robot (it knows whether that PID is still its child)."""
        if self.code(index) is not None or self.proc.stdin is None:
            return
        with self.changed, contextlib.suppress(OSError, ValueError):
            self.proc.stdin.write(f"signal {index} {int(signum)}\n".encode())
            self.proc.stdin.flush()

    def close(self) -> None:
        """Once its robots are gone: end the server itself, and reap it."""
        with contextlib.suppress(OSError, ValueError):
            if self.proc.stdin is not None:
                self.proc.stdin.close()  # EOF: it stops whatever is left, then exits
        try:
            self.proc.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self._reader.join(timeout=5.0)


class ForkedRobot:
    """A robot forked by the server, with the part of Popen's interface the Supervisor uses."""

    def __init__(self, server: ForkServer, index: int) -> None:
        self.server = server
        self.index = index

    @property
    def pid(self) -> int | None:
        with self.server.changed:
            return self.server.pids.get(self.index)

    @property
    def returncode(self) -> int | None:
        return self.server.code(self.index)

    def poll(self) -> int | None:
        return self.server.code(self.index)

    def wait(self, timeout: float | None = None) -> int:
        return self.server.wait(self.index, timeout)

    def send_signal(self, signum: int) -> None:
        self.server.signal(self.index, signum)

    def kill(self) -> None:
        self.server.signal(self.index, signal.SIGKILL)


def server_command(
    endpoint: str, run_id: str, robots: Sequence[int], workdir: Path, args: Sequence[str]
) -> list[str]:
    """The fork server's command line (``args``: the robots' --scenario/--seed/--max-ticks)."""
    return [
        sys.executable,
        "-m",
        SERVER_MODULE,
        "--router",
        endpoint,
        "--run-id",
        run_id,
        "--parent",
        str(os.getpid()),
        "--workdir",
        str(workdir),
        "--robots",
        ",".join(str(i) for i in robots),
        *args,
    ]


def server_env() -> dict[str, str]:
    # One BLAS thread: a process must not fork with BLAS worker threads (their state would be
    # lost in the child), and 64 robots on 2 cores gain nothing from more.
    return dict(os.environ, PYTHONUNBUFFERED="1", OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")


def robot_index(proc: psutil.Process) -> int | None:
    """Which robot a process is (None for any other process): ``robot-N`` by name when the
    fork server forked it (it keeps the server's command line), else ``--robot N`` in the
    command line of ``-m tlswarm.agents.robot`` (spawned by `tlswarm host`)."""
    try:
        name = proc.name()
        if name.startswith(ROBOT_NAME_PREFIX) and name[len(ROBOT_NAME_PREFIX) :].isdigit():
            return int(name[len(ROBOT_NAME_PREFIX) :])
        cmd = proc.cmdline()
    except psutil.Error:
        return None
    if "tlswarm.agents.robot" in cmd and "--robot" in cmd[:-1]:
        value = cmd[cmd.index("--robot") + 1]
        return int(value) if value.isdigit() else None
    return None
