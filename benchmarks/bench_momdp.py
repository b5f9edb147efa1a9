"""MOMDP benchmark: solve time and bound gap against |x_v|, |x_h| and horizon, beside Storm.

Run: .venv/bin/python -m benchmarks.bench_momdp [--quick]. Writes benchmarks/out/bench_momdp.json
and benchmarks/results/bench_momdp.md. Storm (stormpy's POMDP belief exploration: unfolding for
the lower bound, discretisation for the upper) runs on the same models, exported as DRN, in the
same process; time ratios are ours / Storm's. The empirical part runs the policy 500 times in
the discrete model and in the pymunk world, the true exit drawn from the prior each run.
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import tempfile
import time
from pathlib import Path

import numpy as np

from tlswarm.agents.logic.translate import to_dfa
from tlswarm.agents.momdp.model import Hidden, Momdp, SensorModel, to_drn
from tlswarm.agents.momdp.solve import rollout, solve
from tlswarm.agents.scenario import parse_scenario
from tlswarm.core.grid import Grid
from tlswarm.core.scenario import Uncertain

ROOT = Path(__file__).resolve().parent


def corridor(width: int, candidates: int) -> tuple[str, list[tuple[int, int]]]:
    """A 3-row ring of ``width`` columns; base top-left; exit candidates spread on the ring."""
    rows = [
        "#" * (width + 2),
        "#" + "." * width + "#",
        "#." + "#" * (width - 2) + ".#",
        "#" + "." * width + "#",
        "#" * (width + 2),
    ]
    ring = [(1, c) for c in range(1, width + 1)] + [(3, c) for c in range(width, 0, -1)]
    spots = [ring[(k + 1) * len(ring) // (candidates + 1)] for k in range(candidates)]
    return "\n".join(rows), spots


def model_of(width: int, candidates: int, slip=0.1, fp=0.1, fn=0.2, rng=2) -> Momdp:
    text, spots = corridor(width, candidates)
    grid = Grid.parse(text)
    labels = grid.labels.copy()
    labels[1, 1] = frozenset({"base"})
    prior = np.arange(candidates, 0, -1, dtype=float)
    region = Uncertain(name="exit", candidates=tuple(spots), prior=tuple(prior / prior.sum()))
    return Momdp(
        free=grid.free,
        labels=labels,
        dfa=to_dfa("F (exit & F base)"),
        hidden=Hidden.from_regions([region]),
        sensor=SensorModel(range=rng, false_positive=fp, false_negative=fn),
        slip=slip,
        start=(1, 1),
    )


def storm(model: Momdp, horizon: int | None, size: int) -> dict:
    import stormpy
    import stormpy.io
    import stormpy.pomdp

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "m.drn"
        path.write_text(to_drn(model, horizon))
        opts = stormpy.io.DirectEncodingParserOptions()
        opts.build_choice_labeling = True
        t0 = time.perf_counter()
        pomdp = stormpy.build_model_from_drn(str(path), options=opts)
        prop = stormpy.parse_properties('Pmax=? [F "goal"]')[0]
        t1 = time.perf_counter()
        low = stormpy.pomdp.verify_with_belief_unfolding(
            pomdp, prop, max_exploration_size=size, max_exploration_time=20
        )
        t2 = time.perf_counter()
        high = stormpy.pomdp.verify_with_belief_discretization(pomdp, prop, resolution=2)
        t3 = time.perf_counter()
    return {
        "states": pomdp.nr_states,
        "lower": low.value,
        "complete": bool(low.completed_exploration),
        "upper": high.value,
        "build_s": t1 - t0,
        "unfold_s": t2 - t1,
        "discretize_s": t3 - t2,
    }


def solve_row(width: int, cands: int, horizon: int, budget: int) -> dict:
    model = model_of(width, cands)
    sol = solve(model, horizon=horizon, max_beliefs=budget)
    b = sol.bounds()
    loose = solve(model, horizon=horizon, max_beliefs=budget, upper=False).bounds()
    row = {
        "width": width,
        "xv": model.num_states,
        "xh": model.hidden.size,
        "horizon": horizon,
        "budget": budget,
        "beliefs": int(sum(p.shape[0] for p in sol.points)),
        "complete": sol.complete,
        "lower": b.lower,
        "upper": b.upper,
        "gap": b.gap,
        "mdp_upper": loose.upper,
        "solve_s": sol.seconds,
    }
    row["storm"] = storm(model, horizon, size=budget * 10)
    s = row["storm"]
    row["ratio_vs_storm"] = sol.seconds / max(
        1e-9, s["build_s"] + s["unfold_s"] + s["discretize_s"]
    )
    return row


SCENARIO = '''[run]
name = "bench"
seed = 0
max_ticks = {ticks}
[world]
map = """
{map}
"""
known = "all"
[labels]
b = "base"
x = "exit"
[sensing]
range = 2
false_positive = 0.1
false_negative = 0.2
[motion]
slip = 0.1
[task]
formula = "F (exit & F base)"
[uncertain.exit]
candidates = {cands}
prior = {prior}
[[robot]]
start = [1, 1]
'''


def empirical(width: int, cands: int, horizon: int, runs: int) -> dict:
    from tlswarm.coordinator.harness import run_lone as run_world

    model = model_of(width, cands)
    sol = solve(model, horizon=horizon)
    p = sol.bounds().lower
    rng = np.random.default_rng(5)
    hits = 0
    t0 = time.perf_counter()
    for _ in range(runs):
        h = int(rng.choice(model.hidden.size, p=model.hidden.prior))
        hits += rollout(sol, h, rng, horizon=horizon)
    t1 = time.perf_counter()
    text, _ = corridor(width, cands)
    prior = [float(x) for x in model.hidden.prior]
    world_hits = 0
    for run in range(runs):
        h = int(rng.choice(model.hidden.size, p=model.hidden.prior))
        where = model.hidden.cells[int(np.flatnonzero(model.hidden.holds[h, :, 0])[0])]
        lines = [list(line) for line in text.splitlines()]
        lines[1][1] = "b"
        lines[where[0]][where[1]] = "x"
        scen = parse_scenario(
            SCENARIO.format(
                ticks=horizon + 1,
                map="\n".join("".join(line) for line in lines),
                cands=json.dumps([list(c) for c in model.hidden.cells]),
                prior=json.dumps(prior),
            )
        )
        out = run_world(scen, seed=run, horizon=horizon)
        world_hits += out.outcome == "satisfied"
    t2 = time.perf_counter()
    half = 2.576 * math.sqrt(p * (1 - p) / runs)
    return {
        "xv": model.num_states,
        "xh": model.hidden.size,
        "horizon": horizon,
        "runs": runs,
        "probability": p,
        "ci99": [p - half, p + half],
        "discrete_rate": hits / runs,
        "world_rate": world_hits / runs,
        "discrete_s": t1 - t0,
        "world_s": t2 - t1,
    }


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--quick", action="store_true", help="smaller grid (a smoke run)")
    args = parser.parse_args()
    grid = (
        [(4, 2, 6, 2000)]
        if args.quick
        else [
            (4, 2, 6, 2000),
            (6, 2, 10, 2000),
            (8, 2, 12, 1000),
            (4, 3, 6, 2000),
            (4, 4, 6, 2000),
            (4, 3, 4, 2000),
            (4, 3, 8, 2000),
            (4, 3, 10, 800),
            (6, 3, 12, 800),
        ]
    )
    rows = [solve_row(*g) for g in grid]
    emp = empirical(4, 3, 8, 100 if args.quick else 500)
    out = {"machine": platform.platform(), "rows": rows, "empirical": emp}
    (ROOT / "out").mkdir(exist_ok=True)
    (ROOT / "out" / "bench_momdp.json").write_text(json.dumps(out, indent=2))
    md = [
        "# bench_momdp: MOMDP solve time and bound gap, beside Storm's belief exploration",
        "",
        f"`.venv/bin/python -m benchmarks.bench_momdp` on {out['machine']} (the shared 2-core box;",
        "times are wall clock under load from other jobs). Model: a ring corridor of `width`",
        "columns, task `F (exit & F base)`, exit on one of `|x_h|` candidates, slip 0.1,",
        "fp 0.1, fn 0.2, range 2. Ours: PBVI lower + sawtooth upper on at most `budget` beliefs",
        "(`mdp upper`: the fully observable bound alone). Storm: unfolding (lower) and",
        "discretisation at resolution 2 (upper) of the same model as DRN with the step counter",
        "in the state; `ratio` = our solve time / Storm's build+unfold+discretise time.",
        "",
        "| width | \\|x_v\\| | \\|x_h\\| | horizon | beliefs | complete | lower | upper | gap | "
        "mdp upper | ours s | Storm lower | Storm upper | Storm s | ratio |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        s = r["storm"]
        st = s["build_s"] + s["unfold_s"] + s["discretize_s"]
        md.append(
            f"| {r['width']} | {r['xv']} | {r['xh']} | {r['horizon']} | {r['beliefs']} | "
            f"{r['complete']} | {r['lower']:.6f} | {r['upper']:.6f} | {r['gap']:.2e} | "
            f"{r['mdp_upper']:.4f} | {r['solve_s']:.2f} | {s['lower']:.6f} | {s['upper']:.6f} | "
            f"{st:.2f} | {r['ratio_vs_storm']:.2f} |"
        )
    e = emp
    md += [
        "",
        f"Empirical (|x_v| = {e['xv']}, |x_h| = {e['xh']}, horizon {e['horizon']}, {e['runs']} "
        "seeded runs each, true exit drawn from the prior):",
        "",
        "| computed P | 99% interval | discrete model rate | pymunk world rate | discrete s "
        "| world s |",
        "|---|---|---|---|---|---|",
        f"| {e['probability']:.4f} | [{e['ci99'][0]:.4f}, {e['ci99'][1]:.4f}] | "
        f"{e['discrete_rate']:.4f} | {e['world_rate']:.4f} | {e['discrete_s']:.1f} | "
        f"{e['world_s']:.1f} |",
        "",
    ]
    (ROOT / "results" / "bench_momdp.md").write_text("\n".join(md))
    print("\n".join(md))


if __name__ == "__main__":
    main()
