"""DICE Table 3.1: computed value of Specs 3.1-3.4 against Monte-Carlo runs of the CTMDP."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from agents.planning import dice
from agents.planning.csl import ProbQuery, parse_csl
from agents.planning.csl_check import check

OUT = Path("benchmarks/out/bench_dice.json")
TABLE = Path("benchmarks/results/bench_dice.md")


def row(model, name: str, text: str, runs: int, seed: int) -> dict:
    t0 = time.perf_counter()
    result = check(model, text, epsilon=1e-4)
    solve = time.perf_counter() - t0
    tree = parse_csl(text)
    rng = np.random.default_rng(seed)
    t1 = time.perf_counter()
    if isinstance(tree, ProbQuery):
        p = tree.path
        safe, goal = check(model, str(p.left)).values, check(model, str(p.right)).values
        samples = dice.simulate_until(model, result.policy, safe, goal, p.bound, runs=runs, rng=rng)
    else:
        target = check(model, str(tree.operand)).values
        samples = dice.simulate_fraction(
            model, result.policy, target, burn_in=20.0, horizon=20.0, runs=runs, rng=rng
        )
    sim = time.perf_counter() - t1
    mean, lo, hi = dice.mean_interval(samples.astype(float))
    value = float(result.value)
    return {
        "spec": name,
        "model": f"{model.n_states} states",
        "formula": text,
        "value": value,
        "mc_mean": mean,
        "mc_lo": lo,
        "mc_hi": hi,
        "inside": bool(lo - 1e-4 <= value <= hi + 1e-4),
        "runs": runs,
        "solve_s": solve,
        "sim_s": sim,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--runs", type=int, default=2000)
    args = parser.parse_args(argv)
    specs = dice.load_specs("examples/dice/specs.csl")
    names = ["3.1", "3.2", "3.3", "3.4"]
    reduced = dice.build_dice(dice.REDUCED_DOORS)
    full = dice.build_dice()
    rows = [
        row(reduced, n, s, args.runs, i) for i, (n, s) in enumerate(zip(names, specs, strict=True))
    ]
    rows.append(row(full, "3.1", specs[0], args.runs, 10))
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(rows, indent=1) + "\n", encoding="utf-8")
    lines = [
        "# DICE: Specifications 3.1-3.4 (like the seed's Table 3.1)",
        "",
        "`.venv/bin/python -m benchmarks.bench_dice` on the shared 2-core box, epsilon 1e-4.",
        f"Monte-Carlo: {args.runs} seeded runs of the CTMDP under the synthesised policy; 95% "
        "normal interval. Long-run specs (3.2, 3.3): time fraction over [20, 40] min per run. "
        f"Reduced model: doors {', '.join(dice.REDUCED_DOORS)} switch, the others stay open "
        "(27 x 16 states); full model: all 8 doors (27 x 256 states), run for the U<=t spec "
        "only (the long-run LPs are too slow there, see docs/dice.md).",
        "",
        "| spec | model | computed | Monte-Carlo mean | 95% interval | inside | solve (s) |"
        " simulate (s) |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in rows:
        lines.append(
            f"| {r['spec']} | {r['model']} | {r['value']:.4f} | {r['mc_mean']:.4f} | "
            f"[{r['mc_lo']:.4f}, {r['mc_hi']:.4f}] | {'yes' if r['inside'] else 'no'} | "
            f"{r['solve_s']:.2f} | {r['sim_s']:.2f} |"
        )
    TABLE.write_text("\n".join(lines) + "\n", encoding="utf-8")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
