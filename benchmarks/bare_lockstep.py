"""The bare lockstep: the runtime's processes and message pattern with no planning (a ceiling).

Run: .venv/bin/python -m benchmarks.bare_lockstep [--robots 8] [--ticks 300]
(``benchmarks.bench_ceiling`` calls ``run_bare`` next to real runs.) Processes, each spawned
with subprocess from ``benchmarks.bare_child``: a router (the coordinator's stand-in, with a
clock subscriber), a recorder subscribed to ``tlswarm/<run>/**``, one robot client per robot
and a sim. Per tick the sim puts Clock and one ~1.1 kB obs per robot and waits for every
robot's cmd; each robot answers its obs with share, status and cmd puts (sizes measured on
real runs); every message also reaches the recorder. Every publisher is BLOCK and reliable.
The sim runs ``warmup`` ticks, then stops until this process has read every child's CPU
time, runs ``ticks`` timed ticks, and stops again for the second reading.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import subprocess
import sys
import tempfile
import time
import uuid
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import IO

import psutil

from tlswarm.wire.session import free_port

ROOT = Path(__file__).resolve().parents[1]
CHILD = "benchmarks.bare_child"
# Bytes per message, medians of a real shuttle run (obs: the swarm.toml size, range 3).
OBS_BYTES = 1100
SHARE_BYTES, STATUS_BYTES, CMD_BYTES = 200, 650, 60
ROLES = ("robots", "sim", "recorder", "router")
LINE_TIMEOUT_S = 180.0


class BareFailure(RuntimeError):
    """The bare lockstep did not run to its end (a child died or stayed silent)."""


@dataclass(frozen=True, kw_only=True)
class CpuSample:
    """CPU seconds (user + system) per role, and each robot's RSS, at one moment."""

    at: float  # time.monotonic()
    cpu: dict[str, float]
    robot_rss: tuple[int, ...]
    robot_cpu: tuple[float, ...]


@dataclass(frozen=True, kw_only=True)
class BareResult:
    robots: int
    ticks: int
    ticks_per_s: float
    cpu_ms_per_robot_tick: dict[str, float]  # by role, and "total"
    robot_rss_mb_median: float
    robot_rss_mb_max: float
    launch_to_tick0_s: float
    robot_start_cpu_s: float  # median robot CPU by the end of the warm-up ticks
    messages: dict[str, int] = field(default_factory=dict)
    expected_messages: int = 0


def sample(procs: dict[str, list[psutil.Process]]) -> CpuSample:
    """Read every child's CPU time now (sum per role)."""
    at = time.monotonic()
    cpu: dict[str, float] = {}
    for role, group in procs.items():
        total = 0.0
        for proc in group:
            t = proc.cpu_times()
            total += t.user + t.system
        cpu[role] = total
    robot_cpu = []
    for p in procs["robots"]:
        t = p.cpu_times()
        robot_cpu.append(t.user + t.system)
    rss = tuple(p.memory_info().rss for p in procs["robots"])
    return CpuSample(at=at, cpu=cpu, robot_rss=rss, robot_cpu=tuple(robot_cpu))


def per_robot_tick(a: CpuSample, b: CpuSample, robots: int, ticks: int) -> dict[str, float]:
    """CPU ms per robot per tick by role between two samples, and their total."""
    out = {r: (b.cpu[r] - a.cpu[r]) * 1000.0 / (robots * ticks) for r in a.cpu}
    out["total"] = sum(out.values())
    return {k: round(v, 3) for k, v in out.items()}


def _line(stream: IO[str], proc: subprocess.Popen[str], what: str) -> str:
    """One line from a child's stdout (BareFailure if it exits first)."""
    line = stream.readline()
    if not line:
        raise BareFailure(f"bare lockstep: the {what} exited (code {proc.wait()}) before '{what}'")
    return line.strip()


def run_bare(
    robots: int,
    ticks: int,
    *,
    warmup: int = 10,
    obs_bytes: int = OBS_BYTES,
    sizes: tuple[int, int, int] = (SHARE_BYTES, STATUS_BYTES, CMD_BYTES),
) -> BareResult:
    """Run the bare lockstep once; every child is ours and is reaped on the way out."""
    run_id = f"bare{robots}-{uuid.uuid4().hex[:6]}"
    children: list[subprocess.Popen[str]] = []
    with tempfile.TemporaryDirectory(prefix="bare-") as tmp, contextlib.ExitStack() as stack:

        def spawn(role: str, *args: str, pipes: bool = False) -> subprocess.Popen[str]:
            err = stack.enter_context(open(Path(tmp) / f"{role}-{len(children)}.stderr", "w"))
            cmd = [sys.executable, "-m", CHILD, role, "--run-id", run_id, *args]
            proc = subprocess.Popen(
                cmd,
                cwd=ROOT,
                stdin=subprocess.PIPE if pipes else subprocess.DEVNULL,
                stdout=subprocess.PIPE if pipes else subprocess.DEVNULL,
                stderr=err,
                text=True,
            )
            children.append(proc)
            return proc

        try:
            launched = time.time()
            router = spawn("router", "--port", str(free_port()), pipes=True)
            assert router.stdout is not None and router.stdin is not None
            ready = _line(router.stdout, router, "router")
            endpoint = ready.split()[1]
            common = ["--router", endpoint, "--parent", str(os.getpid())]
            recorder = spawn("recorder", *common, pipes=True)
            size_arg = ",".join(map(str, sizes))
            bots = [
                spawn("robot", *common, "--robot", str(i), "--sizes", size_arg)
                for i in range(robots)
            ]
            sim = spawn(
                "sim",
                *common,
                "--robots",
                str(robots),
                "--warmup",
                str(warmup),
                "--ticks",
                str(ticks),
                "--obs-bytes",
                str(obs_bytes),
                pipes=True,
            )
            assert sim.stdout is not None and sim.stdin is not None
            procs = {
                "robots": [psutil.Process(b.pid) for b in bots],
                "sim": [psutil.Process(sim.pid)],
                "recorder": [psutil.Process(recorder.pid)],
                "router": [psutil.Process(router.pid)],
            }
            warm = _line(sim.stdout, sim, "sim")
            tick0_wall = float(warm.split()[1])
            first = sample(procs)
            sim.stdin.write("go\n")
            sim.stdin.flush()
            done = _line(sim.stdout, sim, "sim")
            last = sample(procs)
            elapsed = float(done.split()[1])
            sim.stdin.write("go\n")
            sim.stdin.flush()
            assert recorder.stdout is not None
            counted = json.loads(_line(recorder.stdout, recorder, "recorder"))
            for proc in [sim, *bots, recorder]:
                proc.wait(timeout=30)
            router.stdin.close()
            router.wait(timeout=10)
        finally:
            for proc in children:  # only our own children, by their Popen
                if proc.poll() is None:
                    proc.terminate()
                    try:
                        proc.wait(timeout=3)
                    except subprocess.TimeoutExpired:
                        proc.kill()
                        proc.wait()
    rss = sorted(last.robot_rss)
    total_ticks = warmup + ticks
    return BareResult(
        robots=robots,
        ticks=ticks,
        ticks_per_s=round(ticks / elapsed, 2),
        cpu_ms_per_robot_tick=per_robot_tick(first, last, robots, ticks),
        robot_rss_mb_median=round(rss[len(rss) // 2] / 2**20, 1),
        robot_rss_mb_max=round(rss[-1] / 2**20, 1),
        launch_to_tick0_s=round(tick0_wall - launched, 2),
        robot_start_cpu_s=round(sorted(first.robot_cpu)[robots // 2], 3),
        messages=counted["messages"],
        # clock + obs + share + status + cmd per tick, and the end event
        expected_messages=total_ticks * (1 + 4 * robots) + 1,
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", type=int, default=8)
    parser.add_argument("--ticks", type=int, default=300)
    args = parser.parse_args()
    result = run_bare(args.robots, args.ticks)
    print(json.dumps(asdict(result), indent=2))
    got = sum(result.messages.values())
    if got != result.expected_messages:
        print(f"recorder got {got} messages, expected {result.expected_messages}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
