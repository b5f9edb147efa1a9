"""Chapter-5 validation: the start guarantee against the satisfaction rate of seeded runs.

Run: .venv/bin/python -m benchmarks.bench_momdp_validate [--quick] [--runs N] [--model-runs N]
[--only W] [--render]. Each world's row goes to benchmarks/out/bench_momdp_validate/<W>.json
(so worlds can run in separate processes with --only); the markdown
benchmarks/results/bench_momdp_validate.md is rendered from every row present.

Worlds (fixed before any was run with the seeded solver, not tuned on): five generated ones
(benchmarks/momdp_worlds.py: worldgen maps, random candidate sets, Dirichlet priors, random
noise and slip; seeds 101..105 at sizes 14-20, two or three regions, two of them with a random
[sensing.confusion] table), examples/noisy.toml and the three-corridor world of issue 16.
For each:

* ``bound``: the robot's solver (``hsvi.solve_start`` with the mind's budget and
  horizon = the run's remaining moves) from the start beliefs, one per tick-0 reading, weighted;
* ``pymunk`` runs: the real mind in the pymunk world (``coordinator.harness.run_lone``; the
  true placement drawn from the prior and written into the map, seed = run index), each
  solving at tick 0 from its own reading and reporting its start lower bound (that solve is a
  deterministic function of the model, the root and the budget: memoised per world, each run
  gets its own copy);
* ``model`` runs: the same policy in the MOMDP's own model (``solve.rollout``), a check that
  separates model error from world error.

The reported start lower bound (the mean over the runs of what each run reported, and the
weighted bound) is checked to lie inside the 99% Wilson interval of the pymunk rate.
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.momdp_worlds import world
from tlswarm.agents.minds.noisy import NoisyMind
from tlswarm.agents.momdp.hsvi import solve_start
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


# name -> (seed, size, regions, max_ticks, confusion): fixed before any run.
GENERATED = {
    "gen101": (101, 20, 3, 500, False),
    "gen102": (102, 16, 3, 300, False),
    "gen103": (103, 14, 2, 200, False),
    "gen104": (104, 18, 3, 400, True),
    "gen105": (105, 14, 3, 250, True),
}


def cases() -> dict[str, str]:
    out = {}
    for name, (seed, size, regions, ticks, table) in GENERATED.items():
        w = world(seed, rows=size, cols=size, regions=regions, max_ticks=ticks, confusion=table)
        out[name] = w.text
    out["noisy.toml"] = (ROOT.parent / "examples" / "noisy.toml").read_text()
    out["issue16"] = ISSUE16
    return out


def noise_of(scenario: Scenario) -> str:
    s = scenario.sensing
    if s.confusion is not None:
        return f"table ({len(s.confusion.classes)} classes)"
    return f"fp {s.false_positive:.2f} fn {s.false_negative:.2f}"


def validate(name: str, text: str, runs: int, model_runs: int) -> dict:
    scenario = parse_scenario(text, source=f"{name}.toml")
    mind, model = model_of(scenario)
    roots = model.start_beliefs()
    t0 = time.perf_counter()
    sol = solve_start(
        model, roots, horizon=mind.horizon, epsilon=mind.epsilon, max_backups=mind.max_beliefs
    )
    solve_s = time.perf_counter() - t0
    b = sol.bounds(roots)
    rng = np.random.default_rng(2026)
    hits = 0
    t1 = time.perf_counter()
    horizon = mind.horizon if mind.horizon is not None else 10 * model.num_states
    for _ in range(model_runs):
        h = int(rng.choice(model.hidden.size, p=model.hidden.prior))
        hits += rollout(sol, h, rng, horizon=horizon)  # type: ignore[arg-type]
    model_s = time.perf_counter() - t1
    row = {
        "world": name,
        "rows": int(model.free.shape[0]),
        "cols": int(model.free.shape[1]),
        "noise": noise_of(scenario),
        "slip": mind.slip,
        "xv": model.num_states,
        "xh": model.hidden.size,
        "horizon": mind.horizon,
        "lower": b.lower,
        "upper": b.upper,
        "solve_s": solve_s,
        "backups": sol.backups,
        "model_runs": model_runs,
        "model_rate": hits / model_runs if model_runs else None,
        "model_ci99": list(wilson(hits, model_runs)) if model_runs else None,
        "model_s": model_s,
    }
    from tlswarm.agents.minds import noisy
    from tlswarm.coordinator.harness import run_lone

    # The tick-0 solve is a deterministic function of the model (the same in every run of a
    # world: the true placement is stripped from the robot's map), its root and the budget;
    # memoised here so that 500 runs stay affordable. Each run gets a copy bound to its own
    # (identical) model, so the mind treats it as its own solve.
    memo: dict[tuple, Any] = {}
    solve = noisy.solve_start

    def memo_solve(model: Momdp, roots: Any, **kw: Any) -> Any:
        key = (model.num_states, model.start, tuple(kw.items()))
        key += tuple((i, w, np.asarray(b).tobytes()) for i, w, b in roots)
        if key not in memo:
            memo[key] = solve(model, roots, **kw)
        got = memo[key].copy()
        got.model = model
        return got

    noisy.solve_start = memo_solve  # type: ignore[assignment]
    wh, probs, ticks = 0, [], []
    rng = np.random.default_rng(16)
    t3 = time.perf_counter()
    for seed in range(runs):
        h = int(rng.choice(model.hidden.size, p=model.hidden.prior))
        out = run_lone(with_truth(scenario, text, mind, h).with_overrides(seed=seed))
        wh += out.outcome == "satisfied"
        probs.append(out.probability)
        ticks.append(out.ticks)
        if (seed + 1) % 50 == 0:
            print(f"{name}: {seed + 1} runs, {wh} satisfied", file=sys.stderr, flush=True)
    noisy.solve_start = solve  # type: ignore[assignment]
    lo, hi = wilson(wh, runs)
    mean_p = float(np.mean([p for p in probs if p is not None]))
    row.update(
        {
            "runs": runs,
            "rate": wh / runs,
            "ci99": [lo, hi],
            "mean_reported": mean_p,
            "inside": lo - 1e-9 <= mean_p <= hi + 1e-9,
            "bound_inside": lo - 1e-9 <= b.lower <= hi + 1e-9,
            "mean_ticks": float(np.mean(ticks)),
            "world_s": time.perf_counter() - t3,
            "tick0_solves": len(memo),
        }
    )
    return row


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--quick", action="store_true", help="two worlds, 50 runs")
    parser.add_argument("--runs", type=int, default=500, help="pymunk runs per world")
    parser.add_argument("--model-runs", type=int, default=500, help="runs in the MOMDP model")
    parser.add_argument("--only", default=None, help="one world by name (e.g. noisy.toml)")
    parser.add_argument("--render", action="store_true", help="only redo the markdown")
    args = parser.parse_args()
    folder = ROOT / "out" / "bench_momdp_validate"
    folder.mkdir(parents=True, exist_ok=True)
    if not args.render:
        load_scenario(ROOT.parent / "examples" / "noisy.toml")  # the example itself must load
        todo = cases()
        if args.quick:
            todo = {k: todo[k] for k in ("gen103", "noisy.toml")}
        if args.only is not None:
            todo = {args.only: todo[args.only]}
        runs = 50 if args.quick else args.runs
        for name, text in todo.items():
            row = validate(name, text, runs, 50 if args.quick else args.model_runs)
            row["machine"] = platform.platform()
            (folder / f"{name}.json").write_text(json.dumps(row, indent=2))
            print(json.dumps(row), flush=True)
    render(folder)


def render(folder: Path) -> None:
    order = list(cases())
    rows = [
        json.loads((folder / f"{n}.json").read_text())
        for n in order
        if (folder / f"{n}.json").exists()
    ]
    machine = rows[0]["machine"] if rows else platform.platform()
    md = [
        "# bench_momdp_validate: the start guarantee against seeded pymunk runs",
        "",
        f"`.venv/bin/python -m benchmarks.bench_momdp_validate` on {machine} (the shared",
        "2-core box, loaded by other jobs). Worlds: see the module docstring (gen10x: worldgen",
        "maps, random candidates, priors, noise and slip; regions exit, base and hazard with task",
        "`!hazard U (exit & (!hazard U base))`, or exit and base with `F (exit & F base)`).",
        "Horizon = the run's remaining moves (max_ticks - 1). `lower`/`upper`: the robot's",
        "solver from the start beliefs, weighted over the tick-0 readings. Pymunk: the real mind",
        "in the pymunk world (`harness.run_lone`), the true placement drawn from the prior;",
        "`reported`: the mean of the start lower bounds the runs reported. 99% Wilson intervals;",
        "inside = the reported bound lies in the pymunk rate's interval. Model: the same policy",
        "in the MOMDP's own model. `solve s`: wall clock of the weighted solve, on a box loaded",
        "by other jobs (load average 10-50 during these runs; issue16's solve is ~2.5 s of CPU).",
        "",
        "| world | size | noise | slip | \\|x_v\\| | \\|x_h\\| | horizon | lower | upper | "
        "solve s | pymunk runs | rate | 99% interval | reported | inside | model rate (runs) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        model = "-" if r["model_rate"] is None else f"{r['model_rate']:.4f} ({r['model_runs']})"
        md.append(
            f"| {r['world']} | {r['rows']}x{r['cols']} | {r['noise']} | {r['slip']:.3f} | "
            f"{r['xv']} | {r['xh']} | {r['horizon']} | {r['lower']:.4f} | {r['upper']:.4f} | "
            f"{r['solve_s']:.2f} | {r['runs']} | {r['rate']:.4f} | "
            f"[{r['ci99'][0]:.4f}, {r['ci99'][1]:.4f}] | {r['mean_reported']:.4f} | "
            f"{'yes' if r['inside'] else 'NO'} | {model} |"
        )
    (ROOT / "results" / "bench_momdp_validate.md").write_text("\n".join(md) + "\n")
    print("\n".join(md))


if __name__ == "__main__":
    main()
