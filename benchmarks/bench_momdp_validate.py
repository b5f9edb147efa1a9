"""Chapter-5 validation: the start guarantee against the satisfaction rate of seeded runs.

Run: .venv/bin/python -m benchmarks.bench_momdp_validate [--quick] [--world-runs N] [--only W].
Writes benchmarks/out/bench_momdp_validate.json and benchmarks/results/bench_momdp_validate.md
(with pymunk runs ..._world, with --only ..._<world>).

Worlds: five generated ones (benchmarks/momdp_worlds.py: worldgen maps, random candidate sets,
Dirichlet priors, random noise and slip; seeds 101..105, not tuned on), examples/noisy.toml and
the three-corridor world of issue 16's report.
For each, the robot's mind (``NoisyMind``, horizon = the run's remaining moves) is solved once
from its start beliefs (one per possible tick-0 reading) with the mind's budget; then

* ``model`` runs: the policy in the MOMDP's own model (``solve.rollout``: placement drawn from
  the prior, slips and readings from the model's probabilities), ``runs`` seeds;
* ``world`` runs: the real mind in the pymunk world (``coordinator.harness.run_lone``, the true
  placement drawn from the prior and written into the map), ``--world-runs`` seeds (slow: each
  run solves again at tick 0).

A guarantee is honest when the rate is not significantly below it: lower <= rate + the 99%
half-width (Wilson). It is tight when the lower bound also lies inside the interval.
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import time
from pathlib import Path

import numpy as np

from benchmarks.momdp_worlds import world
from tlswarm.agents.minds.noisy import NoisyMind
from tlswarm.agents.momdp.hsvi import Hsvi
from tlswarm.agents.momdp.model import Momdp
from tlswarm.agents.momdp.solve import rollout
from tlswarm.agents.scenario import load_scenario, parse_scenario
from tlswarm.core.scenario import Scenario

ROOT = Path(__file__).resolve().parent
Z99 = 2.576
# Issue 16's report: one robot, an 11x9 building with three corridors, a hazard on one of three
# candidates (prior 0.4/0.3/0.3), fp 0.15, fn 0.25, slip 0.1, threshold 0.5, max_ticks 400.
ISSUE16 = """[run]
name = "issue16"
max_ticks = 400
[world]
map = \"\"\"
###########
#b........#
#.###.###.#
#.###.###.#
#h#.#.#.#.#
#.###.###.#
#.........#
#....x....#
###########
\"\"\"
known = "all"
[labels]
b = "base"
x = "exit"
h = "hazard"
[sensing]
range = 2
false_positive = 0.15
false_negative = 0.25
[motion]
slip = 0.1
[task]
formula = "!hazard U (exit & F base)"
threshold = 0.5
[uncertain.hazard]
candidates = [[4, 1], [4, 5], [4, 9]]
prior = [0.4, 0.3, 0.3]
[[robot]]
start = [1, 1]
"""


def wilson(hits: int, n: int) -> tuple[float, float]:
    """The 99% Wilson score interval of a binomial rate."""
    p = hits / n
    d = 1 + Z99**2 / n
    c = (p + Z99**2 / (2 * n)) / d
    h = Z99 * math.sqrt(p * (1 - p) / n + Z99**2 / (4 * n * n)) / d
    return max(0.0, c - h), min(1.0, c + h)


def model_of(scenario: Scenario) -> tuple[NoisyMind, Momdp]:
    mind = NoisyMind.build(scenario, 0)
    k = mind.start
    model = Momdp(
        free=k.free,
        labels=k.labels,
        dfa=mind.dfa,
        hidden=mind.hidden,
        sensor=mind.sensor,
        slip=mind.slip,
        start=scenario.robots[0].start,
    )
    return mind, model


def with_truth(scenario: Scenario, text: str, mind: NoisyMind, h: int) -> Scenario:
    """The scenario with placement ``h`` written into its map (letters of the regions)."""
    letters = {name: letter for letter, name in _labels(text).items()}
    body = text.split('map = """\n', 1)[1].split('\n"""', 1)[0]
    rows = [list(r) for r in body.splitlines()]
    hidden = mind.hidden
    for r, c in hidden.cells:  # clear every candidate, then mark placement h
        if rows[r][c] in letters.values():
            rows[r][c] = "."
    for k, (r, c) in enumerate(hidden.cells):
        for p, prop in enumerate(hidden.props):
            if hidden.holds[h, k, p]:
                rows[r][c] = letters[prop]
    new = "\n".join("".join(r) for r in rows)
    return parse_scenario(text.replace(body, new), source=scenario.source)


def _labels(text: str) -> dict[str, str]:
    part = text.split("[labels]", 1)[1].split("\n[", 1)[0]
    out = {}
    for line in part.strip().splitlines():
        if "=" in line:
            k, v = line.split("=", 1)
            out[k.strip()] = v.strip().strip('"')
    return out


def validate(name: str, text: str, runs: int, world_runs: int) -> dict:
    scenario = parse_scenario(text, source=f"{name}.toml")
    mind, model = model_of(scenario)
    roots = model.start_beliefs()
    t0 = time.perf_counter()
    sol = Hsvi(model, horizon=mind.horizon)
    sol.improve(roots, epsilon=mind.epsilon, max_backups=mind.max_beliefs)
    solve_s = time.perf_counter() - t0
    b = sol.bounds(roots)
    rng = np.random.default_rng(2026)
    hits = 0
    t1 = time.perf_counter()
    horizon = mind.horizon if mind.horizon is not None else 10 * model.num_states
    for _ in range(runs):
        h = int(rng.choice(model.hidden.size, p=model.hidden.prior))
        hits += rollout(sol, h, rng, horizon=horizon)  # type: ignore[arg-type]
    t2 = time.perf_counter()
    lo, hi = wilson(hits, runs)
    row = {
        "world": name,
        "xv": model.num_states,
        "xh": model.hidden.size,
        "horizon": mind.horizon,
        "lower": b.lower,
        "upper": b.upper,
        "solve_s": solve_s,
        "backups": sol.backups,
        "runs": runs,
        "rate": hits / runs,
        "ci99": [lo, hi],
        "honest": b.lower <= hi,
        "tight": lo <= b.lower <= hi,
        "model_s": t2 - t1,
    }
    if world_runs:
        from tlswarm.coordinator.harness import run_lone

        wh, probs = 0, []
        t3 = time.perf_counter()
        for seed in range(world_runs):
            h = int(rng.choice(model.hidden.size, p=model.hidden.prior))
            scen = with_truth(scenario, text, mind, h).with_overrides(seed=seed)
            out = run_lone(scen)
            wh += out.outcome == "satisfied"
            probs.append(out.probability)
        wlo, whi = wilson(wh, world_runs)
        mean_p = float(np.mean([p for p in probs if p is not None]))
        row["world_runs"] = {
            "runs": world_runs,
            "rate": wh / world_runs,
            "ci99": [wlo, whi],
            "mean_start_lower": mean_p,
            "honest": mean_p <= whi,
            "seconds": time.perf_counter() - t3,
        }
    return row


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--quick", action="store_true", help="two worlds, 100 runs")
    parser.add_argument("--runs", type=int, default=500)
    parser.add_argument("--world-runs", type=int, default=0, help="pymunk runs per world")
    parser.add_argument("--size", type=int, default=14, help="generated worlds are size^2")
    parser.add_argument("--only", default=None, help="one world by name (e.g. noisy.toml)")
    args = parser.parse_args()
    runs = 100 if args.quick else args.runs
    seeds = [101, 102] if args.quick else [101, 102, 103, 104, 105]
    cases = []
    for s in seeds:
        w = world(s, rows=args.size, cols=args.size, regions=2, max_ticks=200)
        cases.append((f"gen{s}", w.text))
    noisy = (ROOT.parent / "examples" / "noisy.toml").read_text()
    cases.append(("noisy.toml", noisy))
    cases.append(("issue16", ISSUE16))
    load_scenario(ROOT.parent / "examples" / "noisy.toml")  # the example itself must load
    if args.only is not None:
        cases = [c for c in cases if c[0] == args.only]
    stem = "bench_momdp_validate" + ("_world" if args.world_runs else "")
    if args.only is not None:
        stem += "_" + args.only.split(".")[0]
    rows = []
    for name, text in cases:
        rows.append(validate(name, text, runs, args.world_runs))
        print(json.dumps(rows[-1]), flush=True)
    out = {"machine": platform.platform(), "rows": rows}
    (ROOT / "out").mkdir(exist_ok=True)
    (ROOT / "out" / f"{stem}.json").write_text(json.dumps(out, indent=2))
    md = [
        "# bench_momdp_validate: the start guarantee against seeded runs",
        "",
        f"`.venv/bin/python -m benchmarks.bench_momdp_validate` on {out['machine']} (the shared",
        f"2-core box, loaded). Generated worlds: {args.size}x{args.size} worldgen maps, two",
        "uncertain regions of three candidates (9 placements), task `F (exit & F base)`,",
        "random priors, fp, fn, slip, max_ticks 200; examples/noisy.toml; issue 16's world",
        "(three corridors, hazard on one of three, max_ticks 400). Horizon = the",
        "run's remaining moves (max_ticks - 1). `lower`/`upper`: the mind's start bounds (its",
        "budget, weighted over the tick-0 readings). Model runs: the policy in the MOMDP's own",
        "model. 99% Wilson intervals; honest = lower <= interval top; tight = lower inside.",
        "",
        "| world | \\|x_v\\| | \\|x_h\\| | horizon | lower | upper | solve s | runs | rate | "
        "99% interval | honest | tight |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        md.append(
            f"| {r['world']} | {r['xv']} | {r['xh']} | {r['horizon']} | {r['lower']:.4f} | "
            f"{r['upper']:.4f} | {r['solve_s']:.1f} | {r['runs']} | {r['rate']:.4f} | "
            f"[{r['ci99'][0]:.4f}, {r['ci99'][1]:.4f}] | {r['honest']} | {r['tight']} |"
        )
    if any("world_runs" in r for r in rows):
        md += [
            "",
            "Pymunk world (`harness.run_lone`, the real mind, true placement from the prior):",
            "",
            "| world | runs | rate | 99% interval | mean start lower | honest | seconds |",
            "|---|---|---|---|---|---|---|",
        ]
        for r in rows:
            if "world_runs" in r:
                w = r["world_runs"]
                md.append(
                    f"| {r['world']} | {w['runs']} | {w['rate']:.4f} | [{w['ci99'][0]:.4f}, "
                    f"{w['ci99'][1]:.4f}] | {w['mean_start_lower']:.4f} | {w['honest']} | "
                    f"{w['seconds']:.0f} |"
                )
    (ROOT / "results" / f"{stem}.md").write_text("\n".join(md) + "\n")
    print("\n".join(md))


if __name__ == "__main__":
    main()
