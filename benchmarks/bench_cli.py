"""Whole-process start-up of the `tlswarm` command line, and `replay --robot` against its run.

Run: .venv/bin/python -m benchmarks.bench_cli [--repeat 5] [--run-repeat 3]

Every row is the median wall time of fresh processes (what a user times), as the `tlswarm`
console script next to this interpreter; the baseline is `python -c pass` run the same way in
the same benchmark. Targets (issue 19): `--help`, `CMD --help` and small dfa, csl, plan, info
calls within 0.3 s; `tlswarm replay RUN.mcap --robot 0` on the demo's log at least 20x faster
than the `tlswarm run examples/swarm.toml` that wrote it.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "out" / "bench_cli.json"
TABLE = ROOT / "benchmarks" / "results" / "bench_cli.md"
TARGET_S = 0.3
REPLAY_TARGET = 20.0
MAP = "#######\n#a....#\n#.##..#\n#....b#\n#######\n"


def tlswarm() -> list[str]:
    script = Path(sys.executable).with_name("tlswarm")
    return [str(script)] if script.exists() else [sys.executable, "-m", "tlswarm"]


def _children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


# The children's environment: this one, but allowed to write bytecode caches, so that the
# warm-up run of each row leaves them as an installed package has them (a session that sets
# PYTHONDONTWRITEBYTECODE would otherwise time the compilation of every module edited since
# its caches were written).
ENV = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}


def timed(cmd: list[str], *, ok: tuple[int, ...] = (0,)) -> tuple[float, float]:
    """Wall and CPU seconds (user + system, the process and its children) of one command."""
    cpu = _children_cpu()
    started = time.perf_counter()
    done = subprocess.run(cmd, capture_output=True, cwd=ROOT, env=ENV)
    elapsed = time.perf_counter() - started
    if done.returncode not in ok:
        raise SystemExit(f"{' '.join(cmd)}: exit {done.returncode}: {done.stderr.decode()[-500:]}")
    return elapsed, _children_cpu() - cpu


def wall(cmd: list[str], *, ok: tuple[int, ...] = (0,)) -> float:
    return timed(cmd, ok=ok)[0]


def median_of(cmd: list[str], repeat: int, ok: tuple[int, ...] = (0,)) -> dict[str, float]:
    timed(cmd, ok=ok)  # warm the file cache: every row is measured warm, as the baseline
    samples = [timed(cmd, ok=ok) for _ in range(repeat)]
    times = [w for w, _ in samples]
    return {
        "median_s": statistics.median(times),
        "min_s": min(times),
        "max_s": max(times),
        "cpu_s": statistics.median(c for _, c in samples),
    }


def load() -> float:
    return os.getloadavg()[0]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeat", type=int, default=5, help="processes per row (median)")
    p.add_argument("--run-repeat", type=int, default=3, help="demo runs (median)")
    args = p.parse_args(argv)
    cli = tlswarm()
    with tempfile.TemporaryDirectory(prefix="bench-cli-") as folder:
        return _measure(args, cli, Path(folder))


def _measure(args: argparse.Namespace, cli: list[str], work: Path) -> int:
    map_file = work / "map.txt"
    map_file.write_text(MAP)
    model = str(ROOT / "examples" / "ctmdp" / "example_3_2.json")

    load_before = load()
    runs, run_cpu = [], []
    for k in range(args.run_repeat):
        log = work / f"run{k}.mcap"
        w, c = timed([*cli, "run", "examples/swarm.toml", "--log", str(log), "--quiet"], ok=(0, 1))
        runs.append(w)
        run_cpu.append(c)
    run_s = statistics.median(runs)
    log = str(work / "run0.mcap")

    rows: list[dict[str, object]] = []

    def row(label: str, cmd: list[str], *, target: bool = True) -> None:
        r = median_of(cmd, args.repeat)
        rows.append({"command": label, "target": TARGET_S if target else None, **r})
        print(f"{label:<60} {r['median_s']:.3f} s", file=sys.stderr)

    row("python -c pass (baseline)", [sys.executable, "-c", "pass"], target=False)
    # The floor under `replay --robot`: the robot's mind holds its map in numpy arrays.
    row(
        "python -c 'import numpy' (reference)", [sys.executable, "-c", "import numpy"], target=False
    )
    row("tlswarm --help", [*cli, "--help"])
    row("tlswarm --version", [*cli, "--version"])
    for name in ("run", "dfa", "csl", "plan", "info", "replay", "view", "sweep"):
        row(f"tlswarm {name} --help", [*cli, name, "--help"])
    row("tlswarm dfa 'F (a & F b)'", [*cli, "dfa", "F (a & F b)"])
    row("tlswarm dfa 'F (a & F b)' --json", [*cli, "dfa", "F (a & F b)", "--json"])
    row(
        "tlswarm plan 'F (a & F b)' --map 4x7.txt --start 1,1",
        [*cli, "plan", "F (a & F b)", "--map", str(map_file), "--start", "1,1"],
    )
    row(
        "tlswarm csl example_3_2.json 'Pmax=? [F<=1 b]' (4 states)",
        [*cli, "csl", model, "Pmax=? [F<=1 b]"],
    )
    row("tlswarm info DEMO.mcap", [*cli, "info", log])
    replay = median_of([*cli, "replay", log, "--robot", "0"], args.repeat)
    rows.append({"command": "tlswarm replay DEMO.mcap --robot 0", "target": None, **replay})
    rows.append(
        {
            "command": "tlswarm run examples/swarm.toml (the demo)",
            "target": None,
            "median_s": run_s,
            "min_s": min(runs),
            "max_s": max(runs),
            "cpu_s": statistics.median(run_cpu),  # the coordinator and every child process
        }
    )
    base = rows[0]["median_s"]
    assert isinstance(base, float)
    for r in rows:
        m = r["median_s"]
        assert isinstance(m, float)
        r["ratio_to_baseline"] = m / base
        r["met"] = None if r["target"] is None else m <= TARGET_S
    speedup = run_s / replay["median_s"]
    cpu_ratio = statistics.median(run_cpu) / replay["cpu_s"]
    data = {
        "machine": {
            "platform": platform.platform(),
            "cpus": os.cpu_count(),
            "python": platform.python_version(),
            "load_1min_before": load_before,
            "load_1min_after": load(),
        },
        "repeat": args.repeat,
        "run_repeat": args.run_repeat,
        "rows": rows,
        "replay_speedup": speedup,
        "replay_cpu_ratio": cpu_ratio,
        "replay_target": REPLAY_TARGET,
        "replay_met": speedup >= REPLAY_TARGET,
    }
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(data, indent=2))
    TABLE.write_text(table(data))
    print(TABLE.read_text())
    return 0


def table(data: dict) -> str:
    m = data["machine"]
    lines = [
        "# tlswarm command-line start-up (whole process)",
        "",
        "Command: `.venv/bin/python -m benchmarks.bench_cli`  ",
        f"Machine: {m['platform']}, {m['cpus']} cores, Python {m['python']}; 1-minute load "
        f"{m['load_1min_before']:.2f} before, {m['load_1min_after']:.2f} after (shared box)  ",
        f"Each row: median of {data['repeat']} fresh processes (the demo run: median of "
        f"{data['run_repeat']}), wall clock, after one warm-up; ratio = median / the "
        "`python -c pass` baseline measured the same way in the same run. Target: 0.3 s.",
        "",
        "`cpu` is the median user + system time of the process and its children: on this "
        "shared box it moves less with the load than wall time does.",
        "",
        "| command | median (s) | min (s) | cpu (s) | ratio to `python -c pass` | target 0.3 s |",
        "| --- | ---: | ---: | ---: | ---: | :---: |",
    ]
    for r in data["rows"]:
        met = "" if r["met"] is None else ("met" if r["met"] else "**missed**")
        lines.append(
            f"| `{r['command']}` | {r['median_s']:.3f} | {r['min_s']:.3f} | {r['cpu_s']:.3f} | "
            f"{r['ratio_to_baseline']:.1f} | {met} |"
        )
    verdict = "met" if data["replay_met"] else "**missed**"
    lines += [
        "",
        f"`tlswarm replay DEMO.mcap --robot 0` is **{data['replay_speedup']:.1f}x** faster than "
        f"the run it replays, wall clock (target {data['replay_target']:.0f}x: {verdict}); "
        f"{data['replay_cpu_ratio']:.1f}x in CPU time (the run's CPU summed over its processes).",
        "",
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
