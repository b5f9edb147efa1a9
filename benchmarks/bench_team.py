"""Team benchmark: bus traffic and tick rate against team size; ticks to satisfaction vs range.

Run: .venv/bin/python -m benchmarks.bench_team [--sizes 4,8,16,32] [--ticks 100]
     [--ranges 1,3,6,inf]
Writes benchmarks/out/bench_team.json and benchmarks/results/bench_team.md.

* Scaling: real ``tlswarm run`` processes (one per robot, Zenoh on loopback) on a generated
  building that grows with the team; crews of robots share each request type. Messages and bytes
  per tick are counted from the MCAP log (every message on the bus under the run's prefix: clock,
  obs, cmd, share, status, events); ticks/s from the log's publish times (start-up excluded).
  Ratios are against the 4-robot team of the same run.
* Range: ``examples/team4.toml`` with every robot's comm_range set to each value, run in
  process (coordinator.harness, the same step functions and world); ticks until every robot is
  satisfied, as a ratio to unlimited range.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
import tempfile
import time
from pathlib import Path

OUT = Path(__file__).resolve().parent / "out"
RESULTS = Path(__file__).resolve().parent / "results"
ROOT = Path(__file__).resolve().parents[1]
NAMES = ["valve", "pump", "panel", "filter", "sensor", "cable", "beacon", "hatch"]


def building(columns: int) -> tuple[list[str], list[tuple[int, int]], list[int]]:
    """Three bands of ``columns`` rooms (9x5) off two 2-wide corridors: (map rows, request
    cells, corridor rows)."""
    rw, rh = 9, 5
    width = columns * (rw + 1) + 1
    rows: list[list[str]] = []
    tops: list[int] = []
    corridors: list[int] = []

    def line(fill: str) -> list[str]:
        return ["#"] + [fill] * (width - 2) + ["#"]

    rows.append(["#"] * width)
    for band in range(3):
        tops.append(len(rows))
        for _ in range(rh):
            row = line(".")
            for c in range(1, columns):
                row[c * (rw + 1)] = "#"
            rows.append(row)
        if band < 2:
            for shift in (3, 5):
                wall = ["#"] * width
                for c in range(columns):
                    door = 1 + c * (rw + 1) + (shift if band % 2 == 0 else 8 - shift)
                    wall[door] = wall[door + 1] = "."
                if shift == 3:
                    rows.append(wall)
                    corridors += [len(rows), len(rows) + 1]
                    rows += [line("."), line(".")]
                else:
                    rows.append(wall)
    rows.append(["#"] * width)
    for top in tops:  # inner doors between rooms of a band
        for c in range(1, columns):
            rows[top + 2][c * (rw + 1)] = "."
    cells = []
    for k in range(3 * columns):
        band, c = k % 3, k // 3
        cells.append((tops[band] + 1 + (k % rh), 1 + c * (rw + 1) + 2 + (k * 3) % (rw - 3)))
    return ["".join(r) for r in rows], cells, corridors


def team_scenario(n: int, ticks: int, comm_range: float = 5.0) -> str:
    """n robots; request types shared by crews (robot i serves type i mod m, m = min(n/2, 8))."""
    columns = max(2, n // 4)
    rows, cells, corridors = building(columns)
    m = min(n // 2, len(NAMES))
    grid = [list(r) for r in rows]
    letters = "abcdefgh"
    for k in range(m):
        r, c = cells[k]
        grid[r][c] = letters[k]
    truth = ["".join(r) for r in grid]
    known = [
        row if (r in corridors or r in (0, len(truth) - 1)) else "?" * len(row)
        for r, row in enumerate(truth)
    ]
    width = len(truth[0])
    starts = []
    for i in range(n):
        row = corridors[i % len(corridors)]
        col = 2 + (i * 7) % (width - 4)
        while (row, col) in starts or truth[row][col] != ".":
            col = col + 1 if col + 1 < width - 1 else 2
        starts.append((row, col))
    labels = "\n".join(f'{letters[k]} = "{NAMES[k]}"' for k in range(m))
    formula = " & ".join(f"F {NAMES[k]}" for k in range(m))
    comm = "" if math.isinf(comm_range) else f"comm_range = {comm_range:g}\n"
    robots = "\n".join(
        f'[[robot]]\nstart = [{r}, {c}]\nservices = ["{NAMES[i % m]}"]\n{comm}'
        for i, (r, c) in enumerate(starts)
    )
    truth_text, known_text = "\n".join(truth), "\n".join(known)
    return (
        f'[run]\nname = "team{n}"\nseed = {n}\nmax_ticks = {ticks}\n\n'
        f'[world]\nmap = """\n{truth_text}\n"""\nknown = """\n{known_text}\n"""\n\n'
        f'[labels]\n{labels}\n\n[sensing]\nrange = 2\n\n[task]\nformula = "{formula}"\n\n'
        f"{robots}"
    )


def traffic(log) -> dict:
    """Messages and payload bytes per tick, and ticks/s from publish times (tick >= 1)."""
    count = size = 0
    first = last = None
    for record in log.records:
        if "/meta" in record.topic:
            continue
        count += 1
        size += len(record.data)
        if record.topic.endswith("/clock") and record.tick >= 1:
            first = record.publish_time if first is None else min(first, record.publish_time)
            last = record.publish_time if last is None else max(last, record.publish_time)
    ticks = max(1, log.last_tick or 1)
    span = (last - first) / 1e9 if first is not None and last != first else math.nan
    return {
        "ticks": ticks,
        "messages_per_tick": count / ticks,
        "bytes_per_tick": size / ticks,
        "ticks_per_s": (ticks - 1) / span if span == span and span > 0 else math.nan,
    }


def scaling(sizes: list[int], ticks: int) -> list[dict]:
    from tlswarm.coordinator.launch import RunConfig, run
    from tlswarm.logs.reader import open_log

    rows = []
    with tempfile.TemporaryDirectory(prefix="bench_team-") as tmp:
        for n in sizes:
            path = Path(tmp) / f"team{n}.toml"
            path.write_text(team_scenario(n, ticks))
            started = time.monotonic()
            result = run(RunConfig(scenario=str(path), out_dir=tmp, progress=False))
            row = {"robots": n, "wall_s": time.monotonic() - started}
            row |= traffic(open_log(result.log, warn=False))
            rows.append(row)
            print(
                f"team of {n}: {row['ticks_per_s']:.1f} ticks/s, "
                f"{row['messages_per_tick']:.1f} msgs/tick, {row['bytes_per_tick']:.0f} B/tick",
                file=sys.stderr,
            )
    return rows


def ranges(values: list[float]) -> list[dict]:
    from tlswarm.agents.scenario import parse_scenario
    from tlswarm.coordinator.harness import run as run_team_offline

    text = (ROOT / "examples" / "team4.toml").read_text()
    rows = []
    for value in values:
        body = re.sub(
            r"comm_range = \d+(\.\d+)?\n",
            "" if math.isinf(value) else f"comm_range = {value:g}\n",
            text,
        )
        scenario = parse_scenario(body, source=f"team4-range-{value:g}.toml")
        started = time.monotonic()
        trace = run_team_offline(scenario, max_ticks=2000)
        satisfied = all(o == "satisfied" for o in trace.outcomes.values())
        rows.append(
            {
                "comm_range": value,
                "ticks": trace.ticks,
                "satisfied": satisfied,
                "joint_services": sum(len(s.robots) > 1 for s in trace.served),
                "wall_s": time.monotonic() - started,
            }
        )
        print(f"range {value:g}: {trace.ticks} ticks, satisfied {satisfied}", file=sys.stderr)
    return rows


def markdown(scale: list[dict], reach: list[dict]) -> str:
    base = next((r for r in scale if r["robots"] == 4), scale[0]) if scale else None
    lines = [
        "# Team benchmark (`python -m benchmarks.bench_team`)",
        "",
        "Machine: the shared 2-core development box (other jobs running). Scaling: real "
        "`tlswarm run` processes on a generated building (three bands of rooms, two known "
        "corridors), crews of robots share each request type; counts from the MCAP log. "
        "Ratios against the 4-robot team measured in the same run.",
        "",
        "| robots | ticks | ticks/s | messages/tick | bytes/tick | ticks/s ratio "
        "| bytes/tick ratio |",
        "| ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for r in scale:
        lines.append(
            f"| {r['robots']} | {r['ticks']} | {r['ticks_per_s']:.1f} | "
            f"{r['messages_per_tick']:.1f} | {r['bytes_per_tick']:.0f} | "
            f"{r['ticks_per_s'] / base['ticks_per_s']:.2f} | "
            f"{r['bytes_per_tick'] / base['bytes_per_tick']:.2f} |"
        )
    unlimited = next((r for r in reach if math.isinf(r["comm_range"])), None)
    lines += [
        "",
        "Ticks until every robot is satisfied on `examples/team4.toml` against communication "
        "range (in process, same step functions and world); ratio to unlimited range.",
        "",
        "| comm_range | ticks | satisfied | joint services | ratio to unlimited |",
        "| ---: | ---: | :---: | ---: | ---: |",
    ]
    for r in reach:
        ratio = r["ticks"] / unlimited["ticks"] if unlimited else math.nan
        name = "unlimited" if math.isinf(r["comm_range"]) else f"{r['comm_range']:g}"
        lines.append(
            f"| {name} | {r['ticks']} | {'yes' if r['satisfied'] else 'no'} | "
            f"{r['joint_services']} | {ratio:.2f} |"
        )
    return "\n".join(lines) + "\n"


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--sizes", default="4,8,16,32")
    p.add_argument("--ticks", type=int, default=100)
    p.add_argument("--ranges", default="1,3,6,inf")
    args = p.parse_args()
    sizes = [int(x) for x in args.sizes.split(",") if x]
    values = [float(x) for x in args.ranges.split(",") if x]
    scale = scaling(sizes, args.ticks)
    reach = ranges(values)
    OUT.mkdir(parents=True, exist_ok=True)
    RESULTS.mkdir(parents=True, exist_ok=True)
    data = {"scaling": scale, "ranges": [r | {"comm_range": str(r["comm_range"])} for r in reach]}
    (OUT / "bench_team.json").write_text(json.dumps(data, indent=2, sort_keys=True))
    (RESULTS / "bench_team.md").write_text(markdown(scale, reach))
    print(markdown(scale, reach))
    return 0


if __name__ == "__main__":
    sys.exit(main())
