"""U<=t on grid CTMDPs: uniformisation method vs the seed's discretisation vs Storm (stormpy).

Run: .venv/bin/python -m benchmarks.bench_ctmdp [--full] [--storm-cap SECONDS]
Default: the 10x10 grid at t = 2 and 10, the 20x20 grid at t = 10 (about 2 minutes);
--full adds the 100x100 (10k states) and 316x316 (100k states) grids at t = 60 (Storm is run
up to 10k states). Values are bounded at the initial state, as `tlswarm csl` does.
Storm runs in a child process, killed at the cap and recorded as a timeout, at its default
precision (1e-6 relative; stormpy 2.0 does not expose the time-bounded precision), so one
Storm measurement serves both epsilon rows. Times are the best of 5 runs on both sides
(3 where a run takes over 2 s, one over 10 s).
Writes benchmarks/out/bench_ctmdp.json and benchmarks/results/bench_ctmdp.md.
"""

from __future__ import annotations

import argparse
import json
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from tlswarm.agents.ctmdp import dice
from tlswarm.agents.ctmdp.bounded import discretisation_steps, until_bounded
from tlswarm.agents.ctmdp.model import CTMDP, markov_automaton_drn

ROOT = Path(__file__).resolve().parents[1]
MOVES = {"N": (-1, 0), "S": (1, 0), "E": (0, 1), "W": (0, -1)}


def grid_ctmdp(side: int, rng: np.random.Generator, *, avoid: float = 0.1) -> CTMDP:
    """side x side cells, exit rate E(s) ~ U[2, 6], moves N/S/E/W succeed with 0.8 (else one of
    the three other directions); walls bounce back. 10% cells to avoid; goal at the far corner."""
    n = side * side
    r, c = np.divmod(np.arange(n), side)
    e = rng.uniform(2.0, 6.0, n)
    names = tuple(sorted(MOVES))
    target = {
        a: np.clip(r + dr, 0, side - 1) * side + np.clip(c + dc, 0, side - 1)
        for a, (dr, dc) in MOVES.items()
    }
    rows, cols, vals = [], [], []
    for j, a in enumerate(names):
        pair = np.arange(n) * len(names) + j
        for b in names:
            p = 0.8 if a == b else 0.2 / 3
            rows.append(pair)
            cols.append(target[b])
            vals.append(e * p)
    rates = sp.csr_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
        shape=(len(names) * n, n),
    )
    bad = rng.random(n) < avoid
    bad[[0, n - 1]] = False
    goal = np.zeros(n, dtype=bool)
    goal[n - 1] = True
    return CTMDP(
        n_states=n,
        initial=0,
        labels={"goal": goal, "avoid": bad, "safe": ~bad},
        actions=names,
        pair_state=np.repeat(np.arange(n), len(names)),
        pair_action=np.tile(np.arange(len(names)), n),
        rates=rates,
    )


def locally_uniform(model: CTMDP) -> CTMDP:
    """Self-loops raise every action of a state to the state's largest exit rate.

    The generators Q_a are unchanged, so our (Miller's) optimum is too, and Storm's *late*
    Markov-automaton encoding, which needs local uniformity, then applies (local
    uniformisation preserves late optima: Neuhäußer, Stoelinga and Katoen 2009). DICE's exit
    rates differ between actions (doors, drift), so this is how Storm gets DICE."""
    top = np.zeros(model.n_states)
    np.maximum.at(top, model.pair_state, model.exit_rates)
    extra = top[model.pair_state] - model.exit_rates
    loops = sp.csr_matrix(
        (extra, (np.arange(model.n_pairs), model.pair_state)), shape=model.rates.shape
    )
    return CTMDP(
        n_states=model.n_states,
        initial=model.initial,
        labels=model.labels,
        actions=model.actions,
        pair_state=model.pair_state,
        pair_action=model.pair_action,
        rates=sp.csr_matrix(model.rates + loops),
    )


def dice_case(doors: tuple[str, ...]) -> CTMDP:
    """DICE with Spec 3.1's until: safe = S or R regions, goal = DA or DB."""
    m = dice.build_dice(doors)
    labels = dict(m.labels)
    labels["safe"] = m.label("S") | m.label("R")
    labels["goal"] = m.label("DA") | m.label("DB")
    return locally_uniform(
        CTMDP(
            n_states=m.n_states,
            initial=m.initial,
            labels=labels,
            actions=m.actions,
            pair_state=m.pair_state,
            pair_action=m.pair_action,
            rates=m.rates,
        )
    )


STORM_CHILD = """
import sys, time, json, stormpy
path, t = sys.argv[1], sys.argv[2]
ma = stormpy.build_model_from_drn(path)
def once():
    t0 = time.perf_counter()
    prop = stormpy.parse_properties('Pmax=? ["safe" U<=' + t + ' "goal"]')[0]
    res = stormpy.model_checking(ma, prop, only_initial_states=True)
    return time.perf_counter() - t0, res.get_value(ma.initial_states[0])
best, value = once()
# the best of 5 runs under 2 s, of 3 under 10 s, else one - as for ours
for _ in range(4 if best < 2.0 else 2 if best < 10.0 else 0):
    best = min(best, once()[0])
print(json.dumps({"seconds": best, "value": value}))
"""


def storm(model: CTMDP, t: float, cap: float) -> dict:
    """Storm's Pmax in a child process; its own clock excludes parsing the DRN file."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "grid.drn"
        path.write_text(markov_automaton_drn(model, {k: model.label(k) for k in ("goal", "safe")}))
        try:
            out = subprocess.run(
                [sys.executable, "-c", STORM_CHILD, str(path), repr(t)],
                capture_output=True,
                text=True,
                timeout=cap,
            )
        except subprocess.TimeoutExpired:
            return {"seconds": None, "value": None, "status": f"timeout (>{cap:g} s)"}
    if out.returncode != 0:
        return {"seconds": None, "value": None, "status": "error: " + out.stderr[-200:]}
    data = json.loads(out.stdout.strip().splitlines()[-1])
    data["status"] = "ok"
    return data


def ours(model: CTMDP, t: float, eps: float, method: str) -> dict:
    """The best of 5 runs under 2 s, of 3 under 10 s, else one (Storm's alike): the box is
    shared and its speed varies by up to 1.7x from one second to the next."""
    best = _ours_once(model, t, eps, method)
    runs = 1
    while runs < (5 if best["seconds"] < 2.0 else 3 if best["seconds"] < 10.0 else 1):
        row = _ours_once(model, t, eps, method)
        if row["seconds"] < best["seconds"]:
            best = row
        runs += 1
    return best


def _ours_once(model: CTMDP, t: float, eps: float, method: str) -> dict:
    t0 = time.perf_counter()
    r = until_bounded(
        model,
        model.label("safe"),
        model.label("goal"),
        t,
        epsilon=eps,
        maximise=True,
        method=method,
        # what `tlswarm csl` does for a query: epsilon at the initial state (the seed's
        # discretisation bounds every state anyway)
        focus=model.initial,
    )
    return {
        "seconds": time.perf_counter() - t0,
        "value": float(r.values[model.initial]),
        "error_bound": r.error_bound,
        "steps": r.steps,
        "pieces": len(r.breakpoints) - 1,
        "status": "ok",
    }


def discretise(model: CTMDP, t: float, eps: float, max_steps: int) -> dict:
    k = discretisation_steps(model, t, eps)
    if k <= max_steps:
        return ours(model, t, eps, "discretise")
    # Estimate from a short probe at the same step length: the per-step cost is constant.
    probe_eps = (model.max_exit_rate * t) ** 2 / (2 * 2000)
    p = _ours_once(model, t, probe_eps, "discretise")
    est = p["seconds"] / p["steps"] * k
    return {
        "seconds": None,
        "value": None,
        "steps": k,
        "status": f"skipped: k = {k:.3g} (~{est:.3g} s)",
    }


def fmt(x: float | None, digits: int = 3) -> str:
    return "-" if x is None else f"{x:.{digits}g}"


def write_outputs(rows: list[dict], cap: float) -> None:
    out = ROOT / "benchmarks" / "out"
    out.mkdir(parents=True, exist_ok=True)
    meta = {"machine": platform.node(), "python": sys.version.split()[0], "cases": rows}
    (out / "bench_ctmdp.json").write_text(json.dumps(meta, indent=1))
    lines = [
        "# U<=t on grid CTMDPs: uniformisation vs the seed's discretisation vs Storm",
        "",
        "`Pmax=? [safe U<=t goal]` on side x side grids (exit rates U[2,6] per cell, 4 moves "
        "succeeding with 0.8, 10% cells to avoid, goal in the far corner). `unif` = our "
        "uniformisation method with proven bound; `discretise` = the seed's eq. 3.4-3.5; Storm "
        "= stormpy 2.0 on the Markov-automaton encoding (its default precision, one child "
        "process per model, cut at the cap). Every time is the best of 5 runs (3 where a run "
        "takes over 2 s, one over 10 s), ours and Storm's alike: the shared box's speed "
        "varies by up to 1.7x between seconds. Ratios: Storm seconds / unif seconds, "
        "discretise / unif.",
        "",
        "DICE: Spec 3.1's until (`(S | R) U<=3 (DA | DB)`, minutes) on the reduced (432 states) "
        "and full (6912 states) models, made locally uniform by self-loops for Storm's late "
        "encoding (the generators, hence our values, are unchanged).",
        "",
        "| model | states | t | epsilon | unif s | unif value | bound | discretise s | Storm s | "
        "Storm value | Storm / unif | discretise / unif |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        u, d, s = r["unif"], r["discretise"], r["storm"]
        ds = fmt(d["seconds"]) if d["seconds"] is not None else d["status"]
        ss = fmt(s.get("seconds")) if s.get("seconds") is not None else s["status"]
        ratio = (
            f"{s['seconds'] / u['seconds']:.1f}x"
            if s.get("seconds")
            else (f">{cap / u['seconds']:.1f}x" if "timeout" in s["status"] else "-")
        )
        dr = f"{d['seconds'] / u['seconds']:.1f}x" if d["seconds"] else "-"
        lines.append(
            f"| {r['model']} | {r['states']} | {r['t']:g} | {r['epsilon']:g} | "
            f"{fmt(u['seconds'])} | {u['value']:.7f} | {u['error_bound']:.2g} | {ds} | {ss} | "
            f"{fmt(s.get('value'), 7)} | {ratio} | {dr} |"
        )
    lines += ["", f"Machine: {platform.node()} (the shared 2-core box), Python {meta['python']}."]
    res = ROOT / "benchmarks" / "results"
    res.mkdir(parents=True, exist_ok=True)
    (res / "bench_ctmdp.md").write_text("\n".join(lines) + "\n")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--full", action="store_true", help="add the 100x100 and 316x316 grids at t = 60"
    )
    ap.add_argument("--storm-cap", type=float, default=60.0, help="seconds before Storm is cut")
    ap.add_argument("--max-steps", type=int, default=300_000, help="discretisation step cap")
    args = ap.parse_args(argv)
    cases = [(10, 2.0), (10, 10.0), (20, 10.0)] + ([(100, 60.0), (316, 60.0)] if args.full else [])
    models = [
        (f"grid {side}x{side}", t, lambda side=side: grid_ctmdp(side, np.random.default_rng(side)))
        for side, t in cases
    ]
    models += [
        ("DICE reduced", 3.0, lambda: dice_case(dice.REDUCED_DOORS)),
        ("DICE full", 3.0, lambda: dice_case(dice.DOOR_NAMES)),
    ]
    rows = []
    for name, t, build in models:
        model = build()
        small = model.n_states <= 10_000
        st = storm(model, t, args.storm_cap) if small else {"status": "not run"}
        for eps in (1e-3, 1e-6):
            u = ours(model, t, eps, "unif")
            d = discretise(model, t, eps, args.max_steps)
            row = {
                "model": name,
                "states": model.n_states,
                "t": t,
                "epsilon": eps,
                "unif": u,
                "discretise": d,
                "storm": st,
            }
            if st.get("value") is not None:
                row["agree_storm"] = abs(u["value"] - st["value"]) <= eps + 1e-6
            rows.append(row)
            print(json.dumps(row), flush=True)
            write_outputs(rows, args.storm_cap)  # after every row: a cut run keeps its table
    return 0


if __name__ == "__main__":
    sys.exit(main())
