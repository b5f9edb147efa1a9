"""Replay benchmark: per-robot replay and whole-swarm re-simulation against the original run.

Run: .venv/bin/python -m benchmarks.bench_replay [--ticks 1000] [--robots 3 8 16] [--large]
(default: 3 robots; --large adds 8 and 16). Writes benchmarks/out/bench_replay.json and
benchmarks/results/bench_replay.md. Every number is a ratio against the original run of the
same swarm measured in the same process: `speed-up` = original wall time / replay wall time
(more is faster). The per-robot replay of the smallest swarm is split into its parts.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from tlswarm.coordinator.launch import RunConfig, run
from tlswarm.coordinator.resimulate import replay
from tlswarm.logs.reader import open_log
from tlswarm.logs.robot_replay import replay_robot

OUT = Path(__file__).resolve().parent / "out"
RESULTS = Path(__file__).resolve().parent / "results"
ROOT = Path(__file__).resolve().parent.parent
TARGET = 50.0  # per-robot replay at least this many times faster than the original run
REPEATS = 3  # each per-robot replay is timed this many times; the best counts
_SETUP = "planner set-up (scenario, mind_for: task -> DFA)"
_DECODE = "decoding logged obs and heard shares (wire.codec.decode_fast, with a memo)"
_COMPARE = "comparing share, status and cmd with the log (as bytes, plan texts remembered)"
_STEPS = "planner steps (agent.step with the heard shares, every tick)"


def make_scenario(robots: int, ticks: int) -> str:
    """Robots shuttling along their own 20-cell corridors (tests/data/long.toml's world) with a
    task long enough (60 crossings of 19 ticks) that none finishes before ``ticks``."""
    lines = ["#" * 22]
    for _ in range(robots):
        lines += ["#a" + "." * 18 + "b#", "#" * 22]
    task = "F beta"
    for k in range(59):
        task = f"F ({'alpha' if k % 2 == 0 else 'beta'} & {task})"
    parts = [
        f'[run]\nname = "replaybench"\nseed = 1\nmax_ticks = {ticks}\ncontrol_period = 0.5\n',
        '[world]\nmap = """\n' + "\n".join(lines) + '\n"""\nknown = "all"\n',
        '[labels]\na = "alpha"\nb = "beta"\n',
    ]
    for i in range(robots):
        parts.append(f'[[robot]]\nstart = [{2 * i + 1}, 10]\ntask = "{task}"\n')
    return "\n".join(parts)


def _lockstep_wall(log) -> float:
    """Seconds from the first to the last Clock as the recorder received them (no start-up)."""
    clocks = [r.publish_time for r in log.records if r.topic.endswith("/clock")]
    return (max(clocks) - min(clocks)) / 1e9 if len(clocks) > 1 else 0.0


def _best(fn, repeats: int = REPEATS) -> tuple[float, object]:
    """The best wall time of ``repeats`` calls of ``fn`` and its (last) result."""
    best, result = float("inf"), None
    for _ in range(repeats):
        started = time.perf_counter()
        result = fn()
        best = min(best, time.perf_counter() - started)
    return best, result


def _forget_parses() -> None:
    """Empty agents.logic.translate's formula memo, so a timed replay pays its parse as a
    fresh process would (the memo saves the repeated parses within one replay only)."""
    from tlswarm.agents.logic import translate

    translate._PARSED.clear()


def _cold_replay(log, robot: int):
    _forget_parses()
    return replay_robot(log, robot)


def _phases(log, robot: int) -> dict[str, float]:
    """The per-robot replay's parts, each timed alone, best of REPEATS (seconds)."""
    from tlswarm.agents.minds.select import mind_for
    from tlswarm.agents.scenario import parse_scenario
    from tlswarm.logs.robot_replay import _same_bytes
    from tlswarm.wire.codec import decode_fast
    from tlswarm.wire.messages import Obs, Share

    total, _ = _best(lambda: _cold_replay(log, robot))

    def set_up():
        _forget_parses()
        return mind_for(parse_scenario(log.scenario), robot)

    setup, agent = _best(set_up)

    obs_topic = log.topics("obs", robot)[0]
    share_topics = set(log.topics("share"))
    shares = {}
    for r in log.records:
        if r.topic in share_topics:
            shares[(r.tick, log.channels[r.topic].robot)] = r.data
    outputs = {name: {} for name in ("share", "status", "cmd")}
    for name, per in outputs.items():
        for r in log.records:
            if r.topic in log.topics(name, robot):
                per[r.tick] = r.data
    obs_data = [r.data for r in log.records if r.topic == obs_topic]

    def decode_all():
        memo: dict = {}  # a fresh memo per call, as replay_robot keeps one per replay
        observations = [decode_fast(Obs, data, memo) for data in obs_data]
        inboxes = [
            tuple(
                decode_fast(Share, shares[(o.tick - 1, j)], memo)
                for j in o.neighbours
                if j != robot and (o.tick - 1, j) in shares
            )
            for o in observations
        ]
        return observations, inboxes

    decoding, (observations, inboxes) = _best(decode_all)

    def step_all():
        state, produced = agent.initial(), []
        for o, inbox in zip(observations, inboxes, strict=True):
            if o.tick in outputs["cmd"]:
                state, cmd, share, status = agent.step(state, o, inbox)
                produced += [(share, outputs["share"][o.tick]), (status, outputs["status"][o.tick])]
                produced.append((cmd, outputs["cmd"][o.tick]))
        return produced

    stepping, produced = _best(step_all)

    def compare_all():
        plans: dict = {}  # fresh per call, as in replay_robot
        return all(_same_bytes(v, logged, plans) for v, logged in produced)

    comparing, same = _best(compare_all)
    assert same
    return {
        "total_s": total,
        _SETUP: setup,
        _STEPS: stepping,
        _DECODE: decoding,
        _COMPARE: comparing,
        "the rest: reading the records, the loop": max(
            0.0, total - setup - stepping - decoding - comparing
        ),
    }


def _command_line(log_path: Path, robot: int) -> float:
    """Wall seconds of `tlswarm replay LOG --robot ID` as a user runs it (a fresh Python)."""
    started = time.perf_counter()
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "tlswarm.coordinator",
            "replay",
            str(log_path),
            "--robot",
            str(robot),
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
        check=False,
    )
    wall = time.perf_counter() - started
    assert result.returncode == 0 and "identical" in result.stdout, result.stderr
    return wall


def measure(robots: int, ticks: int, *, whole: bool, profile: bool) -> dict:
    """One swarm size: the original run, then every replay of its log."""
    with tempfile.TemporaryDirectory(prefix="bench-replay-") as tmp:
        scenario = Path(tmp) / "replaybench.toml"
        scenario.write_text(make_scenario(robots, ticks))
        log_path = Path(tmp) / "original.mcap"
        print(f"original run: {robots} robots, {ticks} ticks ...", file=sys.stderr)
        load_before = os.getloadavg()[0]  # how busy the shared box was (1-minute average)
        started = time.monotonic()
        result = run(RunConfig(scenario=str(scenario), log_path=str(log_path), progress=False))
        original_s = time.monotonic() - started
        started = time.perf_counter()
        log = open_log(log_path)
        open_s = time.perf_counter() - started
        row = {
            "load_before": load_before,
            "robots": robots,
            "ticks": log.ticks,
            "records": len(log.records),
            "run_end": result.ended,
            "original_wall_s": original_s,
            "original_lockstep_s": _lockstep_wall(log),
            "open_log_s": open_s,
        }
        if whole:
            print("whole-swarm re-simulation ...", file=sys.stderr)
            again = replay(log)
            assert again.comparison.identical, again.describe()
            row["whole_replay_wall_s"] = again.wall_s
        print(f"per-robot replays of {len(log.robots)} robots ...", file=sys.stderr)
        walls, cpus = [], []
        for robot in log.robots:
            # Best of REPEATS: the box is shared, and a replay (a fraction of a second of CPU)
            # is far more exposed to a neighbour's burst than the run's tens of seconds.
            best = best_cpu = float("inf")
            for _ in range(REPEATS):
                _forget_parses()
                started, cpu = time.perf_counter(), time.process_time()
                r = replay_robot(log, robot)
                best = min(best, time.perf_counter() - started)
                best_cpu = min(best_cpu, time.process_time() - cpu)
                assert r.identical, r.describe()
            walls.append(best)
            cpus.append(best_cpu)
            row["steps"] = r.steps
        row["robot_replay_s"] = walls
        row["robot_replay_cpu_s"] = cpus
        row["robot_replay_mean_s"] = sum(walls) / len(walls)
        row["robot_replay_max_s"] = max(walls)
        row["command_line_s"] = _command_line(log_path, log.robots[0])
        if profile:
            row["profile_robot0"] = _phases(log, log.robots[0])
    row["speedup_mean"] = row["original_wall_s"] / row["robot_replay_mean_s"]
    row["speedup_worst"] = row["original_wall_s"] / row["robot_replay_max_s"]
    row["speedup_command_line"] = row["original_wall_s"] / row["command_line_s"]
    return row


def rewrite_markdown() -> str:
    """The results table again from benchmarks/out/bench_replay.json (no new measurement)."""
    text = _markdown(json.loads((OUT / "bench_replay.json").read_text()))
    (RESULTS / "bench_replay.md").write_text(text)
    return text


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.bench_replay", description=__doc__)
    p.add_argument("--ticks", type=int, default=1000)
    p.add_argument("--robots", type=int, nargs="+", default=None, help="swarm sizes (3)")
    p.add_argument("--large", action="store_true", help="also 8 and 16 robots (several minutes)")
    p.add_argument("--no-whole", action="store_true", help="skip the whole-swarm re-simulation")
    args = p.parse_args(argv)
    sizes = args.robots or [3]
    if args.large:
        sizes = sorted({*sizes, 8, 16})
    rows = [
        measure(n, args.ticks, whole=not args.no_whole, profile=i == 0) for i, n in enumerate(sizes)
    ]
    data = {
        "machine": f"{platform.machine()}, 2 cores (shared), Python {platform.python_version()}",
        "command": "python -m benchmarks.bench_replay " + " ".join(argv or sys.argv[1:]),
        "target": TARGET,
        "repeats": REPEATS,
        "rows": rows,
    }
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "bench_replay.json").write_text(json.dumps(data, indent=1, sort_keys=True) + "\n")
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "bench_replay.md").write_text(_markdown(data))
    print(_markdown(data))
    return 0


def _markdown(d: dict) -> str:
    target = d["target"]
    lines = [
        "# Replay speed against the original run",
        "",
        f"Command: `{d['command'].strip()}`  ",
        f"Machine: {d['machine']}; other jobs were running, so absolute times are noisy and "
        "only the ratios (same process, same minute) mean much.  ",
        "Scenario: N robots shuttling in their own 20-cell corridors, known map, each with a "
        "task of 60 crossings (a 60-step sequencing formula), cut at max_ticks.  ",
        "Speed-up = the original run's wall time (`tlswarm run` in this process: start-up, "
        "lockstep over Zenoh, shutdown) / the replay's wall time.",
        "",
        "| robots | load | original run (s) | lockstep part (s) | whole-swarm re-sim + compare "
        "(s) | per-robot replay, mean / slowest (s) | its CPU time, mean (s) | speed-up, mean / "
        f"slowest | target {target:.0f}x |",
        "| ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | --- |",
    ]
    for r in d["rows"]:
        whole = r.get("whole_replay_wall_s")
        whole_text = (
            f"{whole:.1f} ({r['original_wall_s'] / whole:.2f}x)" if whole is not None else "-"
        )
        met = r["speedup_worst"] >= target
        verdict = (
            "**met**"
            if met
            else (
                "met on average, not by the slowest robot"
                if r["speedup_mean"] >= target
                else "**not met**"
            )
        )
        lines.append(
            f"| {r['robots']} | {r['load_before']:.1f} | {r['original_wall_s']:.1f} | "
            f"{r['original_lockstep_s']:.1f} | {whole_text} | {r['robot_replay_mean_s']:.2f} / "
            f"{r['robot_replay_max_s']:.2f} | "
            f"{sum(r['robot_replay_cpu_s']) / len(r['robot_replay_cpu_s']):.2f} | "
            f"{r['speedup_mean']:.0f}x / {r['speedup_worst']:.0f}x "
            f"| {verdict} |"
        )
    lines += [
        "",
        f"Every run is {d['rows'][0]['ticks']} ticks. Load: the box's 1-minute load average "
        "before the row (2 cores; above 2 other jobs were competing). The per-robot replay is "
        "`logs.robot_replay.replay_robot` on a log already open, every robot of the swarm, each "
        f"the best of {d.get('repeats', REPEATS)} timings, each started with an empty formula "
        "memo (`agents.logic.translate.parse_memo`), so it parses the task as a fresh process "
        "would; the decode memo and the plan texts are kept per replay, never across replays. "
        "The original run is timed once (it takes tens of seconds). The command a user types "
        "also starts Python, imports the package and reads the whole log:",
        "",
        "| robots | log records | reading the log (`open_log`, s) | `tlswarm replay LOG --robot 0`"
        " (s) | speed-up of the command |",
        "| ---: | ---: | ---: | ---: | ---: |",
    ]
    for r in d["rows"]:
        lines.append(
            f"| {r['robots']} | {r['records']} | {r['open_log_s']:.2f} | "
            f"{r['command_line_s']:.2f} | {r['speedup_command_line']:.0f}x |"
        )
    first = d["rows"][0]
    prof = first.get("profile_robot0")
    if prof:
        total = prof["total_s"] or 1.0
        lines += [
            "",
            f"Where a per-robot replay's time goes ({first['robots']} robots, robot 0, each part "
            f"timed alone, best of {REPEATS}):",
            "",
            "| part | s | share |",
            "| --- | ---: | ---: |",
        ]
        for key, value in prof.items():
            if key != "total_s":
                lines.append(f"| {key} | {value:.3f} | {100 * value / total:.0f}% |")
        lines.append(f"| total (`replay_robot`) | {total:.3f} | 100% |")
        steps = max(1, first.get("steps", 1))
        step_ms = 1000 * prof[_STEPS] / steps
        # log.ticks is K, the lockstep steps (README "Ticks"): K Clock-to-Clock intervals.
        tick_ms = 1000 * first["original_lockstep_s"] / max(1, first["ticks"])
        lines += [
            "",
            f"Per tick: the original lockstep took {tick_ms:.1f} ms for the whole swarm; a "
            f"replayed tick costs {1000 * prof['total_s'] / steps:.2f} ms, of which the planner "
            f"step itself is {step_ms:.2f} ms (minds.single step, including the "
            "construction of its Cmd, Share and Status). The original run's per-tick cost grows "
            "with the swarm (every robot's obs, cmd, share and status cross the bus and the "
            "recorder); a robot's replay grows only with the robots it hears (each heard Share "
            "is decoded and read by the planner, and the log to scan is longer), so the ratio "
            "should grow with the swarm. Where a row breaks that, compare its replays' wall and "
            "CPU times: the difference is time spent waiting for a core on the shared box.",
            "",
            f"Bound: the planner set-up and steps alone take {prof[_SETUP] + prof[_STEPS]:.3f} s "
            f"here, so even a replay that cost nothing else would be at most "
            f"{first['original_wall_s'] / (prof[_SETUP] + prof[_STEPS]):.0f}x faster than this "
            f"{first['robots']}-robot run; the planner (agents/mind.py, its set-up mostly the "
            "task's translation in agents/logic/translate.py) is outside the replay.",
        ]
    lines.append("")
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
