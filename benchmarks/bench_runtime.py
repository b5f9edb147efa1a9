"""Runtime benchmark: ticks/s, per-tick latency and robot memory against swarm size.

Run: .venv/bin/python -m benchmarks.bench_runtime [--sizes 1,2,4,8,16,32] [--ticks 300]
Writes benchmarks/out/bench_runtime.json and benchmarks/results/bench_runtime.md. Tick time is
also reported as a multiple of a Zenoh ping-pong round trip measured in the same run (the
floor: one tick needs at least obs out and cmd back, i.e. one round trip).
"""

from __future__ import annotations

import argparse
import json
import os
import queue
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import psutil

from benchmarks.procs import role_of
from tlswarm.coordinator.launch import RunConfig, run
from tlswarm.logs.reader import open_log
from tlswarm.wire.session import close_session, declare_publisher, open_client, open_router

OUT = Path(__file__).resolve().parent / "out"
RESULTS = Path(__file__).resolve().parent / "results"


def make_scenario(n: int, ticks: int) -> str:
    """An open 24x40 hall; robot i shuttles between the two ends (it never finishes early)."""
    rows, cols = 24, 40
    lines = []
    for r in range(rows):
        if r in (0, rows - 1):
            lines.append("#" * cols)
        else:
            row = ["."] * cols
            row[0] = row[-1] = "#"
            row[1], row[-2] = "a", "b"
            lines.append("".join(row))
    task = "F b"
    for k in range(30):
        task = f"F ({'a' if k % 2 == 0 else 'b'} & {task})"
    robots = []
    free = [(r, c) for r in range(2, rows - 2) for c in range(4, cols - 4, 2)]
    step = max(1, len(free) // max(n, 1))
    for i in range(n):
        r, c = free[(i * step) % len(free)]
        robots.append(f'[[robot]]\nstart = [{r}, {c}]\ntask = "{task}"\ncomm_range = 5\n')
    world = "\n".join(lines)
    return (
        f'[run]\nname = "bench{n}"\nseed = 1\nmax_ticks = {ticks}\n\n'
        f'[world]\nmap = """\n{world}\n"""\nknown = "all"\n\n[sensing]\nrange = 2\n\n'
        + "\n".join(robots)
    )


def ping_pong(rounds: int = 2000) -> dict[str, float]:
    """Round trips between this process and a pong process through a loopback router."""
    with open_router(None) as router:
        prefix = "bench/pingpong"
        pong = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "benchmarks.zenoh_pong",
                router.endpoint,
                prefix,
                str(os.getpid()),
            ],
        )
        session = open_client(router.endpoint)
        try:
            replies: queue.Queue = queue.Queue()
            sub = session.declare_subscriber(f"{prefix}/pong", lambda s: replies.put(1))
            ping = declare_publisher(session, f"{prefix}/ping")
            deadline = time.monotonic() + 30
            while time.monotonic() < deadline:
                got = list(session.liveliness().get(f"{prefix}/alive", timeout=1.0))
                if any(r.ok is not None for r in got):
                    break
            for _ in range(50):  # warm-up
                ping.put_bytes(b"x")
                replies.get(timeout=5)
            times = []
            for _ in range(rounds):
                t0 = time.perf_counter()
                ping.put_bytes(b"x")
                replies.get(timeout=5)
                times.append(time.perf_counter() - t0)
            ping.put_bytes(b"quit")
            sub.undeclare()
        finally:
            close_session(session)
            try:
                pong.wait(timeout=5)
            except subprocess.TimeoutExpired:
                pong.kill()
                pong.wait()
    arr = np.array(times) * 1000
    return {"p50_ms": float(np.percentile(arr, 50)), "p99_ms": float(np.percentile(arr, 99))}


class MemorySampler:
    """Samples the resident memory of robot processes (children running agents.robot)."""

    def __init__(self) -> None:
        self.peak: dict[int, int] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True)

    def _loop(self) -> None:
        me = psutil.Process()
        while not self._stop.wait(0.25):
            for child in me.children(recursive=True):
                try:
                    if role_of(child)[1] is not None:  # a robot, forked or spawned
                        rss = child.memory_info().rss
                        self.peak[child.pid] = max(self.peak.get(child.pid, 0), rss)
                except psutil.Error:
                    continue

    def __enter__(self) -> MemorySampler:
        self._thread.start()
        return self

    def __exit__(self, *_: object) -> None:
        self._stop.set()
        self._thread.join()


def measure(n: int, ticks: int, workdir: Path) -> dict:
    path = workdir / f"bench{n}.toml"
    path.write_text(make_scenario(n, ticks))
    with MemorySampler() as mem:
        result = run(RunConfig(scenario=str(path), log_path=str(workdir / f"bench{n}.mcap")))
    log = open_log(result.log, warn=False)
    clock_times = [m.publish_time for m in log.messages(log.topics("clock"), decode="dict")]
    gaps = np.diff(np.array(clock_times, dtype=np.float64)) / 1e6  # ms
    span_s = (clock_times[-1] - clock_times[0]) / 1e9
    planning = [
        m.message["wall_planning_ms"] for m in log.messages(log.topics("status"), decode="dict")
    ]
    peaks = sorted(mem.peak.values())
    return {
        "robots": n,
        "ticks": len(clock_times),
        "ticks_per_s": (len(clock_times) - 1) / span_s if span_s > 0 else None,
        "tick_p50_ms": float(np.percentile(gaps, 50)),
        "tick_p99_ms": float(np.percentile(gaps, 99)),
        "planning_p50_ms": float(np.percentile(planning, 50)),
        "planning_p99_ms": float(np.percentile(planning, 99)),
        "robot_rss_mb_max": round(peaks[-1] / 2**20, 1) if peaks else None,
        "robot_rss_mb_median": round(peaks[len(peaks) // 2] / 2**20, 1) if peaks else None,
        "wall_s": round(result.wall_s, 2),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="1,2,4,8,16,32")
    parser.add_argument("--ticks", type=int, default=300)
    args = parser.parse_args()
    sizes = [int(x) for x in args.sizes.split(",")]
    floor = ping_pong()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for n in sizes:
            row = measure(n, args.ticks, Path(tmp))
            row["tick_over_rtt"] = round(row["tick_p50_ms"] / floor["p50_ms"], 1)
            rows.append(row)
            print(json.dumps(row), file=sys.stderr)
    OUT.mkdir(exist_ok=True)
    RESULTS.mkdir(exist_ok=True)
    report = {"ping_pong": floor, "runs": rows, "cpus": os.cpu_count()}
    (OUT / "bench_runtime.json").write_text(json.dumps(report, indent=2))
    lines = [
        f"Zenoh ping-pong round trip (floor): p50 {floor['p50_ms']:.3f} ms, "
        f"p99 {floor['p99_ms']:.3f} ms; {os.cpu_count()} CPUs.",
        "",
        "| robots | ticks/s | tick p50 ms | tick p99 ms | tick p50 / RTT | plan p50 ms "
        "| robot RSS MB (max) |",
        "|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['robots']} | {r['ticks_per_s']:.1f} | {r['tick_p50_ms']:.2f} | "
            f"{r['tick_p99_ms']:.2f} | {r['tick_over_rtt']} | {r['planning_p50_ms']:.2f} | "
            f"{r['robot_rss_mb_max']} |"
        )
    (RESULTS / "bench_runtime.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
