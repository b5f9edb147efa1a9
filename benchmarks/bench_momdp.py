"""MOMDP benchmark: HSVI bounds and their anytime curve, beside PBVI and Storm's belief exploration.

Run: .venv/bin/python -m benchmarks.bench_momdp [--quick] [--seconds S]. Writes
benchmarks/out/bench_momdp.json and benchmarks/results/bench_momdp.md.

Part 1, small ring corridors with finite horizons: our HSVI to convergence and the old
breadth-first PBVI (``momdp.solve``), beside Storm (stormpy's POMDP belief unfolding for the
lower bound, discretisation for the upper) on the same model exported as DRN with the step
counter in the state; time ratios are ours / Storm's, in the same process.

Part 2, issue 16 part 2's worlds: generated 20x20 buildings with three uncertain regions of
three candidates (27 placements) at max_ticks 500 and 80, and issue 16's own 11x9 world
(max_ticks 400): the anytime curve of ``solve_start`` (gap against wall and CPU time) beside
plain HSVI, and Storm's POMDP belief exploration (unfolding for a lower bound, discretisation
for an upper one; 30 s limit) on the same model's DRN export: unbounded (the 20x20 DRN with a
step counter has millions of states) and, on issue 16's world, with the run's horizon too.
Part 3, more generated worlds by max_ticks (where the target holds). Storm runs in a child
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

from benchmarks.bench_momdp_validate import ISSUE16, model_of
from benchmarks.momdp_worlds import world
from tlswarm.agents.logic.translate import to_dfa
from tlswarm.agents.momdp.hsvi import Bounded, Hsvi, solve_start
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
    import stormpy.environments
    import stormpy.io
    import stormpy.pomdp

    # Storm's default (sound) MDP method, optimistic value iteration, stalls on these models
    # (self-loops of blocked moves: "did not terminate after 20 refinements", no result in
    # 150 s on issue 16's 300-state DRN); interval iteration is sound too and finishes.
    env = stormpy.environments.Environment()
    env.solver().min_max().method = stormpy.environments.MinMaxMethod.INTERVAL_ITERATION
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

        def unfold(limit: int) -> None:
            t1 = time.perf_counter()
            low = stormpy.pomdp.verify_with_belief_unfolding(
                pomdp, prop, max_exploration_time=limit, environment=env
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

        # The first (shortest) limit, then the upper bound, then the longer limits: on the
        # 20x20 DRN a 30 s unfolding did not return within 90 s, a 5 s one within 12 s.
        unfold(limits[0])
        t2 = time.perf_counter()
        high = stormpy.pomdp.verify_with_belief_discretization(
            pomdp, prop, resolution=2, environment=env
        )
        out["upper"] = high.value
        out["upper_s"] = time.perf_counter() - t2
        queue.put(dict(out))
        for limit in limits[1:]:
            unfold(limit)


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
    """(wall s, lower, upper, CPU s) after each trial of ``make(seconds, on_trial)``; init s."""
    t0, c0 = time.perf_counter(), time.process_time()
    curve: list[tuple[float, float, float, float]] = []

    def mark(s: Bounded) -> None:
        # (wall s, lower, upper, CPU s of this process: the box is shared, so wall time
        # measures the other jobs too)
        b = s.bounds(roots)
        curve.append((time.perf_counter() - t0, b.lower, b.upper, time.process_time() - c0))

    sol = make(seconds, mark)
    mark(sol)
    return curve, curve[0][0], sol


def generated(seed: int, max_ticks: int) -> tuple[str, str]:
    """(name, scenario text) of generated 20x20 world ``seed`` with 27 placements."""
    return f"gen{seed}", world(seed, rows=20, cols=20, regions=3, max_ticks=max_ticks).text


def anytime(
    name: str,
    text: str,
    seconds: float,
    limits: list[int],
    *,
    with_storm: bool = True,
    baseline_seconds: float | None = None,
    storm_slack: float = 60,
    storm_finite: bool = False,
) -> dict[str, Any]:
    """Ours (solve_start) and the plain HSVI baseline on one world; with ``with_storm`` also
    both unbounded beside Storm (and with ``storm_finite`` Storm on the run's horizon too:
    the DRN with a step counter, exported only where it is small enough)."""
    scenario = parse_scenario(text)
    mind, model = model_of(scenario)
    roots = model.start_beliefs()
    rows, cols = model.free.shape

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
    timeout = sum(limits) + storm_slack
    return {
        "name": name,
        "size": f"{rows}x{cols}",
        "max_ticks": scenario.max_ticks,
        "xv": model.num_states,
        "xh": model.hidden.size,
        "horizon": mind.horizon,
        "init_s": init_s,
        "curve": curve,
        "baseline_curve": base,
        "backups": sol.backups,
        "reach_0.02_s": reach,
        "reach_0.02_cpu_s": reach_cpu,
        "baseline_reach_0.02_s": breach,
        "unbounded_curve": ucurve,
        "storm_unbounded": storm(model, None, limits, timeout=timeout) if with_storm else None,
        "storm_finite": storm(model, mind.horizon, limits, timeout=timeout)
        if with_storm and storm_finite
        else None,
    }


def at(curve: list[tuple[float, float, float, float]], t: float, cpu: bool = False) -> str:
    """The gap at wall (or CPU) time ``t``: the last mark at or before it."""
    col = 3 if cpu else 0
    got = [p[2] - p[1] for p in curve if p[col] <= t]
    return f"{got[-1]:.3f}" if got else "-"


def _fmt(x: float | None, digits: int = 2) -> str:
    return "-" if x is None else f"{x:.{digits}f}"


def thin(curve: list[Any], most: int = 12) -> list[Any]:
    """At most ``most`` marks of a curve: the first, the last, and where the gap changed."""
    keep = [
        p for n, p in enumerate(curve) if n == 0 or p[2] - p[1] != curve[n - 1][2] - curve[n - 1][1]
    ]
    if curve and keep[-1][3] != curve[-1][3]:
        keep.append(curve[-1])
    if len(keep) <= most:
        return keep
    step = (len(keep) - 1) / (most - 1)
    return [keep[round(n * step)] for n in range(most)]


def storm_says(s: dict[str, Any] | None) -> str:
    """Storm's lower (unfolding) and upper (discretisation) bound, or what stopped it."""
    if s is None:
        return "not run"
    states = s.get("states")
    low = [e for e in s.get("lower", []) if e.get("value") is not None]
    parts = []
    for e in low:
        done = "complete" if e.get("complete") else f"limit {e['limit_s']} s"
        parts.append(f"lower {e['value']:.4f} ({done}, {e['seconds']:.0f} s)")
    if s.get("upper") is not None:
        parts.append(f"upper {s['upper']:.4f} ({s.get('upper_s', 0):.0f} s)")
    if "timed_out_s" in s:
        parts.append(f"{'nothing more' if parts else 'nothing'} within {s['timed_out_s']:.0f} s")
    if "skipped" in s:
        parts.append(str(s["skipped"]))
    head = f"{states} states: " if states else ""
    return head + ("; ".join(parts) or str(s.get("error", "-")))


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--quick", action="store_true", help="fewer models, shorter limits")
    parser.add_argument("--seconds", type=float, default=8.0, help="anytime budget per world")
    parser.add_argument("--render", action="store_true", help="only redo the markdown")
    parser.add_argument(
        "--full",
        action="store_true",
        help="the sweep at max_ticks 500, 300, 200, 150, 120, 100 and 80 over seeds 3-12 "
        "(~15 min; the default sweeps seeds 3-6 at 500, 150 and 80)",
    )
    args = parser.parse_args()
    if args.render:
        render(json.loads((ROOT / "out" / "bench_momdp.json").read_text()))
        return
    rings = [(4, 3, 6)] if args.quick else [(4, 2, 6), (4, 3, 8)]
    seconds = 3.0 if args.quick else args.seconds
    # Storm's exploration limit; its child process gets this plus 60 s (DRN parse and build,
    # and the limit does not bound its wall time).
    limits = [5] if args.quick else [5, 30]
    rows = []
    for g in rings:
        rows.append(ring_row(*g))
        print(json.dumps(rows[-1])[:300], flush=True)
    worlds = []
    # (name, text, Storm?): gen1 at max_ticks 80 is gen1's map (the unbounded DRN is the
    # same, so Storm runs once); gen2 with --full.
    cases = [(*generated(1, 500), True), (*generated(1, 80), False), ("issue16", ISSUE16, True)]
    if args.quick:
        del cases[1]
    if args.full:
        cases.insert(1, (*generated(2, 500), True))
    for name, text, with_storm in cases:
        worlds.append(
            anytime(
                name,
                text,
                seconds,
                limits,
                with_storm=with_storm,
                baseline_seconds=2.0,
                storm_finite=name == "issue16",
            )
        )
        print(json.dumps({k: v for k, v in worlds[-1].items() if "curve" not in k}), flush=True)
    sweep = []
    ticks = [500, 300, 200, 150, 120, 100, 80] if args.full else [500, 150, 80]
    for mt in ticks:
        for s in range(3, 5 if args.quick else 13 if args.full else 7):
            # A wall budget of 4 s (the box is shared); counted below by CPU seconds.
            name, text = generated(s, mt)
            sweep.append(anytime(name, text, 4.0, limits, with_storm=False, baseline_seconds=0.5))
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
        "quick": args.quick,
    }
    (ROOT / "out").mkdir(exist_ok=True)
    (ROOT / "out" / "bench_momdp.json").write_text(json.dumps(out, indent=2))
    render(out)


def render(out: dict[str, Any]) -> None:
    """benchmarks/results/bench_momdp.md from the JSON (``--render`` redoes it alone)."""
    rows, worlds = out["rings"], out["worlds"]
    flag = " --full" if out.get("full") else " --quick" if out.get("quick") else ""
    md = [
        "# bench_momdp: HSVI bounds, anytime curve, beside PBVI and Storm's belief exploration",
        "",
        f"`.venv/bin/python -m benchmarks.bench_momdp{flag}` on {out['machine']} (the shared",
        "2-core box: wall clock includes other jobs' load, so CPU seconds of this process are",
        f"given beside it; load average at the end: {' '.join(out.get('load', [])) or '-'}).",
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
    lims = out.get("limits", [30])
    lim = lims[-1]
    said = " and ".join(str(x) for x in lims)
    md += [
        "",
        "## Issue 16 part 2's worlds: start-of-run gap, anytime",
        "",
        "gen1, gen2: worldgen 20x20 buildings (benchmarks/momdp_worlds.py), regions exit, base,",
        "hazard with three candidates each (27 placements), task `!hazard U (exit & (!hazard U",
        "base))`, random priors, fp, fn, slip; issue16: the issue's 11x9 world (3 placements).",
        "Horizon = the run's (max_ticks - 1 moves). Gap = upper - lower of the start beliefs",
        "(after the tick-0 reading, weighted), from the model built (solver set-up included).",
        "Ours: `hsvi.solve_start` (the robot's first solve) with epsilon 0.01; the target is a",
        "gap <= 0.02 within 2 s. Baseline: plain HSVI from a zero lower bound (2 s, same",
        f"process). Storm: stormpy's belief unfolding (limits {said} s) and resolution-2",
        "discretisation on the same model's DRN export (`model.to_drn`), unbounded (P",
        "eventually: ours then reaches the same question in the next table); on issue16 also",
        "with the run's horizon (a step counter in the state). The 20x20 DRN with a step counter",
        "has millions of states (not exported).",
        "",
        "| world | size | \\|x_h\\| | max_ticks | \\|x_v\\| | gap @2 s wall | gap @2 CPU s | "
        "to 0.02 wall s | to 0.02 CPU s | final lower | final upper | baseline gap @2 s | "
        "Storm, run horizon |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for w in worlds:
        c = w["curve"]
        md.append(
            f"| {w['name']} | {w['size']} | {w['xh']} | {w['max_ticks']} | {w['xv']} | "
            f"{at(c, 2.0)} | {at(c, 2.0, cpu=True)} | {_fmt(w['reach_0.02_s'])} | "
            f"{_fmt(w['reach_0.02_cpu_s'])} | {c[-1][1]:.4f} | {c[-1][2]:.4f} | "
            f"{at(w.get('baseline_curve', []), 2.0)} | "
            f"{storm_says(w.get('storm_finite')) if w.get('storm_finite') else 'not exported'} |"
        )
    md += ["", "Anytime curves (ours; marks where the gap changed, at most 12):", ""]
    for w in worlds:
        md.append(
            f"* {w['name']} (max_ticks {w['max_ticks']}): "
            + ", ".join(
                f"{cpu:.2f} CPU s / {t:.2f} s: [{lo:.4f}, {up:.4f}]"
                for t, lo, up, cpu in thin(w["curve"])
            )
        )
    md += [
        "",
        f"Same models without a horizon (P eventually), ours (at {lim} s) against Storm "
        f"(limits {said} s; its child process gets their sum plus 60 s):",
        "",
        "| world | ours lower @limit | ours upper @limit | ours to 0.02 CPU s | Storm |",
        "|---|---|---|---|---|",
    ]
    for w in worlds:
        if w["storm_unbounded"] is None:
            continue  # the same map (and unbounded model) as a world above
        u = w["unbounded_curve"]
        got = [(p[1], p[2]) for p in u if p[0] <= lim] or [(float("nan"), float("nan"))]
        reach = next((p[3] for p in u if p[2] - p[1] <= 0.02), None)
        md.append(
            f"| {w['name']} | {got[-1][0]:.4f} | {got[-1][1]:.4f} | {_fmt(reach)} | "
            f"{storm_says(w['storm_unbounded'])} |"
        )
    sweep = out.get("sweep", [])
    if sweep:
        seeds = sorted({w["name"] for w in sweep}, key=lambda n: int(n[3:]))
        md += [
            "",
            "## More generated 20x20 worlds by max_ticks",
            "",
            f"{len(seeds)} worldgen worlds ({', '.join(seeds)}; 27 placements) per max_ticks;",
            "ours gets 4 s of wall time, counted in CPU seconds of this process.",
            "",
            "| max_ticks | worlds | gap <= 0.02 within 2 CPU s | median CPU s to 0.02 | "
            "max CPU s to 0.02 | median wall s to 0.02 | worst gap @2 CPU s | worst final gap |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for mt in sorted({w["max_ticks"] for w in sweep}, reverse=True):
            ws = [w for w in sweep if w["max_ticks"] == mt]
            ok = [w["reach_0.02_cpu_s"] for w in ws if w["reach_0.02_cpu_s"] is not None]
            okw = [w["reach_0.02_s"] for w in ws if w["reach_0.02_s"] is not None]
            worst = max(w["curve"][-1][2] - w["curve"][-1][1] for w in ws)
            worst2 = max(float(at(w["curve"], 2.0, cpu=True)) for w in ws)
            md.append(
                f"| {mt} | {len(ws)} | {sum(c <= 2.0 for c in ok)} | "
                f"{_fmt(float(np.median(ok)) if ok else None)} | {_fmt(max(ok) if ok else None)} | "
                f"{_fmt(float(np.median(okw)) if okw else None)} | {worst2:.3f} | {worst:.3f} |"
            )
        md.append("")
        md.append(
            "Per world (name, max_ticks: lower / upper at the end): "
            + "; ".join(
                f"{w['name']}, {w['max_ticks']}: {w['curve'][-1][1]:.3f} / {w['curve'][-1][2]:.3f}"
                for w in sweep
            )
        )
    (ROOT / "results" / "bench_momdp.md").write_text("\n".join(md) + "\n")
    print("\n".join(md))


if __name__ == "__main__":
    main()
