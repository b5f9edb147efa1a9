"""MOMDP benchmark: HSVI bounds and their anytime curve, beside PBVI and Storm's belief exploration.

Run: .venv/bin/python -m benchmarks.bench_momdp [--quick] [--seconds S]. Writes
benchmarks/out/bench_momdp.json and benchmarks/results/bench_momdp.md.

Part 1, small ring corridors with finite horizons: our HSVI to convergence and the old
breadth-first PBVI (``momdp.solve``), beside Storm (stormpy's POMDP belief unfolding for the
lower bound, discretisation for the upper) on the same model exported as DRN with the step
counter in the state; time ratios are ours / Storm's, in the same process.

Part 2, generated 20x20 worlds with three uncertain regions of three candidates (27 placements)
and max_ticks 500 (horizon 499 moves): the anytime curve of HSVI (gap against wall time), and on
the same model without a horizon (P eventually; DRN without a step counter, which Storm can
hold) our unbounded bounds beside Storm's with the same time limits. Storm runs in a child
process with a timeout (its exploration cannot be interrupted in-process).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import multiprocessing as mp
import platform
import queue as queue_module
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.bench_momdp_validate import model_of
from benchmarks.momdp_worlds import world
from tlswarm.agents.logic.translate import to_dfa
from tlswarm.agents.momdp.hsvi import Hsvi, solve_start
from tlswarm.agents.momdp.model import Hidden, Momdp, SensorModel, to_drn
from tlswarm.agents.momdp.solve import solve
from tlswarm.agents.scenario import parse_scenario
from tlswarm.core.grid import Grid
from tlswarm.core.scenario import Uncertain

ROOT = Path(__file__).resolve().parent
MARKS = (0.5, 1.0, 2.0, 4.0, 8.0)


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


def ring_model(width: int, candidates: int) -> Momdp:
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
        sensor=SensorModel(range=2, false_positive=0.1, false_negative=0.2),
        slip=0.1,
        start=(1, 1),
    )


def _storm_child(drn: str, limits: list[int], queue: Any) -> None:
    import stormpy
    import stormpy.io
    import stormpy.pomdp

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "m.drn"
        path.write_text(drn)
        opts = stormpy.io.DirectEncodingParserOptions()
        opts.build_choice_labeling = True
        t0 = time.perf_counter()
        pomdp = stormpy.build_model_from_drn(str(path), options=opts)
        prop = stormpy.parse_properties('Pmax=? [F "goal"]')[0]
        out: dict[str, Any] = {"states": pomdp.nr_states, "build_s": time.perf_counter() - t0}
        out["lower"] = []
        for limit in limits:
            t1 = time.perf_counter()
            low = stormpy.pomdp.verify_with_belief_unfolding(
                pomdp, prop, max_exploration_time=limit
            )
            out["lower"].append(
                {
                    "limit_s": limit,
                    "value": low.value,
                    "complete": bool(low.completed_exploration),
                    "seconds": time.perf_counter() - t1,
                }
            )
            queue.put(dict(out))
        t2 = time.perf_counter()
        high = stormpy.pomdp.verify_with_belief_discretization(pomdp, prop, resolution=2)
        out["upper"] = high.value
        out["upper_s"] = time.perf_counter() - t2
        queue.put(dict(out))


def storm(model: Momdp, horizon: int | None, limits: list[int], timeout: float) -> dict[str, Any]:
    """Storm's bounds on the DRN export, in a child process ended after ``timeout`` s."""
    drn = to_drn(model, horizon)
    ctx = mp.get_context("spawn")
    queue = ctx.Queue()
    proc = ctx.Process(target=_storm_child, args=(drn, limits, queue))
    t0 = time.perf_counter()
    proc.start()
    last: dict[str, Any] = {"error": "no result"}
    while proc.is_alive() or not queue.empty():
        with contextlib.suppress(queue_module.Empty):  # nothing yet: wait until the timeout
            last = queue.get(timeout=0.5)
        if time.perf_counter() - t0 > timeout:
            break
    if proc.is_alive():
        proc.terminate()  # our own child, by handle
        last["timed_out_s"] = timeout
    proc.join(5)
    last["total_s"] = time.perf_counter() - t0
    return last


def ring_row(width: int, cands: int, horizon: int) -> dict[str, Any]:
    model = ring_model(width, cands)
    roots = model.start_beliefs()
    t0 = time.perf_counter()
    sol = Hsvi(model, horizon=horizon).improve(roots, epsilon=1e-6, max_trials=5000)
    ours_s = time.perf_counter() - t0
    b = sol.bounds(roots)
    pb = solve(model, horizon=horizon, max_beliefs=2000)
    s = storm(model, horizon, [20], timeout=120)
    storm_s = (
        s.get("build_s", 0) + sum(x["seconds"] for x in s.get("lower", [])) + s.get("upper_s", 0)
    )
    return {
        "width": width,
        "xv": model.num_states,
        "xh": model.hidden.size,
        "horizon": horizon,
        "lower": b.lower,
        "upper": b.upper,
        "trials": sol.trials,
        "backups": sol.backups,
        "ours_s": ours_s,
        "pbvi": {"lower": pb.bounds().lower, "upper": pb.bounds().upper, "s": pb.seconds},
        "storm": s,
        "ratio_vs_storm": ours_s / max(1e-9, storm_s),
    }


def _curve(make: Any, roots: list, seconds: float) -> tuple[list, float, Hsvi]:
    """(wall s, lower, upper) after each trial of ``make(seconds, on_trial)``; init s."""
    t0, c0 = time.perf_counter(), time.process_time()
    curve: list[tuple[float, float, float, float]] = []

    def mark(s: Hsvi) -> None:
        # (wall s, lower, upper, CPU s of this process: the box is shared, so wall time
        # measures the other jobs too)
        b = s.bounds(roots)
        curve.append((time.perf_counter() - t0, b.lower, b.upper, time.process_time() - c0))

    sol = make(seconds, mark)
    mark(sol)
    return curve, curve[0][0], sol


def anytime(
    seed: int,
    seconds: float,
    limits: list[int],
    *,
    max_ticks: int = 500,
    with_storm: bool = True,
    baseline_seconds: float | None = None,
    storm_slack: float = 50,
) -> dict[str, Any]:
    """Ours (solve_start) and the plain HSVI baseline on one generated 20x20 world; with
    ``with_storm`` also both unbounded, beside Storm."""
    w = world(seed, rows=20, cols=20, regions=3, max_ticks=max_ticks)
    mind, model = model_of(parse_scenario(w.text))
    roots = model.start_beliefs()

    def ours(horizon: int | None) -> Any:
        return lambda s, mark: solve_start(
            model,
            roots,
            horizon=horizon,
            epsilon=0.01,
            max_backups=10**9,
            seconds=s,
            on_trial=mark,
        )

    def plain(horizon: int | None) -> Any:
        def run(s: float, mark: Any) -> Hsvi:
            sol = Hsvi(model, horizon=horizon)
            mark(sol)
            return sol.improve(roots, epsilon=0.01, seconds=s, on_trial=mark)

        return run

    curve, init_s, sol = _curve(ours(mind.horizon), roots, seconds)
    base, _, _ = _curve(plain(mind.horizon), roots, baseline_seconds or seconds)
    # The same model without a horizon: the question Storm's DRN can hold at this size.
    ucurve = _curve(ours(None), roots, max(limits))[0] if with_storm else []
    reach = next((t for t, lo, up, _ in curve if up - lo <= 0.02), None)
    breach = next((t for t, lo, up, _ in base if up - lo <= 0.02), None)
    reach_cpu = next((c for _, lo, up, c in curve if up - lo <= 0.02), None)
    return {
        "seed": seed,
        "max_ticks": max_ticks,
        "xv": model.num_states,
        "xh": model.hidden.size,
        "horizon": mind.horizon,
        "fp": w.fp,
        "fn": w.fn,
        "slip": w.slip,
        "init_s": init_s,
        "curve": curve,
        "baseline_curve": base,
        "backups": sol.backups,
        "reach_0.02_s": reach,
        "reach_0.02_cpu_s": reach_cpu,
        "baseline_reach_0.02_s": breach,
        "unbounded_curve": ucurve,
        "storm_unbounded": storm(model, None, limits, timeout=sum(limits) + storm_slack)
        if with_storm
        else None,
    }


def at(curve: list[tuple[float, float, float]], t: float) -> str:
    """The gap at wall time ``t`` (the last mark before it)."""
    got = [p[2] - p[1] for p in curve if p[0] <= t]
    return f"{got[-1]:.3f}" if got else "-"


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--quick", action="store_true", help="fewer models, shorter limits")
    parser.add_argument("--seconds", type=float, default=8.0, help="anytime budget per world")
    parser.add_argument("--render", action="store_true", help="only redo the markdown")
    parser.add_argument(
        "--full",
        action="store_true",
        help="the sweep at max_ticks 500, 150 and 80 over seeds 3-12 and 240 s of slack for "
        "Storm (~15 min; the default sweeps seeds 3-7 at 500 and gives Storm 50 s)",
    )
    args = parser.parse_args()
    if args.render:
        render(json.loads((ROOT / "out" / "bench_momdp.json").read_text()))
        return
    rings = [(4, 3, 6)] if args.quick else [(4, 2, 6), (6, 2, 10), (4, 3, 8), (6, 3, 12)]
    seeds = [1] if args.quick else [1, 2]
    seconds = 3.0 if args.quick else args.seconds
    limits = [2] if args.quick else [2, 8]
    rows = []
    for g in rings:
        rows.append(ring_row(*g))
        print(json.dumps(rows[-1])[:300], flush=True)
    worlds = []
    for s in seeds:
        worlds.append(anytime(s, seconds, limits, storm_slack=240 if args.full else 50))
        print(json.dumps({k: v for k, v in worlds[-1].items() if "curve" not in k}), flush=True)
    sweep = []
    ticks = [500, 150, 80] if args.full else [500]
    for mt in ticks:
        for s in range(3, 5 if args.quick else 13 if args.full else 8):
            # A wall budget of 10 s (the box is shared); counted below by CPU seconds.
            sweep.append(
                anytime(s, 10.0, limits, max_ticks=mt, with_storm=False, baseline_seconds=2.0)
            )
            print(json.dumps({k: v for k, v in sweep[-1].items() if "curve" not in k}), flush=True)
    load = Path("/proc/loadavg").read_text().split()[:3] if Path("/proc/loadavg").exists() else []
    out = {
        "machine": platform.platform(),
        "load": load,
        "rings": rows,
        "worlds": worlds,
        "sweep": sweep,
        "limits": limits,
        "full": args.full,
    }
    (ROOT / "out").mkdir(exist_ok=True)
    (ROOT / "out" / "bench_momdp.json").write_text(json.dumps(out, indent=2))
    render(out)


def render(out: dict[str, Any]) -> None:
    """benchmarks/results/bench_momdp.md from the JSON (``--render`` redoes it alone)."""
    rows, worlds = out["rings"], out["worlds"]
    md = [
        "# bench_momdp: HSVI bounds, anytime curve, beside PBVI and Storm's belief exploration",
        "",
        f"`.venv/bin/python -m benchmarks.bench_momdp{' --full' if out.get('full') else ''}` on "
        f"{out['machine']} (the shared 2-core",
        "box; wall clock under load from other jobs, so times are noisy; load average at the",
        f"end: {' '.join(out.get('load', [])) or '-'}).",
        "",
        "## Small models, finite horizons: converged values",
        "",
        "Ring corridor of `width` columns, task `F (exit & F base)`, exit on one of |x_h|",
        "candidates, slip 0.1, fp 0.1, fn 0.2, range 2. Ours: HSVI to a gap of 1e-6. PBVI: the",
        "old breadth-first solver with 2000 beliefs. Storm: unfolding (20 s cap) and resolution-2",
        "discretisation of the DRN with a step counter. Storm s: its child process, start-up",
        "included; ratio = our time / Storm's own build + unfold + discretise time.",
        "",
        "| width | \\|x_v\\| | \\|x_h\\| | H | HSVI lower | HSVI upper | backups | ours s | "
        "PBVI lower | PBVI upper | PBVI s | Storm lower | Storm upper | Storm s | ratio |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        s = r["storm"]
        low = s.get("lower", [{}])[-1].get("value", float("nan"))
        st = s.get("total_s", float("nan"))
        md.append(
            f"| {r['width']} | {r['xv']} | {r['xh']} | {r['horizon']} | {r['lower']:.6f} | "
            f"{r['upper']:.6f} | {r['backups']} | {r['ours_s']:.2f} | {r['pbvi']['lower']:.6f} | "
            f"{r['pbvi']['upper']:.6f} | {r['pbvi']['s']:.2f} | {low:.6f} | "
            f"{s.get('upper', float('nan')):.6f} | {st:.2f} | {r['ratio_vs_storm']:.2f} |"
        )
    md += [
        "",
        "## Generated 20x20 worlds, 27 placements, max_ticks 500: anytime curve",
        "",
        "worldgen maps (benchmarks/momdp_worlds.py), regions exit, base, hazard with three",
        "candidates each, task `!hazard U (exit & (!hazard U base))`, random priors, fp, fn,",
        "slip. Horizon 499 moves (the run's). Gap = upper - lower at the start beliefs after",
        "the given wall time (model built; the solver's set-up included); `to 0.02`: first time",
        "the gap was at most 0.02 (- = not within the budget). Ours: `hsvi.solve_start` (the",
        "robot's first solve: seeded plans, then HSVI). Baseline: plain HSVI from a zero lower",
        "bound (the solver before the plans), same process.",
        "",
        "| seed | \\|x_v\\| | \\|x_h\\| | first mark s | "
        + " | ".join(f"gap @{m:g}s" for m in MARKS)
        + " | to 0.02 wall s | to 0.02 CPU s | final lower | final upper | baseline gap @2s | "
        "baseline to 0.02 |",
        "|---|---|---|---|" + "---|" * len(MARKS) + "---|---|---|---|---|---|",
    ]
    for w in worlds:
        c = w["curve"]
        reach, breach = w["reach_0.02_s"], w.get("baseline_reach_0.02_s")
        cpu = w.get("reach_0.02_cpu_s")
        md.append(
            f"| {w['seed']} | {w['xv']} | {w['xh']} | {w['init_s']:.2f} | "
            + " | ".join(at(c, m) for m in MARKS)
            + f" | {'-' if reach is None else f'{reach:.2f}'} | "
            f"{'-' if cpu is None else f'{cpu:.2f}'} | "
            f"{c[-1][1]:.4f} | "
            f"{c[-1][2]:.4f} | {at(w.get('baseline_curve', []), 2.0)} | "
            f"{'-' if breach is None else f'{breach:.1f}'} |"
        )
    sweep = out.get("sweep", [])
    if sweep:
        md += [
            "",
            "More generated 20x20 worlds (seeds 3-12, 27 placements) by max_ticks; ours gets 10 s",
            "of wall time, counted in CPU seconds of this process (the box is shared), the",
            "baseline 2 s of wall time. Final = at the end of ours.",
            "",
            "| max_ticks | worlds | gap <= 0.02 within 2 CPU s | median CPU s to 0.02 | "
            "max CPU s to 0.02 | worst final gap | baseline: gap <= 0.02 within 2 s |",
            "|---|---|---|---|---|---|---|",
        ]
        for mt in sorted({w["max_ticks"] for w in sweep}, reverse=True):
            ws = [w for w in sweep if w["max_ticks"] == mt]
            ok = [w["reach_0.02_cpu_s"] for w in ws if w["reach_0.02_cpu_s"] is not None]
            bok = [w for w in ws if w["baseline_reach_0.02_s"] is not None]
            worst = max(w["curve"][-1][2] - w["curve"][-1][1] for w in ws)
            md.append(
                f"| {mt} | {len(ws)} | {sum(c <= 2.0 for c in ok)} | "
                f"{np.median(ok) if ok else float('nan'):.2f} | "
                f"{max(ok) if ok else float('nan'):.2f} | {worst:.3f} | {len(bok)} |"
            )
        md.append("")
        md.append(
            "Per world (seed, max_ticks: final lower / upper at 2 s): "
            + "; ".join(
                f"{w['seed']}, {w['max_ticks']}: {w['curve'][-1][1]:.3f} / {w['curve'][-1][2]:.3f}"
                for w in sweep
            )
        )
    md += [
        "",
        "Same models without a horizon (P eventually), ours against Storm with equal limits:",
        "",
        "| seed | Storm states | limit s | Storm lower | Storm upper (res. 2) | ours lower | "
        "ours upper |",
        "|---|---|---|---|---|---|---|",
    ]
    for w in worlds:
        s = w["storm_unbounded"]
        storm_low = {e["limit_s"]: e["value"] for e in s.get("lower", [])}
        upper = s.get("upper")
        for lim in out.get("limits", sorted(storm_low) or [2]):
            got = [(p[1], p[2]) for p in w["unbounded_curve"] if p[0] <= lim]
            lo, up = got[-1] if got else (float("nan"), float("nan"))
            sl = storm_low.get(lim)
            none = f"none in {s['timed_out_s']} s" if "timed_out_s" in s else "-"
            md.append(
                f"| {w['seed']} | {s.get('states', '-')} | {lim} | "
                f"{none if sl is None else f'{sl:.4f}'} | "
                f"{none if upper is None else f'{upper:.4f}'} | {lo:.4f} | {up:.4f} |"
            )
    md += [
        "",
        f"Storm's child process gets the sum of the limits plus {240 if out.get('full') else 50} s,"
        " DRN export,",
        "build and start-up included; its unfolding time limit is not a bound on its wall time",
        "(in an",
        "earlier run on world 1, 20415 DRN states, the 2 s unfolding returned 0.6014 after 25 s",
        "and the discretisation nothing within 60 s). Our unbounded bounds at the same limits",
        "are P(eventually) >= the horizon-499 value.",
    ]
    (ROOT / "results" / "bench_momdp.md").write_text("\n".join(md) + "\n")
    print("\n".join(md))


if __name__ == "__main__":
    main()
