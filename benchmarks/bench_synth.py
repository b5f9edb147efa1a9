"""Reactive synthesis speed: our game solver against Spot's LTL synthesis, same process.

Run ``.venv/bin/python -m benchmarks.bench_synth [--quick]``. Writes
``benchmarks/out/bench_synth.json`` and ``benchmarks/results/bench_synth.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from tlswarm.agents.logic.translate import to_dfa
from tlswarm.agents.planning.product import ProductPlanner
from tlswarm.agents.planning.transition_system import TransitionSystem
from tlswarm.agents.synth.game import map_arena, solve
from tlswarm.agents.synth.spec import Spec
from tlswarm.agents.synth.synthesis import solve_spec, synthesize
from tlswarm.core.grid import Grid

ROOT = Path(__file__).resolve().parents[1]


# -- formula families (all co-safe) -----------------------------------------------------------
def sequence(k: int) -> tuple[str, list[str]]:
    """Nested sequencing F(x1 & F(x2 & ... F xk)), odd x inputs, even x outputs: the
    environment withholds its inputs, so unrealizable (a counter-strategy is extracted)."""
    names = [f"i{j}" if j % 2 else f"o{j}" for j in range(1, k + 1)]
    text = f"F {names[-1]}"
    for p in reversed(names[:-1]):
        text = f"F ({p} & {text})"
    return text, [n for n in names if n.startswith("i")]


def eventualities(k: int) -> tuple[str, list[str]]:
    """F (i1 | o1) & ... & F (ik | ok): realizable, 2^k DFA states."""
    return " & ".join(f"F (i{j} | o{j})" for j in range(1, k + 1)), [
        f"i{j}" for j in range(1, k + 1)
    ]


def responses(k: int) -> tuple[str, list[str]]:
    """Co-safe response: (i1 -> X F o1) & ... & (ik -> X F ok), a request at the first step
    answered later (G-free; ``->`` is ``!i | X F o``): realizable."""
    return " & ".join(f"(i{j} -> X F o{j})" for j in range(1, k + 1)), [
        f"i{j}" for j in range(1, k + 1)
    ]


def mirror_sequence(k: int) -> tuple[str, list[str]]:
    """F (m1 & F (m2 & ... F mk)) with mj = (i & oj) | (!i & pj)... kept to one input i: the
    robot answers each step's input; realizable."""
    names = [f"((i & o{j}) | (!i & !o{j}))" for j in range(1, k + 1)]
    text = f"F {names[-1]}"
    for p in reversed(names[:-1]):
        text = f"F ({p} & {text})"
    return text, ["i"]


FAMILIES: dict[str, tuple[Callable[[int], tuple[str, list[str]]], list[int], list[int]]] = {
    # name: (builder, sizes, quick sizes)
    "nested sequencing (unrealizable)": (sequence, [4, 8, 12, 16], [4, 8]),
    "sequence answering an input": (mirror_sequence, [4, 8, 12, 15], [4, 8]),
    "conjunction of eventualities": (eventualities, [2, 4, 6, 8], [2, 4]),
    "response to first-step requests": (responses, [2, 4, 6, 7], [2, 4]),
}


def best_of(fn: Callable[[], Any], repeats: int) -> tuple[float, Any]:
    """Best of at least ``repeats`` runs; fast calls are repeated until 0.25 s have passed (at
    most 40 runs), because on the shared box one slow run in three is common; a run over a
    second is not repeated (keeps the default run near three minutes)."""
    times, out = [], None
    spent = 0.0
    while len(times) < repeats or (spent < 0.25 and len(times) < 40):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
        spent += times[-1]
        if times[-1] > 1.0:
            break
    return min(times), out


# Fast rows: rounds until this many seconds of calls (at most this many rounds). On the shared
# box a quiet stretch for every side of a row needs many rounds.
ROUND_BUDGET = 2.5
MAX_ROUNDS = 100


def interleaved(fns: list[Callable[[], Any]], repeats: int) -> list[tuple[float, Any]]:
    """Best time of each of ``fns``, run in rounds (one call of each per round) so that all
    sides sample the same stretches of a shared, preempted box; at least ``repeats`` rounds,
    more for fast rows until ROUND_BUDGET s have passed (at most MAX_ROUNDS). A call that
    took over a second is not repeated (the others go on for their ``repeats`` rounds, so a
    fast side of a row with a slow one is not measured once)."""
    best = [float("inf")] * len(fns)
    outs: list[Any] = [None] * len(fns)
    spent, rounds = 0.0, 0
    slow = [False] * len(fns)
    while rounds < repeats or (spent < ROUND_BUDGET and rounds < MAX_ROUNDS and not any(slow)):
        if all(slow):
            break
        for j, fn in enumerate(fns):
            if slow[j]:
                continue
            t = time.perf_counter()
            outs[j] = fn()
            dt = time.perf_counter() - t
            spent += dt
            best[j] = min(best[j], dt)
            slow[j] = best[j] > 1.0
        rounds += 1
    return list(zip(best, outs, strict=True))


def ours(text: str, inputs: list[str]) -> tuple[bool, int]:
    r = synthesize(text, inputs)
    if r.mealy is not None:
        return True, r.mealy.num_states
    assert r.counter is not None
    return False, r.counter.num_states


def spot_synth(spot: Any, text: str, outputs: list[str]) -> tuple[bool, int]:
    si = spot.synthesis_info()
    game = spot.ltl_to_game(spot.formula(text), outputs, si)
    won = bool(spot.solve_game(game))
    if won:
        mealy = spot.solved_game_to_mealy(game, si)
        return True, int(mealy.num_states())
    return False, 0


def bench_families(
    quick: bool, repeats: int, only: set[tuple[str, int]] | None = None
) -> list[dict[str, Any]]:
    """The family rows (``only``: just these (family, k) rows)."""
    import spot

    rows = []
    for family, (build, sizes, quick_sizes) in FAMILIES.items():
        for k in quick_sizes if quick else sizes:
            if only is not None and (family, k) not in only:
                continue
            text, inputs = build(k)
            outputs = list(Spec.of(text, inputs).outputs)
            spec = Spec.of(text, inputs)
            (
                (t_ours, (real, states)),
                (t_spec, _),
                (t_game, _),
                (t_spot, (s_real, s_states)),
            ) = interleaved(
                [
                    lambda: ours(text, inputs),  # noqa: B023
                    lambda: Spec.of(text, inputs),  # noqa: B023
                    lambda: solve_spec(spec),  # noqa: B023
                    lambda: spot_synth(spot, text, outputs),  # noqa: B023
                ],
                repeats,
            )
            assert real == s_real, (family, k, real, s_real)
            rows.append(
                {
                    "family": family,
                    "k": k,
                    "formula": text if len(text) < 70 else text[:67] + "...",
                    "props": len(inputs) + len(outputs),
                    "dfa_states": to_dfa(text).num_states,
                    "realizable": real,
                    "machine_states": states,
                    "spot_mealy_states": s_states,
                    "ours_ms": t_ours * 1e3,
                    "spec_ms": t_spec * 1e3,
                    "game_ms": t_game * 1e3,
                    "game_speedup": t_spot / t_game,
                    "spot_ms": t_spot * 1e3,
                    "speedup": t_spot / t_ours,
                }
            )
            print(
                f"{family} k={k}: ours {t_ours * 1e3:.2f} ms (spec {t_spec * 1e3:.2f}, game "
                f"{t_game * 1e3:.2f}), spot {t_spot * 1e3:.2f} ms"
            )
    return rows


# -- grids ------------------------------------------------------------------------------------
def random_grid(rng: np.random.Generator, size: int) -> Grid:
    walls = rng.random((size, size)) < 0.2
    chars = np.where(walls, "#", ".").astype("<U1")
    free = np.argwhere(~walls)
    for k, idx in enumerate(rng.choice(len(free), size=12, replace=False)):
        r, c = free[idx]
        chars[r, c] = "ghk"[k % 3]
    return Grid.parse("\n".join("".join(row) for row in chars))


def start_cell(grid: Grid) -> tuple[int, int]:
    ts = TransitionSystem.from_grid(grid)
    comp = np.full(ts.num_states, -1)
    best, best_size = 0, 0
    for s in range(ts.num_states):
        if comp[s] >= 0:
            continue
        comp[s] = s
        queue, size = deque([s]), 0
        while queue:
            u = queue.popleft()
            size += 1
            for v in ts.successors(u):
                if comp[v] < 0:
                    comp[v] = s
                    queue.append(v)
        if size > best_size:
            best, best_size = s, size
    return ts.key(best)  # type: ignore[no-any-return]


def python_attractor(spec: Spec, ts: TransitionSystem, start: int) -> bool:
    """Baseline: the same game explored and solved with Python dicts and a worklist."""
    dfa = spec.dfa
    n_in = spec.num_inputs
    lab = [spec.output_of(ts.labels(s)) for s in range(ts.num_states)]
    succ: dict[tuple[int, int, int], list[tuple[int, int]]] = {}
    preds: dict[tuple[int, int], list[tuple[int, int, int]]] = {}
    nodes = [(start, dfa.initial)]
    seen = set(nodes)
    for s, q in nodes:
        for i in range(n_in):
            out = []
            for t in [s, *ts.successors(s)]:
                q2 = int(dfa.delta[q, spec.in_letter[i] | spec.out_letter[lab[t]]])
                out.append((t, q2))
                preds.setdefault((t, q2), []).append((s, q, i))
                if (t, q2) not in seen:
                    seen.add((t, q2))
                    nodes.append((t, q2))
            succ[(s, q, i)] = out
    won = {n for n in nodes if n[1] in dfa.accepting}
    won_r: set[tuple[int, int, int]] = set()
    count = {n: n_in for n in nodes}
    work = deque(won)
    while work:
        n = work.popleft()
        for r in preds.get(n, []):
            if r in won_r:
                continue
            won_r.add(r)
            e = (r[0], r[1])
            count[e] -= 1
            if count[e] == 0 and e not in won:
                won.add(e)
                work.append(e)
    return (start, dfa.initial) in won


GRID_TASKS = [
    ("(r -> F g) & (!r -> F h) & F k", ["r"]),
    ("F (g & F (h & F k)) & (r -> F (k & X g))", ["r"]),
    ("F ((g & r) | (h & !r)) | F (k & d)", ["r", "d"]),
    ("F (g & r)", ["r"]),
]


def bench_grids(quick: bool, repeats: int) -> list[dict[str, Any]]:
    rng = np.random.default_rng(18)
    grid = random_grid(rng, 60 if quick else 100)
    start = start_cell(grid)
    ts = TransitionSystem.from_grid(grid)
    rows = []
    for text, inputs in GRID_TASKS:
        spec = Spec.of(text, inputs)
        s = ts.index(start)

        def solve_only() -> bool:
            return solve(map_arena(spec, ts, s)).realizable  # noqa: B023

        def full() -> Any:
            return synthesize(text, inputs, ts=ts, start=start)  # noqa: B023

        t_solve, real = best_of(solve_only, repeats)
        t_full, result = best_of(full, repeats)
        t_py, py_real = best_of(lambda: python_attractor(spec, ts, s), 1)  # noqa: B023
        assert real == py_real == result.realizable, text
        # Reference: the product planner on the same map and DFA, every input false (a
        # non-reactive query of the same size class).
        t_plan, _ = best_of(lambda: ProductPlanner(ts, spec.dfa).plan(start), repeats)  # noqa: B023
        machine = result.mealy if result.mealy is not None else result.counter
        assert machine is not None
        rows.append(
            {
                "grid": f"{grid.rows}x{grid.cols}",
                "free": int(grid.free.sum()),
                "formula": text,
                "inputs": inputs,
                "dfa_states": spec.dfa.num_states,
                "game_nodes": int(ts.num_states * spec.dfa.num_states),
                "realizable": bool(real),
                "steps": None if result.mealy is None else result.mealy.steps,
                "machine_states": machine.num_states,
                "solve_ms": t_solve * 1e3,
                "synth_ms": t_full * 1e3,
                "python_ms": t_py * 1e3,
                "plan_ms": t_plan * 1e3,
                "speedup_vs_python": t_py / t_solve,
            }
        )
        print(f"grid {text}: solve {t_solve * 1e3:.1f} ms, python {t_py * 1e3:.0f} ms")
    return rows


def _cell(text: str) -> str:
    """Text for a markdown table cell: a '|' would end the cell."""
    return text.replace("|", "\\|")


def markdown(meta: dict[str, Any], fam: list[dict[str, Any]], grids: list[dict[str, Any]]) -> str:
    lines = [
        "# Reactive synthesis benchmark",
        "",
        f"`python -m benchmarks.bench_synth` on {meta['machine']}, Python {meta['python']}, "
        f"Spot {meta['spot']}, load average {meta['load']:.1f} at start and "
        f"{meta.get('load_end', float('nan')):.1f} at the end. Family rows: ours, spec, "
        "game and Spot run in interleaved rounds (one call of each per round), at least "
        f"{meta['repeats']} rounds, fast rows repeated for {ROUND_BUDGET:g} s "
        f"(at most {MAX_ROUNDS} rounds); a call taking over a second is not repeated (the "
        f"row's other calls still get {meta['repeats']} rounds); each cell is the best of its "
        "runs. The box is "
        "shared and preempts (a 3 ms call often measures 11 ms), so compare within a row. "
        "Grid rows: best of at least "
        f"{meta['repeats']} runs.",
        "",
        "*ours* = `synthesize(formula, inputs)`: parse, DFA of good prefixes, game, attractor, "
        "strategy extraction and minimisation (Mealy when realizable, Moore counter-strategy "
        "and Tc when not). *Spot* = `ltl_to_game` + `solve_game`, plus `solved_game_to_mealy` "
        "when realizable (Spot gives no counter-strategy machine, so on unrealizable rows it "
        "does less work than we do). Realizability is asserted equal on every row.",
        "",
        "*spec* = `Spec.of(formula, inputs)` alone: parsing and the translation to the DFA "
        "(with its local tables), the part of *ours* before the game. *game* = ours without "
        "it (the spec built beforehand): the game, attractor, extraction and minimisation "
        "alone. *ours* is about spec + game.",
        "",
        "*speed-up* = Spot's time / ours (above 1: we are faster); *faster?* says it in words "
        "for the whole pipeline.",
        *(
            f"\nRe-run later (`--rerun`, load average {x['load']:.1f}): {', '.join(x['rows'])}."
            for x in meta.get("reruns", [])
        ),
        "",
        "| family | k | props | DFA states | realizable | our machine | Spot Mealy | ours (ms) "
        "| spec (ms) | game (ms) | Spot (ms) | speed-up | faster? | game speed-up |",
        "| --- | ---: | ---: | ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | --- "
        "| ---: |",
    ]
    for r in fam:
        lines.append(
            f"| {r['family']} | {r['k']} | {r['props']} | {r['dfa_states']} | "
            f"{'yes' if r['realizable'] else 'no'} | {r['machine_states']} | "
            f"{r['spot_mealy_states'] or '-'} | {r['ours_ms']:.2f} | {r['spec_ms']:.2f} | "
            f"{r['game_ms']:.2f} | "
            f"{r['spot_ms']:.2f} | {r['speedup']:.2f}x | "
            f"{'**yes**' if r['speedup'] > 1 else 'no'} | {r['game_speedup']:.1f}x |"
        )
    lines += [
        "",
        "Families (all co-safe): nested sequencing `F (o1 & F (i2 & F (o3 & ...)))` with odd "
        "steps inputs (unrealizable: the environment withholds them); a sequence each of "
        "whose steps must mirror the input `F (((i & o1) | (!i & !o1)) & F (...))`; "
        "conjunctions `F (i1 | o1) & ... & F (ik | ok)`; first-step responses "
        "`(i1 -> X F o1) & ... & (ik -> X F ok)`.",
        "",
        "Games on a grid (~20% random walls, 12 labelled cells g/h/k, start in the largest "
        "component). *solve* = arena build + attractor; *synth* = everything incl. the "
        "minimal machine; *python* = the same game explored and solved with dicts and a "
        "worklist (the baseline); *plan* = `ProductPlanner.plan` on the same map for the task "
        "and DFA with every input false, for scale.",
        "",
        "| grid | free | formula | inputs | DFA | game nodes | realizable | steps | machine "
        "| solve (ms) | synth (ms) | python (ms) | plan (ms) | solve vs python |",
        "| --- | ---: | --- | --- | ---: | ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: "
        "| ---: |",
    ]
    for r in grids:
        lines.append(
            f"| {r['grid']} | {r['free']} | `{_cell(r['formula'])}` | {','.join(r['inputs'])} | "
            f"{r['dfa_states']} | {r['game_nodes']} | {'yes' if r['realizable'] else 'no'} | "
            f"{r['steps'] if r['steps'] is not None else '-'} | {r['machine_states']} | "
            f"{r['solve_ms']:.1f} | {r['synth_ms']:.1f} | {r['python_ms']:.0f} | "
            f"{r['plan_ms']:.1f} | {r['speedup_vs_python']:.0f}x |"
        )
    return "\n".join(lines) + "\n"


def _rows_named(text: str) -> set[tuple[str, int]]:
    """``--rerun`` rows: ``FAMILY:K`` items separated by ``;``, a family named by a prefix."""
    rows = set()
    for item in filter(None, (x.strip() for x in text.split(";"))):
        name, _, k = item.rpartition(":")
        matches = [f for f in FAMILIES if f.startswith(name.strip())]
        if len(matches) != 1 or not k.strip().isdigit():
            raise SystemExit(f"--rerun: {item!r} names no single family row (FAMILY:K)")
        rows.add((matches[0], int(k)))
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true", help="small sizes (smoke run)")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument(
        "--rerun",
        help="re-measure only these family rows ('FAMILY:K;...', family by prefix) and merge "
        "them into the last full run's JSON (the box is shared: a row measured during a "
        "neighbour's burst can be measured again)",
    )
    args = parser.parse_args(argv)
    import spot

    out = ROOT / "benchmarks" / "out"
    meta: dict[str, Any] = {
        "machine": f"{platform.machine()}, {os.cpu_count()} cores",
        "python": platform.python_version(),
        "spot": spot.version(),
        "load": os.getloadavg()[0],
        "repeats": args.repeats,
        "quick": args.quick,
    }
    if args.rerun:
        only = _rows_named(args.rerun)
        last = json.loads((out / "bench_synth.json").read_text())
        if last["meta"].get("quick"):
            raise SystemExit("--rerun needs a full run's benchmarks/out/bench_synth.json")
        load = os.getloadavg()[0]
        fresh = {(r["family"], r["k"]): r for r in bench_families(False, args.repeats, only)}
        fam = [fresh.get((r["family"], r["k"]), r) for r in last["families"]]
        grids = last["grids"]
        meta = last["meta"]
        meta.setdefault("reruns", []).append(
            {"rows": sorted(f"{f} k={k}" for f, k in fresh), "load": load}
        )
    else:
        fam = bench_families(args.quick, args.repeats)
        grids = bench_grids(args.quick, args.repeats)
        meta["load_end"] = os.getloadavg()[0]
    out.mkdir(parents=True, exist_ok=True)
    (out / "bench_synth.json").write_text(
        json.dumps({"meta": meta, "families": fam, "grids": grids}, indent=1)
    )
    if not args.quick:
        (ROOT / "benchmarks" / "results" / "bench_synth.md").write_text(markdown(meta, fam, grids))
    else:
        sys.stdout.write(markdown(meta, fam, grids))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
