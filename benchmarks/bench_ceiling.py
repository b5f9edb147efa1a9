"""Ceiling benchmark: real runs' ticks/s against the bare lockstep's, with CPU per process role.

Run: .venv/bin/python -m benchmarks.bench_ceiling [--sizes 1,2,4,8,16,32] [--ticks 300]
Writes benchmarks/out/bench_ceiling.json and benchmarks/results/bench_ceiling.md.

For each swarm size, in this one process: the bare lockstep (``benchmarks.bare_lockstep``:
same processes and message pattern, no planning; the transport's ceiling) and a real run
(``coordinator.launch.run``) of bench_runtime's shuttle scenario (an open 24x40 hall, every
robot shuttling between its two ends for the whole run, known map, sensing range 2, comm
range 5). Both are measured over the same window: from tick ``warmup`` to the end, CPU
seconds (user + system, psutil) of each child process read at the window's two ends; the
real run's coordinator role is this process (its embedded Zenoh router and supervisor).
Reported: ticks/s of both and their ratio, CPU ms per robot per tick by role, robot RSS,
wall time from launch to Clock tick 0, and the robot's CPU seconds by tick 1 (start-up).
The load other programs put on the machine during each window is reported too (2 shared
cores: the ratio is the number to compare across runs, not the absolute rates).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

import psutil

from benchmarks.bare_lockstep import BareResult, run_bare
from benchmarks.bench_runtime import make_scenario
from tlswarm.coordinator.launch import RunConfig, run
from tlswarm.logs.reader import open_log

OUT = Path(__file__).resolve().parent / "out"
RESULTS = Path(__file__).resolve().parent / "results"
ROLE_OF = {  # a child's role by the module in its command line
    "tlswarm.agents.robot": "robots",
    "tlswarm.sim": "sim",
    "tlswarm.logs.recorder": "recorder",
}
ROLES = ("robots", "sim", "recorder", "router")  # "router": the coordinator with its router
WARMUP = 10


def _cpu(proc: psutil.Process) -> float:
    t = proc.cpu_times()
    return t.user + t.system


class RunSampler:
    """``on_progress`` of a real run: reads the children's CPU at tick 1, ``warmup`` and the end.

    The coordinator calls it from its loop at every Clock (or 0.1 s), so a reading lags its
    tick by at most one tick; the rate is taken over the same readings, so both ends lag alike.
    """

    def __init__(self, ticks: int, warmup: int) -> None:
        self.me = psutil.Process()
        self.ticks = ticks
        self.warmup = warmup
        self.readings: dict[str, dict[str, Any]] = {}

    def read(self, tick: int) -> dict[str, Any]:
        cpu = dict.fromkeys(ROLES, 0.0)
        robot_cpu, robot_rss = [], []
        for child in self.me.children():
            try:
                role = next((r for m, r in ROLE_OF.items() if m in child.cmdline()), None)
                if role is None:
                    continue
                used = _cpu(child)
                cpu[role] += used
                if role == "robots":
                    robot_cpu.append(used)
                    robot_rss.append(child.memory_info().rss)
            except psutil.Error:
                continue
        cpu["router"] = _cpu(self.me)
        busy = psutil.cpu_times()
        return {
            "tick": tick,
            "at": time.monotonic(),
            "cpu": cpu,
            "robot_cpu": robot_cpu,
            "robot_rss": robot_rss,
            "system_busy": sum(busy) - busy.idle - getattr(busy, "iowait", 0.0),
        }

    def __call__(self, tick: int, _failed: int, _elapsed: float) -> None:
        for name, at in (("start", 1), ("first", self.warmup), ("last", self.ticks - 2)):
            if name not in self.readings and tick >= at:
                self.readings[name] = self.read(tick)


def measure_real(n: int, ticks: int, workdir: Path, warmup: int = WARMUP) -> dict[str, Any]:
    path = workdir / f"ceiling{n}.toml"
    path.write_text(make_scenario(n, ticks))
    log_path = workdir / f"ceiling{n}.mcap"
    sampler = RunSampler(ticks, warmup)
    launched = time.time()
    result = run(RunConfig(scenario=str(path), log_path=str(log_path), progress=False), sampler)
    log = open_log(result.log, warn=False)
    clock0 = next(m for m in log.messages(log.topics("clock"), decode="dict"))
    a, b = sampler.readings.get("first"), sampler.readings.get("last")
    if a is None or b is None:
        raise RuntimeError(f"{n} robots: the run ended at tick {result.ticks} ({result.ended})")
    window = b["tick"] - a["tick"]
    seconds = b["at"] - a["at"]
    cpu = {r: (b["cpu"][r] - a["cpu"][r]) * 1000.0 / (n * window) for r in ROLES}
    cpu["total"] = sum(cpu.values())
    ours = sum(b["cpu"].values()) - sum(a["cpu"].values())
    others = (b["system_busy"] - a["system_busy"] - ours) / seconds
    rss = sorted(b["robot_rss"])
    start_cpu = sorted(sampler.readings["start"]["robot_cpu"])
    return {
        "robots": n,
        "ended": result.ended,
        "ticks": result.ticks,
        "window_ticks": window,
        "ticks_per_s": round(window / seconds, 2),
        "cpu_ms_per_robot_tick": {k: round(v, 3) for k, v in cpu.items()},
        "robot_rss_mb_median": round(rss[len(rss) // 2] / 2**20, 1),
        "robot_rss_mb_max": round(rss[-1] / 2**20, 1),
        "launch_to_tick0_s": round(clock0.publish_time / 1e9 - launched, 2),
        "robot_start_cpu_s": round(start_cpu[len(start_cpu) // 2], 3),
        "other_load_cores": round(others, 2),
        "wall_s": round(result.wall_s, 2),
    }


def measure_bare(n: int, ticks: int, warmup: int = WARMUP) -> dict[str, Any]:
    me = psutil.Process()

    def tree() -> float:  # this process and its reaped children (the bare ones are reaped)
        t = me.cpu_times()
        return t.user + t.system + t.children_user + t.children_system

    def system_busy() -> float:
        t = psutil.cpu_times()
        return sum(t) - t.idle - getattr(t, "iowait", 0.0)

    mine, busy0, started = tree(), system_busy(), time.monotonic()
    bare: BareResult = run_bare(n, ticks, warmup=warmup)
    seconds = time.monotonic() - started
    # Other programs' load over the whole bare run (start-up included).
    ours = tree() - mine
    busy = system_busy() - busy0
    row = asdict(bare)
    row["other_load_cores"] = round((busy - ours) / seconds, 2)
    got = sum(bare.messages.values())
    if got != bare.expected_messages:
        raise RuntimeError(f"bare {n}: recorder got {got} messages, not {bare.expected_messages}")
    return row


def mean_bare(a: dict[str, Any], b: dict[str, Any]) -> dict[str, Any]:
    """The two ceiling runs of one size as one row: numbers averaged, the rest from ``a``."""
    out = dict(a)
    for key, value in a.items():
        if isinstance(value, float | int) and not isinstance(value, bool) and key != "robots":
            out[key] = round((value + b[key]) / 2, 3)
    out["cpu_ms_per_robot_tick"] = {
        k: round((v + b["cpu_ms_per_robot_tick"][k]) / 2, 3)
        for k, v in a["cpu_ms_per_robot_tick"].items()
    }
    out["ticks_per_s_runs"] = [a["ticks_per_s"], b["ticks_per_s"]]
    return out


def machine() -> dict[str, Any]:
    model = ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {
        "cpus": os.cpu_count(),
        "cpu_model": model,
        "python": platform.python_version(),
        "platform": platform.platform(),
        "memory_gb": round(psutil.virtual_memory().total / 2**30, 1),
        "load_avg_at_start": [round(x, 2) for x in os.getloadavg()],
    }


def table(rows: list[dict[str, Any]], command: str, info: dict[str, Any]) -> str:
    def roles(cpu: dict[str, float]) -> str:
        return " / ".join(f"{cpu[r]:.2f}" for r in (*ROLES, "total"))

    lines = [
        "# Runtime against its transport ceiling (issue 15)",
        "",
        f"Command: `{command}`",
        "",
        f"Machine: {info['cpus']} CPUs ({info['cpu_model']}), {info['memory_gb']} GB, "
        f"Python {info['python']}, {info['platform']}; shared with other engineers "
        f"(load average at start {info['load_avg_at_start']}; 'other load' = cores busy with "
        "other programs during the measured window).",
        "",
        "Real run: bench_runtime's shuttle scenario (24x40 open hall, every robot shuttles "
        "end to end for the whole run, known map). Ceiling: benchmarks/bare_lockstep.py (same "
        "processes and message pattern, no planning), run just before and just after the real "
        "run, mean of the two (both in the JSON). Both measured from tick "
        f"{WARMUP} to the end; CPU is ms per robot per tick, by role "
        "robots / sim / recorder / router (coordinator + embedded router) / total.",
        "",
        "| robots | ceiling ticks/s (before, after) | tlswarm ticks/s | fraction "
        "| CPU tlswarm | CPU ceiling "
        "| robot RSS MB tlswarm (ceiling) | launch to tick 0 s tlswarm (ceiling) "
        "| robot start CPU s | other load cores |",
        "|---:|---:|---:|---:|---|---|---:|---:|---:|---:|",
    ]
    for row in rows:
        bare, real = row["bare"], row["real"]
        runs = ", ".join(f"{x:.0f}" for x in bare["ticks_per_s_runs"])
        lines.append(
            f"| {real['robots']} | {bare['ticks_per_s']:.1f} ({runs}) | {real['ticks_per_s']:.1f} "
            f"| {row['fraction']:.2f} | {roles(real['cpu_ms_per_robot_tick'])} "
            f"| {roles(bare['cpu_ms_per_robot_tick'])} "
            f"| {real['robot_rss_mb_median']} ({bare['robot_rss_mb_median']}) "
            f"| {real['launch_to_tick0_s']} ({bare['launch_to_tick0_s']}) "
            f"| {real['robot_start_cpu_s']} "
            f"| {real['other_load_cores']} ({bare['other_load_cores']}) |"
        )
    lines += [
        "",
        "Robot start CPU: a robot process's CPU seconds from its start to tick 1 (median; "
        "start-up, warm-up step, waiting, ticks 0-1). Other load: real run (ceiling run).",
    ]
    return "\n".join(lines) + "\n"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="1,2,4,8,16,32")
    parser.add_argument("--ticks", type=int, default=300)
    args = parser.parse_args()
    sizes = [int(x) for x in args.sizes.split(",")]
    if args.ticks < WARMUP + 20:
        parser.error(f"--ticks {args.ticks}: expected at least {WARMUP + 20}")
    command = ".venv/bin/python -m benchmarks.bench_ceiling " + " ".join(sys.argv[1:])
    info = machine()
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench-ceiling-") as tmp:
        for n in sizes:
            # The ceiling is run before and after the real run (the load of others on the
            # shared cores drifts); the ceiling is their mean, both are kept.
            before = measure_bare(n, args.ticks - WARMUP)
            real = measure_real(n, args.ticks, Path(tmp))
            after = measure_bare(n, args.ticks - WARMUP)
            bare = mean_bare(before, after)
            row = {
                "bare": bare,
                "bare_runs": [before, after],
                "real": real,
                "fraction": real["ticks_per_s"] / bare["ticks_per_s"],
            }
            rows.append(row)
            print(json.dumps(row), file=sys.stderr)
    OUT.mkdir(exist_ok=True)
    RESULTS.mkdir(exist_ok=True)
    report = {"command": command, "machine": info, "warmup": WARMUP, "runs": rows}
    (OUT / "bench_ceiling.json").write_text(json.dumps(report, indent=2))
    text = table(rows, command.strip(), info)
    (RESULTS / "bench_ceiling.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
