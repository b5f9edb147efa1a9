"""The robots' fork server: one process imports and warms up once, then forks every robot.

Started by the coordinator (``python -m tlswarm.agents.forkserver``) instead of one interpreter
per robot: 64 robots each importing numpy, zenoh, scipy and the minds cost ~0.9 s of CPU apiece
before tick 0 (issue 15). Here the imports and a warm-up step happen once, before any Zenoh
session or thread exists in this process (forking a process with Zenoh's threads is unsafe),
and each forked robot only builds its own mind and opens its own session.

Protocol on the pipes (one line each, ASCII):

* stdout, to the coordinator: ``forked ROBOT PID`` once per robot, ``exited ROBOT CODE`` when
  this process reaps it (CODE as ``subprocess`` reports it: negative for a signal);
* stdin, from the coordinator: ``signal ROBOT SIGNUM`` (sent only while the robot is not
  reaped, so a PID is never reused under us). EOF on stdin means the coordinator is gone.

This process is the robots' parent: they watch it (``--parent``) and end when it is gone; it
watches the coordinator, passes a SIGTERM on to every robot, and exits once all are reaped.
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import gc
import os
import signal
import sys
import threading
import traceback
from collections.abc import Sequence
from dataclasses import dataclass

from tlswarm.agents import robot
from tlswarm.agents.minds.common import start_knowledge
from tlswarm.agents.minds.single import SingleMind
from tlswarm.core.errors import TlswarmError
from tlswarm.wire.lifeline import watch_parent


@dataclass(frozen=True, kw_only=True)
class ForkConfig:
    router: str
    run_id: str
    scenario: str
    robots: tuple[int, ...]
    workdir: str
    seed: int | None = None
    max_ticks: int | None = None
    parent: int | None = None


def _robot_argv(config: ForkConfig, index: int, server: int) -> list[str]:
    argv = ["--router", config.router, "--run-id", config.run_id, "--scenario", config.scenario]
    argv += ["--robot", str(index), "--parent", str(server)]  # a robot watches its server
    if config.seed is not None:
        argv += ["--seed", str(config.seed)]
    if config.max_ticks is not None:
        argv += ["--max-ticks", str(config.max_ticks)]
    return argv


def _warm_up(config: ForkConfig) -> None:
    """Import what the robots' minds need and fill the caches, on the first robot's mind.

    A robot whose scenario or task is bad says so itself after the fork (exit 2), with the
    same message it would give alone; here a failure only means nothing was warmed.
    """
    if not config.robots:
        return
    first = robot.RobotConfig(
        router=config.router,
        run_id=config.run_id,
        scenario=config.scenario,
        robot=config.robots[0],
        seed=config.seed,
        max_ticks=config.max_ticks,
    )
    with contextlib.suppress(TlswarmError):
        robot.prepare(first)  # imports, caches, and the parsed scenario (robot._LOADED)
        # Each distinct task once (minds.single's DFA memo): robots sharing a task then
        # inherit its DFA instead of translating it again.
        scenario = robot.loaded_scenario(config.scenario)
        tasks = {scenario.task_of(i) for i in config.robots}
        for task in sorted(t for t in tasks if t is not None):
            with contextlib.suppress(TlswarmError):
                SingleMind.for_task(0, task, start_knowledge(scenario))


def _trim() -> None:
    """Hand the warm-up's freed heap back to the OS before forking: every robot's RSS starts
    at what this process holds (a few MB of the warm-up's product and search arrays)."""
    gc.collect()
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None).malloc_trim(0)  # glibc


def _child(config: ForkConfig, index: int, server: int) -> None:
    """In the forked process: become robot ``index`` (``server``: our parent) and never return."""
    code = 3
    try:
        os.setsid()  # its own session, as subprocess's start_new_session gives the others
        err = os.open(
            os.path.join(config.workdir, f"robot-{index}.stderr"),
            os.O_WRONLY | os.O_CREAT | os.O_TRUNC,
            0o644,
        )
        null = os.open(os.devnull, os.O_RDWR)
        os.dup2(null, 0)
        os.dup2(null, 1)  # the protocol pipe is the server's, never a robot's
        os.dup2(err, 2)
        os.close(null)
        os.close(err)
        _name(f"robot-{index}")  # coordinator.forked.robot_index reads it
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        signal.signal(signal.SIGINT, signal.default_int_handler)
        code = robot.cli(_robot_argv(config, index, server))
    except SystemExit as leave:  # robot.cli's SIGTERM handler leaves through sys.exit(0)
        code = leave.code if isinstance(leave.code, int) else 0
    except BaseException:  # a bug: say where on the robot's stderr, exit as a runtime failure
        traceback.print_exc()
    finally:
        with contextlib.suppress(Exception):
            sys.stdout.flush()
            sys.stderr.flush()
        os._exit(code)


def _name(name: str) -> None:
    """The process name ps, top and psutil show (its command line stays the server's)."""
    with contextlib.suppress(OSError, AttributeError):
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(15, name.encode()[:15], 0, 0, 0)  # PR_SET_NAME (Linux)


class _Server:
    """The forked robots of this process, reaped by the main thread."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.live: dict[int, int] = {}  # pid -> robot
        self.out = sys.stdout

    def tell(self, line: str) -> None:
        with self.lock, contextlib.suppress(OSError, ValueError):
            self.out.write(line + "\n")
            self.out.flush()

    def signal_robot(self, index: int, signum: int) -> None:
        with self.lock:
            pids = [pid for pid, i in self.live.items() if i == index]
        for pid in pids:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signum)

    def signal_all(self, signum: int) -> None:
        with self.lock:
            pids = list(self.live)
        for pid in pids:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signum)

    def reap(self) -> None:
        """Until every robot is reaped; each exit is told as ``exited ROBOT CODE``."""
        while True:
            with self.lock:
                if not self.live:
                    return
            try:
                pid, status = os.waitpid(-1, 0)
            except ChildProcessError:
                return
            except InterruptedError:
                continue
            with self.lock:
                index = self.live.pop(pid, None)
            if index is not None:
                self.tell(f"exited {index} {os.waitstatus_to_exitcode(status)}")


def _commands(server: _Server) -> None:
    """Read ``signal ROBOT SIGNUM`` lines; EOF (the coordinator is gone) stops every robot."""
    for line in sys.stdin:
        parts = line.split()
        if len(parts) == 3 and parts[0] == "signal" and parts[1].isdigit() and parts[2].isdigit():
            server.signal_robot(int(parts[1]), int(parts[2]))
    server.signal_all(signal.SIGTERM)


def main(config: ForkConfig) -> int:
    """Fork every robot of ``config``, then reap them; 0 once all are gone."""
    _warm_up(config)
    _trim()
    server = _Server()
    sys.stdout.flush()
    sys.stderr.flush()
    me = os.getpid()
    for index in config.robots:
        pid = os.fork()
        if pid == 0:
            _child(config, index, me)
        with server.lock:
            server.live[pid] = index
        server.tell(f"forked {index} {pid}")
    # Threads only now: every fork is done.
    signal.signal(signal.SIGTERM, lambda *_: server.signal_all(signal.SIGTERM))
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the coordinator decides, by SIGTERM
    threading.Thread(target=_commands, args=(server,), name="commands", daemon=True).start()
    watch_parent(config.parent, lambda: server.signal_all(signal.SIGTERM))
    server.reap()
    return 0


def parse_args(argv: Sequence[str] | None = None) -> ForkConfig:
    p = argparse.ArgumentParser(prog="python -m tlswarm.agents.forkserver", description=__doc__)
    p.add_argument("--router", required=True)
    p.add_argument("--run-id", required=True)
    p.add_argument("--scenario", required=True)
    p.add_argument("--robots", required=True, help="comma-separated robot ids")
    p.add_argument("--workdir", required=True, help="folder of the robots' stderr files")
    p.add_argument("--seed", type=int)
    p.add_argument("--max-ticks", type=int)
    p.add_argument("--parent", type=int)
    a = p.parse_args(argv)
    robots = tuple(int(x) for x in a.robots.split(",") if x != "")
    return ForkConfig(
        router=a.router,
        run_id=a.run_id,
        scenario=a.scenario,
        robots=robots,
        workdir=a.workdir,
        seed=a.seed,
        max_ticks=a.max_ticks,
        parent=a.parent,
    )


if __name__ == "__main__":
    sys.exit(main(parse_args()))
