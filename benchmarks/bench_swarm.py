"""Swarm benchmark: robots with their own tasks in generated buildings with one-cell doors.

Run: .venv/bin/python -m benchmarks.bench_swarm [--robots 1,2,4,8,16] [--seeds 1,2,3]
     [--known all|start] [--harness] [--keep DIR]
The default (1 to 16 robots, three seeds, real processes) takes about 3 minutes on the 2-core
box; the whole range is --robots 1,2,4,8,16,32,64 (32 and 64 real: many minutes each).
Writes benchmarks/out/bench_swarm.json (bench_swarm_harness.json with --harness, ..._start with
--known start) and the matching section of benchmarks/results/bench_swarm.md (each mode and
prior map rewrites only its own).

For each robot count n: a building of ``swarmgen.size_for(n)`` (~40 free cells per robot), n
robots at random free starts, each with its own random satisfiable scLTL task
(``swarmgen.swarm_scenario``, seed = the run's seed), run to the end: every robot decided, the
sim's jam check, or the scenario's generous max_ticks (20 x (rows + cols)); no other tick cut.

* default: real processes (``coordinator.launch.run``: router, recorder, sim, one process per
  robot), every number read back from the MCAP log (``tlswarm.logs.reader``);
* ``--harness``: the same minds and pymunk world in this process (``coordinator.harness.run``),
  no bus: quick, for development; planning time is each mind's step, timed here.

Reported per run and per size: fraction of robots satisfied, run outcomes, makespan (the tick
the last robot was satisfied) and sum of costs (the sum of each robot's satisfied tick) as
ratios to their lower bounds (``swarmgen.lower_bounds``: each robot's own shortest satisfying
path on the full map, alone; max and sum), conflicts the traffic rule resolved per tick
(statuses whose reason holds its note prefix), contacts per tick (pairs of bodies touching, once
per pair) and moving contacts (both bodies had been commanded to move), planning p99, ticks/s,
wall time. Runs with a robot not satisfied are listed with their seed and the robots' reasons.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

OUT = Path(__file__).resolve().parent / "out"
RESULTS = Path(__file__).resolve().parent / "results"
ROOT = Path(__file__).resolve().parents[1]
SIZES = (1, 2, 4, 8, 16)  # the default; issue 14's range goes to 64 (--robots)
MOVE_ACTIONS = frozenset({"N", "S", "E", "W"})
MODES = ("processes", "harness", "processes-start", "harness-start")  # the results' sections


@dataclass
class Tick:
    """One tick's messages as JSON data (the log's and the harness's alike)."""

    tick: int
    obs: list[dict[str, Any]] = field(default_factory=list)
    cmds: list[dict[str, Any]] = field(default_factory=list)
    statuses: list[dict[str, Any]] = field(default_factory=list)


def measure(
    ticks: Iterable[Tick], bounds: dict[int, int], planning_ms: list[float] | None = None
) -> dict[str, Any]:
    """The run's numbers from its messages. ``planning_ms``: step times measured outside the
    statuses (the harness); by default each Status's ``wall_planning_ms``."""
    from tlswarm.agents.minds.traffic import NOTE_PREFIX

    satisfied: dict[int, int] = {}
    last: dict[int, dict[str, Any]] = {}
    cells: dict[int, list[int]] = {}  # each robot's last observed cell
    moving_before: set[int] = set()  # robots whose previous Cmd was a move
    conflicts = contacts = moving_contacts = 0
    planning = [] if planning_ms is None else list(planning_ms)
    count = 0
    for tick in ticks:
        count = max(count, tick.tick)
        pairs = set()
        for o in tick.obs:
            cells[o["robot"]] = o["cell"]
            for seen in o.get("robots", ()):
                if seen["contact"]:
                    pairs.add((min(o["robot"], seen["robot"]), max(o["robot"], seen["robot"])))
        contacts += len(pairs)
        moving_contacts += sum(a in moving_before and b in moving_before for a, b in pairs)
        for s in tick.statuses:
            last[s["robot"]] = s
            if NOTE_PREFIX in s["reason"]:
                conflicts += 1
            if s["outcome"] == "satisfied" and s["robot"] not in satisfied:
                satisfied[s["robot"]] = s["tick"]
            if planning_ms is None:
                planning.append(float(s.get("wall_planning_ms", 0.0)))
        moving_before = {c["robot"] for c in tick.cmds if c["action"] in MOVE_ACTIONS}
    n = len(bounds)
    everyone = len(satisfied) == n
    makespan = max(satisfied.values()) if everyone else None
    soc = sum(satisfied.values()) if everyone else None
    lb_make, lb_soc = max(bounds.values()), sum(bounds.values())
    ticks_run = max(1, count)
    return {
        "satisfied": len(satisfied),
        "fraction": len(satisfied) / n,
        "makespan": makespan,
        "makespan_lb": lb_make,
        # A zero bound (a task true at the start) cannot happen: starts are unlabelled.
        "makespan_ratio": None if makespan is None else makespan / max(1, lb_make),
        "sum_of_costs": soc,
        "sum_of_costs_lb": lb_soc,
        "sum_of_costs_ratio": None if soc is None else soc / max(1, lb_soc),
        "ticks": count,
        "conflicts": conflicts,
        "conflicts_per_tick": conflicts / ticks_run,
        "contacts": contacts,
        "contacts_per_tick": contacts / ticks_run,
        "moving_contacts": moving_contacts,
        "planning_p99_ms": float(np.percentile(planning, 99)) if planning else None,
        "unsatisfied": {
            str(r): {
                "outcome": s["outcome"],
                "reason": s["reason"],
                "cell": cells.get(r),
            }
            for r, s in sorted(last.items())
            if r not in satisfied
        },
    }


def from_log(path: Path) -> tuple[Iterator[Tick], Any]:
    """The log's ticks (obs, cmd, status grouped by tick) and the log itself."""
    from tlswarm.logs.reader import open_log

    log = open_log(path, warn=False)
    wanted = log.topics("obs") + log.topics("cmd") + log.topics("status")

    def ticks() -> Iterator[Tick]:
        current: Tick | None = None
        for item in log.messages(wanted, decode="dict"):
            if current is None or item.tick != current.tick:
                if current is not None:
                    yield current
                current = Tick(item.tick)
            channel = item.topic.rsplit("/", 1)[-1]
            {"obs": current.obs, "cmd": current.cmds, "status": current.statuses}[channel].append(
                item.message
            )
        if current is not None:
            yield current

    return ticks(), log


def clock_rate(log: Any) -> float | None:
    """Ticks per second from the clock's publish times (tick >= 1: start-up excluded)."""
    times = [
        m.publish_time for m in log.messages(log.topics("clock"), decode="dict") if m.tick >= 1
    ]
    if len(times) < 2 or times[-1] == times[0]:
        return None
    return (len(times) - 1) / ((times[-1] - times[0]) / 1e9)


def run_real(text: str, name: str, workdir: Path) -> dict[str, Any]:
    from tlswarm.coordinator.launch import RunConfig, run
    from tlswarm.coordinator.summary import summarise
    from tlswarm.coordinator.swarmgen import lower_bounds

    path = workdir / f"{name}.toml"
    path.write_text(text)
    started = time.monotonic()
    result = run(
        RunConfig(scenario=str(path), log_path=str(workdir / f"{name}.mcap"), progress=False)
    )
    wall = time.monotonic() - started
    ticks, log = from_log(result.log)
    row = measure(ticks, lower_bounds(text))
    summary = summarise(log, failure=result.failure)
    return row | {
        "outcome": summary.outcome,
        "ended": result.ended,
        "failure": result.failure,
        "ticks_per_s": clock_rate(log),
        "wall_s": wall,
        "log": str(result.log),
    }


@dataclass
class Timed:
    """A mind whose steps are timed (the harness has no robot process to time them)."""

    mind: Any
    times: list[float]

    def initial(self) -> Any:
        return self.mind.initial()

    def step(self, state: Any, obs: Any, inbox: Any) -> Any:
        started = time.perf_counter()
        out = self.mind.step(state, obs, inbox)
        self.times.append((time.perf_counter() - started) * 1e3)
        return out


def run_harness(text: str, name: str) -> dict[str, Any]:
    from tlswarm.agents.scenario import parse_scenario
    from tlswarm.coordinator.harness import minds_of, run
    from tlswarm.coordinator.swarmgen import lower_bounds
    from tlswarm.wire.messages import to_dict

    scenario = parse_scenario(text, source=f"{name}.toml")
    times: list[float] = []
    minds = {i: Timed(m, times) for i, m in minds_of(scenario).items()}
    started = time.monotonic()
    trace = run(scenario, minds=minds)  # type: ignore[arg-type]
    wall = time.monotonic() - started
    ticks = (
        Tick(
            k,
            obs=[to_dict(o) for o in trace.obs[k]],
            cmds=[to_dict(c) for c in trace.cmds[k]],
            statuses=[to_dict(s) for s in trace.statuses[k]],
        )
        for k in range(len(trace.obs))
    )
    row = measure(ticks, lower_bounds(scenario), planning_ms=times)
    row["ticks"] = trace.ticks
    jam = getattr(trace, "jam", None)  # the jam check (sim/jam.py), where the harness has it
    if jam is not None:
        outcome = "jammed"
    elif trace.outcomes and all(o == "satisfied" for o in trace.outcomes.values()):
        outcome = "satisfied"
    else:
        outcome = "unsatisfied"
    return row | {
        "outcome": outcome,
        "ended": jam.detail() if jam is not None else "",
        "failure": None,
        "ticks_per_s": trace.ticks / wall if wall > 0 else None,
        "wall_s": wall,
    }


def bench(
    sizes: list[int], seeds: list[int], known: str, harness: bool, keep: Path | None
) -> list[dict[str, Any]]:
    from tlswarm.coordinator.swarmgen import size_for, swarm_scenario

    runs = []
    with tempfile.TemporaryDirectory(prefix="bench_swarm-") as tmp:
        workdir = keep or Path(tmp)
        workdir.mkdir(parents=True, exist_ok=True)
        for n in sizes:
            rows, cols = size_for(n)
            for seed in seeds:
                args = {"rows": rows, "cols": cols, "robots": n, "seed": seed, "known": known}
                text = swarm_scenario(**args)
                name = f"swarm{n}-s{seed}-{known}"
                if keep is not None:
                    (keep / f"{name}.toml").write_text(text)
                row = run_harness(text, name) if harness else run_real(text, name, workdir)
                row = {"robots": n, "seed": seed, "size": f"{rows}x{cols}", "args": args} | row
                runs.append(row)
                print(
                    f"{name}: {row['outcome']}, {row['satisfied']}/{n} satisfied, "
                    f"{row['ticks']} ticks, makespan x{_num(row['makespan_ratio'])}, "
                    f"{row['conflicts_per_tick']:.2f} conflicts/tick, "
                    f"{row['contacts_per_tick']:.2f} contacts/tick, {row['wall_s']:.1f} s",
                    file=sys.stderr,
                )
    return runs


def aggregate(runs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per robot count: pooled fraction, outcome counts, means (and max) of ratios."""
    out = []
    for n in sorted({r["robots"] for r in runs}):
        group = [r for r in runs if r["robots"] == n]
        outcomes: dict[str, int] = {}
        for r in group:
            outcomes[r["outcome"]] = outcomes.get(r["outcome"], 0) + 1

        def mean(key: str, rows: list[dict[str, Any]] = group) -> float | None:
            values = [r[key] for r in rows if r[key] is not None]
            return sum(values) / len(values) if values else None

        def top(key: str, rows: list[dict[str, Any]] = group) -> float | None:
            values = [r[key] for r in rows if r[key] is not None]
            return max(values) if values else None

        out.append(
            {
                "robots": n,
                "size": group[0]["size"],
                "runs": len(group),
                "fraction": sum(r["satisfied"] for r in group) / (n * len(group)),
                "outcomes": outcomes,
                "makespan_ratio": mean("makespan_ratio"),
                "makespan_ratio_max": top("makespan_ratio"),
                "sum_of_costs_ratio": mean("sum_of_costs_ratio"),
                "sum_of_costs_ratio_max": top("sum_of_costs_ratio"),
                "ticks": mean("ticks"),
                "conflicts_per_tick": mean("conflicts_per_tick"),
                "contacts_per_tick": mean("contacts_per_tick"),
                "moving_contacts": sum(r["moving_contacts"] for r in group),
                "planning_p99_ms": top("planning_p99_ms"),
                "ticks_per_s": mean("ticks_per_s"),
                "wall_s": sum(r["wall_s"] for r in group),
            }
        )
    base = next((row["ticks_per_s"] for row in out if row["ticks_per_s"]), None)
    for row in out:
        rate = row["ticks_per_s"]
        row["ticks_per_s_ratio"] = rate / base if rate and base else None
    return out


def _num(value: float | None, digits: int = 2) -> str:
    return (
        "-"
        if value is None or (isinstance(value, float) and math.isnan(value))
        else (f"{value:.{digits}f}")
    )


def section(mode: str, rows: list[dict[str, Any]], runs: list[dict]) -> str:
    """The markdown section of one mode: machine, commands (and code), table, failures."""
    title = "In process (`--harness`)" if mode.startswith("harness") else "Real processes"
    if mode.endswith("-start"):
        title += ", robots know only what they sense (`--known start`)"
    commands: dict[tuple[str, str], list[int]] = {}
    for r in runs:
        sizes = commands.setdefault((r.get("command", "?"), r.get("code", "?")), [])
        if r["robots"] not in sizes:
            sizes.append(r["robots"])
    lines = [f"## {title}", "", f"Machine: {_machine()}. Commands:", ""]
    for (command, code), sizes in commands.items():
        lines += [f"    {command}", "", f"  (robots {sizes}; code {code})", ""]
    lines += [
        "Makespan and sum of costs are ratios to their lower bounds (each robot's own shortest "
        "satisfying path on the full map, alone): means over the runs where every robot was "
        "satisfied, max in brackets. Conflicts: statuses with a traffic-rule note, per tick; "
        "contacts: touching pairs per tick; moving: contacts where both bodies had been "
        "commanded to move. Planning p99: the worst run's. ticks/s ratio: to the first row.",
        "",
        "| robots | map | runs | satisfied | outcomes | makespan / LB | sum of costs / LB "
        "| ticks | conflicts/tick | contacts/tick | moving contacts | plan p99 ms | ticks/s "
        "| ticks/s ratio | wall s |",
        "| ---: | :---: | ---: | ---: | :--- | ---: | ---: | ---: | ---: | ---: | ---: | ---: "
        "| ---: | ---: | ---: |",
    ]
    for r in rows:
        outcomes = ", ".join(f"{k} {v}" for k, v in sorted(r["outcomes"].items()))
        lines.append(
            f"| {r['robots']} | {r['size']} | {r['runs']} | {r['fraction']:.3f} | {outcomes} "
            f"| {_num(r['makespan_ratio'])} ({_num(r['makespan_ratio_max'])}) "
            f"| {_num(r['sum_of_costs_ratio'])} ({_num(r['sum_of_costs_ratio_max'])}) "
            f"| {_num(r['ticks'], 0)} | {_num(r['conflicts_per_tick'])} "
            f"| {_num(r['contacts_per_tick'])} | {r['moving_contacts']} "
            f"| {_num(r['planning_p99_ms'])} | {_num(r['ticks_per_s'], 1)} "
            f"| {_num(r['ticks_per_s_ratio'])} | {r['wall_s']:.1f} |"
        )
    bad = [r for r in runs if r["fraction"] < 1.0 or r["outcome"] != "satisfied"]
    lines += ["", f"Runs with a robot not satisfied: {len(bad)} of {len(runs)}."]
    for r in bad:
        args = ", ".join(f"{k}={v!r}" for k, v in r["args"].items())
        lines += [
            "",
            f"* `swarm_scenario({args})`: {r['outcome']} at tick {r['ticks']}, "
            f"{r['satisfied']}/{r['robots']} satisfied" + (f"; {r['ended']}" if r["ended"] else ""),
        ]
        for robot, info in r["unsatisfied"].items():
            lines.append(
                f'  * robot {robot} at {info["cell"]}: {info["outcome"]}, "{info["reason"]}"'
            )
    return "\n".join(lines) + "\n"


def write_markdown(mode: str, text: str) -> None:
    """Replace this mode's section of the results file, keeping the other mode's."""
    path = RESULTS / "bench_swarm.md"
    begin, end = f"<!-- {mode} -->", f"<!-- /{mode} -->"
    old = path.read_text() if path.exists() else ""
    sections = {}
    for m in MODES:
        b, e = f"<!-- {m} -->", f"<!-- /{m} -->"
        if b in old and e in old:
            sections[m] = old[old.index(b) : old.index(e) + len(e)]
    sections[mode] = f"{begin}\n{text}{end}"
    head = (
        "# Swarm benchmark (`python -m benchmarks.bench_swarm`)\n\n"
        "Robots with their own random scLTL tasks in generated buildings with one-cell doors "
        "(`tlswarm.coordinator.swarmgen`, ~40 free cells per robot), full runs: until every "
        "robot is decided, the run is jammed, or max_ticks = 20 x (rows + cols). Target: "
        "satisfied 1.000 and no jam at every size (issue 14).\n"
    )
    body = "\n\n".join(sections[m] for m in MODES if m in sections)
    path.write_text(f"{head}\n{body}\n")


def _machine() -> str:
    return f"{platform.machine()} {platform.system()}, {os.cpu_count()} CPUs (shared box)"


def _revision() -> str:
    try:
        head = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=ROOT,
            capture_output=True,
            text=True,
        ).stdout.split()
    except OSError:
        return "unknown"
    files = [f for f in dirty if "/" in f or f.endswith(".py")]
    return f"{head}" + (f" + uncommitted changes in {', '.join(sorted(files))}" if files else "")


def _ints(text: str, name: str) -> list[int]:
    try:
        values = [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise SystemExit(f"bench_swarm: {name} {text!r}: expected integers, e.g. 1,2,4") from None
    if not values or any(v < 0 for v in values):
        raise SystemExit(f"bench_swarm: {name} {text!r}: expected non-negative integers")
    return values


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--robots", default=",".join(map(str, SIZES)), help="robot counts")
    p.add_argument("--seeds", default="1,2,3", help="scenario seeds")
    p.add_argument("--known", choices=("all", "start"), default="all")
    p.add_argument("--harness", action="store_true", help="in process, no bus (quick)")
    p.add_argument("--keep", type=Path, help="keep the scenarios (and logs) in this folder")
    p.add_argument(
        "--merge",
        action="store_true",
        help="keep the last JSON's other runs (robot count, seed): large sizes run separately",
    )
    args = p.parse_args()
    sizes, seeds = _ints(args.robots, "--robots"), _ints(args.seeds, "--seeds")
    # Each (mode, prior map) has its own JSON and markdown section.
    mode = ("harness" if args.harness else "processes") + ("" if args.known == "all" else "-start")
    name = "bench_swarm.json" if mode == "processes" else f"bench_swarm_{mode}.json"
    command = ".venv/bin/python -m benchmarks.bench_swarm " + " ".join(sys.argv[1:])
    code = _revision()
    runs = [
        r | {"command": command.strip(), "code": code}
        for r in bench(sizes, seeds, args.known, args.harness, args.keep)
    ]
    if args.merge and (OUT / name).exists():
        old = json.loads((OUT / name).read_text()).get("runs", [])
        done = {(r["robots"], r["seed"]) for r in runs}
        runs = [r for r in old if (r["robots"], r["seed"]) not in done] + runs
    print(report(mode, runs, OUT / name))
    return 0


def report(mode: str, runs: list[dict[str, Any]], out: Path) -> str:
    """Write the JSON and this mode's markdown section for ``runs``; the section's text."""
    runs = sorted(runs, key=lambda r: (r["robots"], r["seed"]))
    rows = aggregate(runs)
    out.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.mkdir(parents=True, exist_ok=True)
    data = {"mode": mode, "machine": _machine(), "sizes": rows, "runs": runs}
    out.write_text(json.dumps(data, indent=2, sort_keys=True))
    text = section(mode, rows, runs)
    write_markdown(mode, text)
    return text


if __name__ == "__main__":
    sys.exit(main())
