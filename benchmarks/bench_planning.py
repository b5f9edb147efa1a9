"""Product planning speed: our numpy planner against an explicit networkx product, same run.

Run ``.venv/bin/python -m benchmarks.bench_planning [--quick]``. Writes
``benchmarks/out/bench_planning.json`` and ``benchmarks/results/bench_planning.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from collections import deque
from pathlib import Path

import networkx as nx
import numpy as np

from tlswarm.agents.logic.dfa import DFA
from tlswarm.agents.logic.monitor import Monitor
from tlswarm.agents.logic.translate import to_dfa
from tlswarm.agents.planning.explore import Knowledge, decide
from tlswarm.agents.planning.product import ProductPlanner
from tlswarm.agents.planning.transition_system import TransitionSystem
from tlswarm.core.grid import Grid

ROOT = Path(__file__).resolve().parents[1]
PROPS = [f"p{i}" for i in range(8)]


def random_map(rng: np.random.Generator, size: int, per_label: int) -> Grid:
    """~20% walls; ``per_label`` cells for each proposition, on free cells."""
    walls = rng.random((size, size)) < 0.2
    chars = np.where(walls, "#", ".").astype("<U1")
    free = np.argwhere(~walls)
    picks = rng.choice(len(free), size=per_label * len(PROPS), replace=False)
    for k, idx in enumerate(picks):
        r, c = free[idx]
        chars[r, c] = chr(ord("a") + k % len(PROPS))
    text = "\n".join("".join(row) for row in chars)
    return Grid.parse(text, labels={chr(ord("a") + i): p for i, p in enumerate(PROPS)})


def conjunction(k: int) -> str:
    return " & ".join(f"F {p}" for p in PROPS[:k])


def sequence(k: int, cycle: int = 4) -> str:
    """F(p0 & F(p1 & ... )) of depth k visiting p0..p{cycle-1} in turn: k + 1 DFA states."""
    names = [PROPS[i % cycle] for i in range(k)]
    text = f"F {names[-1]}"
    for p in reversed(names[:-1]):
        text = f"F ({p} & {text})"
    return text


def largest_component_start(grid: Grid) -> tuple[int, int]:
    """A start cell in the largest free component, so that the tasks are satisfiable."""
    g = nx.grid_2d_graph(*grid.shape)
    g.remove_nodes_from([c for c in list(g.nodes) if not grid.is_free(c)])
    comp = max(nx.connected_components(g), key=len)
    return min(comp)


def baseline(ts: TransitionSystem, dfa: DFA, start: int) -> float | None:
    """The textbook way: the reachable product as a networkx DiGraph, then nx.dijkstra_path.

    The product is explored with plain Python (dict + deque) and handed to networkx in one
    ``add_weighted_edges_from`` call, the fast way to fill a networkx graph.
    """
    letter = [dfa.letter(ts.labels(i)) for i in range(ts.num_states)]
    delta = dfa.delta.tolist()
    succ = [ts.successors(i) for i in range(ts.num_states)]
    accepting, rejecting = dfa.accepting, dfa.rejecting
    q0 = delta[dfa.initial][letter[start]]
    if q0 in rejecting:
        return None
    source = (start, q0)
    edges = []
    seen = {source}
    queue = deque([source])
    while queue:
        node = queue.popleft()
        s, q = node
        if q in accepting:
            edges.append((node, "goal", 0))
            continue
        row = delta[q]
        for t in succ[s]:
            child = (t, row[letter[t]])
            if child[1] in rejecting:
                continue
            edges.append((node, child, 1))
            if child not in seen:
                seen.add(child)
                queue.append(child)
    g = nx.DiGraph()
    g.add_node(source)
    g.add_weighted_edges_from(edges)
    if "goal" not in g:
        return None
    path = nx.dijkstra_path(g, source, "goal")
    return float(len(path) - 2)  # minus the virtual goal edge


def best_of(fn, repeats: int) -> tuple[float, object]:
    best = float("inf")
    out = None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


TASKS = {  # DFA states: conjunction k -> 2**k, sequence k -> k + 1
    "conj8": ("F-conjunction", conjunction(3)),
    "conj16": ("F-conjunction", conjunction(4)),
    "conj32": ("F-conjunction", conjunction(5)),
    "conj64": ("F-conjunction", conjunction(6)),
    "seq8": ("sequence", sequence(7)),
    "seq16": ("sequence", sequence(15)),
    "seq32": ("sequence", sequence(31)),
    "seq64": ("sequence", sequence(63)),
}


def planning_cases(mode: str) -> list[tuple[int, str, str]]:
    """(grid size, family, formula); the default keeps the whole run near three minutes."""
    every = list(TASKS)
    plan = {
        "quick": [(100, ["conj8", "seq8", "seq64"])],
        "default": [
            (100, ["conj8", "conj16", "conj64", "seq8", "seq16", "seq64"]),
            (200, ["conj8", "seq8", "seq64"]),
        ],
        "full": [(100, every), (200, every)],
    }[mode]
    return [(size, *TASKS[name]) for size, names in plan for name in names]


def run_planning(mode: str, rng: np.random.Generator) -> list[dict]:
    rows = []
    maps = {}
    for size, family, text in planning_cases(mode):
        if size not in maps:
            grid = random_map(rng, size, per_label=max(2, size // 25))
            maps[size] = (grid, TransitionSystem.from_grid(grid), largest_component_start(grid))
        grid, ts, start = maps[size]
        dfa = to_dfa(text, PROPS)
        s = ts.index(start)
        ours_s, ours = best_of(lambda: ProductPlanner(ts, dfa).plan(start), 3)  # noqa: B023
        base_s, base = best_of(lambda: baseline(ts, dfa, s), 1)  # noqa: B023
        ours_cost = None if not ours.satisfiable else float(ours.cost)
        if ours_cost != base:
            raise SystemExit(f"cost mismatch on {size}x{size} {text!r}: {ours_cost} vs {base}")
        rows.append(
            {
                "grid": f"{size}x{size}",
                "free_cells": ts.num_states,
                "family": family,
                "dfa_states": dfa.num_states,
                "cost": ours.cost,
                "ours_s": ours_s,
                "networkx_s": base_s,
                "speedup": base_s / ours_s,
            }
        )
        r = rows[-1]
        print(
            f"{r['grid']:>8} {family:<14} {r['dfa_states']:>3} states  cost {r['cost']!s:>5}  "
            f"ours {ours_s * 1e3:8.1f} ms  networkx {base_s * 1e3:9.1f} ms  x{r['speedup']:.0f}",
            file=sys.stderr,
        )
    return rows


def run_per_tick(rng: np.random.Generator) -> dict:
    """The runtime's per-tick calls on a 30x30 map: plan_from along a plan, and decide()."""
    grid = random_map(rng, 30, per_label=2)
    ts = TransitionSystem.from_grid(grid)
    start = largest_component_start(grid)
    dfa = to_dfa(sequence(7), PROPS)
    planner = ProductPlanner(ts, dfa)
    first = planner.plan(start)
    assert first.satisfiable
    calls = []
    for _ in range(5):  # walk the plan five times, replanning at every step like a robot
        for cell, q in zip(first.path, first.dfa_states, strict=True):
            t0 = time.perf_counter()
            p = planner.plan_from(cell, q)
            calls.append(time.perf_counter() - t0)
            assert p.satisfiable
    monitor = Monitor.of(dfa)
    known = np.zeros(grid.shape, dtype=bool)
    r0, c0 = start
    known[max(0, r0 - 4) : r0 + 5, max(0, c0 - 4) : c0 + 5] = True
    knowledge = Knowledge.from_grid(grid, known)
    q0 = planner.initial_dfa_state(start)
    ticks = []
    for _ in range(200):
        t0 = time.perf_counter()
        decide(knowledge, dfa, monitor, start, q0)
        ticks.append(time.perf_counter() - t0)

    def stats(xs: list[float]) -> dict:
        xs = sorted(xs)
        return {
            "calls": len(xs),
            "p50_ms": statistics.median(xs) * 1e3,
            "p99_ms": xs[int(0.99 * (len(xs) - 1))] * 1e3,
            "mean_ms": statistics.fmean(xs) * 1e3,
        }

    return {
        "grid": "30x30",
        "dfa_states": dfa.num_states,
        "plan_from": stats(calls),
        "decide_partial_knowledge": stats(ticks),
    }


def markdown(result: dict) -> str:
    lines = [
        "# Planning benchmark",
        "",
        f"`{result['command']}` on {result['machine']}. Grids with ~20% random walls and 8",
        "propositions on a few cells each; start in the largest free component. *ours* =",
        "`ProductPlanner(ts, dfa).plan(start)` (numpy-built CSR product + csgraph BFS, product",
        "build included, best of 3); *networkx* = the reachable product explored in Python, loaded",
        "into an `nx.DiGraph`, then `nx.dijkstra_path` to a virtual goal (one run). Costs are",
        "asserted identical. The machine is shared: both sides see the same load.",
        "",
        "| grid | free cells | task family | DFA states | cost | ours (ms) | networkx (ms) "
        "| speed-up |",
        "| --- | ---: | --- | ---: | ---: | ---: | ---: | ---: |",
    ]
    for r in result["planning"]:
        lines.append(
            f"| {r['grid']} | {r['free_cells']} | {r['family']} | {r['dfa_states']} | "
            f"{r['cost']} | {r['ours_s'] * 1e3:.1f} | {r['networkx_s'] * 1e3:.0f} | "
            f"{r['speedup']:.0f}x |"
        )
    t = result["per_tick"]
    lines += [
        "",
        f"Per-tick calls on a {t['grid']} map, {t['dfa_states']}-state sequencing task:",
        "",
        "| call | calls | p50 (ms) | p99 (ms) | mean (ms) |",
        "| --- | ---: | ---: | ---: | ---: |",
    ]
    for name in ("plan_from", "decide_partial_knowledge"):
        s = t[name]
        lines.append(
            f"| `{name}` | {s['calls']} | {s['p50_ms']:.2f} | {s['p99_ms']:.2f} | "
            f"{s['mean_ms']:.2f} |"
        )
    lines += [
        "",
        "`plan_from` reuses one `ProductPlanner` (cached step table and product matrix) along a",
        "satisfying path, replanning at every step;",
        "`decide` rebuilds the known transition system and planner each call (9x9 known window).",
        "",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    size = parser.add_mutually_exclusive_group()
    size.add_argument("--quick", action="store_true", help="100x100 only, three tasks")
    size.add_argument("--full", action="store_true", help="every task on 200x200 too (~10 min)")
    parser.add_argument("--seed", type=int, default=2015)
    args = parser.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    mode = "quick" if args.quick else "full" if args.full else "default"
    result = {
        "command": "python -m benchmarks.bench_planning"
        + ("" if mode == "default" else f" --{mode}"),
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, Python "
        f"{platform.python_version()}, numpy {np.__version__}, networkx {nx.__version__}, "
        f"load average {os.getloadavg()[0]:.1f} at start",
        "seed": args.seed,
        "planning": run_planning(mode, rng),
        "per_tick": run_per_tick(rng),
    }
    speedups = [r["speedup"] for r in result["planning"]]
    result["min_speedup"] = min(speedups)
    result["target_speedup"] = 20
    out = ROOT / "benchmarks" / "out"
    out.mkdir(parents=True, exist_ok=True)
    (out / "bench_planning.json").write_text(json.dumps(result, indent=2, sort_keys=True))
    results = ROOT / "benchmarks" / "results"
    results.mkdir(parents=True, exist_ok=True)
    (results / "bench_planning.md").write_text(markdown(result))
    print(markdown(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
