"""QVBS CTMDPs (converted Markov automata, CTMCs): tlswarm csl, Storm and a scipy ODE solve."""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from tlswarm.agents.ctmdp.model import CTMDP
from tlswarm.agents.ctmdp.synthesis import synthesize

HERE = Path(__file__).resolve().parent
MODELS = HERE / "ctmdp_models"
OUT_JSON = HERE / "out" / "bench_ctmdp_lit.json"
OUT_MD = HERE / "results" / "bench_ctmdp_lit.md"
EPS = 1e-6

# Storm in a child process: its import and the DRN parse are timed apart from the check.
STORM_CHILD = r"""
import json, sys, time
t0 = time.perf_counter()
import stormpy
t1 = time.perf_counter()
model = stormpy.build_model_from_drn(sys.argv[1])
t2 = time.perf_counter()
prop = stormpy.parse_properties(sys.argv[2])[0]
walls, cpus = [], []
for _ in range(int(sys.argv[3])):
    s, c = time.perf_counter(), time.process_time()
    res = stormpy.model_checking(model, prop, only_initial_states=True)
    walls.append(time.perf_counter() - s)
    cpus.append(time.process_time() - c)
value = res.get_value(model.initial_states[0])
print(json.dumps({"value": value, "check_s": min(walls), "check_cpu_s": min(cpus),
                  "extra_s": sum(walls[1:]), "extra_cpu_s": sum(cpus[1:]),
                  "import_s": t1 - t0, "parse_s": t2 - t1}))
"""


def miller_rhs(model: CTMDP, goal: np.ndarray, safe: np.ndarray, maximise: bool):
    """Miller's equation dv/dr = opt_a (R_a v - E_a v(s)) on safe non-goal states, written
    from the model's arrays alone (not from tlswarm's solvers): the independent oracle."""
    rates = model.rates.tocsr()
    exit_ = model.exit_rates
    src = model.pair_state
    starts = model.pair_ptr[:-1]
    und = safe & ~goal
    reduce = np.maximum.reduceat if maximise else np.minimum.reduceat

    def rhs(_r: float, x: np.ndarray) -> np.ndarray:
        v = np.where(goal, 1.0, np.where(und, x, 0.0))
        g = rates @ v - exit_ * v[src]
        d = reduce(g, starts)
        return np.where(und, d, 0.0)

    return rhs


def ode(model: CTMDP, goal, safe, t: float, maximise: bool, rtol: float, atol: float) -> dict:
    from scipy.integrate import solve_ivp

    rhs = miller_rhs(model, goal, safe, maximise)
    x0 = goal.astype(np.float64)
    start, c = time.perf_counter(), time.process_time()
    sol = solve_ivp(rhs, (0.0, t), x0, method="DOP853", rtol=rtol, atol=atol)
    secs = time.perf_counter() - start
    cpu = time.process_time() - c
    return {
        "value": float(sol.y[model.initial, -1]),
        "s": secs,
        "cpu_s": cpu,
        "nfev": int(sol.nfev),
    }


def cli_run(model_path: Path, formula: str, repeats: int) -> dict:
    """Whole-process `tlswarm csl`: wall and CPU (user + system) seconds, best of repeats."""
    exe = Path(sys.executable).with_name("tlswarm")
    walls, cpus = [], []
    out = ""
    for _ in range(repeats):
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        start = time.perf_counter()
        done = subprocess.run(
            [str(exe), "csl", str(model_path), formula, "--json", "--epsilon", repr(EPS)],
            capture_output=True,
            text=True,
            check=True,
        )
        walls.append(time.perf_counter() - start)
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpus.append(after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime)
        out = done.stdout
    return {"wall_s": min(walls), "cpu_s": min(cpus), "value": json.loads(out)["value"]}


def storm_run(drn: Path, formula: str, repeats: int, timeout: float) -> dict:
    start = time.perf_counter()
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    try:
        done = subprocess.run(
            [sys.executable, "-c", STORM_CHILD, str(drn), formula, str(repeats)],
            capture_output=True,
            text=True,
            timeout=timeout,
        )
    except subprocess.TimeoutExpired:
        return {"error": f"timeout (>{timeout:g} s)"}
    wall = time.perf_counter() - start
    if done.returncode != 0:
        return {"error": done.stderr.strip().splitlines()[-1][:120]}
    res = json.loads(done.stdout.strip().splitlines()[-1])
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime
    # one process answering once, as `tlswarm csl` does: the repeated checks taken out
    res["process_s"] = wall - res.pop("extra_s")
    res["process_cpu_s"] = cpu - res.pop("extra_cpu_s")
    res["warnings"] = sum("unreliable" in ln.lower() for ln in done.stderr.splitlines())
    return res


def bench(entry: dict, repeats: int, storm_timeout: float) -> dict:
    name = entry["name"]
    path = MODELS / f"{name}.json"
    t0 = time.perf_counter()
    model = CTMDP.load(path)
    load_s = time.perf_counter() - t0
    formula = entry["formula"]
    best = best_cpu = math.inf
    res = None
    for _ in range(repeats):
        s, c = time.perf_counter(), time.process_time()
        res = synthesize(model, formula, epsilon=EPS)
        best = min(best, time.perf_counter() - s)
        best_cpu = min(best_cpu, time.process_time() - c)
    assert res is not None
    goal = model.labels["goal"]
    safe = model.labels.get("safe", np.ones(model.n_states, dtype=bool))
    maximise = formula.startswith("Pmax")
    t = float(entry["t"])
    ref = ode(model, goal, safe, t, maximise, 1e-12, 1e-14)
    # scipy at a tolerance comparable to ours: its error is measured against the reference
    fast = ode(model, goal, safe, t, maximise, 1e-7, 1e-9)
    row = {
        **entry,
        "load_s": load_s,
        "synth_s": best,
        "synth_cpu_s": best_cpu,
        "value": float(res.value),
        "error_bound": res.error_bound,
        "cli": cli_run(path, formula, repeats),
        "storm": storm_run(MODELS / f"{name}.drn", entry["storm_formula"], repeats, storm_timeout),
        "ode_ref": ref,
        "ode": fast,
    }
    row["err_ours"] = abs(row["value"] - ref["value"])
    row["err_ode"] = abs(fast["value"] - ref["value"])
    return row


LOAD: list[str] = []


def _load() -> str:
    return ", ".join(f"{x:.1f}" for x in os.getloadavg())


def _ratio(num: float | None, den: float) -> str:
    return "-" if num is None or den <= 0 else f"{num / den:.3g}x"


def fmt(x: float | None, digits: int = 3) -> str:
    return "-" if x is None else f"{x:.{digits}g}"


def write(rows: list[dict], argv: list[str]) -> None:
    OUT_JSON.parent.mkdir(parents=True, exist_ok=True)
    OUT_JSON.write_text(json.dumps({"argv": argv, "rows": rows, "load": LOAD}, indent=1))
    head = (
        "| model | type | states | pairs | query | value (ours) | proven bound | |ours - ODE ref| "
        "| Storm value | ours synth s | ours load s | tlswarm csl wall s | cpu s | Storm check s "
        "| Storm process s | scipy DOP853 s (err) | Storm check / ours whole "
        "| Storm process / ours whole | scipy / ours synth | ours synth cpu s "
        "| Storm check cpu s | Storm check / ours synth (cpu) | ours csl cpu s "
        "| Storm process cpu s | Storm process / ours csl (cpu) | scipy / ours synth (cpu) |"
    )
    lines = [
        "# Literature CTMDPs (QVBS): tlswarm csl, Storm, scipy's ODE solve of Miller's equation",
        "",
        "Models: QVBS Markov automata and CTMCs converted by `benchmarks/ctmdp_models.py`"
        " (stormpy builds the JANI model, exports DRN; tlswarm's DRN reader eliminates the"
        " immediate states into late joint choices, giving a locally uniform CTMDP, written"
        " as MODEL.json). Query `P=? [F<=t goal]` at eps = 1e-6. Storm: stormpy 2.0 on the"
        " same DRN (the original MA/CTMC, its default precision), model checking only"
        " (best of the repeats), and its whole child process (import, parse, checks)."
        " ODE ref: scipy DOP853 at rtol 1e-12, atol 1e-14 on Miller's equation written from"
        " the model's arrays (independent of tlswarm's solvers); scipy timed at rtol 1e-7,"
        " atol 1e-9 with its error against the reference. `tlswarm csl` wall/cpu: the whole"
        " process (start-up, JSON load, synthesis, output), best of the repeats.",
        "",
        f"Command: `.venv/bin/python -m benchmarks.bench_ctmdp_lit {' '.join(argv)}`. Machine:"
        f" {platform.node()} (the shared 2-core box, loaded by other sessions), Python"
        f" {platform.python_version()}.",
        "",
        head,
        "|" + "---|" * (head.count("|") - 1),
    ]
    for r in rows:
        st = r["storm"]
        storm_val = fmt(st.get("value"), 10) if "value" in st else st.get("error", "-")
        ratio = f"{st['check_s'] / r['cli']['wall_s']:.3g}x" if "check_s" in st else "-"
        sc = f"{r['ode']['s'] / r['synth_s']:.3g}x"
        proc = f"{st['process_s'] / r['cli']['wall_s']:.3g}x" if "process_s" in st else "-"
        warn = f" ({st['warnings']} unreliable)" if st.get("warnings") else ""
        lines.append(
            f"| {r['name']} | {r['type']} | {r['states']} | {r['pairs']} | `{r['formula']}` "
            f"| {r['value']:.10g} | {fmt(r['error_bound'], 2)} | {fmt(r['err_ours'], 2)} "
            f"| {storm_val}{warn} | {fmt(r['synth_s'])} | {fmt(r['load_s'])} "
            f"| {fmt(r['cli']['wall_s'])} | {fmt(r['cli']['cpu_s'])} | {fmt(st.get('check_s'))} "
            f"| {fmt(st.get('process_s'))} | {fmt(r['ode']['s'])} ({fmt(r['err_ode'], 2)}) "
            f"| {ratio} | {proc} | {sc} | {fmt(r['synth_cpu_s'])} | {fmt(st.get('check_cpu_s'))} "
            f"| {_ratio(st.get('check_cpu_s'), r['synth_cpu_s'])} | {fmt(r['cli']['cpu_s'])} "
            f"| {fmt(st.get('process_cpu_s'))} "
            f"| {_ratio(st.get('process_cpu_s'), r['cli']['cpu_s'])} "
            f"| {_ratio(r['ode']['cpu_s'], r['synth_cpu_s'])} |"
        )
    ok = [r for r in rows if "check_s" in r["storm"]]
    if ok:
        geo = math.exp(
            sum(math.log(r["storm"]["check_s"] / r["cli"]["wall_s"]) for r in ok) / len(ok)
        )
        geo_s = math.exp(sum(math.log(r["storm"]["check_s"] / r["synth_s"]) for r in ok) / len(ok))
        geo_p = math.exp(
            sum(math.log(r["storm"]["process_s"] / r["cli"]["wall_s"]) for r in ok) / len(ok)
        )

        def gm(num: str, den) -> float:
            return math.exp(sum(math.log(r["storm"][num] / den(r)) for r in ok) / len(ok))

        geo_sc = gm("check_cpu_s", lambda r: r["synth_cpu_s"])
        geo_pc = gm("process_cpu_s", lambda r: r["cli"]["cpu_s"])
        lines += [
            "",
            f"Geometric means ({len(ok)} models; above 1: tlswarm faster): Storm's check time"
            f" over tlswarm's whole process {geo:.3g}x; Storm's whole process over tlswarm's"
            f" {geo_p:.3g}x; Storm's check over tlswarm's synthesis alone {geo_s:.3g}x. CPU"
            f" time (user + system, less moved by the box's load): Storm's check over our"
            f" synthesis {geo_sc:.3g}x; Storm's whole process over `tlswarm csl`'s {geo_pc:.3g}x."
            f" Storm's process is one answer: its import, DRN parse and the first check (the"
            f" repeated checks are taken out).",
            "",
            f"Load average (1, 5, 15 min) at the start {LOAD[0]}, at the end {LOAD[1]}.",
        ]
    OUT_MD.write_text("\n".join(lines) + "\n")


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--only", nargs="*", help="model names (default: every model present)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--storm-timeout", type=float, default=120.0)
    ap.add_argument(
        "--table-only", action="store_true", help="rewrite the table from the last run's JSON"
    )
    args = ap.parse_args(argv)
    if args.table_only:
        last = json.loads(OUT_JSON.read_text())
        LOAD.extend(last.get("load", ["?", "?"]))
        write(last["rows"], last["argv"])
        return 0
    index = json.loads((MODELS / "index.json").read_text())
    LOAD.append(_load())
    rows = []
    for entry in index:
        if args.only and entry["name"] not in args.only:
            continue
        if not (MODELS / f"{entry['name']}.json").exists():
            print(f"{entry['name']}: not converted (benchmarks/ctmdp_models.py)", file=sys.stderr)
            continue
        row = bench(entry, args.repeats, args.storm_timeout)
        print(
            f"{row['name']}: ours {row['value']:.8g} (ODE ref {row['ode_ref']['value']:.8g}) "
            f"synth {row['synth_s']:.3g}s cli {row['cli']['wall_s']:.3g}s storm "
            f"{row['storm'].get('value', row['storm'].get('error'))} "
            f"{row['storm'].get('check_s', '-')}",
            flush=True,
        )
        rows.append(row)
    LOAD.append(_load())
    write(rows, argv)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
