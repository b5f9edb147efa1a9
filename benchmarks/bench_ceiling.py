"""Ceiling benchmark: real runs' ticks/s against the bare lockstep's, with CPU per process role.

Run: .venv/bin/python -m benchmarks.bench_ceiling [--sizes 1,2,4,8,16,32] [--ticks 300]
Writes benchmarks/out/bench_ceiling.json and benchmarks/results/bench_ceiling.md.

For each swarm size, in this one process: the bare lockstep (``benchmarks.bare_lockstep``:
same processes and message pattern, no planning; the transport's ceiling) and a real run
(``coordinator.launch.run``) of ``make_scenario``: bench_runtime's shuttle with one lane per
robot (an (n+2)x40 hall, every robot shuttling between its lane's two ends for the whole run,
known map, sensing range 2, comm range 5; the ceiling runs before and after it). Both are
measured over the same window, from tick ``warmup`` to the end: CPU seconds (user + system,
psutil) of each child process read at the window's two ends; the real run's coordinator role
is this process (its embedded Zenoh router and supervisor).
Reported: ticks/s of both and their ratio, CPU ms per robot per tick by role, robot RSS,
wall time from launch to Clock tick 0, and the robot's CPU seconds by tick 1 (start-up).
The load other programs put on the machine during each window is reported too (2 shared
cores: the ratio is the number to compare across runs, not the absolute rates).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import pstats
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

import psutil

from benchmarks.bare_lockstep import BareResult, run_bare
from benchmarks.procs import role_of
from tlswarm.coordinator.launch import RunConfig, run
from tlswarm.logs.reader import open_log

OUT = Path(__file__).resolve().parent / "out"
RESULTS = Path(__file__).resolve().parent / "results"
ROLES = ("robots", "sim", "recorder", "router")  # "router": the coordinator with its router
WARMUP = 10


def make_scenario(n: int, ticks: int, *, cols: int = 40) -> str:
    """A hall of one lane (row) per robot; robot i shuttles between its lane's two ends.

    bench_runtime's shuttle puts two robots in a row from 16 robots on, and they can jam
    (the run then ends early); here each robot's shortest path stays in its own row, so every
    robot keeps moving for the whole run, and neighbours in the rows around it (comm range 5)
    still exchange shares. The hall grows with the swarm: n + 2 rows, ``cols`` columns.
    """
    rows = n + 2
    lines = ["#" * cols]
    for _ in range(n):
        lines.append("#a" + "." * (cols - 4) + "b#")
    lines.append("#" * cols)
    task = "F b"
    for k in range(30):
        task = f"F ({'a' if k % 2 == 0 else 'b'} & {task})"
    robots = []
    for i in range(n):
        # Staggered columns: robots turn at different ticks, as in a real swarm.
        c = 2 + (i * 7) % (cols - 4)
        robots.append(f'[[robot]]\nstart = [{1 + i}, {c}]\ntask = "{task}"\ncomm_range = 5\n')
    world = "\n".join(lines)
    assert len(lines) == rows
    return (
        f'[run]\nname = "lanes{n}"\nseed = 1\nmax_ticks = {ticks}\n\n'
        f'[world]\nmap = """\n{world}\n"""\nknown = "all"\n\n[sensing]\nrange = 2\n\n'
        + "\n".join(robots)
    )


def _cpu(proc: psutil.Process) -> float:
    t = proc.cpu_times()
    return t.user + t.system


class RunSampler:
    """``on_progress`` of a real run: reads the children's CPU at tick 1, ``warmup`` and the end.

    The coordinator calls it from its loop at every Clock (or 0.1 s), so a reading lags its
    tick by at most one tick; the rate is taken over the same readings, so both ends lag alike.
    """

    every_tick = True  # the coordinator calls us at every Clock (coordinator/launch.py)

    def __init__(self, ticks: int, warmup: int) -> None:
        self.me = psutil.Process()
        self.ticks = ticks
        self.warmup = warmup
        self.readings: dict[str, dict[str, Any]] = {}

    def read(self, tick: int, final: bool = False) -> dict[str, Any]:
        cpu = dict.fromkeys(ROLES, 0.0)
        robot_cpu, robot_rss, robot_uss = [], [], []
        robots = []
        # CPU first, every process in one quick pass (a slow pass near the run's end would
        # miss the robots that left meanwhile); memory after it.
        for child in self.me.children(recursive=True):  # forked robots are grandchildren
            try:
                role, index = role_of(child)
                if role is None:
                    continue
                used = _cpu(child)
                cpu[role] += used
                if index is not None:
                    robot_cpu.append(used)
                    robots.append(child)
            except psutil.Error:
                continue
        cpu["router"] = _cpu(self.me)
        busy = psutil.cpu_times()
        at = time.monotonic()
        for child in robots:
            with contextlib.suppress(psutil.Error):
                robot_rss.append(child.memory_info().rss)
                if final:  # USS reads smaps: only at the last reading
                    robot_uss.append(child.memory_full_info().uss)
        return {
            "tick": tick,
            "at": at,
            "cpu": cpu,
            "robot_cpu": robot_cpu,
            "robot_rss": robot_rss,
            "robot_uss": robot_uss,
            "system_busy": sum(busy) - busy.idle - getattr(busy, "iowait", 0.0),
        }

    def __call__(self, tick: int, _failed: int, _elapsed: float) -> None:
        # "last" ten ticks before the end, so that no robot has left while it is read.
        for name, at in (("start", 1), ("first", self.warmup), ("last", self.ticks - 10)):
            if name not in self.readings and tick >= at:
                self.readings[name] = self.read(tick, final=name == "last")


def measure_real(n: int, ticks: int, workdir: Path, warmup: int = WARMUP) -> dict[str, Any]:
    path = workdir / f"ceiling{n}.toml"
    path.write_text(make_scenario(n, ticks))
    log_path = workdir / f"ceiling{n}.mcap"
    sampler = RunSampler(ticks, warmup)
    launched = time.time()
    result = run(RunConfig(scenario=str(path), log_path=str(log_path), progress=False), sampler)
    log = open_log(result.log, warn=False)
    clock0 = next(m for m in log.messages(log.topics("clock"), decode="dict"))
    # Nothing lost under load (BLOCK publishers): ticks 0..K-1 each have every robot's Obs,
    # Share, Status and Cmd and a Clock; tick K (the last) has the final Clock and Obs.
    counts: dict[str, int] = {}
    for record in log.records:
        channel = record.topic.rsplit("/", 1)[-1]
        counts[channel] = counts.get(channel, 0) + 1
    k = result.ticks
    expected = {"clock": k + 1, "obs": n * (k + 1), "share": n * k, "status": n * k, "cmd": n * k}
    lost = {c: (counts.get(c, 0), want) for c, want in expected.items() if counts.get(c, 0) != want}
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
    uss = sorted(b.get("robot_uss") or [0])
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
        # Unique set size: the memory a robot holds alone (forked robots share the fork
        # server's pages, which RSS counts in full for each of them).
        "robot_uss_mb_median": round(uss[len(uss) // 2] / 2**20, 1),
        "launch_to_tick0_s": round(clock0.publish_time / 1e9 - launched, 2),
        "robot_start_cpu_s": round(start_cpu[len(start_cpu) // 2], 3),
        "other_load_cores": round(others, 2),
        "wall_s": round(result.wall_s, 2),
        "messages": counts,
        "messages_missing": {c: f"{got} of {want}" for c, (got, want) in lost.items()},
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


class ProfileSampler(RunSampler):
    """A RunSampler that also runs py-spy over the window on one robot (a middle lane: the most
    neighbours), the sim, the recorder and this process (the coordinator), and reads every
    thread's CPU at the window's ends."""

    def __init__(self, ticks: int, warmup: int, outdir: Path, rate: int, robot: int) -> None:
        super().__init__(ticks, warmup)
        self.outdir = outdir
        self.rate = rate
        self.robot = robot
        self.spies: dict[str, subprocess.Popen[bytes]] = {}
        self.targets: dict[str, int] = {}
        self.threads: dict[str, dict[str, dict[int, tuple[str, float]]]] = {}
        self.created: dict[int, float] = {}

    def _targets(self) -> dict[str, int]:
        found = {"coordinator": self.me.pid}
        for child in self.me.children(recursive=True):
            with contextlib.suppress(psutil.Error):
                role, index = role_of(child)
                if index is not None:
                    self.created[child.pid] = child.create_time()
                    if index == self.robot:
                        found[f"robot{self.robot}"] = child.pid
                elif role is not None and role != "robots":
                    found[role] = child.pid
        return found

    def _thread_cpu(self) -> dict[str, dict[int, tuple[str, float]]]:
        out: dict[str, dict[int, tuple[str, float]]] = {}
        for name, pid in self.targets.items():
            by_id: dict[int, tuple[str, float]] = {}
            with contextlib.suppress(psutil.Error):
                for thread in psutil.Process(pid).threads():
                    try:
                        comm = Path(f"/proc/{pid}/task/{thread.id}/comm").read_text().strip()
                    except OSError:
                        comm = "?"
                    # zenoh's runtime threads are numbered (rx-0, tx-1...): one entry per kind
                    kind = comm.rstrip("0123456789").rstrip("-_") or comm
                    by_id[thread.id] = (kind, thread.user_time + thread.system_time)
            out[name] = by_id
        return out

    def __call__(self, tick: int, failed: int, elapsed: float) -> None:
        had = set(self.readings)
        super().__call__(tick, failed, elapsed)
        new = set(self.readings) - had
        if "start" in new:
            self.targets = self._targets()
        if "first" in new:
            self.threads["first"] = self._thread_cpu()
            spy = Path(sys.executable).with_name("py-spy")
            for name, pid in self.targets.items() if self.rate else ():
                out = self.outdir / f"{name}.txt"
                cmd = [str(spy), "record", "-p", str(pid), "-r", str(self.rate), "-f", "raw"]
                # --gil: only samples that hold the GIL, i.e. Python running (waits excluded)
                cmd += ["--nolineno", "--nonblocking", "--gil", "-o", str(out)]
                self.spies[name] = subprocess.Popen(
                    cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
                )
        if "last" in new:
            self.threads["last"] = self._thread_cpu()
            for proc in self.spies.values():
                proc.send_signal(signal.SIGINT)  # py-spy writes its file and exits

    def reap(self) -> None:
        for proc in self.spies.values():
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def folded(path: Path, top: int = 15) -> dict[str, Any]:
    """Self and inclusive sample counts per function of a py-spy raw (folded) file."""
    own: dict[str, int] = {}
    incl: dict[str, int] = {}
    total = 0
    for line in path.read_text().splitlines():
        stack, _, count = line.rpartition(" ")
        if not stack or not count.isdigit():
            continue
        n = int(count)
        total += n
        frames = stack.split(";")
        own[frames[-1]] = own.get(frames[-1], 0) + n
        for frame in set(frames):
            incl[frame] = incl.get(frame, 0) + n

    def best(counts: dict[str, int]) -> list[tuple[str, int, float]]:
        ranked = sorted(counts.items(), key=lambda kv: -kv[1])[:top]
        return [(f, c, round(100.0 * c / max(total, 1), 1)) for f, c in ranked]

    return {"samples": total, "self": best(own), "inclusive": best(incl)}


def thread_deltas(
    first: dict[int, tuple[str, float]], last: dict[int, tuple[str, float]], ticks: int
) -> dict[str, float]:
    """CPU ms per tick by thread kind between two readings (threads by id; a thread that
    ended in between is missing, one that started is counted whole)."""
    out: dict[str, float] = {}
    for tid, (kind, cpu) in last.items():
        out[kind] = out.get(kind, 0.0) + cpu - first.get(tid, (kind, 0.0))[1]
    return {k: round(v * 1000.0 / ticks, 3) for k, v in sorted(out.items(), key=lambda kv: -kv[1])}


def cprofile_top(folder: Path, calls: int, top: int = 40) -> dict[str, Any]:
    """Every robot's cProfile dump merged: top functions by own and cumulative time, in ms
    per robot per tick (``calls`` = robots x ticks)."""
    files = sorted(str(p) for p in folder.glob("robot-*.prof"))
    if not files:
        return {}
    stats = pstats.Stats(*files)
    rows = stats.stats  # type: ignore[attr-defined]  # {(file, line, fn): (cc, nc, tt, ct, _)}

    def name(key: tuple[str, int, str]) -> str:
        path, line, fn = key
        short = "/".join(Path(path).parts[-2:]) if path not in ("~", "") else ""
        return f"{fn} ({short}:{line})" if short else fn

    def best(index: int) -> list[tuple[str, float]]:
        ranked = sorted(rows.items(), key=lambda kv: -kv[1][index])[:top]
        return [(name(k), round(v[index] * 1000.0 / calls, 4)) for k, v in ranked]

    return {"profiles": len(files), "own_ms": best(2), "cumulative_ms": best(3)}


def profile(
    n: int, ticks: int, outdir: Path, rate: int = 500, cprofile: bool = False
) -> dict[str, Any]:
    """One real run of ``n`` robots under py-spy (one robot, sim, recorder, coordinator);
    ``cprofile``: instead, every robot under cProfile (``TLSWARM_PROFILE``), no py-spy."""
    spy = Path(sys.executable).with_name("py-spy")
    if not spy.exists():
        raise SystemExit(f"--profile: {spy} not found (.venv/bin/pip install py-spy)")
    outdir.mkdir(parents=True, exist_ok=True)
    scenario = outdir / f"profile{n}.toml"
    scenario.write_text(make_scenario(n, ticks))
    log_path = outdir / f"profile{n}.mcap"
    sampler = ProfileSampler(ticks, WARMUP, outdir, 0 if cprofile else rate, n // 2)
    prof_dir = outdir / "cprofile"
    prof_dir.mkdir(exist_ok=True)
    saved = os.environ.get("TLSWARM_PROFILE")
    if cprofile:
        os.environ["TLSWARM_PROFILE"] = str(prof_dir)  # the robots inherit our environment
    try:
        result = run(
            RunConfig(scenario=str(scenario), log_path=str(log_path), progress=False), sampler
        )
    finally:
        sampler.reap()
        if cprofile:
            os.environ.pop("TLSWARM_PROFILE")
            if saved is not None:
                os.environ["TLSWARM_PROFILE"] = saved
    a, b = sampler.readings["first"], sampler.readings["last"]
    window = b["tick"] - a["tick"]
    seconds = b["at"] - a["at"]
    log = open_log(result.log, warn=False)
    first_cmd: dict[int, int] = {}
    for m in log.messages(log.topics("cmd"), decode="dict"):
        first_cmd.setdefault(m.message["robot"], m.publish_time)
    pid_of = {int(t.split("/")[-2]): pids[0] for t, pids in log.pids.items() if "/cmd" in t}
    to_cmd = sorted(
        first_cmd[r] / 1e9 - sampler.created[pid]
        for r, pid in pid_of.items()
        if pid in sampler.created
    )
    roles: dict[str, Any] = {}
    for name in sampler.targets:
        threads = thread_deltas(
            sampler.threads["first"][name], sampler.threads["last"][name], window
        )
        stacks = folded(outdir / f"{name}.txt") if (outdir / f"{name}.txt").exists() else {}
        roles[name] = {
            "cpu_ms_per_tick_by_thread": dict(sorted(threads.items(), key=lambda kv: -kv[1])),
            "cpu_ms_per_tick": round(sum(threads.values()), 3),
            "python_ms_per_tick": round(stacks.get("samples", 0) / rate * 1000.0 / window, 3)
            if stacks
            else None,
            "stacks": stacks,
        }
    return {
        "robots": n,
        "ticks": result.ticks,
        "window_ticks": window,
        "ticks_per_s": round(window / seconds, 2),
        "rate_hz": rate,
        "roles": roles,
        "cpu_ms_per_robot_tick": {
            r: round((b["cpu"][r] - a["cpu"][r]) * 1000.0 / (n * window), 3) for r in ROLES
        },
        "cprofile": cprofile_top(prof_dir, n * result.ticks) if cprofile else {},
        "robot_start_cpu_s": sorted(round(x, 2) for x in sampler.readings["start"]["robot_cpu"]),
        "robot_start_to_first_cmd_s": [round(x, 2) for x in to_cmd],
    }


def mean_bare(a: dict[str, Any], b: dict[str, Any]) -> dict[str, Any]:
    """The two ceiling runs of one size as one row: numbers averaged, the rest from ``a``."""
    out = dict(a)
    for key, value in a.items():
        if isinstance(value, float) and not isinstance(value, bool):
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
        "Real run: `make_scenario` here (one lane per robot in an (n+2)x40 hall, every robot "
        "shuttles end to end of its lane for the whole run, known map, sensing range 2, comm "
        "range 5). Ceiling: benchmarks/bare_lockstep.py (same "
        "processes and message pattern, no planning), run just before and just after the real "
        "run, mean of the two (both in the JSON). Both measured from tick "
        f"{WARMUP} to the end (the real run: to 10 ticks before it); CPU is ms per robot per "
        "tick, by role "
        "robots / sim / recorder / router (coordinator + embedded router) / total.",
        "",
        "| robots | ceiling ticks/s (before, after) | tlswarm ticks/s | fraction | CPU fraction "
        "| CPU tlswarm | CPU ceiling "
        "| robot RSS MB tlswarm (ceiling) | robot USS MB | launch to tick 0 s tlswarm (ceiling) "
        "| robot start CPU s | other load cores |",
        "|---:|---:|---:|---:|---:|---|---|---:|---:|---:|---:|---:|",
    ]
    for row in rows:
        bare, real = row["bare"], row["real"]
        runs = ", ".join(f"{x:.0f}" for x in bare["ticks_per_s_runs"])
        lines.append(
            f"| {real['robots']} | {bare['ticks_per_s']:.1f} ({runs}) | {real['ticks_per_s']:.1f} "
            f"| {row['fraction']:.2f} | {row['cpu_fraction']:.2f} "
            f"| {roles(real['cpu_ms_per_robot_tick'])} "
            f"| {roles(bare['cpu_ms_per_robot_tick'])} "
            f"| {real['robot_rss_mb_median']} ({bare['robot_rss_mb_median']}) "
            f"| {real.get('robot_uss_mb_median', '')} "
            f"| {real['launch_to_tick0_s']} ({bare['launch_to_tick0_s']}) "
            f"| {real['robot_start_cpu_s']} "
            f"| {real['other_load_cores']} ({bare['other_load_cores']}) |"
        )
    missing = {r["real"]["robots"]: r["real"].get("messages_missing") for r in rows}
    lost = {n: m for n, m in missing.items() if m}
    lines += [
        "",
        "Messages: "
        + (
            f"missing from the logs: {lost}"
            if lost
            else "every real run's log holds every Clock, Obs, Share, Status and Cmd of every "
            "tick (BLOCK publishers: nothing dropped under load)."
        ),
        "",
        "Fraction: tlswarm ticks/s / ceiling ticks/s. CPU fraction: the ceiling's total CPU "
        "per robot per tick / ours (what the fraction would be if the run were CPU-bound on "
        "cores of its own; less sensitive to the others' load than ticks/s).",
        "",
        "Robot start CPU: a robot process's CPU seconds from its start to tick 1 (median; "
        "start-up, warm-up step, waiting, ticks 0-1). Other load: real run (ceiling run).",
    ]
    return "\n".join(lines) + "\n"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="1,2,4,8,16,32")
    parser.add_argument("--ticks", type=int, default=300)
    parser.add_argument(
        "--profile",
        type=int,
        metavar="N",
        help="instead: one real run of N robots under py-spy (needs py-spy in the venv), "
        "written to benchmarks/out/bench_ceiling_profile.json",
    )
    parser.add_argument(
        "--cprofile",
        action="store_true",
        help="with --profile: every robot under cProfile instead of py-spy "
        "(benchmarks/out/bench_ceiling_cprofile.json)",
    )
    parser.add_argument(
        "--append",
        action="store_true",
        help="keep the other sizes of the last benchmarks/out/bench_ceiling.json in the table",
    )
    args = parser.parse_args()
    if args.profile:
        with tempfile.TemporaryDirectory(prefix="bench-profile-") as tmp:
            found = profile(args.profile, args.ticks, Path(tmp), cprofile=args.cprofile)
            OUT.mkdir(exist_ok=True)
            if args.cprofile:
                (OUT / "bench_ceiling_cprofile.json").write_text(json.dumps(found, indent=2))
                print(json.dumps(found, indent=2))
                return 0
            for name in found["roles"]:
                with contextlib.suppress(OSError):
                    (OUT / f"profile_{name}.txt").write_text(
                        (Path(tmp) / f"{name}.txt").read_text()
                    )
        (OUT / "bench_ceiling_profile.json").write_text(json.dumps(found, indent=2))
        print(json.dumps(found, indent=2))
        return 0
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
                "cpu_fraction": bare["cpu_ms_per_robot_tick"]["total"]
                / real["cpu_ms_per_robot_tick"]["total"],
            }
            row["command"] = command.strip()
            row["load_avg_at_start"] = [round(x, 2) for x in os.getloadavg()]
            rows.append(row)
            print(json.dumps(row), file=sys.stderr)
    OUT.mkdir(exist_ok=True)
    RESULTS.mkdir(exist_ok=True)
    if args.append and (OUT / "bench_ceiling.json").exists():
        old = json.loads((OUT / "bench_ceiling.json").read_text())
        for row in old["runs"]:
            row.setdefault("command", old["command"].strip())
        kept = [r for r in old["runs"] if r["real"]["robots"] not in sizes]
        rows = sorted(kept + rows, key=lambda r: r["real"]["robots"])
    commands = list(dict.fromkeys(r["command"] for r in rows))
    report = {"command": " && ".join(commands), "machine": info, "warmup": WARMUP, "runs": rows}
    (OUT / "bench_ceiling.json").write_text(json.dumps(report, indent=2))
    text = table(rows, "` then `".join(commands), info)
    (RESULTS / "bench_ceiling.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
