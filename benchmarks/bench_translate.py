"""scLTL translation speed and DFA size, beside Spot's translation of the same formulas.

Run ``.venv/bin/python -m benchmarks.bench_translate [--quick] [--repeats N]``. Writes
``benchmarks/out/bench_translate.json`` and ``benchmarks/results/bench_translate.md``.
Families: ``F p1 & ... & F pk`` (2^k states), sequencing ``F(p1 & F(p2 & ... F pk))`` and
until chains ``p1 U (p2 U (... U pk))``. Each time is the best of ``repeats`` fresh runs in
this process; Spot runs ``translate(f, 'deterministic', 'complete', 'sbacc')``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from tlswarm.agents.logic.translate import to_dfa

ROOT = Path(__file__).resolve().parents[1]
TARGET_SECONDS = 1.0  # the 256-state case (F p1 & ... & F p8)

try:  # Spot is a dev dependency; without it the Spot columns read n/a.
    import spot
except ImportError:  # pragma: no cover - depends on the environment
    spot = None


def conjunction(k: int) -> str:
    return " & ".join(f"F p{i}" for i in range(1, k + 1))


def sequence(k: int) -> str:
    text = f"F p{k}"
    for i in range(k - 1, 0, -1):
        text = f"F (p{i} & {text})"
    return text


def until_chain(k: int) -> str:
    text = f"p{k}"
    for i in range(k - 1, 0, -1):
        text = f"p{i} U ({text})"
    return text


FAMILIES: dict[str, Callable[[int], str]] = {
    "conjunction": conjunction,
    "sequence": sequence,
    "until": until_chain,
}


def best_time(fn: Callable[[], object], repeats: int) -> tuple[float, object]:
    best, value = float("inf"), None
    for _ in range(repeats):
        start = time.perf_counter()
        value = fn()
        best = min(best, time.perf_counter() - start)
    return best, value


def spot_text(text: str) -> str:
    # Our syntax is Spot's for these formulas; quote names so that no name reads as an operator.
    import re

    return re.sub(
        r"[A-Za-z_][A-Za-z0-9_]*",
        lambda m: m.group() if m.group() in {"F", "U", "X"} else f'"{m.group()}"',
        text,
    )


def measure(family: str, k: int, repeats: int) -> dict[str, object]:
    text = FAMILIES[family](k)
    ours_s, dfa = best_time(lambda: to_dfa(text), repeats)
    row: dict[str, object] = {
        "family": family,
        "k": k,
        "formula": text,
        "states": dfa.num_states,
        "ours_s": ours_s,
        "spot_s": None,
        "spot_states": None,
        "ratio": None,
    }
    if spot is not None:
        formula = spot_text(text)
        spot_s, aut = best_time(
            lambda: spot.translate(formula, "deterministic", "complete", "sbacc"), repeats
        )
        row.update(spot_s=spot_s, spot_states=aut.num_states(), ratio=ours_s / spot_s)
    return row


def markdown(result: dict) -> str:
    lines = [
        "# scLTL translation: tlswarm vs Spot",
        "",
        f"Command: `{result['command']}`  ",
        f"Machine: {result['machine']}  ",
        f"Each time is the best of {result['repeats']} fresh runs in one process. "
        "`states` is our minimal DFA of good prefixes (accepting sink and rejecting sink "
        "included); `Spot states` is the size of Spot's deterministic complete automaton. "
        "`ours/Spot` < 1 means we are faster.",
        "",
        f"Target: the 256-state case (`F p1 & ... & F p8`) under {TARGET_SECONDS:.0f} s: "
        f"**{result['target']['seconds'] * 1e3:.1f} ms, "
        f"{'met' if result['target']['met'] else 'NOT met'}**.",
        "",
        "| family | k | states | Spot states | ours (ms) | Spot (ms) | ours/Spot |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for r in result["rows"]:
        spot_ms = "n/a" if r["spot_s"] is None else f"{r['spot_s'] * 1e3:.2f}"
        ratio = "n/a" if r["ratio"] is None else f"{r['ratio']:.2f}"
        spot_states = "n/a" if r["spot_states"] is None else str(r["spot_states"])
        lines.append(
            f"| {r['family']} | {r['k']} | {r['states']} | {spot_states} | "
            f"{r['ours_s'] * 1e3:.2f} | {spot_ms} | {ratio} |"
        )
    lines += [
        "",
        "Formulas: conjunction = `F p1 & ... & F pk`, sequence = `F (p1 & F (p2 & ... F pk))`, "
        "until = `p1 U (p2 U (... U pk))`.",
        "",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.bench_translate")
    parser.add_argument("--quick", action="store_true", help="k up to 5, one repeat")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--max-k", type=int, default=10, help="largest k (default 10)")
    args = parser.parse_args(argv)
    repeats = 1 if args.quick else max(1, args.repeats)
    max_k = 5 if args.quick else args.max_k
    rows = [measure(family, k, repeats) for family in FAMILIES for k in range(1, max_k + 1)]
    target_row = next((r for r in rows if r["family"] == "conjunction" and r["k"] == 8), None)
    if target_row is None:  # --quick: measure the target case anyway
        target_row = measure("conjunction", 8, 1)
    spot_version = spot.version() if spot is not None else "absent"
    result = {
        "command": "python -m benchmarks.bench_translate"
        + ("" if argv is None else " " + " ".join(argv)),
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, Python "
        f"{platform.python_version()}, numpy {np.__version__}, Spot {spot_version}",
        "repeats": repeats,
        "rows": rows,
        "target": {
            "case": target_row["formula"],
            "states": target_row["states"],
            "seconds": target_row["ours_s"],
            "met": target_row["ours_s"] < TARGET_SECONDS and target_row["states"] == 256,
        },
    }
    out = ROOT / "benchmarks" / "out"
    out.mkdir(parents=True, exist_ok=True)
    (out / "bench_translate.json").write_text(json.dumps(result, indent=2, sort_keys=True))
    results = ROOT / "benchmarks" / "results"
    results.mkdir(parents=True, exist_ok=True)
    (results / "bench_translate.md").write_text(markdown(result))
    print(markdown(result))
    return 0 if result["target"]["met"] else 1


if __name__ == "__main__":
    sys.exit(main())
