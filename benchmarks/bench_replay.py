"""Replay benchmark: per-robot replay and whole-swarm re-simulation against the original run.

Run: .venv/bin/python -m benchmarks.bench_replay [--ticks 1000] [--robots 3]
Writes benchmarks/out/bench_replay.json and benchmarks/results/bench_replay.md. Every number is a
ratio against the original run measured in the same process: `speed-up` = original wall time /
replay wall time (more is faster). The per-robot replay is profiled to say where its time goes.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import tempfile
import time
from pathlib import Path

from coordinator.launch import RunConfig, run
from logs.reader import open_log
from logs.replay import replay
from logs.robot_replay import replay_robot

OUT = Path(__file__).resolve().parent / "out"
RESULTS = Path(__file__).resolve().parent / "results"
TARGET = 50.0  # per-robot replay at least this many times faster than the original run
_SETUP = "planner set-up (scenario, agent_for: task -> DFA)"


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


def _phases(log, robot: int) -> dict[str, float]:
    """The per-robot replay's parts, each timed alone (seconds): where its time goes."""
    from agents.team import agent_for
    from wire.codec import decode
    from wire.messages import Obs, Share
    from wire.scenario import parse_scenario

    started = time.perf_counter()
    replay_robot(log, robot)
    total = time.perf_counter() - started

    started = time.perf_counter()
    scenario = parse_scenario(log.scenario)
    agent = agent_for(scenario, robot)
    setup = time.perf_counter() - started

    obs_topic = log.topics("obs", robot)[0]
    share_topics = set(log.topics("share"))
    started = time.perf_counter()
    observations = [decode(Obs, r.data) for r in log.records if r.topic == obs_topic]
    shares = {}
    for r in log.records:
        if r.topic in share_topics:
            shares[(r.tick, log.channels[r.topic].robot)] = r.data
    heard = [
        decode(Share, shares[(o.tick - 1, j)])
        for o in observations
        for j in o.neighbours
        if j != robot and (o.tick - 1, j) in shares
    ]
    decoding = time.perf_counter() - started

    answered = {r.tick for r in log.records if r.topic in log.topics("cmd", robot)}
    state = agent.state
    started = time.perf_counter()
    for o in observations:
        if o.tick in answered:
            state, *_ = agent.step(agent.mind, state, o, ())
    stepping = time.perf_counter() - started
    return {
        "total_s": total,
        "planner set-up (scenario, agent_for: task -> DFA)": setup,
        "planner steps (agent.step, every tick)": stepping,
        "decoding logged obs and heard shares": decoding,
        "the rest: reading the records, comparing outputs": max(
            0.0, total - setup - stepping - decoding
        ),
        "heard_shares": float(len(heard)),
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.bench_replay", description=__doc__)
    p.add_argument("--ticks", type=int, default=1000)
    p.add_argument("--robots", type=int, default=3)
    args = p.parse_args(argv)

    with tempfile.TemporaryDirectory(prefix="bench-replay-") as tmp:
        scenario = Path(tmp) / "replaybench.toml"
        scenario.write_text(make_scenario(args.robots, args.ticks))
        log_path = Path(tmp) / "original.mcap"
        print(f"original run: {args.robots} robots, {args.ticks} ticks ...", file=sys.stderr)
        started = time.monotonic()
        result = run(RunConfig(scenario=str(scenario), log_path=str(log_path), progress=False))
        original_s = time.monotonic() - started
        log = open_log(log_path)
        lockstep_s = _lockstep_wall(log)
        ticks = log.ticks

        print("whole-swarm re-simulation ...", file=sys.stderr)
        whole = replay(log)
        assert whole.comparison.identical, whole.describe()

        robots = []
        for robot in log.robots:
            print(f"per-robot replay of robot {robot} ...", file=sys.stderr)
            started = time.perf_counter()
            r = replay_robot(log, robot)
            wall = time.perf_counter() - started
            assert r.identical, r.describe()
            robots.append({"robot": robot, "steps": r.steps, "wall_s": wall})
        profile = _phases(log, log.robots[0])

    best = min(r["wall_s"] for r in robots)
    mean = sum(r["wall_s"] for r in robots) / len(robots)
    data = {
        "machine": f"{platform.machine()}, 2 cores (shared), Python {platform.python_version()}",
        "robots": args.robots,
        "ticks": ticks,
        "run_end": result.ended,
        "original_wall_s": original_s,
        "original_lockstep_s": lockstep_s,
        "whole_replay_wall_s": whole.wall_s,
        "whole_replay_messages": whole.comparison.messages,
        "robot_replays": robots,
        "robot_replay_mean_s": mean,
        "speedup_robot_vs_original": original_s / mean,
        "speedup_robot_vs_lockstep": lockstep_s / mean,
        "speedup_whole_vs_original": original_s / whole.wall_s,
        "profile_robot0": profile,
        "target": TARGET,
        "best_robot_replay_s": best,
    }
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "bench_replay.json").write_text(json.dumps(data, indent=1, sort_keys=True) + "\n")
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "bench_replay.md").write_text(_markdown(data))
    print(_markdown(data))
    return 0


def _markdown(d: dict) -> str:
    met = d["speedup_robot_vs_original"] >= d["target"]
    per_step_ms = 1000 * d["robot_replay_mean_s"] / max(1, d["robot_replays"][0]["steps"])
    orig_tick_ms = 1000 * d["original_lockstep_s"] / max(1, d["ticks"] - 1)
    lines = [
        "# Replay speed against the original run",
        "",
        "Command: `python -m benchmarks.bench_replay` (defaults: 3 robots, 1000 ticks)  ",
        f"Machine: {d['machine']}; other jobs were running, so absolute times are noisy and "
        "only the ratios (same process, same minute) mean much.  ",
        f"Scenario: {d['robots']} robots shuttling in their own corridors, known map, a task of "
        f'60 crossings, cut at max_ticks; the run ended with "{d["run_end"]}" after '
        f"{d['ticks']} ticks.",
        "",
        "| what | wall (s) | speed-up vs original run | speed-up vs its lockstep part |",
        "| --- | ---: | ---: | ---: |",
        f"| original run (`tlswarm run`: start-up, lockstep over Zenoh, shutdown) | "
        f"{d['original_wall_s']:.2f} | 1 | |",
        f"| original run, lockstep part only (first to last Clock) | "
        f"{d['original_lockstep_s']:.2f} | | 1 |",
        f"| whole-swarm re-simulation + comparison (`tlswarm replay`) | "
        f"{d['whole_replay_wall_s']:.2f} | {d['speedup_whole_vs_original']:.2f} | |",
    ]
    for r in d["robot_replays"]:
        lines.append(
            f"| per-robot replay, robot {r['robot']} ({r['steps']} steps, in process) | "
            f"{r['wall_s']:.2f} | {d['original_wall_s'] / r['wall_s']:.1f} | "
            f"{d['original_lockstep_s'] / r['wall_s']:.1f} |"
        )
    lines += [
        "",
        f"Target: per-robot replay at least {d['target']:.0f}x faster than the original run: "
        f"**{d['speedup_robot_vs_original']:.1f}x, {'met' if met else 'not met'}**.",
        "",
        f"Per tick: the original lockstep took {orig_tick_ms:.1f} ms (all robots, over the bus); "
        f"a replayed robot step takes {per_step_ms:.2f} ms. The replay cannot be faster than "
        "the planner itself, and the planner is most of a replayed tick:",
        "",
        "| where the per-robot replay's time goes (robot 0, each part timed alone) | s | share |",
        "| --- | ---: | ---: |",
    ]
    prof = d["profile_robot0"]
    total = prof["total_s"] or 1.0
    for key, value in prof.items():
        if key not in ("total_s", "heard_shares"):
            lines.append(f"| {key} | {value:.2f} | {100 * value / total:.0f}% |")
    lines.append(f"| total (`replay_robot`) | {total:.2f} | 100% |")
    steady = d["original_lockstep_s"] / max(1e-9, total - prof[_SETUP])
    lines += [
        "",
        f"Without the one-off planner set-up (which the robot processes also pay before the "
        f"clock starts), the replay is {steady:.1f}x faster than the lockstep part of the "
        "original run.",
    ]
    lines += [
        "",
        "Why: a replayed tick is one planner step plus decoding that tick's Obs and "
        "comparing three small outputs, and the planner step and the Obs decode (a strict, "
        "validating `wire` decode) are of the same order as the original run's whole "
        "per-tick lockstep cost: the original run's robots step in parallel and the bus adds "
        "only a few milliseconds per tick. The ratio is therefore bounded by about (lockstep "
        "ms per tick) / (planner + decode ms per tick), far below 50 on this machine, whatever "
        "the replay loop does. The one-off DFA translation of the 60-step task (about a "
        "second) weighs on top. Raising it needs a cheaper planner step or decode in "
        "agents/ and wire/ (not owned by the replay).",
        "",
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
